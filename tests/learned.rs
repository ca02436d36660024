//! Learned perception plumbing with tiny fixture networks
//! (`tests/data/models`, made by `tools/train/make_test_models.py`):
//! loading, checksum/shape/class validation with clear errors, outputs
//! against ONNX Runtime's on a fixed input, and the perception traits.

use std::path::{Path, PathBuf};

use navigator::learned::OnnxModel;
use navigator::perception::{DepthEstimator, LitterDetector, SegMask, WallFloorSegmenter};
use navigator::{CameraIntrinsics, Frame, RgbImage};
use sim::learned::{ModelError, ModelSet};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/models")
}

fn set() -> ModelSet {
    sim::learned::open(&fixtures(), 1).unwrap_or_else(|e| panic!("{e}"))
}

/// `x[i] = ((37 i) mod 101) / 100`, as in the fixture script.
fn fixed_input(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 37) % 101) as f32 / 100.0).collect()
}

fn reference() -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(fixtures().join("reference_outputs.json")).expect("reference")).expect("json")
}

/// The output `out_name`, checked to have the reference's shape.
fn output_with_shape<'a>(
    out: &'a navigator::learned::Outputs,
    file: &str,
    out_name: &str,
    reference: &serde_json::Value,
) -> &'a [f32] {
    let (shape, data) = out
        .get(out_name)
        .unwrap_or_else(|| panic!("{file}: no output {out_name}"));
    let want: Vec<usize> = reference["shape"]
        .as_array()
        .expect("shape")
        .iter()
        .map(|v| v.as_u64().unwrap_or(0) as usize)
        .collect();
    assert_eq!(shape, want.as_slice(), "{file}/{out_name} shape");
    data
}

fn check_against_reference(file: &str, name: &str, channels: usize) {
    let s = set();
    let (spec, bytes, _) = s.bytes(name).expect("model");
    let mut model = OnnxModel::load(&spec, &bytes, 1).unwrap_or_else(|e| panic!("{e}"));
    let out = model.run(&fixed_input(channels * 120 * 160)).expect("run");
    let r = reference();
    for (out_name, expected) in r[file].as_object().expect("outputs") {
        let data = output_with_shape(&out, file, out_name, expected);
        let sum: f64 = data.iter().map(|v| f64::from(*v)).sum();
        let ref_sum = expected["sum"].as_f64().expect("sum");
        assert!(
            (sum - ref_sum).abs() < 1e-3 * (1.0 + ref_sum.abs()),
            "{file}/{out_name}: sum {sum} vs {ref_sum}"
        );
        for (i, v) in expected["first"].as_array().expect("first").iter().enumerate() {
            let v = v.as_f64().expect("value");
            assert!(
                (f64::from(data[i]) - v).abs() < 1e-4,
                "{file}/{out_name}[{i}]: {} vs {v}",
                data[i]
            );
        }
    }
}

#[test]
fn fixture_networks_match_onnx_runtime_outputs() {
    check_against_reference("tiny_litter.onnx", "litter_ssd", 3);
    check_against_reference("tiny_segmenter.onnx", "wall_floor_fcn", 3);
    check_against_reference("tiny_depth4.onnx", "depth_rgbd", 4);
}

fn frame(w: u32, h: u32) -> Frame {
    let px = (0..w * h)
        .map(|i| [(i % 251) as u8, (i * 7 % 253) as u8, (i * 13 % 241) as u8])
        .collect();
    Frame {
        seq: 0,
        stamp_secs: 0.0,
        rgb: RgbImage::from_vec(w, h, px).expect("size"),
        depth: None,
        intrinsics: CameraIntrinsics::from_hfov(w, h, 1.0),
        robot_from_camera: navigator::geometry::robot_from_camera_pan_tilt(glam::Vec3::new(0.0, 0.0, 0.3), 0.0, 0.0),
    }
}

#[test]
fn perception_traits_map_outputs_back_to_the_frame() {
    let s = set();
    for (w, h) in [(160, 120), (320, 240), (250, 190)] {
        let f = frame(w, h);
        let mut det = s.litter().expect("litter");
        for d in det.detect(&f).expect("detect") {
            assert!(d.bbox.x_min >= 0.0 && d.bbox.x_max <= w as f32 && d.bbox.y_min >= 0.0 && d.bbox.y_max <= h as f32);
            assert!(d.score >= 0.3 && d.score <= 1.0);
        }
        let mut seg = s.segmenter("wall_floor_fcn").expect("segmenter");
        let mut mask = SegMask::default();
        seg.segment(&f, &mut mask).expect("segment");
        assert_eq!(mask.dimensions(), (w, h));
        let mut depth = s.depth("depth_rgbd").expect("depth");
        assert!(depth.uses_previous_frame());
        let mut out = navigator::DepthImage::default();
        depth.estimate(&f, Some(&f), &mut out).expect("depth");
        assert_eq!(out.dimensions(), (w, h));
        assert!(
            out.pixels().iter().all(|d| *d >= 0.3 && d.is_finite()),
            "softplus + 0.3 is at least 0.3"
        );
        // The first frame has no predecessor: the delta channel is zero, and it still works.
        depth
            .estimate(&f, None, &mut out)
            .expect("depth without previous frame");
    }
}

fn expect_err(r: Result<impl std::fmt::Debug, ModelError>, phrases: &[&str]) {
    let e = r.expect_err("should fail");
    let msg = e.to_string();
    for p in phrases {
        assert!(msg.contains(p), "expected `{p}` in: {msg}");
    }
}

#[test]
fn bad_models_fail_with_clear_errors() {
    let s = set();
    // Eight classes in the manifest, a 3-class network.
    expect_err(s.wall_objects(), &["tiny_litter.onnx", "cls_logits", "[1, 40, 9]"]);
    // A 4-channel network declared with 3 channels.
    expect_err(s.depth("depth_rgb"), &["tiny_depth4.onnx", "input"]);
    // Not an ONNX file at all.
    expect_err(s.segmenter("corrupt"), &["corrupt.onnx", "not a loadable ONNX model"]);
    // Checksum mismatch.
    expect_err(s.segmenter("bad_checksum"), &["tiny_segmenter.onnx", "sha256"]);
    // Unknown model name and missing folder.
    expect_err(
        s.depth("depth_nonexistent"),
        &[
            "manifest",
            "depth_nonexistent",
            "it lists `litter_ssd`, `wall_objects_ssd`, `wall_floor_fcn`",
        ],
    );
    // Anchor sub-positions: at least one per cell.
    let (mut spec, bytes, _) = s.bytes("litter_ssd").unwrap_or_else(|e| panic!("{e}"));
    spec.anchors[0].subpixel = 0;
    let e = navigator::learned::LearnedLitterDetector::new(&spec, &bytes, 1).expect_err("subpixel 0");
    assert!(e.to_string().contains("`subpixel` must be at least 1"), "{e}");
    let missing = sim::learned::open(Path::new("/nonexistent/models"), 1).expect_err("no manifest");
    assert!(
        missing.to_string().contains("/nonexistent/models/manifest.json"),
        "{missing}"
    );
}

// ------------------------------------------------------------ shipped models

fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models")
}

/// Every network in `assets/models` loads (checksum, shapes, classes) and,
/// through tract, reproduces the outputs ONNX Runtime gave on a fixed input
/// (`tools/train/record_reference.py`).
#[test]
fn shipped_models_load_and_match_recorded_outputs() {
    let set = sim::learned::open(&shipped_dir(), 1).unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<&str> = set.manifest.models.iter().map(|m| m.name.as_str()).collect();
    for required in [
        sim::learned::LITTER,
        sim::learned::WALL_OBJECTS,
        sim::learned::SEGMENTER,
        sim::learned::SWEEP_SEGMENTER,
        sim::learned::DEPTH_RGB,
        sim::learned::DEPTH_RGB_DELTA,
    ] {
        assert!(names.contains(&required), "assets/models lacks {required}: {names:?}");
    }
    // The perception wrappers accept them (class counts, channels).
    set.litter().unwrap_or_else(|e| panic!("{e}"));
    set.wall_objects().unwrap_or_else(|e| panic!("{e}"));
    set.segmenter(sim::learned::SEGMENTER).unwrap_or_else(|e| panic!("{e}"));
    set.segmenter(sim::learned::SWEEP_SEGMENTER)
        .unwrap_or_else(|e| panic!("{e}"));
    set.depth(sim::learned::DEPTH_RGB).unwrap_or_else(|e| panic!("{e}"));
    set.depth(sim::learned::DEPTH_RGB_DELTA)
        .unwrap_or_else(|e| panic!("{e}"));

    let reference: serde_json::Value = serde_json::from_slice(
        &std::fs::read(shipped_dir().join("reference_outputs.json")).expect("assets/models/reference_outputs.json"),
    )
    .expect("reference json");
    for name in &names {
        let (spec, bytes, path) = set.bytes(name).unwrap_or_else(|e| panic!("{e}"));
        let mut model = OnnxModel::load(&spec, &bytes, 1).unwrap_or_else(|e| panic!("{e}"));
        let n: usize = spec.input.shape.iter().product();
        let out = model.run(&fixed_input(n)).unwrap_or_else(|e| panic!("{e}"));
        let file = path
            .file_name()
            .and_then(|f| f.to_str())
            .unwrap_or_default()
            .to_string();
        let expected = reference[&file]
            .as_object()
            .unwrap_or_else(|| panic!("no reference outputs for {file}: rerun tools/train/record_reference.py"));
        for (out_name, want) in expected {
            let data = output_with_shape(&out, &file, out_name, want);
            let abs_sum: f64 = data.iter().map(|v| f64::from(v.abs())).sum();
            let want_abs = want["abs_sum"].as_f64().expect("abs_sum");
            assert!(
                (abs_sum - want_abs).abs() <= 1e-4 * want_abs.max(1.0),
                "{file}/{out_name}: sum |x| {abs_sum} vs {want_abs}"
            );
            let idx = want["index"].as_array().expect("index");
            let vals = want["values"].as_array().expect("values");
            for (i, v) in idx.iter().zip(vals) {
                let (i, v) = (i.as_u64().unwrap_or(0) as usize, v.as_f64().unwrap_or(f64::NAN));
                let got = f64::from(data[i]);
                assert!(
                    (got - v).abs() <= 1e-3 * (1.0 + v.abs()),
                    "{file}/{out_name}[{i}]: tract {got} vs ONNX Runtime {v}"
                );
            }
        }
    }
}

/// `sim bench models --against DIR` pairs each network with the same-named
/// one of another folder (the same files here: the same outputs, a ratio
/// near 1 however the host's speed drifts), and `--per-op` accounts for a
/// run's time by tract operator.
#[test]
fn model_benches_pair_folders_and_profile_operators() {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-runs/bench_models");
    let rows =
        sim::bench::models(&out, &shipped_dir(), Some(&shipped_dir()), 1, true).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(rows.len(), set_names(&shipped_dir()).len());
    for r in &rows {
        assert!(r.error.is_none(), "{}: {:?}", r.model, r.error);
        let a = r.against.as_ref().unwrap_or_else(|| panic!("{}: not paired", r.model));
        assert_eq!(
            a.output_checksum, r.output_checksum,
            "{}: same file, other outputs",
            r.model
        );
        assert!(r.median_ms > 0.0 && a.median_ms > 0.0, "{r:?}");
        // The same network twice: the paired ratio is 1 up to timing noise.
        assert!(a.median_ratio > 0.2 && a.median_ratio < 5.0, "{r:?}");
    }
    let profiles = sim::bench::models_per_op(&out, &shipped_dir(), true).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(profiles.len(), rows.len());
    for p in &profiles {
        let share: f64 = p.ops.iter().map(|o| o.share).sum();
        assert!((share - 1.0).abs() < 1e-9, "{}: shares sum to {share}", p.model);
        assert!(
            p.ops.iter().any(|o| o.name.contains("MatMul")),
            "{}: {:?}",
            p.model,
            p.ops
        );
        assert!(!p.nodes.is_empty() && p.nodes.len() <= 10, "{}", p.model);
        assert!(p.nodes.windows(2).all(|w| w[0].ms_per_run >= w[1].ms_per_run));
    }
    assert!(out.join("models_profile_tract.json").is_file());
}

fn set_names(dir: &Path) -> Vec<String> {
    let set = sim::learned::open(dir, 1).unwrap_or_else(|e| panic!("{e}"));
    set.manifest.models.iter().map(|m| m.name.clone()).collect()
}

/// The shipped networks, scored by the metrics library on a split generated
/// afresh (`assets/datasets/check.toml`: random scenes from a seed the
/// training never used), stay above floors. The floors sit below the figures
/// recorded in the manifest (measured on 2000-frame test splits) by the
/// spread a 96-frame split shows; see assets/models/README.md.
#[test]
fn shipped_models_score_above_floors_on_a_fresh_split() {
    use std::sync::atomic::AtomicBool;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let spec = sim::dataset::DatasetSpec::from_file(&root.join("assets/datasets/check.toml"))
        .unwrap_or_else(|e| panic!("{e}"));
    let dir = root.join("target/test-runs/shipped_models_check");
    let _ = std::fs::remove_dir_all(&dir);
    sim::dataset::generate(&spec, &dir, false, false, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{e:#}"));
    let score = |depth: &str, segmenter: &str| {
        sim::eval::evaluate(&sim::eval::EvalOptions {
            dataset: dir.clone(),
            split: "test".into(),
            implementation: sim::eval::Implementation::Learned {
                models: shipped_dir(),
                depth: depth.into(),
                segmenter: segmenter.into(),
            },
            limit: None,
            progress: false,
        })
        .unwrap_or_else(|e| panic!("{e:#}"))
    };
    let abs_rel = |r: &sim::eval::EvalReport| r.depth.pixel_weighted.as_ref().map_or(f64::INFINITY, |m| m.abs_rel);
    let r = score(sim::learned::DEPTH_RGB_DELTA, sim::learned::SEGMENTER);
    eprintln!("{}", r.tables());
    let floors = Floors::shipped();
    let litter_map = r.litter_detection.map_voc.unwrap_or(0.0);
    let wall_f1 = r.wall_object_detection.mean_f1.unwrap_or(0.0);
    let depth_rel = abs_rel(&r);
    assert!(
        litter_map >= floors.litter_map,
        "litter mAP@0.5 {litter_map:.3} < {}",
        floors.litter_map
    );
    assert!(
        wall_f1 >= floors.wall_f1,
        "wall-object mean F1 {wall_f1:.3} < {}",
        floors.wall_f1
    );
    floors.check_segmentation(sim::learned::SEGMENTER, &r.segmentation);
    assert!(
        depth_rel <= floors.depth_abs_rel,
        "RGB-Delta depth AbsRel {depth_rel:.3} > {}",
        floors.depth_abs_rel
    );
    // The RGB-only depth network, beside the sweeps' segmenter.
    let r = score(sim::learned::DEPTH_RGB, sim::learned::SWEEP_SEGMENTER);
    eprintln!("{}", r.tables());
    let rgb_rel = abs_rel(&r);
    assert!(
        rgb_rel <= floors.depth_abs_rel,
        "RGB depth AbsRel {rgb_rel:.3} > {}",
        floors.depth_abs_rel
    );
    floors.check_segmentation(sim::learned::SWEEP_SEGMENTER, &r.segmentation);
}

struct Floors {
    litter_map: f64,
    wall_f1: f64,
    seg_pixel_acc: f64,
    seg_wall_iou: f64,
    depth_abs_rel: f64,
}

impl Floors {
    fn check_segmentation(&self, model: &str, m: &sim::eval::SegmentationRow) {
        assert!(
            m.pixel_accuracy >= self.seg_pixel_acc,
            "{model}: segmentation pixel accuracy {:.3} < {}",
            m.pixel_accuracy,
            self.seg_pixel_acc
        );
        assert!(
            m.wall_iou >= self.seg_wall_iou,
            "{model}: wall IoU {:.3} < {}",
            m.wall_iou,
            self.seg_wall_iou
        );
    }

    /// Set about 0.05-0.1 below what the shipped models score on the check
    /// split (measured: litter mAP 0.703, wall-object mean F1 0.709, pixel
    /// accuracy 0.954, wall IoU 0.934, `wall_floor_fcn_doorways` 0.952 and
    /// 0.930, RGB-Delta AbsRel 0.336, RGB 0.355; see
    /// assets/models/README.md), so a retrained or broken model, or a
    /// pre/post-processing regression, fails while split noise does not.
    fn shipped() -> Floors {
        Floors {
            litter_map: 0.65,
            wall_f1: 0.62,
            seg_pixel_acc: 0.93,
            seg_wall_iou: 0.90,
            depth_abs_rel: 0.45,
        }
    }
}
