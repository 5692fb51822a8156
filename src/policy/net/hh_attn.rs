//! The `gst_hh_attn` core (CrowdNav++), which the belief-aided kinds extend with a belief branch.

use burn::module::Module;
use burn::prelude::*;

use super::{BeliefBranch, SeqInput, unroll};
use crate::nn::bayes::BayesNoise;
use crate::nn::{AttentionPool, GruCell, Mlp, MultiHeadAttention};

#[derive(Module, Debug)]
pub struct HhAttnNet {
    pub(super) robot_embed: Mlp,
    pub(super) human_embed: Mlp,
    pub(super) hh_attention: MultiHeadAttention,
    pub(super) rh_attention: AttentionPool,
    /// The belief-aided kinds' branch (v_RB joins the GRU input).
    pub(super) belief: Option<BeliefBranch>,
    pub(super) gru: GruCell,
}

impl HhAttnNet {
    pub(super) fn forward(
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
        unroll(&self.gru, x, state, &input.continuing, b)
    }
}
