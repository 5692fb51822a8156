//! The recurrent actor-critic networks of the learned policies (SPEC §6), in burn.
//!
//! - `gst_hh_attn` (CrowdNav++): robot embedding; human embedding of [U_t, Û] per sorted
//!   slot; human–human multi-head self-attention masked by detection; robot–human attention
//!   pooling; GRU over [v_RH, robot embedding]; actor and critic MLPs on the GRU state.
//! - `dsrnn` (DS-RNN): per-human spatial edge GRU on the relative position of each human id,
//!   temporal edge GRU on the robot's velocity, edge attention (temporal state queries spatial
//!   states), node GRU over [robot embedding, attended spatial state, temporal state].
//!
//! - `bnbrl_plus` / `bndnn` / `bnbrl` (the seed's method and its ablations): `gst_hh_attn` plus
//!   a belief branch whose output v_RB joins the GRU input, h_t = GRU(h_{t−1}, [v_RH, w_t, v_RB]).
//!   `bnbrl_plus` embeds each belief with two Bayes-by-Backprop layers, mixes them with
//!   belief–belief self-attention masked by the belief mask, and pools them with robot–belief
//!   attention; `bndnn` does the same with ordinary layers; `bnbrl` feeds the flattened belief
//!   slots through a two-layer Bayesian MLP instead (no BB/RB attention).
//!
//! Bayesian layers act under a weight sample ε ([`WeightNoise`]) chosen by the caller: the
//! rollout stores the sample it acted with and the PPO update evaluates under the same one.
//! A sample is uploaded once per device ([`DeviceNoise`]) and reused by every forward and
//! complexity cost under it.
//!
//! All map a *sequence* of observations `[T·B]` (row t·B + b) and the recurrent state of the B
//! environments at its start to action means, values and the final state, so that a rollout
//! step (T = 1) and a PPO minibatch of whole 30-step sequences run the same code. Everything
//! that is not recurrent runs once on all T·B rows; only the GRUs loop over time.
//!
//! Tensor conversion happens in one place: [`SeqInput::from_observations`].

use burn::module::{Module, Param};
use burn::prelude::*;

use rand::Rng;

use super::features::{HUMAN_FEATURES, ROBOT_FEATURES};
use crate::config::{NetWidths, PolicyKind};
use crate::nn::bayes::BayesPrior;
use crate::nn::{Activation, AttentionPool, GruCell, Mlp, MultiHeadAttention};

mod belief;
mod dsrnn;
mod hh_attn;
mod input;
mod legacy;

pub use belief::{BeliefBranch, DeviceNoise, WeightNoise};
pub use dsrnn::DsrnnNet;
pub use hh_attn::HhAttnNet;
pub use input::SeqInput;

/// Action dimension: (vx, vy).
pub const ACTION_DIM: usize = 2;

/// Network outputs for a sequence.
pub struct SeqOutput {
    /// `[T·B, 2]` action means (m/s before the simulator's rescaling).
    pub mean: Tensor<2>,
    /// `[T·B]` state values.
    pub value: Tensor<1>,
    /// `[B, S]` recurrent state after the last step.
    pub state: Tensor<2>,
}

/// The architecture between the inputs and the actor and critic heads. Its variant names
/// are part of the weight files' tensor paths (`core.HhAttn.gru.…`), so renaming one
/// needs a step in [`legacy`].
// One per network: the size difference between the variants costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Core {
    /// `gst_hh_attn`, and with its belief branch `bnbrl_plus`, `bndnn` and `bnbrl`.
    HhAttn(HhAttnNet),
    /// `dsrnn`.
    Dsrnn(DsrnnNet),
}

#[derive(Module, Debug)]
pub struct ActorCritic {
    core: Core,
    actor: Mlp,
    critic: Mlp,
    /// State-independent log standard deviation of each action component, init 0.
    pub log_std: Param<Tensor<1>>,
    state_dim: usize,
    /// Radius (m/s) of the disc the action mean is squashed into; 0 leaves it unbounded
    /// (`policy.net.squash_mean`).
    mean_bound: f64,
}

/// Construction and loading from a run's configuration.
impl ActorCritic {
    /// A freshly initialised network for the config's policy (weights from `train.seed`).
    pub fn from_config(config: &crate::config::Config, device: &Device) -> ActorCritic {
        crate::nn::seeded_init(
            ActorCritic::new(
                config.policy.kind,
                &config.policy.net.widths(),
                config.policy.net.log_std_init,
                config.policy.bayes.rho_init,
                config.sim.human_count,
                device,
            )
            .with_mean_bound(if config.policy.net.squash_mean {
                config.sim.robot_v_max
            } else {
                0.0
            }),
            config.train.seed,
        )
    }

    /// Loads weights for `config`'s network, with errors naming the file and what was
    /// expected.
    pub fn load(
        config: &crate::config::Config,
        path: &std::path::Path,
        device: &Device,
    ) -> anyhow::Result<ActorCritic> {
        anyhow::ensure!(
            path.exists(),
            "policy weights not found at {} (expected a burnpack file written by `bnbrl train`)",
            path.display()
        );
        let w = config.policy.net.widths();
        legacy::read_record(path)
            .and_then(|record| Self::from_config(config, device).try_load_record(record))
            .map_err(|e| {
                anyhow::anyhow!(
                    "policy weights at {} do not fit a `{}` network with {} human slots and \
                     widths {:?}: {e}",
                    path.display(),
                    config.policy.kind.name(),
                    config.sim.human_count,
                    w
                )
            })
    }
}

impl ActorCritic {
    /// A freshly initialised network for `kind` with `humans` slots (weights from the
    /// device's generator; re-seed with [`crate::nn::seeded_init`]). `rho_init`: initial ρ of
    /// the Bayesian layers.
    pub fn new(
        kind: PolicyKind,
        w: &NetWidths,
        log_std_init: f64,
        rho_init: f64,
        human_count: usize,
        device: &Device,
    ) -> Self {
        let humans = super::features::slots(human_count);
        let (core, core_dim, state_dim) = match kind {
            PolicyKind::GstHhAttn
            | PolicyKind::Bndnn
            | PolicyKind::Bnbrl
            | PolicyKind::BnbrlPlus => {
                let belief = kind
                    .uses_beliefs()
                    .then(|| BeliefBranch::new(kind, w, humans, rho_init, device));
                let (gru_in, gru_dim) = if belief.is_some() {
                    (2 * w.human_embed + w.robot_embed, w.belief_gru_dim)
                } else {
                    (w.human_embed + w.robot_embed, w.gru_dim)
                };
                let net = HhAttnNet {
                    robot_embed: Mlp::new(
                        &[ROBOT_FEATURES, w.robot_embed],
                        Activation::Relu,
                        true,
                        device,
                    ),
                    human_embed: Mlp::new(
                        &[HUMAN_FEATURES, w.human_hidden, w.human_embed],
                        Activation::Relu,
                        true,
                        device,
                    ),
                    hh_attention: MultiHeadAttention::new(
                        w.human_embed,
                        w.human_embed,
                        w.human_embed,
                        w.human_embed,
                        w.heads,
                        device,
                    ),
                    rh_attention: AttentionPool::new(
                        w.robot_embed,
                        w.human_embed,
                        w.rh_attn_dim,
                        device,
                    ),
                    belief,
                    gru: GruCell::new(gru_in, gru_dim, device),
                };
                (Core::HhAttn(net), gru_dim, gru_dim)
            }
            PolicyKind::Dsrnn => {
                let e = w.edge_dim;
                let net = DsrnnNet {
                    robot_embed: Mlp::new(
                        &[ROBOT_FEATURES, w.robot_embed],
                        Activation::Relu,
                        true,
                        device,
                    ),
                    temporal_embed: Mlp::new(&[2, e], Activation::Relu, true, device),
                    temporal_gru: GruCell::new(e, e, device),
                    spatial_embed: Mlp::new(&[2, e], Activation::Relu, true, device),
                    spatial_gru: GruCell::new(e, e, device),
                    edge_attention: AttentionPool::new(e, e, w.rh_attn_dim, device),
                    node_gru: GruCell::new(w.robot_embed + 2 * e, w.gru_dim, device),
                    humans,
                };
                (Core::Dsrnn(net), w.gru_dim, humans * e + e + w.gru_dim)
            }
            PolicyKind::Orca => panic!("ORCA has no network"),
        };
        let hid = w.head_hidden;
        ActorCritic {
            core,
            actor: Mlp::new(
                &[core_dim, hid, hid, ACTION_DIM],
                Activation::Tanh,
                false,
                device,
            ),
            critic: Mlp::new(&[core_dim, hid, hid, 1], Activation::Tanh, false, device),
            log_std: Param::from_tensor(Tensor::zeros([ACTION_DIM], device) + log_std_init),
            state_dim,
            mean_bound: 0.0,
        }
    }

    /// Squashes the action mean radially into the disc of radius `v_max` (m/s):
    /// μ = v_max · tanh(‖m‖ / v_max) · m / ‖m‖ (see `policy.net.squash_mean`).
    pub fn with_mean_bound(mut self, v_max: f64) -> Self {
        self.mean_bound = v_max;
        self
    }

    /// Width of one environment's recurrent state.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    fn belief_branch(&self) -> Option<&BeliefBranch> {
        match &self.core {
            Core::HhAttn(net) => net.belief.as_ref(),
            Core::Dsrnn(_) => None,
        }
    }

    /// Whether the network has Bayes-by-Backprop layers (acts under a [`WeightNoise`]).
    pub fn is_bayesian(&self) -> bool {
        self.belief_branch().is_some_and(|b| !b.bayes.is_empty())
    }

    /// A weight sample for the Bayesian layers from `rng` (none for deterministic networks).
    pub fn draw_weight_noise(&self, rng: &mut impl Rng) -> Option<WeightNoise> {
        let branch = self.belief_branch().filter(|b| !b.bayes.is_empty())?;
        Some(WeightNoise {
            layers: branch.draw_noise(rng),
        })
    }

    /// `noise` on `device`, for [`ActorCritic::forward`] and [`ActorCritic::complexity_cost`]
    /// (it depends only on the layer shapes, so it stays valid when the weights change).
    pub fn upload_noise(&self, noise: &WeightNoise, device: &Device) -> DeviceNoise {
        DeviceNoise {
            layers: self
                .belief_branch()
                .map_or_else(Vec::new, |b| b.upload(noise, device)),
        }
    }

    /// Σ over the Bayesian layers of log q(w | θ) − log p(w) for the sample `noise` (a scalar
    /// tensor; zero for deterministic networks).
    pub fn complexity_cost(
        &self,
        noise: &DeviceNoise,
        prior: BayesPrior,
        device: &Device,
    ) -> Tensor<1> {
        let mut cost = Tensor::zeros([1], device);
        if let Some(branch) = self.belief_branch() {
            for (layer, n) in branch.bayes.iter().zip(&noise.layers) {
                cost = cost + layer.complexity_cost(n, prior);
            }
        }
        cost
    }

    /// Action means, values and the final recurrent state of a sequence. Bayesian layers use
    /// the weight sample `noise`, or their mean weights without one.
    pub fn forward(
        &self,
        input: &SeqInput,
        state: Tensor<2>,
        noise: Option<&DeviceNoise>,
    ) -> SeqOutput {
        let (core, state) = match &self.core {
            Core::HhAttn(net) => net.forward(input, state, noise.map(|n| n.layers.as_slice())),
            Core::Dsrnn(net) => net.forward(input, state),
        };
        let rows = core.dims()[0];
        let mut mean = self.actor.forward(core.clone());
        if self.mean_bound > 0.0 {
            mean = squash_radially(mean, self.mean_bound);
        }
        SeqOutput {
            mean,
            value: self.critic.forward(core).reshape([rows]),
            state,
        }
    }
}

/// Rows `m` of `[N, 2]` mapped to v · tanh(‖m‖ / v) · m / ‖m‖: inside the disc of radius
/// `v`, direction kept, ≈ m where ‖m‖ ≪ v.
pub fn squash_radially(m: Tensor<2>, v: f64) -> Tensor<2> {
    // ‖m‖ with a floor so that a zero row stays finite (and zero).
    let norm = (m.clone().powi_scalar(2).sum_dim(1) + 1e-12).sqrt();
    let scale = (norm.clone() / v).tanh() * v / norm;
    m * scale
}

/// Runs a GRU over T steps of inputs `[T·B, in]` from state `[B, d]` with per-step reset
/// flags `continuing[t]` `[B, 1]`; returns all states `[T·B, d]` and the last one.
fn unroll(
    gru: &GruCell,
    x: Tensor<2>,
    mut h: Tensor<2>,
    continuing: &[Tensor<2>],
    b: usize,
) -> (Tensor<2>, Tensor<2>) {
    let gi = gru.project_input(x);
    let mut outs = Vec::with_capacity(continuing.len());
    for (s, k) in continuing.iter().enumerate() {
        h = gru.step_projected(gi.clone().narrow(0, s * b, b), h * k.clone());
        outs.push(h.clone());
    }
    (Tensor::cat(outs, 0), h)
}

/// Number of trainable parameters.
pub fn parameter_count(model: &ActorCritic) -> usize {
    model.num_params()
}

#[cfg(test)]
mod tests;
