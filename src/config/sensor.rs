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
    /// Standard deviation of the Gaussian noise added to each axis of every detected position
    /// (m); 0, the reference, reports true positions.
    pub position_noise_m: f64,
    /// Probability that a human in the detection region is missed at a scan; 0 in the
    /// reference.
    pub miss_probability: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            fov_deg: 270.0,
            range: 5.0,
            occlusion: false,
            position_noise_m: 0.0,
            miss_probability: 0.0,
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
        c.closed("sensor.position_noise_m", self.position_noise_m, 0.0, 5.0);
        c.closed("sensor.miss_probability", self.miss_probability, 0.0, 1.0);
    }
}

impl BlinkConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        c.open_closed("blink.period_s", self.period_s, 0.0, 1e6);
        c.closed("blink.blind_s", self.blind_s, 0.0, self.period_s.max(0.0));
    }
}
