//! bnbrl: belief-aided navigation among humans in LiDAR blind spots.
//!
//! Modules follow the mission's data flow, each depending only on the ones before it:
//! `config → sim → sensor → policy → eval → cli`.

pub mod config;
pub mod sim;
