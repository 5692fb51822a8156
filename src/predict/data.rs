//! Predictor training data: observation windows with the FoV mask applied, together with the
//! humans' true future positions, and the file they are saved in. `eval::windows` collects
//! them from episodes of the ORCA robot.

use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::{HORIZON, OBS_LEN, ObservationWindows};

/// Windows of one split. Per window: an [`ObservationWindows`] scene plus, per human and future step,
/// the true position and whether it belongs to the same person (no respawn in between).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowSet {
    pub humans: usize,
    pub windows: usize,
    /// `[W, N, L, 2]`
    pub positions: Vec<f32>,
    /// `[W, N, L]`
    pub visible: Vec<bool>,
    /// `[W, N, K, 2]`
    pub future: Vec<f32>,
    /// `[W, N, K]`
    pub future_valid: Vec<bool>,
}

/// What `bnbrl predictor collect` writes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowFile {
    /// Format tag and version, checked on load.
    pub format: String,
    pub fov_deg: f64,
    pub seed: u64,
    pub train: WindowSet,
    pub val: WindowSet,
}

const FORMAT: &str = "bnbrl-gst-windows-v1";

impl WindowSet {
    pub fn empty(humans: usize) -> Self {
        WindowSet {
            humans,
            ..WindowSet::default()
        }
    }

    /// Appends `other`'s windows (same human count) after this set's.
    pub fn append(&mut self, other: WindowSet) {
        self.windows += other.windows;
        self.positions.extend(other.positions);
        self.visible.extend(other.visible);
        self.future.extend(other.future);
        self.future_valid.extend(other.future_valid);
    }

    /// The windows `indices` as one observation batch and their futures.
    pub fn batch(&self, indices: &[usize]) -> (ObservationWindows, Vec<f32>, Vec<bool>) {
        let n = self.humans;
        let mut obs = ObservationWindows::new(indices.len(), n);
        let mut future = Vec::with_capacity(indices.len() * n * HORIZON * 2);
        let mut valid = Vec::with_capacity(indices.len() * n * HORIZON);
        for (b, &w) in indices.iter().enumerate() {
            let (p, v) = (n * OBS_LEN * 2, n * OBS_LEN);
            obs.positions[b * p..(b + 1) * p].copy_from_slice(&self.positions[w * p..(w + 1) * p]);
            obs.visible[b * v..(b + 1) * v].copy_from_slice(&self.visible[w * v..(w + 1) * v]);
            let (f, fv) = (n * HORIZON * 2, n * HORIZON);
            future.extend_from_slice(&self.future[w * f..(w + 1) * f]);
            valid.extend_from_slice(&self.future_valid[w * fv..(w + 1) * fv]);
        }
        (obs, future, valid)
    }

    /// Humans predictable in some window (visible at the last two observed steps).
    pub fn predictable_humans(&self) -> usize {
        let (obs, _, _) = self.batch(&(0..self.windows).collect::<Vec<_>>());
        (0..obs.agents()).filter(|&a| obs.is_predictable(a)).count()
    }
}

impl WindowFile {
    /// A file of this version's format holding `train` and `val`, collected at `fov_deg` from
    /// the predictor-data seed `seed`.
    pub fn new(fov_deg: f64, seed: u64, train: WindowSet, val: WindowSet) -> Self {
        WindowFile {
            format: FORMAT.into(),
            fov_deg,
            seed,
            train,
            val,
        }
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = postcard::to_stdvec(self).context("cannot encode the windows")?;
        crate::files::write_atomic(path, bytes)
    }

    pub fn load(path: &Path) -> Result<WindowFile> {
        let bytes = std::fs::read(path).with_context(|| {
            format!(
                "cannot read predictor windows {} (run `bnbrl predictor collect` first)",
                path.display()
            )
        })?;
        let file: WindowFile = postcard::from_bytes(&bytes).with_context(|| {
            format!(
                "{} is not a window file of this version ({FORMAT})",
                path.display()
            )
        })?;
        anyhow::ensure!(
            file.format == FORMAT,
            "{} has format {:?}, expected {FORMAT:?}",
            path.display(),
            file.format
        );
        Ok(file)
    }
}
