//! `bnbrl train`: the PPO loop with progress bar, `progress.csv`, periodic validation,
//! atomic checkpoints, Ctrl-C handling and exact resumption.
//!
//! Output folder (`train.out_dir` or `--out`):
//! - `config.toml` — the resolved configuration (what `bnbrl eval --checkpoint` rebuilds);
//! - `model.bpk` — the latest weights;
//! - `progress.csv` — one row per update (SPEC §7 columns, CleanRL's names);
//! - `validation.csv` — periodic evaluations on validation seeds (mean action);
//! - `learning_curve.svg` — both logs drawn, rewritten at every checkpoint;
//! - `best/` (with `train.keep_best`) — `model.bpk` and `config.toml` of the best validation
//!   so far, and `validation.toml` saying which update it was and what it scored, so
//!   `bnbrl eval --checkpoint <out_dir>/best` tests it;
//! - `checkpoint/` — weights, Adam state and the training state (environment snapshots,
//!   recurrent states, counters), the observation state (`observer.bin`: histories, last
//!   predictions, belief trackers) and, with `train.overlap_rollout`, the rollout collected
//!   ahead of the next update (`rollout_ahead.bin`), each written to a temporary file and
//!   renamed.
//!
//! Exact resumption: the action noise and the minibatch shuffle of update u come from
//! generators seeded by (train.seed, u), the worlds are rebuilt by replaying their current
//! episode's actions, and the recurrent and observation states are saved, so N updates in one
//! run equal N/2 + `--resume` N/2.

use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::config::{Config, StageInfo};
use crate::policy::net::ActorCritic;
use crate::rl::envs::ShieldWork;

mod run_folder;
mod trainer;

pub use run_folder::RunPaths;
use run_folder::{add_stage_column, load_train_state};
use trainer::Trainer;

/// Result of one validation run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    pub success_rate: f64,
    pub collision_rate: f64,
    pub timeout_rate: f64,
    pub nav_time_s: Option<f64>,
}

/// Evaluates a snapshot of the network under the config of the stage being trained (provided
/// by the caller, so that training does not depend on the evaluation module).
pub type Validator<'a> = dyn FnMut(&Config, &ActorCritic) -> Result<Validation> + 'a;

pub struct TrainOptions<'a> {
    pub progress: bool,
    pub resume: bool,
    /// Stop (with a checkpoint) after this many updates in this run.
    pub max_updates: Option<usize>,
    pub validate: Option<&'a mut Validator<'a>>,
}

#[derive(Debug, Clone)]
pub struct TrainOutcome {
    pub out_dir: PathBuf,
    pub updates: usize,
    pub global_step: u64,
    pub interrupted: bool,
    pub last_success_rate: Option<f64>,
    pub steps_per_s: f64,
    /// Environment steps trained by this call: 0 when a resumed run had already reached
    /// `train.total_steps`.
    pub steps_this_run: u64,
    /// PPO updates trained by this call.
    pub updates_this_run: usize,
    /// Training wall time of every run of this folder, resumed ones included (s).
    pub total_training_s: f64,
    /// Where this run's wall time went.
    pub profile: Profile,
    pub parameters: usize,
    /// The stage of the recipe the run ended in (its only stage without `[[train.stages]]`).
    pub stage: StageInfo,
    /// What the shield did to this call's training commands (with `shield.enabled`).
    pub shield: Option<ShieldWork>,
}

/// Wall time of this run by phase (s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Profile {
    /// Simulator and sensor of all environments (parallel).
    pub simulator_s: f64,
    /// Trajectory predictor calls.
    pub predictor_s: f64,
    /// Policy forwards while acting (and bootstrap values).
    pub acting_s: f64,
    /// PPO updates (forward, backward, Adam).
    pub update_s: f64,
    pub total_s: f64,
}

impl Profile {
    /// Both runs' times added phase by phase.
    pub(super) fn plus(&self, other: &Profile) -> Profile {
        Profile {
            simulator_s: self.simulator_s + other.simulator_s,
            predictor_s: self.predictor_s + other.predictor_s,
            acting_s: self.acting_s + other.acting_s,
            update_s: self.update_s + other.update_s,
            total_s: self.total_s + other.total_s,
        }
    }
}

/// Trains `config.policy.kind` with PPO through every stage of its recipe (the config itself
/// when it has no `[[train.stages]]`); see the module documentation for the outputs. With
/// `resume`, training continues in the stage the checkpoint is in. A stage boundary is a
/// checkpoint followed by a resume with the next stage's config, so a recipe gives the
/// weights of the equivalent hand-chained `--resume` invocations.
pub fn train(config: &Config, mut opts: TrainOptions) -> Result<TrainOutcome> {
    anyhow::ensure!(
        config.policy.kind.is_learned(),
        "policy.kind = \"{}\" is not a trainable network (choose dsrnn, gst_hh_attn, bndnn, bnbrl or bnbrl_plus)",
        config.policy.kind.name()
    );
    anyhow::ensure!(
        config.sensor.position_noise_m == 0.0 && config.sensor.miss_probability == 0.0,
        "sensor.position_noise_m = {} and sensor.miss_probability = {}: sensor noise is an \
         evaluation scenario (`bnbrl eval --scenario noisy`); training environments report \
         true detections, so set both to 0",
        config.sensor.position_noise_m,
        config.sensor.miss_probability
    );
    let dir = &config.train.out_dir;
    let paths = RunPaths::new(dir);
    // The checkpoint's state, read once: it says which stage to continue, and that stage
    // resumes from it; each later stage resumes from the checkpoint the one before wrote.
    let mut resumed = if opts.resume {
        let state = load_train_state(&paths, dir)?;
        add_stage_column(&paths.progress, config)?;
        Some(state)
    } else {
        None
    };
    let first = resumed
        .as_ref()
        .map_or(0, |s| config.stage_at_update(s.update));
    if !config.train.stages.is_empty() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        crate::files::write_atomic(&dir.join("recipe.toml"), config.to_toml())?;
    }
    let max_updates = opts.max_updates;
    let mut done: Option<TrainOutcome> = None;
    for index in first..config.stage_count() {
        let updates_so_far = done.as_ref().map_or(0, |d| d.updates_this_run);
        let from = match resumed.take() {
            None if index > first => Some(load_train_state(&paths, dir)?),
            from => from,
        };
        opts.max_updates = max_updates.map(|m| m - updates_so_far);
        let stage_config = config.stage(index);
        let trainer = Trainer::start(&stage_config, config.stage_info(index), from, opts.progress)?;
        let mut o = trainer.run(&mut opts)?;
        if let Some(d) = &done {
            o.steps_this_run += d.steps_this_run;
            o.updates_this_run += d.updates_this_run;
            o.profile = o.profile.plus(&d.profile);
            o.steps_per_s = o.steps_this_run as f64 / o.profile.total_s.max(1e-9);
            o.last_success_rate = o.last_success_rate.or(d.last_success_rate);
            if let (Some(a), Some(b)) = (&mut o.shield, d.shield) {
                a.commands += b.commands;
                a.tally = a.tally.plus(b.tally);
            }
        }
        let stop = o.interrupted || max_updates.is_some_and(|m| o.updates_this_run >= m);
        done = Some(o);
        if stop {
            break;
        }
    }
    Ok(done.expect("a config has at least one stage"))
}

#[cfg(test)]
mod tests;
