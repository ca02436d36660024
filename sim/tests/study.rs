//! `sim study`: shards run as separate processes merge to the same summary,
//! byte for byte, as the study run whole; a stopped study resumes where it
//! stopped; the scheduler's variables choose the shard; bad studies and
//! foreign folders are refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn sim() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sim"));
    for v in [
        "JOB_COMPLETION_INDEX",
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
    ] {
        c.env_remove(v);
    }
    c
}

fn fresh(name: &str) -> PathBuf {
    let p = repo().join("target/test-runs/study").join(name);
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).expect("test folder");
    p
}

/// A study of 8 short wall-following runs, written beside its outputs.
fn study_file(dir: &Path, name: &str) -> PathBuf {
    let scenarios = repo().join("scenarios");
    let text = format!(
        r#"name = "{name}"
seeds = "1-2"
scenarios = ["{a}", "{b}"]
time_limit_secs = 15
[matrix]
"perception.perturb.seg_boundary_px" = [0.0, 6.0]
[[axis]]
key = "perception.perturb.seg_boundary_px"
label = "boundary error (px)"
marks = [{{ value = 3.0, label = "a network" }}]
"#,
        a = scenarios.join("wall_door_right.toml").display(),
        b = scenarios.join("wall_pipe_left.toml").display(),
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("study file");
    path
}

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn shards_in_separate_processes_merge_to_the_unsharded_summary() {
    let dir = fresh("shards");
    let file = study_file(&dir, "small");
    let whole = dir.join("whole");
    let o = sim()
        .args(["study"])
        .arg(&file)
        .arg("--out")
        .arg(&whole)
        .args(["--workers", "2", "--quiet"])
        .output()
        .expect("runs");
    ok(&o, "unsharded study");
    let sharded = dir.join("sharded");
    // All three at once, as a scheduler would start them.
    let children: Vec<_> = (1..=3)
        .map(|k| {
            sim()
                .args(["study"])
                .arg(&file)
                .arg("--out")
                .arg(&sharded)
                .args(["--shard", &format!("{k}/3"), "--workers", "1", "--quiet"])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("starts")
        })
        .collect();
    for c in children {
        ok(&c.wait_with_output().expect("ends"), "a shard");
    }
    let o = sim().args(["study", "merge"]).arg(&sharded).output().expect("runs");
    ok(&o, "merge");
    for f in ["summary.json", "summary.md", "study.json"] {
        assert_eq!(read(&whole.join(f)), read(&sharded.join(f)), "{f} differs");
    }
    let summary: serde_json::Value = serde_json::from_slice(&read(&whole.join("summary.json"))).expect("json");
    assert_eq!(summary["cells"], 8);
    assert_eq!(summary["complete"], 8);
    assert_eq!(summary["groups"].as_array().map(Vec::len), Some(4));
    let pooled = summary["pooled"].as_array().expect("pooled rows");
    assert_eq!(pooled.len(), 2);
    for row in pooled {
        assert_eq!(row["runs"], 4);
        let (lo, hi) = (row["pass_rate_ci95"][0].as_f64(), row["pass_rate_ci95"][1].as_f64());
        let rate = row["pass_rate"].as_f64().expect("a complete group has a rate");
        assert!(lo.is_some_and(|l| l <= rate) && hi.is_some_and(|h| h >= rate), "{row}");
    }
    // Every shard left its account; the timing table lists them.
    for k in 1..=3 {
        assert!(sharded.join(format!("shards/shard_{k}_of_3.json")).is_file());
    }
    let timing = String::from_utf8(read(&sharded.join("timing.md"))).expect("utf-8");
    assert!(timing.contains("| 2/3 | 1 |"), "{timing}");
    assert!(whole.join("plots/perception_perturb_seg_boundary_px.png").is_file());
}

#[test]
fn a_stopped_study_redoes_only_what_is_not_complete() {
    let dir = fresh("resume");
    let file = study_file(&dir, "resume");
    let out = dir.join("out");
    let run = || {
        let o = sim()
            .args(["study"])
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .args(["--workers", "2", "--quiet"])
            .output()
            .expect("runs");
        ok(&o, "study");
        let r: serde_json::Value = serde_json::from_slice(&read(&out.join("shards/shard_1_of_1.json"))).expect("json");
        // The latest execution, after the earlier ones.
        r.as_array()
            .and_then(|a| a.last())
            .cloned()
            .expect("a history of executions")
    };
    let first = run();
    assert_eq!(first["skipped"], 0);
    let summary = read(&out.join("summary.json"));
    // One run killed half-way (its report still says running), one never
    // started.
    let half = out.join("wall_door_right/seg_boundary_px=6.0/seed_2/report.json");
    let text = String::from_utf8(read(&half)).expect("utf-8");
    let status_line = text
        .lines()
        .find(|l| l.trim_start().starts_with("\"status\""))
        .expect("status");
    std::fs::write(&half, text.replacen(status_line, "  \"status\": \"running\",", 1)).expect("write");
    std::fs::remove_dir_all(out.join("wall_pipe_left/seg_boundary_px=0.0/seed_1")).expect("remove");
    let second = run();
    assert_eq!(second["skipped"], 6, "{second}");
    let history: serde_json::Value =
        serde_json::from_slice(&read(&out.join("shards/shard_1_of_1.json"))).expect("json");
    assert_eq!(history.as_array().map(Vec::len), Some(2), "both executions kept");
    assert_eq!(
        second["passed"].as_u64().unwrap_or(0) + second["failed"].as_u64().unwrap_or(0),
        2
    );
    assert_eq!(
        read(&out.join("summary.json")),
        summary,
        "the redone runs repeat exactly"
    );
}

#[test]
fn scheduler_variables_choose_the_shard() {
    let dir = fresh("scheduler");
    let file = study_file(&dir, "sched");
    let list = |envs: &[(&str, &str)], extra: &[&str]| {
        let mut c = sim();
        c.args(["study"]).arg(&file).arg("--list").args(extra);
        for (k, v) in envs {
            c.env(k, v);
        }
        c.output().expect("runs")
    };
    let indices = |o: &Output| -> Vec<usize> {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| l.split('\t').next()?.parse().ok())
            .collect()
    };
    let o = list(
        &[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ],
        &[],
    );
    ok(&o, "slurm");
    assert_eq!(indices(&o), [1, 4, 7]);
    let o = list(&[("JOB_COMPLETION_INDEX", "0")], &["--shards", "4"]);
    ok(&o, "kubernetes");
    assert_eq!(indices(&o), [0, 4]);
    // --shard wins over the environment.
    let o = list(&[("JOB_COMPLETION_INDEX", "0")], &["--shard", "4/4"]);
    ok(&o, "flag");
    assert_eq!(indices(&o), [3, 7]);
    let o = list(&[("JOB_COMPLETION_INDEX", "0")], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--shards"),
        "names what is missing"
    );
    let o = list(&[], &[]);
    ok(&o, "whole");
    assert_eq!(indices(&o), (0..8).collect::<Vec<_>>());
}

#[test]
fn bad_studies_and_foreign_folders_are_refused() {
    let dir = fresh("refused");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        format!(
            "name = \"bad\"\nscenarios = [\"{}\"]\n[matrix]\n\"task.offset_mm\" = [1]\n",
            repo().join("scenarios/wall_door_right.toml").display()
        ),
    )
    .expect("write");
    let o = sim().args(["study"]).arg(&bad).output().expect("runs");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml") && err.contains("offset_mm"), "{err}");
    // A folder that holds another study's cells is not overwritten.
    let out = dir.join("out");
    let a = study_file(&dir, "first");
    let o = sim()
        .args(["study"])
        .arg(&a)
        .arg("--out")
        .arg(&out)
        .args(["--shard", "1/8", "--quiet"])
        .output()
        .expect("runs");
    ok(&o, "first study");
    let before = read(&out.join("study.json"));
    let b = study_file(&dir, "second");
    let o = sim()
        .args(["study"])
        .arg(&b)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds the study `first`"));
    assert_eq!(read(&out.join("study.json")), before);
    // Merging a folder that is no study says so.
    let o = sim().args(["study", "merge"]).arg(&dir).output().expect("runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("study folder"));
    // A partial study merges, says what is missing, and exits 1.
    let o = sim().args(["study", "merge"]).arg(&out).output().expect("runs");
    assert_eq!(o.status.code(), Some(1));
    let s: serde_json::Value = serde_json::from_slice(&read(&out.join("summary.json"))).expect("json");
    assert_eq!(s["complete"], 1);
    assert_eq!(s["missing"].as_array().map(Vec::len), Some(7));
}

#[test]
fn a_learned_study_runs_its_cells_on_the_networks() {
    let dir = fresh("learned");
    let file = dir.join("learned.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"learned\"\nlearned = true\ntime_limit_secs = 4\nseeds = [1]\nscenarios = [\"{}\"]\n",
            repo().join("scenarios/wall_door_right.toml").display()
        ),
    )
    .expect("write");
    let out = dir.join("out");
    let o = sim()
        .args(["study"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args(["--quiet"])
        .output()
        .expect("runs");
    ok(&o, "learned study");
    let report: serde_json::Value =
        serde_json::from_slice(&read(&out.join("wall_door_right/base/seed_1/report.json"))).expect("json");
    assert_eq!(report["perception"]["segmenter"], "learned");
    assert_eq!(report["perception"]["wall_objects"], "learned");
    assert_eq!(report["time_limit_secs"], 4.0);
}
