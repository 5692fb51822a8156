//! `[crowd]`, `[fast]`, `[reactive]` and `[noisy]`: the stress scenarios' settings. Each
//! scenario evaluates a policy, unchanged, in conditions it was not trained in; the settings
//! here say how far from the training conditions (`docs/design.md`, "Stress scenarios").

use serde::{Deserialize, Serialize};

use super::errors::Checker;
use super::whole_number;

/// `crowd`: another number of humans. Learned networks keep the slot count they were trained
/// with and perceive the nearest detected humans that fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CrowdStress {
    #[serde(deserialize_with = "whole_number")]
    pub human_count: usize,
}

impl Default for CrowdStress {
    fn default() -> Self {
        CrowdStress { human_count: 30 }
    }
}

/// `fast`: humans' preferred speeds drawn from the standard range scaled by `speed_scale`,
/// and each human cruises at its own preferred speed (the standard humans' preferred velocity
/// is a unit vector, which caps their cruising speed at 1 m/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FastStress {
    pub speed_scale: f64,
}

impl Default for FastStress {
    fn default() -> Self {
        FastStress { speed_scale: 2.0 }
    }
}

/// `reactive`: humans see the robot and avoid it with ORCA, taking `share` of the avoidance
/// (½: RVO2's reciprocal avoidance, as if the robot ran ORCA too; 1: the humans avoid alone).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReactiveStress {
    pub share: f64,
}

impl Default for ReactiveStress {
    fn default() -> Self {
        ReactiveStress { share: 0.5 }
    }
}

/// `noisy`: every detected position gets Gaussian noise of standard deviation
/// `position_sigma_m` per axis, and every human in view is missed with probability
/// `miss_probability` at each scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoisyStress {
    pub position_sigma_m: f64,
    pub miss_probability: f64,
}

impl Default for NoisyStress {
    fn default() -> Self {
        NoisyStress {
            position_sigma_m: 0.1,
            miss_probability: 0.2,
        }
    }
}

impl CrowdStress {
    pub(super) fn check(&self, c: &mut Checker) {
        c.count("crowd.human_count", self.human_count, 0, 1000);
    }
}

impl FastStress {
    pub(super) fn check(&self, c: &mut Checker) {
        c.open_closed("fast.speed_scale", self.speed_scale, 0.0, 10.0);
    }
}

impl ReactiveStress {
    pub(super) fn check(&self, c: &mut Checker) {
        c.open_closed("reactive.share", self.share, 0.0, 1.0);
    }
}

impl NoisyStress {
    pub(super) fn check(&self, c: &mut Checker) {
        c.closed("noisy.position_sigma_m", self.position_sigma_m, 0.0, 5.0);
        c.closed("noisy.miss_probability", self.miss_probability, 0.0, 1.0);
    }
}

impl super::Scenario {
    /// The configuration this scenario's episodes run in: `config` with the scenario's section
    /// applied to the world and the sensor. The policy's own settings are left alone (a
    /// learned network keeps the slot count of `config`'s `sim.human_count`).
    pub fn apply(self, config: &super::Config) -> super::Config {
        use super::Scenario as S;
        let mut c = config.clone();
        match self {
            S::Standard | S::Blink => {}
            S::Crowd => c.sim.human_count = c.crowd.human_count,
            S::Fast => {
                c.sim.human_v_pref_min *= c.fast.speed_scale;
                c.sim.human_v_pref_max *= c.fast.speed_scale;
                c.sim.humans_cruise_at_v_pref = true;
            }
            S::Reactive => c.sim.human_robot_share = c.reactive.share,
            S::Noisy => {
                c.sensor.position_noise_m = c.noisy.position_sigma_m;
                c.sensor.miss_probability = c.noisy.miss_probability;
            }
            S::Occlusion => c.sensor.occlusion = true,
        }
        c
    }

    /// The scenario as rows and outcome files name it, with the level of the scenarios that
    /// have one: `crowd30`, `fast2x`, `noisy0.1m20pct`, `reactive` (`reactive1` for a share
    /// other than ½).
    pub fn label(self, config: &super::Config) -> String {
        use super::Scenario as S;
        // Percentages to 0.1 % and lengths to 1 mm: 0.2 · 100 is 20.000000000000004 in f64.
        let tidy = |v: f64, per: f64| (v * per).round() / per;
        match self {
            S::Crowd => format!("crowd{}", config.crowd.human_count),
            S::Fast => format!("fast{}x", tidy(config.fast.speed_scale, 100.0)),
            S::Noisy => format!(
                "noisy{}m{}pct",
                tidy(config.noisy.position_sigma_m, 1000.0),
                tidy(100.0 * config.noisy.miss_probability, 10.0)
            ),
            S::Reactive if config.reactive.share != 0.5 => {
                format!("reactive{}", tidy(config.reactive.share, 100.0))
            }
            other => other.name().to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, Scenario};

    #[test]
    fn each_scenario_changes_only_its_own_part_of_the_world() {
        let base = Config::default();
        for s in Scenario::ALL {
            let c = s.apply(&base);
            let mut back = c.clone();
            back.sim = base.sim.clone();
            back.sensor = base.sensor.clone();
            assert_eq!(
                back, base,
                "{s:?} changed more than the world and the sensor"
            );
            let changed = (c.sim != base.sim, c.sensor != base.sensor);
            let expected = match s {
                Scenario::Standard | Scenario::Blink => (false, false),
                Scenario::Crowd | Scenario::Fast | Scenario::Reactive => (true, false),
                Scenario::Noisy | Scenario::Occlusion => (false, true),
            };
            assert_eq!(changed, expected, "{s:?}");
        }
        let fast = Scenario::Fast.apply(&base).sim;
        assert_eq!((fast.human_v_pref_min, fast.human_v_pref_max), (1.0, 3.0));
        assert!(fast.humans_cruise_at_v_pref);
        assert_eq!(Scenario::Crowd.apply(&base).sim.human_count, 30);
        assert_eq!(Scenario::Reactive.apply(&base).sim.human_robot_share, 0.5);
        let noisy = Scenario::Noisy.apply(&base).sensor;
        assert_eq!((noisy.position_noise_m, noisy.miss_probability), (0.1, 0.2));
        assert!(Scenario::Occlusion.apply(&base).sensor.occlusion);
    }

    #[test]
    fn labels_carry_the_level() {
        let mut c = Config::default();
        let labels: Vec<String> = Scenario::ALL.iter().map(|s| s.label(&c)).collect();
        assert_eq!(
            labels,
            [
                "standard",
                "blink",
                "crowd30",
                "fast2x",
                "reactive",
                "noisy0.1m20pct",
                "occlusion"
            ]
        );
        c.crowd.human_count = 5;
        c.fast.speed_scale = 1.5;
        c.noisy.position_sigma_m = 0.05;
        c.noisy.miss_probability = 0.05;
        c.reactive.share = 1.0;
        assert_eq!(Scenario::Crowd.label(&c), "crowd5");
        assert_eq!(Scenario::Fast.label(&c), "fast1.5x");
        assert_eq!(Scenario::Noisy.label(&c), "noisy0.05m5pct");
        assert_eq!(Scenario::Reactive.label(&c), "reactive1");
    }

    #[test]
    fn out_of_range_stress_settings_name_their_key() {
        for (toml, key) in [
            ("[crowd]\nhuman_count = -3\n", "crowd.human_count"),
            ("[fast]\nspeed_scale = 0.0\n", "fast.speed_scale"),
            ("[reactive]\nshare = 1.5\n", "reactive.share"),
            (
                "[noisy]\nposition_sigma_m = -0.1\n",
                "noisy.position_sigma_m",
            ),
            (
                "[noisy]\nmiss_probability = 2.0\n",
                "noisy.miss_probability",
            ),
            (
                "[sensor]\nmiss_probability = -1.0\n",
                "sensor.miss_probability",
            ),
            ("[sim]\nhuman_robot_share = 3.0\n", "sim.human_robot_share"),
        ] {
            let msg = match Config::parse(toml, "t.toml") {
                Err(e) => e.to_string(),
                Ok(c) => c.validate().unwrap_err().with_origin("t.toml").to_string(),
            };
            assert!(msg.contains(key), "{toml:?}: {msg}");
        }
    }
}
