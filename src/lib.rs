//! bnbrl: belief-aided navigation among humans in LiDAR blind spots.
//!
//! Modules follow the mission's data flow, each depending only on the ones before it:
//! `config → sim → sensor → nn → predict → belief → policy → rl → eval → cli` (`nn`, the
//! neural building blocks, comes before the predictor that is built from them; `files` and
//! `progress` are utilities for all; `test_support` holds the unit tests' shared fixtures).
//! No module's code uses a later one; two predictor tests borrow `eval::windows`, which drives
//! the ORCA robot, for realistic scenes.

pub mod belief;
pub mod cli;
pub mod config;
pub mod eval;
pub mod files;
pub mod nn;
pub mod policy;
pub mod predict;
pub mod progress;
pub mod rl;
pub mod sensor;
pub mod sim;
#[cfg(test)]
mod test_support;
