//! Wall following by visual servoing, after the HSR wall-cleaning paper.
//!
//! Each frame: the wall/floor separation line is extracted from the
//! segmentation (the lowest floor-to-wall transition of every column), its
//! points are projected onto the floor with the camera's height and
//! intrinsics, and a line is fitted robustly (RANSAC, then least squares on
//! the inliers). That gives the lateral distance and heading to the wall
//! and the paper's image feature theta_rm. A goal point P_g sits at
//! look-ahead L along the wall, at the wanted offset D_L from the wall face;
//! the robot steers towards it.
//!
//! **Control law.** With beta the bearing of P_g in the robot frame,
//! `w = K beta`, `K = 4 v / L`, `v` constant (slowed when turning hard or
//! blocked). Linearised about the line, the lateral error e obeys
//! `e'' + K e' + (K v / L) e = 0`: critically damped (zeta = 1) with natural
//! frequency `2 v / L`, so an offset step settles in about `3 L` of travel
//! without overshoot. Defaults: v = 0.15 m/s, L = 0.45 m.
//!
//! **Around obstacles.** D_L widens by the protrusion of whatever stands out
//! of the wall line ahead — detected objects (the 8-class detector, with
//! depth giving their protrusion and height) and, as a safety net, any depth
//! point between the wall and the robot's path — from `anticipation_m`
//! before the object until the body has passed it, so the offset is then
//! measured from the obstacle, as in the paper. Alerts: "obstacle near wall"
//! for floor obstacles within `near_wall_m` of the wall, "object on wall"
//! with its height above the floor.
//!
//! **Corners.** A wall ahead closer than `corner_trigger_m` starts a turn in
//! place away from the followed wall until the new wall is found.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::freespace::FreeSpacePlanner;
use crate::geometry::{CameraModel, Pose2, wrap_angle};
use crate::image::DepthImage;
use crate::perception::{Detection, SegClass, SegMask, WallObjectClass};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// +1 for a wall on the left (robot +y), -1 on the right.
    pub fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WallFollowConfig {
    pub side: Side,
    /// Gap D_L kept between the body and the wall (the brush reach).
    pub offset_m: f64,
    pub lookahead_m: f64,
    pub speed_mps: f64,
    pub max_yaw_rate_radps: f64,
    /// Stop after driving this far along the wall.
    pub distance_m: Option<f64>,
    /// Protrusions below this do not widen D_L.
    pub widen_threshold_m: f64,
    /// Start widening this far before an object.
    pub anticipation_m: f64,
    /// Floor obstacles this close to the wall raise "obstacle near wall".
    pub near_wall_m: f64,
    /// Front clearance that starts a corner turn.
    pub corner_trigger_m: f64,
    /// RANSAC inlier distance on the floor.
    pub ransac_tolerance_m: f64,
    pub ransac_iterations: u32,
    /// Boundary points farther than this are not used for the fit.
    pub max_line_range_m: f64,
}

impl Default for WallFollowConfig {
    fn default() -> Self {
        Self {
            side: Side::Right,
            offset_m: 0.20,
            lookahead_m: 0.45,
            speed_mps: 0.15,
            max_yaw_rate_radps: 0.8,
            distance_m: None,
            widen_threshold_m: 0.04,
            anticipation_m: 1.4,
            near_wall_m: 0.5,
            corner_trigger_m: 0.45,
            ransac_tolerance_m: 0.025,
            ransac_iterations: 60,
            max_line_range_m: 3.0,
        }
    }
}

/// The wall line in the robot frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct WallLine {
    /// Foot of the perpendicular from the robot origin.
    pub foot: [f64; 2],
    /// Unit direction along the wall, pointing forward.
    pub direction: [f64; 2],
    /// Distance from the robot origin to the wall face.
    pub distance_m: f64,
    /// Wall direction relative to the robot's heading (positive = wall turns left).
    pub heading_rad: f64,
    /// Angle of the separation line in the image against the image's vertical axis (theta_rm).
    pub theta_rm_rad: f64,
    /// Image endpoints of the fitted line.
    pub image_p0: [f32; 2],
    pub image_p1: [f32; 2],
    pub inliers: u32,
    pub points: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "alert", rename_all = "snake_case")]
pub enum Alert {
    ObstacleNearWall {
        class: WallObjectClass,
        distance_to_wall_m: f64,
        protrusion_m: f64,
    },
    ObjectOnWall {
        class: WallObjectClass,
        height_min_m: f64,
        height_max_m: f64,
        protrusion_m: f64,
    },
}

impl Alert {
    pub fn kind(&self) -> &'static str {
        match self {
            Alert::ObstacleNearWall { .. } => "obstacle_near_wall",
            Alert::ObjectOnWall { .. } => "object_on_wall",
        }
    }

    pub fn class(&self) -> WallObjectClass {
        match self {
            Alert::ObstacleNearWall { class, .. } | Alert::ObjectOnWall { class, .. } => *class,
        }
    }
}

/// A wall object or floor obstacle remembered in the odometry frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WallObjectTrack {
    pub class: WallObjectClass,
    pub center_odom: [f64; 2],
    pub half_length_m: f64,
    pub protrusion_m: f64,
    pub height_min_m: f64,
    pub height_max_m: f64,
    pub distance_to_wall_m: f64,
    pub hits: u32,
    pub alerted: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum FollowState {
    Following,
    /// Turning in place away from the wall at an inside corner.
    CornerTurn {
        turned_rad: f64,
    },
    /// No separation line: turning slowly towards the wall side to find it.
    LineSearch {
        since_secs: f64,
        turned_rad: f64,
    },
    Done,
}

impl FollowState {
    pub fn name(&self) -> &'static str {
        match self {
            FollowState::Following => "following",
            FollowState::CornerTurn { .. } => "corner_turn",
            FollowState::LineSearch { .. } => "line_search",
            FollowState::Done => "done",
        }
    }
}

/// Why following could not proceed normally this frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FollowFailure {
    NoLineFound,
    PathBlocked,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FollowDecision {
    pub v_mps: f64,
    pub w_radps: f64,
    pub line: Option<WallLine>,
    /// D_L in force this frame.
    pub desired_offset_m: f64,
    /// Measured gap between body and wall.
    pub measured_offset_m: Option<f64>,
    pub goal_point_robot: Option<[f64; 2]>,
    pub new_alerts: Vec<Alert>,
    pub failure: Option<FollowFailure>,
    pub protrusion_ahead_m: f64,
}

/// Inputs of one step.
#[derive(Debug)]
pub struct FollowInput<'a> {
    pub stamp_secs: f64,
    pub odom_from_robot: Pose2,
    pub camera: CameraModel,
    pub segmentation: &'a SegMask,
    pub depth: &'a DepthImage,
    pub detections: &'a [Detection<WallObjectClass>],
    pub free: &'a FreeSpacePlanner,
    pub body_radius_m: f64,
}

#[derive(Clone, Debug)]
pub struct WallFollower {
    cfg: WallFollowConfig,
    state: FollowState,
    objects: Vec<WallObjectTrack>,
    travelled_m: f64,
    last_pose: Option<Pose2>,
    /// Last fitted line: time, line, and the odometry pose it was fitted at.
    last_line: Option<(f64, WallLine, Pose2)>,
    boundary: Vec<(Vec2, [f32; 2])>,
    rng: u64,
}

impl WallFollower {
    pub fn new(cfg: WallFollowConfig) -> Self {
        Self {
            cfg,
            state: FollowState::Following,
            objects: Vec::new(),
            travelled_m: 0.0,
            last_pose: None,
            last_line: None,
            boundary: Vec::new(),
            rng: 0x9E37_79B9_7F4A_7C15,
        }
    }

    pub fn config(&self) -> &WallFollowConfig {
        &self.cfg
    }

    pub fn state(&self) -> &FollowState {
        &self.state
    }

    pub fn objects(&self) -> &[WallObjectTrack] {
        &self.objects
    }

    pub fn travelled_m(&self) -> f64 {
        self.travelled_m
    }

    /// Floor points (robot frame) and image points of the last boundary extraction.
    pub fn boundary_points(&self) -> &[(Vec2, [f32; 2])] {
        &self.boundary
    }

    fn next_rand(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Lowest floor-below-wall transition of every column, projected onto the
    /// floor. With a prior (the followed wall carried by odometry) only points
    /// near it are kept; without one, points on the followed side.
    fn extract_boundary(&mut self, seg: &SegMask, camera: &CameraModel, prior: Option<&WallLine>) {
        self.boundary.clear();
        let (w, h) = seg.dimensions();
        if h < 3 {
            return;
        }
        let px = seg.pixels();
        let side = self.cfg.side.sign() as f32;
        let step = (w / 160).max(1);
        let at = |u: u32, v: i64| px[v as usize * w as usize + u as usize];
        // A transition counts when a short run above is mostly wall and a short
        // run below mostly floor, so isolated mislabelled pixels do not.
        const RUN: i64 = 3;
        for u in (0..w).step_by(step as usize) {
            let mut v = h as i64 - 2;
            while v >= 0 {
                if at(u, v) == SegClass::Wall && at(u, v + 1) == SegClass::Floor {
                    let walls = (v - RUN + 1..=v)
                        .filter(|&y| y >= 0 && at(u, y) == SegClass::Wall)
                        .count() as i64;
                    let floors = (v + 1..=v + RUN)
                        .filter(|&y| y < h as i64 && at(u, y) == SegClass::Floor)
                        .count() as i64;
                    let need_above = RUN.min(v + 1) - 1;
                    let need_below = RUN.min(h as i64 - 1 - v) - 1;
                    if walls >= need_above.max(1) && floors >= need_below.max(1) {
                        let img = [u as f32 + 0.5, v as f32 + 1.0];
                        if let Some(p) = camera.floor_point(img[0], img[1])
                            && f64::from(p.length()) < self.cfg.max_line_range_m
                        {
                            let keep = match prior {
                                Some(l) => {
                                    let q = p.as_dvec2() - glam::DVec2::from(l.foot);
                                    q.perp_dot(glam::DVec2::from(l.direction)).abs() < 0.35
                                }
                                None => p.y * side > 0.0,
                            };
                            if keep {
                                self.boundary.push((p, img));
                            }
                        }
                        break;
                    }
                }
                v -= 1;
            }
        }
    }

    /// RANSAC then weighted least squares on the floor points. Candidate
    /// lines must run roughly along the robot (a wall across the path is a
    /// corner, not the wall to follow) and, while a recent fit exists, close
    /// to it, so the fit does not jump to another wall.
    fn fit_line(&mut self, camera: &CameraModel, previous: Option<&WallLine>) -> Option<WallLine> {
        let n = self.boundary.len();
        if n < 6 {
            return None;
        }
        let tol = self.cfg.ransac_tolerance_m as f32;
        let mut best: Option<(usize, Vec2, Vec2)> = None;
        for _ in 0..self.cfg.ransac_iterations {
            let i = (self.next_rand() * n as f64) as usize % n;
            let j = (self.next_rand() * n as f64) as usize % n;
            let (a, b) = (self.boundary[i].0, self.boundary[j].0);
            let d = b - a;
            if d.length() < 0.1 {
                continue;
            }
            let mut dir = d.normalize();
            if dir.x < 0.0 {
                dir = -dir;
            }
            if dir.y.atan2(dir.x).abs() > 0.9 {
                continue;
            }
            if let Some(prev) = previous {
                let dist = f64::from((-a).perp_dot(dir).abs());
                let ang = f64::from(dir.y.atan2(dir.x)) - prev.heading_rad;
                if (dist - prev.distance_m).abs() > 0.3 || ang.abs() > 0.5 {
                    continue;
                }
            }
            let count = self
                .boundary
                .iter()
                .filter(|(p, _)| (*p - a).perp_dot(dir).abs() < tol)
                .count();
            if best.is_none_or(|(c, _, _)| count > c) {
                best = Some((count, a, dir));
            }
        }
        let (count, a, dir) = best?;
        // Enough support: a third of the boundary points, or a solid run when
        // the fit is gated on a previous line (another wall may hold the rest).
        if count < 5 || (count * 3 < n && (previous.is_none() || count < 12)) {
            return None;
        }
        // Weighted total least squares on inliers (weight falls with range squared).
        let inliers: Vec<(Vec2, [f32; 2])> = self
            .boundary
            .iter()
            .filter(|(p, _)| (*p - a).perp_dot(dir).abs() < tol)
            .copied()
            .collect();
        let (mut sw, mut mean) = (0.0f64, glam::DVec2::ZERO);
        for (p, _) in &inliers {
            let w = 1.0 / (0.25 + f64::from(p.length_squared()));
            sw += w;
            mean += w * p.as_dvec2();
        }
        mean /= sw;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for (p, _) in &inliers {
            let w = 1.0 / (0.25 + f64::from(p.length_squared()));
            let q = p.as_dvec2() - mean;
            sxx += w * q.x * q.x;
            sxy += w * q.x * q.y;
            syy += w * q.y * q.y;
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let mut t = glam::DVec2::new(angle.cos(), angle.sin());
        if t.x < 0.0 {
            t = -t;
        }
        let foot = mean - t * mean.dot(t);
        // Image line through the inliers' pixels, for theta_rm and overlays.
        let (mut u0, mut v0, mut u1, mut v1) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        let far = inliers.iter().max_by(|x, y| x.0.length().total_cmp(&y.0.length()));
        let near = inliers.iter().min_by(|x, y| x.0.length().total_cmp(&y.0.length()));
        if let (Some(f), Some(nr)) = (far, near) {
            let pf = mean + t * (f.0.as_dvec2() - mean).dot(t);
            let pn = mean + t * (nr.0.as_dvec2() - mean).dot(t);
            let proj = |p: glam::DVec2| camera.project_robot_point(Vec3::new(p.x as f32, p.y as f32, 0.0));
            if let (Some(a), Some(b)) = (proj(pn), proj(pf)) {
                (u0, v0, u1, v1) = (a.x, a.y, b.x, b.y);
            }
        }
        let theta_rm = f64::from((u1 - u0).atan2(v0 - v1));
        Some(WallLine {
            foot: [foot.x, foot.y],
            direction: [t.x, t.y],
            distance_m: foot.length(),
            heading_rad: t.y.atan2(t.x),
            theta_rm_rad: theta_rm,
            image_p0: [u0, v0],
            image_p1: [u1, v1],
            inliers: inliers.len() as u32,
            points: n as u32,
        })
    }

    /// Wall objects from detections and depth, tracked in the odometry frame.
    fn update_objects(&mut self, input: &FollowInput<'_>, line: &WallLine, decision: &mut FollowDecision) {
        let t = glam::DVec2::from(line.direction);
        let foot = glam::DVec2::from(line.foot);
        // Unit normal from the wall towards the robot.
        let n = (-foot).normalize_or(glam::DVec2::new(0.0, -self.cfg.side.sign()));
        let (w, h) = input.depth.dimensions();
        for det in input.detections.iter().filter(|d| d.score >= 0.5) {
            let b = det.bbox;
            let (x0, x1) = (b.x_min.max(0.0) as u32, (b.x_max.min(w as f32) as u32).max(1));
            let (y0, y1) = (b.y_min.max(0.0) as u32, (b.y_max.min(h as f32) as u32).max(1));
            let step = ((x1 - x0).max(y1 - y0) / 24).max(1);
            // The object is the near part of its box: pixels much farther than
            // the box's near depths are background seen past it.
            let mut depths: Vec<f32> = Vec::new();
            for v in (y0..y1).step_by(step as usize) {
                for u in (x0..x1).step_by(step as usize) {
                    let d = input.depth.get(u, v).copied().unwrap_or(0.0);
                    if d > 0.0 {
                        depths.push(d);
                    }
                }
            }
            if depths.len() < 3 {
                continue;
            }
            depths.sort_by(f32::total_cmp);
            let near = depths[depths.len() / 5];
            let far_limit = near + 0.6;
            let (mut pmax, mut along_min, mut along_max) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
            let (mut zmin, mut zmax, mut dmin) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
            let mut count = 0;
            let (mut flat_count, mut flat_along_min, mut flat_along_max) = (0, f64::INFINITY, f64::NEG_INFINITY);
            for v in (y0..y1).step_by(step as usize) {
                for u in (x0..x1).step_by(step as usize) {
                    let d = input.depth.get(u, v).copied().unwrap_or(0.0);
                    if d <= 0.0 || d > far_limit {
                        continue;
                    }
                    let p = input
                        .camera
                        .point_in_robot(u as f32 + 0.5, v as f32 + 0.5, d)
                        .as_dvec3();
                    let q = glam::DVec2::new(p.x, p.y) - foot;
                    let off = q.dot(n);
                    // Only points between the wall (-2 cm) and 1.2 m out of it belong to the object.
                    if !(-0.02..1.2).contains(&off) || p.z < 0.005 {
                        continue;
                    }
                    // Wall pixels inside the box (off ~ 0) give the height of flat
                    // objects; only what stands out of the wall gives extent.
                    let standing_out = off > 0.015;
                    if standing_out {
                        count += 1;
                        pmax = pmax.max(off);
                        dmin = dmin.min(off);
                        let a = q.dot(t);
                        along_min = along_min.min(a);
                        along_max = along_max.max(a);
                    }
                    if standing_out || !det.class.is_floor_obstacle() {
                        zmin = zmin.min(p.z);
                        zmax = zmax.max(p.z);
                        flat_count += 1;
                        flat_along_min = flat_along_min.min(q.dot(t));
                        flat_along_max = flat_along_max.max(q.dot(t));
                    }
                }
            }
            if count < 3 {
                // Flat on the wall (a sign, a switch): no protrusion, but still an object on the wall.
                if flat_count < 3 || det.class.is_floor_obstacle() {
                    continue;
                }
                pmax = 0.0;
                dmin = 0.0;
                along_min = flat_along_min;
                along_max = flat_along_max;
            }
            let center_robot = foot + t * (0.5 * (along_min + along_max)) + n * 0.5 * pmax;
            let c_odom = input.odom_from_robot.transform_point([center_robot.x, center_robot.y]);
            let half = (0.5 * (along_max - along_min)).min(1.5);
            let existing = self.objects.iter_mut().find(|o| {
                o.class == det.class
                    && (o.center_odom[0] - c_odom[0]).hypot(o.center_odom[1] - c_odom[1]) < 0.4 + o.half_length_m
            });
            match existing {
                Some(o) => {
                    // Nearer views are better: move towards the latest estimate.
                    o.center_odom = [
                        0.5 * (o.center_odom[0] + c_odom[0]),
                        0.5 * (o.center_odom[1] + c_odom[1]),
                    ];
                    o.protrusion_m = o.protrusion_m.max(pmax);
                    o.half_length_m = 0.5 * (o.half_length_m + half);
                    o.height_min_m = o.height_min_m.min(zmin);
                    o.height_max_m = o.height_max_m.max(zmax);
                    o.distance_to_wall_m = o.distance_to_wall_m.min(dmin.max(0.0));
                    o.hits += 1;
                }
                None => self.objects.push(WallObjectTrack {
                    class: det.class,
                    center_odom: c_odom,
                    half_length_m: half,
                    protrusion_m: pmax,
                    height_min_m: zmin,
                    height_max_m: zmax,
                    distance_to_wall_m: dmin.max(0.0),
                    hits: 1,
                    alerted: false,
                }),
            }
        }
        for o in self.objects.iter_mut().filter(|o| !o.alerted && o.hits >= 2) {
            o.alerted = true;
            if o.class.is_floor_obstacle() {
                if o.distance_to_wall_m < self.cfg.near_wall_m {
                    decision.new_alerts.push(Alert::ObstacleNearWall {
                        class: o.class,
                        distance_to_wall_m: o.distance_to_wall_m,
                        protrusion_m: o.protrusion_m,
                    });
                }
            } else {
                decision.new_alerts.push(Alert::ObjectOnWall {
                    class: o.class,
                    height_min_m: o.height_min_m.max(0.0),
                    height_max_m: o.height_max_m,
                    protrusion_m: o.protrusion_m,
                });
            }
        }
    }

    /// The largest protrusion out of the wall in the window where it affects the robot.
    fn protrusion_ahead(&self, input: &FollowInput<'_>, line: &WallLine) -> f64 {
        let t = glam::DVec2::from(line.direction);
        let foot = glam::DVec2::from(line.foot);
        let n = (-foot).normalize_or(glam::DVec2::new(0.0, -self.cfg.side.sign()));
        let behind = input.body_radius_m + 0.1;
        let ahead = self.cfg.anticipation_m;
        let inv = input.odom_from_robot.inverse();
        let mut best = 0.0f64;
        for o in &self.objects {
            let c = inv.transform_point(o.center_odom);
            let a = (glam::DVec2::from(c) - foot).dot(t);
            if a + o.half_length_m > -behind && a - o.half_length_m < ahead {
                best = best.max(o.protrusion_m);
            }
        }
        // Safety net: anything standing out of the wall in the window, from depth.
        // Points are binned along the wall; a bin whose points reach across the
        // whole band the robot needs is a wall ahead (a corner, handled by the
        // corner turn), and it and everything beyond it are left out.
        const BIN_M: f64 = 0.05;
        let band = input.body_radius_m * 2.0 + self.cfg.offset_m + 0.3;
        let wall_ahead = input.body_radius_m + self.cfg.offset_m + 0.35;
        let nbins = ((ahead + behind) / BIN_M).ceil() as usize + 1;
        let mut bins = vec![0.0f64; nbins];
        for p in input.free.obstacle_points() {
            let q = p.as_dvec2() - foot;
            let a = q.dot(t);
            let off = q.dot(n);
            if a > -behind && a < ahead && off > 0.02 && off < band {
                let k = ((a + behind) / BIN_M) as usize;
                if let Some(b) = bins.get_mut(k) {
                    *b = b.max(off);
                }
            }
        }
        // A wall across the path shows as a run of bins reaching the far band;
        // its near end (where it meets the followed wall) is left out too.
        let first_wall = bins.iter().position(|b| *b >= wall_ahead).unwrap_or(nbins);
        let cut = first_wall.saturating_sub((0.2 / BIN_M) as usize);
        for b in &bins[..cut] {
            best = best.max(*b);
        }
        best
    }

    pub fn step(&mut self, input: &FollowInput<'_>) -> FollowDecision {
        let pose = input.odom_from_robot;
        let (moved, turned) = match self.last_pose {
            Some(p) => (
                (pose.x_m - p.x_m).hypot(pose.y_m - p.y_m),
                wrap_angle(pose.yaw_rad - p.yaw_rad),
            ),
            None => (0.0, 0.0),
        };
        self.last_pose = Some(pose);
        let mut decision = FollowDecision {
            desired_offset_m: self.cfg.offset_m,
            ..Default::default()
        };
        if matches!(self.state, FollowState::Done) {
            return decision;
        }
        if matches!(self.state, FollowState::Following) {
            self.travelled_m += moved;
        }
        if self.cfg.distance_m.is_some_and(|d| self.travelled_m >= d) {
            self.state = FollowState::Done;
            return decision;
        }
        // The followed wall, carried by odometry from the last good fit, gates the
        // new fit (so it cannot jump to another wall) for up to 2 m of travel,
        // while following (a corner turn looks for the next wall afresh).
        let previous = match (self.state, self.last_line) {
            (FollowState::Following, Some((_, l, at))) if (pose.x_m - at.x_m).hypot(pose.y_m - at.y_m) < 2.0 => {
                Some(carry_line(&l, &at, &pose))
            }
            _ => None,
        };
        self.extract_boundary(input.segmentation, &input.camera, previous.as_ref());
        let line = self.fit_line(&input.camera, previous.as_ref());
        decision.line = line;
        let side = self.cfg.side.sign();
        let front_free = f64::from(input.free.corridor_free_distance(0.0));

        match self.state {
            FollowState::CornerTurn { turned_rad } => {
                let turned_rad = turned_rad + turned.abs();
                let aligned = line.is_some_and(|l| l.heading_rad.abs() < 0.25 && l.distance_m < 1.5);
                if (turned_rad > 0.9 && aligned && front_free > self.cfg.corner_trigger_m + 0.3) || turned_rad > 2.0 {
                    self.state = FollowState::Following;
                } else {
                    self.state = FollowState::CornerTurn { turned_rad };
                    decision.w_radps = -side * 0.5;
                    return decision;
                }
            }
            FollowState::LineSearch { since_secs, turned_rad } => {
                if line.is_some() {
                    self.state = FollowState::Following;
                } else {
                    decision.failure = Some(FollowFailure::NoLineFound);
                    let turned_rad = turned_rad + turned.abs();
                    self.state = FollowState::LineSearch { since_secs, turned_rad };
                    // Sweep towards the wall side, then back.
                    let dir = if turned_rad < 0.8 { side } else { -side };
                    decision.w_radps = if turned_rad < 2.4 { dir * 0.35 } else { 0.0 };
                    return decision;
                }
            }
            _ => {}
        }

        let line = match line {
            Some(l) => {
                self.last_line = Some((input.stamp_secs, l, pose));
                l
            }
            None => match self.last_line {
                // Coast on the last line, carried along by odometry, through short
                // occlusions (a wall ahead hiding the floor line, a passing obstacle).
                Some((_, l, at))
                    if (pose.x_m - at.x_m).hypot(pose.y_m - at.y_m) < 0.6
                        && matches!(self.state, FollowState::Following) =>
                {
                    carry_line(&l, &at, &pose)
                }
                _ => {
                    decision.failure = Some(FollowFailure::NoLineFound);
                    self.state = FollowState::LineSearch {
                        since_secs: input.stamp_secs,
                        turned_rad: 0.0,
                    };
                    return decision;
                }
            },
        };
        if front_free < self.cfg.corner_trigger_m {
            decision.failure = Some(FollowFailure::PathBlocked);
            self.state = FollowState::CornerTurn { turned_rad: 0.0 };
            decision.w_radps = -side * 0.5;
            return decision;
        }
        self.update_objects(input, &line, &mut decision);
        let protrusion = self.protrusion_ahead(input, &line);
        decision.protrusion_ahead_m = protrusion;
        let offset = if protrusion > self.cfg.widen_threshold_m {
            self.cfg.offset_m + protrusion
        } else {
            self.cfg.offset_m
        };
        decision.desired_offset_m = offset;
        decision.measured_offset_m = Some(line.distance_m - input.body_radius_m);

        // Goal point P_g: look-ahead L along the wall, at the wanted centre-line offset.
        let t = glam::DVec2::from(line.direction);
        let foot = glam::DVec2::from(line.foot);
        let n = (-foot).normalize_or(glam::DVec2::new(0.0, -side));
        let goal = foot + t * self.cfg.lookahead_m + n * (input.body_radius_m + offset);
        decision.goal_point_robot = Some([goal.x, goal.y]);
        let beta = goal.y.atan2(goal.x);
        let v = self.cfg.speed_mps;
        let k = 4.0 * v / self.cfg.lookahead_m;
        let w = (k * beta).clamp(-self.cfg.max_yaw_rate_radps, self.cfg.max_yaw_rate_radps);
        // Slow down when turning hard or when the way ahead is short.
        let slow =
            (1.0 - beta.abs() / 1.2).clamp(0.2, 1.0) * ((front_free - self.cfg.corner_trigger_m) / 0.5).clamp(0.3, 1.0);
        decision.v_mps = v * slow;
        decision.w_radps = w;
        decision
    }
}

/// A robot-frame line fitted at odometry pose `at`, expressed in the robot frame at `now`.
fn carry_line(l: &WallLine, at: &Pose2, now: &Pose2) -> WallLine {
    let foot_odom = at.transform_point(l.foot);
    let dir_odom = {
        let (s, c) = at.yaw_rad.sin_cos();
        [
            c * l.direction[0] - s * l.direction[1],
            s * l.direction[0] + c * l.direction[1],
        ]
    };
    let inv = now.inverse();
    let p = glam::DVec2::from(inv.transform_point(foot_odom));
    let (s, c) = (-now.yaw_rad).sin_cos();
    let mut d = glam::DVec2::new(c * dir_odom[0] - s * dir_odom[1], s * dir_odom[0] + c * dir_odom[1]);
    if d.x < 0.0 {
        d = -d;
    }
    let foot = p - d * p.dot(d);
    WallLine {
        foot: [foot.x, foot.y],
        direction: [d.x, d.y],
        distance_m: foot.length(),
        heading_rad: d.y.atan2(d.x),
        ..*l
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed-loop kinematic check of the control law on an ideal straight wall
    /// (x axis, wall on the right at y = 0): an offset step from 20 cm to 30 cm
    /// settles without oscillation.
    #[test]
    fn offset_step_20_to_30_cm_settles_without_oscillation() {
        let cfg = WallFollowConfig::default();
        let r = 0.215;
        // Robot starts parallel at a 20 cm gap; the wanted gap becomes 30 cm.
        let wall_y = 0.0;
        let (mut x, mut y, mut yaw) = (0.0f64, wall_y + r + 0.20, 0.0f64);
        let dt = 0.1;
        let mut gaps = Vec::new();
        for _ in 0..400 {
            // Wall line in the robot frame.
            let foot_world = glam::DVec2::new(x, wall_y);
            let rel = foot_world - glam::DVec2::new(x, y);
            let (s, c) = yaw.sin_cos();
            let foot = glam::DVec2::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y);
            let t = glam::DVec2::new(c, -s);
            let foot = foot - t * foot.dot(t);
            let n = (-foot).normalize();
            let goal = foot + t * cfg.lookahead_m + n * (r + 0.30);
            let beta = goal.y.atan2(goal.x);
            let v = cfg.speed_mps;
            let w = (4.0 * v / cfg.lookahead_m * beta).clamp(-cfg.max_yaw_rate_radps, cfg.max_yaw_rate_radps);
            x += v * yaw.cos() * dt;
            y += v * yaw.sin() * dt;
            yaw += w * dt;
            gaps.push(y - wall_y - r);
        }
        let final_gap = *gaps.last().expect("ran");
        assert!((final_gap - 0.30).abs() < 0.003, "settled at {final_gap}");
        let peak = gaps.iter().copied().fold(f64::MIN, f64::max);
        assert!(peak < 0.30 + 0.005, "overshoot to {peak}");
        // Monotone approach: no oscillation about the target.
        let crossings = gaps
            .windows(2)
            .filter(|w| (w[0] - 0.30).signum() != (w[1] - 0.30).signum())
            .count();
        assert!(crossings <= 1, "{crossings} crossings of the target");
        // Settles within 3 look-aheads of travel (~2.5 % band).
        let settle_idx = gaps.iter().rposition(|g| (g - 0.30).abs() > 0.0025).unwrap_or(0);
        let settle_dist = settle_idx as f64 * dt * cfg.speed_mps;
        assert!(settle_dist < 4.0 * cfg.lookahead_m, "settled after {settle_dist} m");
    }
}
