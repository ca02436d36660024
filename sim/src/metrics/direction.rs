//! Ground truth of the most open direction, and how well a planner's chosen
//! direction agrees with it (the sweeping paper's "free direction" from SLIC
//! superpixels of the depth map).
//!
//! **Free distance** of a bearing `b` (robot frame, radians, left positive)
//! from a pose: how far the robot's disc (radius `body_radius_m`) can
//! translate along `b` before it touches a blocking footprint
//! ([`World::blocking_footprints`]: wall pieces, obstacles, fixtures down to
//! the floor) or its centre leaves every floor ([`World::on_floor`]), capped
//! at `max_range_m`. The disc touches a footprint where the footprint's
//! signed distance to the centre drops to the radius. The distance is found
//! by sphere tracing on the exact signed distances, with steps also bounded
//! by the distance to the nearest floor edge (at least 1 mm), so nothing
//! thinner than 1 mm of floor is stepped over; it is exact to about 0.1 mm.
//! Where a wall stands on a floor's edge (every room), the disc hits the wall
//! before its centre leaves the floor; the floor test matters for open edges
//! and doorways into places without floor.
//!
//! **Most open bearing**: bearings are sampled every `step_rad` (default
//! 0.5 degree) across the camera's horizontal field of view, symmetric about
//! the camera's heading in the robot frame (its optical axis projected on the
//! floor; the bearing of image column `u` relative to it is
//! `CameraIntrinsics::bearing_of_column`). The most open one has the largest
//! free distance; bearings within 1 mm of the largest count as tied, and the
//! tie goes to the one closest to straight ahead (then to the left one). So
//! when several directions are open to `max_range_m`, straight ahead wins.
//!
//! **Agreement**: for frames where both the planner and the ground truth
//! give a bearing, the absolute angular error `|wrap(planner - truth)|`;
//! reported are the share of frames within a tolerance (default 10 degrees;
//! 5, 10 and 20 degrees always), and the mean and median error.

use glam::{Vec2, Vec3};
use navigator::geometry::wrap_angle;
use navigator::{CameraModel, Pose2};
use serde::Serialize;

use crate::world::World;
use crate::world::geom2::{self, Footprint};

/// Default bearing sampling: 0.5 degree.
pub const DEFAULT_BEARING_STEP_RAD: f32 = 0.5 * std::f32::consts::PI / 180.0;
/// Default agreement tolerance: 10 degrees.
pub const DEFAULT_TOLERANCE_RAD: f32 = 10.0 * std::f32::consts::PI / 180.0;

/// Sphere tracing stops when the clearance left is below this.
const CONTACT_TOLERANCE_M: f32 = 1e-4;
/// Smallest step near a floor edge.
const FLOOR_STEP_M: f32 = 1e-3;
/// Free distances this close to the best count as tied.
const TIE_M: f32 = 1e-3;
/// Safety bound on tracing steps per ray.
const MAX_STEPS: usize = 200_000;

/// One most-open direction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OpenDirection {
    /// Robot frame, left positive.
    pub bearing_rad: f32,
    pub free_distance_m: f32,
}

/// Free-distance queries on one world (the blocking footprints are collected once).
#[derive(Clone, Debug)]
pub struct FreeSpaceProbe<'w> {
    world: &'w World,
    footprints: Vec<Footprint>,
}

impl<'w> FreeSpaceProbe<'w> {
    pub fn new(world: &'w World) -> Self {
        Self {
            world,
            footprints: world.blocking_footprints(),
        }
    }

    /// Smallest signed distance from `p` to a blocking footprint (`+inf` without any).
    pub fn clearance_m(&self, p: Vec2) -> f32 {
        self.footprints
            .iter()
            .map(|f| f.signed_distance(p))
            .fold(f32::INFINITY, f32::min)
    }

    fn floor_edge_distance_m(&self, p: Vec2) -> f32 {
        self.world
            .floors
            .iter()
            .map(|f| geom2::distance_to_boundary(p, &f.polygon))
            .fold(f32::INFINITY, f32::min)
    }

    /// How far a disc of `body_radius_m` centred at `origin` can move along
    /// the unit vector `direction` (world frame) before touching a blocking
    /// footprint or its centre leaving every floor, at most `max_range_m`;
    /// 0 when it already touches or is off the floor, or for invalid input.
    pub fn free_distance_m(&self, origin: Vec2, direction: Vec2, body_radius_m: f32, max_range_m: f32) -> f32 {
        let dir = direction.normalize_or_zero();
        let valid = origin.is_finite()
            && dir != Vec2::ZERO
            && body_radius_m.is_finite()
            && body_radius_m >= 0.0
            && max_range_m.is_finite()
            && max_range_m > 0.0;
        if !valid {
            return 0.0;
        }
        let mut t = 0.0f32;
        let mut last_on_floor = 0.0f32;
        for _ in 0..MAX_STEPS {
            let p = origin + dir * t;
            if !self.world.on_floor(p) {
                if t == 0.0 {
                    return 0.0;
                }
                // The edge lies in (last_on_floor, t]: bisect it.
                let (mut lo, mut hi) = (last_on_floor, t);
                for _ in 0..12 {
                    let mid = 0.5 * (lo + hi);
                    if self.world.on_floor(origin + dir * mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                return lo;
            }
            last_on_floor = t;
            let clearance = self.clearance_m(p) - body_radius_m;
            if clearance <= CONTACT_TOLERANCE_M {
                return if clearance < 0.0 && t == 0.0 { 0.0 } else { t };
            }
            if t >= max_range_m {
                return max_range_m;
            }
            let step = clearance.min(self.floor_edge_distance_m(p).max(FLOOR_STEP_M));
            t = (t + step).min(max_range_m);
        }
        t
    }

    /// `(bearing, free distance)` for every sampled bearing (see the module
    /// docs), from right to left; empty for invalid input.
    pub fn bearing_profile(
        &self,
        pose: Pose2,
        camera: &CameraModel,
        body_radius_m: f32,
        max_range_m: f32,
        step_rad: f32,
    ) -> Vec<(f32, f32)> {
        let Some(heading) = camera_heading_rad(camera) else {
            return Vec::new();
        };
        let half_fov = 0.5 * camera.intrinsics.hfov_rad();
        if !(step_rad.is_finite() && step_rad > 0.0 && half_fov.is_finite() && half_fov >= 0.0)
            || !(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.yaw_rad.is_finite())
        {
            return Vec::new();
        }
        let n = (half_fov / step_rad + 1e-4).floor() as i64;
        let origin = Vec2::new(pose.x_m as f32, pose.y_m as f32);
        (-n..=n)
            .map(|k| {
                let bearing = heading + k as f32 * step_rad;
                let world_yaw = pose.yaw_rad + f64::from(bearing);
                let dir = Vec2::new(world_yaw.cos() as f32, world_yaw.sin() as f32);
                (bearing, self.free_distance_m(origin, dir, body_radius_m, max_range_m))
            })
            .collect()
    }

    /// The most open sampled bearing (see the module docs); `None` for
    /// invalid input or when no sampled bearing has any free distance.
    pub fn most_open_bearing(
        &self,
        pose: Pose2,
        camera: &CameraModel,
        body_radius_m: f32,
        max_range_m: f32,
        step_rad: f32,
    ) -> Option<OpenDirection> {
        let profile = self.bearing_profile(pose, camera, body_radius_m, max_range_m, step_rad);
        best_of_profile(&profile)
    }
}

/// The pick rule on a profile: largest free distance, ties within 1 mm to
/// the smallest `|bearing|`, then to the larger (left) bearing.
pub fn best_of_profile(profile: &[(f32, f32)]) -> Option<OpenDirection> {
    let best = profile.iter().map(|p| p.1).fold(0.0f32, f32::max);
    if best <= 0.0 {
        return None;
    }
    profile
        .iter()
        .filter(|p| p.1 >= best - TIE_M)
        .min_by(|a, b| a.0.abs().total_cmp(&b.0.abs()).then(b.0.total_cmp(&a.0)))
        .map(|&(bearing_rad, free_distance_m)| OpenDirection {
            bearing_rad,
            free_distance_m,
        })
}

/// Heading of the camera's optical axis projected on the floor, in the robot
/// frame (left positive); `None` for a camera looking straight up or down.
pub fn camera_heading_rad(camera: &CameraModel) -> Option<f32> {
    let forward = camera.robot_from_camera.transform_vector3(Vec3::Z);
    let planar = Vec2::new(forward.x, forward.y);
    (planar.length() > 1e-6).then(|| planar.y.atan2(planar.x))
}

/// The most open bearing across the camera's field of view from `pose`,
/// sampled every 0.5 degree: `(bearing in the robot frame, left positive;
/// free distance in metres)`. See the module docs for the definitions;
/// `None` for invalid input or when the robot cannot move along any sampled
/// bearing.
pub fn most_open_bearing(
    world: &World,
    pose: Pose2,
    camera: &CameraModel,
    body_radius_m: f32,
    max_range_m: f32,
) -> Option<(f32, f32)> {
    FreeSpaceProbe::new(world)
        .most_open_bearing(pose, camera, body_radius_m, max_range_m, DEFAULT_BEARING_STEP_RAD)
        .map(|d| (d.bearing_rad, d.free_distance_m))
}

/// `|wrap(a - b)|` in `[0, pi]`.
pub fn angular_error_rad(a_rad: f32, b_rad: f32) -> f32 {
    wrap_angle(f64::from(a_rad) - f64::from(b_rad)).abs() as f32
}

/// Agreement of planner bearings with the ground truth over many frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DirectionAgreement {
    pub frames: usize,
    /// Frames with both bearings: the ones the statistics use.
    pub scored_frames: usize,
    pub frames_without_planner: usize,
    pub frames_without_truth: usize,
    pub tolerance_deg: f64,
    /// Share of scored frames with an error `<=` the tolerance.
    pub within_tolerance: Option<f64>,
    pub within_5_deg: Option<f64>,
    pub within_10_deg: Option<f64>,
    pub within_20_deg: Option<f64>,
    pub mean_abs_error_deg: Option<f64>,
    /// Middle value (mean of the two middle ones for an even count).
    pub median_abs_error_deg: Option<f64>,
    pub max_abs_error_deg: Option<f64>,
}

/// Collects per-frame bearing pairs.
#[derive(Clone, Debug)]
pub struct DirectionAgreementAccumulator {
    tolerance_rad: f32,
    errors_deg: Vec<f64>,
    frames: usize,
    without_planner: usize,
    without_truth: usize,
}

impl Default for DirectionAgreementAccumulator {
    fn default() -> Self {
        Self::new(DEFAULT_TOLERANCE_RAD)
    }
}

impl DirectionAgreementAccumulator {
    /// A negative or non-finite tolerance is taken as 0.
    pub fn new(tolerance_rad: f32) -> Self {
        Self {
            tolerance_rad: if tolerance_rad.is_finite() {
                tolerance_rad.max(0.0)
            } else {
                0.0
            },
            errors_deg: Vec::new(),
            frames: 0,
            without_planner: 0,
            without_truth: 0,
        }
    }

    /// One frame; a missing or non-finite bearing leaves the frame unscored
    /// (counted as such).
    pub fn add(&mut self, planner_bearing_rad: Option<f32>, truth_bearing_rad: Option<f32>) {
        self.frames += 1;
        let planner = planner_bearing_rad.filter(|b| b.is_finite());
        let truth = truth_bearing_rad.filter(|b| b.is_finite());
        match (planner, truth) {
            (Some(p), Some(t)) => self.errors_deg.push(f64::from(angular_error_rad(p, t)).to_degrees()),
            (p, t) => {
                self.without_planner += usize::from(p.is_none());
                self.without_truth += usize::from(t.is_none());
            }
        }
    }

    pub fn report(&self) -> DirectionAgreement {
        let n = self.errors_deg.len();
        let share = |tol_deg: f64| {
            (n > 0).then(|| self.errors_deg.iter().filter(|e| **e <= tol_deg + 1e-9).count() as f64 / n as f64)
        };
        let mut sorted = self.errors_deg.clone();
        sorted.sort_by(f64::total_cmp);
        let median = match n {
            0 => None,
            _ if n % 2 == 1 => Some(sorted[n / 2]),
            _ => Some(0.5 * (sorted[n / 2 - 1] + sorted[n / 2])),
        };
        let tolerance_deg = f64::from(self.tolerance_rad).to_degrees();
        DirectionAgreement {
            frames: self.frames,
            scored_frames: n,
            frames_without_planner: self.without_planner,
            frames_without_truth: self.without_truth,
            tolerance_deg,
            within_tolerance: share(tolerance_deg),
            within_5_deg: share(5.0),
            within_10_deg: share(10.0),
            within_20_deg: share(20.0),
            mean_abs_error_deg: (n > 0).then(|| self.errors_deg.iter().sum::<f64>() / n as f64),
            median_abs_error_deg: median,
            max_abs_error_deg: sorted.last().copied(),
        }
    }
}

/// Agreement over `(planner, truth)` bearing pairs in radians.
pub fn direction_agreement(pairs: &[(f32, f32)], tolerance_rad: f32) -> DirectionAgreement {
    let mut acc = DirectionAgreementAccumulator::new(tolerance_rad);
    for &(p, t) in pairs {
        acc.add(Some(p), Some(t));
    }
    acc.report()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angular_error_wraps() {
        assert!((angular_error_rad(3.1, -3.1) - (std::f32::consts::TAU - 6.2)).abs() < 1e-5);
        assert_eq!(angular_error_rad(0.5, 0.5), 0.0);
    }

    #[test]
    fn agreement_statistics() {
        let d = |deg: f32| deg.to_radians();
        let pairs = [
            (d(0.0), d(3.0)),
            (d(10.0), d(2.0)),
            (d(-20.0), d(0.0)),
            (d(179.0), d(-179.0)),
        ];
        // Errors: 3, 8, 20, 2 degrees.
        let r = direction_agreement(&pairs, DEFAULT_TOLERANCE_RAD);
        assert_eq!(r.scored_frames, 4);
        assert_eq!(r.within_5_deg, Some(0.5));
        assert_eq!(r.within_10_deg, Some(0.75));
        assert_eq!(r.within_tolerance, Some(0.75));
        assert_eq!(r.within_20_deg, Some(1.0));
        assert!((r.mean_abs_error_deg.expect("frames") - 8.25).abs() < 1e-3);
        assert!((r.median_abs_error_deg.expect("frames") - 5.5).abs() < 1e-3);
        let mut acc = DirectionAgreementAccumulator::default();
        acc.add(None, Some(0.0));
        acc.add(Some(0.0), Some(f32::NAN));
        let r = acc.report();
        assert_eq!(
            (
                r.frames,
                r.scored_frames,
                r.frames_without_planner,
                r.frames_without_truth
            ),
            (2, 0, 1, 1)
        );
        assert_eq!(r.mean_abs_error_deg, None);
    }

    #[test]
    fn tie_break_prefers_straight_then_left() {
        let p = [(-0.2, 5.0), (-0.1, 5.0), (0.1, 5.0), (0.3, 4.0)];
        assert_eq!(best_of_profile(&p).map(|d| d.bearing_rad), Some(0.1));
        let p = [(-0.2, 3.0), (0.3, 4.0)];
        assert_eq!(best_of_profile(&p).map(|d| d.bearing_rad), Some(0.3));
        assert_eq!(best_of_profile(&[(0.0, 0.0)]), None);
    }
}
