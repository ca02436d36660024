//! What the robot's sensors hand the navigator.

use glam::Affine3A;

use crate::drive::WheelEncoders;
use crate::geometry::{CameraIntrinsics, CameraModel};
use crate::image::{DepthImage, RgbImage};

/// A time on the robot's clock in whole nanoseconds, as ROS 2's
/// `builtin_interfaces/Time` carries it. A clock read through
/// [`stamp_secs`]`(`[`stamp_nanos`]`(t))` gives the navigator the same
/// seconds whether it runs beside the robot or behind a network link.
pub fn stamp_nanos(secs: f64) -> i64 {
    (secs * 1e9).round() as i64
}

/// Seconds of a nanosecond stamp (see [`stamp_nanos`]).
pub fn stamp_secs(nanos: i64) -> f64 {
    nanos as f64 / 1e9
}

/// One camera frame, as a driver would publish it.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Frame counter, increasing by one per captured frame.
    pub seq: u64,
    /// Capture time on the robot's clock.
    pub stamp_secs: f64,
    pub rgb: RgbImage,
    /// Depth from an RGB-D sensor, where the robot has one.
    pub depth: Option<DepthImage>,
    pub intrinsics: CameraIntrinsics,
    /// Mount pose at capture time (includes head pan/tilt where there is a head).
    pub robot_from_camera: Affine3A,
}

impl Frame {
    pub fn camera(&self) -> CameraModel {
        CameraModel {
            intrinsics: self.intrinsics,
            robot_from_camera: self.robot_from_camera,
        }
    }
}

/// Everything the navigator is given for one control step.
#[derive(Clone, Copy, Debug)]
pub struct SensorInput<'a> {
    /// The newest camera frame; its `stamp_secs` may lie in the past (a
    /// slow link, a frozen driver), which the navigator checks.
    pub frame: &'a Frame,
    /// Encoder counters, read at `now_secs`.
    pub encoders: WheelEncoders,
    /// The robot's clock when the step runs (never behind the last step's).
    pub now_secs: f64,
}
