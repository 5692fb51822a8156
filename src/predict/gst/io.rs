//! Loading and saving GST weights, with errors that name the file and the architecture.

use std::path::Path;

use anyhow::Result;
use burn::module::Module;
use burn::prelude::*;

use super::GstModel;
use crate::config::GstConfig;

/// Loads weights saved by `bnbrl predictor train`, with errors that name the path and the
/// architecture expected.
pub fn load_model(config: &GstConfig, path: &Path, device: &Device) -> Result<GstModel> {
    anyhow::ensure!(
        path.exists(),
        "GST weights not found at {} (expected a burnpack file written by `bnbrl predictor train`; \
         set predictor.weights, or use predictor.kind = \"const_vel\")",
        path.display()
    );
    config.init(device).try_load_file(path).map_err(|e| {
        anyhow::anyhow!(
            "GST weights at {} do not fit the configured model (embed {}, heads {}, ff {}, lstm {}, \
             edge heads {}): {e}",
            path.display(),
            config.embed_dim,
            config.heads,
            config.ff_dim,
            config.lstm_dim,
            config.edge_heads
        )
    })
}

/// Writes weights atomically: a temporary file beside the target, then a rename.
pub fn save_model(model: &GstModel, path: &Path) -> Result<()> {
    crate::files::save_module(model, path)
}
