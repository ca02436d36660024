//! Every shipped scenario, headless, with oracle perception, must meet its
//! criteria and the project's fixed bounds; every shipped wall-following scenario on
//! the shipped networks must meet its `[learned_criteria]`, and so must the
//! flat and dim-room sweeps (the office does not yet, but must touch nothing
//! over its first 200 s); one scenario run
//! twice gives the same report (timing aside).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use navigator::Profile;
use sim::render::Shading;
use sim::scenario::report::Report;
use sim::scenario::runner::{FramePolicy, RunOptions, run};
use sim::scenario::{CameraShading, DepthChoice, ModuleChoice, Scenario};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn out_dir(name: &str) -> PathBuf {
    root().join("target/test-runs").join(name)
}

fn run_scenario(sc: &Scenario, out: &Path) -> Report {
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

fn check_shipped(name: &str) {
    let path = root().join("scenarios").join(format!("{name}.toml"));
    let sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    let report = run_scenario(&sc, &out_dir(name));
    let failed: Vec<_> = report.criteria.iter().filter(|c| !c.passed).collect();
    assert!(report.passed, "{name} failed: {failed:#?}");
    // The project's fixed bounds, whatever the scenario file says.
    assert!(
        report.collisions.is_empty(),
        "{name}: collisions {:?}",
        report.collisions
    );
    if let Some(l) = &report.litter {
        assert!(
            l.share_of_reachable >= 0.95,
            "{name}: collected {} of {} reachable",
            l.collected_reachable,
            l.reachable
        );
        check_litter_accounting(name, l);
        // The oracle reports every item that shows, and only those: each frame
        // an item is in view it is detected, and no miss is the detector's.
        for i in &l.items {
            let s = &i.sightings;
            assert_eq!(
                s.frames_detected, s.frames_in_view,
                "{name}: item {}: {s:?}",
                i.instance
            );
        }
        assert_eq!(l.missed.never_detected, 0, "{name}: {:?}", l.missed);
        // Oracle depth shows only what is there: no way is ever blocked by a
        // point more than 0.2 m from anything standing (or a litter item).
        let b = report.blocks.expect("a sweep reports its blocks");
        assert_eq!(b.by_phantom, 0, "{name}: {b:?}");
        assert!(b.by_litter + b.by_phantom <= b.path_blocked, "{name}: {b:?}");
        // Most events naming a track are put down to an item (not all: the
        // flat's oracle sees litter 8 m away, a few pixels tall, and places it
        // 1.4 m off), and the items' histories hold every choice of a target
        // that was.
        let tracked: Vec<_> = report.events.iter().filter(|e| !e.event["track"].is_null()).collect();
        let with_item = tracked.iter().filter(|e| e.item.is_some()).count();
        assert!(
            with_item * 10 >= tracked.len() * 8,
            "{name}: {with_item} of {} events put down to an item",
            tracked.len()
        );
        let chosen = tracked
            .iter()
            .filter(|e| e.item.is_some() && e.event["event"] == "target_chosen")
            .count();
        let per_item: u32 = l.items.iter().map(|i| i.targeted.chosen).sum();
        assert!(chosen >= l.collected / 2, "{name}: {chosen} targets chosen");
        assert_eq!(per_item as usize, chosen, "{name}");
        assert!(
            l.detected * 10 >= l.total * 9,
            "{name}: {} of {} detected",
            l.detected,
            l.total
        );
    }
    if let Some(w) = &report.wall_follow
        && sc.criteria.max_offset_rms_m.is_some()
    {
        let s = w.offset_error_straight;
        assert!(s.count >= 20, "{name}: only {} straight samples", s.count);
        assert!(s.rms <= 0.02, "{name}: offset RMS {} m", s.rms);
        assert!(s.max_abs <= 0.05, "{name}: offset max {} m", s.max_abs);
    }
    for file in ["report.json", "map.png", "trajectory.csv"] {
        assert!(out_dir(name).join(file).exists(), "{name}: {file} not written");
    }
    if report.wall_follow.is_some() {
        assert!(out_dir(name).join("dl.png").exists());
    }
}

/// A sweep's litter report adds up: each reachable item missed has one
/// reason, items detected were in view, and the counts match the items.
fn check_litter_accounting(name: &str, l: &sim::scenario::report::LitterReport) {
    assert_eq!(
        l.missed.total(),
        l.reachable - l.collected_reachable,
        "{name}: missed {:?}",
        l.missed
    );
    assert!(l.detected <= l.in_view && l.in_view <= l.total, "{name}: {l:?}");
    for i in &l.items {
        let s = &i.sightings;
        assert!(
            s.frames_detected <= s.frames_in_view,
            "{name}: item {}: {s:?}",
            i.instance
        );
        assert_eq!(
            i.missed.is_some(),
            i.reachable && i.collected_at_secs.is_none(),
            "{name}: item {}",
            i.instance
        );
        if let (Some(near), Some(det)) = (s.nearest_in_view_m, s.nearest_detected_m) {
            assert!(near <= det, "{name}: item {}: {s:?}", i.instance);
        }
    }
}

macro_rules! shipped {
    ($($test:ident => $name:literal),* $(,)?) => {
        $(#[test] fn $test() { check_shipped($name); })*
    };
}

shipped! {
    office_sweep => "office_sweep",
    flat_sweep => "flat_sweep",
    dim_room_sweep => "dim_room_sweep",
    wall_door_right => "wall_door_right",
    wall_door_left => "wall_door_left",
    wall_pipe_right => "wall_pipe_right",
    wall_pipe_left => "wall_pipe_left",
    corridor_shoe_rack_right => "corridor_shoe_rack_right",
    corridor_shoe_rack_left => "corridor_shoe_rack_left",
    corridor_long_right => "corridor_long_right",
}

/// The scenario on the shipped networks (`sim run --learned`), judged by its
/// `[learned_criteria]` (or `[criteria]` where the file has none).
fn check_learned(name: &str) {
    let path = root().join("scenarios").join(format!("{name}.toml"));
    let sc = Scenario::from_file(&path)
        .and_then(|s| s.with_learned_perception())
        .unwrap_or_else(|e| panic!("{e}"));
    let out = out_dir(&format!("{name}_learned"));
    let report = run_scenario(&sc, &out);
    let failed: Vec<_> = report.criteria.iter().filter(|c| !c.passed).collect();
    assert!(report.passed, "{name} on learned perception failed: {failed:#?}");
    assert!(
        report.collisions.is_empty(),
        "{name} (learned): collisions {:?}",
        report.collisions
    );
    let p = &report.perception;
    assert!(
        [p.litter, p.wall_objects, p.segmenter]
            .iter()
            .all(|m| *m != ModuleChoice::Oracle)
            && p.depth != DepthChoice::Oracle,
        "{name}: oracle left in a learned run: {p:?}"
    );
    assert_eq!(report.inference_backend.as_deref(), Some(sim::learned::backend()));
    if let Some(l) = &report.litter {
        check_litter_accounting(name, l);
    }
}

macro_rules! learned {
    ($($test:ident => $name:literal),* $(,)?) => {
        $(#[test] fn $test() { check_learned($name); })*
    };
}

// The office sweep is not in this list: on the shipped networks it does not
// yet meet its criteria (the model cards in assets/models/README.md give its
// figures); `learned_office_sweep_touches_nothing` bounds what it may do.
// `learned_sweep_runs_are_deterministic` runs a sweep twice.
learned! {
    flat_sweep_learned => "flat_sweep",
    dim_room_sweep_learned => "dim_room_sweep",
    wall_door_right_learned => "wall_door_right",
    wall_door_left_learned => "wall_door_left",
    wall_pipe_right_learned => "wall_pipe_right",
    wall_pipe_left_learned => "wall_pipe_left",
    corridor_shoe_rack_right_learned => "corridor_shoe_rack_right",
    corridor_shoe_rack_left_learned => "corridor_shoe_rack_left",
    corridor_long_right_learned => "corridor_long_right",
}

#[test]
fn learned_perception_runs_are_deterministic() {
    let path = root().join("scenarios/wall_door_right.toml");
    let mut sc = Scenario::from_file(&path)
        .and_then(|s| s.with_learned_perception())
        .unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = 12.0;
    assert!(sc.navigator.parallel_perception);
    let a = run_scenario(&sc, &out_dir("determinism_learned_a"));
    // The second run keeps both networks on one thread: the same report.
    sc.navigator.parallel_perception = false;
    let b = run_scenario(&sc, &out_dir("determinism_learned_b"));
    assert!(a.frames > 100);
    assert_eq!(without_timing(&a), without_timing(&b));
}

/// A sweep on all four networks (litter, RGB-Delta depth, floor
/// segmentation and obstacle boxes bounding free space) closes the loop and
/// is repeatable, with the networks on two threads or on one.
#[test]
fn learned_sweep_runs_are_deterministic() {
    let path = root().join("scenarios/office_sweep.toml");
    let mut sc = Scenario::from_file(&path)
        .and_then(|s| s.with_learned_perception())
        .unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = 10.0;
    let p = sc.perception.clone();
    assert_eq!(p.depth, DepthChoice::LearnedRgbDelta);
    assert!(
        [p.litter, p.wall_objects, p.segmenter]
            .iter()
            .all(|m| *m == ModuleChoice::Learned)
    );
    assert_eq!(sc.navigator, navigator::NavigatorConfig::for_monocular());
    let a = run_scenario(&sc, &out_dir("determinism_learned_sweep_a"));
    // The second run keeps every network on one thread: the same report.
    sc.navigator.parallel_perception = false;
    let b = run_scenario(&sc, &out_dir("determinism_learned_sweep_b"));
    assert!(a.frames >= 90, "{} frames", a.frames);
    assert!(a.path_length_m > 0.2, "the robot did not move: {} m", a.path_length_m);
    assert_eq!(without_timing(&a), without_timing(&b));
}

/// The learned office sweep does not yet collect enough litter, but it must
/// not touch anything over its first 200 s, in which the robot collects
/// litter beside a chair whose legs the depth network does not show.
#[test]
fn learned_office_sweep_touches_nothing() {
    let path = root().join("scenarios/office_sweep.toml");
    let mut sc = Scenario::from_file(&path)
        .and_then(|s| s.with_learned_perception())
        .unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = 200.0;
    let r = run_scenario(&sc, &out_dir("office_sweep_learned_200s"));
    assert!(r.collisions.is_empty(), "collisions: {:?}", r.collisions);
    let litter = r.litter.as_ref().expect("a sweep reports litter");
    assert!(litter.collected >= 3, "collected only {} items", litter.collected);
    assert!(
        r.final_odometry_error_m < 0.1,
        "odometry drifted {} m",
        r.final_odometry_error_m
    );
    // The map's walls stand where the walls are: few of its occupied cells
    // lie on empty floor (docs/decisions: the map's lines of sight see over
    // opaque cells, and wall pixels are bounded by the wall's base).
    let map = r.map.expect("a sweep reports its map");
    assert!(map.occupied_cells > 100, "{map:?}");
    assert!(map.phantom_share < 0.15, "phantom obstacles on the map: {map:?}");
}

/// The map planner (`navigator::grid`) leads exploration along shortest
/// paths to frontiers, fast enough to sweep the oracle office within 300 s.
#[test]
fn oracle_office_sweep_with_the_map_planner_is_done_within_300_s() {
    let path = root().join("scenarios/office_sweep.toml");
    let mut sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = 300.0;
    let r = run_scenario(&sc, &out_dir("office_sweep_oracle_300s"));
    assert!(r.collisions.is_empty(), "collisions: {:?}", r.collisions);
    // On true depth every occupied cell of the map is on something standing.
    let map = r.map.expect("a sweep reports its map");
    assert!(map.occupied_cells > 100 && map.known_cells > 2000, "{map:?}");
    assert!(map.phantom_share < 0.02, "phantom obstacles on the map: {map:?}");
    assert_collected(&r, 0.95);
}

/// A sweep's report collected at least `min_share` of its reachable litter.
fn assert_collected(r: &Report, min_share: f64) {
    let litter = r.litter.as_ref().expect("a sweep reports litter");
    assert!(
        litter.share_of_reachable >= min_share,
        "collected {} of {} reachable items in {} s",
        litter.collected_reachable,
        litter.reachable,
        r.sim_time_secs
    );
}

#[test]
fn every_scenario_file_is_covered_and_loads() {
    let mut names: Vec<String> = std::fs::read_dir(root().join("scenarios"))
        .expect("scenarios/")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            Scenario::from_file(&p).unwrap_or_else(|e| panic!("{e}"));
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    names.sort();
    let tested = [
        "corridor_long_right",
        "corridor_shoe_rack_left",
        "corridor_shoe_rack_right",
        "default",
        "dim_room_sweep",
        "flat_sweep",
        "office_sweep",
        "wall_door_left",
        "wall_door_right",
        "wall_pipe_left",
        "wall_pipe_right",
    ];
    assert_eq!(
        names, tested,
        "a scenario was added or removed: add it to the list, to `shipped!` and to `learned!`"
    );
    // The default is corridor_long_right on learned perception.
    let d = Scenario::from_file(&root().join("scenarios/default.toml")).expect("default");
    let c = Scenario::from_file(&root().join("scenarios/corridor_long_right.toml"))
        .and_then(|s| s.with_learned_perception())
        .expect("corridor_long_right");
    assert_eq!(d.world.name, c.world.name);
    assert_eq!(d.time_limit_secs, c.time_limit_secs);
    assert_eq!(format!("{:?}", d.task), format!("{:?}", c.task));
    assert_eq!(d.perception.depth, c.perception.depth);
    assert_eq!(
        [d.perception.litter, d.perception.wall_objects, d.perception.segmenter],
        [c.perception.litter, c.perception.wall_objects, c.perception.segmenter]
    );
    assert!(d.uses_learned());
    assert_eq!(d.navigator, c.navigator);
    assert_eq!(d.criteria, c.criteria);
}

/// Report JSON without the wall-clock fields.
fn without_timing(report: &Report) -> String {
    let mut v = serde_json::to_value(report).expect("serialisable");
    if let Some(o) = v.as_object_mut() {
        o.remove("timing");
    }
    serde_json::to_string_pretty(&v).expect("json")
}

fn noisy_scenario(text_extra: &str, base: &str, name: &str) -> Scenario {
    let base_text = std::fs::read_to_string(root().join("scenarios").join(base)).expect("base scenario");
    let text = format!("{base_text}\n{text_extra}");
    let path = root().join("scenarios").join(format!("{name}.toml"));
    Scenario::from_str(&text, &path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn same_scenario_and_seed_give_byte_identical_reports() {
    // All randomness on: litter scatter, wheel slip noise, latency jitter, camera noise.
    let extra = "[physics]\ndt_secs = 0.005\nslip = { left = 0.01, right = 0.0, noise_std = 0.02 }\n[sensor.rgb]\nnoise_std = 3.0\nexposure = 1.1\n";
    let mut sc = noisy_scenario(extra, "office_sweep.toml", "determinism_sweep");
    sc.time_limit_secs = 60.0;
    let a = run_scenario(&sc, &out_dir("determinism_a"));
    let b = run_scenario(&sc, &out_dir("determinism_b"));
    assert_eq!(without_timing(&a), without_timing(&b));
    let ta = std::fs::read(out_dir("determinism_a").join("trajectory.csv")).expect("trajectory");
    let tb = std::fs::read(out_dir("determinism_b").join("trajectory.csv")).expect("trajectory");
    assert_eq!(ta, tb);
    // Another seed takes another path.
    let c = run_scenario(&sc.reseeded(99).expect("reseed"), &out_dir("determinism_c"));
    assert_ne!(without_timing(&a), without_timing(&c));
}

#[test]
fn wall_following_with_depth_noise_is_deterministic() {
    let extra = "[sensor.depth]\ndropout_prob = 0.02\nedge_hole_jump_m = 0.1\n[latency]\nmean_secs = 0.04\njitter_secs = 0.02\n";
    let text = std::fs::read_to_string(root().join("scenarios/wall_door_right.toml")).expect("scenario");
    let text = text.replace("[perception]", &format!("{extra}\n[perception]"));
    let sc =
        Scenario::from_str(&text, &root().join("scenarios/determinism_wall.toml")).unwrap_or_else(|e| panic!("{e}"));
    let a = run_scenario(&sc, &out_dir("determinism_wall_a"));
    let b = run_scenario(&sc, &out_dir("determinism_wall_b"));
    assert_eq!(without_timing(&a), without_timing(&b));
    assert!(a.wall_follow.as_ref().is_some_and(|w| w.distance_along_wall_m > 1.0));
}

#[test]
fn oracle_runs_shade_flat_and_dump_textured_frames_without_changing_the_run() {
    let path = root().join("scenarios/wall_door_right.toml");
    let mut sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = 3.0;
    assert_eq!(sc.shading(), Shading::Flat, "nothing reads the image of an oracle run");
    let mut textured = sc.clone();
    textured.camera.shading = CameraShading::Textured;
    let run_with_dumps = |sc: &Scenario, name: &str| {
        let dir = out_dir(name);
        let _ = std::fs::remove_dir_all(&dir);
        let opts = RunOptions {
            out_dir: dir.clone(),
            frames: FramePolicy::Every(10),
            raw_frames: false,
            progress: false,
            record: Default::default(),
            navigator: None,
        };
        let report = run(sc, &opts, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{e}"));
        let frames: Vec<Vec<u8>> = (0..3)
            .map(|i| std::fs::read(dir.join(format!("frames/frame_{:06}.png", 10 * i))).expect("frame dump"))
            .collect();
        (report, frames)
    };
    let (flat_report, flat_frames) = run_with_dumps(&sc, "dumps_flat");
    let (textured_report, textured_frames) = run_with_dumps(&textured, "dumps_textured");
    assert_eq!(flat_report.camera_shading, Shading::Flat);
    assert_eq!(textured_report.camera_shading, Shading::Textured);
    // The navigator never reads the colour of an oracle run: same decisions.
    let mut same = textured_report.clone();
    same.camera_shading = Shading::Flat;
    assert_eq!(without_timing(&flat_report), without_timing(&same));
    // Dumps re-render the view textured: the same pictures (no RGB noise here).
    assert!(
        flat_frames == textured_frames,
        "dumps of the flat run differ from the textured run's"
    );
    // And dumping frames does not change the run.
    let plain = run_scenario(&sc, &out_dir("dumps_none"));
    assert_eq!(without_timing(&plain), without_timing(&flat_report));
}

/// A sweep's frame dumps add a top-down panel of the navigator's obstacle
/// memory over the world's true solid footprints; wall following keeps two.
#[test]
fn sweep_frame_dumps_show_the_obstacle_memory_over_the_true_footprints() {
    let path = root().join("scenarios/office_sweep.toml");
    let mut sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    // Facing `chair#1` (at (4.3, 1.3)) from 0.7 m.
    sc.start = navigator::Pose2::new(3.6, 1.3, 0.0);
    sc.time_limit_secs = 0.5;
    let dir = out_dir("dumps_memory_panel");
    let _ = std::fs::remove_dir_all(&dir);
    let opts = RunOptions {
        out_dir: dir.clone(),
        frames: FramePolicy::Every(4),
        raw_frames: false,
        progress: false,
        record: Default::default(),
        navigator: None,
    };
    run(&sc, &opts, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{e}"));
    let img = sim::dump::load_rgb(&dir.join("frames/frame_000004.png")).expect("frame dump");
    let w = sc.camera.width_px;
    assert_eq!(img.width(), 3 * w, "camera, depth and memory panels");
    let (mut truth, mut memory) = (0, 0);
    for y in 0..img.height() {
        for p in &img.row(y)[2 * w as usize..] {
            // The truth's outlines, and the memory's depth points.
            truth += usize::from(*p == [235, 80, 80]);
            memory += usize::from(*p == [220, 220, 220]);
        }
    }
    assert!(truth > 10, "the chair's legs and the walls: {truth} px");
    assert!(memory > 0, "the depth map's obstacle points");
    // Not the sweep: two panels, as before.
    let wall = Scenario::from_file(&root().join("scenarios/wall_door_right.toml")).unwrap_or_else(|e| panic!("{e}"));
    let mut wall = wall;
    wall.time_limit_secs = 0.5;
    let dir = out_dir("dumps_memory_panel_wall");
    let _ = std::fs::remove_dir_all(&dir);
    run(
        &wall,
        &RunOptions {
            out_dir: dir.clone(),
            ..opts
        },
        &AtomicBool::new(false),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let img = sim::dump::load_rgb(&dir.join("frames/frame_000004.png")).expect("frame dump");
    assert_eq!(img.width(), 2 * wall.camera.width_px);
}

/// `--raw-frames`: beside each annotated dump, the camera image as the
/// navigator got it and the frame's ground-truth boxes, without changing the run.
#[test]
fn raw_frame_dumps_hold_the_camera_image_and_the_truth_boxes() {
    let path = root().join("scenarios/wall_door_right.toml");
    let mut sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    sc.time_limit_secs = 1.0;
    sc.camera.shading = CameraShading::Textured;
    let dir = out_dir("dumps_raw");
    let _ = std::fs::remove_dir_all(&dir);
    let opts = RunOptions {
        out_dir: dir.clone(),
        frames: FramePolicy::Every(5),
        raw_frames: true,
        progress: false,
        record: Default::default(),
        navigator: None,
    };
    let report = run(&sc, &opts, &AtomicBool::new(false)).unwrap_or_else(|e| panic!("{e}"));
    let camera = sim::dump::load_rgb(&dir.join("frames/frame_000005_camera.png")).expect("camera dump");
    assert_eq!(
        (camera.width(), camera.height()),
        (sc.camera.width_px, sc.camera.height_px)
    );
    let annotated = sim::dump::load_rgb(&dir.join("frames/frame_000005.png")).expect("annotated dump");
    assert_ne!(camera.pixels(), annotated.pixels(), "the camera dump is annotated");
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("frames/frame_000005_truth.json")).expect("truth dump"))
            .expect("truth JSON");
    let boxes = truth.as_array().expect("a list of boxes");
    assert!(!boxes.is_empty(), "the wall and floor are in view");
    assert!(
        boxes
            .iter()
            .all(|b| b.get("x_min").is_some() && b.get("class").is_some())
    );
    assert!(
        !dir.join("frames/frame_000004_camera.png").exists(),
        "only dumped frames"
    );
    let plain = run_scenario(&sc, &out_dir("dumps_raw_none"));
    assert_eq!(without_timing(&plain), without_timing(&report));
}

/// A sweep on a depth network runs on the monocular profile (obstacle
/// sources beside depth, the memory cleared by the segmentation and kept
/// while still, tight spots retraced, held approaches given up), the file's
/// keys standing over it; oracle sweeps and wall following keep depth alone.
#[test]
fn learned_sweeps_run_the_monocular_profile_under_the_files_keys() {
    use navigator::freespace::Clearing;
    let sweep_cfg = |sc: &Scenario| match &sc.task {
        navigator::Task::Sweep(cfg) => (cfg.retrace_tight_spots, cfg.approach_held_secs),
        _ => (false, 0.0),
    };
    let path = root().join("scenarios/dim_room_sweep.toml");
    let file = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(file.navigator.profile, Profile::Oracle);
    assert_eq!(file.navigator.free_space.sources.declared().count(), 1);
    assert_eq!(sweep_cfg(&file), (false, 0.0));
    let learned = file.with_learned_perception().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(learned.navigator, navigator::NavigatorConfig::for_monocular());
    assert_eq!(sweep_cfg(&learned), (true, 3.0));
    let off = file
        .with_overrides(&[
            "task.retrace_tight_spots=false".into(),
            "navigator.free_space.sources.baseless_box=false".into(),
            "navigator.free_space.sources.depth.clearing=\"depth\"".into(),
            "navigator.free_space.memory_pauses_while_still=false".into(),
            "task.approach_held_secs=0.0".into(),
        ])
        .and_then(|s| s.with_learned_perception())
        .unwrap_or_else(|e| panic!("{e}"));
    let fs = off.navigator.free_space;
    assert_eq!(off.navigator.profile, Profile::Monocular);
    assert_eq!(fs.sources.baseless_box, None, "the file's word stands");
    assert_eq!(fs.sources.depth.clearing, Clearing::Depth);
    assert_eq!(
        fs.sources.floor_edge.map(|r| r.clearing),
        Some(Clearing::DepthAndSegmentation),
        "what the file does not set is the profile's"
    );
    assert!(!fs.memory_pauses_while_still);
    assert_eq!(sweep_cfg(&off), (false, 0.0));
    // A profile named in the file: the monocular settings on oracle perception.
    let named = file
        .with_overrides(&["navigator.profile=\"monocular\"".into()])
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(named.navigator, navigator::NavigatorConfig::for_monocular());
    assert_eq!(sweep_cfg(&named), (true, 3.0));
    let wall = Scenario::from_file(&root().join("scenarios/wall_door_right.toml"))
        .and_then(|s| s.with_learned_perception())
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(wall.navigator.profile, Profile::DepthSensor);
    assert_eq!(wall.navigator.free_space.sources.declared().count(), 1);
}
