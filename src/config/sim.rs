//! `[sim]`: the crowd simulator and the humans' ORCA parameters.

use serde::{Deserialize, Serialize};

use super::errors::Checker;
use super::whole_number;

/// The crowd simulator (SPEC §1). Lengths in metres, times in seconds, speeds in m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Simulation time step (s).
    pub dt: f64,
    /// Episode time limit (s); reaching it ends the episode as a timeout.
    pub time_limit_s: f64,
    /// Robot start and goal are drawn uniformly in [-half_width, half_width]² (m).
    pub arena_half_width: f64,
    /// Start and goal are redrawn until at least this far apart (m).
    pub min_start_goal_distance: f64,
    #[serde(deserialize_with = "whole_number")]
    pub human_count: usize,
    pub human_radius_min: f64,
    pub human_radius_max: f64,
    pub human_v_pref_min: f64,
    pub human_v_pref_max: f64,
    /// Radius of the circle humans spawn on and cross (m); reference: 6√2.
    pub circle_radius: f64,
    /// A spawn (or new goal) closer than r_i + r_j + this to any agent's position or goal is
    /// redrawn (m).
    pub spawn_clearance: f64,
    /// Each human's position noise on the circle is U(-0.5, 0.5)·v_pref·this per axis (m);
    /// 1.0 reproduces the reference.
    pub spawn_noise_scale: f64,
    /// Every this many seconds each human may get a new goal; 0 disables goal changes.
    pub goal_change_interval_s: f64,
    /// Probability that a human gets a new goal at each goal-change instant.
    pub goal_change_probability: f64,
    /// A human within its own radius of its goal is respawned as a new circle-crossing human.
    pub respawn_at_goal: bool,
    pub robot_radius: f64,
    pub robot_v_max: f64,
    /// Whether a human's preferred velocity toward a goal more than 1 m away has its own
    /// preferred speed as norm; false (the reference) makes it a unit vector, which caps the
    /// cruising speed at 1 m/s whatever `v_pref` is.
    pub humans_cruise_at_v_pref: bool,
    /// Share of the avoidance each human takes toward the robot, which it then sees as an
    /// ORCA neighbour (½: reciprocal, 1: the human avoids alone); 0, the reference, makes the
    /// humans ignore the robot.
    pub human_robot_share: f64,
    /// ORCA of the humans among themselves (SPEC §1.1).
    pub human_orca: OrcaConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 0.25,
            time_limit_s: 50.0,
            arena_half_width: 6.0,
            min_start_goal_distance: 8.0,
            human_count: 20,
            human_radius_min: 0.3,
            human_radius_max: 0.5,
            human_v_pref_min: 0.5,
            human_v_pref_max: 1.5,
            circle_radius: 6.0 * std::f64::consts::SQRT_2,
            spawn_clearance: 0.5,
            spawn_noise_scale: 1.0,
            goal_change_interval_s: 5.0,
            goal_change_probability: 0.5,
            respawn_at_goal: true,
            robot_radius: 0.3,
            robot_v_max: 1.0,
            humans_cruise_at_v_pref: false,
            human_robot_share: 0.0,
            human_orca: OrcaConfig::default(),
        }
    }
}

impl SimConfig {
    /// Number of whole steps in the time limit.
    pub fn max_steps(&self) -> u32 {
        (self.time_limit_s / self.dt).round().max(1.0) as u32
    }

    /// Steps between goal-change instants, or `None` when goal changes are off.
    pub fn goal_change_interval_steps(&self) -> Option<u32> {
        if self.goal_change_interval_s <= 0.0 {
            None
        } else {
            Some((self.goal_change_interval_s / self.dt).round().max(1.0) as u32)
        }
    }
}

/// ORCA parameters (RVO2 semantics). Reference values: neighbour distance 10 m, time horizon 5 s,
/// radius padding 0.01 + 0.15 m safety space, every other agent a candidate neighbour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OrcaConfig {
    /// Only agents closer than this (centre to centre, m) are neighbours.
    pub neighbor_dist: f64,
    /// At most this many nearest neighbours; 0 means every other agent.
    #[serde(deserialize_with = "whole_number")]
    pub max_neighbors: usize,
    /// Time horizon of the velocity obstacles (s).
    pub time_horizon: f64,
    /// Added to every agent's radius inside ORCA (m): the reference's 0.01 + 0.15 safety space.
    pub radius_padding: f64,
}

impl Default for OrcaConfig {
    fn default() -> Self {
        OrcaConfig {
            neighbor_dist: 10.0,
            max_neighbors: 0,
            time_horizon: 5.0,
            radius_padding: 0.16,
        }
    }
}

impl SimConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        let s = self;
        c.open_closed("sim.dt", s.dt, 0.0, 10.0);
        c.at_least("sim.time_limit_s", s.time_limit_s, s.dt, "sim.dt");
        c.closed("sim.time_limit_s", s.time_limit_s, 0.0, 1e6);
        c.open_closed("sim.arena_half_width", s.arena_half_width, 0.0, 1e3);
        // Start and goal must fit in the square: the diagonal is 2√2·half_width.
        let max_sep = 2.0 * std::f64::consts::SQRT_2 * s.arena_half_width;
        c.closed(
            "sim.min_start_goal_distance",
            s.min_start_goal_distance,
            0.0,
            0.9 * max_sep,
        );
        c.count("sim.human_count", s.human_count, 0, 1000);
        c.open_closed("sim.human_radius_min", s.human_radius_min, 0.0, 10.0);
        c.at_least(
            "sim.human_radius_max",
            s.human_radius_max,
            s.human_radius_min,
            "sim.human_radius_min",
        );
        c.closed("sim.human_radius_max", s.human_radius_max, 0.0, 10.0);
        c.closed("sim.human_v_pref_min", s.human_v_pref_min, 0.0, 100.0);
        c.at_least(
            "sim.human_v_pref_max",
            s.human_v_pref_max,
            s.human_v_pref_min,
            "sim.human_v_pref_min",
        );
        c.closed("sim.human_v_pref_max", s.human_v_pref_max, 0.0, 100.0);
        c.open_closed("sim.circle_radius", s.circle_radius, 0.0, 1e3);
        c.closed("sim.spawn_clearance", s.spawn_clearance, 0.0, 100.0);
        c.closed("sim.spawn_noise_scale", s.spawn_noise_scale, 0.0, 100.0);
        c.closed(
            "sim.goal_change_interval_s",
            s.goal_change_interval_s,
            0.0,
            1e6,
        );
        c.closed(
            "sim.goal_change_probability",
            s.goal_change_probability,
            0.0,
            1.0,
        );
        c.open_closed("sim.robot_radius", s.robot_radius, 0.0, 10.0);
        c.open_closed("sim.robot_v_max", s.robot_v_max, 0.0, 100.0);
        c.closed("sim.human_robot_share", s.human_robot_share, 0.0, 1.0);
        s.human_orca.check(
            c,
            [
                "sim.human_orca.neighbor_dist",
                "sim.human_orca.max_neighbors",
                "sim.human_orca.time_horizon",
                "sim.human_orca.radius_padding",
            ],
        );
    }
}

impl OrcaConfig {
    /// `keys` name the four fields under the table this ORCA block sits in.
    pub(super) fn check(&self, c: &mut Checker, keys: [&'static str; 4]) {
        c.open_closed(keys[0], self.neighbor_dist, 0.0, 1e3);
        c.count(keys[1], self.max_neighbors, 0, 10_000);
        c.open_closed(keys[2], self.time_horizon, 0.0, 1e3);
        c.closed(keys[3], self.radius_padding, 0.0, 10.0);
    }
}
