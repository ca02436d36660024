//! Semantic-segmentation metrics from a confusion matrix (the wall-following
//! paper's pixel accuracy, IoU and F1 of its wall/floor segmenter).
//!
//! The matrix counts pixels by `(ground truth, prediction)` over every image
//! added, so all figures are pixel-weighted over the whole set (as FCN's and
//! mmsegmentation's evaluations accumulate). Pixels whose ground truth is the
//! ignore index are skipped. For class `c`, with `TP_c = M[c][c]`,
//! `FP_c = sum_g M[g][c] - TP_c` and `FN_c = sum_p M[c][p] - TP_c`:
//!
//! - **pixel accuracy** `= sum_c TP_c / N` (`N` the counted pixels);
//! - **IoU** `= TP_c / (TP_c + FP_c + FN_c)`;
//! - **F1 (Dice)** `= 2 TP_c / (2 TP_c + FP_c + FN_c)`;
//! - **precision** `= TP_c / (TP_c + FP_c)`, **recall** `= TP_c / (TP_c + FN_c)`;
//! - **mean IoU / mean F1**: over the classes that occur (in the ground truth
//!   or the prediction; a class absent from both is undefined and left out,
//!   NumPy's `nanmean` in the references);
//! - **frequency-weighted IoU** `= sum_c (n_c / N) IoU_c`, `n_c` the class's
//!   ground-truth pixels.

use navigator::image::Image;
use navigator::perception::SegMask;
use serde::Serialize;

/// Why labels could not be added.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SegmentationError {
    #[error("ground truth has {ground_truth} pixels but the prediction {prediction}")]
    SizeMismatch { ground_truth: usize, prediction: usize },
    #[error("{what} label {label} at pixel {index} is not a class (0..{classes}) nor the ignore index")]
    LabelOutOfRange {
        what: &'static str,
        label: u8,
        index: usize,
        classes: usize,
    },
    #[error("a confusion matrix needs 1..=256 classes, got {0}")]
    ClassCount(usize),
    #[error("cannot merge matrices of {0} and {1} classes")]
    MergeMismatch(usize, usize),
}

/// Pixel counts by `(ground truth, prediction)`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ConfusionMatrix {
    num_classes: usize,
    ignore_index: Option<u8>,
    /// Row-major `[ground truth][prediction]`.
    counts: Vec<u64>,
    ignored_px: u64,
    images: usize,
}

impl ConfusionMatrix {
    /// An empty matrix over classes `0..num_classes` (at most 256).
    pub fn new(num_classes: usize) -> Result<Self, SegmentationError> {
        if num_classes == 0 || num_classes > 256 {
            return Err(SegmentationError::ClassCount(num_classes));
        }
        Ok(Self {
            num_classes,
            ignore_index: None,
            counts: vec![0; num_classes * num_classes],
            ignored_px: 0,
            images: 0,
        })
    }

    /// Ground-truth pixels with this label are skipped (e.g. 255).
    pub fn with_ignore_index(mut self, ignore_index: u8) -> Self {
        self.ignore_index = Some(ignore_index);
        self
    }

    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    pub fn ignore_index(&self) -> Option<u8> {
        self.ignore_index
    }

    /// Pixels skipped for carrying the ignore index.
    pub fn ignored_px(&self) -> u64 {
        self.ignored_px
    }

    /// Label maps added so far.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Pixels with ground truth `gt` predicted as `pred` (0 outside the matrix).
    pub fn count(&self, gt: usize, pred: usize) -> u64 {
        if gt < self.num_classes && pred < self.num_classes {
            self.counts[gt * self.num_classes + pred]
        } else {
            0
        }
    }

    /// Pixels counted (ignored ones excluded).
    pub fn total_px(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Adds one label map given as slices of class indices. Nothing is added
    /// when it fails: a ground-truth label must be a class or the ignore
    /// index, a predicted label a class (where the ground truth is not ignored).
    pub fn add_labels(&mut self, ground_truth: &[u8], prediction: &[u8]) -> Result<(), SegmentationError> {
        if ground_truth.len() != prediction.len() {
            return Err(SegmentationError::SizeMismatch {
                ground_truth: ground_truth.len(),
                prediction: prediction.len(),
            });
        }
        let n = self.num_classes;
        for (index, (&g, &p)) in ground_truth.iter().zip(prediction).enumerate() {
            if Some(g) == self.ignore_index {
                continue;
            }
            if usize::from(g) >= n {
                return Err(SegmentationError::LabelOutOfRange {
                    what: "ground-truth",
                    label: g,
                    index,
                    classes: n,
                });
            }
            if usize::from(p) >= n {
                return Err(SegmentationError::LabelOutOfRange {
                    what: "predicted",
                    label: p,
                    index,
                    classes: n,
                });
            }
        }
        for (&g, &p) in ground_truth.iter().zip(prediction) {
            if Some(g) == self.ignore_index {
                self.ignored_px += 1;
            } else {
                self.counts[usize::from(g) * n + usize::from(p)] += 1;
            }
        }
        self.images += 1;
        Ok(())
    }

    /// Adds one pair of label images of the same size.
    pub fn add_images(&mut self, ground_truth: &Image<u8>, prediction: &Image<u8>) -> Result<(), SegmentationError> {
        if !ground_truth.same_size(prediction) {
            return Err(SegmentationError::SizeMismatch {
                ground_truth: ground_truth.pixels().len(),
                prediction: prediction.pixels().len(),
            });
        }
        self.add_labels(ground_truth.pixels(), prediction.pixels())
    }

    /// Adds one pair of wall/floor/other masks (class index = `SegClass as u8`).
    pub fn add_masks(&mut self, ground_truth: &SegMask, prediction: &SegMask) -> Result<(), SegmentationError> {
        if !ground_truth.same_size(prediction) {
            return Err(SegmentationError::SizeMismatch {
                ground_truth: ground_truth.pixels().len(),
                prediction: prediction.pixels().len(),
            });
        }
        let g: Vec<u8> = ground_truth.pixels().iter().map(|c| *c as u8).collect();
        let p: Vec<u8> = prediction.pixels().iter().map(|c| *c as u8).collect();
        self.add_labels(&g, &p)
    }

    /// Adds another matrix's counts (same classes).
    pub fn merge(&mut self, other: &ConfusionMatrix) -> Result<(), SegmentationError> {
        if other.num_classes != self.num_classes {
            return Err(SegmentationError::MergeMismatch(self.num_classes, other.num_classes));
        }
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        self.ignored_px += other.ignored_px;
        self.images += other.images;
        Ok(())
    }

    fn tp_fp_fn(&self, class: usize) -> (u64, u64, u64) {
        let n = self.num_classes;
        let tp = self.count(class, class);
        let predicted: u64 = (0..n).map(|g| self.count(g, class)).sum();
        let actual: u64 = (0..n).map(|p| self.count(class, p)).sum();
        (tp, predicted - tp, actual - tp)
    }

    /// Correct pixels over counted pixels; `None` when nothing was counted.
    pub fn pixel_accuracy(&self) -> Option<f64> {
        let total = self.total_px();
        let correct: u64 = (0..self.num_classes).map(|c| self.count(c, c)).sum();
        (total > 0).then(|| correct as f64 / total as f64)
    }

    /// `TP / (TP + FP + FN)`; `None` for a class absent from both sides.
    pub fn iou(&self, class: usize) -> Option<f64> {
        let (tp, fp, fn_) = self.tp_fp_fn(class);
        let d = tp + fp + fn_;
        (d > 0).then(|| tp as f64 / d as f64)
    }

    /// Dice `2 TP / (2 TP + FP + FN)`; `None` for a class absent from both sides.
    pub fn f1(&self, class: usize) -> Option<f64> {
        let (tp, fp, fn_) = self.tp_fp_fn(class);
        let d = 2 * tp + fp + fn_;
        (d > 0).then(|| 2.0 * tp as f64 / d as f64)
    }

    /// `TP / (TP + FP)`; `None` when the class is never predicted.
    pub fn precision(&self, class: usize) -> Option<f64> {
        let (tp, fp, _) = self.tp_fp_fn(class);
        (tp + fp > 0).then(|| tp as f64 / (tp + fp) as f64)
    }

    /// `TP / (TP + FN)`; `None` when the class is not in the ground truth.
    pub fn recall(&self, class: usize) -> Option<f64> {
        let (tp, _, fn_) = self.tp_fp_fn(class);
        (tp + fn_ > 0).then(|| tp as f64 / (tp + fn_) as f64)
    }

    fn mean_of(&self, f: impl Fn(usize) -> Option<f64>) -> Option<f64> {
        let v: Vec<f64> = (0..self.num_classes).filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }

    /// Mean IoU over the classes that occur.
    pub fn mean_iou(&self) -> Option<f64> {
        self.mean_of(|c| self.iou(c))
    }

    /// Mean F1 (Dice) over the classes that occur.
    pub fn mean_f1(&self) -> Option<f64> {
        self.mean_of(|c| self.f1(c))
    }

    /// `sum_c (n_c / N) IoU_c`.
    pub fn frequency_weighted_iou(&self) -> Option<f64> {
        let total = self.total_px();
        if total == 0 {
            return None;
        }
        let mut s = 0.0;
        for c in 0..self.num_classes {
            let (tp, _, fn_) = self.tp_fp_fn(c);
            if let Some(iou) = self.iou(c) {
                s += (tp + fn_) as f64 / total as f64 * iou;
            }
        }
        Some(s)
    }

    /// Everything in one serializable record; `class_names[c]` names class
    /// `c` (missing names become the index).
    pub fn report(&self, class_names: &[&str]) -> SegmentationReport {
        let classes = (0..self.num_classes)
            .map(|c| {
                let (tp, fp, fn_) = self.tp_fp_fn(c);
                ClassSegmentationMetrics {
                    class: c,
                    name: class_names.get(c).map_or_else(|| c.to_string(), |s| (*s).to_owned()),
                    gt_px: tp + fn_,
                    predicted_px: tp + fp,
                    true_positive_px: tp,
                    iou: self.iou(c),
                    f1: self.f1(c),
                    precision: self.precision(c),
                    recall: self.recall(c),
                }
            })
            .collect();
        SegmentationReport {
            images: self.images,
            counted_px: self.total_px(),
            ignored_px: self.ignored_px,
            pixel_accuracy: self.pixel_accuracy(),
            mean_iou: self.mean_iou(),
            mean_f1: self.mean_f1(),
            frequency_weighted_iou: self.frequency_weighted_iou(),
            classes,
        }
    }
}

/// One class of a [`SegmentationReport`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassSegmentationMetrics {
    pub class: usize,
    pub name: String,
    pub gt_px: u64,
    pub predicted_px: u64,
    pub true_positive_px: u64,
    pub iou: Option<f64>,
    pub f1: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
}

/// Segmentation metrics of a whole set (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SegmentationReport {
    pub images: usize,
    pub counted_px: u64,
    pub ignored_px: u64,
    pub pixel_accuracy: Option<f64>,
    pub mean_iou: Option<f64>,
    pub mean_f1: Option<f64>,
    pub frequency_weighted_iou: Option<f64>,
    pub classes: Vec<ClassSegmentationMetrics>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_class_counts() {
        // gt:   0 0 1 1      pred: 0 1 1 1
        let mut m = ConfusionMatrix::new(2).expect("classes");
        m.add_labels(&[0, 0, 1, 1], &[0, 1, 1, 1]).expect("valid");
        assert_eq!(
            (m.count(0, 0), m.count(0, 1), m.count(1, 1), m.count(1, 0)),
            (1, 1, 2, 0)
        );
        assert_eq!(m.pixel_accuracy(), Some(0.75));
        // Class 0: TP 1, FN 1 -> IoU 1/2, F1 2/3. Class 1: TP 2, FP 1 -> IoU 2/3, F1 4/5.
        assert_eq!(m.iou(0), Some(0.5));
        assert_eq!(m.iou(1), Some(2.0 / 3.0));
        assert_eq!(m.f1(1), Some(0.8));
        assert_eq!(m.precision(1), Some(2.0 / 3.0));
        assert_eq!(m.recall(0), Some(0.5));
    }

    #[test]
    fn errors_leave_the_matrix_unchanged() {
        let mut m = ConfusionMatrix::new(2).expect("classes").with_ignore_index(255);
        assert!(matches!(
            m.add_labels(&[0, 2], &[0, 0]),
            Err(SegmentationError::LabelOutOfRange { label: 2, .. })
        ));
        assert!(matches!(
            m.add_labels(&[0], &[0, 0]),
            Err(SegmentationError::SizeMismatch { .. })
        ));
        assert!(matches!(
            m.add_labels(&[0, 1], &[0, 7]),
            Err(SegmentationError::LabelOutOfRange { label: 7, .. })
        ));
        assert_eq!(m.total_px(), 0);
        // An ignored pixel may carry any prediction.
        m.add_labels(&[255, 1], &[9, 1]).expect("valid");
        assert_eq!((m.total_px(), m.ignored_px()), (1, 1));
        assert!(ConfusionMatrix::new(0).is_err());
        assert!(ConfusionMatrix::new(257).is_err());
    }
}
