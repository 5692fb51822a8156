//! Run configuration: plain serde structs read from TOML, with defaults for every key, unknown
//! keys rejected, and every value range-checked once after loading (and after CLI overrides).
//!
//! Defaults are the values of `docs/design.md` (the reference implementation's settings where
//! the SPEC marks them *(ref)*). `Config::default()` is what `configs/default.toml` spells out.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod stages;
pub use stages::{StageInfo, TrainStage, stage_at};

/// Everything a run needs. Each section has its own defaults, so a TOML file only lists what it
/// changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub sim: SimConfig,
    pub sensor: SensorConfig,
    pub blink: BlinkConfig,
    pub policy: PolicyConfig,
    pub eval: EvalConfig,
    pub predictor: PredictorConfig,
    pub reward: RewardConfig,
    pub train: TrainConfig,
}

/// The crowd simulator (SPEC §1). Lengths in metres, times in seconds, speeds in m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Simulation time step (s).
    pub dt: f64,
    /// Episode time limit (s); reaching it ends the episode as a timeout.
    pub time_limit_s: f64,
    /// Robot start and goal are drawn uniformly in [-half_width, half_width]² (m).
    pub arena_half_width: f64,
    /// Start and goal are redrawn until at least this far apart (m).
    pub min_start_goal_distance: f64,
    #[serde(deserialize_with = "whole_number")]
    pub human_count: usize,
    pub human_radius_min: f64,
    pub human_radius_max: f64,
    pub human_v_pref_min: f64,
    pub human_v_pref_max: f64,
    /// Radius of the circle humans spawn on and cross (m); reference: 6√2.
    pub circle_radius: f64,
    /// A spawn (or new goal) closer than r_i + r_j + this to any agent's position or goal is
    /// redrawn (m).
    pub spawn_clearance: f64,
    /// Each human's position noise on the circle is U(-0.5, 0.5)·v_pref·this per axis (m);
    /// 1.0 reproduces the reference.
    pub spawn_noise_scale: f64,
    /// Every this many seconds each human may get a new goal; 0 disables goal changes.
    pub goal_change_interval_s: f64,
    /// Probability that a human gets a new goal at each goal-change instant.
    pub goal_change_probability: f64,
    /// A human within its own radius of its goal is respawned as a new circle-crossing human.
    pub respawn_at_goal: bool,
    pub robot_radius: f64,
    pub robot_v_max: f64,
    /// ORCA of the humans among themselves (SPEC §1.1).
    pub human_orca: OrcaConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 0.25,
            time_limit_s: 50.0,
            arena_half_width: 6.0,
            min_start_goal_distance: 8.0,
            human_count: 20,
            human_radius_min: 0.3,
            human_radius_max: 0.5,
            human_v_pref_min: 0.5,
            human_v_pref_max: 1.5,
            circle_radius: 6.0 * std::f64::consts::SQRT_2,
            spawn_clearance: 0.5,
            spawn_noise_scale: 1.0,
            goal_change_interval_s: 5.0,
            goal_change_probability: 0.5,
            respawn_at_goal: true,
            robot_radius: 0.3,
            robot_v_max: 1.0,
            human_orca: OrcaConfig::default(),
        }
    }
}

impl SimConfig {
    /// Number of whole steps in the time limit.
    pub fn max_steps(&self) -> u32 {
        (self.time_limit_s / self.dt).round().max(1.0) as u32
    }

    /// Steps between goal-change instants, or `None` when goal changes are off.
    pub fn goal_change_interval_steps(&self) -> Option<u32> {
        if self.goal_change_interval_s <= 0.0 {
            None
        } else {
            Some((self.goal_change_interval_s / self.dt).round().max(1.0) as u32)
        }
    }
}

/// ORCA parameters (RVO2 semantics). Reference values: neighbour distance 10 m, time horizon 5 s,
/// radius padding 0.01 + 0.15 m safety space, every other agent a candidate neighbour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OrcaConfig {
    /// Only agents closer than this (centre to centre, m) are neighbours.
    pub neighbor_dist: f64,
    /// At most this many nearest neighbours; 0 means every other agent.
    #[serde(deserialize_with = "whole_number")]
    pub max_neighbors: usize,
    /// Time horizon of the velocity obstacles (s).
    pub time_horizon: f64,
    /// Added to every agent's radius inside ORCA (m): the reference's 0.01 + 0.15 safety space.
    pub radius_padding: f64,
}

impl Default for OrcaConfig {
    fn default() -> Self {
        OrcaConfig {
            neighbor_dist: 10.0,
            max_neighbors: 0,
            time_horizon: 5.0,
            radius_padding: 0.16,
        }
    }
}

/// The 2-D LiDAR (SPEC §1.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Field of view (degrees), centred on the robot heading.
    pub fov_deg: f64,
    /// Detection range, measured edge to edge: ‖p_h − p_r‖ − r_h − r_r ≤ range (m).
    pub range: f64,
    /// When true, a human whose disc is fully hidden behind a nearer human's disc is not detected.
    pub occlusion: bool,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            fov_deg: 270.0,
            range: 5.0,
            occlusion: false,
        }
    }
}

/// The blink scenario: a repeating cycle whose last `blind_s` seconds detect nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BlinkConfig {
    pub period_s: f64,
    pub blind_s: f64,
}

impl Default for BlinkConfig {
    fn default() -> Self {
        BlinkConfig {
            period_s: 3.0,
            blind_s: 0.5,
        }
    }
}

/// Which policy drives the robot (SPEC §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum PolicyKind {
    Orca,
    /// CrowdNav++: HH self-attention over current + predicted positions, RH attention, GRU.
    GstHhAttn,
    /// DS-RNN: spatial edge GRUs, temporal edge GRU, edge attention, node GRU.
    Dsrnn,
    /// `bnbrl_plus` with deterministic layers in the belief branch.
    Bndnn,
    /// `gst_hh_attn` + a two-layer Bayesian MLP on the flattened beliefs.
    Bnbrl,
    /// The seed's method: Bayesian belief embedding, BB self-attention, RB attention.
    BnbrlPlus,
}

impl PolicyKind {
    /// Every kind, in the order of the paper's tables.
    pub const ALL: [PolicyKind; 6] = [
        PolicyKind::Orca,
        PolicyKind::Dsrnn,
        PolicyKind::GstHhAttn,
        PolicyKind::Bndnn,
        PolicyKind::Bnbrl,
        PolicyKind::BnbrlPlus,
    ];

    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Orca => "orca",
            PolicyKind::GstHhAttn => "gst_hh_attn",
            PolicyKind::Dsrnn => "dsrnn",
            PolicyKind::Bndnn => "bndnn",
            PolicyKind::Bnbrl => "bnbrl",
            PolicyKind::BnbrlPlus => "bnbrl_plus",
        }
    }

    /// Whether the policy observes beliefs about humans in blind spots (and earns R_bel).
    pub fn uses_beliefs(self) -> bool {
        matches!(
            self,
            PolicyKind::Bndnn | PolicyKind::Bnbrl | PolicyKind::BnbrlPlus
        )
    }

    /// Whether the policy's observation holds the predictor's trajectories.
    pub fn sees_predictions(self) -> bool {
        !matches!(self, PolicyKind::Orca | PolicyKind::Dsrnn)
    }

    /// Whether the policy has Bayes-by-Backprop layers.
    pub fn is_bayesian(self) -> bool {
        matches!(self, PolicyKind::Bnbrl | PolicyKind::BnbrlPlus)
    }

    /// Whether the policy is a trained network (needs a checkpoint to evaluate).
    pub fn is_learned(self) -> bool {
        !matches!(self, PolicyKind::Orca)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    pub kind: PolicyKind,
    pub orca: OrcaPolicyConfig,
    pub net: NetConfig,
    pub bayes: BayesConfig,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            kind: PolicyKind::Orca,
            orca: OrcaPolicyConfig::default(),
            net: NetConfig::default(),
            bayes: BayesConfig::default(),
        }
    }
}

/// The prior of the Bayes-by-Backprop weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorKind {
    /// π·N(0, σ1²) + (1 − π)·N(0, σ2²).
    ScaleMixture,
    /// N(0, σ²).
    Gaussian,
}

/// Which weights a Bayesian policy acts with during evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum EvalWeights {
    /// The mean weights μ (a deterministic network).
    Mean,
    /// One weight sample, the same for every episode.
    Sample,
    /// N weight samples, each run as its own network with its own recurrent state; the action
    /// is the average of their mean actions.
    MonteCarlo(usize),
}

impl EvalWeights {
    /// Weight samples to draw (0: act with the mean weights).
    pub fn samples(self) -> usize {
        match self {
            EvalWeights::Mean => 0,
            EvalWeights::Sample => 1,
            EvalWeights::MonteCarlo(n) => n,
        }
    }
}

impl TryFrom<String> for EvalWeights {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        let bad = || format!("\"{s}\" is not one of \"mean\", \"sample\", \"mc:N\" (N ≥ 1)");
        match s.as_str() {
            "mean" => Ok(EvalWeights::Mean),
            "sample" => Ok(EvalWeights::Sample),
            _ => {
                let n: usize = s
                    .strip_prefix("mc:")
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(bad)?;
                if (1..=1024).contains(&n) {
                    Ok(EvalWeights::MonteCarlo(n))
                } else {
                    Err(bad())
                }
            }
        }
    }
}

impl From<EvalWeights> for String {
    fn from(w: EvalWeights) -> String {
        match w {
            EvalWeights::Mean => "mean".into(),
            EvalWeights::Sample => "sample".into(),
            EvalWeights::MonteCarlo(n) => format!("mc:{n}"),
        }
    }
}

/// Bayes-by-Backprop layers of `bnbrl` and `bnbrl_plus` (SPEC §6.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BayesConfig {
    pub prior: PriorKind,
    /// Scale mixture: weight π of the wide component.
    pub prior_pi: f64,
    /// Scale mixture: σ1 of the wide component.
    pub prior_sigma1: f64,
    /// Scale mixture: σ2 of the narrow component (SPEC: e⁻⁶).
    pub prior_sigma2: f64,
    /// Gaussian prior: σ.
    pub prior_sigma: f64,
    /// Initial ρ of every weight: σ = softplus(ρ) (−5 gives σ ≈ 0.0067).
    pub rho_init: f64,
    /// Coefficient of the complexity cost log q(w) − log p(w) in the PPO loss (0 reproduces
    /// the reference, which drops it).
    pub kl_coef: f64,
    /// A new weight sample is drawn every this many PPO updates (rollouts); the rollout and
    /// the update that learns from it use the same sample.
    pub noise_every: usize,
    /// Evaluation weights: "mean", "sample" or "mc:N".
    pub eval_weights: EvalWeights,
    /// Seed of the evaluation weight samples ("sample", "mc:N").
    pub eval_seed: u64,
}

impl Default for BayesConfig {
    fn default() -> Self {
        BayesConfig {
            prior: PriorKind::ScaleMixture,
            prior_pi: 0.5,
            prior_sigma1: 1.0,
            prior_sigma2: (-6.0f64).exp(),
            prior_sigma: 1.0,
            rho_init: -5.0,
            kl_coef: 1e-6,
            noise_every: 1,
            eval_weights: EvalWeights::Mean,
            eval_seed: 0,
        }
    }
}

/// Width presets of the learned policies (SPEC §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetPreset {
    /// Sized for training on a 2-core CPU.
    Compact,
    /// The reference widths (≈ 2.5 M parameters for `gst_hh_attn`).
    Paper,
}

/// Network widths: a preset, and any width set here overrides the preset's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    pub preset: NetPreset,
    /// Hidden width of the human embedding MLP (paper 128).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub human_hidden: Option<usize>,
    /// Human embedding width, also the HH attention width (paper 512).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub human_embed: Option<usize>,
    /// Heads of the HH self-attention (paper 8).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heads: Option<usize>,
    /// Query/key width of the robot–human attention (paper 64).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rh_attn_dim: Option<usize>,
    /// Robot state embedding width (paper 256).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot_embed: Option<usize>,
    /// GRU hidden width (paper 128).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gru_dim: Option<usize>,
    /// Width of each of the two hidden layers of the actor and of the critic (paper 256).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub head_hidden: Option<usize>,
    /// DS-RNN spatial-edge GRU width per human (paper 256).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub edge_dim: Option<usize>,
    /// GRU hidden width of the belief-aided policies (paper 192).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub belief_gru_dim: Option<usize>,
    /// Initial log standard deviation of the Gaussian policy (SPEC: 0, i.e. σ = 1 m/s).
    pub log_std_init: f64,
    /// Squash the Gaussian's mean radially into the disc of radius v_max:
    /// μ = v_max · tanh(‖m‖ / v_max) · m / ‖m‖ for the actor's raw output m (**beyond the
    /// SPEC**; false reproduces the reference, whose mean is unbounded). Why: the simulator
    /// rescales any command longer than v_max, so once ‖μ‖ grows past v_max + a few σ the
    /// exploration noise no longer changes the speed the robot drives at and PPO gets no
    /// signal to slow down — the unsquashed models drove with ‖μ‖ ≥ 1 m/s in 87 % of their
    /// test steps, mostly at 1.5–4 m/s.
    pub squash_mean: bool,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            preset: NetPreset::Compact,
            human_hidden: None,
            human_embed: None,
            heads: None,
            rh_attn_dim: None,
            robot_embed: None,
            gru_dim: None,
            head_hidden: None,
            edge_dim: None,
            belief_gru_dim: None,
            log_std_init: 0.0,
            squash_mean: false,
        }
    }
}

/// Resolved widths of a learned policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetWidths {
    pub human_hidden: usize,
    pub human_embed: usize,
    pub heads: usize,
    pub rh_attn_dim: usize,
    pub robot_embed: usize,
    pub gru_dim: usize,
    pub head_hidden: usize,
    pub edge_dim: usize,
    pub belief_gru_dim: usize,
}

impl NetConfig {
    pub fn widths(&self) -> NetWidths {
        let base = match self.preset {
            NetPreset::Compact => NetWidths {
                human_hidden: 64,
                human_embed: 64,
                heads: 4,
                rh_attn_dim: 32,
                robot_embed: 64,
                gru_dim: 64,
                head_hidden: 64,
                edge_dim: 32,
                belief_gru_dim: 96,
            },
            NetPreset::Paper => NetWidths {
                human_hidden: 128,
                human_embed: 512,
                heads: 8,
                rh_attn_dim: 64,
                robot_embed: 256,
                gru_dim: 128,
                head_hidden: 256,
                edge_dim: 256,
                belief_gru_dim: 192,
            },
        };
        NetWidths {
            human_hidden: self.human_hidden.unwrap_or(base.human_hidden),
            human_embed: self.human_embed.unwrap_or(base.human_embed),
            heads: self.heads.unwrap_or(base.heads),
            rh_attn_dim: self.rh_attn_dim.unwrap_or(base.rh_attn_dim),
            robot_embed: self.robot_embed.unwrap_or(base.robot_embed),
            gru_dim: self.gru_dim.unwrap_or(base.gru_dim),
            head_hidden: self.head_hidden.unwrap_or(base.head_hidden),
            edge_dim: self.edge_dim.unwrap_or(base.edge_dim),
            belief_gru_dim: self.belief_gru_dim.unwrap_or(base.belief_gru_dim),
        }
    }
}

/// The reward of SPEC §5 (the seed's equation (13)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Reward for reaching the goal.
    pub goal: f64,
    /// Reward for a collision (negative); also R_col of the prediction term.
    pub collision: f64,
    /// Danger zone: gap to the nearest human's edge below this (m) gives the TGRF penalty.
    pub danger_dist: f64,
    /// TGRF weight w_disc.
    pub danger_weight: f64,
    /// TGRF width σ_disc (m).
    pub danger_sigma: f64,
    /// A predicted position within this distance of the robot (m) counts as a predicted
    /// collision.
    pub pred_radius: f64,
    /// The prediction term at step k is R_col / 2^(k + pred_exponent_offset): 0 follows the
    /// seed, 1 the reference code.
    pub pred_exponent_offset: i32,
    /// Whether R_pred is used at all (DS-RNN trains without it, as in the paper).
    pub use_prediction: bool,
    /// Weight of the potential term R_pot = w · (d_goal^{t−1} − d_goal^t).
    pub potential: f64,
    /// γ_bel: a belief of age a (steps) weighs γ_bel^a in R_bel (belief-aided policies only).
    pub belief_discount: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            goal: 10.0,
            collision: -10.0,
            danger_dist: 0.5,
            danger_weight: 0.25,
            danger_sigma: 0.2,
            pred_radius: 0.6,
            pred_exponent_offset: 0,
            use_prediction: true,
            potential: 1.5,
            belief_discount: 0.9,
        }
    }
}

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

/// The ORCA robot baseline. It sees only what the sensor gives (positions with identities), so
/// human velocities are estimated and human radii assumed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OrcaPolicyConfig {
    pub orca: OrcaConfig,
    /// Radius the robot assumes for every human (m): the sensor reports no size. Default 0.5,
    /// the largest radius humans are drawn with, so ORCA never under-estimates a human.
    pub assumed_human_radius: f64,
    /// A human no longer detected is extrapolated at its last estimated velocity for this long
    /// (s), then forgotten. Default 2 s: on validation seeds (not the test seeds) 0, 1 and 2 s
    /// gave SR 47, 61 and 66 % at 270°.
    pub memory_s: f64,
}

impl Default for OrcaPolicyConfig {
    fn default() -> Self {
        OrcaPolicyConfig {
            orca: OrcaConfig::default(),
            assumed_human_radius: 0.5,
            memory_s: 2.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// The sensor works at every step.
    Standard,
    /// Intermittent total sensor loss (see `[blink]`).
    Blink,
}

impl Scenario {
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Standard => "standard",
            Scenario::Blink => "blink",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Number of test episodes; episode i is the same scenario for every policy.
    #[serde(deserialize_with = "whole_number")]
    pub episodes: usize,
    /// Base of the test seeds. Test episodes draw from their own seed stream, disjoint from
    /// training and validation streams (see `sim::seeds`).
    pub seed: u64,
    /// Number of consecutive test seeds pooled into one evaluation: `episodes` episodes of
    /// each of seeds `seed`, `seed + 1`, …, `seed + seed_count - 1`, with one success rate and
    /// interval over all of them (1 = the protocol's single set of test episodes).
    #[serde(deserialize_with = "whole_number")]
    pub seed_count: usize,
    pub scenario: Scenario,
    /// Worker threads for parallel episodes; 0 uses every core.
    #[serde(deserialize_with = "whole_number")]
    pub threads: usize,
    /// Training folders of the learned policy evaluated: one network, or several of one
    /// architecture as an ensemble (their mean actions averaged). `bnbrl eval` records here
    /// the folders it evaluated (`--checkpoint`, or the shipped model); in a config file it
    /// stands for `--checkpoint` flags. Empty: the shipped model of `policy.kind`.
    pub networks: Vec<PathBuf>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            episodes: 500,
            seed: 0,
            seed_count: 1,
            scenario: Scenario::Standard,
            threads: 0,
            networks: Vec::new(),
        }
    }
}

/// Which trajectory predictor the belief tracker, observations and rewards use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum PredictorKind {
    Gst,
    ConstVel,
}

/// The trajectory predictor (SPEC §3) and how it is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorConfig {
    pub kind: PredictorKind,
    /// GST weights (burnpack). A relative path that does not exist from the working directory
    /// is looked up under `$BNBRL_HOME` (default: the source folder the binary was built
    /// from).
    pub weights: PathBuf,
    /// Per-step standard deviation (m) the constant-velocity baseline reports, for its NLL.
    pub const_vel_sigma: f32,
    /// GST inference splits each batch into this many parts of whole scenes, run on parallel
    /// threads (**beyond the SPEC**; 1 runs it whole). Predictions differ from a whole-batch
    /// run in the last float bits at most; a run is reproducible for a fixed value on any
    /// machine.
    pub parallel_parts: usize,
    pub gst: GstConfig,
    pub data: PredictorDataConfig,
    pub train: PredictorTrainConfig,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        PredictorConfig {
            kind: PredictorKind::Gst,
            weights: PathBuf::from("models/gst/model.bpk"),
            const_vel_sigma: 0.05,
            parallel_parts: 2,
            gst: GstConfig::default(),
            data: PredictorDataConfig::default(),
            train: PredictorTrainConfig::default(),
        }
    }
}

/// GST architecture: the reference checkpoint's widths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GstConfig {
    #[serde(deserialize_with = "whole_number")]
    pub embed_dim: usize,
    #[serde(deserialize_with = "whole_number")]
    pub heads: usize,
    #[serde(deserialize_with = "whole_number")]
    pub ff_dim: usize,
    #[serde(deserialize_with = "whole_number")]
    pub lstm_dim: usize,
    /// 0: full attention among visible humans (the reference); ≥ 1: Gumbel edge selector heads.
    #[serde(deserialize_with = "whole_number")]
    pub edge_heads: usize,
    /// Width of each edge head's query/key projection.
    #[serde(deserialize_with = "whole_number")]
    pub edge_dim: usize,
    /// Gumbel-softmax temperature, annealed linearly over training.
    pub tau_start: f32,
    pub tau_end: f32,
    /// Head predicts the change from the previous displacement (constant velocity + learned
    /// correction) instead of the displacement itself.
    pub residual: bool,
}

impl Default for GstConfig {
    fn default() -> Self {
        GstConfig {
            embed_dim: 64,
            heads: 8,
            ff_dim: 128,
            lstm_dim: 64,
            edge_heads: 0,
            edge_dim: 8,
            tau_start: 0.5,
            tau_end: 0.03,
            residual: true,
        }
    }
}

/// Window collection for the predictor: ORCA-driven robot, FoV mask of `[sensor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorDataConfig {
    #[serde(deserialize_with = "whole_number")]
    pub train_episodes: usize,
    #[serde(deserialize_with = "whole_number")]
    pub val_episodes: usize,
    /// A window is taken every this many steps.
    #[serde(deserialize_with = "whole_number")]
    pub stride: usize,
    /// Base seed; predictor data has its own seed stream, disjoint from RL's.
    pub seed: u64,
    /// Output file of `bnbrl predictor collect`, input of `predictor train` / `eval`.
    pub path: PathBuf,
}

impl Default for PredictorDataConfig {
    fn default() -> Self {
        PredictorDataConfig {
            train_episodes: 1000,
            val_episodes: 100,
            stride: 2,
            seed: 3,
            path: PathBuf::from("data/gst_windows.bin"),
        }
    }
}

/// Predictor training: Gaussian NLL, Adam, cosine learning-rate decay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorTrainConfig {
    #[serde(deserialize_with = "whole_number")]
    pub epochs: usize,
    /// Windows (scenes) per minibatch.
    #[serde(deserialize_with = "whole_number")]
    pub batch_size: usize,
    pub lr: f64,
    /// Learning rate at the end of the cosine decay.
    pub lr_final: f64,
    /// Seed of weight initialisation, shuffling and Gumbel noise.
    pub seed: u64,
    /// Where weights, checkpoints, the training log and the resolved config go.
    pub out_dir: PathBuf,
    /// β of the β-NLL loss: 0 is the plain Gaussian NLL; larger values weight the terms by
    /// (σx·σy)^β so that the means keep learning on hard cases.
    pub nll_beta: f32,
    /// Each parameter tensor's gradient is rescaled to at most this L2 norm before the Adam
    /// step (burn clips per tensor); 0 disables.
    pub grad_clip_norm: f32,
}

impl Default for PredictorTrainConfig {
    fn default() -> Self {
        PredictorTrainConfig {
            epochs: 10,
            batch_size: 64,
            lr: 1e-3,
            lr_final: 1e-4,
            seed: 425,
            out_dir: PathBuf::from("models/gst"),
            nll_beta: 0.5,
            grad_clip_norm: 1.0,
        }
    }
}

/// Reads a count so that a negative or fractional value gets a message with the allowed range
/// rather than serde's "expected usize".
fn whole_number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    let v = i64::deserialize(d)?;
    usize::try_from(v).map_err(|_| {
        serde::de::Error::custom(format!("{v} is out of range; allowed: a whole number ≥ 0"))
    })
}

/// One `--set KEY=VALUE` flag: a dotted key of the config file (`train.blink_envs`) and the
/// value to give it. VALUE is read as a TOML value (`0`, `3e-4`, `true`, `[120.0, 150.0]`,
/// `"text"`); anything that is not one is taken as a string, so `--set
/// policy.bayes.eval_weights=mc:4` needs no quotes.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyOverride {
    pub key: String,
    pub value: toml::Value,
}

impl std::str::FromStr for KeyOverride {
    type Err = String;

    fn from_str(flag: &str) -> Result<KeyOverride, String> {
        let (key, value) = flag
            .split_once('=')
            .ok_or_else(|| format!("`{flag}`: expected KEY=VALUE, e.g. train.blink_envs=0"))?;
        let key = key.trim();
        let valid_segment =
            |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !key.split('.').all(valid_segment) {
            return Err(format!(
                "`{flag}`: `{key}` is not a config key; expected dotted names such as \
                 train.blink_envs or sensor.fov_deg"
            ));
        }
        let value = value.trim();
        let value = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        Ok(KeyOverride {
            key: key.to_string(),
            value,
        })
    }
}

impl KeyOverride {
    /// The flag as the user would write it, for error messages.
    pub fn flag(&self) -> String {
        format!("--set {}={}", self.key, self.value)
    }

    /// Writes the value into `document`, creating the tables on its path that the file omits.
    fn apply(&self, document: &mut toml::Table) -> Result<(), String> {
        let mut segments: Vec<&str> = self.key.split('.').collect();
        let leaf = segments.pop().expect("a key has at least one segment");
        let mut table = document;
        let mut path = String::new();
        for segment in segments {
            if !path.is_empty() {
                path.push('.');
            }
            path.push_str(segment);
            let entry = table
                .entry(segment.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = match entry {
                toml::Value::Table(t) => t,
                other => {
                    return Err(format!(
                        "`{path}` is a {}, not a table, so it has no key `{leaf}`",
                        other.type_str()
                    ));
                }
            };
        }
        table.insert(leaf.to_string(), self.value.clone());
        Ok(())
    }
}

/// Why a configuration could not be used. Every variant names the file (or the CLI flag) and
/// the key, so the user can fix it without reading code.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    // `reason`, not `source`: thiserror would make a `source` field the error's cause as well,
    // and the cause chain would print the reason twice.
    #[error("cannot read config file {path}: {reason}")]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{origin}: invalid key `{key}`: {message}")]
    Parse {
        origin: String,
        key: String,
        message: String,
    },
    #[error("{origin}: {key} = {value} is out of range; allowed: {allowed}")]
    OutOfRange {
        origin: String,
        key: String,
        value: String,
        allowed: String,
    },
}

/// A range violation before the origin (file or flag) is known.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeViolation {
    pub key: String,
    pub value: String,
    pub allowed: String,
}

impl fmt::Display for RangeViolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} = {} is out of range; allowed: {}",
            self.key, self.value, self.allowed
        )
    }
}

impl RangeViolation {
    pub fn with_origin(self, origin: impl Into<String>) -> ConfigError {
        ConfigError::OutOfRange {
            origin: origin.into(),
            key: self.key,
            value: self.value,
            allowed: self.allowed,
        }
    }
}

/// Collects range checks in declaration order and keeps the first violation.
struct Checker {
    first: Option<RangeViolation>,
}

impl Checker {
    fn fail(&mut self, key: &'static str, value: String, allowed: String) {
        if self.first.is_none() {
            self.first = Some(RangeViolation {
                key: key.to_string(),
                value,
                allowed,
            });
        }
    }

    /// `lo ≤ v ≤ hi` (finite).
    fn closed(&mut self, key: &'static str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v >= lo && v <= hi) {
            self.fail(key, format!("{v}"), format!("{lo} ≤ value ≤ {hi}"));
        }
    }

    /// `lo < v ≤ hi` (finite).
    fn open_closed(&mut self, key: &'static str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v > lo && v <= hi) {
            self.fail(key, format!("{v}"), format!("{lo} < value ≤ {hi}"));
        }
    }

    fn count(&mut self, key: &'static str, v: usize, lo: usize, hi: usize) {
        if v < lo || v > hi {
            self.fail(
                key,
                format!("{v}"),
                format!("whole number {lo} ≤ value ≤ {hi}"),
            );
        }
    }

    fn at_least(&mut self, key: &'static str, v: f64, lo: f64, lo_key: &str) {
        if !(v.is_finite() && v >= lo) {
            self.fail(key, format!("{v}"), format!("value ≥ {lo_key} ({lo})"));
        }
    }

    fn orca(&mut self, keys: [&'static str; 4], o: &OrcaConfig) {
        self.open_closed(keys[0], o.neighbor_dist, 0.0, 1e3);
        self.count(keys[1], o.max_neighbors, 0, 10_000);
        self.open_closed(keys[2], o.time_horizon, 0.0, 1e3);
        self.closed(keys[3], o.radius_padding, 0.0, 10.0);
    }
}

impl Config {
    /// Reads, parses and validates a TOML file. Unknown keys, wrong types and out-of-range
    /// values are errors naming the file and the key.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let config = Config::load_with_overrides(path, &[])?;
        config
            .validate()
            .map_err(|v| v.with_origin(path.display().to_string()))?;
        Ok(config)
    }

    /// [`Config::load`] with `--set KEY=VALUE` overrides written into the file's TOML before it
    /// is parsed, so an overridden key meets the same checks as one in the file (an unknown key,
    /// a wrong type and a table where a value belongs are errors naming the key). Range
    /// violations are left to the caller, which knows which values came from flags.
    pub fn load_with_overrides(
        path: &Path,
        overrides: &[KeyOverride],
    ) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
            path: path.to_path_buf(),
            reason,
        })?;
        let origin = path.display().to_string();
        if overrides.is_empty() {
            return Config::parse(&text, &origin);
        }
        let mut document: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    origin: origin.clone(),
                    key: "<document>".into(),
                    message: e.to_string().trim_end().to_string(),
                })?;
        for o in overrides {
            o.apply(&mut document)
                .map_err(|message| ConfigError::Parse {
                    origin: format!("command-line flag {}", o.flag()),
                    key: o.key.clone(),
                    message,
                })?;
        }
        let text = toml::to_string(&document).expect("a TOML table always serialises");
        Config::deserialize_toml(&text).map_err(|(key, mut error)| {
            match overrides.iter().find(|o| o.key == key) {
                // The flag's fault: the message alone, without a snippet of a document the
                // user never wrote.
                Some(o) => ConfigError::Parse {
                    origin: format!("command-line flag {}", o.flag()),
                    key,
                    message: error.message().to_string(),
                },
                None => {
                    let flags: Vec<String> = overrides.iter().map(KeyOverride::flag).collect();
                    error.set_input(Some(&text));
                    ConfigError::Parse {
                        origin: format!("{origin} with {}", flags.join(" ")),
                        key,
                        message: error.to_string().trim_end().to_string(),
                    }
                }
            }
        })
    }

    /// Parses TOML text without range checks; `origin` names the source in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Config, ConfigError> {
        Config::deserialize_toml(text).map_err(|(key, mut error)| {
            error.set_input(Some(text));
            ConfigError::Parse {
                origin: origin.to_string(),
                key,
                message: error.to_string().trim_end().to_string(),
            }
        })
    }

    /// Deserializes TOML text; an error comes with the dotted key it concerns (`<document>`
    /// for a syntax error).
    fn deserialize_toml(text: &str) -> Result<Config, (String, toml::de::Error)> {
        let deserializer =
            toml::Deserializer::parse(text).map_err(|e| ("<document>".to_string(), e))?;
        serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let key = e.path().to_string();
            (key, e.into_inner())
        })
    }

    /// The resolved configuration as TOML, saved next to every run's outputs.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a Config always serialises to TOML")
    }

    /// Checks every value against its allowed range; returns the first violation.
    pub fn validate(&self) -> Result<(), RangeViolation> {
        let mut c = Checker { first: None };
        let s = &self.sim;
        c.open_closed("sim.dt", s.dt, 0.0, 10.0);
        c.at_least("sim.time_limit_s", s.time_limit_s, s.dt, "sim.dt");
        c.closed("sim.time_limit_s", s.time_limit_s, 0.0, 1e6);
        c.open_closed("sim.arena_half_width", s.arena_half_width, 0.0, 1e3);
        // Start and goal must fit in the square: the diagonal is 2√2·half_width.
        let max_sep = 2.0 * std::f64::consts::SQRT_2 * s.arena_half_width;
        c.closed(
            "sim.min_start_goal_distance",
            s.min_start_goal_distance,
            0.0,
            0.9 * max_sep,
        );
        c.count("sim.human_count", s.human_count, 0, 1000);
        c.open_closed("sim.human_radius_min", s.human_radius_min, 0.0, 10.0);
        c.at_least(
            "sim.human_radius_max",
            s.human_radius_max,
            s.human_radius_min,
            "sim.human_radius_min",
        );
        c.closed("sim.human_radius_max", s.human_radius_max, 0.0, 10.0);
        c.closed("sim.human_v_pref_min", s.human_v_pref_min, 0.0, 100.0);
        c.at_least(
            "sim.human_v_pref_max",
            s.human_v_pref_max,
            s.human_v_pref_min,
            "sim.human_v_pref_min",
        );
        c.closed("sim.human_v_pref_max", s.human_v_pref_max, 0.0, 100.0);
        c.open_closed("sim.circle_radius", s.circle_radius, 0.0, 1e3);
        c.closed("sim.spawn_clearance", s.spawn_clearance, 0.0, 100.0);
        c.closed("sim.spawn_noise_scale", s.spawn_noise_scale, 0.0, 100.0);
        c.closed(
            "sim.goal_change_interval_s",
            s.goal_change_interval_s,
            0.0,
            1e6,
        );
        c.closed(
            "sim.goal_change_probability",
            s.goal_change_probability,
            0.0,
            1.0,
        );
        c.open_closed("sim.robot_radius", s.robot_radius, 0.0, 10.0);
        c.open_closed("sim.robot_v_max", s.robot_v_max, 0.0, 100.0);
        c.orca(
            [
                "sim.human_orca.neighbor_dist",
                "sim.human_orca.max_neighbors",
                "sim.human_orca.time_horizon",
                "sim.human_orca.radius_padding",
            ],
            &s.human_orca,
        );
        c.closed("sensor.fov_deg", self.sensor.fov_deg, 0.0, 360.0);
        c.closed("sensor.range", self.sensor.range, 0.0, 1e3);
        c.open_closed("blink.period_s", self.blink.period_s, 0.0, 1e6);
        c.closed(
            "blink.blind_s",
            self.blink.blind_s,
            0.0,
            self.blink.period_s.max(0.0),
        );
        let o = &self.policy.orca;
        c.orca(
            [
                "policy.orca.orca.neighbor_dist",
                "policy.orca.orca.max_neighbors",
                "policy.orca.orca.time_horizon",
                "policy.orca.orca.radius_padding",
            ],
            &o.orca,
        );
        c.closed(
            "policy.orca.assumed_human_radius",
            o.assumed_human_radius,
            0.0,
            10.0,
        );
        c.closed("policy.orca.memory_s", o.memory_s, 0.0, 1e3);
        c.count("eval.episodes", self.eval.episodes, 1, 10_000_000);
        c.count("eval.seed_count", self.eval.seed_count, 1, 1_000);
        let last_offset = self.eval.seed_count.saturating_sub(1) as u64;
        if self.eval.seed.checked_add(last_offset).is_none() {
            c.fail(
                "eval.seed",
                format!("{}", self.eval.seed),
                format!(
                    "a seed that leaves room for eval.seed_count = {} consecutive seeds",
                    self.eval.seed_count
                ),
            );
        }
        let p = &self.predictor;
        c.count("predictor.parallel_parts", p.parallel_parts, 1, 64);
        c.closed(
            "predictor.const_vel_sigma",
            f64::from(p.const_vel_sigma),
            1e-4,
            10.0,
        );
        c.count("predictor.gst.embed_dim", p.gst.embed_dim, 1, 4096);
        c.count("predictor.gst.heads", p.gst.heads, 1, 64);
        if !p.gst.embed_dim.is_multiple_of(p.gst.heads.max(1)) {
            c.fail(
                "predictor.gst.heads",
                p.gst.heads.to_string(),
                format!("a divisor of predictor.gst.embed_dim ({})", p.gst.embed_dim),
            );
        }
        c.count("predictor.gst.ff_dim", p.gst.ff_dim, 1, 16384);
        c.count("predictor.gst.lstm_dim", p.gst.lstm_dim, 1, 4096);
        c.count("predictor.gst.edge_heads", p.gst.edge_heads, 0, 64);
        c.count("predictor.gst.edge_dim", p.gst.edge_dim, 1, 1024);
        c.open_closed(
            "predictor.gst.tau_start",
            f64::from(p.gst.tau_start),
            0.0,
            100.0,
        );
        c.open_closed(
            "predictor.gst.tau_end",
            f64::from(p.gst.tau_end),
            0.0,
            100.0,
        );
        c.count(
            "predictor.data.train_episodes",
            p.data.train_episodes,
            1,
            10_000_000,
        );
        c.count(
            "predictor.data.val_episodes",
            p.data.val_episodes,
            1,
            10_000_000,
        );
        c.count("predictor.data.stride", p.data.stride, 1, 10_000);
        c.count("predictor.train.epochs", p.train.epochs, 1, 100_000);
        c.count(
            "predictor.train.batch_size",
            p.train.batch_size,
            1,
            1_000_000,
        );
        c.open_closed("predictor.train.lr", p.train.lr, 0.0, 10.0);
        c.open_closed("predictor.train.lr_final", p.train.lr_final, 0.0, 10.0);
        c.closed(
            "predictor.train.nll_beta",
            f64::from(p.train.nll_beta),
            0.0,
            2.0,
        );
        c.count("eval.threads", self.eval.threads, 0, 1024);
        let w = self.policy.net.widths();
        for (key, v) in [
            ("policy.net.human_hidden", w.human_hidden),
            ("policy.net.human_embed", w.human_embed),
            ("policy.net.rh_attn_dim", w.rh_attn_dim),
            ("policy.net.robot_embed", w.robot_embed),
            ("policy.net.gru_dim", w.gru_dim),
            ("policy.net.head_hidden", w.head_hidden),
            ("policy.net.edge_dim", w.edge_dim),
            ("policy.net.belief_gru_dim", w.belief_gru_dim),
        ] {
            c.count(key, v, 1, 8192);
        }
        c.count("policy.net.heads", w.heads, 1, 64);
        c.closed(
            "policy.net.log_std_init",
            self.policy.net.log_std_init,
            -10.0,
            5.0,
        );
        if !w.human_embed.is_multiple_of(w.heads.max(1)) {
            c.fail(
                "policy.net.heads",
                w.heads.to_string(),
                format!("a divisor of policy.net.human_embed ({})", w.human_embed),
            );
        }
        let r = &self.reward;
        c.closed("reward.goal", r.goal, -1e6, 1e6);
        c.closed("reward.collision", r.collision, -1e6, 1e6);
        c.closed("reward.danger_dist", r.danger_dist, 0.0, 100.0);
        c.closed("reward.danger_weight", r.danger_weight, 0.0, 1e6);
        c.open_closed("reward.danger_sigma", r.danger_sigma, 0.0, 100.0);
        c.closed("reward.pred_radius", r.pred_radius, 0.0, 100.0);
        c.closed(
            "reward.pred_exponent_offset",
            f64::from(r.pred_exponent_offset),
            -10.0,
            10.0,
        );
        c.closed("reward.potential", r.potential, -1e6, 1e6);
        c.closed("reward.belief_discount", r.belief_discount, 0.0, 1.0);
        let b = &self.policy.bayes;
        c.closed("policy.bayes.prior_pi", b.prior_pi, 0.0, 1.0);
        c.open_closed("policy.bayes.prior_sigma1", b.prior_sigma1, 0.0, 1e3);
        c.open_closed("policy.bayes.prior_sigma2", b.prior_sigma2, 0.0, 1e3);
        c.open_closed("policy.bayes.prior_sigma", b.prior_sigma, 0.0, 1e3);
        c.closed("policy.bayes.rho_init", b.rho_init, -30.0, 10.0);
        c.closed("policy.bayes.kl_coef", b.kl_coef, 0.0, 1e3);
        c.count("policy.bayes.noise_every", b.noise_every, 1, 1_000_000_000);
        let t = &self.train;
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
            c.count(
                "train.curriculum.humans",
                stage.humans,
                0,
                self.sim.human_count,
            );
            if stage.until_step <= previous_end {
                c.fail(
                    "train.curriculum.until_step",
                    stage.until_step.to_string(),
                    format!("more than the previous stage's until_step ({previous_end})"),
                );
            }
            previous_end = stage.until_step;
        }
        match c.first {
            Some(v) => Err(v),
            None => self.validate_stages(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_err(text: &str) -> String {
        let config = Config::parse(text, "test.toml");
        match config {
            Err(e) => e.to_string(),
            Ok(c) => match c.validate() {
                Err(v) => v.with_origin("test.toml").to_string(),
                Ok(()) => panic!("expected an error for {text:?}"),
            },
        }
    }

    #[test]
    fn empty_file_gives_spec_defaults() {
        let c = Config::parse("", "x").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.sim.max_steps(), 200);
        assert_eq!(c.sim.goal_change_interval_steps(), Some(20));
        assert!((c.sim.circle_radius - 8.485_281_374).abs() < 1e-6);
        c.validate().unwrap();
    }

    #[test]
    fn shipped_default_config_equals_built_in_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/default.toml");
        assert_eq!(Config::load(&path).unwrap(), Config::default());
    }

    /// A config file in a fresh temporary folder (removed when the returned guard drops).
    fn write_temp_config(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    fn set(flag: &str) -> KeyOverride {
        flag.parse().unwrap()
    }

    #[test]
    fn missing_file_is_named_with_its_reason_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bnbrl_no_such_config.toml");
        let err = Config::load(&path).unwrap_err();
        // How main prints it: the error with its cause chain.
        let printed = format!("{:#}", anyhow::Error::from(err));
        assert!(printed.contains("bnbrl_no_such_config.toml"), "{printed}");
        assert_eq!(printed.matches("os error").count(), 1, "{printed}");
    }

    #[test]
    fn set_overrides_replace_file_values_and_fill_omitted_tables() {
        let (_dir, path) = write_temp_config(
            "[sensor]\nfov_deg = 270.0\n[train]\nblink_envs = 10\nenv_fovs_deg = [270.0, 120.0]\n",
        );
        let c = Config::load_with_overrides(
            &path,
            &[
                set("train.blink_envs=0"),
                set("train.env_fovs_deg=[]"),
                set("sensor.fov_deg = 120"),
                set("policy.bayes.eval_weights=mc:4"),
                set("sim.human_count=5"),
            ],
        )
        .unwrap();
        assert_eq!(c.train.blink_envs, 0);
        assert!(c.train.env_fovs_deg.is_empty());
        assert_eq!(c.sensor.fov_deg, 120.0);
        assert_eq!(c.policy.bayes.eval_weights, EvalWeights::MonteCarlo(4));
        assert_eq!(c.sim.human_count, 5);
        // Everything not overridden is the file's (or the default).
        assert_eq!(c.train.lr, Config::default().train.lr);
        assert_eq!(
            Config::load_with_overrides(&path, &[]).unwrap(),
            Config::load(&path).unwrap()
        );
    }

    #[test]
    fn set_overrides_with_unknown_keys_or_wrong_types_name_the_flag() {
        let (_dir, path) = write_temp_config("[train]\nlr = 3e-4\n");
        let err = |flag: &str| {
            Config::load_with_overrides(&path, &[set(flag)])
                .unwrap_err()
                .to_string()
        };
        let unknown = err("train.blnk_envs=0");
        assert!(unknown.contains("--set train.blnk_envs=0"), "{unknown}");
        assert!(unknown.contains("unknown field `blnk_envs`"), "{unknown}");
        let wrong_type = err("train.blink_envs=many");
        assert!(wrong_type.contains("train.blink_envs"), "{wrong_type}");
        let not_a_table = err("train.lr.max=1");
        assert!(
            not_a_table.contains("`train.lr` is a float, not a table"),
            "{not_a_table}"
        );
        for bad in ["train.lr", "=3", "train..lr=1", "train lr=1"] {
            let e = bad.parse::<KeyOverride>().unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn unknown_key_is_named_with_its_table() {
        let msg = parse_err("[sensor]\nfovv = 120\n");
        assert!(msg.contains("test.toml"), "{msg}");
        assert!(msg.contains("sensor.fovv"), "{msg}");
        assert!(msg.contains("unknown field"), "{msg}");
    }

    #[test]
    fn wrong_type_is_named() {
        let msg = parse_err("[sim]\ndt = \"fast\"\n");
        assert!(msg.contains("sim.dt"), "{msg}");
        assert!(msg.contains("line 2"), "{msg}");
    }

    #[test]
    fn negative_human_count_is_rejected_with_the_key() {
        let msg = parse_err("[sim]\nhuman_count = -3\n");
        assert!(msg.contains("sim.human_count"), "{msg}");
        assert!(msg.contains("whole number ≥ 0"), "{msg}");
    }

    #[test]
    fn out_of_range_values_name_key_and_range() {
        let msg = parse_err("[sensor]\nfov_deg = 400.0\n");
        assert!(msg.contains("sensor.fov_deg = 400"), "{msg}");
        assert!(msg.contains("0 ≤ value ≤ 360"), "{msg}");
        let msg = parse_err("[sim]\ndt = 0.0\n");
        assert!(msg.contains("sim.dt = 0"), "{msg}");
        let msg = parse_err("[blink]\nperiod_s = 1.0\nblind_s = 2.0\n");
        assert!(msg.contains("blink.blind_s"), "{msg}");
        let msg = parse_err("[sim]\nhuman_radius_min = 0.5\nhuman_radius_max = 0.4\n");
        assert!(msg.contains("sim.human_radius_max"), "{msg}");
        let msg = parse_err("[predictor]\nparallel_parts = 0\n");
        assert!(msg.contains("predictor.parallel_parts = 0"), "{msg}");
        let msg = parse_err("[train]\nreward_scale = 0.0\n");
        assert!(msg.contains("train.reward_scale = 0"), "{msg}");
        let msg = parse_err("[train]\nenvs = 4\nminibatches = 2\nblink_envs = 5\n");
        assert!(msg.contains("train.blink_envs = 5"), "{msg}");
        assert!(msg.contains("0 ≤ value ≤ 4"), "{msg}");
        let msg = parse_err("[train]\nenv_fovs_deg = [270.0, 400.0]\n");
        assert!(msg.contains("train.env_fovs_deg = 400"), "{msg}");
        let msg = parse_err("[train]\nkeep_best = true\neval_every = 0\n");
        assert!(msg.contains("train.keep_best = true"), "{msg}");
        assert!(msg.contains("train.eval_every = 0"), "{msg}");
        let msg = parse_err("[train]\ngrad_clip = \"layerwise\"\n");
        assert!(msg.contains("train.grad_clip"), "{msg}");
        let msg = parse_err("[eval]\nseed_count = 0\n");
        assert!(msg.contains("eval.seed_count = 0"), "{msg}");
        // TOML integers stop at i64::MAX; a seed range past u64::MAX can only be built in code.
        let mut c = Config::default();
        c.eval.seed = u64::MAX;
        c.eval.seed_count = 2;
        assert_eq!(c.validate().unwrap_err().key, "eval.seed");
    }

    #[test]
    fn fov_bounds_are_inclusive() {
        for fov in [0.0, 360.0] {
            let mut c = Config::default();
            c.sensor.fov_deg = fov;
            c.validate().unwrap();
        }
    }

    #[test]
    fn unknown_policy_kind_lists_the_known_ones() {
        let msg = parse_err("[policy]\nkind = \"teleport\"\n");
        assert!(msg.contains("policy.kind"), "{msg}");
        assert!(msg.contains("orca"), "{msg}");
    }

    #[test]
    fn resolved_config_round_trips_through_toml() {
        let mut c = Config::default();
        c.sensor.fov_deg = 123.0;
        c.eval.scenario = Scenario::Blink;
        let back = Config::parse(&c.to_toml(), "round-trip").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn curriculum_stages_pick_the_crowd_by_global_step_and_round_trip() {
        let text = "[train]\n[[train.curriculum]]\nhumans = 0\nuntil_step = 1000\n\
                    [[train.curriculum]]\nhumans = 5\nuntil_step = 3000\n";
        let c = Config::parse(text, "x").unwrap();
        c.validate().unwrap();
        let t = &c.train;
        assert_eq!(t.crowd_size(0, 20), 0);
        assert_eq!(t.crowd_size(999, 20), 0);
        assert_eq!(t.crowd_size(1000, 20), 5);
        assert_eq!(t.crowd_size(2999, 20), 5);
        assert_eq!(t.crowd_size(3000, 20), 20);
        assert_eq!(Config::default().train.crowd_size(0, 20), 20);
        assert_eq!(Config::parse(&c.to_toml(), "round-trip").unwrap(), c);
    }

    #[test]
    fn bad_curriculum_stages_are_named() {
        let stage =
            |h: usize, u: usize| format!("[[train.curriculum]]\nhumans = {h}\nuntil_step = {u}\n");
        let msg = parse_err(&stage(21, 100));
        assert!(msg.contains("train.curriculum.humans"), "{msg}");
        let msg = parse_err(&(stage(0, 100) + &stage(5, 100)));
        assert!(msg.contains("train.curriculum.until_step"), "{msg}");
        let msg = parse_err("[[train.curriculum]]\nhumans = 3\nuntil = 100\n");
        assert!(msg.contains("until"), "{msg}");
    }
}
