//! Progress checking, as navigation2's `SimpleProgressChecker`: a drive
//! whose forward commands have not moved the robot `required_movement_m`
//! from where its window began within `time_allowance_secs` makes no
//! progress, whatever holds it (the safety filter, a wheel against a chair
//! leg, a phantom only the corridor ahead sees).
//!
//! The window's clock runs only over steps that commanded the robot
//! forwards: turning in place to face a target or a path is bounded by its
//! own angle, and is not a stall. The behaviour that owns the drive decides
//! what no progress means for it (an approach detours, a detour gives its
//! target up, a retrace ends) and starts a new window.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProgressConfig {
    /// Displacement from the window's start that counts as progress.
    pub required_movement_m: f64,
    /// Driving time without progress after which the drive is given up.
    pub time_allowance_secs: f64,
}

impl Default for ProgressConfig {
    fn default() -> Self {
        Self {
            required_movement_m: 0.05,
            time_allowance_secs: 10.0,
        }
    }
}

/// One drive's progress window.
#[derive(Clone, Debug, Default)]
pub struct ProgressChecker {
    cfg: ProgressConfig,
    /// Where the window began (odometry frame), and how long the robot has
    /// been commanded forwards since.
    window: Option<([f64; 2], f64)>,
}

impl ProgressChecker {
    pub fn new(cfg: ProgressConfig) -> Self {
        Self { cfg, window: None }
    }

    pub fn config(&self) -> &ProgressConfig {
        &self.cfg
    }

    /// Starts a new window at the next update.
    pub fn reset(&mut self) {
        self.window = None;
    }

    /// The robot at `position_odom` after a step of `dt_secs` that
    /// commanded it forwards (`driving`) or not. Moving
    /// `required_movement_m` from the window's start begins a new window
    /// there.
    pub fn update(&mut self, position_odom: [f64; 2], dt_secs: f64, driving: bool) {
        let (start, driven_secs) = self.window.get_or_insert((position_odom, 0.0));
        let moved_m = (position_odom[0] - start[0]).hypot(position_odom[1] - start[1]);
        if moved_m >= self.cfg.required_movement_m {
            *start = position_odom;
            *driven_secs = 0.0;
        } else if driving {
            *driven_secs += dt_secs.max(0.0);
        }
    }

    /// How long the robot has been driven without progress.
    pub fn held_secs(&self) -> f64 {
        self.window.map_or(0.0, |(_, secs)| secs)
    }

    /// Whether the drive has made no progress within the allowance.
    pub fn stalled(&self) -> bool {
        self.held_secs() >= self.cfg.time_allowance_secs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker() -> ProgressChecker {
        ProgressChecker::new(ProgressConfig {
            required_movement_m: 0.05,
            time_allowance_secs: 3.0,
        })
    }

    #[test]
    fn a_robot_held_while_driving_stalls_after_the_allowance() {
        let mut p = checker();
        for _ in 0..29 {
            p.update([1.0, 2.0], 0.1, true);
        }
        assert!(!p.stalled(), "2.9 s held: {}", p.held_secs());
        p.update([1.0, 2.0], 0.1, true);
        p.update([1.0, 2.0], 0.1, true);
        assert!(p.stalled(), "3.1 s held: {}", p.held_secs());
        p.reset();
        p.update([1.0, 2.0], 0.1, true);
        assert!(!p.stalled(), "a new window");
    }

    #[test]
    fn creeping_forwards_is_progress_and_turning_in_place_is_not_counted() {
        let mut p = checker();
        // 2 cm/s: 5 cm every 2.5 s, inside the allowance.
        for i in 0..200 {
            p.update([0.002 * f64::from(i), 0.0], 0.1, true);
            assert!(!p.stalled(), "step {i}: {}", p.held_secs());
        }
        // Turning in place (no forward command) for a long time: not held.
        let mut p = checker();
        for _ in 0..100 {
            p.update([0.0, 0.0], 0.1, false);
        }
        assert_eq!(p.held_secs(), 0.0);
        // Small moves that never add up to the required movement stall.
        let mut p = checker();
        for i in 0..40 {
            let x = if i % 2 == 0 { 0.0 } else { 0.04 };
            p.update([x, 0.0], 0.1, true);
        }
        assert!(p.stalled(), "back and forth within 5 cm for 4 s");
    }
}
