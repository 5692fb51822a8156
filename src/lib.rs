//! bnbrl: belief-aided navigation among humans in LiDAR blind spots.
//!
//! Modules follow the mission's data flow, each depending only on the ones before it:
//! `config → sim → sensor → predict → policy → eval → cli`. (The belief tracker, networks and
//! PPO slot in between `predict` and `eval` as their issues land.)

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
