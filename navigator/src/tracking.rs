//! Litter tracks in the odometry frame: detections are projected onto the
//! floor, associated with earlier sightings, and kept while out of view so
//! the robot can drive the last stretch (where the camera no longer sees the
//! floor in front of the bumper) on odometry.

use glam::Vec2;
use serde::Serialize;

use crate::geometry::{CameraModel, Pose2};
use crate::perception::{Detection, LitterClass};

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LitterTrack {
    pub id: u32,
    pub class: LitterClass,
    /// Estimated position in the odometry frame.
    pub x_m: f64,
    pub y_m: f64,
    pub hits: u32,
    /// Misses since the last hit, each weighted by how surely the detector
    /// should have found the item where it was (see [`TrackerConfig`]).
    pub misses: f64,
    pub first_seen_secs: f64,
    pub last_seen_secs: f64,
    /// The robot gave up on reaching it; it is not targeted again before this time.
    pub retry_after_secs: f64,
}

impl LitterTrack {
    pub fn position(&self) -> [f64; 2] {
        [self.x_m, self.y_m]
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TrackerConfig {
    pub min_score: f32,
    pub gate_m: f64,
    /// Weighted misses (frames in view and undetected, none detected in
    /// between) at which a track is dropped.
    pub max_misses: f64,
    /// Tracks farther than this are not counted as "should be visible".
    pub visible_range_m: f64,
    pub forget_after_secs: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            min_score: 0.5,
            gate_m: 0.3,
            max_misses: 4.0,
            visible_range_m: 3.5,
            forget_after_secs: 120.0,
        }
    }
}

/// What happened to tracks in one update.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrackUpdate {
    pub created: Vec<u32>,
    pub dropped: Vec<u32>,
}

#[derive(Clone, Debug, Default)]
pub struct LitterTracker {
    pub cfg: TrackerConfig,
    tracks: Vec<LitterTrack>,
    next_id: u32,
}

impl LitterTracker {
    pub fn new(cfg: TrackerConfig) -> Self {
        Self {
            cfg,
            tracks: Vec::new(),
            next_id: 1,
        }
    }

    pub fn tracks(&self) -> &[LitterTrack] {
        &self.tracks
    }

    pub fn get(&self, id: u32) -> Option<&LitterTrack> {
        self.tracks.iter().find(|t| t.id == id)
    }

    pub fn remove(&mut self, id: u32) -> Option<LitterTrack> {
        let i = self.tracks.iter().position(|t| t.id == id)?;
        Some(self.tracks.remove(i))
    }

    /// Gives up on a track until `retry_after_secs` (another approach
    /// direction may work later, once the robot is elsewhere).
    pub fn mark_unreachable(&mut self, id: u32, retry_after_secs: f64) {
        if let Some(t) = self.tracks.iter_mut().find(|t| t.id == id) {
            t.retry_after_secs = retry_after_secs;
        }
    }

    /// Folds in one frame's detections. `depth` (when given) tells whether
    /// a track's spot is occluded: a track only misses when its floor spot is
    /// actually in view.
    pub fn update(
        &mut self,
        detections: &[Detection<LitterClass>],
        camera: &CameraModel,
        depth: Option<&crate::image::DepthImage>,
        odom_from_robot: &Pose2,
        stamp_secs: f64,
    ) -> TrackUpdate {
        let mut out = TrackUpdate::default();
        let mut matched = vec![false; self.tracks.len()];
        for d in detections.iter().filter(|d| d.score >= self.cfg.min_score) {
            let (u, v) = d.bbox.center();
            let Some(floor) = camera.floor_point(u, v) else {
                continue;
            };
            let p = odom_from_robot.transform_point([f64::from(floor.x), f64::from(floor.y)]);
            let nearest = self
                .tracks
                .iter()
                .enumerate()
                .map(|(i, t)| (i, (t.x_m - p[0]).hypot(t.y_m - p[1])))
                .filter(|(_, dist)| *dist < self.cfg.gate_m)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match nearest {
                Some((i, _)) => {
                    let t = &mut self.tracks[i];
                    // Recent sightings weigh more: they are closer, hence more accurate.
                    t.x_m = 0.4 * t.x_m + 0.6 * p[0];
                    t.y_m = 0.4 * t.y_m + 0.6 * p[1];
                    t.hits += 1;
                    t.misses = 0.0;
                    t.last_seen_secs = stamp_secs;
                    t.class = d.class;
                    matched[i] = true;
                }
                None => {
                    let id = self.next_id;
                    self.next_id += 1;
                    self.tracks.push(LitterTrack {
                        id,
                        class: d.class,
                        x_m: p[0],
                        y_m: p[1],
                        hits: 1,
                        misses: 0.0,
                        first_seen_secs: stamp_secs,
                        last_seen_secs: stamp_secs,
                        retry_after_secs: f64::NEG_INFINITY,
                    });
                    matched.push(true);
                    out.created.push(id);
                }
            }
        }
        // Count misses for tracks that should have been seen.
        let k = camera.intrinsics;
        let robot_from_odom = odom_from_robot.inverse();
        let cfg = self.cfg;
        let mut keep = Vec::with_capacity(self.tracks.len());
        for (t, m) in self.tracks.drain(..).zip(matched) {
            let mut t = t;
            if !m {
                let r = robot_from_odom.transform_point(t.position());
                let range = r[0].hypot(r[1]);
                let px = camera.project_robot_point(glam::Vec3::new(r[0] as f32, r[1] as f32, 0.0));
                let margin_u = 0.05 * k.width_px as f32;
                let margin_v = 0.05 * k.height_px as f32;
                let in_view = px.is_some_and(|p| {
                    p.x > margin_u
                        && p.x < k.width_px as f32 - margin_u
                        && p.y > margin_v
                        && p.y < k.height_px as f32 - margin_v
                });
                // The litter's spot in the camera frame.
                let spot =
                    camera
                        .robot_from_camera
                        .inverse()
                        .transform_point3(glam::Vec3::new(r[0] as f32, r[1] as f32, 0.0));
                // Occluded (something nearer than the litter's spot in front of it): not a miss.
                let occluded = match (px, depth) {
                    (Some(p), Some(d)) => {
                        let measured = d.get(p.x as u32, p.y as u32).copied().unwrap_or(0.0);
                        measured > 0.0 && measured < spot.z - 0.15
                    }
                    _ => false,
                };
                if in_view && !occluded && range < cfg.visible_range_m {
                    t.misses += 1.0;
                }
            }
            if t.misses >= cfg.max_misses || stamp_secs - t.last_seen_secs > cfg.forget_after_secs {
                out.dropped.push(t.id);
            } else {
                keep.push(t);
            }
        }
        self.tracks = keep;
        out
    }

    /// Removes tracks whose position lies inside the robot-frame rectangle
    /// `[min, max]` (the intake); returns their ids.
    pub fn collect_under(&mut self, odom_from_robot: &Pose2, min: Vec2, max: Vec2) -> Vec<u32> {
        let robot_from_odom = odom_from_robot.inverse();
        let mut gone = Vec::new();
        self.tracks.retain(|t| {
            let r = robot_from_odom.transform_point(t.position());
            let inside = r[0] >= f64::from(min.x)
                && r[0] <= f64::from(max.x)
                && r[1] >= f64::from(min.y)
                && r[1] <= f64::from(max.y);
            if inside {
                gone.push(t.id);
            }
            !inside
        });
        gone
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CameraIntrinsics, robot_from_camera_pan_tilt};
    use crate::perception::BoundingBox;

    /// The TurtleBot2's camera at 320x240: 60 degrees across, 0.3 m up, tilted down.
    fn camera() -> CameraModel {
        CameraModel {
            intrinsics: CameraIntrinsics::from_hfov(320, 240, 60f32.to_radians()),
            robot_from_camera: robot_from_camera_pan_tilt(glam::Vec3::new(0.0, 0.0, 0.3), 0.0, -0.25),
        }
    }

    /// A detection of an item on the floor `x_m` straight ahead.
    fn detection_ahead(cam: &CameraModel, x_m: f32) -> Detection<LitterClass> {
        let c = cam
            .project_robot_point(glam::Vec3::new(x_m, 0.0, 0.0))
            .expect("in front of the camera");
        Detection {
            bbox: BoundingBox {
                x_min: c.x - 4.0,
                y_min: c.y - 3.0,
                x_max: c.x + 4.0,
                y_max: c.y + 3.0,
            },
            class: LitterClass::Paper,
            score: 0.9,
        }
    }

    /// Frames in view without a detection until the track `x_m` ahead is dropped.
    fn misses_until_dropped(cfg: TrackerConfig, x_m: f32) -> u32 {
        let cam = camera();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let mut tracker = LitterTracker::new(cfg);
        tracker.update(&[detection_ahead(&cam, x_m)], &cam, None, &pose, 0.0);
        assert_eq!(tracker.tracks().len(), 1);
        for n in 1..=100 {
            let up = tracker.update(&[], &cam, None, &pose, 0.1 * f64::from(n));
            if !up.dropped.is_empty() {
                return n;
            }
        }
        panic!("a track in plain view was never dropped");
    }

    #[test]
    fn a_track_in_plain_view_is_dropped_after_max_misses_near_or_far() {
        let cfg = TrackerConfig::default();
        assert_eq!(misses_until_dropped(cfg, 1.0), 4);
        assert_eq!(misses_until_dropped(cfg, 2.5), 4);
        let patient = TrackerConfig { max_misses: 7.0, ..cfg };
        assert_eq!(misses_until_dropped(patient, 2.5), 7);
    }

    #[test]
    fn a_hit_clears_the_misses_and_out_of_view_tracks_never_miss() {
        let cam = camera();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let mut tracker = LitterTracker::new(TrackerConfig::default());
        tracker.update(&[detection_ahead(&cam, 1.0)], &cam, None, &pose, 0.0);
        for i in 1..=3 {
            tracker.update(&[], &cam, None, &pose, f64::from(i) * 0.1);
        }
        assert_eq!(tracker.tracks()[0].misses, 3.0);
        tracker.update(&[detection_ahead(&cam, 1.0)], &cam, None, &pose, 0.4);
        assert_eq!(tracker.tracks()[0].misses, 0.0);
        assert_eq!(tracker.tracks()[0].hits, 2);
        // Behind the robot: not in view, no misses.
        let turned = Pose2::new(0.0, 0.0, std::f64::consts::PI);
        for i in 5..50 {
            let up = tracker.update(&[], &cam, None, &turned, f64::from(i) * 0.1);
            assert!(up.dropped.is_empty());
        }
        assert_eq!(tracker.tracks()[0].misses, 0.0);
    }
}
