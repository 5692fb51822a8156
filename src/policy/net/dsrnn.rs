//! The DS-RNN core: spatial and temporal edge GRUs, edge attention and the node GRU.

use burn::module::Module;
use burn::prelude::*;

use super::SeqInput;
use crate::nn::{AttentionPool, GruCell, Mlp};

#[derive(Module, Debug)]
pub struct DsrnnNet {
    pub(super) robot_embed: Mlp,
    pub(super) temporal_embed: Mlp,
    pub(super) temporal_gru: GruCell,
    pub(super) spatial_embed: Mlp,
    pub(super) spatial_gru: GruCell,
    pub(super) edge_attention: AttentionPool,
    pub(super) node_gru: GruCell,
    pub(super) humans: usize,
}

impl DsrnnNet {
    pub(super) fn forward(&self, input: &SeqInput, state: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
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
            let continuing = &input.continuing[s];
            spatial = self.spatial_gru.step_projected(
                spatial_gi.clone().narrow(0, s * b * h, b * h),
                spatial * input.keep_edge[s].clone(),
            );
            temporal = self.temporal_gru.step_projected(
                temporal_gi.clone().narrow(0, s * b, b),
                temporal * continuing.clone(),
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
            node = self.node_gru.forward(x, node * continuing.clone());
            outs.push(node.clone());
        }
        let last = Tensor::cat(vec![spatial.reshape([b, h * e]), temporal, node], 1);
        (Tensor::cat(outs, 0), last)
    }
}
