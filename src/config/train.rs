//! `[train]`: recurrent PPO, its schedule, crowd curriculum, environments and checkpoints.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::errors::Checker;
use super::stages::TrainStage;
use super::whole_number;

/// Where the networks' training runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ComputeDevice {
    /// burn's flex backend on the CPU (every build).
    Cpu,
    /// burn's CUDA backend, GPU 0 (builds with `--features cuda` only).
    Cuda,
}

/// How `train.max_grad_norm` is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradClip {
    PerTensor,
    Global,
}

/// Recurrent PPO (SPEC §7). Defaults are the reference's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Environments stepped in parallel.
    #[serde(deserialize_with = "whole_number")]
    pub envs: usize,
    /// Steps per environment per rollout.
    #[serde(deserialize_with = "whole_number")]
    pub rollout: usize,
    /// Minibatches per epoch; each holds envs / minibatches whole env sequences.
    #[serde(deserialize_with = "whole_number")]
    pub minibatches: usize,
    #[serde(deserialize_with = "whole_number")]
    pub epochs: usize,
    pub clip: f64,
    /// Clip the value loss like the policy loss.
    pub clip_value: bool,
    pub value_coef: f64,
    pub entropy_coef: f64,
    pub lr: f64,
    /// Decay the learning rate linearly to 0 over `total_steps`.
    pub lr_anneal: bool,
    pub adam_eps: f64,
    /// Gradients are rescaled to at most this L2 norm, as `grad_clip` says; 0 disables.
    pub max_grad_norm: f64,
    /// What `max_grad_norm` bounds: `per_tensor` (burn's optimizer clipping, each parameter
    /// tensor on its own; the shipped models were trained so) or `global` (the norm of all
    /// gradients together, PyTorch's `clip_grad_norm_`, which the reference uses).
    pub grad_clip: GradClip,
    pub gamma: f64,
    pub gae_lambda: f64,
    /// Normalise advantages over each rollout.
    pub normalize_advantages: bool,
    /// Factor on every reward before PPO sees it (values, returns and the timeout bootstrap
    /// are in scaled units; logged returns are not). **Beyond the SPEC** (1 reproduces the
    /// reference): with rewards of ±10 the returns span ≈ ±25, so the value loss outweighs
    /// the policy loss in the trunk the actor and critic share, and the value clip (±`clip`
    /// per update) is tiny against them; a smaller scale rebalances both.
    pub reward_scale: f64,
    /// Collect the next rollout on a second thread while the PPO update trains on this one,
    /// with the weights from before that update. **Beyond the SPEC** (false reproduces its
    /// synchronous PPO): every rollout after the first is one update old when it is trained
    /// on (the PPO ratio and clip are taken against the weights that acted, as stored), in
    /// exchange for keeping both cores busy: one training run is otherwise one thread of
    /// burn calls for most of each update. Runs stay deterministic and resume exactly (the
    /// rollout collected ahead is saved with each checkpoint).
    pub overlap_rollout: bool,
    /// Environment steps of the whole run (all environments together).
    #[serde(deserialize_with = "whole_number")]
    pub total_steps: usize,
    /// Seed of weight initialisation, action noise and the training episodes.
    pub seed: u64,
    /// Where checkpoints, progress.csv and the resolved config go.
    pub out_dir: PathBuf,
    /// A checkpoint is written every this many updates (and at the end and on Ctrl-C).
    #[serde(deserialize_with = "whole_number")]
    pub checkpoint_every: usize,
    /// Validation (on validation seeds, mean action) every this many updates; 0 disables.
    #[serde(deserialize_with = "whole_number")]
    pub eval_every: usize,
    #[serde(deserialize_with = "whole_number")]
    pub eval_episodes: usize,
    /// Keep the weights of the best validation so far in `<out_dir>/best/` (**beyond the
    /// SPEC**, false by default): PPO's success rate wanders by several points from one
    /// validation to the next, so the last update is not the best one the run passed
    /// through. Selection uses only the validation seeds (disjoint from the test seeds), so a
    /// test of `best/` stays honest; ties keep the earlier weights. Needs `eval_every > 0`.
    pub keep_best: bool,
    /// Threads stepping the environments; 0 uses every core.
    #[serde(deserialize_with = "whole_number")]
    pub threads: usize,
    /// Device of the PPO updates (acting and the predictor stay on the CPU).
    pub device: ComputeDevice,
    /// Crowd-size curriculum (beyond the SPEC, empty by default = always `sim.human_count`):
    /// a training episode that starts before a stage's `until_step` (environment steps of the
    /// run) has that stage's number of humans; after the last stage, `sim.human_count`.
    /// Validation and evaluation always use the full crowd.
    pub curriculum: Vec<CurriculumStage>,
    /// Environments (the first `blink_envs` of `envs`) whose training episodes run the blink
    /// scenario of `[blink]`; the others see the standard scenario. **Beyond the SPEC**
    /// (0, the default, trains every environment standard as the reference does): a policy
    /// that meets total sensor drop-outs while it learns can learn to lean on its beliefs
    /// through them. Validation stays standard.
    #[serde(deserialize_with = "whole_number")]
    pub blink_envs: usize,
    /// FoV (degrees) of each training environment's sensor, cycled: environment `e` sees
    /// `env_fovs_deg[e % len]`. **Beyond the SPEC** (empty, the default, gives every
    /// environment `sensor.fov_deg` as the reference does): a policy trained on the sweep's
    /// range of FoVs meets the narrow blind spots it is evaluated on. Validation keeps
    /// `sensor.fov_deg`.
    pub env_fovs_deg: Vec<f64>,
    /// A training recipe (`[[train.stages]]`, empty by default = one stage with the settings
    /// above): see [`TrainStage`]. With stages, `total_steps` must equal the last stage's
    /// `until_step`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<TrainStage>,
}

/// One stage of [`TrainConfig::curriculum`] (a `[[train.curriculum]]` table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurriculumStage {
    /// Humans in the episodes of this stage (at most `sim.human_count`).
    #[serde(deserialize_with = "whole_number")]
    pub humans: usize,
    /// The stage covers episodes starting before this global environment step.
    #[serde(deserialize_with = "whole_number")]
    pub until_step: usize,
}

impl TrainConfig {
    /// Humans of a training episode that starts at `global_step`, for a full crowd of
    /// `full_crowd` humans.
    pub fn crowd_size(&self, global_step: u64, full_crowd: usize) -> usize {
        self.curriculum
            .iter()
            .find(|s| global_step < s.until_step as u64)
            .map_or(full_crowd, |s| s.humans)
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            envs: 16,
            rollout: 30,
            minibatches: 2,
            epochs: 5,
            clip: 0.2,
            clip_value: true,
            value_coef: 0.5,
            entropy_coef: 0.0,
            lr: 4e-5,
            lr_anneal: false,
            adam_eps: 1e-5,
            max_grad_norm: 0.5,
            grad_clip: GradClip::PerTensor,
            gamma: 0.99,
            gae_lambda: 0.95,
            normalize_advantages: true,
            reward_scale: 1.0,
            overlap_rollout: false,
            total_steps: 10_000_000,
            seed: 425,
            out_dir: PathBuf::from("runs/train"),
            checkpoint_every: 50,
            eval_every: 0,
            eval_episodes: 100,
            keep_best: false,
            threads: 0,
            device: ComputeDevice::Cpu,
            curriculum: Vec::new(),
            blink_envs: 0,
            env_fovs_deg: Vec::new(),
            stages: Vec::new(),
        }
    }
}

impl TrainConfig {
    pub(super) fn check(&self, c: &mut Checker, human_count: usize) {
        let t = self;
        c.count("train.envs", t.envs, 1, 4096);
        c.count("train.rollout", t.rollout, 1, 100_000);
        c.count("train.minibatches", t.minibatches, 1, t.envs.max(1));
        if !t.envs.is_multiple_of(t.minibatches.max(1)) {
            c.fail(
                "train.minibatches",
                t.minibatches.to_string(),
                format!("a divisor of train.envs ({})", t.envs),
            );
        }
        c.count("train.epochs", t.epochs, 1, 1000);
        c.closed("train.clip", t.clip, 0.0, 10.0);
        c.closed("train.value_coef", t.value_coef, 0.0, 1e3);
        c.closed("train.entropy_coef", t.entropy_coef, -1e3, 1e3);
        c.open_closed("train.lr", t.lr, 0.0, 10.0);
        c.open_closed("train.adam_eps", t.adam_eps, 0.0, 1.0);
        c.closed("train.max_grad_norm", t.max_grad_norm, 0.0, 1e6);
        c.closed("train.gamma", t.gamma, 0.0, 1.0);
        c.closed("train.gae_lambda", t.gae_lambda, 0.0, 1.0);
        c.open_closed("train.reward_scale", t.reward_scale, 0.0, 1e3);
        c.count("train.total_steps", t.total_steps, 1, usize::MAX);
        c.count("train.checkpoint_every", t.checkpoint_every, 1, usize::MAX);
        c.count("train.eval_episodes", t.eval_episodes, 1, 1_000_000);
        if t.keep_best && t.eval_every == 0 {
            c.fail(
                "train.keep_best",
                "true".to_string(),
                "false while train.eval_every = 0 (the best weights are chosen by validation)"
                    .to_string(),
            );
        }
        c.count("train.threads", t.threads, 0, 1024);
        c.count("train.blink_envs", t.blink_envs, 0, t.envs);
        for &fov in &t.env_fovs_deg {
            c.closed("train.env_fovs_deg", fov, 0.0, 360.0);
        }
        let mut previous_end = 0;
        for stage in &t.curriculum {
            c.count("train.curriculum.humans", stage.humans, 0, human_count);
            if stage.until_step <= previous_end {
                c.fail(
                    "train.curriculum.until_step",
                    stage.until_step.to_string(),
                    format!("more than the previous stage's until_step ({previous_end})"),
                );
            }
            previous_end = stage.until_step;
        }
    }
}
