//! Run configuration: plain serde structs read from TOML, with defaults for every key, unknown
//! keys rejected, and every value range-checked once after loading (and after CLI overrides).
//! One file per section; each section checks its own ranges.
//!
//! Defaults are the values of `docs/design.md` (the reference implementation's settings where
//! it marks them *(ref)*). `Config::default()` is what `configs/default.toml` spells out.

use std::path::Path;

use serde::{Deserialize, Serialize};

mod errors;
mod eval;
mod overrides;
mod policy;
mod predictor;
mod reward;
mod sensor;
mod shield;
mod sim;
mod stages;
mod stress;
mod train;

use errors::Checker;
pub use errors::{ConfigError, RangeViolation};
pub use eval::{EvalConfig, EvalSplit, Scenario};
pub use overrides::KeyOverride;
pub use policy::{
    BayesConfig, EvalWeights, NetConfig, NetPreset, NetWidths, OrcaPolicyConfig, PolicyConfig,
    PolicyKind, PriorKind,
};
pub use predictor::{
    GstConfig, PredictorConfig, PredictorDataConfig, PredictorKind, PredictorTrainConfig,
};
pub use reward::RewardConfig;
pub use sensor::{BlinkConfig, SensorConfig};
pub use shield::ShieldConfig;
pub use sim::{OrcaConfig, SimConfig};
pub use stages::{StageInfo, TrainStage, stage_at};
pub use stress::{CrowdStress, FastStress, NoisyStress, ReactiveStress};
pub use train::{ComputeDevice, CurriculumStage, GradClip, TrainConfig};

/// Everything a run needs. Each section has its own defaults, so a TOML file only lists what it
/// changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub sim: SimConfig,
    pub sensor: SensorConfig,
    pub blink: BlinkConfig,
    pub policy: PolicyConfig,
    pub eval: EvalConfig,
    pub predictor: PredictorConfig,
    pub reward: RewardConfig,
    pub train: TrainConfig,
    pub shield: ShieldConfig,
    pub crowd: CrowdStress,
    pub fast: FastStress,
    pub reactive: ReactiveStress,
    pub noisy: NoisyStress,
}

/// Reads a count so that a negative or fractional value gets a message with the allowed range
/// rather than serde's "expected usize".
fn whole_number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    let v = i64::deserialize(d)?;
    usize::try_from(v).map_err(|_| {
        serde::de::Error::custom(format!("{v} is out of range; allowed: a whole number ≥ 0"))
    })
}

impl Config {
    /// Reads, parses and validates a TOML file. Unknown keys, wrong types and out-of-range
    /// values are errors naming the file and the key.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let config = Config::load_with_overrides(path, &[])?;
        config
            .validate()
            .map_err(|v| v.with_origin(path.display().to_string()))?;
        Ok(config)
    }

    /// [`Config::load`] with `--set KEY=VALUE` overrides written into the file's TOML before it
    /// is parsed, so an overridden key meets the same checks as one in the file (an unknown key,
    /// a wrong type and a table where a value belongs are errors naming the key). Range
    /// violations are left to the caller, which knows which values came from flags.
    pub fn load_with_overrides(
        path: &Path,
        overrides: &[KeyOverride],
    ) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
            path: path.to_path_buf(),
            reason,
        })?;
        Config::parse_with_overrides(&text, &path.display().to_string(), overrides)
    }

    /// This configuration with `--set KEY=VALUE` overrides applied, as
    /// [`Config::load_with_overrides`] applies them to a file (`origin` names where `self` came
    /// from in errors). Range violations are left to the caller.
    pub fn with_overrides(
        &self,
        overrides: &[KeyOverride],
        origin: &str,
    ) -> Result<Config, ConfigError> {
        Config::parse_with_overrides(&self.to_toml(), origin, overrides)
    }

    fn parse_with_overrides(
        text: &str,
        origin: &str,
        overrides: &[KeyOverride],
    ) -> Result<Config, ConfigError> {
        let origin = origin.to_string();
        if overrides.is_empty() {
            return Config::parse(text, &origin);
        }
        let mut document: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    origin: origin.clone(),
                    key: "<document>".into(),
                    message: e.to_string().trim_end().to_string(),
                })?;
        for o in overrides {
            o.apply(&mut document)
                .map_err(|message| ConfigError::Parse {
                    origin: format!("command-line flag {}", o.flag()),
                    key: o.key.clone(),
                    message,
                })?;
        }
        let text = toml::to_string(&document).expect("a TOML table always serialises");
        Config::deserialize_toml(&text).map_err(|(key, mut error)| {
            match overrides.iter().find(|o| o.key == key) {
                // The flag's fault: the message alone, without a snippet of a document the
                // user never wrote.
                Some(o) => ConfigError::Parse {
                    origin: format!("command-line flag {}", o.flag()),
                    key,
                    message: error.message().to_string(),
                },
                None => {
                    let flags: Vec<String> = overrides.iter().map(KeyOverride::flag).collect();
                    error.set_input(Some(&text));
                    ConfigError::Parse {
                        origin: format!("{origin} with {}", flags.join(" ")),
                        key,
                        message: error.to_string().trim_end().to_string(),
                    }
                }
            }
        })
    }

    /// Parses TOML text without range checks; `origin` names the source in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Config, ConfigError> {
        Config::deserialize_toml(text).map_err(|(key, mut error)| {
            error.set_input(Some(text));
            ConfigError::Parse {
                origin: origin.to_string(),
                key,
                message: error.to_string().trim_end().to_string(),
            }
        })
    }

    /// Deserializes TOML text; an error comes with the dotted key it concerns (`<document>`
    /// for a syntax error).
    fn deserialize_toml(text: &str) -> Result<Config, (String, toml::de::Error)> {
        let deserializer =
            toml::Deserializer::parse(text).map_err(|e| ("<document>".to_string(), e))?;
        serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let key = e.path().to_string();
            (key, e.into_inner())
        })
    }

    /// The resolved configuration as TOML, saved next to every run's outputs.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a Config always serialises to TOML")
    }

    /// Checks every value against its allowed range; returns the first violation.
    pub fn validate(&self) -> Result<(), RangeViolation> {
        let mut c = Checker { first: None };
        self.sim.check(&mut c);
        self.sensor.check(&mut c);
        self.blink.check(&mut c);
        self.policy.check(&mut c);
        self.eval.check(&mut c);
        self.predictor.check(&mut c);
        self.reward.check(&mut c);
        self.train.check(&mut c, self.sim.human_count);
        self.shield.check(&mut c);
        self.crowd.check(&mut c);
        self.fast.check(&mut c);
        self.reactive.check(&mut c);
        self.noisy.check(&mut c);
        match c.first {
            Some(v) => Err(v),
            None => self.validate_stages(),
        }
    }
}

#[cfg(test)]
mod tests;
