//! Evaluation metrics (`sim::metrics`): detection against the real reference
//! code (pycocotools, py-faster-rcnn's voc_eval; fixture written by
//! `tools/metrics_reference.py`), hand-computed segmentation and depth cases,
//! the free-direction ground truth on hand-made worlds, and perturbed-oracle
//! analytics. No GPU needed.

use std::path::Path;

use glam::Vec3;
use navigator::geometry::robot_from_camera_pan_tilt;
use navigator::image::Image;
use navigator::perception::{BoundingBox, Detection, SegClass};
use navigator::{CameraIntrinsics, CameraModel, Pose2};
use serde_json::Value;
use sim::metrics::depth::{DepthAccumulator, DepthEvalConfig, depth_metrics};
use sim::metrics::detection::{
    CocoParams, DetectionEvalConfig, EvalImage, GroundTruthBox, coco_class_eval, evaluate_detections, iou,
};
use sim::metrics::direction::{
    DEFAULT_BEARING_STEP_RAD, DirectionAgreementAccumulator, FreeSpaceProbe, most_open_bearing,
};
use sim::metrics::segmentation::ConfusionMatrix;
use sim::world::World;

const TOL: f64 = 1e-4;

fn data(name: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/metrics")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {}: {e}", path.display()))
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("expected a number, got {v}"))
}

fn close(ours: Option<f64>, reference: f64, what: &str) {
    let ours = ours.unwrap_or_else(|| panic!("{what}: ours is undefined, reference {reference}"));
    assert!(
        (ours - reference).abs() <= TOL,
        "{what}: ours {ours}, reference {reference} (diff {:e})",
        ours - reference
    );
}

fn fixture() -> (Vec<EvalImage>, Vec<String>) {
    let f = data("detection_fixture.json");
    let images: Vec<EvalImage> = serde_json::from_value(f["images"].clone()).expect("fixture images");
    let classes: Vec<String> = serde_json::from_value(f["classes"].clone()).expect("fixture classes");
    (images, classes)
}

#[test]
fn detection_matches_pycocotools_and_voc_eval() {
    let (images, classes) = fixture();
    let names: Vec<&str> = classes.iter().map(String::as_str).collect();
    let expected = data("detection_expected.json");
    let report = evaluate_detections(&images, &names, &DetectionEvalConfig::default()).expect("valid fixture");
    assert_eq!(report.images, images.len());

    // Pascal VOC at IoU 0.5, per class and mean.
    let voc = &expected["voc"];
    let per_class = voc["per_class"].as_array().expect("voc per_class");
    assert_eq!(per_class.len(), report.classes.len());
    for (row, exp) in report.classes.iter().zip(per_class) {
        assert_eq!(exp["class"].as_str(), Some(row.name.as_str()));
        assert_eq!(exp["gt_count"].as_u64(), Some(row.gt_count as u64), "{} gt", row.name);
        assert_eq!(
            exp["det_count"].as_u64(),
            Some(row.det_count as u64),
            "{} dets",
            row.name
        );
        close(row.ap_voc07, num(&exp["ap_voc07"]), &format!("{} VOC07 AP", row.name));
        close(row.ap_voc, num(&exp["ap_voc"]), &format!("{} VOC AP", row.name));
    }
    close(report.map_voc07, num(&voc["map_voc07"]), "VOC07 mAP");
    close(report.map_voc, num(&voc["map_voc"]), "VOC mAP");

    // COCO: the thresholds are pycocotools' own values, bit for bit.
    let coco = &expected["coco"];
    let params = CocoParams::default();
    // (Read from their repr strings: serde_json's default float parsing is
    // not correctly rounded, Rust's `str::parse` is.)
    let exact = |key: &str| -> Vec<f64> {
        coco[key]
            .as_array()
            .unwrap_or_else(|| panic!("{key}"))
            .iter()
            .map(|v| {
                v.as_str()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or_else(|| panic!("{key}: {v}"))
            })
            .collect()
    };
    let thr = exact("iou_thresholds_repr");
    let rec = exact("recall_thresholds_repr");
    assert_eq!(params.iou_thresholds, thr);
    assert_eq!(params.recall_thresholds, rec);
    assert_eq!(coco["max_dets"][2].as_u64(), Some(params.max_dets as u64));
    close(report.coco_ap, num(&coco["ap"]), "COCO AP");
    close(report.coco_ap50, num(&coco["ap50"]), "COCO AP50");
    close(report.coco_ap75, num(&coco["ap75"]), "COCO AP75");
    // stats[8]: AR@[.5:.95], area all, maxDets 100.
    close(report.coco_ar, num(&coco["stats"][8]), "COCO AR@100");
    for (row, exp) in report
        .classes
        .iter()
        .zip(coco["per_class"].as_array().expect("coco per_class"))
    {
        close(row.coco_ap, num(&exp["ap"]), &format!("{} COCO AP", row.name));
        close(row.coco_ap50, num(&exp["ap50"]), &format!("{} COCO AP50", row.name));
        close(row.coco_ap75, num(&exp["ap75"]), &format!("{} COCO AP75", row.name));
    }
    // The fixture's image with 105 peel detections: maxDets matters.
    let mut unlimited = params.clone();
    unlimited.max_dets = 1000;
    let peel = classes.iter().position(|c| c == "peel").expect("peel class");
    let cut = coco_class_eval(&images, peel, &params).expect("peel gt");
    let all = coco_class_eval(&images, peel, &unlimited).expect("peel gt");
    assert!(
        all.ar() > cut.ar(),
        "the two lowest-score hits only count without the cut"
    );

    // Shown with `--nocapture`.
    for (what, ours, reference) in [
        ("VOC07 mAP", report.map_voc07, &voc["map_voc07"]),
        ("VOC mAP", report.map_voc, &voc["map_voc"]),
        ("COCO AP", report.coco_ap, &coco["ap"]),
        ("COCO AP50", report.coco_ap50, &coco["ap50"]),
        ("COCO AP75", report.coco_ap75, &coco["ap75"]),
        ("COCO AR@100", report.coco_ar, &coco["stats"][8]),
    ] {
        let (ours, reference) = (ours.unwrap_or(f64::NAN), num(reference));
        println!(
            "{what:12} ours {ours:.12}  reference {reference:.12}  diff {:e}",
            ours - reference
        );
    }

    // The report serializes (NaN-free: undefined values are null).
    let json = serde_json::to_string(&report).expect("serialize");
    assert!(json.contains("\"map_voc\""));
}

fn bb(x0: f32, y0: f32, x1: f32, y1: f32) -> BoundingBox {
    BoundingBox {
        x_min: x0,
        y_min: y0,
        x_max: x1,
        y_max: y1,
    }
}

/// Perturbed oracle: every detection is its ground truth shifted right by
/// `s` pixels. For a box `w` wide and `h` high,
/// `IoU = (w - s) h / ((w + s) h) = (w - s) / (w + s)`. All boxes are 100 px
/// wide, so every detection has that IoU: VOC AP (a match needs `IoU > 0.5`)
/// is 1 or 0, and COCO AP is the share of the 10 thresholds the IoU reaches
/// (precision 1 at every recall point for those, 0 for the rest).
#[test]
fn shifted_oracle_gives_closed_form_ap() {
    let w = 100.0f32;
    for shift in [5.0f32, 10.0, 20.0, 30.0, 34.0, 40.0, 60.0] {
        let iou_closed = f64::from(w - shift) / f64::from(w + shift);
        let mut images = Vec::new();
        let mut score = 0.99f32;
        for k in 0..5 {
            let mut im = EvalImage::default();
            for j in 0..=(k % 3) {
                let class = (k + j) % 2;
                let (x, y) = (20.0 + 150.0 * j as f32, 30.0 + 10.0 * k as f32);
                let g = bb(x, y, x + w, y + 40.0 + 10.0 * j as f32);
                im.ground_truth.push(GroundTruthBox { bbox: g, class });
                let d = bb(g.x_min + shift, g.y_min, g.x_max + shift, g.y_max);
                assert!((iou(&d, &g) - iou_closed).abs() < 1e-12);
                im.detections.push(Detection { bbox: d, class, score });
                score -= 0.01;
            }
            images.push(im);
        }
        let r = evaluate_detections(&images, &["a", "b"], &DetectionEvalConfig::default()).expect("valid");
        let voc = if iou_closed > 0.5 { 1.0 } else { 0.0 };
        let reached = (0..10).filter(|k| 0.5 + 0.05 * f64::from(*k) <= iou_closed).count();
        let coco = reached as f64 / 10.0;
        for row in &r.classes {
            close(row.ap_voc, voc, &format!("shift {shift}: VOC AP of {}", row.name));
            // (11 x 1/11 sums to 1 + 1 ulp.)
            close(row.ap_voc07, voc, &format!("shift {shift}: VOC07 AP of {}", row.name));
            close(row.coco_ap, coco, &format!("shift {shift}: COCO AP of {}", row.name));
            assert_eq!(row.precision, Some(voc), "shift {shift}: precision");
            assert_eq!(row.recall, Some(voc), "shift {shift}: recall");
        }
        close(r.coco_ap, coco, &format!("shift {shift}: COCO AP"));
        close(r.coco_ap50, if iou_closed >= 0.5 { 1.0 } else { 0.0 }, "COCO AP50");
        close(r.coco_ap75, if iou_closed >= 0.75 { 1.0 } else { 0.0 }, "COCO AP75");
        close(r.map_voc, voc, "VOC mAP");
        close(r.mean_f1, voc, "mean F1");
    }
}

/// Precision / recall / F1 at a score threshold, worked by hand.
#[test]
fn precision_recall_f1_at_threshold() {
    // Class 0: GTs A, B; detections: hit A (0.9), duplicate of A (0.8), hit B (0.3).
    // Class 1: GT C; detection: miss (0.7).
    let a = bb(0.0, 0.0, 50.0, 50.0);
    let b = bb(100.0, 0.0, 150.0, 50.0);
    let c = bb(0.0, 100.0, 50.0, 150.0);
    let images = vec![EvalImage {
        ground_truth: vec![
            GroundTruthBox { bbox: a, class: 0 },
            GroundTruthBox { bbox: b, class: 0 },
            GroundTruthBox { bbox: c, class: 1 },
        ],
        detections: vec![
            Detection {
                bbox: a,
                class: 0,
                score: 0.9,
            },
            Detection {
                bbox: bb(2.0, 0.0, 50.0, 50.0),
                class: 0,
                score: 0.8,
            },
            Detection {
                bbox: b,
                class: 0,
                score: 0.3,
            },
            Detection {
                bbox: bb(300.0, 300.0, 350.0, 350.0),
                class: 1,
                score: 0.7,
            },
        ],
    }];
    let cfg = DetectionEvalConfig::default(); // score >= 0.5
    let r = evaluate_detections(&images, &["x", "y"], &cfg).expect("valid");
    // Class 0 at 0.5: kept 0.9 (TP) and 0.8 (FP): P 1/2, R 1/2, F1 1/2.
    let x = &r.classes[0];
    assert_eq!((x.true_positives, x.false_positives, x.false_negatives), (1, 1, 1));
    assert_eq!((x.precision, x.recall, x.f1), (Some(0.5), Some(0.5), Some(0.5)));
    // Class 1: one FP: P 0, R 0, F1 0.
    let y = &r.classes[1];
    assert_eq!((y.precision, y.recall, y.f1), (Some(0.0), Some(0.0), Some(0.0)));
    // Macro means 0.25; micro: TP 1, FP 2, GT 3 -> P 1/3, R 1/3.
    assert_eq!(
        (r.mean_precision, r.mean_recall, r.mean_f1),
        (Some(0.25), Some(0.25), Some(0.25))
    );
    close(r.micro_precision, 1.0 / 3.0, "micro precision");
    close(r.micro_recall, 1.0 / 3.0, "micro recall");
    // Class 0 AP (all detections): TP FP TP -> rec .5 .5 1, prec 1 .5 2/3:
    // all-point 0.5 * 1 + 0.5 * 2/3.
    close(x.ap_voc, 0.5 + 1.0 / 3.0, "class 0 VOC AP");
    // Lower the threshold: the 0.3 hit counts, P 2/3, R 1.
    let low = DetectionEvalConfig {
        score_threshold: 0.2,
        ..DetectionEvalConfig::default()
    };
    let r = evaluate_detections(&images, &["x", "y"], &low).expect("valid");
    close(r.classes[0].precision, 2.0 / 3.0, "precision at 0.2");
    close(r.classes[0].recall, 1.0, "recall at 0.2");
    close(r.classes[0].f1, 0.8, "F1 at 0.2");
}

/// Segmentation on a 4 x 3 wall/floor mask and a second image with an
/// ignore label.
#[test]
fn segmentation_hand_computed() {
    use SegClass::{Floor as F, Other as O, Wall as W};
    // ground truth        prediction
    //   W W W W             W W W O
    //   W W F F             W F F F
    //   F F F F             F F F F
    let gt = Image::from_vec(4, 3, vec![W, W, W, W, W, W, F, F, F, F, F, F]).expect("size");
    let pred = Image::from_vec(4, 3, vec![W, W, W, O, W, F, F, F, F, F, F, F]).expect("size");
    let mut m = ConfusionMatrix::new(3).expect("classes");
    m.add_masks(&gt, &pred).expect("same size");
    // Wall: 6 GT px, 4 right, 1 -> other, 1 -> floor. Floor: 6 GT px, all right.
    // Correct 10 of 12 -> accuracy 5/6.
    assert_eq!(m.pixel_accuracy(), Some(10.0 / 12.0));
    // Wall: TP 4, FP 0, FN 2 -> IoU 4/6, F1 8/10.
    // Floor: TP 6, FP 1, FN 0 -> IoU 6/7, F1 12/13.
    // Other: TP 0, FP 1, FN 0 -> IoU 0, F1 0 (it occurs in the prediction).
    assert_eq!(m.iou(1), Some(4.0 / 6.0));
    assert_eq!(m.iou(2), Some(6.0 / 7.0));
    assert_eq!(m.iou(0), Some(0.0));
    assert_eq!(m.f1(1), Some(0.8));
    assert_eq!(m.f1(2), Some(12.0 / 13.0));
    close(m.mean_iou(), (0.0 + 4.0 / 6.0 + 6.0 / 7.0) / 3.0, "mean IoU");
    close(m.mean_f1(), (0.0 + 0.8 + 12.0 / 13.0) / 3.0, "mean F1");

    // Second image as u8 labels with ignore index 255, two classes only:
    //   gt 1 1 255 2    pred 1 2 0 2  -> the ignored pixel is not counted.
    let gt2 = Image::from_vec(4, 1, vec![1u8, 1, 255, 2]).expect("size");
    let pred2 = Image::from_vec(4, 1, vec![1u8, 2, 0, 2]).expect("size");
    let mut m2 = ConfusionMatrix::new(3).expect("classes").with_ignore_index(255);
    m2.add_images(&gt2, &pred2).expect("valid");
    assert_eq!((m2.total_px(), m2.ignored_px()), (3, 1));
    // Class 0 occurs nowhere (the ignored pixel's prediction does not count): left out of the means.
    assert_eq!(m2.iou(0), None);
    // Wall TP 1 FN 1 -> 1/2; floor TP 1 FP 1 -> 1/2.
    assert_eq!(m2.mean_iou(), Some(0.5));
    // Accumulated over both images: wall TP 5, FP 0, FN 3 -> 5/8; floor TP 7, FP 2 -> 7/9.
    m.merge(&m2).expect("same classes");
    assert_eq!(m.iou(1), Some(5.0 / 8.0));
    assert_eq!(m.iou(2), Some(7.0 / 9.0));
    assert_eq!(m.pixel_accuracy(), Some(12.0 / 15.0));
    let report = m.report(&["other", "wall", "floor"]);
    assert_eq!((report.images, report.counted_px, report.ignored_px), (2, 15, 1));
    assert_eq!(report.classes[1].name, "wall");
    assert!(serde_json::to_string(&report).is_ok());
}

/// Depth metrics on a 2 x 2 image worked by hand.
#[test]
fn depth_hand_computed() {
    // gt  [1, 2, 4, 0(hole)], pred [1.2, 2, 2, 7]:
    // ratios 1.2, 1, 2 -> d1 2/3 (< 1.25), d2 2/3 (< 1.5625), d3 2/3 (< 1.953..).
    // AbsRel = (0.2/1 + 0 + 2/4) / 3 = 0.7 / 3.
    // RMS = sqrt((0.04 + 0 + 4) / 3).
    // log10 = (log10 1.2 + 0 + log10 2) / 3.
    let gt = Image::from_vec(2, 2, vec![1.0f32, 2.0, 4.0, 0.0]).expect("size");
    let pred = Image::from_vec(2, 2, vec![1.2f32, 2.0, 2.0, 7.0]).expect("size");
    let mut acc = DepthAccumulator::new(DepthEvalConfig::default()).expect("config");
    let m = acc.add(&gt, &pred).expect("same size").expect("valid px");
    let e = 1e-6; // 1.2 is not exact in f32
    assert_eq!(m.valid_px, 3);
    assert!((m.d1 - 2.0 / 3.0).abs() < e && (m.d2 - 2.0 / 3.0).abs() < e && (m.d3 - 2.0 / 3.0).abs() < e);
    assert!((m.abs_rel - 0.7 / 3.0).abs() < e);
    assert!((m.rms_m - (4.04f64 / 3.0).sqrt()).abs() < e);
    assert!((m.log10 - (1.2f64.log10() + 2f64.log10()) / 3.0).abs() < e);
    // The cap: ground truth beyond 10 m is excluded, predictions clamped.
    let m = depth_metrics(&[11.0, 5.0], &[11.0, 50.0], &DepthEvalConfig::default())
        .expect("sizes")
        .expect("valid px");
    assert_eq!(m.valid_px, 1);
    assert!((m.abs_rel - 1.0).abs() < e); // |5 - 10| / 5
}

/// Perturbed oracle: prediction = 1.1 x ground truth over an image with
/// holes and out-of-cap pixels gives AbsRel 0.1, d1 = 1, log10 = log10(1.1)
/// and RMS = 0.1 x RMS(gt) over the valid pixels.
#[test]
fn scaled_depth_oracle() {
    let (w, h) = (64u32, 48u32);
    let mut gt = Vec::with_capacity((w * h) as usize);
    for v in 0..h {
        for u in 0..w {
            let d = 0.5 + 8.5 * (u as f32 / (w - 1) as f32) * (0.3 + 0.7 * v as f32 / (h - 1) as f32);
            let hole = (u * 7 + v * 3) % 11 == 0;
            let far = u == 5 && v > 10; // beyond the cap
            gt.push(if hole {
                0.0
            } else if far {
                12.0
            } else {
                d
            });
        }
    }
    let pred: Vec<f32> = gt.iter().map(|g| 1.1 * g).collect();
    let valid: Vec<f64> = gt
        .iter()
        .filter(|g| **g > 0.0 && **g <= 10.0)
        .map(|g| f64::from(*g))
        .collect();
    let rms_gt = (valid.iter().map(|g| g * g).sum::<f64>() / valid.len() as f64).sqrt();
    let gt = Image::from_vec(w, h, gt).expect("size");
    let pred = Image::from_vec(w, h, pred).expect("size");
    let mut acc = DepthAccumulator::new(DepthEvalConfig::default()).expect("config");
    acc.add(&gt, &pred).expect("same size");
    acc.add(&gt, &pred).expect("same size");
    let e = 1e-6;
    for m in [acc.pixel_weighted(), acc.per_image_mean()] {
        let m = m.expect("valid px");
        assert_eq!(m.valid_px as usize, 2 * valid.len());
        assert!((m.abs_rel - 0.1).abs() < e, "AbsRel {}", m.abs_rel);
        assert_eq!((m.d1, m.d2, m.d3), (1.0, 1.0, 1.0));
        assert!((m.log10 - 1.1f64.log10()).abs() < e, "log10 {}", m.log10);
        assert!(
            (m.rms_m - 0.1 * rms_gt).abs() < e * rms_gt,
            "RMS {} vs {}",
            m.rms_m,
            0.1 * rms_gt
        );
        assert!((m.rms_log - 1.1f64.ln()).abs() < e);
    }
}

fn world(text: &str) -> World {
    World::from_str(text, Path::new("inline.toml"), 0).expect("valid test world")
}

/// TurtleBot-like camera: 60 degree HFOV, 0.3 m up, tilted down a little
/// (the tilt does not change the bearings).
fn camera() -> CameraModel {
    CameraModel {
        intrinsics: CameraIntrinsics::from_hfov(640, 480, 60f32.to_radians()),
        robot_from_camera: robot_from_camera_pan_tilt(Vec3::new(0.1, 0.0, 0.3), 0.0, -0.2),
    }
}

const BODY_RADIUS_M: f32 = 0.18;

/// A room 8 x 6 m (inner wall faces x in [-2, 6], y in [-3, 3]); the robot
/// at the origin looks along +x. A small box straight ahead, a big one in
/// the front-left corner. Open paths run to the far wall; along bearing `b`
/// (right: negative) the disc touches the far wall face x = 6 after
/// `(6 - r) / cos b` and the right wall y = -3 after `(3 - r) / sin |b|`, so
/// the longest run is towards the front-right corner, bounded by the far
/// wall up to `atan((3 - r) / (6 - r))` = 25.85 degrees. The 0.5-degree
/// samples next to it: -25.5 (far wall, 6.448 m) and -26.0 (side wall,
/// 6.433 m): the answer is -25.5 degrees, `(6 - r) / cos 25.5°`.
const ROOM_WITH_BOXES: &str = r#"
[[rooms]]
name = "room"
polygon = [[-2, -3], [6, -3], [6, 3], [-2, 3]]

[[obstacles]]
class = "box"
position = [2.0, 0.0]
size_m = [0.6, 0.6, 0.5]

[[obstacles]]
class = "box"
position = [4.9, 2.1]
size_m = [1.4, 1.4, 0.5]
"#;

#[test]
fn most_open_bearing_avoids_the_box() {
    let w = world(ROOM_WITH_BOXES);
    let pose = Pose2::new(0.0, 0.0, 0.0);
    let (bearing, free) = most_open_bearing(&w, pose, &camera(), BODY_RADIUS_M, 10.0).expect("open direction");
    let expected_bearing = -25.5f32.to_radians();
    let expected_free = (6.0 - BODY_RADIUS_M) / expected_bearing.cos();
    assert!(
        (bearing - expected_bearing).abs() < 1e-4,
        "bearing {} deg, expected -25.5",
        bearing.to_degrees()
    );
    assert!(
        (free - expected_free).abs() < 2e-3,
        "free {free} m, expected {expected_free}"
    );

    // Straight ahead the disc stops at the small box's face x = 1.7.
    let probe = FreeSpaceProbe::new(&w);
    let ahead = probe.free_distance_m(glam::Vec2::ZERO, glam::Vec2::X, BODY_RADIUS_M, 10.0);
    assert!((ahead - (1.7 - BODY_RADIUS_M)).abs() < 1e-3, "ahead {ahead}");
    // No sampled bearing is freer than the answer.
    let profile = probe.bearing_profile(pose, &camera(), BODY_RADIUS_M, 10.0, DEFAULT_BEARING_STEP_RAD);
    assert_eq!(profile.len(), 121, "-30..=30 degrees every 0.5");
    assert!(profile.iter().all(|(_, d)| *d <= free + 1e-6));

    // Wedged against the box: nowhere to go.
    let stuck = Pose2::new(1.7 - 0.1, 0.0, 0.0);
    assert_eq!(most_open_bearing(&w, stuck, &camera(), BODY_RADIUS_M, 10.0), None);
}

#[test]
fn ties_go_straight_ahead() {
    // Everything is open within the range: straight ahead wins.
    let w = world(
        r#"
[[rooms]]
name = "hall"
polygon = [[-10, -10], [10, -10], [10, 10], [-10, 10]]
"#,
    );
    let (bearing, free) =
        most_open_bearing(&w, Pose2::new(0.0, 0.0, 1.0), &camera(), BODY_RADIUS_M, 3.0).expect("open");
    assert_eq!((bearing, free), (0.0, 3.0));
}

#[test]
fn free_distance_ends_where_the_floor_ends() {
    // A room whose far (east) edge is open between y = -1 and 1: beyond it
    // there is no floor, so the free run ends at the edge x = 4.
    let w = world(
        r#"
[[rooms]]
name = "r"
polygon = [[0, -2], [4, -2], [4, 2], [0, 2]]
openings = [{ edge = 1, from_m = 1.0, to_m = 3.0 }]
"#,
    );
    let probe = FreeSpaceProbe::new(&w);
    let d = probe.free_distance_m(glam::Vec2::new(1.0, 0.0), glam::Vec2::X, BODY_RADIUS_M, 10.0);
    assert!((d - 3.0).abs() < 1e-3, "free {d}");
    // Off the floor from the start: 0.
    assert_eq!(
        probe.free_distance_m(glam::Vec2::new(5.0, 0.0), glam::Vec2::X, BODY_RADIUS_M, 10.0),
        0.0
    );
}

#[test]
fn agreement_over_frames() {
    let w = world(ROOM_WITH_BOXES);
    let cam = camera();
    let mut acc = DirectionAgreementAccumulator::default();
    // A "planner" that is off by 0, 7 and 15 degrees, and one frame without a plan.
    for (k, offset_deg) in [0.0f32, 7.0, 15.0].into_iter().enumerate() {
        let pose = Pose2::new(-0.5 + 0.2 * k as f64, 0.1 * k as f64, 0.0);
        let truth = most_open_bearing(&w, pose, &cam, BODY_RADIUS_M, 10.0).map(|t| t.0);
        acc.add(truth.map(|t| t + offset_deg.to_radians()), truth);
    }
    acc.add(None, Some(0.0));
    let r = acc.report();
    assert_eq!((r.frames, r.scored_frames, r.frames_without_planner), (4, 3, 1));
    let third = |x: Option<f64>| (x.expect("scored") * 3.0).round();
    assert_eq!(third(r.within_5_deg), 1.0);
    assert_eq!(third(r.within_10_deg), 2.0);
    assert_eq!(third(r.within_20_deg), 3.0);
    close(r.mean_abs_error_deg, 22.0 / 3.0, "mean error");
    close(r.median_abs_error_deg, 7.0, "median error");
    assert!(serde_json::to_string(&r).is_ok());
}
