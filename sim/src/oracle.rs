//! Oracle perception: the navigator's perception traits answered from the
//! renderer's ground truth for the same frame. An explicit test double for
//! developing planning and control apart from learned perception; scenarios
//! choose it by name (`oracle`).

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use navigator::Frame;
use navigator::image::DepthImage;
use navigator::perception::{
    DepthEstimator, Detection, LitterClass, LitterDetector, PerceptionError, SegClass, SegMask, WallFloorSegmenter,
    WallObjectClass, WallObjectDetector,
};

use crate::render::RenderedFrame;
use crate::world::SemanticClass;

/// Ground truth of the frame being processed, shared by the oracles.
#[derive(Debug, Default)]
pub struct GroundTruth {
    pub seq: u64,
    pub frame: RenderedFrame,
}

pub type SharedTruth = Arc<Mutex<GroundTruth>>;

/// Empty shared ground truth, for the runner to fill frame by frame.
pub fn shared_truth() -> SharedTruth {
    Arc::new(Mutex::new(GroundTruth::default()))
}

/// The shared ground truth, locked (a panic elsewhere while it was held
/// leaves plain data behind, still usable).
pub fn lock(truth: &SharedTruth) -> MutexGuard<'_, GroundTruth> {
    truth.lock().unwrap_or_else(PoisonError::into_inner)
}

fn check_seq(truth: &GroundTruth, frame: &Frame, module: &str) -> Result<(), PerceptionError> {
    if truth.seq != frame.seq || !truth.frame.depth.same_size(&frame.rgb) {
        return Err(PerceptionError::Mismatch {
            module: module.to_string(),
            reason: format!(
                "ground truth is for frame {} but frame {} was given",
                truth.seq, frame.seq
            ),
        });
    }
    Ok(())
}

/// Objects smaller than this many visible pixels are not reported.
pub const MIN_BOX_PIXELS: u32 = 6;

#[derive(Debug, Clone)]
pub struct OracleLitter {
    pub truth: SharedTruth,
    pub min_pixels: u32,
}

impl LitterDetector for OracleLitter {
    fn name(&self) -> &str {
        "oracle"
    }

    fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError> {
        let t = lock(&self.truth);
        check_seq(&t, frame, "oracle litter detector")?;
        Ok(t.frame
            .boxes
            .iter()
            .filter(|b| b.pixel_count >= self.min_pixels)
            .filter_map(|b| {
                b.class.litter_class().map(|class| Detection {
                    bbox: b.to_bbox(),
                    class,
                    score: 1.0,
                })
            })
            .collect())
    }
}

#[derive(Debug, Clone)]
pub struct OracleWallObjects {
    pub truth: SharedTruth,
    pub min_pixels: u32,
}

impl WallObjectDetector for OracleWallObjects {
    fn name(&self) -> &str {
        "oracle"
    }

    fn detect(
        &mut self,
        frame: &Frame,
        _segmentation: Option<&SegMask>,
    ) -> Result<Vec<Detection<WallObjectClass>>, PerceptionError> {
        let t = lock(&self.truth);
        check_seq(&t, frame, "oracle wall-object detector")?;
        Ok(t.frame
            .boxes
            .iter()
            .filter(|b| b.pixel_count >= self.min_pixels)
            .filter_map(|b| {
                b.class.wall_object_class().map(|class| Detection {
                    bbox: b.to_bbox(),
                    class,
                    score: 1.0,
                })
            })
            .collect())
    }
}

#[derive(Debug, Clone)]
pub struct OracleSegmenter {
    pub truth: SharedTruth,
}

impl WallFloorSegmenter for OracleSegmenter {
    fn name(&self) -> &str {
        "oracle"
    }

    fn segment(&mut self, frame: &Frame, out: &mut SegMask) -> Result<(), PerceptionError> {
        let t = lock(&self.truth);
        check_seq(&t, frame, "oracle segmenter")?;
        let (w, h) = t.frame.semantic.dimensions();
        out.reset(w, h, SegClass::Other);
        for (o, s) in out.pixels_mut().iter_mut().zip(t.frame.semantic.pixels()) {
            *o = SemanticClass::from_u8(*s)
                .map(SemanticClass::seg_class)
                .unwrap_or(SegClass::Other);
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
pub struct OracleDepth {
    pub truth: SharedTruth,
}

impl DepthEstimator for OracleDepth {
    fn name(&self) -> &str {
        "oracle"
    }

    fn estimate(
        &mut self,
        frame: &Frame,
        _previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError> {
        let t = lock(&self.truth);
        check_seq(&t, frame, "oracle depth")?;
        out.clone_from(&t.frame.depth);
        Ok(())
    }
}
