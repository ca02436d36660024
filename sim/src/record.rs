//! Runs in Foxglove: an MCAP recording (`run.mcap`) of what the navigator
//! got and decided, and the same channels served live over the Foxglove
//! WebSocket protocol, both through the official SDK (`foxglove`) with its
//! well-known schemas.
//!
//! Frames follow REP-103/REP-105: `world` (the map), `odom` (where the
//! robot's odometry started, placed in the world by the start pose),
//! `base_link` (odometry), `truth/base_link` (the true pose), `camera` (the
//! optical frame: x right, y down, z forward). Time is simulated time from 0.
//!
//! The run hands each frame's data over a bounded queue to a thread of its
//! own, which encodes images and writes; nothing flows back, so recording
//! cannot change the run (a test compares reports byte for byte).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::Instant;

use foxglove::bytes::Bytes;
use foxglove::messages::{
    CameraCalibration, Color, CompressedImage, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Grid,
    ImageAnnotations, LinePrimitive, Log, PackedElementField, Point2, Point3, PointsAnnotation, Pose, Quaternion,
    RawImage, SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive, TextAnnotation, Timestamp, Vector2,
    Vector3,
};
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, PartialMetadata, RawChannel, Schema};
use glam::{Affine3A, Mat3, Quat, Vec3};
use navigator::Pose2;
use navigator::geometry::CameraIntrinsics;
use navigator::image::{DepthImage, RgbImage};
use serde::Serialize;

use crate::world::World;

/// Where a run's channels go.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordOptions {
    /// Write `run.mcap` into the run folder.
    pub mcap: bool,
    /// Serve the channels over Foxglove's WebSocket protocol.
    pub live: Option<LiveOptions>,
}

impl RecordOptions {
    pub fn any(&self) -> bool {
        self.mcap || self.live.is_some()
    }
}

/// The live view's address and pace.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveOptions {
    pub host: String,
    pub port: u16,
    /// Simulated seconds per wall-clock second.
    pub speed: f64,
}

impl LiveOptions {
    /// The address the live view binds to unless told otherwise.
    pub const DEFAULT_ADDR: &'static str = "127.0.0.1:8765";

    /// `HOST:PORT` (`[::1]:8765` for IPv6).
    pub fn parse(addr: &str, speed: f64) -> Result<LiveOptions, String> {
        let (host, port) = addr
            .rsplit_once(':')
            .ok_or_else(|| format!("`{addr}`: expected HOST:PORT, for example 127.0.0.1:8765"))?;
        let port: u16 = port
            .parse()
            .map_err(|_| format!("`{addr}`: `{port}` is not a port (0-65535)"))?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(format!("`{addr}`: no host"));
        }
        if !(speed.is_finite() && speed > 0.0 && speed <= 1000.0) {
            return Err(format!("--speed must lie in (0, 1000], got {speed}"));
        }
        Ok(LiveOptions {
            host: host.to_string(),
            port,
            speed,
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: cannot record: {reason}")]
    Mcap { path: PathBuf, reason: String },
    #[error("live view on {addr}: {reason}")]
    Live { addr: String, reason: String },
    #[error("{path}: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// One detection as drawn: pixel box, class name, score.
#[derive(Clone, Debug, PartialEq)]
pub struct DrawnBox {
    pub bbox: [f32; 4],
    pub class: String,
    pub score: f32,
}

/// The navigator's occupancy map, in the odometry frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSnapshot {
    /// Odometry-frame position of the first cell's corner.
    pub origin_m: [f64; 2],
    pub cell_m: f64,
    pub width: u32,
    pub height: u32,
    /// Row-major from the origin: 0 free, 100 occupied, 255 never seen.
    pub cells: Vec<u8>,
}

/// What one camera frame gave and what the navigator made of it.
#[derive(Clone, Debug)]
pub struct FrameRecord {
    pub time_secs: f64,
    pub seq: u64,
    pub rgb: RgbImage,
    /// The depth the navigator used, metres.
    pub depth: DepthImage,
    pub intrinsics: CameraIntrinsics,
    pub robot_from_camera: Affine3A,
    pub truth: Pose2,
    pub odom_from_robot: Pose2,
    pub litter: Vec<DrawnBox>,
    pub wall_objects: Vec<DrawnBox>,
    /// The separation line's image endpoints.
    pub separation_line: Option<([f32; 2], [f32; 2])>,
    pub goal_point_px: Option<[f32; 2]>,
    /// The chosen free direction, from the image's bottom to its tip.
    pub free_direction_px: Option<([f32; 2], [f32; 2])>,
    /// Plot-friendly figures of this frame (`/metrics`).
    pub metrics: serde_json::Value,
    /// Per-module milliseconds of this frame (`/timing`).
    pub timing: serde_json::Value,
    /// Events of this frame for `/log`: (level, text).
    pub logs: Vec<(LogLevel, String)>,
    pub grid: Option<GridSnapshot>,
    /// The planned path, odometry frame.
    pub path_odom: Option<Vec<[f64; 2]>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogLevel {
    Info,
    Warning,
    Error,
}

enum Msg {
    Frame(Box<FrameRecord>),
    Collected {
        time_secs: f64,
        instances: Vec<u32>,
    },
    Log {
        time_secs: f64,
        level: LogLevel,
        text: String,
    },
    Finish {
        time_secs: f64,
    },
}

/// How a recording ended, written to `recording.json` beside `run.mcap`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecordingSummary {
    pub file: Option<String>,
    /// False until the run has ended and the file is closed: a recording
    /// whose summary still says false was cut short (readable up to its last
    /// complete chunk).
    pub complete: bool,
    pub live: Option<String>,
    pub bytes: u64,
    pub sim_time_secs: f64,
    /// Messages written per topic.
    pub messages: BTreeMap<String, u64>,
}

/// A run's recorder: the queue to the writing thread and the live pace.
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    worker: Option<JoinHandle<Result<RecordingSummary, RecordError>>>,
    pace: Option<(Instant, f64)>,
    summary_path: Option<PathBuf>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("pace", &self.pace)
            .finish_non_exhaustive()
    }
}

/// Frames queued ahead of the writer before the run waits for it.
const QUEUE_FRAMES: usize = 32;
/// Simulated seconds between repeats of the static scene and the map (so a
/// live client that subscribes late sees them, and a recording opened
/// anywhere shows them soon).
pub const REPEAT_SECS: f64 = 1.0;
/// Simulated seconds between flushes of the MCAP file (each ends a chunk,
/// so a killed run loses at most this much).
const FLUSH_SECS: f64 = 5.0;

fn stamp(t: f64) -> Timestamp {
    let ns = (t.max(0.0) * 1e9).round() as u64;
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn v3(v: Vec3) -> Vector3 {
    Vector3 {
        x: f64::from(v.x),
        y: f64::from(v.y),
        z: f64::from(v.z),
    }
}

fn quat(q: Quat) -> Quaternion {
    Quaternion {
        x: f64::from(q.x),
        y: f64::from(q.y),
        z: f64::from(q.z),
        w: f64::from(q.w),
    }
}

fn pose(position: Vec3, rotation: Quat) -> Pose {
    Pose {
        position: Some(v3(position)),
        orientation: Some(quat(rotation)),
    }
}

fn pose2(p: &Pose2) -> Pose {
    pose(
        Vec3::new(p.x_m as f32, p.y_m as f32, 0.0),
        Quat::from_rotation_z(p.yaw_rad as f32),
    )
}

fn color(c: [f32; 3], a: f64) -> Color {
    Color {
        r: f64::from(c[0]),
        g: f64::from(c[1]),
        b: f64::from(c[2]),
        a,
    }
}

fn kv(key: &str, value: &str) -> foxglove::messages::KeyValuePair {
    foxglove::messages::KeyValuePair {
        key: key.into(),
        value: value.into(),
    }
}

fn transform(t: f64, parent: &str, child: &str, p: Pose) -> FrameTransform {
    FrameTransform {
        timestamp: Some(stamp(t)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: p.position,
        rotation: p.orientation,
    }
}

/// The world's walls, fixtures and obstacles as one entity each, and the
/// litter as one entity per item (`litter/<instance>`, deleted when
/// collected).
fn static_scene(world: &World, t: f64) -> Vec<SceneEntity> {
    let mut walls = SceneEntity {
        timestamp: Some(stamp(t)),
        frame_id: "world".into(),
        id: "walls".into(),
        ..Default::default()
    };
    for w in &world.walls {
        for r in w.piece_rects() {
            let yaw = r.axis_x.y.atan2(r.axis_x.x);
            walls.cubes.push(CubePrimitive {
                pose: Some(pose(
                    Vec3::new(r.center.x, r.center.y, 0.5 * w.height_m),
                    Quat::from_rotation_z(yaw),
                )),
                size: Some(v3(Vec3::new(
                    2.0 * r.half_extents.x,
                    2.0 * r.half_extents.y,
                    w.height_m,
                ))),
                color: Some(color([0.78, 0.78, 0.74], 0.6)),
            });
        }
    }
    walls.metadata = vec![kv("class", "wall")];
    // Each fixture's and obstacle's class and name, by instance.
    let snake = |c: serde_json::Value| c.as_str().unwrap_or_default().to_string();
    let mut labels: BTreeMap<u32, (String, String)> = BTreeMap::new();
    for f in &world.fixtures {
        labels.insert(
            f.instance,
            (snake(serde_json::to_value(f.class).unwrap_or_default()), f.name.clone()),
        );
    }
    for o in &world.obstacles {
        labels.insert(
            o.instance,
            (snake(serde_json::to_value(o.class).unwrap_or_default()), o.name.clone()),
        );
    }
    let mut by_instance: BTreeMap<u32, SceneEntity> = BTreeMap::new();
    for part in crate::scene::world_parts(world) {
        let e = by_instance.entry(part.instance).or_insert_with(|| SceneEntity {
            timestamp: Some(stamp(t)),
            frame_id: "world".into(),
            id: format!("object/{}", part.instance),
            metadata: labels
                .get(&part.instance)
                .map(|(class, name)| vec![kv("class", class), kv("name", name)])
                .unwrap_or_default(),
            ..Default::default()
        });
        let c = Some(color(part.look.color, 1.0));
        match part.shape {
            crate::scene::Shape::Box { center, axes, half } => e.cubes.push(CubePrimitive {
                pose: Some(pose(
                    center,
                    Quat::from_mat3(&Mat3::from_cols(axes[0], axes[1], axes[2])),
                )),
                size: Some(v3(2.0 * half)),
                color: c,
            }),
            crate::scene::Shape::Cylinder {
                base,
                axis,
                radius_base,
                radius_top,
                length,
            } => {
                let r = radius_base.max(radius_top).max(1e-4);
                e.cylinders.push(CylinderPrimitive {
                    pose: Some(pose(base + 0.5 * length * axis, Quat::from_rotation_arc(Vec3::Z, axis))),
                    size: Some(v3(Vec3::new(2.0 * r, 2.0 * r, length))),
                    bottom_scale: f64::from(radius_base / r),
                    top_scale: f64::from(radius_top / r),
                    color: c,
                });
            }
            crate::scene::Shape::Sphere { center, radius } => e.spheres.push(SpherePrimitive {
                pose: Some(pose(center, Quat::IDENTITY)),
                size: Some(v3(Vec3::splat(2.0 * radius))),
                color: c,
            }),
        }
    }
    let mut out = vec![walls];
    out.extend(by_instance.into_values());
    out
}

fn litter_entities(world: &World, collected: &std::collections::BTreeSet<u32>, t: f64) -> Vec<SceneEntity> {
    world
        .litter
        .iter()
        .filter(|l| !collected.contains(&l.instance))
        .map(|l| {
            let c = match l.class {
                navigator::perception::LitterClass::Paper => [0.95, 0.95, 0.9],
                navigator::perception::LitterClass::Peel => [0.95, 0.8, 0.1],
                navigator::perception::LitterClass::Rubbish => [0.55, 0.35, 0.2],
            };
            SceneEntity {
                timestamp: Some(stamp(t)),
                frame_id: "world".into(),
                id: format!("litter/{}", l.instance),
                metadata: vec![kv("class", l.class.name())],
                cylinders: vec![CylinderPrimitive {
                    pose: Some(pose(Vec3::new(l.position.x, l.position.y, 0.01), Quat::IDENTITY)),
                    size: Some(v3(Vec3::new(l.size_m, l.size_m, 0.02))),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: Some(color(c, 1.0)),
                }],
                ..Default::default()
            }
        })
        .collect()
}

fn box_annotation(b: &DrawnBox, rgb: [f32; 3], t: f64) -> (PointsAnnotation, TextAnnotation) {
    let [x0, y0, x1, y1] = b.bbox.map(f64::from);
    let p = |x, y| Point2 { x, y };
    (
        PointsAnnotation {
            timestamp: Some(stamp(t)),
            r#type: foxglove::messages::points_annotation::Type::LineLoop as i32,
            points: vec![p(x0, y0), p(x1, y0), p(x1, y1), p(x0, y1)],
            outline_color: Some(color(rgb, 1.0)),
            thickness: 2.0,
            ..Default::default()
        },
        TextAnnotation {
            timestamp: Some(stamp(t)),
            position: Some(p(x0, (y0 - 2.0).max(10.0))),
            text: format!("{} {:.2}", b.class, b.score),
            font_size: 10.0,
            text_color: Some(color(rgb, 1.0)),
            background_color: Some(color([0.0, 0.0, 0.0], 0.5)),
            ..Default::default()
        },
    )
}

fn png(rgb: &RgbImage) -> Vec<u8> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Adaptive,
    );
    let flat: Vec<u8> = rgb.pixels().iter().flatten().copied().collect();
    // An RGB buffer of the image's own size always encodes.
    let _ = enc.write_image(&flat, rgb.width(), rgb.height(), image::ExtendedColorType::Rgb8);
    out
}

/// Depth as 16-bit millimetres, 0 where invalid (as frame dumps write it).
pub fn depth_mm(depth: &DepthImage) -> Vec<u16> {
    depth.pixels().iter().map(|d| crate::dump::depth_to_mm(*d)).collect()
}

struct Channels {
    image: Channel<CompressedImage>,
    depth: Channel<RawImage>,
    calibration: Channel<CameraCalibration>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    annotations: Channel<ImageAnnotations>,
    grid: Channel<Grid>,
    paths: Channel<SceneUpdate>,
    log: Channel<Log>,
    metrics: Arc<RawChannel>,
    timing: Arc<RawChannel>,
}

fn json_channel(ctx: &Arc<Context>, topic: &str, name: &str) -> Result<Arc<RawChannel>, String> {
    let schema = serde_json::json!({ "type": "object", "title": name });
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(
            name,
            "jsonschema",
            serde_json::to_vec(&schema).unwrap_or_default(),
        ))
        .build_raw()
        .map_err(|e| e.to_string())
}

struct Writer {
    ch: Channels,
    world: World,
    world_from_odom: Pose2,
    counts: BTreeMap<String, u64>,
    collected: std::collections::BTreeSet<u32>,
    next_repeat_t: f64,
    next_flush_t: f64,
    truth_trail: Vec<Point3>,
    odom_trail: Vec<Point3>,
    trail_piece: u32,
    last_t: f64,
}

impl Writer {
    fn count(&mut self, topic: &str) {
        *self.counts.entry(topic.to_string()).or_default() += 1;
    }

    fn scene(&mut self, t: f64) {
        let mut entities = static_scene(&self.world, t);
        entities.extend(litter_entities(&self.world, &self.collected, t));
        self.ch.scene.log_with_time(
            &SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
            nanos(t),
        );
        self.count("/scene");
    }

    fn log(&mut self, t: f64, level: LogLevel, text: &str) {
        use foxglove::messages::log::Level;
        let level = match level {
            LogLevel::Info => Level::Info,
            LogLevel::Warning => Level::Warning,
            LogLevel::Error => Level::Error,
        };
        self.ch.log.log_with_time(
            &Log {
                timestamp: Some(stamp(t)),
                level: level as i32,
                message: text.into(),
                name: "sim".into(),
                ..Default::default()
            },
            nanos(t),
        );
        self.count("/log");
    }

    fn frame(&mut self, f: &FrameRecord, flush: &mut dyn FnMut()) {
        let t = f.time_secs;
        self.last_t = t;
        let ns = nanos(t);
        let ts = Some(stamp(t));
        if t + 1e-9 >= self.next_repeat_t {
            self.scene(t);
        }
        // Transforms: world -> odom (the start), odom -> base_link, the
        // camera mount, and the true pose beside them.
        let (scale, rot, trans) = f.robot_from_camera.to_scale_rotation_translation();
        let _ = scale;
        self.ch.tf.log_with_time(
            &FrameTransforms {
                transforms: vec![
                    transform(t, "world", "odom", pose2(&self.world_from_odom)),
                    transform(t, "odom", "base_link", pose2(&f.odom_from_robot)),
                    transform(t, "base_link", "camera", pose(trans, rot)),
                    transform(t, "world", "truth/base_link", pose2(&f.truth)),
                ],
            },
            ns,
        );
        self.count("/tf");
        self.ch.image.log_with_time(
            &CompressedImage {
                timestamp: ts,
                frame_id: "camera".into(),
                data: Bytes::from(png(&f.rgb)),
                format: "png".into(),
            },
            ns,
        );
        self.count("/camera/image");
        let (w, h) = f.depth.dimensions();
        let mm = depth_mm(&f.depth);
        let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.ch.depth.log_with_time(
            &RawImage {
                timestamp: ts,
                frame_id: "camera".into(),
                width: w,
                height: h,
                encoding: "16UC1".into(),
                step: 2 * w,
                data: Bytes::from(bytes),
            },
            ns,
        );
        self.count("/camera/depth");
        let k = &f.intrinsics;
        let (fx, fy, cx, cy) = (
            f64::from(k.fx_px),
            f64::from(k.fy_px),
            f64::from(k.cx_px),
            f64::from(k.cy_px),
        );
        self.ch.calibration.log_with_time(
            &CameraCalibration {
                timestamp: ts,
                frame_id: "camera".into(),
                width: k.width_px,
                height: k.height_px,
                distortion_model: "plumb_bob".into(),
                d: vec![0.0; 5],
                k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            },
            ns,
        );
        self.count("/camera/calibration");
        let mut ann = ImageAnnotations {
            timestamp: ts,
            ..Default::default()
        };
        for (boxes, c) in [(&f.litter, [1.0, 0.55, 0.0]), (&f.wall_objects, [0.2, 0.9, 0.3])] {
            for b in boxes {
                let (p, text) = box_annotation(b, c, t);
                ann.points.push(p);
                ann.texts.push(text);
            }
        }
        let line = |a: [f32; 2], b: [f32; 2], c: [f32; 3]| PointsAnnotation {
            timestamp: Some(stamp(t)),
            r#type: foxglove::messages::points_annotation::Type::LineStrip as i32,
            points: vec![
                Point2 {
                    x: f64::from(a[0]),
                    y: f64::from(a[1]),
                },
                Point2 {
                    x: f64::from(b[0]),
                    y: f64::from(b[1]),
                },
            ],
            outline_color: Some(color(c, 1.0)),
            thickness: 3.0,
            ..Default::default()
        };
        if let Some((a, b)) = f.separation_line {
            ann.points.push(line(a, b, [1.0, 0.85, 0.0]));
        }
        if let Some((a, b)) = f.free_direction_px {
            ann.points.push(line(a, b, [0.0, 0.8, 0.9]));
        }
        if let Some(g) = f.goal_point_px {
            ann.circles.push(foxglove::messages::CircleAnnotation {
                timestamp: Some(stamp(t)),
                position: Some(Point2 {
                    x: f64::from(g[0]),
                    y: f64::from(g[1]),
                }),
                diameter: 10.0,
                thickness: 2.0,
                fill_color: Some(color([0.86, 0.0, 0.78], 0.8)),
                outline_color: Some(color([0.86, 0.0, 0.78], 1.0)),
                ..Default::default()
            });
        }
        self.ch.annotations.log_with_time(&ann, ns);
        self.count("/camera/annotations");
        let metrics = serde_json::to_vec(&f.metrics).unwrap_or_default();
        self.ch
            .metrics
            .log_with_meta(&metrics, PartialMetadata::with_log_time(ns));
        self.count("/metrics");
        let timing = serde_json::to_vec(&f.timing).unwrap_or_default();
        self.ch
            .timing
            .log_with_meta(&timing, PartialMetadata::with_log_time(ns));
        self.count("/timing");
        for (level, text) in &f.logs {
            self.log(t, *level, text);
        }
        // Trajectories: one entity per repeat interval, so none grows
        // without bound.
        let p3 = |p: &Pose2| Point3 {
            x: p.x_m,
            y: p.y_m,
            z: 0.02,
        };
        self.truth_trail.push(p3(&f.truth));
        self.odom_trail
            .push(p3(&self.world_from_odom.compose(&f.odom_from_robot)));
        if t + 1e-9 >= self.next_repeat_t {
            let trail = |id: String, pts: &[Point3], c: [f32; 3]| SceneEntity {
                timestamp: Some(stamp(t)),
                frame_id: "world".into(),
                id,
                lines: vec![LinePrimitive {
                    r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                    thickness: 0.02,
                    points: pts.to_vec(),
                    color: Some(color(c, 1.0)),
                    ..Default::default()
                }],
                ..Default::default()
            };
            let mut entities = vec![
                trail(
                    format!("trajectory/truth/{}", self.trail_piece),
                    &self.truth_trail,
                    [0.16, 0.4, 0.9],
                ),
                trail(
                    format!("trajectory/odometry/{}", self.trail_piece),
                    &self.odom_trail,
                    [0.9, 0.55, 0.0],
                ),
            ];
            if let Some(path) = &f.path_odom {
                let pts: Vec<Point3> = path
                    .iter()
                    .map(|p| {
                        let q = self.world_from_odom.transform_point(*p);
                        Point3 {
                            x: q[0],
                            y: q[1],
                            z: 0.03,
                        }
                    })
                    .collect();
                entities.push(trail("planned_path".into(), &pts, [0.1, 0.8, 0.3]));
            }
            self.ch.paths.log_with_time(
                &SceneUpdate {
                    deletions: Vec::new(),
                    entities,
                },
                ns,
            );
            self.count("/paths");
            self.trail_piece += 1;
            // The next piece starts where this one ended.
            self.truth_trail = self.truth_trail.split_off(self.truth_trail.len() - 1);
            self.odom_trail = self.odom_trail.split_off(self.odom_trail.len() - 1);
            if let Some(g) = &f.grid {
                self.ch.grid.log_with_time(
                    &Grid {
                        timestamp: ts,
                        frame_id: "odom".into(),
                        pose: Some(pose(
                            Vec3::new(g.origin_m[0] as f32, g.origin_m[1] as f32, 0.005),
                            Quat::IDENTITY,
                        )),
                        column_count: g.width,
                        cell_size: Some(Vector2 {
                            x: g.cell_m,
                            y: g.cell_m,
                        }),
                        row_stride: g.width,
                        cell_stride: 1,
                        fields: vec![PackedElementField {
                            name: "occupancy".into(),
                            offset: 0,
                            r#type: foxglove::messages::packed_element_field::NumericType::Uint8 as i32,
                        }],
                        data: Bytes::from(g.cells.clone()),
                    },
                    ns,
                );
                self.count("/navigator/map");
            }
            self.next_repeat_t = t + REPEAT_SECS;
        }
        if t >= self.next_flush_t {
            flush();
            self.next_flush_t = t + FLUSH_SECS;
        }
    }

    fn collected(&mut self, t: f64, instances: &[u32]) {
        let mut deletions = Vec::new();
        for i in instances {
            if self.collected.insert(*i) {
                deletions.push(SceneEntityDeletion {
                    timestamp: Some(stamp(t)),
                    r#type: foxglove::messages::scene_entity_deletion::Type::MatchingId as i32,
                    id: format!("litter/{i}"),
                });
            }
        }
        if !deletions.is_empty() {
            let n = deletions.len();
            self.ch.scene.log_with_time(
                &SceneUpdate {
                    deletions,
                    entities: Vec::new(),
                },
                nanos(t),
            );
            self.count("/scene");
            self.log(t, LogLevel::Info, &format!("{n} litter item(s) collected"));
        }
    }
}

fn write_summary(path: &Path, s: &RecordingSummary) -> Result<(), RecordError> {
    let bytes = serde_json::to_vec_pretty(s).map_err(|e| RecordError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    crate::dump::write_atomic(path, &bytes).map_err(|e| RecordError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

impl Recorder {
    /// Opens `run.mcap` in `out_dir` and/or the live server, and starts the
    /// writing thread.
    pub fn start(
        opts: &RecordOptions,
        out_dir: &Path,
        world: &World,
        world_from_odom: Pose2,
    ) -> Result<Recorder, RecordError> {
        let ctx = Context::new();
        let mcap_path = out_dir.join("run.mcap");
        let summary_path = opts.mcap.then(|| out_dir.join("recording.json"));
        let mcap = if opts.mcap {
            let mcap_err = |reason: String| RecordError::Mcap {
                path: mcap_path.clone(),
                reason,
            };
            std::fs::create_dir_all(out_dir).map_err(|e| mcap_err(e.to_string()))?;
            // A file left by an earlier run into this folder is replaced.
            let _ = std::fs::remove_file(&mcap_path);
            let file = std::fs::File::create(&mcap_path).map_err(|e| mcap_err(e.to_string()))?;
            let options = McapWriteOptions::new()
                .compression(Some(McapCompression::Lz4))
                .chunk_size(Some(4 << 20));
            Some(
                ctx.mcap_writer_with_options(options)
                    .create(BufWriter::new(file))
                    .map_err(|e| mcap_err(e.to_string()))?,
            )
        } else {
            None
        };
        let server = match &opts.live {
            Some(l) => Some(
                ctx.websocket_server()
                    .name("cleanbot sim")
                    .bind(l.host.clone(), l.port)
                    .start_blocking()
                    .map_err(|e| RecordError::Live {
                        addr: format!("{}:{}", l.host, l.port),
                        reason: e.to_string(),
                    })?,
            ),
            None => None,
        };
        let live_addr = server
            .as_ref()
            .zip(opts.live.as_ref())
            .map(|(s, l)| format!("ws://{}:{}", l.host, s.port()));
        let mk = |e: String| RecordError::Mcap {
            path: mcap_path.clone(),
            reason: e,
        };
        let ch = Channels {
            image: ctx.channel_builder("/camera/image").build(),
            depth: ctx.channel_builder("/camera/depth").build(),
            calibration: ctx.channel_builder("/camera/calibration").build(),
            tf: ctx.channel_builder("/tf").build(),
            scene: ctx.channel_builder("/scene").build(),
            annotations: ctx.channel_builder("/camera/annotations").build(),
            grid: ctx.channel_builder("/navigator/map").build(),
            paths: ctx.channel_builder("/paths").build(),
            log: ctx.channel_builder("/log").build(),
            metrics: json_channel(&ctx, "/metrics", "cleanbot.Metrics").map_err(mk)?,
            timing: json_channel(&ctx, "/timing", "cleanbot.Timing").map_err(mk)?,
        };
        if let Some(p) = &summary_path {
            write_summary(
                p,
                &RecordingSummary {
                    file: Some("run.mcap".into()),
                    complete: false,
                    live: live_addr.clone(),
                    bytes: 0,
                    sim_time_secs: 0.0,
                    messages: BTreeMap::new(),
                },
            )?;
        }
        let (tx, rx): (SyncSender<Msg>, Receiver<Msg>) = std::sync::mpsc::sync_channel(QUEUE_FRAMES);
        let world = world.clone();
        let worker = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                // The channels live as long as their context.
                let _ctx = ctx;
                let mut w = Writer {
                    ch,
                    world,
                    world_from_odom,
                    counts: BTreeMap::new(),
                    collected: Default::default(),
                    next_repeat_t: 0.0,
                    next_flush_t: FLUSH_SECS,
                    truth_trail: Vec::new(),
                    odom_trail: Vec::new(),
                    trail_piece: 0,
                    last_t: 0.0,
                };
                let mut flush = || {
                    if let Some(m) = &mcap {
                        let _ = m.flush();
                    }
                };
                let mut end_t = 0.0;
                while let Ok(msg) = rx.recv() {
                    match msg {
                        Msg::Frame(f) => w.frame(&f, &mut flush),
                        Msg::Collected { time_secs, instances } => w.collected(time_secs, &instances),
                        Msg::Log { time_secs, level, text } => w.log(time_secs, level, &text),
                        Msg::Finish { time_secs } => {
                            end_t = time_secs;
                            break;
                        }
                    }
                }
                let end_t = if end_t > 0.0 { end_t } else { w.last_t };
                if let Some(s) = server {
                    s.stop().wait_blocking();
                }
                let written = mcap.is_some();
                let bytes = match mcap {
                    Some(m) => {
                        let f = m.close().map_err(|e| RecordError::Mcap {
                            path: mcap_path.clone(),
                            reason: e.to_string(),
                        })?;
                        drop(f);
                        std::fs::metadata(&mcap_path).map(|m| m.len()).unwrap_or(0)
                    }
                    None => 0,
                };
                Ok(RecordingSummary {
                    file: written.then(|| "run.mcap".to_string()),
                    complete: true,
                    live: live_addr,
                    bytes,
                    sim_time_secs: end_t,
                    messages: w.counts,
                })
            })
            .map_err(|e| RecordError::Live {
                addr: "recorder thread".into(),
                reason: e.to_string(),
            })?;
        Ok(Recorder {
            tx: Some(tx),
            worker: Some(worker),
            pace: opts.live.as_ref().map(|l| (Instant::now(), l.speed)),
            summary_path,
        })
    }

    fn send(&self, m: Msg) {
        if let Some(tx) = &self.tx {
            // A writer that has stopped (a write error) drops what follows;
            // `finish` reports the error.
            let _ = tx.send(m);
        }
    }

    /// Hands one frame over, and in live mode waits until wall-clock time
    /// has caught up with the simulation at the chosen speed.
    pub fn frame(&mut self, f: FrameRecord) {
        let t = f.time_secs;
        self.send(Msg::Frame(Box::new(f)));
        if let Some((start, speed)) = self.pace {
            let due = std::time::Duration::from_secs_f64(t / speed);
            let elapsed = start.elapsed();
            if due > elapsed {
                std::thread::sleep(due - elapsed);
            }
        }
    }

    pub fn collected(&mut self, time_secs: f64, instances: Vec<u32>) {
        self.send(Msg::Collected { time_secs, instances });
    }

    pub fn log(&mut self, time_secs: f64, level: LogLevel, text: String) {
        self.send(Msg::Log { time_secs, level, text });
    }

    /// Ends the recording: the file is closed (summary and index written)
    /// and `recording.json` says it is complete.
    pub fn finish(mut self, time_secs: f64) -> Result<RecordingSummary, RecordError> {
        self.send(Msg::Finish { time_secs });
        self.tx = None;
        let summary = match self.worker.take().map(JoinHandle::join) {
            Some(Ok(r)) => r?,
            Some(Err(_)) | None => {
                return Err(RecordError::Live {
                    addr: "recorder thread".into(),
                    reason: "stopped unexpectedly".into(),
                });
            }
        };
        if let Some(p) = &self.summary_path {
            write_summary(p, &summary)?;
        }
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_addresses_parse_and_bad_ones_are_refused() {
        let l = LiveOptions::parse("127.0.0.1:8765", 1.0).expect("valid");
        assert_eq!((l.host.as_str(), l.port), ("127.0.0.1", 8765));
        let l = LiveOptions::parse("[::1]:9000", 2.0).expect("valid");
        assert_eq!((l.host.as_str(), l.port), ("::1", 9000));
        for bad in ["8765", ":8765", "host:99999", "host:x"] {
            assert!(LiveOptions::parse(bad, 1.0).is_err(), "{bad}");
        }
        assert!(LiveOptions::parse("127.0.0.1:1", 0.0).is_err());
        assert!(LiveOptions::parse("127.0.0.1:1", f64::NAN).is_err());
    }

    #[test]
    fn depth_is_written_as_millimetres_with_zero_for_invalid() {
        let d = DepthImage::from_vec(4, 1, vec![1.2345, 0.0, f32::NAN, 100.0]).expect("image");
        assert_eq!(depth_mm(&d), [1235, 0, 0, 65535]);
    }
}
