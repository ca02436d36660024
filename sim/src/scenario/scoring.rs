//! A sweep scored against the truth, frame by frame: how each litter item
//! met the camera and the litter detector (so that a missed item is put
//! down to exploration, detection or the navigator), what ended each way
//! the navigator found blocked (something standing, a litter item, or
//! nothing: a phantom), and what the navigator did about each item.
//!
//! The simulator reads the ground truth here (the render's instance boxes,
//! the world's footprints, the true pose) only to judge what the navigator
//! reported; nothing flows back into the navigator.

use std::collections::HashMap;

use glam::Vec2;
use navigator::Pose2;
use navigator::perception::{Detection, LitterClass};
use navigator::sweep::SweepEvent;
use navigator::telemetry::StepReport;

use super::report::{
    BlockCause, BlockReport, EventRecord, LITTER_BLOCK_DISTANCE_M, LitterSightings, PHANTOM_DISTANCE_M,
    TRACK_ITEM_DISTANCE_M, TRACK_ITEM_DISTANCE_PER_M, TargetHistory,
};
use crate::physics::LitterState;
use crate::render::InstanceBox;
use crate::world::InstanceId;
use crate::world::World;
use crate::world::geom2::Footprint;

/// A reported box counts as a detection of an item at this IoU with the
/// item's true box (any litter class), as in the detection metrics.
pub const DETECTION_IOU: f32 = 0.5;

/// Keeps every item's [`LitterSightings`] over a run.
#[derive(Clone, Debug)]
pub struct SightingsTracker {
    index_of: HashMap<InstanceId, usize>,
    min_pixels: u32,
    sightings: Vec<LitterSightings>,
}

impl SightingsTracker {
    /// `litter` in the simulator's order; `min_pixels` is the visibility rule.
    pub fn new(litter: &[LitterState], min_pixels: u32) -> Self {
        Self {
            index_of: litter.iter().enumerate().map(|(i, l)| (l.instance, i)).collect(),
            min_pixels,
            sightings: vec![LitterSightings::default(); litter.len()],
        }
    }

    /// One frame: the render's true boxes, the litter boxes the navigator was
    /// given, and where the robot stood (world frame, metres).
    pub fn update(
        &mut self,
        time_secs: f64,
        robot_xy_m: (f64, f64),
        litter: &[LitterState],
        truth_boxes: &[InstanceBox],
        detections: &[Detection<LitterClass>],
    ) {
        for b in truth_boxes {
            let Some(&i) = self.index_of.get(&b.instance) else {
                continue;
            };
            let Some(item) = litter.get(i) else {
                continue;
            };
            if item.collected_at_secs.is_some() {
                continue;
            }
            let dist_m = (f64::from(item.x_m) - robot_xy_m.0).hypot(f64::from(item.y_m) - robot_xy_m.1) as f32;
            let s = &mut self.sightings[i];
            let truth = b.to_bbox();
            let best = detections
                .iter()
                .filter(|d| d.bbox.iou(&truth) >= DETECTION_IOU)
                .map(|d| d.score)
                .max_by(f32::total_cmp);
            if b.pixel_count >= self.min_pixels || best.is_some() {
                s.frames_in_view += 1;
                s.nearest_in_view_m = Some(s.nearest_in_view_m.map_or(dist_m, |d| d.min(dist_m)));
            }
            if let Some(score) = best {
                s.frames_detected += 1;
                s.first_detected_secs.get_or_insert(time_secs);
                s.nearest_detected_m = Some(s.nearest_detected_m.map_or(dist_m, |d| d.min(dist_m)));
                s.best_score = Some(s.best_score.map_or(score, |b| b.max(score)));
            }
        }
    }

    /// The sightings, in the simulator's litter order.
    pub fn into_sightings(self) -> Vec<LitterSightings> {
        self.sightings
    }
}

/// How near a litter track's position must an item lie for the track to be
/// that item's, for a track `range_m` from the robot: a box a few pixels
/// tall, far away, places its item on the floor a metre off.
fn track_item_tolerance_m(range_m: f32) -> f32 {
    TRACK_ITEM_DISTANCE_M + TRACK_ITEM_DISTANCE_PER_M * range_m
}

/// The track an event names.
fn event_track(e: &SweepEvent) -> Option<u32> {
    match e {
        SweepEvent::LitterSeen { track, .. }
        | SweepEvent::TargetChosen { track }
        | SweepEvent::LitterCollected { track }
        | SweepEvent::TargetLost { track }
        | SweepEvent::TargetUnreachable { track } => Some(*track),
        SweepEvent::PathBlocked { track, .. } => *track,
    }
}

impl TargetHistory {
    fn add(&mut self, e: &SweepEvent, cause: Option<BlockCause>) {
        match e {
            SweepEvent::LitterSeen { .. } => self.tracks += 1,
            SweepEvent::TargetChosen { .. } => self.chosen += 1,
            SweepEvent::TargetLost { .. } => self.lost += 1,
            SweepEvent::TargetUnreachable { .. } => self.unreachable += 1,
            SweepEvent::PathBlocked { .. } => {
                self.blocked += 1;
                self.last_blocked_by = cause;
            }
            SweepEvent::LitterCollected { .. } => {}
        }
    }
}

/// Counts `path_blocked` events as they come, remembering per target what
/// ended its last block.
#[derive(Debug, Default)]
struct BlockTally {
    report: BlockReport,
    last_block: HashMap<u32, Option<BlockCause>>,
}

impl BlockTally {
    fn add(&mut self, e: &SweepEvent, cause: Option<BlockCause>) {
        match e {
            SweepEvent::PathBlocked {
                track, obstacle_source, ..
            } => {
                self.report.path_blocked += 1;
                self.report.by_litter += usize::from(cause == Some(BlockCause::Litter));
                self.report.by_phantom += usize::from(cause == Some(BlockCause::Phantom));
                if cause == Some(BlockCause::Phantom)
                    && let Some(source) = obstacle_source
                {
                    *self.report.phantom_sources.entry(*source).or_insert(0) += 1;
                }
                if let Some(t) = track {
                    self.last_block.insert(*t, cause);
                }
            }
            SweepEvent::TargetUnreachable { track } => {
                self.report.targets_unreachable += 1;
                let last = self.last_block.get(track).copied().flatten();
                self.report.unreachable_after_litter += usize::from(last == Some(BlockCause::Litter));
                self.report.unreachable_after_phantom += usize::from(last == Some(BlockCause::Phantom));
            }
            _ => {}
        }
    }
}

/// Scores one run against the truth, frame by frame (see the module).
#[derive(Debug)]
pub struct SweepScoring {
    sightings: SightingsTracker,
    /// Walls, obstacles and floor fixtures: what stands.
    blockers: Vec<Footprint>,
    blocks: BlockTally,
    /// Each track's item, as last placed.
    track_item: HashMap<u32, InstanceId>,
    litter_index: HashMap<InstanceId, usize>,
    targeted: Vec<TargetHistory>,
}

impl SweepScoring {
    /// `litter` in the simulator's order; `min_pixels` is the visibility rule.
    pub fn new(world: &World, litter: &[LitterState], min_pixels: u32) -> Self {
        Self {
            sightings: SightingsTracker::new(litter, min_pixels),
            blockers: world.blocking_footprints(),
            blocks: BlockTally::default(),
            track_item: HashMap::new(),
            litter_index: litter.iter().enumerate().map(|(k, l)| (l.instance, k)).collect(),
            targeted: vec![TargetHistory::default(); litter.len()],
        }
    }

    /// One frame, after the navigator's step: the true pose
    /// (`world_from_robot`), the navigator's odometry, the litter, the
    /// render's true boxes and what the step reported (its detections,
    /// litter tracks and sweep events).
    /// Returns the step's sweep events for the report, each scored.
    #[allow(clippy::too_many_arguments)]
    pub fn frame(
        &mut self,
        time_secs: f64,
        world_from_robot: &Pose2,
        odom_from_robot: &Pose2,
        litter: &[LitterState],
        truth_boxes: &[InstanceBox],
        step: &StepReport,
    ) -> Vec<EventRecord> {
        self.sightings.update(
            time_secs,
            (world_from_robot.x_m, world_from_robot.y_m),
            litter,
            truth_boxes,
            &step.litter,
        );
        // Each track's item: the nearest within reach of where the navigator
        // believes the track lies, relative to the true robot.
        for tr in &step.tracks {
            let in_robot = odom_from_robot.inverse_transform_point(tr.position_odom);
            let range_m = in_robot[0].hypot(in_robot[1]) as f32;
            let q = world_from_robot.transform_point(in_robot);
            let q = Vec2::new(q[0] as f32, q[1] as f32);
            let nearest = litter
                .iter()
                .map(|l| (l.instance, Vec2::new(l.x_m, l.y_m).distance(q)))
                .filter(|(_, d)| *d <= track_item_tolerance_m(range_m))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match nearest {
                Some((i, _)) => self.track_item.insert(tr.id, i),
                None => self.track_item.remove(&tr.id),
            };
        }
        let mut records = Vec::with_capacity(step.sweep_events.len());
        for e in &step.sweep_events {
            let mut record = EventRecord {
                time_secs,
                event: serde_json::to_value(e).unwrap_or_default(),
                obstacle_truth_distance_m: None,
                obstacle_world: None,
                blocked_by: None,
                item: event_track(e).and_then(|t| self.track_item.get(&t).copied()),
            };
            if let SweepEvent::PathBlocked {
                obstacle_odom: Some(p), ..
            } = e
            {
                let q = world_from_robot.transform_point(odom_from_robot.inverse_transform_point(*p));
                record.obstacle_world = Some(q);
                let q = Vec2::new(q[0] as f32, q[1] as f32);
                let d = self
                    .blockers
                    .iter()
                    .map(|b| b.signed_distance(q))
                    .fold(f32::INFINITY, f32::min);
                let near_litter = litter
                    .iter()
                    .filter(|l| l.collected_at_secs.is_none())
                    .any(|l| Vec2::new(l.x_m, l.y_m).distance(q) <= LITTER_BLOCK_DISTANCE_M);
                record.obstacle_truth_distance_m = Some(f64::from(d));
                record.blocked_by = Some(if d <= PHANTOM_DISTANCE_M {
                    BlockCause::Standing
                } else if near_litter {
                    BlockCause::Litter
                } else {
                    BlockCause::Phantom
                });
            }
            self.blocks.add(e, record.blocked_by);
            if let Some(h) = record
                .item
                .and_then(|i| self.litter_index.get(&i))
                .and_then(|&k| self.targeted.get_mut(k))
            {
                h.add(e, record.blocked_by);
            }
            records.push(record);
        }
        records
    }

    /// The items' sightings and target histories, in the simulator's litter
    /// order, and the blocked ways.
    pub fn finish(self) -> (Vec<LitterSightings>, Vec<TargetHistory>, BlockReport) {
        (self.sightings.into_sightings(), self.targeted, self.blocks.report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::report::{MissReason, MissedLitter};
    use navigator::perception::BoundingBox;

    fn item(instance: InstanceId, x_m: f32) -> LitterState {
        LitterState {
            instance,
            class: LitterClass::Paper,
            x_m,
            y_m: 0.0,
            collected_at_secs: None,
        }
    }

    fn truth(instance: InstanceId, x0: u32, pixels: u32) -> InstanceBox {
        InstanceBox {
            instance,
            class: crate::world::SemanticClass::Paper,
            x_min: x0,
            y_min: 100,
            x_max: x0 + 9,
            y_max: 109,
            pixel_count: pixels,
            truncated: false,
        }
    }

    fn det(x0: f32, score: f32) -> Detection<LitterClass> {
        Detection {
            bbox: BoundingBox {
                x_min: x0,
                y_min: 100.0,
                x_max: x0 + 10.0,
                y_max: 110.0,
            },
            class: LitterClass::Rubbish,
            score,
        }
    }

    #[test]
    fn items_are_put_down_to_view_detection_or_collection() {
        let mut litter = vec![item(7, 1.0), item(8, 2.0), item(9, 3.0), item(10, 4.0)];
        let mut t = SightingsTracker::new(&litter, 6);
        // Item 7 is in view and boxed (any class counts); item 8 is in view
        // and boxed somewhere else; item 9 shows fewer pixels than the rule;
        // 10 never shows; instance 99 is not litter.
        let boxes = [
            truth(7, 10, 50),
            truth(8, 100, 50),
            truth(9, 200, 3),
            truth(99, 300, 50),
        ];
        let dets = [det(10.0, 0.6), det(130.0, 0.9)];
        t.update(1.0, (0.0, 0.0), &litter, &boxes, &dets);
        t.update(2.0, (0.5, 0.0), &litter, &boxes, &[det(10.0, 0.4)]);
        // Once collected, an item's frames no longer count.
        litter[0].collected_at_secs = Some(2.5);
        t.update(3.0, (0.9, 0.0), &litter, &boxes, &dets);
        let s = t.into_sightings();
        assert_eq!(s[0].frames_in_view, 2);
        assert_eq!(s[0].frames_detected, 2);
        assert_eq!(s[0].first_detected_secs, Some(1.0));
        assert_eq!(s[0].nearest_detected_m, Some(0.5));
        assert_eq!(s[0].best_score, Some(0.6));
        assert_eq!(s[0].miss_reason(), MissReason::NotCollected);
        assert_eq!(s[1].frames_in_view, 3);
        assert_eq!(s[1].frames_detected, 0);
        assert_eq!(s[1].nearest_in_view_m, Some(2.0 - 0.9));
        assert_eq!(s[1].miss_reason(), MissReason::NeverDetected);
        assert_eq!(s[2].frames_in_view, 0);
        assert_eq!(s[2].miss_reason(), MissReason::NeverInView);
        assert_eq!(s[3], LitterSightings::default());
        let mut m = MissedLitter::default();
        for x in &s[1..] {
            m.add(x.miss_reason());
        }
        assert_eq!(
            (m.never_in_view, m.never_detected, m.not_collected, m.total()),
            (2, 1, 0, 3)
        );
    }

    #[test]
    fn a_box_below_the_pixel_rule_that_is_detected_is_in_view() {
        let litter = vec![item(7, 1.0)];
        let mut t = SightingsTracker::new(&litter, 60);
        t.update(0.0, (0.0, 0.0), &litter, &[truth(7, 10, 20)], &[det(10.0, 0.5)]);
        let s = t.into_sightings();
        assert_eq!((s[0].frames_in_view, s[0].frames_detected), (1, 1));
    }

    fn blocked(track: Option<u32>) -> SweepEvent {
        SweepEvent::PathBlocked {
            track,
            free_m: 0.1,
            needed_m: 0.5,
            obstacle_odom: Some([1.0, 0.0]),
            obstacle_source: Some(navigator::freespace::ObstacleSource::FloorEdge),
        }
    }

    #[test]
    fn a_target_given_up_counts_against_its_last_block() {
        use BlockCause::{Litter, Phantom, Standing};
        let mut t = BlockTally::default();
        // Target 1: blocked by a phantom, then by something standing, then
        // given up.
        t.add(&blocked(Some(1)), Some(Phantom));
        t.add(&blocked(Some(1)), Some(Standing));
        t.add(&SweepEvent::TargetUnreachable { track: 1 }, None);
        // Target 2: blocked by a phantom, then with no obstacle point, and
        // given up. A block while exploring (no target) counts as a block
        // only. Target 3's last block was a phantom, target 4's a litter item.
        t.add(&blocked(Some(2)), Some(Phantom));
        t.add(&blocked(None), Some(Phantom));
        t.add(&blocked(Some(2)), None);
        t.add(&SweepEvent::TargetUnreachable { track: 2 }, None);
        t.add(&blocked(Some(3)), Some(Phantom));
        t.add(&SweepEvent::TargetUnreachable { track: 3 }, None);
        t.add(&blocked(Some(4)), Some(Litter));
        t.add(&SweepEvent::TargetUnreachable { track: 4 }, None);
        // Target 5 was never blocked.
        t.add(&SweepEvent::TargetUnreachable { track: 5 }, None);
        t.add(&SweepEvent::TargetLost { track: 6 }, None);
        assert_eq!(
            t.report,
            BlockReport {
                path_blocked: 7,
                by_litter: 1,
                by_phantom: 4,
                phantom_sources: [(navigator::freespace::ObstacleSource::FloorEdge, 4)].into(),
                targets_unreachable: 5,
                unreachable_after_litter: 1,
                unreachable_after_phantom: 1,
            }
        );
    }
}
