//! The files of a training folder: paths, the checkpoint's training state, the CSV logs and
//! `best/`, each written atomically or appended row by row.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::policy::net::ActorCritic;
use crate::rl::envs::{EnvSnapshot, EpisodeEnd};
use crate::rl::ppo::Rollout;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct TrainState {
    /// Updates completed.
    pub(super) update: usize,
    pub(super) global_step: u64,
    pub(super) envs: Vec<EnvSnapshot>,
    /// `[E, S]` recurrent state before the next step.
    pub(super) agent_state: Vec<f32>,
    /// Per env: false when its next observation starts an episode.
    pub(super) continuing: Vec<bool>,
    /// The last `RECENT_EPISODES` finished training episodes.
    pub(super) recent: VecDeque<EpisodeEnd>,
    /// Training wall time of all runs up to this checkpoint (s).
    pub(super) elapsed_s: f64,
    /// Humans of each environment's current episode (`train.curriculum`).
    pub(super) crowds: Vec<usize>,
}

impl TrainState {
    /// Before the first update: no environment snapshots yet, every episode about to start.
    pub(super) fn fresh(agent_state: &[f32], envs: usize) -> TrainState {
        TrainState {
            update: 0,
            global_step: 0,
            envs: Vec::new(),
            agent_state: agent_state.to_vec(),
            continuing: vec![false; envs],
            recent: VecDeque::new(),
            elapsed_s: 0.0,
            crowds: Vec::new(),
        }
    }
}

/// Files of a training folder.
pub struct RunPaths {
    pub config: PathBuf,
    pub model: PathBuf,
    pub progress: PathBuf,
    pub validation: PathBuf,
    pub curve: PathBuf,
    pub checkpoint_model: PathBuf,
    pub checkpoint_optim: PathBuf,
    pub checkpoint_state: PathBuf,
    /// The rollout collected ahead of the next update (`train.overlap_rollout` only).
    pub checkpoint_rollout: PathBuf,
    /// Observation histories, predictions and belief trackers of the environments.
    pub checkpoint_observer: PathBuf,
    /// The best validation's weights (`train.keep_best`), a folder `bnbrl eval` can load.
    pub best_dir: PathBuf,
    pub best_model: PathBuf,
    pub best_config: PathBuf,
    /// Which update `best/` holds and its validation figures.
    pub best_record: PathBuf,
}

impl RunPaths {
    pub fn new(dir: &Path) -> Self {
        let ck = dir.join("checkpoint");
        RunPaths {
            config: dir.join("config.toml"),
            model: dir.join("model.bpk"),
            progress: dir.join("progress.csv"),
            validation: dir.join("validation.csv"),
            curve: dir.join("learning_curve.svg"),
            checkpoint_model: ck.join("model.bpk"),
            checkpoint_optim: ck.join("optimizer.bpk"),
            checkpoint_state: ck.join("state.bin"),
            checkpoint_rollout: ck.join("rollout_ahead.bin"),
            checkpoint_observer: ck.join("observer.bin"),
            best_dir: dir.join("best"),
            best_model: dir.join("best/model.bpk"),
            best_config: dir.join("best/config.toml"),
            best_record: dir.join("best/validation.toml"),
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
pub(super) struct ProgressRow {
    pub(super) update: usize,
    pub(super) global_step: u64,
    pub(super) sps: f64,
    pub(super) episodic_return: f64,
    pub(super) episodic_length: f64,
    pub(super) success_rate: f64,
    pub(super) collision_rate: f64,
    pub(super) timeout_rate: f64,
    pub(super) policy_loss: f64,
    pub(super) value_loss: f64,
    pub(super) entropy: f64,
    pub(super) approx_kl: f64,
    pub(super) clipfrac: f64,
    pub(super) explained_variance: f64,
    pub(super) learning_rate: f64,
    /// Complexity cost of Bayes-by-Backprop layers; 0 for networks without them.
    pub(super) kl_bnn: f64,
    /// The recipe stage's name (or number) the update belongs to.
    pub(super) stage: String,
}

/// One validation: a row of `validation.csv`, and with `train.keep_best` the record
/// `best/validation.toml` keeps beside the weights it scored.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct ValidationRow {
    pub(super) update: usize,
    pub(super) global_step: u64,
    pub(super) success_rate: f64,
    pub(super) collision_rate: f64,
    pub(super) timeout_rate: f64,
    pub(super) nav_time_s: Option<f64>,
}

/// The success rate a resumed run has to beat: that of `best/` when it was reached at or
/// before the checkpoint resumed from (a later one belongs to updates being redone).
pub(super) fn load_best(paths: &RunPaths, resumed_update: usize) -> Result<Option<f64>> {
    if !paths.best_record.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&paths.best_record)
        .with_context(|| format!("cannot read {}", paths.best_record.display()))?;
    let best: ValidationRow = toml::from_str(&text).with_context(|| {
        format!(
            "{} is not a best-validation record (update, global_step, success_rate, \
             collision_rate, timeout_rate, optional nav_time_s); delete best/ to start the \
             selection afresh",
            paths.best_record.display()
        )
    })?;
    Ok((best.update <= resumed_update).then_some(best.success_rate))
}

/// Writes the weights and config of `best` into `best/`, the record last.
pub(super) fn save_best(
    paths: &RunPaths,
    config: &Config,
    model: &ActorCritic,
    best: &ValidationRow,
) -> Result<()> {
    crate::files::save_module(model, &paths.best_model)?;
    crate::files::write_atomic(&paths.best_config, config.to_toml())?;
    crate::files::write_atomic(&paths.best_record, toml::to_string(best)?)
}

/// Keeps the rows of `path` whose first column (the update) is at most `update`: rows a
/// crashed run wrote after its last checkpoint are dropped on resume.
pub(super) fn truncate_log(path: &Path, update: usize) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut kept = String::new();
    for (i, line) in text.lines().enumerate() {
        let first = line.split(',').next().unwrap_or("");
        if i == 0 || first.parse::<usize>().is_ok_and(|u| u <= update) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    crate::files::write_atomic(path, kept)
}

/// Writes `rollout`, collected ahead for update `update`, next to the checkpoint (atomically),
/// or removes an earlier one when there is none.
pub(super) fn save_rollout_ahead(
    path: &Path,
    update: usize,
    rollout: Option<&Rollout>,
) -> Result<()> {
    match rollout {
        Some(r) => crate::files::write_atomic(path, postcard::to_stdvec(&(update, r))?),
        None if path.exists() => std::fs::remove_file(path)
            .with_context(|| format!("cannot remove the stale {}", path.display())),
        None => Ok(()),
    }
}

/// The optional checkpoint file `path` decoded (none when it does not exist); `what` names
/// its content in the error.
pub(super) fn load_optional<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &str,
) -> Result<Option<T>> {
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let value = postcard::from_bytes(&bytes).with_context(|| {
        format!(
            "{} is not {what} saved by this version of `bnbrl train`",
            path.display()
        )
    })?;
    Ok(Some(value))
}

/// The rollout saved ahead of update `update`, if the checkpoint has one for that update (a
/// file for another update is what a crash between two checkpoint files leaves: ignored).
pub(super) fn load_rollout_ahead(path: &Path, update: usize) -> Result<Option<Rollout>> {
    let saved: Option<(usize, Rollout)> = load_optional(path, "a rollout")?;
    Ok(saved.and_then(|(index, rollout)| (index == update).then_some(rollout)))
}

pub(super) fn append_row<T: Serialize>(path: &Path, row: &T) -> Result<()> {
    let exists = path.exists();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    let mut w = csv::WriterBuilder::new()
        .has_headers(!exists)
        .from_writer(file);
    w.serialize(row)?;
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// The training state of the checkpoint in `paths`, with an error that says what is missing.
pub(super) fn load_train_state(paths: &RunPaths, dir: &Path) -> Result<TrainState> {
    anyhow::ensure!(
        paths.checkpoint_state.exists(),
        "--resume: no checkpoint in {} (expected checkpoint/state.bin, model.bpk and \
         optimizer.bpk written by `bnbrl train`)",
        dir.display()
    );
    let bytes = std::fs::read(&paths.checkpoint_state)
        .with_context(|| format!("cannot read {}", paths.checkpoint_state.display()))?;
    postcard::from_bytes::<TrainState>(&bytes).with_context(|| {
        format!(
            "{} is not a training state of this version",
            paths.checkpoint_state.display()
        )
    })
}

/// Gives a `progress.csv` written before the `stage` column existed that column, each row
/// labelled with the stage of `config` its update belongs to, so resumed rows line up.
pub(super) fn add_stage_column(path: &Path, config: &Config) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let Some(header) = lines.next() else {
        return Ok(());
    };
    if header.split(',').any(|column| column == "stage") {
        return Ok(());
    }
    let ends = config.stage_end_updates();
    let labels: Vec<String> = (0..ends.len())
        .map(|i| config.stage_info(i).label)
        .collect();
    let mut out = format!("{header},stage\n");
    for line in lines {
        let update: usize = line.split(',').next().unwrap_or("").parse().unwrap_or(1);
        let stage = crate::config::stage_at(&ends, update.saturating_sub(1));
        out.push_str(&format!("{line},{}\n", labels[stage]));
    }
    crate::files::write_atomic(path, out)
}
