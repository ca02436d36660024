//! What the navigator tells the robot side about each step and about the
//! whole run, as plain serialisable data: the command and state, what it
//! detected and decided, and its map. The same values whether the navigator
//! runs in the robot's process or behind a network link, so everything the
//! robot side scores and plots is computed from these and never from the
//! navigator's internals.

use serde::{Deserialize, Serialize};

use crate::geometry::Pose2;
use crate::grid::{Cell, OccupancyGrid};
use crate::navigator::{FrameRefusal, StepOutput};
use crate::perception::{Detection, LitterClass};
use crate::sweep::SweepEvent;

/// One step: its output and what it saw and decided.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// The frame the step answered.
    pub seq: u64,
    pub output: StepOutput,
    /// The navigator's odometry after the step.
    pub odom_from_robot: Pose2,
    /// Set when the step refused its frame and stopped the robot.
    pub refused: Option<FrameRefusal>,
    /// Litter detections of the frame.
    pub litter: Vec<Detection<LitterClass>>,
    /// Litter tracks after the step (sweeps).
    pub tracks: Vec<TrackPosition>,
    pub sweep_events: Vec<SweepEvent>,
    /// Wall following: the offset in force and the measured one.
    pub follow: Option<FollowOffsets>,
}

/// Where a litter track lies (odometry frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackPosition {
    pub id: u32,
    pub position_odom: [f64; 2],
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FollowOffsets {
    /// D_L in force.
    pub desired_m: f64,
    /// The measured gap between body and wall.
    pub measured_m: Option<f64>,
}

/// The run so far, for the robot side's end-of-run report and plots.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Encoder readings odometry refused (implausible jumps).
    pub odometry_rejected_readings: u64,
    /// Wall following: distance travelled along the wall.
    pub travelled_along_wall_m: Option<f64>,
    /// Sweeps: the occupancy map, the path to the frontier and the frontier.
    pub map: Option<MapSnapshot>,
    pub path_odom: Vec<[f64; 2]>,
    pub frontier_odom: Option<[f64; 2]>,
}

/// An occupancy map's cells as free, occupied or never seen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapSnapshot {
    pub cell_m: f64,
    /// The first cell of the covered rectangle.
    pub origin_cell: Cell,
    pub width: usize,
    pub height: usize,
    /// Row-major from `origin_cell`: [`MapSnapshot::FREE`],
    /// [`MapSnapshot::OCCUPIED`] or [`MapSnapshot::UNSEEN`].
    pub cells: Vec<u8>,
}

impl MapSnapshot {
    pub const FREE: u8 = 0;
    pub const OCCUPIED: u8 = 100;
    pub const UNSEEN: u8 = 255;

    pub fn of(grid: &OccupancyGrid) -> Self {
        let ((x0, y0), width, height) = grid.bounds();
        let mut cells = Vec::with_capacity(width * height);
        for j in 0..height as i32 {
            for i in 0..width as i32 {
                cells.push(match grid.occupied((x0 + i, y0 + j)) {
                    None => Self::UNSEEN,
                    Some(true) => Self::OCCUPIED,
                    Some(false) => Self::FREE,
                });
            }
        }
        Self {
            cell_m: grid.config().cell_m,
            origin_cell: (x0, y0),
            width,
            height,
            cells,
        }
    }

    /// The covered rectangle: first cell and size in cells.
    pub fn bounds(&self) -> (Cell, usize, usize) {
        (self.origin_cell, self.width, self.height)
    }

    /// Occupancy of a cell: `None` when never seen or outside the rectangle.
    pub fn occupied(&self, c: Cell) -> Option<bool> {
        let (i, j) = (c.0 - self.origin_cell.0, c.1 - self.origin_cell.1);
        if i < 0 || j < 0 || i as usize >= self.width || j as usize >= self.height {
            return None;
        }
        match *self.cells.get(j as usize * self.width + i as usize)? {
            Self::UNSEEN => None,
            v => Some(v == Self::OCCUPIED),
        }
    }

    /// The centre of a cell (odometry frame), as [`OccupancyGrid::cell_centre`].
    pub fn cell_centre(&self, c: Cell) -> [f64; 2] {
        [
            (f64::from(c.0) + 0.5) * self.cell_m,
            (f64::from(c.1) + 0.5) * self.cell_m,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_snapshot_reads_like_its_grid() {
        let mut grid = OccupancyGrid::new(Default::default());
        let floor: Vec<[f64; 2]> = (0..20).map(|k| [0.3 + 0.05 * f64::from(k), 0.0]).collect();
        let obstacles = [[1.5, 0.0], [1.5, 0.1]];
        for _ in 0..5 {
            grid.integrate([0.0, 0.0, 0.5], &floor, obstacles.iter().copied(), ([0.0, 0.0], 0.2));
        }
        let snap = MapSnapshot::of(&grid);
        let ((x0, y0), w, h) = grid.bounds();
        assert_eq!(snap.bounds(), grid.bounds());
        let mut seen = 0;
        for j in -1..=h as i32 {
            for i in -1..=w as i32 {
                let c = (x0 + i, y0 + j);
                assert_eq!(snap.occupied(c), grid.occupied(c), "cell {c:?}");
                assert_eq!(snap.cell_centre(c), grid.cell_centre(c));
                seen += usize::from(grid.occupied(c).is_some());
            }
        }
        assert!(seen > 10, "the test map holds {seen} seen cells");
        let json = serde_json::to_string(&snap).expect("serialises");
        assert_eq!(serde_json::from_str::<MapSnapshot>(&json).expect("parses"), snap);
    }
}
