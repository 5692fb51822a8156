//! One stage of training as a [`Trainer`]: it starts (afresh or from the checkpoint), then each
//! update collects a rollout, trains the network on it, logs, validates and checkpoints.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::{Context, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use indicatif::ProgressBar;

use super::run_folder::{
    ProgressRow, TrainState, ValidationRow, append_row, load_best, load_optional,
    load_rollout_ahead, save_best, save_rollout_ahead, truncate_log,
};
use super::{Profile, RunPaths, TrainOptions, TrainOutcome, Validator};
use crate::config::{ComputeDevice, Config, GradClip, StageInfo};
use crate::policy::learned::Agent;
use crate::policy::net::ActorCritic;
use crate::rl::envs::{EpisodeEnd, TrainEnvs};
use crate::rl::ppo::{self, Collection, ComplexityTerm, Rollout, UpdateStats};
use crate::sim::Outcome;
use crate::sim::seeds::{mix64, rng_from};

/// Episodes in the moving window behind the logged return and rates.
const RECENT_EPISODES: usize = 100;
// Tags that keep the generators of one seed apart (ASCII "action", "shuffl", "weight").
const ACTION_NOISE_TAG: u64 = 0x6163_7469_6f6e;
const SHUFFLE_TAG: u64 = 0x7368_7566_666c;
const WEIGHT_NOISE_TAG: u64 = 0x7765_6967_6874;

/// The training of one stage: the network, its optimizer, the environments and what the loop
/// carries from one update to the next.
pub(super) struct Trainer<'a> {
    config: &'a Config,
    stage: StageInfo,
    paths: RunPaths,
    /// Where the network trains.
    device: Device,
    /// Where a copy of the network acts and is validated when it does not train on the CPU.
    acting_device: Option<Device>,
    /// `None` only while an update has it.
    model: Option<ActorCritic>,
    optim: ModuleOptimizer,
    complexity: ComplexityTerm,
    acting: Acting,
    state: TrainState,
    per_update: usize,
    total_updates: usize,
    /// The rollout the current update trains on.
    rollout: Rollout,
    /// The buffer the rollout collected beside an update is written into.
    next_rollout: Rollout,
    /// The next update's rollout when it was collected beside this one
    /// (`train.overlap_rollout`), restored with the checkpoint on resume.
    collected_ahead: Option<Rollout>,
    best_success_rate: Option<f64>,
    updates_this_run: usize,
    last_success_rate: Option<f64>,
    profile: Profile,
    bar: ProgressBar,
    started: Instant,
    /// Training wall time of the runs before this one (s).
    elapsed_before_s: f64,
    steps_at_start: u64,
}

impl<'a> Trainer<'a> {
    /// Builds the network, optimizer and environments of `config`'s stage and continues from
    /// the checkpoint whose training state is `resumed`, or starts afresh.
    pub(super) fn start(
        config: &'a Config,
        stage: StageInfo,
        resumed: Option<TrainState>,
        progress: bool,
    ) -> Result<Trainer<'a>> {
        let t = &config.train;
        let dir = &t.out_dir;
        std::fs::create_dir_all(dir.join("checkpoint"))
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let device = crate::nn::compute_device(t.device)?.autodiff();
        device.seed(t.seed);
        let model = ActorCritic::from_config(config, &device);
        let optim = AdamConfig::new()
            .with_epsilon(t.adam_eps as f32)
            .with_grad_clipping(
                (t.max_grad_norm > 0.0 && t.grad_clip == GradClip::PerTensor).then_some(
                    burn::grad_clipping::GradientClippingConfig::Norm(t.max_grad_norm as f32),
                ),
            )
            .init();
        let envs = TrainEnvs::new(config)?;
        let n = envs.len();
        // Acting (16 samples per call) and validation run on the CPU whatever trains the network.
        let acting_device = (t.device != ComputeDevice::Cpu).then(Device::flex);
        let agent = Agent::new(
            for_acting(&model, acting_device.as_ref()),
            Device::flex(),
            n,
        );
        let per_update = t.envs * t.rollout;
        let total_updates = t.total_steps.div_ceil(per_update);
        crate::progress::interrupt_requested(); // installs the Ctrl-C handler
        let bar = crate::progress::bar(
            progress,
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
        let mut trainer = Trainer {
            config,
            stage,
            paths: RunPaths::new(dir),
            device,
            acting_device,
            state: TrainState::fresh(agent.state(), n),
            model: Some(model),
            optim,
            complexity: ComplexityTerm::from_config(&config.policy.bayes),
            acting: Acting {
                envs,
                agent,
                ended: Vec::new(),
            },
            per_update,
            total_updates,
            rollout: Rollout::new(n),
            next_rollout: Rollout::new(n),
            collected_ahead: None,
            best_success_rate: None,
            updates_this_run: 0,
            last_success_rate: None,
            profile: Profile::default(),
            bar,
            started: Instant::now(),
            elapsed_before_s: 0.0,
            steps_at_start: 0,
        };
        match resumed {
            Some(state) => trainer.resume_from(state)?,
            None => trainer.start_afresh()?,
        }
        trainer.bar.set_position(trainer.state.global_step);
        trainer.elapsed_before_s = trainer.state.elapsed_s;
        trainer.steps_at_start = trainer.state.global_step;
        trainer.started = Instant::now();
        Ok(trainer)
    }

    /// Trains until the stage's last update, `opts.max_updates`, or Ctrl-C, and ends with a
    /// checkpoint of the last update.
    pub(super) fn run(mut self, opts: &mut TrainOptions) -> Result<TrainOutcome> {
        let t = &self.config.train;
        let mut interrupted = false;
        while self.state.update < self.total_updates {
            if crate::progress::interrupt_requested() {
                interrupted = true;
                break;
            }
            if opts.max_updates.is_some_and(|m| self.updates_this_run >= m) {
                break;
            }
            let update = self.state.update;
            self.acting.ended.clear();
            self.take_or_collect_rollout(update)?;
            let lr = if t.lr_anneal {
                t.lr * (1.0 - update as f64 / self.total_updates as f64)
            } else {
                t.lr
            };
            let stats = self.train_on_rollout(update, lr)?;
            self.count_ended_episodes();
            self.state.update += 1;
            self.state.global_step += self.per_update as u64;
            self.updates_this_run += 1;
            self.log_update(update, lr, &stats)?;
            if t.eval_every > 0
                && self.state.update.is_multiple_of(t.eval_every)
                && let Some(validator) = opts.validate.as_deref_mut()
            {
                self.validate(validator)?;
            }
            // The last update's checkpoint is written after the loop.
            if self.state.update.is_multiple_of(t.checkpoint_every)
                && self.state.update < self.total_updates
            {
                self.save_checkpoint()?;
            }
        }
        // Whatever stopped the loop, the folder ends with a checkpoint of the last update.
        self.save_checkpoint()?;
        Ok(self.finish(interrupted))
    }

    fn model(&self) -> &ActorCritic {
        self.model
            .as_ref()
            .expect("the network is back after every update")
    }

    /// A new run in the folder: its config written, earlier logs and `best/` removed, every
    /// environment at the start of an episode.
    fn start_afresh(&mut self) -> Result<()> {
        let (config, paths) = (self.config, &self.paths);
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
        self.acting
            .envs
            .set_crowd_size(config.train.crowd_size(0, config.sim.human_count));
        self.acting.envs.reset_all()
    }

    /// Continues the run in the folder from its checkpoint, whose training state is `state`:
    /// weights, Adam state, environments, observation and recurrent states, the rollout
    /// collected ahead and the best validation so far; logs are cut back to the checkpoint.
    fn resume_from(&mut self, state: TrainState) -> Result<()> {
        let config = self.config;
        let t = &config.train;
        let dir = &t.out_dir;
        let paths = &self.paths;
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
        self.model = Some(ActorCritic::load(
            config,
            &paths.checkpoint_model,
            &self.device,
        )?);
        let optim = std::mem::replace(&mut self.optim, AdamConfig::new().init());
        self.optim = optim.load(&paths.checkpoint_optim).map_err(|e| {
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
        self.acting
            .envs
            .restore(&state.envs, &state.crowds, observer)?;
        anyhow::ensure!(
            state.agent_state.len() == self.acting.agent.state().len()
                && state.continuing.len() == self.acting.envs.len(),
            "{} does not match this network's recurrent state",
            paths.checkpoint_state.display()
        );
        self.acting.agent.set_state(&state.agent_state);
        truncate_log(&paths.progress, state.update)?;
        truncate_log(&paths.validation, state.update)?;
        // A resume may change the run (a larger `--steps`, a new learning rate): config.toml
        // then holds what this continuation runs, and the earlier one is kept beside it so
        // the folder still tells how its first updates were trained.
        if saved != *config {
            let kept = dir.join(format!("config_until_update_{}.toml", state.update));
            std::fs::copy(&paths.config, &kept).with_context(|| {
                format!(
                    "cannot keep {} as {}",
                    paths.config.display(),
                    kept.display()
                )
            })?;
            crate::files::write_atomic(&paths.config, config.to_toml())?;
        }
        if t.keep_best {
            self.best_success_rate = load_best(paths, state.update)?;
        }
        self.collected_ahead = load_rollout_ahead(&paths.checkpoint_rollout, state.update)?;
        self.state = state;
        Ok(())
    }

    /// Makes `self.rollout` update `update`'s: the one collected beside the previous update,
    /// or one collected now by the current weights.
    fn take_or_collect_rollout(&mut self, update: usize) -> Result<()> {
        match self.collected_ahead.take() {
            Some(ahead) => {
                self.next_rollout = std::mem::replace(&mut self.rollout, ahead);
                Ok(())
            }
            None => {
                self.acting.agent.model = for_acting(self.model(), self.acting_device.as_ref());
                let continuing = &mut self.state.continuing;
                let acting_s = collect_rollout(
                    self.config,
                    update,
                    &mut self.rollout,
                    &mut self.acting,
                    continuing,
                )?;
                self.profile.acting_s += acting_s;
                Ok(())
            }
        }
    }

    /// PPO update `update` on `self.rollout` at learning rate `lr`. With
    /// `train.overlap_rollout`, a second thread meanwhile collects the next update's rollout,
    /// acted by the weights this update starts from (its episodes are counted now).
    fn train_on_rollout(&mut self, update: usize, lr: f64) -> Result<UpdateStats> {
        let config = self.config;
        let t = &config.train;
        let model = self
            .model
            .take()
            .expect("the network is back after every update");
        let mut shuffle = rng_from(mix64(t.seed ^ SHUFFLE_TAG), update as u64);
        let updating = Instant::now();
        let (rollout, optim, device, complexity) = (
            &self.rollout,
            &mut self.optim,
            &self.device,
            self.complexity,
        );
        let mut run_update = |model: ActorCritic| {
            ppo::update(
                model,
                optim,
                rollout,
                t,
                lr,
                complexity,
                &mut shuffle,
                device,
            )
            .with_context(|| {
                format!(
                    "update {update}: the last good checkpoint is in {}",
                    t.out_dir.join("checkpoint").display()
                )
            })
        };
        let (trained, stats) = if t.overlap_rollout && update + 1 < self.total_updates {
            self.acting.agent.model = for_acting(&model, self.acting_device.as_ref());
            let (next, acting) = (&mut self.next_rollout, &mut self.acting);
            let continuing = &mut self.state.continuing;
            let (trained, collected) = std::thread::scope(|scope| {
                let collector = scope
                    .spawn(move || collect_rollout(config, update + 1, next, acting, continuing));
                let trained = run_update(model);
                let collected = collector
                    .join()
                    .map_err(|_| anyhow::anyhow!("the rollout thread panicked"));
                (trained, collected)
            });
            let acting_s = collected??;
            self.profile.acting_s += acting_s;
            let trained = trained?;
            let n = self.acting.envs.len();
            self.collected_ahead = Some(std::mem::replace(&mut self.next_rollout, Rollout::new(n)));
            trained
        } else {
            run_update(model)?
        };
        self.model = Some(trained);
        self.profile.update_s += updating.elapsed().as_secs_f64();
        Ok(stats)
    }

    /// Adds the episodes that ended in this iteration's rollout (with overlap, the one
    /// collected ahead) to the recent window.
    fn count_ended_episodes(&mut self) {
        for end in &self.acting.ended {
            if self.state.recent.len() == RECENT_EPISODES {
                self.state.recent.pop_front();
            }
            self.state.recent.push_back(*end);
        }
    }

    /// Appends the update's row to `progress.csv` and shows its figures in the progress bar.
    fn log_update(&mut self, update: usize, lr: f64, stats: &UpdateStats) -> Result<()> {
        let config = self.config;
        let state = &self.state;
        let elapsed = self.started.elapsed().as_secs_f64();
        let sps = (state.global_step - self.steps_at_start) as f64 / elapsed.max(1e-9);
        let recent = RecentEpisodes::of(&state.recent);
        append_row(
            &self.paths.progress,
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
                stage: self.stage.label.clone(),
            },
        )?;
        self.bar.set_position(state.global_step);
        let crowd = if config.train.curriculum.is_empty() {
            String::new()
        } else {
            let steps = (update * self.per_update) as u64;
            let humans = config.train.crowd_size(steps, config.sim.human_count);
            format!("  {humans} humans")
        };
        self.bar.set_message(format!(
            "SR {:.0}%  return {:.2}  {:.0} steps/s{crowd}",
            100.0 * recent.success_rate,
            recent.mean_return,
            sps
        ));
        self.last_success_rate = Some(recent.success_rate);
        Ok(())
    }

    /// Validates the weights after this update, logs the figures to `validation.csv`, and
    /// with `train.keep_best` keeps the weights in `best/` when they beat every validation
    /// before.
    fn validate(&mut self, validator: &mut Validator<'_>) -> Result<()> {
        let config = self.config;
        let v = validator(
            config,
            &for_acting(self.model(), self.acting_device.as_ref()),
        )?;
        let row = ValidationRow {
            update: self.state.update,
            global_step: self.state.global_step,
            success_rate: v.success_rate,
            collision_rate: v.collision_rate,
            timeout_rate: v.timeout_rate,
            nav_time_s: v.nav_time_s,
        };
        append_row(&self.paths.validation, &row)?;
        self.bar.println(format!(
            "update {}: validation SR {:.1} %, CR {:.1} %, TR {:.1} %",
            row.update,
            100.0 * v.success_rate,
            100.0 * v.collision_rate,
            100.0 * v.timeout_rate
        ));
        if config.train.keep_best && self.best_success_rate.is_none_or(|b| row.success_rate > b) {
            save_best(&self.paths, config, self.model(), &row)?;
            self.best_success_rate = Some(row.success_rate);
            self.bar.println(format!(
                "update {}: best validation so far, weights kept in {}",
                row.update,
                self.paths.best_dir.display()
            ));
        }
        Ok(())
    }

    /// Writes the whole checkpoint, each file atomically; the training state is completed with
    /// what lives outside it first.
    fn save_checkpoint(&mut self) -> Result<()> {
        let paths = &self.paths;
        // The rollout collected ahead goes first: the state written after it describes the
        // environments as that rollout left them.
        save_rollout_ahead(
            &paths.checkpoint_rollout,
            self.state.update,
            self.collected_ahead.as_ref(),
        )?;
        crate::files::write_atomic(
            &paths.checkpoint_observer,
            postcard::to_stdvec(&self.acting.envs.observer_state())?,
        )?;
        self.state.envs = self.acting.envs.snapshots();
        self.state.crowds = self.acting.envs.crowd_sizes();
        self.state.agent_state = self.acting.agent.state().to_vec();
        self.state.elapsed_s = self.elapsed_before_s + self.started.elapsed().as_secs_f64();
        let model = self.model();
        crate::files::save_module(model, &paths.checkpoint_model)?;
        crate::files::save_optimizer(&self.optim, &paths.checkpoint_optim)?;
        crate::files::write_atomic(&paths.checkpoint_state, postcard::to_stdvec(&self.state)?)?;
        crate::files::save_module(model, &paths.model)?;
        if self.state.update > 0 {
            crate::rl::curve::write_run_curve(&self.config.train.out_dir, self.config)?;
        }
        Ok(())
    }

    fn finish(self, interrupted: bool) -> TrainOutcome {
        self.bar.finish_and_clear();
        let elapsed = self.started.elapsed().as_secs_f64();
        let profile = Profile {
            simulator_s: self.acting.envs.sim_seconds,
            predictor_s: self.acting.envs.predictor_seconds,
            total_s: elapsed,
            ..self.profile
        };
        let steps_this_run = self.state.global_step - self.steps_at_start;
        TrainOutcome {
            total_training_s: self.state.elapsed_s,
            parameters: self.model().num_params(),
            profile,
            out_dir: self.config.train.out_dir.clone(),
            updates: self.state.update,
            global_step: self.state.global_step,
            interrupted,
            last_success_rate: self.last_success_rate,
            steps_per_s: steps_this_run as f64 / elapsed.max(1e-9),
            steps_this_run,
            updates_this_run: self.updates_this_run,
            stage: self.stage,
            shield: self.acting.envs.shield_work,
        }
    }
}

/// The copy of the network that acts: in validation mode, on `acting_device` when the network
/// trains elsewhere.
fn for_acting(model: &ActorCritic, acting_device: Option<&Device>) -> ActorCritic {
    match acting_device {
        None => model.valid(),
        Some(device) => model.valid().to_device(device),
    }
}

/// The environments and the agent acting in them: what a rollout collection works with, kept
/// apart from the network being updated so that it can run on a second thread beside an update.
struct Acting {
    envs: TrainEnvs,
    agent: Agent,
    /// Episodes that ended in the rollout collected in this iteration.
    ended: Vec<EpisodeEnd>,
}

/// Rollout `index` of the run into `into`, acted by the agent as it is; `continuing[e]` is
/// false where env e's next observation starts an episode. The crowd size, the Bayesian weight
/// sample and the action noise are functions of the seed and the index, so a resumed run
/// collects the same rollout. Returns the time spent in the network (s).
fn collect_rollout(
    config: &Config,
    index: usize,
    into: &mut Rollout,
    acting: &mut Acting,
    continuing: &mut [bool],
) -> Result<f64> {
    let t = &config.train;
    let steps_before = (index * t.envs * t.rollout) as u64;
    acting
        .envs
        .set_crowd_size(t.crowd_size(steps_before, config.sim.human_count));
    acting.agent.refresh_log_std();
    // Bayesian layers: one weight sample per `noise_every` updates.
    let sample = (index / config.policy.bayes.noise_every) as u64;
    let mut weight_rng = rng_from(mix64(t.seed ^ WEIGHT_NOISE_TAG), sample);
    let weight_noise = acting.agent.model.draw_weight_noise(&mut weight_rng);
    acting.agent.set_weight_noise(weight_noise);
    let mut noise = rng_from(mix64(t.seed ^ ACTION_NOISE_TAG), index as u64);
    let mut acting_s = 0.0;
    into.collect(Collection {
        steps: t.rollout,
        envs: &mut acting.envs,
        agent: &mut acting.agent,
        continuing,
        noise: Some(&mut noise),
        gamma: t.gamma,
        reward_scale: t.reward_scale,
        ended: &mut acting.ended,
        acting_s: &mut acting_s,
    })?;
    Ok(acting_s)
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
