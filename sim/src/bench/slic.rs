//! `sim bench slic`: speed and quality of the navigator's SLIC against
//! scikit-image's `slic` on the same rendered depth images.
//!
//! 1. Renders a fixed set of views (poses spread over `worlds/office.toml`
//!    and `worlds/flat.toml`, TurtleBot2 camera at its mounted pan/tilt) at
//!    every requested resolution, keeping the exact depth and the instance map
//!    as ground truth segmentation.
//! 2. Writes each depth as a 16-bit millimetre PNG (`depth/<id>.png`) and a
//!    `manifest.json` describing the images and parameters. Both sides segment
//!    the depth read back from these PNGs, so they see identical input.
//! 3. Times [`navigator::slic::Slic`] on one thread: one warm-up call, then
//!    `repetitions` calls per image; the per-image figure is the median, the
//!    per-resolution figure the median of the per-image medians.
//! 4. Runs `tools/slic_skimage.py --manifest manifest.json`, which applies the
//!    same feature scaling, runs `skimage.segmentation.slic` with the same
//!    `K`, compactness and iteration count, and writes its label maps
//!    (`skimage/<id>.npy`) and timings (`skimage/timings.json`).
//! 5. Scores both label maps with the same code ([`crate::metrics::superpixel`])
//!    against the instance map: boundary recall with a 2 px tolerance (the
//!    tolerance customary on BSDS-sized images, Achanta et al. 2012; about
//!    0.5-1 % of the diagonal here), corrected undersegmentation error and
//!    achievable segmentation accuracy.
//! 6. Writes `slic_bench.json`, prints a table and returns the report.
//!
//! Without Python or scikit-image the bench still reports our numbers and
//! says that the comparison was skipped and how to install it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use navigator::Pose2;
use navigator::image::{DepthImage, Image};
use navigator::slic::{INVALID_DEPTH_FEATURE, Slic, SlicParams, Superpixels};
use serde::{Deserialize, Serialize};

use crate::metrics::superpixel::{achievable_segmentation_accuracy, boundary_recall, undersegmentation_error};
use crate::render::{CameraView, Gpu, Renderer};
use crate::robot::RobotSpec;
use crate::world::World;

/// Boundary-recall tolerance, pixels (Chebyshev).
pub const BOUNDARY_TOLERANCE_PX: u32 = 2;

/// How to install the reference side.
pub const INSTALL_HINT: &str = "pip install -r tools/requirements-bench.txt";

/// Options of [`run`].
#[derive(Clone, Debug, PartialEq)]
pub struct SlicBenchOptions {
    /// Where the PNGs, manifest, label maps and `slic_bench.json` go.
    pub out_dir: PathBuf,
    /// `(width, height)` pairs, pixels.
    pub resolutions: Vec<(u32, u32)>,
    /// Number of views (the first ten are fixed poses; more cycle through
    /// them with turned headings).
    pub views: usize,
    /// Timed calls per image (after one warm-up call), on both sides.
    pub repetitions: usize,
    /// `K`.
    pub num_superpixels: usize,
    /// `m`, as in [`SlicParams::compactness`].
    pub compactness: f32,
    /// Python interpreter; `None`: `python3` from `PATH`.
    pub python: Option<PathBuf>,
    /// Folder with `office.toml` and `flat.toml` (default: the built-in worlds).
    pub worlds_dir: PathBuf,
    /// The scikit-image runner.
    pub script: PathBuf,
}

impl Default for SlicBenchOptions {
    fn default() -> Self {
        let p = SlicParams::default();
        Self {
            out_dir: PathBuf::from("bench_out/slic"),
            resolutions: vec![(160, 120), (320, 240)],
            views: 10,
            repetitions: 20,
            num_superpixels: p.num_superpixels,
            compactness: p.compactness,
            python: None,
            worlds_dir: crate::assets::built_in_path("worlds"),
            script: super::checkout().join("tools/slic_skimage.py"),
        }
    }
}

/// Scores of one method on one image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageScore {
    pub median_ms: f64,
    pub boundary_recall: f64,
    pub undersegmentation_error: f64,
    pub achievable_segmentation_accuracy: f64,
    pub segments: usize,
}

/// One image of the bench.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageResult {
    pub id: String,
    pub world: String,
    pub view: usize,
    pub width_px: u32,
    pub height_px: u32,
    /// Ground-truth segments (instances, void included) in the image.
    pub ground_truth_segments: usize,
    pub ours: ImageScore,
    pub skimage: Option<ImageScore>,
}

/// Means over the images of one resolution (time: median of medians).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// Median over images of the per-image median time.
    pub median_ms: f64,
    pub mean_boundary_recall: f64,
    pub mean_undersegmentation_error: f64,
    pub mean_achievable_segmentation_accuracy: f64,
    pub mean_segments: f64,
}

/// Summary of one resolution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResolutionSummary {
    pub width_px: u32,
    pub height_px: u32,
    pub images: usize,
    pub ours: MethodSummary,
    pub skimage: Option<MethodSummary>,
    /// scikit-image's median time over ours (> 1: ours is faster).
    pub speed_ratio: Option<f64>,
}

/// Whether the scikit-image side ran.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum ReferenceStatus {
    Ran {
        skimage_version: String,
        numpy_version: String,
        python_version: String,
        /// How the parameters were matched (the per-image compactness passed
        /// to skimage is in `skimage/timings.json`).
        note: String,
    },
    Skipped {
        reason: String,
        install_hint: String,
    },
}

/// Parameters both sides used.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchParams {
    pub num_superpixels: usize,
    pub compactness: f32,
    pub iterations: u32,
    pub min_size_factor: f32,
    pub depth_scale_m: f32,
    pub invalid_depth_feature: f32,
    pub repetitions: usize,
    pub boundary_tolerance_px: u32,
}

/// Everything [`run`] measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlicBenchReport {
    pub params: BenchParams,
    pub renderer: String,
    pub resolutions: Vec<ResolutionSummary>,
    pub images: Vec<ImageResult>,
    pub reference: ReferenceStatus,
}

/// One camera pose of the bench.
#[derive(Clone, Copy, Debug)]
struct ViewSpec {
    world: &'static str,
    x_m: f64,
    y_m: f64,
    yaw_rad: f64,
}

/// Fixed poses: open floor, furniture, walls and doorways at various ranges.
const VIEWS: [ViewSpec; 10] = [
    ViewSpec {
        world: "office",
        x_m: 2.6,
        y_m: 2.2,
        yaw_rad: 0.0,
    },
    ViewSpec {
        world: "office",
        x_m: 1.0,
        y_m: 1.0,
        yaw_rad: 0.8,
    },
    ViewSpec {
        world: "office",
        x_m: 5.0,
        y_m: 4.0,
        yaw_rad: -2.4,
    },
    ViewSpec {
        world: "office",
        x_m: 3.0,
        y_m: 1.0,
        yaw_rad: 2.0,
    },
    ViewSpec {
        world: "office",
        x_m: 4.5,
        y_m: 2.5,
        yaw_rad: -0.6,
    },
    ViewSpec {
        world: "flat",
        x_m: 2.0,
        y_m: 3.0,
        yaw_rad: 0.0,
    },
    ViewSpec {
        world: "flat",
        x_m: 6.0,
        y_m: 2.0,
        yaw_rad: std::f64::consts::FRAC_PI_2,
    },
    ViewSpec {
        world: "flat",
        x_m: 2.0,
        y_m: 4.5,
        yaw_rad: 1.9,
    },
    ViewSpec {
        world: "flat",
        x_m: 8.5,
        y_m: 1.0,
        yaw_rad: 2.5,
    },
    ViewSpec {
        world: "flat",
        x_m: 1.0,
        y_m: 1.2,
        yaw_rad: -0.9,
    },
];

fn view_spec(i: usize) -> ViewSpec {
    let base = VIEWS[i % VIEWS.len()];
    let turn = (i / VIEWS.len()) as f64 * 2.399_963; // golden angle
    ViewSpec {
        yaw_rad: navigator::geometry::wrap_angle(base.yaw_rad + turn),
        ..base
    }
}

#[derive(Debug, Serialize, Deserialize)]
struct ManifestImage {
    id: String,
    world: String,
    view: usize,
    width: u32,
    height: u32,
    depth_png: String,
}

#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    version: u32,
    num_superpixels: usize,
    compactness: f32,
    max_num_iter: u32,
    min_size_factor: f32,
    depth_scale_m: f32,
    invalid_feature: f32,
    repetitions: usize,
    /// Relative to the manifest's folder.
    output_dir: String,
    images: Vec<ManifestImage>,
}

#[derive(Debug, Deserialize)]
struct PyImage {
    id: String,
    median_ms: f64,
    labels_npy: String,
}

#[derive(Debug, Deserialize)]
struct PyTimings {
    skimage_version: String,
    numpy_version: String,
    python_version: String,
    images: Vec<PyImage>,
}

/// A rendered image with its ground truth, as segmented by both sides.
struct BenchImage {
    meta: ManifestImage,
    depth: DepthImage,
    truth: Image<u32>,
}

/// Runs the bench; see the module documentation.
pub fn run(opts: &SlicBenchOptions) -> Result<SlicBenchReport> {
    if opts.resolutions.is_empty() || opts.views == 0 || opts.repetitions == 0 {
        bail!("slic bench needs at least one resolution, one view and one repetition");
    }
    let params = SlicParams {
        num_superpixels: opts.num_superpixels,
        compactness: opts.compactness,
        ..SlicParams::default()
    };
    let depth_dir = opts.out_dir.join("depth");
    std::fs::create_dir_all(&depth_dir).with_context(|| format!("creating {}", depth_dir.display()))?;

    let (images, renderer) = render_images(opts, &depth_dir)?;
    let manifest = Manifest {
        version: 1,
        num_superpixels: params.num_superpixels,
        compactness: params.compactness,
        max_num_iter: params.iterations,
        min_size_factor: params.min_size_factor,
        depth_scale_m: params.depth_scale_m,
        invalid_feature: INVALID_DEPTH_FEATURE,
        repetitions: opts.repetitions,
        output_dir: "skimage".into(),
        images: images
            .iter()
            .map(|i| ManifestImage {
                id: i.meta.id.clone(),
                world: i.meta.world.clone(),
                view: i.meta.view,
                width: i.meta.width,
                height: i.meta.height,
                depth_png: i.meta.depth_png.clone(),
            })
            .collect(),
    };
    let manifest_path = opts.out_dir.join("manifest.json");
    crate::dump::write_atomic(&manifest_path, &serde_json::to_vec_pretty(&manifest)?)?;

    // Our side, single-threaded.
    let ours_dir = opts.out_dir.join("ours");
    std::fs::create_dir_all(&ours_dir).with_context(|| format!("creating {}", ours_dir.display()))?;
    let mut slic = Slic::new(params);
    let mut out = Superpixels::default();
    let mut results = Vec::with_capacity(images.len());
    for img in &images {
        slic.segment(&img.depth, None, &mut out)
            .with_context(|| format!("segmenting {}", img.meta.id))?;
        let mut times_ms = Vec::with_capacity(opts.repetitions);
        for _ in 0..opts.repetitions {
            let t = Instant::now();
            slic.segment(&img.depth, None, &mut out)
                .with_context(|| format!("segmenting {}", img.meta.id))?;
            times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        write_npy_labels(&ours_dir.join(format!("{}.npy", img.meta.id)), &out.labels)?;
        results.push(ImageResult {
            id: img.meta.id.clone(),
            world: img.meta.world.clone(),
            view: img.meta.view,
            width_px: img.meta.width,
            height_px: img.meta.height,
            ground_truth_segments: count_labels(&img.truth),
            ours: score(&out.labels, &img.truth, median(&mut times_ms), out.len()),
            skimage: None,
        });
    }

    // Reference side.
    let reference = match run_reference(opts, &manifest_path) {
        Ok(py) => {
            let by_id: std::collections::HashMap<&str, &PyImage> =
                py.images.iter().map(|i| (i.id.as_str(), i)).collect();
            for (img, res) in images.iter().zip(results.iter_mut()) {
                let p = by_id
                    .get(img.meta.id.as_str())
                    .with_context(|| format!("skimage timings lack image {}", img.meta.id))?;
                let path = opts.out_dir.join(&manifest.output_dir).join(&p.labels_npy);
                let labels = read_npy_labels(&path)?;
                if !labels.same_size(&img.truth) {
                    bail!(
                        "{}: skimage labels are {}x{}, the image is {}x{}",
                        path.display(),
                        labels.width(),
                        labels.height(),
                        img.truth.width(),
                        img.truth.height()
                    );
                }
                res.skimage = Some(score(&labels, &img.truth, p.median_ms, count_labels(&labels)));
            }
            ReferenceStatus::Ran {
                skimage_version: py.skimage_version,
                numpy_version: py.numpy_version,
                python_version: py.python_version,
                note: "skimage rescales its input to [0, 1] by min/max; the script divides the compactness by \
                       that range so that both sides minimise the same distance"
                    .into(),
            }
        }
        Err(e) => ReferenceStatus::Skipped {
            reason: format!("{e:#}"),
            install_hint: INSTALL_HINT.into(),
        },
    };

    let report = SlicBenchReport {
        params: BenchParams {
            num_superpixels: params.num_superpixels,
            compactness: params.compactness,
            iterations: params.iterations,
            min_size_factor: params.min_size_factor,
            depth_scale_m: params.depth_scale_m,
            invalid_depth_feature: INVALID_DEPTH_FEATURE,
            repetitions: opts.repetitions,
            boundary_tolerance_px: BOUNDARY_TOLERANCE_PX,
        },
        renderer,
        resolutions: opts
            .resolutions
            .iter()
            .map(|&(w, h)| summarise(&results, w, h))
            .collect(),
        images: results,
        reference,
    };
    let json_path = opts.out_dir.join("slic_bench.json");
    crate::dump::write_atomic(&json_path, &serde_json::to_vec_pretty(&report)?)?;
    println!("{}", report.table());
    println!("wrote {}", json_path.display());
    Ok(report)
}

impl SlicBenchReport {
    /// The human-readable summary `run` prints.
    pub fn table(&self) -> String {
        let p = &self.params;
        let mut s = format!(
            "SLIC bench: K={} m={} iterations={} min_size_factor={} depth_scale={} m, {} repetitions, \
             boundary recall within {} px (renderer: {})\n",
            p.num_superpixels,
            p.compactness,
            p.iterations,
            p.min_size_factor,
            p.depth_scale_m,
            p.repetitions,
            p.boundary_tolerance_px,
            self.renderer
        );
        s += &format!(
            "{:>9} {:>6} | {:>9} {:>9} {:>7} | {:>6} {:>6} | {:>6} {:>6} | {:>6} {:>6} | {:>6} {:>6}\n",
            "size",
            "images",
            "ours ms",
            "skim ms",
            "ratio",
            "BR",
            "BR sk",
            "UE",
            "UE sk",
            "ASA",
            "ASA sk",
            "segs",
            "segs sk"
        );
        let opt = |v: Option<f64>, prec: usize| v.map_or_else(|| "-".to_string(), |v| format!("{v:.prec$}"));
        for r in &self.resolutions {
            let sk = r.skimage.as_ref();
            s += &format!(
                "{:>9} {:>6} | {:>9.3} {:>9} {:>7} | {:>6.3} {:>6} | {:>6.4} {:>6} | {:>6.4} {:>6} | {:>6.1} {:>6}\n",
                format!("{}x{}", r.width_px, r.height_px),
                r.images,
                r.ours.median_ms,
                opt(sk.map(|m| m.median_ms), 3),
                r.speed_ratio.map_or_else(|| "-".to_string(), |v| format!("{v:.1}x")),
                r.ours.mean_boundary_recall,
                opt(sk.map(|m| m.mean_boundary_recall), 3),
                r.ours.mean_undersegmentation_error,
                opt(sk.map(|m| m.mean_undersegmentation_error), 4),
                r.ours.mean_achievable_segmentation_accuracy,
                opt(sk.map(|m| m.mean_achievable_segmentation_accuracy), 4),
                r.ours.mean_segments,
                opt(sk.map(|m| m.mean_segments), 1),
            );
        }
        match &self.reference {
            ReferenceStatus::Ran {
                skimage_version,
                numpy_version,
                python_version,
                ..
            } => {
                s += &format!(
                    "reference: scikit-image {skimage_version} (numpy {numpy_version}, Python {python_version}); \
                     ratio = skimage time / ours"
                );
            }
            ReferenceStatus::Skipped { reason, install_hint } => {
                s += &format!("scikit-image comparison SKIPPED: {reason}\n  to enable it: {install_hint} (then rerun)");
            }
        }
        s
    }
}

fn render_images(opts: &SlicBenchOptions, depth_dir: &Path) -> Result<(Vec<BenchImage>, String)> {
    let robot = RobotSpec::builtin("turtlebot2").context("turtlebot2 is a shipped robot")??;
    let gpu = Gpu::new()?;
    let renderer_name = gpu.adapter_summary();
    let mut worlds: Vec<(&'static str, Renderer)> = Vec::new();
    let mut images = Vec::new();
    for v in 0..opts.views {
        let spec = view_spec(v);
        if !worlds.iter().any(|(n, _)| *n == spec.world) {
            let path = opts.worlds_dir.join(format!("{}.toml", spec.world));
            let world = World::from_file(&path, 0).with_context(|| format!("loading {}", path.display()))?;
            worlds.push((spec.world, Renderer::new(gpu.clone(), &world)?));
        }
        let Some((_, renderer)) = worlds.iter_mut().find(|(n, _)| *n == spec.world) else {
            bail!("renderer for {} missing", spec.world);
        };
        let pose = Pose2::new(spec.x_m, spec.y_m, spec.yaw_rad);
        for &(w, h) in &opts.resolutions {
            let view = CameraView {
                intrinsics: robot.camera.intrinsics(w, h),
                world_from_camera: crate::sensor::world_from_robot(&pose)
                    * robot
                        .camera
                        .robot_from_camera(robot.camera.pan_rad, robot.camera.tilt_rad),
            };
            let frame = renderer.render(&view)?;
            let id = format!("{}_v{:02}_{}x{}", spec.world, v, w, h);
            let file = format!("{id}.png");
            let path = depth_dir.join(&file);
            crate::dump::save_depth_mm16(&path, &frame.depth)?;
            // Segment what the PNG holds (millimetre-quantised), as Python does.
            let depth = crate::dump::load_depth_mm16(&path)?;
            images.push(BenchImage {
                meta: ManifestImage {
                    id,
                    world: spec.world.into(),
                    view: v,
                    width: w,
                    height: h,
                    depth_png: format!("depth/{file}"),
                },
                depth,
                truth: frame.instance,
            });
        }
    }
    Ok((images, renderer_name))
}

fn run_reference(opts: &SlicBenchOptions, manifest: &Path) -> Result<PyTimings> {
    let python = opts.python.clone().unwrap_or_else(|| PathBuf::from("python3"));
    if !opts.script.exists() {
        bail!("the reference runner {} is missing", opts.script.display());
    }
    let output = Command::new(&python)
        .arg(&opts.script)
        .arg("--manifest")
        .arg(manifest)
        .env("OMP_NUM_THREADS", "1")
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .output()
        .with_context(|| format!("could not start {}", python.display()))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(6).collect();
        bail!(
            "{} {} exited with {}: {}",
            python.display(),
            opts.script.display(),
            output.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        );
    }
    let dir = manifest.parent().unwrap_or(Path::new("."));
    let path = dir.join("skimage/timings.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

fn score(labels: &Image<u32>, truth: &Image<u32>, median_ms: f64, segments: usize) -> ImageScore {
    ImageScore {
        median_ms,
        boundary_recall: boundary_recall(labels, truth, BOUNDARY_TOLERANCE_PX),
        undersegmentation_error: undersegmentation_error(labels, truth),
        achievable_segmentation_accuracy: achievable_segmentation_accuracy(labels, truth),
        segments,
    }
}

fn summarise(results: &[ImageResult], w: u32, h: u32) -> ResolutionSummary {
    let rs: Vec<&ImageResult> = results.iter().filter(|r| r.width_px == w && r.height_px == h).collect();
    let ours = method_summary(rs.iter().map(|r| r.ours));
    let skimage = if !rs.is_empty() && rs.iter().all(|r| r.skimage.is_some()) {
        Some(method_summary(rs.iter().filter_map(|r| r.skimage)))
    } else {
        None
    };
    ResolutionSummary {
        width_px: w,
        height_px: h,
        images: rs.len(),
        speed_ratio: skimage.map(|s| s.median_ms / ours.median_ms),
        ours,
        skimage,
    }
}

fn method_summary(scores: impl Iterator<Item = ImageScore>) -> MethodSummary {
    let scores: Vec<ImageScore> = scores.collect();
    let n = scores.len().max(1) as f64;
    let mean = |f: fn(&ImageScore) -> f64| scores.iter().map(f).sum::<f64>() / n;
    let mut times: Vec<f64> = scores.iter().map(|s| s.median_ms).collect();
    MethodSummary {
        median_ms: median(&mut times),
        mean_boundary_recall: mean(|s| s.boundary_recall),
        mean_undersegmentation_error: mean(|s| s.undersegmentation_error),
        mean_achievable_segmentation_accuracy: mean(|s| s.achievable_segmentation_accuracy),
        mean_segments: mean(|s| s.segments as f64),
    }
}

/// Median (mean of the middle two for an even count); `NaN` when empty.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn count_labels(labels: &Image<u32>) -> usize {
    let mut l = labels.pixels().to_vec();
    l.sort_unstable();
    l.dedup();
    l.len()
}

/// Writes labels as a 2-D NumPy `.npy` array of `<u4`, shape `(H, W)`.
pub fn write_npy_labels(path: &Path, labels: &Image<u32>) -> Result<()> {
    let mut header = format!(
        "{{'descr': '<u4', 'fortran_order': False, 'shape': ({}, {}), }}",
        labels.height(),
        labels.width()
    );
    // Magic (6) + version (2) + length (2) + header + newline, padded to 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&u16::try_from(header.len())?.to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for l in labels.pixels() {
        bytes.extend_from_slice(&l.to_le_bytes());
    }
    crate::dump::write_atomic(path, &bytes)?;
    Ok(())
}

/// Reads a 2-D NumPy `.npy` array of unsigned or signed 32/64-bit integers
/// (little endian, C order) as labels.
pub fn read_npy_labels(path: &Path) -> Result<Image<u32>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_npy_labels(&bytes).with_context(|| format!("parsing {}", path.display()))
}

fn parse_npy_labels(bytes: &[u8]) -> Result<Image<u32>> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        bail!("not a .npy file");
    }
    let (header_len, header_start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => bail!("unsupported .npy version {v}"),
    };
    let data_start = header_start + header_len;
    let header = bytes
        .get(header_start..data_start)
        .and_then(|h| std::str::from_utf8(h).ok())
        .context("truncated .npy header")?;
    let field = |key: &str| -> Result<&str> {
        let at = header
            .find(key)
            .with_context(|| format!("no {key} in .npy header {header}"))?;
        Ok(header[at + key.len()..]
            .trim_start()
            .trim_start_matches(':')
            .trim_start())
    };
    let descr = field("'descr'")?;
    let (size, signed) = if descr.starts_with("'<u4'") {
        (4, false)
    } else if descr.starts_with("'<i4'") {
        (4, true)
    } else if descr.starts_with("'<u8'") {
        (8, false)
    } else if descr.starts_with("'<i8'") {
        (8, true)
    } else {
        bail!("unsupported .npy dtype in {header}");
    };
    if !field("'fortran_order'")?.starts_with("False") {
        bail!("Fortran-ordered .npy arrays are not supported");
    }
    let shape = field("'shape'")?;
    let inner = shape
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .context("malformed .npy shape")?;
    let dims: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(str::parse)
        .collect::<Result<_, _>>()
        .context("malformed .npy shape")?;
    let [h, w] = dims[..] else {
        bail!("expected a 2-D array, got shape {dims:?}");
    };
    let data = bytes.get(data_start..).context("truncated .npy data")?;
    if data.len() != w * h * size {
        bail!("{} bytes of data for a {h}x{w} array of {size}-byte items", data.len());
    }
    let mut labels = Vec::with_capacity(w * h);
    for item in data.chunks_exact(size) {
        let v: i128 = match (size, signed) {
            (4, false) => i128::from(u32::from_le_bytes([item[0], item[1], item[2], item[3]])),
            (4, true) => i128::from(i32::from_le_bytes([item[0], item[1], item[2], item[3]])),
            (_, false) => i128::from(u64::from_le_bytes(item.try_into().context("item size")?)),
            (_, true) => i128::from(i64::from_le_bytes(item.try_into().context("item size")?)),
        };
        labels.push(u32::try_from(v).with_context(|| format!("label {v} does not fit in u32"))?);
    }
    Ok(Image::from_vec(u32::try_from(w)?, u32::try_from(h)?, labels)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(header.len() as u16).to_le_bytes());
        b.extend_from_slice(header.as_bytes());
        b.extend_from_slice(data);
        b
    }

    #[test]
    fn npy_labels_round_trip() {
        let img = Image::from_vec(3, 2, vec![0u32, 1, 2, 3, 4, 70000]).expect("size");
        let path = std::env::temp_dir().join(format!("slic_npy_{}.npy", std::process::id()));
        write_npy_labels(&path, &img).expect("write");
        assert_eq!(read_npy_labels(&path).expect("read"), img);
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn npy_labels_parse() {
        let data: Vec<u8> = [0u32, 1, 2, 3, 4, 5].iter().flat_map(|v| v.to_le_bytes()).collect();
        let img = parse_npy_labels(&npy("<u4", "(2, 3)", &data)).expect("parse");
        assert_eq!(img.dimensions(), (3, 2));
        assert_eq!(img.pixels(), &[0, 1, 2, 3, 4, 5]);
        let data: Vec<u8> = [7i64, 8].iter().flat_map(|v| v.to_le_bytes()).collect();
        let img = parse_npy_labels(&npy("<i8", "(1, 2)", &data)).expect("parse");
        assert_eq!(img.pixels(), &[7, 8]);
        assert!(parse_npy_labels(&npy("<f4", "(1, 1)", &[0; 4])).is_err());
        assert!(parse_npy_labels(&npy("<u4", "(2, 2)", &[0; 4])).is_err());
        assert!(parse_npy_labels(&npy("<u4", "(4,)", &[0; 16])).is_err());
        let neg: Vec<u8> = (-1i32).to_le_bytes().to_vec();
        assert!(parse_npy_labels(&npy("<i4", "(1, 1)", &neg)).is_err());
        assert!(parse_npy_labels(b"garbage").is_err());
    }

    #[test]
    fn median_and_views() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&mut []).is_nan());
        assert_eq!(view_spec(3).yaw_rad, VIEWS[3].yaw_rad);
        assert_ne!(view_spec(13).yaw_rad, VIEWS[3].yaw_rad);
    }
}
