//! Network building blocks shared by the learned policies (SPEC §6), in burn: MLPs, masked
//! multi-head attention (self and cross, the seed's equations (2)–(5)), a GRU step with
//! episode-reset masks, and the diagonal-Gaussian policy's log-probability and entropy.
//!
//! Masks are float tensors of 1 (present) and 0 (absent). A masked key gets zero attention
//! weight *exactly* (its logit is pushed to −10⁹ and the weights are multiplied by the mask), so
//! whatever a masked slot holds never reaches the output; a query with no present key
//! attends to nothing and gets a zero vector.

pub mod bayes;

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid, softmax};

/// Logit given to masked attention entries.
const MASKED_LOGIT: f64 = -1e9;

/// Activation between MLP layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Relu,
    Tanh,
}

/// Fully connected layers with an activation after every layer except, optionally, the last.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    /// tanh when true, ReLU otherwise (a plain flag: burn modules hold plain fields).
    tanh: bool,
    activate_last: bool,
}

impl Mlp {
    /// `widths = [in, h1, …, out]`.
    pub fn new(
        widths: &[usize],
        activation: Activation,
        activate_last: bool,
        device: &Device,
    ) -> Self {
        assert!(widths.len() >= 2, "an MLP needs input and output widths");
        Mlp {
            layers: widths
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).init(device))
                .collect(),
            tanh: activation == Activation::Tanh,
            activate_last,
        }
    }

    /// Applies the MLP to the last dimension of `x` (any rank ≥ 2 is flattened to 2 first).
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        on_rows(x, |mut h| {
            let n = self.layers.len();
            for (i, layer) in self.layers.iter().enumerate() {
                h = layer.forward(h);
                if i + 1 < n || self.activate_last {
                    h = if self.tanh { h.tanh() } else { relu(h) };
                }
            }
            h
        })
    }
}

/// `layer` applied to the last dimension of `x`, with every leading dimension flattened into
/// the rows of one 2-D matmul. Why: burn keeps a 3-D input `[B, N, in]` as B small batched
/// matmuls against the broadcast weight when N does not fill its row tiles, and the weight's
/// gradient is then B products `[in, N] × [N, out]` summed afterwards; one `[B·N, in]` matmul
/// is much faster (docs/performance.md).
pub fn linear_rows<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    on_rows(x, |rows| layer.forward(rows))
}

/// `f` applied to `x` with every leading dimension flattened into rows `[R, last]`; the
/// result's rows are unflattened back, its last dimension as `f` made it.
fn on_rows<const D: usize>(x: Tensor<D>, f: impl FnOnce(Tensor<2>) -> Tensor<2>) -> Tensor<D> {
    let dims = x.dims();
    let rows: usize = dims[..D - 1].iter().product();
    let y = f(x.reshape([rows, dims[D - 1]]));
    let mut shape = dims;
    shape[D - 1] = y.dims()[1];
    y.reshape(shape)
}

/// Multi-head attention of queries `[B, Q, Dq]` over keys/values `[B, N, Dk]`, with a key mask
/// `[B, N]`. Self-attention passes the same tensor twice.
#[derive(Module, Debug)]
pub struct MultiHeadAttention {
    query: Linear,
    key: Linear,
    value: Linear,
    out: Linear,
    heads: usize,
}

impl MultiHeadAttention {
    /// `query_dim` and `key_dim` are the input widths; `model_dim` (divisible by `heads`) the
    /// width of queries, keys and values; `out_dim` the output width.
    pub fn new(
        query_dim: usize,
        key_dim: usize,
        model_dim: usize,
        out_dim: usize,
        heads: usize,
        device: &Device,
    ) -> Self {
        assert!(
            model_dim.is_multiple_of(heads),
            "heads must divide the width"
        );
        MultiHeadAttention {
            query: LinearConfig::new(query_dim, model_dim).init(device),
            key: LinearConfig::new(key_dim, model_dim).init(device),
            value: LinearConfig::new(key_dim, model_dim).init(device),
            out: LinearConfig::new(model_dim, out_dim).init(device),
            heads,
        }
    }

    /// `[B, Q, out]`: for each query, the attention-weighted values of the present keys.
    pub fn forward(&self, queries: Tensor<3>, keys: Tensor<3>, key_mask: Tensor<2>) -> Tensor<3> {
        let [b, q, _] = queries.dims();
        let [_, n, _] = keys.dims();
        let h = self.heads;
        let q_proj = linear_rows(&self.query, queries);
        let d = q_proj.dims()[2];
        let dh = d / h;
        let split = |t: Tensor<3>, len: usize| t.reshape([b, len, h, dh]).swap_dims(1, 2);
        let qh = split(q_proj, q);
        let kh = split(linear_rows(&self.key, keys.clone()), n);
        let vh = split(linear_rows(&self.value, keys), n);
        let weights = masked_softmax(qh.matmul(kh.swap_dims(2, 3)) / (dh as f64).sqrt(), key_mask);
        let mixed = weights.matmul(vh).swap_dims(1, 2).reshape([b, q, d]);
        linear_rows(&self.out, mixed)
    }
}

/// Softmax over the last dimension of `[B, H, Q, N]` scores restricted to keys with
/// `mask [B, N]` = 1; a row with no present key becomes all zeros.
pub fn masked_softmax(scores: Tensor<4>, mask: Tensor<2>) -> Tensor<4> {
    let [b, _, _, n] = scores.dims();
    let m = mask.reshape([b, 1, 1, n]);
    let bias = (m.clone().neg() + 1.0) * MASKED_LOGIT;
    softmax(scores + bias, 3) * m
}

/// Single-head additive-free attention pooling as in CrowdNav++'s robot–human attention:
/// a query vector `[B, Dq]` scores keys `[B, N, Dk]` through learned projections of width
/// `attn_dim`, and the output is the weighted sum of `values [B, N, Dv]` over present keys.
#[derive(Module, Debug)]
pub struct AttentionPool {
    query: Linear,
    key: Linear,
    attn_dim: usize,
}

impl AttentionPool {
    pub fn new(query_dim: usize, key_dim: usize, attn_dim: usize, device: &Device) -> Self {
        AttentionPool {
            query: LinearConfig::new(query_dim, attn_dim).init(device),
            key: LinearConfig::new(key_dim, attn_dim).init(device),
            attn_dim,
        }
    }

    /// `[B, Dv]` pooled values and the weights `[B, N]`.
    pub fn forward(
        &self,
        query: Tensor<2>,
        keys: Tensor<3>,
        values: Tensor<3>,
        mask: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let [b, n, _] = keys.dims();
        let q = self.query.forward(query).unsqueeze_dim::<3>(1); // [B, 1, A]
        let k = linear_rows(&self.key, keys); // [B, N, A]
        let scores = q.matmul(k.swap_dims(1, 2)) / (self.attn_dim as f64).sqrt(); // [B, 1, N]
        let w = masked_softmax(scores.unsqueeze_dim::<4>(1), mask).reshape([b, 1, n]);
        let dv = values.dims()[2];
        let pooled = w.clone().matmul(values).reshape([b, dv]);
        (pooled, w.reshape([b, n]))
    }
}

/// GRU cell (PyTorch's gate equations): r = σ(W_ir x + W_hr h), z = σ(W_iz x + W_hz h),
/// n = tanh(W_in x + r ⊙ W_hn h), h' = (1 − z) ⊙ n + z ⊙ h.
#[derive(Module, Debug)]
pub struct GruCell {
    input: Linear,
    hidden: Linear,
    dim: usize,
}

impl GruCell {
    pub fn new(input_dim: usize, dim: usize, device: &Device) -> Self {
        GruCell {
            input: LinearConfig::new(input_dim, 3 * dim).init(device),
            hidden: LinearConfig::new(dim, 3 * dim).init(device),
            dim,
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The input projections `[R, 3·dim]` of many rows at once (one matmul for a whole
    /// sequence instead of one per step).
    pub fn project_input(&self, x: Tensor<2>) -> Tensor<2> {
        self.input.forward(x)
    }

    /// One step from pre-projected inputs `gi [B, 3·dim]` (see [`GruCell::project_input`]).
    pub fn step_projected(&self, gi: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let d = self.dim;
        let gh = self.hidden.forward(h.clone());
        let rz = sigmoid(gi.clone().narrow(1, 0, 2 * d) + gh.clone().narrow(1, 0, 2 * d));
        let r = rz.clone().narrow(1, 0, d);
        let z = rz.narrow(1, d, d);
        let n = (gi.narrow(1, 2 * d, d) + r * gh.narrow(1, 2 * d, d)).tanh();
        // (1 − z)·n + z·h = n + z·(h − n)
        n.clone() + z * (h - n)
    }

    /// One step for `[B, in]` inputs and `[B, dim]` states.
    pub fn forward(&self, x: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        self.step_projected(self.project_input(x), h)
    }

    /// One step whose incoming state is first zeroed where `continuing [B]` is 0 (an episode
    /// started at this step).
    pub fn forward_with_reset(
        &self,
        x: Tensor<2>,
        h: Tensor<2>,
        continuing: Tensor<1>,
    ) -> Tensor<2> {
        let [b] = continuing.dims();
        self.forward(x, h * continuing.reshape([b, 1]))
    }
}

/// ln(2π).
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Log-density `[B]` of `actions [B, A]` under independent Gaussians with `mean [B, A]` and a
/// state-independent `log_std [A]`.
pub fn gaussian_log_prob(mean: Tensor<2>, log_std: Tensor<1>, actions: Tensor<2>) -> Tensor<1> {
    let [b, a] = mean.dims();
    let ls = log_std.reshape([1, a]);
    let z = (actions - mean) / ls.clone().exp();
    let per_dim = (z.clone() * z) * -0.5 - ls - 0.5 * LN_2PI;
    per_dim.sum_dim(1).reshape([b])
}

/// Entropy of that Gaussian (independent of the mean): Σ (½ ln(2πe) + log σ).
pub fn gaussian_entropy(log_std: Tensor<1>) -> Tensor<1> {
    (log_std + 0.5 * (LN_2PI + 1.0)).sum()
}

/// The same log-density in plain Rust, for the rollout (where the action is sampled).
pub fn gaussian_log_prob_f32(mean: &[f32], log_std: &[f32], action: &[f32]) -> f32 {
    mean.iter()
        .zip(log_std)
        .zip(action)
        .map(|((m, ls), a)| {
            let z = (a - m) / ls.exp();
            -0.5 * z * z - ls - 0.5 * LN_2PI as f32
        })
        .sum()
}

/// The burn device for `kind`, or an error saying how to get it.
pub fn compute_device(kind: crate::config::ComputeDevice) -> anyhow::Result<Device> {
    match kind {
        crate::config::ComputeDevice::Cpu => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        crate::config::ComputeDevice::Cuda => Ok(Device::cuda(0)),
        #[cfg(not(feature = "cuda"))]
        crate::config::ComputeDevice::Cuda => anyhow::bail!(
            "train.device = \"cuda\" needs a build with CUDA support: \
             cargo build --release --features cuda"
        ),
    }
}

/// Re-initialises every linear layer of `module` from a generator seeded with `seed`: weights
/// `[fan_in, fan_out]` and biases uniform in ±1/√fan_in (burn's default Linear
/// initialisation; for Bayes-by-Backprop layers their means). Other parameters (a log-std
/// initialised to 0, the ρ of Bayesian layers) keep their values.
///
/// Why: burn draws initial weights from one process-wide generator, which concurrent work in
/// the same process (tests run in parallel) also draws from, so `device.seed` alone does not
/// make initial weights a function of the seed.
pub fn seeded_init<M: Module>(module: M, seed: u64) -> M {
    let mut mapper = SeededInit {
        rng: crate::sim::seeds::rng_from(seed, 0x696e_6974),
        path: Vec::new(),
        fan_in: 1,
    };
    module.map(&mut mapper)
}

struct SeededInit {
    rng: rand_chacha::ChaCha8Rng,
    path: Vec<String>,
    fan_in: usize,
}

impl burn::module::ModuleMapper for SeededInit {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(
        &mut self,
        param: burn::module::Param<Tensor<D>>,
    ) -> burn::module::Param<Tensor<D>> {
        use rand::Rng;
        let name = self.path.last().cloned().unwrap_or_default();
        param.map(|t| {
            let dims = t.dims();
            let fan_in = match (D, name.as_str()) {
                (2, "weight" | "weight_mu") => dims[0],
                (1, "bias" | "bias_mu") => self.fan_in,
                _ => return t,
            };
            self.fan_in = fan_in;
            let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
            let n: usize = dims.iter().product();
            let values: Vec<f32> = (0..n)
                .map(|_| self.rng.random_range(-bound..=bound))
                .collect();
            let fresh = Tensor::<D>::from_data(TensorData::new(values, dims), &t.device());
            if t.is_require_grad() {
                fresh.require_grad()
            } else {
                fresh
            }
        })
    }
}

/// Uploads a plain vector as a tensor of the given shape.
pub fn tensor<const D: usize>(data: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device() -> Device {
        let d = Device::flex();
        d.seed(7);
        d
    }

    fn values(t: Tensor<3>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn masked_keys_change_nothing_in_attention() {
        let dev = device();
        let mha = MultiHeadAttention::new(4, 4, 8, 6, 2, &dev);
        let mut keys = vec![0.3f32; 2 * 3 * 4];
        for (i, k) in keys.iter_mut().enumerate() {
            *k = (i as f32 * 0.37).sin();
        }
        let mask = tensor(vec![1.0, 0.0, 1.0, 0.0, 0.0, 0.0], [2, 3], &dev);
        let a = values(mha.forward(
            tensor(keys.clone(), [2, 3, 4], &dev),
            tensor(keys.clone(), [2, 3, 4], &dev),
            mask.clone(),
        ));
        // Change the masked key of scene 0 (slot 1) and every key of scene 1.
        let mut changed = keys.clone();
        for v in &mut changed[4..8] {
            *v += 5.0;
        }
        for v in &mut changed[12..] {
            *v -= 3.0;
        }
        let b = values(mha.forward(
            tensor(keys, [2, 3, 4], &dev),
            tensor(changed, [2, 3, 4], &dev),
            mask,
        ));
        // Scene 0's queries see only keys 0 and 2, which did not change.
        for i in 0..18 {
            assert!((a[i] - b[i]).abs() < 1e-6, "{i}: {} vs {}", a[i], b[i]);
        }
        // Scene 1 has no present key: its output is the output bias alone, whatever the keys.
        for i in 18..36 {
            assert!((a[i] - b[i]).abs() < 1e-6);
        }
    }

    #[test]
    fn attention_pool_weights_sum_to_one_over_present_keys_and_zero_without_any() {
        let dev = device();
        let pool = AttentionPool::new(3, 2, 4, &dev);
        let keys = tensor((0..12).map(|i| i as f32 * 0.1).collect(), [2, 3, 2], &dev);
        let (pooled, w) = pool.forward(
            tensor(vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [2, 3], &dev),
            keys.clone(),
            keys,
            tensor(vec![1.0, 0.0, 1.0, 0.0, 0.0, 0.0], [2, 3], &dev),
        );
        let w = w.into_data().try_to_vec::<f32>().unwrap();
        assert!((w[0] + w[2] - 1.0).abs() < 1e-6 && w[1] == 0.0);
        assert!(w[3..].iter().all(|&x| x == 0.0));
        let p = pooled.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(&p[2..], &[0.0, 0.0]);
    }

    #[test]
    fn gru_reset_forgets_the_previous_state() {
        let dev = device();
        let gru = GruCell::new(3, 5, &dev);
        let x = tensor(vec![0.5, -0.2, 0.1, 0.5, -0.2, 0.1], [2, 3], &dev);
        let h = tensor(
            (0..10).map(|i| i as f32 * 0.2 - 1.0).collect(),
            [2, 5],
            &dev,
        );
        let out = gru
            .forward_with_reset(x.clone(), h, tensor(vec![1.0, 0.0], [2], &dev))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let fresh = gru
            .forward(x, Tensor::zeros([2, 5], &dev))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(&out[5..], &fresh[5..], "reset row equals a fresh start");
        assert!(
            out[..5]
                .iter()
                .zip(&fresh[..5])
                .any(|(a, b)| (a - b).abs() > 1e-4),
            "kept row remembers"
        );
    }

    #[test]
    fn gaussian_log_prob_and_entropy_match_closed_forms() {
        let dev = device();
        let mean = [0.3f32, -0.5];
        let log_std = [0.2f32, -1.0];
        let action = [1.0f32, -0.2];
        let expected: f64 = (0..2)
            .map(|i| {
                let s = f64::from(log_std[i]).exp();
                let z = f64::from(action[i] - mean[i]) / s;
                -0.5 * z * z - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum();
        let lp = gaussian_log_prob(
            tensor(mean.to_vec(), [1, 2], &dev),
            tensor(log_std.to_vec(), [2], &dev),
            tensor(action.to_vec(), [1, 2], &dev),
        )
        .into_scalar::<f32>();
        assert!(
            (f64::from(lp) - expected).abs() < 1e-5,
            "{lp} vs {expected}"
        );
        let plain = gaussian_log_prob_f32(&mean, &log_std, &action);
        assert!((f64::from(plain) - expected).abs() < 1e-5);
        let h = gaussian_entropy(tensor(log_std.to_vec(), [2], &dev)).into_scalar::<f32>();
        let expected_h: f64 = log_std
            .iter()
            .map(|&ls| {
                0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + f64::from(ls)
            })
            .sum();
        assert!((f64::from(h) - expected_h).abs() < 1e-5);
    }

    #[test]
    fn seeded_init_depends_on_the_seed_only() {
        let make = |burn_seed: u64, seed: u64| {
            let dev = Device::flex();
            dev.seed(burn_seed);
            let m = seeded_init(Mlp::new(&[3, 4, 2], Activation::Relu, false, &dev), seed);
            m.forward(tensor(vec![0.5, -1.0, 2.0], [1, 3], &dev))
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        assert_eq!(
            make(1, 9),
            make(2, 9),
            "burn's generator leaked into the weights"
        );
        assert_ne!(make(1, 9), make(1, 10));
    }

    #[test]
    fn mlp_keeps_leading_dimensions() {
        let dev = device();
        let mlp = Mlp::new(&[3, 8, 2], Activation::Tanh, false, &dev);
        let y = mlp.forward(Tensor::<3>::zeros([4, 5, 3], &dev));
        assert_eq!(y.dims(), [4, 5, 2]);
    }
}
