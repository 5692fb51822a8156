//! bnbrl: belief-aided navigation among humans in LiDAR blind spots.
//!
//! Modules follow the mission's data flow, each depending only on the ones before it:
//! `config → sim → sensor → predict → belief → nn → policy → rl → eval → cli` (`files` and
//! `progress` are utilities for all).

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
