//! The one model of what stands around the robot: a costmap in the
//! odometry frame, on one grid of `free_space.cell_m` cells, in the spirit of
//! navigation2's layered costmap. The free-direction choice, the corridor
//! check and the safety filter ([`crate::freespace`]) and the sweep's
//! frontier planner all read it.
//!
//! - **Sources.** What marks it is declared as data ([`Sources`]): depth
//!   always, and each of the other [`ObstacleSource`]s a profile or a
//!   scenario declares, with a [`SourceRule`] (how long its cells hold
//!   whatever the camera sees through them, and what clears them). A frame's
//!   points arrive per source in [`Observations`].
//! - **The obstacle layer.** Every frame's obstacle points mark their cells:
//!   the nearest point per cell is kept exactly, so the corridor check
//!   carries no quantisation error. A marked cell is cleared when the camera
//!   sees through it (by its source's [`Clearing`]), when its hold is spent,
//!   by age (`memory_secs` of the ageing clock, which with
//!   `memory_pauses_while_still` runs only while the robot moves) and beyond
//!   `memory_radius_m`. The camera cannot see the floor right in front of
//!   the bumper: what it saw there is kept here.
//! - **The evidence layer.** Each cell is free, occupied or never seen. Each
//!   frame, every cell holding one of the frame's obstacle points within
//!   `max_obstacle_range_m` gains `hit_log_odds`; every other cell holding a
//!   floor point, or crossed by the line of sight from the camera to one,
//!   loses `miss_log_odds` (each cell counts once per frame; no line of
//!   sight clears a frame's obstacle cell, nor, when the previous frame hit
//!   next to it, its neighbours: a thin obstacle's points land in a
//!   different one of its cells from frame to frame, where a phantom does
//!   not come back; a line of sight ends at
//!   the first cell above `opaque_above`, an obstacle seen again and again:
//!   what lies behind it is not seen; unless it passes over that cell
//!   higher than `see_over_m`: floor seen that far past a cell is not behind
//!   a wall, and clears it), clamped to `±max_log_odds`. The height is the
//!   camera's, scaled by how far short of the floor point the cell lies; for
//!   floor read up a wall's base it is the height on the wall the misread
//!   pixel shows, a few centimetres, so bleeding floor does not clear walls,
//!   while a doorway's post read short, in the doorway, is cleared by the
//!   floor of the next room seen through it. The cells under the robot's
//!   body are floor, whatever the camera says. A cell is occupied by
//!   evidence above `occupied_above`. Monocular depth is least reliable far
//!   away, and a wall placed too near puts phantom obstacles on floor the
//!   camera sees past them: the range limit and the line-of-sight clearing
//!   keep those from closing the map.
//! - **Occupancy.** A cell is occupied when it is marked or its evidence
//!   says so ([`Costmap::occupied`]); the planner reads that.
//! - **Planning.** Clearance (distance to the nearest occupied cell) comes
//!   from a two-pass distance transform; a cell is traversable when its
//!   clearance is at least the body radius plus `clearance_margin_m`.
//!   Dijkstra from the robot's cell, 8-connected, charges each step its
//!   length times `1 + unknown_cost` (unknown cells, impassable without one)
//!   `+ comfort_cost * closeness`, where closeness rises from 0 at
//!   `comfort_m` of extra clearance to 1 at the traversability limit: paths
//!   keep to the middle of doorways. A robot that stands close to a wall, or
//!   among phantom obstacles, must still plan its way out: cells too tight to
//!   be traversable (but not occupied themselves) can be entered from the
//!   start and from each other, never from a traversable cell, within a path
//!   cost of `escape_cost_m`. So the way out of a tight spot is found, and a
//!   gap in a mapped wall is not a way through.
//! - **Determinism.** Marks are kept in cell order; path costs are
//!   non-negative, so the priority queue orders their bit patterns, ties
//!   broken by cell index: the same frames give the same map and field.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};

use glam::Vec2;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose2;

/// How the costmap weighs evidence (`free_space.costmap`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostmapConfig {
    pub hit_log_odds: f32,
    pub miss_log_odds: f32,
    pub max_log_odds: f32,
    pub occupied_above: f32,
    /// Lines of sight end at cells above this (a phantom seen once is
    /// cleared by floor seen past it; a wall seen repeatedly hides what is
    /// behind it).
    pub opaque_above: f32,
    /// A line of sight that passes over a cell higher than this still sees
    /// (and clears) it, however opaque the cell: floor seen far past a cell
    /// is not behind a wall. (Floor read a few rows up a wall's base, the
    /// segmentation's usual error, passes over the wall at the height of the
    /// error.) At or above the camera's height, opaque cells end every line
    /// of sight.
    pub see_over_m: f64,
    /// Obstacle points farther than this from the camera add no evidence
    /// (they still mark the obstacle layer).
    pub max_obstacle_range_m: f64,
    /// The map grows to hold new points, up to this many cells a side.
    pub max_cells_per_side: usize,
}

impl Default for CostmapConfig {
    fn default() -> Self {
        Self {
            hit_log_odds: 0.7,
            miss_log_odds: 0.35,
            max_log_odds: 2.5,
            occupied_above: 0.3,
            opaque_above: 2.0,
            see_over_m: 0.15,
            max_obstacle_range_m: 1.5,
            max_cells_per_side: 4000,
        }
    }
}

/// How the frontier planner crosses the costmap (`task.planner`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Clearance beyond the body radius a cell needs to be traversable.
    pub clearance_margin_m: f64,
    /// Extra clearance beyond the traversability limit below which a step
    /// costs more (see `comfort_cost`).
    pub comfort_m: f64,
    /// Extra cost per metre of a step at the traversability limit.
    pub comfort_cost: f64,
    /// Extra cost per metre of a step through a cell never seen; `None`
    /// (the default) keeps paths on floor the robot has seen: the far side
    /// of a wall is never seen, and an unseen gap in it is not a way through.
    pub unknown_cost: Option<f64>,
    /// Path cost within which tight cells around the start can be crossed.
    pub escape_cost_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            clearance_margin_m: 0.0,
            comfort_m: 0.25,
            comfort_cost: 4.0,
            unknown_cost: None,
            escape_cost_m: 2.5,
        }
    }
}

/// What gave an obstacle point. Its [`SourceRule`] (in [`Sources`]) decides
/// how long the point's cell holds and what clears it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleSource {
    /// Depth above the floor tolerance.
    #[default]
    Depth,
    /// Where the segmented floor ends below something standing on it.
    FloorEdge,
    /// The bottom edge of a detected floor obstacle's box standing on
    /// nothing the segmentation shows (light chair legs on a light floor).
    BaselessBox,
    /// Where the segmented floor ends inside a detected floor obstacle's box.
    BoxedBase,
    /// The feet of a detected floor obstacle's box (furniture).
    BoxFeet,
    /// The feet of a detected object that stands on a solid base the camera
    /// sees (a dustbin, a plant pot).
    SolidFeet,
}

impl ObstacleSource {
    /// Every source, in the order a frame's points are fused.
    pub const ALL: [ObstacleSource; 6] = [
        Self::Depth,
        Self::FloorEdge,
        Self::BaselessBox,
        Self::BoxedBase,
        Self::BoxFeet,
        Self::SolidFeet,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Depth => "depth",
            Self::FloorEdge => "floor_edge",
            Self::BaselessBox => "baseless_box",
            Self::BoxedBase => "boxed_base",
            Self::BoxFeet => "box_feet",
            Self::SolidFeet => "solid_feet",
        }
    }

    /// Whether the source reads the wall/floor segmentation.
    pub fn needs_segmentation(self) -> bool {
        matches!(self, Self::FloorEdge | Self::BaselessBox | Self::BoxedBase)
    }

    /// Whether the source reads the floor-obstacle detector.
    pub fn needs_obstacle_detector(self) -> bool {
        matches!(
            self,
            Self::BaselessBox | Self::BoxedBase | Self::BoxFeet | Self::SolidFeet
        )
    }
}

/// What may clear a remembered cell: the camera sees past all of it (its
/// projection two cells wide, at mid obstacle height and just above the
/// floor, lies inside the image and every sample there is well beyond it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clearing {
    /// The raw depth map's samples lie beyond the cell.
    #[default]
    Depth,
    /// The depth this frame's own obstacle points believe: a sample the
    /// segmentation calls floor, within the floor that runs up its column
    /// from the image bottom, sees past the cell where its ray meets the
    /// floor plane beyond the cell's point (the frame draws no obstacle on
    /// segmented floor), and a sample it calls wall lies no nearer than that
    /// floor's end. Monocular depth read short once must not keep a cell
    /// every later frame shows as floor. Without a segmentation, as `Depth`.
    DepthAndSegmentation,
}

/// How one source marks and clears the obstacle memory.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceRule {
    /// A cell this source marked holds for this long whatever the camera
    /// sees through it (a detector finds thin chair legs that monocular
    /// depth misses); 0 clears it like any other.
    pub hold_secs: f64,
    /// What clears the cell afterwards.
    pub clearing: Clearing,
}

/// The obstacle sources a navigator fuses, as in navigation2's
/// `observation_sources`: depth always, each other one when declared. In
/// TOML, `floor_edge = {}` declares a source with the default rule, a table
/// sets its rule, and `false` leaves it out (to undo a profile's choice).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sources {
    pub depth: SourceRule,
    #[serde(with = "declared")]
    pub floor_edge: Option<SourceRule>,
    #[serde(with = "declared")]
    pub baseless_box: Option<SourceRule>,
    #[serde(with = "declared")]
    pub boxed_base: Option<SourceRule>,
    #[serde(with = "declared")]
    pub box_feet: Option<SourceRule>,
    #[serde(with = "declared")]
    pub solid_feet: Option<SourceRule>,
}

impl Default for Sources {
    /// Depth alone.
    fn default() -> Self {
        Self {
            depth: SourceRule::default(),
            floor_edge: None,
            baseless_box: None,
            boxed_base: None,
            box_feet: None,
            solid_feet: None,
        }
    }
}

impl Sources {
    /// The rule of `source`, `None` when it is not declared.
    pub fn rule(&self, source: ObstacleSource) -> Option<SourceRule> {
        match source {
            ObstacleSource::Depth => Some(self.depth),
            ObstacleSource::FloorEdge => self.floor_edge,
            ObstacleSource::BaselessBox => self.baseless_box,
            ObstacleSource::BoxedBase => self.boxed_base,
            ObstacleSource::BoxFeet => self.box_feet,
            ObstacleSource::SolidFeet => self.solid_feet,
        }
    }

    /// Declares `source` with `rule`, or leaves it out (`None`). Depth is
    /// always declared: `None` leaves its rule as it is.
    pub fn set(&mut self, source: ObstacleSource, rule: Option<SourceRule>) {
        match source {
            ObstacleSource::Depth => {
                if let Some(r) = rule {
                    self.depth = r;
                }
            }
            ObstacleSource::FloorEdge => self.floor_edge = rule,
            ObstacleSource::BaselessBox => self.baseless_box = rule,
            ObstacleSource::BoxedBase => self.boxed_base = rule,
            ObstacleSource::BoxFeet => self.box_feet = rule,
            ObstacleSource::SolidFeet => self.solid_feet = rule,
        }
    }

    /// The declared sources, in fusion order.
    pub fn declared(&self) -> impl Iterator<Item = (ObstacleSource, SourceRule)> + '_ {
        ObstacleSource::ALL
            .into_iter()
            .filter_map(|s| self.rule(s).map(|r| (s, r)))
    }
}

/// `Option<SourceRule>` as `false` (not declared) or a rule table (`true`
/// declares the default rule).
mod declared {
    use super::SourceRule;
    use serde::de::{self, MapAccess, Visitor};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(rule: &Option<SourceRule>, s: S) -> Result<S::Ok, S::Error> {
        match rule {
            Some(r) => r.serialize(s),
            None => s.serialize_bool(false),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<SourceRule>, D::Error> {
        struct Declared;
        impl<'de> Visitor<'de> for Declared {
            type Value = Option<SourceRule>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a source rule table (`{}` for the default rule), `true`, or `false` to leave the source out",
                )
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> Result<Self::Value, E> {
                Ok(v.then(SourceRule::default))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
                SourceRule::deserialize(de::value::MapAccessDeserializer::new(map)).map(Some)
            }
        }
        d.deserialize_any(Declared)
    }
}

/// A frame's obstacle points from the sources beside depth (robot frame, on
/// the floor), filled by the navigator's perception stage and read once by
/// [`FreeSpacePlanner::update_with`].
#[derive(Clone, Debug, Default)]
pub struct Observations {
    /// Per source in [`ObstacleSource::ALL`]'s order, its points.
    points: [Vec<Vec2>; 6],
}

impl Observations {
    fn index(source: ObstacleSource) -> usize {
        ObstacleSource::ALL.iter().position(|&s| s == source).unwrap_or(0)
    }

    /// Empties every source, keeping the buffers.
    pub fn clear(&mut self) {
        self.points.iter_mut().for_each(Vec::clear);
    }

    /// The buffer of `source`'s points.
    pub fn points_mut(&mut self, source: ObstacleSource) -> &mut Vec<Vec2> {
        &mut self.points[Self::index(source)]
    }

    pub fn points(&self, source: ObstacleSource) -> &[Vec2] {
        &self.points[Self::index(source)]
    }

    /// Every point with its source, in fusion order.
    pub fn iter(&self) -> impl Iterator<Item = (ObstacleSource, Vec2)> + '_ {
        ObstacleSource::ALL
            .into_iter()
            .zip(&self.points)
            .flat_map(|(s, ps)| ps.iter().map(move |p| (s, *p)))
    }
}

/// Cell index in the odometry frame: cell `(i, j)` covers
/// `[i, i+1) x [j, j+1)` times the cell size.
pub type Cell = (i32, i32);

/// A rectangle of cells stored row by row: cell `origin` at index 0.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct CellRect {
    origin: Cell,
    width: usize,
    height: usize,
}

impl CellRect {
    fn len(&self) -> usize {
        self.width * self.height
    }

    fn index(&self, c: Cell) -> Option<usize> {
        let x = i64::from(c.0) - i64::from(self.origin.0);
        let y = i64::from(c.1) - i64::from(self.origin.1);
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }

    fn cell(&self, i: usize) -> Cell {
        (
            self.origin.0 + (i % self.width) as i32,
            self.origin.1 + (i / self.width) as i32,
        )
    }
}

/// What the map knows of one cell.
#[derive(Clone, Copy, Debug, Default)]
struct Evidence {
    log_odds: f32,
    seen: bool,
    /// Frame counter of the last hit / miss (a cell counts once per frame).
    last_hit: u32,
    last_miss: u32,
    /// Frame counter of the last frame that guarded the cell: a hit in it,
    /// or in a neighbour the frame before hit next to as well; a line of
    /// sight does not clear it that frame.
    last_near_hit: u32,
}

/// One obstacle-layer cell: the exact point last seen in it (so corridor
/// checks carry no quantisation error), when, and what put it there.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Mark {
    /// Its bounding point, odometry frame.
    pub(crate) point_odom: [f64; 2],
    /// When something last fell in it (the frame's stamp).
    pub(crate) last_secs: f64,
    /// The ageing clock then ([`Costmap::age_clock_secs`]).
    pub(crate) seen_clock_secs: f64,
    /// What gave the point.
    pub(crate) source: ObstacleSource,
}

/// One cell of the obstacle layer, for debugging pictures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RememberedCell {
    /// The obstacle point that bounds the cell, odometry frame.
    pub point_odom: [f64; 2],
    /// When something last fell in it.
    pub last_secs: f64,
    /// How long it has aged since then: `memory_secs` forgets it (the time
    /// since `last_secs`, less the time the robot stood still with
    /// `memory_pauses_while_still`).
    pub age_secs: f64,
    /// A source's hold keeps it whatever the depth map sees
    /// ([`SourceRule::hold_secs`]).
    pub held: bool,
    /// What put its point there last.
    pub source: ObstacleSource,
}

/// What stands around the robot, in the odometry frame, on one grid of
/// `cell_m` cells: the obstacle layer (marked cells with their points) and
/// the evidence layer (free, occupied, never seen) over a rectangle that
/// grows as the robot sees more.
#[derive(Clone, Debug)]
pub struct Costmap {
    cell_m: f64,
    cfg: CostmapConfig,
    rect: CellRect,
    cells: Vec<Evidence>,
    frame: u32,
    /// Per-frame buffers: this frame's floor and obstacle cells, one line of sight.
    floor_cells: Vec<Cell>,
    obstacle_cells: Vec<Cell>,
    ray: Vec<Cell>,
    /// The obstacle layer, in cell order.
    pub(crate) marks: BTreeMap<Cell, Mark>,
    /// Marked cells a source with a hold keeps: since when, for how long.
    pub(crate) held: BTreeMap<Cell, (f64, f64)>,
    /// The clock marks age by: the frames' stamps, or with
    /// `memory_pauses_while_still` only the time the robot moved.
    pub(crate) age_clock_secs: f64,
    /// The previous frame's stamp and odometry pose, to advance the clock.
    last_frame: Option<(f64, Pose2)>,
}

impl Costmap {
    pub fn new(cell_m: f64, cfg: CostmapConfig) -> Self {
        Self {
            cell_m,
            cfg,
            rect: CellRect::default(),
            cells: Vec::new(),
            frame: 0,
            floor_cells: Vec::new(),
            obstacle_cells: Vec::new(),
            ray: Vec::new(),
            marks: BTreeMap::new(),
            held: BTreeMap::new(),
            age_clock_secs: 0.0,
            last_frame: None,
        }
    }

    pub fn config(&self) -> &CostmapConfig {
        &self.cfg
    }

    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    pub fn cell_of(&self, p: [f64; 2]) -> Cell {
        ((p[0] / self.cell_m).floor() as i32, (p[1] / self.cell_m).floor() as i32)
    }

    pub fn cell_centre(&self, c: Cell) -> [f64; 2] {
        [
            (f64::from(c.0) + 0.5) * self.cell_m,
            (f64::from(c.1) + 0.5) * self.cell_m,
        ]
    }

    /// The rectangle the evidence layer covers: first cell and size in cells.
    pub fn bounds(&self) -> (Cell, usize, usize) {
        (self.rect.origin, self.rect.width, self.rect.height)
    }

    /// Whether the evidence layer holds the cell as occupied.
    fn evidence_occupied(&self, e: &Evidence) -> bool {
        e.seen && e.log_odds > self.cfg.occupied_above
    }

    /// Occupancy of a cell, both layers read as one: occupied when marked
    /// or when its evidence says so; `None` when never seen (and unmarked).
    /// Outside the covered rectangle (which holds every point of every
    /// frame, up to `max_cells_per_side`), `None`.
    pub fn occupied(&self, c: Cell) -> Option<bool> {
        let e = &self.cells[self.rect.index(c)?];
        if self.marks.contains_key(&c) {
            return Some(true);
        }
        e.seen.then(|| self.evidence_occupied(e))
    }

    /// Number of marked cells.
    pub fn marked_len(&self) -> usize {
        self.marks.len()
    }

    /// Forgets both layers.
    pub fn clear(&mut self) {
        *self = Self::new(self.cell_m, self.cfg);
    }

    /// The obstacle layer's cells with what keeps them, in cell order.
    pub fn marked(&self) -> impl Iterator<Item = RememberedCell> + '_ {
        self.marks.iter().map(|(key, m)| RememberedCell {
            point_odom: m.point_odom,
            last_secs: m.last_secs,
            age_secs: self.age_clock_secs - m.seen_clock_secs,
            held: self.held.contains_key(key),
            source: m.source,
        })
    }

    /// Advances the ageing clock to a frame at `stamp_secs`, the robot at
    /// `odom_from_robot`: by the time since the previous frame, or, when
    /// `pause_while_still`, only if the robot moved since (more than a
    /// millimetre or a milliradian).
    pub(crate) fn advance_clock(&mut self, stamp_secs: f64, odom_from_robot: &Pose2, pause_while_still: bool) {
        if let Some((last_secs, last_pose)) = self.last_frame {
            let dt_secs = (stamp_secs - last_secs).max(0.0);
            let moved = (odom_from_robot.x_m - last_pose.x_m).hypot(odom_from_robot.y_m - last_pose.y_m) > 1e-3
                || crate::geometry::wrap_angle(odom_from_robot.yaw_rad - last_pose.yaw_rad).abs() > 1e-3;
            if moved || !pause_while_still {
                self.age_clock_secs += dt_secs;
            }
        }
        self.last_frame = Some((stamp_secs, *odom_from_robot));
    }

    /// Grows the rectangle to cover `lo..=hi` (with a margin), keeping what
    /// it holds; a request beyond `max_cells_per_side` is clipped.
    fn cover(&mut self, lo: Cell, hi: Cell) {
        let old = self.rect;
        if old.len() > 0 && old.index(lo).is_some() && old.index(hi).is_some() {
            return;
        }
        // Two metres beyond what is asked for, so that the map grows rarely.
        let margin = (2.0 / self.cell_m).ceil() as i32;
        let (mut x0, mut y0, mut x1, mut y1) = (lo.0 - margin, lo.1 - margin, hi.0 + margin, hi.1 + margin);
        if old.len() > 0 {
            x0 = x0.min(old.origin.0);
            y0 = y0.min(old.origin.1);
            x1 = x1.max(old.origin.0 + old.width as i32 - 1);
            y1 = y1.max(old.origin.1 + old.height as i32 - 1);
        }
        let max = self.cfg.max_cells_per_side.max(1) as i32;
        let rect = CellRect {
            origin: (x0, y0),
            width: (x1 - x0 + 1).min(max) as usize,
            height: (y1 - y0 + 1).min(max) as usize,
        };
        let mut cells = vec![Evidence::default(); rect.len()];
        for (i, e) in self.cells.iter().enumerate() {
            if let Some(j) = rect.index(old.cell(i)) {
                cells[j] = *e;
            }
        }
        self.rect = rect;
        self.cells = cells;
    }

    /// Adds one frame's evidence: the camera's position (x, y and height
    /// above the floor), floor points and obstacle points, and the robot's
    /// body (centre and radius), all in the odometry frame. Points outside
    /// the largest map are dropped.
    pub fn integrate(
        &mut self,
        camera: [f64; 3],
        floor: &[[f64; 2]],
        obstacles: impl IntoIterator<Item = [f64; 2]>,
        body: ([f64; 2], f64),
    ) {
        let cfg = self.cfg;
        let cell_m = self.cell_m;
        let [camera_x, camera_y, eye_height_m] = camera;
        let camera = [camera_x, camera_y];
        let range2 = cfg.max_obstacle_range_m.powi(2);
        let cell_of = |p: [f64; 2]| ((p[0] / cell_m).floor() as i32, (p[1] / cell_m).floor() as i32);
        let mut obstacle_cells = std::mem::take(&mut self.obstacle_cells);
        obstacle_cells.clear();
        // Every point widens the rectangle; those in range add evidence.
        let (mut lo, mut hi) = (cell_of(camera), cell_of(camera));
        for p in obstacles {
            let c = cell_of(p);
            lo = (lo.0.min(c.0), lo.1.min(c.1));
            hi = (hi.0.max(c.0), hi.1.max(c.1));
            if (p[0] - camera[0]).powi(2) + (p[1] - camera[1]).powi(2) <= range2 {
                obstacle_cells.push(c);
            }
        }
        let mut floor_cells = std::mem::take(&mut self.floor_cells);
        floor_cells.clear();
        floor_cells.extend(floor.iter().map(|p| cell_of(*p)));
        // One line of sight per floor cell (near the robot many points share one).
        floor_cells.sort_unstable();
        floor_cells.dedup();
        let (centre, radius) = body;
        let (b_lo, b_hi) = (
            cell_of([centre[0] - radius, centre[1] - radius]),
            cell_of([centre[0] + radius, centre[1] + radius]),
        );
        let eye = cell_of(camera);
        let (mut lo, mut hi) = (
            (lo.0.min(b_lo.0), lo.1.min(b_lo.1)),
            (hi.0.max(b_hi.0), hi.1.max(b_hi.1)),
        );
        for c in &floor_cells {
            lo = (lo.0.min(c.0), lo.1.min(c.1));
            hi = (hi.0.max(c.0), hi.1.max(c.1));
        }
        self.cover(lo, hi);
        self.frame = self.frame.wrapping_add(1).max(1);
        let frame = self.frame;
        // An obstacle hit again next to where the previous frame hit it
        // guards its neighbours: no line of sight clears them this frame (a
        // thin obstacle's points land in a different one of its cells from
        // frame to frame). A hit with no such neighbour guards its cell only.
        let previous = frame.wrapping_sub(1);
        let neighbours = |c: Cell| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| (c.0 + dx, c.1 + dy)));
        for c in &obstacle_cells {
            let repeated =
                neighbours(*c).any(|n| self.rect.index(n).is_some_and(|i| self.cells[i].last_hit == previous));
            if repeated {
                for n in neighbours(*c) {
                    if let Some(i) = self.rect.index(n) {
                        self.cells[i].last_near_hit = frame;
                    }
                }
            } else if let Some(i) = self.rect.index(*c) {
                self.cells[i].last_near_hit = frame;
            }
        }
        for c in &obstacle_cells {
            if let Some(i) = self.rect.index(*c)
                && self.cells[i].last_hit != frame
            {
                let e = &mut self.cells[i];
                e.last_hit = frame;
                e.seen = true;
                e.log_odds = (e.log_odds + cfg.hit_log_odds).min(cfg.max_log_odds);
            }
        }
        let mut ray = std::mem::take(&mut self.ray);
        let centre_of = |c: Cell| [(f64::from(c.0) + 0.5) * cell_m, (f64::from(c.1) + 0.5) * cell_m];
        let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        for c in &floor_cells {
            ray.clear();
            cells_on_segment(eye, *c, &mut ray);
            let seen_m = dist(camera, centre_of(*c)).max(1e-9);
            for c in &ray {
                let Some(i) = self.rect.index(*c) else {
                    continue;
                };
                let e = &mut self.cells[i];
                // The camera cannot see through what the map holds as an
                // obstacle: floor beyond it is segmentation or depth error
                // (the floor run bleeding up a wall's base), not a way through.
                // Unless the line of sight passes high over it (floor seen
                // far past it, through a doorway the map had closed).
                if e.log_odds > cfg.opaque_above {
                    let over_m = eye_height_m * (1.0 - dist(camera, centre_of(*c)) / seen_m);
                    if over_m <= cfg.see_over_m {
                        break;
                    }
                }
                if e.last_near_hit != frame && e.last_miss != frame {
                    e.last_miss = frame;
                    e.seen = true;
                    e.log_odds = (e.log_odds - cfg.miss_log_odds).max(-cfg.max_log_odds);
                }
            }
        }
        let r2 = radius * radius;
        for y in b_lo.1..=b_hi.1 {
            for x in b_lo.0..=b_hi.0 {
                let p = self.cell_centre((x, y));
                if (p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2) <= r2
                    && let Some(i) = self.rect.index((x, y))
                {
                    self.cells[i].seen = true;
                    self.cells[i].log_odds = -cfg.max_log_odds;
                }
            }
        }
        self.obstacle_cells = obstacle_cells;
        self.floor_cells = floor_cells;
        self.ray = ray;
    }

    /// Per cell of the covered rectangle, whether it is occupied
    /// ([`Self::occupied`]: marked, or occupied by evidence).
    fn occupancy(&self) -> Vec<bool> {
        let mut occupied: Vec<bool> = self.cells.iter().map(|e| self.evidence_occupied(e)).collect();
        for c in self.marks.keys() {
            if let Some(i) = self.rect.index(*c) {
                occupied[i] = true;
            }
        }
        occupied
    }

    /// Distance in metres from every cell's centre to the nearest occupied
    /// cell's centre (a chamfer transform, within 4 % of Euclidean), capped at
    /// `cap_m`.
    fn clearance(&self, occupied: &[bool], cap_m: f64) -> Vec<f64> {
        let (w, h) = (self.rect.width, self.rect.height);
        let mut d: Vec<f64> = occupied.iter().map(|&o| if o { 0.0 } else { cap_m }).collect();
        let (a, b) = (self.cell_m, self.cell_m * std::f64::consts::SQRT_2);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut v = d[i];
                if x > 0 {
                    v = v.min(d[i - 1] + a);
                }
                if y > 0 {
                    v = v.min(d[i - w] + a);
                    if x > 0 {
                        v = v.min(d[i - w - 1] + b);
                    }
                    if x + 1 < w {
                        v = v.min(d[i - w + 1] + b);
                    }
                }
                d[i] = v;
            }
        }
        for y in (0..h).rev() {
            for x in (0..w).rev() {
                let i = y * w + x;
                let mut v = d[i];
                if x + 1 < w {
                    v = v.min(d[i + 1] + a);
                }
                if y + 1 < h {
                    v = v.min(d[i + w] + a);
                    if x + 1 < w {
                        v = v.min(d[i + w + 1] + b);
                    }
                    if x > 0 {
                        v = v.min(d[i + w - 1] + b);
                    }
                }
                d[i] = v;
            }
        }
        d
    }

    /// Path costs from `start` (odometry frame) to every reachable cell, for
    /// a disc of radius `body_radius_m`, over both layers
    /// ([`Self::occupied`]).
    pub fn plan_from(&self, start: [f64; 2], body_radius_m: f64, cfg: &PlannerConfig) -> CostField {
        let cell_m = self.cell_m;
        let (w, h) = (self.rect.width, self.rect.height);
        let mut field = CostField {
            rect: self.rect,
            cell_m,
            cost: vec![f64::INFINITY; w * h],
            parent: vec![u32::MAX; w * h],
            start: None,
        };
        let Some(s) = self.rect.index(self.cell_of(start)) else {
            return field;
        };
        let limit = body_radius_m + cfg.clearance_margin_m;
        let comfort = cfg.comfort_m.max(1e-6);
        let occupancy = self.occupancy();
        let clearance = self.clearance(&occupancy, limit + comfort + cell_m);
        let occupied = |i: usize| occupancy[i];
        let roomy = |i: usize| clearance[i] >= limit;
        // Entering cell `j` from cell `i` reached at cost `c`.
        let passable =
            |i: usize, j: usize, c: f64| roomy(j) || (!occupied(j) && (i == s || !roomy(i)) && c <= cfg.escape_cost_m);
        field.cost[s] = 0.0;
        field.start = Some(s);
        let mut heap = BinaryHeap::new();
        heap.push(Reverse((0u64, s as u32)));
        const STEPS: [(i32, i32); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];
        while let Some(Reverse((bits, i))) = heap.pop() {
            let i = i as usize;
            let c = f64::from_bits(bits);
            if c > field.cost[i] {
                continue;
            }
            let (x, y) = ((i % w) as i32, (i / w) as i32);
            for (dx, dy) in STEPS {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if !passable(i, j, c) {
                    continue;
                }
                // A diagonal step may not cut the corner of an impassable cell.
                if dx != 0
                    && dy != 0
                    && (!passable(i, y as usize * w + nx as usize, c) || !passable(i, ny as usize * w + x as usize, c))
                {
                    continue;
                }
                let len = if dx != 0 && dy != 0 {
                    cell_m * std::f64::consts::SQRT_2
                } else {
                    cell_m
                };
                let closeness = ((limit + comfort - clearance[j]) / comfort).clamp(0.0, 1.0);
                let unknown = match (self.cells[j].seen, cfg.unknown_cost) {
                    (true, _) => 0.0,
                    (false, Some(c)) => c,
                    (false, None) => continue,
                };
                let nc = c + len * (1.0 + unknown + cfg.comfort_cost * closeness);
                if nc < field.cost[j] {
                    field.cost[j] = nc;
                    field.parent[j] = i as u32;
                    heap.push(Reverse((nc.to_bits(), j as u32)));
                }
            }
        }
        field
    }
}

/// Path costs (metres, weighted) from one start cell, with the tree of
/// cheapest paths.
#[derive(Clone, Debug, Default)]
pub struct CostField {
    rect: CellRect,
    cell_m: f64,
    cost: Vec<f64>,
    parent: Vec<u32>,
    start: Option<usize>,
}

impl CostField {
    /// Cost of reaching a cell, `None` when it cannot be reached.
    pub fn cost(&self, c: Cell) -> Option<f64> {
        self.rect.index(c).map(|i| self.cost[i]).filter(|c| c.is_finite())
    }

    /// The cheapest reachable cell of the axis-aligned square
    /// `[lo, hi]` (odometry frame), with its cost.
    pub fn cheapest_in(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<(Cell, f64)> {
        let k = |v: f64| (v / self.cell_m).floor() as i32;
        // Cells whose centre lies inside the square.
        let (x0, x1) = (k(lo[0] + 0.5 * self.cell_m), k(hi[0] - 0.5 * self.cell_m));
        let (y0, y1) = (k(lo[1] + 0.5 * self.cell_m), k(hi[1] - 0.5 * self.cell_m));
        let mut best: Option<(Cell, f64)> = None;
        for y in y0..=y1 {
            for x in x0..=x1 {
                if let Some(c) = self.cost((x, y))
                    && best.is_none_or(|b| c < b.1)
                {
                    best = Some(((x, y), c));
                }
            }
        }
        best
    }

    /// Cell centres from the start to `goal` (both included); empty when the
    /// goal cannot be reached.
    pub fn path_to(&self, goal: Cell) -> Vec<[f64; 2]> {
        let Some(mut i) = self.rect.index(goal).filter(|i| self.cost[*i].is_finite()) else {
            return Vec::new();
        };
        let mut path = Vec::new();
        loop {
            let c = self.rect.cell(i);
            path.push([
                (f64::from(c.0) + 0.5) * self.cell_m,
                (f64::from(c.1) + 0.5) * self.cell_m,
            ]);
            if Some(i) == self.start || self.parent[i] == u32::MAX || path.len() > self.cost.len() {
                break;
            }
            i = self.parent[i] as usize;
        }
        path.reverse();
        path
    }
}

/// The cells a straight line from cell `a` to cell `b` passes through
/// (both included), in order, appended to `out`.
fn cells_on_segment(a: Cell, b: Cell, out: &mut Vec<Cell>) {
    let (dx, dy) = ((b.0 - a.0).abs(), (b.1 - a.1).abs());
    let (sx, sy) = ((b.0 - a.0).signum(), (b.1 - a.1).signum());
    let (mut x, mut y) = a;
    let mut err = dx - dy;
    loop {
        out.push((x, y));
        if (x, y) == b {
            break;
        }
        let e2 = 2 * err;
        if e2 > -dy {
            err -= dy;
            x += sx;
        }
        if e2 < dx {
            err += dx;
            y += sy;
        }
    }
}

/// The point `lookahead_m` along `path` (arc length from its first point),
/// or its last point when the path is shorter.
pub fn lookahead(path: &[[f64; 2]], lookahead_m: f64) -> Option<[f64; 2]> {
    let mut left = lookahead_m;
    for s in path.windows(2) {
        let len = (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]);
        if len >= left && len > 0.0 {
            let t = left / len;
            return Some([s[0][0] + t * (s[1][0] - s[0][0]), s[0][1] + t * (s[1][1] - s[0][1])]);
        }
        left -= len;
    }
    path.last().copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 6 x 4 m room split at x = 3 by a wall with a 0.8 m doorway at
    /// y in [2.8, 3.6]; floor everywhere else.
    fn two_rooms() -> Costmap {
        let mut g = Costmap::new(0.1, CostmapConfig::default());
        let mut floor = Vec::new();
        let mut walls = Vec::new();
        for i in 0..=60 {
            for j in 0..=40 {
                let p = [f64::from(i) * 0.1 + 0.05, f64::from(j) * 0.1 + 0.05];
                let boundary = i == 0 || j == 0 || i == 60 || j == 40;
                let partition = i == 30 && !(28..36).contains(&j);
                if boundary || partition {
                    walls.push(p);
                } else {
                    floor.push(p);
                }
            }
        }
        // Seen from above: every point is its own line of sight.
        for p in floor.iter().chain(&walls) {
            let eye = [p[0], p[1], 0.3];
            if walls.contains(p) {
                g.integrate(eye, &[], [*p], ([-5.0, -5.0], 0.0));
            } else {
                g.integrate(eye, &[*p], [], ([-5.0, -5.0], 0.0));
            }
        }
        g
    }

    #[test]
    fn evidence_marks_floor_free_and_obstacles_occupied() {
        let g = two_rooms();
        assert_eq!(g.occupied(g.cell_of([3.05, 1.0])), Some(true));
        assert_eq!(g.occupied(g.cell_of([3.05, 3.2])), Some(false));
        assert_eq!(g.occupied(g.cell_of([1.0, 1.0])), Some(false));
        assert_eq!(g.occupied(g.cell_of([20.0, 20.0])), None);
    }

    #[test]
    fn a_thin_obstacle_whose_points_scatter_over_neighbouring_cells_stays_occupied() {
        // A 4 cm leg at 1 m on 5 cm cells: each frame's depth puts its point
        // in one of three neighbouring cells, and the floor is seen past it.
        let mut g = Costmap::new(0.05, CostmapConfig::default());
        let eye = [0.0, 1.0, 0.3];
        let away = ([-5.0, -5.0], 0.2);
        let scatter = [[1.02, 1.01], [1.07, 1.01], [1.02, 1.06]];
        let floor_past: Vec<[f64; 2]> = (0..9).map(|k| [4.0, 0.8 + 0.05 * f64::from(k)]).collect();
        for k in 0..30 {
            g.integrate(eye, &floor_past, [scatter[k % 3]], away);
        }
        for p in &scatter {
            assert_eq!(
                g.occupied(g.cell_of(*p)),
                Some(true),
                "{p:?} cleared by floor seen past the leg"
            );
        }
        // Two cells off the leg the same lines of sight clear as before.
        assert_eq!(g.occupied(g.cell_of([1.17, 1.01])), Some(false));
        // Once the leg is gone, the floor seen far past it (higher over its
        // cells than `see_over_m`) clears them.
        for _ in 0..20 {
            g.integrate(eye, &floor_past, [], away);
        }
        for p in &scatter {
            assert_eq!(g.occupied(g.cell_of(*p)), Some(false), "{p:?} kept after the leg went");
        }
    }

    #[test]
    fn only_a_hit_the_previous_frame_saw_nearby_guards_its_neighbours() {
        let mut g = Costmap::new(0.05, CostmapConfig::default());
        let eye = [0.0, 1.0, 0.3];
        let away = ([-5.0, -5.0], 0.2);
        let (held, beside) = ([1.02, 1.01], [1.02, 1.06]);
        let floor_past = [[4.0, 1.01]];
        let log_odds = |g: &Costmap| g.cells[g.rect.index(g.cell_of(held)).expect("mapped")].log_odds;
        g.integrate(eye, &[], [held], away);
        g.integrate(eye, &[], [], away);
        // A hit out of nowhere beside it: the floor seen past clears it.
        let before = log_odds(&g);
        g.integrate(eye, &floor_past, [beside], away);
        assert!(log_odds(&g) < before, "a one-frame hit guarded its neighbour");
        // The same hit again the next frame guards it.
        let before = log_odds(&g);
        g.integrate(eye, &floor_past, [beside], away);
        assert_eq!(log_odds(&g), before);
    }

    #[test]
    fn floor_seen_often_enough_clears_a_phantom_obstacle() {
        let mut g = Costmap::new(0.1, CostmapConfig::default());
        let eye = [0.0, 1.0, 0.3];
        let away = ([-5.0, -5.0], 0.2);
        let p = [1.0, 1.0];
        g.integrate(eye, &[], [p], away);
        assert_eq!(g.occupied(g.cell_of(p)), Some(true));
        // Floor seen past it: the line of sight clears it, slowly.
        g.integrate(eye, &[[2.0, 1.0]], [], away);
        assert_eq!(g.occupied(g.cell_of(p)), Some(true), "one sighting is not enough");
        g.integrate(eye, &[[2.0, 1.0]], [], away);
        assert_eq!(g.occupied(g.cell_of(p)), Some(false));
        assert_eq!(g.occupied(g.cell_of([1.5, 1.0])), Some(false), "on the line of sight");
        assert_eq!(g.occupied(g.cell_of([1.5, 1.5])), None, "off it");
        // Floor and obstacle in one cell in one frame: the obstacle counts.
        for _ in 0..2 {
            g.integrate(eye, &[p], [p], away);
        }
        assert_eq!(g.occupied(g.cell_of(p)), Some(true));
        // A mapped obstacle hides what lies behind it: floor seen "through"
        // it clears neither it nor the cells beyond.
        let (low_eye, wall, behind) = ([0.05, 0.05, 0.3], [1.55, 0.05], [2.55, 0.05]);
        for _ in 0..4 {
            g.integrate(low_eye, &[], [wall], away);
        }
        for _ in 0..5 {
            g.integrate(low_eye, &[behind], [], away);
        }
        assert_eq!(g.occupied(g.cell_of(wall)), Some(true));
        assert_eq!(g.occupied(g.cell_of([2.05, 0.05])), None);
        assert_eq!(g.occupied(g.cell_of(behind)), None);
        assert_eq!(g.occupied(g.cell_of([1.05, 0.05])), Some(false), "in front of it");
        // Obstacles beyond the mapping range are not mapped.
        g.integrate(eye, &[], [[4.0, 1.0]], away);
        assert_eq!(g.occupied(g.cell_of([4.0, 1.0])), None);
        // The robot stands on floor, whatever was believed there.
        g.integrate(eye, &[], [], ([1.0, 1.0], 0.18));
        assert_eq!(g.occupied(g.cell_of(p)), Some(false));
    }

    #[test]
    fn floor_seen_far_past_an_opaque_cell_clears_it_floor_just_past_does_not() {
        let cfg = CostmapConfig {
            see_over_m: 0.15,
            ..CostmapConfig::default()
        };
        let away = ([-5.0, -5.0], 0.2);
        // Camera 0.3 m up; a cell read as an obstacle often enough to be opaque.
        let (eye, post) = ([0.05, 0.05, 0.3], [1.05, 0.05]);
        let opaque = |see_over_m: f64| {
            let mut g = Costmap::new(0.1, CostmapConfig { see_over_m, ..cfg });
            for _ in 0..4 {
                g.integrate(eye, &[], [post], away);
            }
            assert!(g.cells[g.rect.index(g.cell_of(post)).expect("mapped")].log_odds > cfg.opaque_above);
            g
        };
        // Floor 0.2 m past it: the line of sight passes 0.05 m over it, the
        // height of floor read up a wall's base. The cell stays, and hides
        // what is behind it.
        let mut g = opaque(cfg.see_over_m);
        for _ in 0..20 {
            g.integrate(eye, &[[1.25, 0.05]], [], away);
        }
        assert_eq!(g.occupied(g.cell_of(post)), Some(true));
        assert_eq!(g.occupied(g.cell_of([1.15, 0.05])), None);
        // Floor 2 m past it, seen through a doorway: the line of sight passes
        // 0.2 m over it. Enough such frames clear the cell.
        let mut g = opaque(cfg.see_over_m);
        let far = [3.05, 0.05];
        g.integrate(eye, &[far], [], away);
        assert_eq!(g.occupied(g.cell_of(post)), Some(true), "one sighting is not enough");
        assert_eq!(g.occupied(g.cell_of([2.05, 0.05])), Some(false), "seen past it");
        for _ in 0..20 {
            g.integrate(eye, &[far], [], away);
        }
        assert_eq!(g.occupied(g.cell_of(post)), Some(false));
        // With `see_over_m` at the camera's height the same sightings leave
        // it opaque.
        let mut g = opaque(0.3);
        for _ in 0..20 {
            g.integrate(eye, &[far], [], away);
        }
        assert_eq!(g.occupied(g.cell_of(post)), Some(true));
        assert_eq!(g.occupied(g.cell_of([2.05, 0.05])), None);
    }

    #[test]
    fn path_goes_through_the_doorway_and_keeps_off_its_posts() {
        let g = two_rooms();
        let field = g.plan_from([1.0, 1.0], 0.18, &PlannerConfig::default());
        let goal = g.cell_of([5.0, 1.0]);
        let path = field.path_to(goal);
        assert!(path.len() > 2, "no path through the doorway");
        assert_eq!(path.first().copied(), Some(g.cell_centre(g.cell_of([1.0, 1.0]))));
        let crossing = path
            .windows(2)
            .find(|s| s[0][0] < 3.0 && s[1][0] > 3.0)
            .expect("the path crosses the partition");
        let y = 0.5 * (crossing[0][1] + crossing[1][1]);
        assert!((2.95..=3.45).contains(&y), "crossed at y = {y}, not mid-doorway");
        // Much longer than the straight line: the wall is in the way.
        let cost = field.cost(goal).unwrap_or(f64::INFINITY);
        assert!(cost > 6.0, "cost {cost}");
        // A body wider than the doorway cannot pass.
        let wide = g.plan_from([1.0, 1.0], 0.45, &PlannerConfig::default());
        assert!(wide.path_to(goal).is_empty());
        assert!(wide.cost(g.cell_of([2.0, 2.0])).is_some());
    }

    #[test]
    fn planning_is_deterministic_and_starts_next_to_a_wall() {
        let g = two_rooms();
        // 0.1 m from the outer wall: inside the inflated band, yet it plans.
        let a = g
            .plan_from([0.15, 2.0], 0.18, &PlannerConfig::default())
            .path_to(g.cell_of([5.0, 2.0]));
        let b = g
            .plan_from([0.15, 2.0], 0.18, &PlannerConfig::default())
            .path_to(g.cell_of([5.0, 2.0]));
        assert!(!a.is_empty());
        assert_eq!(a, b);
    }

    #[test]
    fn cheapest_cell_of_a_square_and_lookahead() {
        let g = two_rooms();
        let field = g.plan_from([1.0, 1.0], 0.18, &PlannerConfig::default());
        let (c, cost) = field.cheapest_in([4.0, 0.5], [4.5, 1.0]).expect("reachable");
        assert_eq!(c, g.cell_of([4.05, 0.95]));
        assert!(cost > 0.0);
        assert!(field.cheapest_in([3.0, 0.0], [3.1, 0.1]).is_none(), "a wall cell");
        let p = lookahead(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], 1.5);
        assert_eq!(p, Some([1.0, 0.5]));
        assert_eq!(lookahead(&[[0.0, 0.0], [0.2, 0.0]], 1.0), Some([0.2, 0.0]));
        assert_eq!(lookahead(&[], 1.0), None);
    }

    #[test]
    fn a_marked_cell_is_occupied_for_the_planner_whatever_the_evidence() {
        let mut g = two_rooms();
        let across: Vec<[f64; 2]> = (28..36).map(|j| [3.05, f64::from(j) * 0.1 + 0.05]).collect();
        assert!(
            across.iter().all(|p| g.occupied(g.cell_of(*p)) == Some(false)),
            "the doorway is floor by evidence"
        );
        let goal = g.cell_of([5.0, 1.0]);
        let open = g.plan_from([1.0, 1.0], 0.18, &PlannerConfig::default());
        assert!(!open.path_to(goal).is_empty());
        // The obstacle layer remembers points across the doorway (seen
        // before the floor around them, or below the view): the doorway is
        // shut.
        for p in &across {
            let mark = Mark {
                point_odom: *p,
                last_secs: 0.0,
                seen_clock_secs: 0.0,
                source: ObstacleSource::Depth,
            };
            g.marks.insert(g.cell_of(*p), mark);
        }
        assert!(across.iter().all(|p| g.occupied(g.cell_of(*p)) == Some(true)));
        let shut = g.plan_from([1.0, 1.0], 0.18, &PlannerConfig::default());
        assert!(shut.path_to(goal).is_empty(), "a path through a marked doorway");
        g.marks.clear();
        assert!(
            !g.plan_from([1.0, 1.0], 0.18, &PlannerConfig::default())
                .path_to(goal)
                .is_empty()
        );
    }
}
