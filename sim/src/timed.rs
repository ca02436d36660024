//! Wall time of each perception module, measured around the module by the
//! simulator (the navigator reads no clock). Wrapping changes nothing the
//! module computes: every trait method is forwarded.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use navigator::image::DepthImage;
use navigator::perception::{
    DepthEstimator, Detection, LitterClass, LitterDetector, PerceptionError, SegMask, WallFloorSegmenter,
    WallObjectClass, WallObjectDetector,
};
use navigator::{Frame, Perception};

/// Milliseconds per call, per module (`litter`, `wall_objects`, `segmenter`,
/// `depth`), shared by the wrappers, which may run on two threads.
#[derive(Clone, Debug, Default)]
pub struct ModuleClock(Arc<Mutex<BTreeMap<&'static str, Vec<f64>>>>);

impl ModuleClock {
    fn record(&self, module: &'static str, since: Instant) {
        let ms = since.elapsed().as_secs_f64() * 1e3;
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .entry(module)
            .or_default()
            .push(ms);
    }

    /// Each module's latest call, milliseconds.
    pub fn latest(&self) -> BTreeMap<&'static str, f64> {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .iter()
            .filter_map(|(k, v)| v.last().map(|ms| (*k, *ms)))
            .collect()
    }

    /// The recorded calls so far.
    pub fn samples(&self) -> BTreeMap<&'static str, Vec<f64>> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }
}

struct Timed<T: ?Sized> {
    module: &'static str,
    clock: ModuleClock,
    inner: Box<T>,
}

impl<T: ?Sized> Timed<T> {
    fn time<R>(&mut self, f: impl FnOnce(&mut T) -> R) -> R {
        let t0 = Instant::now();
        let r = f(&mut self.inner);
        self.clock.record(self.module, t0);
        r
    }
}

impl LitterDetector for Timed<dyn LitterDetector> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError> {
        self.time(|m| m.detect(frame))
    }
}

impl WallObjectDetector for Timed<dyn WallObjectDetector> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn detect(
        &mut self,
        frame: &Frame,
        segmentation: Option<&SegMask>,
    ) -> Result<Vec<Detection<WallObjectClass>>, PerceptionError> {
        self.time(|m| m.detect(frame, segmentation))
    }
    fn filters_after_detection(&self) -> bool {
        self.inner.filters_after_detection()
    }
    fn filter_by_segmentation(&self, detections: &mut Vec<Detection<WallObjectClass>>, segmentation: &SegMask) {
        self.inner.filter_by_segmentation(detections, segmentation);
    }
}

impl WallFloorSegmenter for Timed<dyn WallFloorSegmenter> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn segment(&mut self, frame: &Frame, out: &mut SegMask) -> Result<(), PerceptionError> {
        self.time(|m| m.segment(frame, out))
    }
}

impl DepthEstimator for Timed<dyn DepthEstimator> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn uses_previous_frame(&self) -> bool {
        self.inner.uses_previous_frame()
    }
    fn estimate(
        &mut self,
        frame: &Frame,
        previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError> {
        self.time(|m| m.estimate(frame, previous, out))
    }
}

/// Wraps every module of `p` so that `clock` records its calls.
pub fn timed(p: Perception, clock: &ModuleClock) -> Perception {
    fn wrap<T: ?Sized>(module: &'static str, clock: &ModuleClock, inner: Box<T>) -> Timed<T> {
        Timed {
            module,
            clock: clock.clone(),
            inner,
        }
    }
    Perception {
        litter: p
            .litter
            .map(|m| Box::new(wrap("litter", clock, m)) as Box<dyn LitterDetector>),
        wall_objects: p
            .wall_objects
            .map(|m| Box::new(wrap("wall_objects", clock, m)) as Box<dyn WallObjectDetector>),
        segmenter: p
            .segmenter
            .map(|m| Box::new(wrap("segmenter", clock, m)) as Box<dyn WallFloorSegmenter>),
        depth: Box::new(wrap("depth", clock, p.depth)),
    }
}
