//! A `sim` binary copied out of the build tree, as `cargo install` leaves
//! it, run from a directory outside the checkout: robot specs, the font,
//! the shipped worlds and the default scenario come from the binary; the
//! networks come from the asset folder it finds (`--assets`, then
//! `CLEANBOT_ASSETS`, then `assets/` beside the executable, then the source
//! tree), and a missing model folder is a clear error.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};

/// Held while a test writes an executable and while one spawns a process.
/// A process forked while another thread has the copy open for writing
/// keeps that file descriptor until it execs, and executing the copy then
/// fails with "Text file busy" (ETXTBSY).
static WRITE_OR_SPAWN: Mutex<()> = Mutex::new(());

fn write_or_spawn() -> MutexGuard<'static, ()> {
    WRITE_OR_SPAWN.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("checkout")
}

/// A fresh folder outside the checkout.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cleanbot-installed-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The test's `sim` copied into `dir/bin/`.
fn installed_sim(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).expect("bin dir");
    let exe = bin.join("sim");
    let _guard = write_or_spawn();
    std::fs::copy(env!("CARGO_BIN_EXE_sim"), &exe).expect("copy the binary");
    exe
}

fn run_in(exe: &Path, cwd: &Path, args: &[&str]) -> Output {
    let child = {
        let _guard = write_or_spawn();
        Command::new(exe)
            .current_dir(cwd)
            .args(args)
            .env_remove("CLEANBOT_ASSETS")
            .env_remove("CLEANBOT_MODELS")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the copied binary runs")
    };
    child.wait_with_output().expect("the copied binary's output")
}

fn text(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn a_copied_binary_renders_and_runs_oracle_scenarios_with_an_empty_asset_folder() {
    let dir = scratch("oracle");
    let exe = installed_sim(&dir);
    let empty = dir.join("empty-assets");
    std::fs::create_dir_all(&empty).expect("empty assets");
    let work = dir.join("work");
    std::fs::create_dir_all(&work).expect("work dir");
    let empty_arg = empty.to_str().expect("utf-8 temp path");

    // A compiled-in world and robot.
    let o = run_in(
        &exe,
        &work,
        &[
            "render",
            "<built-in>/worlds/office.toml",
            "--robot",
            "turtlebot2",
            "--pose",
            "2.6,2.2,0.3",
            "--size",
            "160x120",
            "--out",
            "view",
            "--assets",
            empty_arg,
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        work.join("view").read_dir().expect("view folder").count() >= 4,
        "{}",
        text(&o)
    );

    // A user's own scenario and world, in a folder of their own, with
    // annotated frames (the font).
    std::fs::create_dir_all(work.join("scenarios")).expect("scenarios");
    std::fs::create_dir_all(work.join("worlds")).expect("worlds");
    for f in ["scenarios/wall_door_right.toml", "worlds/wall_door.toml"] {
        std::fs::copy(repo().join(f), work.join(f)).expect("copy scenario files");
    }
    let o = run_in(
        &exe,
        &work,
        &[
            "scenarios/wall_door_right.toml",
            "--time-limit",
            "3",
            "--frames",
            "every:10",
            "--quiet",
            "--out",
            "run",
            "--assets",
            empty_arg,
        ],
    );
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", text(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(work.join("run/report.json")).expect("report")).expect("json");
    assert!(
        ["passed", "failed"].contains(&report["status"].as_str().unwrap_or_default()),
        "{report}"
    );
    assert!(work.join("run/frames").read_dir().expect("frames").count() > 0);

    // The default scenario runs networks: with no models it says where it looked.
    let o = run_in(&exe, &work, &["--assets", empty_arg, "--quiet", "--out", "default"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no model manifest") && err.contains(empty_arg), "{err}");
    assert!(err.contains("--assets") && err.contains("CLEANBOT_ASSETS"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!work.join("default/report.json").exists());

    // An --assets folder that does not exist is refused up front.
    let o = run_in(&exe, &work, &["--assets", "no/such/folder", "--quiet"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no/such/folder"),
        "{}",
        text(&o)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn a_copied_binary_finds_the_networks_beside_itself_before_the_source_tree() {
    let dir = scratch("beside");
    let exe = installed_sim(&dir);
    let beside = dir.join("bin/assets");
    std::fs::create_dir_all(&beside).expect("assets beside the binary");
    std::os::unix::fs::symlink(repo().join("assets/models"), beside.join("models")).expect("link the models");
    let work = dir.join("work");
    std::fs::create_dir_all(&work).expect("work dir");

    // The default scenario, on the shipped networks, for two simulated seconds.
    let o = run_in(
        &exe,
        &work,
        &["--time-limit", "2", "--frames", "none", "--quiet", "--out", "default"],
    );
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let models_line = err.lines().find(|l| l.starts_with("models: ")).unwrap_or_default();
    assert!(
        Path::new(models_line.trim_start_matches("models: ")).starts_with(&beside),
        "the networks should come from beside the binary: {err}"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(work.join("default/report.json")).expect("report")).expect("json");
    assert_eq!(report["scenario_file"], "<built-in>/scenarios/default.toml", "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}
