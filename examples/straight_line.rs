//! The floor every learned policy must clear: a robot that drives straight at its goal at
//! v_max and ignores the crowd (humans never react to the robot either), on the same 500 test
//! episodes as `bnbrl eval`, for crowds of 0, 5, 10 and 20 humans.
//!
//! Measured (500 test episodes): SR 100 / 60.4 / 39.0 / 13.2 % for 0 / 5 / 10 / 20 humans; the
//! rest are collisions. A learned policy below these numbers has not yet learned to use what it
//! senses (the first 500k-step models, SR 1–5 % among 20 humans, were below it).
//!
//! Run: `cargo run --release --example straight_line [-- EPISODES]`.

use bnbrl::config::{Config, Scenario};
use bnbrl::eval::runner::EpisodeRunner;
use bnbrl::policy::{Policy, PolicyInput};
use bnbrl::sim::Outcome;
use bnbrl::sim::Vec2;

struct StraightToGoal;

impl Policy for StraightToGoal {
    fn name(&self) -> &'static str {
        "straight_to_goal"
    }

    fn reset(&mut self) {}

    /// Any command longer than v_max is rescaled to v_max by the simulator; the last step
    /// lands on the goal because success is checked along the step.
    fn act(&mut self, obs: &PolicyInput) -> Vec2 {
        obs.robot.goal - obs.robot.position
    }
}

fn main() -> anyhow::Result<()> {
    let episodes: usize = std::env::args().nth(1).map_or(Ok(500), |a| a.parse())?;
    println!("humans  SR %   CR %   TR %   ({episodes} test episodes)");
    for humans in [0usize, 5, 10, 20] {
        let mut config = Config::default();
        config.sim.human_count = humans;
        let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
        let mut counts = [0usize; 3];
        for i in 0..episodes {
            let seed = bnbrl::eval::test_episode_seed(config.eval.seed, i);
            let outcome = runner.run(&mut StraightToGoal, i, seed).outcome;
            counts[match outcome {
                Outcome::Success => 0,
                Outcome::Collision => 1,
                Outcome::Timeout => 2,
            }] += 1;
        }
        let pct = |c: usize| 100.0 * c as f64 / episodes as f64;
        println!(
            "{humans:>6} {:>5.1} {:>6.1} {:>6.1}",
            pct(counts[0]),
            pct(counts[1]),
            pct(counts[2])
        );
    }
    Ok(())
}
