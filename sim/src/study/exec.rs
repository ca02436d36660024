//! Running a shard of a study: each cell is a `sim run` child process (so a
//! run that fails hard takes only itself down, and memory is returned after
//! each), on N workers, skipping cells whose report is complete.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::{Cell, Shard, Study, StudyError};

/// How a shard is run.
#[derive(Clone, Debug)]
pub struct ExecOptions {
    /// The `sim` executable the cells run with (normally this one).
    pub exe: PathBuf,
    /// The study's folder, shared by every shard.
    pub out_dir: PathBuf,
    pub workers: usize,
    pub shard: Shard,
    pub progress: bool,
    /// Passed on to each run: `--assets` and `--onnxruntime`.
    pub assets: Option<PathBuf>,
    pub onnxruntime: Option<PathBuf>,
}

/// What became of one cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellOutcome {
    /// A complete report was already there.
    Skipped,
    Passed,
    Failed,
    /// The run could not start or stopped without a complete report (see
    /// the cell's `.log`).
    Error,
    /// The study was stopped while the run went on.
    Interrupted,
}

/// One execution of a shard, appended to `shards/shard_K_of_N.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    pub study: String,
    pub shard: String,
    pub workers: usize,
    pub cells: usize,
    pub skipped: usize,
    pub passed: usize,
    pub failed: usize,
    pub errors: Vec<String>,
    pub interrupted: usize,
    pub wall_time_secs: f64,
    /// Runs finished per hour of wall time (skipped ones not counted).
    pub runs_per_hour: f64,
}

/// The parts of a report a study reads.
#[derive(Debug, Deserialize)]
pub(crate) struct ReportStatus {
    pub status: String,
}

/// Whether a run folder holds a finished report (passed or failed; a
/// `running`, `interrupted` or unreadable one is not).
pub fn report_complete(run_dir: &Path) -> bool {
    let Ok(text) = crate::assets::read_text(&run_dir.join("report.json")) else {
        return false;
    };
    serde_json::from_str::<ReportStatus>(&text).is_ok_and(|r| r.status == "passed" || r.status == "failed")
}

/// The study's record in its folder: written by the first shard, the same
/// for every other (a folder holding another study is refused).
pub fn claim_folder(study: &Study, out_dir: &Path) -> Result<(), StudyError> {
    std::fs::create_dir_all(out_dir).map_err(|e| StudyError::folder(out_dir, format!("cannot create: {e}")))?;
    let path = out_dir.join("study.json");
    if let Ok(text) = crate::assets::read_text(&path) {
        let existing: Study = serde_json::from_str(&text)
            .map_err(|e| StudyError::folder(&path, format!("is not a study record ({e}); give another --out")))?;
        if !study.same_matrix(&existing) {
            return Err(StudyError::folder(
                out_dir,
                format!(
                    "holds the study `{}` with other cells; give another --out, or remove the folder to start over",
                    existing.name
                ),
            ));
        }
    }
    let json = serde_json::to_vec_pretty(study).map_err(|e| StudyError::folder(&path, e.to_string()))?;
    crate::dump::write_atomic(&path, &json)?;
    Ok(())
}

fn command_for(study: &Study, cell: &Cell, run_dir: &Path, opts: &ExecOptions) -> Command {
    let mut cmd = Command::new(&opts.exe);
    if let Some(a) = &opts.assets {
        cmd.arg("--assets").arg(a);
    }
    cmd.arg("run").arg(&cell.scenario_file);
    cmd.arg("--seed").arg(cell.seed.to_string());
    for o in &cell.overrides {
        cmd.arg("--set").arg(o);
    }
    cmd.arg("--out").arg(run_dir);
    cmd.arg("--frames").arg(&study.frames);
    cmd.arg("--quiet");
    if study.learned {
        cmd.arg("--learned");
    }
    if let Some(t) = study.time_limit_secs {
        cmd.arg("--time-limit").arg(t.to_string());
    }
    if let Some(lib) = &opts.onnxruntime {
        cmd.arg("--onnxruntime").arg(lib);
    }
    cmd
}

/// How long a child may go on after a stop before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(10);

fn run_cell(study: &Study, cell: &Cell, opts: &ExecOptions, stop: &AtomicBool) -> (CellOutcome, Option<String>) {
    let run_dir = opts.out_dir.join(&cell.id);
    if report_complete(&run_dir) {
        return (CellOutcome::Skipped, None);
    }
    if stop.load(Ordering::SeqCst) {
        return (CellOutcome::Interrupted, None);
    }
    let log_path = run_dir.with_extension("log");
    let fail = |why: String| (CellOutcome::Error, Some(format!("{}: {why}", cell.id)));
    if let Err(e) = std::fs::create_dir_all(&run_dir) {
        return fail(format!("cannot create {}: {e}", run_dir.display()));
    }
    let log = match std::fs::File::create(&log_path) {
        Ok(f) => f,
        Err(e) => return fail(format!("cannot create {}: {e}", log_path.display())),
    };
    let log2 = match log.try_clone() {
        Ok(f) => f,
        Err(e) => return fail(format!("cannot share {}: {e}", log_path.display())),
    };
    let mut child = match command_for(study, cell, &run_dir, opts)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(log2)
        .spawn()
    {
        Ok(c) => c,
        Err(e) => return fail(format!("cannot start {}: {e}", opts.exe.display())),
    };
    let mut stopped_at: Option<Instant> = None;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) => {}
            Err(_) => break None,
        }
        if stop.load(Ordering::SeqCst) {
            let t = *stopped_at.get_or_insert_with(Instant::now);
            if t.elapsed() > STOP_GRACE {
                let _ = child.kill();
                let _ = child.wait();
                return (CellOutcome::Interrupted, None);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if report_complete(&run_dir) {
        let passed = status.is_some_and(|s| s.success());
        return (
            if passed {
                CellOutcome::Passed
            } else {
                CellOutcome::Failed
            },
            None,
        );
    }
    if stop.load(Ordering::SeqCst) {
        return (CellOutcome::Interrupted, None);
    }
    let code = status
        .and_then(|s| s.code())
        .map_or_else(|| "a signal".to_string(), |c| format!("exit status {c}"));
    fail(format!(
        "ended by {code} without a complete report; see {}",
        log_path.display()
    ))
}

/// Runs the shard's cells that have no complete report yet, on
/// `opts.workers` workers; a stop lets running cells finish (or kills them
/// after a grace time) and starts no more.
pub fn execute(study: &Study, opts: &ExecOptions, stop: &AtomicBool) -> Result<ShardRecord, StudyError> {
    claim_folder(study, &opts.out_dir)?;
    let cells: Vec<&Cell> = study.shard(opts.shard).collect();
    let queue = Mutex::new(cells.iter().copied().collect::<VecDeque<&Cell>>());
    let outcomes: Mutex<Vec<(CellOutcome, Option<String>)>> = Mutex::new(Vec::new());
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(cells.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} cells, {elapsed_precise} (eta {eta}) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_prefix(format!("{} {}", study.name, opts.shard));
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let t0 = Instant::now();
    let workers = opts.workers.clamp(1, 256).min(cells.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                loop {
                    let next = queue
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .pop_front();
                    let Some(cell) = next else { break };
                    let outcome = run_cell(study, cell, opts, stop);
                    let mut o = outcomes.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                    if let Some(e) = &outcome.1 {
                        bar.println(format!("error: {e}"));
                    }
                    o.push(outcome);
                    let count = |k: CellOutcome| o.iter().filter(|(c, _)| *c == k).count();
                    bar.set_message(format!(
                        "{} passed, {} failed, {} errors, {} already done",
                        count(CellOutcome::Passed),
                        count(CellOutcome::Failed),
                        count(CellOutcome::Error),
                        count(CellOutcome::Skipped)
                    ));
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish();
    let wall_time_secs = t0.elapsed().as_secs_f64();
    let outcomes = outcomes.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    let count = |k: CellOutcome| outcomes.iter().filter(|(c, _)| *c == k).count();
    let ran = count(CellOutcome::Passed) + count(CellOutcome::Failed);
    let record = ShardRecord {
        study: study.name.clone(),
        shard: opts.shard.to_string(),
        workers,
        cells: cells.len(),
        skipped: count(CellOutcome::Skipped),
        passed: count(CellOutcome::Passed),
        failed: count(CellOutcome::Failed),
        errors: outcomes.iter().filter_map(|(_, e)| e.clone()).collect(),
        interrupted: count(CellOutcome::Interrupted) + (cells.len() - outcomes.len()),
        wall_time_secs,
        runs_per_hour: if wall_time_secs > 0.0 {
            3600.0 * ran as f64 / wall_time_secs
        } else {
            0.0
        },
    };
    // Every execution of the shard, oldest first: a rerun that only skips
    // complete cells does not hide the one that ran them.
    let path = opts
        .out_dir
        .join("shards")
        .join(format!("shard_{}_of_{}.json", opts.shard.index + 1, opts.shard.count));
    let mut history: Vec<ShardRecord> = crate::assets::read_text(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    history.push(record.clone());
    let json = serde_json::to_vec_pretty(&history).map_err(|e| StudyError::folder(&path, e.to_string()))?;
    crate::dump::write_atomic(&path, &json)?;
    Ok(record)
}

/// Whether every cell of the study (all shards) has a complete report.
pub fn all_complete(study: &Study, out_dir: &Path) -> bool {
    study.cells.iter().all(|c| report_complete(&out_dir.join(&c.id)))
}
