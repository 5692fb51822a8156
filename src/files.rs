//! File writing shared by every command: parent folders created on demand, and whole-file
//! writes that never leave a half-written file behind (temporary file, then rename).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// The folder that holds the shipped files (`models/`, the GST weights): `$BNBRL_HOME`, or
/// else the source folder the binary was built from, so an installed binary run from any
/// folder still finds them.
pub fn home() -> PathBuf {
    std::env::var_os("BNBRL_HOME")
        .filter(|v| !v.is_empty())
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from)
}

/// A shipped file named by a relative path (`models/gst/model.bpk`): the path as given when
/// it exists from the working directory (or is absolute), else the same path under
/// [`home`].
pub fn shipped(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        path.to_path_buf()
    } else {
        home().join(path)
    }
}

/// Creates the folder that will hold `path`, if it names one.
pub fn ensure_parent_dir(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    Ok(())
}

/// Moves a finished temporary file over `path`.
pub fn rename_into_place(tmp: &Path, path: &Path) -> Result<()> {
    std::fs::rename(tmp, path)
        .with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))
}

/// Writes `bytes` to `path` atomically: beside it as `*.tmp` first, then renamed.
pub fn write_atomic(path: &Path, bytes: impl AsRef<[u8]>) -> Result<()> {
    ensure_parent_dir(path)?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    rename_into_place(&tmp, path)
}

/// Saves a burn module's weights to `path` atomically (`*.bpk.tmp`, then renamed).
pub fn save_module<M: burn::module::Module>(module: &M, path: &Path) -> Result<()> {
    ensure_parent_dir(path)?;
    let tmp = path.with_extension("bpk.tmp");
    module
        .clone()
        .save_file(&tmp)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", tmp.display()))?;
    rename_into_place(&tmp, path)
}

/// Saves an optimizer's state to `path` atomically (`*.bpk.tmp`, then renamed).
pub fn save_optimizer(optim: &burn::optim::ModuleOptimizer, path: &Path) -> Result<()> {
    ensure_parent_dir(path)?;
    let tmp = path.with_extension("bpk.tmp");
    optim
        .save(&tmp)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", tmp.display()))?;
    rename_into_place(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_creates_folders_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a/b/out.toml");
        write_atomic(&path, "x = 1\n").unwrap();
        write_atomic(&path, "x = 2\n").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "x = 2\n");
        assert!(!path.with_extension("tmp").exists());
    }
}
