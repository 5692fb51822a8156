//! Policies: what drives the robot (SPEC §6). A policy sees only an [`PolicyInput`]: the
//! robot's own state (proprioception) and the sensor's scan, never the world's hidden state.

pub mod average;
pub mod features;
pub mod learned;
pub mod net;
pub mod orca;
pub mod shield;

use crate::config::{Config, PolicyKind};
use crate::sensor::Scan;
use crate::sim::{Robot, Vec2, World};

/// What a policy may know at one decision step.
#[derive(Debug, Clone, Copy)]
pub struct PolicyInput<'a> {
    /// Episode time (s).
    pub time_s: f64,
    /// Simulation step (s).
    pub dt: f64,
    /// The robot's own state, goal included.
    pub robot: Robot,
    pub scan: &'a Scan,
}

impl<'a> PolicyInput<'a> {
    pub fn new(world: &World, scan: &'a Scan) -> Self {
        PolicyInput {
            time_s: world.time(),
            dt: world.dt(),
            robot: world.robot,
            scan,
        }
    }
}

/// A per-environment controller.
pub trait Policy: Send {
    /// Name used in tables and CSV rows.
    fn name(&self) -> &'static str;
    /// Forgets everything about the previous episode.
    fn reset(&mut self);
    /// Velocity command (m/s; the simulator rescales it to at most v_max).
    fn act(&mut self, obs: &PolicyInput) -> Vec2;
}

/// The per-environment policy `config.policy.kind` names; learned policies are batched
/// across environments instead (see [`learned::Agent`]) and give an error here.
pub fn build(config: &Config) -> anyhow::Result<Box<dyn Policy>> {
    match config.policy.kind {
        PolicyKind::Orca => Ok(Box::new(orca::OrcaRobot::new(
            &config.policy.orca,
            config.sim.dt,
        ))),
        kind => anyhow::bail!(
            "policy `{}` is a trained network: evaluate it with `bnbrl eval --checkpoint DIR` \
             (a folder written by `bnbrl train`)",
            kind.name()
        ),
    }
}
