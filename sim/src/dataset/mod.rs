//! Synthetic datasets for learned perception: `sim dataset <spec.toml> --out DIR`.
//!
//! Each scene is a randomised world (see [`scenegen`]); each frame a camera
//! pose around one of the robots' mounts (free poses, poses looking at
//! litter, poses following a wall), rendered with its ground truth and the
//! frame just before it (a small motion earlier) for the RGB-Delta channel.
//! Scenes go to train/val/test 6:2:2, so no scene is in two splits.
//!
//! Layout of the output folder:
//! ```text
//! dataset.json                 manifest: spec, seed, counts, "complete"
//! <split>/rgb/<id>.png         colour (with sensor noise when the frame has it)
//! <split>/prev/<id>.png        the previous frame (same noise model)
//! <split>/depth/<id>.png       16-bit depth in millimetres (0 = nothing)
//! <split>/seg/<id>.png         8-bit wall/floor/other: 0 other, 1 wall, 2 floor
//! <split>/instance/<id>.png    16-bit instance ids
//! <split>/meta/<id>.json       pose, camera, boxes, free-direction ground truth
//! <split>/frames.jsonl         all metadata, one line per frame (at the end)
//! <split>/litter_coco.json     COCO detection labels, litter classes (at the end)
//! <split>/wall_objects_coco.json  COCO labels, the 8 wall-object classes (at the end)
//! ```
//! Frames are written as they are rendered (a writer thread encodes PNGs
//! behind a bounded queue, so memory stays flat); each frame's metadata is
//! written last, so `--resume` regenerates exactly the frames that are
//! missing. `dataset.json` says `"complete": false` until the COCO files and
//! `frames.jsonl` are assembled.

pub mod scenegen;

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use glam::Vec2;
use navigator::perception::{LitterClass, WallObjectClass};
use navigator::{CameraModel, Pose2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::render::{CameraView, Gpu, RenderedFrame, Renderer};
use crate::robot::RobotSpec;
use crate::sensor::{SensorConfig, SensorModel, world_from_robot};
use crate::world::{LoadError, World};
use scenegen::SceneParams;

/// A dataset specification (`sim dataset <spec.toml>`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    pub name: String,
    #[serde(default)]
    pub seed: u64,
    pub scenes: u32,
    pub frames_per_scene: u32,
    #[serde(default = "default_w")]
    pub width_px: u32,
    #[serde(default = "default_h")]
    pub height_px: u32,
    /// Robots whose camera mounts poses are sampled around, with weights.
    #[serde(default = "default_robots")]
    pub robots: Vec<(String, f64)>,
    /// Share of frames with sensor noise (exposure, RGB noise).
    #[serde(default = "default_noise")]
    pub noise_share: f64,
    /// Largest motion between the previous frame and this one.
    #[serde(default = "default_motion")]
    pub max_motion_m: f64,
    #[serde(default = "default_turn")]
    pub max_turn_rad: f64,
    /// Train/val/test shares of scenes.
    #[serde(default = "default_split")]
    pub split: [f64; 3],
    /// Boxes with fewer visible pixels are not labelled.
    #[serde(default = "default_min_px")]
    pub min_box_pixels: u32,
    #[serde(default)]
    pub scenes_params: SceneParams,
    /// Share of frames aimed through a doorway (a gap between two wall
    /// pieces) from either side, where the world has one. 0 (the default)
    /// draws nothing, so specs without it sample the same poses as before.
    #[serde(default)]
    pub doorway_view_share: f64,
    /// Use these world files (relative to the spec) instead of random scenes:
    /// scene `i` is world `i mod n`, its litter scattered with its own seed.
    /// For evaluating on worlds the networks never saw.
    #[serde(default)]
    pub worlds: Vec<PathBuf>,
}

fn default_w() -> u32 {
    320
}
fn default_h() -> u32 {
    240
}
fn default_robots() -> Vec<(String, f64)> {
    vec![("turtlebot2".into(), 1.0), ("hsr".into(), 1.0)]
}
fn default_noise() -> f64 {
    0.5
}
fn default_motion() -> f64 {
    0.04
}
fn default_turn() -> f64 {
    0.06
}
fn default_split() -> [f64; 3] {
    [0.6, 0.2, 0.2]
}
fn default_min_px() -> u32 {
    12
}

impl DatasetSpec {
    pub fn from_file(path: &Path) -> Result<DatasetSpec, LoadError> {
        let text = crate::assets::read_text(path).map_err(|cause| LoadError::Io {
            file: path.to_path_buf(),
            cause,
        })?;
        DatasetSpec::from_str(&text, path)
    }

    /// A spec from its text; `path` names it in errors and anchors its
    /// relative world paths.
    pub fn from_str(text: &str, path: &Path) -> Result<DatasetSpec, LoadError> {
        let mut spec: DatasetSpec = crate::world::parse_toml(path, text)?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        for (i, w) in spec.worlds.iter_mut().enumerate() {
            let resolved = base.join(&*w);
            World::from_file(&resolved, 0)
                .map_err(|e| LoadError::invalid(path, format!("worlds[{i}]"), e.to_string()))?;
            *w = resolved;
        }
        let err = |f: &str, r: String| LoadError::invalid(path, f, r);
        if spec.scenes == 0 || spec.frames_per_scene == 0 {
            return Err(err("scenes", "scenes and frames_per_scene must be positive".into()));
        }
        if !(8..=2048).contains(&spec.width_px) || !(8..=2048).contains(&spec.height_px) {
            return Err(err("width_px", "resolution must lie in 8..=2048".into()));
        }
        if spec.robots.is_empty() || spec.robots.iter().any(|(_, w)| !(w.is_finite() && *w >= 0.0)) {
            return Err(err(
                "robots",
                "give at least one [name, weight] with a non-negative weight".into(),
            ));
        }
        for (i, (name, _)) in spec.robots.iter().enumerate() {
            if RobotSpec::builtin(name).is_none() {
                return Err(err(&format!("robots[{i}]"), format!("unknown robot `{name}`")));
            }
        }
        let s: f64 = spec.split.iter().sum();
        if spec.split.iter().any(|x| *x < 0.0) || (s - 1.0).abs() > 1e-6 {
            return Err(err(
                "split",
                format!(
                    "train/val/test shares must be non-negative and sum to 1, got {:?}",
                    spec.split
                ),
            ));
        }
        if !(0.0..=1.0).contains(&spec.noise_share) {
            return Err(err("noise_share", "must lie in 0..=1".into()));
        }
        if !(0.0..=0.25).contains(&spec.doorway_view_share) {
            return Err(err(
                "doorway_view_share",
                "must lie in 0..=0.25 (it takes its share from the free-roaming poses)".into(),
            ));
        }
        if u64::from(spec.scenes) * u64::from(spec.frames_per_scene) > 10_000_000 || spec.scenes > 1_000_000 {
            return Err(err(
                "scenes",
                "at most 1000000 scenes and 10000000 frames in a dataset".into(),
            ));
        }
        if !(spec.max_motion_m > 0.0 && spec.max_motion_m <= 1.0) {
            return Err(err(
                "max_motion_m",
                format!("must lie in (0, 1] m, got {}", spec.max_motion_m),
            ));
        }
        if !(spec.max_turn_rad > 0.0 && spec.max_turn_rad <= std::f64::consts::PI) {
            return Err(err(
                "max_turn_rad",
                format!("must lie in (0, pi] rad, got {}", spec.max_turn_rad),
            ));
        }
        let sp = &spec.scenes_params;
        let span = |f: &str, r: [f64; 2], lo: f64, hi: f64| -> Result<(), LoadError> {
            if lo <= r[0] && r[0] <= r[1] && r[1] <= hi {
                Ok(())
            } else {
                Err(err(
                    &format!("scenes_params.{f}"),
                    format!("must be [min, max] with {lo} <= min <= max <= {hi}, got {r:?}"),
                ))
            }
        };
        span("room_size_m", sp.room_size_m, 2.0, 30.0)?;
        span("corridor_width_m", sp.corridor_width_m, 1.0, 6.0)?;
        span("corridor_length_m", sp.corridor_length_m, 2.0, 50.0)?;
        // Doors stand 2.15 m tall.
        span("wall_height_m", sp.wall_height_m, 2.25, 10.0)?;
        span("ambient", sp.ambient, 0.0, 1.0)?;
        span("light_intensity", sp.light_intensity, 0.0, 50.0)?;
        let count = |f: &str, r: [u32; 2], hi: u32| -> Result<(), LoadError> {
            if r[0] <= r[1] && r[1] <= hi {
                Ok(())
            } else {
                Err(err(
                    &format!("scenes_params.{f}"),
                    format!("must be [min, max] with min <= max <= {hi}, got {r:?}"),
                ))
            }
        };
        count("fixtures", sp.fixtures, 50)?;
        count("obstacles", sp.obstacles, 30)?;
        count("litter", sp.litter, 100)?;
        count("lights", sp.lights, 10)?;
        for (f, v) in [
            ("corridor_share", sp.corridor_share),
            ("l_shape_share", sp.l_shape_share),
            ("random_colour_share", sp.random_colour_share),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(err(
                    &format!("scenes_params.{f}"),
                    format!("must lie in 0..=1, got {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&sp.partition_share) {
            return Err(err("scenes_params.partition_share", "must lie in 0..=1".into()));
        }
        if !(sp.doorway_width_m[0] > 0.0 && sp.doorway_width_m[1] >= sp.doorway_width_m[0]) {
            return Err(err(
                "scenes_params.doorway_width_m",
                "must be [min, max] with 0 < min <= max".into(),
            ));
        }
        Ok(spec)
    }

    /// Scene index -> split name, by a seeded shuffle of scene indices.
    pub fn split_of_scenes(&self) -> Vec<&'static str> {
        let n = self.scenes as usize;
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x5711_7000);
        for i in (1..n).rev() {
            let j = rng.random_range(0..=i);
            order.swap(i, j);
        }
        let n_train = (self.split[0] * n as f64).round() as usize;
        let n_val = (self.split[1] * n as f64).round() as usize;
        let mut out = vec!["train"; n];
        for (rank, &scene) in order.iter().enumerate() {
            out[scene] = if rank < n_train {
                "train"
            } else if rank < n_train + n_val {
                "val"
            } else {
                "test"
            };
        }
        out
    }
}

/// One labelled box in a frame's metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxLabel {
    pub instance: u32,
    /// Fine semantic class name.
    pub semantic: String,
    /// `[x, y, w, h]` in pixels (COCO convention).
    pub bbox: [f32; 4],
    pub pixels: u32,
    pub truncated: bool,
}

/// Ground truth of the most open direction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FreeDirectionLabel {
    pub bearing_rad: f32,
    pub free_m: f32,
}

/// Everything known about one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    pub id: String,
    pub scene: u32,
    pub split: String,
    pub robot: String,
    pub pose: [f64; 3],
    pub prev_pose: [f64; 3],
    pub pan_rad: f32,
    pub tilt_rad: f32,
    pub intrinsics: navigator::CameraIntrinsics,
    pub camera_height_m: f32,
    pub noise: bool,
    pub exposure: f32,
    pub litter: Vec<(LitterClass, BoxLabel)>,
    pub wall_objects: Vec<(WallObjectClass, BoxLabel)>,
    pub free_direction: Option<FreeDirectionLabel>,
}

impl FrameMeta {
    pub fn camera(&self) -> CameraModel {
        CameraModel {
            intrinsics: self.intrinsics,
            robot_from_camera: navigator::geometry::robot_from_camera_pan_tilt(
                glam::Vec3::new(0.0, 0.0, self.camera_height_m),
                self.pan_rad,
                self.tilt_rad,
            ),
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
pub struct Manifest {
    pub name: String,
    pub complete: bool,
    pub spec: DatasetSpec,
    pub frames_total: u64,
    pub frames_written: u64,
    pub frames_per_split: std::collections::BTreeMap<String, u64>,
    pub version: String,
    pub seconds: f64,
}

struct FrameFiles {
    dir: PathBuf,
    id: String,
    rgb: navigator::RgbImage,
    prev: navigator::RgbImage,
    frame: RenderedFrame,
    meta: FrameMeta,
}

fn write_frame(f: FrameFiles) -> Result<()> {
    use crate::dump;
    let p = |sub: &str| f.dir.join(sub).join(format!("{}.png", f.id));
    dump::save_rgb(&p("rgb"), &f.rgb)?;
    dump::save_rgb(&p("prev"), &f.prev)?;
    dump::save_depth_mm16(&p("depth"), &f.frame.depth)?;
    let seg: Vec<u8> = f
        .frame
        .semantic
        .pixels()
        .iter()
        .map(|c| {
            crate::world::SemanticClass::from_u8(*c)
                .map(|c| c.seg_class() as u8)
                .unwrap_or(0)
        })
        .collect();
    dump::save_gray8(&p("seg"), f.frame.semantic.width(), f.frame.semantic.height(), seg)?;
    let inst: Vec<u16> = f
        .frame
        .instance
        .pixels()
        .iter()
        .map(|i| (*i).min(65535) as u16)
        .collect();
    dump::save_gray16(
        &p("instance"),
        f.frame.instance.width(),
        f.frame.instance.height(),
        inst,
    )?;
    let meta = serde_json::to_vec(&f.meta)?;
    dump::write_atomic(&f.dir.join("meta").join(format!("{}.json", f.id)), &meta)?;
    Ok(())
}

/// A collision-free spot on the floor.
fn free_spot(world: &World, rng: &mut ChaCha8Rng, clearance_m: f32) -> Option<Vec2> {
    let (lo, hi) = world.bounds();
    let blockers = world.blocking_footprints();
    for _ in 0..400 {
        let p = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
        if world.on_floor(p) && blockers.iter().all(|b| b.signed_distance(p) >= clearance_m) {
            return Some(p);
        }
    }
    None
}

fn pose_ok(world: &World, p: Vec2, clearance_m: f32) -> bool {
    world.on_floor(p)
        && world
            .blocking_footprints()
            .iter()
            .all(|b| b.signed_distance(p) >= clearance_m)
}

/// A gap between the ends of two wall pieces in line with each other.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Doorway {
    pub centre: Vec2,
    /// Unit vector along the wall line.
    pub along: Vec2,
    pub width_m: f32,
}

/// The world's doorways: pairs of solid wall-piece ends, 0.5-2 m apart,
/// facing each other on one line (room-outline openings and gaps between
/// interior walls alike), with nothing across the gap.
pub fn doorways(world: &World) -> Vec<Doorway> {
    // (end point, outward direction along the wall, piece id)
    let mut ends: Vec<(Vec2, Vec2, usize)> = Vec::new();
    let mut piece = 0;
    for w in &world.walls {
        let d = w.direction();
        for &(a, b) in &w.solid {
            ends.push((w.start + d * a, -d, piece));
            ends.push((w.start + d * b, d, piece));
            piece += 1;
        }
    }
    let pieces: Vec<_> = world.walls.iter().flat_map(|w| w.piece_rects()).collect();
    let mut out: Vec<Doorway> = Vec::new();
    for (i, &(p, dp, k)) in ends.iter().enumerate() {
        for &(q, dq, l) in &ends[i + 1..] {
            let gap = q - p;
            let width = gap.length();
            if k == l || !(0.5..=2.0).contains(&width) {
                continue;
            }
            let u = gap / width;
            if dp.dot(u) < 0.999 || dq.dot(-u) < 0.999 {
                continue;
            }
            let open = [0.2f32, 0.5, 0.8]
                .iter()
                .all(|t| pieces.iter().all(|r| r.signed_distance(p + gap * *t) >= 0.05));
            let centre = 0.5 * (p + q);
            if open && out.iter().all(|o| o.centre.distance(centre) > 0.1) {
                out.push(Doorway {
                    centre,
                    along: u,
                    width_m: width,
                });
            }
        }
    }
    out
}

/// Samples a camera pose: free-roaming, looking at litter, looking at a wall
/// fixture, following a wall, or (`doorway_share` of the poses, taken from
/// the free-roaming ones) looking through a doorway.
fn sample_pose(
    world: &World,
    robot: &RobotSpec,
    doorways: &[Doorway],
    doorway_share: f64,
    rng: &mut ChaCha8Rng,
) -> Option<(Pose2, f32, f32)> {
    let r = robot.body_radius_m + 0.03;
    let hsr = robot.camera.has_depth;
    let mode = rng.random_range(0.0..1.0);
    for _ in 0..60 {
        let (pose, pan, tilt) = if doorway_share > 0.0 && mode >= 1.0 - doorway_share && !doorways.is_empty() {
            // From 0.6..3.5 m on either side, aimed at the doorway.
            let door = &doorways[rng.random_range(0..doorways.len())];
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let a = rng.random_range(-0.6..0.6f32);
            let d = rng.random_range(0.6..3.5f32);
            let normal = door.along.perp() * side;
            let c = door.centre + (normal * a.cos() + door.along * a.sin()) * d;
            let target = door.centre + door.along * rng.random_range(-0.3..0.3f32) * door.width_m;
            let yaw = (target - c).to_angle() + rng.random_range(-0.2..0.2);
            let pan = if hsr { rng.random_range(-0.3..0.3) } else { 0.0 };
            let tilt = if hsr {
                rng.random_range(-0.6..-0.15)
            } else {
                robot.camera.tilt_rad + rng.random_range(-0.12..0.12)
            };
            (Pose2::new(f64::from(c.x), f64::from(c.y), f64::from(yaw)), pan, tilt)
        } else if (0.35..0.55).contains(&mode) && !world.fixtures.is_empty() {
            // Looking at a wall fixture from 0.8..3 m, the camera aimed near its height.
            let f = &world.fixtures[rng.random_range(0..world.fixtures.len())];
            let d = rng.random_range(0.8..3.0f32);
            let a = rng.random_range(-1.0..1.0f32);
            let c = f.face_center + (f.normal * a.cos() + f.along_dir * a.sin()) * d;
            let yaw = (f.face_center - c).to_angle() + rng.random_range(-0.3..0.3);
            let mid = f.mount_height_m + 0.5 * f.height_m;
            let aim = ((mid - robot.camera.position_m.z) / d).atan();
            let tilt = if hsr {
                (aim + rng.random_range(-0.2..0.2)).clamp(-1.2, 0.4)
            } else {
                robot.camera.tilt_rad + rng.random_range(-0.12..0.2)
            };
            (Pose2::new(f64::from(c.x), f64::from(c.y), f64::from(yaw)), 0.0, tilt)
        } else if mode < 0.35 && !world.litter.is_empty() {
            // Looking at a litter item from 0.5..3 m.
            let l = &world.litter[rng.random_range(0..world.litter.len())];
            let d = rng.random_range(0.5..3.0f32);
            let a = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            let c = l.position + Vec2::from_angle(a) * d;
            let yaw = (l.position - c).to_angle() + rng.random_range(-0.35..0.35);
            let tilt = if hsr {
                rng.random_range(-0.8..-0.3)
            } else {
                robot.camera.tilt_rad + rng.random_range(-0.12..0.12)
            };
            (Pose2::new(f64::from(c.x), f64::from(c.y), f64::from(yaw)), 0.0, tilt)
        } else if mode < 0.75 && !world.walls.is_empty() {
            // Following a wall: beside it, heading along it, the head turned towards it.
            let w = &world.walls[rng.random_range(0..world.walls.len())];
            let dir = w.direction();
            let s = rng.random_range(0.1..0.9f32);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let off = 0.5 * w.thickness_m + robot.body_radius_m + rng.random_range(0.1..0.6);
            let c = w.start + (w.end - w.start) * s + dir.perp() * side * off;
            let forward = if rng.random_bool(0.5) { dir } else { -dir };
            let yaw = forward.to_angle() + rng.random_range(-0.25..0.25);
            // Which side of the robot the wall is on decides the pan direction.
            let wall_left = forward.perp().dot(-dir.perp() * side) > 0.0;
            let pan = if hsr {
                (if wall_left { 1.0 } else { -1.0 }) * rng.random_range(0.2..0.7)
            } else {
                0.0
            };
            let tilt = if hsr {
                rng.random_range(-0.65..-0.3)
            } else {
                robot.camera.tilt_rad + rng.random_range(-0.12..0.12)
            };
            (Pose2::new(f64::from(c.x), f64::from(c.y), f64::from(yaw)), pan, tilt)
        } else {
            let c = free_spot(world, rng, r)?;
            let pan = if hsr { rng.random_range(-0.8..0.8) } else { 0.0 };
            let tilt = if hsr {
                rng.random_range(-0.7..-0.15)
            } else {
                robot.camera.tilt_rad + rng.random_range(-0.15..0.15)
            };
            (
                Pose2::new(
                    f64::from(c.x),
                    f64::from(c.y),
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                ),
                pan,
                tilt,
            )
        };
        if pose_ok(world, Vec2::new(pose.x_m as f32, pose.y_m as f32), r) {
            return Some((pose, pan, tilt));
        }
    }
    None
}

/// Renders and writes a dataset. Returns the manifest.
pub fn generate(spec: &DatasetSpec, out: &Path, resume: bool, progress: bool, stop: &AtomicBool) -> Result<Manifest> {
    let t0 = Instant::now();
    if out.join("dataset.json").exists() && !resume {
        bail!(
            "{} already holds a dataset; pass --resume to complete it or choose another --out",
            out.display()
        );
    }
    let splits = spec.split_of_scenes();
    for s in ["train", "val", "test"] {
        for sub in ["rgb", "prev", "depth", "seg", "instance", "meta"] {
            std::fs::create_dir_all(out.join(s).join(sub)).with_context(|| format!("creating {}", out.display()))?;
        }
    }
    let total = u64::from(spec.scenes) * u64::from(spec.frames_per_scene);
    let mut manifest = Manifest {
        name: spec.name.clone(),
        complete: false,
        spec: spec.clone(),
        frames_total: total,
        frames_written: 0,
        frames_per_split: Default::default(),
        version: env!("CARGO_PKG_VERSION").into(),
        seconds: 0.0,
    };
    let write_manifest = |m: &Manifest| -> Result<()> {
        crate::dump::write_atomic(&out.join("dataset.json"), &serde_json::to_vec_pretty(m)?)?;
        Ok(())
    };
    write_manifest(&manifest)?;
    let robots: Vec<(RobotSpec, f64)> = spec
        .robots
        .iter()
        .map(|(n, w)| Ok((RobotSpec::builtin(n).context("robot")??, *w)))
        .collect::<Result<_>>()?;
    let wsum: f64 = robots.iter().map(|(_, w)| w).sum();
    let gpu = Gpu::new()?;
    let (tx, rx) = mpsc::sync_channel::<FrameFiles>(4);
    let writer = std::thread::spawn(move || -> Result<()> {
        for f in rx {
            write_frame(f)?;
        }
        Ok(())
    });
    let pb = progress.then(|| {
        let pb = indicatif::ProgressBar::new(total);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} frames ({per_sec}) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        pb
    });
    let mut written = 0u64;
    let mut interrupted = false;
    let mut send_error = None;
    'scenes: for scene in 0..spec.scenes {
        let split = splits[scene as usize];
        let dir = out.join(split);
        let ids: Vec<String> = (0..spec.frames_per_scene)
            .map(|k| format!("s{scene:05}_f{k:03}"))
            .collect();
        if resume
            && ids
                .iter()
                .all(|id| dir.join("meta").join(format!("{id}.json")).exists())
        {
            written += ids.len() as u64;
            if let Some(pb) = &pb {
                pb.set_position(written);
            }
            continue;
        }
        // The scene: a given world, or a random one retried with a sub-seed until it validates (rare).
        let mut world = None;
        if !spec.worlds.is_empty() {
            let path = &spec.worlds[scene as usize % spec.worlds.len()];
            world = Some(World::from_file(path, spec.seed ^ (u64::from(scene) << 8))?);
        }
        for attempt in 0..if world.is_some() { 0 } else { 20u64 } {
            let mut rng = ChaCha8Rng::seed_from_u64(
                spec.seed
                    .wrapping_mul(1_000_003)
                    .wrapping_add(u64::from(scene))
                    .wrapping_add(attempt << 40),
            );
            let text = scenegen::random_world_text(&mut rng, &format!("scene{scene}"), &spec.scenes_params);
            if let Ok(w) = World::from_str(
                &text,
                Path::new(&format!("scene{scene}.toml")),
                spec.seed ^ u64::from(scene),
            ) {
                world = Some(w);
                break;
            }
        }
        let Some(world) = world else {
            bail!("scene {scene}: no valid random world in 20 attempts; loosen scenes_params");
        };
        let doorways = doorways(&world);
        let mut renderer = Renderer::new(gpu.clone(), &world)?;
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ (u64::from(scene) << 20) ^ 0xF4A3E);
        for id in &ids {
            if stop.load(Ordering::Relaxed) {
                interrupted = true;
                break 'scenes;
            }
            // Draw every random number of the frame before deciding to skip it, so resuming is exact.
            let mut pick = rng.random_range(0.0..wsum.max(1e-9));
            let mut robot = &robots[0].0;
            for (r, w) in &robots {
                if pick < *w {
                    robot = r;
                    break;
                }
                pick -= w;
            }
            let sampled = sample_pose(&world, robot, &doorways, spec.doorway_view_share, &mut rng);
            let noisy = rng.random_bool(spec.noise_share);
            let exposure = if noisy { rng.random_range(0.7..1.35f32) } else { 1.0 };
            let noise_std = if noisy { rng.random_range(1.0..6.0f32) } else { 0.0 };
            let motion = rng.random_range(0.0..spec.max_motion_m);
            let turn = rng.random_range(-spec.max_turn_rad..=spec.max_turn_rad);
            let noise_seed: u64 = rng.random();
            if resume && dir.join("meta").join(format!("{id}.json")).exists() {
                written += 1;
                continue;
            }
            let Some((pose, pan, tilt)) = sampled else {
                bail!("scene {scene}: no collision-free camera pose found");
            };
            let prev_pose = pose.compose(&Pose2::new(-motion, 0.0, -turn));
            let intrinsics = robot.camera.intrinsics(spec.width_px, spec.height_px);
            let rfc = robot.camera.robot_from_camera(pan, tilt);
            let view = |p: &Pose2| CameraView {
                intrinsics,
                world_from_camera: world_from_robot(p) * rfc,
            };
            renderer.set_exposure(exposure);
            let prev_frame = renderer.render(&view(&prev_pose))?;
            let frame = renderer.render(&view(&pose))?;
            let sensor = SensorConfig {
                rgb: noisy.then_some(crate::sensor::RgbNoise { exposure, noise_std }),
                depth: None,
            };
            let mut model = SensorModel::new(sensor, None, noise_seed);
            let mut rgb = frame.rgb.clone();
            model.apply_rgb(&mut rgb);
            let mut prev = prev_frame.rgb;
            model.apply_rgb(&mut prev);
            let mut litter = Vec::new();
            let mut wall_objects = Vec::new();
            for b in frame.boxes.iter().filter(|b| b.pixel_count >= spec.min_box_pixels) {
                let label = BoxLabel {
                    instance: b.instance,
                    semantic: b.class.name().into(),
                    bbox: [
                        b.x_min as f32,
                        b.y_min as f32,
                        (b.x_max - b.x_min + 1) as f32,
                        (b.y_max - b.y_min + 1) as f32,
                    ],
                    pixels: b.pixel_count,
                    truncated: b.truncated,
                };
                if let Some(c) = b.class.litter_class() {
                    litter.push((c, label));
                } else if let Some(c) = b.class.wall_object_class() {
                    wall_objects.push((c, label));
                }
            }
            let camera = CameraModel {
                intrinsics,
                robot_from_camera: rfc,
            };
            let free_direction =
                crate::metrics::direction::most_open_bearing(&world, pose, &camera, robot.body_radius_m, 5.0)
                    .map(|(bearing_rad, free_m)| FreeDirectionLabel { bearing_rad, free_m });
            let meta = FrameMeta {
                id: id.clone(),
                scene,
                split: split.into(),
                robot: robot.name.clone(),
                pose: [pose.x_m, pose.y_m, pose.yaw_rad],
                prev_pose: [prev_pose.x_m, prev_pose.y_m, prev_pose.yaw_rad],
                pan_rad: pan,
                tilt_rad: tilt,
                intrinsics,
                camera_height_m: robot.camera.position_m.z,
                noise: noisy,
                exposure,
                litter,
                wall_objects,
                free_direction,
            };
            let files = FrameFiles {
                dir: dir.clone(),
                id: id.clone(),
                rgb,
                prev,
                frame,
                meta,
            };
            if tx.send(files).is_err() {
                send_error = Some("the writer thread stopped");
                break 'scenes;
            }
            written += 1;
            if let Some(pb) = &pb {
                pb.set_position(written);
            }
        }
    }
    drop(tx);
    let writer_result = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the PNG writer thread panicked"))?;
    writer_result?;
    if let Some(e) = send_error {
        bail!("{e}");
    }
    if let Some(pb) = &pb {
        pb.finish_and_clear();
    }
    manifest.frames_written = written;
    manifest.seconds = t0.elapsed().as_secs_f64();
    if interrupted {
        write_manifest(&manifest)?;
        bail!("interrupted after {written} of {total} frames; the dataset says it is incomplete (rerun with --resume)");
    }
    for split in ["train", "val", "test"] {
        let n = assemble_split(&out.join(split))?;
        manifest.frames_per_split.insert(split.into(), n);
    }
    manifest.complete = true;
    manifest.seconds = t0.elapsed().as_secs_f64();
    write_manifest(&manifest)?;
    Ok(manifest)
}

/// Frame ids of a split in order.
pub fn frame_ids(split_dir: &Path) -> Result<Vec<String>> {
    let mut ids: Vec<String> = std::fs::read_dir(split_dir.join("meta"))
        .with_context(|| format!("reading {}", split_dir.join("meta").display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".json"))
                .map(str::to_string)
        })
        .collect();
    ids.sort();
    Ok(ids)
}

pub fn read_meta(split_dir: &Path, id: &str) -> Result<FrameMeta> {
    let p = split_dir.join("meta").join(format!("{id}.json"));
    let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", p.display()))
}

/// Writes `frames.jsonl` and the two COCO files of a split, streaming.
fn assemble_split(dir: &Path) -> Result<u64> {
    let ids = frame_ids(dir)?;
    let tmp = |n: &str| dir.join(format!(".{n}.partial"));
    let mut frames = std::io::BufWriter::new(std::fs::File::create(tmp("frames.jsonl"))?);
    let mut litter = std::io::BufWriter::new(std::fs::File::create(tmp("litter_coco.json"))?);
    let mut walls = std::io::BufWriter::new(std::fs::File::create(tmp("wall_objects_coco.json"))?);
    // COCO: images first, then annotations (two passes over the metadata files).
    for (f, _) in [(&mut litter, 0), (&mut walls, 1)] {
        write!(f, "{{\"info\":{{\"description\":\"cleanbot synthetic\"}},\"images\":[")?;
    }
    for (i, id) in ids.iter().enumerate() {
        let m = read_meta(dir, id)?;
        serde_json::to_writer(&mut frames, &m)?;
        frames.write_all(b"\n")?;
        let img = serde_json::json!({"id": i + 1, "file_name": format!("rgb/{id}.png"), "width": m.intrinsics.width_px, "height": m.intrinsics.height_px});
        for f in [&mut litter, &mut walls] {
            if i > 0 {
                f.write_all(b",")?;
            }
            serde_json::to_writer(&mut *f, &img)?;
        }
    }
    for f in [&mut litter, &mut walls] {
        f.write_all(b"],\"annotations\":[")?;
    }
    let (mut nl, mut nw) = (0u64, 0u64);
    frames.flush()?;
    drop(frames);
    let reader = std::io::BufReader::new(std::fs::File::open(tmp("frames.jsonl"))?);
    for (i, line) in reader.lines().enumerate() {
        let m: FrameMeta = serde_json::from_str(&line?)?;
        for (c, b) in &m.litter {
            nl += 1;
            if nl > 1 {
                litter.write_all(b",")?;
            }
            serde_json::to_writer(
                &mut litter,
                &serde_json::json!({"id": nl, "image_id": i + 1, "category_id": c.index() + 1, "bbox": b.bbox, "area": b.pixels, "iscrowd": 0, "truncated": b.truncated}),
            )?;
        }
        for (c, b) in &m.wall_objects {
            nw += 1;
            if nw > 1 {
                walls.write_all(b",")?;
            }
            serde_json::to_writer(
                &mut walls,
                &serde_json::json!({"id": nw, "image_id": i + 1, "category_id": c.index() + 1, "bbox": b.bbox, "area": b.pixels, "iscrowd": 0, "truncated": b.truncated, "semantic": b.semantic}),
            )?;
        }
    }
    let cats_l: Vec<_> = LitterClass::ALL
        .iter()
        .map(|c| serde_json::json!({"id": c.index() + 1, "name": c.name()}))
        .collect();
    let cats_w: Vec<_> = WallObjectClass::ALL
        .iter()
        .map(|c| serde_json::json!({"id": c.index() + 1, "name": c.name()}))
        .collect();
    write!(litter, "],\"categories\":{}}}", serde_json::to_string(&cats_l)?)?;
    write!(walls, "],\"categories\":{}}}", serde_json::to_string(&cats_w)?)?;
    litter.flush()?;
    walls.flush()?;
    drop(litter);
    drop(walls);
    for n in ["frames.jsonl", "litter_coco.json", "wall_objects_coco.json"] {
        std::fs::rename(tmp(n), dir.join(n))?;
    }
    Ok(ids.len() as u64)
}
