//! `[sensor]` and `[blink]`: the LiDAR and the blink scenario's blind phases.

use serde::{Deserialize, Serialize};

use super::errors::Checker;

/// The 2-D LiDAR (SPEC §1.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Field of view (degrees), centred on the robot heading.
    pub fov_deg: f64,
    /// Detection range, measured edge to edge: ‖p_h − p_r‖ − r_h − r_r ≤ range (m).
    pub range: f64,
    /// When true, a human whose disc is fully hidden behind a nearer human's disc is not detected.
    pub occlusion: bool,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            fov_deg: 270.0,
            range: 5.0,
            occlusion: false,
        }
    }
}

/// The blink scenario: a repeating cycle whose last `blind_s` seconds detect nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BlinkConfig {
    pub period_s: f64,
    pub blind_s: f64,
}

impl Default for BlinkConfig {
    fn default() -> Self {
        BlinkConfig {
            period_s: 3.0,
            blind_s: 0.5,
        }
    }
}

impl SensorConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        c.closed("sensor.fov_deg", self.fov_deg, 0.0, 360.0);
        c.closed("sensor.range", self.range, 0.0, 1e3);
    }
}

impl BlinkConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        c.open_closed("blink.period_s", self.period_s, 0.0, 1e6);
        c.closed("blink.blind_s", self.blind_s, 0.0, self.period_s.max(0.0));
    }
}
