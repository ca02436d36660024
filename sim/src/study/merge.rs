//! `sim study merge DIR`: one summary of every cell's report, whichever
//! shard or machine ran it. `summary.json` and `summary.md` hold only what
//! the runs decided (so the shards of a study merge to the same bytes as the
//! study run whole); `timing.json` and `timing.md` hold what wall clocks
//! measured (real-time factors, each shard's runs per hour); `plots/` one
//! PNG per numeric override key.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::chart::{self, Panel, Point, Series, XMark};
use super::exec::ShardRecord;
use super::{Cell, Study, StudyError};

/// 95 % two-sided normal quantile.
const Z95: f64 = 1.959_963_984_540_054;

/// The Wilson score interval of `k` successes in `n` trials at 95 %.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    // Exact at the ends: no successes has 0 below, all has 1 above.
    let lo = if k == 0.0 { 0.0 } else { (centre - half).max(0.0) };
    let hi = if k == n { 1.0 } else { (centre + half).min(1.0) };
    (lo, hi)
}

#[derive(Debug, Default, Deserialize)]
struct StatsDigest {
    #[serde(default)]
    count: usize,
    #[serde(default)]
    rms: f64,
    #[serde(default)]
    max_abs: f64,
}

#[derive(Debug, Deserialize)]
struct LitterDigest {
    reachable: usize,
    collected_reachable: usize,
}

#[derive(Debug, Deserialize)]
struct WallDigest {
    #[serde(default)]
    offset_error_straight: StatsDigest,
}

#[derive(Debug, Default, Deserialize)]
struct TimingDigest {
    #[serde(default)]
    wall_time_secs: f64,
}

/// What a summary reads from one report.
#[derive(Debug, Deserialize)]
struct Digest {
    status: String,
    passed: bool,
    #[serde(default)]
    collisions: Vec<serde::de::IgnoredAny>,
    litter: Option<LitterDigest>,
    wall_follow: Option<WallDigest>,
    #[serde(default)]
    sim_time_secs: f64,
    #[serde(default)]
    timing: TimingDigest,
}

fn read_digest(run_dir: &Path) -> Option<Digest> {
    let text = crate::assets::read_text(&run_dir.join("report.json")).ok()?;
    let d: Digest = serde_json::from_str(&text).ok()?;
    (d.status == "passed" || d.status == "failed").then_some(d)
}

/// Pass rate and figures of a group of runs (one scenario and variant, or a
/// task's scenarios pooled).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupRow {
    /// The scenario, or `all <task> scenarios` for a pooled row.
    pub scenario: String,
    pub task: String,
    pub variant: String,
    pub overrides: Vec<String>,
    pub runs: usize,
    /// Cells of the group without a complete report.
    pub missing: usize,
    pub passed: usize,
    /// `None` while no run of the group is complete.
    pub pass_rate: Option<f64>,
    /// 95 % Wilson interval of the pass rate.
    pub pass_rate_ci95: Option<(f64, f64)>,
    /// Sweeps: reachable litter collected, of how much.
    pub litter_collected: usize,
    pub litter_reachable: usize,
    pub litter_share: Option<f64>,
    pub contacts: usize,
    pub runs_with_contacts: usize,
    /// Wall following: the mean over runs of the straight-stretch offset
    /// RMS, and the largest straight-stretch offset error of any run.
    pub offset_rms_m: Option<f64>,
    pub offset_max_error_m: Option<f64>,
}

#[derive(Default)]
struct Acc {
    runs: usize,
    missing: usize,
    passed: usize,
    collected: usize,
    reachable: usize,
    has_litter: bool,
    contacts: usize,
    touching: usize,
    rms_sum: f64,
    rms_n: usize,
    max_err: Option<f64>,
    sim_secs: f64,
    wall_secs: f64,
    rtf: Vec<f64>,
}

impl Acc {
    fn add(&mut self, d: Option<&Digest>) {
        let Some(d) = d else {
            self.missing += 1;
            return;
        };
        self.runs += 1;
        self.passed += usize::from(d.passed);
        if let Some(l) = &d.litter {
            self.has_litter = true;
            self.collected += l.collected_reachable;
            self.reachable += l.reachable;
        }
        self.contacts += d.collisions.len();
        self.touching += usize::from(!d.collisions.is_empty());
        if let Some(w) = &d.wall_follow
            && w.offset_error_straight.count > 0
        {
            self.rms_sum += w.offset_error_straight.rms;
            self.rms_n += 1;
            self.max_err = Some(self.max_err.unwrap_or(0.0).max(w.offset_error_straight.max_abs));
        }
        self.sim_secs += d.sim_time_secs;
        self.wall_secs += d.timing.wall_time_secs;
        if d.timing.wall_time_secs > 0.0 {
            self.rtf.push(d.sim_time_secs / d.timing.wall_time_secs);
        }
    }

    fn row(&self, scenario: &str, task: &str, variant: &str, overrides: &[String]) -> GroupRow {
        GroupRow {
            scenario: scenario.into(),
            task: task.into(),
            variant: variant.into(),
            overrides: overrides.to_vec(),
            runs: self.runs,
            missing: self.missing,
            passed: self.passed,
            pass_rate: (self.runs > 0).then(|| self.passed as f64 / self.runs as f64),
            pass_rate_ci95: (self.runs > 0).then(|| wilson(self.passed, self.runs)),
            litter_collected: self.collected,
            litter_reachable: self.reachable,
            litter_share: (self.has_litter && self.reachable > 0)
                .then(|| self.collected as f64 / self.reachable as f64),
            contacts: self.contacts,
            runs_with_contacts: self.touching,
            offset_rms_m: (self.rms_n > 0).then(|| self.rms_sum / self.rms_n as f64),
            offset_max_error_m: self.max_err,
        }
    }
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub study: String,
    pub description: String,
    pub cells: usize,
    pub complete: usize,
    /// Cells without a complete report, by id.
    pub missing: Vec<String>,
    /// One row per scenario and variant, in the matrix's order.
    pub groups: Vec<GroupRow>,
    /// One row per task and set of overrides, the task's scenarios pooled.
    pub pooled: Vec<GroupRow>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimingRow {
    pub scenario: String,
    pub variant: String,
    pub runs: usize,
    pub sim_time_secs: f64,
    pub wall_time_secs: f64,
    pub real_time_factor_median: Option<f64>,
}

/// `timing.json`: what wall clocks measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimingSummary {
    pub study: String,
    pub groups: Vec<TimingRow>,
    /// Every execution of every shard, by shard.
    pub shards: Vec<ShardRecord>,
}

/// What a merge wrote.
#[derive(Debug)]
pub struct MergeOutcome {
    pub summary: Summary,
    pub timing: TimingSummary,
    pub plots: Vec<PathBuf>,
}

fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    })
}

/// Reads a study folder's record.
pub fn read_study(dir: &Path) -> Result<Study, StudyError> {
    let path = dir.join("study.json");
    let text = crate::assets::read_text(&path).map_err(|e| {
        StudyError::folder(
            &path,
            format!(
                "cannot read ({e}): is {} a study folder (`sim study ... --out DIR`)?",
                dir.display()
            ),
        )
    })?;
    serde_json::from_str(&text).map_err(|e| StudyError::folder(&path, format!("is not a study record: {e}")))
}

/// Merges every cell's report under `dir` into the summaries and plots.
pub fn merge(dir: &Path) -> Result<MergeOutcome, StudyError> {
    let study = read_study(dir)?;
    let digests: Vec<Option<Digest>> = study.cells.iter().map(|c| read_digest(&dir.join(&c.id))).collect();
    // Groups in order of first appearance.
    let mut order: Vec<(String, String)> = Vec::new();
    let mut groups: BTreeMap<(String, String), (Acc, &Cell)> = BTreeMap::new();
    let mut pooled_order: Vec<(String, Vec<String>)> = Vec::new();
    let mut pooled: BTreeMap<(String, Vec<String>), (Acc, &Cell)> = BTreeMap::new();
    for (cell, d) in study.cells.iter().zip(&digests) {
        let k = (cell.scenario.clone(), cell.variant.clone());
        let e = groups.entry(k.clone()).or_insert_with(|| {
            order.push(k);
            (Acc::default(), cell)
        });
        e.0.add(d.as_ref());
        let pk = (cell.task.clone(), cell.overrides.clone());
        let e = pooled.entry(pk.clone()).or_insert_with(|| {
            pooled_order.push(pk);
            (Acc::default(), cell)
        });
        e.0.add(d.as_ref());
    }
    let summary = Summary {
        study: study.name.clone(),
        description: study.description.clone(),
        cells: study.cells.len(),
        complete: digests.iter().filter(|d| d.is_some()).count(),
        missing: study
            .cells
            .iter()
            .zip(&digests)
            .filter(|(_, d)| d.is_none())
            .map(|(c, _)| c.id.clone())
            .collect(),
        groups: order
            .iter()
            .map(|k| {
                let (a, c) = &groups[k];
                a.row(&c.scenario, &c.task, &c.variant, &c.overrides)
            })
            .collect(),
        pooled: pooled_order
            .iter()
            .map(|k| {
                let (a, c) = &pooled[k];
                a.row(&format!("all {} scenarios", c.task), &c.task, &c.variant, &c.overrides)
            })
            .collect(),
    };
    let timing = TimingSummary {
        study: study.name.clone(),
        groups: order
            .iter()
            .map(|k| {
                let (a, c) = &groups[k];
                TimingRow {
                    scenario: c.scenario.clone(),
                    variant: c.variant.clone(),
                    runs: a.runs,
                    sim_time_secs: a.sim_secs,
                    wall_time_secs: a.wall_secs,
                    real_time_factor_median: median(&a.rtf),
                }
            })
            .collect(),
        shards: read_shards(dir),
    };
    let (sj, tj) = (dir.join("summary.json"), dir.join("timing.json"));
    crate::dump::write_atomic(&sj, &pretty(&sj, &summary)?)?;
    crate::dump::write_atomic(&dir.join("summary.md"), summary_markdown(&summary).as_bytes())?;
    crate::dump::write_atomic(&tj, &pretty(&tj, &timing)?)?;
    crate::dump::write_atomic(&dir.join("timing.md"), timing_markdown(&timing).as_bytes())?;
    let mut plots = Vec::new();
    for (key, img) in plots_of(&study, &digests) {
        let path = dir
            .join("plots")
            .join(format!("{}.png", key.replace(['.', '/', '\\'], "_")));
        crate::dump::save_rgb(&path, &img)?;
        plots.push(path);
    }
    Ok(MergeOutcome { summary, timing, plots })
}

/// Pretty JSON with a final newline.
fn pretty<T: Serialize>(path: &Path, v: &T) -> Result<Vec<u8>, StudyError> {
    let mut bytes = serde_json::to_vec_pretty(v).map_err(|e| StudyError::folder(path, e.to_string()))?;
    bytes.push(b'\n');
    Ok(bytes)
}

fn read_shards(dir: &Path) -> Vec<ShardRecord> {
    let Ok(entries) = std::fs::read_dir(dir.join("shards")) else {
        return Vec::new();
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    paths
        .iter()
        .filter_map(|p| crate::assets::read_text(p).ok())
        .filter_map(|t| serde_json::from_str::<Vec<ShardRecord>>(&t).ok())
        .flatten()
        .collect()
}

fn pct(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

fn group_table(s: &mut String, rows: &[GroupRow]) {
    s.push_str("| scenario | variant | runs | passed | pass rate % (95 % CI) | litter % of reachable | contacts (runs) | offset RMS cm | max offset error cm |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|\n");
    let cm = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{:.2}", 100.0 * v));
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {}{} | {} | {} | {} | {} ({}) | {} | {} |",
            r.scenario,
            r.variant,
            r.runs,
            if r.missing > 0 {
                format!(" ({} missing)", r.missing)
            } else {
                String::new()
            },
            r.passed,
            match (r.pass_rate, r.pass_rate_ci95) {
                (Some(p), Some((lo, hi))) => format!("{} ({}-{})", pct(p), pct(lo), pct(hi)),
                _ => "-".into(),
            },
            r.litter_share.map_or_else(
                || "-".to_string(),
                |v| format!("{} ({} of {})", pct(v), r.litter_collected, r.litter_reachable)
            ),
            r.contacts,
            r.runs_with_contacts,
            cm(r.offset_rms_m),
            cm(r.offset_max_error_m),
        );
    }
}

/// `summary.md`.
pub fn summary_markdown(s: &Summary) -> String {
    let mut out = format!("# Study `{}`\n\n", s.study);
    if !s.description.is_empty() {
        let _ = writeln!(out, "{}\n", s.description);
    }
    let _ = writeln!(out, "{} of {} cells complete.", s.complete, s.cells);
    if !s.missing.is_empty() {
        let shown: Vec<&str> = s.missing.iter().take(20).map(String::as_str).collect();
        let _ = writeln!(
            out,
            "\nMissing ({}): {}{}",
            s.missing.len(),
            shown.join(", "),
            if s.missing.len() > shown.len() { ", ..." } else { "" }
        );
    }
    out.push_str("\n## Pooled over each task's scenarios\n\n");
    group_table(&mut out, &s.pooled);
    out.push_str("\n## Per scenario\n\n");
    group_table(&mut out, &s.groups);
    out
}

/// `timing.md`.
pub fn timing_markdown(t: &TimingSummary) -> String {
    let mut out = format!("# Study `{}`: timing\n\n", t.study);
    if !t.shards.is_empty() {
        out.push_str("| shard | workers | cells | already done | ran | errors | wall time s | runs per hour |\n");
        out.push_str("|---|---|---|---|---|---|---|---|\n");
        for r in &t.shards {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {:.1} | {:.0} |",
                r.shard,
                r.workers,
                r.cells,
                r.skipped,
                r.passed + r.failed,
                r.errors.len(),
                r.wall_time_secs,
                r.runs_per_hour
            );
        }
        out.push('\n');
    }
    out.push_str("| scenario | variant | runs | simulated s | wall s | median real-time factor |\n");
    out.push_str("|---|---|---|---|---|---|\n");
    for r in &t.groups {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {:.0} | {:.1} | {} |",
            r.scenario,
            r.variant,
            r.runs,
            r.sim_time_secs,
            r.wall_time_secs,
            r.real_time_factor_median
                .map_or_else(|| "-".into(), |v| format!("{v:.1}x"))
        );
    }
    out
}

/// One curve of a plot: its runs by x value.
type Curve = BTreeMap<u64, (f64, Acc)>;

/// One chart per override key with numeric values: for each task (pooled
/// thick, each scenario thin), pass rate with its Wilson interval and, for
/// sweeps, the litter share, against the key's value. Cells that do not set
/// the key join at its axis `default` when the study gives one. Only cells
/// whose other overrides agree with the most common setting of them form a
/// curve.
fn plots_of(study: &Study, digests: &[Option<Digest>]) -> Vec<(String, navigator::image::RgbImage)> {
    let parsed: Vec<BTreeMap<&str, &str>> = study
        .cells
        .iter()
        .map(|c| c.overrides.iter().filter_map(|o| o.split_once('=')).collect())
        .collect();
    let mut keys: Vec<&str> = Vec::new();
    for p in &parsed {
        for (k, v) in p {
            if v.parse::<f64>().is_ok() && !keys.contains(k) {
                keys.push(k);
            }
        }
    }
    keys.sort_unstable();
    let mut out = Vec::new();
    for key in keys {
        let axis = study.axes.iter().find(|a| a.key == key);
        // (task, scenario or pooled) -> curve; rest of the overrides fixed.
        let mut rests: BTreeMap<Vec<(&str, &str)>, usize> = BTreeMap::new();
        let x_of = |p: &BTreeMap<&str, &str>| -> Option<f64> {
            match p.get(key) {
                Some(v) => v.parse::<f64>().ok(),
                None => axis.and_then(|a| a.default),
            }
        };
        fn rest_of<'a>(p: &BTreeMap<&'a str, &'a str>, key: &str) -> Vec<(&'a str, &'a str)> {
            p.iter().filter(|(k, _)| **k != key).map(|(k, v)| (*k, *v)).collect()
        }
        for p in &parsed {
            if x_of(p).is_some() {
                *rests.entry(rest_of(p, key)).or_default() += usize::from(p.contains_key(key));
            }
        }
        let Some(rest) = rests.iter().max_by_key(|(_, n)| **n).map(|(r, _)| r.clone()) else {
            continue;
        };
        // Only scenarios (and their tasks) that set the key somewhere: the
        // others' plain cells are not points on its curve.
        let setting: std::collections::BTreeSet<&str> = study
            .cells
            .iter()
            .zip(&parsed)
            .filter(|(_, p)| p.contains_key(key))
            .map(|(c, _)| c.scenario.as_str())
            .collect();
        let mut curves: BTreeMap<(String, String), Curve> = BTreeMap::new();
        for ((cell, p), d) in study.cells.iter().zip(&parsed).zip(digests) {
            let Some(x) = x_of(p) else { continue };
            if rest_of(p, key) != rest || !setting.contains(cell.scenario.as_str()) {
                continue;
            }
            for who in [format!("all {}", cell.task), cell.scenario.clone()] {
                let curve = curves.entry((cell.task.clone(), who)).or_default();
                curve
                    .entry(x.to_bits())
                    .or_insert_with(|| (x, Acc::default()))
                    .1
                    .add(d.as_ref());
            }
        }
        if !curves.values().any(|c| c.len() >= 2) {
            continue;
        }
        let tasks: Vec<String> = {
            let mut t: Vec<String> = curves.keys().map(|(t, _)| t.clone()).collect();
            t.dedup();
            t
        };
        let mut pass = Vec::new();
        let mut litter = Vec::new();
        for (ti, task) in tasks.iter().enumerate() {
            let colour = chart::PALETTE[ti % chart::PALETTE.len()];
            for ((t, who), curve) in &curves {
                if t != task {
                    continue;
                }
                let pooled = who.starts_with("all ");
                let mut pts: Vec<(f64, &Acc)> = curve.values().map(|(x, a)| (*x, a)).collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let style = |label: String, points: Vec<Point>| Series {
                    label,
                    colour: if pooled { colour } else { chart::light(colour) },
                    width: if pooled { 2.5 } else { 1.0 },
                    points,
                };
                let label = if pooled {
                    format!("{who} scenarios (pooled; bars: 95 % Wilson interval)")
                } else {
                    format!("{who} (thin)")
                };
                pass.push(style(
                    label.clone(),
                    pts.iter()
                        .filter(|(_, a)| a.runs > 0)
                        .map(|(x, a)| {
                            let (lo, hi) = wilson(a.passed, a.runs);
                            Point {
                                x: *x,
                                y: a.passed as f64 / a.runs as f64,
                                interval: pooled.then_some((lo, hi)),
                            }
                        })
                        .collect(),
                ));
                if task == "sweep" {
                    litter.push(style(
                        label,
                        pts.iter()
                            .filter(|(_, a)| a.reachable > 0)
                            .map(|(x, a)| Point {
                                x: *x,
                                y: a.collected as f64 / a.reachable as f64,
                                interval: None,
                            })
                            .collect(),
                    ));
                }
            }
        }
        // Pooled curves last, drawn over the thin ones.
        let by_width = |v: &mut Vec<Series>| v.sort_by(|a, b| a.width.total_cmp(&b.width));
        by_width(&mut pass);
        by_width(&mut litter);
        let mut panels = vec![Panel {
            title: "pass rate".into(),
            y_max: 1.0,
            series: pass,
        }];
        if !litter.is_empty() {
            panels.push(Panel {
                title: "share of reachable litter collected".into(),
                y_max: 1.0,
                series: litter,
            });
        }
        let marks: Vec<XMark> = axis
            .map(|a| {
                a.marks
                    .iter()
                    .map(|m| XMark {
                        x: m.value,
                        label: m.label.clone(),
                    })
                    .collect()
            })
            .unwrap_or_default();
        let x_label = axis.and_then(|a| a.label.clone()).unwrap_or_else(|| key.to_string());
        let title = if rest.is_empty() {
            format!("{}: {x_label}", study.name)
        } else {
            let r: Vec<String> = rest.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!("{}: {x_label} ({})", study.name, r.join(", "))
        };
        out.push((key.to_string(), chart::render(&title, &x_label, &panels, &marks)));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // Wilson (1927) / Newcombe (1998) example: 81 of 263 -> 0.2553-0.3662.
        let (lo, hi) = wilson(81, 263);
        assert!((lo - 0.2553).abs() < 5e-4 && (hi - 0.3662).abs() < 5e-4, "{lo} {hi}");
        let (lo, hi) = wilson(10, 10);
        assert!((lo - 0.7225).abs() < 5e-4 && hi == 1.0, "{lo} {hi}");
        let (lo, hi) = wilson(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 5e-4, "{lo} {hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn medians() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
    }
}
