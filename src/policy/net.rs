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

use super::features::{BELIEF_FEATURES, HUMAN_FEATURES, Observations, ROBOT_FEATURES};
use crate::config::{NetWidths, PolicyKind};
use crate::nn::bayes::{BayesLinear, BayesNoise, BayesPrior};
use crate::nn::{Activation, AttentionPool, GruCell, Mlp, MultiHeadAttention, tensor};
use burn::tensor::activation::relu;

/// Action dimension: (vx, vy).
pub const ACTION_DIM: usize = 2;

/// A sequence of observations as tensors.
pub struct SeqInput {
    pub steps: usize,
    pub envs: usize,
    pub humans: usize,
    /// `[T·B, ROBOT_FEATURES]`.
    pub robot: Tensor<2>,
    /// `[T·B, W, HUMAN_FEATURES]`: the first W ≤ H distance-sorted slots.
    pub human: Tensor<3>,
    /// `[T·B, W]`.
    pub mask: Tensor<2>,
    /// `[T·B, H, 2]`.
    pub id_position: Tensor<3>,
    /// Per step `[B, 1]`: 0 where an episode starts at that step (the recurrent state is
    /// reset). Uploaded per step, so the recurrent loop slices nothing.
    pub keep: Vec<Tensor<2>>,
    /// DS-RNN per step `[B·H, 1]`: the episode goes on and the same person was detected at the
    /// previous step too (the spatial edge state carries over).
    pub keep_edge: Vec<Tensor<2>>,
    /// DS-RNN per step `[B, H]`: detected now.
    pub seen: Vec<Tensor<2>>,
    /// Belief-aided kinds: `[T·B, H, BELIEF_FEATURES]` (all slots; the flattened-belief MLP
    /// needs them all) and the belief mask `[T·B, H]`.
    pub belief: Option<(Tensor<3>, Tensor<2>)>,
    /// Largest number of beliefs in any row (≥ 1): attention may drop the slots after it.
    pub belief_width: usize,
}

impl SeqInput {
    /// The one place where observations become network tensors. `steps[t]` holds the B
    /// environments' observations at step t; `keep[t·B + b]` is false where env b starts an
    /// episode at step t.
    ///
    /// The distance-sorted human slots are cut to the largest number of detected humans in
    /// the batch: detected humans fill the first slots, and every slot after them is masked
    /// everywhere, so dropping those slots changes no output (tested) and saves most of the
    /// attention work at limited FoV.
    pub fn from_observations(steps: &[&Observations], keep: &[bool], device: &Device) -> Self {
        Self::build(steps, keep, device, true)
    }

    fn build(steps: &[&Observations], keep: &[bool], device: &Device, cut: bool) -> Self {
        let t = steps.len();
        let (b, h) = (steps[0].envs, steps[0].humans);
        assert_eq!(keep.len(), t * b, "one keep flag per env and step");
        let cat = |f: &dyn Fn(&Observations) -> &Vec<f32>| -> Vec<f32> {
            let mut v = Vec::with_capacity(t * f(steps[0]).len());
            for s in steps {
                v.extend_from_slice(f(s));
            }
            v
        };
        let width = if cut {
            steps
                .iter()
                .flat_map(|o| o.mask.chunks(h))
                .map(|row| row.iter().filter(|&&m| m > 0.5).count())
                .max()
                .unwrap_or(0)
                .max(1)
        } else {
            h
        };
        let mut human = Vec::with_capacity(t * b * width * HUMAN_FEATURES);
        let mut mask = Vec::with_capacity(t * b * width);
        for o in steps {
            for row in 0..b {
                let first = row * h;
                human.extend_from_slice(
                    &o.human[first * HUMAN_FEATURES..(first + width) * HUMAN_FEATURES],
                );
                mask.extend_from_slice(&o.mask[first..first + width]);
            }
        }
        SeqInput {
            steps: t,
            envs: b,
            humans: h,
            robot: tensor(cat(&|o| &o.robot), [t * b, ROBOT_FEATURES], device),
            human: tensor(human, [t * b, width, HUMAN_FEATURES], device),
            mask: tensor(mask, [t * b, width], device),
            id_position: tensor(cat(&|o| &o.id_position), [t * b, h, 2], device),
            keep: (0..t)
                .map(|s| {
                    let k = keep[s * b..(s + 1) * b].iter();
                    tensor(k.map(|&k| f32::from(u8::from(k))).collect(), [b, 1], device)
                })
                .collect(),
            keep_edge: (0..t)
                .map(|s| {
                    let o = steps[s];
                    let v = (0..b * h)
                        .map(|i| {
                            let k = keep[s * b + i / h];
                            if k { o.id_seen_before[i] } else { 0.0 }
                        })
                        .collect();
                    tensor(v, [b * h, 1], device)
                })
                .collect(),
            seen: steps
                .iter()
                .map(|o| tensor(o.id_seen.clone(), [b, h], device))
                .collect(),
            belief: (steps[0].beliefs > 0).then(|| {
                let n = steps[0].beliefs;
                (
                    tensor(cat(&|o| &o.belief), [t * b, n, BELIEF_FEATURES], device),
                    tensor(cat(&|o| &o.belief_mask), [t * b, n], device),
                )
            }),
            belief_width: steps
                .iter()
                .flat_map(|o| o.belief_mask.chunks(o.beliefs.max(1)))
                .map(|row| row.iter().filter(|&&m| m > 0.5).count())
                .max()
                .unwrap_or(0)
                .clamp(1, steps[0].beliefs.max(1)),
        }
    }
}

/// One weight sample ε ~ N(0, 1) for every Bayes-by-Backprop layer of a network, on the host
/// (so a rollout can keep it and the update can upload it to its own device).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WeightNoise {
    /// Per Bayesian layer: weight noise `[in·out]`, bias noise `[out]`.
    layers: Vec<(Vec<f32>, Vec<f32>)>,
}

/// A [`WeightNoise`] uploaded to one device ([`ActorCritic::upload_noise`]).
#[derive(Debug, Clone)]
pub struct DeviceNoise {
    layers: Vec<BayesNoise>,
}

/// The belief branch of the belief-aided kinds: belief slots → v_RB.
#[derive(Module, Debug)]
pub struct BeliefBranch {
    /// The two Bayes-by-Backprop layers (`bnbrl_plus`, `bnbrl`); empty for `bndnn`.
    bayes: Vec<BayesLinear>,
    /// `bndnn`'s deterministic two-layer embedding.
    plain: Option<Mlp>,
    /// BB self-attention and RB attention (`bnbrl_plus`, `bndnn`); none for `bnbrl`.
    bb_attention: Option<MultiHeadAttention>,
    rb_attention: Option<AttentionPool>,
}

impl BeliefBranch {
    fn new(kind: PolicyKind, w: &NetWidths, slots: usize, rho_init: f64, device: &Device) -> Self {
        let (hid, emb) = (w.human_hidden, w.human_embed);
        let flat = kind == PolicyKind::Bnbrl;
        let input = if flat {
            slots * BELIEF_FEATURES
        } else {
            BELIEF_FEATURES
        };
        let bayes = if kind.is_bayesian() {
            vec![
                BayesLinear::new(input, hid, rho_init, device),
                BayesLinear::new(hid, emb, rho_init, device),
            ]
        } else {
            Vec::new()
        };
        BeliefBranch {
            bayes,
            plain: (!kind.is_bayesian())
                .then(|| Mlp::new(&[input, hid, emb], Activation::Relu, true, device)),
            bb_attention: (!flat)
                .then(|| MultiHeadAttention::new(emb, emb, emb, emb, w.heads, device)),
            rb_attention: (!flat)
                .then(|| AttentionPool::new(w.robot_embed, emb, w.rh_attn_dim, device)),
        }
    }

    /// The two-layer embedding (ReLU after each) of `x [N, in]`.
    fn embed(&self, x: Tensor<2>, noise: Option<&[BayesNoise]>) -> Tensor<2> {
        match &self.plain {
            Some(mlp) => mlp.forward(x),
            None => {
                let n = |i: usize| noise.map(|n| &n[i]);
                let h = relu(self.bayes[0].forward(x, n(0)));
                relu(self.bayes[1].forward(h, n(1)))
            }
        }
    }

    /// v_RB `[T·B, emb]` from the belief slots, with the robot embedding as the RB query.
    fn forward(
        &self,
        input: &SeqInput,
        robot: Tensor<2>,
        noise: Option<&[BayesNoise]>,
    ) -> Tensor<2> {
        let (belief, mask) = input
            .belief
            .clone()
            .expect("a belief-aided network needs belief observations");
        let [rows, slots, f] = belief.dims();
        match (&self.bb_attention, &self.rb_attention) {
            (Some(bb), Some(rb)) => {
                // Slots after the widest row are masked everywhere: dropping them is exact.
                let n = input.belief_width;
                let belief = belief.narrow(1, 0, n);
                let mask = mask.narrow(1, 0, n);
                let e = self.embed(belief.reshape([rows * n, f]), noise);
                let e = e.clone().reshape([rows, n, e.dims()[1]]);
                let mixed = bb.forward(e.clone(), e, mask.clone());
                rb.forward(robot, mixed.clone(), mixed, mask).0
            }
            _ => self.embed(belief.reshape([rows, slots * f]), noise),
        }
    }

    fn draw_noise(&self, rng: &mut impl Rng) -> Vec<(Vec<f32>, Vec<f32>)> {
        self.bayes.iter().map(|l| l.sample_noise(rng)).collect()
    }

    fn upload(&self, noise: &WeightNoise, device: &Device) -> Vec<BayesNoise> {
        self.bayes
            .iter()
            .zip(&noise.layers)
            .map(|(l, (w, b))| l.noise_from(w.clone(), b.clone(), device))
            .collect()
    }
}

/// Network outputs for a sequence.
pub struct SeqOutput {
    /// `[T·B, 2]` action means (m/s before the simulator's rescaling).
    pub mean: Tensor<2>,
    /// `[T·B]` state values.
    pub value: Tensor<1>,
    /// `[B, S]` recurrent state after the last step.
    pub state: Tensor<2>,
}

#[derive(Module, Debug)]
pub struct HhAttnNet {
    robot_embed: Mlp,
    human_embed: Mlp,
    hh_attention: MultiHeadAttention,
    rh_attention: AttentionPool,
    /// The belief-aided kinds' branch (v_RB joins the GRU input).
    belief: Option<BeliefBranch>,
    gru: GruCell,
}

#[derive(Module, Debug)]
pub struct DsrnnNet {
    robot_embed: Mlp,
    temporal_embed: Mlp,
    temporal_gru: GruCell,
    spatial_embed: Mlp,
    spatial_gru: GruCell,
    edge_attention: AttentionPool,
    node_gru: GruCell,
    humans: usize,
}

#[derive(Module, Debug)]
pub struct ActorCritic {
    hh_attn: Option<HhAttnNet>,
    dsrnn: Option<DsrnnNet>,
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
        Self::from_config(config, device)
            .try_load_file(path)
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
        let (hh_attn, dsrnn, core_dim, state_dim) = match kind {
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
                (Some(net), None, gru_dim, gru_dim)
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
                (None, Some(net), w.gru_dim, humans * e + e + w.gru_dim)
            }
            PolicyKind::Orca => panic!("ORCA has no network"),
        };
        let hid = w.head_hidden;
        ActorCritic {
            hh_attn,
            dsrnn,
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
        self.hh_attn.as_ref().and_then(|n| n.belief.as_ref())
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
        let (core, state) = match (&self.hh_attn, &self.dsrnn) {
            (Some(net), _) => net.forward(input, state, noise.map(|n| n.layers.as_slice())),
            (_, Some(net)) => net.forward(input, state),
            _ => unreachable!("an actor-critic has one architecture"),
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
/// flags `keep[t]` `[B, 1]`; returns all states `[T·B, d]` and the last one.
fn unroll(
    gru: &GruCell,
    x: Tensor<2>,
    mut h: Tensor<2>,
    keep: &[Tensor<2>],
    b: usize,
) -> (Tensor<2>, Tensor<2>) {
    let gi = gru.project_input(x);
    let mut outs = Vec::with_capacity(keep.len());
    for (s, k) in keep.iter().enumerate() {
        h = gru.step_projected(gi.clone().narrow(0, s * b, b), h * k.clone());
        outs.push(h.clone());
    }
    (Tensor::cat(outs, 0), h)
}

impl HhAttnNet {
    fn forward(
        &self,
        input: &SeqInput,
        state: Tensor<2>,
        noise: Option<&[BayesNoise]>,
    ) -> (Tensor<2>, Tensor<2>) {
        let b = input.envs;
        let robot = self.robot_embed.forward(input.robot.clone()); // [TB, R]
        let humans = self.human_embed.forward(input.human.clone()); // [TB, H, E]
        let mixed = self
            .hh_attention
            .forward(humans.clone(), humans, input.mask.clone());
        let (v_rh, _) =
            self.rh_attention
                .forward(robot.clone(), mixed.clone(), mixed, input.mask.clone());
        let x = match &self.belief {
            Some(branch) => {
                let v_rb = branch.forward(input, robot.clone(), noise);
                Tensor::cat(vec![v_rh, robot, v_rb], 1)
            }
            None => Tensor::cat(vec![v_rh, robot], 1),
        };
        unroll(&self.gru, x, state, &input.keep, b)
    }
}

impl DsrnnNet {
    fn forward(&self, input: &SeqInput, state: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (t, b, h) = (input.steps, input.envs, self.humans);
        let e = self.spatial_gru.dim();
        let g = self.node_gru.dim();
        let robot = self.robot_embed.forward(input.robot.clone()); // [TB, R]
        let temporal_in = self
            .temporal_embed
            .forward(input.robot.clone().narrow(1, 2, 2)); // robot velocity
        let spatial_in = self.spatial_embed.forward(input.id_position.clone()); // [TB, H, e]
        let mut spatial = state.clone().narrow(1, 0, h * e).reshape([b * h, e]);
        let mut temporal = state.clone().narrow(1, h * e, e);
        let mut node = state.narrow(1, h * e + e, g);
        // Input projections of every step at once; the loop only does the recurrences.
        let robot_rows = robot;
        let spatial_gi = self
            .spatial_gru
            .project_input(spatial_in.reshape([t * b * h, e]));
        let temporal_gi = self.temporal_gru.project_input(temporal_in);
        let mut outs = Vec::with_capacity(t);
        for s in 0..t {
            let keep = &input.keep[s];
            spatial = self.spatial_gru.step_projected(
                spatial_gi.clone().narrow(0, s * b * h, b * h),
                spatial * input.keep_edge[s].clone(),
            );
            temporal = self.temporal_gru.step_projected(
                temporal_gi.clone().narrow(0, s * b, b),
                temporal * keep.clone(),
            );
            let sp = spatial.clone().reshape([b, h, e]);
            let (attended, _) = self.edge_attention.forward(
                temporal.clone(),
                sp.clone(),
                sp,
                input.seen[s].clone(),
            );
            let x = Tensor::cat(
                vec![
                    robot_rows.clone().narrow(0, s * b, b),
                    attended,
                    temporal.clone(),
                ],
                1,
            );
            node = self.node_gru.forward(x, node * keep.clone());
            outs.push(node.clone());
        }
        let last = Tensor::cat(vec![spatial.reshape([b, h * e]), temporal, node], 1);
        (Tensor::cat(outs, 0), last)
    }
}

/// Number of trainable parameters.
pub fn parameter_count(model: &ActorCritic) -> usize {
    model.num_params()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::NetConfig;

    fn obs(envs: usize, humans: usize, salt: f32) -> Observations {
        let mut o = Observations::new(envs, humans, true);
        for (i, v) in o.robot.iter_mut().enumerate() {
            *v = (i as f32 * 0.3 + salt).sin();
        }
        for (i, v) in o.human.iter_mut().enumerate() {
            *v = (i as f32 * 0.11 + salt).cos() * 3.0;
        }
        for (i, v) in o.id_position.iter_mut().enumerate() {
            *v = (i as f32 * 0.17 + salt).sin() * 2.0;
        }
        for (i, v) in o.belief.iter_mut().enumerate() {
            *v = (i as f32 * 0.23 + salt).sin() * 2.0;
        }
        o.mask.fill(1.0);
        o.id_seen.fill(1.0);
        o.id_seen_before.fill(1.0);
        o.belief_mask.fill(1.0);
        o
    }

    const ALL_KINDS: [PolicyKind; 5] = [
        PolicyKind::GstHhAttn,
        PolicyKind::Dsrnn,
        PolicyKind::Bndnn,
        PolicyKind::Bnbrl,
        PolicyKind::BnbrlPlus,
    ];

    fn run(model: &ActorCritic, steps: &[Observations], device: &Device) -> Vec<f32> {
        run_with(model, steps, None, device)
    }

    fn run_with(
        model: &ActorCritic,
        steps: &[Observations],
        noise: Option<&WeightNoise>,
        device: &Device,
    ) -> Vec<f32> {
        let refs: Vec<&Observations> = steps.iter().collect();
        let b = steps[0].envs;
        let input = SeqInput::from_observations(&refs, &vec![true; steps.len() * b], device);
        let noise = noise.map(|n| model.upload_noise(n, device));
        let state = Tensor::zeros([b, model.state_dim()], device);
        let out = model.forward(&input, state, noise.as_ref());
        let mut v = out.mean.into_data().try_to_vec::<f32>().unwrap();
        v.extend(out.value.into_data().try_to_vec::<f32>().unwrap());
        v
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn a_masked_human_changes_nothing() {
        let device = Device::flex();
        device.seed(3);
        let w = NetConfig::default().widths();
        for kind in [PolicyKind::GstHhAttn, PolicyKind::Dsrnn] {
            let model = ActorCritic::new(kind, &w, 0.0, -5.0, 4, &device);
            let mut a = obs(2, 4, 0.0);
            a.mask[3] = 0.0;
            a.id_seen[3] = 0.0;
            let mut b = a.clone();
            for v in &mut b.human[3 * HUMAN_FEATURES..4 * HUMAN_FEATURES] {
                *v += 7.0;
            }
            b.id_position[6] += 4.0;
            let (ra, rb) = (
                run(&model, &[a.clone()], &device),
                run(&model, &[b], &device),
            );
            assert!(close(&ra, &rb), "{kind:?}: masked slot leaked");
            // …while a detected human does matter.
            let mut c = a.clone();
            for v in &mut c.human[..HUMAN_FEATURES] {
                *v += 1.0;
            }
            c.id_position[0] += 1.0;
            assert!(!close(&ra, &run(&model, &[c], &device)), "{kind:?}");
        }
    }

    #[test]
    fn squashed_means_stay_inside_the_speed_disc_and_keep_their_direction() {
        let device = Device::flex();
        let m = tensor(vec![3.0, 4.0, 0.03, -0.04, 0.0, 0.0], [3, 2], &device);
        let out = squash_radially(m, 1.0)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let t5 = 5.0f32.tanh();
        assert!(close(&out[..2], &[0.6 * t5, 0.8 * t5]), "{out:?}");
        // ‖m‖ = 0.05: tanh(0.05) / 0.05 = 0.99917.
        assert!(
            close(&out[2..4], &[0.03 * 0.99917, -0.04 * 0.99917]),
            "{out:?}"
        );
        assert_eq!(&out[4..], &[0.0, 0.0]);
        let big = tensor(vec![40.0, -30.0], [1, 2], &device);
        let out = squash_radially(big, 2.0)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!((out[0].hypot(out[1]) - 2.0).abs() < 1e-5 && out[0] > 0.0 && out[1] < 0.0);
    }

    #[test]
    fn a_mean_bound_squashes_the_network_means_and_leaves_values_alone() {
        let device = Device::flex();
        device.seed(9);
        let w = NetConfig::default().widths();
        let free = ActorCritic::new(PolicyKind::GstHhAttn, &w, 0.0, -5.0, 3, &device);
        let bounded = free.clone().with_mean_bound(0.05);
        let steps = [obs(2, 3, 0.5)];
        let (a, b) = (run(&free, &steps, &device), run(&bounded, &steps, &device));
        let expected = squash_radially(tensor(a[..4].to_vec(), [2, 2], &device), 0.05)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(close(&b[..4], &expected), "{b:?} vs {expected:?}");
        assert!(b[..4].chunks(2).all(|m| m[0].hypot(m[1]) < 0.05));
        assert!(close(&a[4..], &b[4..]), "values changed");
    }

    #[test]
    fn a_sequence_equals_its_steps_run_one_by_one_with_resets() {
        let device = Device::flex();
        device.seed(5);
        let w = NetConfig::default().widths();
        for kind in ALL_KINDS {
            let model = ActorCritic::new(kind, &w, 0.0, -5.0, 3, &device);
            let steps = [obs(2, 3, 0.0), obs(2, 3, 1.0), obs(2, 3, 2.0)];
            // Env 1 starts a new episode at step 2.
            let keep = [true, true, true, true, true, false];
            let refs: Vec<&Observations> = steps.iter().collect();
            let whole = model.forward(
                &SeqInput::from_observations(&refs, &keep, &device),
                Tensor::zeros([2, model.state_dim()], &device),
                None,
            );
            let whole_mean = whole.mean.into_data().try_to_vec::<f32>().unwrap();
            let mut state = Tensor::zeros([2, model.state_dim()], &device);
            for (t, s) in steps.iter().enumerate() {
                let out = model.forward(
                    &SeqInput::from_observations(&[s], &keep[t * 2..t * 2 + 2], &device),
                    state,
                    None,
                );
                let m = out.mean.into_data().try_to_vec::<f32>().unwrap();
                assert!(
                    close(&m, &whole_mean[t * 4..t * 4 + 4]),
                    "{kind:?} step {t}"
                );
                state = out.state;
            }
            // The reset env's last step equals a fresh start on that observation.
            let fresh = model.forward(
                &SeqInput::from_observations(&[&steps[2]], &[true, true], &device),
                Tensor::zeros([2, model.state_dim()], &device),
                None,
            );
            let f = fresh.mean.into_data().try_to_vec::<f32>().unwrap();
            assert!(close(&f[2..4], &whole_mean[10..12]), "{kind:?} reset");
        }
    }

    #[test]
    fn cutting_the_always_masked_slots_changes_no_output() {
        let device = Device::flex();
        device.seed(9);
        let w = NetConfig::default().widths();
        let model = ActorCritic::new(PolicyKind::GstHhAttn, &w, 0.0, -5.0, 5, &device);
        let mut steps = [obs(3, 5, 0.0), obs(3, 5, 1.0)];
        // At most 3 detected humans anywhere: slots 3 and 4 are masked in every row.
        for o in &mut steps {
            for row in 0..3 {
                for slot in 0..5 {
                    let detected = slot < 3 - row % 2;
                    o.mask[row * 5 + slot] = if detected { 1.0 } else { 0.0 };
                }
            }
        }
        let refs: Vec<&Observations> = steps.iter().collect();
        let keep = [true; 6];
        let cut = SeqInput::from_observations(&refs, &keep, &device);
        assert_eq!(cut.human.dims(), [6, 3, HUMAN_FEATURES]);
        let full = SeqInput::build(&refs, &keep, &device, false);
        let zeros = || Tensor::zeros([3, model.state_dim()], &device);
        let a = model
            .forward(&cut, zeros(), None)
            .mean
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let b = model
            .forward(&full, zeros(), None)
            .mean
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(close(&a, &b), "{a:?} vs {b:?}");
    }

    #[test]
    fn paper_preset_has_the_reference_scale() {
        let device = Device::flex();
        let cfg = NetConfig {
            preset: crate::config::NetPreset::Paper,
            ..NetConfig::default()
        };
        let n = parameter_count(&ActorCritic::new(
            PolicyKind::GstHhAttn,
            &cfg.widths(),
            0.0,
            -5.0,
            20,
            &device,
        ));
        assert!((1_500_000..3_500_000).contains(&n), "{n}");
    }

    #[test]
    fn a_masked_belief_changes_nothing_in_the_attention_kinds() {
        let device = Device::flex();
        device.seed(4);
        let w = NetConfig::default().widths();
        for kind in [PolicyKind::Bndnn, PolicyKind::BnbrlPlus] {
            let model = ActorCritic::new(kind, &w, 0.0, -3.0, 4, &device);
            let noise = model.draw_weight_noise(&mut crate::sim::seeds::rng_from(1, 1));
            // The last belief slot is empty in both rows (so it is also cut away).
            let mut a = obs(2, 4, 0.0);
            a.belief_mask[3] = 0.0;
            a.belief_mask[7] = 0.0;
            let mut b = a.clone();
            for v in &mut b.belief[3 * BELIEF_FEATURES..4 * BELIEF_FEATURES] {
                *v += 5.0;
            }
            let ra = run_with(&model, &[a.clone()], noise.as_ref(), &device);
            let rb = run_with(&model, &[b], noise.as_ref(), &device);
            assert!(close(&ra, &rb), "{kind:?}: masked belief leaked");
            let mut c = a.clone();
            for v in &mut c.belief[..BELIEF_FEATURES] {
                *v += 1.0;
            }
            assert!(
                !close(&ra, &run_with(&model, &[c], noise.as_ref(), &device)),
                "{kind:?}: a present belief must matter"
            );
        }
    }

    #[test]
    fn bayesian_kinds_act_on_their_mean_weights_without_noise_and_differ_under_a_sample() {
        let device = Device::flex();
        device.seed(6);
        let w = NetConfig::default().widths();
        for kind in [PolicyKind::Bnbrl, PolicyKind::BnbrlPlus] {
            let model = ActorCritic::new(kind, &w, 0.0, -1.0, 3, &device);
            assert!(model.is_bayesian());
            let o = [obs(2, 3, 0.5)];
            let sample = model
                .draw_weight_noise(&mut crate::sim::seeds::rng_from(2, 0))
                .unwrap();
            let zero = WeightNoise {
                layers: sample
                    .layers
                    .iter()
                    .map(|(w, b)| (vec![0.0; w.len()], vec![0.0; b.len()]))
                    .collect(),
            };
            let mean = run(&model, &o, &device);
            assert!(close(&mean, &run_with(&model, &o, Some(&zero), &device)));
            let sampled = run_with(&model, &o, Some(&sample), &device);
            assert!(!close(&mean, &sampled), "{kind:?}");
            assert_eq!(sampled, run_with(&model, &o, Some(&sample), &device));
        }
        let bndnn = ActorCritic::new(PolicyKind::Bndnn, &w, 0.0, -1.0, 3, &device);
        assert!(!bndnn.is_bayesian());
        assert!(
            bndnn
                .draw_weight_noise(&mut crate::sim::seeds::rng_from(2, 0))
                .is_none()
        );
    }
}
