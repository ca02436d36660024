//! Object-detection metrics: Pascal VOC AP, COCO AP and precision / recall /
//! F1 at a score threshold, for any class vocabulary (the sweeping paper's 3
//! litter classes, the wall-following paper's 8 wall-object classes).
//!
//! Classes are `usize` indices into a list of class names; ground truth and
//! detections come per image ([`EvalImage`]). Boxes are
//! [`BoundingBox`]es in continuous pixel coordinates (`min` inclusive, `max`
//! exclusive).
//!
//! **IoU convention.** Every IoU here is the continuous one, without the
//! Pascal devkit's "+1": `|A ∩ B| / |A ∪ B|` with `|A| = (x_max - x_min) *
//! (y_max - y_min)`. The devkit works on inclusive integer pixel indices
//! `x1..=x2` and adds 1 to get widths; a continuous box `[x_min, x_max)`
//! covers the indices `x_min..=x_max - 1`, so feeding the devkit
//! `(x_min, y_min, x_max - 1, y_max - 1)` makes its "+1" IoU equal to ours.
//! `tools/metrics_reference.py` does exactly that. pycocotools uses `[x, y,
//! w, h]` without "+1", which is our IoU as it is.
//!
//! **Pascal VOC** (py-faster-rcnn `voc_eval.py`, the devkit's `VOCevaldet`),
//! per class, over the whole set:
//! 1. all detections of the class, sorted by descending score (ties: image
//!    order, then input order; the reference's NumPy sort is not stable, so
//!    tied scores have no single reference answer);
//! 2. each detection takes the ground truth of its image with the largest
//!    IoU (first one on ties); it is a true positive when that IoU is
//!    **greater than** the threshold (0.5) and that ground truth is not
//!    taken yet, otherwise a false positive (duplicates are false positives,
//!    even when another free ground truth overlaps enough);
//! 3. `recall_i = TP_i / n_gt`, `precision_i = TP_i / (TP_i + FP_i)` after
//!    the `i`-th detection;
//! 4. **all-point AP** (VOC2010+): the area under the monotone envelope
//!    `p̂(r) = max_{r' >= r} p(r')`, summed over the recall steps;
//!    **11-point AP** (VOC2007): `(1/11) * sum_{t = 0, 0.1, .., 1} max {p_i : r_i >= t}`
//!    (0 where no recall reaches `t`).
//!
//! mAP is the mean over the classes with at least one ground-truth box.
//!
//! **COCO** (pycocotools `COCOeval`, `iouType = "bbox"`, area range "all",
//! no crowd boxes):
//! 1. per image and class, detections sorted by descending score (stable),
//!    the first `maxDets` (100) kept;
//! 2. for every IoU threshold `t` in `.50:.05:.95`, each detection in that
//!    order takes the **unmatched** ground truth with the largest IoU `>= t`
//!    (the last one on ties, as the reference's loop does);
//! 3. the kept detections of all images are merged and sorted by descending
//!    score (stable: image order, then the per-image order); with cumulative
//!    `TP`, `FP` and `n_gt`: `r_i = TP_i / n_gt`, `p_i = TP_i / (TP_i + FP_i + eps)`;
//! 4. the precision is made monotone (`p_{i-1} = max(p_{i-1}, p_i)`) and
//!    sampled at the 101 recall points `0:.01:1`: for recall point `r`, the
//!    first `i` with `r_i >= r` (`searchsorted` "left"), precision 0 when
//!    there is none;
//! 5. AP = the mean of those samples over the 10 thresholds, the 101 recall
//!    points and the classes with ground truth; AP50 / AP75 use the one
//!    threshold; AR@100 is the mean over thresholds and classes of the final
//!    recall.
//!
//! **Precision / recall / F1 at a score threshold** (the wall-following
//! paper's mean precision, recall and F1): the detections with `score >=
//! score_threshold`, matched with the VOC rule above at the VOC IoU
//! threshold (so they are a point of the VOC precision-recall curve).
//! `precision = TP / (TP + FP)`, `recall = TP / n_gt`, `F1 = 2PR / (P + R)`.
//! A class with ground truth but no detection above the threshold has
//! precision 0 (scikit-learn's `zero_division = 0`); F1 is 0 when `P + R =
//! 0`. Macro means are over the classes with ground truth (like mAP);
//! micro values pool the counts of all classes.

use navigator::perception::{BoundingBox, Detection};
use serde::{Deserialize, Serialize};

/// A ground-truth box and its class index.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthBox {
    pub bbox: BoundingBox,
    pub class: usize,
}

/// Ground truth and detections of one image. Detections are
/// [`Detection<usize>`]: box, class index, score.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalImage {
    #[serde(default)]
    pub ground_truth: Vec<GroundTruthBox>,
    #[serde(default)]
    pub detections: Vec<Detection<usize>>,
}

/// Turns typed detections (e.g. `Detection<LitterClass>`) into class indices.
pub fn index_detections<C: Copy>(detections: &[Detection<C>], index: impl Fn(C) -> usize) -> Vec<Detection<usize>> {
    detections
        .iter()
        .map(|d| Detection {
            bbox: d.bbox,
            class: index(d.class),
            score: d.score,
        })
        .collect()
}

/// Why a set of detections could not be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectionError {
    #[error("no class names given")]
    NoClasses,
    #[error("image {image}: {what} {index} has class {class}, but there are only {classes} classes")]
    ClassOutOfRange {
        image: usize,
        what: &'static str,
        index: usize,
        class: usize,
        classes: usize,
    },
    #[error("image {image}: {what} {index} has a non-finite or inverted box {bbox:?}")]
    InvalidBox {
        image: usize,
        what: &'static str,
        index: usize,
        bbox: BoundingBox,
    },
    #[error("image {image}: detection {index} has a non-finite score")]
    InvalidScore { image: usize, index: usize },
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
}

/// IoU of two boxes in continuous coordinates (no "+1"), in `f64`; 0 for
/// disjoint boxes and for an empty union.
pub fn iou(a: &BoundingBox, b: &BoundingBox) -> f64 {
    let (ax0, ay0, ax1, ay1) = (
        f64::from(a.x_min),
        f64::from(a.y_min),
        f64::from(a.x_max),
        f64::from(a.y_max),
    );
    let (bx0, by0, bx1, by1) = (
        f64::from(b.x_min),
        f64::from(b.y_min),
        f64::from(b.x_max),
        f64::from(b.y_max),
    );
    let iw = ax1.min(bx1) - ax0.max(bx0);
    let ih = ay1.min(by1) - ay0.max(by0);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let inter = iw * ih;
    let union = (ax1 - ax0) * (ay1 - ay0) + (bx1 - bx0) * (by1 - by0) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

fn valid_box(b: &BoundingBox) -> bool {
    [b.x_min, b.y_min, b.x_max, b.y_max].iter().all(|v| v.is_finite()) && b.x_min <= b.x_max && b.y_min <= b.y_max
}

/// Checks class indices, boxes and scores of every image.
pub fn validate(images: &[EvalImage], classes: usize) -> Result<(), DetectionError> {
    for (image, im) in images.iter().enumerate() {
        for (index, g) in im.ground_truth.iter().enumerate() {
            if g.class >= classes {
                return Err(DetectionError::ClassOutOfRange {
                    image,
                    what: "ground truth",
                    index,
                    class: g.class,
                    classes,
                });
            }
            if !valid_box(&g.bbox) {
                return Err(DetectionError::InvalidBox {
                    image,
                    what: "ground truth",
                    index,
                    bbox: g.bbox,
                });
            }
        }
        for (index, d) in im.detections.iter().enumerate() {
            if d.class >= classes {
                return Err(DetectionError::ClassOutOfRange {
                    image,
                    what: "detection",
                    index,
                    class: d.class,
                    classes,
                });
            }
            if !valid_box(&d.bbox) {
                return Err(DetectionError::InvalidBox {
                    image,
                    what: "detection",
                    index,
                    bbox: d.bbox,
                });
            }
            if !d.score.is_finite() {
                return Err(DetectionError::InvalidScore { image, index });
            }
        }
    }
    Ok(())
}

/// The Pascal VOC precision-recall curve of one class: one entry per
/// detection, in descending score order.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PrCurve {
    /// Ground-truth boxes of the class.
    pub gt_count: usize,
    pub scores: Vec<f32>,
    /// Whether each detection is a true positive.
    pub true_positive: Vec<bool>,
    /// `TP_i / n_gt` (empty when `gt_count == 0`).
    pub recall: Vec<f64>,
    /// `TP_i / max(TP_i + FP_i, eps)`.
    pub precision: Vec<f64>,
}

/// Detections of `class`, as `(image, index in image)`, sorted by descending
/// score, stably.
fn sorted_detections(images: &[EvalImage], class: usize) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = images
        .iter()
        .enumerate()
        .flat_map(|(i, im)| {
            im.detections
                .iter()
                .enumerate()
                .filter(move |(_, d)| d.class == class)
                .map(move |(j, _)| (i, j))
        })
        .collect();
    out.sort_by(|&(ia, ja), &(ib, jb)| {
        images[ib].detections[jb]
            .score
            .total_cmp(&images[ia].detections[ja].score)
    });
    out
}

/// The VOC matching of one class at `iou_threshold` (a match needs IoU
/// `> iou_threshold`), see the module docs.
pub fn voc_pr_curve(images: &[EvalImage], class: usize, iou_threshold: f64) -> PrCurve {
    let gt_count = images
        .iter()
        .map(|im| im.ground_truth.iter().filter(|g| g.class == class).count())
        .sum::<usize>();
    // Ground truth of the class per image, with a "taken" flag.
    let mut gts: Vec<Vec<(BoundingBox, bool)>> = images
        .iter()
        .map(|im| {
            im.ground_truth
                .iter()
                .filter(|g| g.class == class)
                .map(|g| (g.bbox, false))
                .collect()
        })
        .collect();
    let order = sorted_detections(images, class);
    let mut curve = PrCurve {
        gt_count,
        ..PrCurve::default()
    };
    let (mut tp, mut fp) = (0u64, 0u64);
    for (i, j) in order {
        let d = &images[i].detections[j];
        let mut best: Option<(usize, f64)> = None;
        for (k, (g, _)) in gts[i].iter().enumerate() {
            let o = iou(&d.bbox, g);
            // np.argmax: the first maximum.
            if best.is_none_or(|(_, b)| o > b) {
                best = Some((k, o));
            }
        }
        let hit = match best {
            Some((k, o)) if o > iou_threshold => match gts[i].get_mut(k) {
                Some(slot) if !slot.1 => {
                    slot.1 = true;
                    true
                }
                _ => false,
            },
            _ => false,
        };
        if hit {
            tp += 1;
        } else {
            fp += 1;
        }
        curve.scores.push(d.score);
        curve.true_positive.push(hit);
        if gt_count > 0 {
            curve.recall.push(tp as f64 / gt_count as f64);
        }
        curve.precision.push(tp as f64 / ((tp + fp) as f64).max(f64::EPSILON));
    }
    curve
}

/// AP from a precision-recall curve, exactly as py-faster-rcnn's
/// `voc_ap(rec, prec, use_07_metric)`: the VOC2007 11-point mean when
/// `use_07_metric`, otherwise the area under the monotone precision envelope.
/// An empty curve gives 0. The slices must have the same length (extra
/// entries of the longer one are ignored).
pub fn voc_ap(recall: &[f64], precision: &[f64], use_07_metric: bool) -> f64 {
    let n = recall.len().min(precision.len());
    let (recall, precision) = (&recall[..n], &precision[..n]);
    if use_07_metric {
        let mut ap = 0.0;
        for k in 0..=10 {
            let t = f64::from(k) * 0.1;
            let p = recall
                .iter()
                .zip(precision)
                .filter(|(r, _)| **r >= t)
                .map(|(_, p)| *p)
                .fold(None, |m: Option<f64>, p| Some(m.map_or(p, |m| m.max(p))))
                .unwrap_or(0.0);
            ap += p / 11.0;
        }
        ap
    } else {
        let mut mrec = Vec::with_capacity(n + 2);
        mrec.push(0.0);
        mrec.extend_from_slice(recall);
        mrec.push(1.0);
        let mut mpre = Vec::with_capacity(n + 2);
        mpre.push(0.0);
        mpre.extend_from_slice(precision);
        mpre.push(0.0);
        for i in (1..mpre.len()).rev() {
            mpre[i - 1] = mpre[i - 1].max(mpre[i]);
        }
        (0..mrec.len() - 1)
            .filter(|&i| mrec[i + 1] != mrec[i])
            .map(|i| (mrec[i + 1] - mrec[i]) * mpre[i + 1])
            .sum()
    }
}

/// `numpy.linspace(start, stop, num)` value by value: `i * step + start` with
/// `step = (stop - start) / (num - 1)`, the last one `stop` exactly, so the
/// thresholds compare equal to pycocotools' own.
fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    if num == 0 {
        return Vec::new();
    }
    if num == 1 {
        return vec![start];
    }
    let step = (stop - start) / (num - 1) as f64;
    let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    v[num - 1] = stop;
    v
}

/// COCO evaluation parameters (bbox, area range "all").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoParams {
    /// Default `.50:.05:.95` (10 values, as `numpy.linspace` makes them).
    pub iou_thresholds: Vec<f64>,
    /// Default `0:.01:1` (101 values).
    pub recall_thresholds: Vec<f64>,
    /// Detections kept per image and class, by score (default 100).
    pub max_dets: usize,
}

impl Default for CocoParams {
    fn default() -> Self {
        Self {
            iou_thresholds: linspace(0.5, 0.95, 10),
            recall_thresholds: linspace(0.0, 1.0, 101),
            max_dets: 100,
        }
    }
}

/// COCO results of one class.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CocoClassEval {
    pub gt_count: usize,
    /// `precision[t][r]`: interpolated precision at IoU threshold `t` and recall point `r`.
    pub precision: Vec<Vec<f64>>,
    /// Final recall at each IoU threshold (0 without detections).
    pub recall: Vec<f64>,
}

impl CocoClassEval {
    /// Mean precision over all thresholds and recall points (the class's AP).
    pub fn ap(&self) -> f64 {
        let n = self.precision.iter().map(Vec::len).sum::<usize>();
        if n == 0 {
            return 0.0;
        }
        self.precision.iter().flatten().sum::<f64>() / n as f64
    }

    /// Mean precision over the recall points at threshold index `t`.
    pub fn ap_at(&self, t: usize) -> Option<f64> {
        let row = self.precision.get(t)?;
        if row.is_empty() {
            return None;
        }
        Some(row.iter().sum::<f64>() / row.len() as f64)
    }

    /// Mean final recall over the thresholds (AR at `max_dets`).
    pub fn ar(&self) -> f64 {
        if self.recall.is_empty() {
            return 0.0;
        }
        self.recall.iter().sum::<f64>() / self.recall.len() as f64
    }
}

/// pycocotools' evaluation of one class (see the module docs); `None` when
/// the class has no ground truth (the reference's `-1`).
pub fn coco_class_eval(images: &[EvalImage], class: usize, params: &CocoParams) -> Option<CocoClassEval> {
    let nt = params.iou_thresholds.len();
    let mut gt_count = 0usize;
    // Kept detections of all images, in concatenation order: score and, per
    // threshold, whether it matched.
    let mut scores: Vec<f32> = Vec::new();
    let mut matched: Vec<Vec<bool>> = vec![Vec::new(); nt];
    for im in images {
        let gts: Vec<&BoundingBox> = im
            .ground_truth
            .iter()
            .filter(|g| g.class == class)
            .map(|g| &g.bbox)
            .collect();
        let mut dts: Vec<&Detection<usize>> = im.detections.iter().filter(|d| d.class == class).collect();
        if gts.is_empty() && dts.is_empty() {
            continue;
        }
        gt_count += gts.len();
        dts.sort_by(|a, b| b.score.total_cmp(&a.score));
        dts.truncate(params.max_dets);
        let ious: Vec<Vec<f64>> = dts
            .iter()
            .map(|d| gts.iter().map(|g| iou(&d.bbox, g)).collect())
            .collect();
        for (t, &thr) in params.iou_thresholds.iter().enumerate() {
            let mut taken = vec![false; gts.len()];
            for row in &ious {
                let mut best = thr.min(1.0 - 1e-10);
                let mut m = None;
                for (g, &o) in row.iter().enumerate() {
                    if taken[g] || o < best {
                        continue;
                    }
                    best = o;
                    m = Some(g);
                }
                if let Some(g) = m {
                    taken[g] = true;
                }
                matched[t].push(m.is_some());
            }
        }
        scores.extend(dts.iter().map(|d| d.score));
    }
    if gt_count == 0 {
        return None;
    }
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let n_gt = gt_count as f64;
    let mut precision = Vec::with_capacity(nt);
    let mut recall = Vec::with_capacity(nt);
    for m in &matched {
        let (mut tp, mut fp) = (0.0f64, 0.0f64);
        let mut rc = Vec::with_capacity(order.len());
        let mut pr = Vec::with_capacity(order.len());
        for &i in &order {
            if m[i] {
                tp += 1.0;
            } else {
                fp += 1.0;
            }
            rc.push(tp / n_gt);
            pr.push(tp / (fp + tp + f64::EPSILON));
        }
        recall.push(rc.last().copied().unwrap_or(0.0));
        for i in (1..pr.len()).rev() {
            if pr[i] > pr[i - 1] {
                pr[i - 1] = pr[i];
            }
        }
        let q: Vec<f64> = params
            .recall_thresholds
            .iter()
            .map(|&r| pr.get(rc.partition_point(|&x| x < r)).copied().unwrap_or(0.0))
            .collect();
        precision.push(q);
    }
    Some(CocoClassEval {
        gt_count,
        precision,
        recall,
    })
}

/// What [`evaluate_detections`] computes besides the fixed definitions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectionEvalConfig {
    /// VOC match threshold (a match needs IoU strictly above it); also used
    /// for precision / recall / F1. Default 0.5.
    pub voc_iou_threshold: f64,
    /// Detections below this score are left out of precision / recall / F1
    /// (not of AP). Default 0.5.
    pub score_threshold: f32,
    pub coco: CocoParams,
}

impl Default for DetectionEvalConfig {
    fn default() -> Self {
        Self {
            voc_iou_threshold: 0.5,
            score_threshold: 0.5,
            coco: CocoParams::default(),
        }
    }
}

/// One class of a [`DetectionReport`]. `None` marks a value the definition
/// leaves undefined (no ground truth, or neither ground truth nor detections).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassDetectionMetrics {
    pub class: usize,
    pub name: String,
    pub gt_count: usize,
    pub det_count: usize,
    /// VOC2007 11-point AP at the VOC IoU threshold.
    pub ap_voc07: Option<f64>,
    /// VOC2010+ all-point AP at the VOC IoU threshold.
    pub ap_voc: Option<f64>,
    /// COCO AP@[.5:.95], AP@.5, AP@.75 and AR at `max_dets`.
    pub coco_ap: Option<f64>,
    pub coco_ap50: Option<f64>,
    pub coco_ap75: Option<f64>,
    pub coco_ar: Option<f64>,
    /// Counts at the score threshold.
    pub true_positives: usize,
    pub false_positives: usize,
    pub false_negatives: usize,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub f1: Option<f64>,
}

/// Detection metrics of a whole evaluation set.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectionReport {
    pub images: usize,
    pub voc_iou_threshold: f64,
    pub score_threshold: f32,
    pub coco_max_dets: usize,
    pub classes: Vec<ClassDetectionMetrics>,
    /// Classes with at least one ground-truth box: the ones the means use.
    pub classes_with_gt: usize,
    pub map_voc07: Option<f64>,
    pub map_voc: Option<f64>,
    pub coco_ap: Option<f64>,
    pub coco_ap50: Option<f64>,
    pub coco_ap75: Option<f64>,
    pub coco_ar: Option<f64>,
    /// Macro means over the classes with ground truth.
    pub mean_precision: Option<f64>,
    pub mean_recall: Option<f64>,
    pub mean_f1: Option<f64>,
    /// Pooled over all classes.
    pub micro_precision: Option<f64>,
    pub micro_recall: Option<f64>,
    pub micro_f1: Option<f64>,
}

fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.flatten() {
        sum += v;
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}

fn f1(precision: Option<f64>, recall: Option<f64>) -> Option<f64> {
    let (p, r) = (precision?, recall?);
    Some(if p + r > 0.0 { 2.0 * p * r / (p + r) } else { 0.0 })
}

/// Precision, recall and F1 from counts (see the module docs for the
/// undefined cases).
fn prf(tp: usize, fp: usize, gt: usize) -> (Option<f64>, Option<f64>, Option<f64>) {
    let precision = if tp + fp > 0 {
        Some(tp as f64 / (tp + fp) as f64)
    } else if gt > 0 {
        Some(0.0)
    } else {
        None
    };
    let recall = (gt > 0).then(|| tp as f64 / gt as f64);
    (precision, recall, f1(precision, recall))
}

/// Every metric of the module for `images`, with `class_names[i]` the name
/// of class index `i`.
pub fn evaluate_detections(
    images: &[EvalImage],
    class_names: &[&str],
    config: &DetectionEvalConfig,
) -> Result<DetectionReport, DetectionError> {
    if class_names.is_empty() {
        return Err(DetectionError::NoClasses);
    }
    if !(config.voc_iou_threshold.is_finite() && (0.0..1.0).contains(&config.voc_iou_threshold)) {
        return Err(DetectionError::InvalidConfig(format!(
            "voc_iou_threshold must lie in [0, 1), got {}",
            config.voc_iou_threshold
        )));
    }
    if !config.score_threshold.is_finite() {
        return Err(DetectionError::InvalidConfig("score_threshold must be finite".into()));
    }
    let coco = &config.coco;
    if coco.max_dets == 0
        || coco.iou_thresholds.is_empty()
        || coco.recall_thresholds.is_empty()
        || coco
            .iou_thresholds
            .iter()
            .chain(&coco.recall_thresholds)
            .any(|t| !(0.0..=1.0).contains(t))
    {
        return Err(DetectionError::InvalidConfig(
            "COCO parameters need max_dets > 0 and non-empty thresholds in [0, 1]".into(),
        ));
    }
    validate(images, class_names.len())?;
    let t50 = coco.iou_thresholds.iter().position(|&t| t == 0.5);
    let t75 = coco.iou_thresholds.iter().position(|&t| t == 0.75);

    let mut rows = Vec::with_capacity(class_names.len());
    for (class, name) in class_names.iter().enumerate() {
        let curve = voc_pr_curve(images, class, config.voc_iou_threshold);
        let has_gt = curve.gt_count > 0;
        let ap_voc07 = has_gt.then(|| voc_ap(&curve.recall, &curve.precision, true));
        let ap_voc = has_gt.then(|| voc_ap(&curve.recall, &curve.precision, false));
        let ce = coco_class_eval(images, class, coco);
        let kept = curve.scores.iter().filter(|s| **s >= config.score_threshold).count();
        let tp = curve
            .scores
            .iter()
            .zip(&curve.true_positive)
            .filter(|(s, hit)| **s >= config.score_threshold && **hit)
            .count();
        let fp = kept - tp;
        let (precision, recall, f1) = prf(tp, fp, curve.gt_count);
        rows.push(ClassDetectionMetrics {
            class,
            name: (*name).to_owned(),
            gt_count: curve.gt_count,
            det_count: curve.scores.len(),
            ap_voc07,
            ap_voc,
            coco_ap: ce.as_ref().map(CocoClassEval::ap),
            coco_ap50: ce.as_ref().and_then(|c| c.ap_at(t50?)),
            coco_ap75: ce.as_ref().and_then(|c| c.ap_at(t75?)),
            coco_ar: ce.as_ref().map(CocoClassEval::ar),
            true_positives: tp,
            false_positives: fp,
            false_negatives: curve.gt_count - tp,
            precision,
            recall,
            f1,
        });
    }
    let (tp, fp, gt) = rows.iter().fold((0, 0, 0), |(a, b, c), r| {
        (a + r.true_positives, b + r.false_positives, c + r.gt_count)
    });
    let (micro_precision, micro_recall, micro_f1) = prf(tp, fp, gt);
    let with_gt = || rows.iter().filter(|r| r.gt_count > 0);
    Ok(DetectionReport {
        images: images.len(),
        voc_iou_threshold: config.voc_iou_threshold,
        score_threshold: config.score_threshold,
        coco_max_dets: coco.max_dets,
        classes_with_gt: with_gt().count(),
        map_voc07: mean(with_gt().map(|r| r.ap_voc07)),
        map_voc: mean(with_gt().map(|r| r.ap_voc)),
        coco_ap: mean(with_gt().map(|r| r.coco_ap)),
        coco_ap50: mean(with_gt().map(|r| r.coco_ap50)),
        coco_ap75: mean(with_gt().map(|r| r.coco_ap75)),
        coco_ar: mean(with_gt().map(|r| r.coco_ar)),
        mean_precision: mean(with_gt().map(|r| r.precision)),
        mean_recall: mean(with_gt().map(|r| r.recall)),
        mean_f1: mean(with_gt().map(|r| r.f1)),
        micro_precision,
        micro_recall,
        micro_f1,
        classes: rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bb(x0: f32, y0: f32, x1: f32, y1: f32) -> BoundingBox {
        BoundingBox {
            x_min: x0,
            y_min: y0,
            x_max: x1,
            y_max: y1,
        }
    }

    fn gt(b: BoundingBox, class: usize) -> GroundTruthBox {
        GroundTruthBox { bbox: b, class }
    }

    fn det(b: BoundingBox, class: usize, score: f32) -> Detection<usize> {
        Detection { bbox: b, class, score }
    }

    #[test]
    fn iou_is_continuous() {
        let a = bb(0.0, 0.0, 10.0, 10.0);
        assert_eq!(iou(&a, &a), 1.0);
        assert_eq!(iou(&a, &bb(0.0, 0.0, 10.0, 5.0)), 0.5);
        assert_eq!(iou(&a, &bb(10.0, 0.0, 20.0, 10.0)), 0.0);
        assert_eq!(iou(&bb(1.0, 1.0, 1.0, 1.0), &bb(1.0, 1.0, 1.0, 1.0)), 0.0);
        // Shift by 5 of 10: 50 / 150.
        assert!((iou(&a, &bb(5.0, 0.0, 15.0, 10.0)) - 1.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn linspace_matches_numpy() {
        let t = linspace(0.5, 0.95, 10);
        // numpy: [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.8999999999999999, 0.95]
        assert_eq!(t[5], 0.75);
        assert_eq!(t[8], 0.8999999999999999);
        assert_eq!(t[9], 0.95);
        let r = linspace(0.0, 1.0, 101);
        assert_eq!(r.len(), 101);
        assert_eq!(r[100], 1.0);
    }

    #[test]
    fn voc_ap_hand_curve() {
        // Detections TP, FP, TP over 2 GT: rec 0.5 0.5 1, prec 1 0.5 0.667.
        let rec = [0.5, 0.5, 1.0];
        let prec = [1.0, 0.5, 2.0 / 3.0];
        // Envelope: 1 up to recall 0.5, 2/3 to recall 1 -> 0.5 + 0.5 * 2/3.
        assert!((voc_ap(&rec, &prec, false) - (0.5 + 1.0 / 3.0)).abs() < 1e-12);
        // 11-point: t = 0..0.5 (6 points) -> 1, t = 0.6..1 (5 points) -> 2/3.
        assert!((voc_ap(&rec, &prec, true) - (6.0 + 5.0 * 2.0 / 3.0) / 11.0).abs() < 1e-12);
        assert_eq!(voc_ap(&[], &[], false), 0.0);
        assert_eq!(voc_ap(&[], &[], true), 0.0);
    }

    #[test]
    fn duplicates_and_misses() {
        let images = vec![
            EvalImage {
                ground_truth: vec![gt(bb(0.0, 0.0, 10.0, 10.0), 0), gt(bb(20.0, 0.0, 30.0, 10.0), 0)],
                detections: vec![
                    det(bb(0.0, 0.0, 10.0, 10.0), 0, 0.9),
                    det(bb(0.5, 0.0, 10.0, 10.0), 0, 0.8), // duplicate
                ],
            },
            EvalImage {
                ground_truth: vec![gt(bb(0.0, 0.0, 10.0, 10.0), 1)],
                detections: vec![det(bb(50.0, 50.0, 60.0, 60.0), 1, 0.3)],
            },
        ];
        let r = evaluate_detections(&images, &["a", "b", "c"], &DetectionEvalConfig::default()).expect("valid");
        let a = &r.classes[0];
        assert_eq!((a.gt_count, a.det_count), (2, 2));
        // rec 0.5, 0.5; prec 1, 0.5 -> all-point 0.5; 11-point 6/11.
        assert_eq!(a.ap_voc, Some(0.5));
        assert!((a.ap_voc07.expect("gt") - 6.0 / 11.0).abs() < 1e-12);
        // COCO: recall points 0..0.5 (51 of 101) get precision 1 at every threshold.
        assert!((a.coco_ap.expect("gt") - 51.0 / 101.0).abs() < 1e-12);
        assert_eq!((a.true_positives, a.false_positives, a.false_negatives), (1, 1, 1));
        assert_eq!(a.precision, Some(0.5));
        let b = &r.classes[1];
        assert_eq!(b.ap_voc, Some(0.0));
        // Below the score threshold: nothing kept, precision 0 by convention.
        assert_eq!((b.true_positives, b.false_positives), (0, 0));
        assert_eq!((b.precision, b.recall, b.f1), (Some(0.0), Some(0.0), Some(0.0)));
        let c = &r.classes[2];
        assert_eq!((c.ap_voc, c.coco_ap, c.precision, c.recall), (None, None, None, None));
        assert_eq!(r.classes_with_gt, 2);
        assert_eq!(r.map_voc, Some(0.25));
        assert_eq!(r.mean_recall, Some(0.25));
    }

    #[test]
    fn max_dets_cuts_low_scores() {
        let g = bb(0.0, 0.0, 10.0, 10.0);
        let mut dets: Vec<Detection<usize>> = (0..3)
            .map(|k| {
                det(
                    bb(100.0 + k as f32 * 20.0, 0.0, 110.0 + k as f32 * 20.0, 10.0),
                    0,
                    0.9 - 0.1 * k as f32,
                )
            })
            .collect();
        dets.push(det(g, 0, 0.1));
        let images = vec![EvalImage {
            ground_truth: vec![gt(g, 0)],
            detections: dets,
        }];
        let mut params = CocoParams::default();
        let all = coco_class_eval(&images, 0, &params).expect("gt");
        // The hit comes 4th: precision 1/4 at every recall point.
        assert!((all.ap() - 0.25).abs() < 1e-12);
        params.max_dets = 3;
        let cut = coco_class_eval(&images, 0, &params).expect("gt");
        assert_eq!(cut.ap(), 0.0);
        assert_eq!(cut.ar(), 0.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut im = EvalImage {
            ground_truth: vec![gt(bb(0.0, 0.0, 1.0, 1.0), 3)],
            detections: vec![],
        };
        let cfg = DetectionEvalConfig::default();
        assert!(matches!(
            evaluate_detections(std::slice::from_ref(&im), &["a"], &cfg),
            Err(DetectionError::ClassOutOfRange { class: 3, .. })
        ));
        im.ground_truth[0].class = 0;
        im.detections.push(det(bb(0.0, 0.0, f32::NAN, 1.0), 0, 0.5));
        assert!(matches!(
            evaluate_detections(std::slice::from_ref(&im), &["a"], &cfg),
            Err(DetectionError::InvalidBox { .. })
        ));
        im.detections[0] = det(bb(0.0, 0.0, 1.0, 1.0), 0, f32::INFINITY);
        assert!(matches!(
            evaluate_detections(std::slice::from_ref(&im), &["a"], &cfg),
            Err(DetectionError::InvalidScore { .. })
        ));
        assert_eq!(evaluate_detections(&[], &[], &cfg), Err(DetectionError::NoClasses));
        // No images at all: defined, with every mean undefined.
        let r = evaluate_detections(&[], &["a"], &cfg).expect("empty set");
        assert_eq!(r.map_voc, None);
    }
}
