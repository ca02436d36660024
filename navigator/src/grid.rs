//! The sweep's map: an occupancy grid in the odometry frame, built from each
//! frame's floor and obstacle points, and a shortest-path planner over it.
//!
//! The superpixel planner ([`crate::freespace`]) only knows what is in front
//! of the camera and the last few seconds of obstacles. That is enough to
//! cross a room, not to reach floor seen minutes ago behind a wall, through a
//! doorway: heading straight for such a frontier runs into the wall, and the
//! free directions lead away from the doorway. The map remembers every cell
//! the robot has seen as floor or as an obstacle, and the planner finds the
//! cheapest way there for a disc of the robot's radius.
//!
//! - **Evidence.** Each frame, every cell holding one of the frame's obstacle
//!   points within `max_obstacle_range_m` gains `hit_log_odds`; every other
//!   cell holding a floor point, or crossed by the line of sight from the
//!   camera to one, loses `miss_log_odds` (each cell counts once per frame;
//!   a line of sight ends at the first cell above `opaque_above`, an obstacle
//!   seen again and again: what lies behind it is not seen; unless it
//!   passes over that cell higher than `see_over_m`: floor seen that far past
//!   a cell is not behind a wall, and clears it), clamped to `±max_log_odds`.
//!   The height is the camera's, scaled by how far short of the floor point
//!   the cell lies; for floor read up a wall's base it is the height on the
//!   wall the misread pixel shows, a few centimetres, so bleeding floor does
//!   not clear walls, while a doorway's post read short, in the doorway, is
//!   cleared by the floor of the next room seen through it. The cells under
//!   the robot's body are floor, whatever the camera says. A cell is occupied above `occupied_above`; a
//!   cell never touched is unknown. Monocular depth is least reliable far
//!   away, and a wall placed too near puts phantom obstacles on floor the
//!   camera sees past them: the range limit and the line-of-sight clearing
//!   keep those from closing the map.
//! - **Planning.** Clearance (distance to the nearest occupied cell) comes
//!   from a two-pass distance transform; a cell is traversable when its
//!   clearance is at least the body radius plus `clearance_margin_m`. Dijkstra
//!   from the robot's cell, 8-connected, charges each step its length times
//!   `1 + unknown_cost` (unknown cells, impassable without one) `+ comfort_cost * closeness`, where
//!   closeness rises from 0 at `comfort_m` of extra clearance to 1 at the
//!   traversability limit: paths keep to the middle of doorways. A robot that
//!   stands close to a wall, or among phantom obstacles, must still plan its
//!   way out: cells too tight to be traversable (but not occupied themselves)
//!   can be entered from the start and from each other, never from a
//!   traversable cell, within a path cost of `escape_cost_m`. So the way out
//!   of a tight spot is found, and a gap in a mapped wall is not a way through.
//! - **Determinism.** Costs are non-negative, so the priority queue orders
//!   their bit patterns, ties broken by cell index: the same map gives the
//!   same field.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridConfig {
    pub cell_m: f64,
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
    /// Obstacle points farther than this from the camera are not mapped.
    pub max_obstacle_range_m: f64,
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
    /// The map grows to hold new points, up to this many cells a side.
    pub max_cells_per_side: usize,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.1,
            hit_log_odds: 0.7,
            miss_log_odds: 0.35,
            max_log_odds: 2.5,
            occupied_above: 0.3,
            opaque_above: 2.0,
            see_over_m: 0.15,
            max_obstacle_range_m: 1.5,
            clearance_margin_m: 0.0,
            comfort_m: 0.25,
            comfort_cost: 4.0,
            unknown_cost: None,
            escape_cost_m: 2.5,
            max_cells_per_side: 2000,
        }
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
}

/// Occupancy evidence over a rectangle of cells that grows as the robot
/// sees more.
#[derive(Clone, Debug)]
pub struct OccupancyGrid {
    cfg: GridConfig,
    rect: CellRect,
    cells: Vec<Evidence>,
    frame: u32,
    /// Per-frame buffers: this frame's floor and obstacle cells, one line of sight.
    floor_cells: Vec<Cell>,
    obstacle_cells: Vec<Cell>,
    ray: Vec<Cell>,
}

impl OccupancyGrid {
    pub fn new(cfg: GridConfig) -> Self {
        Self {
            cfg,
            rect: CellRect::default(),
            cells: Vec::new(),
            frame: 0,
            floor_cells: Vec::new(),
            obstacle_cells: Vec::new(),
            ray: Vec::new(),
        }
    }

    pub fn config(&self) -> &GridConfig {
        &self.cfg
    }

    pub fn cell_of(&self, p: [f64; 2]) -> Cell {
        (
            (p[0] / self.cfg.cell_m).floor() as i32,
            (p[1] / self.cfg.cell_m).floor() as i32,
        )
    }

    pub fn cell_centre(&self, c: Cell) -> [f64; 2] {
        [
            (f64::from(c.0) + 0.5) * self.cfg.cell_m,
            (f64::from(c.1) + 0.5) * self.cfg.cell_m,
        ]
    }

    /// The covered rectangle: first cell and size in cells.
    pub fn bounds(&self) -> (Cell, usize, usize) {
        (self.rect.origin, self.rect.width, self.rect.height)
    }

    fn is_occupied(&self, e: &Evidence) -> bool {
        e.seen && e.log_odds > self.cfg.occupied_above
    }

    /// Occupancy of a cell: `None` when never seen.
    pub fn occupied(&self, c: Cell) -> Option<bool> {
        let e = &self.cells[self.rect.index(c)?];
        e.seen.then(|| self.is_occupied(e))
    }

    /// Grows the rectangle to cover `lo..=hi` (with a margin), keeping what
    /// it holds; a request beyond `max_cells_per_side` is clipped.
    fn cover(&mut self, lo: Cell, hi: Cell) {
        let old = self.rect;
        if old.len() > 0 && old.index(lo).is_some() && old.index(hi).is_some() {
            return;
        }
        const MARGIN: i32 = 20;
        let (mut x0, mut y0, mut x1, mut y1) = (lo.0 - MARGIN, lo.1 - MARGIN, hi.0 + MARGIN, hi.1 + MARGIN);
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
        let [camera_x, camera_y, eye_height_m] = camera;
        let camera = [camera_x, camera_y];
        let range2 = cfg.max_obstacle_range_m.powi(2);
        let cell_of = |p: [f64; 2]| ((p[0] / cfg.cell_m).floor() as i32, (p[1] / cfg.cell_m).floor() as i32);
        let mut obstacle_cells = std::mem::take(&mut self.obstacle_cells);
        obstacle_cells.clear();
        obstacle_cells.extend(
            obstacles
                .into_iter()
                .filter(|p| (p[0] - camera[0]).powi(2) + (p[1] - camera[1]).powi(2) <= range2)
                .map(cell_of),
        );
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
        let (mut lo, mut hi) = (b_lo, b_hi);
        for c in floor_cells.iter().chain(&obstacle_cells).chain([&eye]) {
            lo = (lo.0.min(c.0), lo.1.min(c.1));
            hi = (hi.0.max(c.0), hi.1.max(c.1));
        }
        self.cover(lo, hi);
        self.frame = self.frame.wrapping_add(1).max(1);
        let frame = self.frame;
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
        let centre_of = |c: Cell| [(f64::from(c.0) + 0.5) * cfg.cell_m, (f64::from(c.1) + 0.5) * cfg.cell_m];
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
                if e.last_hit != frame && e.last_miss != frame {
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

    /// Distance in metres from every cell's centre to the nearest occupied
    /// cell's centre (a chamfer transform, within 4 % of Euclidean), capped at
    /// `cap_m`.
    fn clearance(&self, cap_m: f64) -> Vec<f64> {
        let (w, h) = (self.rect.width, self.rect.height);
        let mut d: Vec<f64> = self
            .cells
            .iter()
            .map(|e| if self.is_occupied(e) { 0.0 } else { cap_m })
            .collect();
        let (a, b) = (self.cfg.cell_m, self.cfg.cell_m * std::f64::consts::SQRT_2);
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
    /// a disc of radius `body_radius_m`.
    pub fn plan_from(&self, start: [f64; 2], body_radius_m: f64) -> CostField {
        let cfg = self.cfg;
        let (w, h) = (self.rect.width, self.rect.height);
        let mut field = CostField {
            rect: self.rect,
            cell_m: cfg.cell_m,
            cost: vec![f64::INFINITY; w * h],
            parent: vec![u32::MAX; w * h],
            start: None,
        };
        let Some(s) = self.rect.index(self.cell_of(start)) else {
            return field;
        };
        let limit = body_radius_m + cfg.clearance_margin_m;
        let comfort = cfg.comfort_m.max(1e-6);
        let clearance = self.clearance(limit + comfort + cfg.cell_m);
        let occupied = |i: usize| self.is_occupied(&self.cells[i]);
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
                    cfg.cell_m * std::f64::consts::SQRT_2
                } else {
                    cfg.cell_m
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
    fn two_rooms() -> OccupancyGrid {
        let mut g = OccupancyGrid::new(GridConfig::default());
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
    fn floor_seen_often_enough_clears_a_phantom_obstacle() {
        let mut g = OccupancyGrid::new(GridConfig::default());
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
        let cfg = GridConfig {
            see_over_m: 0.15,
            ..GridConfig::default()
        };
        let away = ([-5.0, -5.0], 0.2);
        // Camera 0.3 m up; a cell read as an obstacle often enough to be opaque.
        let (eye, post) = ([0.05, 0.05, 0.3], [1.05, 0.05]);
        let opaque = |see_over_m: f64| {
            let mut g = OccupancyGrid::new(GridConfig { see_over_m, ..cfg });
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
        let field = g.plan_from([1.0, 1.0], 0.18);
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
        let wide = g.plan_from([1.0, 1.0], 0.45);
        assert!(wide.path_to(goal).is_empty());
        assert!(wide.cost(g.cell_of([2.0, 2.0])).is_some());
    }

    #[test]
    fn planning_is_deterministic_and_starts_next_to_a_wall() {
        let g = two_rooms();
        // 0.1 m from the outer wall: inside the inflated band, yet it plans.
        let a = g.plan_from([0.15, 2.0], 0.18).path_to(g.cell_of([5.0, 2.0]));
        let b = g.plan_from([0.15, 2.0], 0.18).path_to(g.cell_of([5.0, 2.0]));
        assert!(!a.is_empty());
        assert_eq!(a, b);
    }

    #[test]
    fn cheapest_cell_of_a_square_and_lookahead() {
        let g = two_rooms();
        let field = g.plan_from([1.0, 1.0], 0.18);
        let (c, cost) = field.cheapest_in([4.0, 0.5], [4.5, 1.0]).expect("reachable");
        assert_eq!(c, g.cell_of([4.05, 0.95]));
        assert!(cost > 0.0);
        assert!(field.cheapest_in([3.0, 0.0], [3.1, 0.1]).is_none(), "a wall cell");
        let p = lookahead(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], 1.5);
        assert_eq!(p, Some([1.0, 0.5]));
        assert_eq!(lookahead(&[[0.0, 0.0], [0.2, 0.0]], 1.0), Some([0.2, 0.0]));
        assert_eq!(lookahead(&[], 1.0), None);
    }
}
