//! Studies: a matrix of scenarios × overrides × seeds, each cell one run
//! folder with its `report.json`, run on local workers ([`exec`]), split
//! into deterministic shards for a scheduler ([`Shard`]), and merged into
//! one summary with plots ([`merge`]).
//!
//! A study file:
//!
//! ```toml
//! name = "speeds"
//! seeds = "1-8"                       # or [1, 2, 3]; default: each scenario's own
//! scenarios = ["../scenarios/office_sweep.toml"]
//! [set]                               # fixed `--set` keys for every cell
//! "camera.width_px" = 160
//! [matrix]                            # every combination of these values
//! "task.cruise_speed_mps" = [0.2, 0.3]
//!
//! [[part]]                            # optional: more blocks, each with its
//! scenarios = ["../scenarios/wall_door_right.toml"]   # own scenarios, seeds,
//! matrix = { "navigator.max_frame_age_secs" = [0.2, 0.4] }  # set and matrix
//!
//! [[axis]]                            # optional: how plots name a key
//! key = "task.cruise_speed_mps"
//! label = "cruise speed (m/s)"
//! default = 0.25                      # the value of cells that do not set it
//! marks = [{ value = 0.25, label = "shipped" }]
//! ```
//!
//! Without `[[part]]` the top-level `scenarios`, `set` and `matrix` are the
//! one block; with parts they are what every part inherits. The expanded
//! matrix is written to `study.json` in the output folder; its order (parts,
//! then scenarios, then the matrix's keys in sorted order, then seeds)
//! numbers the cells, and shard `K/N` takes the cells whose number is
//! `K-1` modulo `N`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::scenario::Scenario;
use crate::world::{LoadError, parse_toml};

pub mod chart;
pub mod exec;
pub mod merge;

/// The largest matrix a study may expand to.
pub const MAX_CELLS: usize = 100_000;

/// Why a study could not be read, run or merged.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error("{path}: {reason}")]
    Folder { path: PathBuf, reason: String },
    #[error("shard: {0}")]
    Shard(String),
    #[error(transparent)]
    Write(#[from] crate::dump::DumpError),
}

impl StudyError {
    fn folder(path: &Path, reason: impl Into<String>) -> Self {
        StudyError::Folder {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RawSeeds {
    Spec(String),
    List(Vec<u64>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStudy {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    scenarios: Vec<String>,
    seeds: Option<RawSeeds>,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
    #[serde(default)]
    matrix: BTreeMap<String, Vec<toml::Value>>,
    /// Run every cell on the shipped networks (`sim run --learned`).
    #[serde(default)]
    learned: bool,
    time_limit_secs: Option<f64>,
    /// Frame dumps per run (`none` unless given).
    frames: Option<String>,
    #[serde(default)]
    part: Vec<RawPart>,
    #[serde(default)]
    axis: Vec<Axis>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPart {
    scenarios: Option<Vec<String>>,
    seeds: Option<RawSeeds>,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
    #[serde(default)]
    matrix: BTreeMap<String, Vec<toml::Value>>,
}

/// A point marked on a key's plots (an operating point, a shipped value).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mark {
    pub value: f64,
    pub label: String,
}

/// How plots show one override key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    pub key: String,
    #[serde(default)]
    pub label: Option<String>,
    /// The value that cells which do not set the key run with, so that
    /// they appear on its plots.
    #[serde(default)]
    pub default: Option<f64>,
    #[serde(default)]
    pub marks: Vec<Mark>,
}

/// One run of the study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Position in the expanded matrix (what sharding divides).
    pub index: usize,
    /// `<scenario>/<variant>/seed_<n>`: the run folder under the study's.
    pub id: String,
    pub scenario: String,
    /// The scenario file as the study names it, resolved against the study
    /// file's folder.
    pub scenario_file: String,
    /// `sweep` or `wall_follow`.
    pub task: String,
    /// `base` without matrix values, else the matrix's values in short
    /// (with a hash where two variants of a scenario would share a name).
    pub variant: String,
    /// `key=VALUE` (VALUE in TOML), sorted by key: the `--set` arguments.
    pub overrides: Vec<String>,
    pub seed: u64,
}

/// A study expanded to its cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Study {
    pub name: String,
    pub description: String,
    pub learned: bool,
    pub time_limit_secs: Option<f64>,
    pub frames: String,
    pub axes: Vec<Axis>,
    pub cells: Vec<Cell>,
}

/// `key=VALUE` as `--set` takes it.
fn override_arg(key: &str, value: &toml::Value) -> String {
    format!("{key}={value}")
}

/// A short, file-name-safe name for a set of overrides.
fn variant_slug(overrides: &[(String, toml::Value)]) -> String {
    if overrides.is_empty() {
        return "base".into();
    }
    let parts: Vec<String> = overrides
        .iter()
        .map(|(k, v)| {
            let short = k.rsplit('.').next().unwrap_or(k);
            let v = match v {
                toml::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            format!("{short}={v}")
        })
        .collect();
    let mut slug: String = parts
        .join("+")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._=+-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    slug.truncate(80);
    slug
}

/// FNV-1a, for telling apart variants whose short names collide.
fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn seeds_of(file: &Path, field: &str, raw: &RawSeeds) -> Result<Vec<u64>, LoadError> {
    let seeds = match raw {
        RawSeeds::Spec(s) => crate::scenario::parse_seeds(s).map_err(|e| LoadError::invalid(file, field, e))?,
        RawSeeds::List(l) => {
            let mut seen = BTreeSet::new();
            for s in l {
                crate::scenario::check_seed(*s).map_err(|e| LoadError::invalid(file, field, e))?;
                if !seen.insert(*s) {
                    return Err(LoadError::invalid(file, field, format!("seed {s} is given twice")));
                }
            }
            l.clone()
        }
    };
    if seeds.is_empty() {
        return Err(LoadError::invalid(file, field, "lists no seed"));
    }
    Ok(seeds)
}

impl Study {
    /// Reads and expands a study file, loading every scenario with every
    /// combination of its overrides so that a wrong key or value is an error
    /// now, naming it, and not hours into the study.
    pub fn from_file(path: &Path) -> Result<Study, LoadError> {
        let text = crate::scenario::read_source(path)?;
        Study::from_str(&text, path)
    }

    pub fn from_str(text: &str, file: &Path) -> Result<Study, LoadError> {
        let raw: RawStudy = parse_toml(file, text)?;
        let err = |field: &str, reason: String| LoadError::invalid(file, field, reason);
        if raw.name.trim().is_empty() || raw.name.contains(['/', '\\']) {
            return Err(err(
                "name",
                format!("must be a non-empty name without slashes, got `{}`", raw.name),
            ));
        }
        if let Some(t) = raw.time_limit_secs
            && !(t.is_finite() && t > 0.0 && t <= 86_400.0)
        {
            return Err(err("time_limit_secs", format!("must lie in (0, 86400] s, got {t}")));
        }
        let frames = raw.frames.clone().unwrap_or_else(|| "none".into());
        frames
            .parse::<crate::scenario::runner::FramePolicy>()
            .map_err(|e| err("frames", e))?;
        let base = file.parent().map(Path::to_path_buf).unwrap_or_default();
        let top_seeds = raw.seeds.as_ref().map(|s| seeds_of(file, "seeds", s)).transpose()?;
        let single = raw.part.is_empty();
        let parts: Vec<RawPart> = if single {
            vec![RawPart {
                scenarios: None,
                seeds: None,
                set: BTreeMap::new(),
                matrix: BTreeMap::new(),
            }]
        } else {
            raw.part
        };
        let mut cells: Vec<Cell> = Vec::new();
        let mut seen_cells = BTreeSet::new();
        // Scenario name -> the file it came from (two files may not share one).
        let mut names: BTreeMap<String, String> = BTreeMap::new();
        let mut loaded: BTreeMap<String, Scenario> = BTreeMap::new();
        for (pi, part) in parts.iter().enumerate() {
            let at = |f: &str| {
                if single {
                    f.to_string()
                } else {
                    format!("part[{pi}].{f}")
                }
            };
            let scenarios = part.scenarios.as_ref().unwrap_or(&raw.scenarios);
            if scenarios.is_empty() {
                return Err(err(&at("scenarios"), "lists no scenario".into()));
            }
            let seeds = match &part.seeds {
                Some(s) => Some(seeds_of(file, &at("seeds"), s)?),
                None => top_seeds.clone(),
            };
            let mut set = raw.set.clone();
            set.extend(part.set.clone());
            let mut matrix = raw.matrix.clone();
            matrix.extend(part.matrix.clone());
            for (k, values) in &matrix {
                if values.is_empty() {
                    return Err(err(&format!("{}.{k}", at("matrix")), "lists no value".into()));
                }
                if set.contains_key(k) {
                    return Err(err(
                        &format!("{}.{k}", at("matrix")),
                        "is also in `set`; give a key in one of them".into(),
                    ));
                }
            }
            // The matrix's combinations, keys in sorted order.
            let mut combos: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
            for (k, values) in &matrix {
                let mut next = Vec::with_capacity(combos.len() * values.len());
                for c in &combos {
                    for v in values {
                        let mut c = c.clone();
                        c.push((k.clone(), v.clone()));
                        next.push(c);
                    }
                }
                combos = next;
                if combos.len() > MAX_CELLS {
                    return Err(err(
                        &at("matrix"),
                        format!("expands to more than {MAX_CELLS} combinations"),
                    ));
                }
            }
            for (si, sc_name) in scenarios.iter().enumerate() {
                let sc_path = if sc_name.starts_with(crate::assets::BUILT_IN_ROOT) {
                    PathBuf::from(sc_name)
                } else {
                    base.join(sc_name)
                };
                let sc_file = sc_path.display().to_string();
                let field = format!("{}[{si}]", at("scenarios"));
                if !loaded.contains_key(&sc_file) {
                    let sc = Scenario::from_file(&sc_path).map_err(|e| err(&field, e.to_string()))?;
                    loaded.insert(sc_file.clone(), sc);
                }
                let sc = &loaded[&sc_file];
                if let Some(other) = names.insert(sc.name.clone(), sc_file.clone())
                    && other != sc_file
                {
                    return Err(err(
                        &field,
                        format!("`{sc_file}` and `{other}` are both named `{}`", sc.name),
                    ));
                }
                for combo in &combos {
                    let mut all: Vec<(String, toml::Value)> = set.clone().into_iter().collect();
                    all.extend(combo.iter().cloned());
                    all.sort_by(|a, b| a.0.cmp(&b.0));
                    let args: Vec<String> = all.iter().map(|(k, v)| override_arg(k, v)).collect();
                    let mut check = sc.with_overrides(&args).map_err(|e| err(&field, e.to_string()))?;
                    if raw.learned {
                        check = check
                            .with_learned_perception()
                            .map_err(|e| err(&field, e.to_string()))?;
                    }
                    let seeds = seeds.clone().unwrap_or_else(|| vec![check.seed]);
                    // Named by what varies: the part's fixed `set` is the
                    // same for all its cells.
                    let slug = variant_slug(combo);
                    for seed in seeds {
                        let key = (sc.name.clone(), args.clone(), seed);
                        if !seen_cells.insert(key) {
                            continue;
                        }
                        cells.push(Cell {
                            index: cells.len(),
                            id: String::new(),
                            scenario: sc.name.clone(),
                            scenario_file: sc_file.clone(),
                            task: check.task_kind().to_string(),
                            variant: slug.clone(),
                            overrides: args.clone(),
                            seed,
                        });
                        if cells.len() > MAX_CELLS {
                            return Err(err("(document)", format!("expands to more than {MAX_CELLS} runs")));
                        }
                    }
                }
            }
        }
        name_variants(&mut cells);
        let keys: BTreeSet<String> = cells
            .iter()
            .flat_map(|c| {
                c.overrides
                    .iter()
                    .filter_map(|o| o.split_once('=').map(|(k, _)| k.to_string()))
            })
            .collect();
        for (i, a) in raw.axis.iter().enumerate() {
            if !keys.contains(&a.key) {
                return Err(err(&format!("axis[{i}].key"), format!("`{}` is set by no cell", a.key)));
            }
            for (f, v) in a
                .default
                .iter()
                .map(|d| ("default", *d))
                .chain(a.marks.iter().map(|m| ("marks", m.value)))
            {
                if !v.is_finite() {
                    return Err(err(&format!("axis[{i}].{f}"), format!("must be a number, got {v}")));
                }
            }
        }
        Ok(Study {
            name: raw.name,
            description: raw.description,
            learned: raw.learned,
            time_limit_secs: raw.time_limit_secs,
            frames,
            axes: raw.axis,
            cells,
        })
    }

    /// Whether `other` (read back from a study folder) is this study: the
    /// same cells with the same overrides, wherever the scenario files lie.
    pub fn same_matrix(&self, other: &Study) -> bool {
        let strip = |s: &Study| {
            let mut s = s.clone();
            for c in &mut s.cells {
                c.scenario_file.clear();
            }
            s.axes.clear();
            s.description.clear();
            s
        };
        strip(self) == strip(other)
    }

    /// The cells of one shard.
    pub fn shard(&self, shard: Shard) -> impl Iterator<Item = &Cell> {
        self.cells.iter().filter(move |c| c.index % shard.count == shard.index)
    }
}

/// Gives each variant a folder name unique within its scenario: the short
/// name, with a hash of the overrides where two short names collide.
fn name_variants(cells: &mut [Cell]) {
    let mut by_slug: BTreeMap<(String, String), BTreeSet<Vec<String>>> = BTreeMap::new();
    for c in cells.iter() {
        by_slug
            .entry((c.scenario.clone(), c.variant.clone()))
            .or_default()
            .insert(c.overrides.clone());
    }
    for c in cells.iter_mut() {
        if by_slug[&(c.scenario.clone(), c.variant.clone())].len() > 1 {
            c.variant = format!("{}-{:08x}", c.variant, fnv1a(&c.overrides.join("\n")) as u32);
        }
        c.id = format!("{}/{}/seed_{}", c.scenario, c.variant, c.seed);
    }
}

/// A deterministic part of a study: the cells whose index is `index`
/// modulo `count` (`index` from 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// `K/N` with K from 1, as `--shard` takes it.
    pub fn parse(s: &str) -> Result<Shard, StudyError> {
        let bad = || StudyError::Shard(format!("`{s}`: expected K/N with 1 <= K <= N, for example 2/3"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || k > n || n > MAX_CELLS {
            return Err(bad());
        }
        Ok(Shard { index: k - 1, count: n })
    }

    /// The shard a scheduler gave this process, from its variables:
    /// Kubernetes Indexed Jobs (`JOB_COMPLETION_INDEX`, from 0, with the
    /// completions count given as `count`) and Slurm job arrays
    /// (`SLURM_ARRAY_TASK_ID` counted from `SLURM_ARRAY_TASK_MIN` in steps
    /// of `SLURM_ARRAY_TASK_STEP`, `SLURM_ARRAY_TASK_COUNT` tasks). `None`
    /// when neither is set.
    pub fn from_scheduler(
        var: &dyn Fn(&str) -> Option<String>,
        count: Option<usize>,
    ) -> Result<Option<Shard>, StudyError> {
        let num = |name: &str| -> Result<Option<usize>, StudyError> {
            match var(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v
                    .trim()
                    .parse::<usize>()
                    .map(Some)
                    .map_err(|_| StudyError::Shard(format!("{name}=`{v}` is not a whole number"))),
            }
        };
        let check = |index: usize, count: usize, from: &str| {
            if count == 0 || index >= count || count > MAX_CELLS {
                return Err(StudyError::Shard(format!(
                    "{from}: index {index} does not lie below the count {count}"
                )));
            }
            Ok(Some(Shard { index, count }))
        };
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let count = count.ok_or_else(|| {
                StudyError::Shard(
                    "JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job): give the Job's completions as --shards N"
                        .into(),
                )
            })?;
            return check(index, count, "JOB_COMPLETION_INDEX");
        }
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let task_count = num("SLURM_ARRAY_TASK_COUNT")?.or(count).ok_or_else(|| {
                StudyError::Shard("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not".into())
            })?;
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            if id < min || (id - min) % step != 0 {
                return Err(StudyError::Shard(format!(
                    "SLURM_ARRAY_TASK_ID {id} is not on the array's range (from {min} in steps of {step})"
                )));
            }
            return check((id - min) / step, task_count, "SLURM_ARRAY_TASK_ID");
        }
        Ok(None)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index + 1, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_from_one_and_refuse_nonsense() {
        assert_eq!(Shard::parse("1/3").ok(), Some(Shard { index: 0, count: 3 }));
        assert_eq!(Shard::parse("3/3").ok(), Some(Shard { index: 2, count: 3 }));
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn scheduler_variables_name_the_shard() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        let none = env(&[]);
        assert_eq!(Shard::from_scheduler(&none, None).ok(), Some(None));
        let k8s = env(&[("JOB_COMPLETION_INDEX", "2")]);
        assert_eq!(
            Shard::from_scheduler(&k8s, Some(4)).ok().flatten(),
            Some(Shard { index: 2, count: 4 })
        );
        assert!(Shard::from_scheduler(&k8s, None).is_err(), "needs the count");
        assert!(Shard::from_scheduler(&k8s, Some(2)).is_err(), "index beyond count");
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        assert_eq!(
            Shard::from_scheduler(&slurm, None).ok().flatten(),
            Some(Shard { index: 2, count: 4 })
        );
        let stepped = env(&[
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ]);
        assert_eq!(
            Shard::from_scheduler(&stepped, None).ok().flatten(),
            Some(Shard { index: 2, count: 3 })
        );
        let off = env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ]);
        assert!(Shard::from_scheduler(&off, None).is_err(), "off the array's steps");
        let garbage = env(&[("SLURM_ARRAY_TASK_ID", "x")]);
        assert!(Shard::from_scheduler(&garbage, None).is_err());
    }

    fn study(text: &str) -> Result<Study, LoadError> {
        Study::from_str(
            text,
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/inline.toml"),
        )
    }

    #[test]
    fn matrix_expands_in_order_and_shards_partition_it() {
        let s = study(
            r#"
name = "t"
seeds = "1-2"
scenarios = ["../scenarios/wall_door_right.toml", "../scenarios/wall_pipe_left.toml"]
[matrix]
"task.offset_m" = [0.2, 0.25]
"navigator.max_frame_age_secs" = [0.3]
"#,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.cells.len(), 2 * 2 * 2);
        assert_eq!(
            s.cells[0].id,
            "wall_door_right/max_frame_age_secs=0.3+offset_m=0.2/seed_1"
        );
        assert_eq!(
            s.cells[0].overrides,
            ["navigator.max_frame_age_secs=0.3", "task.offset_m=0.2"]
        );
        assert_eq!(s.cells[7].scenario, "wall_pipe_left");
        let mut seen = BTreeSet::new();
        for k in 0..3 {
            for c in s.shard(Shard { index: k, count: 3 }) {
                assert!(seen.insert(c.index), "cell {} in two shards", c.index);
            }
        }
        assert_eq!(seen.len(), s.cells.len());
    }

    #[test]
    fn parts_inherit_and_duplicates_run_once() {
        let s = study(
            r#"
name = "t"
seeds = [3]
scenarios = ["../scenarios/wall_door_right.toml"]
[[part]]
matrix = { "task.offset_m" = [0.2, 0.25] }
[[part]]
seeds = "3-4"
matrix = { "task.offset_m" = [0.25, 0.3] }
"#,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let ids: Vec<&str> = s.cells.iter().map(|c| c.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "wall_door_right/offset_m=0.2/seed_3",
                "wall_door_right/offset_m=0.25/seed_3",
                "wall_door_right/offset_m=0.25/seed_4",
                "wall_door_right/offset_m=0.3/seed_3",
                "wall_door_right/offset_m=0.3/seed_4",
            ]
        );
        assert!(s.cells.iter().enumerate().all(|(i, c)| c.index == i));
    }

    #[test]
    fn bad_studies_name_the_field() {
        for (text, field) in [
            ("name = \"t\"\nscenarios = []", "scenarios"),
            ("name = \"t\"\nscenarios = [\"nope.toml\"]", "scenarios[0]"),
            (
                "name = \"t\"\nscenarios = [\"../scenarios/wall_door_right.toml\"]\nmatrix = { \"task.nope\" = [1] }",
                "scenarios[0]",
            ),
            (
                "name = \"t\"\nscenarios = [\"../scenarios/wall_door_right.toml\"]\nmatrix = { \"task.offset_m\" = [] }",
                "matrix.task.offset_m",
            ),
            (
                "name = \"t\"\nseeds = \"3-1\"\nscenarios = [\"../scenarios/wall_door_right.toml\"]",
                "seeds",
            ),
            (
                "name = \"t\"\nscenarios = [\"../scenarios/wall_door_right.toml\"]\n[set]\n\"task.offset_m\" = 0.2\n[matrix]\n\"task.offset_m\" = [0.3]",
                "matrix.task.offset_m",
            ),
            (
                "name = \"t\"\nscenarios = [\"../scenarios/wall_door_right.toml\"]\n[[axis]]\nkey = \"task.offset_m\"",
                "axis[0].key",
            ),
            (
                "name = \"a/b\"\nscenarios = [\"../scenarios/wall_door_right.toml\"]",
                "name",
            ),
        ] {
            match study(text) {
                Err(e) => assert_eq!(e.field(), Some(field), "{text}: {e}"),
                Ok(_) => panic!("{text}: accepted"),
            }
        }
    }

    #[test]
    fn colliding_short_names_get_a_hash() {
        let mut cells: Vec<Cell> = ["a.x=1", "b.x=1"]
            .iter()
            .enumerate()
            .map(|(i, o)| Cell {
                index: i,
                id: String::new(),
                scenario: "s".into(),
                scenario_file: String::new(),
                task: "sweep".into(),
                variant: "x=1".into(),
                overrides: vec![o.to_string()],
                seed: 1,
            })
            .collect();
        name_variants(&mut cells);
        assert_ne!(cells[0].id, cells[1].id);
        assert!(cells[0].variant.starts_with("x=1-"));
    }
}
