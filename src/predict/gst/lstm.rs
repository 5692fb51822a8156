//! The temporal LSTM cell, as burn tensors for training and as plain `f32` loops for cached
//! single-scene inference (bit-identical to the tensor cell).

use anyhow::Result;
use burn::module::Module;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

/// LSTM cell over the spatial features.
#[derive(Module, Debug)]
pub struct LstmCell {
    pub(super) input: Linear,
    pub(super) hidden: Linear,
    pub(super) dim: usize,
}

/// tanh(x) as 2σ(2x) − 1: flex evaluates `tanh` element by element with libm's `tanhf`,
/// several times the cost of the `expf` in its sigmoid (docs/performance.md).
/// The identity is exact in real arithmetic; in f32 it differs from `tanhf` by ≲ 1e-7 absolute.
pub(super) fn tanh_via_sigmoid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    sigmoid(x * 2.0) * 2.0 - 1.0
}

impl LstmCell {
    /// The input half of the gate pre-activations, `W_x x + b` `[S, N, 4·dim]`: it depends on
    /// the step's input alone, so [`GstPredictor::predict_next`] keeps it between calls.
    pub(super) fn input_gates(&self, x: Tensor<3>) -> Tensor<3> {
        self.input.forward(x)
    }

    /// One step from the input gates; `scale` `[1, 1, 4·dim]` is 1 on the i, f, o blocks and 2
    /// on the cell candidate's, so that one sigmoid serves all four (tanh(x) = 2σ(2x) − 1).
    pub(super) fn recur(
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
    pub(super) fn gate_scale(&self, device: &Device) -> Tensor<3> {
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
pub(super) enum CellMath {
    /// burn tensor operations: differentiable (predictor training).
    Tensors,
    /// One plain-Rust loop over the gate pre-activations, for inference: bit-identical to
    /// `Tensors` (the same `sigmoid` formula, the same `expf`, no fused multiply-adds), but one
    /// pass instead of ≈ 14 tensor operations that each allocate and sweep the state
    /// (docs/performance.md).
    Host,
}

/// flex's `sigmoid` element function (burn-flex 0.22.1), so the host cell matches it bit for
/// bit.
#[inline]
pub(super) fn sigmoid_f32(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// The LSTM state of an inference pass held as plain vectors `[S·N, dim]`, with `h` also as
/// the tensor the next step's hidden projection and the output head read.
pub(super) struct HostLstmState {
    pub(super) h: Vec<f32>,
    pub(super) c: Vec<f32>,
    pub(super) h_tensor: Tensor<3>,
}

impl HostLstmState {
    pub(super) fn zeros(s: usize, n: usize, d: usize, device: &Device) -> Self {
        HostLstmState {
            h: vec![0.0; s * n * d],
            c: vec![0.0; s * n * d],
            h_tensor: Tensor::<3>::zeros([s, n, d], device),
        }
    }

    /// One LSTM step of [`LstmCell::recur`] for the rows (scene·human) with `active(row)`;
    /// the others keep their state, as `mask_where(frozen, ·)` does.
    pub(super) fn recur(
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
pub(super) enum LstmState {
    Tensors {
        h: Tensor<3>,
        c: Tensor<3>,
        /// [`LstmCell::gate_scale`], built once per pass.
        scale: Tensor<3>,
    },
    Host(HostLstmState),
}

impl LstmState {
    pub(super) fn zeros(
        math: CellMath,
        cell: &LstmCell,
        s: usize,
        n: usize,
        device: &Device,
    ) -> Self {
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
    pub(super) fn hidden(&self) -> &Tensor<3> {
        match self {
            LstmState::Tensors { h, .. } => h,
            LstmState::Host(host) => &host.h_tensor,
        }
    }

    /// One LSTM step from a step's input gates for the active rows (scene·human) only; the
    /// others keep their state. The two forms of the same mask: `frozen` (true where a row
    /// keeps its state, `[S, N, dim]`) is built only by the tensor form, `active(row)` read
    /// only by the host form.
    pub(super) fn recur(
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
