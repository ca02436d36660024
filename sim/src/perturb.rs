//! Perception of a stated quality: wrappers around any perception module
//! (the oracle, in practice) that miss, invent, jitter and bias what it
//! reports at rates given as data. `sim eval --perception perturbed:...`
//! measures what a setting does to the scores; a scenario's
//! `[perception.perturb]` table (or `--set perception.perturb.KEY=V`) runs
//! the closed loop on it, so a study can ask what quality the networks must
//! reach for a mission to pass.
//!
//! Every random draw comes from the scenario's seed, the frame's sequence
//! number and the module, so a perturbed run repeats exactly. Misses and
//! false boxes are drawn independently per frame: a network's errors are
//! more correlated than that (the same hard object missed frame after
//! frame), so these curves bound what independent errors cost.

use navigator::Frame;
use navigator::image::DepthImage;
use navigator::perception::{
    BoundingBox, DepthEstimator, Detection, LitterClass, LitterDetector, PerceptionError, SegClass, SegMask,
    WallFloorSegmenter, WallObjectClass, WallObjectDetector,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use serde::{Deserialize, Serialize};

/// What the perturbed perception gets wrong, and how often. The default
/// changes nothing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbConfig {
    /// Chance that the litter detector reports each item it would report.
    pub litter_recall: f64,
    /// Mean number of invented litter boxes per frame (Poisson), on the
    /// lower part of the image where the floor is.
    pub litter_false_per_frame: f64,
    /// Chance that the wall-object detector reports each object.
    pub wall_object_recall: f64,
    /// Mean number of invented wall-object boxes per frame, anywhere.
    pub wall_object_false_per_frame: f64,
    /// Standard deviation of each box edge's displacement, in pixels of the
    /// frame.
    pub box_jitter_px: f64,
    /// Every box moved right by this many pixels (a calibration error).
    pub box_shift_px: f64,
    /// Every depth multiplied by this (a monocular network's scale error).
    pub depth_scale: f64,
    /// Relative standard deviation of independent per-pixel depth noise.
    pub depth_noise_rel: f64,
    /// Standard deviation, in pixels, of the vertical displacement of the
    /// segmentation along each image column (a smooth random curve per
    /// frame): positive moves the floor's edge up the wall.
    pub seg_boundary_px: f64,
}

impl Default for PerturbConfig {
    fn default() -> Self {
        Self {
            litter_recall: 1.0,
            litter_false_per_frame: 0.0,
            wall_object_recall: 1.0,
            wall_object_false_per_frame: 0.0,
            box_jitter_px: 0.0,
            box_shift_px: 0.0,
            depth_scale: 1.0,
            depth_noise_rel: 0.0,
            seg_boundary_px: 0.0,
        }
    }
}

/// A field of [`PerturbConfig`] out of its range.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{field}: must lie in {range}, got {value}")]
pub struct PerturbRangeError {
    /// The field's name as the file spells it.
    pub field: &'static str,
    pub range: &'static str,
    pub value: f64,
}

/// A field's name, value, range as text, and whether the value lies in it.
type Check = (&'static str, f64, &'static str, fn(f64) -> bool);

impl PerturbConfig {
    /// Whether this setting changes nothing (then no wrapper is built, and
    /// the run is the unperturbed one, byte for byte).
    pub fn is_identity(&self) -> bool {
        *self == PerturbConfig::default()
    }

    /// Whether the detector or segmenter part changes anything.
    fn touches_litter(&self) -> bool {
        self.litter_recall < 1.0 || self.litter_false_per_frame > 0.0 || self.touches_boxes()
    }
    fn touches_wall_objects(&self) -> bool {
        self.wall_object_recall < 1.0 || self.wall_object_false_per_frame > 0.0 || self.touches_boxes()
    }
    fn touches_boxes(&self) -> bool {
        self.box_jitter_px > 0.0 || self.box_shift_px != 0.0
    }
    fn touches_depth(&self) -> bool {
        self.depth_scale != 1.0 || self.depth_noise_rel > 0.0
    }

    /// Every field within its range (NaN never is).
    pub fn validate(&self) -> Result<(), PerturbRangeError> {
        let checks: [Check; 9] = [
            ("litter_recall", self.litter_recall, "[0, 1]", |v| {
                (0.0..=1.0).contains(&v)
            }),
            ("litter_false_per_frame", self.litter_false_per_frame, "[0, 50]", |v| {
                (0.0..=50.0).contains(&v)
            }),
            ("wall_object_recall", self.wall_object_recall, "[0, 1]", |v| {
                (0.0..=1.0).contains(&v)
            }),
            (
                "wall_object_false_per_frame",
                self.wall_object_false_per_frame,
                "[0, 50]",
                |v| (0.0..=50.0).contains(&v),
            ),
            ("box_jitter_px", self.box_jitter_px, "[0, 200]", |v| {
                (0.0..=200.0).contains(&v)
            }),
            ("box_shift_px", self.box_shift_px, "[-200, 200]", |v| {
                (-200.0..=200.0).contains(&v)
            }),
            ("depth_scale", self.depth_scale, "(0, 10]", |v| v > 0.0 && v <= 10.0),
            ("depth_noise_rel", self.depth_noise_rel, "[0, 1]", |v| {
                (0.0..=1.0).contains(&v)
            }),
            ("seg_boundary_px", self.seg_boundary_px, "[0, 200]", |v| {
                (0.0..=200.0).contains(&v)
            }),
        ];
        for (field, value, range, ok) in checks {
            if !ok(value) {
                return Err(PerturbRangeError { field, range, value });
            }
        }
        Ok(())
    }

    /// Sets one field by the name the file uses (for `sim eval --perception
    /// perturbed:KEY=V,...`); `dx` and `depth` are short for `box_shift_px`
    /// and `depth_scale`.
    pub fn set(&mut self, key: &str, value: f64) -> Result<(), String> {
        let slot = match key {
            "litter_recall" => &mut self.litter_recall,
            "litter_false_per_frame" => &mut self.litter_false_per_frame,
            "wall_object_recall" => &mut self.wall_object_recall,
            "wall_object_false_per_frame" => &mut self.wall_object_false_per_frame,
            "box_jitter_px" => &mut self.box_jitter_px,
            "box_shift_px" | "dx" => &mut self.box_shift_px,
            "depth_scale" | "depth" => &mut self.depth_scale,
            "depth_noise_rel" => &mut self.depth_noise_rel,
            "seg_boundary_px" => &mut self.seg_boundary_px,
            _ => {
                return Err(format!(
                    "`{key}` is not a perturbation; expected one of {}",
                    Self::KEYS.join(", ")
                ));
            }
        };
        *slot = value;
        Ok(())
    }

    /// The fields' names, as files spell them.
    pub const KEYS: [&'static str; 9] = [
        "litter_recall",
        "litter_false_per_frame",
        "wall_object_recall",
        "wall_object_false_per_frame",
        "box_jitter_px",
        "box_shift_px",
        "depth_scale",
        "depth_noise_rel",
        "seg_boundary_px",
    ];
}

/// Which module a draw is for, so that two modules of one frame draw
/// independently.
#[derive(Clone, Copy)]
enum Stream {
    Litter = 1,
    WallObjects = 2,
    Segmentation = 3,
    Depth = 4,
}

fn frame_rng(seed: u64, seq: u64, stream: Stream) -> ChaCha8Rng {
    // SplitMix-style mixing keeps nearby seeds and frames apart.
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(seq.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        .wrapping_add(stream as u64);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ChaCha8Rng::seed_from_u64(z ^ (z >> 31))
}

fn normal(sigma: f64) -> Normal<f64> {
    // Callers validate sigma as finite and non-negative.
    Normal::new(0.0, sigma).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero spread is valid"))
}

/// Where invented boxes may appear, as shares of the image height.
#[derive(Clone, Copy)]
struct FalseBoxRegion {
    v_min: f64,
    v_max: f64,
}

/// Drops, jitters, shifts and invents boxes for one frame.
fn perturb_boxes<C: Copy>(
    detections: Vec<Detection<C>>,
    (width, height): (u32, u32),
    recall: f64,
    false_per_frame: f64,
    region: FalseBoxRegion,
    classes: &[C],
    cfg: &PerturbConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<Detection<C>> {
    let (w, h) = (width as f64, height as f64);
    let jitter = normal(cfg.box_jitter_px);
    let place = |b: BoundingBox, rng: &mut ChaCha8Rng| {
        let mut e = [b.x_min as f64, b.y_min as f64, b.x_max as f64, b.y_max as f64];
        if cfg.box_jitter_px > 0.0 {
            for v in &mut e {
                *v += jitter.sample(rng);
            }
        }
        e[0] += cfg.box_shift_px;
        e[2] += cfg.box_shift_px;
        let x_min = e[0].min(e[2]).clamp(0.0, w - 1.0);
        let x_max = e[0].max(e[2]).clamp(x_min + 1.0, w);
        let y_min = e[1].min(e[3]).clamp(0.0, h - 1.0);
        let y_max = e[1].max(e[3]).clamp(y_min + 1.0, h);
        BoundingBox {
            x_min: x_min as f32,
            y_min: y_min as f32,
            x_max: x_max as f32,
            y_max: y_max as f32,
        }
    };
    let mut out = Vec::with_capacity(detections.len());
    for d in detections {
        // One draw per box whatever the recall, so changing the recall
        // keeps the other boxes' jitter.
        let kept = rng.random::<f64>() < recall;
        let bbox = place(d.bbox, rng);
        if kept {
            out.push(Detection { bbox, ..d });
        }
    }
    if false_per_frame > 0.0 && !classes.is_empty() {
        let n = Poisson::new(false_per_frame).map(|p| p.sample(rng)).unwrap_or(0.0) as usize;
        for _ in 0..n {
            let bw = w * rng.random_range(0.03..0.12);
            let bh = bw * rng.random_range(0.5..1.0);
            let cx = rng.random_range(0.0..w);
            let cy = h * rng.random_range(region.v_min..region.v_max);
            let class = classes[rng.random_range(0..classes.len())];
            let bbox = BoundingBox {
                x_min: (cx - bw / 2.0).clamp(0.0, w - 1.0) as f32,
                y_min: (cy - bh / 2.0).clamp(0.0, h - 1.0) as f32,
                x_max: (cx + bw / 2.0).clamp(1.0, w) as f32,
                y_max: (cy + bh / 2.0).clamp(1.0, h) as f32,
            };
            out.push(Detection {
                bbox,
                class,
                score: 1.0,
            });
        }
    }
    out
}

/// A litter detector that reports what `inner` reports, degraded.
struct PerturbedLitter {
    inner: Box<dyn LitterDetector>,
    config: PerturbConfig,
    seed: u64,
}

impl LitterDetector for PerturbedLitter {
    fn name(&self) -> &str {
        "perturbed"
    }

    fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError> {
        let d = self.inner.detect(frame)?;
        let mut rng = frame_rng(self.seed, frame.seq, Stream::Litter);
        Ok(perturb_boxes(
            d,
            frame.rgb.dimensions(),
            self.config.litter_recall,
            self.config.litter_false_per_frame,
            FalseBoxRegion {
                v_min: 0.45,
                v_max: 1.0,
            },
            &LitterClass::ALL,
            &self.config,
            &mut rng,
        ))
    }
}

/// A wall-object detector that reports what `inner` reports, degraded.
struct PerturbedWallObjects {
    inner: Box<dyn WallObjectDetector>,
    config: PerturbConfig,
    seed: u64,
}

impl WallObjectDetector for PerturbedWallObjects {
    fn name(&self) -> &str {
        "perturbed"
    }

    fn detect(
        &mut self,
        frame: &Frame,
        segmentation: Option<&SegMask>,
    ) -> Result<Vec<Detection<WallObjectClass>>, PerceptionError> {
        let d = self.inner.detect(frame, segmentation)?;
        let mut rng = frame_rng(self.seed, frame.seq, Stream::WallObjects);
        Ok(perturb_boxes(
            d,
            frame.rgb.dimensions(),
            self.config.wall_object_recall,
            self.config.wall_object_false_per_frame,
            FalseBoxRegion { v_min: 0.0, v_max: 1.0 },
            &WallObjectClass::ALL,
            &self.config,
            &mut rng,
        ))
    }
}

/// A segmenter whose mask is displaced vertically along a smooth random
/// curve, moving the wall/floor boundary by that many pixels per column.
struct PerturbedSegmenter {
    inner: Box<dyn WallFloorSegmenter>,
    config: PerturbConfig,
    seed: u64,
    scratch: Vec<SegClass>,
}

impl PerturbedSegmenter {
    fn new(inner: Box<dyn WallFloorSegmenter>, config: PerturbConfig, seed: u64) -> Self {
        Self {
            inner,
            config,
            seed,
            scratch: Vec::new(),
        }
    }
}

/// Control points of the boundary curve across the image.
const BOUNDARY_KNOTS: usize = 9;

/// Per-column displacement in rows: a curve through [`BOUNDARY_KNOTS`]
/// normal draws, linear between them.
fn boundary_offsets(width: u32, sigma_px: f64, rng: &mut ChaCha8Rng) -> Vec<i64> {
    let n = normal(sigma_px);
    let knots: Vec<f64> = (0..BOUNDARY_KNOTS).map(|_| n.sample(rng)).collect();
    (0..width)
        .map(|u| {
            let t = if width > 1 {
                u as f64 / (width - 1) as f64 * (BOUNDARY_KNOTS - 1) as f64
            } else {
                0.0
            };
            let i = (t.floor() as usize).min(BOUNDARY_KNOTS - 2);
            let f = t - i as f64;
            (knots[i] * (1.0 - f) + knots[i + 1] * f).round() as i64
        })
        .collect()
}

impl WallFloorSegmenter for PerturbedSegmenter {
    fn name(&self) -> &str {
        "perturbed"
    }

    fn segment(&mut self, frame: &Frame, out: &mut SegMask) -> Result<(), PerceptionError> {
        self.inner.segment(frame, out)?;
        if self.config.seg_boundary_px <= 0.0 {
            return Ok(());
        }
        let (w, h) = out.dimensions();
        if w == 0 || h == 0 {
            return Ok(());
        }
        let mut rng = frame_rng(self.seed, frame.seq, Stream::Segmentation);
        let offsets = boundary_offsets(w, self.config.seg_boundary_px, &mut rng);
        self.scratch.clear();
        self.scratch.extend_from_slice(out.pixels());
        let src = &self.scratch;
        let px = out.pixels_mut();
        let (w, h) = (w as usize, h as i64);
        for (u, d) in offsets.iter().enumerate() {
            if *d == 0 {
                continue;
            }
            for v in 0..h {
                // Each pixel takes the label `d` rows below it: the content
                // moves up by `d`.
                let from = (v + d).clamp(0, h - 1) as usize;
                px[v as usize * w + u] = src[from * w + u];
            }
        }
        Ok(())
    }
}

/// A depth estimator whose depths are scaled and noisy; invalid depths
/// (zero or not finite) stay invalid.
struct PerturbedDepth {
    inner: Box<dyn DepthEstimator>,
    config: PerturbConfig,
    seed: u64,
}

impl DepthEstimator for PerturbedDepth {
    fn name(&self) -> &str {
        "perturbed"
    }

    fn estimate(
        &mut self,
        frame: &Frame,
        previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError> {
        self.inner.estimate(frame, previous, out)?;
        let k = self.config.depth_scale as f32;
        if self.config.depth_noise_rel > 0.0 {
            let mut rng = frame_rng(self.seed, frame.seq, Stream::Depth);
            let n = normal(self.config.depth_noise_rel);
            for d in out.pixels_mut() {
                if d.is_finite() && *d > 0.0 {
                    let f = (1.0 + n.sample(&mut rng)).max(0.05) as f32;
                    *d *= k * f;
                }
            }
        } else {
            for d in out.pixels_mut() {
                if d.is_finite() && *d > 0.0 {
                    *d *= k;
                }
            }
        }
        Ok(())
    }
}

/// `inner`, degraded where `config` changes litter boxes.
pub fn litter(inner: Box<dyn LitterDetector>, config: &PerturbConfig, seed: u64) -> Box<dyn LitterDetector> {
    if !config.touches_litter() {
        return inner;
    }
    Box::new(PerturbedLitter {
        inner,
        config: config.clone(),
        seed,
    })
}

/// `inner`, degraded where `config` changes wall-object boxes.
pub fn wall_objects(
    inner: Box<dyn WallObjectDetector>,
    config: &PerturbConfig,
    seed: u64,
) -> Box<dyn WallObjectDetector> {
    if !config.touches_wall_objects() {
        return inner;
    }
    Box::new(PerturbedWallObjects {
        inner,
        config: config.clone(),
        seed,
    })
}

/// `inner`, degraded where `config` displaces the segmentation.
pub fn segmenter(inner: Box<dyn WallFloorSegmenter>, config: &PerturbConfig, seed: u64) -> Box<dyn WallFloorSegmenter> {
    if config.seg_boundary_px <= 0.0 {
        return inner;
    }
    Box::new(PerturbedSegmenter::new(inner, config.clone(), seed))
}

/// `inner`, degraded where `config` scales or noises depth.
pub fn depth(inner: Box<dyn DepthEstimator>, config: &PerturbConfig, seed: u64) -> Box<dyn DepthEstimator> {
    if !config.touches_depth() {
        return inner;
    }
    Box::new(PerturbedDepth {
        inner,
        config: config.clone(),
        seed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxes(n: usize) -> Vec<Detection<LitterClass>> {
        (0..n)
            .map(|i| Detection {
                bbox: BoundingBox {
                    x_min: (i % 10) as f32 * 30.0,
                    y_min: 150.0,
                    x_max: (i % 10) as f32 * 30.0 + 20.0,
                    y_max: 170.0,
                },
                class: LitterClass::Paper,
                score: 1.0,
            })
            .collect()
    }

    #[test]
    fn default_is_identity_and_valid() {
        let c = PerturbConfig::default();
        assert!(c.is_identity());
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn out_of_range_and_nan_are_refused_by_name() {
        for (key, v) in [
            ("litter_recall", 1.5),
            ("litter_recall", f64::NAN),
            ("depth_scale", 0.0),
            ("seg_boundary_px", -1.0),
            ("litter_false_per_frame", 51.0),
        ] {
            let mut c = PerturbConfig::default();
            c.set(key, v).expect("known key");
            let e = c.validate().expect_err("out of range");
            assert_eq!(e.field, key);
        }
        assert!(PerturbConfig::default().set("recall", 0.5).is_err());
    }

    #[test]
    fn recall_keeps_the_stated_share_of_boxes() {
        let cfg = PerturbConfig {
            litter_recall: 0.7,
            ..Default::default()
        };
        let mut kept = 0;
        let frames = 400;
        for seq in 0..frames {
            let mut rng = frame_rng(7, seq, Stream::Litter);
            let region = FalseBoxRegion { v_min: 0.5, v_max: 1.0 };
            kept += perturb_boxes(
                boxes(10),
                (320, 240),
                0.7,
                0.0,
                region,
                &LitterClass::ALL,
                &cfg,
                &mut rng,
            )
            .len();
        }
        let share = kept as f64 / (10 * frames) as f64;
        assert!((share - 0.7).abs() < 0.03, "kept {share}");
    }

    #[test]
    fn false_boxes_come_at_the_stated_rate_inside_the_image_and_region() {
        let cfg = PerturbConfig::default();
        let mut n = 0;
        let frames = 500;
        for seq in 0..frames {
            let mut rng = frame_rng(3, seq, Stream::Litter);
            let region = FalseBoxRegion {
                v_min: 0.45,
                v_max: 1.0,
            };
            let out = perturb_boxes(
                Vec::new(),
                (320, 240),
                1.0,
                1.5,
                region,
                &LitterClass::ALL,
                &cfg,
                &mut rng,
            );
            for d in &out {
                let b = d.bbox;
                assert!(b.x_min >= 0.0 && b.x_max <= 320.0 && b.x_min < b.x_max, "{b:?}");
                assert!(b.y_min >= 0.0 && b.y_max <= 240.0 && b.y_min < b.y_max, "{b:?}");
                assert!((b.y_min + b.y_max) / 2.0 >= 0.45 * 240.0 - 1.0, "{b:?}");
            }
            n += out.len();
        }
        let rate = n as f64 / frames as f64;
        assert!((rate - 1.5).abs() < 0.15, "rate {rate}");
    }

    #[test]
    fn draws_repeat_for_a_frame_and_differ_between_frames() {
        let cfg = PerturbConfig {
            box_jitter_px: 3.0,
            ..Default::default()
        };
        let run = |seq| {
            let mut rng = frame_rng(11, seq, Stream::Litter);
            let region = FalseBoxRegion { v_min: 0.5, v_max: 1.0 };
            perturb_boxes(
                boxes(5),
                (320, 240),
                1.0,
                0.0,
                region,
                &LitterClass::ALL,
                &cfg,
                &mut rng,
            )
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4), run(5));
    }

    #[test]
    fn boundary_curve_has_the_stated_spread() {
        let mut sum_sq = 0.0;
        let mut n = 0usize;
        for seq in 0..300 {
            let mut rng = frame_rng(5, seq, Stream::Segmentation);
            // Knots only (every 40th column of 321 hits one).
            let o = boundary_offsets(321, 4.0, &mut rng);
            for u in (0..321).step_by(40) {
                sum_sq += (o[u] * o[u]) as f64;
                n += 1;
            }
        }
        let sd = (sum_sq / n as f64).sqrt();
        assert!((sd - 4.0).abs() < 0.4, "spread {sd}");
    }
}
