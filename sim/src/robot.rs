//! Robot specifications as data: drive, body, camera and cleaning tool.
//!
//! The shipped robots live in `assets/robots/*.toml` and are compiled in, so
//! `turtlebot2` and `hsr` resolve by name on any machine; a scenario may also
//! point at its own robot file.

use std::path::{Path, PathBuf};

use glam::Vec3;
use navigator::DriveModel;
use navigator::geometry::{CameraIntrinsics, robot_from_camera_pan_tilt};
use serde::{Deserialize, Serialize};

use crate::world::{LoadError, parse_toml};

const BUILTIN: [(&str, &str); 2] = [
    ("turtlebot2", include_str!("../../assets/robots/turtlebot2.toml")),
    ("hsr", include_str!("../../assets/robots/hsr.toml")),
];

pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: String,
    description: Option<String>,
    #[serde(default)]
    omnidirectional_in_reality: bool,
    drive: DriveModel,
    body: RawBody,
    camera: RawCamera,
    tool: CleaningTool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    radius_m: f32,
    height_m: f32,
    mass_kg: f32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    position_m: [f32; 3],
    pan_rad: f32,
    tilt_rad: f32,
    hfov_rad: f32,
    vfov_rad: Option<f32>,
    width_px: u32,
    height_px: u32,
    has_depth: bool,
    depth_min_m: Option<f32>,
    depth_max_m: Option<f32>,
    pan_limits_rad: Option<[f32; 2]>,
    tilt_limits_rad: Option<[f32; 2]>,
}

/// The robot's cleaning tool.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CleaningTool {
    /// A suction/brush intake under the body: litter whose centre passes into
    /// this robot-frame rectangle is collected.
    Intake { min_m: [f32; 2], max_m: [f32; 2] },
    /// A wall brush reaching `reach_m` beyond the body on the wall side.
    SideBrush {
        reach_m: f32,
        min_height_m: f32,
        max_height_m: f32,
    },
}

/// Camera as mounted on the robot, at its native resolution.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSpec {
    /// Optical centre in the robot frame.
    pub position_m: Vec3,
    pub pan_rad: f32,
    pub tilt_rad: f32,
    pub hfov_rad: f32,
    /// `None`: square pixels.
    pub vfov_rad: Option<f32>,
    pub width_px: u32,
    pub height_px: u32,
    pub has_depth: bool,
    pub depth_range_m: Option<(f32, f32)>,
    pub pan_limits_rad: Option<[f32; 2]>,
    pub tilt_limits_rad: Option<[f32; 2]>,
}

impl CameraSpec {
    /// Intrinsics at a chosen resolution (the field of view is kept).
    pub fn intrinsics(&self, width_px: u32, height_px: u32) -> CameraIntrinsics {
        match self.vfov_rad {
            Some(v) => CameraIntrinsics::from_fov(width_px, height_px, self.hfov_rad, v),
            None => CameraIntrinsics::from_hfov(width_px, height_px, self.hfov_rad),
        }
    }

    pub fn robot_from_camera(&self, pan_rad: f32, tilt_rad: f32) -> glam::Affine3A {
        robot_from_camera_pan_tilt(self.position_m, pan_rad, tilt_rad)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct RobotSpec {
    pub name: String,
    pub description: String,
    /// Recorded for honesty: the HSR's real base is omnidirectional, but it is
    /// simulated (and driven, as in its paper) as a differential base.
    pub omnidirectional_in_reality: bool,
    pub drive: DriveModel,
    pub body_radius_m: f32,
    pub body_height_m: f32,
    pub mass_kg: f32,
    pub camera: CameraSpec,
    pub tool: CleaningTool,
    pub source: PathBuf,
}

impl RobotSpec {
    /// A shipped robot by name.
    pub fn builtin(name: &str) -> Option<Result<RobotSpec, LoadError>> {
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| RobotSpec::from_str(text, Path::new(&format!("assets/robots/{n}.toml"))))
    }

    pub fn from_file(path: &Path) -> Result<RobotSpec, LoadError> {
        let text = crate::assets::read_text(path).map_err(|cause| LoadError::Io {
            file: path.to_path_buf(),
            cause,
        })?;
        RobotSpec::from_str(&text, path)
    }

    pub fn from_str(text: &str, file: &Path) -> Result<RobotSpec, LoadError> {
        let raw: RawRobot = parse_toml(file, text)?;
        let err = |field: &str, reason: String| LoadError::invalid(file, field, reason);
        let pos = |field: &str, v: f64| -> Result<(), LoadError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(field, format!("must be positive, got {v}")))
            }
        };
        let d = &raw.drive;
        pos("drive.wheel_radius_m", d.wheel_radius_m)?;
        pos("drive.wheel_separation_m", d.wheel_separation_m)?;
        pos("drive.max_wheel_speed_radps", d.max_wheel_speed_radps)?;
        pos("drive.max_wheel_accel_radps2", d.max_wheel_accel_radps2)?;
        pos("drive.max_speed_mps", d.max_speed_mps)?;
        pos("drive.max_yaw_rate_radps", d.max_yaw_rate_radps)?;
        pos("drive.encoder_ticks_per_rev", d.encoder_ticks_per_rev)?;
        pos("body.radius_m", f64::from(raw.body.radius_m))?;
        pos("body.height_m", f64::from(raw.body.height_m))?;
        pos("body.mass_kg", f64::from(raw.body.mass_kg))?;
        let c = &raw.camera;
        if !(c.hfov_rad > 0.05 && c.hfov_rad < 3.0) {
            return Err(err(
                "camera.hfov_rad",
                format!("must lie in 0.05..3.0 rad, got {}", c.hfov_rad),
            ));
        }
        if let Some(v) = c.vfov_rad
            && !(v > 0.05 && v < 3.0)
        {
            return Err(err("camera.vfov_rad", format!("must lie in 0.05..3.0 rad, got {v}")));
        }
        if c.width_px == 0 || c.height_px == 0 {
            return Err(err("camera.width_px", "resolution must be non-zero".into()));
        }
        if !c.position_m.iter().all(|x| x.is_finite()) || c.position_m[2] <= 0.0 {
            return Err(err("camera.position_m", "must be finite with a positive height".into()));
        }
        let depth_range_m = match (c.depth_min_m, c.depth_max_m) {
            (Some(a), Some(b)) if a >= 0.0 && b > a => Some((a, b)),
            (None, None) => None,
            (a, b) => {
                return Err(err(
                    "camera.depth_min_m",
                    format!("depth_min_m and depth_max_m go together with 0 <= min < max, got {a:?}, {b:?}"),
                ));
            }
        };
        match &raw.tool {
            CleaningTool::Intake { min_m, max_m } => {
                if !(min_m[0] < max_m[0] && min_m[1] < max_m[1]) {
                    return Err(err("tool.max_m", "must exceed tool.min_m on both axes".into()));
                }
            }
            CleaningTool::SideBrush {
                reach_m,
                min_height_m,
                max_height_m,
            } => {
                if !(*reach_m > 0.0 && max_height_m > min_height_m) {
                    return Err(err(
                        "tool.reach_m",
                        "needs reach_m > 0 and max_height_m > min_height_m".into(),
                    ));
                }
            }
        }
        Ok(RobotSpec {
            name: raw.name,
            description: raw.description.unwrap_or_default(),
            omnidirectional_in_reality: raw.omnidirectional_in_reality,
            drive: raw.drive,
            body_radius_m: raw.body.radius_m,
            body_height_m: raw.body.height_m,
            mass_kg: raw.body.mass_kg,
            camera: CameraSpec {
                position_m: Vec3::from(c.position_m),
                pan_rad: c.pan_rad,
                tilt_rad: c.tilt_rad,
                hfov_rad: c.hfov_rad,
                vfov_rad: c.vfov_rad,
                width_px: c.width_px,
                height_px: c.height_px,
                has_depth: c.has_depth,
                depth_range_m,
                pan_limits_rad: c.pan_limits_rad,
                tilt_limits_rad: c.tilt_limits_rad,
            },
            tool: raw.tool,
            source: file.to_path_buf(),
        })
    }

    /// Resolves a robot reference: a shipped name, or a path to a robot file.
    pub fn resolve(reference: &str, base_dir: &Path) -> Result<RobotSpec, LoadError> {
        if let Some(r) = RobotSpec::builtin(reference) {
            return r;
        }
        let p = base_dir.join(reference);
        if !reference.trim().is_empty() && p.is_file() {
            return RobotSpec::from_file(&p);
        }
        Err(LoadError::invalid(
            base_dir,
            "robot",
            format!(
                "`{reference}` is neither a shipped robot ({}) nor a robot file",
                builtin_names().join(", ")
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_robots_load_with_reference_figures() {
        let tb = RobotSpec::builtin("turtlebot2").expect("shipped").expect("valid");
        assert_eq!(tb.drive.wheel_radius_m, 0.035);
        assert_eq!(tb.drive.wheel_separation_m, 0.230);
        assert_eq!(tb.body_radius_m, 0.176);
        assert!(!tb.camera.has_depth);
        let hsr = RobotSpec::builtin("hsr").expect("shipped").expect("valid");
        assert!(hsr.omnidirectional_in_reality);
        assert_eq!(hsr.drive.wheel_radius_m, 0.0445);
        assert_eq!(hsr.camera.depth_range_m, Some((0.8, 3.5)));
        assert!(matches!(hsr.tool, CleaningTool::SideBrush { reach_m, .. } if (reach_m - 0.2).abs() < 1e-6));
    }
}
