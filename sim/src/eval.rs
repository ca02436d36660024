//! `sim eval <dataset> --perception <implementation>`: runs perception
//! implementations over a dataset split and scores them with the metrics
//! library, printing tables shaped like the papers' (sweeping paper Tables 4
//! and 6, wall-following paper Tables 2-4) and writing them as JSON.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use navigator::freespace::{FreeSpaceConfig, FreeSpacePlanner};
use navigator::image::{DepthImage, Image};
use navigator::perception::{
    DepthEstimator, LitterClass, LitterDetector, SegClass, SegMask, WallFloorSegmenter, WallObjectClass,
    WallObjectDetector,
};
use navigator::slic::{Slic, SlicParams, Superpixels};
use navigator::{Frame, Pose2};
use serde::Serialize;

use crate::dataset::{self, FrameMeta};
use crate::metrics::depth::{DepthAccumulator, DepthEvalConfig, DepthReport};
use crate::metrics::detection::{
    DetectionEvalConfig, DetectionReport, EvalImage, GroundTruthBox, evaluate_detections, index_detections,
};
use crate::metrics::direction::{DirectionAgreement, DirectionAgreementAccumulator};
use crate::metrics::segmentation::ConfusionMatrix;
use crate::oracle::{OracleDepth, OracleLitter, OracleSegmenter, OracleWallObjects, SharedTruth};
use crate::perturb::PerturbConfig;
use crate::render::{InstanceBox, RenderedFrame};
use crate::world::SemanticClass;

/// Which implementation answers.
#[derive(Clone, Debug, PartialEq)]
pub enum Implementation {
    /// Ground truth (labels and metrics must line up: every score is perfect).
    Oracle,
    /// Ground truth degraded as [`PerturbConfig`] says (boxes shifted,
    /// jittered, missed and invented, depth scaled and noisy, the
    /// segmentation boundary displaced): a perturbed oracle whose scores
    /// are known, the same one `[perception.perturb]` runs in closed loop.
    Perturbed(PerturbConfig),
    /// Networks from a model folder; `depth` and `segmenter` name the
    /// variants to score (e.g. `depth_rgb` against `depth_rgbd`).
    Learned {
        models: PathBuf,
        depth: String,
        segmenter: String,
    },
}

impl std::str::FromStr for Implementation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "oracle" {
            return Ok(Implementation::Oracle);
        }
        if s == "learned" || s.starts_with("learned:") {
            let mut models = crate::learned::default_models_dir();
            let mut depth = crate::learned::DEPTH_RGB_DELTA.to_string();
            let mut segmenter = crate::learned::SEGMENTER.to_string();
            for part in s
                .strip_prefix("learned:")
                .unwrap_or_default()
                .split(',')
                .filter(|p| !p.is_empty())
            {
                match part.split_once('=') {
                    Some(("models", v)) => models = PathBuf::from(v),
                    Some(("depth", v)) => depth = v.to_string(),
                    Some(("seg", v)) => segmenter = v.to_string(),
                    _ => return Err(format!("`{part}`: expected models=DIR, depth=MODEL or seg=MODEL")),
                }
            }
            return Ok(Implementation::Learned {
                models,
                depth,
                segmenter,
            });
        }
        if let Some(rest) = s.strip_prefix("perturbed:") {
            let mut c = PerturbConfig::default();
            for part in rest.split(',').filter(|p| !p.is_empty()) {
                let (k, v) = part
                    .split_once('=')
                    .ok_or_else(|| format!("`{part}`: expected KEY=NUMBER, for example litter_recall=0.8"))?;
                let v: f64 = v
                    .trim()
                    .parse()
                    .map_err(|_| format!("`{part}`: `{v}` is not a number"))?;
                c.set(k.trim(), v)?;
            }
            c.validate().map_err(|e| e.to_string())?;
            return Ok(Implementation::Perturbed(c));
        }
        Err(format!(
            "`{s}`: expected `oracle`, `learned[:models=DIR,depth=MODEL,seg=MODEL]` or `perturbed:KEY=V,...` (litter_recall, box_jitter_px, depth_scale, ...)"
        ))
    }
}

#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub dataset: PathBuf,
    pub split: String,
    pub implementation: Implementation,
    /// Evaluate at most this many frames.
    pub limit: Option<usize>,
    pub progress: bool,
}

#[derive(Debug, Serialize)]
pub struct SegmentationRow {
    pub pixel_accuracy: f64,
    pub wall_iou: f64,
    pub floor_iou: f64,
    pub mean_iou: f64,
    pub mean_f1: f64,
}

#[derive(Debug, Serialize)]
pub struct SuperpixelRow {
    pub boundary_recall: f64,
    pub undersegmentation_error: f64,
    pub frames: usize,
}

#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub dataset: String,
    pub split: String,
    pub implementation: String,
    pub frames: usize,
    pub litter_detection: DetectionReport,
    pub wall_object_detection: DetectionReport,
    pub segmentation: SegmentationRow,
    pub depth: DepthReport,
    pub superpixels: SuperpixelRow,
    pub free_direction: DirectionAgreement,
}

/// Ground truth of one stored frame, in the form the oracles read.
fn truth_of(
    meta: &FrameMeta,
    rgb: &navigator::RgbImage,
    depth: &DepthImage,
    seg: &Image<u8>,
    instance: &Image<u32>,
) -> RenderedFrame {
    let boxes = meta
        .litter
        .iter()
        .map(|(_, b)| b)
        .chain(meta.wall_objects.iter().map(|(_, b)| b))
        .filter_map(|b| {
            let class = SemanticClass::ALL.iter().copied().find(|c| c.name() == b.semantic)?;
            Some(InstanceBox {
                instance: b.instance,
                class,
                x_min: b.bbox[0] as u32,
                y_min: b.bbox[1] as u32,
                x_max: (b.bbox[0] + b.bbox[2]) as u32 - 1,
                y_max: (b.bbox[1] + b.bbox[3]) as u32 - 1,
                pixel_count: b.pixels,
                truncated: b.truncated,
            })
        })
        .collect();
    // The oracle segmenter reads fine classes; one representative per wall/floor/other class suffices.
    let semantic = Image::from_vec(
        seg.width(),
        seg.height(),
        seg.pixels()
            .iter()
            .map(|s| match SegClass::from_index(*s) {
                Some(SegClass::Wall) => SemanticClass::Wall as u8,
                Some(SegClass::Floor) => SemanticClass::Floor as u8,
                _ => SemanticClass::Box as u8,
            })
            .collect(),
    )
    .unwrap_or_default();
    RenderedFrame {
        rgb: rgb.clone(),
        depth: depth.clone(),
        instance: instance.clone(),
        semantic,
        boxes,
    }
}

/// The perception modules an implementation provides.
#[allow(missing_debug_implementations)]
pub struct Modules {
    pub litter: Box<dyn LitterDetector>,
    pub wall_objects: Box<dyn WallObjectDetector>,
    pub segmenter: Box<dyn WallFloorSegmenter>,
    pub depth: Box<dyn DepthEstimator>,
}

fn oracle_modules(truth: &SharedTruth) -> (OracleLitter, OracleWallObjects, OracleSegmenter, OracleDepth) {
    (
        OracleLitter {
            truth: truth.clone(),
            min_pixels: 0,
        },
        OracleWallObjects {
            truth: truth.clone(),
            min_pixels: 0,
        },
        OracleSegmenter { truth: truth.clone() },
        OracleDepth { truth: truth.clone() },
    )
}

fn modules(imp: &Implementation, truth: &SharedTruth) -> Result<Modules> {
    Ok(match imp {
        Implementation::Oracle => {
            let (l, w, s, d) = oracle_modules(truth);
            Modules {
                litter: Box::new(l),
                wall_objects: Box::new(w),
                segmenter: Box::new(s),
                depth: Box::new(d),
            }
        }
        Implementation::Perturbed(config) => {
            use crate::perturb;
            let (l, w, sg, d) = oracle_modules(truth);
            // Eval frames are numbered by their order in the split; one seed
            // serves every split.
            Modules {
                litter: perturb::litter(Box::new(l), config, 0),
                wall_objects: perturb::wall_objects(Box::new(w), config, 0),
                segmenter: perturb::segmenter(Box::new(sg), config, 0),
                depth: perturb::depth(Box::new(d), config, 0),
            }
        }
        Implementation::Learned {
            models,
            depth,
            segmenter,
        } => {
            let set = crate::learned::open(models, 1)?;
            Modules {
                litter: Box::new(set.litter()?),
                wall_objects: Box::new(set.wall_objects()?),
                segmenter: Box::new(set.segmenter(segmenter)?),
                depth: Box::new(set.depth(depth)?),
            }
        }
    })
}

fn load_frame(split_dir: &Path, id: &str) -> Result<StoredFrame> {
    use crate::dump;
    let p = |sub: &str| split_dir.join(sub).join(format!("{id}.png"));
    let rgb = dump::load_rgb(&p("rgb"))?;
    let prev = dump::load_rgb(&p("prev"))?;
    let depth = dump::load_depth_mm16(&p("depth"))?;
    let seg_img = image::open(p("seg"))
        .with_context(|| format!("reading {}", p("seg").display()))?
        .into_luma8();
    let (w, h) = seg_img.dimensions();
    let seg = Image::from_vec(w, h, seg_img.into_raw())?;
    let inst_img = image::open(p("instance"))
        .with_context(|| format!("reading {}", p("instance").display()))?
        .into_luma16();
    let (w, h) = inst_img.dimensions();
    let instance = Image::from_vec(w, h, inst_img.into_raw().into_iter().map(u32::from).collect())?;
    Ok((rgb, prev, depth, seg, instance))
}

/// RGB, previous RGB, depth, wall/floor/other labels and instance ids of a stored frame.
type StoredFrame = (
    navigator::RgbImage,
    navigator::RgbImage,
    DepthImage,
    Image<u8>,
    Image<u32>,
);

/// Scores `opts.implementation` on a dataset split.
pub fn evaluate(opts: &EvalOptions) -> Result<EvalReport> {
    let manifest: dataset::Manifest = serde_json::from_slice(
        &std::fs::read(opts.dataset.join("dataset.json"))
            .with_context(|| format!("{} is not a dataset (no dataset.json)", opts.dataset.display()))?,
    )
    .with_context(|| format!("parsing {}", opts.dataset.join("dataset.json").display()))?;
    if !manifest.complete {
        bail!(
            "{} is incomplete ({} of {} frames); finish it with `sim dataset --resume`",
            opts.dataset.display(),
            manifest.frames_written,
            manifest.frames_total
        );
    }
    let split_dir = opts.dataset.join(&opts.split);
    let mut ids = dataset::frame_ids(&split_dir)?;
    if let Some(n) = opts.limit {
        ids.truncate(n);
    }
    if ids.is_empty() {
        bail!("split `{}` of {} has no frames", opts.split, opts.dataset.display());
    }
    let truth: SharedTruth = crate::oracle::shared_truth();
    let mut m = modules(&opts.implementation, &truth)?;
    let mut litter_images = Vec::with_capacity(ids.len());
    let mut wall_images = Vec::with_capacity(ids.len());
    let mut confusion = ConfusionMatrix::new(3)?;
    let mut depth_acc = DepthAccumulator::new(DepthEvalConfig::default())?;
    let mut directions = DirectionAgreementAccumulator::new(10f32.to_radians());
    let mut slic = Slic::new(SlicParams::default());
    let mut sp = Superpixels::default();
    let (mut br_sum, mut ue_sum, mut sp_n) = (0.0, 0.0, 0usize);
    let pb = opts.progress.then(|| indicatif::ProgressBar::new(ids.len() as u64));
    let mut seg_pred = SegMask::default();
    let mut depth_pred = DepthImage::default();
    for (i, id) in ids.iter().enumerate() {
        let meta = dataset::read_meta(&split_dir, id)?;
        let (rgb, prev_rgb, depth, seg, instance) = load_frame(&split_dir, id)?;
        {
            let mut t = crate::oracle::lock(&truth);
            t.seq = i as u64;
            t.frame = truth_of(&meta, &rgb, &depth, &seg, &instance);
        }
        let camera = meta.camera();
        let frame = Frame {
            seq: i as u64,
            stamp_secs: 0.1 * i as f64,
            rgb,
            depth: None,
            intrinsics: camera.intrinsics,
            robot_from_camera: camera.robot_from_camera,
        };
        let prev = Frame {
            seq: i as u64,
            stamp_secs: 0.1 * i as f64 - 0.1,
            rgb: prev_rgb,
            ..frame.clone()
        };
        // Detection.
        let gt_l: Vec<GroundTruthBox> = meta
            .litter
            .iter()
            .map(|(c, b)| GroundTruthBox {
                bbox: navigator::perception::BoundingBox {
                    x_min: b.bbox[0],
                    y_min: b.bbox[1],
                    x_max: b.bbox[0] + b.bbox[2],
                    y_max: b.bbox[1] + b.bbox[3],
                },
                class: c.index(),
            })
            .collect();
        let gt_w: Vec<GroundTruthBox> = meta
            .wall_objects
            .iter()
            .map(|(c, b)| GroundTruthBox {
                bbox: navigator::perception::BoundingBox {
                    x_min: b.bbox[0],
                    y_min: b.bbox[1],
                    x_max: b.bbox[0] + b.bbox[2],
                    y_max: b.bbox[1] + b.bbox[3],
                },
                class: c.index(),
            })
            .collect();
        let dl = m.litter.detect(&frame)?;
        m.segmenter.segment(&frame, &mut seg_pred)?;
        let dw = m.wall_objects.detect(&frame, Some(&seg_pred))?;
        litter_images.push(EvalImage {
            ground_truth: gt_l,
            detections: index_detections(&dl, LitterClass::index),
        });
        wall_images.push(EvalImage {
            ground_truth: gt_w,
            detections: index_detections(&dw, WallObjectClass::index),
        });
        // Segmentation.
        let pred_u8 = Image::from_vec(
            seg_pred.width(),
            seg_pred.height(),
            seg_pred.pixels().iter().map(|c| *c as u8).collect(),
        )?;
        confusion.add_images(&seg, &pred_u8)?;
        // Depth.
        m.depth.estimate(&frame, Some(&prev), &mut depth_pred)?;
        depth_acc.add(&depth, &depth_pred)?;
        // Superpixels on the predicted depth, against the instance map.
        slic.segment(&depth_pred, None, &mut sp)?;
        br_sum += crate::metrics::superpixel::boundary_recall(&sp.labels, &instance, 2);
        ue_sum += crate::metrics::superpixel::undersegmentation_error(&sp.labels, &instance);
        sp_n += 1;
        // Free direction: the planner on the predicted depth vs the geometric ground truth.
        let robot_radius = if meta.robot == "hsr" { 0.215 } else { 0.176 };
        let mut free = FreeSpacePlanner::new(FreeSpaceConfig::default(), robot_radius);
        free.update(&depth_pred, &camera, &Pose2::IDENTITY, 0.0);
        let chosen = free.choose(&sp, &camera, &|_| 1.0).map(|f| f.bearing_rad);
        directions.add(chosen, meta.free_direction.map(|f| f.bearing_rad));
        if let Some(pb) = &pb {
            pb.set_position(i as u64 + 1);
        }
    }
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    let cfg = DetectionEvalConfig::default();
    let litter_names: Vec<&str> = LitterClass::ALL.iter().map(|c| c.name()).collect();
    let wall_names: Vec<&str> = WallObjectClass::ALL.iter().map(|c| c.name()).collect();
    Ok(EvalReport {
        dataset: manifest.name,
        split: opts.split.clone(),
        implementation: format!("{:?}", opts.implementation),
        frames: ids.len(),
        litter_detection: evaluate_detections(&litter_images, &litter_names, &cfg)?,
        wall_object_detection: evaluate_detections(&wall_images, &wall_names, &cfg)?,
        segmentation: SegmentationRow {
            pixel_accuracy: confusion.pixel_accuracy().unwrap_or(f64::NAN),
            wall_iou: confusion.iou(SegClass::Wall as usize).unwrap_or(f64::NAN),
            floor_iou: confusion.iou(SegClass::Floor as usize).unwrap_or(f64::NAN),
            mean_iou: confusion.mean_iou().unwrap_or(f64::NAN),
            mean_f1: confusion.mean_f1().unwrap_or(f64::NAN),
        },
        depth: depth_acc.report(),
        superpixels: SuperpixelRow {
            boundary_recall: br_sum / sp_n.max(1) as f64,
            undersegmentation_error: ue_sum / sp_n.max(1) as f64,
            frames: sp_n,
        },
        free_direction: directions.report(),
    })
}

fn pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:6.2}", 100.0 * x))
        .unwrap_or_else(|| "     -".into())
}

impl EvalReport {
    /// Tables in the papers' shapes.
    pub fn tables(&self) -> String {
        let mut s = format!(
            "{} frames of `{}` ({} split), implementation {}\n\n",
            self.frames, self.dataset, self.split, self.implementation
        );
        let l = &self.litter_detection;
        s += "Litter detection (cf. sweeping paper, Table 4: mAP %)\n  class      AP@0.5  AP@0.5(07)  COCO AP   GT\n";
        for c in &l.classes {
            s += &format!(
                "  {:<9} {}   {}    {}  {:>5}\n",
                c.name,
                pct(c.ap_voc),
                pct(c.ap_voc07),
                pct(c.coco_ap),
                c.gt_count
            );
        }
        s += &format!(
            "  mAP       {}   {}    {}\n\n",
            pct(l.map_voc),
            pct(l.map_voc07),
            pct(l.coco_ap)
        );
        let d = &self.depth.pixel_weighted;
        s += "Depth estimation (cf. sweeping paper, Table 6)\n  d<1.25  d<1.25^2  d<1.25^3    RMS     Rel   log10\n";
        match d {
            Some(d) => {
                s += &format!(
                    "  {:.3}    {:.3}     {:.3}    {:.3}   {:.3}   {:.3}\n\n",
                    d.d1, d.d2, d.d3, d.rms_m, d.abs_rel, d.log10
                )
            }
            None => s += "  (no valid pixels)\n\n",
        }
        let g = &self.segmentation;
        s += &format!(
            "Wall/floor segmentation (cf. wall-following paper, Table 3, %)\n  pixel accuracy  wall IoU  floor IoU  mean IoU  mean F1\n  {:>13.2}  {:>8.2}  {:>9.2}  {:>8.2}  {:>7.2}\n\n",
            100.0 * g.pixel_accuracy,
            100.0 * g.wall_iou,
            100.0 * g.floor_iou,
            100.0 * g.mean_iou,
            100.0 * g.mean_f1
        );
        let w = &self.wall_object_detection;
        s += "Wall-object detection (cf. wall-following paper, Tables 2 and 4, %, score >= 0.5, IoU 0.5)\n  class               precision  recall      F1   AP@0.5   GT\n";
        for c in &w.classes {
            s += &format!(
                "  {:<19} {}   {}  {}   {}  {:>4}\n",
                c.name,
                pct(c.precision),
                pct(c.recall),
                pct(c.f1),
                pct(c.ap_voc),
                c.gt_count
            );
        }
        s += &format!(
            "  mean                {}   {}  {}   {}\n\n",
            pct(w.mean_precision),
            pct(w.mean_recall),
            pct(w.mean_f1),
            pct(w.map_voc)
        );
        s += &format!(
            "Superpixels on the estimated depth: boundary recall {:.3}, undersegmentation error {:.3}\n",
            self.superpixels.boundary_recall, self.superpixels.undersegmentation_error
        );
        let f = &self.free_direction;
        s += &format!(
            "Free direction vs geometric ground truth ({} frames scored): within 5/10/20 deg {} / {} / {} %, mean error {} deg\n",
            f.scored_frames,
            pct(f.within_5_deg),
            pct(f.within_10_deg),
            pct(f.within_20_deg),
            f.mean_abs_error_deg
                .map(|e| format!("{e:.1}"))
                .unwrap_or_else(|| "-".into())
        );
        s
    }
}
