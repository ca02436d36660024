//! The `sim` binary: exit codes, messages for bad input, and that nothing
//! looking like a result is left behind by a run that did not happen.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim"))
}

fn out(name: &str) -> PathBuf {
    let p = repo().join("target/test-runs/cli").join(name);
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// Each file in `tests/data/broken_scenarios` starts with
/// `# expect: <phrase>`; running it must exit 2, print the phrase and the
/// file, and write no report.
#[test]
fn broken_scenarios_exit_2_with_a_clear_message_and_no_result() {
    let dir = repo().join("tests/data/broken_scenarios");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("corpus")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 12, "corpus too small");
    for f in files {
        let text = std::fs::read_to_string(&f).expect("readable");
        let phrase = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{}: first line must be `# expect: phrase`", f.display()))
            .trim()
            .to_string();
        let o = out(f.file_stem().and_then(|s| s.to_str()).unwrap_or("x"));
        let res = sim()
            .arg(&f)
            .arg("--out")
            .arg(&o)
            .arg("--quiet")
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert_eq!(
            res.status.code(),
            Some(2),
            "{}: exit {:?}, stderr: {stderr}",
            f.display(),
            res.status.code()
        );
        assert!(
            stderr.contains(&phrase),
            "{}: expected `{phrase}` in: {stderr}",
            f.display()
        );
        let name = f.file_name().and_then(|s| s.to_str()).unwrap_or_default();
        assert!(
            stderr.contains(name),
            "{}: the message must name the file: {stderr}",
            f.display()
        );
        assert!(!stderr.contains("panicked"), "{}: panicked: {stderr}", f.display());
        assert!(!o.join("report.json").exists(), "{}: a report was written", f.display());
    }
}

#[test]
fn missing_scenario_file_exits_2() {
    let res = sim()
        .arg("no/such/scenario.toml")
        .arg("--quiet")
        .output()
        .expect("runs");
    assert_eq!(res.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&res.stderr).contains("no/such/scenario.toml"));
}

#[test]
fn passing_run_exits_0_and_failing_run_exits_1_with_a_failed_report() {
    let o = out("pass");
    let res = sim()
        .arg(repo().join("scenarios/wall_door_right.toml"))
        .args(["--quiet", "--frames", "none", "--out"])
        .arg(&o)
        .output()
        .expect("runs");
    assert_eq!(res.status.code(), Some(0), "{}", String::from_utf8_lossy(&res.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(o.join("report.json")).expect("report")).expect("json");
    assert_eq!(report["passed"], true);
    assert_eq!(report["status"], "passed");

    // Three seconds are not enough to sweep the office.
    let o = out("fail");
    let res = sim()
        .arg(repo().join("scenarios/office_sweep.toml"))
        .args(["--quiet", "--frames", "events", "--time-limit", "3", "--out"])
        .arg(&o)
        .output()
        .expect("runs");
    assert_eq!(res.status.code(), Some(1), "{}", String::from_utf8_lossy(&res.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(o.join("report.json")).expect("report")).expect("json");
    assert_eq!(report["passed"], false);
    assert_eq!(report["status"], "failed");
    assert!(
        o.join("frames").read_dir().expect("frames").count() > 0,
        "event frames are dumped"
    );
}

#[test]
fn bad_command_line_values_exit_2() {
    for args in [
        vec!["--frames", "sometimes"],
        vec!["--time-limit", "-4"],
        vec!["--seeds", "5-2"],
        vec!["--seeds", "1,x"],
        vec!["--seeds", "1-3,2"],
        vec!["--seeds", "1-3", "--seed", "4"],
        vec!["--set", "task"],
        vec!["--set", "task.no_such_key=1"],
        vec!["--set", "task.offset_m=wide"],
        vec!["--set", "seed.x=1"],
        vec!["--time-limit", "1e12"],
        vec!["--seed", "18446744073709551615"],
        vec!["--seeds", "9223372036854775808"],
        vec!["--set", "task.cruise_speed_mps=nan"],
        vec!["--set", "faults.drop_probability=2"],
    ] {
        let res = sim()
            .arg(repo().join("scenarios/wall_door_right.toml"))
            .args(&args)
            .arg("--quiet")
            .output()
            .expect("runs");
        assert_eq!(
            res.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&res.stderr)
        );
    }
}

#[test]
fn bad_render_values_exit_2_with_a_message() {
    for (args, phrase) in [
        (vec!["--size", "8192x8192"], "--size"),
        (vec!["--size", "5000x5000"], "--size"),
        (vec!["--pan", "nan"], "--pan"),
        (vec!["--tilt", "inf"], "--tilt"),
    ] {
        let res = sim()
            .args([
                "render",
                "<built-in>/worlds/office.toml",
                "--robot",
                "turtlebot2",
                "--out",
            ])
            .arg(out("bad_render"))
            .args(&args)
            .output()
            .expect("runs");
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(phrase) && !err.contains("panicked"), "{args:?}: {err}");
    }
}

/// A large garbage file is refused with a short message, not echoed.
#[test]
fn a_huge_garbage_file_gets_a_short_message() {
    let dir = out("garbage");
    std::fs::create_dir_all(&dir).expect("dir");
    for (name, size) in [("long_line.toml", 1usize << 20), ("huge.toml", 50 << 20)] {
        let path = dir.join(name);
        std::fs::write(&path, vec![b'x'; size]).expect("write garbage");
        let res = sim().arg(&path).arg("--quiet").output().expect("runs");
        let err = String::from_utf8_lossy(&res.stderr);
        assert_eq!(res.status.code(), Some(2), "{err}");
        assert!(err.len() < 2000, "{} bytes of error output", err.len());
        assert!(err.contains(name), "{err}");
        let _ = std::fs::remove_file(&path);
    }
}

/// A second run into a folder a live run holds is refused; a lock left by a
/// killed run is taken over.
#[test]
fn a_folder_another_run_holds_is_refused() {
    let o = out("locked");
    let lock = sim::dump::FolderLock::take(&o).expect("the test takes the folder");
    // This process holds the lock: a child `sim` sees a live holder.
    let res = sim()
        .arg(repo().join("scenarios/wall_door_right.toml"))
        .args(["--quiet", "--frames", "none", "--time-limit", "1", "--out"])
        .arg(&o)
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(2), "{err}");
    assert!(err.contains("another run"), "{err}");
    assert!(!o.join("report.json").exists(), "the refused run wrote a report");
    drop(lock);
    // A stale lock (no such process) does not stop a run.
    std::fs::write(o.join(".lock"), "4000000000").expect("stale lock");
    let res = sim()
        .arg(repo().join("scenarios/wall_door_right.toml"))
        .args(["--quiet", "--frames", "none", "--time-limit", "1", "--out"])
        .arg(&o)
        .output()
        .expect("runs");
    assert_eq!(res.status.code(), Some(1), "{}", String::from_utf8_lossy(&res.stderr));
    assert!(!o.join(".lock").exists(), "the lock is removed when the run ends");
}

#[test]
fn render_command_writes_every_output() {
    let o = out("render");
    let res = sim()
        .arg("render")
        .arg(repo().join("worlds/office.toml"))
        .args([
            "--robot",
            "turtlebot2",
            "--pose",
            "2.0,2.0,0.5",
            "--size",
            "160x120",
            "--out",
        ])
        .arg(&o)
        .output()
        .expect("runs");
    assert_eq!(res.status.code(), Some(0), "{}", String::from_utf8_lossy(&res.stderr));
    for f in [
        "view_rgb.png",
        "view_depth.png",
        "view_depth_mm.png",
        "view_semantic.png",
        "view_instance.png",
        "view_boxes.png",
    ] {
        assert!(o.join(f).exists(), "{f} missing");
    }
    let bad = sim()
        .arg("render")
        .arg(repo().join("worlds/office.toml"))
        .args(["--pose", "1,2"])
        .output()
        .expect("runs");
    assert_eq!(bad.status.code(), Some(2));
}

/// The ONNX Runtime library to test with: `CLEANBOT_TEST_ONNXRUNTIME`, else
/// the one inside a pip-installed `onnxruntime` (CI installs it).
fn onnxruntime_library() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("CLEANBOT_TEST_ONNXRUNTIME")
        && !p.is_empty()
    {
        return Some(PathBuf::from(p));
    }
    let out = Command::new("python3")
        .args(["-c", "import onnxruntime, os, glob; print(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__), 'capi', 'libonnxruntime.so*'))[0])"])
        .output()
        .ok()?;
    let p = String::from_utf8_lossy(&out.stdout).trim().to_string();
    (out.status.success() && !p.is_empty()).then(|| PathBuf::from(p))
}

#[test]
fn tract_and_onnx_runtime_agree_in_the_same_binary() {
    let Some(lib) = onnxruntime_library() else {
        eprintln!(
            "skipped: no ONNX Runtime library (pip install onnxruntime==1.31.1, or set CLEANBOT_TEST_ONNXRUNTIME)"
        );
        return;
    };
    let models = repo().join("tests/data/models");
    let run = |extra: &[&str], tag: &str| -> Vec<serde_json::Value> {
        let o = out(tag);
        let mut cmd = sim();
        cmd.args(["bench", "models", "--quick", "--models"])
            .arg(&models)
            .arg("--out")
            .arg(&o)
            .args(extra);
        let res = cmd.output().expect("runs");
        assert_eq!(res.status.code(), Some(0), "{}", String::from_utf8_lossy(&res.stderr));
        let file = std::fs::read_dir(&o)
            .expect("out")
            .filter_map(|e| e.ok())
            .find(|e| e.file_name().to_string_lossy().starts_with("models_bench"))
            .expect("bench json");
        serde_json::from_slice::<Vec<serde_json::Value>>(&std::fs::read(file.path()).expect("json")).expect("rows")
    };
    let tract = run(&[], "bench_tract");
    let lib_s = lib.to_string_lossy().into_owned();
    let ort = run(&["--onnxruntime", &lib_s, "--threads", "2"], "bench_ort");
    assert_eq!(tract.len(), ort.len());
    let mut compared = 0;
    for (t, o) in tract.iter().zip(&ort) {
        assert_eq!(t["model"], o["model"]);
        assert!(
            o["backend"].as_str().is_some_and(|b| b.starts_with("onnxruntime")),
            "{o}"
        );
        assert_eq!(
            t["error"].is_null(),
            o["error"].is_null(),
            "{}: one backend failed: {t} / {o}",
            t["model"]
        );
        if let (Some(a), Some(b)) = (t["output_checksum"].as_f64(), o["output_checksum"].as_f64()) {
            assert!(
                (a - b).abs() <= 1e-3 * (1.0 + a.abs()),
                "{}: tract {a} vs onnxruntime {b}",
                t["model"]
            );
            compared += 1;
        }
    }
    assert!(compared >= 3);
}

#[test]
fn seeds_run_once_each_with_set_keys_and_a_table() {
    // Two seeds of a 4 s office sweep with one key set: each run lands in
    // its own folder with that key applied, the time limit and learned
    // choice survive reseeding, and the table lists both.
    let o = out("seeds");
    let res = sim()
        .arg(repo().join("scenarios/office_sweep.toml"))
        .args(["--quiet", "--frames", "none", "--time-limit", "4", "--seeds", "3,5"])
        .args(["--set", "navigator.free_space.clearance_margin_m=0.06"])
        .args(["--set", "criteria.max_collisions=2"])
        .arg("--out")
        .arg(&o)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&res.stderr);
    // Four seconds do not sweep the office: the batch fails.
    assert_eq!(res.status.code(), Some(1), "{stderr}");
    for seed in [3u64, 5] {
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(o.join(format!("seed_{seed}/report.json"))).expect("report"))
                .expect("json");
        assert_eq!(report["seed"], seed);
        assert_eq!(report["time_limit_secs"], 4.0);
        let bound = report["criteria"]
            .as_array()
            .expect("criteria")
            .iter()
            .find(|c| c["name"] == "collisions")
            .map(|c| c["bound"].clone());
        assert_eq!(bound, Some(serde_json::json!(2.0)), "{report}");
    }
    let rows: serde_json::Value =
        serde_json::from_slice(&std::fs::read(o.join("seeds.json")).expect("seeds.json")).expect("json");
    let seeds: Vec<u64> = rows
        .as_array()
        .expect("rows")
        .iter()
        .filter_map(|r| r["seed"].as_u64())
        .collect();
    assert_eq!(seeds, [3, 5]);
    let table = std::fs::read_to_string(o.join("seeds.md")).expect("seeds.md");
    assert!(
        table.contains("| 3 | failed (litter_share_of_reachable) | 0 / 15 |"),
        "{table}"
    );
    assert!(table.contains("0 of 2 passed"), "{table}");
    // Each row says why its items were missed, as its report does: in 4 s
    // the camera has not shown every item yet.
    for (row, seed) in rows.as_array().expect("rows").iter().zip([3u64, 5]) {
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(o.join(format!("seed_{seed}/report.json"))).expect("report"))
                .expect("json");
        let l = &report["litter"];
        assert_eq!(row["litter_missed"], l["missed"], "{row}");
        let n = |k: &str| l["missed"][k].as_u64().expect("count");
        assert_eq!(
            n("never_in_view") + n("never_detected") + n("not_collected"),
            l["reachable"].as_u64().expect("reachable") - l["collected_reachable"].as_u64().expect("collected"),
            "{l}"
        );
        assert!(n("never_in_view") > 0, "{l}");
    }
    assert!(
        table.contains("missed: never in view / never detected / not collected"),
        "{table}"
    );
    // Different seeds scatter the litter differently.
    let a = std::fs::read_to_string(o.join("seed_3/report.json")).expect("report");
    let b = std::fs::read_to_string(o.join("seed_5/report.json")).expect("report");
    let items = |t: &str| serde_json::from_str::<serde_json::Value>(t).expect("json")["litter"]["items"].clone();
    assert_ne!(items(&a), items(&b));
}
