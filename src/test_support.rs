//! Fixtures shared by the unit tests of several modules.

use std::path::Path;

use crate::config::{Config, PolicyKind, PredictorKind};

/// A training config small enough for a unit test: `kind` with 8-wide layers among 3 humans,
/// the constant-velocity predictor, 4 environments × 6 steps, 4 updates, writing to `out`.
pub(crate) fn tiny_config(out: &Path, kind: PolicyKind) -> Config {
    let mut c = Config::default();
    c.sim.human_count = 3;
    c.policy.kind = kind;
    let n = &mut c.policy.net;
    (n.human_hidden, n.human_embed, n.heads, n.rh_attn_dim) = (Some(8), Some(8), Some(2), Some(8));
    (n.robot_embed, n.gru_dim, n.head_hidden, n.edge_dim) = (Some(8), Some(8), Some(8), Some(8));
    n.belief_gru_dim = Some(8);
    c.predictor.kind = PredictorKind::ConstVel;
    c.train.envs = 4;
    c.train.rollout = 6;
    c.train.minibatches = 2;
    c.train.epochs = 2;
    c.train.lr = 1e-3;
    c.train.total_steps = 4 * 6 * 4;
    c.train.threads = 2;
    c.train.checkpoint_every = 1;
    c.train.out_dir = out.to_path_buf();
    c
}
