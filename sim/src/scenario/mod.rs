//! Scenario files: a world, a robot, a task, perception choices, sensor and
//! latency models, a seed, a time limit and pass criteria.
//!
//! Loading is two-stage like worlds: [`RawScenario`] mirrors the TOML (unknown
//! keys rejected), [`Scenario::from_file`] validates it, resolves paths
//! against the scenario file and loads the world and robot. Errors name the
//! file, the field and what was expected.

pub mod report;
pub mod runner;
pub mod scoring;

use std::path::{Path, PathBuf};

use navigator::perception::WallObjectClass;

use crate::perturb::PerturbConfig;
use navigator::sweep::SweepConfig;
use navigator::wallfollow::WallFollowConfig;
use navigator::{DepthKind, NavigatorConfig, Pose2, Profile, Provides, Task};
use serde::{Deserialize, Serialize};

use crate::faults::FaultConfig;
use crate::physics::PhysicsConfig;
use crate::render::Shading;
use crate::robot::{CleaningTool, RobotSpec};
use crate::sensor::SensorConfig;
use crate::world::{LoadError, World, parse_toml};

/// The scenario `sim` runs when given none (compiled in).
pub const DEFAULT_SCENARIO: &str = "<built-in>/scenarios/default.toml";

/// Reads a scenario or world file ([`crate::assets::read_source`]).
/// Seeds are TOML integers in scenario files: at most `i64::MAX`.
pub fn check_seed(seed: u64) -> Result<(), String> {
    if i64::try_from(seed).is_err() {
        return Err(format!(
            "a seed must be at most {} (a scenario file's integer), got {seed}",
            i64::MAX
        ));
    }
    Ok(())
}

/// A list of seeds as `sim run --seeds` and study files give them: `1-5`,
/// `1,4,9`, or both (`1-3,7`); each at most once.
pub fn parse_seeds(spec: &str) -> Result<Vec<u64>, String> {
    let mut seeds = Vec::new();
    for part in spec.split(',').map(str::trim) {
        let num = |t: &str| {
            let s = t
                .trim()
                .parse::<u64>()
                .map_err(|_| format!("`{t}` is not a seed (a whole number)"))?;
            check_seed(s).map(|_| s)
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("the range {part} runs backwards"));
                }
                if b - a >= 10_000 {
                    return Err(format!("the range {part} holds more than 10000 seeds"));
                }
                seeds.extend(a..=b);
            }
            None => seeds.push(num(part)?),
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(d) = seeds.iter().find(|s| !seen.insert(**s)) {
        return Err(format!("seed {d} is given twice"));
    }
    Ok(seeds)
}

pub fn read_source(path: &Path) -> Result<String, LoadError> {
    crate::assets::read_source(path).map_err(|cause| LoadError::Io {
        file: path.to_path_buf(),
        cause,
    })
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    description: Option<String>,
    /// World file, relative to this scenario file.
    world: String,
    /// Shipped robot name or robot file.
    robot: String,
    spawn: Option<String>,
    /// `[x, y, yaw_rad]`, instead of a named spawn.
    pose: Option<[f64; 3]>,
    #[serde(default)]
    seed: u64,
    time_limit_secs: f64,
    /// Write `run.mcap` (as `sim run --record`).
    #[serde(default)]
    record: bool,
    task: RawTask,
    #[serde(default)]
    camera: RawCamera,
    #[serde(default)]
    perception: PerceptionConfig,
    #[serde(default)]
    sensor: SensorConfig,
    #[serde(default)]
    latency: LatencyConfig,
    #[serde(default)]
    faults: FaultConfig,
    #[serde(default)]
    base: BaseConfig,
    #[serde(default)]
    physics: Option<PhysicsConfig>,
    /// Parsed for its errors (unknown keys, wrong types, with their lines);
    /// the settings are resolved on the profile ([`resolve_settings`]).
    #[serde(default)]
    #[expect(dead_code, reason = "parsed for its errors; resolved by `resolve_settings`")]
    navigator: NavigatorConfig,
    #[serde(default)]
    criteria: Criteria,
    /// Criteria for runs switched to learned perception (`--learned`);
    /// `[criteria]` when absent.
    learned_criteria: Option<Criteria>,
}

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
// Parsed once per scenario file, like `navigator::Task`, for its errors
// (unknown keys, wrong types, with their lines); the settings are resolved
// on the profile (`resolve_settings`).
#[allow(clippy::large_enum_variant)]
#[expect(dead_code, reason = "parsed for its errors; resolved by `resolve_settings`")]
enum RawTask {
    Sweep(SweepConfig),
    WallFollow(WallFollowConfig),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    #[serde(default = "default_rate")]
    rate_hz: f64,
    #[serde(default = "default_width")]
    width_px: u32,
    #[serde(default = "default_height")]
    height_px: u32,
    pan_rad: Option<f32>,
    tilt_rad: Option<f32>,
    #[serde(default)]
    shading: CameraShading,
}

fn default_rate() -> f64 {
    10.0
}
fn default_width() -> u32 {
    320
}
fn default_height() -> u32 {
    240
}

impl Default for RawCamera {
    fn default() -> Self {
        Self {
            rate_hz: default_rate(),
            width_px: default_width(),
            height_px: default_height(),
            pan_rad: None,
            tilt_rad: None,
            shading: CameraShading::Auto,
        }
    }
}

/// Camera settings of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CameraConfig {
    pub rate_hz: f64,
    pub width_px: u32,
    pub height_px: u32,
    pub pan_rad: f32,
    pub tilt_rad: f32,
    pub shading: CameraShading,
}

/// How the simulated camera shades its colour image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraShading {
    /// Textured when a perception module reads the image (any `learned`
    /// module), flat otherwise; frame dumps are always textured.
    #[default]
    Auto,
    Textured,
    Flat,
}

/// Which implementation answers each perception module.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModuleChoice {
    /// Ground truth from the renderer (test double).
    Oracle,
    /// The shipped ONNX network.
    Learned,
    /// Not used.
    None,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthChoice {
    /// Exact rendered depth (test double).
    Oracle,
    /// The robot's own RGB-D sensor (with the scenario's depth noise), hole-repaired.
    Sensor,
    /// Monocular network on RGB.
    LearnedRgb,
    /// Monocular network on RGB plus |frame difference| ("RGB-Delta").
    LearnedRgbDelta,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionConfig {
    pub litter: ModuleChoice,
    pub wall_objects: ModuleChoice,
    pub segmenter: ModuleChoice,
    pub depth: DepthChoice,
    /// Folder of the networks for `learned` modules (relative to the
    /// scenario file); default `assets/models` or `CLEANBOT_MODELS`.
    pub models: Option<PathBuf>,
    /// Which segmenter network (`wall_floor_fcn`, `wall_floor_noskip` or
    /// `wall_floor_fcn_doorways`, or any segmenter of `models`); unset, the
    /// task's own: `wall_floor_fcn_doorways` for sweeps, `wall_floor_fcn`
    /// for wall following (see `learned::SWEEP_SEGMENTER`). Filled in on
    /// loading, so reports name the network that ran.
    pub segmenter_model: Option<String>,
    /// Intra-op threads per network.
    pub threads: usize,
    /// Fewest visible pixels of an item the oracle litter detector reports
    /// (default [`crate::oracle::MIN_BOX_PIXELS`]). Raised, the oracle is a
    /// near-sighted test double: like a learned detector it misses small
    /// items far away, so exploration can be tested against that on true
    /// depth.
    pub oracle_litter_min_pixels: u32,
    /// Perception degraded to a stated quality (`[perception.perturb]`),
    /// on top of whichever modules run: for sensitivity studies.
    #[serde(skip_serializing_if = "PerturbConfig::is_identity")]
    pub perturb: PerturbConfig,
}

/// A task's segmenter network when the scenario names none.
fn default_segmenter(task: &Task) -> &'static str {
    match task {
        Task::Sweep(_) => crate::learned::SWEEP_SEGMENTER,
        Task::WallFollow(_) => crate::learned::SEGMENTER,
    }
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        Self {
            litter: ModuleChoice::Oracle,
            wall_objects: ModuleChoice::Oracle,
            segmenter: ModuleChoice::Oracle,
            depth: DepthChoice::Oracle,
            models: None,
            segmenter_model: None,
            threads: 1,
            oracle_litter_min_pixels: crate::oracle::MIN_BOX_PIXELS,
            perturb: PerturbConfig::default(),
        }
    }
}

/// Delay between frame capture and the command taking effect (compute time,
/// Wi-Fi to a server and back): `mean +- uniform jitter`, never negative.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatencyConfig {
    pub mean_secs: f64,
    pub jitter_secs: f64,
}

/// The robot base's own safety behaviour.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseConfig {
    /// The base stops its wheels when no fresh command has come for this
    /// long, as real bases do when their link goes quiet.
    pub watchdog_secs: f64,
}

impl Default for BaseConfig {
    fn default() -> Self {
        Self { watchdog_secs: 0.5 }
    }
}

/// An alert the run must raise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RequiredAlert {
    /// `obstacle_near_wall` or `object_on_wall`.
    pub kind: String,
    pub class: Option<WallObjectClass>,
}

/// Pass criteria; absent ones are not checked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Criteria {
    /// Share of reachable litter collected within the time limit.
    pub min_litter_share: Option<f64>,
    pub max_collisions: Option<u32>,
    /// Wall following: RMS and maximum of (gap - D_L) on straight stretches away from obstacles.
    pub max_offset_rms_m: Option<f64>,
    pub max_offset_error_m: Option<f64>,
    /// Wall following: distance driven along the wall.
    pub min_distance_m: Option<f64>,
    /// The task must report completion before the time limit.
    pub must_finish: bool,
    pub required_alerts: Vec<RequiredAlert>,
}

impl Default for Criteria {
    fn default() -> Self {
        Self {
            min_litter_share: None,
            max_collisions: Some(0),
            max_offset_rms_m: None,
            max_offset_error_m: None,
            min_distance_m: None,
            must_finish: false,
            required_alerts: Vec::new(),
        }
    }
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub source: PathBuf,
    /// The scenario text as loaded (for reseeding and for the record).
    pub source_text: String,
    pub world_path: PathBuf,
    pub world: World,
    pub robot: RobotSpec,
    pub start: Pose2,
    pub seed: u64,
    pub time_limit_secs: f64,
    /// Write an MCAP recording of the run (`record = true`, `--record`).
    pub record: bool,
    pub task: Task,
    pub camera: CameraConfig,
    pub perception: PerceptionConfig,
    pub sensor: SensorConfig,
    pub latency: LatencyConfig,
    pub faults: FaultConfig,
    pub base: BaseConfig,
    pub physics: PhysicsConfig,
    pub navigator: NavigatorConfig,
    pub criteria: Criteria,
    /// Replaces `criteria` in [`Scenario::with_learned_perception`].
    pub learned_criteria: Option<Criteria>,
}

/// What a scenario's perception modules provide the navigator.
pub fn provides(p: &PerceptionConfig) -> Provides {
    Provides {
        depth: match p.depth {
            DepthChoice::Oracle => DepthKind::Truth,
            DepthChoice::Sensor => DepthKind::Sensor,
            DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta => DepthKind::Estimated,
        },
        segmentation: p.segmenter != ModuleChoice::None,
        obstacle_detector: p.wall_objects != ModuleChoice::None,
        networks: [p.litter, p.wall_objects, p.segmenter].contains(&ModuleChoice::Learned)
            || matches!(p.depth, DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta),
    }
}

/// The navigator's and the task's settings of a scenario document: those of
/// its profile (`navigator.profile`, else the one that suits `perception`;
/// see [`NavigatorConfig::for_perception`]) with the file's `[navigator]`
/// and `[task]` keys on top, key by key. The sweep's seed is mixed with the
/// scenario's.
pub fn resolve_settings(
    doc: &toml::Table,
    file: &Path,
    perception: &PerceptionConfig,
    seed: u64,
) -> Result<(NavigatorConfig, Task), LoadError> {
    let err = |field: &str, reason: String| LoadError::invalid(file, field, reason);
    let table = |key: &str| {
        doc.get(key)
            .and_then(toml::Value::as_table)
            .cloned()
            .unwrap_or_default()
    };
    let nav_keys = table("navigator");
    let named = match nav_keys.get("profile") {
        Some(v) => Some(
            v.clone()
                .try_into::<Profile>()
                .map_err(|e| err("navigator.profile", e.to_string()))?,
        ),
        None => None,
    };
    let base = match named {
        Some(p) => NavigatorConfig::for_profile(p),
        None => NavigatorConfig::for_perception(&provides(perception)),
    };
    let navigator: NavigatorConfig = layered(&base, &nav_keys).map_err(|e| err("navigator", e))?;
    let mut task_keys = table("task");
    let kind = task_keys.remove("kind");
    let task = match kind.as_ref().and_then(toml::Value::as_str) {
        Some("sweep") => {
            let s: SweepConfig =
                layered(&SweepConfig::for_profile(navigator.profile), &task_keys).map_err(|e| err("task", e))?;
            Task::Sweep(SweepConfig {
                seed: s.seed ^ seed,
                ..s
            })
        }
        Some("wall_follow") => {
            Task::WallFollow(layered(&WallFollowConfig::default(), &task_keys).map_err(|e| err("task", e))?)
        }
        other => {
            return Err(err(
                "task.kind",
                format!("must be `sweep` or `wall_follow`, got {other:?}"),
            ));
        }
    };
    Ok((navigator, task))
}

/// `base` with the keys of `overrides` set on it, tables merged key by key.
fn layered<T: Serialize + serde::de::DeserializeOwned>(base: &T, overrides: &toml::Table) -> Result<T, String> {
    fn merge(into: &mut toml::Table, from: &toml::Table) {
        for (k, v) in from {
            match (into.get_mut(k), v) {
                (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
                _ => {
                    into.insert(k.clone(), v.clone());
                }
            }
        }
    }
    let mut merged = toml::Table::try_from(base).map_err(|e| e.to_string())?;
    merge(&mut merged, overrides);
    let value = toml::Value::Table(merged);
    serde_path_to_error::deserialize(value).map_err(|e| format!("{}: {}", e.path(), e.inner()))
}

impl Scenario {
    pub fn from_file(path: &Path) -> Result<Scenario, LoadError> {
        let text = read_source(path)?;
        Scenario::from_str(&text, path)
    }

    /// The default scenario, compiled in ([`DEFAULT_SCENARIO`]).
    pub fn default_scenario() -> Result<Scenario, LoadError> {
        Scenario::from_file(Path::new(DEFAULT_SCENARIO))
    }

    pub fn from_str(text: &str, file: &Path) -> Result<Scenario, LoadError> {
        let raw: RawScenario = parse_toml(file, text)?;
        let err = |field: &str, reason: String| LoadError::invalid(file, field, reason);
        let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
        let world_path = base.join(&raw.world);
        let world_text = read_source(&world_path).map_err(|e| match e {
            LoadError::Io { cause, .. } => err(
                "world",
                format!("cannot read world file {}: {cause}", world_path.display()),
            ),
            other => other,
        })?;
        let world = World::from_str(&world_text, &world_path, raw.seed)?;
        let robot = RobotSpec::resolve(&raw.robot, &base).map_err(|e| match e {
            LoadError::Invalid { reason, .. } => err("robot", reason),
            other => other,
        })?;
        let start = match (&raw.spawn, raw.pose) {
            (Some(_), Some(_)) => return Err(err("pose", "give either `spawn` or `pose`, not both".into())),
            (Some(name), None) => {
                let s = world.spawn(name).ok_or_else(|| {
                    let names: Vec<&str> = world.spawns.iter().map(|s| s.name.as_str()).collect();
                    err(
                        "spawn",
                        format!("world has no spawn `{name}`; it has: {}", names.join(", ")),
                    )
                })?;
                Pose2::new(f64::from(s.x_m), f64::from(s.y_m), f64::from(s.yaw_rad))
            }
            (None, Some(p)) => {
                if !p.iter().all(|x| x.is_finite()) {
                    return Err(err("pose", "must be finite `[x, y, yaw_rad]`".into()));
                }
                if !world.on_floor(glam::Vec2::new(p[0] as f32, p[1] as f32)) {
                    return Err(err("pose", format!("({}, {}) is not on the world's floor", p[0], p[1])));
                }
                Pose2::new(p[0], p[1], p[2])
            }
            (None, None) => {
                let s = world
                    .spawns
                    .first()
                    .ok_or_else(|| err("spawn", "world has no spawns; give `pose`".into()))?;
                Pose2::new(f64::from(s.x_m), f64::from(s.y_m), f64::from(s.yaw_rad))
            }
        };
        let start_field = if raw.pose.is_some() { "pose" } else { "spawn" };
        if let Some((what, d)) = world.nearest_solid(glam::Vec2::new(start.x_m as f32, start.y_m as f32))
            && d < robot.body_radius_m
        {
            return Err(err(
                start_field,
                format!(
                    "the robot's body (radius {:.3} m) at ({:.2}, {:.2}) overlaps {what}, whose outline is {:.3} m from its centre",
                    robot.body_radius_m,
                    start.x_m,
                    start.y_m,
                    d.max(0.0)
                ),
            ));
        }
        if !(raw.time_limit_secs.is_finite() && raw.time_limit_secs > 0.0 && raw.time_limit_secs <= 86_400.0) {
            return Err(err(
                "time_limit_secs",
                format!("must lie in (0, 86400], got {}", raw.time_limit_secs),
            ));
        }
        let c = &raw.camera;
        if !(c.rate_hz.is_finite() && c.rate_hz > 0.0 && c.rate_hz <= 100.0) {
            return Err(err(
                "camera.rate_hz",
                format!("must lie in (0, 100], got {}", c.rate_hz),
            ));
        }
        for (f, v) in [("camera.width_px", c.width_px), ("camera.height_px", c.height_px)] {
            if !(8..=4096).contains(&v) {
                return Err(err(f, format!("must lie in 8..=4096, got {v}")));
            }
        }
        let camera = CameraConfig {
            rate_hz: c.rate_hz,
            width_px: c.width_px,
            height_px: c.height_px,
            pan_rad: c.pan_rad.unwrap_or(robot.camera.pan_rad),
            tilt_rad: c.tilt_rad.unwrap_or(robot.camera.tilt_rad),
            shading: c.shading,
        };
        for (f, v, limits) in [
            ("camera.pan_rad", camera.pan_rad, robot.camera.pan_limits_rad),
            ("camera.tilt_rad", camera.tilt_rad, robot.camera.tilt_limits_rad),
        ] {
            if !v.is_finite() {
                return Err(err(f, "must be finite".into()));
            }
            if let Some([lo, hi]) = limits
                && !(lo..=hi).contains(&v)
            {
                return Err(err(f, format!("{v} is outside the robot's range {lo}..{hi}")));
            }
        }
        let l = raw.latency;
        if !(l.mean_secs.is_finite() && l.mean_secs >= 0.0 && l.mean_secs <= 5.0) {
            return Err(err(
                "latency.mean_secs",
                format!("must lie in 0..=5 s, got {}", l.mean_secs),
            ));
        }
        if !(l.jitter_secs.is_finite() && l.jitter_secs >= 0.0 && l.jitter_secs <= 5.0) {
            return Err(err(
                "latency.jitter_secs",
                format!("must lie in 0..=5 s, got {}", l.jitter_secs),
            ));
        }
        let physics = raw.physics.unwrap_or_default();
        if !(physics.dt_secs >= 1e-4 && physics.dt_secs <= 0.02) {
            return Err(err(
                "physics.dt_secs",
                format!("must lie in [0.0001, 0.02] s, got {}", physics.dt_secs),
            ));
        }
        let slip = physics.slip;
        for (f, v) in [("physics.slip.left", slip.left), ("physics.slip.right", slip.right)] {
            if !(v.is_finite() && (-0.5..0.9).contains(&v)) {
                return Err(err(f, format!("must lie in -0.5..0.9, got {v}")));
            }
        }
        if !(slip.noise_std.is_finite() && (0.0..0.5).contains(&slip.noise_std)) {
            return Err(err(
                "physics.slip.noise_std",
                format!("must lie in 0..0.5, got {}", slip.noise_std),
            ));
        }
        if let Some(r) = raw.sensor.rgb {
            if !(r.exposure.is_finite() && r.exposure > 0.0 && r.exposure < 20.0) {
                return Err(err(
                    "sensor.rgb.exposure",
                    format!("must lie in (0, 20), got {}", r.exposure),
                ));
            }
            if !(r.noise_std.is_finite() && r.noise_std >= 0.0 && r.noise_std < 128.0) {
                return Err(err(
                    "sensor.rgb.noise_std",
                    format!("must lie in 0..128 levels, got {}", r.noise_std),
                ));
            }
        }
        if let Some(d) = raw.sensor.depth
            && !(d.dropout_prob >= 0.0 && d.dropout_prob < 1.0 && d.sigma_base_m >= 0.0 && d.sigma_per_m2 >= 0.0)
        {
            return Err(err(
                "sensor.depth",
                "dropout_prob must lie in 0..1 and the noise terms be non-negative".into(),
            ));
        }
        raw.faults.validate().map_err(|e| err(&e.field, e.reason))?;
        let period_secs = 1.0 / raw.camera.rate_hz;
        let w = raw.base.watchdog_secs;
        if !(w.is_finite() && w > period_secs && w <= 60.0) {
            return Err(err(
                "base.watchdog_secs",
                format!(
                    "must exceed the camera's frame period ({period_secs:.3} s, a command comes once a frame) \
                     and be at most 60 s, got {w}"
                ),
            ));
        }
        let mut p = raw.perception;
        if let Some(m) = &p.models {
            p.models = Some(base.join(m));
        }
        if !(1..=1_000_000).contains(&p.oracle_litter_min_pixels) {
            return Err(err(
                "perception.oracle_litter_min_pixels",
                format!("must lie in 1..=1000000 pixels, got {}", p.oracle_litter_min_pixels),
            ));
        }
        p.perturb.validate().map_err(|e| {
            err(
                &format!("perception.perturb.{}", e.field),
                format!("must lie in {}, got {}", e.range, e.value),
            )
        })?;
        if !(1..=16).contains(&p.threads) {
            return Err(err(
                "perception.threads",
                format!("must lie in 1..=16, got {}", p.threads),
            ));
        }
        let uses_learned = [p.litter, p.wall_objects, p.segmenter].contains(&ModuleChoice::Learned)
            || matches!(p.depth, DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta);
        if uses_learned {
            let dir = p.models.clone().unwrap_or_else(crate::learned::default_models_dir);
            crate::learned::open(&dir, p.threads).map_err(|e| err("perception.models", e.to_string()))?;
        }
        // The task's table was parsed whole (its keys and types checked); its
        // settings are resolved below, with the navigator's.
        match raw.task {
            RawTask::Sweep(_) => {
                if !matches!(robot.tool, CleaningTool::Intake { .. }) {
                    return Err(err(
                        "task.kind",
                        format!("sweeping needs a robot with an intake; `{}` has none", robot.name),
                    ));
                }
                if p.litter == ModuleChoice::None {
                    return Err(err(
                        "perception.litter",
                        "sweeping needs a litter detector (`oracle` or `learned`)".into(),
                    ));
                }
            }
            RawTask::WallFollow(_) => {
                if p.segmenter == ModuleChoice::None {
                    return Err(err(
                        "perception.segmenter",
                        "wall following needs a wall/floor segmenter".into(),
                    ));
                }
            }
        }
        let doc: toml::Table = toml::from_str(text).map_err(|e| err("(document)", e.to_string()))?;
        let (navigator, task) = resolve_settings(&doc, file, &p, raw.seed)?;
        task.validate(robot.drive.max_speed_mps)
            .map_err(|e| err(&format!("task.{}", e.field), e.reason))?;
        navigator
            .validate()
            .and_then(|()| navigator.check_perception(&task, &provides(&p)))
            .map_err(|e| err(&format!("navigator.{}", e.field), e.reason))?;
        if p.depth == DepthChoice::Sensor && !robot.camera.has_depth {
            return Err(err(
                "perception.depth",
                format!("`sensor` needs an RGB-D camera; `{}` has a plain camera", robot.name),
            ));
        }
        if raw.sensor.depth.is_some() && !robot.camera.has_depth {
            return Err(err(
                "sensor.depth",
                format!("`{}` has no depth sensor to add noise to", robot.name),
            ));
        }
        for (table, cr) in std::iter::once(("criteria", &raw.criteria))
            .chain(raw.learned_criteria.as_ref().map(|c| ("learned_criteria", c)))
        {
            if let Some(s) = cr.min_litter_share
                && !(0.0..=1.0).contains(&s)
            {
                return Err(err(
                    &format!("{table}.min_litter_share"),
                    format!("must lie in 0..=1, got {s}"),
                ));
            }
            for (i, a) in cr.required_alerts.iter().enumerate() {
                if !matches!(a.kind.as_str(), "obstacle_near_wall" | "object_on_wall") {
                    return Err(err(
                        &format!("{table}.required_alerts[{i}].kind"),
                        format!("must be `obstacle_near_wall` or `object_on_wall`, got `{}`", a.kind),
                    ));
                }
            }
        }
        let name = raw.name.unwrap_or_else(|| {
            file.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "scenario".into())
        });
        if name.is_empty() || name.contains(['/', '\\']) {
            return Err(err("name", "must be non-empty and contain no path separators".into()));
        }
        if p.segmenter_model.is_none() {
            p.segmenter_model = Some(default_segmenter(&task).into());
        }
        Ok(Scenario {
            name,
            description: raw.description.unwrap_or_default(),
            source: file.to_path_buf(),
            source_text: text.to_string(),
            world_path,
            world,
            robot,
            start,
            seed: raw.seed,
            time_limit_secs: raw.time_limit_secs,
            record: raw.record,
            task,
            camera,
            perception: p,
            sensor: raw.sensor,
            latency: raw.latency,
            faults: raw.faults,
            base: raw.base,
            learned_criteria: raw.learned_criteria,
            physics,
            navigator,
            criteria: raw.criteria,
        })
    }

    /// The same scenario file loaded with another seed (litter scatter, noise, slip).
    pub fn reseeded(&self, seed: u64) -> Result<Scenario, LoadError> {
        let mut value: toml::Table = toml::from_str(&self.source_text)
            .map_err(|e| LoadError::invalid(&self.source, "(document)", e.to_string()))?;
        value.insert("seed".into(), toml::Value::Integer(seed as i64));
        let text = toml::to_string(&value).map_err(|e| LoadError::invalid(&self.source, "seed", e.to_string()))?;
        Scenario::from_str(&text, &self.source)
    }

    /// The same scenario file with some of its keys set, as `sim run --set`
    /// gives them: each override is `dotted.key=VALUE`, VALUE a TOML value
    /// (`true`, `0.08`, `"learned"`, `[1, 2]`) or else taken as a string.
    /// Missing tables on the way are created. A key the scenario format does
    /// not know, or a value of the wrong type, is the same error it would be
    /// in the file, naming the key.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Scenario, LoadError> {
        let mut doc: toml::Table = toml::from_str(&self.source_text)
            .map_err(|e| LoadError::invalid(&self.source, "(document)", e.to_string()))?;
        for o in overrides {
            let bad = |reason: String| LoadError::invalid(&self.source, format!("--set {o}"), reason);
            let Some((key, text)) = o.split_once('=') else {
                return Err(bad(
                    "expected KEY=VALUE, for example task.retrace_tight_spots=true".into()
                ));
            };
            let (key, text) = (key.trim(), text.trim());
            let parts: Vec<&str> = key.split('.').collect();
            if parts.iter().any(|p| p.is_empty()) {
                return Err(bad(format!(
                    "`{key}` is not a dotted key such as navigator.free_space.clearance_margin_m"
                )));
            }
            let value = match toml::from_str::<toml::Table>(&format!("v = {text}")) {
                Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(text.into())),
                Err(_) => toml::Value::String(text.into()),
            };
            let mut table = &mut doc;
            for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
                let entry = table
                    .entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                table = entry
                    .as_table_mut()
                    .ok_or_else(|| bad(format!("`{}` is a value, not a table", parts[..=i].join("."))))?;
            }
            table.insert(parts[parts.len() - 1].to_string(), value);
        }
        let text = toml::to_string(&doc).map_err(|e| LoadError::invalid(&self.source, "--set", e.to_string()))?;
        Scenario::from_str(&text, &self.source).map_err(|e| match e {
            // Line numbers in the reason count lines of the rewritten document.
            LoadError::Invalid { file, field, reason } => LoadError::Invalid {
                file,
                field,
                reason: format!("{reason} (the file with --set {})", overrides.join(" --set ")),
            },
            other => other,
        })
    }

    /// The scenario with every ground-truth perception module its task uses
    /// replaced by the shipped networks: litter (sweeping), wall objects and
    /// segmentation (wall following) become `learned`; oracle depth becomes
    /// the robot's depth sensor where it has one and the RGB-Delta network
    /// where it has a plain camera (a real sensor stays). A sweep on a depth
    /// network also runs the learned segmenter and floor-obstacle detector
    /// (unless the file has them `none`). The navigator's and the task's
    /// settings are resolved again for the new perception (its profile, the
    /// file's keys on top; see [`resolve_settings`]). Judged by
    /// `[learned_criteria]` when the file has them.
    pub fn with_learned_perception(&self) -> Result<Scenario, LoadError> {
        let mut sc = self.clone();
        let sweep = matches!(sc.task, Task::Sweep(_));
        let p = &mut sc.perception;
        // Only the modules the task uses (a sweep reads no wall objects).
        let modules = if sweep {
            vec![&mut p.litter]
        } else {
            vec![&mut p.wall_objects, &mut p.segmenter]
        };
        for m in modules {
            if *m == ModuleChoice::Oracle {
                *m = ModuleChoice::Learned;
            }
        }
        // Wall following reads no litter detector: none runs, so no ground
        // truth is left anywhere in the loop.
        if !sweep {
            p.litter = ModuleChoice::None;
        }
        if p.depth == DepthChoice::Oracle {
            p.depth = if sc.robot.camera.has_depth {
                DepthChoice::Sensor
            } else {
                DepthChoice::LearnedRgbDelta
            };
        }
        // Monocular depth misses thin chair legs and misjudges walls seen
        // close up: a sweep on it also reads the segmented floor and the
        // floor-obstacle detector, which the monocular profile declares as
        // obstacle sources.
        if sweep && matches!(p.depth, DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta) {
            for m in [&mut p.wall_objects, &mut p.segmenter] {
                if *m != ModuleChoice::None {
                    *m = ModuleChoice::Learned;
                }
            }
        }
        // The navigator's settings follow the new perception: its profile,
        // with the file's keys on top.
        let doc: toml::Table = toml::from_str(&self.source_text)
            .map_err(|e| LoadError::invalid(&self.source, "(document)", e.to_string()))?;
        let (navigator, task) = resolve_settings(&doc, &self.source, &sc.perception, self.seed)?;
        navigator
            .check_perception(&task, &provides(&sc.perception))
            .map_err(|e| LoadError::invalid(&self.source, format!("navigator.{}", e.field), e.reason))?;
        sc.navigator = navigator;
        sc.task = task;
        let p = &sc.perception;
        let dir = p.models.clone().unwrap_or_else(crate::learned::default_models_dir);
        crate::learned::open(&dir, p.threads)
            .map_err(|e| LoadError::invalid(&self.source, "perception.models", e.to_string()))?;
        if let Some(c) = &sc.learned_criteria {
            sc.criteria = c.clone();
        }
        Ok(sc)
    }

    /// The segmenter network a `learned` segmenter runs: the scenario's
    /// `perception.segmenter_model`, else the task's default.
    pub fn segmenter_model(&self) -> &str {
        self.perception
            .segmenter_model
            .as_deref()
            .unwrap_or_else(|| default_segmenter(&self.task))
    }

    /// Whether any perception module runs a network.
    pub fn uses_learned(&self) -> bool {
        let p = &self.perception;
        [p.litter, p.wall_objects, p.segmenter].contains(&ModuleChoice::Learned)
            || matches!(p.depth, DepthChoice::LearnedRgb | DepthChoice::LearnedRgbDelta)
    }

    /// The shading the camera renders with in this run (see [`CameraShading`]).
    pub fn shading(&self) -> Shading {
        match self.camera.shading {
            CameraShading::Textured => Shading::Textured,
            CameraShading::Flat => Shading::Flat,
            CameraShading::Auto if self.uses_learned() => Shading::Textured,
            CameraShading::Auto => Shading::Flat,
        }
    }

    pub fn task_kind(&self) -> &'static str {
        match self.task {
            Task::Sweep(_) => "sweep",
            Task::WallFollow(_) => "wall_follow",
        }
    }
}
