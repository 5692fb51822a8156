//! The Gumbel Social Transformer predictor (SPEC §3), in burn.
//!
//! Per observed step: the human's displacement and position are embedded (Linear 4→64), one pre-LayerNorm
//! transformer encoder layer lets it attend to the humans with a valid displacement at that
//! step (8 heads, feed-forward 128, residuals), and an LSTM(64) carries it over time. A
//! displacement at t is valid only when the human is visible at t and t−1, and a human whose
//! displacement is invalid keeps its LSTM state. The head Linear(64→5) gives
//! (μx, μy, log σx, log σy, atanh ρ) of the next displacement; decoding is recursive for K
//! steps, feeding μ back as the next displacement among the predicted humans. Only humans
//! visible at the last two observed steps are predicted.
//!
//! Uncertainty: the head's σ and ρ at step k describe the predicted *position* at t + k (the
//! network accumulates the uncertainty itself), and training minimises the bivariate NLL of
//! the true positions. A per-step displacement NLL with σ summed over steps assumes
//! independent step errors, which mis-states the strongly correlated errors of recursive
//! decoding (a turn persists): it trained worse on ADE here.
//!
//! Documented choices beyond the SPEC: the node feature is the displacement *and* the current
//! world-frame position (with displacements alone the attention cannot tell who is near whom,
//! and the model could not beat constant velocity); displacements and positions are scaled to
//! units of 0.25 m and 5 m inside the network; and by default (`residual = true`) the head's mean is a correction added to
//! the previous displacement, so an untrained model starts at constant velocity and training
//! learns the deviations from it.
//!
//! `edge_heads ≥ 1` adds GST's edge selector: per target and edge head, a logit for every
//! candidate neighbour, a hard straight-through Gumbel-softmax sample (temperature τ), and
//! attention restricted to the sampled neighbours. Training anneals τ linearly from
//! `tau_start` to `tau_end`; inference uses the noiseless mode of the selector (a documented
//! choice: deterministic predictions for RL).
//!
//! Tensor conversion happens in one place: [`GstBatch::from_observed`] builds every input
//! tensor from the plain-Rust batch, and [`GstOutput::write_prediction`] reads results back.

use std::path::Path;

use anyhow::Result;
use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, softmax};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{HORIZON, OBS_LEN, Observed, Prediction, Predictor};
use crate::config::{GstConfig, PredictorConfig};

/// Logit used for masked-out attention entries.
const MASKED: f32 = -1e9;
/// log σ is clamped to this range before exponentiation (σ in [2.5e-3, 20] m).
const LOG_SIGMA_RANGE: (f32, f32) = (-6.0, 3.0);
/// |ρ| stays below this, so the bivariate NLL stays finite.
const RHO_MAX: f32 = 0.99;
/// Displacements enter and leave the network in units of 0.25 m (one step at walking speed),
/// so the layers see values of order one.
const DISPLACEMENT_UNIT: f64 = 0.25;
/// Positions enter the network in units of 5 m (the sensor range).
const POSITION_UNIT: f64 = 5.0;
/// Added to the head's log σ so that an untrained head starts at σ = 5 cm per step, the
/// scale of the constant-velocity error, instead of 1 m.
const LOG_SIGMA_OFFSET: f32 = -3.0;

/// The CPU device every network of this crate runs on by default.
pub fn cpu_device() -> Device {
    Device::flex()
}

/// GST's edge selector: per edge head, query/key projections scoring every neighbour.
#[derive(Module, Debug)]
pub struct EdgeSelector {
    pub(crate) query: Linear,
    key: Linear,
    heads: usize,
    head_dim: usize,
}

/// Pre-LN transformer encoder layer with masked multi-head attention over humans.
#[derive(Module, Debug)]
pub struct SpatialLayer {
    norm_attn: LayerNorm,
    query: Linear,
    key: Linear,
    value: Linear,
    out: Linear,
    norm_ff: LayerNorm,
    ff_in: Linear,
    ff_out: Linear,
    heads: usize,
    pub(crate) edges: Option<EdgeSelector>,
}

/// LSTM cell over the spatial features.
#[derive(Module, Debug)]
pub struct LstmCell {
    input: Linear,
    hidden: Linear,
    dim: usize,
}

#[derive(Module, Debug)]
pub struct GstModel {
    pub(crate) embed: Linear,
    pub(crate) spatial: SpatialLayer,
    pub(crate) lstm: LstmCell,
    pub(crate) head: Linear,
    /// When true the head's mean is a correction to the previous displacement (constant
    /// velocity plus a learned change) rather than the displacement itself.
    residual: bool,
}

/// Everything the model reads, as tensors.
pub struct GstBatch {
    pub scenes: usize,
    pub humans: usize,
    /// Network input per observed step `[S, N, L−1, 4]`: displacement / 0.25 m, position / 5 m.
    pub features: Tensor<4>,
    /// Validity of each observed displacement `[S, N, L−1]` (1 or 0).
    pub valid: Tensor<3>,
    /// Humans to predict `[S, N]` (1 or 0).
    pub predicted: Tensor<2>,
    /// Current (last observed) positions `[S, N, 2]`.
    pub last_position: Tensor<3>,
    /// Last observed displacement `[S, N, 2]` (zero for humans not predicted): the base of the
    /// first predicted step when the head predicts residuals.
    pub last_displacement: Tensor<3>,
    /// Plain copy of `predicted`.
    pub predicted_mask: Vec<bool>,
    /// Plain copies of `features` and `valid` (what [`GstPredictor::predict_next`] compares
    /// with the steps it kept).
    pub features_host: Vec<f32>,
    pub valid_host: Vec<f32>,
}

impl GstBatch {
    /// The one place where plain-Rust observations become tensors.
    pub fn from_observed(obs: &Observed, device: &Device) -> Self {
        let (s, n) = (obs.scenes, obs.humans);
        let steps = OBS_LEN - 1;
        let mut disp = vec![0.0f32; s * n * steps * 2];
        let mut features = vec![0.0f32; s * n * steps * 4];
        let mut valid = vec![0.0f32; s * n * steps];
        let mut last = vec![0.0f32; s * n * 2];
        let mut predicted = vec![0.0f32; s * n];
        let mut predicted_mask = vec![false; s * n];
        let mut last_disp = vec![0.0f32; s * n * 2];
        for a in 0..s * n {
            for t in 1..OBS_LEN {
                if obs.is_visible(a, t) && obs.is_visible(a, t - 1) {
                    let (p, q) = (obs.position(a, t), obs.position(a, t - 1));
                    let i = a * steps + (t - 1);
                    disp[i * 2] = p[0] - q[0];
                    disp[i * 2 + 1] = p[1] - q[1];
                    features[i * 4] = disp[i * 2] / DISPLACEMENT_UNIT as f32;
                    features[i * 4 + 1] = disp[i * 2 + 1] / DISPLACEMENT_UNIT as f32;
                    features[i * 4 + 2] = p[0] / POSITION_UNIT as f32;
                    features[i * 4 + 3] = p[1] / POSITION_UNIT as f32;
                    valid[i] = 1.0;
                }
            }
            let p = obs.position(a, OBS_LEN - 1);
            last[a * 2] = p[0];
            last[a * 2 + 1] = p[1];
            if obs.is_predictable(a) {
                predicted[a] = 1.0;
                predicted_mask[a] = true;
                let i = a * steps + steps - 1;
                last_disp[a * 2] = disp[i * 2];
                last_disp[a * 2 + 1] = disp[i * 2 + 1];
            }
        }
        GstBatch {
            scenes: s,
            humans: n,
            features: Tensor::from_data(
                TensorData::new(features.clone(), [s, n, steps, 4]),
                device,
            ),
            valid: Tensor::from_data(TensorData::new(valid.clone(), [s, n, steps]), device),
            predicted: Tensor::from_data(TensorData::new(predicted, [s, n]), device),
            last_position: Tensor::from_data(TensorData::new(last, [s, n, 2]), device),
            last_displacement: Tensor::from_data(TensorData::new(last_disp, [s, n, 2]), device),
            predicted_mask,
            features_host: features,
            valid_host: valid,
        }
    }
}

/// Gumbel noise and temperature for the edge selector during training.
pub struct GumbelSampling<'a> {
    pub rng: &'a mut ChaCha8Rng,
    pub tau: f32,
}

/// Model outputs for a batch.
pub struct GstOutput {
    /// Per-step displacement means `[S, N, K, 2]`.
    pub mu: Tensor<4>,
    /// Standard deviations of the predicted positions `[S, N, K, 2]` (m).
    pub sigma: Tensor<4>,
    /// Correlations of the predicted positions `[S, N, K]`.
    pub rho: Tensor<3>,
    /// World-frame positions `[S, N, K, 2]`: last position plus the cumulative means.
    pub positions: Tensor<4>,
}

impl GstConfig {
    pub fn init(&self, device: &Device) -> GstModel {
        let d = self.embed_dim;
        let edges = (self.edge_heads > 0).then(|| EdgeSelector {
            query: LinearConfig::new(d, self.edge_heads * self.edge_dim).init(device),
            key: LinearConfig::new(d, self.edge_heads * self.edge_dim).init(device),
            heads: self.edge_heads,
            head_dim: self.edge_dim,
        });
        GstModel {
            embed: LinearConfig::new(4, d).init(device),
            spatial: SpatialLayer {
                norm_attn: LayerNormConfig::new(d).init(device),
                query: LinearConfig::new(d, d).init(device),
                key: LinearConfig::new(d, d).init(device),
                value: LinearConfig::new(d, d).init(device),
                out: LinearConfig::new(d, d).init(device),
                norm_ff: LayerNormConfig::new(d).init(device),
                ff_in: LinearConfig::new(d, self.ff_dim).init(device),
                ff_out: LinearConfig::new(self.ff_dim, d).init(device),
                heads: self.heads,
                edges,
            },
            lstm: LstmCell {
                input: LinearConfig::new(d, 4 * self.lstm_dim).init(device),
                hidden: LinearConfig::new(self.lstm_dim, 4 * self.lstm_dim)
                    .with_bias(false)
                    .init(device),
                dim: self.lstm_dim,
            },
            head: LinearConfig::new(self.lstm_dim, 5).init(device),
            residual: self.residual,
        }
    }
}

/// `[S, N]` validity → `[S, N, N]` attention permission: j is a valid key, or j == i.
fn allowed_keys(valid: &Tensor<2>, humans: usize, device: &Device) -> Tensor<3, Bool> {
    let eye = Tensor::<2>::eye(humans, device).unsqueeze_dim::<3>(0);
    let keys = valid.clone().unsqueeze_dim::<3>(1);
    (keys + eye).greater_elem(0.5)
}

/// Everything one recurrent step derives from its validity mask, built once per distinct mask
/// (four observed steps, one for all decoding steps) rather than once per layer call.
struct StepMask {
    /// `[S, N, N]`: j may be attended to by i.
    allowed: Tensor<3, Bool>,
    /// `[S, 1, N, N]`: 0 where allowed, a large negative logit elsewhere.
    bias: Tensor<4>,
    /// `[S, N, D]`: humans whose LSTM state is carried over unchanged.
    frozen: Tensor<3, Bool>,
}

impl StepMask {
    fn new(valid: &Tensor<2>, state_dim: usize) -> Self {
        let [_, n] = valid.dims();
        let allowed = allowed_keys(valid, n, &valid.device());
        let bias = (allowed.clone().bool_not().float() * f64::from(MASKED)).unsqueeze_dim::<4>(1);
        StepMask {
            allowed,
            bias,
            frozen: frozen(valid, state_dim),
        }
    }
}

/// `[S, N]` validity → `[S, N, D]`: the humans whose LSTM state is carried over unchanged.
fn frozen(valid: &Tensor<2>, state_dim: usize) -> Tensor<3, Bool> {
    let [s, n] = valid.dims();
    valid
        .clone()
        .lower_elem(0.5)
        .unsqueeze_dim::<3>(2)
        .expand([s, n, state_dim])
}

impl EdgeSelector {
    /// Selection weights `[S, N, N]`: 1 where some edge head picked neighbour j for target i,
    /// else 0 (straight-through: hard union forward, soft gradient).
    fn select(
        &self,
        x: &Tensor<3>,
        allowed: &Tensor<3, Bool>,
        gumbel: Option<&mut GumbelSampling>,
    ) -> Tensor<3> {
        let [s, n, _] = x.dims();
        let (e, de) = (self.heads, self.head_dim);
        let q = self
            .query
            .forward(x.clone())
            .reshape([s, n, e, de])
            .swap_dims(1, 2);
        let k = self
            .key
            .forward(x.clone())
            .reshape([s, n, e, de])
            .swap_dims(1, 2);
        let logits = q.matmul(k.swap_dims(2, 3)) / (de as f64).sqrt();
        let blocked = allowed
            .clone()
            .bool_not()
            .unsqueeze_dim::<4>(1)
            .expand([s, e, n, n]);
        let logits = logits.mask_fill(blocked, MASKED);
        let weights = match gumbel {
            Some(g) => {
                let noise: Vec<f32> = (0..s * e * n * n)
                    .map(|_| {
                        let u: f32 = g.rng.random_range(1e-10f32..1.0);
                        -(-u.ln()).ln()
                    })
                    .collect();
                let noise =
                    Tensor::<4>::from_data(TensorData::new(noise, [s, e, n, n]), &logits.device());
                let soft = softmax((logits + noise) / f64::from(g.tau), 3);
                let hard = hard_one_hot(soft.clone());
                hard - soft.clone().detach() + soft
            }
            None => hard_one_hot(logits),
        };
        // Union over edge heads, 1 − Π(1 − w): exactly 0/1 forward, differentiable in every w.
        let mut miss = weights.clone().narrow(1, 0, 1).neg() + 1.0;
        for head in 1..e {
            miss = miss * (weights.clone().narrow(1, head, 1).neg() + 1.0);
        }
        (miss.neg() + 1.0).squeeze_dim::<3>(1)
    }
}

/// One-hot of the maximum along the last dimension.
pub fn hard_one_hot(scores: Tensor<4>) -> Tensor<4> {
    let max = scores.clone().max_dim(3);
    scores.greater_equal(max).float().detach()
}

impl SpatialLayer {
    fn forward(
        &self,
        x: Tensor<3>,
        mask: &StepMask,
        gumbel: Option<&mut GumbelSampling>,
    ) -> Tensor<3> {
        let [s, n, d] = x.dims();
        let h = self.heads;
        let dh = d / h;
        let a = self.norm_attn.forward(x.clone());
        let split = |t: Tensor<3>| t.reshape([s, n, h, dh]).swap_dims(1, 2);
        let q = split(self.query.forward(a.clone()));
        let k = split(self.key.forward(a.clone()));
        let v = split(self.value.forward(a.clone()));
        let scores = q.matmul(k.swap_dims(2, 3)) / (dh as f64).sqrt();
        let attn = match &self.edges {
            None => softmax(scores + mask.bias.clone(), 3),
            Some(edges) => {
                // Attention over the sampled neighbours only; multiplying by the selection
                // (exactly 0/1 forward) carries the straight-through gradient to the edge
                // logits without a renormalising division, which was unstable to train.
                let sel = edges.select(&a, &mask.allowed, gumbel);
                let blocked = sel
                    .clone()
                    .lower_elem(0.5)
                    .unsqueeze_dim::<4>(1)
                    .expand([s, h, n, n]);
                softmax(scores.mask_fill(blocked, MASKED), 3) * sel.unsqueeze_dim::<4>(1)
            }
        };
        let mixed = attn.matmul(v).swap_dims(1, 2).reshape([s, n, d]);
        let x = x + self.out.forward(mixed);
        let f = self
            .ff_out
            .forward(relu(self.ff_in.forward(self.norm_ff.forward(x.clone()))));
        x + f
    }
}

/// tanh(x) as 2σ(2x) − 1. Flex evaluates `tanh` element by element with libm's `tanhf`
/// (through `expm1f`), ≈ 3× the cost of the `expf` in its sigmoid: in a profile of a
/// `bnbrl_plus` training run the predictor's LSTM tanh alone took ≈ 10 % of the CPU time.
/// The identity is exact in real arithmetic; in f32 it differs from `tanhf` by ≲ 1e-7 absolute.
fn tanh_via_sigmoid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    sigmoid(x * 2.0) * 2.0 - 1.0
}

impl LstmCell {
    /// The input half of the gate pre-activations, `W_x x + b` `[S, N, 4·dim]`: it depends on
    /// the step's input alone, so [`GstPredictor::predict_next`] keeps it between calls.
    fn input_gates(&self, x: Tensor<3>) -> Tensor<3> {
        self.input.forward(x)
    }

    /// One step from the input gates; `scale` `[1, 1, 4·dim]` is 1 on the i, f, o blocks and 2
    /// on the cell candidate's, so that one sigmoid serves all four (tanh(x) = 2σ(2x) − 1).
    fn recur(
        &self,
        input_gates: Tensor<3>,
        scale: &Tensor<3>,
        h: Tensor<3>,
        c: Tensor<3>,
    ) -> (Tensor<3>, Tensor<3>) {
        let d = self.dim;
        let gates = sigmoid((input_gates + self.hidden.forward(h)) * scale.clone());
        let i = gates.clone().narrow(2, 0, d);
        let f = gates.clone().narrow(2, d, d);
        let g = gates.clone().narrow(2, 2 * d, d) * 2.0 - 1.0;
        let o = gates.narrow(2, 3 * d, d);
        let c = f * c + i * g;
        let h = o * tanh_via_sigmoid(c.clone());
        (h, c)
    }

    /// The `scale` argument of [`LstmCell::recur`].
    fn gate_scale(&self, device: &Device) -> Tensor<3> {
        let d = self.dim;
        let scale: Vec<f32> = (0..4 * d)
            .map(|j| {
                if (2 * d..3 * d).contains(&j) {
                    2.0
                } else {
                    1.0
                }
            })
            .collect();
        Tensor::<1>::from_data(TensorData::new(scale, [4 * d]), device).reshape([1, 1, 4 * d])
    }
}

/// How [`GstModel::forward_from_gates`] runs the LSTM cell's elementwise half (the gate
/// nonlinearities and the state update; the two matrix products stay burn's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CellMath {
    /// burn tensor operations: differentiable (predictor training).
    Tensors,
    /// One plain-Rust loop over the gate pre-activations, for inference: bit-identical to
    /// `Tensors` (the same `sigmoid` formula, the same `expf`, no fused multiply-adds), but one
    /// pass instead of ≈ 14 tensor operations that each allocate and sweep the state — in a
    /// profile of a `bnbrl_plus` training run those passes and their allocations were ≈ 15 %
    /// of the CPU time besides the `expf` calls themselves.
    Host,
}

/// flex's `sigmoid` element function (burn-flex 0.22.1), so the host cell matches it bit for
/// bit.
#[inline]
fn sigmoid_f32(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// The LSTM state of an inference pass held as plain vectors `[S·N, dim]`, with `h` also as
/// the tensor the next step's hidden projection and the output head read.
struct HostLstmState {
    h: Vec<f32>,
    c: Vec<f32>,
    h_tensor: Tensor<3>,
}

impl HostLstmState {
    fn zeros(s: usize, n: usize, d: usize, device: &Device) -> Self {
        HostLstmState {
            h: vec![0.0; s * n * d],
            c: vec![0.0; s * n * d],
            h_tensor: Tensor::<3>::zeros([s, n, d], device),
        }
    }

    /// One LSTM step of [`LstmCell::recur`] for the rows (scene·human) with `active(row)`;
    /// the others keep their state, as `mask_where(frozen, ·)` does.
    fn recur(
        &mut self,
        cell: &LstmCell,
        input_gates: Tensor<3>,
        active: impl Fn(usize) -> bool,
    ) -> Result<()> {
        let [s, n, _] = input_gates.dims();
        let d = cell.dim;
        let device = input_gates.device();
        let pre = (input_gates + cell.hidden.forward(self.h_tensor.clone())).into_data();
        let pre = pre
            .as_slice::<f32>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        for row in (0..s * n).filter(|&r| active(r)) {
            let p = &pre[row * 4 * d..(row + 1) * 4 * d];
            let (h, c) = (
                &mut self.h[row * d..(row + 1) * d],
                &mut self.c[row * d..(row + 1) * d],
            );
            for j in 0..d {
                // As the tensor cell: σ of the i, f, o blocks; tanh(x) = 2σ(2x) − 1.
                let i = sigmoid_f32(p[j]);
                let f = sigmoid_f32(p[d + j]);
                let g = sigmoid_f32(p[2 * d + j] * 2.0) * 2.0 - 1.0;
                let o = sigmoid_f32(p[3 * d + j]);
                let c_new = f * c[j] + i * g;
                c[j] = c_new;
                h[j] = o * (sigmoid_f32(c_new * 2.0) * 2.0 - 1.0);
            }
        }
        self.h_tensor =
            Tensor::<1>::from_data(TensorData::new(self.h.clone(), [s * n * d]), &device)
                .reshape([s, n, d]);
        Ok(())
    }
}

/// The LSTM state of one [`GstModel::forward_from_gates`] pass, in the form its
/// [`CellMath`] needs.
// One value lives on the stack per forward pass, so the variants' size difference (three
// tensor handles against one and two `Vec`s) costs nothing worth a `Box`.
#[allow(clippy::large_enum_variant)]
enum LstmState {
    Tensors {
        h: Tensor<3>,
        c: Tensor<3>,
        /// [`LstmCell::gate_scale`], built once per pass.
        scale: Tensor<3>,
    },
    Host(HostLstmState),
}

impl LstmState {
    fn zeros(math: CellMath, cell: &LstmCell, s: usize, n: usize, device: &Device) -> Self {
        let d = cell.dim;
        match math {
            CellMath::Tensors => LstmState::Tensors {
                h: Tensor::<3>::zeros([s, n, d], device),
                c: Tensor::<3>::zeros([s, n, d], device),
                scale: cell.gate_scale(device),
            },
            CellMath::Host => LstmState::Host(HostLstmState::zeros(s, n, d, device)),
        }
    }

    /// The hidden state `[S, N, dim]` the output head reads.
    fn hidden(&self) -> &Tensor<3> {
        match self {
            LstmState::Tensors { h, .. } => h,
            LstmState::Host(host) => &host.h_tensor,
        }
    }

    /// One LSTM step from a step's input gates for the active rows (scene·human) only; the
    /// others keep their state. The two forms of the same mask: `frozen` (true where a row
    /// keeps its state, `[S, N, dim]`) is built only by the tensor form, `active(row)` read
    /// only by the host form.
    fn recur(
        &mut self,
        cell: &LstmCell,
        input_gates: Tensor<3>,
        frozen: impl FnOnce() -> Tensor<3, Bool>,
        active: impl Fn(usize) -> bool,
    ) -> Result<()> {
        match self {
            LstmState::Tensors { h, c, scale } => {
                let (h_new, c_new) = cell.recur(input_gates, scale, h.clone(), c.clone());
                let frozen = frozen();
                *h = h_new.mask_where(frozen.clone(), h.clone());
                *c = c_new.mask_where(frozen, c.clone());
                Ok(())
            }
            LstmState::Host(host) => host.recur(cell, input_gates, active),
        }
    }
}

impl GstModel {
    /// An observed or decoded step's LSTM input gates: embed the displacements, mix among
    /// valid humans (the spatial layer), project.
    fn input_gates(
        &self,
        features: Tensor<3>,
        mask: &StepMask,
        gumbel: Option<&mut GumbelSampling>,
    ) -> Tensor<3> {
        let x = self.embed.forward(features);
        let y = self.spatial.forward(x, mask, gumbel);
        self.lstm.input_gates(y)
    }

    /// Observed step `t`'s network input `[S, N, 4]` and validity `[S, N]`.
    fn observed_step(batch: &GstBatch, t: usize) -> (Tensor<3>, Tensor<2>) {
        let (s, n) = (batch.scenes, batch.humans);
        let features = batch.features.clone().narrow(2, t, 1).reshape([s, n, 4]);
        let valid = batch.valid.clone().narrow(2, t, 1).reshape([s, n]);
        (features, valid)
    }

    /// Observed step `t`'s LSTM input gates `[S, N, 4·lstm]`.
    fn observed_input_gates(&self, batch: &GstBatch, t: usize) -> Tensor<3> {
        let (features, valid) = Self::observed_step(batch, t);
        self.input_gates(features, &StepMask::new(&valid, self.lstm.dim), None)
    }

    /// Observed step `t`'s LSTM input gates `[M, N, 4·lstm]` of `scenes` (M of them) of
    /// `batch` alone: attention never crosses scenes, so a scene's gates do not depend on the
    /// other scenes of its batch.
    fn observed_input_gates_of(&self, batch: &GstBatch, t: usize, scenes: &[usize]) -> Tensor<3> {
        let (m, n) = (scenes.len(), batch.humans);
        let device = batch.features.device();
        let mut features = Vec::with_capacity(m * n * 4);
        let mut valid = Vec::with_capacity(m * n);
        for &j in scenes {
            for h in 0..n {
                let a = (j * n + h) * (OBS_LEN - 1) + t;
                features.extend_from_slice(&batch.features_host[a * 4..a * 4 + 4]);
                valid.push(batch.valid_host[a]);
            }
        }
        let features = Tensor::<1>::from_data(TensorData::new(features, [m * n * 4]), &device)
            .reshape([m, n, 4]);
        let valid =
            Tensor::<1>::from_data(TensorData::new(valid, [m * n]), &device).reshape([m, n]);
        self.input_gates(features, &StepMask::new(&valid, self.lstm.dim), None)
    }

    pub fn forward(&self, batch: &GstBatch, mut gumbel: Option<GumbelSampling>) -> GstOutput {
        let d = self.lstm.dim;
        let mut gates = Vec::with_capacity(OBS_LEN - 1);
        for t in 0..OBS_LEN - 1 {
            let (features, valid) = Self::observed_step(batch, t);
            let mask = StepMask::new(&valid, d);
            gates.push(self.input_gates(features, &mask, gumbel.as_mut()));
        }
        self.forward_from_gates(batch, gates, gumbel, CellMath::Tensors)
            .expect("the tensor cell reads nothing back")
    }

    /// [`GstModel::forward`] for inference (no edge sampling noise, no gradients): the LSTM
    /// cell's elementwise half runs as one plain loop ([`CellMath::Host`]), bit-identical.
    pub fn forward_inference(&self, batch: &GstBatch) -> Result<GstOutput> {
        let gates = (0..OBS_LEN - 1)
            .map(|t| self.observed_input_gates(batch, t))
            .collect();
        self.forward_from_gates(batch, gates, None, CellMath::Host)
    }

    /// Encodes the observed steps from their input gates `gates[t]` (computed now or, for
    /// inference, kept from an earlier call), then decodes recursively.
    fn forward_from_gates(
        &self,
        batch: &GstBatch,
        gates: Vec<Tensor<3>>,
        mut gumbel: Option<GumbelSampling>,
        math: CellMath,
    ) -> Result<GstOutput> {
        let (s, n) = (batch.scenes, batch.humans);
        let d = self.lstm.dim;
        let mut state = LstmState::zeros(math, &self.lstm, s, n, &batch.features.device());
        for (t, g) in gates.into_iter().enumerate() {
            state.recur(
                &self.lstm,
                g,
                || frozen(&Self::observed_step(batch, t).1, d),
                |row| batch.valid_host[row * (OBS_LEN - 1) + t] >= 0.5,
            )?;
        }
        let decode_mask = StepMask::new(&batch.predicted, d);
        let mut mus = Vec::with_capacity(HORIZON);
        let mut sigmas = Vec::with_capacity(HORIZON);
        let mut rhos = Vec::with_capacity(HORIZON);
        let mut previous = batch.last_displacement.clone();
        let mut position = batch.last_position.clone();
        for k in 0..HORIZON {
            let out = self.head.forward(state.hidden().clone());
            let mut mu = out.clone().narrow(2, 0, 2) * DISPLACEMENT_UNIT;
            if self.residual {
                mu = mu + previous;
            }
            previous = mu.clone();
            position = position + mu.clone();
            let log_sigma = out.clone().narrow(2, 2, 2) + LOG_SIGMA_OFFSET;
            let sigma = log_sigma.clamp(LOG_SIGMA_RANGE.0, LOG_SIGMA_RANGE.1).exp();
            let rho = out.narrow(2, 4, 1).tanh() * RHO_MAX;
            if k + 1 < HORIZON {
                let features = Tensor::cat(
                    vec![
                        mu.clone() / DISPLACEMENT_UNIT,
                        position.clone() / POSITION_UNIT,
                    ],
                    2,
                );
                let g = self.input_gates(features, &decode_mask, gumbel.as_mut());
                state.recur(
                    &self.lstm,
                    g,
                    || decode_mask.frozen.clone(),
                    |row| batch.predicted_mask[row],
                )?;
            }
            mus.push(mu.unsqueeze_dim::<4>(2));
            sigmas.push(sigma.unsqueeze_dim::<4>(2));
            rhos.push(rho);
        }
        let mu = Tensor::cat(mus, 2);
        let sigma = Tensor::cat(sigmas, 2);
        let rho = Tensor::cat(rhos, 2);
        let positions = mu.clone().cumsum(2) + batch.last_position.clone().unsqueeze_dim::<4>(2);
        Ok(GstOutput {
            mu,
            sigma,
            rho,
            positions,
        })
    }
}

/// Mean bivariate Gaussian NLL of the true future positions `target` `[S, N, K, 2]` under the
/// predicted positions, σ and ρ of each step, over the entries where `mask` `[S, N, K]` is 1.
///
/// `beta` > 0 weights each term by stop-gradient (σx·σy)^β (β-NLL, Seitzer et al. 2022): plain
/// NLL (β = 0) lets a large predicted σ silence the mean's gradient on hard cases, which here
/// left the means worse than constant velocity; β = 1 gives the means an MSE-like gradient.
pub fn gaussian_nll(out: &GstOutput, target: Tensor<4>, mask: Tensor<3>, beta: f32) -> Tensor<1> {
    let z = (target - out.positions.clone()) / out.sigma.clone();
    let zx = z.clone().narrow(3, 0, 1).squeeze_dim::<3>(3);
    let zy = z.narrow(3, 1, 1).squeeze_dim::<3>(3);
    let log_sx = out.sigma.clone().narrow(3, 0, 1).squeeze_dim::<3>(3).log();
    let log_sy = out.sigma.clone().narrow(3, 1, 1).squeeze_dim::<3>(3).log();
    let rho = out.rho.clone();
    let one_minus = rho.clone().square().neg() + 1.0;
    let quad = (zx.clone().square() + zy.clone().square() - rho * zx * zy * 2.0)
        / (one_minus.clone() * 2.0);
    let nll = log_sx.clone()
        + log_sy.clone()
        + one_minus.log() * 0.5
        + quad
        + (2.0 * std::f64::consts::PI).ln();
    let weight = if beta > 0.0 {
        ((log_sx + log_sy) * f64::from(beta)).exp().detach() * mask.clone()
    } else {
        mask
    };
    let total = (nll * weight.clone()).sum();
    total / (weight.sum() + 1e-9)
}

impl GstOutput {
    /// The one place where outputs become plain Rust: world-frame means, σ and ρ of each
    /// predicted position.
    pub fn write_prediction(&self, batch: &GstBatch, out: &mut Prediction) -> Result<()> {
        let agents = batch.scenes * batch.humans;
        out.resize(agents);
        let read = |t: Tensor<4>| -> Result<Vec<f32>> {
            Ok(t.into_data()
                .as_slice::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?
                .to_vec())
        };
        let positions = read(self.positions.clone())?;
        let sigma = read(self.sigma.clone())?;
        let rho = self.rho.clone().into_data();
        let rho = rho
            .as_slice::<f32>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        for a in 0..agents {
            if !batch.predicted_mask[a] {
                continue;
            }
            out.predicted[a] = true;
            for k in 0..HORIZON {
                let i = (a * HORIZON + k) * 2;
                out.means[i] = positions[i];
                out.means[i + 1] = positions[i + 1];
                out.sigmas[i] = sigma[i];
                out.sigmas[i + 1] = sigma[i + 1];
                out.rhos[a * HORIZON + k] = rho[a * HORIZON + k];
            }
        }
        Ok(())
    }
}

/// Loads weights saved by `bnbrl predictor train`, with errors that name the path and the
/// architecture expected.
pub fn load_model(config: &GstConfig, path: &Path, device: &Device) -> Result<GstModel> {
    anyhow::ensure!(
        path.exists(),
        "GST weights not found at {} (expected a burnpack file written by `bnbrl predictor train`; \
         set predictor.weights, or use predictor.kind = \"const_vel\")",
        path.display()
    );
    config.init(device).try_load_file(path).map_err(|e| {
        anyhow::anyhow!(
            "GST weights at {} do not fit the configured model (embed {}, heads {}, ff {}, lstm {}, \
             edge heads {}): {e}",
            path.display(),
            config.embed_dim,
            config.heads,
            config.ff_dim,
            config.lstm_dim,
            config.edge_heads
        )
    })
}

/// Writes weights atomically: a temporary file beside the target, then a rename.
pub fn save_model(model: &GstModel, path: &Path) -> Result<()> {
    crate::files::save_module(model, path)
}

/// Inference wrapper: the model in validation mode on the plain CPU device.
///
/// Humans invisible at every observed step neither are predicted nor influence anyone, so
/// each call first compacts every scene to its humans seen at least once (typically well under
/// half of them at FoV ≤ 270°), runs the network on that smaller batch, and scatters the
/// results back.
///
/// A batch is split into `parts` runs of whole scenes, one per thread of rayon's global pool
/// (`predictor.parallel_parts`): a training run is otherwise one thread of burn calls and
/// leaves the second core idle. Scenes never see each other, so a part predicts its scenes
/// as the whole batch would, up to float rounding where its compacted width differs; the
/// split depends only on the number of scenes and parts, never on the machine.
pub struct GstPredictor {
    parts: Vec<Part>,
}

/// One part's model handle and buffers.
struct Part {
    model: GstModel,
    device: Device,
    /// Scenes `first..first + count` of the batch.
    first: usize,
    count: usize,
    compact: Observed,
    compact_out: Prediction,
    kept: Vec<Vec<usize>>,
    memory: StepMemory,
}

/// Observed displacement steps per window (L − 1).
const STEPS: usize = OBS_LEN - 1;

/// What a part keeps of its last `predict_next` call, per scene and human slot of the whole
/// batch: the network input of every observed displacement step (the 4 features and the
/// validity) and the LSTM input gates computed from it.
///
/// Why this is exact: a step's input gates depend only on that step's inputs of every human
/// of the scene (embedding, attention among the humans valid at that step, projection), never
/// on the window around it. When all of a scene's slots show at steps 0‥L−3 exactly the
/// inputs they showed at steps 1‥L−2 of the last call, those steps' gates are the kept ones,
/// and only the newest step goes through the spatial layer; any other scene (a new episode,
/// a respawned human, another batch) is computed afresh. Kept gates come from a batch of
/// another compacted width, so they can differ from a fresh computation by float rounding;
/// a run is deterministic as long as its sequence of calls is (training forgets at every
/// rollout start, where a resumed run starts).
#[derive(Default)]
struct StepMemory {
    /// Scenes `first..first + count` of batches `humans` slots wide; empty when nothing is kept.
    first: usize,
    count: usize,
    humans: usize,
    /// Per scene: whether its rows below hold a call.
    filled: Vec<bool>,
    /// `[scene][human][step]`: features ×4, validity.
    inputs: Vec<[f32; 5]>,
    /// `[scene][human][step][4·lstm]`.
    gates: Vec<f32>,
    /// The next call's `inputs` and `gates`, written while the kept ones are read, then
    /// swapped in (reused buffers: no fresh pages per call).
    next_inputs: Vec<[f32; 5]>,
    next_gates: Vec<f32>,
    /// Scenes that continued a kept call so far (a diagnostic).
    continued: u64,
}

impl StepMemory {
    fn forget(&mut self) {
        self.filled.fill(false);
    }

    /// Fits the memory to scenes `first..first + count` of `humans` slots, forgetting
    /// everything if the shape changed.
    fn fit(&mut self, first: usize, count: usize, humans: usize, gate_width: usize) {
        if (self.first, self.count, self.humans) != (first, count, humans) {
            (self.first, self.count, self.humans) = (first, count, humans);
            self.filled.clear();
            self.filled.resize(count, false);
            self.inputs.clear();
            self.inputs.resize(count * humans * STEPS, [0.0; 5]);
            self.gates.clear();
            self.gates.resize(count * humans * STEPS * gate_width, 0.0);
        }
    }
}

impl GstPredictor {
    pub fn load(config: &PredictorConfig) -> Result<Self> {
        let device = cpu_device();
        let weights = crate::files::shipped(&config.weights);
        let model = load_model(&config.gst, &weights, &device)?.valid();
        Ok(GstPredictor::from_model(model, device).with_parts(config.parallel_parts))
    }

    /// A predictor that runs every batch as one part (see [`GstPredictor::with_parts`]).
    pub fn from_model(model: GstModel, device: Device) -> Self {
        GstPredictor {
            parts: vec![Part::new(model.valid(), device)],
        }
    }

    /// Splits every batch into up to `parts` (≥ 1) parts run in parallel.
    pub fn with_parts(mut self, parts: usize) -> Self {
        let first = &self.parts[0];
        let (model, device) = (first.model.clone(), first.device.clone());
        self.parts
            .resize_with(parts.max(1), || Part::new(model.clone(), device.clone()));
        self
    }
}

impl Part {
    fn new(model: GstModel, device: Device) -> Self {
        Part {
            model,
            device,
            first: 0,
            count: 0,
            compact: Observed::default(),
            compact_out: Prediction::default(),
            kept: Vec::new(),
            memory: StepMemory::default(),
        }
    }

    /// Fills `self.compact` with the humans of this part's scenes that are visible at some
    /// step.
    fn compact_scenes(&mut self, observed: &Observed) {
        let n = observed.humans;
        self.kept.resize_with(self.count, Vec::new);
        for (j, kept) in self.kept.iter_mut().enumerate() {
            let s = self.first + j;
            kept.clear();
            kept.extend((0..n).filter(|h| (0..OBS_LEN).any(|t| observed.is_visible(s * n + h, t))));
        }
        let width = self.kept.iter().map(Vec::len).max().unwrap_or(0).max(1);
        self.compact.scenes = self.count;
        self.compact.humans = width;
        self.compact.positions.clear();
        self.compact
            .positions
            .resize(self.count * width * OBS_LEN * 2, 0.0);
        self.compact.visible.clear();
        self.compact
            .visible
            .resize(self.count * width * OBS_LEN, false);
        for (j, kept) in self.kept.iter().enumerate() {
            for (i, &h) in kept.iter().enumerate() {
                let (src, dst) = ((self.first + j) * n + h, j * width + i);
                let (p, v) = (OBS_LEN * 2, OBS_LEN);
                self.compact.positions[dst * p..(dst + 1) * p]
                    .copy_from_slice(&observed.positions[src * p..(src + 1) * p]);
                self.compact.visible[dst * v..(dst + 1) * v]
                    .copy_from_slice(&observed.visible[src * v..(src + 1) * v]);
            }
        }
    }

    /// Predicts this part's scenes into `self.compact_out`; with `continuing`, reuses and
    /// updates the kept steps (see [`StepMemory`]).
    fn run(&mut self, observed: &Observed, continuing: bool) -> Result<()> {
        self.compact_scenes(observed);
        let batch = GstBatch::from_observed(&self.compact, &self.device);
        let output = if continuing {
            let gates = self.gates_with_memory(&batch, observed.humans)?;
            self.model
                .forward_from_gates(&batch, gates, None, CellMath::Host)?
        } else {
            self.model.forward_inference(&batch)?
        };
        output.write_prediction(&batch, &mut self.compact_out)
    }

    /// Compact human `i`'s input at step `t` of scene `j` of `batch`.
    fn input_at(batch: &GstBatch, j: usize, i: usize, t: usize) -> [f32; 5] {
        let a = (j * batch.humans + i) * STEPS + t;
        let f = &batch.features_host[a * 4..a * 4 + 4];
        [f[0], f[1], f[2], f[3], batch.valid_host[a]]
    }

    /// The observed steps' input gates of `batch` (this part's compacted scenes of a batch
    /// `humans` slots wide), from memory where a scene continues the last call; then
    /// remembers this call's.
    fn gates_with_memory(&mut self, batch: &GstBatch, humans: usize) -> Result<Vec<Tensor<3>>> {
        let (scenes, width) = (batch.scenes, batch.humans);
        let g = 4 * self.model.lstm.dim;
        let memory = &mut self.memory;
        memory.fit(self.first, self.count, humans, g);
        let slot = |j: usize, h: usize, t: usize| (j * humans + h) * STEPS + t;
        // A scene continues when every slot's steps 0‥L−3 are the kept steps 1‥L−2 (slots
        // not in the compacted batch are invisible throughout: all-zero inputs).
        let continues: Vec<bool> = (0..scenes)
            .map(|j| {
                memory.filled[j]
                    && (0..humans).all(|h| {
                        let i = self.kept[j].iter().position(|&k| k == h);
                        (0..STEPS - 1).all(|t| {
                            let now = i.map_or([0.0; 5], |i| Self::input_at(batch, j, i, t));
                            now.map(f32::to_bits)
                                == memory.inputs[slot(j, h, t + 1)].map(f32::to_bits)
                        })
                    })
            })
            .collect();
        let read = |t: Tensor<3>| -> Result<Vec<f32>> {
            t.into_data()
                .try_into_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))
        };
        let newest = read(self.model.observed_input_gates(batch, STEPS - 1))?;
        // The older steps of the scenes that do not continue, computed for those scenes only
        // (`fresh_row[j]`: scene j's row in them); all of the batch when none continues.
        let missed: Vec<usize> = (0..scenes).filter(|&j| !continues[j]).collect();
        let mut fresh_row = vec![usize::MAX; scenes];
        for (r, &j) in missed.iter().enumerate() {
            fresh_row[j] = r;
        }
        let fresh: Vec<Vec<f32>> = if missed.is_empty() {
            Vec::new()
        } else if missed.len() == scenes {
            (0..STEPS - 1)
                .map(|t| read(self.model.observed_input_gates(batch, t)))
                .collect::<Result<_>>()?
        } else {
            (0..STEPS - 1)
                .map(|t| read(self.model.observed_input_gates_of(batch, t, &missed)))
                .collect::<Result<_>>()?
        };
        // `[t][scene][compact human][g]`, and the memory rewritten for this call (slots not
        // in the compacted batch keep zeros: invisible throughout, their gates are never used).
        let mut gates = vec![0.0f32; STEPS * scenes * width * g];
        let (mut kept_gates, mut kept_inputs) = (
            std::mem::take(&mut memory.next_gates),
            std::mem::take(&mut memory.next_inputs),
        );
        kept_gates.clear();
        kept_gates.resize(scenes * humans * STEPS * g, 0.0);
        kept_inputs.clear();
        kept_inputs.resize(scenes * humans * STEPS, [0.0; 5]);
        for (j, (kept, &continued)) in self.kept.iter().zip(&continues).enumerate() {
            for (i, &h) in kept.iter().enumerate() {
                let row = (j * width + i) * g;
                for t in 0..STEPS {
                    let source = if t == STEPS - 1 {
                        &newest[row..row + g]
                    } else if continued {
                        let k = slot(j, h, t + 1) * g;
                        &memory.gates[k..k + g]
                    } else {
                        let fresh_at = (fresh_row[j] * width + i) * g;
                        &fresh.get(t).expect("fresh gates of every older step")
                            [fresh_at..fresh_at + g]
                    };
                    let at = t * scenes * width * g + row;
                    gates[at..at + g].copy_from_slice(source);
                    let k = slot(j, h, t);
                    kept_gates[k * g..(k + 1) * g].copy_from_slice(source);
                    kept_inputs[k] = Self::input_at(batch, j, i, t);
                }
            }
        }
        memory.continued += continues.iter().filter(|&&c| c).count() as u64;
        memory.next_gates = std::mem::replace(&mut memory.gates, kept_gates);
        memory.next_inputs = std::mem::replace(&mut memory.inputs, kept_inputs);
        memory.filled.fill(true);
        let all = Tensor::<1>::from_data(
            TensorData::new(gates, [STEPS * scenes * width * g]),
            &self.device,
        )
        .reshape([STEPS, scenes, width, g]);
        Ok((0..STEPS)
            .map(|t| all.clone().narrow(0, t, 1).reshape([scenes, width, g]))
            .collect())
    }

    /// Scatters this part's predictions into the whole batch's `out`.
    fn scatter(&self, humans: usize, out: &mut Prediction) {
        let width = self.compact.humans;
        for (j, kept) in self.kept.iter().enumerate() {
            for (i, &h) in kept.iter().enumerate() {
                let (src, dst) = (j * width + i, (self.first + j) * humans + h);
                let c = &self.compact_out;
                out.predicted[dst] = c.predicted[src];
                let (m, k) = (HORIZON * 2, HORIZON);
                out.means[dst * m..(dst + 1) * m].copy_from_slice(&c.means[src * m..(src + 1) * m]);
                out.sigmas[dst * m..(dst + 1) * m]
                    .copy_from_slice(&c.sigmas[src * m..(src + 1) * m]);
                out.rhos[dst * k..(dst + 1) * k].copy_from_slice(&c.rhos[src * k..(src + 1) * k]);
            }
        }
    }
}

impl Predictor for GstPredictor {
    fn name(&self) -> &'static str {
        "gst"
    }

    fn predict(&mut self, observed: &Observed, out: &mut Prediction) -> Result<()> {
        self.run_parts(observed, false, out)
    }

    fn predict_next(&mut self, observed: &Observed, out: &mut Prediction) -> Result<()> {
        self.run_parts(observed, true, out)
    }

    fn forget(&mut self) {
        for part in &mut self.parts {
            part.memory.forget();
        }
    }
}

impl GstPredictor {
    /// How many scenes [`Predictor::predict_next`] has continued from kept steps so far.
    pub fn continued_scenes(&self) -> u64 {
        self.parts.iter().map(|p| p.memory.continued).sum()
    }

    fn run_parts(
        &mut self,
        observed: &Observed,
        continuing: bool,
        out: &mut Prediction,
    ) -> Result<()> {
        use rayon::prelude::*;
        let scenes = observed.scenes;
        let used = self.parts.len().min(scenes).max(1);
        for (i, part) in self.parts.iter_mut().enumerate() {
            // Even shares of whole scenes; parts beyond `used` get none.
            part.first = (i * scenes / used).min(scenes);
            part.count = if i < used {
                (i + 1) * scenes / used - part.first
            } else {
                0
            };
        }
        let parts = &mut self.parts[..used];
        if used == 1 {
            parts[0].run(observed, continuing)?;
        } else {
            parts
                .par_iter_mut()
                .map(|p| p.run(observed, continuing))
                .collect::<Result<Vec<()>>>()?;
        }
        out.resize(observed.agents());
        for part in parts.iter() {
            part.scatter(observed.humans, out);
        }
        Ok(())
    }
}

/// Linear annealing of the Gumbel temperature from `start` to `end` over `total` updates.
pub fn temperature(start: f32, end: f32, update: usize, total: usize) -> f32 {
    if total <= 1 {
        return end;
    }
    let frac = (update.min(total - 1)) as f32 / (total - 1) as f32;
    start + (end - start) * frac
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::predict::const_vel::ConstantVelocity;
    use crate::predict::data::WindowSet;

    fn model(edge_heads: usize, seed: u64) -> (GstModel, Device) {
        let device = cpu_device();
        device.seed(seed);
        let config = GstConfig {
            edge_heads,
            ..GstConfig::default()
        };
        (config.init(&device), device)
    }

    /// Three humans walking in a scene; `hidden` (if < 3) is invisible at every step and placed
    /// at `hidden_x`.
    fn scene(hidden: usize, hidden_x: f32) -> Observed {
        let mut obs = Observed::new(1, 3);
        for a in 0..3 {
            for t in 0..OBS_LEN {
                let i = (a * OBS_LEN + t) * 2;
                obs.positions[i] = a as f32 + 0.2 * t as f32;
                obs.positions[i + 1] = 0.5 * a as f32 - 0.1 * t as f32;
                obs.visible[a * OBS_LEN + t] = a != hidden;
            }
        }
        if hidden < 3 {
            for t in 0..OBS_LEN {
                obs.positions[(hidden * OBS_LEN + t) * 2] = hidden_x;
            }
        }
        obs
    }

    fn predict(model: &GstModel, device: &Device, obs: &Observed) -> Prediction {
        let mut p = GstPredictor::from_model(model.clone(), device.clone());
        let mut out = Prediction::default();
        p.predict(obs, &mut out).unwrap();
        out
    }

    /// `calls` consecutive batches of `scenes` real FoV-270° episodes (20 human slots).
    fn consecutive_batches(scenes: usize, calls: usize) -> Vec<Observed> {
        crate::predict::data::consecutive_batches(
            &crate::config::Config::default(),
            40,
            scenes,
            calls,
        )
    }

    fn max_difference(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn the_host_lstm_cell_predicts_bit_identically_to_the_tensor_cell() {
        let bits = |t: Vec<f32>| t.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let host_of = |d: TensorData| bits(d.try_into_vec::<f32>().unwrap());
        for edge_heads in [0, 2] {
            let (m, device) = model(edge_heads, 11);
            let mut compared = 0;
            for obs in consecutive_batches(6, 4) {
                let batch = GstBatch::from_observed(&obs, &device);
                let a = m.forward(&batch, None);
                let b = m.forward_inference(&batch).unwrap();
                let positions = host_of(a.positions.into_data());
                assert!(positions.iter().any(|&p| p != 0), "the scenes must predict");
                assert_eq!(positions, host_of(b.positions.into_data()));
                assert_eq!(host_of(a.sigma.into_data()), host_of(b.sigma.into_data()));
                assert_eq!(host_of(a.rho.into_data()), host_of(b.rho.into_data()));
                compared += 1;
            }
            assert_eq!(compared, 4);
        }
    }

    #[test]
    fn a_scenes_gates_computed_alone_equal_its_gates_in_the_whole_batch_bit_for_bit() {
        // What lets predict_next compute only the scenes that do not continue.
        for edge_heads in [0, 2] {
            let (m, device) = model(edge_heads, 5);
            for obs in consecutive_batches(6, 2) {
                let batch = GstBatch::from_observed(&obs, &device);
                let g = 4 * m.lstm.dim;
                let per_scene = batch.humans * g;
                let picked = [1usize, 3, 4];
                for t in 0..STEPS {
                    let whole = m.observed_input_gates(&batch, t).into_data();
                    let whole = whole.as_slice::<f32>().unwrap();
                    let alone = m.observed_input_gates_of(&batch, t, &picked).into_data();
                    let alone = alone.as_slice::<f32>().unwrap();
                    assert_eq!(alone.len(), picked.len() * per_scene);
                    for (r, &j) in picked.iter().enumerate() {
                        let want = &whole[j * per_scene..(j + 1) * per_scene];
                        let got = &alone[r * per_scene..(r + 1) * per_scene];
                        assert!(want.iter().any(|&v| v != 0.0));
                        assert!(
                            want.iter()
                                .zip(got)
                                .all(|(a, b)| a.to_bits() == b.to_bits()),
                            "edge heads {edge_heads}, step {t}, scene {j}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn tanh_via_sigmoid_matches_tanh() {
        let device = cpu_device();
        let xs: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.05).collect();
        let t = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &device);
        let got = tanh_via_sigmoid(t).into_data().try_to_vec::<f32>().unwrap();
        let want: Vec<f32> = xs.iter().map(|x| x.tanh()).collect();
        assert!(
            max_difference(&got, &want) < 3e-7,
            "{}",
            max_difference(&got, &want)
        );
    }

    #[test]
    fn predict_next_on_consecutive_steps_reuses_kept_steps_and_predicts_as_afresh() {
        for (edge_heads, parts) in [(0, 1), (0, 2), (2, 2)] {
            let (m, device) = model(edge_heads, 3);
            let calls = consecutive_batches(6, 30);
            let mut next = GstPredictor::from_model(m.clone(), device.clone()).with_parts(parts);
            let mut fresh = GstPredictor::from_model(m.clone(), device.clone()).with_parts(parts);
            let (mut a, mut b) = (Prediction::default(), Prediction::default());
            for (k, obs) in calls.iter().enumerate() {
                next.predict_next(obs, &mut a).unwrap();
                fresh.predict(obs, &mut b).unwrap();
                // Kept gates were computed in batches of other compacted widths: equal up to
                // float rounding (a stale or shifted gate would move predictions by cm).
                assert_eq!(a.predicted, b.predicted);
                for (x, y) in [
                    (&a.means, &b.means),
                    (&a.sigmas, &b.sigmas),
                    (&a.rhos, &b.rhos),
                ] {
                    let d = max_difference(x, y);
                    assert!(
                        d < 1e-4,
                        "edge heads {edge_heads}, {parts} parts, call {k}: {d}"
                    );
                }
            }
            // All but the first call continue, except where an episode ends or a human
            // respawns.
            let continued = next.continued_scenes();
            assert!(
                continued >= 6 * 25,
                "edge heads {edge_heads}, {parts} parts: {continued}"
            );
            assert_eq!(fresh.continued_scenes(), 0);
        }
    }

    #[test]
    fn predict_next_computes_afresh_what_does_not_continue_and_after_forget() {
        let (m, device) = model(0, 5);
        let calls = consecutive_batches(2, 6);
        let mut next = GstPredictor::from_model(m.clone(), device.clone()).with_parts(2);
        let mut fresh = GstPredictor::from_model(m, device).with_parts(2);
        let (mut a, mut b) = (Prediction::default(), Prediction::default());
        next.predict_next(&calls[0], &mut a).unwrap();
        fresh.predict(&calls[0], &mut b).unwrap();
        assert_eq!(a, b, "a first call is a fresh prediction");
        next.predict_next(&calls[1], &mut a).unwrap();
        assert_eq!(
            next.continued_scenes(),
            2,
            "step 1 continues step 0 in both scenes"
        );
        // Step 4 does not continue step 1: computed afresh, bit for bit.
        next.predict_next(&calls[4], &mut a).unwrap();
        fresh.predict(&calls[4], &mut b).unwrap();
        assert_eq!(next.continued_scenes(), 2);
        assert_eq!(a, b);
        // Step 5 would continue step 4, but not after forget.
        next.forget();
        next.predict_next(&calls[5], &mut a).unwrap();
        fresh.predict(&calls[5], &mut b).unwrap();
        assert_eq!(
            next.continued_scenes(),
            2,
            "nothing is continued after forget"
        );
        assert_eq!(a, b);
    }

    #[test]
    fn invisible_human_never_influences_another_prediction() {
        for edge_heads in [0, 2] {
            let (m, device) = model(edge_heads, 1);
            let a = predict(&m, &device, &scene(2, 0.3));
            let b = predict(&m, &device, &scene(2, -40.0));
            assert_eq!(a.predicted, vec![true, true, false]);
            assert_eq!(
                a.means, b.means,
                "edge heads {edge_heads}: the hidden human moved the others' predictions"
            );
            // A visible neighbour does influence (the test can fail).
            let mut c = scene(2, 0.3);
            c.positions[0] += 0.5;
            let c = predict(&m, &device, &c);
            assert_ne!(a.mean(1, 0), c.mean(1, 0));
        }
    }

    #[test]
    fn a_batch_split_into_parts_predicts_what_the_whole_batch_does() {
        let (m, device) = model(0, 4);
        // Five scenes of four slots: scene s hides human s % 4 and shifts everyone by s m, so
        // the scenes' compacted widths and predictions differ.
        let (scenes, humans) = (5, 4);
        let mut obs = Observed::new(scenes, humans);
        for s in 0..scenes {
            for a in 0..humans {
                let agent = s * humans + a;
                for t in 0..OBS_LEN {
                    let i = (agent * OBS_LEN + t) * 2;
                    obs.positions[i] = s as f32 + a as f32 + 0.2 * t as f32;
                    obs.positions[i + 1] = 0.4 * a as f32 - 0.1 * (t * s) as f32;
                    obs.visible[agent * OBS_LEN + t] = a != s % 4 && !(a == 3 && t == 0);
                }
            }
        }
        let whole = predict(&m, &device, &obs);
        assert_eq!(whole.predicted.iter().filter(|&&p| p).count(), 15);
        for parts in [2, 3, 8] {
            let mut p = GstPredictor::from_model(m.clone(), device.clone()).with_parts(parts);
            let mut out = Prediction::default();
            p.predict(&obs, &mut out).unwrap();
            assert_eq!(out.predicted, whole.predicted, "{parts} parts");
            for (field, (a, b)) in [
                ("means", (&out.means, &whole.means)),
                ("sigmas", (&out.sigmas, &whole.sigmas)),
            ] {
                assert!(
                    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4),
                    "{parts} parts: {field} differ"
                );
            }
            // A second call with fewer scenes than parts reuses the buffers correctly.
            let mut one = Observed::new(1, humans);
            one.positions
                .copy_from_slice(&obs.positions[..humans * OBS_LEN * 2]);
            one.visible
                .copy_from_slice(&obs.visible[..humans * OBS_LEN]);
            p.predict(&one, &mut out).unwrap();
            assert_eq!(out.predicted, whole.predicted[..humans].to_vec());
            assert!(
                out.means
                    .iter()
                    .zip(&whole.means)
                    .all(|(x, y)| (x - y).abs() < 1e-4)
            );
        }
    }

    #[test]
    fn human_seen_at_only_one_of_the_last_two_steps_is_not_predicted() {
        let (m, device) = model(0, 2);
        let mut obs = scene(9, 0.0);
        obs.visible[OBS_LEN - 2] = false; // human 0 missed at t−1
        obs.visible[OBS_LEN + OBS_LEN - 1] = false; // human 1 missed at t
        let out = predict(&m, &device, &obs);
        assert_eq!(out.predicted, vec![false, false, true]);
        assert!(out.means[..2 * HORIZON * 2].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn recursion_covers_the_horizon_for_every_human() {
        let (m, device) = model(0, 3);
        let obs = scene(9, 0.0);
        let batch = GstBatch::from_observed(&obs, &device);
        let out = m.forward(&batch, None);
        assert_eq!(out.positions.dims(), [1, 3, HORIZON, 2]);
        assert_eq!(out.sigma.dims(), [1, 3, HORIZON, 2]);
        let p = predict(&m, &device, &obs);
        assert_eq!(p.predicted, [true; 3]);
    }

    /// The shipped weights continue a lone human's straight walk at 1 m/s: each of the five
    /// predicted positions lies within 10 cm of the straight line's, and the uncertainty grows
    /// with the horizon.
    #[test]
    fn the_shipped_model_continues_a_straight_walk() {
        let config = crate::config::Config::default();
        let weights =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(&config.predictor.weights);
        let device = cpu_device();
        let m = load_model(&config.predictor.gst, &weights, &device)
            .unwrap()
            .valid();
        let dt = config.sim.dt as f32;
        let (start, velocity) = ([1.0f32, -2.0], [0.8f32, 0.6]);
        let mut obs = Observed::new(1, 1);
        for t in 0..OBS_LEN {
            for d in 0..2 {
                obs.positions[t * 2 + d] = start[d] + velocity[d] * dt * t as f32;
            }
            obs.visible[t] = true;
        }
        let out = predict(&m, &device, &obs);
        assert!(out.predicted[0]);
        let last = OBS_LEN as f32 - 1.0;
        for k in 0..HORIZON {
            let steps = last + (k + 1) as f32;
            let error = (0..2)
                .map(|d| (out.means[k * 2 + d] - (start[d] + velocity[d] * dt * steps)).powi(2))
                .sum::<f32>()
                .sqrt();
            assert!(error < 0.10, "step {}: {error} m off the line", k + 1);
        }
        assert!(
            out.sigmas[(HORIZON - 1) * 2] > out.sigmas[0],
            "{:?}",
            out.sigmas
        );
    }

    #[test]
    fn scenes_in_one_batch_do_not_see_each_other() {
        let (m, device) = model(0, 4);
        let one = scene(9, 0.0);
        let mut two = Observed::new(2, 3);
        let other = scene(1, 3.0);
        let half = one.positions.len();
        two.positions[..half].copy_from_slice(&one.positions);
        two.positions[half..].copy_from_slice(&other.positions);
        let hv = one.visible.len();
        two.visible[..hv].copy_from_slice(&one.visible);
        two.visible[hv..].copy_from_slice(&other.visible);
        let alone = predict(&m, &device, &one);
        let batched = predict(&m, &device, &two);
        for (a, b) in alone.means.iter().zip(&batched.means) {
            assert!(
                (a - b).abs() < 1e-5,
                "block-diagonal batching changed a prediction"
            );
        }
    }

    #[test]
    fn gumbel_samples_are_one_hot_and_temperature_hits_its_end_points() {
        let device = cpu_device();
        let scores = Tensor::<4>::from_data(
            TensorData::new(vec![0.1f32, 2.0, -1.0, 0.5, 0.4, 0.3], [1, 1, 2, 3]),
            &device,
        );
        let hard = hard_one_hot(scores)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(hard, vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(temperature(0.5, 0.03, 0, 100), 0.5);
        assert!((temperature(0.5, 0.03, 99, 100) - 0.03).abs() < 1e-7);
        assert!((temperature(0.5, 0.03, 1000, 100) - 0.03).abs() < 1e-7);
    }

    #[test]
    fn edge_selector_trains_through_the_straight_through_estimator() {
        let device = cpu_device().autodiff();
        device.seed(5);
        let config = GstConfig {
            edge_heads: 2,
            ..GstConfig::default()
        };
        let m = config.init(&device);
        let batch = GstBatch::from_observed(&scene(9, 0.0), &device);
        let mut rng = crate::sim::seeds::rng_from(1, 0);
        let out = m.forward(
            &batch,
            Some(GumbelSampling {
                rng: &mut rng,
                tau: 0.5,
            }),
        );
        let loss = out.positions.clone().sum();
        let grads = loss.backward();
        let edges = m.spatial.edges.as_ref().unwrap();
        let g = edges
            .query
            .weight
            .val()
            .grad(&grads)
            .expect("the edge selector gets a gradient");
        let g = g.into_data().try_to_vec::<f32>().unwrap();
        assert!(g.iter().any(|v| *v != 0.0) && g.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn save_then_load_gives_identical_outputs() {
        let (m, device) = model(2, 6);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.bpk");
        save_model(&m, &path).unwrap();
        let config = GstConfig {
            edge_heads: 2,
            ..GstConfig::default()
        };
        let loaded = load_model(&config, &path, &device).unwrap();
        let obs = scene(9, 0.0);
        assert_eq!(predict(&m, &device, &obs), predict(&loaded, &device, &obs));
        let wrong = GstConfig {
            embed_dim: 32,
            heads: 4,
            ..GstConfig::default()
        };
        let err = load_model(&wrong, &path, &device).unwrap_err().to_string();
        assert!(err.contains("do not fit") && err.contains("m.bpk"), "{err}");
        let err = load_model(&config, &dir.path().join("missing.bpk"), &device)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("not found") && err.contains("missing.bpk"),
            "{err}"
        );
    }

    /// Held-out windows that no training run used (the test seed stream).
    fn held_out_windows(episodes: u64) -> WindowSet {
        let config = crate::config::Config::default();
        let mut set = WindowSet::empty(config.sim.human_count);
        for i in 0..episodes {
            let seed = crate::sim::seeds::episode_seed(crate::sim::seeds::SeedPurpose::Test, 77, i);
            set.append(crate::predict::data::episode_windows(&config, seed, 3));
        }
        set
    }

    /// On held-out windows the shipped model beats constant velocity both in its means (lower
    /// ADE) and as a probabilistic predictor (lower NLL), and meets the absolute accuracy
    /// targets (ADE ≤ 0.15 m, FDE ≤ 0.30 m).
    #[test]
    fn shipped_weights_beat_constant_velocity_in_ade_and_nll_on_held_out_windows() {
        let config = crate::config::Config::default();
        let mut pc = config.predictor.clone();
        pc.weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(&pc.weights);
        let mut gst = GstPredictor::load(&pc).expect("shipped weights load");
        let set = held_out_windows(30);
        let g = crate::predict::train::evaluate(&mut gst, &set, 128).unwrap();
        let cv = crate::predict::train::evaluate(
            &mut ConstantVelocity::new(pc.const_vel_sigma),
            &set,
            128,
        )
        .unwrap();
        assert!(
            g.ade_m < cv.ade_m,
            "GST ADE {} vs constant velocity {}",
            g.ade_m,
            cv.ade_m
        );
        assert!(
            g.nll < cv.nll,
            "GST NLL {} vs constant velocity {}",
            g.nll,
            cv.nll
        );
        assert!(
            g.ade_m <= 0.15 && g.fde_m <= 0.30,
            "ADE {} FDE {}",
            g.ade_m,
            g.fde_m
        );
    }
}
