//! One environment as the evaluation (and later training) loop drives it: the world, the
//! sensor, the intrusion bookkeeping and an optional trajectory recording. A step allocates
//! nothing unless recording is on.

use crate::belief::Belief;
use crate::config::{Config, Scenario};
use crate::eval::intrusion::{INTRUSION_HORIZON, IntrusionTracker};
use crate::eval::metrics::{EpisodeResult, ShieldTally};
use crate::eval::record::Recording;
use crate::policy::shield::{Shield, Track};
use crate::policy::{Policy, PolicyInput};
use crate::sensor::{Lidar, Scan};
use crate::sim::seeds::{SENSOR_NOISE_STREAM, rng_from};
use crate::sim::{Outcome, Vec2, World};

pub struct EpisodeRunner {
    world: World,
    lidar: Lidar,
    scan: Scan,
    intrusion: IntrusionTracker,
    path_length: f64,
    min_gap: f64,
    /// `eval.discomfort_distance_m` (m) and this episode's discomfort steps.
    discomfort_distance: f64,
    discomfort_steps: u32,
    discomfort_gap_sum: f64,
    /// The noisy sensor's generator, seeded from the episode seed on its own stream, so the
    /// crowd of a noisy episode is the standard one's.
    noise_rng: rand_chacha::ChaCha8Rng,
    /// Set by the colliding step (the world names a human only on a collision, which ends the
    /// episode): the human hit was undetected in the scan the robot acted on.
    collided_unseen: bool,
    /// The safety shield, when `shield.enabled`, and what it did this episode.
    shield: Option<Shield>,
    shield_tally: ShieldTally,
    recording: Option<Recording>,
}

impl EpisodeRunner {
    /// An environment of `scenario`: `config` with the scenario applied to the world and the
    /// sensor ([`Scenario::apply`]).
    pub fn new(config: &Config, scenario: Scenario, record: bool) -> Self {
        let config = &scenario.apply(config);
        let world = World::new(&config.sim);
        EpisodeRunner {
            lidar: Lidar::new(&config.sensor, scenario, &config.blink),
            scan: Scan::default(),
            intrusion: IntrusionTracker::new(config.sim.human_count),
            path_length: 0.0,
            min_gap: f64::INFINITY,
            discomfort_distance: config.eval.discomfort_distance_m,
            discomfort_steps: 0,
            discomfort_gap_sum: 0.0,
            noise_rng: rng_from(0, SENSOR_NOISE_STREAM),
            collided_unseen: false,
            shield: config.shield.enabled.then(|| Shield::new(config)),
            shield_tally: ShieldTally::default(),
            recording: record.then(Recording::default),
            world,
        }
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn scan(&self) -> &Scan {
        &self.scan
    }

    /// Starts the episode of `seed` and takes the first scan.
    pub fn reset(&mut self, seed: u64) {
        self.world.reset(seed);
        self.intrusion.reset();
        self.path_length = 0.0;
        self.min_gap = f64::INFINITY;
        self.discomfort_steps = 0;
        self.discomfort_gap_sum = 0.0;
        self.collided_unseen = false;
        self.shield_tally = ShieldTally::default();
        if let Some(shield) = &mut self.shield {
            shield.reset();
        }
        if self.lidar.is_noisy() {
            self.noise_rng = rng_from(seed, SENSOR_NOISE_STREAM);
        }
        self.scan_world();
        if let Some(r) = &mut self.recording {
            r.clear();
            r.push_state(&self.world, &self.scan);
        }
    }

    pub fn observation(&self) -> PolicyInput<'_> {
        PolicyInput::new(&self.world, &self.scan)
    }

    /// The velocity to execute for the policy's `command`: the shield's, given the policy's
    /// predicted track of each detected human and its beliefs, when the shield is on; else
    /// `command` itself. Call once per decision step, before [`EpisodeRunner::step`].
    pub fn shield_command<'b>(
        &mut self,
        command: Vec2,
        track: impl Fn(usize) -> Option<Track>,
        beliefs: impl Iterator<Item = &'b Belief>,
    ) -> Vec2 {
        let Some(shield) = &mut self.shield else {
            return command;
        };
        let out = shield.filter(command, &self.world.robot, &self.scan, track, beliefs);
        self.shield_tally.record(&out);
        if let Some(r) = &mut self.recording {
            r.mark_shielded(out.changed);
        }
        out.velocity
    }

    /// Applies the robot's command for one step and scans the new state. Returns the outcome
    /// once the episode has ended.
    pub fn step(&mut self, action: Vec2) -> Option<Outcome> {
        self.intrusion
            .begin_step(self.world.robot.position, &self.scan, &self.world.humans);
        let report = self.world.step(action);
        self.intrusion.observe(&self.world.humans);
        self.path_length += report.robot_distance;
        self.min_gap = self.min_gap.min(report.min_gap);
        // A colliding step (gap < 0) is a collision, not discomfort.
        if (0.0..self.discomfort_distance).contains(&report.min_gap) {
            self.discomfort_steps += 1;
            self.discomfort_gap_sum += report.min_gap;
        }
        // `self.scan` is still the scan the action was chosen on.
        if let Some(i) = report.collided_with {
            self.collided_unseen = !self.scan.detected.get(i).copied().unwrap_or(false);
        }
        self.scan_world();
        if let Some(r) = &mut self.recording {
            r.push_state(&self.world, &self.scan);
        }
        report.outcome
    }

    /// Scans the world, through the noisy sensor's perturbation when it has one.
    fn scan_world(&mut self) {
        self.lidar.scan(&self.world, &mut self.scan);
        self.lidar.perturb(&mut self.scan, &mut self.noise_rng);
    }

    /// Completes the intrusion look-ahead by advancing the crowd alone, and returns the
    /// episode's result. Call once the episode has ended.
    pub fn finish(&mut self, index: usize, seed: u64) -> EpisodeResult {
        let outcome = self
            .world
            .outcome()
            .expect("finish() is called after the episode ended");
        let steps = self.world.steps();
        let time_s = self.world.time();
        for _ in 0..INTRUSION_HORIZON {
            if !self.intrusion.has_open_windows() {
                break;
            }
            self.world.step_crowd_only();
            self.intrusion.observe(&self.world.humans);
        }
        EpisodeResult {
            index,
            seed,
            outcome,
            steps,
            time_s,
            path_length: self.path_length,
            decision_steps: self.intrusion.decision_steps,
            intrusion_steps: self.intrusion.intrusion_steps,
            intrusion_min_dist_sum: self.intrusion.min_dist_sum,
            min_gap: self.min_gap,
            discomfort_steps: self.discomfort_steps,
            discomfort_gap_sum: self.discomfort_gap_sum,
            collided_unseen: self.collided_unseen,
            shield: self.shield.as_ref().map(|_| self.shield_tally),
        }
    }

    /// The recorded states of the current episode, when recording is on.
    /// Records the beliefs the policy holds now (when recording).
    pub fn record_beliefs<'a>(&mut self, beliefs: impl Iterator<Item = &'a crate::belief::Belief>) {
        if let Some(r) = &mut self.recording {
            r.push_beliefs(&self.world, self.scan.blind, beliefs);
        }
    }

    pub fn recording(&self) -> Option<&Recording> {
        self.recording.as_ref()
    }

    /// Runs a whole episode of `seed` with `policy`.
    pub fn run(&mut self, policy: &mut dyn Policy, index: usize, seed: u64) -> EpisodeResult {
        self.reset(seed);
        policy.reset();
        loop {
            let command = policy.act(&self.observation());
            let action = self.shield_command(command, |_| None, std::iter::empty());
            if self.step(action).is_some() {
                return self.finish(index, seed);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy;
    use crate::sim::Planar;

    #[test]
    fn episode_runs_to_an_outcome_and_counts_every_decision_step() {
        let config = Config::default();
        let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
        let mut p = policy::build(&config).unwrap();
        let r = runner.run(p.as_mut(), 0, 11);
        assert_eq!(r.decision_steps, r.steps);
        assert!(r.steps >= 1 && r.steps <= 200);
        assert!((r.time_s - f64::from(r.steps) * 0.25).abs() < 1e-12);
        assert!(r.path_length > 0.0 && r.path_length <= f64::from(r.steps) * 0.25 + 1e-9);
        assert!(r.intrusion_steps <= r.decision_steps);
        if r.outcome == Outcome::Collision {
            assert!(r.min_gap < 0.0);
        } else {
            assert!(r.min_gap >= 0.0);
        }
    }

    #[test]
    fn path_length_and_time_of_straight_walks_to_the_goal_are_the_hand_computed_ones() {
        let mut config = Config::default();
        config.sim.human_count = 0;
        let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
        // Straight at `speed` m/s from the origin to a goal 10 m ahead: the goal counts once
        // the robot is within its 0.3 m radius, after 9.7 m, and the whole last step counts.
        let mut walk = |speed: f64| {
            runner.reset(5);
            runner.world.robot.position = Vec2::new(0.0, 0.0);
            runner.world.robot.goal = Vec2::new(0.0, 10.0);
            while runner.step(Vec2::new(0.0, speed)).is_none() {}
            runner.finish(0, 5)
        };
        let fast = walk(1.0); // 0.25 m per step: ⌈9.7 / 0.25⌉ = 39 steps
        assert_eq!((fast.outcome, fast.steps), (Outcome::Success, 39));
        assert!((fast.time_s - 9.75).abs() < 1e-12 && (fast.path_length - 9.75).abs() < 1e-9);
        let slow = walk(0.5); // 0.125 m per step: ⌈9.7 / 0.125⌉ = 78 steps
        assert_eq!((slow.outcome, slow.steps), (Outcome::Success, 78));
        assert!((slow.time_s - 19.5).abs() < 1e-12 && (slow.path_length - 9.75).abs() < 1e-9);
        // A command above v_max (1 m/s) is rescaled to it, and so is the path length.
        let capped = walk(3.0);
        assert_eq!(capped.steps, 39);
        assert!((capped.path_length - 9.75).abs() < 1e-9);
        // NT and PL are means over the successful episodes.
        let s = crate::eval::metrics::summarize(&[fast, slow]);
        assert!(
            (s.nt_s.unwrap() - 14.625).abs() < 1e-12 && (s.pl_m.unwrap() - 9.75).abs() < 1e-9,
            "{s:?}"
        );
    }

    #[test]
    fn episodes_are_reproducible_and_independent_of_runner_history() {
        let config = Config::default();
        let mut p = policy::build(&config).unwrap();
        let mut fresh = EpisodeRunner::new(&config, Scenario::Blink, false);
        let a = fresh.run(p.as_mut(), 3, 99);
        let mut used = EpisodeRunner::new(&config, Scenario::Blink, false);
        used.run(p.as_mut(), 0, 5);
        used.run(p.as_mut(), 1, 6);
        let b = used.run(p.as_mut(), 3, 99);
        assert_eq!(a, b);
    }

    /// A runner whose robot at the origin faces +x with human 0 standing 0.7 m away at
    /// `bearing` (rad) and human 1 far away, rescanned.
    fn runner_with_human_at(bearing: f64) -> EpisodeRunner {
        let mut config = Config::default();
        config.sim.human_count = 2;
        config.sim.goal_change_interval_s = 0.0;
        config.sim.respawn_at_goal = false;
        let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
        runner.reset(1);
        let w = &mut runner.world;
        w.robot.position = Vec2::ZERO;
        w.robot.heading = 0.0;
        w.robot.goal = Vec2::new(0.0, 6.0);
        let spots = [
            Vec2::new(0.7 * bearing.cos(), 0.7 * bearing.sin()),
            Vec2::new(-5.0, -5.0),
        ];
        for (h, p) in w.humans.iter_mut().zip(spots) {
            h.position = p;
            h.goal = p;
            h.velocity = Vec2::ZERO;
            h.radius = 0.3;
        }
        runner.lidar.scan(&runner.world, &mut runner.scan);
        runner
    }

    #[test]
    fn collision_with_a_human_behind_the_fov_counts_as_unseen() {
        // 270° FoV: a human straight behind is in the blind spot; the robot backs into it.
        let mut behind = runner_with_human_at(std::f64::consts::PI);
        assert!(!behind.scan.detected[0]);
        assert_eq!(behind.step(Vec2::new(-1.0, 0.0)), Some(Outcome::Collision));
        let r = behind.finish(0, 1);
        assert!(r.collided_unseen);
        // A human straight ahead is detected: driving into it is a seen collision.
        let mut ahead = runner_with_human_at(0.0);
        assert!(ahead.scan.detected[0]);
        assert_eq!(ahead.step(Vec2::new(1.0, 0.0)), Some(Outcome::Collision));
        assert!(!ahead.finish(0, 1).collided_unseen);
        // Not colliding leaves the flag clear.
        let mut away = runner_with_human_at(std::f64::consts::PI);
        assert_eq!(away.step(Vec2::new(1.0, 0.0)), None);
        assert!(!away.collided_unseen);
    }

    #[test]
    fn discomfort_counts_the_steps_closer_than_the_distance_and_their_gaps() {
        // Human 0 stands 0.7 m ahead: a gap of 0.1 m (radii 0.3 + 0.3).
        let mut r = runner_with_human_at(0.0);
        assert_eq!(r.step(Vec2::ZERO), None); // stays at 0.1 m
        assert_eq!(r.step(Vec2::new(-1.0, 0.0)), None); // 0.1 m at the step's start
        assert_eq!(r.step(Vec2::new(-1.0, 0.0)), None); // 0.35 m and more
        let steps = (r.discomfort_steps, r.discomfort_gap_sum);
        assert_eq!(steps.0, 2);
        assert!((steps.1 - 0.2).abs() < 1e-12, "{steps:?}");
        // A collision step is not discomfort.
        let mut hit = runner_with_human_at(0.0);
        assert_eq!(hit.step(Vec2::new(1.0, 0.0)), Some(Outcome::Collision));
        assert_eq!(hit.discomfort_steps, 0);
    }

    #[test]
    fn noisy_episodes_keep_the_standard_crowd_and_perturb_only_the_scans() {
        let config = Config::default();
        let mut standard = EpisodeRunner::new(&config, Scenario::Standard, false);
        let mut noisy = EpisodeRunner::new(&config, Scenario::Noisy, false);
        let (mut differing, mut missed) = (0, 0);
        for r in [&mut standard, &mut noisy] {
            r.reset(11);
        }
        for k in 0..40 {
            let action = Vec2::from_angle(0.1 * f64::from(k)) * 0.5;
            for r in [&mut standard, &mut noisy] {
                r.step(action);
            }
            assert!(standard.world.humans == noisy.world.humans, "step {k}");
            let (a, b) = (&standard.scan, &noisy.scan);
            missed += a.humans.len() - b.humans.len();
            differing += b
                .humans
                .iter()
                .filter(|h| h.position != standard.world.humans[h.id].position)
                .count();
        }
        assert!(
            differing > 0 && missed > 0,
            "{differing} noisy, {missed} missed"
        );
        // The same episode again draws the same noise.
        let mut again = EpisodeRunner::new(&config, Scenario::Noisy, false);
        again.reset(11);
        noisy.reset(11);
        assert_eq!(again.scan, noisy.scan);
    }

    #[test]
    fn recording_holds_one_state_per_step_plus_the_initial_one() {
        let config = Config::default();
        let mut runner = EpisodeRunner::new(&config, Scenario::Standard, true);
        let mut p = policy::build(&config).unwrap();
        let r = runner.run(p.as_mut(), 0, 4);
        let rec = runner.recording().unwrap();
        assert_eq!(
            rec.rows.len(),
            (r.steps as usize + 1) * (1 + config.sim.human_count)
        );
    }
}
