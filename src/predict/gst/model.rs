//! The GST network: node embedding, the spatial attention layer with its optional Gumbel edge
//! selector, the temporal LSTM and the Gaussian head, and one forward step of it.

use anyhow::Result;
use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::GstConfig;
use crate::predict::{HORIZON, OBS_LEN};

use super::lstm::{CellMath, LstmCell, LstmState};
use super::{
    DISPLACEMENT_UNIT, GstBatch, GstOutput, LOG_SIGMA_OFFSET, LOG_SIGMA_RANGE, MASKED,
    POSITION_UNIT, RHO_MAX,
};

/// GST's edge selector: per edge head, query/key projections scoring every neighbour.
#[derive(Module, Debug)]
pub struct EdgeSelector {
    pub(crate) query: Linear,
    pub(super) key: Linear,
    pub(super) heads: usize,
    pub(super) head_dim: usize,
}

/// Pre-LN transformer encoder layer with masked multi-head attention over humans.
#[derive(Module, Debug)]
pub struct SpatialLayer {
    pub(super) norm_attn: LayerNorm,
    pub(super) query: Linear,
    pub(super) key: Linear,
    pub(super) value: Linear,
    pub(super) out: Linear,
    pub(super) norm_ff: LayerNorm,
    pub(super) ff_in: Linear,
    pub(super) ff_out: Linear,
    pub(super) heads: usize,
    pub(crate) edges: Option<EdgeSelector>,
}

#[derive(Module, Debug)]
pub struct GstModel {
    pub(crate) embed: Linear,
    pub(crate) spatial: SpatialLayer,
    pub(crate) lstm: LstmCell,
    pub(crate) head: Linear,
    /// When true the head's mean is a correction to the previous displacement (constant
    /// velocity plus a learned change) rather than the displacement itself.
    pub(super) residual: bool,
}

/// Gumbel noise and temperature for the edge selector during training.
pub struct GumbelSampling<'a> {
    pub rng: &'a mut ChaCha8Rng,
    pub tau: f32,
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
pub(super) fn allowed_keys(valid: &Tensor<2>, humans: usize, device: &Device) -> Tensor<3, Bool> {
    let eye = Tensor::<2>::eye(humans, device).unsqueeze_dim::<3>(0);
    let keys = valid.clone().unsqueeze_dim::<3>(1);
    (keys + eye).greater_elem(0.5)
}

/// Everything one recurrent step derives from its validity mask, built once per distinct mask
/// (four observed steps, one for all decoding steps) rather than once per layer call.
pub(super) struct StepMask {
    /// `[S, N, N]`: j may be attended to by i.
    pub(super) allowed: Tensor<3, Bool>,
    /// `[S, 1, N, N]`: 0 where allowed, a large negative logit elsewhere.
    pub(super) bias: Tensor<4>,
    /// `[S, N, D]`: humans whose LSTM state is carried over unchanged.
    pub(super) frozen: Tensor<3, Bool>,
}

impl StepMask {
    pub(super) fn new(valid: &Tensor<2>, state_dim: usize) -> Self {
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
pub(super) fn frozen(valid: &Tensor<2>, state_dim: usize) -> Tensor<3, Bool> {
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
    pub(super) fn select(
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
    pub(super) fn forward(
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

impl GstModel {
    /// An observed or decoded step's LSTM input gates: embed the displacements, mix among
    /// valid humans (the spatial layer), project.
    pub(super) fn input_gates(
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
    pub(super) fn observed_step(batch: &GstBatch, t: usize) -> (Tensor<3>, Tensor<2>) {
        let (s, n) = (batch.scenes, batch.humans);
        let features = batch.features.clone().narrow(2, t, 1).reshape([s, n, 4]);
        let valid = batch.valid.clone().narrow(2, t, 1).reshape([s, n]);
        (features, valid)
    }

    /// Observed step `t`'s LSTM input gates `[S, N, 4·lstm]`.
    pub(super) fn observed_input_gates(&self, batch: &GstBatch, t: usize) -> Tensor<3> {
        let (features, valid) = Self::observed_step(batch, t);
        self.input_gates(features, &StepMask::new(&valid, self.lstm.dim), None)
    }

    /// Observed step `t`'s LSTM input gates `[M, N, 4·lstm]` of `scenes` (M of them) of
    /// `batch` alone: attention never crosses scenes, so a scene's gates do not depend on the
    /// other scenes of its batch.
    pub(super) fn observed_input_gates_of(
        &self,
        batch: &GstBatch,
        t: usize,
        scenes: &[usize],
    ) -> Tensor<3> {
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
    pub(super) fn forward_from_gates(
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
