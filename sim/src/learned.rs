//! The shipped networks for the navigator's learned perception: model
//! folders and the inference backend ([`cleanbot_node::models`], shared with
//! the navigator node), found through [`crate::assets`].
//!
//! Models live in `models/` in the asset folder, or in the folder
//! `CLEANBOT_MODELS` or a scenario's `perception.models` names.

use std::path::{Path, PathBuf};

pub use cleanbot_node::models::{
    DEPTH_RGB, DEPTH_RGB_DELTA, LITTER, ModelError, ModelSet, SEGMENTER, SWEEP_SEGMENTER, WALL_OBJECTS, backend,
    backend_from_env, use_onnxruntime,
};

/// The default model folder ([`crate::assets::models_dir`]).
pub fn default_models_dir() -> PathBuf {
    crate::assets::models_dir()
}

/// Opens a model folder; the error for a folder without a manifest says
/// where asset folders are looked for.
pub fn open(dir: &Path, threads: usize) -> Result<ModelSet, ModelError> {
    ModelSet::open(dir, threads, || {
        format!(
            "{}; CLEANBOT_MODELS or the scenario's `perception.models` name a model folder directly",
            crate::assets::search_description()
        )
    })
}
