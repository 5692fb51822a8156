//! `[reward]`: the terms of the navigation reward.

use serde::{Deserialize, Serialize};

use super::errors::Checker;

/// The reward of SPEC §5 (the seed's equation (13)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Reward for reaching the goal.
    pub goal: f64,
    /// Reward for a collision (negative); also R_col of the prediction term.
    pub collision: f64,
    /// Danger zone: gap to the nearest human's edge below this (m) gives the TGRF penalty.
    pub danger_dist: f64,
    /// TGRF weight w_disc.
    pub danger_weight: f64,
    /// TGRF width σ_disc (m).
    pub danger_sigma: f64,
    /// A predicted position within this distance of the robot (m) counts as a predicted
    /// collision.
    pub pred_radius: f64,
    /// The prediction term at step k is R_col / 2^(k + pred_exponent_offset): 0 follows the
    /// seed, 1 the reference code.
    pub pred_exponent_offset: i32,
    /// Whether R_pred is used at all (DS-RNN trains without it, as in the paper).
    pub use_prediction: bool,
    /// Weight of the potential term R_pot = w · (d_goal^{t−1} − d_goal^t).
    pub potential: f64,
    /// γ_bel: a belief of age a (steps) weighs γ_bel^a in R_bel (belief-aided policies only).
    pub belief_discount: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            goal: 10.0,
            collision: -10.0,
            danger_dist: 0.5,
            danger_weight: 0.25,
            danger_sigma: 0.2,
            pred_radius: 0.6,
            pred_exponent_offset: 0,
            use_prediction: true,
            potential: 1.5,
            belief_discount: 0.9,
        }
    }
}

impl RewardConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        let r = self;
        c.closed("reward.goal", r.goal, -1e6, 1e6);
        c.closed("reward.collision", r.collision, -1e6, 1e6);
        c.closed("reward.danger_dist", r.danger_dist, 0.0, 100.0);
        c.closed("reward.danger_weight", r.danger_weight, 0.0, 1e6);
        c.open_closed("reward.danger_sigma", r.danger_sigma, 0.0, 100.0);
        c.closed("reward.pred_radius", r.pred_radius, 0.0, 100.0);
        c.closed(
            "reward.pred_exponent_offset",
            f64::from(r.pred_exponent_offset),
            -10.0,
            10.0,
        );
        c.closed("reward.potential", r.potential, -1e6, 1e6);
        c.closed("reward.belief_discount", r.belief_discount, 0.0, 1.0);
    }
}
