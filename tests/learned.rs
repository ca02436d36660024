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
    ModelSet::open(&fixtures(), 1).unwrap_or_else(|e| panic!("{e}"))
}

/// `x[i] = ((37 i) mod 101) / 100`, as in the fixture script.
fn fixed_input(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i * 37) % 101) as f32 / 100.0).collect()
}

fn reference() -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(fixtures().join("reference_outputs.json")).expect("reference")).expect("json")
}

fn check_against_reference(file: &str, name: &str, channels: usize) {
    let s = set();
    let (spec, bytes, _) = s.bytes(name).expect("model");
    let mut model = OnnxModel::load(&spec, &bytes, 1).unwrap_or_else(|e| panic!("{e}"));
    let out = model.run(&fixed_input(channels * 120 * 160)).expect("run");
    let r = reference();
    for (out_name, expected) in r[file].as_object().expect("outputs") {
        let (shape, data) = out
            .get(out_name)
            .unwrap_or_else(|| panic!("{file}: no output {out_name}"));
        let want: Vec<usize> = expected["shape"]
            .as_array()
            .expect("shape")
            .iter()
            .map(|v| v.as_u64().unwrap_or(0) as usize)
            .collect();
        assert_eq!(shape, want.as_slice(), "{file}/{out_name} shape");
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
    expect_err(s.depth("depth_nonexistent"), &["manifest", "depth_nonexistent"]);
    let missing = ModelSet::open(Path::new("/nonexistent/models"), 1).expect_err("no manifest");
    assert!(
        missing.to_string().contains("/nonexistent/models/manifest.json"),
        "{missing}"
    );
}
