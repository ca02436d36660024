//! Synthetic datasets: layout, splits by scene, COCO labels, resumption after
//! an interruption, and that labels and metrics line up (the oracle scores
//! perfectly; a perturbed oracle scores what analysis predicts).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use sim::dataset::{DatasetSpec, frame_ids, generate, read_meta};
use sim::eval::{EvalOptions, Implementation, evaluate};
use sim::perturb::PerturbConfig;

fn out(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("target/test-runs")
        .join(name);
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn spec(scenes: u32, frames: u32) -> DatasetSpec {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/datasets/small.toml");
    let mut s = DatasetSpec::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    s.scenes = scenes;
    s.frames_per_scene = frames;
    s
}

#[test]
fn dataset_layout_splits_and_coco_labels() {
    let dir = out("dataset_layout");
    let s = spec(10, 3);
    let m = generate(&s, &dir, false, false, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{e:#}"));
    assert!(m.complete);
    assert_eq!(m.frames_written, 30);
    let mut scene_split: BTreeMap<u32, String> = BTreeMap::new();
    let mut total = 0;
    for split in ["train", "val", "test"] {
        let sd = dir.join(split);
        let ids = frame_ids(&sd).expect("ids");
        total += ids.len();
        for id in &ids {
            for sub in ["rgb", "prev", "depth", "seg", "instance"] {
                assert!(
                    sd.join(sub).join(format!("{id}.png")).exists(),
                    "{split}/{sub}/{id}.png"
                );
            }
            let meta = read_meta(&sd, id).expect("meta");
            assert_eq!(meta.split, split);
            // No scene in two splits.
            let prev = scene_split.insert(meta.scene, split.to_string());
            assert!(
                prev.as_deref().is_none_or(|p| p == split),
                "scene {} in {prev:?} and {split}",
                meta.scene
            );
            assert_eq!(meta.intrinsics.width_px, 160);
        }
        // COCO files: valid JSON, one image per frame, annotations matching the metadata.
        for (file, key) in [
            ("litter_coco.json", "litter"),
            ("wall_objects_coco.json", "wall_objects"),
        ] {
            let coco: serde_json::Value =
                serde_json::from_slice(&std::fs::read(sd.join(file)).expect("coco")).expect("json");
            assert_eq!(coco["images"].as_array().map(|a| a.len()), Some(ids.len()));
            let expected: usize = ids
                .iter()
                .map(|id| {
                    let m = read_meta(&sd, id).expect("meta");
                    if key == "litter" {
                        m.litter.len()
                    } else {
                        m.wall_objects.len()
                    }
                })
                .sum();
            assert_eq!(
                coco["annotations"].as_array().map(|a| a.len()),
                Some(expected),
                "{split}/{file}"
            );
            let cats = coco["categories"].as_array().map(|a| a.len());
            assert_eq!(cats, Some(if key == "litter" { 3 } else { 8 }));
        }
        let lines = std::fs::read_to_string(sd.join("frames.jsonl"))
            .expect("frames.jsonl")
            .lines()
            .count();
        assert_eq!(lines, ids.len());
    }
    assert_eq!(total, 30);
    let splits: BTreeSet<&String> = scene_split.values().collect();
    assert_eq!(splits.len(), 3, "6:2:2 of 10 scenes fills every split");
    let train_scenes = scene_split.values().filter(|s| *s == "train").count();
    assert_eq!(train_scenes, 6);
}

#[test]
fn interrupted_dataset_says_so_and_resumes_exactly() {
    let dir = out("dataset_resume");
    let s = spec(4, 2);
    // Interrupted before the first frame: the manifest must say incomplete.
    let err = generate(&s, &dir, false, false, &AtomicBool::new(true)).expect_err("interrupted");
    assert!(format!("{err:#}").contains("incomplete"), "{err:#}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("dataset.json")).expect("manifest")).expect("json");
    assert_eq!(m["complete"], false);
    // Eval refuses an incomplete dataset.
    let e = evaluate(&EvalOptions {
        dataset: dir.clone(),
        split: "train".into(),
        implementation: Implementation::Oracle,
        limit: None,
        progress: false,
    });
    assert!(e.is_err());
    // A fresh run without --resume refuses to overwrite; with --resume it completes.
    assert!(generate(&s, &dir, false, false, &AtomicBool::new(false)).is_err());
    let m = generate(&s, &dir, true, false, &AtomicBool::new(false)).expect("resumed");
    assert!(m.complete);
    // Delete two frames and resume: exactly those are regenerated, byte for byte.
    let sd = dir.join("train");
    let ids = frame_ids(&sd).expect("ids");
    let victim = &ids[1];
    let rgb_before = std::fs::read(sd.join("rgb").join(format!("{victim}.png"))).expect("rgb");
    let meta_before = std::fs::read(sd.join("meta").join(format!("{victim}.json"))).expect("meta");
    std::fs::remove_file(sd.join("meta").join(format!("{victim}.json"))).expect("rm");
    std::fs::remove_file(sd.join("rgb").join(format!("{victim}.png"))).expect("rm");
    generate(&s, &dir, true, false, &AtomicBool::new(false)).expect("resumed again");
    assert_eq!(
        std::fs::read(sd.join("rgb").join(format!("{victim}.png"))).expect("rgb"),
        rgb_before
    );
    assert_eq!(
        std::fs::read(sd.join("meta").join(format!("{victim}.json"))).expect("meta"),
        meta_before
    );
}

#[test]
fn oracle_scores_perfectly_and_perturbed_oracle_as_predicted() {
    let dir = out("dataset_eval");
    let s = spec(6, 4);
    generate(&s, &dir, false, false, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{e:#}"));
    for split in ["train", "val", "test"] {
        let r = evaluate(&EvalOptions {
            dataset: dir.clone(),
            split: split.into(),
            implementation: Implementation::Oracle,
            limit: None,
            progress: false,
        })
        .unwrap_or_else(|e| panic!("{e:#}"));
        for (name, det) in [
            ("litter", &r.litter_detection),
            ("wall objects", &r.wall_object_detection),
        ] {
            if det.classes_with_gt == 0 {
                continue;
            }
            for (metric, v) in [
                ("mAP", det.map_voc),
                ("mAP 07", det.map_voc07),
                ("COCO AP", det.coco_ap),
                ("F1", det.mean_f1),
            ] {
                assert!(
                    v.is_some_and(|v| (v - 1.0).abs() < 1e-9),
                    "{split} {name} {metric}: {v:?}"
                );
            }
        }
        assert_eq!(r.segmentation.pixel_accuracy, 1.0);
        assert_eq!(r.segmentation.mean_iou, 1.0);
        let d = r.depth.pixel_weighted.expect("valid depth");
        assert_eq!((d.d1, d.abs_rel, d.rms_m, d.log10), (1.0, 0.0, 0.0, 0.0));
    }
    // Perturbed: boxes 3 px to the right, depth x 1.1.
    let dx = 3.0f32;
    let r = evaluate(&EvalOptions {
        dataset: dir.clone(),
        split: "train".into(),
        implementation: Implementation::Perturbed(PerturbConfig {
            box_shift_px: f64::from(dx),
            depth_scale: 1.1,
            ..Default::default()
        }),
        limit: None,
        progress: false,
    })
    .expect("perturbed");
    let d = r.depth.pixel_weighted.expect("valid depth");
    assert!((d.abs_rel - 0.1).abs() < 1e-6, "AbsRel {}", d.abs_rel);
    assert!((d.log10 - 1.1f64.log10()).abs() < 1e-6, "log10 {}", d.log10);
    assert_eq!(d.d1, 1.0);
    // A box of width w shifted by dx overlaps its ground truth with IoU (w - dx) / (w + dx):
    // a true positive (VOC: IoU strictly above 0.5) exactly when w > 3 dx. Every detection is either that
    // box's true positive or a false positive, so precision = recall = F1 = that share.
    let sd = dir.join("train");
    let mut per_class: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
    for id in frame_ids(&sd).expect("ids") {
        for (c, b) in read_meta(&sd, &id).expect("meta").litter {
            let e = per_class.entry(c.index()).or_default();
            e.1 += 1;
            if (b.bbox[2] - dx) / (b.bbox[2] + dx) > 0.5 {
                e.0 += 1;
            }
        }
    }
    for c in &r.litter_detection.classes {
        let Some((hit, n)) = per_class.get(&c.class) else {
            continue;
        };
        let share = *hit as f64 / *n as f64;
        assert!(
            (c.recall.expect("recall") - share).abs() < 1e-9,
            "{}: recall {:?} vs {share}",
            c.name,
            c.recall
        );
        assert!(
            (c.precision.expect("precision") - share).abs() < 1e-9,
            "{}: precision",
            c.name
        );
    }
    // Misses, invented boxes and a displaced boundary, as the closed loop's
    // `[perception.perturb]` gets them: the scores move the stated way.
    let r = evaluate(&EvalOptions {
        dataset: dir.clone(),
        split: "train".into(),
        implementation: Implementation::Perturbed(PerturbConfig {
            litter_recall: 0.5,
            wall_object_recall: 0.5,
            wall_object_false_per_frame: 1.0,
            seg_boundary_px: 6.0,
            ..Default::default()
        }),
        limit: None,
        progress: false,
    })
    .expect("perturbed");
    for (name, det) in [
        ("litter", &r.litter_detection),
        ("wall objects", &r.wall_object_detection),
    ] {
        if let Some(recall) = det.micro_recall {
            assert!((0.2..=0.8).contains(&recall), "{name}: recall {recall} at a stated 0.5");
        }
    }
    let p = r.wall_object_detection.micro_precision.expect("precision");
    assert!(p < 1.0, "invented boxes lower precision: {p}");
    let acc = r.segmentation.pixel_accuracy;
    assert!(acc < 1.0 && acc > 0.8, "pixel accuracy {acc}");
}

#[test]
fn doorways_are_found_between_wall_pieces_in_line() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let flat = sim::world::World::from_file(&root.join("worlds/flat.toml"), 0).unwrap_or_else(|e| panic!("{e}"));
    let mut doors: Vec<[f32; 3]> = sim::dataset::doorways(&flat)
        .iter()
        .map(|d| [d.centre.x, d.centre.y, d.width_m])
        .collect();
    doors.sort_by(|a, b| a[0].total_cmp(&b[0]));
    // Living room / kitchen at x = 4 between y = 2.5 and 3.5; kitchen /
    // bedroom at y = 4 between x = 6.5 and 7.5. Corners are not doorways.
    assert_eq!(doors.len(), 2, "{doors:?}");
    for (d, want) in doors.iter().zip([[4.0, 3.0, 1.0], [7.0, 4.0, 1.0]]) {
        assert!(
            d.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-3),
            "{d:?} vs {want:?}"
        );
    }
}

#[test]
fn options_out_of_range_name_their_field() {
    let dir = out("doorway_spec");
    std::fs::create_dir_all(&dir).expect("dir");
    for (extra, field) in [
        ("doorway_view_share = 0.5\n", "doorway_view_share"),
        (
            "[scenes_params]\npartition_share = 1.5\n",
            "scenes_params.partition_share",
        ),
        (
            "[scenes_params]\ndoorway_width_m = [1.0, 0.5]\n",
            "scenes_params.doorway_width_m",
        ),
        ("max_motion_m = 0\n", "max_motion_m"),
        ("max_motion_m = -0.1\n", "max_motion_m"),
        ("max_turn_rad = nan\n", "max_turn_rad"),
        ("split = [nan, 0, 1]\n", "split[0]"),
        (
            "[scenes_params]\nwall_height_m = [0.5, 0.5]\n",
            "scenes_params.wall_height_m",
        ),
        (
            "[scenes_params]\nwall_height_m = [2.5, 1e30]\n",
            "scenes_params.wall_height_m",
        ),
        ("[scenes_params]\nlitter = [100000, 100000]\n", "scenes_params.litter"),
    ] {
        let path = dir.join("spec.toml");
        std::fs::write(
            &path,
            format!("name = \"x\"\nscenes = 2\nframes_per_scene = 1\n{extra}"),
        )
        .expect("write");
        let e = DatasetSpec::from_file(&path).expect_err(extra).to_string();
        assert!(e.contains(field) && e.contains("spec.toml"), "{e}");
    }
}

#[test]
fn every_shipped_dataset_spec_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/datasets");
    let mut specs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("assets/datasets")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    specs.sort();
    assert!(specs.len() >= 5, "{specs:?}");
    for path in &specs {
        let spec = DatasetSpec::from_file(path).unwrap_or_else(|e| panic!("{e}"));
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        assert_eq!(spec.name, stem, "{}: name should match the file", path.display());
    }
}
