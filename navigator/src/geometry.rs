//! Frames, poses and the pinhole camera model.
//!
//! Frames used throughout the crate:
//! - `robot`: origin on the floor under the drive axle centre, x forward,
//!   y left, z up (ROS REP 103 `base_footprint`).
//! - `odom`: the frame wheel odometry integrates in; fixed to the world at
//!   start-up, drifts from it over time.
//! - `camera`: optical frame, x right, y down, z forward (OpenCV).
//!
//! Transforms are named `a_from_b`: `a_from_b * point_in_b = point_in_a`.

use glam::{Affine3A, Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Planar pose: position in metres and heading in radians.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl Pose2 {
    pub const IDENTITY: Self = Self {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };

    pub fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// `self * other`: `other` expressed in the frame `self` maps from.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.yaw_rad.sin_cos();
        Pose2 {
            x_m: self.x_m + c * other.x_m - s * other.y_m,
            y_m: self.y_m + s * other.x_m + c * other.y_m,
            yaw_rad: wrap_angle(self.yaw_rad + other.yaw_rad),
        }
    }

    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.yaw_rad.sin_cos();
        Pose2 {
            x_m: -(c * self.x_m + s * self.y_m),
            y_m: -(-s * self.x_m + c * self.y_m),
            yaw_rad: wrap_angle(-self.yaw_rad),
        }
    }

    /// Maps a point given in this pose's child frame to its parent frame.
    pub fn transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        self.point_map().apply(p)
    }

    /// [`transform_point`](Self::transform_point) with the rotation evaluated
    /// once, for mapping many points (the same results, bit for bit).
    pub fn point_map(&self) -> PointMap2 {
        let (sin, cos) = self.yaw_rad.sin_cos();
        PointMap2 {
            x_m: self.x_m,
            y_m: self.y_m,
            sin,
            cos,
        }
    }

    /// Maps a point given in the parent frame into this pose's child frame.
    pub fn inverse_transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let dx = p[0] - self.x_m;
        let dy = p[1] - self.y_m;
        [c * dx + s * dy, -s * dx + c * dy]
    }
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a_rad: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = a_rad % two_pi;
    if a <= -std::f64::consts::PI {
        a += two_pi;
    } else if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

/// Pinhole intrinsics in pixels. Pixel `(u, v)` has its centre at
/// `(u + 0.5, v + 0.5)` in the continuous coordinates `cx_px`/`cy_px` use.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f32,
    pub fy_px: f32,
    pub cx_px: f32,
    pub cy_px: f32,
}

impl CameraIntrinsics {
    /// Square pixels, centred principal point, horizontal field of view.
    pub fn from_hfov(width_px: u32, height_px: u32, hfov_rad: f32) -> Self {
        let fx = 0.5 * width_px as f32 / (0.5 * hfov_rad).tan();
        Self {
            width_px,
            height_px,
            fx_px: fx,
            fy_px: fx,
            cx_px: 0.5 * width_px as f32,
            cy_px: 0.5 * height_px as f32,
        }
    }

    /// Centred principal point with separate horizontal and vertical fields of view.
    pub fn from_fov(width_px: u32, height_px: u32, hfov_rad: f32, vfov_rad: f32) -> Self {
        Self {
            width_px,
            height_px,
            fx_px: 0.5 * width_px as f32 / (0.5 * hfov_rad).tan(),
            fy_px: 0.5 * height_px as f32 / (0.5 * vfov_rad).tan(),
            cx_px: 0.5 * width_px as f32,
            cy_px: 0.5 * height_px as f32,
        }
    }

    pub fn hfov_rad(&self) -> f32 {
        2.0 * (0.5 * self.width_px as f32 / self.fx_px).atan()
    }

    pub fn vfov_rad(&self) -> f32 {
        2.0 * (0.5 * self.height_px as f32 / self.fy_px).atan()
    }

    /// Direction (z = 1) in the camera frame of the ray through image point `(u, v)`
    /// in continuous pixel coordinates.
    #[inline]
    pub fn ray(&self, u: f32, v: f32) -> Vec3 {
        Vec3::new((u - self.cx_px) / self.fx_px, (v - self.cy_px) / self.fy_px, 1.0)
    }

    /// Continuous pixel coordinates of a camera-frame point in front of the camera.
    #[inline]
    pub fn project(&self, point_in_camera: Vec3) -> Option<Vec2> {
        if point_in_camera.z <= 1e-6 {
            return None;
        }
        Some(Vec2::new(
            self.fx_px * point_in_camera.x / point_in_camera.z + self.cx_px,
            self.fy_px * point_in_camera.y / point_in_camera.z + self.cy_px,
        ))
    }

    /// Bearing in the camera's horizontal plane of image column `u` (positive to the left).
    pub fn bearing_of_column(&self, u: f32) -> f32 {
        -((u - self.cx_px) / self.fx_px).atan()
    }
}

/// A camera as the robot knows it: intrinsics and where it is mounted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraModel {
    pub intrinsics: CameraIntrinsics,
    pub robot_from_camera: Affine3A,
}

impl CameraModel {
    /// The robot-frame point seen at pixel `(u, v)` with optical-axis depth `depth_m`.
    #[inline]
    pub fn point_in_robot(&self, u: f32, v: f32, depth_m: f32) -> Vec3 {
        self.robot_from_camera
            .transform_point3(self.intrinsics.ray(u, v) * depth_m)
    }

    /// Where the ray through `(u, v)` meets the floor (z = 0), in the robot frame;
    /// `None` when it points at or above the horizon.
    pub fn floor_point(&self, u: f32, v: f32) -> Option<Vec2> {
        let origin = self.robot_from_camera.translation;
        let dir = self.robot_from_camera.transform_vector3(self.intrinsics.ray(u, v));
        if dir.z >= -1e-6 {
            return None;
        }
        let t = -origin.z / dir.z;
        if t <= 0.0 {
            return None;
        }
        let p = Vec3::from(origin) + dir * t;
        Some(Vec2::new(p.x, p.y))
    }

    /// Pixel where a robot-frame point appears, when it is in front of the camera.
    pub fn project_robot_point(&self, point_in_robot: Vec3) -> Option<Vec2> {
        let camera_from_robot = self.robot_from_camera.inverse();
        self.intrinsics
            .project(camera_from_robot.transform_point3(point_in_robot))
    }

    /// Height of the optical centre above the floor.
    pub fn height_m(&self) -> f32 {
        self.robot_from_camera.translation.z
    }
}

/// `robot_from_camera` for a camera at `position_in_robot` whose optical axis is
/// turned by `pan_rad` (positive to the left) and `tilt_rad` (positive up).
pub fn robot_from_camera_pan_tilt(position_in_robot: Vec3, pan_rad: f32, tilt_rad: f32) -> Affine3A {
    // Optical axes expressed in the robot frame for zero pan/tilt:
    // camera z (forward) = robot x, camera x (right) = -robot y, camera y (down) = -robot z.
    let base = glam::Mat3::from_cols(Vec3::new(0.0, -1.0, 0.0), Vec3::new(0.0, 0.0, -1.0), Vec3::X);
    let pan = glam::Mat3::from_rotation_z(pan_rad);
    // Tilting up rotates the forward axis towards +z: a rotation about robot -y.
    let tilt = glam::Mat3::from_rotation_y(-tilt_rad);
    Affine3A::from_mat3_translation(pan * tilt * base, position_in_robot)
}

/// A [`Pose2`] as a point mapping, child frame to parent frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMap2 {
    x_m: f64,
    y_m: f64,
    sin: f64,
    cos: f64,
}

impl PointMap2 {
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = (self.sin, self.cos);
        [self.x_m + c * p[0] - s * p[1], self.y_m + s * p[0] + c * p[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_compose_inverse_roundtrip() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let b = Pose2::new(0.3, 0.4, -2.0);
        let ab = a.compose(&b);
        let back = a.inverse().compose(&ab);
        assert!((back.x_m - b.x_m).abs() < 1e-12);
        assert!((back.y_m - b.y_m).abs() < 1e-12);
        assert!((back.yaw_rad - b.yaw_rad).abs() < 1e-12);
        let p = [0.5, 0.25];
        let q = a.inverse_transform_point(a.transform_point(p));
        assert!((q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        for k in -20..20 {
            let a = wrap_angle(k as f64 * 0.9);
            assert!(a > -std::f64::consts::PI && a <= std::f64::consts::PI);
        }
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn camera_axes_and_floor_point() {
        let k = CameraIntrinsics::from_hfov(160, 120, 60f32.to_radians());
        let cam = CameraModel {
            intrinsics: k,
            robot_from_camera: robot_from_camera_pan_tilt(Vec3::new(0.1, 0.0, 0.3), 0.0, 0.0),
        };
        // Principal point looks straight ahead.
        let p = cam.point_in_robot(80.0, 60.0, 2.0);
        assert!((p - Vec3::new(2.1, 0.0, 0.3)).length() < 1e-5);
        // Right of centre is robot -y.
        let r = cam.point_in_robot(150.0, 60.0, 1.0);
        assert!(r.y < 0.0);
        // Bottom row hits the floor ahead.
        let f = cam.floor_point(80.0, 119.5).expect("floor visible");
        assert!(f.x > 0.1 && f.y.abs() < 1e-4);
        assert!(cam.floor_point(80.0, 30.0).is_none());
        let px = cam.project_robot_point(Vec3::new(f.x, f.y, 0.0)).expect("in front");
        assert!((px.x - 80.0).abs() < 1e-3 && (px.y - 119.5).abs() < 1e-2);
    }

    #[test]
    fn pan_left_and_tilt_down() {
        let m = robot_from_camera_pan_tilt(Vec3::ZERO, 0.5, -0.3);
        let fwd = m.transform_vector3(Vec3::Z);
        assert!(fwd.y > 0.0, "pan left looks to +y");
        assert!(fwd.z < 0.0, "tilt down looks to -z");
        assert!((fwd.z + 0.3f32.sin()).abs() < 1e-5);
    }
}
