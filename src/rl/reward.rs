//! The reward of SPEC §5 (the seed's equation (13)), in one place:
//!
//! - reaching the goal: `goal` (+10); a collision: `collision` (−10);
//! - else, in the danger zone (smallest gap to a human's edge during the step below
//!   `danger_dist`): the TGRF penalty −10 · w · exp(−d² / (2σ²));
//! - else R_pred + R_bel + R_pot, where
//!   R_pred = min over predicted humans i and k = 1..K of 1[‖p_robot − û_i^{t+k}‖ < r] · R_col / 2^k
//!   uses the predictions made from the observation *after* the step (the ones the policy sees
//!   next) against the robot's new position, and R_pot = w_pot · (d_goal^{t−1} − d_goal^t).
//!
//! Choices where the SPEC is silent: the danger-zone distance is the closest approach along the
//! step (the simulator checks collisions along the step too); timeouts get no extra term.

use crate::config::RewardConfig;
use crate::predict::HORIZON;
use crate::sim::{Outcome, Planar, Vec2};

/// The TGRF discomfort penalty for a gap of `d` metres (negative).
pub fn danger_penalty(cfg: &RewardConfig, d: f64) -> f64 {
    -10.0 * cfg.danger_weight * (-(d * d) / (2.0 * cfg.danger_sigma * cfg.danger_sigma)).exp()
}

/// R_pred: the most negative R_col / 2^(k + offset) over predicted positions within
/// `pred_radius` of the robot; 0 when none is.
pub fn prediction_penalty(
    cfg: &RewardConfig,
    robot: Vec2,
    predicted: impl Iterator<Item = [[f32; 2]; HORIZON]>,
) -> f64 {
    let mut worst = 0.0f64;
    for trajectory in predicted {
        for (k, p) in trajectory.iter().enumerate() {
            let d = Vec2::new(f64::from(p[0]), f64::from(p[1])).distance(robot);
            if d < cfg.pred_radius {
                let exponent = k as i32 + 1 + cfg.pred_exponent_offset;
                worst = worst.min(cfg.collision / 2f64.powi(exponent));
                break; // later steps of this human only weigh less
            }
        }
    }
    worst
}

/// R_bel: like [`prediction_penalty`] over believed trajectories, each belief's term times its
/// weight γ_bel^age; the most negative weighted term counts.
pub fn belief_penalty(
    cfg: &RewardConfig,
    robot: Vec2,
    beliefs: impl Iterator<Item = ([[f32; 2]; HORIZON], f64)>,
) -> f64 {
    beliefs
        .map(|(trajectory, weight)| {
            weight * prediction_penalty(cfg, robot, std::iter::once(trajectory))
        })
        .fold(0.0, f64::min)
}

/// Everything the reward of one step needs.
#[derive(Debug, Clone, Copy)]
pub struct StepFacts {
    pub outcome: Option<Outcome>,
    /// Smallest robot–human gap during the step (m).
    pub min_gap: f64,
    pub goal_distance_before: f64,
    pub goal_distance_after: f64,
    /// R_pred of the new observation (0 when the prediction term is off).
    pub prediction_penalty: f64,
    /// R_bel of the new observation's beliefs (0 without a belief tracker).
    pub belief_penalty: f64,
}

pub fn reward(cfg: &RewardConfig, f: &StepFacts) -> f64 {
    match f.outcome {
        Some(Outcome::Success) => cfg.goal,
        Some(Outcome::Collision) => cfg.collision,
        _ if f.min_gap < cfg.danger_dist => danger_penalty(cfg, f.min_gap),
        _ => {
            let pred = if cfg.use_prediction {
                f.prediction_penalty
            } else {
                0.0
            };
            pred + f.belief_penalty
                + cfg.potential * (f.goal_distance_before - f.goal_distance_after)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts() -> StepFacts {
        StepFacts {
            outcome: None,
            min_gap: 2.0,
            goal_distance_before: 5.0,
            goal_distance_after: 4.8,
            prediction_penalty: 0.0,
            belief_penalty: 0.0,
        }
    }

    #[test]
    fn goal_and_collision_are_terminal_rewards() {
        let c = RewardConfig::default();
        let f = StepFacts {
            outcome: Some(Outcome::Success),
            min_gap: 0.1,
            ..facts()
        };
        assert_eq!(reward(&c, &f), 10.0);
        let f = StepFacts {
            outcome: Some(Outcome::Collision),
            ..facts()
        };
        assert_eq!(reward(&c, &f), -10.0);
    }

    #[test]
    fn danger_zone_gives_the_tgrf_penalty_only() {
        let c = RewardConfig::default();
        let f = StepFacts {
            min_gap: 0.2,
            prediction_penalty: -5.0,
            ..facts()
        };
        let expected = -2.5 * (-0.04f64 / 0.08).exp();
        assert!((reward(&c, &f) - expected).abs() < 1e-12);
        assert!((danger_penalty(&c, 0.0) + 2.5).abs() < 1e-12);
    }

    #[test]
    fn the_danger_zone_and_the_prediction_radius_are_strict_limits() {
        let c = RewardConfig::default();
        // A gap of exactly danger_dist (0.5 m) is outside the zone: the potential term applies.
        let at = StepFacts {
            min_gap: 0.5,
            ..facts()
        };
        assert!((reward(&c, &at) - 0.3).abs() < 1e-12);
        let inside = StepFacts {
            min_gap: 0.5 - 1e-12,
            ..facts()
        };
        assert!((reward(&c, &inside) - danger_penalty(&c, 0.5)).abs() < 1e-9);
        // A predicted position exactly pred_radius away does not count; just inside it does.
        let c = RewardConfig {
            pred_radius: 0.5,
            ..c
        };
        let mut track = [[10.0f32, 10.0]; HORIZON];
        track[0] = [0.5, 0.0];
        assert_eq!(prediction_penalty(&c, Vec2::ZERO, [track].into_iter()), 0.0);
        track[0] = [0.499_99, 0.0];
        assert_eq!(
            prediction_penalty(&c, Vec2::ZERO, [track].into_iter()),
            -5.0
        );
    }

    #[test]
    fn potential_rewards_progress_toward_the_goal() {
        let c = RewardConfig::default();
        assert!((reward(&c, &facts()) - 1.5 * 0.2).abs() < 1e-12);
        let away = StepFacts {
            goal_distance_after: 5.1,
            ..facts()
        };
        assert!((reward(&c, &away) + 1.5 * 0.1).abs() < 1e-12);
    }

    #[test]
    fn belief_penalty_is_discounted_by_age_and_joins_outside_the_danger_zone() {
        let c = RewardConfig::default();
        let far = [[10.0f32, 10.0]; HORIZON];
        let mut near = far;
        near[0] = [0.2, 0.0];
        let mut later = far;
        later[1] = [0.0, 0.3];
        // Fresh belief (weight 1) at k = 2: −2.5; old belief (0.9³) at k = 1: −5 · 0.729.
        let p = belief_penalty(&c, Vec2::ZERO, [(later, 1.0), (near, 0.729)].into_iter());
        assert!((p + 3.645).abs() < 1e-12, "{p}");
        assert_eq!(
            belief_penalty(&c, Vec2::ZERO, [(far, 1.0)].into_iter()),
            0.0
        );
        let f = StepFacts {
            belief_penalty: p,
            ..facts()
        };
        assert!((reward(&c, &f) - (p + 0.3)).abs() < 1e-12);
        let danger = StepFacts { min_gap: 0.1, ..f };
        assert!((reward(&c, &danger) - danger_penalty(&c, 0.1)).abs() < 1e-12);
    }

    #[test]
    fn prediction_penalty_halves_per_step_and_takes_the_worst_human() {
        let c = RewardConfig::default();
        let far = [[10.0f32, 10.0]; HORIZON];
        let mut at_k3 = far;
        at_k3[2] = [0.3, 0.0];
        let mut at_k1 = far;
        at_k1[0] = [0.0, 0.5];
        assert_eq!(prediction_penalty(&c, Vec2::ZERO, [far].into_iter()), 0.0);
        assert_eq!(
            prediction_penalty(&c, Vec2::ZERO, [far, at_k3].into_iter()),
            -10.0 / 8.0
        );
        assert_eq!(
            prediction_penalty(&c, Vec2::ZERO, [at_k3, at_k1].into_iter()),
            -5.0
        );
        let reference = RewardConfig {
            pred_exponent_offset: 1,
            ..c.clone()
        };
        assert_eq!(
            prediction_penalty(&reference, Vec2::ZERO, [at_k1].into_iter()),
            -2.5
        );
        // The term joins the potential outside the danger zone, unless switched off.
        let f = StepFacts {
            prediction_penalty: -5.0,
            ..facts()
        };
        assert!((reward(&c, &f) - (-5.0 + 0.3)).abs() < 1e-12);
        let off = RewardConfig {
            use_prediction: false,
            ..c
        };
        assert!((reward(&off, &f) - 0.3).abs() < 1e-12);
    }
}
