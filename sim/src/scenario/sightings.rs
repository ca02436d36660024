//! How each litter item met the camera and the litter detector during a
//! run, so that a missed item can be put down to exploration (never in
//! view), detection (in view, never reported) or the navigator (reported,
//! never collected).
//!
//! The simulator reads the ground truth here (the render's instance boxes)
//! only to score what the navigator reported; nothing flows back into the
//! navigator.

use std::collections::HashMap;

use navigator::perception::{Detection, LitterClass};
use serde::Serialize;

use crate::physics::LitterState;
use crate::render::InstanceBox;
use crate::world::InstanceId;

/// A reported box counts as a detection of an item at this IoU with the
/// item's true box (any litter class), as in the detection metrics.
pub const DETECTION_IOU: f32 = 0.5;

/// One item's sightings, over the frames before it was collected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LitterSightings {
    /// Frames in which at least `min_pixels` of the item showed (the oracle
    /// detector's visibility rule).
    pub frames_in_view: u32,
    /// Nearest robot-centre distance at which it was in view.
    pub nearest_in_view_m: Option<f32>,
    /// Frames in which a litter box the navigator was given overlapped the
    /// item's true box at IoU >= [`DETECTION_IOU`].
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

#[cfg(test)]
mod tests {
    use super::*;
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
}
