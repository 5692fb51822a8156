//! Bayes-by-Backprop linear layers (SPEC §6.1; Blundell et al. 2015).
//!
//! Weights are w = μ + softplus(ρ) ⊙ ε. The noise ε is drawn by the caller from its own seeded
//! generator and uploaded ([`BayesNoise`]), so that (a) runs are reproducible and (b) the
//! weights that produced an action are exactly the weights under which PPO later evaluates
//! that action (the caller stores the noise with the rollout). Without noise the layer uses its
//! mean weights (evaluation).
//!
//! The complexity cost log q(w | θ) − log p(w) of one sample is returned for the loss; the
//! prior is a scale mixture π·N(0, σ1²) + (1 − π)·N(0, σ2²) (SPEC: π = 0.5, σ1 = 1, σ2 = e⁻⁶),
//! evaluated with log-sum-exp so the narrow component never underflows, or a Gaussian.

use burn::module::{Module, Param};
use burn::prelude::*;
use rand::Rng;
use rand_distr::StandardNormal;

use super::tensor;

/// ln(2π).
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The prior over every weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BayesPrior {
    ScaleMixture { pi: f64, sigma1: f64, sigma2: f64 },
    Gaussian { sigma: f64 },
}

impl Default for BayesPrior {
    fn default() -> Self {
        BayesPrior::ScaleMixture {
            pi: 0.5,
            sigma1: 1.0,
            sigma2: (-6.0f64).exp(),
        }
    }
}

impl BayesPrior {
    pub fn from_config(c: &crate::config::BayesConfig) -> Self {
        match c.prior {
            crate::config::PriorKind::ScaleMixture => BayesPrior::ScaleMixture {
                pi: c.prior_pi,
                sigma1: c.prior_sigma1,
                sigma2: c.prior_sigma2,
            },
            crate::config::PriorKind::Gaussian => BayesPrior::Gaussian {
                sigma: c.prior_sigma,
            },
        }
    }
}

#[derive(Module, Debug)]
pub struct BayesLinear {
    /// `[in, out]`.
    pub weight_mu: Param<Tensor<2>>,
    pub weight_rho: Param<Tensor<2>>,
    /// `[out]`.
    pub bias_mu: Param<Tensor<1>>,
    pub bias_rho: Param<Tensor<1>>,
}

/// One sample of standard-normal noise for a [`BayesLinear`] layer.
#[derive(Debug, Clone)]
pub struct BayesNoise {
    pub weight: Tensor<2>,
    pub bias: Tensor<1>,
}

impl BayesLinear {
    /// Means uniform in ±1/√in (from the device's generator; re-seed with
    /// [`super::seeded_init`]), ρ = `rho_init` everywhere (softplus(−5) ≈ 0.0067).
    pub fn new(input: usize, output: usize, rho_init: f64, device: &Device) -> Self {
        let bound = 1.0 / (input.max(1) as f64).sqrt();
        let uniform = burn::tensor::Distribution::Uniform(-bound, bound);
        BayesLinear {
            weight_mu: Param::from_tensor(Tensor::random([input, output], uniform, device)),
            weight_rho: Param::from_tensor(Tensor::zeros([input, output], device) + rho_init),
            bias_mu: Param::from_tensor(Tensor::random([output], uniform, device)),
            bias_rho: Param::from_tensor(Tensor::zeros([output], device) + rho_init),
        }
    }

    pub fn dims(&self) -> [usize; 2] {
        self.weight_mu.val().dims()
    }

    /// Standard-normal noise for this layer from `rng`.
    pub fn draw_noise(&self, rng: &mut impl Rng, device: &Device) -> BayesNoise {
        let (weight, bias) = self.sample_noise(rng);
        self.noise_from(weight, bias, device)
    }

    /// Standard-normal noise values from `rng`, kept on the host: weights `[in·out]` (row
    /// major), then biases `[out]`.
    pub fn sample_noise(&self, rng: &mut impl Rng) -> (Vec<f32>, Vec<f32>) {
        let [i, o] = self.dims();
        let mut draw =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.sample(StandardNormal)).collect() };
        let weight = draw(i * o);
        (weight, draw(o))
    }

    /// Uploads noise values of [`BayesLinear::sample_noise`]'s layout to `device`.
    pub fn noise_from(&self, weight: Vec<f32>, bias: Vec<f32>, device: &Device) -> BayesNoise {
        let [i, o] = self.dims();
        BayesNoise {
            weight: tensor(weight, [i, o], device),
            bias: tensor(bias, [o], device),
        }
    }

    /// The weights of one sample (or the means without noise).
    pub fn weights(&self, noise: Option<&BayesNoise>) -> (Tensor<2>, Tensor<1>) {
        match noise {
            None => (self.weight_mu.val(), self.bias_mu.val()),
            Some(n) => {
                let [o] = self.bias_mu.val().dims();
                let bias_sigma = softplus(self.bias_rho.val().reshape([1, o])).reshape([o]);
                (
                    self.weight_mu.val() + softplus(self.weight_rho.val()) * n.weight.clone(),
                    self.bias_mu.val() + bias_sigma * n.bias.clone(),
                )
            }
        }
    }

    /// `x [B, in]` → `[B, out]` under the sampled (or mean) weights.
    pub fn forward(&self, x: Tensor<2>, noise: Option<&BayesNoise>) -> Tensor<2> {
        let (w, b) = self.weights(noise);
        let out = b.dims()[0];
        x.matmul(w) + b.reshape([1, out])
    }

    /// log q(w | θ) − log p(w) of the sample `noise` (a scalar tensor).
    pub fn complexity_cost(&self, noise: &BayesNoise, prior: BayesPrior) -> Tensor<1> {
        let (w, b) = self.weights(Some(noise));
        let log_q = |rho: Tensor<2>, eps: Tensor<2>| -> Tensor<1> {
            // ln N(w; μ, σ²) with (w − μ)/σ = ε.
            (softplus(rho).log().neg() - eps.clone() * eps * 0.5 - 0.5 * LN_2PI).sum()
        };
        let [o] = b.dims();
        let q = log_q(self.weight_rho.val(), noise.weight.clone())
            + log_q(
                self.bias_rho.val().reshape([1, o]),
                noise.bias.clone().reshape([1, o]),
            );
        let p = log_prior(w, prior) + log_prior(b.reshape([1, o]), prior);
        q - p
    }
}

fn softplus(x: Tensor<2>) -> Tensor<2> {
    // ln(1 + eˣ), stable for large x: max(x, 0) + ln(1 + e^−|x|), with log1p so that a very
    // negative ρ still gives σ > 0 in f32 (ln(1 + 2·10⁻⁹) rounds to 0).
    x.clone().clamp_min(0.0) + x.abs().neg().exp().log1p()
}

/// Σ ln p(w) over all entries.
pub fn log_prior(w: Tensor<2>, prior: BayesPrior) -> Tensor<1> {
    let gauss = |w: Tensor<2>, sigma: f64| -> Tensor<2> {
        (w.clone() * w) * (-0.5 / (sigma * sigma)) - (sigma.ln() + 0.5 * LN_2PI)
    };
    match prior {
        BayesPrior::Gaussian { sigma } => gauss(w, sigma).sum(),
        BayesPrior::ScaleMixture { pi, sigma1, sigma2 } => {
            let a = gauss(w.clone(), sigma1) + pi.ln();
            let b = gauss(w, sigma2) + (1.0 - pi).ln();
            let m = a.clone().max_pair(b.clone());
            (m.clone() + ((a - m.clone()).exp() + (b - m).exp()).log()).sum()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::seeds::rng_from;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn sampled_weights_are_mean_plus_softplus_rho_times_noise() {
        let dev = Device::flex();
        let layer = BayesLinear::new(3, 2, -1.0, &dev);
        let noise = layer.draw_noise(&mut rng_from(1, 2), &dev);
        let (w, _) = layer.weights(Some(&noise));
        let mu = values(layer.weight_mu.val());
        let eps = values(noise.weight.clone());
        let sp = (1.0f64 + (-1.0f64).exp()).ln() as f32;
        for ((w, m), e) in values(w).iter().zip(&mu).zip(&eps) {
            assert!((w - (m + sp * e)).abs() < 1e-6);
        }
        // Without noise: the mean weights, so the forward is an ordinary linear layer.
        let x = tensor(vec![1.0, -2.0, 0.5], [1, 3], &dev);
        let mean = values(layer.forward(x.clone(), None));
        let (wm, bm) = (mu, values(layer.bias_mu.val()));
        for j in 0..2 {
            let e = bm[j] + wm[j] - 2.0 * wm[2 + j] + 0.5 * wm[4 + j];
            assert!((mean[j] - e).abs() < 1e-5);
        }
        // The same generator state gives the same sample.
        let again = layer.draw_noise(&mut rng_from(1, 2), &dev);
        assert_eq!(values(noise.weight), values(again.weight));
    }

    #[test]
    fn complexity_cost_matches_the_densities_computed_by_hand() {
        let dev = Device::flex();
        let layer = BayesLinear::new(2, 1, -2.0, &dev);
        let noise = layer.draw_noise(&mut rng_from(3, 4), &dev);
        let (w, b) = layer.weights(Some(&noise));
        let ws: Vec<f64> = values(w)
            .into_iter()
            .chain(values(b))
            .map(f64::from)
            .collect();
        let eps: Vec<f64> = values(noise.weight.clone())
            .into_iter()
            .chain(values(noise.bias.clone()))
            .map(f64::from)
            .collect();
        let sigma = (1.0f64 + (-2.0f64).exp()).ln();
        let ln_n = |x: f64, s: f64| -0.5 * (x / s).powi(2) - s.ln() - 0.5 * LN_2PI;
        let log_q: f64 = eps
            .iter()
            .map(|e| -sigma.ln() - 0.5 * e * e - 0.5 * LN_2PI)
            .sum();
        let s2 = (-6.0f64).exp();
        let log_p: f64 = ws
            .iter()
            .map(|&x| (0.5 * ln_n(x, 1.0).exp() + 0.5 * ln_n(x, s2).exp()).ln())
            .sum();
        let got = f64::from(
            layer
                .complexity_cost(&noise, BayesPrior::default())
                .into_scalar::<f32>(),
        );
        assert!(
            (got - (log_q - log_p)).abs() < 1e-3,
            "{got} vs {}",
            log_q - log_p
        );
        let g = f64::from(
            layer
                .complexity_cost(&noise, BayesPrior::Gaussian { sigma: 0.5 })
                .into_scalar::<f32>(),
        );
        let log_pg: f64 = ws.iter().map(|&x| ln_n(x, 0.5)).sum();
        assert!((g - (log_q - log_pg)).abs() < 1e-3);
    }

    #[test]
    fn mixture_prior_stays_finite_far_outside_the_narrow_component() {
        let dev = Device::flex();
        let w = tensor(vec![0.0, 0.5, 3.0], [1, 3], &dev);
        let lp = f64::from(log_prior(w, BayesPrior::default()).into_scalar::<f32>());
        // At 0.5 and 3.0 the σ2 = e⁻⁶ component underflows in f32; log-sum-exp keeps the
        // broad one.
        let broad = |x: f64| (0.5f64).ln() - 0.5 * x * x - 0.5 * LN_2PI;
        let narrow0 = (0.5f64).ln() + 6.0 - 0.5 * LN_2PI;
        let at0 = (broad(0.0).exp() + narrow0.exp()).ln();
        let expected = at0 + broad(0.5) + broad(3.0);
        assert!(
            lp.is_finite() && (lp - expected).abs() < 1e-3,
            "{lp} vs {expected}"
        );
    }

    #[test]
    fn seeded_init_reseeds_the_means_and_keeps_rho() {
        let make = |burn_seed: u64| {
            let dev = Device::flex();
            dev.seed(burn_seed);
            super::super::seeded_init(BayesLinear::new(3, 2, -4.0, &dev), 7)
        };
        let (a, b) = (make(1), make(2));
        assert_eq!(values(a.weight_mu.val()), values(b.weight_mu.val()));
        assert_eq!(values(a.bias_mu.val()), values(b.bias_mu.val()));
        assert!(values(a.weight_rho.val()).iter().all(|&r| r == -4.0));
        assert!(values(a.bias_rho.val()).iter().all(|&r| r == -4.0));
    }

    #[test]
    fn gradients_reach_the_noise_scale() {
        let dev = Device::flex().autodiff();
        let layer = BayesLinear::new(2, 2, -3.0, &dev);
        let noise = layer.draw_noise(&mut rng_from(5, 6), &dev);
        let y = layer.forward(tensor(vec![1.0, 1.0], [1, 2], &dev), Some(&noise));
        let loss = y.sum() + layer.complexity_cost(&noise, BayesPrior::default());
        let grads = loss.backward();
        let g = layer
            .weight_rho
            .val()
            .grad(&grads)
            .expect("ρ has a gradient");
        assert!(values(g).iter().any(|v| v.abs() > 0.0));
        let g = layer
            .weight_mu
            .val()
            .grad(&grads)
            .expect("μ has a gradient");
        assert!(values(g).iter().all(|v| v.abs() > 0.0));
    }

    #[test]
    fn sigma_is_positive_even_for_very_negative_rho() {
        let dev = Device::flex();
        for rho in [-30.0, -20.0, -5.0, 0.0, 20.0] {
            let sigma = values(softplus(tensor(vec![rho as f32], [1, 1], &dev)))[0];
            assert!(sigma > 0.0 && sigma.is_finite(), "ρ = {rho}: σ = {sigma}");
            let expected = (1.0f64 + f64::from(rho as f32).exp()).ln();
            assert!((f64::from(sigma) - expected).abs() <= 1e-6 * expected.max(1.0));
        }
        // The complexity cost stays finite there too.
        let layer = BayesLinear::new(3, 2, -30.0, &dev);
        let noise = layer.draw_noise(&mut rng_from(1, 1), &dev);
        let c = layer.complexity_cost(&noise, BayesPrior::Gaussian { sigma: 1.0 });
        assert!(c.into_scalar::<f32>().is_finite());
    }

    #[test]
    fn complexity_cost_averages_to_the_closed_form_gaussian_kl() {
        let dev = Device::flex();
        dev.seed(3);
        let layer = super::super::seeded_init(BayesLinear::new(4, 3, -1.0, &dev), 11);
        let prior = 0.5f64;
        let sigma = (1.0f64 + (-1.0f64).exp()).ln();
        let mus: Vec<f64> = values(layer.weight_mu.val())
            .into_iter()
            .chain(values(layer.bias_mu.val()))
            .map(f64::from)
            .collect();
        // KL(N(μ, σ²) ‖ N(0, σp²)) summed over the 15 parameters.
        let kl: f64 = mus
            .iter()
            .map(|m| (prior / sigma).ln() + (sigma * sigma + m * m) / (2.0 * prior * prior) - 0.5)
            .sum();
        let mut rng = rng_from(9, 9);
        let n = 2000;
        let mean = (0..n)
            .map(|_| {
                let noise = layer.draw_noise(&mut rng, &dev);
                let c = layer.complexity_cost(&noise, BayesPrior::Gaussian { sigma: prior });
                f64::from(c.into_scalar::<f32>())
            })
            .sum::<f64>()
            / f64::from(n);
        // One sample's cost has a standard deviation of ≈ 2 here: 0.2 is ≈ 4 standard errors.
        assert!((mean - kl).abs() < 0.2, "MC {mean} vs closed form {kl}");
    }
}
