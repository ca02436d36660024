//! Injected faults in closed loop (`[faults]`): a blackout ends in a stop,
//! not a collision; a frozen camera's frames are refused; faults are drawn
//! from the scenario's seed, so a faulted run repeats exactly.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use sim::scenario::Scenario;
use sim::scenario::report::Report;
use sim::scenario::runner::{FramePolicy, RunOptions, run};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scenario(name: &str, sets: &[&str]) -> Scenario {
    let sc =
        Scenario::from_file(&root().join("scenarios").join(format!("{name}.toml"))).unwrap_or_else(|e| panic!("{e}"));
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    sc.with_overrides(&sets).unwrap_or_else(|e| panic!("{e}"))
}

fn run_in(sc: &Scenario, out: &Path) -> Report {
    let opts = RunOptions {
        out_dir: out.to_path_buf(),
        frames: FramePolicy::None,
        raw_frames: false,
        progress: false,
        record: Default::default(),
        navigator: None,
    };
    run(sc, &opts, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{}: {e}", sc.name))
}

fn out_dir(name: &str) -> PathBuf {
    root().join("target/test-runs/faults").join(name)
}

#[test]
fn a_blackout_ends_in_a_watchdog_stop_and_no_collision() {
    // The sweep is under way at 20 s; the camera goes dark for 3 s.
    let mut sc = scenario(
        "office_sweep",
        &["faults.blackouts=[{at_secs = 20.0, duration_secs = 3.0}]"],
    );
    sc.time_limit_secs = 30.0;
    let r = run_in(&sc, &out_dir("blackout"));
    assert!(r.collisions.is_empty(), "collisions: {:?}", r.collisions);
    assert_eq!(r.faults.frames_lost, 30, "{:?}", r.faults);
    let latency = sc.latency.mean_secs + sc.latency.jitter_secs;
    let stops: Vec<f64> = r
        .faults
        .watchdog_stops_secs
        .iter()
        .copied()
        .filter(|t| (20.0..23.0).contains(t))
        .collect();
    assert_eq!(stops.len(), 1, "the base stops once in the blackout: {:?}", r.faults);
    assert!(
        stops[0] <= 20.0 + latency + sc.base.watchdog_secs + 0.01,
        "stopped at {} s: later than the watchdog allows",
        stops[0]
    );
}

#[test]
fn a_frozen_camera_is_refused_and_a_faulted_run_repeats_exactly() {
    let sets = [
        "faults.frozen=[{at_secs = 8.0, duration_secs = 2.0}]",
        "faults.drop_probability=0.2",
        "faults.latency_spike_every_secs=5.0",
        "faults.latency_spike_secs=0.3",
        "faults.encoder_glitch_probability=0.02",
        "faults.slip_bursts=[{at_secs = 12.0, duration_secs = 1.5, slip = 0.5}]",
    ];
    let mut sc = scenario("wall_door_right", &sets);
    sc.time_limit_secs = 20.0;
    let a = run_in(&sc, &out_dir("stress_a"));
    let b = run_in(&sc, &out_dir("stress_b"));
    let f = &a.faults;
    assert!(f.frames_frozen >= 10, "{f:?}");
    assert!(
        f.frames_refused >= f.frames_frozen,
        "every frozen frame is refused: {f:?}"
    );
    assert!(
        f.frames_lost > 0 && !f.latency_spikes_secs.is_empty() && !f.encoder_glitches.is_empty(),
        "{f:?}"
    );
    assert!(a.collisions.is_empty(), "{:?}", a.collisions);
    let strip = |r: &Report| {
        let mut v = serde_json::to_value(r).expect("json");
        v.as_object_mut().expect("object").remove("timing");
        v
    };
    assert_eq!(strip(&a), strip(&b));
    let traj = |d: &str| std::fs::read(out_dir(d).join("trajectory.csv")).expect("trajectory");
    assert_eq!(traj("stress_a"), traj("stress_b"));
}
