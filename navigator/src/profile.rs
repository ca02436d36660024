//! The navigator's settings chosen from what its perception provides, and
//! the range checks every configuration passes before a navigator is made.
//!
//! A robot (or a scenario) starts from a [`Profile`] and may override
//! single keys on top of it: [`NavigatorConfig::for_profile`] and
//! [`SweepConfig::for_profile`] give the settings, [`NavigatorConfig::validate`]
//! and [`Task::validate`] check them, with errors that name the field.

use serde::{Deserialize, Serialize};

use crate::freespace::{Clearing, FreeSpaceConfig, ObstacleSource, SourceRule, Sources};
use crate::sweep::SweepConfig;
use crate::wallfollow::WallFollowConfig;
use crate::{NavigatorConfig, Task};

/// Where the navigator's depth comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthKind {
    /// The simulator's ground truth (tests).
    Truth,
    /// A depth sensor (RGB-D).
    Sensor,
    /// A network estimating depth from the image (monocular).
    Estimated,
}

/// What the navigator's perception provides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Provides {
    pub depth: DepthKind,
    /// A wall/floor segmenter.
    pub segmentation: bool,
    /// A detector of floor obstacles (furniture, dustbins, plant pots).
    pub obstacle_detector: bool,
    /// Whether any module is a network (then worth a second thread).
    pub networks: bool,
}

/// A named set of settings for one kind of perception.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// Ground-truth perception: depth alone bounds free space, on one thread.
    #[default]
    Oracle,
    /// Measured depth beside networks for detection and segmentation: depth
    /// alone bounds free space; the networks run on two threads.
    DepthSensor,
    /// Depth estimated by a network, which misses thin chair legs and reads
    /// walls short close up. Free space is also bounded by the segmented
    /// floor's edge and the floor-obstacle detector's boxes (their feet held
    /// for 10 s whatever depth sees, boxes on nothing the segmentation shows
    /// included); remembered depth and floor-edge cells are cleared by the
    /// segmented floor; the memory ages only while the robot moves; a sweep
    /// leaves tight spots the way it came and gives an approach held still
    /// for 3 s up.
    Monocular,
}

impl Profile {
    /// The profile that suits `provides`.
    pub fn for_perception(provides: &Provides) -> Self {
        match provides.depth {
            DepthKind::Estimated => Self::Monocular,
            DepthKind::Sensor | DepthKind::Truth if provides.networks => Self::DepthSensor,
            DepthKind::Sensor | DepthKind::Truth => Self::Oracle,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Oracle => "oracle",
            Self::DepthSensor => "depth_sensor",
            Self::Monocular => "monocular",
        }
    }
}

/// How long a detected floor obstacle's feet hold whatever depth sees.
const DETECTED_FEET_HOLD_SECS: f64 = 10.0;
/// An approach held still this long is a blocked one (monocular sweeps).
const MONOCULAR_APPROACH_HELD_SECS: f64 = 3.0;

impl NavigatorConfig {
    /// The settings of `profile`.
    pub fn for_profile(profile: Profile) -> Self {
        let base = Self {
            profile,
            ..Self::default()
        };
        match profile {
            Profile::Oracle => base,
            Profile::DepthSensor => Self {
                parallel_perception: true,
                ..base
            },
            Profile::Monocular => {
                let by_segmentation = SourceRule {
                    hold_secs: 0.0,
                    clearing: Clearing::DepthAndSegmentation,
                };
                let held = SourceRule {
                    hold_secs: DETECTED_FEET_HOLD_SECS,
                    clearing: Clearing::Depth,
                };
                Self {
                    parallel_perception: true,
                    free_space: FreeSpaceConfig {
                        memory_pauses_while_still: true,
                        sources: Sources {
                            depth: by_segmentation,
                            floor_edge: Some(by_segmentation),
                            baseless_box: Some(SourceRule::default()),
                            boxed_base: Some(SourceRule::default()),
                            box_feet: Some(held),
                            solid_feet: Some(held),
                        },
                        ..base.free_space
                    },
                    ..base
                }
            }
        }
    }

    /// Oracle or RGB-D settings: depth alone bounds free space.
    pub fn for_depth_sensor() -> Self {
        Self::for_profile(Profile::DepthSensor)
    }

    /// Monocular settings (see [`Profile::Monocular`]).
    pub fn for_monocular() -> Self {
        Self::for_profile(Profile::Monocular)
    }

    /// The settings that suit `provides`: its profile, less the obstacle
    /// sources that read a module it lacks.
    pub fn for_perception(provides: &Provides) -> Self {
        let mut cfg = Self::for_profile(Profile::for_perception(provides));
        cfg.free_space.sources.keep_available(provides);
        cfg
    }

    /// Checks every range; the error names the field (relative to the
    /// navigator's table, e.g. `slic.num_superpixels`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let slic = self.slic;
        if !(4..=5000).contains(&slic.num_superpixels) {
            return Err(ConfigError::new(
                "slic.num_superpixels",
                format!("must lie in 4..=5000, got {}", slic.num_superpixels),
            ));
        }
        if !(1..=100).contains(&slic.iterations) || slic.compactness.is_nan() || slic.compactness <= 0.0 {
            return Err(ConfigError::new(
                "slic",
                format!(
                    "iterations must lie in 1..=100 and compactness be positive, got {} and {}",
                    slic.iterations, slic.compactness
                ),
            ));
        }
        if !(8..=4096).contains(&self.slic_max_width_px) {
            return Err(ConfigError::new(
                "slic_max_width_px",
                format!("must lie in 8..=4096, got {}", self.slic_max_width_px),
            ));
        }
        let a = self.max_frame_age_secs;
        if !(a.is_finite() && a > 0.0 && a <= 60.0) {
            return Err(ConfigError::new(
                "max_frame_age_secs",
                format!("must lie in (0, 60] s, got {a}"),
            ));
        }
        if !(self.braking_share > 0.0 && self.braking_share <= 1.0) {
            return Err(ConfigError::new(
                "braking_share",
                format!("must lie in (0, 1], got {}", self.braking_share),
            ));
        }
        if let Some(d) = self.depth_repair
            && !(d.kappa_m > 0.0 && d.kappa_m.is_finite() && (0.0..=1.0).contains(&d.max_hole_share))
        {
            return Err(ConfigError::new(
                "depth_repair",
                format!(
                    "kappa_m must be positive and max_hole_share lie in 0..=1, got {} and {}",
                    d.kappa_m, d.max_hole_share
                ),
            ));
        }
        self.free_space.validate().map_err(|e| e.within("free_space"))
    }

    /// Whether `provides` has every module the declared obstacle sources
    /// read (a sweep's; wall following reads its own).
    pub fn check_perception(&self, task: &Task, provides: &Provides) -> Result<(), ConfigError> {
        self.check_modules(task, provides.segmentation, provides.obstacle_detector)
    }

    /// [`Self::check_perception`] on the modules alone: whether there is a
    /// segmenter and a floor-obstacle detector.
    pub fn check_modules(&self, task: &Task, segmentation: bool, obstacle_detector: bool) -> Result<(), ConfigError> {
        if !matches!(task, Task::Sweep(_)) {
            return Ok(());
        }
        for (source, _) in self.free_space.sources.declared() {
            let missing = if source.needs_segmentation() && !segmentation {
                Some("a wall/floor segmenter")
            } else if source.needs_obstacle_detector() && !obstacle_detector {
                Some("a floor-obstacle detector (`perception.wall_objects`)")
            } else {
                None
            };
            if let Some(module) = missing {
                return Err(ConfigError::new(
                    format!("free_space.sources.{}", source.name()),
                    format!("the source needs {module}, and the perception has none; set it to false"),
                ));
            }
        }
        Ok(())
    }
}

impl Sources {
    /// Leaves out the sources that read a module `provides` lacks.
    pub fn keep_available(&mut self, provides: &Provides) {
        for source in ObstacleSource::ALL {
            let available = (!source.needs_segmentation() || provides.segmentation)
                && (!source.needs_obstacle_detector() || provides.obstacle_detector);
            if !available {
                self.set(source, None);
            }
        }
    }
}

impl FreeSpaceConfig {
    /// Checks every range; the error names the field relative to this table.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("max_range_m", self.max_range_m),
            ("cell_m", self.cell_m),
            ("memory_radius_m", self.memory_radius_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(field, format!("must be positive, got {v}")));
            }
        }
        if self.cell_m > 1.0 {
            return Err(ConfigError::new(
                "cell_m",
                format!("must lie in (0, 1] m, got {}", self.cell_m),
            ));
        }
        for (field, v) in [
            ("floor_tolerance_m", self.floor_tolerance_m),
            ("clearance_margin_m", self.clearance_margin_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError::new(field, format!("must be 0 or more, got {v}")));
            }
        }
        if self.obstacle_max_height_m.is_nan() || self.obstacle_max_height_m <= self.floor_tolerance_m {
            return Err(ConfigError::new(
                "obstacle_max_height_m",
                format!(
                    "must exceed floor_tolerance_m ({}), got {}",
                    self.floor_tolerance_m, self.obstacle_max_height_m
                ),
            ));
        }
        if !(self.memory_secs.is_finite() && self.memory_secs >= 0.0) {
            return Err(ConfigError::new(
                "memory_secs",
                format!("must be a duration of 0 s or more, got {}", self.memory_secs),
            ));
        }
        if self.sample_step_px == 0 {
            return Err(ConfigError::new("sample_step_px", "must be 1 or more, got 0"));
        }
        if !(0.0..1.0).contains(&self.min_superpixel_share) {
            return Err(ConfigError::new(
                "min_superpixel_share",
                format!("must lie in 0..1, got {}", self.min_superpixel_share),
            ));
        }
        for (source, rule) in self.sources.declared() {
            if !(rule.hold_secs.is_finite() && rule.hold_secs >= 0.0) {
                return Err(ConfigError::new(
                    format!("sources.{}.hold_secs", source.name()),
                    format!("must be a duration of 0 s (no hold) or more, got {}", rule.hold_secs),
                ));
            }
        }
        Ok(())
    }
}

impl SweepConfig {
    /// The sweep's settings for `profile`.
    pub fn for_profile(profile: Profile) -> Self {
        match profile {
            Profile::Oracle | Profile::DepthSensor => Self::default(),
            Profile::Monocular => Self {
                retrace_tight_spots: true,
                approach_held_secs: MONOCULAR_APPROACH_HELD_SECS,
                ..Self::default()
            },
        }
    }

    /// Checks every range; the error names the field relative to the task's table.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (f, v) in [
            ("cruise_speed_mps", self.cruise_speed_mps),
            ("approach_speed_mps", self.approach_speed_mps),
        ] {
            if !(v > 0.0 && v <= 2.0) {
                return Err(ConfigError::new(f, format!("must be a speed in (0, 2] m/s, got {v}")));
            }
        }
        if !(self.coverage_cell_m >= 0.05 && self.coverage_cell_m <= 2.0) {
            return Err(ConfigError::new(
                "coverage_cell_m",
                format!("must lie in [0.05, 2] m, got {}", self.coverage_cell_m),
            ));
        }
        if !(0..=50).contains(&self.frontier_gain_radius_cells) {
            return Err(ConfigError::new(
                "frontier_gain_radius_cells",
                format!("must lie in 0..=50 cells, got {}", self.frontier_gain_radius_cells),
            ));
        }
        if !(self.tight_spot_clearance_m >= 0.0 && self.tight_spot_clearance_m < 2.0) {
            return Err(ConfigError::new(
                "tight_spot_clearance_m",
                format!("must lie in 0..2 m, got {}", self.tight_spot_clearance_m),
            ));
        }
        if !(self.approach_held_secs >= 0.0 && self.approach_held_secs.is_finite()) {
            return Err(ConfigError::new(
                "approach_held_secs",
                format!(
                    "must be a duration of 0 s (off) or more, got {}",
                    self.approach_held_secs
                ),
            ));
        }
        if !(self.retrace_m > 0.0 && self.retrace_m <= 5.0) {
            return Err(ConfigError::new(
                "retrace_m",
                format!(
                    "must lie in (0, 5] m (the path the robot remembers), got {}",
                    self.retrace_m
                ),
            ));
        }
        let m = &self.map;
        if !(m.cell_m >= 0.02 && m.cell_m <= 1.0) {
            return Err(ConfigError::new(
                "map.cell_m",
                format!("must lie in [0.02, 1] m, got {}", m.cell_m),
            ));
        }
        if !(1..=4000).contains(&m.max_cells_per_side) {
            return Err(ConfigError::new(
                "map.max_cells_per_side",
                format!("must lie in 1..=4000, got {}", m.max_cells_per_side),
            ));
        }
        if !(m.see_over_m >= 0.0 && m.see_over_m.is_finite()) {
            return Err(ConfigError::new(
                "map.see_over_m",
                format!("must be a height of 0 m or more, got {}", m.see_over_m),
            ));
        }
        if !(m.hit_log_odds > 0.0 && m.miss_log_odds > 0.0 && m.max_log_odds > 0.0) {
            return Err(ConfigError::new(
                "map.hit_log_odds",
                "hit, miss and max log-odds must be positive",
            ));
        }
        Ok(())
    }
}

impl WallFollowConfig {
    /// Checks every range for a robot whose top speed is `max_speed_mps`;
    /// the error names the field relative to the task's table.
    pub fn validate(&self, max_speed_mps: f64) -> Result<(), ConfigError> {
        if !(self.offset_m.is_finite() && self.offset_m >= 0.0 && self.offset_m < 2.0) {
            return Err(ConfigError::new(
                "offset_m",
                format!("must lie in 0..2 m, got {}", self.offset_m),
            ));
        }
        if !(self.lookahead_m > 0.05 && self.lookahead_m < 5.0) {
            return Err(ConfigError::new(
                "lookahead_m",
                format!("must lie in 0.05..5 m, got {}", self.lookahead_m),
            ));
        }
        if !(self.speed_mps > 0.0 && self.speed_mps <= max_speed_mps) {
            return Err(ConfigError::new(
                "speed_mps",
                format!(
                    "must lie in (0, {max_speed_mps}] (the robot's limit), got {}",
                    self.speed_mps
                ),
            ));
        }
        if let Some(d) = self.distance_m
            && !(d > 0.0 && d.is_finite())
        {
            return Err(ConfigError::new("distance_m", format!("must be positive, got {d}")));
        }
        if self.ransac_iterations == 0 {
            return Err(ConfigError::new("ransac_iterations", "must be 1 or more, got 0"));
        }
        Ok(())
    }
}

impl Task {
    /// Checks the mission's settings for a robot whose top speed is
    /// `max_speed_mps`; the error names the field relative to the task's table.
    pub fn validate(&self, max_speed_mps: f64) -> Result<(), ConfigError> {
        match self {
            Task::Sweep(c) => c.validate(),
            Task::WallFollow(c) => c.validate(max_speed_mps),
        }
    }
}

/// A setting out of its range: the field (a dotted path within the table
/// checked) and what was expected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ConfigError {
    pub field: String,
    pub reason: String,
}

impl ConfigError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The same error with its field inside `table`.
    pub fn within(self, table: &str) -> Self {
        Self {
            field: format!("{table}.{}", self.field),
            reason: self.reason,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn provides(depth: DepthKind, networks: bool) -> Provides {
        Provides {
            depth,
            segmentation: true,
            obstacle_detector: true,
            networks,
        }
    }

    #[test]
    fn the_profile_follows_the_depth() {
        assert_eq!(
            Profile::for_perception(&provides(DepthKind::Truth, false)),
            Profile::Oracle
        );
        assert_eq!(
            Profile::for_perception(&provides(DepthKind::Sensor, true)),
            Profile::DepthSensor
        );
        assert_eq!(
            Profile::for_perception(&provides(DepthKind::Estimated, true)),
            Profile::Monocular
        );
        assert_eq!(
            Profile::for_perception(&provides(DepthKind::Estimated, false)),
            Profile::Monocular
        );
    }

    #[test]
    fn every_profile_passes_its_own_checks() {
        for p in [Profile::Oracle, Profile::DepthSensor, Profile::Monocular] {
            let cfg = NavigatorConfig::for_profile(p);
            assert_eq!(cfg.profile, p);
            assert_eq!(cfg.validate(), Ok(()), "{p:?}");
            assert_eq!(SweepConfig::for_profile(p).validate(), Ok(()), "{p:?}");
        }
        assert_eq!(WallFollowConfig::default().validate(0.5), Ok(()));
    }

    #[test]
    fn only_the_monocular_profile_declares_sources_beside_depth() {
        assert_eq!(
            NavigatorConfig::for_depth_sensor()
                .free_space
                .sources
                .declared()
                .count(),
            1
        );
        let mono = NavigatorConfig::for_monocular().free_space.sources;
        assert_eq!(mono.declared().count(), ObstacleSource::ALL.len());
        // Without a detector, its sources are left out; without a
        // segmenter, those that read the segmentation.
        let mut p = provides(DepthKind::Estimated, true);
        p.obstacle_detector = false;
        let names: Vec<_> = NavigatorConfig::for_perception(&p)
            .free_space
            .sources
            .declared()
            .map(|(s, _)| s.name())
            .collect();
        assert_eq!(names, ["depth", "floor_edge"]);
        p.segmentation = false;
        let kept: Vec<_> = NavigatorConfig::for_perception(&p)
            .free_space
            .sources
            .declared()
            .map(|(s, _)| s)
            .collect();
        assert_eq!(kept, [ObstacleSource::Depth]);
    }

    #[test]
    fn a_source_whose_module_is_missing_is_an_error_that_names_it() {
        let cfg = NavigatorConfig::for_monocular();
        let sweep = Task::Sweep(SweepConfig::default());
        let mut p = provides(DepthKind::Estimated, true);
        assert_eq!(cfg.check_perception(&sweep, &p), Ok(()));
        p.segmentation = false;
        let e = cfg.check_perception(&sweep, &p).expect_err("no segmenter");
        assert_eq!(e.field, "free_space.sources.floor_edge");
        assert!(e.reason.contains("segmenter"), "{e}");
        // Wall following reads its own segmentation and detections.
        let follow = Task::WallFollow(WallFollowConfig::default());
        assert_eq!(cfg.check_perception(&follow, &p), Ok(()));
    }

    #[test]
    fn out_of_range_settings_name_their_field() {
        let mut cfg = NavigatorConfig::default();
        cfg.slic.num_superpixels = 2;
        assert_eq!(
            cfg.validate().map_err(|e| e.field),
            Err("slic.num_superpixels".to_string())
        );
        let mut cfg = NavigatorConfig::for_monocular();
        if let Some(r) = cfg.free_space.sources.box_feet.as_mut() {
            r.hold_secs = -1.0;
        }
        let e = cfg.validate().expect_err("negative hold");
        assert_eq!(e.field, "free_space.sources.box_feet.hold_secs");
        let mut cfg = NavigatorConfig::default();
        cfg.free_space.cell_m = 0.0;
        assert_eq!(
            cfg.validate().map_err(|e| e.field),
            Err("free_space.cell_m".to_string())
        );
        let sweep = SweepConfig {
            retrace_m: 0.0,
            ..SweepConfig::default()
        };
        assert_eq!(sweep.validate().map_err(|e| e.field), Err("retrace_m".to_string()));
        let follow = WallFollowConfig {
            speed_mps: 0.6,
            ..WallFollowConfig::default()
        };
        let e = follow.validate(0.5).expect_err("too fast");
        assert_eq!(e.reason, "must lie in (0, 0.5] (the robot's limit), got 0.6");
    }
}
