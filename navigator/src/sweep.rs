//! The sweeping behaviour, after the sweeping paper's state machine:
//! inspection (rotate in place, sampling frames for litter) -> targeting
//! (turn until the litter is centred) -> environment perception (distance to
//! the litter and to obstacles, from depth) -> local planning (drive to the
//! litter, or along the superpixel free direction around what blocks it),
//! with the direction re-planned every frame. When nothing is in sight an
//! exploration policy drives along free directions biased towards floor it
//! has not covered yet, and rotates to inspect every few metres.

use glam::Vec2;
use serde::{Deserialize, Serialize};

use crate::freespace::{FreeDirection, FreeSpacePlanner, ObstacleSource};
use crate::geometry::{CameraModel, Pose2, wrap_angle};
use crate::grid::{CostField, GridConfig, OccupancyGrid, lookahead};
use crate::perception::{Detection, LitterClass};
use crate::slic::Superpixels;
use crate::tracking::{LitterTracker, TrackerConfig};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepConfig {
    pub cruise_speed_mps: f64,
    pub approach_speed_mps: f64,
    pub turn_rate_radps: f64,
    pub inspect_turn_rate_radps: f64,
    /// Litter counts as centred within this bearing.
    pub center_tolerance_rad: f64,
    /// Heading error beyond which the robot turns in place instead of driving.
    pub turn_in_place_above_rad: f64,
    /// Proportional gain of heading control.
    pub heading_gain: f64,
    /// Distance driven while exploring before the next inspection turn.
    pub inspect_every_m: f64,
    /// Clearance the safety filter keeps in front of the body.
    pub stop_margin_m: f64,
    /// Reduced clearance allowed when creeping onto litter near a wall.
    pub creep_margin_m: f64,
    /// Cell size of the coverage memory used by exploration.
    pub coverage_cell_m: f64,
    /// Give up on a frontier cell after heading for it this long (plus,
    /// with a map path, twice the path's length at cruise speed).
    pub frontier_timeout_secs: f64,
    /// Half-width, in coverage cells, of the square around a frontier cell
    /// whose unswept floor counts as what reaching it gains. Frontiers are
    /// ranked by distance over `frontier_gain_floor` + that share, so an open
    /// unexplored region beats a sliver along a wall or in a corner at the
    /// same distance; 0 ranks by distance alone.
    pub frontier_gain_radius_cells: i32,
    /// See `frontier_gain_radius_cells`: how much a frontier with no unswept
    /// floor around it still counts.
    pub frontier_gain_floor: f64,
    /// Turns in place towards one frontier without a map path before it is given up (free space
    /// that keeps steering exploration away from it means it is not reachable
    /// from here).
    pub max_reorients_per_frontier: u32,
    pub map: GridConfig,
    /// How often the map's cost field is recomputed from the robot's position.
    pub replan_every_secs: f64,
    pub path_lookahead_m: f64,
    /// An approach whose forward command has not moved the robot for this
    /// long is a blocked approach: the robot detours or gives the target up
    /// (for `retry_after_secs`) as when the corridor towards the target is
    /// blocked. The safety filter holds the robot on the corridor straight
    /// ahead and the one it turns to, which the check towards the target
    /// does not see whole: a remembered cell just beside the target's
    /// bearing, or the target itself once it is within reach. Without it (0,
    /// the default) a held robot waits for `target_timeout_secs`; the
    /// simulator sets 3 s for learned sweeps
    /// (docs/decisions/0012-obstacle-memory-rules-for-learned-sweeps.md).
    pub approach_held_secs: f64,
    /// Give up on a litter target after this long...
    pub target_timeout_secs: f64,
    /// ...and try it again after this long.
    pub retry_after_secs: f64,
    /// Seed of the inspection's random turning direction.
    pub seed: u64,
    pub min_detection_score: f32,
    /// Leave tight spots the way the robot came in. A spot is tight when a
    /// seen or remembered obstacle point lies within
    /// `tight_spot_clearance_m` of the body's edge. There, where the
    /// behaviour would turn in place and drive off along a direction chosen
    /// from the image (the end of an inspection turn, which follows every
    /// collected, lost or timed-out target, and a target given up), the
    /// robot instead turns to face the path it drove in on and
    /// follows it back for `retrace_m`: the floor the body itself has just
    /// crossed is free, whatever perception says of it, while the floor
    /// beside the body after a turn lies in the band the camera cannot see
    /// (0.35 m beyond the TurtleBot2's bumper). Periodic inspection turns
    /// wait until the spot is no longer tight. Off by default; the
    /// simulator turns it on for learned sweeps
    /// (docs/decisions/0011-retrace-tight-spots-and-baseless-boxes.md).
    pub retrace_tight_spots: bool,
    /// See `retrace_tight_spots`.
    pub tight_spot_clearance_m: f64,
    /// See `retrace_tight_spots`: how far back along its path the robot
    /// drives (it stops sooner when the path it remembers is shorter).
    pub retrace_m: f64,
}

impl Default for SweepConfig {
    fn default() -> Self {
        Self {
            cruise_speed_mps: 0.3,
            approach_speed_mps: 0.22,
            turn_rate_radps: 1.2,
            inspect_turn_rate_radps: 0.9,
            center_tolerance_rad: 0.1,
            turn_in_place_above_rad: 0.5,
            heading_gain: 1.8,
            inspect_every_m: 2.5,
            stop_margin_m: 0.08,
            creep_margin_m: 0.03,
            coverage_cell_m: 0.5,
            frontier_timeout_secs: 20.0,
            frontier_gain_radius_cells: 2,
            frontier_gain_floor: 0.25,
            max_reorients_per_frontier: 1,
            map: GridConfig::default(),
            replan_every_secs: 0.5,
            path_lookahead_m: 0.8,
            approach_held_secs: 0.0,
            target_timeout_secs: 45.0,
            retry_after_secs: 40.0,
            seed: 1,
            min_detection_score: 0.5,
            retrace_tight_spots: false,
            tight_spot_clearance_m: 0.15,
            retrace_m: 0.5,
        }
    }
}

/// The sweeping state machine's states.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum SweepState {
    /// Rotating in place, sampling frames for litter, up to `limit_rad`.
    Inspection {
        turned_rad: f64,
        direction: f64,
        limit_rad: f64,
    },
    /// Turning until the target litter is centred.
    Targeting { track: u32, since_secs: f64 },
    /// Driving to the target, direction re-planned every frame.
    Approach { track: u32, since_secs: f64 },
    /// Local planning around an obstacle between the robot and its target.
    Detour {
        track: u32,
        heading_odom_rad: f64,
        until_m: f64,
        since_secs: f64,
    },
    /// Following free directions towards unswept floor.
    Exploration { heading_odom_rad: f64, travelled_m: f64 },
    /// Turning in place to face the frontier (seen but unvisited floor).
    Reorient { target_yaw_rad: f64, turned_rad: f64 },
    /// Nothing is free ahead: turn in place until something is.
    Escape { direction: f64, turned_rad: f64 },
    /// Leaving a tight spot along the path driven in on
    /// (`retrace_tight_spots`): `travelled_m` of it so far.
    Retrace { travelled_m: f64, since_secs: f64 },
}

impl SweepState {
    pub fn name(&self) -> &'static str {
        match self {
            SweepState::Inspection { .. } => "inspection",
            SweepState::Targeting { .. } => "targeting",
            SweepState::Approach { .. } => "approach",
            SweepState::Detour { .. } => "detour",
            SweepState::Exploration { .. } => "exploration",
            SweepState::Reorient { .. } => "reorient",
            SweepState::Escape { .. } => "escape",
            SweepState::Retrace { .. } => "retrace",
        }
    }
}

/// Something worth logging that happened in a step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SweepEvent {
    LitterSeen {
        track: u32,
        class: LitterClass,
    },
    TargetChosen {
        track: u32,
    },
    LitterCollected {
        track: u32,
    },
    TargetLost {
        track: u32,
    },
    TargetUnreachable {
        track: u32,
    },
    /// The way ahead is not free enough: towards the litter target `track`
    /// (the corridor must be free for `needed_m` to bring it into the
    /// intake), or, exploring, along every candidate direction (`track`
    /// `None`; the best direction's corridor must be free for `needed_m`;
    /// with no candidate at all, `free_m` is 0 and `obstacle_odom` `None`).
    /// `obstacle_odom` is the remembered or seen obstacle point, odometry
    /// frame, that ends the corridor after `free_m`.
    PathBlocked {
        track: Option<u32>,
        free_m: f64,
        needed_m: f64,
        obstacle_odom: Option<[f64; 2]>,
        /// What gave that point (depth, a floor edge, a box's feet...).
        obstacle_source: Option<ObstacleSource>,
    },
}

/// Inputs of one sweep step.
#[derive(Debug)]
pub struct SweepInput<'a> {
    pub stamp_secs: f64,
    pub odom_from_robot: Pose2,
    pub camera: CameraModel,
    pub detections: &'a [Detection<LitterClass>],
    /// This frame's depth (for occlusion checks).
    pub depth: Option<&'a crate::image::DepthImage>,
    pub superpixels: &'a Superpixels,
    pub free: &'a FreeSpacePlanner,
    /// Intake rectangle in the robot frame.
    pub intake_min: Vec2,
    pub intake_max: Vec2,
}

/// Output of one sweep step, before the safety filter.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SweepDecision {
    pub v_mps: f64,
    pub w_radps: f64,
    /// Clearance the safety filter must keep (smaller when creeping onto litter).
    pub stop_margin_m: f64,
    pub free_direction: Option<FreeDirection>,
    pub target: Option<u32>,
    pub distance_to_target_m: Option<f64>,
    /// The frontier exploration heads for (odometry frame).
    pub frontier: Option<[f64; 2]>,
}

#[derive(Clone, Debug)]
pub struct SweepBehavior {
    cfg: SweepConfig,
    state: SweepState,
    tracker: LitterTracker,
    coverage: std::collections::BTreeMap<(i32, i32), u32>,
    seen_floor: std::collections::BTreeSet<(i32, i32)>,
    /// The frontier cell being headed for, and when it is given up.
    frontier: Option<((i32, i32), f64)>,
    /// Turns in place made towards the current frontier.
    frontier_reorients: u32,
    grid: OccupancyGrid,
    field: CostField,
    planned_at_secs: Option<f64>,
    /// Map path to the current frontier (odometry frame), empty without one.
    path: Vec<[f64; 2]>,
    /// Where targets vanished before they were reached (odometry frame),
    /// when last and how often: a detection that comes back there, under a
    /// new track, and vanishes again whenever the robot turns to it is not
    /// chased for `retry_after_secs`.
    lost_spots: Vec<([f64; 2], f64, u32)>,
    rng: u64,
    last_pose: Option<Pose2>,
    /// How long the current approach's forward commands have not moved the
    /// robot (`approach_held_secs`), the last step's stamp and whether it
    /// commanded the robot forwards.
    held_secs: f64,
    last_step: Option<(f64, bool)>,
    /// Where the body has been (odometry frame), oldest first, a point every
    /// `TRAIL_SPACING_M`, at most `TRAIL_POINTS` of them
    /// (`retrace_tight_spots`).
    trail: std::collections::VecDeque<[f64; 2]>,
    events: Vec<SweepEvent>,
    collected: u32,
}

/// Detections within this of a spot where targets vanished count as there.
const LOST_SPOT_RADIUS_M: f64 = 0.4;
/// Exploring, a direction is taken only where the corridor along it is free
/// for this long.
const EXPLORE_MIN_FREE_M: f64 = 0.35;
/// Spacing of the remembered path (`retrace_tight_spots`)...
const TRAIL_SPACING_M: f64 = 0.05;
/// ...and its length in points (5 m).
const TRAIL_POINTS: usize = 100;
/// Retracing, the robot steers for the remembered path's newest point at
/// least this far from it, dropping the nearer ones as it passes them.
const RETRACE_LOOKAHEAD_M: f64 = 0.15;
/// Retracing, the robot turns in place while the path's next point lies
/// more than this off its heading.
const RETRACE_ALIGN_RAD: f64 = 0.1;
/// A retrace that has not covered its length in this long (a phantom on the
/// way back, the safety filter holding the robot) ends.
const RETRACE_TIMEOUT_SECS: f64 = 20.0;

/// Length of a polyline (metres).
fn path_length_m(path: &[[f64; 2]]) -> f64 {
    path.windows(2)
        .map(|s| (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]))
        .sum()
}

/// The obstacle point (odometry frame) that ends the corridor along
/// `heading_rad` (robot frame), for [`SweepEvent::PathBlocked`].
fn blocker_odom(
    free: &FreeSpacePlanner,
    odom_from_robot: &Pose2,
    heading_rad: f32,
) -> (Option<[f64; 2]>, Option<ObstacleSource>) {
    free.corridor_blocker(heading_rad)
        .map_or((None, None), |(_, p, source)| {
            (
                Some(odom_from_robot.transform_point([f64::from(p.x), f64::from(p.y)])),
                Some(source),
            )
        })
}

fn xorshift(state: &mut u64) -> f64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

impl SweepBehavior {
    pub fn new(cfg: SweepConfig) -> Self {
        let mut rng = cfg.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) | 1;
        let direction = if xorshift(&mut rng) < 0.5 { 1.0 } else { -1.0 };
        Self {
            tracker: LitterTracker::new(TrackerConfig {
                min_score: cfg.min_detection_score,
                ..TrackerConfig::default()
            }),
            cfg,
            state: SweepState::Inspection {
                turned_rad: 0.0,
                direction,
                limit_rad: std::f64::consts::TAU,
            },
            coverage: Default::default(),
            seen_floor: Default::default(),
            frontier: None,
            frontier_reorients: 0,
            grid: OccupancyGrid::new(cfg.map),
            field: CostField::default(),
            planned_at_secs: None,
            path: Vec::new(),
            lost_spots: Vec::new(),
            rng,
            last_pose: None,
            held_secs: 0.0,
            last_step: None,
            trail: std::collections::VecDeque::new(),
            events: Vec::new(),
            collected: 0,
        }
    }

    pub fn state(&self) -> &SweepState {
        &self.state
    }

    pub fn tracker(&self) -> &LitterTracker {
        &self.tracker
    }

    pub fn events(&self) -> &[SweepEvent] {
        &self.events
    }

    /// The occupancy map built so far.
    pub fn map(&self) -> &OccupancyGrid {
        &self.grid
    }

    /// The frontier being explored towards (odometry frame).
    pub fn frontier(&self) -> Option<[f64; 2]> {
        self.frontier.map(|(c, _)| self.cell_centre(c))
    }

    /// The map path to the current frontier (odometry frame).
    pub fn path(&self) -> &[[f64; 2]] {
        &self.path
    }

    /// Litter the robot believes it has driven over.
    pub fn collected(&self) -> u32 {
        self.collected
    }

    fn coverage_key(&self, p: [f64; 2]) -> (i32, i32) {
        (
            (p[0] / self.cfg.coverage_cell_m).floor() as i32,
            (p[1] / self.cfg.coverage_cell_m).floor() as i32,
        )
    }

    /// Novelty of heading `bearing` (robot frame) in 0.2..1: little-visited cells ahead score high.
    fn novelty(&self, pose: &Pose2, bearing: f32) -> f32 {
        let mut acc = 0.0;
        for d in [0.5, 1.0, 1.5, 2.0] {
            let a = pose.yaw_rad + f64::from(bearing);
            let p = [pose.x_m + d * a.cos(), pose.y_m + d * a.sin()];
            let visits = self.coverage.get(&self.coverage_key(p)).copied().unwrap_or(0);
            acc += 1.0 / (1.0 + f64::from(visits) / 10.0);
        }
        (0.2 + 0.8 * acc / 4.0) as f32
    }

    fn cell_centre(&self, c: (i32, i32)) -> [f64; 2] {
        [
            (f64::from(c.0) + 0.5) * self.cfg.coverage_cell_m,
            (f64::from(c.1) + 0.5) * self.cfg.coverage_cell_m,
        ]
    }

    /// The frontier to explore towards: a coverage cell whose floor was seen
    /// but which the robot has not visited, at least 1 m away, ranked by path
    /// cost over the map (straight-line distance where the map reaches none)
    /// divided by what reaching it gains. The current one is kept until
    /// reached, timed out (then it and its neighbours count as visited) or
    /// found unreachable on the map. Returns the frontier's centre and the
    /// point to steer for: `path_lookahead_m` along the map path, or the
    /// centre itself without one.
    fn update_frontier(
        &mut self,
        pose: &Pose2,
        now_secs: f64,
        obstacles: &[Vec2],
        body_radius_m: f64,
    ) -> Option<([f64; 2], [f64; 2])> {
        let replanned = self
            .planned_at_secs
            .is_none_or(|t| now_secs - t >= self.cfg.replan_every_secs - 1e-9);
        if replanned {
            self.field = self.grid.plan_from([pose.x_m, pose.y_m], body_radius_m);
            self.planned_at_secs = Some(now_secs);
        }
        // The cheapest map cell of a coverage cell.
        let half = 0.5 * self.cfg.coverage_cell_m;
        let reach =
            |field: &CostField, p: [f64; 2]| field.cheapest_in([p[0] - half, p[1] - half], [p[0] + half, p[1] + half]);
        // Cells where the robot could not stand (an obstacle within 0.3 m of
        // the centre, as far as the obstacle memory knows) are not frontiers.
        let inv = pose.inverse();
        let blocked = |p: [f64; 2]| {
            let r = inv.transform_point(p);
            let r = Vec2::new(r[0] as f32, r[1] as f32);
            obstacles.iter().any(|o| o.distance_squared(r) < 0.09)
        };
        if let Some((c, deadline_secs)) = self.frontier {
            let p = self.cell_centre(c);
            let d = (p[0] - pose.x_m).hypot(p[1] - pose.y_m);
            let visited = self.coverage.contains_key(&c);
            let timed_out = now_secs > deadline_secs;
            if timed_out {
                self.abandon_frontier();
            } else if visited || d < 0.5 {
                self.coverage.entry(c).or_insert(1);
                self.frontier = None;
            } else {
                let goal = if replanned { reach(&self.field, p) } else { None };
                if replanned && goal.is_none() && !self.path.is_empty() {
                    // The map no longer reaches it (what looked like a way there is closed).
                    self.coverage.entry(c).or_insert(1);
                    self.frontier = None;
                } else {
                    if replanned {
                        self.path = goal.map_or_else(Vec::new, |(g, _)| self.field.path_to(g));
                    }
                    return Some((p, self.steering_point(pose, p)));
                }
            }
        }
        self.path.clear();
        let unswept = |c: &(i32, i32)| self.seen_floor.contains(c) && !self.coverage.contains_key(c);
        let r = self.cfg.frontier_gain_radius_cells.max(0);
        let window = f64::from((2 * r + 1) * (2 * r + 1));
        let gain = |c: (i32, i32)| {
            let mut n = 0u32;
            for dx in -r..=r {
                for dy in -r..=r {
                    n += u32::from(unswept(&(c.0 + dx, c.1 + dy)));
                }
            }
            f64::from(n) / window
        };
        // (cell, centre, straight-line distance, map goal cell and path cost).
        let candidates: Vec<_> = self
            .seen_floor
            .iter()
            .filter(|c| !self.coverage.contains_key(c))
            .map(|c| {
                let p = self.cell_centre(*c);
                (*c, p, (p[0] - pose.x_m).hypot(p[1] - pose.y_m))
            })
            .filter(|(_, p, d)| *d >= 1.0 && !blocked(*p))
            .map(|(c, p, d)| (c, p, d, reach(&self.field, p)))
            .collect();
        // On the map where it reaches any; by straight line where it does not
        // (the robot is boxed in by what it believes).
        let on_map = candidates.iter().any(|c| c.3.is_some());
        // The cell itself is unswept, so the gain is never 0 (and with
        // `r == 0` it is 1: distance alone decides).
        let floor = self.cfg.frontier_gain_floor.max(0.0);
        let best = candidates
            .iter()
            .filter_map(|(c, _, d, path)| match path {
                Some((_, cost)) => Some((*c, *cost)),
                None if !on_map => Some((*c, *d)),
                None => None,
            })
            .map(|(c, cost)| (c, cost / (floor + gain(c))))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let (c, _) = best?;
        self.frontier_reorients = 0;
        let p = self.cell_centre(c);
        self.path = candidates
            .iter()
            .find(|k| k.0 == c)
            .and_then(|k| k.3)
            .map_or_else(Vec::new, |(g, _)| self.field.path_to(g));
        let travel_secs = 2.0 * path_length_m(&self.path) / self.cfg.cruise_speed_mps.max(0.05);
        self.frontier = Some((c, now_secs + self.cfg.frontier_timeout_secs + travel_secs));
        Some((p, self.steering_point(pose, p)))
    }

    /// `path_lookahead_m` along the map path from its point nearest the
    /// robot; the frontier centre `goal` without a path.
    fn steering_point(&self, pose: &Pose2, goal: [f64; 2]) -> [f64; 2] {
        let nearest = self
            .path
            .iter()
            .enumerate()
            .map(|(i, p)| (i, (p[0] - pose.x_m).hypot(p[1] - pose.y_m)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        match nearest {
            Some(i) => lookahead(&self.path[i..], self.cfg.path_lookahead_m).unwrap_or(goal),
            None => goal,
        }
    }

    /// Gives up on the current frontier: unreachable as far as the robot can
    /// tell, and so is the floor next to it.
    fn abandon_frontier(&mut self) {
        self.path.clear();
        if let Some((c, _)) = self.frontier.take() {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    self.coverage.entry((c.0 + dx, c.1 + dy)).or_insert(1);
                }
            }
        }
    }

    fn pick_target(&self, pose: &Pose2, now_secs: f64) -> Option<u32> {
        let inv = pose.inverse();
        let flickers = |p: [f64; 2]| {
            self.lost_spots
                .iter()
                .any(|(q, _, n)| *n >= 2 && (p[0] - q[0]).hypot(p[1] - q[1]) < LOST_SPOT_RADIUS_M)
        };
        self.tracker
            .tracks()
            .iter()
            .filter(|t| t.retry_after_secs <= now_secs && t.hits >= 2 && !flickers(t.position()))
            .map(|t| {
                let r = inv.transform_point(t.position());
                (t.id, r[0].hypot(r[1]) + 0.25 * r[1].atan2(r[0]).abs())
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(id, _)| id)
    }

    /// Heading control towards a robot-frame bearing: turn in place when far off.
    fn steer(&self, bearing: f64, speed: f64) -> (f64, f64) {
        let w = (self.cfg.heading_gain * bearing).clamp(-self.cfg.turn_rate_radps, self.cfg.turn_rate_radps);
        if bearing.abs() > self.cfg.turn_in_place_above_rad {
            (0.0, w.signum() * self.cfg.turn_rate_radps.min(w.abs().max(0.4)))
        } else {
            (speed * bearing.cos().max(0.0).powi(2), w)
        }
    }

    /// One frame, in stages: what the robot's motion and the frame add to
    /// its maps (`observe`), litter tracks and the targets they make
    /// (`track`, `retarget`), the frontier to explore towards (`guidance`),
    /// then the current state's own step.
    pub fn step(&mut self, input: &SweepInput<'_>) -> SweepDecision {
        self.events.clear();
        let pose = input.odom_from_robot;
        let (turned, moved) = self.observe(input);
        self.track(input);
        let mut decision = SweepDecision {
            stop_margin_m: self.cfg.stop_margin_m,
            ..Default::default()
        };
        // Something seen or remembered close by (`retrace_tight_spots` only),
        // and a path to leave along.
        let near_obstacle = self.cfg.retrace_tight_spots
            && f64::from(input.free.nearest_obstacle_m()) < self.cfg.tight_spot_clearance_m;
        let tight = near_obstacle && self.trail.len() >= 2;
        self.retarget(input);
        let (frontier_bearing, path_heading) = self.guidance(input, &mut decision);
        let s = StepContext {
            input,
            pose,
            inv: pose.inverse(),
            turned,
            moved,
            near_obstacle,
            tight,
            frontier_bearing,
            path_heading,
        };
        match self.state {
            SweepState::Inspection {
                turned_rad,
                direction,
                limit_rad,
            } => self.inspect(&s, turned_rad, direction, limit_rad, &mut decision),
            SweepState::Targeting { track, since_secs } => self.face_target(&s, track, since_secs, &mut decision),
            SweepState::Approach { track, since_secs } => self.approach(&s, track, since_secs, &mut decision),
            SweepState::Detour {
                track,
                heading_odom_rad,
                until_m,
                since_secs,
            } => self.detour(&s, track, heading_odom_rad, until_m, since_secs, &mut decision),
            SweepState::Exploration {
                heading_odom_rad,
                travelled_m,
            } => self.explore(&s, heading_odom_rad, travelled_m, &mut decision),
            SweepState::Reorient {
                target_yaw_rad,
                turned_rad,
            } => self.reorient(&s, target_yaw_rad, turned_rad, &mut decision),
            SweepState::Escape { direction, turned_rad } => self.escape(&s, direction, turned_rad, &mut decision),
            SweepState::Retrace {
                travelled_m,
                since_secs,
            } => self.retrace(&s, travelled_m, since_secs, &mut decision),
        }
        let forward = decision.v_mps > 0.0 && matches!(self.state, SweepState::Approach { .. });
        self.last_step = Some((input.stamp_secs, forward));
        decision
    }

    /// The robot's motion since the last frame (turned, moved), and what it
    /// and the frame add: the held time of an approach, the trail, coverage,
    /// the floor seen and the map. Returns the turn and the distance moved.
    fn observe(&mut self, input: &SweepInput<'_>) -> (f64, f64) {
        let pose = input.odom_from_robot;
        let turned = self
            .last_pose
            .map(|p| wrap_angle(pose.yaw_rad - p.yaw_rad))
            .unwrap_or(0.0);
        let moved = self
            .last_pose
            .map(|p| (pose.x_m - p.x_m).hypot(pose.y_m - p.y_m))
            .unwrap_or(0.0);
        self.last_pose = Some(pose);
        // An approach held still: the last step drove forwards, and the robot
        // has not moved since (turning towards the target, it may still turn:
        // that frees no corridor; `approach_held_secs`).
        let pushed = self.last_step.is_some_and(|(_, forward)| forward);
        if matches!(self.state, SweepState::Approach { .. }) && pushed && moved < 1e-3 {
            self.held_secs += self.last_step.map_or(0.0, |(t, _)| (input.stamp_secs - t).max(0.0));
        } else {
            self.held_secs = 0.0;
        }
        if self.cfg.retrace_tight_spots {
            let here = |p: &[f64; 2]| (p[0] - pose.x_m).hypot(p[1] - pose.y_m);
            if matches!(self.state, SweepState::Retrace { .. }) {
                // Retracing: the points passed are dropped.
                while self.trail.back().is_some_and(|p| here(p) < RETRACE_LOOKAHEAD_M) {
                    self.trail.pop_back();
                }
            } else if self.trail.back().is_none_or(|p| here(p) >= TRAIL_SPACING_M) {
                if self.trail.len() == TRAIL_POINTS {
                    self.trail.pop_front();
                }
                self.trail.push_back([pose.x_m, pose.y_m]);
            }
        }
        let key = self.coverage_key([pose.x_m, pose.y_m]);
        *self.coverage.entry(key).or_insert(0) += 1;
        let t = input.camera.robot_from_camera.translation;
        let eye = input.odom_from_robot.transform_point([f64::from(t.x), f64::from(t.y)]);
        for p in input.free.floor_points() {
            let k = self.coverage_key(*p);
            self.seen_floor.insert(k);
        }
        self.grid.integrate(
            [eye[0], eye[1], f64::from(t.z)],
            input.free.floor_points(),
            input.free.frame_obstacles_odom(),
            ([pose.x_m, pose.y_m], f64::from(input.free.body_radius_m())),
        );
        (turned, moved)
    }

    /// Litter tracks and what the robot drove over; a target the tracker
    /// dropped ends in a short look around, and its spot is remembered.
    fn track(&mut self, input: &SweepInput<'_>) {
        let pose = input.odom_from_robot;
        let target_before = match self.state {
            SweepState::Targeting { track, .. }
            | SweepState::Approach { track, .. }
            | SweepState::Detour { track, .. } => self.tracker.get(track).map(|t| t.position()),
            _ => None,
        };
        let upd = self
            .tracker
            .update(input.detections, &input.camera, input.depth, &pose, input.stamp_secs);
        for id in &upd.created {
            if let Some(t) = self.tracker.get(*id) {
                self.events.push(SweepEvent::LitterSeen {
                    track: *id,
                    class: t.class,
                });
            }
        }
        for id in self.tracker.collect_under(&pose, input.intake_min, input.intake_max) {
            self.collected += 1;
            self.events.push(SweepEvent::LitterCollected { track: id });
        }
        let current_target = match self.state {
            SweepState::Targeting { track, .. }
            | SweepState::Approach { track, .. }
            | SweepState::Detour { track, .. } => Some(track),
            _ => None,
        };
        if let Some(t) = current_target
            && self.tracker.get(t).is_none()
        {
            if upd.dropped.contains(&t) {
                self.events.push(SweepEvent::TargetLost { track: t });
                if let Some(p) = target_before {
                    let now = input.stamp_secs;
                    match self
                        .lost_spots
                        .iter_mut()
                        .find(|(q, _, _)| (p[0] - q[0]).hypot(p[1] - q[1]) < LOST_SPOT_RADIUS_M)
                    {
                        Some(spot) => {
                            spot.1 = now;
                            spot.2 += 1;
                        }
                        None => self.lost_spots.push((p, now, 1)),
                    }
                }
            }
            // A short look around: the litter was collected or is hidden nearby.
            self.state = SweepState::Inspection {
                turned_rad: 0.0,
                direction: if xorshift(&mut self.rng) < 0.5 { 1.0 } else { -1.0 },
                limit_rad: std::f64::consts::FRAC_PI_2,
            };
        }
    }

    /// A target interrupts inspection, exploration, escape and reorienting;
    /// a target chased longer than `target_timeout_secs` is given up for
    /// `retry_after_secs`.
    fn retarget(&mut self, input: &SweepInput<'_>) {
        let pose = input.odom_from_robot;
        let retry = self.cfg.retry_after_secs;
        self.lost_spots.retain(|(_, t, _)| input.stamp_secs - t < retry);
        if matches!(
            self.state,
            SweepState::Inspection { .. }
                | SweepState::Exploration { .. }
                | SweepState::Escape { .. }
                | SweepState::Reorient { .. }
        ) && let Some(t) = self.pick_target(&pose, input.stamp_secs)
        {
            self.events.push(SweepEvent::TargetChosen { track: t });
            self.state = SweepState::Targeting {
                track: t,
                since_secs: input.stamp_secs,
            };
        }
        if let SweepState::Targeting { track, since_secs }
        | SweepState::Approach { track, since_secs }
        | SweepState::Detour { track, since_secs, .. } = self.state
            && input.stamp_secs - since_secs > self.cfg.target_timeout_secs
        {
            self.tracker
                .mark_unreachable(track, input.stamp_secs + self.cfg.retry_after_secs);
            self.events.push(SweepEvent::TargetUnreachable { track });
            self.state = SweepState::Inspection {
                turned_rad: 0.0,
                direction: 1.0,
                limit_rad: std::f64::consts::FRAC_PI_2,
            };
        }
    }

    /// The frontier to explore towards (into `decision`), its bearing, and
    /// the map path's heading while the camera sees the corridor along it
    /// free.
    fn guidance(&mut self, input: &SweepInput<'_>, decision: &mut SweepDecision) -> (Option<f32>, Option<f32>) {
        let pose = input.odom_from_robot;
        let inv = pose.inverse();
        let frontier = self.update_frontier(
            &pose,
            input.stamp_secs,
            input.free.obstacle_points(),
            f64::from(input.free.body_radius_m()),
        );
        let frontier_bearing = frontier.map(|(_, p)| {
            let r = inv.transform_point(p);
            r[1].atan2(r[0]) as f32
        });
        decision.frontier = frontier.map(|f| f.0);
        let path_heading = frontier_bearing.filter(|b| {
            !self.path.is_empty()
                && b.abs() <= input.free.fov_half_rad()
                && input.free.corridor_free_distance(*b) > 0.35
        });
        (frontier_bearing, path_heading)
    }

    /// Novelty of heading `b`, raised towards the frontier's bearing.
    fn novelty_towards(&self, s: &StepContext<'_, '_>, b: f32) -> f32 {
        let n = self.novelty(&s.pose, b);
        match s.frontier_bearing {
            Some(fb) => n * (1.0 + 1.5 * (b - fb).cos().max(0.0)),
            None => n,
        }
    }

    /// A retrace starting now.
    fn retrace_from(s: &StepContext<'_, '_>) -> SweepState {
        SweepState::Retrace {
            travelled_m: 0.0,
            since_secs: s.input.stamp_secs,
        }
    }

    fn inspect(
        &mut self,
        s: &StepContext<'_, '_>,
        turned_rad: f64,
        direction: f64,
        limit_rad: f64,
        decision: &mut SweepDecision,
    ) {
        let turned_rad = turned_rad + s.turned.abs();
        if turned_rad >= limit_rad && s.tight {
            self.state = Self::retrace_from(s);
        } else if turned_rad >= limit_rad {
            let fd = s
                .input
                .free
                .choose(s.input.superpixels, &s.input.camera, &|b| self.novelty_towards(s, b));
            decision.free_direction = fd;
            let heading = s.pose.yaw_rad + fd.map(|f| f64::from(f.bearing_rad)).unwrap_or(0.0);
            self.state = SweepState::Exploration {
                heading_odom_rad: heading,
                travelled_m: 0.0,
            };
        } else {
            self.state = SweepState::Inspection {
                turned_rad,
                direction,
                limit_rad,
            };
            decision.w_radps = direction * self.cfg.inspect_turn_rate_radps;
        }
    }

    fn face_target(&mut self, s: &StepContext<'_, '_>, track: u32, since_secs: f64, decision: &mut SweepDecision) {
        if let Some(t) = self.tracker.get(track) {
            let r = s.inv.transform_point(t.position());
            let bearing = r[1].atan2(r[0]);
            decision.target = Some(track);
            decision.distance_to_target_m = Some(r[0].hypot(r[1]));
            if bearing.abs() <= self.cfg.center_tolerance_rad {
                self.state = SweepState::Approach { track, since_secs };
            } else {
                let w = (self.cfg.heading_gain * bearing).clamp(-self.cfg.turn_rate_radps, self.cfg.turn_rate_radps);
                decision.w_radps = w.signum() * w.abs().max(0.3);
            }
        }
    }

    fn approach(&mut self, s: &StepContext<'_, '_>, track: u32, since_secs: f64, decision: &mut SweepDecision) {
        let input = s.input;
        let Some(t) = self.tracker.get(track) else {
            return;
        };
        let r = s.inv.transform_point(t.position());
        let dist = r[0].hypot(r[1]);
        let bearing = r[1].atan2(r[0]);
        decision.target = Some(track);
        decision.distance_to_target_m = Some(dist);
        // Is the corridor towards the litter clear up to it?
        let free = f64::from(input.free.corridor_free_distance(bearing as f32));
        let reach = dist - f64::from(input.intake_max.x);
        let blocked_towards = free + 0.05 < reach && input.free.in_view(bearing as f32);
        // Held by the safety filter: what ends the corridor straight ahead holds it.
        let held = self.cfg.approach_held_secs > 0.0 && self.held_secs >= self.cfg.approach_held_secs;
        if !(blocked_towards || held) {
            // Slow down for the last stretch and creep onto litter near walls.
            let speed = if reach < 0.4 {
                self.cfg.approach_speed_mps * 0.6
            } else {
                self.cfg.approach_speed_mps
            };
            let speed = if reach < 0.5 {
                // Creeping: a smaller clearance, at a speed the robot can stop from within it.
                decision.stop_margin_m = self.cfg.creep_margin_m;
                speed.min(0.08)
            } else {
                speed
            };
            let (v, w) = self.steer(bearing, speed);
            decision.v_mps = v;
            decision.w_radps = w;
            return;
        }
        let along_rad = if blocked_towards { bearing as f32 } else { 0.0 };
        let (obstacle_odom, obstacle_source) = blocker_odom(input.free, &s.pose, along_rad);
        self.events.push(SweepEvent::PathBlocked {
            track: Some(track),
            free_m: f64::from(input.free.corridor_free_distance(along_rad)),
            needed_m: reach - 0.05,
            obstacle_odom,
            obstacle_source,
        });
        let toward = |b: f32| 1.0 / (1.0 + 2.0 * (b - bearing as f32).abs());
        let fd = input.free.choose(input.superpixels, &input.camera, &toward);
        decision.free_direction = fd;
        match fd {
            Some(f) if f.free_distance_m > 0.4 => {
                self.state = SweepState::Detour {
                    track,
                    heading_odom_rad: s.pose.yaw_rad + f64::from(f.bearing_rad),
                    until_m: 0.5,
                    since_secs,
                };
            }
            _ => {
                self.tracker
                    .mark_unreachable(track, input.stamp_secs + self.cfg.retry_after_secs);
                self.events.push(SweepEvent::TargetUnreachable { track });
                self.state = if s.tight {
                    Self::retrace_from(s)
                } else {
                    SweepState::Escape {
                        direction: 1.0,
                        turned_rad: 0.0,
                    }
                };
            }
        }
    }

    fn detour(
        &mut self,
        s: &StepContext<'_, '_>,
        track: u32,
        heading_odom_rad: f64,
        until_m: f64,
        since_secs: f64,
        decision: &mut SweepDecision,
    ) {
        let remaining = until_m - s.moved;
        let bearing = wrap_angle(heading_odom_rad - s.pose.yaw_rad);
        if remaining <= 0.0 || f64::from(s.input.free.corridor_free_distance(bearing as f32)) < 0.25 {
            self.state = SweepState::Targeting { track, since_secs };
        } else {
            self.state = SweepState::Detour {
                track,
                heading_odom_rad,
                until_m: remaining,
                since_secs,
            };
            let (v, w) = self.steer(bearing, self.cfg.cruise_speed_mps * 0.8);
            decision.v_mps = v;
            decision.w_radps = w;
            decision.target = Some(track);
        }
    }

    fn explore(
        &mut self,
        s: &StepContext<'_, '_>,
        heading_odom_rad: f64,
        travelled_m: f64,
        decision: &mut SweepDecision,
    ) {
        let input = s.input;
        let pose = s.pose;
        let travelled_m = travelled_m + s.moved;
        // Direction calibration: re-plan every frame, keeping to the current heading when it is as good.
        let current = wrap_angle(heading_odom_rad - pose.yaw_rad) as f32;
        let keep = |b: f32| self.novelty_towards(s, b) * (1.0 + 0.3 / (1.0 + 4.0 * (b - current).abs()));
        let fd = input.free.choose(input.superpixels, &input.camera, &keep);
        decision.free_direction = fd;
        match fd {
            // A turn in a tight spot waits: leaving it would cross floor out of view.
            _ if travelled_m >= self.cfg.inspect_every_m && !s.near_obstacle => {
                self.state = SweepState::Inspection {
                    turned_rad: 0.0,
                    direction: if xorshift(&mut self.rng) < 0.5 { 1.0 } else { -1.0 },
                    limit_rad: std::f64::consts::TAU,
                };
            }
            _ if s
                .frontier_bearing
                .is_some_and(|fb| fb.abs() > input.free.fov_half_rad() + 0.15)
                && travelled_m > 0.3 =>
            {
                // Along a map path, turning to face it is how the path is
                // followed; only a straight-line frontier counts turns.
                if self.path.is_empty() && self.frontier_reorients >= self.cfg.max_reorients_per_frontier {
                    // Free space keeps leading away from it: give it up and keep exploring.
                    self.abandon_frontier();
                    self.state = SweepState::Exploration {
                        heading_odom_rad,
                        travelled_m,
                    };
                } else {
                    self.frontier_reorients += 1;
                    let fb = f64::from(s.frontier_bearing.unwrap_or(0.0));
                    self.state = SweepState::Reorient {
                        target_yaw_rad: pose.yaw_rad + fb,
                        turned_rad: 0.0,
                    };
                }
            }
            _ if let Some(b) = s.path_heading => {
                self.state = SweepState::Exploration {
                    heading_odom_rad: pose.yaw_rad + f64::from(b),
                    travelled_m,
                };
                let (v, w) = self.steer(f64::from(b), self.cfg.cruise_speed_mps);
                decision.v_mps = v;
                decision.w_radps = w;
            }
            Some(f) if f64::from(f.free_distance_m) > EXPLORE_MIN_FREE_M => {
                let heading = pose.yaw_rad + f64::from(f.bearing_rad);
                self.state = SweepState::Exploration {
                    heading_odom_rad: heading,
                    travelled_m,
                };
                let (v, w) = self.steer(f64::from(f.bearing_rad), self.cfg.cruise_speed_mps);
                decision.v_mps = v;
                decision.w_radps = w;
            }
            _ => {
                let (obstacle_odom, obstacle_source) =
                    fd.map_or((None, None), |f| blocker_odom(input.free, &pose, f.bearing_rad));
                self.events.push(SweepEvent::PathBlocked {
                    track: None,
                    free_m: fd.map_or(0.0, |f| f64::from(f.free_distance_m)),
                    needed_m: EXPLORE_MIN_FREE_M,
                    obstacle_odom,
                    obstacle_source,
                });
                let profile = input.free.profile();
                let (l, r): (f32, f32) =
                    profile
                        .headings_rad
                        .iter()
                        .zip(&profile.free_m)
                        .fold(
                            (0.0, 0.0),
                            |(l, r), (h, f)| if *h > 0.0 { (l + f, r) } else { (l, r + f) },
                        );
                // Blocked while exploring, the robot turns in place until the
                // camera sees a way out: retracing here backed away from
                // every doorway post.
                self.state = SweepState::Escape {
                    direction: if l >= r { 1.0 } else { -1.0 },
                    turned_rad: 0.0,
                };
            }
        }
    }

    fn reorient(
        &mut self,
        s: &StepContext<'_, '_>,
        target_yaw_rad: f64,
        turned_rad: f64,
        decision: &mut SweepDecision,
    ) {
        let turned_rad = turned_rad + s.turned.abs();
        let err = wrap_angle(target_yaw_rad - s.pose.yaw_rad);
        if err.abs() < 0.2 || turned_rad > std::f64::consts::TAU {
            self.state = SweepState::Exploration {
                heading_odom_rad: target_yaw_rad,
                travelled_m: 0.0,
            };
        } else {
            self.state = SweepState::Reorient {
                target_yaw_rad,
                turned_rad,
            };
            decision.w_radps = err.signum() * self.cfg.turn_rate_radps * 0.8;
        }
    }

    fn escape(&mut self, s: &StepContext<'_, '_>, direction: f64, turned_rad: f64, decision: &mut SweepDecision) {
        let turned_rad = turned_rad + s.turned.abs();
        let fd = s
            .input
            .free
            .choose(s.input.superpixels, &s.input.camera, &|b| self.novelty_towards(s, b));
        decision.free_direction = fd;
        if fd.is_some_and(|f| f.free_distance_m > 0.8 && f.bearing_rad.abs() < 0.3)
            || turned_rad > std::f64::consts::TAU
        {
            self.state = SweepState::Exploration {
                heading_odom_rad: s.pose.yaw_rad + fd.map(|f| f64::from(f.bearing_rad)).unwrap_or(0.0),
                travelled_m: 0.0,
            };
        } else {
            self.state = SweepState::Escape { direction, turned_rad };
            decision.w_radps = direction * self.cfg.turn_rate_radps * 0.8;
        }
    }

    fn retrace(&mut self, s: &StepContext<'_, '_>, travelled_m: f64, since_secs: f64, decision: &mut SweepDecision) {
        let travelled_m = travelled_m + s.moved;
        let aim = self.trail.back().copied();
        let done = (travelled_m >= self.cfg.retrace_m && !s.near_obstacle)
            || travelled_m >= 3.0 * self.cfg.retrace_m
            || s.input.stamp_secs - since_secs > RETRACE_TIMEOUT_SECS;
        match aim {
            Some(p) if !done => {
                self.state = SweepState::Retrace {
                    travelled_m,
                    since_secs,
                };
                // Turn in place until facing the path closely: an arc
                // started at a wider angle leaves it by centimetres.
                let r = s.inv.transform_point(p);
                let bearing = r[1].atan2(r[0]);
                let w = (self.cfg.heading_gain * bearing).clamp(-self.cfg.turn_rate_radps, self.cfg.turn_rate_radps);
                if bearing.abs() > RETRACE_ALIGN_RAD {
                    decision.w_radps = w.signum() * w.abs().max(0.4);
                } else {
                    decision.v_mps = self.cfg.approach_speed_mps * 0.8;
                    decision.w_radps = w;
                }
            }
            _ => {
                let fd = s
                    .input
                    .free
                    .choose(s.input.superpixels, &s.input.camera, &|b| self.novelty_towards(s, b));
                decision.free_direction = fd;
                self.state = SweepState::Exploration {
                    heading_odom_rad: s.pose.yaw_rad + fd.map(|f| f64::from(f.bearing_rad)).unwrap_or(0.0),
                    travelled_m: 0.0,
                };
            }
        }
    }
}

/// What every state's step of one frame reads.
struct StepContext<'a, 'b> {
    input: &'a SweepInput<'b>,
    pose: Pose2,
    inv: Pose2,
    /// Turned and moved since the last frame.
    turned: f64,
    moved: f64,
    /// Something seen or remembered close by (`retrace_tight_spots` only)...
    near_obstacle: bool,
    /// ...and a path to leave along.
    tight: bool,
    frontier_bearing: Option<f32>,
    path_heading: Option<f32>,
}
