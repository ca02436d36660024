//! `report.json`: everything a run measured, and whether it passed.

use serde::Serialize;

use crate::physics::CollisionEvent;

/// Occupied map cells farther than this from anything that stands on the
/// floor are phantoms (a cell is 0.1 m; a well-placed obstacle point lies in
/// a cell whose centre is within 0.07 m of it).
pub const PHANTOM_DISTANCE_M: f32 = 0.2;

/// Per-frame record kept for plots and the trajectory file.
#[derive(Clone, Copy, Debug)]
pub struct TrajectorySample {
    pub time_secs: f64,
    pub truth: navigator::Pose2,
    pub odom_in_world: navigator::Pose2,
    pub command: navigator::WheelCommand,
    /// The behaviour's state after this frame, an index into the run's
    /// table of state names (`state_names`).
    pub state_ix: u16,
}

/// One item's sightings, over the frames before it was collected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LitterSightings {
    /// Frames in which at least `min_pixels` of the item showed (the oracle
    /// detector's visibility rule).
    pub frames_in_view: u32,
    /// Nearest robot-centre distance at which it was in view.
    pub nearest_in_view_m: Option<f32>,
    /// Frames in which a litter box the navigator was given overlapped the
    /// item's true box at IoU >= `scoring::DETECTION_IOU`.
    pub frames_detected: u32,
    pub first_detected_secs: Option<f64>,
    /// Nearest robot-centre distance at which it was detected.
    pub nearest_detected_m: Option<f32>,
    /// Highest score of a box that overlapped it at that IoU.
    pub best_score: Option<f32>,
}

/// Why a reachable item was not collected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MissReason {
    /// The camera never showed it: exploration did not bring it into view.
    NeverInView,
    /// In view, but no reported box matched it: the detector missed it.
    NeverDetected,
    /// Reported, but not collected: the navigator's part.
    NotCollected,
}

impl LitterSightings {
    /// Why an item that was not collected was missed.
    pub fn miss_reason(&self) -> MissReason {
        if self.frames_detected > 0 {
            MissReason::NotCollected
        } else if self.frames_in_view > 0 {
            MissReason::NeverDetected
        } else {
            MissReason::NeverInView
        }
    }
}

/// Counts of reachable, uncollected items by [`MissReason`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MissedLitter {
    pub never_in_view: usize,
    pub never_detected: usize,
    pub not_collected: usize,
}

impl MissedLitter {
    pub fn add(&mut self, reason: MissReason) {
        match reason {
            MissReason::NeverInView => self.never_in_view += 1,
            MissReason::NeverDetected => self.never_detected += 1,
            MissReason::NotCollected => self.not_collected += 1,
        }
    }

    pub fn total(&self) -> usize {
        self.never_in_view + self.never_detected + self.not_collected
    }
}

/// One pass criterion with its measured value and bound.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CriterionResult {
    pub name: String,
    pub measured: f64,
    /// `<=` or `>=`.
    pub comparison: &'static str,
    pub bound: f64,
    pub passed: bool,
}

impl CriterionResult {
    pub fn at_most(name: &str, measured: f64, bound: f64) -> Self {
        Self {
            name: name.into(),
            measured,
            comparison: "<=",
            bound,
            passed: measured.is_finite() && measured <= bound,
        }
    }

    pub fn at_least(name: &str, measured: f64, bound: f64) -> Self {
        Self {
            name: name.into(),
            measured,
            comparison: ">=",
            bound,
            passed: measured.is_finite() && measured >= bound,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LitterItem {
    pub instance: u32,
    pub class: String,
    pub x_m: f32,
    pub y_m: f32,
    pub reachable: bool,
    pub collected_at_secs: Option<f64>,
    /// How the camera and the detector met it before it was collected.
    pub sightings: LitterSightings,
    /// Why it was missed, for a reachable item that was not collected.
    pub missed: Option<MissReason>,
    /// What the navigator did about it.
    pub targeted: TargetHistory,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LitterReport {
    pub total: usize,
    pub reachable: usize,
    pub collected: usize,
    pub collected_reachable: usize,
    pub share_of_reachable: f64,
    /// Items that were in view at least once, and that a litter box matched
    /// at least once (see [`LitterSightings`]).
    pub in_view: usize,
    pub detected: usize,
    /// Reachable items not collected, by [`MissReason`].
    pub missed: MissedLitter,
    /// `(time, cumulative count)` at every collection.
    pub collected_over_time: Vec<(f64, usize)>,
    pub items: Vec<LitterItem>,
}

/// How well a sweep's map (the navigator's occupancy grid, drawn in
/// `nav_map.png`) matches the world at the end of the run. Only cells whose
/// centre lies on the world's floor count: what the map holds beyond a wall
/// is neither right nor wrong.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MapReport {
    pub cell_m: f64,
    /// Cells the map has seen (free or occupied).
    pub known_cells: usize,
    pub occupied_cells: usize,
    /// Occupied cells whose centre is farther than `phantom_distance_m` from
    /// every wall, obstacle and floor-standing fixture: obstacles perception
    /// put on empty floor.
    pub phantom_cells: usize,
    /// `phantom_cells / occupied_cells` (0 without occupied cells).
    pub phantom_share: f64,
    pub phantom_distance_m: f64,
    /// Free cells whose centre lies more than half a cell inside a wall,
    /// obstacle or fixture footprint (under a chair's seat the floor really
    /// is seen, between its legs).
    pub free_inside_obstacle_cells: usize,
}

/// Summary statistics of a series.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    pub count: usize,
    pub mean: f64,
    pub rms: f64,
    pub max_abs: f64,
    pub median: f64,
}

impl Stats {
    pub fn of(values: &[f64]) -> Stats {
        if values.is_empty() {
            return Stats::default();
        }
        let n = values.len() as f64;
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        Stats {
            count: values.len(),
            mean: values.iter().sum::<f64>() / n,
            rms: (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            max_abs: values.iter().map(|v| v.abs()).fold(0.0, f64::max),
            median: sorted[sorted.len() / 2],
        }
    }
}

/// One sample of the D_L trace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OffsetSample {
    pub time_secs: f64,
    /// D_L the navigator aimed for.
    pub desired_m: Option<f64>,
    /// True gap between body and followed wall.
    pub true_m: Option<f64>,
    /// Gap the navigator measured from the camera.
    pub estimated_m: Option<f64>,
    /// Straight stretch away from obstacles and corners (where the criteria apply).
    pub straight: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WallFollowReport {
    pub side: String,
    pub nominal_offset_m: f64,
    pub distance_along_wall_m: f64,
    pub finished: bool,
    /// `true gap - D_L` on straight stretches.
    pub offset_error_straight: Stats,
    /// `true gap - D_L` everywhere.
    pub offset_error_all: Stats,
    /// `estimated gap - true gap`, where both exist.
    pub estimate_error: Stats,
    pub trace: Vec<OffsetSample>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AlertRecord {
    pub time_secs: f64,
    pub kind: String,
    pub class: String,
    pub detail: serde_json::Value,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EventRecord {
    pub time_secs: f64,
    pub event: serde_json::Value,
    /// `path_blocked` with an obstacle point: how far that point, placed in
    /// the world where the navigator believed it lay relative to the robot,
    /// is from the nearest thing standing (walls, obstacles, floor
    /// fixtures; negative inside one). Scoring only: the navigator never
    /// sees it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle_truth_distance_m: Option<f64>,
    /// That point in the world frame (metres).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle_world: Option<[f64; 2]>,
    /// What lies where the navigator saw its obstacle.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blocked_by: Option<BlockCause>,
    /// The litter item (instance) whose track the event names: the item
    /// nearest the track's position when last seen, within
    /// [`TRACK_ITEM_DISTANCE_M`] plus [`TRACK_ITEM_DISTANCE_PER_M`] per metre
    /// of the track's range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub item: Option<u32>,
}

/// How near a litter track's position (placed in the world relative to the
/// true robot) an item must lie for the track to be that item's, at zero
/// range, and how much farther per metre of range.
pub const TRACK_ITEM_DISTANCE_M: f32 = 0.3;
pub const TRACK_ITEM_DISTANCE_PER_M: f32 = 0.15;

/// What the navigator did about one litter item, from the events that name
/// one of its tracks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct TargetHistory {
    /// Tracks started on it (`litter_seen`).
    pub tracks: u32,
    pub chosen: u32,
    pub blocked: u32,
    pub unreachable: u32,
    pub lost: u32,
    /// What ended the last way to it that was blocked.
    pub last_blocked_by: Option<BlockCause>,
}

/// What ended a way the navigator found blocked, by the truth at its
/// obstacle point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BlockCause {
    /// Something standing (wall, obstacle, floor fixture) within the map
    /// report's phantom distance (0.2 m).
    Standing,
    /// Nothing standing, but a litter item not yet collected within
    /// [`LITTER_BLOCK_DISTANCE_M`]: the navigator took litter for an
    /// obstacle.
    Litter,
    /// Nothing there: a phantom.
    Phantom,
}

/// How near a litter item's centre a block point must lie to be put down
/// to that item.
pub const LITTER_BLOCK_DISTANCE_M: f32 = 0.12;

/// A sweep's `path_blocked` events by what ended them (see
/// [`EventRecord::blocked_by`]).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct BlockReport {
    pub path_blocked: usize,
    pub by_litter: usize,
    pub by_phantom: usize,
    /// The phantom blocks by what gave the navigator their point.
    pub phantom_sources: std::collections::BTreeMap<navigator::freespace::ObstacleSource, usize>,
    /// Targets given up as unreachable, and those whose last block was by a
    /// litter item or a phantom point.
    pub targets_unreachable: usize,
    pub unreachable_after_litter: usize,
    pub unreachable_after_phantom: usize,
}

/// Wall-clock figures; excluded when comparing reports for determinism.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    pub wall_time_secs: f64,
    /// Simulated over wall time of the whole run: setup, loop and outputs.
    pub real_time_factor: f64,
    /// Simulated over wall time of the loop alone (what long runs approach).
    pub loop_real_time_factor: f64,
    /// Opening the graphics device, building meshes, pipelines and networks.
    pub setup_ms: f64,
    pub render_ms: Stats,
    pub navigator_ms: Stats,
    /// Per call of each perception module (`litter`, `wall_objects`,
    /// `segmenter`, `depth`), measured around the module; part of `navigator_ms`.
    pub perception_ms: std::collections::BTreeMap<String, Stats>,
    pub physics_ms_per_sim_sec: f64,
    pub output_ms: f64,
    pub adapter: String,
    pub peak_rss_mb: Option<f64>,
    /// Resident memory every simulated minute.
    pub rss_mb_over_time: Vec<RssSample>,
    /// Runs through a navigator node (`--navigator`): round trips and traffic.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkTiming>,
}

/// Round trips and traffic of a run through a navigator node (wall-clock
/// figures, so they belong to the timing).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LinkTiming {
    /// `lockstep` or `realtime`.
    pub mode: String,
    pub endpoint: String,
    pub steps_sent: u64,
    pub replies: u64,
    /// Steps the node answered with a refusal (a part missing or refused).
    pub refused: u64,
    /// Send to reply, milliseconds.
    pub round_trip_ms: Stats,
    pub round_trip_p99_ms: f64,
    /// Bytes of the camera image message per frame (PNG).
    pub image_bytes_mean: f64,
    /// Bytes of all messages per step.
    pub step_bytes_mean: f64,
}

/// One memory sample: resident set size, and how much of it the run's own
/// per-frame records (trajectory, offset trace, timings, events) account
/// for, so that growth beyond those records would show a leak.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RssSample {
    pub time_secs: f64,
    pub resident_mb: f64,
    pub per_frame_records_mb: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    pub scenario: String,
    pub scenario_file: String,
    pub description: String,
    pub world: String,
    pub robot: String,
    pub task: String,
    pub seed: u64,
    pub version: String,
    /// Which implementation answered each perception module.
    pub perception: super::PerceptionConfig,
    /// `tract` or `onnxruntime (LIB)` when a module is learned.
    pub inference_backend: Option<String>,
    /// How the camera shaded its colour image (`textured` or `flat`).
    pub camera_shading: crate::render::Shading,
    /// `running`, `passed`, `failed`, `interrupted` or `error`.
    pub status: String,
    pub passed: bool,
    pub error: Option<String>,
    pub criteria: Vec<CriterionResult>,
    pub sim_time_secs: f64,
    pub time_limit_secs: f64,
    pub frames: u64,
    pub physics_steps: u64,
    pub path_length_m: f64,
    pub final_odometry_error_m: f64,
    pub collisions: Vec<CollisionEvent>,
    pub contact_time_secs: f64,
    pub max_penetration_m: f64,
    pub litter: Option<LitterReport>,
    /// Sweeps: the navigator's map against the world.
    pub map: Option<MapReport>,
    /// Sweeps: what ended the ways the navigator found blocked.
    pub blocks: Option<BlockReport>,
    pub wall_follow: Option<WallFollowReport>,
    pub alerts: Vec<AlertRecord>,
    pub events: Vec<EventRecord>,
    /// Seconds spent in each navigator state.
    pub state_time_secs: std::collections::BTreeMap<String, f64>,
    /// The faults injected (`[faults]`), the frames the navigator refused
    /// and the base watchdog's stops.
    pub faults: crate::faults::FaultLog,
    pub timing: Timing,
}

impl Report {
    /// A placeholder written at the start of a run, so an interrupted run
    /// never leaves something that looks like a pass.
    pub fn running(scenario: &super::Scenario) -> Report {
        Report {
            scenario: scenario.name.clone(),
            scenario_file: scenario.source.display().to_string(),
            description: scenario.description.clone(),
            world: scenario.world.name.clone(),
            robot: scenario.robot.name.clone(),
            task: scenario.task_kind().into(),
            seed: scenario.seed,
            version: env!("CARGO_PKG_VERSION").into(),
            perception: scenario.perception.clone(),
            inference_backend: scenario.uses_learned().then(|| crate::learned::backend().to_string()),
            camera_shading: scenario.shading(),
            status: "running".into(),
            passed: false,
            error: None,
            criteria: Vec::new(),
            sim_time_secs: 0.0,
            time_limit_secs: scenario.time_limit_secs,
            frames: 0,
            physics_steps: 0,
            path_length_m: 0.0,
            final_odometry_error_m: 0.0,
            collisions: Vec::new(),
            contact_time_secs: 0.0,
            max_penetration_m: 0.0,
            litter: None,
            map: None,
            blocks: None,
            wall_follow: None,
            alerts: Vec::new(),
            events: Vec::new(),
            state_time_secs: Default::default(),
            faults: crate::faults::FaultLog::default(),
            timing: Timing::default(),
        }
    }
}

/// One run of a multi-seed batch (`sim run --seeds`): what a reader scans a
/// column of seeds for.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedRow {
    pub seed: u64,
    pub status: String,
    pub passed: bool,
    /// Criteria the run failed, by name.
    pub failed: Vec<String>,
    /// Sweeps: litter collected, and how much there was.
    pub litter_collected: Option<usize>,
    pub litter_total: Option<usize>,
    /// Sweeps: reachable items missed, by why.
    pub litter_missed: Option<MissedLitter>,
    pub blocks: Option<BlockReport>,
    pub contacts: usize,
    pub first_contact_secs: Option<f64>,
    /// What the body touched (names, each once, in order of first contact).
    pub touched: Vec<String>,
    /// Wall following: offset error RMS on straight stretches (metres).
    pub straight_offset_rms_m: Option<f64>,
    pub path_length_m: f64,
    pub sim_time_secs: f64,
    pub real_time_factor: f64,
}

impl SeedRow {
    pub fn from_report(r: &Report) -> SeedRow {
        let mut touched: Vec<String> = Vec::new();
        for c in &r.collisions {
            if !touched.contains(&c.name) {
                touched.push(c.name.clone());
            }
        }
        SeedRow {
            seed: r.seed,
            status: r.status.clone(),
            passed: r.passed,
            failed: r
                .criteria
                .iter()
                .filter(|c| !c.passed)
                .map(|c| c.name.clone())
                .collect(),
            litter_collected: r.litter.as_ref().map(|l| l.collected),
            litter_total: r.litter.as_ref().map(|l| l.total),
            litter_missed: r.litter.as_ref().map(|l| l.missed),
            blocks: r.blocks.clone(),
            contacts: r.collisions.len(),
            first_contact_secs: r.collisions.first().map(|c| c.time_secs),
            touched,
            straight_offset_rms_m: r
                .wall_follow
                .as_ref()
                .filter(|w| w.offset_error_straight.count > 0)
                .map(|w| w.offset_error_straight.rms),
            path_length_m: r.path_length_m,
            sim_time_secs: r.sim_time_secs,
            real_time_factor: r.timing.real_time_factor,
        }
    }
}

/// A multi-seed batch as a Markdown table, one row per seed and a total.
pub fn seeds_markdown(scenario: &str, rows: &[SeedRow]) -> String {
    use std::fmt::Write;
    let mut s = format!("# {scenario} over {} seeds\n\n", rows.len());
    s.push_str(
        "| seed | result | litter | missed: never in view / never detected / not collected | ways blocked (by litter / by phantoms) | targets given up (after a litter / phantom block) | contacts | first contact (s) | touched | straight offset RMS (cm) | path (m) | RTF |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    let opt = |v: Option<String>| v.unwrap_or_else(|| "-".into());
    for r in rows {
        let result = if r.passed {
            "passed".to_string()
        } else if r.failed.is_empty() {
            r.status.clone()
        } else {
            format!("{} ({})", r.status, r.failed.join(", "))
        };
        let litter = match (r.litter_collected, r.litter_total) {
            (Some(c), Some(t)) => format!("{c} / {t}"),
            _ => "-".into(),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.1}x |",
            r.seed,
            result,
            litter,
            opt(r
                .litter_missed
                .map(|m| format!("{} / {} / {}", m.never_in_view, m.never_detected, m.not_collected))),
            opt(r
                .blocks
                .as_ref()
                .map(|b| format!("{} ({} / {})", b.path_blocked, b.by_litter, b.by_phantom))),
            opt(r.blocks.as_ref().map(|b| format!(
                "{} ({} / {})",
                b.targets_unreachable, b.unreachable_after_litter, b.unreachable_after_phantom
            ))),
            r.contacts,
            opt(r.first_contact_secs.map(|t| format!("{t:.1}"))),
            if r.touched.is_empty() {
                "-".into()
            } else {
                r.touched.join(", ")
            },
            opt(r.straight_offset_rms_m.map(|m| format!("{:.2}", 100.0 * m))),
            r.path_length_m,
            r.real_time_factor,
        );
    }
    let passed = rows.iter().filter(|r| r.passed).count();
    let collected: usize = rows.iter().filter_map(|r| r.litter_collected).sum();
    let total: usize = rows.iter().filter_map(|r| r.litter_total).sum();
    let contacts: usize = rows.iter().map(|r| r.contacts).sum();
    let touching = rows.iter().filter(|r| r.contacts > 0).count();
    let _ = write!(
        s,
        "\n{passed} of {} passed; {touching} touched something ({contacts} contacts)",
        rows.len()
    );
    if total > 0 {
        let _ = write!(
            s,
            "; litter {collected} of {total} ({:.1} %)",
            100.0 * collected as f64 / total as f64
        );
        let mut missed = MissedLitter::default();
        for m in rows.iter().filter_map(|r| r.litter_missed) {
            missed.never_in_view += m.never_in_view;
            missed.never_detected += m.never_detected;
            missed.not_collected += m.not_collected;
        }
        let _ = write!(
            s,
            "; of the reachable items missed, {} were never in view, {} never detected, {} detected but not collected",
            missed.never_in_view, missed.never_detected, missed.not_collected
        );
    }
    s.push_str(".\n");
    s
}
