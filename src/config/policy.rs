//! `[policy]`: which policy drives the robot, its network widths, its Bayesian layers and the
//! ORCA robot baseline's settings.

use serde::{Deserialize, Serialize};

use super::errors::Checker;
use super::sim::OrcaConfig;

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
    /// signal to slow down (docs/choices.md).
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
    /// (s), then forgotten. Default 2 s, the best of 0, 1 and 2 s on validation seeds
    /// (docs/choices.md).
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

impl PolicyConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        let o = &self.orca;
        o.orca.check(
            c,
            [
                "policy.orca.orca.neighbor_dist",
                "policy.orca.orca.max_neighbors",
                "policy.orca.orca.time_horizon",
                "policy.orca.orca.radius_padding",
            ],
        );
        c.closed(
            "policy.orca.assumed_human_radius",
            o.assumed_human_radius,
            0.0,
            10.0,
        );
        c.closed("policy.orca.memory_s", o.memory_s, 0.0, 1e3);
        let w = self.net.widths();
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
        c.closed("policy.net.log_std_init", self.net.log_std_init, -10.0, 5.0);
        if !w.human_embed.is_multiple_of(w.heads.max(1)) {
            c.fail(
                "policy.net.heads",
                w.heads.to_string(),
                format!("a divisor of policy.net.human_embed ({})", w.human_embed),
            );
        }
        let b = &self.bayes;
        c.closed("policy.bayes.prior_pi", b.prior_pi, 0.0, 1.0);
        c.open_closed("policy.bayes.prior_sigma1", b.prior_sigma1, 0.0, 1e3);
        c.open_closed("policy.bayes.prior_sigma2", b.prior_sigma2, 0.0, 1e3);
        c.open_closed("policy.bayes.prior_sigma", b.prior_sigma, 0.0, 1e3);
        c.closed("policy.bayes.rho_init", b.rho_init, -30.0, 10.0);
        c.closed("policy.bayes.kl_coef", b.kl_coef, 0.0, 1e3);
        c.count("policy.bayes.noise_every", b.noise_every, 1, 1_000_000_000);
    }
}
