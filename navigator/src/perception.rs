//! Perception interfaces. The navigator defines what it needs from perception;
//! implementations (ground-truth oracles in the simulator, learned networks)
//! are chosen by name in the scenario and plugged in behind these traits.

use serde::{Deserialize, Serialize};

use crate::frame::Frame;
use crate::image::{DepthImage, Image};

/// The sweeping paper's litter classes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LitterClass {
    Paper,
    Peel,
    /// Crumbs, wrappers and similar small rubbish.
    Rubbish,
}

impl LitterClass {
    pub const ALL: [LitterClass; 3] = [LitterClass::Paper, LitterClass::Peel, LitterClass::Rubbish];

    pub fn name(self) -> &'static str {
        match self {
            LitterClass::Paper => "paper",
            LitterClass::Peel => "peel",
            LitterClass::Rubbish => "rubbish",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

/// The wall-following paper's eight detector classes (Table 3 of that paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallObjectClass {
    FireExtinguisher,
    SignBoard,
    PhotoFrame,
    /// Clocks, decorative lights and other things mounted on the wall (pipes too).
    WallOrnament,
    SwitchSafetyBox,
    /// Chairs, racks, shoe racks, boxes standing on the floor.
    Furniture,
    WindowDoor,
    DustbinPlantPot,
}

impl WallObjectClass {
    pub const ALL: [WallObjectClass; 8] = [
        WallObjectClass::FireExtinguisher,
        WallObjectClass::SignBoard,
        WallObjectClass::PhotoFrame,
        WallObjectClass::WallOrnament,
        WallObjectClass::SwitchSafetyBox,
        WallObjectClass::Furniture,
        WallObjectClass::WindowDoor,
        WallObjectClass::DustbinPlantPot,
    ];

    pub fn name(self) -> &'static str {
        match self {
            WallObjectClass::FireExtinguisher => "fire_extinguisher",
            WallObjectClass::SignBoard => "sign_board",
            WallObjectClass::PhotoFrame => "photo_frame",
            WallObjectClass::WallOrnament => "wall_ornament",
            WallObjectClass::SwitchSafetyBox => "switch_safety_box",
            WallObjectClass::Furniture => "furniture",
            WallObjectClass::WindowDoor => "window_door",
            WallObjectClass::DustbinPlantPot => "dustbin_plant_pot",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether objects of this class stand on the floor (obstacles) rather
    /// than hang on the wall.
    pub fn is_floor_obstacle(self) -> bool {
        matches!(self, WallObjectClass::Furniture | WallObjectClass::DustbinPlantPot)
    }
}

/// Axis-aligned box in continuous pixel coordinates, `min` inclusive, `max` exclusive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox {
    pub x_min: f32,
    pub y_min: f32,
    pub x_max: f32,
    pub y_max: f32,
}

impl BoundingBox {
    pub fn width(&self) -> f32 {
        (self.x_max - self.x_min).max(0.0)
    }

    pub fn height(&self) -> f32 {
        (self.y_max - self.y_min).max(0.0)
    }

    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }

    pub fn center(&self) -> (f32, f32) {
        (0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max))
    }

    pub fn iou(&self, other: &BoundingBox) -> f32 {
        let ix = (self.x_max.min(other.x_max) - self.x_min.max(other.x_min)).max(0.0);
        let iy = (self.y_max.min(other.y_max) - self.y_min.max(other.y_min)).max(0.0);
        let inter = ix * iy;
        let union = self.area() + other.area() - inter;
        if union <= 0.0 { 0.0 } else { inter / union }
    }
}

/// One detection: where, what and how sure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection<C> {
    pub bbox: BoundingBox,
    pub class: C,
    pub score: f32,
}

/// Per-pixel wall/floor segmentation classes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
#[serde(rename_all = "snake_case")]
pub enum SegClass {
    #[default]
    Other = 0,
    Wall = 1,
    Floor = 2,
}

impl SegClass {
    pub const ALL: [SegClass; 3] = [SegClass::Other, SegClass::Wall, SegClass::Floor];

    pub fn name(self) -> &'static str {
        match self {
            SegClass::Other => "other",
            SegClass::Wall => "wall",
            SegClass::Floor => "floor",
        }
    }

    pub fn from_index(i: u8) -> Option<SegClass> {
        match i {
            0 => Some(SegClass::Other),
            1 => Some(SegClass::Wall),
            2 => Some(SegClass::Floor),
            _ => None,
        }
    }
}

/// A wall/floor/other mask at the frame's resolution.
pub type SegMask = Image<SegClass>;

/// Why a perception module could not answer for a frame.
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// The frame does not carry what the module needs (e.g. no depth channel).
    #[error("{module}: frame {seq} lacks {what}")]
    MissingInput {
        module: String,
        seq: u64,
        what: &'static str,
    },
    /// The module's inputs do not match what it was configured for.
    #[error("{module}: {reason}")]
    Mismatch { module: String, reason: String },
    /// The backend (e.g. an inference runtime) failed.
    #[error("{module}: {reason}")]
    Backend { module: String, reason: String },
}

/// Finds litter on the floor.
pub trait LitterDetector: Send {
    /// Implementation name as written in scenario files.
    fn name(&self) -> &str;
    fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError>;
}

/// Finds objects on the wall and obstacles on the floor (the wall-following paper's 8 classes).
pub trait WallObjectDetector: Send {
    fn name(&self) -> &str;
    /// `segmentation`, when given, is this frame's wall/floor mask; a detector may
    /// use it to restrict itself to the wall and floor regions, as the paper does.
    fn detect(
        &mut self,
        frame: &Frame,
        segmentation: Option<&SegMask>,
    ) -> Result<Vec<Detection<WallObjectClass>>, PerceptionError>;
    /// Whether `detect` uses the segmentation only to drop boxes afterwards,
    /// through [`filter_by_segmentation`](Self::filter_by_segmentation): then
    /// `detect(frame, Some(seg))` equals `detect(frame, None)` filtered, and
    /// the detector may run while the segmenter does. Default: false.
    fn filters_after_detection(&self) -> bool {
        false
    }
    /// Drops the detections that `detect(frame, Some(segmentation))` would
    /// have dropped. Default: keeps all.
    fn filter_by_segmentation(&self, _detections: &mut Vec<Detection<WallObjectClass>>, _segmentation: &SegMask) {}
}

/// Labels every pixel wall, floor or other.
pub trait WallFloorSegmenter: Send {
    fn name(&self) -> &str;
    /// Writes the mask into `out`, resizing it to the frame.
    fn segment(&mut self, frame: &Frame, out: &mut SegMask) -> Result<(), PerceptionError>;
}

/// Metric depth for every pixel of the frame.
pub trait DepthEstimator: Send {
    fn name(&self) -> &str;
    /// Whether this estimator uses the previous frame (RGB-Delta input).
    fn uses_previous_frame(&self) -> bool {
        false
    }
    /// Writes depth in metres (`0.0` where unknown) into `out`, resizing it.
    fn estimate(
        &mut self,
        frame: &Frame,
        previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError>;
}

/// Passes a depth sensor's measurement through, optionally repaired by
/// anisotropic diffusion (for robots with an RGB-D camera such as the HSR's Xtion).
#[derive(Debug, Clone)]
pub struct SensorDepth {
    pub repair: Option<crate::depth_repair::DiffusionParams>,
}

impl DepthEstimator for SensorDepth {
    fn name(&self) -> &str {
        "sensor"
    }

    fn estimate(
        &mut self,
        frame: &Frame,
        _previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError> {
        let depth = frame.depth.as_ref().ok_or(PerceptionError::MissingInput {
            module: "sensor".into(),
            seq: frame.seq,
            what: "a depth channel",
        })?;
        out.clone_from(depth);
        if let Some(params) = &self.repair {
            crate::depth_repair::fill_holes(out, params);
        }
        Ok(())
    }
}
