//! Where `sim` finds its asset folder at run time.
//!
//! The asset folder holds what is too large or too replaceable to compile
//! in: the shipped networks (`models/`), dataset specs (`datasets/`) and the
//! robot specs and font as files to read or copy. Robot specs, the label
//! font, the shipped worlds and the default scenario are compiled into the
//! binary, so `sim render` and oracle scenarios need no folder at all; the
//! worlds and the default scenario are addressed as
//! `<built-in>/worlds/office.toml` ([`read_source`]).
//!
//! The folder is the first of, in order:
//! 1. `--assets DIR` ([`set_from_flag`]);
//! 2. the `CLEANBOT_ASSETS` environment variable;
//! 3. next to the executable: `<exe dir>/assets`, then
//!    `<exe dir>/../share/cleanbot/assets` (an installed prefix);
//! 4. the source tree the binary was built from (`<checkout>/assets`).
//!
//! The first two are the user's explicit choice and are used even when the
//! folder lacks what a command needs, so the error names that folder; the
//! last two are used only when they exist. `CLEANBOT_MODELS` (or a
//! scenario's `perception.models`) names a model folder directly.
//!
//! This module is a leaf: it imports nothing from the rest of the crate.

use std::fmt;
use std::path::{Component, Path, PathBuf};
use std::sync::OnceLock;

/// The folder under which compiled-in files are addressed: a path that
/// starts with it is read from the binary, never from disk.
pub const BUILT_IN_ROOT: &str = "<built-in>";

/// The shipped default scenario and worlds, by their path in the source tree.
const BUILT_IN: &[(&str, &str)] = &[
    ("scenarios/default.toml", include_str!("../../scenarios/default.toml")),
    ("worlds/office.toml", include_str!("../../worlds/office.toml")),
    ("worlds/flat.toml", include_str!("../../worlds/flat.toml")),
    ("worlds/dim_room.toml", include_str!("../../worlds/dim_room.toml")),
    ("worlds/wall_door.toml", include_str!("../../worlds/wall_door.toml")),
    ("worlds/wall_pipe.toml", include_str!("../../worlds/wall_pipe.toml")),
    (
        "worlds/corridor_shoe_rack.toml",
        include_str!("../../worlds/corridor_shoe_rack.toml"),
    ),
    (
        "worlds/corridor_long.toml",
        include_str!("../../worlds/corridor_long.toml"),
    ),
];

/// The compiled-in path of a shipped file: `built_in_path("worlds/office.toml")`.
pub fn built_in_path(name: &str) -> PathBuf {
    Path::new(BUILT_IN_ROOT).join(name)
}

/// The compiled-in copy of a shipped file, by its path in the source tree
/// (`worlds/office.toml`).
pub fn built_in(name: &str) -> Option<&'static str> {
    BUILT_IN.iter().find(|(n, _)| *n == name).map(|(_, text)| *text)
}

/// The largest scenario, world, robot or dataset file read: far above any
/// real one (the shipped worlds are a few kilobytes).
pub const MAX_SOURCE_BYTES: u64 = 4 << 20;

/// Reads a text file of at most [`MAX_SOURCE_BYTES`] (so `/dev/zero` or a
/// huge file named by mistake is an error, not gigabytes of memory).
pub fn read_text(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let file = std::fs::File::open(path)?;
    if !file.metadata()?.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a folder, a device or a pipe)",
        ));
    }
    let mut bytes = Vec::new();
    file.take(MAX_SOURCE_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_SOURCE_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "larger than {} MB: not a scenario, world or spec file",
                MAX_SOURCE_BYTES >> 20
            ),
        ));
    }
    String::from_utf8(bytes).map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// Reads a scenario or world file: a path under [`BUILT_IN_ROOT`] from the
/// binary (`..` resolved lexically, so a built-in scenario's relative world
/// path works), any other from disk ([`read_text`]).
pub fn read_source(path: &Path) -> std::io::Result<String> {
    let Ok(rest) = path.strip_prefix(BUILT_IN_ROOT) else {
        return read_text(path);
    };
    let mut parts: Vec<String> = Vec::new();
    for c in rest.components() {
        match c {
            Component::Normal(s) => parts.push(s.to_string_lossy().into_owned()),
            Component::ParentDir => {
                parts.pop();
            }
            _ => {}
        }
    }
    built_in(&parts.join("/")).map(str::to_string).ok_or_else(|| {
        let names: Vec<&str> = BUILT_IN.iter().map(|(n, _)| *n).collect();
        std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("not compiled in (the built-in files are {})", names.join(", ")),
        )
    })
}

/// Environment variable naming the asset folder.
pub const ASSETS_ENV: &str = "CLEANBOT_ASSETS";
/// Environment variable naming the model folder (overrides the asset folder's `models/`).
pub const MODELS_ENV: &str = "CLEANBOT_MODELS";

/// How an asset folder was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    /// `--assets DIR`.
    Flag,
    /// `CLEANBOT_ASSETS`.
    Env,
    /// Beside the running executable.
    NextToExecutable,
    /// The checkout the binary was compiled from.
    SourceTree,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Origin::Flag => "--assets",
            Origin::Env => ASSETS_ENV,
            Origin::NextToExecutable => "next to the executable",
            Origin::SourceTree => "the source tree sim was built from",
        })
    }
}

/// An asset folder and how it was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AssetsDir {
    pub path: PathBuf,
    pub origin: Origin,
}

#[derive(Debug, thiserror::Error)]
pub enum AssetsError {
    #[error("--assets {0}: not a directory")]
    NotADirectory(PathBuf),
    #[error("--assets may be given once per process (already {0})")]
    AlreadySet(PathBuf),
}

static FLAG: OnceLock<PathBuf> = OnceLock::new();

/// Makes `dir` the asset folder for the rest of the process (`--assets`).
pub fn set_from_flag(dir: &Path) -> Result<(), AssetsError> {
    if !dir.is_dir() {
        return Err(AssetsError::NotADirectory(dir.to_path_buf()));
    }
    let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    FLAG.set(dir)
        .map_err(|_| AssetsError::AlreadySet(FLAG.get().cloned().unwrap_or_default()))
}

/// The checkout this binary was compiled from, when it still exists: the
/// folder that holds the workspace's `Cargo.toml`.
pub fn source_tree() -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest.parent()?;
    root.join("Cargo.toml").is_file().then(|| root.to_path_buf())
}

fn env_path(name: &str) -> Option<PathBuf> {
    std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from)
}

/// The places searched beside the executable, nearest first.
fn next_to_executable() -> Vec<PathBuf> {
    let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    else {
        return Vec::new();
    };
    vec![dir.join("assets"), dir.join("../share/cleanbot/assets")]
}

/// Every place searched, in order, whether it exists or not.
pub fn search_path() -> Vec<AssetsDir> {
    let mut places = Vec::new();
    if let Some(p) = FLAG.get() {
        places.push(AssetsDir {
            path: p.clone(),
            origin: Origin::Flag,
        });
    }
    if let Some(p) = env_path(ASSETS_ENV) {
        places.push(AssetsDir {
            path: p,
            origin: Origin::Env,
        });
    }
    places.extend(next_to_executable().into_iter().map(|path| AssetsDir {
        path,
        origin: Origin::NextToExecutable,
    }));
    if let Some(root) = source_tree() {
        places.push(AssetsDir {
            path: root.join("assets"),
            origin: Origin::SourceTree,
        });
    }
    places
}

/// The asset folder in use: an explicit choice as given, else the first
/// searched folder that exists.
pub fn assets_dir() -> Option<AssetsDir> {
    search_path()
        .into_iter()
        .find(|d| matches!(d.origin, Origin::Flag | Origin::Env) || d.path.is_dir())
}

/// The default model folder: `CLEANBOT_MODELS`, else `models/` in the asset
/// folder, else where the first place searched would keep it (so the error
/// that follows names a real candidate).
pub fn models_dir() -> PathBuf {
    if let Some(p) = env_path(MODELS_ENV) {
        return p;
    }
    match assets_dir().or_else(|| search_path().into_iter().next()) {
        Some(d) => d.path.join("models"),
        None => PathBuf::from("assets/models"),
    }
}

/// One line on where asset folders are looked for, for error messages.
pub fn search_description() -> String {
    let places: Vec<String> = search_path()
        .iter()
        .map(|d| format!("{} ({})", d.path.display(), d.origin))
        .collect();
    format!(
        "the asset folder is --assets DIR, else {ASSETS_ENV}, else the first that exists of: {}",
        if places.is_empty() {
            "(none)".to_string()
        } else {
            places.join(", ")
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_source_tree_is_searched_last_and_holds_the_shipped_assets() {
        let path = search_path();
        let last = path.last().expect("the source tree is searched");
        assert_eq!(last.origin, Origin::SourceTree);
        assert!(last.path.join("models/manifest.json").is_file(), "{last:?}");
    }

    #[test]
    fn built_in_files_resolve_relative_paths_and_match_the_source_tree() {
        let world = read_source(&built_in_path("scenarios/../worlds/office.toml")).expect("compiled in");
        let root = source_tree().expect("tests run in the checkout");
        assert_eq!(
            world,
            std::fs::read_to_string(root.join("worlds/office.toml")).expect("readable")
        );
        let err = read_source(&built_in_path("worlds/nowhere.toml")).expect_err("not compiled in");
        assert!(err.to_string().contains("worlds/office.toml"), "{err}");
    }

    #[test]
    fn a_flag_that_names_no_directory_is_refused() {
        let missing = std::env::temp_dir().join("cleanbot-no-such-assets-dir");
        assert!(matches!(set_from_flag(&missing), Err(AssetsError::NotADirectory(_))));
    }
}
