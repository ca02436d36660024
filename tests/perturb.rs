//! Perturbed perception in closed loop (`[perception.perturb]`): a setting
//! that changes nothing leaves the run byte-identical, perturbed runs repeat
//! exactly, and each perturbation does what it says to what the navigator
//! is given.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use sim::scenario::Scenario;
use sim::scenario::report::Report;
use sim::scenario::runner::{FramePolicy, RunOptions, run};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run_in(sc: &Scenario, name: &str) -> Report {
    let opts = RunOptions {
        out_dir: root().join("target/test-runs/perturb").join(name),
        frames: FramePolicy::None,
        raw_frames: false,
        progress: false,
        record: Default::default(),
        navigator: None,
    };
    run(sc, &opts, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{}: {e}", sc.name))
}

fn scenario(file: &str, overrides: &[&str], time_limit_secs: f64) -> Scenario {
    let sc = Scenario::from_file(&root().join("scenarios").join(file)).unwrap_or_else(|e| panic!("{e}"));
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let mut sc = sc.with_overrides(&overrides).unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = time_limit_secs;
    sc
}

fn without_timing(r: &Report) -> String {
    let mut v = serde_json::to_value(r).expect("serialisable");
    if let Some(o) = v.as_object_mut() {
        o.remove("timing");
    }
    serde_json::to_string_pretty(&v).expect("json")
}

fn trajectory(name: &str) -> Vec<u8> {
    std::fs::read(Path::new(&root().join("target/test-runs/perturb").join(name)).join("trajectory.csv"))
        .expect("trajectory")
}

#[test]
fn a_perturbation_that_changes_nothing_is_the_plain_run() {
    let plain = run_in(&scenario("wall_door_right.toml", &[], 20.0), "identity_plain");
    let same = run_in(
        &scenario(
            "wall_door_right.toml",
            &[
                "perception.perturb.wall_object_recall=1.0",
                "perception.perturb.depth_scale=1.0",
            ],
            20.0,
        ),
        "identity_set",
    );
    assert_eq!(without_timing(&plain), without_timing(&same));
    assert_eq!(trajectory("identity_plain"), trajectory("identity_set"));
}

#[test]
fn perturbed_runs_repeat_exactly_and_differ_from_the_plain_one() {
    let set = [
        "perception.perturb.seg_boundary_px=4.0",
        "perception.perturb.wall_object_false_per_frame=1.0",
        "perception.perturb.box_jitter_px=3.0",
        "perception.perturb.depth_noise_rel=0.1",
    ];
    let a = run_in(&scenario("wall_door_right.toml", &set, 20.0), "repeat_a");
    let b = run_in(&scenario("wall_door_right.toml", &set, 20.0), "repeat_b");
    assert_eq!(without_timing(&a), without_timing(&b));
    assert_eq!(trajectory("repeat_a"), trajectory("repeat_b"));
    assert_eq!(
        a.perception.perturb.seg_boundary_px, 4.0,
        "the report names the perturbation"
    );
    run_in(&scenario("wall_door_right.toml", &[], 20.0), "repeat_plain");
    assert_ne!(trajectory("repeat_a"), trajectory("repeat_plain"));
}

#[test]
fn a_detector_of_zero_recall_detects_no_litter_and_collects_only_by_chance() {
    let plain = run_in(&scenario("dim_room_sweep.toml", &[], 40.0), "recall_plain");
    let blind = run_in(
        &scenario("dim_room_sweep.toml", &["perception.perturb.litter_recall=0.0"], 40.0),
        "recall_zero",
    );
    let (p, b) = (plain.litter.expect("sweep"), blind.litter.expect("sweep"));
    assert!(p.detected > 0, "the plain run detects litter: {p:?}");
    assert_eq!(b.detected, 0, "nothing is reported at recall 0");
    for i in &b.items {
        assert_eq!(i.sightings.frames_detected, 0, "item {}", i.instance);
    }
    assert!(
        b.collected < p.collected,
        "blind {} against {}",
        b.collected,
        p.collected
    );
}

#[test]
fn out_of_range_perturbations_are_refused_naming_the_key() {
    let sc = Scenario::from_file(&root().join("scenarios/wall_door_right.toml")).expect("scenario");
    for (set, field) in [
        (
            "perception.perturb.litter_recall=1.5",
            "perception.perturb.litter_recall",
        ),
        ("perception.perturb.depth_scale=0", "perception.perturb.depth_scale"),
        ("perception.perturb.recall=0.5", "perception.perturb.recall"),
    ] {
        let e = sc.with_overrides(&[set.to_string()]).expect_err(set);
        assert_eq!(e.field(), Some(field), "{set}: {e}");
    }
}
