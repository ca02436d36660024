//! The robot-side navigation stack for vision-only cleaning robots.
//!
//! Camera frames and wheel-encoder counts go in; wheel velocity commands and
//! a debug record come out. This crate is what a real TurtleBot2 or HSR would
//! run: it does not depend on the simulator, reads no files and no clock
//! (time arrives with each input).

pub mod depth_repair;
pub mod drive;
pub mod frame;
pub mod freespace;
pub mod geometry;
pub mod grid;
pub mod image;
pub mod learned;
#[allow(clippy::module_inception)]
pub mod navigator;
pub mod perception;
pub mod profile;
pub mod slic;
pub mod sweep;
pub mod telemetry;
pub mod tracking;
pub mod wallfollow;

pub use drive::{DriveModel, Odometry, OdometryIntegrator, WheelCommand, WheelEncoders};
pub use frame::{Frame, SensorInput};
pub use geometry::{CameraIntrinsics, CameraModel, Pose2};
pub use image::{DepthImage, Image, RgbImage};
pub use navigator::{FrameRefusal, NavError, Navigator, NavigatorConfig, Perception, RobotModel, StepOutput, Task};
pub use profile::{ConfigError, DepthKind, Profile, Provides};
