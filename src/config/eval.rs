//! `[eval]`: test episodes, seeds, scenario and the networks an evaluation loads.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::errors::Checker;
use super::whole_number;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// The sensor works at every step.
    Standard,
    /// Intermittent total sensor loss (see `[blink]`).
    Blink,
    /// Another number of humans (`[crowd]`).
    Crowd,
    /// Faster humans (`[fast]`).
    Fast,
    /// Humans that see the robot and avoid it with ORCA (`[reactive]`).
    Reactive,
    /// Noisy positions and missed detections (`[noisy]`).
    Noisy,
    /// Humans hidden behind nearer humans are not detected.
    Occlusion,
}

impl Scenario {
    /// Every scenario, standard first.
    pub const ALL: [Scenario; 7] = [
        Scenario::Standard,
        Scenario::Blink,
        Scenario::Crowd,
        Scenario::Fast,
        Scenario::Reactive,
        Scenario::Noisy,
        Scenario::Occlusion,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Scenario::Standard => "standard",
            Scenario::Blink => "blink",
            Scenario::Crowd => "crowd",
            Scenario::Fast => "fast",
            Scenario::Reactive => "reactive",
            Scenario::Noisy => "noisy",
            Scenario::Occlusion => "occlusion",
        }
    }
}

/// Which seed stream an evaluation draws its episodes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum EvalSplit {
    /// The test episodes: the figures a table reports.
    #[default]
    Test,
    /// The validation episodes: for choosing settings (checkpoints, shield settings) without
    /// touching the test episodes.
    Validation,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Number of test episodes; episode i is the same scenario for every policy.
    #[serde(deserialize_with = "whole_number")]
    pub episodes: usize,
    /// Base of the test seeds. Test episodes draw from their own seed stream, disjoint from
    /// training and validation streams (see `sim::seeds`).
    pub seed: u64,
    /// Number of consecutive test seeds pooled into one evaluation: `episodes` episodes of
    /// each of seeds `seed`, `seed + 1`, …, `seed + seed_count - 1`, with one success rate and
    /// interval over all of them (1 = the protocol's single set of test episodes).
    #[serde(deserialize_with = "whole_number")]
    pub seed_count: usize,
    /// `test`, or `validation` to draw the same number of episodes from the validation stream.
    pub split: EvalSplit,
    pub scenario: Scenario,
    /// Worker threads for parallel episodes; 0 uses every core.
    #[serde(deserialize_with = "whole_number")]
    pub threads: usize,
    /// A step whose robot–human gap (edge to edge) comes below this counts as discomfort (m).
    pub discomfort_distance_m: f64,
    /// Training folders of the learned policy evaluated: one network, or several of one
    /// architecture as an ensemble (their mean actions averaged). `bnbrl eval` records here
    /// the folders it evaluated (`--checkpoint`, or the shipped model); in a config file it
    /// stands for `--checkpoint` flags. Empty: the shipped model of `policy.kind`.
    pub networks: Vec<PathBuf>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            episodes: 500,
            seed: 0,
            seed_count: 1,
            split: EvalSplit::Test,
            scenario: Scenario::Standard,
            threads: 0,
            discomfort_distance_m: 0.2,
            networks: Vec::new(),
        }
    }
}

impl EvalConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        c.count("eval.episodes", self.episodes, 1, 10_000_000);
        c.count("eval.seed_count", self.seed_count, 1, 1_000);
        let last_offset = self.seed_count.saturating_sub(1) as u64;
        if self.seed.checked_add(last_offset).is_none() {
            c.fail(
                "eval.seed",
                format!("{}", self.seed),
                format!(
                    "a seed that leaves room for eval.seed_count = {} consecutive seeds",
                    self.seed_count
                ),
            );
        }
        c.count("eval.threads", self.threads, 0, 1024);
        c.closed(
            "eval.discomfort_distance_m",
            self.discomfort_distance_m,
            0.0,
            100.0,
        );
    }
}
