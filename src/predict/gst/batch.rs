//! Tensor conversion, in one place: a plain-Rust batch of observed scenes into the network's
//! input tensors, and the network's output back into predictions; and the training loss.

use anyhow::Result;
use burn::prelude::*;

use super::{DISPLACEMENT_UNIT, POSITION_UNIT};
use crate::predict::{HORIZON, OBS_LEN, ObservationWindows, Prediction};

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
    pub fn from_observed(obs: &ObservationWindows, device: &Device) -> Self {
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
