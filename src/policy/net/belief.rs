//! The belief branch of the belief-aided kinds (v_RB), and the Bayesian weight samples it acts under.

use burn::module::Module;
use burn::prelude::*;

use rand::Rng;

use super::SeqInput;
use crate::config::{NetWidths, PolicyKind};
use crate::nn::bayes::{BayesLinear, BayesNoise};
use crate::nn::{Activation, AttentionPool, Mlp, MultiHeadAttention};
use crate::policy::features::BELIEF_FEATURES;
use burn::tensor::activation::relu;

/// One weight sample ε ~ N(0, 1) for every Bayes-by-Backprop layer of a network, on the host
/// (so a rollout can keep it and the update can upload it to its own device).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WeightNoise {
    /// Per Bayesian layer: weight noise `[in·out]`, bias noise `[out]`.
    pub(super) layers: Vec<(Vec<f32>, Vec<f32>)>,
}

/// A [`WeightNoise`] uploaded to one device ([`ActorCritic::upload_noise`]).
#[derive(Debug, Clone)]
pub struct DeviceNoise {
    pub(super) layers: Vec<BayesNoise>,
}

/// The belief branch of the belief-aided kinds: belief slots → v_RB.
#[derive(Module, Debug)]
pub struct BeliefBranch {
    /// The two Bayes-by-Backprop layers (`bnbrl_plus`, `bnbrl`); empty for `bndnn`.
    pub(super) bayes: Vec<BayesLinear>,
    /// `bndnn`'s deterministic two-layer embedding.
    pub(super) plain: Option<Mlp>,
    /// BB self-attention and RB attention (`bnbrl_plus`, `bndnn`); none for `bnbrl`.
    pub(super) bb_attention: Option<MultiHeadAttention>,
    pub(super) rb_attention: Option<AttentionPool>,
}

impl BeliefBranch {
    pub(super) fn new(
        kind: PolicyKind,
        w: &NetWidths,
        slots: usize,
        rho_init: f64,
        device: &Device,
    ) -> Self {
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
    pub(super) fn embed(&self, x: Tensor<2>, noise: Option<&[BayesNoise]>) -> Tensor<2> {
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
    pub(super) fn forward(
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

    pub(super) fn draw_noise(&self, rng: &mut impl Rng) -> Vec<(Vec<f32>, Vec<f32>)> {
        self.bayes.iter().map(|l| l.sample_noise(rng)).collect()
    }

    pub(super) fn upload(&self, noise: &WeightNoise, device: &Device) -> Vec<BayesNoise> {
        self.bayes
            .iter()
            .zip(&noise.layers)
            .map(|(l, (w, b))| l.noise_from(w.clone(), b.clone(), device))
            .collect()
    }
}
