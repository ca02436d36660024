//! Data-driven tests of the navigator's planning and control on crafted
//! inputs: analytic depth maps, noisy segmentation masks, scripted detections.

use glam::{Vec2, Vec3};
use navigator::freespace::{
    Clearing, FreeSpaceConfig, FreeSpacePlanner, Observations, ObstacleSource, SourceRule, Sources,
};
use navigator::geometry::{CameraIntrinsics, CameraModel, Pose2, robot_from_camera_pan_tilt};
use navigator::image::{DepthImage, Image};
use navigator::perception::{BoundingBox, Detection, LitterClass, SegClass, SegMask};
use navigator::slic::{Slic, SlicParams, SuperpixelStats, Superpixels};
use navigator::sweep::{SweepBehavior, SweepConfig, SweepEvent, SweepInput, SweepState};
use navigator::wallfollow::{FollowInput, Side, WallFollowConfig, WallFollower};

/// Axis-aligned box in the robot frame.
#[derive(Clone, Copy)]
struct Aabb {
    lo: Vec3,
    hi: Vec3,
}

fn ray_box(o: Vec3, d: Vec3, b: &Aabb) -> Option<f32> {
    let inv = d.recip();
    let t0 = (b.lo - o) * inv;
    let t1 = (b.hi - o) * inv;
    let tmin = t0.min(t1).max_element();
    let tmax = t0.max(t1).min_element();
    (tmax >= tmin.max(0.0) && tmin > 0.0).then_some(tmin)
}

/// Renders optical-axis depth of a floor, an optional far wall at `x = wall_x`
/// and boxes, all in the robot frame.
fn depth_of(camera: &CameraModel, wall_x: Option<f32>, boxes: &[Aabb]) -> DepthImage {
    let k = camera.intrinsics;
    let mut d = DepthImage::filled(k.width_px, k.height_px, 0.0);
    let o = Vec3::from(camera.robot_from_camera.translation);
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let ray_cam = k.ray(u as f32 + 0.5, v as f32 + 0.5);
            let dir = camera.robot_from_camera.transform_vector3(ray_cam);
            let mut t = f32::INFINITY;
            if dir.z < 0.0 {
                t = t.min(-o.z / dir.z);
            }
            if let Some(x) = wall_x
                && dir.x > 0.0
            {
                t = t.min((x - o.x) / dir.x);
            }
            for b in boxes {
                if let Some(tb) = ray_box(o, dir, b) {
                    t = t.min(tb);
                }
            }
            if t.is_finite() {
                d.pixels_mut()[(v * k.width_px + u) as usize] = t;
            }
        }
    }
    d
}

fn turtlebot_camera() -> CameraModel {
    CameraModel {
        intrinsics: CameraIntrinsics::from_hfov(160, 120, std::f32::consts::FRAC_PI_3),
        robot_from_camera: robot_from_camera_pan_tilt(Vec3::new(0.1, 0.0, 0.3), 0.0, -0.21),
    }
}

/// No points beside depth.
fn none() -> Observations {
    Observations::default()
}

/// `points` from `source`.
fn obs(source: ObstacleSource, points: &[Vec2]) -> Observations {
    let mut o = Observations::default();
    o.points_mut(source).extend_from_slice(points);
    o
}

/// The free-space settings with every source declared: depth and floor
/// edges cleared by `clearing`, detected feet held for 10 s.
fn declared(clearing: Clearing) -> FreeSpaceConfig {
    let plain = SourceRule {
        hold_secs: 0.0,
        clearing,
    };
    let held = SourceRule {
        hold_secs: 10.0,
        clearing: Clearing::Depth,
    };
    FreeSpaceConfig {
        sources: Sources {
            depth: plain,
            floor_edge: Some(plain),
            baseless_box: Some(SourceRule::default()),
            boxed_base: Some(SourceRule::default()),
            box_feet: Some(held),
            solid_feet: Some(held),
        },
        ..FreeSpaceConfig::default()
    }
}

fn plan(camera: &CameraModel, depth: &DepthImage) -> (FreeSpacePlanner, Superpixels) {
    let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.176);
    free.update(depth, camera, &Pose2::IDENTITY, 0.0);
    let mut sp = Superpixels::default();
    Slic::new(SlicParams::default())
        .segment(depth, None, &mut sp)
        .expect("slic");
    (free, sp)
}

/// A 0.6 m wide, 0.35 m tall box 1 m ahead.
const BOX_AHEAD: Aabb = Aabb {
    lo: Vec3::new(1.0, -0.3, 0.0),
    hi: Vec3::new(1.4, 0.3, 0.35),
};

#[test]
fn free_direction_avoids_a_box_ahead() {
    let cam = turtlebot_camera();
    let depth = depth_of(&cam, Some(4.0), &[BOX_AHEAD]);
    let (free, sp) = plan(&cam, &depth);
    let straight = free.corridor_free_distance(0.0);
    assert!(
        straight < 0.9,
        "corridor straight ahead should stop at the box, got {straight}"
    );
    let fd = free.choose(&sp, &cam, &|_| 1.0).expect("a direction");
    assert!(
        fd.bearing_rad.abs() > 0.25,
        "chose bearing {} into the box",
        fd.bearing_rad
    );
    assert!(
        fd.free_distance_m > 1.5,
        "chosen corridor only {} m free",
        fd.free_distance_m
    );
}

#[test]
fn the_corridor_blocker_is_the_point_that_ends_the_corridor() {
    let cam = turtlebot_camera();
    let depth = depth_of(&cam, Some(4.0), &[BOX_AHEAD]);
    let (free, _) = plan(&cam, &depth);
    let (free_m, p, source) = free.corridor_blocker(0.0).expect("the box ends the corridor");
    assert_eq!(source, ObstacleSource::Depth);
    assert_eq!(free_m, free.corridor_free_distance(0.0));
    // The free distance is the least over every obstacle point in the corridor.
    let half = 0.176 + 0.04;
    let least = free
        .obstacle_points()
        .iter()
        .filter(|q| q.x > 0.0 && q.y.abs() < half)
        .map(|q| (q.x - (half * half - q.y * q.y).sqrt()).max(0.0))
        .fold(free.config().max_range_m, f32::min);
    assert_eq!(free_m, least);
    // On the box's near face, inside the body's corridor.
    assert!((p.x - 1.0).abs() < 0.05 && p.y.abs() < 0.176 + 0.04, "{p:?}");
    // The body stops where its disc touches that point.
    assert!((free_m - (p.x - (half * half - p.y * p.y).sqrt())).abs() < 1e-5);
    // Nothing in the corridor: no blocker, the free distance is the sensing range.
    let open = depth_of(&cam, None, &[]);
    let (free, _) = plan(&cam, &open);
    assert_eq!(free.corridor_blocker(0.0), None);
    assert_eq!(free.corridor_free_distance(0.0), free.config().max_range_m);
}

#[test]
fn far_wall_seen_above_a_low_obstacle_is_not_free() {
    // A long low bench across the whole view, a wall far behind it.
    let cam = turtlebot_camera();
    let bench = Aabb {
        lo: Vec3::new(1.0, -5.0, 0.0),
        hi: Vec3::new(1.3, 5.0, 0.25),
    };
    let depth = depth_of(&cam, Some(4.5), &[bench]);
    let (free, sp) = plan(&cam, &depth);
    // The paper's rule alone picks the far wall above the bench...
    let deepest = sp.deepest().expect("superpixels");
    assert!(sp.stats[deepest as usize].mean_depth_m > 3.5);
    // ...the robot-aware choice knows every direction is blocked at the bench.
    let fd = free.choose(&sp, &cam, &|_| 1.0).expect("a direction");
    assert!(
        fd.free_distance_m < 1.0,
        "free distance {} past a bench",
        fd.free_distance_m
    );
    assert!(fd.score < 1.0);
}

#[test]
fn gap_narrower_than_the_robot_is_not_taken() {
    // Two boxes ahead leave a 0.25 m gap (the robot is 0.35 m wide); open floor to the left.
    let cam = turtlebot_camera();
    let left = Aabb {
        lo: Vec3::new(1.2, 0.125, 0.0),
        hi: Vec3::new(1.6, 0.35, 0.4),
    };
    let right = Aabb {
        lo: Vec3::new(1.2, -2.0, 0.0),
        hi: Vec3::new(1.6, -0.125, 0.4),
    };
    let depth = depth_of(&cam, Some(4.0), &[left, right]);
    let (free, sp) = plan(&cam, &depth);
    assert!(free.corridor_free_distance(0.0) < 1.3, "the gap must not look passable");
    let fd = free.choose(&sp, &cam, &|_| 1.0).expect("a direction");
    assert!(
        fd.bearing_rad > 0.25,
        "should head left of the boxes, chose {}",
        fd.bearing_rad
    );
}

/// A wall/floor mask for a camera seeing a wall parallel to the robot at
/// lateral `y = wall_y` (robot frame after rotating the robot by `yaw`),
/// with boundary jitter and random label flips.
fn wall_mask(camera: &CameraModel, wall_y: f32, yaw: f32, noise_seed: u64) -> (SegMask, DepthImage) {
    let k = camera.intrinsics;
    let mut mask = SegMask::filled(k.width_px, k.height_px, SegClass::Other);
    let mut depth = DepthImage::filled(k.width_px, k.height_px, 0.0);
    let o = Vec3::from(camera.robot_from_camera.translation);
    let mut state = noise_seed | 1;
    let mut rnd = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f32 / (1u64 << 53) as f32
    };
    // The wall plane in the robot frame: points p with n.p = c.
    let n = Vec2::new(-yaw.sin(), yaw.cos());
    let c = wall_y;
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let dir = camera
                .robot_from_camera
                .transform_vector3(k.ray(u as f32 + 0.5, v as f32 + 0.5));
            let t_floor = if dir.z < 0.0 { -o.z / dir.z } else { f32::INFINITY };
            let denom = n.dot(Vec2::new(dir.x, dir.y));
            let t_wall = if denom.abs() > 1e-6 {
                (c - n.dot(Vec2::new(o.x, o.y))) / denom
            } else {
                f32::INFINITY
            };
            let t_wall = if t_wall > 0.0 { t_wall } else { f32::INFINITY };
            let (class, t) = if t_floor < t_wall {
                (SegClass::Floor, t_floor)
            } else {
                (SegClass::Wall, t_wall)
            };
            let i = (v * k.width_px + u) as usize;
            if t.is_finite() {
                depth.pixels_mut()[i] = t;
                mask.pixels_mut()[i] = class;
            }
            // 2 % of pixels get a random label.
            if rnd() < 0.02 {
                mask.pixels_mut()[i] = if rnd() < 0.5 { SegClass::Wall } else { SegClass::Floor };
            }
        }
    }
    (mask, depth)
}

fn hsr_camera(pan: f32) -> CameraModel {
    CameraModel {
        intrinsics: CameraIntrinsics::from_fov(160, 120, 1.0123, std::f32::consts::FRAC_PI_4),
        robot_from_camera: robot_from_camera_pan_tilt(Vec3::new(0.02, 0.0, 0.97), pan, -0.45),
    }
}

#[test]
fn wall_line_fit_recovers_distance_and_heading_from_noisy_masks() {
    for (seed, (wall_y, yaw)) in [(-0.415f32, 0.0f32), (-0.6, 0.15), (-0.35, -0.2)]
        .into_iter()
        .enumerate()
    {
        let cam = hsr_camera(-0.4);
        let (mask, depth) = wall_mask(&cam, wall_y, yaw, seed as u64 + 7);
        let free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.215);
        let mut f = WallFollower::new(WallFollowConfig {
            side: Side::Right,
            ..WallFollowConfig::default()
        });
        let d = f.step(&FollowInput {
            stamp_secs: 0.0,
            odom_from_robot: Pose2::IDENTITY,
            camera: cam,
            segmentation: &mask,
            depth: &depth,
            detections: &[],
            free: &free,
            body_radius_m: 0.215,
        });
        let line = d.line.expect("line found");
        let true_distance = (wall_y * yaw.cos()).abs() as f64;
        assert!(
            (line.distance_m - true_distance).abs() < 0.015,
            "case {seed}: distance {} vs {true_distance}",
            line.distance_m
        );
        assert!(
            (line.heading_rad - yaw as f64).abs() < 0.03,
            "case {seed}: heading {} vs {yaw}",
            line.heading_rad
        );
        assert!(line.inliers as f64 > 0.6 * line.points as f64);
    }
}

#[test]
fn no_wall_in_view_is_a_typed_failure_not_a_panic() {
    let cam = hsr_camera(-0.4);
    let mask = SegMask::filled(160, 120, SegClass::Floor);
    let depth = DepthImage::filled(160, 120, 2.0);
    let free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.215);
    let mut f = WallFollower::new(WallFollowConfig::default());
    let d = f.step(&FollowInput {
        stamp_secs: 0.0,
        odom_from_robot: Pose2::IDENTITY,
        camera: cam,
        segmentation: &mask,
        depth: &depth,
        detections: &[],
        free: &free,
        body_radius_m: 0.215,
    });
    assert_eq!(d.failure, Some(navigator::wallfollow::FollowFailure::NoLineFound));
    assert_eq!(f.state().name(), "line_search");
    assert_eq!(d.v_mps, 0.0, "no forward motion without a line");
}

/// One superpixel straight ahead, 3 m deep.
fn open_ahead(camera: &CameraModel) -> Superpixels {
    let k = camera.intrinsics;
    Superpixels {
        labels: Image::filled(k.width_px, k.height_px, 0),
        stats: vec![SuperpixelStats {
            pixel_count: k.width_px * k.height_px,
            valid_depth_count: k.width_px * k.height_px,
            mean_depth_m: 3.0,
            centroid_x_px: k.cx_px,
            centroid_y_px: k.cy_px,
            x_min: 0,
            y_min: 0,
            x_max: k.width_px - 1,
            y_max: k.height_px - 1,
            mean_rgb: [0.0; 3],
        }],
    }
}

fn detection_at(camera: &CameraModel, pose: &Pose2, litter_odom: [f64; 2]) -> Option<Detection<LitterClass>> {
    let r = pose.inverse_transform_point(litter_odom);
    let px = camera.project_robot_point(Vec3::new(r[0] as f32, r[1] as f32, 0.0))?;
    let k = camera.intrinsics;
    if px.x < 0.0 || px.y < 0.0 || px.x >= k.width_px as f32 || px.y >= k.height_px as f32 {
        return None;
    }
    Some(Detection {
        bbox: BoundingBox {
            x_min: px.x - 3.0,
            y_min: px.y - 2.0,
            x_max: px.x + 3.0,
            y_max: px.y + 2.0,
        },
        class: LitterClass::Peel,
        score: 0.9,
    })
}

/// What a TurtleBot2's sweep gets in a frame without a depth map: its
/// intake spans 0.24 m x 0.26 m under the body.
fn turtlebot_sweep_input<'a>(
    stamp_secs: f64,
    odom_from_robot: Pose2,
    camera: CameraModel,
    detections: &'a [Detection<LitterClass>],
    superpixels: &'a Superpixels,
    free: &'a FreeSpacePlanner,
) -> SweepInput<'a> {
    SweepInput {
        stamp_secs,
        odom_from_robot,
        camera,
        detections,
        depth: None,
        superpixels,
        free,
        intake_min: Vec2::new(-0.1, -0.13),
        intake_max: Vec2::new(0.14, 0.13),
    }
}

#[test]
fn sweep_state_machine_follows_scripted_detections() {
    let cam = turtlebot_camera();
    let sp = open_ahead(&cam);
    let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.176);
    free.update(&DepthImage::filled(160, 120, 0.0), &cam, &Pose2::IDENTITY, 0.0);
    let mut b = SweepBehavior::new(SweepConfig::default());
    let mut pose = Pose2::IDENTITY;
    let dt = 0.1;
    let mut states = Vec::new();
    let mut events = Vec::new();
    // Phase 1: nothing to see: a full inspection turn, then exploration.
    // Phase 2 (from frame 150): litter appears 1.2 m away; the robot must target, approach and collect it.
    let mut litter: Option<[f64; 2]> = None;
    for frame in 0..400 {
        if frame == 150 {
            let a = pose.yaw_rad + 0.4;
            litter = Some([pose.x_m + 1.2 * a.cos(), pose.y_m + 1.2 * a.sin()]);
        }
        let dets: Vec<_> = litter.and_then(|l| detection_at(&cam, &pose, l)).into_iter().collect();
        let d = b.step(&turtlebot_sweep_input(frame as f64 * dt, pose, cam, &dets, &sp, &free));
        let name = b.state().name();
        if states.last() != Some(&name) {
            states.push(name);
        }
        events.extend(b.events().iter().cloned());
        if events.iter().any(|e| matches!(e, SweepEvent::LitterCollected { .. })) {
            litter = None;
        }
        // Kinematic robot following the decision exactly.
        let step = Pose2::new(d.v_mps * dt, 0.0, d.w_radps * dt);
        pose = pose.compose(&step);
    }
    assert_eq!(states[0], "inspection");
    assert!(
        states.contains(&"exploration"),
        "after a fruitless full turn the robot explores: {states:?}"
    );
    let i_t = states
        .iter()
        .position(|s| *s == "targeting")
        .expect("targets the litter");
    let i_a = states.iter().position(|s| *s == "approach").expect("approaches it");
    assert!(i_a > i_t, "targeting precedes approach: {states:?}");
    assert!(events.iter().any(|e| matches!(e, SweepEvent::LitterSeen { .. })));
    assert!(
        events.iter().any(|e| matches!(e, SweepEvent::LitterCollected { .. })),
        "drives over it: {events:?}"
    );
    assert_eq!(b.collected(), 1);
    assert!(matches!(
        b.state(),
        SweepState::Inspection { .. } | SweepState::Exploration { .. } | SweepState::Escape { .. }
    ));
}

#[test]
fn an_approach_the_safety_filter_holds_is_a_blocked_approach_with_approach_held_secs() {
    // Litter 1.2 m straight ahead on open floor. The robot approaches it,
    // but something only the safety filter heeds holds it: from the first
    // approach frame on, its forward commands move it nowhere.
    let cam = turtlebot_camera();
    let sp = open_ahead(&cam);
    let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.176);
    free.update(&DepthImage::filled(160, 120, 0.0), &cam, &Pose2::IDENTITY, 0.0);
    let litter = [1.2, 0.0];
    let dt = 0.1;
    // The first approach frame, the first blocked way (time, free metres)
    // and the state then.
    let run = |held_secs: f64| {
        let mut b = SweepBehavior::new(SweepConfig {
            approach_held_secs: held_secs,
            ..SweepConfig::default()
        });
        let mut pose = Pose2::IDENTITY;
        let mut approach_from = None;
        for frame in 0..200 {
            let stamp_secs = f64::from(frame) * dt;
            let dets: Vec<_> = detection_at(&cam, &pose, litter).into_iter().collect();
            let d = b.step(&turtlebot_sweep_input(stamp_secs, pose, cam, &dets, &sp, &free));
            if let Some(SweepEvent::PathBlocked { free_m, .. }) =
                b.events().iter().find(|e| matches!(e, SweepEvent::PathBlocked { .. }))
            {
                return (approach_from, Some((stamp_secs, *free_m)), b.state().name());
            }
            let held = matches!(b.state(), SweepState::Approach { .. });
            if held && approach_from.is_none() {
                approach_from = Some(stamp_secs);
            }
            let v_mps = if held { 0.0 } else { d.v_mps };
            pose = pose.compose(&Pose2::new(v_mps * dt, 0.0, d.w_radps * dt));
        }
        (approach_from, None, b.state().name())
    };
    assert_eq!(SweepConfig::default().approach_held_secs, 0.0, "opt-in");
    // Off: 20 s held, and still approaching.
    let (from, blocked, state) = run(0.0);
    assert!(from.is_some(), "it approaches");
    assert_eq!((blocked, state), (None, "approach"));
    // On: blocked once held for 3 s (the corridor itself is open), then a detour.
    let (from, blocked, state) = run(3.0);
    let (from_secs, (at_secs, free_m)) = (from.expect("it approaches"), blocked.expect("blocked"));
    let held_secs = at_secs - from_secs;
    assert!((3.0..3.35).contains(&held_secs), "blocked after {held_secs} s held");
    assert!(free_m > 1.0, "{free_m} m");
    assert_eq!(state, "detour");
}

#[test]
fn detected_obstacles_survive_a_depth_map_that_sees_through_them() {
    // A detector put a chair's feet 0.8 m ahead; the depth map (like a
    // monocular network missing thin legs and misjudging the floor) reads
    // 4 m everywhere, well beyond them.
    let cam = turtlebot_camera();
    let k = cam.intrinsics;
    let depth = DepthImage::filled(k.width_px, k.height_px, 4.0);
    let feet: Vec<Vec2> = (-3..=3).map(|i| Vec2::new(0.8, 0.05 * i as f32)).collect();
    let cfg = declared(Clearing::Depth);
    let run = |as_detections: bool| {
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        let source = if as_detections {
            ObstacleSource::BoxFeet
        } else {
            ObstacleSource::FloorEdge
        };
        free.update_with(&depth, &cam, &Pose2::IDENTITY, 0.0, &obs(source, &feet), None);
        let first = free.corridor_free_distance(0.0);
        // Later frames of the same view without the points: the depth map sees past them.
        let mut later = Vec::new();
        for i in 1..=30 {
            free.update_with(&depth, &cam, &Pose2::IDENTITY, 0.1 * f64::from(i), &none(), None);
            later.push(free.corridor_free_distance(0.0));
        }
        (first, later)
    };
    let (first, later) = run(false);
    assert!(
        first < 0.8,
        "plain extra points block the corridor at first ({first} m)"
    );
    assert!(
        *later.last().expect("frames") > 2.0,
        "then the depth map clears them: {later:?}"
    );
    let (first, later) = run(true);
    assert!(first < 0.8, "detected feet block the corridor ({first} m)");
    assert!(later.iter().all(|d| *d < 0.8), "and stay while remembered: {later:?}");
    // Past their hold the depth map clears them too.
    let hold_secs = cfg.sources.box_feet.map_or(0.0, |r| r.hold_secs);
    let mut free = FreeSpacePlanner::new(cfg, 0.176);
    free.update_with(
        &depth,
        &cam,
        &Pose2::IDENTITY,
        0.0,
        &obs(ObstacleSource::BoxFeet, &feet),
        None,
    );
    free.update_with(&depth, &cam, &Pose2::IDENTITY, hold_secs + 0.5, &none(), None);
    assert!(free.corridor_free_distance(0.0) > 2.0);
    // A source not declared gives no points.
    let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.176);
    free.update_with(
        &depth,
        &cam,
        &Pose2::IDENTITY,
        0.0,
        &obs(ObstacleSource::BoxFeet, &feet),
        None,
    );
    assert!(free.corridor_free_distance(0.0) > 2.0);
}

/// Free distance straight ahead after one frame of `depth` under a
/// wall/floor `mask`; with `walls_as_other`, its wall pixels called
/// "other" (no wall base bounds them).
fn corridor_ahead(depth: &DepthImage, cam: &CameraModel, mask: &SegMask, walls_as_other: bool) -> f32 {
    let mut mask = mask.clone();
    if walls_as_other {
        for p in mask.pixels_mut() {
            if *p == SegClass::Wall {
                *p = SegClass::Other;
            }
        }
    }
    let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.176);
    free.update_with(depth, cam, &Pose2::IDENTITY, 0.0, &none(), Some(&mask));
    free.corridor_free_distance(0.0)
}

#[test]
fn a_wall_with_no_floor_below_it_in_view_keeps_its_depth() {
    // Right up against a wall, the camera sees no floor: nothing bounds the
    // wall's distance from below, and the depth reading stands, short or not.
    let cam = turtlebot_camera();
    let k = cam.intrinsics;
    let mut depth = depth_of(&cam, Some(0.45), &[]);
    for d in depth.pixels_mut() {
        *d *= 0.8;
    }
    let mask = SegMask::filled(k.width_px, k.height_px, SegClass::Wall);
    let ahead = |as_other: bool| corridor_ahead(&depth, &cam, &mask, as_other);
    assert!(ahead(false) < 0.3, "the wall blocks the corridor: {} m", ahead(false));
    assert_eq!(ahead(false), ahead(true));
}

#[test]
fn segmented_floor_turns_underestimated_depth_into_floor_not_obstacles() {
    // An empty floor up to a wall 3 m ahead, seen by a depth network that
    // reads everything 15 % short: a floor pixel then back-projects a few
    // centimetres above the floor, a phantom obstacle in front of the robot.
    let cam = turtlebot_camera();
    let k = cam.intrinsics;
    let truth = depth_of(&cam, Some(3.0), &[]);
    let mut short = truth.clone();
    for d in short.pixels_mut() {
        *d *= 0.85;
    }
    let mut mask = SegMask::filled(k.width_px, k.height_px, SegClass::Wall);
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let d = truth.get(u, v).copied().unwrap_or(0.0);
            let p = cam.point_in_robot(u as f32 + 0.5, v as f32 + 0.5, d);
            if d > 0.0 && p.z.abs() < 1e-3 {
                mask.pixels_mut()[(v * k.width_px + u) as usize] = SegClass::Floor;
            }
        }
    }
    let update = |depth: &DepthImage, floor: Option<&SegMask>| {
        let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), 0.176);
        free.update_with(depth, &cam, &Pose2::IDENTITY, 0.0, &none(), floor);
        free
    };
    let plain = update(&short, None);
    assert!(
        plain.corridor_free_distance(0.0) < 1.0,
        "without the mask the short floor blocks the corridor ({} m)",
        plain.corridor_free_distance(0.0)
    );
    let fused = update(&short, Some(&mask));
    let ahead = fused.corridor_free_distance(0.0);
    // With it only the wall bounds the corridor, and no nearer than its base
    // where the segmented floor ends, less two rows of floor bleeding up the
    // wall (the wall stands at 3 m, less the body's half-width), not where
    // the network's short reading puts it (2.55 m).
    let exact_ahead = update(&truth, Some(&mask)).corridor_free_distance(0.0);
    assert!(
        exact_ahead > 2.7 && exact_ahead < 2.85,
        "true depth: wall at {exact_ahead} m"
    );
    let unbounded = corridor_ahead(&short, &cam, &mask, true);
    assert!(
        unbounded > 2.2 && unbounded < 2.4,
        "unbounded, the short wall reading stands: {unbounded} m"
    );
    assert!(
        ahead > unbounded + 0.08 && ahead <= exact_ahead + 0.01,
        "the short wall is pushed out towards its base: {ahead} m (unbounded {unbounded} m, truth {exact_ahead} m)"
    );
    // A wall read too far stays where depth puts it: beyond its base, nothing contradicts it.
    let mut long = truth.clone();
    for d in long.pixels_mut() {
        *d *= 1.1;
    }
    let far = update(&long, Some(&mask)).corridor_free_distance(0.0);
    assert!(far > exact_ahead + 0.2, "a long wall reading is kept: {far} m");
    // Floor points come from the floor plane, whatever the network says.
    let nearest = |f: &FreeSpacePlanner| f.floor_points().iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
    let exact = nearest(&update(&truth, None));
    assert!(fused.floor_points().len() > 100);
    assert!(
        (nearest(&fused) - exact).abs() < 1e-3,
        "nearest floor at {} m, not {exact} m",
        nearest(&fused)
    );
    // A mask of another size is ignored, not misread.
    let other = SegMask::filled(k.width_px / 2, k.height_px / 2, SegClass::Floor);
    assert!(update(&short, Some(&other)).corridor_free_distance(0.0) < 1.0);
}

/// Depth of `boxes` (odometry frame) seen from `odom_from_robot`, and a
/// segmentation that calls floor every pixel whose depth lands on the floor.
fn view_of(cam: &CameraModel, odom_from_robot: &Pose2, boxes: &[Aabb]) -> (DepthImage, SegMask) {
    let robot_from_odom = odom_from_robot.inverse();
    let in_robot: Vec<Aabb> = boxes
        .iter()
        .map(|b| {
            // Translation only: the tests below drive straight along x.
            let lo = robot_from_odom.transform_point([f64::from(b.lo.x), f64::from(b.lo.y)]);
            let hi = robot_from_odom.transform_point([f64::from(b.hi.x), f64::from(b.hi.y)]);
            Aabb {
                lo: Vec3::new(lo[0] as f32, lo[1] as f32, b.lo.z),
                hi: Vec3::new(hi[0] as f32, hi[1] as f32, b.hi.z),
            }
        })
        .collect();
    let depth = depth_of(cam, None, &in_robot);
    let k = cam.intrinsics;
    let mut mask = SegMask::filled(k.width_px, k.height_px, SegClass::Other);
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let d = depth.pixels()[(v * k.width_px + u) as usize];
            if d > 0.0 && cam.point_in_robot(u as f32 + 0.5, v as f32 + 0.5, d).z < 0.01 {
                mask.pixels_mut()[(v * k.width_px + u) as usize] = SegClass::Floor;
            }
        }
    }
    (depth, mask)
}

#[test]
fn a_phantom_the_segmentation_sees_floor_through_clears_when_clearing_trusts_it() {
    // The depth network put a 0.2 m tall phantom 1 m ahead on open floor,
    // in pixels the segmentation labelled neither floor nor wall. The next
    // frame's depth map reads the same phantom (the network's errors are
    // systematic: the same view reads the same), while its segmentation
    // sees floor there.
    let cam = turtlebot_camera();
    let phantom = Aabb {
        lo: Vec3::new(1.0, -0.1, 0.0),
        hi: Vec3::new(1.1, 0.1, 0.2),
    };
    let (short, with_phantom) = view_of(&cam, &Pose2::IDENTITY, &[phantom]);
    let (truth, floor_only) = view_of(&cam, &Pose2::IDENTITY, &[]);
    let later = |cfg: FreeSpaceConfig, depth: &DepthImage, mask: &SegMask| {
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        free.update_with(&short, &cam, &Pose2::IDENTITY, 0.0, &none(), Some(&with_phantom));
        let first = free.corridor_free_distance(0.0);
        free.update_with(depth, &cam, &Pose2::IDENTITY, 0.1, &none(), Some(mask));
        (first, free.corridor_free_distance(0.0))
    };
    assert_eq!(FreeSpaceConfig::default().sources.depth.clearing, Clearing::Depth);
    let (off, on) = (declared(Clearing::Depth), declared(Clearing::DepthAndSegmentation));
    let (first, kept) = later(off, &short, &floor_only);
    assert!(first < 0.9, "the phantom blocks the way: {first} m");
    assert_eq!(kept, first, "off: the depth map, read short again, keeps it");
    // Off, even true depth keeps it: the floor just behind the cell's base
    // is within the see-through margin.
    assert_eq!(later(off, &truth, &floor_only).1, first);
    let (_, cleared) = later(on, &short, &floor_only);
    assert!(cleared > 2.0, "on: floor seen through it clears it: {cleared} m");
    // Something the segmentation sees standing there keeps its cell.
    assert_eq!(later(on, &short, &with_phantom).1, first);
    // A detector's foot where the segmentation sees floor (a baseless
    // chair box: light legs) is not the segmentation's to clear.
    let foot = |cfg: FreeSpaceConfig| {
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        let foot = obs(ObstacleSource::BaselessBox, &[Vec2::new(1.0, 0.0)]);
        free.update_with(&truth, &cam, &Pose2::IDENTITY, 0.0, &foot, Some(&floor_only));
        let first = free.corridor_free_distance(0.0);
        free.update_with(&truth, &cam, &Pose2::IDENTITY, 0.1, &none(), Some(&floor_only));
        (first, free.corridor_free_distance(0.0))
    };
    let (first_foot, kept_foot) = foot(on);
    assert!(first_foot < 0.9, "the foot blocks the way: {first_foot} m");
    assert_eq!((first_foot, kept_foot), foot(off));
    assert_eq!(kept_foot, first_foot, "on, the foot stays");
    // Without a segmentation the setting changes nothing.
    let no_mask = |cfg: FreeSpaceConfig| {
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        free.update(&short, &cam, &Pose2::IDENTITY, 0.0);
        free.update(&short, &cam, &Pose2::IDENTITY, 0.1);
        free.corridor_free_distance(0.0)
    };
    assert_eq!(no_mask(on), no_mask(off));

    // A wall 2 m ahead, a phantom point remembered 1.6 m ahead, and a frame
    // whose depth map reads the wall 20 % short (at 1.6 m) above floor the
    // segmentation sees running up to the wall's base: the frame's own wall
    // points lie no nearer than that base, and cleared by the segmentation
    // the phantom is judged by the same belief.
    let wall = depth_of(&cam, Some(2.0), &[]);
    let k = cam.intrinsics;
    let mut mask = SegMask::filled(k.width_px, k.height_px, SegClass::Wall);
    for v in 0..k.height_px {
        for u in 0..k.width_px {
            let d = wall.get(u, v).copied().unwrap_or(0.0);
            if d > 0.0 && cam.point_in_robot(u as f32 + 0.5, v as f32 + 0.5, d).z < 1e-3 {
                mask.pixels_mut()[(v * k.width_px + u) as usize] = SegClass::Floor;
            }
        }
    }
    let mut wall_short = wall.clone();
    for d in wall_short.pixels_mut() {
        *d *= 0.8;
    }
    let before_wall = |cfg: FreeSpaceConfig| {
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        free.update_with(
            &wall,
            &cam,
            &Pose2::IDENTITY,
            0.0,
            &obs(ObstacleSource::FloorEdge, &[Vec2::new(1.6, 0.0)]),
            Some(&mask),
        );
        free.update_with(&wall_short, &cam, &Pose2::IDENTITY, 0.1, &none(), Some(&mask));
        free.corridor_free_distance(0.0)
    };
    let (kept, cleared) = (before_wall(off), before_wall(on));
    let mut alone = FreeSpacePlanner::new(on, 0.176);
    alone.update_with(&wall_short, &cam, &Pose2::IDENTITY, 0.1, &none(), Some(&mask));
    let wall_alone = alone.corridor_free_distance(0.0);
    assert!(kept < 1.45, "off: the short wall keeps the phantom: {kept} m");
    assert_eq!(cleared, wall_alone, "on: only this frame's wall bounds the way");
    assert!(cleared > kept + 0.15, "{cleared} m against {kept} m");
}

#[test]
fn a_robot_that_stands_still_forgets_nothing_beside_it_when_the_memory_pauses() {
    // A chair leg 0.3 m to the robot's left, out of the camera's view, was
    // remembered at t = 0. The robot then stands still (one frame a second,
    // open floor ahead) for longer than the memory lasts, then drives on.
    let cam = turtlebot_camera();
    let leg = Vec2::new(0.0, 0.3);
    let (depth, mask) = view_of(&cam, &Pose2::IDENTITY, &[]);
    let frames = |cfg: FreeSpaceConfig, still_secs: u32, then_moving_secs: u32| {
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        free.update_with(
            &depth,
            &cam,
            &Pose2::IDENTITY,
            0.0,
            &obs(ObstacleSource::FloorEdge, &[leg]),
            Some(&mask),
        );
        assert!(free.nearest_obstacle_m() < 0.15, "remembered beside the body");
        for t in 1..=still_secs {
            free.update_with(&depth, &cam, &Pose2::IDENTITY, f64::from(t), &none(), Some(&mask));
        }
        for i in 1..=then_moving_secs {
            // 2 cm a second forwards: the leg falls behind, still out of view.
            let pose = Pose2::new(0.02 * f64::from(i), 0.0, 0.0);
            let stamp_secs = f64::from(still_secs + i);
            free.update_with(&depth, &cam, &pose, stamp_secs, &none(), Some(&mask));
        }
        free.memory()
            .cells()
            .map(|c| c.age_secs)
            .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.max(b))))
    };
    let off = declared(Clearing::Depth);
    assert!(!FreeSpaceConfig::default().memory_pauses_while_still, "opt-in");
    let on = FreeSpaceConfig {
        memory_pauses_while_still: true,
        ..off
    };
    let wait = off.memory_secs as u32 + 5;
    // Off, waiting forgets the leg.
    assert_eq!(frames(off, wait, 0), None, "off: forgotten while waiting");
    // On, the leg outlasts the wait and has not aged.
    assert_eq!(frames(on, wait, 0), Some(0.0), "on: kept, unaged");
    // On, driving ages it: it goes once the robot has moved for as long as
    // the memory lasts.
    let moving = off.memory_secs as u32;
    assert_eq!(frames(on, wait, moving - 2), Some(f64::from(moving - 2)));
    assert_eq!(frames(on, wait, moving + 1), None, "on: forgotten after driving on");
}

#[test]
fn a_tight_spot_is_left_the_way_the_robot_came_in() {
    // An item at (1.3, 0) lies beside a box whose near face runs along
    // y = 0.3 from x = 0.6 to 1.6 (odometry frame): 0.12 m from the body's
    // edge when the robot stands on the item. A detector reports the face
    // every frame (a perfect one: this tests the behaviour, not perception).
    let cam = turtlebot_camera();
    let sp = open_ahead(&cam);
    let item = [1.3, 0.0];
    let face: Vec<[f64; 2]> = (0..=20).map(|i| [0.6 + 0.05 * f64::from(i), 0.3]).collect();
    let run = |retrace: bool| {
        let mut b = SweepBehavior::new(SweepConfig {
            retrace_tight_spots: retrace,
            ..SweepConfig::default()
        });
        let mut free = FreeSpacePlanner::new(declared(Clearing::Depth), 0.176);
        let empty = DepthImage::filled(160, 120, 0.0);
        let mut pose = Pose2::IDENTITY;
        let dt = 0.1;
        let mut poses = Vec::new();
        let mut collected_at = None;
        let mut retraced = Vec::new();
        for frame in 0..900 {
            let robot_from_odom = pose.inverse();
            let feet: Vec<Vec2> = face
                .iter()
                .map(|p| {
                    let r = robot_from_odom.transform_point(*p);
                    Vec2::new(r[0] as f32, r[1] as f32)
                })
                .collect();
            let stamp_secs = f64::from(frame) * dt;
            free.update_with(
                &empty,
                &cam,
                &pose,
                stamp_secs,
                &obs(ObstacleSource::BoxFeet, &feet),
                None,
            );
            let dets: Vec<_> = if b.collected() == 0 {
                detection_at(&cam, &pose, item).into_iter().collect()
            } else {
                Vec::new()
            };
            let d = b.step(&turtlebot_sweep_input(stamp_secs, pose, cam, &dets, &sp, &free));
            if collected_at.is_none() && b.collected() > 0 {
                collected_at = Some((poses.len(), pose));
            }
            if matches!(b.state(), SweepState::Retrace { .. }) {
                retraced.push(pose);
            } else if !retraced.is_empty() {
                break;
            }
            poses.push(pose);
            pose = pose.compose(&Pose2::new(d.v_mps * dt, 0.0, d.w_radps * dt));
        }
        (poses, collected_at, retraced)
    };
    let (poses, collected_at, retraced) = run(true);
    let (i, at) = collected_at.expect("the item is collected");
    assert!(at.y_m.abs() < 0.1, "collected on the way in, at {at:?}");
    assert!(!retraced.is_empty(), "the spot beside the box is left by retracing");
    // Back along the way in: every retraced position lies within 3 cm of
    // where the body was before it collected the item...
    let way_in = &poses[..i];
    for p in &retraced {
        let off = way_in
            .iter()
            .map(|q| (p.x_m - q.x_m).hypot(p.y_m - q.y_m))
            .fold(f64::INFINITY, f64::min);
        assert!(off < 0.03, "{off} m off the way in at {p:?}");
    }
    // ...for the retrace's length, facing back the way it came.
    let last = retraced.last().expect("retraced");
    let back_m = (last.x_m - at.x_m).hypot(last.y_m - at.y_m);
    assert!(back_m > 0.45, "only {back_m} m back");
    assert!(wrap(last.yaw_rad - std::f64::consts::PI).abs() < 0.3, "{last:?}");
    // Off (the default), the robot never retraces.
    assert!(!SweepConfig::default().retrace_tight_spots, "opt-in");
    let (_, collected_at, retraced) = run(false);
    assert!(collected_at.is_some());
    assert!(retraced.is_empty());
}

fn wrap(a: f64) -> f64 {
    navigator::geometry::wrap_angle(a)
}

#[test]
fn every_declared_source_marks_its_cells_and_an_undeclared_one_none() {
    let cam = turtlebot_camera();
    let k = cam.intrinsics;
    let depth = DepthImage::filled(k.width_px, k.height_px, 0.0);
    let p = Vec2::new(1.0, 0.1);
    for source in ObstacleSource::ALL.into_iter().filter(|s| *s != ObstacleSource::Depth) {
        let mut cfg = declared(Clearing::Depth);
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        free.update_with(&depth, &cam, &Pose2::IDENTITY, 0.0, &obs(source, &[p]), None);
        let cells: Vec<_> = free.memory().cells().collect();
        assert_eq!(cells.len(), 1, "{source:?}");
        assert_eq!(cells[0].source, source);
        let ahead = free.corridor_blocker(0.0).map(|(_, _, s)| s);
        assert_eq!(ahead, Some(source), "it ends the corridor");
        cfg.sources.set(source, None);
        let mut free = FreeSpacePlanner::new(cfg, 0.176);
        free.update_with(&depth, &cam, &Pose2::IDENTITY, 0.0, &obs(source, &[p]), None);
        assert!(free.memory().is_empty(), "{source:?} not declared");
    }
}

#[test]
fn a_cell_the_camera_cannot_see_is_kept_until_the_memory_forgets_it() {
    // Beside the body, out of the TurtleBot2 camera's view at every height:
    // frames of open floor never see through it.
    let cam = turtlebot_camera();
    let (depth, mask) = view_of(&cam, &Pose2::IDENTITY, &[]);
    let cfg = declared(Clearing::DepthAndSegmentation);
    let mut free = FreeSpacePlanner::new(cfg, 0.176);
    let near = obs(ObstacleSource::FloorEdge, &[Vec2::new(0.05, 0.25)]);
    free.update_with(&depth, &cam, &Pose2::IDENTITY, 0.0, &near, Some(&mask));
    for t in 1..=20 {
        free.update_with(&depth, &cam, &Pose2::IDENTITY, 0.5 * f64::from(t), &none(), Some(&mask));
        assert_eq!(free.memory().len(), 1, "kept at {t}");
    }
    let forget_secs = cfg.memory_secs + 1.0;
    free.update_with(&depth, &cam, &Pose2::IDENTITY, forget_secs, &none(), Some(&mask));
    assert!(free.memory().is_empty(), "forgotten after memory_secs");
}

/// A small xorshift generator for the property tests (no dependency).
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }

    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
}

#[test]
fn a_cell_this_frames_depth_marks_is_never_cleared_by_the_same_frame() {
    // Random rooms of boxes seen from random poses, frame after frame, with
    // every source declared and both clearings: after each update every
    // obstacle point of the frame is in the memory.
    let cam = turtlebot_camera();
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for clearing in [Clearing::Depth, Clearing::DepthAndSegmentation] {
        for _scene in 0..12 {
            let boxes: Vec<Aabb> = (0..4)
                .map(|_| {
                    let (x, y) = (rng.range(0.4, 3.0), rng.range(-1.5, 1.5));
                    let (sx, sy) = (rng.range(0.02, 0.4), rng.range(0.02, 0.4));
                    Aabb {
                        lo: Vec3::new(x, y, 0.0),
                        hi: Vec3::new(x + sx, y + sy, rng.range(0.05, 0.8)),
                    }
                })
                .collect();
            let mut free = FreeSpacePlanner::new(declared(clearing), 0.176);
            let mut pose = Pose2::IDENTITY;
            for frame in 0..8 {
                let (depth, mask) = view_of(&cam, &pose, &boxes);
                let extra = obs(
                    ObstacleSource::BoxFeet,
                    &[Vec2::new(rng.range(0.3, 2.0), rng.range(-0.8, 0.8))],
                );
                free.update_with(&depth, &cam, &pose, 0.1 * f64::from(frame), &extra, Some(&mask));
                let cells: Vec<[f64; 2]> = free.memory().cells().map(|c| c.point_odom).collect();
                for q in free.frame_obstacles_odom() {
                    assert!(cells.contains(&q), "frame {frame}: {q:?} marked, then cleared");
                }
                // Translation only: `view_of` keeps boxes axis-aligned.
                pose = pose.compose(&Pose2::new(f64::from(rng.range(-0.1, 0.15)), 0.0, 0.0));
            }
        }
    }
}
