//! `[shield]`: the safety layer between a policy's velocity command and the simulator.

use serde::{Deserialize, Serialize};

use super::errors::Checker;

/// The velocity shield (`docs/design.md`, "Safety shield"). Off by default, so that every
/// evaluation and training run is the paper's method unless asked otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShieldConfig {
    /// Whether each command passes through the shield: in evaluation (`bnbrl eval --shield`)
    /// and, set in a training config, in the training environments (the policy learns with
    /// the shield in the loop).
    pub enabled: bool,
    /// Time horizon τ of the velocity obstacles (s): the command must keep the robot clear of
    /// every human it knows of for this long, each assumed to keep its estimated velocity.
    pub horizon_s: f64,
    /// Clearance added to the sum of the radii (m).
    pub margin_m: f64,
    /// Humans whose centre is farther than this from the robot's are ignored (m).
    pub neighbor_dist_m: f64,
    /// Whether a detected human's velocity comes from the policy's predicted track where it
    /// has one (else from the last two scans).
    pub use_predictions: bool,
    /// Whether believed humans (the belief-aided policies' beliefs about humans that left the
    /// view) constrain the command too.
    pub use_beliefs: bool,
    /// Beliefs older than this are ignored (s).
    pub belief_max_age_s: f64,
    /// A belief's disc grows by this much per second of age (m/s), for the uncertainty of
    /// where a human that is no longer seen has gone.
    pub belief_growth_m_per_s: f64,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        ShieldConfig {
            enabled: false,
            horizon_s: 1.0,
            margin_m: 0.1,
            neighbor_dist_m: 4.0,
            use_predictions: true,
            use_beliefs: true,
            belief_max_age_s: 2.0,
            belief_growth_m_per_s: 0.1,
        }
    }
}

impl ShieldConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        c.open_closed("shield.horizon_s", self.horizon_s, 0.0, 60.0);
        c.closed("shield.margin_m", self.margin_m, 0.0, 5.0);
        c.open_closed("shield.neighbor_dist_m", self.neighbor_dist_m, 0.0, 1e3);
        c.closed("shield.belief_max_age_s", self.belief_max_age_s, 0.0, 1e3);
        c.closed(
            "shield.belief_growth_m_per_s",
            self.belief_growth_m_per_s,
            0.0,
            10.0,
        );
    }
}
