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

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use burn::module::Module;
use burn::optim::AdamConfig;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::envs::{EnvSnapshot, EpisodeEnd, TrainEnvs};
use super::ppo::{self, Rollout, UpdateStats};
use crate::config::{Config, GradClip, StageInfo};
use crate::policy::learned::Agent;
use crate::policy::net::ActorCritic;
use crate::sim::Outcome;
use crate::sim::seeds::{mix64, rng_from};

/// Episodes in the moving window behind the logged return and rates.
const RECENT_EPISODES: usize = 100;
const ACTION_NOISE_TAG: u64 = 0x6163_7469_6f6e;
const SHUFFLE_TAG: u64 = 0x7368_7566_666c;
const WEIGHT_NOISE_TAG: u64 = 0x7765_6967_6874;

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
    fn plus(&self, other: &Profile) -> Profile {
        Profile {
            simulator_s: self.simulator_s + other.simulator_s,
            predictor_s: self.predictor_s + other.predictor_s,
            acting_s: self.acting_s + other.acting_s,
            update_s: self.update_s + other.update_s,
            total_s: self.total_s + other.total_s,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrainState {
    /// Updates completed.
    update: usize,
    global_step: u64,
    envs: Vec<EnvSnapshot>,
    /// `[E, S]` recurrent state before the next step.
    agent_state: Vec<f32>,
    /// Per env: false when its next observation starts an episode.
    keep: Vec<bool>,
    /// The last `RECENT_EPISODES` finished training episodes.
    recent: VecDeque<EpisodeEnd>,
    /// Training wall time of all runs up to this checkpoint (s).
    elapsed_s: f64,
    /// Humans of each environment's current episode (`train.curriculum`).
    crowds: Vec<usize>,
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
struct ProgressRow {
    update: usize,
    global_step: u64,
    sps: f64,
    episodic_return: f64,
    episodic_length: f64,
    success_rate: f64,
    collision_rate: f64,
    timeout_rate: f64,
    policy_loss: f64,
    value_loss: f64,
    entropy: f64,
    approx_kl: f64,
    clipfrac: f64,
    explained_variance: f64,
    learning_rate: f64,
    /// Complexity cost of Bayes-by-Backprop layers; 0 for networks without them.
    kl_bnn: f64,
    /// The recipe stage's name (or number) the update belongs to.
    stage: String,
}

/// One validation: a row of `validation.csv`, and with `train.keep_best` the record
/// `best/validation.toml` keeps beside the weights it scored.
#[derive(Debug, Serialize, Deserialize)]
struct ValidationRow {
    update: usize,
    global_step: u64,
    success_rate: f64,
    collision_rate: f64,
    timeout_rate: f64,
    nav_time_s: Option<f64>,
}

/// The success rate a resumed run has to beat: that of `best/` when it was reached at or
/// before the checkpoint resumed from (a later one belongs to updates being redone).
fn load_best(paths: &RunPaths, resumed_update: usize) -> Result<Option<f64>> {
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
fn save_best(
    paths: &RunPaths,
    config: &Config,
    model: &ActorCritic,
    best: &ValidationRow,
) -> Result<()> {
    crate::files::save_module(model, &paths.best_model)?;
    crate::files::write_atomic(&paths.best_config, config.to_toml())?;
    crate::files::write_atomic(&paths.best_record, toml::to_string(best)?)
}

/// Means over the last training episodes (the progress bar's and progress.csv's figures);
/// NaN before any episode has ended.
struct RecentEpisodes {
    mean_return: f64,
    /// Steps.
    mean_length: f64,
    success_rate: f64,
    collision_rate: f64,
    timeout_rate: f64,
}

impl RecentEpisodes {
    fn of(recent: &VecDeque<EpisodeEnd>) -> Self {
        if recent.is_empty() {
            return RecentEpisodes {
                mean_return: f64::NAN,
                mean_length: f64::NAN,
                success_rate: f64::NAN,
                collision_rate: f64::NAN,
                timeout_rate: f64::NAN,
            };
        }
        let n = recent.len() as f64;
        let share = |o: Outcome| recent.iter().filter(|e| e.outcome == o).count() as f64 / n;
        let mean = |f: fn(&EpisodeEnd) -> f64| recent.iter().map(f).sum::<f64>() / n;
        RecentEpisodes {
            mean_return: mean(|e| e.episode_return),
            mean_length: mean(|e| f64::from(e.steps)),
            success_rate: share(Outcome::Success),
            collision_rate: share(Outcome::Collision),
            timeout_rate: share(Outcome::Timeout),
        }
    }
}

/// Keeps the rows of `path` whose first column (the update) is at most `update`: rows a
/// crashed run wrote after its last checkpoint are dropped on resume.
fn truncate_log(path: &Path, update: usize) -> Result<()> {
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
fn save_rollout_ahead(path: &Path, update: usize, rollout: Option<&Rollout>) -> Result<()> {
    match rollout {
        Some(r) => crate::files::write_atomic(path, postcard::to_stdvec(&(update, r))?),
        None if path.exists() => std::fs::remove_file(path)
            .with_context(|| format!("cannot remove the stale {}", path.display())),
        None => Ok(()),
    }
}

/// The optional checkpoint file `path` decoded (none when it does not exist); `what` names
/// its content in the error.
fn load_optional<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<Option<T>> {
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
fn load_rollout_ahead(path: &Path, update: usize) -> Result<Option<Rollout>> {
    let saved: Option<(usize, Rollout)> = load_optional(path, "a rollout")?;
    Ok(saved.and_then(|(index, rollout)| (index == update).then_some(rollout)))
}

fn append_row<T: Serialize>(path: &Path, row: &T) -> Result<()> {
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
fn load_train_state(paths: &RunPaths, dir: &Path) -> Result<TrainState> {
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
fn add_stage_column(path: &Path, config: &Config) -> Result<()> {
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
        let mut o = train_stage(
            &config.stage(index),
            config.stage_info(index),
            from,
            &mut opts,
        )?;
        if let Some(d) = &done {
            o.steps_this_run += d.steps_this_run;
            o.updates_this_run += d.updates_this_run;
            o.profile = o.profile.plus(&d.profile);
            o.steps_per_s = o.steps_this_run as f64 / o.profile.total_s.max(1e-9);
            o.last_success_rate = o.last_success_rate.or(d.last_success_rate);
        }
        let stop = o.interrupted || max_updates.is_some_and(|m| o.updates_this_run >= m);
        done = Some(o);
        if stop {
            break;
        }
    }
    Ok(done.expect("a config has at least one stage"))
}

/// One stage of a recipe: PPO from the checkpoint whose training state is `resumed` (or from
/// scratch) to `config`'s `total_steps`.
fn train_stage(
    config: &Config,
    stage: StageInfo,
    resumed: Option<TrainState>,
    opts: &mut TrainOptions,
) -> Result<TrainOutcome> {
    let t = &config.train;
    let dir = &t.out_dir;
    let paths = RunPaths::new(dir);
    std::fs::create_dir_all(dir.join("checkpoint"))
        .with_context(|| format!("cannot create {}", dir.display()))?;

    let device = crate::nn::compute_device(t.device)?.autodiff();
    device.seed(t.seed);
    let mut model = ActorCritic::from_config(config, &device);
    let mut optim = AdamConfig::new()
        .with_epsilon(t.adam_eps as f32)
        .with_grad_clipping(
            (t.max_grad_norm > 0.0 && t.grad_clip == GradClip::PerTensor).then_some(
                burn::grad_clipping::GradientClippingConfig::Norm(t.max_grad_norm as f32),
            ),
        )
        .init();
    let mut envs = TrainEnvs::new(config)?;
    let n = envs.len();
    // Acting (16 samples per call) and validation run on the CPU whatever trains the network.
    let cpu = Device::flex();
    let on_cpu = t.device == crate::config::ComputeDevice::Cpu;
    let for_acting = |m: &ActorCritic| {
        if on_cpu {
            m.valid()
        } else {
            m.valid().to_device(&cpu)
        }
    };
    let mut agent = Agent::new(for_acting(&model), cpu.clone(), n);

    let resume = resumed.is_some();
    let mut state = if let Some(s) = resumed {
        let saved = Config::load(&paths.config).with_context(|| {
            format!(
                "--resume: {} is not a usable run config",
                paths.config.display()
            )
        })?;
        anyhow::ensure!(
            saved.policy == config.policy && saved.train.envs == t.envs && saved.sim == config.sim,
            "--resume: the configuration differs from the one {} was trained with ({}); resume \
             with the same config",
            dir.display(),
            paths.config.display()
        );
        // Each environment's episodes are generated from train.seed and replayed from the
        // checkpoint's recorded actions, so another seed would regenerate other episodes.
        anyhow::ensure!(
            saved.train.seed == t.seed,
            "--resume: train.seed is {} but {} was trained with seed {} (its environments' \
             episodes are regenerated from that seed when the checkpoint is replayed); resume \
             with `--seed {}` or start a new run in another folder",
            t.seed,
            dir.display(),
            saved.train.seed,
            saved.train.seed
        );
        model = ActorCritic::load(config, &paths.checkpoint_model, &device)?;
        optim = optim.load(&paths.checkpoint_optim).map_err(|e| {
            anyhow::anyhow!(
                "cannot load optimizer state {}: {e}",
                paths.checkpoint_optim.display()
            )
        })?;
        let observer = load_optional(&paths.checkpoint_observer, "an observation state")?;
        anyhow::ensure!(
            observer.is_some(),
            "--resume: {} is missing (the histories, predictions and beliefs of the \
             environments, written with every checkpoint)",
            paths.checkpoint_observer.display()
        );
        envs.restore(&s.envs, &s.crowds, observer)?;
        anyhow::ensure!(
            s.agent_state.len() == agent.state().len() && s.keep.len() == n,
            "{} does not match this network's recurrent state",
            paths.checkpoint_state.display()
        );
        agent.set_state(&s.agent_state);
        truncate_log(&paths.progress, s.update)?;
        truncate_log(&paths.validation, s.update)?;
        // A resume may change the run (a larger `--steps`, a new learning rate): config.toml
        // then holds what this continuation runs, and the earlier one is kept beside it so
        // the folder still tells how its first updates were trained.
        if saved != *config {
            let kept = dir.join(format!("config_until_update_{}.toml", s.update));
            std::fs::copy(&paths.config, &kept).with_context(|| {
                format!(
                    "cannot keep {} as {}",
                    paths.config.display(),
                    kept.display()
                )
            })?;
            crate::files::write_atomic(&paths.config, config.to_toml())?;
        }
        s
    } else {
        crate::files::write_atomic(&paths.config, config.to_toml())?;
        for p in [&paths.progress, &paths.validation] {
            if p.exists() {
                std::fs::remove_file(p)
                    .with_context(|| format!("cannot replace {}", p.display()))?;
            }
        }
        if paths.best_dir.exists() {
            std::fs::remove_dir_all(&paths.best_dir)
                .with_context(|| format!("cannot replace {}", paths.best_dir.display()))?;
        }
        envs.set_crowd_size(t.crowd_size(0, config.sim.human_count));
        envs.reset_all()?;
        TrainState {
            update: 0,
            global_step: 0,
            envs: Vec::new(),
            agent_state: agent.state().to_vec(),
            keep: vec![false; n],
            recent: VecDeque::new(),
            elapsed_s: 0.0,
            crowds: Vec::new(),
        }
    };

    let per_update = t.envs * t.rollout;
    let total_updates = t.total_steps.div_ceil(per_update);
    crate::progress::interrupt_requested(); // installs the Ctrl-C handler
    let bar = crate::progress::bar(
        opts.progress,
        (total_updates * per_update) as u64,
        "{prefix} [{bar:30}] {pos}/{len} steps  {elapsed}<{eta}  {msg}",
    );
    bar.set_prefix(if stage.count > 1 {
        format!(
            "training {}, stage {}",
            config.policy.kind.name(),
            stage.describe()
        )
    } else {
        format!("training {}", config.policy.kind.name())
    });
    bar.set_position(state.global_step);

    let started = Instant::now();
    let elapsed_before = state.elapsed_s;
    // Completes the state with what lives outside it and writes the whole checkpoint.
    let save_checkpoint = |model: &ActorCritic,
                           optim: &burn::optim::ModuleOptimizer,
                           state: &mut TrainState,
                           envs: &TrainEnvs,
                           agent: &Agent,
                           ahead: Option<&Rollout>|
     -> Result<()> {
        // The rollout collected ahead goes first: the state written after it describes the
        // environments as that rollout left them.
        save_rollout_ahead(&paths.checkpoint_rollout, state.update, ahead)?;
        crate::files::write_atomic(
            &paths.checkpoint_observer,
            postcard::to_stdvec(&envs.observer_state())?,
        )?;
        state.envs = envs.snapshots();
        state.crowds = envs.crowd_sizes();
        state.agent_state = agent.state().to_vec();
        state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
        crate::files::save_module(model, &paths.checkpoint_model)?;
        crate::files::save_optimizer(optim, &paths.checkpoint_optim)?;
        crate::files::write_atomic(&paths.checkpoint_state, postcard::to_stdvec(&*state)?)?;
        crate::files::save_module(model, &paths.model)?;
        if state.update > 0 {
            super::curve::write_run_curve(dir, config)?;
        }
        Ok(())
    };

    let complexity = ppo::ComplexityTerm::from_config(&config.policy.bayes);
    let steps_at_start = state.global_step;
    let mut best = if t.keep_best && resume {
        load_best(&paths, state.update)?
    } else {
        None
    };
    // The rollout the next update trains on when it was collected ahead (overlap_rollout),
    // restored with the checkpoint on resume.
    let mut ahead: Option<Rollout> = if resume {
        load_rollout_ahead(&paths.checkpoint_rollout, state.update)?
    } else {
        None
    };
    let mut rollout = Rollout::new(n);
    let mut spare = Rollout::new(n);
    let mut ended = Vec::new();
    let mut done_here = 0usize;
    let mut last_sr = None;
    let mut interrupted = false;
    let mut profile = Profile::default();
    // Rollout `index` of the run, acted by `agent` as it is (every draw is keyed by the index).
    let collect = |index: usize,
                   into: &mut Rollout,
                   envs: &mut TrainEnvs,
                   agent: &mut Agent,
                   keep: &mut [bool],
                   ended: &mut Vec<EpisodeEnd>,
                   acting_s: &mut f64|
     -> Result<()> {
        envs.set_crowd_size(t.crowd_size((index * per_update) as u64, config.sim.human_count));
        agent.refresh_log_std();
        // Bayesian layers: one weight sample per `noise_every` updates, a function of the
        // seed and the update index (so a resumed run draws the same samples).
        let sample = (index / config.policy.bayes.noise_every) as u64;
        let mut weight_rng = rng_from(mix64(t.seed ^ WEIGHT_NOISE_TAG), sample);
        let weight_noise = agent.model.draw_weight_noise(&mut weight_rng);
        agent.set_weight_noise(weight_noise);
        let mut noise = rng_from(mix64(t.seed ^ ACTION_NOISE_TAG), index as u64);
        into.collect(
            t.rollout,
            envs,
            agent,
            keep,
            Some(&mut noise),
            t.gamma,
            t.reward_scale,
            ended,
            acting_s,
        )
    };
    while state.update < total_updates {
        if crate::progress::interrupt_requested() {
            interrupted = true;
            break;
        }
        if opts.max_updates.is_some_and(|m| done_here >= m) {
            break;
        }
        let update = state.update;
        ended.clear();
        match ahead.take() {
            Some(r) => {
                spare = std::mem::replace(&mut rollout, r);
            }
            None => {
                agent.model = for_acting(&model);
                collect(
                    update,
                    &mut rollout,
                    &mut envs,
                    &mut agent,
                    &mut state.keep,
                    &mut ended,
                    &mut profile.acting_s,
                )?;
            }
        }
        let lr = if t.lr_anneal {
            t.lr * (1.0 - update as f64 / total_updates as f64)
        } else {
            t.lr
        };
        let mut shuffle = rng_from(mix64(t.seed ^ SHUFFLE_TAG), update as u64);
        let updating = Instant::now();
        let mut run_update = |model: ActorCritic, optim: &mut burn::optim::ModuleOptimizer| {
            ppo::update(
                model,
                optim,
                &rollout,
                t,
                lr,
                complexity,
                &mut shuffle,
                &device,
            )
            .with_context(|| {
                format!(
                    "update {update}: the last good checkpoint is in {}",
                    dir.join("checkpoint").display()
                )
            })
        };
        let (next, stats): (ActorCritic, UpdateStats) =
            if t.overlap_rollout && update + 1 < total_updates {
                // Rollout update + 1, acted by the weights this update starts from, on a
                // second thread while this one trains (its episodes are counted now).
                agent.model = for_acting(&model);
                let mut acting_s = 0.0;
                let (trained, collected) = std::thread::scope(|scope| {
                    let collector = scope.spawn(|| {
                        collect(
                            update + 1,
                            &mut spare,
                            &mut envs,
                            &mut agent,
                            &mut state.keep,
                            &mut ended,
                            &mut acting_s,
                        )
                    });
                    let trained = run_update(model, &mut optim);
                    let collected = collector
                        .join()
                        .map_err(|_| anyhow::anyhow!("the rollout thread panicked"));
                    (trained, collected)
                });
                profile.acting_s += acting_s;
                collected??;
                let trained = trained?;
                ahead = Some(std::mem::replace(&mut spare, Rollout::new(n)));
                trained
            } else {
                run_update(model, &mut optim)?
            };
        model = next;
        profile.update_s += updating.elapsed().as_secs_f64();
        // Episodes that ended in the rollout collected in this iteration (with overlap, the
        // one collected ahead).
        for end in &ended {
            if state.recent.len() == RECENT_EPISODES {
                state.recent.pop_front();
            }
            state.recent.push_back(*end);
        }
        state.update += 1;
        state.global_step += per_update as u64;
        done_here += 1;
        let elapsed = started.elapsed().as_secs_f64();
        let sps = (state.global_step - steps_at_start) as f64 / elapsed.max(1e-9);
        let recent = RecentEpisodes::of(&state.recent);
        append_row(
            &paths.progress,
            &ProgressRow {
                update: state.update,
                global_step: state.global_step,
                sps,
                episodic_return: recent.mean_return,
                episodic_length: recent.mean_length,
                success_rate: recent.success_rate,
                collision_rate: recent.collision_rate,
                timeout_rate: recent.timeout_rate,
                policy_loss: stats.policy_loss,
                value_loss: stats.value_loss,
                entropy: stats.entropy,
                approx_kl: stats.approx_kl,
                clipfrac: stats.clipfrac,
                explained_variance: stats.explained_variance,
                learning_rate: lr,
                kl_bnn: stats.kl_bnn,
                stage: stage.label.clone(),
            },
        )?;
        bar.set_position(state.global_step);
        let stage = if t.curriculum.is_empty() {
            String::new()
        } else {
            let crowd = t.crowd_size((update * per_update) as u64, config.sim.human_count);
            format!("  {crowd} humans")
        };
        bar.set_message(format!(
            "SR {:.0}%  return {:.2}  {:.0} steps/s{stage}",
            100.0 * recent.success_rate,
            recent.mean_return,
            sps
        ));
        last_sr = Some(recent.success_rate);
        if t.eval_every > 0
            && state.update.is_multiple_of(t.eval_every)
            && let Some(validate) = opts.validate.as_deref_mut()
        {
            let v = validate(config, &for_acting(&model))?;
            let row = ValidationRow {
                update: state.update,
                global_step: state.global_step,
                success_rate: v.success_rate,
                collision_rate: v.collision_rate,
                timeout_rate: v.timeout_rate,
                nav_time_s: v.nav_time_s,
            };
            append_row(&paths.validation, &row)?;
            bar.println(format!(
                "update {}: validation SR {:.1} %, CR {:.1} %, TR {:.1} %",
                state.update,
                100.0 * v.success_rate,
                100.0 * v.collision_rate,
                100.0 * v.timeout_rate
            ));
            if t.keep_best && best.is_none_or(|b| row.success_rate > b) {
                save_best(&paths, config, &model, &row)?;
                best = Some(row.success_rate);
                bar.println(format!(
                    "update {}: best validation so far, weights kept in {}",
                    state.update,
                    paths.best_dir.display()
                ));
            }
        }
        // The last update's checkpoint is written after the loop.
        if state.update.is_multiple_of(t.checkpoint_every) && state.update < total_updates {
            save_checkpoint(&model, &optim, &mut state, &envs, &agent, ahead.as_ref())?;
        }
    }
    // Whatever stopped the loop, the folder ends with a checkpoint of the last update.
    save_checkpoint(&model, &optim, &mut state, &envs, &agent, ahead.as_ref())?;
    bar.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();
    profile.simulator_s = envs.sim_seconds;
    profile.predictor_s = envs.predictor_seconds;
    profile.total_s = elapsed;
    let steps_this_run = state.global_step - steps_at_start;
    Ok(TrainOutcome {
        total_training_s: state.elapsed_s,
        parameters: model.num_params(),
        profile,
        out_dir: dir.clone(),
        updates: state.update,
        global_step: state.global_step,
        interrupted,
        last_success_rate: last_sr,
        steps_per_s: steps_this_run as f64 / elapsed.max(1e-9),
        steps_this_run,
        updates_this_run: done_here,
        stage,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::PolicyKind;
    use crate::test_support::tiny_config;

    /// Outputs of a saved network on a fixed observation sequence (bit-exact comparison).
    fn fingerprint(config: &Config, path: &Path) -> Vec<f32> {
        use crate::policy::features::Observations;
        use crate::policy::net::SeqInput;
        let device = Device::flex();
        let model = ActorCritic::load(config, path, &device).unwrap();
        let mut steps = Vec::new();
        for t in 0..3 {
            let mut o =
                Observations::new(2, config.sim.human_count, config.policy.kind.uses_beliefs());
            for (i, v) in o.robot.iter_mut().enumerate() {
                *v = ((i + 7 * t) as f32 * 0.7).sin();
            }
            for (i, v) in o.human.iter_mut().enumerate() {
                *v = ((i + t) as f32 * 0.3).cos();
            }
            o.mask.fill(1.0);
            o.id_seen.fill(1.0);
            o.id_seen_before.fill(1.0);
            steps.push(o);
        }
        let refs: Vec<&Observations> = steps.iter().collect();
        let input = SeqInput::from_observations(&refs, &[true; 6], &device);
        let out = model.forward(&input, Tensor::zeros([2, model.state_dim()], &device), None);
        let mut v = out.mean.into_data().try_to_vec::<f32>().unwrap();
        v.extend(out.value.into_data().try_to_vec::<f32>().unwrap());
        v.extend(model.log_std.val().into_data().try_to_vec::<f32>().unwrap());
        v
    }

    /// The rows of a progress.csv with the speed column (wall-clock dependent) blanked.
    fn progress_without_speed(path: &Path) -> Vec<String> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f[2] = "";
                f.join(",")
            })
            .collect()
    }

    /// Asserts that a run stopped and resumed (`split`) ends with the weights of the
    /// uninterrupted one (`whole`), bit for bit; returns their fingerprint. Burnpack files carry
    /// random parameter ids, so what the weights compute is compared, not the files.
    fn assert_same_weights(whole: &Config, split: &Config, what: &str) -> Vec<f32> {
        let a = fingerprint(whole, &whole.train.out_dir.join("model.bpk"));
        let b = fingerprint(split, &split.train.out_dir.join("model.bpk"));
        assert_eq!(a, b, "{what}: resumed weights differ");
        a
    }

    /// Asserts that two runs wrote the same progress.csv beyond the wall-clock speed column.
    fn assert_same_progress(whole: &Config, split: &Config, what: &str) {
        let log = |c: &Config| progress_without_speed(&c.train.out_dir.join("progress.csv"));
        assert_eq!(
            log(whole),
            log(split),
            "{what}: the logs differ beyond the speed column"
        );
    }

    fn opts(resume: bool, max_updates: Option<usize>) -> TrainOptions<'static> {
        TrainOptions {
            progress: false,
            resume,
            max_updates,
            validate: None,
        }
    }

    /// Trains `config` with a validator that reports the scripted success rates in turn and
    /// saves the weights it was shown as `seen_<update>.bpk` in `dir`.
    fn train_with_scripted_validation(
        config: &Config,
        resume: bool,
        max_updates: Option<usize>,
        rates: &[f64],
        dir: &Path,
    ) {
        let mut calls = 0;
        let start = if resume {
            std::fs::read_to_string(config.train.out_dir.join("validation.csv"))
                .unwrap()
                .lines()
                .count()
                - 1
        } else {
            0
        };
        let mut validate = |_: &Config, m: &ActorCritic| -> Result<Validation> {
            let k = start + calls;
            calls += 1;
            crate::files::save_module(m, &dir.join(format!("seen_{}.bpk", k + 1)))?;
            Ok(Validation {
                success_rate: rates[k],
                collision_rate: 1.0 - rates[k],
                timeout_rate: 0.0,
                nav_time_s: None,
            })
        };
        let o = TrainOptions {
            progress: false,
            resume,
            max_updates,
            validate: Some(&mut validate),
        };
        train(config, o).unwrap();
    }

    fn best_record(out: &Path) -> ValidationRow {
        toml::from_str(&std::fs::read_to_string(out.join("best/validation.toml")).unwrap()).unwrap()
    }

    #[test]
    fn keep_best_holds_the_weights_of_the_best_validation_across_a_resume() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let mut c = tiny_config(&out, PolicyKind::GstHhAttn);
        (c.train.eval_every, c.train.keep_best) = (1, true);
        // Validation after updates 1..4: the best (0.6) comes at update 2, before the stop.
        let rates = [0.2, 0.6, 0.4, 0.5];
        train_with_scripted_validation(&c, false, Some(3), &rates, dir.path());
        assert_eq!(best_record(&out).update, 2);
        train_with_scripted_validation(&c, true, None, &rates, dir.path());
        let best = best_record(&out);
        assert_eq!((best.update, best.success_rate), (2, 0.6));
        let kept = fingerprint(&c, &out.join("best/model.bpk"));
        assert_eq!(kept, fingerprint(&c, &dir.path().join("seen_2.bpk")));
        assert_ne!(kept, fingerprint(&c, &out.join("model.bpk")));
        // best/ is a run folder eval can load: the resolved config sits beside the weights.
        let saved = Config::load(&out.join("best/config.toml")).unwrap();
        assert_eq!(saved.policy, c.policy);

        // A later, better validation replaces it; a fresh run starts the selection afresh.
        let rates = [0.1, 0.3, 0.9, 0.2];
        train_with_scripted_validation(&c, false, None, &rates, dir.path());
        assert_eq!(best_record(&out).update, 3);
        let kept = fingerprint(&c, &out.join("best/model.bpk"));
        assert_eq!(kept, fingerprint(&c, &dir.path().join("seen_3.bpk")));
    }

    #[test]
    fn resumed_training_equals_an_uninterrupted_run() {
        for kind in [
            PolicyKind::GstHhAttn,
            PolicyKind::Dsrnn,
            PolicyKind::BnbrlPlus,
        ] {
            let dir = tempfile::tempdir().unwrap();
            let whole = tiny_config(&dir.path().join("whole"), kind);
            let out = train(&whole, opts(false, None)).unwrap();
            assert_eq!(out.updates, 4);
            assert_eq!(out.steps_this_run, out.global_step);

            // Stopped after one update, in mid-episode with beliefs formed (bnbrl_plus): the
            // observation state must be saved, a replay of the episode does not rebuild it.
            let split = tiny_config(&dir.path().join("split"), kind);
            assert_eq!(train(&split, opts(false, Some(1))).unwrap().updates, 1);
            assert_eq!(train(&split, opts(true, None)).unwrap().updates, 4);
            let a = assert_same_weights(&whole, &split, &format!("{kind:?}"));
            let fresh = fingerprint(&whole, &dir.path().join("whole/checkpoint/model.bpk"));
            assert_eq!(a, fresh);
            assert_same_progress(&whole, &split, &format!("{kind:?}"));

            // Resuming a finished run trains nothing and leaves its weights as they were.
            let again = train(&whole, opts(true, None)).unwrap();
            assert_eq!((again.updates, again.steps_this_run), (4, 0));
            assert_eq!(fingerprint(&whole, &dir.path().join("whole/model.bpk")), a);
        }
    }

    /// A three-stage recipe (FoV, blink environments and learning rate change) for the tiny
    /// network: 2 updates at 360°, 2 at 270° with 2 blink environments, 2 at a FoV mix.
    fn tiny_recipe(out: &Path, kind: PolicyKind) -> Config {
        let mut c = tiny_config(out, kind);
        c.train.lr_anneal = true;
        c.train.overlap_rollout = true;
        let per_update = c.train.envs * c.train.rollout;
        let stage = |name: &str, updates: usize| crate::config::TrainStage {
            name: name.into(),
            until_step: updates * per_update,
            ..Default::default()
        };
        c.train.stages = vec![
            crate::config::TrainStage {
                fov_deg: Some(360.0),
                ..stage("wide", 2)
            },
            crate::config::TrainStage {
                fov_deg: Some(270.0),
                blink_envs: Some(2),
                ..stage("narrow", 4)
            },
            crate::config::TrainStage {
                env_fovs_deg: Some(vec![270.0, 120.0]),
                lr: Some(3e-4),
                ..stage("mix", 6)
            },
        ];
        c.train.total_steps = 6 * per_update;
        c.validate().unwrap();
        c
    }

    #[test]
    fn a_recipe_interrupted_in_any_stage_resumes_to_the_uninterrupted_weights() {
        for kind in [PolicyKind::GstHhAttn, PolicyKind::BnbrlPlus] {
            let dir = tempfile::tempdir().unwrap();
            let whole = tiny_recipe(&dir.path().join("whole"), kind);
            let out = train(&whole, opts(false, None)).unwrap();
            assert_eq!((out.updates, out.updates_this_run), (6, 6));
            assert_eq!(out.stage.describe(), "mix (3/3)");
            let expected = fingerprint(&whole, &dir.path().join("whole/model.bpk"));
            // Stops after updates 1 (stage 1), 3 (stage 2) and 5 (stage 3), each resumed.
            let split = tiny_recipe(&dir.path().join("split"), kind);
            let first = train(&split, opts(false, Some(1))).unwrap();
            assert_eq!((first.updates, first.stage.label.as_str()), (1, "wide"));
            let second = train(&split, opts(true, Some(2))).unwrap();
            assert_eq!((second.updates, second.stage.label.as_str()), (3, "narrow"));
            let third = train(&split, opts(true, Some(2))).unwrap();
            assert_eq!((third.updates, third.stage.label.as_str()), (5, "mix"));
            assert_eq!(train(&split, opts(true, None)).unwrap().updates, 6);
            assert_same_weights(&whole, &split, &format!("{kind:?}"));
            assert_same_progress(&whole, &split, &format!("{kind:?}"));
            assert_eq!(
                expected,
                fingerprint(&split, &dir.path().join("split/model.bpk"))
            );
            // The log says which stage each update belongs to; recipe.toml keeps the recipe.
            let stages: Vec<String> =
                std::fs::read_to_string(dir.path().join("whole/progress.csv"))
                    .unwrap()
                    .lines()
                    .skip(1)
                    .map(|l| l.rsplit(',').next().unwrap().to_string())
                    .collect();
            assert_eq!(stages, ["wide", "wide", "narrow", "narrow", "mix", "mix"]);
            let recipe = Config::load(&dir.path().join("whole/recipe.toml")).unwrap();
            assert_eq!(recipe, whole);
        }
    }

    /// A recipe is the hand-chained invocations it replaces: train stage 1's config, then
    /// `--resume` with stage 2's config, and so on.
    #[test]
    fn a_recipe_gives_the_weights_of_the_hand_chained_invocations() {
        let dir = tempfile::tempdir().unwrap();
        let recipe = tiny_recipe(&dir.path().join("recipe"), PolicyKind::BnbrlPlus);
        train(&recipe, opts(false, None)).unwrap();
        let chained_dir = dir.path().join("chained");
        let mut chained = recipe.clone();
        chained.train.out_dir = chained_dir.clone();
        for i in 0..3 {
            train(&chained.stage(i), opts(i > 0, None)).unwrap();
        }
        let final_stage = chained.stage(2);
        assert_eq!(
            fingerprint(&recipe, &dir.path().join("recipe/model.bpk")),
            fingerprint(&final_stage, &chained_dir.join("model.bpk"))
        );
        // The same rows but for the stage column, which names the stage only in a recipe.
        let without_stage = |path: &Path| -> Vec<String> {
            progress_without_speed(path)
                .iter()
                .map(|l| l[..l.rfind(',').unwrap()].to_string())
                .collect()
        };
        assert_eq!(
            without_stage(&dir.path().join("recipe/progress.csv")),
            without_stage(&chained_dir.join("progress.csv")),
        );
        // The hand chain kept each earlier stage's config beside the run, as a recipe does.
        for (update, i) in [(2, 0), (4, 1)] {
            let kept = chained_dir.join(format!("config_until_update_{update}.toml"));
            assert_eq!(Config::load(&kept).unwrap(), chained.stage(i));
        }
    }

    /// A run trained before progress.csv had a `stage` column resumes with the column added
    /// and each earlier row labelled with its stage.
    #[test]
    fn a_log_without_the_stage_column_gains_it_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let c = tiny_recipe(&dir.path().join("run"), PolicyKind::GstHhAttn);
        train(&c, opts(false, Some(3))).unwrap();
        let path = dir.path().join("run/progress.csv");
        let text = std::fs::read_to_string(&path).unwrap();
        let old: String = text
            .lines()
            .map(|l| format!("{}\n", &l[..l.rfind(',').unwrap()]))
            .collect();
        std::fs::write(&path, old).unwrap();
        train(&c, opts(true, Some(1))).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let labels: Vec<&str> = text
            .lines()
            .map(|l| l.rsplit(',').next().unwrap())
            .collect();
        assert_eq!(labels, ["stage", "wide", "wide", "narrow", "narrow"]);
    }

    #[test]
    fn resumed_training_with_the_gst_predictor_equals_an_uninterrupted_run() {
        // With the GST predictor, whose kept steps (`predict_next`) are live during every
        // rollout and absent when a resumed run starts (both runs drop them at rollout
        // starts). 20 humans, so the compacted widths vary from call to call.
        let dir = tempfile::tempdir().unwrap();
        let config = |name: &str| {
            let mut c = tiny_config(&dir.path().join(name), PolicyKind::GstHhAttn);
            c.predictor = crate::config::PredictorConfig::default();
            c.sim.human_count = 20;
            c.train.rollout = 10;
            c.train.total_steps = 4 * 10 * 12;
            c
        };
        let whole = config("whole");
        assert_eq!(train(&whole, opts(false, None)).unwrap().updates, 12);
        let split = config("split");
        assert_eq!(train(&split, opts(false, Some(6))).unwrap().updates, 6);
        assert_eq!(train(&split, opts(true, None)).unwrap().updates, 12);
        assert_same_weights(&whole, &split, "GST predictor");
    }

    #[test]
    fn overlapped_rollouts_resume_exactly_and_are_saved_with_the_checkpoint() {
        for kind in [PolicyKind::GstHhAttn, PolicyKind::BnbrlPlus] {
            let dir = tempfile::tempdir().unwrap();
            let mut whole = tiny_config(&dir.path().join("whole"), kind);
            whole.train.overlap_rollout = true;
            assert_eq!(train(&whole, opts(false, None)).unwrap().updates, 4);

            let mut split = tiny_config(&dir.path().join("split"), kind);
            split.train.overlap_rollout = true;
            assert_eq!(train(&split, opts(false, Some(2))).unwrap().updates, 2);
            let ahead = dir.path().join("split/checkpoint/rollout_ahead.bin");
            assert!(
                ahead.exists(),
                "a stopped overlapped run keeps its next rollout"
            );
            assert_eq!(train(&split, opts(true, None)).unwrap().updates, 4);
            assert!(!ahead.exists(), "a finished run has no rollout ahead");
            let what = format!("{kind:?}, overlapped");
            assert_same_weights(&whole, &split, &what);
            assert_same_progress(&whole, &split, &what);
        }
    }

    #[test]
    fn overlap_trains_later_updates_on_rollouts_acted_one_update_earlier() {
        let dir = tempfile::tempdir().unwrap();
        let sync = tiny_config(&dir.path().join("sync"), PolicyKind::GstHhAttn);
        let mut lagged = tiny_config(&dir.path().join("lagged"), PolicyKind::GstHhAttn);
        lagged.train.overlap_rollout = true;
        let weights = |c: &Config| fingerprint(c, &c.train.out_dir.join("model.bpk"));
        // The first update trains on rollout 0, acted by the initial weights, either way.
        train(&sync, opts(false, Some(1))).unwrap();
        train(&lagged, opts(false, Some(1))).unwrap();
        assert_eq!(weights(&sync), weights(&lagged));
        // Rollout 1 was acted by the initial weights instead of the updated ones.
        train(&sync, opts(true, Some(1))).unwrap();
        train(&lagged, opts(true, Some(1))).unwrap();
        assert_ne!(weights(&sync), weights(&lagged));
        // Rollout 2, collected during update 1, waits in the checkpoint for update 2.
        let ahead = load_rollout_ahead(
            &lagged.train.out_dir.join("checkpoint/rollout_ahead.bin"),
            2,
        )
        .unwrap()
        .expect("rollout 2 was collected ahead");
        assert_eq!(ahead.steps, lagged.train.rollout);
    }

    #[test]
    fn resuming_with_more_steps_records_the_new_config_and_keeps_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = tiny_config(&dir.path().join("run"), PolicyKind::GstHhAttn);
        train(&config, opts(false, None)).unwrap();
        let run = dir.path().join("run");
        let before = std::fs::read_to_string(run.join("config.toml")).unwrap();
        // Same config: nothing is rewritten or kept.
        train(&config, opts(true, None)).unwrap();
        assert_eq!(
            std::fs::read_to_string(run.join("config.toml")).unwrap(),
            before
        );
        assert!(!run.join("config_until_update_4.toml").exists());
        config.train.total_steps *= 2;
        assert_eq!(train(&config, opts(true, None)).unwrap().updates, 8);
        assert_eq!(Config::load(&run.join("config.toml")).unwrap(), config);
        assert_eq!(
            std::fs::read_to_string(run.join("config_until_update_4.toml")).unwrap(),
            before
        );
    }

    #[test]
    fn a_curriculum_changes_the_crowd_mid_run_and_resumes_exactly() {
        use crate::config::CurriculumStage;
        let dir = tempfile::tempdir().unwrap();
        let with_stage = |out: &str| {
            let mut c = tiny_config(&dir.path().join(out), PolicyKind::GstHhAttn);
            // 24 steps per update: updates 0 and 1 start episodes with one human.
            c.train.curriculum = vec![CurriculumStage {
                humans: 1,
                until_step: 48,
            }];
            c
        };
        let whole = with_stage("whole");
        train(&whole, opts(false, None)).unwrap();
        let split = with_stage("split");
        train(&split, opts(false, Some(2))).unwrap();
        train(&split, opts(true, None)).unwrap();
        let a = assert_same_weights(&whole, &split, "curriculum");
        let plain = tiny_config(&dir.path().join("plain"), PolicyKind::GstHhAttn);
        train(&plain, opts(false, None)).unwrap();
        assert_ne!(
            a,
            fingerprint(&plain, &dir.path().join("plain/model.bpk")),
            "the curriculum's smaller crowd changed nothing"
        );
    }

    #[test]
    fn a_checkpoint_without_its_observation_state_or_with_a_damaged_state_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let c = tiny_config(&dir.path().join("run"), PolicyKind::GstHhAttn);
        train(&c, opts(false, Some(1))).unwrap();
        let paths = RunPaths::new(&c.train.out_dir);
        let observer = std::fs::read(&paths.checkpoint_observer).unwrap();
        std::fs::remove_file(&paths.checkpoint_observer).unwrap();
        let err = format!("{:#}", train(&c, opts(true, None)).unwrap_err());
        assert!(
            err.contains("observer.bin") && err.contains("missing"),
            "{err}"
        );
        std::fs::write(&paths.checkpoint_observer, observer).unwrap();
        let state = std::fs::read(&paths.checkpoint_state).unwrap();
        std::fs::write(&paths.checkpoint_state, &state[..5]).unwrap();
        let err = format!("{:#}", train(&c, opts(true, None)).unwrap_err());
        assert!(
            err.contains("state.bin") && err.contains("not a training state"),
            "{err}"
        );
        std::fs::write(&paths.checkpoint_state, state).unwrap();
        assert_eq!(train(&c, opts(true, None)).unwrap().updates, 4);
    }

    #[test]
    fn the_orca_policy_cannot_be_trained_and_a_changed_config_cannot_resume() {
        let dir = tempfile::tempdir().unwrap();
        let c = tiny_config(dir.path(), PolicyKind::Orca);
        let err = train(&c, opts(false, None)).unwrap_err().to_string();
        assert!(err.contains("orca"), "{err}");
        let c = tiny_config(dir.path(), PolicyKind::Dsrnn);
        train(&c, opts(false, Some(1))).unwrap();
        let mut other = c.clone();
        other.policy.net.gru_dim = Some(16);
        let err = train(&other, opts(true, None)).unwrap_err().to_string();
        assert!(err.contains("differs"), "{err}");
    }

    #[test]
    fn resuming_with_another_seed_names_the_seed_the_run_was_trained_with() {
        let dir = tempfile::tempdir().unwrap();
        let c = tiny_config(dir.path(), PolicyKind::Dsrnn);
        train(&c, opts(false, Some(1))).unwrap();
        let mut other = c.clone();
        other.train.seed = c.train.seed + 1;
        let err = format!("{:#}", train(&other, opts(true, None)).unwrap_err());
        let expected = format!("resume with `--seed {}`", c.train.seed);
        assert!(err.contains(&expected), "{err}");
        assert!(
            err.contains(&format!("train.seed is {}", other.train.seed)),
            "{err}"
        );
        // The same seed still resumes.
        assert_eq!(train(&c, opts(true, None)).unwrap().updates, 4);
    }
}
