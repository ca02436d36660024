//! Learned perception: the perception traits answered by ONNX networks
//! through `ort`.
//!
//! The backend is process-wide. By default it is `tract` (pure Rust, nothing
//! to install); a launcher may install ONNX Runtime instead by handing its
//! API table to [`ort::set_api`] *before* the first model is created (the
//! simulator does this for `--onnxruntime <libonnxruntime.so>`). Like the
//! rest of the navigator, this module reads no files: model bytes and their
//! manifest entries are handed in by the caller, which on a robot is its
//! launcher and in the simulator `sim::learned`.
//!
//! Every model is checked when loaded — input name and shape, output names
//! and shapes, class count against the manifest — by running it once on a
//! blank image, so a mismatched file is a clear error, never a panic
//! during inference. Contracts: `tools/train/CONTRACT.md`.

pub mod preprocess;
pub mod ssd;

use std::sync::OnceLock;

use ort::session::Session;
use ort::value::TensorRef;
use serde::{Deserialize, Serialize};

use crate::frame::Frame;
use crate::image::DepthImage;
use crate::perception::{
    BoundingBox, DepthEstimator, Detection, LitterClass, LitterDetector, PerceptionError, SegClass, SegMask,
    WallFloorSegmenter, WallObjectClass, WallObjectDetector,
};
use ssd::{Anchor, AnchorLevel};

/// What a model is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelTask {
    LitterDetector,
    WallObjectDetector,
    Segmenter,
    Depth,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputSpec {
    pub name: String,
    /// `[1, channels, height, width]`.
    pub shape: [usize; 4],
}

/// One entry of `assets/models/manifest.json` (fields the runtime needs;
/// the rest — provenance, evaluation tables — is kept as `extra`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelSpec {
    pub name: String,
    pub file: String,
    pub sha256: String,
    pub task: ModelTask,
    pub input: InputSpec,
    pub outputs: Vec<String>,
    #[serde(default)]
    pub classes: Vec<String>,
    #[serde(default)]
    pub anchors: Vec<AnchorLevel>,
    #[serde(default)]
    pub score_threshold: Option<f32>,
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelManifest {
    pub models: Vec<ModelSpec>,
}

impl ModelManifest {
    pub fn parse(text: &str) -> Result<ModelManifest, LearnedError> {
        serde_json::from_str(text).map_err(|e| LearnedError::Manifest(e.to_string()))
    }

    pub fn get(&self, name: &str) -> Option<&ModelSpec> {
        self.models.iter().find(|m| m.name == name)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LearnedError {
    #[error("model manifest: {0}")]
    Manifest(String),
    #[error("model `{model}`: {reason}")]
    Invalid { model: String, reason: String },
    #[error("inference backend: {0}")]
    Backend(String),
}

fn invalid(model: &str, reason: impl Into<String>) -> LearnedError {
    LearnedError::Invalid {
        model: model.to_string(),
        reason: reason.into(),
    }
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
/// Whether this module installed tract as the process's backend.
static TRACT_BACKEND: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Installs the tract backend unless another one was installed first, and
/// returns the shared environment.
fn environment() -> Result<&'static ort::environment::Environment, LearnedError> {
    ENVIRONMENT
        .get_or_init(|| {
            // Returns false when a backend (e.g. ONNX Runtime) is already set: that one stays.
            let tract = ort::set_api(ort_tract::api());
            TRACT_BACKEND.store(tract, std::sync::atomic::Ordering::SeqCst);
            ort::init().with_name("cleanbot").build().map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| LearnedError::Backend(e.clone()))
}

/// At most a few hundred printable characters of a backend's message
/// (which may quote the file's bytes).
fn printable(message: &str) -> String {
    let clean: String = message
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .take(300)
        .collect();
    clean.trim().to_string()
}

/// A model built by tract, ready to run.
type VettedPlan = std::sync::Arc<tract_onnx::prelude::TypedRunnableModel>;

/// Builds the model through tract directly, as ort-tract would, before
/// ort-tract does. Within ort-tract tract runs behind `extern "C"`
/// functions, where a panic on malformed bytes (or an error message holding
/// a NUL byte) aborts the process; here it is caught and becomes an error
/// naming the model. The plan is returned to be run once with
/// [`vet_run`] before ort-tract first runs the model.
fn vet_build(spec: &ModelSpec, bytes: &[u8]) -> Result<VettedPlan, LearnedError> {
    use tract_onnx::prelude::*;
    let built = std::panic::catch_unwind(|| -> TractResult<VettedPlan> {
        tract_onnx::onnx()
            .model_for_read(&mut &bytes[..])?
            .into_optimized()?
            .into_runnable()
    });
    vetted(spec, built)
}

/// Runs a vetted plan once on zeros of the manifest's input shape.
fn vet_run(spec: &ModelSpec, plan: &VettedPlan) -> Result<(), LearnedError> {
    use tract_onnx::prelude::*;
    let shape = spec.input.shape.to_vec();
    let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> TractResult<()> {
        let mut state = tract_onnx::tract_core::plan::SimpleState::new(plan)?;
        let outputs = state.run(tvec![Tensor::zero::<f32>(&shape)?.into()])?;
        // ort views an empty output through a dangling pointer.
        if outputs.iter().any(|t| t.len() == 0) {
            return Err(tract_onnx::prelude::TractError::msg("an output is empty"));
        }
        Ok(())
    }));
    vetted(spec, run)
}

fn vetted<T>(spec: &ModelSpec, r: std::thread::Result<tract_onnx::prelude::TractResult<T>>) -> Result<T, LearnedError> {
    match r {
        Ok(Ok(t)) => Ok(t),
        Ok(Err(e)) => Err(invalid(
            &spec.name,
            format!("not a loadable ONNX model: {}", printable(&format!("{e:#}"))),
        )),
        Err(_) => Err(invalid(
            &spec.name,
            "not a loadable ONNX model: tract failed on it (see the message above)",
        )),
    }
}

/// A loaded, checked network.
pub struct OnnxModel {
    spec: ModelSpec,
    session: Session,
}

impl std::fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxModel").field("name", &self.spec.name).finish()
    }
}

/// Raw outputs of one inference, copied out of the session.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outputs {
    pub tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
}

impl Outputs {
    pub fn get(&self, name: &str) -> Option<(&[usize], &[f32])> {
        self.tensors
            .iter()
            .find(|t| t.0 == name)
            .map(|t| (t.1.as_slice(), t.2.as_slice()))
    }
}

impl OnnxModel {
    /// Creates a session from model bytes and checks it against its spec and
    /// the task's expected output shapes.
    pub fn load(spec: &ModelSpec, bytes: &[u8], intra_threads: usize) -> Result<OnnxModel, LearnedError> {
        let env = environment()?;
        let name = &spec.name;
        let [batch, channels, height, width] = spec.input.shape;
        if batch != 1 || !(1..=4).contains(&channels) || !(8..=2048).contains(&height) || !(8..=2048).contains(&width) {
            return Err(invalid(
                name,
                format!(
                    "input must be [1, 1..=4 channels, 8..=2048 rows, 8..=2048 columns], manifest says {:?}",
                    spec.input.shape
                ),
            ));
        }
        let vetted_plan = if TRACT_BACKEND.load(std::sync::atomic::Ordering::SeqCst) {
            Some(vet_build(spec, bytes)?)
        } else {
            None
        };
        // The optimisation level must be set explicitly: tract (through
        // ort-tract) otherwise runs the unoptimised graph, 10-20x slower.
        let session = Session::builder(env)
            .map_err(|e| LearnedError::Backend(e.to_string()))?
            .with_optimization_level(ort::session::builder::GraphOptimizationLevel::All)
            .map_err(|e| LearnedError::Backend(e.to_string()))?
            .with_intra_threads(intra_threads.max(1))
            .map_err(|e| LearnedError::Backend(e.to_string()))?
            .commit_from_memory(bytes)
            .map_err(|e| {
                invalid(
                    name,
                    format!("not a loadable ONNX model: {}", printable(&e.to_string())),
                )
            })?;
        let inputs = session.inputs();
        if inputs.len() != 1 || inputs[0].name() != spec.input.name {
            let names: Vec<&str> = inputs.iter().map(|i| i.name()).collect();
            return Err(invalid(
                name,
                format!("expected one input `{}`, the model has {names:?}", spec.input.name),
            ));
        }
        if let Some(shape) = inputs[0].dtype().tensor_shape() {
            let dims: Vec<i64> = shape.iter().copied().collect();
            let want: Vec<i64> = spec.input.shape.iter().map(|d| *d as i64).collect();
            if dims.len() != 4 || dims.iter().zip(&want).any(|(d, w)| *d > 0 && d != w) {
                return Err(invalid(
                    name,
                    format!("input shape {dims:?} differs from the manifest's {want:?}"),
                ));
            }
        }
        let outputs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
        if let Some(missing) = spec.outputs.iter().find(|o| !outputs.contains(&o.as_str())) {
            return Err(invalid(
                name,
                format!("has no output `{missing}` (outputs: {outputs:?})"),
            ));
        }
        let mut model = OnnxModel {
            spec: spec.clone(),
            session,
        };
        if let Some(plan) = &vetted_plan {
            vet_run(spec, plan)?;
        }
        let [_, c, h, w] = spec.input.shape;
        // The model is dropped if its first run panics inside the backend's
        // Rust side, so no broken state outlives the unwind.
        let probe = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| model.run(&vec![0.0; c * h * w])))
            .map_err(|_| invalid(name, "not a usable ONNX model: the backend failed on its first run"))??;
        for out in &spec.outputs {
            if probe.get(out).is_none() {
                let names: Vec<&str> = probe.tensors.iter().map(|t| t.0.as_str()).collect();
                return Err(invalid(name, format!("has no output `{out}` (outputs: {names:?})")));
            }
        }
        Ok(model)
    }

    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// `(channels, height, width)` of the input.
    pub fn input_chw(&self) -> (usize, usize, usize) {
        let s = self.spec.input.shape;
        (s[1], s[2], s[3])
    }

    /// Runs on one NCHW input of the manifest's shape.
    pub fn run(&mut self, input: &[f32]) -> Result<Outputs, LearnedError> {
        let s = self.spec.input.shape;
        if input.len() != s.iter().product::<usize>() {
            return Err(invalid(
                &self.spec.name,
                format!("input of {} values for shape {s:?}", input.len()),
            ));
        }
        let shape = [s[0] as i64, s[1] as i64, s[2] as i64, s[3] as i64];
        let tensor = TensorRef::from_array_view((shape, input)).map_err(|e| LearnedError::Backend(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs![self.spec.input.name.as_str() => tensor])
            .map_err(|e| invalid(&self.spec.name, format!("inference failed: {e}")))?;
        let mut out = Outputs::default();
        for name in &self.spec.outputs {
            let Some(v) = outputs.get(name) else {
                continue;
            };
            // An empty tensor has no data to view (ort would view a dangling pointer).
            if v.dtype().tensor_shape().is_some_and(|s| s.contains(&0)) {
                return Err(invalid(&self.spec.name, format!("output `{name}` is empty")));
            }
            let (shape, data) = v
                .try_extract_tensor::<f32>()
                .map_err(|e| invalid(&self.spec.name, format!("output `{name}` is not an f32 tensor: {e}")))?;
            let dims: Vec<usize> = shape.iter().map(|d| (*d).max(0) as usize).collect();
            out.tensors.push((name.clone(), dims, data.to_vec()));
        }
        Ok(out)
    }
}

fn expect_shape(model: &OnnxModel, out: &Outputs, name: &str, want: &[usize]) -> Result<(), LearnedError> {
    match out.get(name) {
        Some((dims, _)) if dims == want => Ok(()),
        Some((dims, _)) => Err(invalid(
            &model.spec.name,
            format!("output `{name}` has shape {dims:?}, expected {want:?}"),
        )),
        None => Err(invalid(&model.spec.name, format!("has no output `{name}`"))),
    }
}

fn check_task(spec: &ModelSpec, task: ModelTask) -> Result<(), LearnedError> {
    if spec.task != task {
        return Err(invalid(
            &spec.name,
            format!("is a {:?} model, a {task:?} is needed here", spec.task),
        ));
    }
    Ok(())
}

fn to_perception(module: &str, e: LearnedError) -> PerceptionError {
    PerceptionError::Backend {
        module: module.to_string(),
        reason: e.to_string(),
    }
}

/// An SSD detector over a class list `C`.
#[derive(Debug)]
struct Ssd<C> {
    model: OnnxModel,
    anchors: Vec<Anchor>,
    classes: Vec<C>,
    score_threshold: f32,
    nms_iou: f32,
    input: Vec<f32>,
    planes: [Vec<f32>; 3],
}

impl<C: Copy> Ssd<C> {
    fn new(
        spec: &ModelSpec,
        bytes: &[u8],
        threads: usize,
        task: ModelTask,
        expected: &[(C, &str)],
    ) -> Result<Self, LearnedError> {
        check_task(spec, task)?;
        let names: Vec<&str> = expected.iter().map(|(_, n)| *n).collect();
        if spec.classes != names {
            return Err(invalid(
                &spec.name,
                format!(
                    "classes {:?} differ from the expected {} classes {names:?}",
                    spec.classes,
                    names.len()
                ),
            ));
        }
        if spec.anchors.is_empty() {
            return Err(invalid(&spec.name, "the manifest lists no anchors"));
        }
        if let Some(i) = spec.anchors.iter().position(|l| l.subpixel == 0) {
            return Err(invalid(
                &spec.name,
                format!("anchor level {i}: `subpixel` must be at least 1 (sub-positions per cell and axis)"),
            ));
        }
        let model = OnnxModel::load(spec, bytes, threads)?;
        let anchors = ssd::anchors(&spec.anchors);
        let (c, h, w) = model.input_chw();
        if c != 3 {
            return Err(invalid(
                &spec.name,
                format!("a detector takes 3 input channels, the manifest says {c}"),
            ));
        }
        let mut s = Ssd {
            model,
            anchors,
            classes: expected.iter().map(|(c, _)| *c).collect(),
            score_threshold: spec.score_threshold.unwrap_or(0.5),
            nms_iou: 0.45,
            input: Vec::new(),
            planes: Default::default(),
        };
        let probe = s.model.run(&vec![0.0; 3 * h * w])?;
        let a = s.anchors.len();
        expect_shape(&s.model, &probe, "cls_logits", &[1, a, s.classes.len() + 1])?;
        expect_shape(&s.model, &probe, "box_deltas", &[1, a, 4])?;
        Ok(s)
    }

    fn detect(&mut self, frame: &Frame, module: &str) -> Result<Vec<Detection<C>>, PerceptionError> {
        let (_, h, w) = self.model.input_chw();
        preprocess::image_tensor(&frame.rgb, None, w, h, &mut self.planes, &mut self.input);
        let input = std::mem::take(&mut self.input);
        let out = self.model.run(&input).map_err(|e| to_perception(module, e));
        self.input = input;
        let out = out?;
        let (Some((_, logits)), Some((_, deltas))) = (out.get("cls_logits"), out.get("box_deltas")) else {
            return Err(PerceptionError::Backend {
                module: module.into(),
                reason: "missing outputs".into(),
            });
        };
        let cands = ssd::postprocess(
            logits,
            deltas,
            &self.anchors,
            self.classes.len(),
            self.score_threshold,
            self.nms_iou,
            100,
        );
        let sx = frame.rgb.width() as f32 / w as f32;
        let sy = frame.rgb.height() as f32 / h as f32;
        let (fw, fh) = (frame.rgb.width() as f32, frame.rgb.height() as f32);
        Ok(cands
            .into_iter()
            .filter_map(|c| {
                let b = BoundingBox {
                    x_min: (c.bbox.x_min * sx).clamp(0.0, fw),
                    y_min: (c.bbox.y_min * sy).clamp(0.0, fh),
                    x_max: (c.bbox.x_max * sx).clamp(0.0, fw),
                    y_max: (c.bbox.y_max * sy).clamp(0.0, fh),
                };
                (b.area() > 0.0).then(|| Detection {
                    bbox: b,
                    class: self.classes[c.class],
                    score: c.score,
                })
            })
            .collect())
    }
}

/// The litter detector network (SSD-style, paper / peel / rubbish).
#[derive(Debug)]
pub struct LearnedLitterDetector(Ssd<LitterClass>);

impl LearnedLitterDetector {
    pub fn new(spec: &ModelSpec, bytes: &[u8], threads: usize) -> Result<Self, LearnedError> {
        let classes: Vec<(LitterClass, &str)> = LitterClass::ALL.iter().map(|c| (*c, c.name())).collect();
        Ok(Self(Ssd::new(
            spec,
            bytes,
            threads,
            ModelTask::LitterDetector,
            &classes,
        )?))
    }
}

impl LitterDetector for LearnedLitterDetector {
    fn name(&self) -> &str {
        "learned"
    }

    fn detect(&mut self, frame: &Frame) -> Result<Vec<Detection<LitterClass>>, PerceptionError> {
        self.0.detect(frame, "learned litter detector")
    }
}

/// The wall-object and obstacle detector (SSD-MobileNet-style, 8 classes).
/// As in the wall-following paper, detections are kept only where they sit
/// on the segmented wall or floor: at least `min_wall_floor_share` of the
/// box's pixels are wall or floor (objects hang on the wall or stand on the floor).
#[derive(Debug)]
pub struct LearnedWallObjectDetector {
    ssd: Ssd<WallObjectClass>,
    pub min_wall_floor_share: f32,
}

impl LearnedWallObjectDetector {
    pub fn new(spec: &ModelSpec, bytes: &[u8], threads: usize) -> Result<Self, LearnedError> {
        let classes: Vec<(WallObjectClass, &str)> = WallObjectClass::ALL.iter().map(|c| (*c, c.name())).collect();
        Ok(Self {
            ssd: Ssd::new(spec, bytes, threads, ModelTask::WallObjectDetector, &classes)?,
            min_wall_floor_share: 0.1,
        })
    }
}

impl WallObjectDetector for LearnedWallObjectDetector {
    fn name(&self) -> &str {
        "learned"
    }

    fn detect(
        &mut self,
        frame: &Frame,
        segmentation: Option<&SegMask>,
    ) -> Result<Vec<Detection<WallObjectClass>>, PerceptionError> {
        let mut d = self.ssd.detect(frame, "learned wall-object detector")?;
        if let Some(seg) = segmentation.filter(|s| s.same_size(&frame.rgb)) {
            self.filter_by_segmentation(&mut d, seg);
        }
        Ok(d)
    }

    fn filters_after_detection(&self) -> bool {
        true
    }

    /// Keeps boxes with at least `min_wall_floor_share` of wall or floor pixels.
    fn filter_by_segmentation(&self, d: &mut Vec<Detection<WallObjectClass>>, seg: &SegMask) {
        let min_share = self.min_wall_floor_share;
        d.retain(|det| {
            let b = det.bbox;
            let (x0, x1) = (b.x_min as u32, (b.x_max as u32).min(seg.width()));
            let (y0, y1) = (b.y_min as u32, (b.y_max as u32).min(seg.height()));
            let (mut n, mut on) = (0u32, 0u32);
            for v in (y0..y1).step_by(2) {
                for u in (x0..x1).step_by(2) {
                    n += 1;
                    if matches!(seg.get(u, v), Some(SegClass::Wall | SegClass::Floor)) {
                        on += 1;
                    }
                }
            }
            n == 0 || on as f32 >= min_share * n as f32
        });
    }
}

/// The wall/floor segmenter (FCN-style).
#[derive(Debug)]
pub struct LearnedSegmenter {
    model: OnnxModel,
    input: Vec<f32>,
    planes: [Vec<f32>; 3],
    scratch: Vec<f32>,
}

impl LearnedSegmenter {
    pub fn new(spec: &ModelSpec, bytes: &[u8], threads: usize) -> Result<Self, LearnedError> {
        check_task(spec, ModelTask::Segmenter)?;
        let model = OnnxModel::load(spec, bytes, threads)?;
        let (c, h, w) = model.input_chw();
        if c != 3 {
            return Err(invalid(
                &spec.name,
                format!("the segmenter takes 3 channels, the manifest says {c}"),
            ));
        }
        let mut s = Self {
            model,
            input: Vec::new(),
            planes: Default::default(),
            scratch: Vec::new(),
        };
        let probe = s.model.run(&vec![0.0; 3 * h * w])?;
        expect_shape(&s.model, &probe, "logits", &[1, 3, h, w])?;
        Ok(s)
    }
}

impl WallFloorSegmenter for LearnedSegmenter {
    fn name(&self) -> &str {
        "learned"
    }

    fn segment(&mut self, frame: &Frame, out: &mut SegMask) -> Result<(), PerceptionError> {
        let module = "learned segmenter";
        let (_, h, w) = self.model.input_chw();
        preprocess::image_tensor(&frame.rgb, None, w, h, &mut self.planes, &mut self.input);
        let input = std::mem::take(&mut self.input);
        let res = self.model.run(&input).map_err(|e| to_perception(module, e));
        self.input = input;
        let out_t = res?;
        let (_, logits) = out_t.get("logits").ok_or_else(|| PerceptionError::Backend {
            module: module.into(),
            reason: "missing `logits`".into(),
        })?;
        let label = |c: usize| match c {
            0 => SegClass::Other,
            1 => SegClass::Wall,
            _ => SegClass::Floor,
        };
        preprocess::upsample_logits_argmax(
            logits,
            3,
            w,
            h,
            frame.rgb.width(),
            frame.rgb.height(),
            label,
            out,
            &mut self.scratch,
        );
        Ok(())
    }
}

/// Monocular depth: RGB only, or RGB-Delta (the previous frame's luminance
/// difference as a 4th channel).
#[derive(Debug)]
pub struct LearnedDepth {
    model: OnnxModel,
    rgb_delta: bool,
    input: Vec<f32>,
    planes: [Vec<f32>; 3],
    /// The last frame's resized planes and its (seq, stamp, size): with
    /// RGB-Delta they are the next frame's "previous" planes.
    last_planes: [Vec<f32>; 3],
    last_key: Option<(u64, u64, u32, u32)>,
}

impl LearnedDepth {
    pub fn new(spec: &ModelSpec, bytes: &[u8], threads: usize) -> Result<Self, LearnedError> {
        check_task(spec, ModelTask::Depth)?;
        let model = OnnxModel::load(spec, bytes, threads)?;
        let (c, h, w) = model.input_chw();
        let rgb_delta = match c {
            3 => false,
            4 => true,
            _ => {
                return Err(invalid(
                    &spec.name,
                    format!("depth takes 3 (RGB) or 4 (RGB-Delta) channels, not {c}"),
                ));
            }
        };
        let mut s = Self {
            model,
            rgb_delta,
            input: Vec::new(),
            planes: Default::default(),
            last_planes: Default::default(),
            last_key: None,
        };
        let probe = s.model.run(&vec![0.0; c * h * w])?;
        expect_shape(&s.model, &probe, "depth", &[1, 1, h, w])?;
        Ok(s)
    }

    pub fn is_rgb_delta(&self) -> bool {
        self.rgb_delta
    }
}

impl DepthEstimator for LearnedDepth {
    fn name(&self) -> &str {
        if self.rgb_delta {
            "learned_rgb_delta"
        } else {
            "learned_rgb"
        }
    }

    fn uses_previous_frame(&self) -> bool {
        self.rgb_delta
    }

    fn estimate(
        &mut self,
        frame: &Frame,
        previous: Option<&Frame>,
        out: &mut DepthImage,
    ) -> Result<(), PerceptionError> {
        let module = "learned depth";
        let (_, h, w) = self.model.input_chw();
        let key = |f: &Frame| (f.seq, f.stamp_secs.to_bits(), f.rgb.width(), f.rgb.height());
        preprocess::rgb_planes(&frame.rgb, w, h, &mut self.planes);
        if self.rgb_delta {
            // Without a previous frame (the very first one) the delta channel is zero.
            match previous {
                Some(p) if self.last_key == Some(key(p)) => {}
                Some(p) => preprocess::rgb_planes(&p.rgb, w, h, &mut self.last_planes),
                None => self.last_planes.clone_from(&self.planes),
            }
            preprocess::tensor_from_planes(&self.planes, Some(&self.last_planes), &mut self.input);
            std::mem::swap(&mut self.planes, &mut self.last_planes);
            self.last_key = Some(key(frame));
        } else {
            preprocess::tensor_from_planes(&self.planes, None, &mut self.input);
        }
        let input = std::mem::take(&mut self.input);
        let res = self.model.run(&input).map_err(|e| to_perception(module, e));
        self.input = input;
        let o = res?;
        let (_, d) = o.get("depth").ok_or_else(|| PerceptionError::Backend {
            module: module.into(),
            reason: "missing `depth`".into(),
        })?;
        preprocess::upsample_depth(d, w, h, frame.rgb.width(), frame.rgb.height(), out);
        for v in out.pixels_mut() {
            if !v.is_finite() || *v < 0.0 {
                *v = 0.0;
            }
        }
        Ok(())
    }
}
