//! What a configuration gets wrong: parse and range errors naming the file (or flag) and key, and
//! the range checker each section validates itself with.

use std::fmt;
use std::path::PathBuf;

/// the key, so the user can fix it without reading code.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    // `reason`, not `source`: thiserror would make a `source` field the error's cause as well,
    // and the cause chain would print the reason twice.
    #[error("cannot read config file {path}: {reason}")]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{origin}: invalid key `{key}`: {message}")]
    Parse {
        origin: String,
        key: String,
        message: String,
    },
    #[error("{origin}: {key} = {value} is out of range; allowed: {allowed}")]
    OutOfRange {
        origin: String,
        key: String,
        value: String,
        allowed: String,
    },
}

/// A range violation before the origin (file or flag) is known.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeViolation {
    pub key: String,
    pub value: String,
    pub allowed: String,
}

impl fmt::Display for RangeViolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} = {} is out of range; allowed: {}",
            self.key, self.value, self.allowed
        )
    }
}

impl RangeViolation {
    pub fn with_origin(self, origin: impl Into<String>) -> ConfigError {
        ConfigError::OutOfRange {
            origin: origin.into(),
            key: self.key,
            value: self.value,
            allowed: self.allowed,
        }
    }
}

/// Collects range checks in declaration order and keeps the first violation.
pub(super) struct Checker {
    pub(super) first: Option<RangeViolation>,
}

impl Checker {
    pub(super) fn fail(&mut self, key: &'static str, value: String, allowed: String) {
        if self.first.is_none() {
            self.first = Some(RangeViolation {
                key: key.to_string(),
                value,
                allowed,
            });
        }
    }

    /// `lo ≤ v ≤ hi` (finite).
    pub(super) fn closed(&mut self, key: &'static str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v >= lo && v <= hi) {
            self.fail(key, format!("{v}"), format!("{lo} ≤ value ≤ {hi}"));
        }
    }

    /// `lo < v ≤ hi` (finite).
    pub(super) fn open_closed(&mut self, key: &'static str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v > lo && v <= hi) {
            self.fail(key, format!("{v}"), format!("{lo} < value ≤ {hi}"));
        }
    }

    pub(super) fn count(&mut self, key: &'static str, v: usize, lo: usize, hi: usize) {
        if v < lo || v > hi {
            self.fail(
                key,
                format!("{v}"),
                format!("whole number {lo} ≤ value ≤ {hi}"),
            );
        }
    }

    pub(super) fn at_least(&mut self, key: &'static str, v: f64, lo: f64, lo_key: &str) {
        if !(v.is_finite() && v >= lo) {
            self.fail(key, format!("{v}"), format!("value ≥ {lo_key} ({lo})"));
        }
    }
}
