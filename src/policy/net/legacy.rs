//! Weight files written before the actor-critic's core became an enum.
//!
//! Those files name the core's tensors by the `Option` field that held it (`hh_attn.gru.…`,
//! `dsrnn.node_gru.…`); the enum puts its variant in the path (`core.HhAttn.gru.…`). Reading
//! a file renames the old paths, so every checkpoint written since the first release still
//! loads and resumes exactly: only names change, tensor bytes and parameter ids stay.

use std::path::Path;

use burn::store::{ModuleRecord, RecordError};

/// The old path prefix of each core and the one that replaced it.
const RENAMED: [(&str, &str); 2] = [("hh_attn.", "core.HhAttn."), ("dsrnn.", "core.Dsrnn.")];

/// The record in the burnpack file at `path`, with the old core paths renamed.
pub(super) fn read_record(path: &Path) -> Result<ModuleRecord, RecordError> {
    let reader = burn_pack::Reader::from_file(path)?;
    let is_legacy = reader
        .tensor_names()
        .iter()
        .any(|name| renamed(name).is_some());
    if !is_legacy {
        return ModuleRecord::load(path);
    }
    let mut tensors = reader.into_tensors()?;
    for tensor in &mut tensors {
        if let Some(name) = renamed(&tensor.name) {
            tensor.name = name;
        }
    }
    ModuleRecord::from_bytes(burn_pack::Writer::new(tensors).into_bytes()?)
}

/// The current path for an old one, or `None` when `name` is already current.
fn renamed(name: &str) -> Option<String> {
    RENAMED
        .iter()
        .find_map(|(old, new)| name.strip_prefix(old).map(|rest| format!("{new}{rest}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn old_core_paths_are_renamed_and_current_ones_kept() {
        assert_eq!(
            renamed("hh_attn.gru.weight_ih.weight").as_deref(),
            Some("core.HhAttn.gru.weight_ih.weight")
        );
        assert_eq!(
            renamed("dsrnn.node_gru.bias").as_deref(),
            Some("core.Dsrnn.node_gru.bias")
        );
        assert_eq!(renamed("core.HhAttn.gru.weight_ih.weight"), None);
        assert_eq!(renamed("actor.layers.0.weight"), None);
    }
}
