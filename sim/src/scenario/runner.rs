//! The closed loop: fixed-step physics, the camera at its rate, the navigator
//! given what a real robot would have at that moment, its commands applied
//! to the wheels after the modelled latency.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::Vec2;
use navigator::perception::SensorDepth;
use navigator::wallfollow::Side;
use navigator::{Frame, Navigator, Perception, RobotModel, SensorInput, Task, WheelCommand};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::report::*;
use super::scoring::SweepScoring;
use super::{DepthChoice, ModuleChoice, Scenario};
use crate::dump::{self, DumpError};
use crate::faults::{FaultInjector, FrameFate};
use crate::oracle::{self, SharedTruth};
use crate::physics::RobotSim;
use crate::render::{CameraView, Gpu, RenderError, Renderer, Shading};
use crate::robot::CleaningTool;
use crate::sensor::{SensorModel, world_from_robot};
use crate::world::World;
use crate::world::geom2::{Footprint, OrientedRect};

/// When to write annotated frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FramePolicy {
    None,
    /// Every n-th camera frame.
    Every(u64),
    /// Frames where something happened (detections, collections, alerts, state changes).
    Events,
    /// Every frame between two simulated times (seconds).
    Window(f64, f64),
}

impl std::str::FromStr for FramePolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(FramePolicy::None),
            "events" => Ok(FramePolicy::Events),
            _ if s.starts_with("window:") => {
                let spec = &s["window:".len()..];
                let parsed = spec
                    .split_once('-')
                    .and_then(|(a, b)| Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?)));
                match parsed {
                    Some((a, b)) if a.is_finite() && b.is_finite() && b >= a => Ok(FramePolicy::Window(a, b)),
                    _ => Err(format!("`{s}`: expected `window:T0-T1` with T0 <= T1 in seconds")),
                }
            }
            _ => s
                .strip_prefix("every:")
                .and_then(|n| n.parse::<u64>().ok())
                .filter(|n| *n > 0)
                .map(FramePolicy::Every)
                .ok_or_else(|| format!("`{s}`: expected `none`, `events`, `every:N` with N > 0 or `window:T0-T1`")),
        }
    }
}

#[derive(Clone, Debug)]
pub struct RunOptions {
    pub out_dir: PathBuf,
    pub frames: FramePolicy,
    /// With each annotated frame, also write the camera image exactly as the
    /// navigator got it (`frame_{seq}_camera.png`), the depth it used
    /// (`frame_{seq}_depth.png`, 16-bit millimetres) and the frame's
    /// ground-truth boxes (`frame_{seq}_truth.json`), to rerun networks on
    /// them offline.
    pub raw_frames: bool,
    pub progress: bool,
    /// An MCAP recording and/or the live view (`--record`, `--live`).
    pub record: crate::record::RecordOptions,
    /// Drive through a navigator node instead of the navigator in this
    /// process (`--navigator ENDPOINT`).
    pub navigator: Option<crate::link::NodeLinkOptions>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("navigator: {0}")]
    Navigator(#[from] navigator::NavError),
    #[error(transparent)]
    Output(#[from] DumpError),
    #[error(transparent)]
    Models(#[from] crate::learned::ModelError),
    #[error(transparent)]
    Locked(#[from] dump::LockError),
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    #[error(transparent)]
    Link(#[from] crate::link::LinkFailure),
}

/// Builds the perception modules a scenario asks for.
pub fn build_perception(sc: &Scenario, truth: &SharedTruth) -> Result<Perception, RunError> {
    let p = &sc.perception;
    let learned_needed = [p.litter, p.wall_objects, p.segmenter].contains(&ModuleChoice::Learned)
        || matches!(p.depth, DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta);
    let models = if learned_needed {
        let dir = p.models.clone().unwrap_or_else(crate::learned::default_models_dir);
        Some(crate::learned::open(&dir, p.threads)?)
    } else {
        None
    };
    let set = || {
        models.as_ref().ok_or(crate::learned::ModelError::NoManifest {
            path: PathBuf::from("manifest.json"),
            searched: crate::assets::search_description(),
        })
    };
    let (cfg, seed) = (&p.perturb, sc.seed);
    let oracles = oracle_modules(sc, truth);
    let litter = match p.litter {
        ModuleChoice::Oracle => oracles.litter,
        ModuleChoice::Learned => Some(crate::perturb::litter(Box::new(set()?.litter()?), cfg, seed)),
        ModuleChoice::None => None,
    };
    let wall_objects = match p.wall_objects {
        ModuleChoice::Oracle => oracles.wall_objects,
        ModuleChoice::Learned => Some(crate::perturb::wall_objects(
            Box::new(set()?.wall_objects()?),
            cfg,
            seed,
        )),
        ModuleChoice::None => None,
    };
    let segmenter = match p.segmenter {
        ModuleChoice::Oracle => oracles.segmenter,
        ModuleChoice::Learned => Some(crate::perturb::segmenter(
            Box::new(set()?.segmenter(sc.segmenter_model())?),
            cfg,
            seed,
        )),
        ModuleChoice::None => None,
    };
    let depth = match (oracles.depth, p.depth) {
        (Some(oracle), _) => oracle,
        (None, choice) => {
            let m: Box<dyn navigator::perception::DepthEstimator> = match choice {
                DepthChoice::Sensor => Box::new(SensorDepth {
                    repair: sc.navigator.depth_repair,
                }),
                DepthChoice::LearnedRgb => Box::new(set()?.depth(crate::learned::DEPTH_RGB)?),
                DepthChoice::LearnedRgbDelta => Box::new(set()?.depth(crate::learned::DEPTH_RGB_DELTA)?),
                DepthChoice::Oracle => Box::new(oracle::OracleDepth { truth: truth.clone() }),
            };
            crate::perturb::depth(m, cfg, seed)
        }
    };
    Ok(Perception {
        litter,
        wall_objects,
        segmenter,
        depth,
    })
}

/// The perception modules that stay on the robot side when the navigator
/// runs on a node: the oracles (which read the render's truth), perturbed
/// as the scenario says. The node runs the networks.
struct RobotSideModules {
    litter: Option<Box<dyn navigator::perception::LitterDetector>>,
    wall_objects: Option<Box<dyn navigator::perception::WallObjectDetector>>,
    segmenter: Option<Box<dyn navigator::perception::WallFloorSegmenter>>,
    depth: Option<Box<dyn navigator::perception::DepthEstimator>>,
}

impl RobotSideModules {
    /// What they make of one frame, for the node.
    fn run(&mut self, frame: &Frame) -> Result<cleanbot_node::protocol::RobotPerception, RunError> {
        use cleanbot_node::protocol::{RobotDetections, RobotPerception};
        let nav_err = |e: navigator::perception::PerceptionError| RunError::Navigator(e.into());
        let mut out = RobotPerception::default();
        if let Some(m) = &mut self.depth {
            let mut d = navigator::DepthImage::default();
            m.estimate(frame, None, &mut d).map_err(nav_err)?;
            out.depth = Some(d);
        }
        if let Some(m) = &mut self.segmenter {
            let mut mask = navigator::perception::SegMask::default();
            m.segment(frame, &mut mask).map_err(nav_err)?;
            out.segmentation = Some(mask);
        }
        if self.litter.is_some() || self.wall_objects.is_some() {
            out.detections = Some(RobotDetections {
                stamp_nanos: navigator::frame::stamp_nanos(frame.stamp_secs),
                litter: self
                    .litter
                    .as_mut()
                    .map(|m| m.detect(frame))
                    .transpose()
                    .map_err(nav_err)?,
                wall_objects: self
                    .wall_objects
                    .as_mut()
                    .map(|m| m.detect(frame, None))
                    .transpose()
                    .map_err(nav_err)?,
            });
        }
        Ok(out)
    }
}

/// The oracle modules a scenario chooses, each perturbed as it says: the
/// modules that read the render's truth, which stay on the robot side when
/// the navigator runs on a node.
fn oracle_modules(sc: &Scenario, truth: &SharedTruth) -> RobotSideModules {
    let p = &sc.perception;
    let (cfg, seed) = (&p.perturb, sc.seed);
    RobotSideModules {
        litter: (p.litter == ModuleChoice::Oracle).then(|| {
            crate::perturb::litter(
                Box::new(oracle::OracleLitter {
                    truth: truth.clone(),
                    min_pixels: p.oracle_litter_min_pixels,
                }),
                cfg,
                seed,
            )
        }),
        wall_objects: (p.wall_objects == ModuleChoice::Oracle).then(|| {
            crate::perturb::wall_objects(
                Box::new(oracle::OracleWallObjects {
                    truth: truth.clone(),
                    min_pixels: 20,
                }),
                cfg,
                seed,
            )
        }),
        segmenter: (p.segmenter == ModuleChoice::Oracle)
            .then(|| crate::perturb::segmenter(Box::new(oracle::OracleSegmenter { truth: truth.clone() }), cfg, seed)),
        depth: (p.depth == DepthChoice::Oracle)
            .then(|| crate::perturb::depth(Box::new(oracle::OracleDepth { truth: truth.clone() }), cfg, seed)),
    }
}

/// The node's setup for a scenario.
fn node_setup(sc: &Scenario, robot_from_camera: glam::Affine3A) -> Result<cleanbot_node::protocol::Setup, RunError> {
    use cleanbot_node::protocol::{CameraSetup, DepthSource, ModuleSource, PerceptionSetup, Setup};
    let p = &sc.perception;
    let learned = [p.litter, p.wall_objects, p.segmenter].contains(&ModuleChoice::Learned)
        || matches!(p.depth, DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta);
    if learned && !p.perturb.is_identity() {
        return Err(crate::link::LinkFailure::Setup(
            "perturbed perception on networks runs in process only (the node runs the networks unperturbed)".into(),
        )
        .into());
    }
    let source = |c: ModuleChoice, model: &str| match c {
        ModuleChoice::Oracle => ModuleSource::Robot,
        ModuleChoice::Learned => ModuleSource::Node { model: model.into() },
        ModuleChoice::None => ModuleSource::None,
    };
    if p.depth == DepthChoice::Sensor && !p.perturb.is_identity() {
        return Err(crate::link::LinkFailure::Setup("perturbed sensor depth runs in process only".into()).into());
    }
    let setup = Setup {
        run: format!(
            "{}-seed{}-{}-{}",
            sc.name,
            sc.seed,
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or_default()
        ),
        robot: robot_model(&sc.robot),
        task: sc.task.clone(),
        navigator: sc.navigator,
        camera: CameraSetup {
            width_px: sc.camera.width_px,
            height_px: sc.camera.height_px,
            robot_from_camera,
            has_depth: sc.robot.camera.has_depth,
        },
        perception: PerceptionSetup {
            litter: source(p.litter, crate::learned::LITTER),
            wall_objects: source(p.wall_objects, crate::learned::WALL_OBJECTS),
            segmenter: source(p.segmenter, sc.segmenter_model()),
            depth: match p.depth {
                DepthChoice::Oracle => DepthSource::Robot,
                DepthChoice::Sensor => DepthSource::Sensor,
                DepthChoice::LearnedRgb => DepthSource::Node {
                    model: crate::learned::DEPTH_RGB.into(),
                },
                DepthChoice::LearnedRgbDelta => DepthSource::Node {
                    model: crate::learned::DEPTH_RGB_DELTA.into(),
                },
            },
            threads: p.threads,
        },
    };
    Ok(setup)
}

/// Who decides: the navigator in this process, or a node behind a link.
enum Driver {
    Local(Box<Navigator>),
    Remote(Box<crate::link::RemoteNavigator>, Box<RobotSideModules>),
}

impl Driver {
    fn local(&self) -> Option<&Navigator> {
        match self {
            Driver::Local(n) => Some(n),
            Driver::Remote(..) => None,
        }
    }
}

/// The navigator's model of its robot, from the robot spec.
pub fn robot_model(spec: &crate::robot::RobotSpec) -> RobotModel {
    RobotModel {
        drive: spec.drive,
        body_radius_m: spec.body_radius_m,
        body_height_m: spec.body_height_m,
        intake: match spec.tool {
            CleaningTool::Intake { min_m, max_m } => Some([min_m, max_m]),
            CleaningTool::SideBrush { .. } => None,
        },
    }
}

/// The sweep's map (odometry frame, placed in the world by the start pose)
/// scored against the world's walls, obstacles and floor fixtures.
pub fn map_report(
    world: &World,
    grid: &navigator::telemetry::MapSnapshot,
    world_from_odom: &navigator::Pose2,
) -> MapReport {
    let blockers = world.blocking_footprints();
    let cell_m = grid.cell_m;
    let ((x0, y0), w, h) = grid.bounds();
    let (mut known, mut occupied, mut phantom, mut free_inside) = (0, 0, 0, 0);
    for j in 0..h as i32 {
        for i in 0..w as i32 {
            let c = (x0 + i, y0 + j);
            let Some(occ) = grid.occupied(c) else {
                continue;
            };
            let q = world_from_odom.transform_point(grid.cell_centre(c));
            let p = Vec2::new(q[0] as f32, q[1] as f32);
            if !world.on_floor(p) {
                continue;
            }
            known += 1;
            let d = blockers
                .iter()
                .map(|b| b.signed_distance(p))
                .fold(f32::INFINITY, f32::min);
            if occ {
                occupied += 1;
                phantom += usize::from(d > PHANTOM_DISTANCE_M);
            } else if d < -0.5 * cell_m as f32 {
                free_inside += 1;
            }
        }
    }
    MapReport {
        cell_m,
        known_cells: known,
        occupied_cells: occupied,
        phantom_cells: phantom,
        phantom_share: if occupied == 0 {
            0.0
        } else {
            phantom as f64 / occupied as f64
        },
        phantom_distance_m: f64::from(PHANTOM_DISTANCE_M),
        free_inside_obstacle_cells: free_inside,
    }
}

/// Litter the robot can reach: some collision-free centre position, connected
/// to the start, lies within the intake's forward reach of the item.
pub fn reachable_litter(world: &World, start: Vec2, body_radius_m: f32, reach_m: f32) -> Vec<bool> {
    let cell = 0.02f32;
    let (lo, hi) = world.bounds();
    let nx = ((hi.x - lo.x) / cell).ceil() as usize + 1;
    let ny = ((hi.y - lo.y) / cell).ceil() as usize + 1;
    let blockers = world.blocking_footprints();
    let clearance = body_radius_m + 0.01;
    let at = |i: usize, j: usize| lo + Vec2::new(i as f32 + 0.5, j as f32 + 0.5) * cell;
    let mut free = vec![false; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            let p = at(i, j);
            free[j * nx + i] = world.on_floor(p) && blockers.iter().all(|b| b.signed_distance(p) >= clearance);
        }
    }
    let mut reached = vec![false; nx * ny];
    let si = ((start.x - lo.x) / cell) as usize;
    let sj = ((start.y - lo.y) / cell) as usize;
    // Start from the free cell nearest to the start pose.
    let mut seed = None;
    'outer: for r in 0..20usize {
        for dj in -(r as i64)..=(r as i64) {
            for di in -(r as i64)..=(r as i64) {
                let (i, j) = (si as i64 + di, sj as i64 + dj);
                if i >= 0 && j >= 0 && (i as usize) < nx && (j as usize) < ny && free[j as usize * nx + i as usize] {
                    seed = Some((i as usize, j as usize));
                    break 'outer;
                }
            }
        }
    }
    let mut queue = VecDeque::new();
    if let Some((i, j)) = seed {
        reached[j * nx + i] = true;
        queue.push_back((i, j));
    }
    while let Some((i, j)) = queue.pop_front() {
        for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let (a, b) = (i as i64 + di, j as i64 + dj);
            if a < 0 || b < 0 || a as usize >= nx || b as usize >= ny {
                continue;
            }
            let k = b as usize * nx + a as usize;
            if free[k] && !reached[k] {
                reached[k] = true;
                queue.push_back((a as usize, b as usize));
            }
        }
    }
    world
        .litter
        .iter()
        .map(|l| {
            let r = (reach_m / cell).ceil() as i64;
            let ci = ((l.position.x - lo.x) / cell) as i64;
            let cj = ((l.position.y - lo.y) / cell) as i64;
            (-r..=r).any(|dj| {
                (-r..=r).any(|di| {
                    let (i, j) = (ci + di, cj + dj);
                    i >= 0
                        && j >= 0
                        && (i as usize) < nx
                        && (j as usize) < ny
                        && reached[j as usize * nx + i as usize]
                        && at(i as usize, j as usize).distance(l.position) <= reach_m
                })
            })
        })
        .collect()
}

/// Floor footprints of every solid part reaching below `max_height_m` (walls,
/// each chair leg, a rack's sides), world frame: the truth drawn under the
/// navigator's obstacle memory in frame dumps.
pub fn solid_footprints(world: &World, wall_rects: &[OrientedRect], max_height_m: f32) -> Vec<Footprint> {
    let mut out: Vec<Footprint> = wall_rects.iter().copied().map(Footprint::Rect).collect();
    for p in crate::scene::world_parts(world)
        .iter()
        .filter(|p| p.solid && p.shape.lowest_z_m() < max_height_m)
    {
        match p.shape {
            crate::scene::Shape::Box { center, axes, half } => {
                // The two axes nearest the floor's plane span the footprint.
                let mut k: Vec<usize> = (0..3).collect();
                k.sort_by(|&a, &b| axes[a].z.abs().total_cmp(&axes[b].z.abs()));
                let (a0, a1) = (axes[k[0]].truncate(), axes[k[1]].truncate());
                if a0.length() < 1e-3 || a1.length() < 1e-3 {
                    continue;
                }
                let (l0, l1) = (a0.length(), a1.length());
                out.push(Footprint::Rect(OrientedRect {
                    center: center.truncate(),
                    axis_x: a0 / l0,
                    half_extents: Vec2::new(half[k[0]] * l0, half[k[1]] * l1),
                }));
            }
            crate::scene::Shape::Cylinder {
                base,
                axis,
                radius_base,
                radius_top,
                length,
            } => {
                let mid = base + axis * (0.5 * length);
                out.push(Footprint::Circle {
                    center: mid.truncate(),
                    radius: radius_base.max(radius_top) + 0.5 * length * axis.truncate().length(),
                });
            }
            crate::scene::Shape::Sphere { .. } => {}
        }
    }
    out
}

/// Floor footprints of everything standing 4 cm or more out of a wall below
/// `max_height_m` (measured on the solid parts, so a door handle counts), and
/// of every obstacle.
pub fn protruding_footprints(world: &World, max_height_m: f32) -> Vec<Footprint> {
    let parts = crate::scene::world_parts(world);
    let mut out = Vec::new();
    for f in &world.fixtures {
        let n = f.normal.extend(0.0);
        let face = f.face_center.extend(0.0);
        let mut depth = 0.0f32;
        for p in parts.iter().filter(|p| p.instance == f.instance && p.solid) {
            let reach = match p.shape {
                crate::scene::Shape::Box { center, axes, half } => {
                    (center - face).dot(n) + (0..3).map(|k| axes[k].dot(n).abs() * half[k]).sum::<f32>()
                }
                crate::scene::Shape::Cylinder {
                    base,
                    axis,
                    radius_base,
                    radius_top,
                    length,
                } => {
                    let mid = base + axis * (0.5 * length);
                    (mid - face).dot(n) + radius_base.max(radius_top) + 0.5 * length * axis.dot(n).abs()
                }
                crate::scene::Shape::Sphere { center, radius } => (center - face).dot(n) + radius,
            };
            if p.shape.lowest_z_m() < max_height_m {
                depth = depth.max(reach);
            }
        }
        if depth >= 0.04 {
            let mut r = f.footprint();
            r.center = f.face_center + f.normal * (0.5 * depth);
            r.half_extents.y = 0.5 * depth;
            out.push(Footprint::Rect(r));
        }
    }
    out.extend(world.obstacles.iter().map(|o| o.footprint()));
    out
}

/// Ground-truth gap between the body and the followed wall, and whether the
/// robot is on a straight stretch away from obstacles and corners.
pub fn wall_gap(
    wall_rects: &[OrientedRect],
    protruding: &[Footprint],
    pose: &navigator::Pose2,
    side: Side,
    radius_m: f32,
) -> (Option<f64>, bool) {
    let c = Vec2::new(pose.x_m as f32, pose.y_m as f32);
    let fwd = Vec2::from_angle(pose.yaw_rad as f32);
    let left = fwd.perp();
    let s = side.sign() as f32;
    // Nearest wall piece whose nearest point lies on the followed side (within
    // 60 degrees of the robot's lateral axis).
    let mut best: Option<(f32, usize)> = None;
    for (i, r) in wall_rects.iter().enumerate() {
        let d = r.signed_distance(c);
        let to = r.closest_point(c) - c;
        if to.length() < 1e-6 || to.normalize().dot(left * s) < 0.5 {
            continue;
        }
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, i));
        }
    }
    let Some((dist, wi)) = best else {
        return (None, false);
    };
    let gap = f64::from(dist - radius_m);
    // Probe along the wall (not along the robot's heading, which turns while it widens).
    let axis = wall_rects[wi].axis_x;
    let along = if axis.dot(fwd) >= 0.0 { axis } else { -axis };
    let towards_wall = (wall_rects[wi].closest_point(c) - c).normalize_or_zero();
    // Straight: no protruding fixture/obstacle within 1.6 m ahead or 2 m
    // behind on the wall side (the widening starts 1.4 m ahead of an object,
    // lasts until the body has passed it, and the return to D_L then takes
    // about 1.3 m), and no wall across the path within 1.6 m ahead (a corner
    // coming). The caller also leaves out the 2 m after a corner turn.
    let mut straight = gap < 1.0;
    for f in protruding {
        for k in -20..=16 {
            let p = c + along * (0.1 * k as f32) + towards_wall * (dist * 0.5);
            if f.signed_distance(p) < dist * 0.5 + 0.05 {
                straight = false;
            }
        }
    }
    // Walls across the path ahead (a corner coming).
    for (i, r) in wall_rects.iter().enumerate() {
        if i == wi {
            continue;
        }
        for k in 1..=16 {
            let p = c + along * (0.1 * k as f32);
            if r.signed_distance(p) < radius_m + 0.1 {
                straight = false;
            }
        }
    }
    (Some(gap), straight)
}

/// A memory figure of this process from `/proc/self/status` (Linux), in MB.
fn status_mb(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn peak_rss_mb() -> Option<f64> {
    status_mb("VmHWM:")
}

/// Runs a scenario to the end (or until `stop` is set) and writes its outputs.
pub fn run(sc: &Scenario, opts: &RunOptions, stop: &AtomicBool) -> Result<Report, RunError> {
    let wall_start = Instant::now();
    let _lock = dump::FolderLock::take(&opts.out_dir)?;
    let mut report = Report::running(sc);
    write_report(opts, &report)?;
    // Frames of an earlier run into the same folder would mix with this one's.
    if let Ok(entries) = std::fs::read_dir(opts.out_dir.join("frames")) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("frame_") && name.ends_with(".png") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let result = run_loop(sc, opts, stop, &mut report, wall_start);
    if let Err(e) = &result {
        report.status = "error".into();
        report.passed = false;
        report.error = Some(e.to_string());
        write_report(opts, &report)?;
    }
    result.map(|_| report)
}

fn write_report(opts: &RunOptions, report: &Report) -> Result<(), DumpError> {
    let json = serde_json::to_vec_pretty(report).map_err(|e| DumpError {
        path: "report.json".into(),
        reason: format!("cannot write: {e}"),
    })?;
    dump::write_atomic(&opts.out_dir.join("report.json"), &json)
}

/// Index of `name` in `names`, appended when new (a behaviour has a handful of states).
fn state_index(names: &mut Vec<String>, name: &str) -> u16 {
    match names.iter().position(|n| n == name) {
        Some(i) => i as u16,
        None => {
            names.push(name.to_string());
            (names.len() - 1) as u16
        }
    }
}

fn run_loop(
    sc: &Scenario,
    opts: &RunOptions,
    stop: &AtomicBool,
    report: &mut Report,
    wall_start: Instant,
) -> Result<(), RunError> {
    let world = &sc.world;
    let spec = &sc.robot;
    let mut sim = RobotSim::new(world, spec, sc.start, sc.physics, sc.seed);
    let gpu = Gpu::new()?;
    report.timing.adapter = gpu.adapter_summary();
    let mut renderer = Renderer::new(gpu, world)?;
    let mut sensor = SensorModel::new(sc.sensor, spec.camera.depth_range_m, sc.seed);
    renderer.set_exposure(sensor.exposure());
    let truth: SharedTruth = oracle::shared_truth();
    let module_clock = crate::timed::ModuleClock::default();
    let intrinsics = spec.camera.intrinsics(sc.camera.width_px, sc.camera.height_px);
    let robot_from_camera = spec.camera.robot_from_camera(sc.camera.pan_rad, sc.camera.tilt_rad);
    // What a navigator node would be set up with for this run, for
    // replaying its frames through one (`frames/frame_N_step.json`).
    let node = node_setup(sc, robot_from_camera);
    if let Ok(setup) = &node {
        dump::save_json(&opts.out_dir.join("navigator_setup.json"), setup)?;
    }
    let mut driver = match &opts.navigator {
        None => {
            let perception = crate::timed::timed(build_perception(sc, &truth)?, &module_clock);
            Driver::Local(Box::new(Navigator::new(
                robot_model(spec),
                sc.task.clone(),
                sc.navigator,
                perception,
            )?))
        }
        Some(link) => {
            if opts.record.any() {
                return Err(crate::link::LinkFailure::Setup(
                    "recordings need the navigator's debug record, which a node does not send: drop --record/--live or --navigator".into(),
                )
                .into());
            }
            Driver::Remote(
                Box::new(crate::link::RemoteNavigator::connect(link, node?)?),
                Box::new(oracle_modules(sc, &truth)),
            )
        }
    };
    // The navigator's last odometry and state, for steps without an answer.
    let mut last_odom = navigator::Pose2::default();
    let mut latency_rng = ChaCha8Rng::seed_from_u64(sc.seed ^ 0x1A7E_C0DE);
    let mut faults = FaultInjector::new(&sc.faults, sc.seed);
    // The last frame delivered, kept only when the camera may freeze on it.
    let mut frozen_frame: Option<Frame> = None;
    sim.set_watchdog_secs(sc.base.watchdog_secs);
    let frame_period = 1.0 / sc.camera.rate_hz;
    let world_from_odom = sc.start;

    let reach = match spec.tool {
        CleaningTool::Intake { max_m, .. } => max_m[0] - 0.01,
        CleaningTool::SideBrush { .. } => 0.0,
    };
    let reachable = if matches!(sc.task, Task::Sweep(_)) {
        reachable_litter(
            world,
            Vec2::new(sc.start.x_m as f32, sc.start.y_m as f32),
            spec.body_radius_m,
            reach,
        )
    } else {
        vec![false; world.litter.len()]
    };
    let wall_rects: Vec<OrientedRect> = world
        .walls
        .iter()
        .flat_map(|w| w.piece_rects().collect::<Vec<_>>())
        .collect();
    let protruding = protruding_footprints(world, spec.body_height_m + 0.05);
    // The truth under the obstacle memory in frame dumps.
    let solid = if matches!(opts.frames, FramePolicy::None) {
        Vec::new()
    } else {
        solid_footprints(world, &wall_rects, spec.body_height_m)
    };
    let side = match &sc.task {
        Task::WallFollow(w) => Some((w.side, w.offset_m)),
        Task::Sweep(_) => None,
    };

    let progress = if opts.progress {
        let pb = indicatif::ProgressBar::new((sc.time_limit_secs * 10.0) as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {elapsed_precise} [{bar:30}] sim {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        Some(pb)
    } else {
        None
    };

    let mut pending: VecDeque<(f64, WheelCommand)> = VecDeque::new();
    let mut next_frame_t = 0.0f64;
    let mut seq = 0u64;
    let mut render_ms = Vec::new();
    let mut nav_ms = Vec::new();
    let mut physics_secs = 0.0f64;
    let mut trajectory: Vec<TrajectorySample> = Vec::new();
    let mut state_names: Vec<String> = Vec::new();
    let mut trace: Vec<OffsetSample> = Vec::new();
    let mut collected_seen = 0usize;
    let mut collected_over_time = Vec::new();
    let mut last_state = String::new();
    let mut finished = false;
    let mut frames_dir_made = false;
    let mut last_collisions = 0usize;
    let mut last_cmd = WheelCommand::STOP;
    let mut interrupted = false;
    let mut since_turn_m = f64::INFINITY;
    let mut spare_rgb = navigator::RgbImage::default();
    let mut rss_over_time = Vec::new();
    let mut next_rss_t = 0.0;
    let mut last_pose = sc.start;
    let shading = sc.shading();
    let loop_start = Instant::now();
    let setup_secs = (loop_start - wall_start).as_secs_f64();
    let mut dump_render = crate::render::RenderedFrame::default();
    let mut scoring = SweepScoring::new(world, sim.litter(), sc.perception.oracle_litter_min_pixels);
    let mut recorder = if opts.record.any() {
        Some(crate::record::Recorder::start(
            &opts.record,
            &opts.out_dir,
            world,
            world_from_odom,
        )?)
    } else {
        None
    };
    let mut next_record_map_t = 0.0f64;

    // Wall-clock pace (real-time links, and any link while it is lost):
    // the wall time at which simulated time 0 would have been.
    let mut pace_origin: Option<(Instant, f64)> = None;
    while sim.time_secs() < sc.time_limit_secs - 1e-9 {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let t = sim.time_secs();
        if let Driver::Remote(r, _) = &mut driver {
            let paced = r.mode() == crate::link::LinkMode::RealTime || !r.is_up();
            if paced {
                let (wall0, t0) = *pace_origin.get_or_insert((Instant::now(), t));
                let due = wall0 + std::time::Duration::from_secs_f64((t - t0).max(0.0));
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            } else {
                pace_origin = None;
            }
            if r.mode() == crate::link::LinkMode::RealTime
                && let Some(rep) = r.poll(t)?
            {
                // Real time: the command applies as it arrives.
                sim.set_command(rep.output.command);
                last_cmd = rep.output.command;
                last_odom = rep.odom_from_robot;
            }
        }
        let at_frame = t + 1e-9 >= next_frame_t;
        let fate = if at_frame {
            next_frame_t += frame_period;
            faults.frame(t)
        } else {
            FrameFate::Lost
        };
        if at_frame && fate == FrameFate::Lost {
            // A frame the camera took and the link lost: the counter moves on.
            seq += 1;
        }
        if at_frame && fate != FrameFate::Lost {
            'frame: {
                let pose = sim.pose();
                let view = CameraView {
                    intrinsics,
                    world_from_camera: world_from_robot(&pose) * robot_from_camera,
                };
                // A frozen camera hands over its last image again, capture time and all.
                let frozen = match (fate, &frozen_frame) {
                    (FrameFate::Frozen, Some(f)) => Some(f.clone()),
                    _ => None,
                };
                let is_frozen = frozen.is_some();
                // The robot's clock counts whole nanoseconds, as ROS 2 stamps do.
                let robot_clock = navigator::frame::stamp_secs(navigator::frame::stamp_nanos(t));
                let mut frame = if let Some(f) = frozen {
                    f
                } else {
                    let r0 = Instant::now();
                    {
                        let mut gt = crate::oracle::lock(&truth);
                        renderer.render_shaded_into(&view, shading, &mut gt.frame)?;
                        gt.seq = seq;
                    }
                    render_ms.push(r0.elapsed().as_secs_f64() * 1e3);
                    let (rgb, depth) = {
                        let mut gt = crate::oracle::lock(&truth);
                        // The camera image moves into the frame (the oracles read only labels and
                        // depth); the frame's old buffer goes back to be rendered into next time.
                        let mut rgb = std::mem::take(&mut spare_rgb);
                        std::mem::swap(&mut rgb, &mut gt.frame.rgb);
                        sensor.apply_rgb(&mut rgb);
                        let depth = spec.camera.has_depth.then(|| {
                            let mut d = gt.frame.depth.clone();
                            sensor.apply_depth(&mut d);
                            d
                        });
                        (rgb, depth)
                    };
                    Frame {
                        seq,
                        stamp_secs: robot_clock,
                        rgb,
                        depth,
                        intrinsics,
                        robot_from_camera,
                    }
                };
                if !is_frozen && !sc.faults.frozen.is_empty() {
                    frozen_frame = Some(frame.clone());
                }
                let n0 = Instant::now();
                let encoders = faults.encoders(t, sim.encoders());
                let step = match &mut driver {
                    Driver::Local(nav) => {
                        let out = nav.step(SensorInput {
                            frame: &frame,
                            encoders,
                            now_secs: robot_clock,
                        })?;
                        Some(nav.step_report(&out))
                    }
                    Driver::Remote(remote, modules) => {
                        let perception = modules.run(&frame)?;
                        let now_nanos = navigator::frame::stamp_nanos(t);
                        let msgs = cleanbot_node::protocol::encode_step(&frame, &perception, encoders, now_nanos)
                            .map_err(|e| crate::link::LinkFailure::Failed(e.to_string()))?;
                        match remote.mode() {
                            crate::link::LinkMode::Lockstep => remote.step(&msgs, now_nanos, t)?,
                            crate::link::LinkMode::RealTime => {
                                remote.send_step(&msgs, now_nanos, t)?;
                                None
                            }
                        }
                    }
                };
                nav_ms.push(n0.elapsed().as_secs_f64() * 1e3);
                let latency = if sc.latency.jitter_secs > 0.0 {
                    sc.latency.mean_secs + latency_rng.random_range(-sc.latency.jitter_secs..=sc.latency.jitter_secs)
                } else {
                    sc.latency.mean_secs
                };
                let delay_secs = latency.max(0.0) + faults.command_delay_secs(t);
                let Some(step) = step else {
                    // No answer (a real-time link answers later, a lost link not
                    // at all): the wheels keep the last command until the base's
                    // watchdog stops them.
                    let state = match &driver {
                        Driver::Remote(r, _) if !r.is_up() => "link_lost",
                        _ => last_state.as_str(),
                    }
                    .to_string();
                    trajectory.push(TrajectorySample {
                        time_secs: t,
                        truth: pose,
                        odom_in_world: world_from_odom.compose(&last_odom),
                        command: last_cmd,
                        state_ix: state_index(&mut state_names, &state),
                    });
                    *report.state_time_secs.entry(state.clone()).or_insert(0.0) += frame_period;
                    last_state = state;
                    spare_rgb = frame.rgb;
                    seq += 1;
                    break 'frame;
                };
                let out = &step.output;
                pending.push_back((t + delay_secs, out.command));
                let odom = step.odom_from_robot;
                last_odom = odom;
                trajectory.push(TrajectorySample {
                    time_secs: t,
                    truth: pose,
                    odom_in_world: world_from_odom.compose(&odom),
                    command: last_cmd,
                    state_ix: state_index(&mut state_names, &out.state),
                });
                *report.state_time_secs.entry(out.state.clone()).or_insert(0.0) += frame_period;
                for a in &out.alerts {
                    report.alerts.push(AlertRecord {
                        time_secs: t,
                        kind: a.kind().into(),
                        class: a.class().name().into(),
                        detail: serde_json::to_value(a).unwrap_or_default(),
                    });
                }
                if step.refused.is_some() {
                    faults.log.frames_refused += 1;
                }
                // A refused frame saw nothing new: the truth is scored on the frames used.
                if step.refused.is_none() {
                    report.events.extend(scoring.frame(
                        t,
                        &pose,
                        &odom,
                        sim.litter(),
                        &crate::oracle::lock(&truth).frame.boxes,
                        &step,
                    ));
                }
                if let Some((side, _)) = side {
                    let (gap, straight) = wall_gap(&wall_rects, &protruding, &pose, side, spec.body_radius_m);
                    let f = step.follow.as_ref();
                    let following = out.state == "following";
                    if out.state == "corner_turn" {
                        since_turn_m = 0.0;
                    }
                    trace.push(OffsetSample {
                        time_secs: t,
                        desired_m: f.map(|f| f.desired_m),
                        true_m: gap,
                        estimated_m: f.and_then(|f| f.measured_m),
                        straight: straight && following && t > 1.0 && since_turn_m > 2.0,
                    });
                }
                // Frame dumps.
                let state_changed = out.state != last_state;
                let event = state_changed
                    || !step.sweep_events.is_empty()
                    || !out.alerts.is_empty()
                    || sim.collisions().len() != last_collisions
                    || seq == 0;
                let dump_now = match opts.frames {
                    FramePolicy::None => false,
                    FramePolicy::Every(n) => seq.is_multiple_of(n),
                    FramePolicy::Events => event,
                    FramePolicy::Window(a, b) => t >= a && t <= b,
                };
                if dump_now {
                    let dir = opts.out_dir.join("frames");
                    if !frames_dir_made {
                        std::fs::create_dir_all(&dir).map_err(|e| DumpError {
                            path: dir.display().to_string(),
                            reason: format!("cannot write: {e}"),
                        })?;
                        frames_dir_made = true;
                    }
                    if opts.raw_frames {
                        dump::save_rgb(&dir.join(format!("frame_{seq:06}_camera.png")), &frame.rgb)?;
                        if let Some(nav) = driver.local() {
                            dump::save_depth_mm16(&dir.join(format!("frame_{seq:06}_depth.png")), &nav.debug().depth)?;
                        }
                        dump::save_json(
                            &dir.join(format!("frame_{seq:06}_truth.json")),
                            &crate::oracle::lock(&truth).frame.boxes,
                        )?;
                        // What the navigator was given for the step and what it answered.
                        dump::save_json(
                            &dir.join(format!("frame_{seq:06}_step.json")),
                            &serde_json::json!({
                                "seq": seq,
                                "stamp_nanos": navigator::frame::stamp_nanos(frame.stamp_secs),
                                "now_nanos": navigator::frame::stamp_nanos(t),
                                "encoders": encoders,
                                "intrinsics": frame.intrinsics,
                                "command": out.command,
                                "state": out.state,
                            }),
                        )?;
                    }
                    if let Some(nav) = driver.local() {
                        let dbg = nav.debug();
                        let memory = crate::overlay::MemoryView {
                            free: nav.free_space(),
                            world_from_robot: pose,
                            footprints: &solid,
                        };
                        let memory = matches!(sc.task, Task::Sweep(_)).then_some(&memory);
                        let img = if shading == Shading::Textured {
                            crate::overlay::annotate(&frame, dbg, &crate::oracle::lock(&truth).frame, t, memory)
                        } else {
                            // The run renders untextured colour (nothing reads it); the dump shows
                            // the same view textured, without the sensor's noise, whose random
                            // stream stays the run's own.
                            renderer.render_shaded_into(&view, Shading::Textured, &mut dump_render)?;
                            std::mem::swap(&mut frame.rgb, &mut dump_render.rgb);
                            let img =
                                crate::overlay::annotate(&frame, dbg, &crate::oracle::lock(&truth).frame, t, memory);
                            std::mem::swap(&mut frame.rgb, &mut dump_render.rgb);
                            img
                        };
                        dump::save_rgb(&dir.join(format!("frame_{seq:06}.png")), &img)?;
                    } else {
                        // A node sends no debug record to draw: the frame as sent.
                        dump::save_rgb(&dir.join(format!("frame_{seq:06}.png")), &frame.rgb)?;
                    }
                }
                if let (Some(rec), Some(nav)) = (recorder.as_mut(), driver.local()) {
                    let dbg = nav.debug();
                    let with_map = t + 1e-9 >= next_record_map_t;
                    if with_map {
                        next_record_map_t = t + crate::record::REPEAT_SECS;
                    }
                    let r = record_frame(RecordInput {
                        frame: &frame,
                        dbg,
                        state: &out.state,
                        last_state: &last_state,
                        command: &out.command,
                        alerts: &out.alerts,
                        truth: &pose,
                        true_gap_m: trace.last().filter(|s| s.time_secs == t).and_then(|s| s.true_m),
                        litter_collected: collected_seen,
                        new_contacts: &sim.collisions()[last_collisions.min(sim.collisions().len())..],
                        render_ms: render_ms.last().copied(),
                        navigator_ms: nav_ms.last().copied(),
                        modules_ms: module_clock.latest(),
                        sweep: nav.sweep().filter(|_| with_map),
                    });
                    rec.frame(r);
                }
                last_state = out.state.clone();
                last_collisions = sim.collisions().len();
                spare_rgb = frame.rgb;
                seq += 1;
                if out.done {
                    finished = true;
                }
            }
        }
        while pending.front().is_some_and(|(at, _)| *at <= t + 1e-9) {
            if let Some((_, c)) = pending.pop_front() {
                sim.set_command(c);
                last_cmd = c;
            }
        }
        sim.set_extra_slip(faults.extra_slip(t));
        if t >= next_rss_t {
            if let Some(mb) = status_mb("VmRSS:") {
                // What the run keeps per frame for its report and plots (bytes in use).
                fn held<T>(v: &[T]) -> usize {
                    std::mem::size_of_val(v)
                }
                let retained = held(&trajectory)
                    + held(&trace)
                    + held(&render_ms)
                    + held(&nav_ms)
                    + held(&collected_over_time)
                    + held(&report.alerts)
                    + held(&report.events);
                rss_over_time.push(RssSample {
                    time_secs: t,
                    resident_mb: mb,
                    per_frame_records_mb: retained as f64 / (1024.0 * 1024.0),
                });
            }
            next_rss_t += 60.0;
        }
        let p0 = Instant::now();
        sim.step();
        let pose_now = sim.pose();
        since_turn_m += (pose_now.x_m - last_pose.x_m).hypot(pose_now.y_m - last_pose.y_m);
        last_pose = pose_now;
        physics_secs += p0.elapsed().as_secs_f64();
        // Collected litter disappears from the camera's view.
        let now_collected: Vec<(u32, f64)> = sim
            .litter()
            .iter()
            .filter_map(|l| l.collected_at_secs.map(|t| (l.instance, t)))
            .collect();
        if now_collected.len() != collected_seen {
            for (id, _) in &now_collected {
                renderer.set_litter_visible(*id, false);
            }
            if let Some(rec) = recorder.as_mut() {
                rec.collected(sim.time_secs(), now_collected.iter().map(|(id, _)| *id).collect());
            }
            collected_seen = now_collected.len();
            collected_over_time.push((sim.time_secs(), collected_seen));
        }
        if let Some(pb) = &progress
            && sim.steps().is_multiple_of(20)
        {
            let wall = wall_start.elapsed().as_secs_f64().max(1e-9);
            pb.set_position((sim.time_secs() * 10.0) as u64);
            let litter = if world.litter.is_empty() {
                String::new()
            } else {
                format!(", litter {collected_seen}/{}", world.litter.len())
            };
            pb.set_message(format!(
                "{:.1}/{:.0} s, RTF {:.1}x{litter}",
                sim.time_secs(),
                sc.time_limit_secs,
                sim.time_secs() / wall
            ));
        }
        if finished {
            break;
        }
    }
    if let Some(pb) = progress {
        pb.finish_and_clear();
    }
    let out0 = Instant::now();
    let loop_secs = (out0 - loop_start).as_secs_f64();

    // ---- measurements ----
    report.sim_time_secs = sim.time_secs();
    let (summary, link_timing) = match &driver {
        Driver::Local(nav) => (Some(nav.summary()), None),
        Driver::Remote(r, _) => {
            faults.log.link_lost_secs = r.lost_at().to_vec();
            faults.log.link_resumed_secs = r.resumed_at().to_vec();
            let summary = r.summary();
            if summary.is_none() {
                eprintln!("navigator link: no summary from the node (the link is down); the report has no map");
            }
            (summary, Some(r.timing()))
        }
    };
    let summary = summary.unwrap_or_default();
    faults.log.encoder_readings_refused = summary.odometry_rejected_readings;
    faults.log.watchdog_stops_secs = sim.watchdog_stops_secs().to_vec();
    report.faults = faults.log;
    report.frames = seq;
    report.physics_steps = sim.steps();
    report.path_length_m = sim.path_length_m();
    report.collisions = sim.collisions().to_vec();
    report.contact_time_secs = sim.contact_time_secs();
    report.max_penetration_m = f64::from(sim.max_penetration_m());
    if let Some(last) = trajectory.last() {
        report.final_odometry_error_m =
            (last.truth.x_m - last.odom_in_world.x_m).hypot(last.truth.y_m - last.odom_in_world.y_m);
    }
    let mut criteria = Vec::new();
    let (sightings, targeted, blocks) = scoring.finish();
    if matches!(sc.task, Task::Sweep(_)) {
        let items: Vec<LitterItem> = sim
            .litter()
            .iter()
            .zip(&reachable)
            .zip(&sightings)
            .zip(&targeted)
            .map(|(((l, r), s), h)| LitterItem {
                instance: l.instance,
                class: l.class.name().into(),
                x_m: l.x_m,
                y_m: l.y_m,
                reachable: *r,
                collected_at_secs: l.collected_at_secs,
                sightings: *s,
                missed: (*r && l.collected_at_secs.is_none()).then(|| s.miss_reason()),
                targeted: *h,
            })
            .collect();
        let mut missed = MissedLitter::default();
        for reason in items.iter().filter_map(|i| i.missed) {
            missed.add(reason);
        }
        let n_reach = items.iter().filter(|i| i.reachable).count();
        let collected_reachable = items
            .iter()
            .filter(|i| i.reachable && i.collected_at_secs.is_some())
            .count();
        let share = if n_reach == 0 {
            1.0
        } else {
            collected_reachable as f64 / n_reach as f64
        };
        if let Some(min) = sc.criteria.min_litter_share {
            criteria.push(CriterionResult::at_least("litter_share_of_reachable", share, min));
        }
        report.litter = Some(LitterReport {
            total: items.len(),
            reachable: n_reach,
            collected: items.iter().filter(|i| i.collected_at_secs.is_some()).count(),
            collected_reachable,
            share_of_reachable: share,
            in_view: sightings.iter().filter(|s| s.frames_in_view > 0).count(),
            detected: sightings.iter().filter(|s| s.frames_detected > 0).count(),
            missed,
            collected_over_time,
            items,
        });
    }
    if matches!(sc.task, Task::Sweep(_)) {
        report.blocks = Some(blocks);
        report.map = summary.map.as_ref().map(|m| map_report(world, m, &world_from_odom));
    }
    if let (Some((side, nominal)), Task::WallFollow(cfg)) = (side, &sc.task) {
        let err_straight: Vec<f64> = trace
            .iter()
            .filter(|s| s.straight)
            .filter_map(|s| s.true_m.map(|g| g - nominal))
            .collect();
        let err_all: Vec<f64> = trace.iter().filter_map(|s| s.true_m.map(|g| g - nominal)).collect();
        let est: Vec<f64> = trace.iter().filter_map(|s| Some(s.estimated_m? - s.true_m?)).collect();
        let distance = summary.travelled_along_wall_m.unwrap_or(0.0);
        let straight = Stats::of(&err_straight);
        if let Some(b) = sc.criteria.max_offset_rms_m {
            criteria.push(CriterionResult::at_most(
                "offset_rms_m",
                if straight.count > 0 { straight.rms } else { f64::NAN },
                b,
            ));
        }
        if let Some(b) = sc.criteria.max_offset_error_m {
            criteria.push(CriterionResult::at_most(
                "offset_max_error_m",
                if straight.count > 0 { straight.max_abs } else { f64::NAN },
                b,
            ));
        }
        if let Some(b) = sc.criteria.min_distance_m {
            criteria.push(CriterionResult::at_least("distance_along_wall_m", distance, b));
        }
        report.wall_follow = Some(WallFollowReport {
            side: format!("{side:?}").to_lowercase(),
            nominal_offset_m: nominal,
            distance_along_wall_m: distance,
            finished,
            offset_error_straight: straight,
            offset_error_all: Stats::of(&err_all),
            estimate_error: Stats::of(&est),
            trace: trace.clone(),
        });
        let _ = cfg;
    }
    if let Some(max) = sc.criteria.max_collisions {
        criteria.push(CriterionResult::at_most(
            "collisions",
            report.collisions.len() as f64,
            f64::from(max),
        ));
    }
    if sc.criteria.must_finish {
        criteria.push(CriterionResult::at_least(
            "finished",
            if finished { 1.0 } else { 0.0 },
            1.0,
        ));
    }
    for req in &sc.criteria.required_alerts {
        let n = report
            .alerts
            .iter()
            .filter(|a| a.kind == req.kind && req.class.is_none_or(|c| a.class == c.name()))
            .count();
        let name = match req.class {
            Some(c) => format!("alert:{}:{}", req.kind, c.name()),
            None => format!("alert:{}", req.kind),
        };
        criteria.push(CriterionResult::at_least(&name, n as f64, 1.0));
    }
    report.passed = !interrupted && criteria.iter().all(|c| c.passed);
    report.criteria = criteria;
    report.status = if interrupted {
        "interrupted".into()
    } else if report.passed {
        "passed".into()
    } else {
        "failed".into()
    };
    if let Some(mut rec) = recorder {
        use crate::record::LogLevel;
        for c in &report.criteria {
            rec.log(
                report.sim_time_secs,
                if c.passed { LogLevel::Info } else { LogLevel::Error },
                format!(
                    "{} {}: {:.4} {} {:.4}",
                    if c.passed { "ok" } else { "FAIL" },
                    c.name,
                    c.measured,
                    c.comparison,
                    c.bound
                ),
            );
        }
        rec.log(
            report.sim_time_secs,
            if report.passed { LogLevel::Info } else { LogLevel::Error },
            format!("run {}", report.status),
        );
        rec.finish(report.sim_time_secs)?;
    }

    // ---- outputs ----
    let mut csv =
        String::from("time_secs,x_m,y_m,yaw_rad,odom_x_m,odom_y_m,odom_yaw_rad,v_cmd_mps,w_cmd_radps,state\n");
    for s in &trajectory {
        csv.push_str(&format!(
            "{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{}\n",
            s.time_secs,
            s.truth.x_m,
            s.truth.y_m,
            s.truth.yaw_rad,
            s.odom_in_world.x_m,
            s.odom_in_world.y_m,
            s.odom_in_world.yaw_rad,
            s.command.v_mps,
            s.command.w_radps,
            state_names.get(usize::from(s.state_ix)).map_or("", String::as_str)
        ));
    }
    dump::write_atomic(&opts.out_dir.join("trajectory.csv"), csv.as_bytes())?;
    let missed: Vec<_> = report
        .litter
        .as_ref()
        .map(|l| l.items.iter().map(|i| i.missed).collect())
        .unwrap_or_default();
    let map = crate::plot::map(
        world,
        &trajectory,
        sim.litter(),
        &reachable,
        &missed,
        sim.collisions(),
        &report.alerts,
        &report.events,
        side.map(|s| s.0),
    );
    dump::save_rgb(&opts.out_dir.join("map.png"), &map)?;
    if let Some(map) = &summary.map {
        let img = crate::plot::nav_map(world, map, &summary, &world_from_odom, &trajectory);
        dump::save_rgb(&opts.out_dir.join("nav_map.png"), &img)?;
    }
    if let Some(wf) = &report.wall_follow {
        let img = crate::plot::dl_plot(wf, &report.alerts);
        dump::save_rgb(&opts.out_dir.join("dl.png"), &img)?;
    }
    let wall = wall_start.elapsed().as_secs_f64();
    report.timing = Timing {
        wall_time_secs: wall,
        real_time_factor: report.sim_time_secs / wall.max(1e-9),
        loop_real_time_factor: report.sim_time_secs / loop_secs.max(1e-9),
        setup_ms: setup_secs * 1e3,
        render_ms: Stats::of(&render_ms),
        navigator_ms: Stats::of(&nav_ms),
        perception_ms: module_clock
            .samples()
            .into_iter()
            .map(|(module, ms)| (module.to_string(), Stats::of(&ms)))
            .collect(),
        physics_ms_per_sim_sec: physics_secs * 1e3 / report.sim_time_secs.max(1e-9),
        output_ms: out0.elapsed().as_secs_f64() * 1e3,
        adapter: report.timing.adapter.clone(),
        peak_rss_mb: peak_rss_mb(),
        rss_mb_over_time: rss_over_time,
        link: link_timing,
    };
    write_report(opts, report)?;
    Ok(())
}

/// What a recorded frame is made from.
struct RecordInput<'a> {
    frame: &'a Frame,
    dbg: &'a navigator::navigator::DebugRecord,
    state: &'a str,
    last_state: &'a str,
    command: &'a WheelCommand,
    alerts: &'a [navigator::wallfollow::Alert],
    truth: &'a navigator::Pose2,
    true_gap_m: Option<f64>,
    litter_collected: usize,
    new_contacts: &'a [crate::physics::CollisionEvent],
    render_ms: Option<f64>,
    navigator_ms: Option<f64>,
    modules_ms: std::collections::BTreeMap<&'static str, f64>,
    /// The sweep, when this frame's record carries its map and path.
    sweep: Option<&'a navigator::sweep::SweepBehavior>,
}

/// One frame for the recorder: what the navigator got, decided and drew,
/// in the recorder's own types.
fn record_frame(r: RecordInput<'_>) -> crate::record::FrameRecord {
    use crate::record::{DrawnBox, FrameRecord, GridSnapshot, LogLevel};
    let (frame, dbg, t) = (r.frame, r.dbg, r.frame.stamp_secs);
    let cam = frame.camera();
    let boxes = |v: Vec<([f32; 4], &str, f32)>| -> Vec<DrawnBox> {
        v.into_iter()
            .map(|(bbox, class, score)| DrawnBox {
                bbox,
                class: class.to_string(),
                score,
            })
            .collect()
    };
    let b4 = |b: &navigator::perception::BoundingBox| [b.x_min, b.y_min, b.x_max, b.y_max];
    let litter = boxes(
        dbg.litter
            .iter()
            .map(|d| (b4(&d.bbox), d.class.name(), d.score))
            .collect(),
    );
    let wall_objects = boxes(
        dbg.wall_objects
            .iter()
            .map(|d| (b4(&d.bbox), d.class.name(), d.score))
            .collect(),
    );
    let follow = dbg.follow.as_ref();
    let separation_line = follow.and_then(|f| f.line).map(|l| (l.image_p0, l.image_p1));
    let goal_point_px = follow
        .and_then(|f| f.goal_point_robot)
        .and_then(|g| cam.project_robot_point(glam::Vec3::new(g[0] as f32, g[1] as f32, 0.0)))
        .map(|p| [p.x, p.y]);
    let free_direction_px = dbg
        .free_direction
        .and_then(|fd| crate::overlay::free_direction_px(&cam, &fd));
    let metrics = serde_json::json!({
        "seq": frame.seq,
        "state": r.state,
        "dl_m": follow.map(|f| f.desired_offset_m),
        "wall_gap_true_m": r.true_gap_m,
        "wall_gap_estimated_m": follow.and_then(|f| f.measured_offset_m),
        "v_cmd_mps": r.command.v_mps,
        "w_cmd_radps": r.command.w_radps,
        "left_wheel_radps": r.command.left_wheel_radps,
        "right_wheel_radps": r.command.right_wheel_radps,
        "litter_collected": r.litter_collected,
        "front_clearance_m": dbg.front_clearance_m,
        "safety_limited_mps": dbg.safety_limited_mps,
        "truth": { "x_m": r.truth.x_m, "y_m": r.truth.y_m, "yaw_rad": r.truth.yaw_rad },
        "odometry": {
            "x_m": dbg.odometry.odom_from_robot.x_m,
            "y_m": dbg.odometry.odom_from_robot.y_m,
            "yaw_rad": dbg.odometry.odom_from_robot.yaw_rad,
        },
    });
    let timing = serde_json::json!({
        "render_ms": r.render_ms,
        "navigator_ms": r.navigator_ms,
        "perception_ms": r.modules_ms,
    });
    let mut logs = Vec::new();
    if r.state != r.last_state {
        let from = if r.last_state.is_empty() { "start" } else { r.last_state };
        logs.push((LogLevel::Info, format!("state {from} -> {}", r.state)));
    }
    for a in r.alerts {
        logs.push((LogLevel::Warning, format!("alert {} ({})", a.kind(), a.class().name())));
    }
    for e in &dbg.sweep_events {
        logs.push((
            LogLevel::Info,
            serde_json::to_string(e).unwrap_or_else(|_| format!("{e:?}")),
        ));
    }
    for c in r.new_contacts {
        logs.push((LogLevel::Error, format!("contact with {}", c.name)));
    }
    if let Some(why) = &dbg.refused {
        logs.push((LogLevel::Warning, format!("frame refused: {why:?}")));
    }
    let (grid, path_odom) = match r.sweep {
        Some(sweep) => {
            // The map's cells as the navigator reports them (0 free, 100
            // occupied, 255 never seen: foxglove.Grid's values too).
            let m = navigator::telemetry::MapSnapshot::of(sweep.map());
            let ((x0, y0), w, h) = m.bounds();
            (
                Some(GridSnapshot {
                    origin_m: [f64::from(x0) * m.cell_m, f64::from(y0) * m.cell_m],
                    cell_m: m.cell_m,
                    width: w as u32,
                    height: h as u32,
                    cells: m.cells,
                }),
                Some(sweep.path().to_vec()),
            )
        }
        None => (None, None),
    };
    FrameRecord {
        time_secs: t,
        seq: frame.seq,
        rgb: frame.rgb.clone(),
        depth: dbg.depth.clone(),
        intrinsics: frame.intrinsics,
        robot_from_camera: frame.robot_from_camera,
        truth: *r.truth,
        odom_from_robot: dbg.odometry.odom_from_robot,
        litter,
        wall_objects,
        separation_line,
        goal_point_px,
        free_direction_px,
        metrics,
        timing,
        logs,
        grid,
        path_odom,
    }
}
