//! Monocular-depth metrics of Eigen et al. (NIPS 2014), as the sweeping
//! paper's table reports them (Laina et al.'s FCRN and RGB-Delta) and as
//! ZoeDepth's `compute_errors` computes them.
//!
//! **Valid pixels.** A pixel counts when its ground truth `g` is finite,
//! `g > 0` (0 is "no measurement") and `g <= cap` (indoor cap, default
//! 10 m). The prediction is clamped to `[min_prediction_m, cap]` (default
//! `1e-3`); NaN predictions become `min_prediction_m`, `+inf` the cap.
//! Over the valid pixels, with `p` the clamped prediction:
//!
//! - `d_k` = share with `max(g/p, p/g) < 1.25^k`, `k = 1, 2, 3`;
//! - `AbsRel = mean(|g - p| / g)`, `SqRel = mean((g - p)^2 / g)`;
//! - `RMS = sqrt(mean((g - p)^2))` (metres), `RMSlog = sqrt(mean((ln g - ln p)^2))`;
//! - `log10 = mean(|log10 g - log10 p|)`.
//!
//! **Accumulation.** [`DepthAccumulator::pixel_weighted`] pools the pixels of
//! every image added (each sum over all valid pixels of the set, divided by
//! their number; RMS is the root of the pooled mean square): every pixel
//! weighs the same, which is how the figures of Eigen et al. and Laina et al.
//! are defined over a test set. [`DepthAccumulator::per_image_mean`]
//! averages the per-image metrics instead (each image weighs the same; RMS
//! is the mean of per-image RMS), as ZoeDepth's running average does.
//! Images without a valid pixel add nothing to either.
//!
//! Sums are kept in `f64`.

use navigator::image::DepthImage;
use serde::{Deserialize, Serialize};

/// Why a depth pair could not be scored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    #[error("ground truth has {ground_truth} pixels but the prediction {prediction}")]
    SizeMismatch { ground_truth: usize, prediction: usize },
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
}

/// Valid range of ground truth and prediction clamping.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthEvalConfig {
    /// Ground truth above this is excluded; predictions are clamped to it.
    pub cap_m: f32,
    /// Predictions are clamped up to this (keeps ratios and logs finite).
    pub min_prediction_m: f32,
}

impl Default for DepthEvalConfig {
    fn default() -> Self {
        Self {
            cap_m: 10.0,
            min_prediction_m: 1e-3,
        }
    }
}

impl DepthEvalConfig {
    fn check(&self) -> Result<(), DepthError> {
        if self.min_prediction_m.is_finite()
            && self.min_prediction_m > 0.0
            && self.cap_m.is_finite()
            && self.cap_m > self.min_prediction_m
        {
            Ok(())
        } else {
            Err(DepthError::InvalidConfig(format!(
                "need 0 < min_prediction_m < cap_m (finite), got {} and {}",
                self.min_prediction_m, self.cap_m
            )))
        }
    }
}

/// Depth metrics over some set of valid pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DepthMetrics {
    pub valid_px: u64,
    pub d1: f64,
    pub d2: f64,
    pub d3: f64,
    pub abs_rel: f64,
    pub sq_rel_m: f64,
    pub rms_m: f64,
    pub rms_log: f64,
    pub log10: f64,
}

/// Running sums over valid pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Sums {
    n: u64,
    d1: u64,
    d2: u64,
    d3: u64,
    abs_rel: f64,
    sq_rel: f64,
    sq: f64,
    sq_log: f64,
    log10: f64,
}

impl Sums {
    fn add(&mut self, o: &Sums) {
        self.n += o.n;
        self.d1 += o.d1;
        self.d2 += o.d2;
        self.d3 += o.d3;
        self.abs_rel += o.abs_rel;
        self.sq_rel += o.sq_rel;
        self.sq += o.sq;
        self.sq_log += o.sq_log;
        self.log10 += o.log10;
    }

    fn metrics(&self) -> Option<DepthMetrics> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        Some(DepthMetrics {
            valid_px: self.n,
            d1: self.d1 as f64 / n,
            d2: self.d2 as f64 / n,
            d3: self.d3 as f64 / n,
            abs_rel: self.abs_rel / n,
            sq_rel_m: self.sq_rel / n,
            rms_m: (self.sq / n).sqrt(),
            rms_log: (self.sq_log / n).sqrt(),
            log10: self.log10 / n,
        })
    }
}

fn sums(gt: &[f32], pred: &[f32], cfg: &DepthEvalConfig) -> Sums {
    let mut s = Sums::default();
    let (t1, t2, t3) = (1.25f64, 1.25f64.powi(2), 1.25f64.powi(3));
    for (&g, &p) in gt.iter().zip(pred) {
        if !(g.is_finite() && g > 0.0 && g <= cfg.cap_m) {
            continue;
        }
        let p = if p.is_nan() {
            cfg.min_prediction_m
        } else {
            p.clamp(cfg.min_prediction_m, cfg.cap_m)
        };
        let (g, p) = (f64::from(g), f64::from(p));
        let ratio = (g / p).max(p / g);
        s.n += 1;
        s.d1 += u64::from(ratio < t1);
        s.d2 += u64::from(ratio < t2);
        s.d3 += u64::from(ratio < t3);
        let e = g - p;
        s.abs_rel += e.abs() / g;
        s.sq_rel += e * e / g;
        s.sq += e * e;
        let l = g.ln() - p.ln();
        s.sq_log += l * l;
        s.log10 += (g.log10() - p.log10()).abs();
    }
    s
}

/// Metrics of one pair of depth maps given as slices (same length); `None`
/// when no pixel is valid.
pub fn depth_metrics(
    ground_truth_m: &[f32],
    prediction_m: &[f32],
    config: &DepthEvalConfig,
) -> Result<Option<DepthMetrics>, DepthError> {
    config.check()?;
    if ground_truth_m.len() != prediction_m.len() {
        return Err(DepthError::SizeMismatch {
            ground_truth: ground_truth_m.len(),
            prediction: prediction_m.len(),
        });
    }
    Ok(sums(ground_truth_m, prediction_m, config).metrics())
}

/// Accumulates depth metrics over many images, both pixel-weighted and
/// per-image averaged (see the module docs).
#[derive(Clone, Debug)]
pub struct DepthAccumulator {
    config: DepthEvalConfig,
    pooled: Sums,
    per_image: Vec<DepthMetrics>,
    images: usize,
}

impl DepthAccumulator {
    pub fn new(config: DepthEvalConfig) -> Result<Self, DepthError> {
        config.check()?;
        Ok(Self {
            config,
            pooled: Sums::default(),
            per_image: Vec::new(),
            images: 0,
        })
    }

    pub fn config(&self) -> &DepthEvalConfig {
        &self.config
    }

    /// Adds one image given as slices; returns its own metrics (`None`
    /// without a valid pixel). Nothing is added on error.
    pub fn add_slices(
        &mut self,
        ground_truth_m: &[f32],
        prediction_m: &[f32],
    ) -> Result<Option<DepthMetrics>, DepthError> {
        if ground_truth_m.len() != prediction_m.len() {
            return Err(DepthError::SizeMismatch {
                ground_truth: ground_truth_m.len(),
                prediction: prediction_m.len(),
            });
        }
        let s = sums(ground_truth_m, prediction_m, &self.config);
        self.images += 1;
        self.pooled.add(&s);
        let m = s.metrics();
        if let Some(m) = m {
            self.per_image.push(m);
        }
        Ok(m)
    }

    /// Adds one pair of depth images of the same size.
    pub fn add(
        &mut self,
        ground_truth: &DepthImage,
        prediction: &DepthImage,
    ) -> Result<Option<DepthMetrics>, DepthError> {
        if !ground_truth.same_size(prediction) {
            return Err(DepthError::SizeMismatch {
                ground_truth: ground_truth.pixels().len(),
                prediction: prediction.pixels().len(),
            });
        }
        self.add_slices(ground_truth.pixels(), prediction.pixels())
    }

    /// Images added (with or without valid pixels).
    pub fn images(&self) -> usize {
        self.images
    }

    /// Every valid pixel of the set weighs the same.
    pub fn pixel_weighted(&self) -> Option<DepthMetrics> {
        self.pooled.metrics()
    }

    /// Every image with a valid pixel weighs the same; `valid_px` is the total.
    pub fn per_image_mean(&self) -> Option<DepthMetrics> {
        if self.per_image.is_empty() {
            return None;
        }
        let n = self.per_image.len() as f64;
        let avg = |f: fn(&DepthMetrics) -> f64| self.per_image.iter().map(f).sum::<f64>() / n;
        Some(DepthMetrics {
            valid_px: self.per_image.iter().map(|m| m.valid_px).sum(),
            d1: avg(|m| m.d1),
            d2: avg(|m| m.d2),
            d3: avg(|m| m.d3),
            abs_rel: avg(|m| m.abs_rel),
            sq_rel_m: avg(|m| m.sq_rel_m),
            rms_m: avg(|m| m.rms_m),
            rms_log: avg(|m| m.rms_log),
            log10: avg(|m| m.log10),
        })
    }

    pub fn report(&self) -> DepthReport {
        DepthReport {
            images: self.images,
            images_with_valid_px: self.per_image.len(),
            cap_m: self.config.cap_m,
            min_prediction_m: self.config.min_prediction_m,
            pixel_weighted: self.pixel_weighted(),
            per_image_mean: self.per_image_mean(),
        }
    }
}

/// Depth metrics of a whole set.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DepthReport {
    pub images: usize,
    pub images_with_valid_px: usize,
    pub cap_m: f32,
    pub min_prediction_m: f32,
    pub pixel_weighted: Option<DepthMetrics>,
    pub per_image_mean: Option<DepthMetrics>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masking_and_clamping() {
        let cfg = DepthEvalConfig::default();
        // Valid: only the first two (0 = hole, NaN, beyond the cap).
        let gt = [1.0, 2.0, 0.0, f32::NAN, 12.0];
        let pred = [1.0, f32::INFINITY, 5.0, 5.0, 5.0];
        let m = depth_metrics(&gt, &pred, &cfg).expect("sizes").expect("valid px");
        assert_eq!(m.valid_px, 2);
        // Second prediction clamped to 10: ratio 5 -> not within 1.25^3.
        assert_eq!((m.d1, m.d3), (0.5, 0.5));
        assert!((m.abs_rel - 0.5 * (8.0 / 2.0)).abs() < 1e-12);
        assert!((m.rms_m - (64.0f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((m.log10 - 0.5 * 5f64.log10()).abs() < 1e-12);
        assert_eq!(depth_metrics(&[0.0], &[1.0], &cfg), Ok(None));
        assert!(depth_metrics(&[1.0], &[], &cfg).is_err());
        let bad = DepthEvalConfig { cap_m: 0.0, ..cfg };
        assert!(DepthAccumulator::new(bad).is_err());
    }

    #[test]
    fn pooled_versus_per_image() {
        let mut acc = DepthAccumulator::new(DepthEvalConfig::default()).expect("config");
        // Image 1: one pixel, error 1 m. Image 2: three exact pixels.
        acc.add_slices(&[2.0], &[3.0]).expect("sizes");
        acc.add_slices(&[1.0, 1.0, 1.0], &[1.0, 1.0, 1.0]).expect("sizes");
        acc.add_slices(&[0.0], &[1.0]).expect("sizes"); // no valid pixel
        let pooled = acc.pixel_weighted().expect("valid");
        let per_image = acc.per_image_mean().expect("valid");
        // Pooled RMS: sqrt(1 / 4) = 0.5; per image: (1 + 0) / 2 = 0.5 too.
        assert!((pooled.rms_m - 0.5).abs() < 1e-12);
        // AbsRel pooled: 0.5 / 4; per image: (0.5 + 0) / 2.
        assert!((pooled.abs_rel - 0.125).abs() < 1e-12);
        assert!((per_image.abs_rel - 0.25).abs() < 1e-12);
        assert_eq!((pooled.d1, per_image.d1), (0.75, 0.5));
        let r = acc.report();
        assert_eq!((r.images, r.images_with_valid_px), (3, 2));
    }
}
