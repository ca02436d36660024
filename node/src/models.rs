//! Loading the shipped networks for the navigator's learned perception, and
//! choosing the inference backend.
//!
//! Models live in a folder with a `manifest.json` (see
//! `tools/train/CONTRACT.md`). Every file is checked against the sha256 in
//! the manifest before it is handed to the navigator, which then checks its
//! shapes and classes. The backend is `tract` (pure Rust) unless
//! [`use_onnxruntime`] installed ONNX Runtime first (`--onnxruntime
//! <libonnxruntime.so>` or `CLEANBOT_ONNXRUNTIME`), e.g. the library inside
//! the PyPI wheel `onnxruntime==1.31.1`
//! (`site-packages/onnxruntime/capi/libonnxruntime.so.1.31.1`).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use navigator::learned::{
    LearnedDepth, LearnedError, LearnedLitterDetector, LearnedSegmenter, LearnedWallObjectDetector, ModelManifest,
    ModelSpec,
};
use sha2::{Digest, Sha256};

/// Shipped model names.
pub const LITTER: &str = "litter_ssd";
pub const WALL_OBJECTS: &str = "wall_objects_ssd";
pub const SEGMENTER: &str = "wall_floor_fcn";
/// The segmenter learned sweeps use by default: [`SEGMENTER`]'s architecture
/// and training command on `train_v2` (partitioned rooms, a floor per side,
/// frames aimed through doorways). It takes another room's floor seen
/// through a doorway for floor, where `wall_floor_fcn` calls it "other" and
/// the sweep's map closes the doorway; but beside the pipe scenes' wall base
/// it misses the wall-following bounds, so wall following keeps [`SEGMENTER`].
pub const SWEEP_SEGMENTER: &str = "wall_floor_fcn_doorways";
pub const DEPTH_RGB: &str = "depth_rgb";
pub const DEPTH_RGB_DELTA: &str = "depth_rgbd";

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(
        "no model manifest at {path}: the shipped networks live in the asset folder's models/ \
         (assets/models in the source tree; tools/train/README.md trains them); {searched}; \
         CLEANBOT_MODELS or the scenario's `perception.models` name a model folder directly"
    )]
    NoManifest { path: PathBuf, searched: String },
    #[error("{path}: {reason}")]
    Manifest { path: PathBuf, reason: String },
    #[error("{path}: the manifest lists no model `{name}` (it lists {available})")]
    Missing {
        path: PathBuf,
        name: String,
        available: String,
    },
    #[error("cannot read model file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{path}: sha256 is {actual} but the manifest says {expected}: the file is corrupt or from another training run"
    )]
    Checksum {
        path: PathBuf,
        actual: String,
        expected: String,
    },
    #[error("{path}: {source}")]
    Model {
        path: PathBuf,
        #[source]
        source: LearnedError,
    },
    #[error("ONNX Runtime from {path}: {reason}")]
    Runtime { path: PathBuf, reason: String },
}

static BACKEND: OnceLock<String> = OnceLock::new();
static MODELS_LOGGED: std::sync::Once = std::sync::Once::new();

/// The inference backend in use (`tract` unless ONNX Runtime was installed).
pub fn backend() -> &'static str {
    BACKEND.get().map(String::as_str).unwrap_or("tract")
}

/// Installs ONNX Runtime from a shared library as the process's inference
/// backend. Must run before any model is created; fails if another backend
/// is already in use.
#[allow(unsafe_code)]
pub fn use_onnxruntime(path: &Path) -> Result<(), ModelError> {
    let err = |reason: String| ModelError::Runtime {
        path: path.to_path_buf(),
        reason,
    };
    // SAFETY: loading a shared library runs its initialisers; the library is
    // ONNX Runtime as named by the user. The symbol is ONNX Runtime's
    // documented entry point with the signature below. The API table it
    // returns is copied, and the library is never unloaded (it is leaked),
    // so every function pointer in the table stays valid for the process.
    let api = unsafe {
        let lib = libloading::Library::new(path).map_err(|e| err(format!("cannot load: {e}")))?;
        let get_base: libloading::Symbol<unsafe extern "C" fn() -> *const ort::sys::OrtApiBase> = lib
            .get(b"OrtGetApiBase")
            .map_err(|e| err(format!("not ONNX Runtime (no OrtGetApiBase): {e}")))?;
        let base = get_base();
        if base.is_null() {
            return Err(err("OrtGetApiBase returned null".into()));
        }
        let api = ((*base).GetApi)(ort::sys::ORT_API_VERSION);
        if api.is_null() {
            return Err(err(format!(
                "does not provide ONNX Runtime API version {} (use onnxruntime 1.24 or newer)",
                ort::sys::ORT_API_VERSION
            )));
        }
        let table = std::ptr::read(api);
        std::mem::forget(lib);
        table
    };
    if !ort::set_api(api) {
        return Err(err("another inference backend is already in use in this process".into()));
    }
    let _ = BACKEND.set(format!("onnxruntime ({})", path.display()));
    Ok(())
}

/// Installs ONNX Runtime when `CLEANBOT_ONNXRUNTIME` names a library.
pub fn backend_from_env() -> Result<(), ModelError> {
    match std::env::var("CLEANBOT_ONNXRUNTIME") {
        Ok(p) if !p.is_empty() => use_onnxruntime(Path::new(&p)),
        _ => Ok(()),
    }
}

/// A model folder with its manifest.
#[derive(Debug, Clone)]
pub struct ModelSet {
    pub dir: PathBuf,
    pub manifest: ModelManifest,
    /// Intra-op threads per model.
    pub threads: usize,
}

impl ModelSet {
    /// Opens a model folder; `searched` says where folders are looked for,
    /// for the error when the folder holds no manifest.
    pub fn open(dir: &Path, threads: usize, searched: impl FnOnce() -> String) -> Result<ModelSet, ModelError> {
        let path = dir.join("manifest.json");
        let text = read_manifest(&path).map_err(|_| ModelError::NoManifest {
            path: path.clone(),
            searched: searched(),
        })?;
        let set = ModelSet::from_manifest(dir, &text, threads)?;
        MODELS_LOGGED.call_once(|| eprintln!("models: {}", dir.display()));
        Ok(set)
    }

    /// A model folder from its manifest's text (`dir` holds the files).
    pub fn from_manifest(dir: &Path, text: &str, threads: usize) -> Result<ModelSet, ModelError> {
        let path = dir.join("manifest.json");
        let manifest = ModelManifest::parse(text).map_err(|e| ModelError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        Ok(ModelSet {
            dir: dir.to_path_buf(),
            manifest,
            threads,
        })
    }

    /// Checks a model file's bytes against the manifest's sha256.
    pub fn verify(spec: &ModelSpec, bytes: &[u8], path: &Path) -> Result<(), ModelError> {
        let actual = hex(&Sha256::digest(bytes));
        if actual.eq_ignore_ascii_case(&spec.sha256) {
            Ok(())
        } else {
            Err(ModelError::Checksum {
                path: path.to_path_buf(),
                actual,
                expected: spec.sha256.clone(),
            })
        }
    }

    /// The spec and verified bytes of a model.
    pub fn bytes(&self, name: &str) -> Result<(ModelSpec, Vec<u8>, PathBuf), ModelError> {
        let spec = self.manifest.get(name).ok_or_else(|| ModelError::Missing {
            path: self.dir.join("manifest.json"),
            name: name.into(),
            available: self
                .manifest
                .models
                .iter()
                .map(|m| format!("`{}`", m.name))
                .collect::<Vec<_>>()
                .join(", "),
        })?;
        let path = self.dir.join(&spec.file);
        let bytes = std::fs::read(&path).map_err(|source| ModelError::Read {
            path: path.clone(),
            source,
        })?;
        ModelSet::verify(spec, &bytes, &path)?;
        Ok((spec.clone(), bytes, path))
    }

    pub fn litter(&self) -> Result<LearnedLitterDetector, ModelError> {
        self.litter_named(LITTER)
    }

    pub fn litter_named(&self, name: &str) -> Result<LearnedLitterDetector, ModelError> {
        let (spec, bytes, path) = self.bytes(name)?;
        LearnedLitterDetector::new(&spec, &bytes, self.threads).map_err(|source| ModelError::Model { path, source })
    }

    pub fn wall_objects(&self) -> Result<LearnedWallObjectDetector, ModelError> {
        self.wall_objects_named(WALL_OBJECTS)
    }

    pub fn wall_objects_named(&self, name: &str) -> Result<LearnedWallObjectDetector, ModelError> {
        let (spec, bytes, path) = self.bytes(name)?;
        LearnedWallObjectDetector::new(&spec, &bytes, self.threads).map_err(|source| ModelError::Model { path, source })
    }

    pub fn segmenter(&self, name: &str) -> Result<LearnedSegmenter, ModelError> {
        let (spec, bytes, path) = self.bytes(name)?;
        LearnedSegmenter::new(&spec, &bytes, self.threads).map_err(|source| ModelError::Model { path, source })
    }

    pub fn depth(&self, name: &str) -> Result<LearnedDepth, ModelError> {
        let (spec, bytes, path) = self.bytes(name)?;
        LearnedDepth::new(&spec, &bytes, self.threads).map_err(|source| ModelError::Model { path, source })
    }
}

/// A manifest is a few kilobytes: anything over this is not one.
const MAX_MANIFEST_BYTES: u64 = 1 << 20;

fn read_manifest(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let file = std::fs::File::open(path)?;
    if !file.metadata()?.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    let mut text = String::new();
    file.take(MAX_MANIFEST_BYTES).read_to_string(&mut text)?;
    Ok(text)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
