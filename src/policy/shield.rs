//! The velocity shield: between any policy and the robot, the velocity closest to the
//! policy's command that keeps the robot clear, for τ seconds, of every human it knows of
//! (`docs/design.md`, "Safety shield").
//!
//! Each known human adds one ORCA half-plane, with the robot taking the whole avoidance effort
//! (the humans do not react to the robot), and RVO2's linear programs find the velocity: 2
//! inside the speed disc, 3 (the least-violating velocity) when no velocity is clear of all.
//! The half-planes are linearised at the command itself, so a command that is already clear
//! of every human passes unchanged, bit for bit.
//!
//! A human is known when the scan the policy acted on detects it (moving with the velocity of
//! its predicted track where the policy has a predictor, else of its last two detections, else
//! standing) or, for the belief-aided policies, when a belief places it (moving along the
//! belief's predicted track, its disc grown with the belief's age).

use crate::belief::Belief;
use crate::config::{Config, ShieldConfig};
use crate::predict::HORIZON;
use crate::sensor::Scan;
use crate::sim::orca::{Line, OrcaAgent, OrcaParams, orca_line_sharing, satisfies_all, solve};
use crate::sim::{Planar, Robot, Vec2};

/// A detected human's predicted world-frame positions at t + 1 … t + K (m).
pub type Track = [[f32; 2]; HORIZON];

/// What one call of [`Shield::filter`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shielded {
    /// The velocity to execute (m/s).
    pub velocity: Vec2,
    /// Whether it differs from the command.
    pub changed: bool,
    /// ‖executed − command‖ with both inside the speed disc (m/s); 0 when unchanged.
    pub change: f64,
}

/// What a shield did over a span of decisions (an episode, a training run).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShieldTally {
    /// Decision steps whose command it changed.
    pub changed_steps: u32,
    /// Sum over those steps of ‖executed − command‖ (m/s).
    pub change_sum: f64,
}

impl ShieldTally {
    /// Counts one call of [`Shield::filter`].
    pub fn record(&mut self, out: &Shielded) {
        if out.changed {
            self.changed_steps += 1;
            self.change_sum += out.change;
        }
    }

    /// Both spans together.
    pub fn plus(self, other: ShieldTally) -> ShieldTally {
        ShieldTally {
            changed_steps: self.changed_steps + other.changed_steps,
            change_sum: self.change_sum + other.change_sum,
        }
    }
}

/// One environment's shield. Allocates nothing per step once its buffers have grown to the
/// crowd size.
#[derive(Debug, Clone)]
pub struct Shield {
    settings: ShieldConfig,
    dt: f64,
    /// The largest human radius the crowd can have (m): the sensor reports positions only.
    human_radius: f64,
    v_max: f64,
    params: OrcaParams,
    /// (generation, position) of each human id in the previous decision's scan.
    previous: Vec<Option<(u32, Vec2)>>,
    lines: Vec<Line>,
    proj_lines: Vec<Line>,
}

impl Shield {
    pub fn new(config: &Config) -> Self {
        let humans = config.sim.human_count;
        let settings = config.shield.clone();
        Shield {
            params: OrcaParams {
                neighbor_dist: settings.neighbor_dist_m,
                max_neighbors: usize::MAX,
                time_horizon: settings.horizon_s,
                time_step: config.sim.dt,
            },
            settings,
            dt: config.sim.dt,
            human_radius: config.sim.human_radius_max,
            v_max: config.sim.robot_v_max,
            previous: vec![None; humans],
            lines: Vec::with_capacity(2 * humans),
            proj_lines: Vec::with_capacity(2 * humans),
        }
    }

    /// Forgets the previous episode's detections.
    pub fn reset(&mut self) {
        self.previous.fill(None);
    }

    /// Keeps `scan`'s detections for the next decision's velocity estimates, as
    /// [`Shield::filter`] does: a replayed episode calls it in place of each filtered step.
    pub fn remember(&mut self, scan: &Scan) {
        self.previous.fill(None);
        for h in &scan.humans {
            if let Some(slot) = self.previous.get_mut(h.id) {
                *slot = Some((h.generation, h.position));
            }
        }
    }

    /// The velocity to execute for `command` (m/s), given the scan the policy acted on, its
    /// predicted track of each detected human (`track(id)`) and its beliefs. Call once per
    /// decision step, in order: the velocity estimates difference consecutive scans.
    pub fn filter<'b>(
        &mut self,
        command: Vec2,
        robot: &Robot,
        scan: &Scan,
        track: impl Fn(usize) -> Option<Track>,
        beliefs: impl Iterator<Item = &'b Belief>,
    ) -> Shielded {
        let me = OrcaAgent {
            position: robot.position,
            // Linearised at what the simulator would execute (it rescales to v_max).
            velocity: command.clamp_norm(self.v_max),
            pref_velocity: command,
            radius: robot.radius + self.settings.margin_m,
            max_speed: self.v_max,
        };
        self.lines.clear();
        for h in &scan.humans {
            let velocity = self.detected_velocity(h.id, h.generation, h.position, &track);
            self.constrain(&me, h.position, velocity, self.human_radius);
        }
        self.remember(scan);
        if self.settings.use_beliefs {
            let max_age = self.settings.belief_max_age_s;
            for b in beliefs {
                let age_s = f64::from(b.age) * self.dt;
                if age_s > max_age || scan.detected.get(b.id).copied().unwrap_or(false) {
                    continue;
                }
                let velocity = self.track_velocity(b.position, b.trajectory[HORIZON - 1]);
                let radius = self.human_radius + self.settings.belief_growth_m_per_s * age_s;
                self.constrain(&me, b.position, velocity, radius);
            }
        }
        if self.lines.is_empty() || satisfies_all(&self.lines, me.velocity) {
            return Shielded {
                velocity: command,
                changed: false,
                change: 0.0,
            };
        }
        let velocity = solve(&self.lines, self.v_max, me.velocity, &mut self.proj_lines);
        Shielded {
            velocity,
            changed: true,
            change: (velocity - me.velocity).norm(),
        }
    }

    /// A detected human's velocity estimate (m/s): its predicted track's mean velocity when
    /// the policy predicts, else the displacement since the previous scan, else zero.
    fn detected_velocity(
        &self,
        id: usize,
        generation: u32,
        position: Vec2,
        track: &impl Fn(usize) -> Option<Track>,
    ) -> Vec2 {
        if self.settings.use_predictions
            && let Some(t) = track(id)
        {
            let [x, y] = t[HORIZON - 1];
            return self.track_velocity(position, Vec2::new(f64::from(x), f64::from(y)));
        }
        match self.previous.get(id).copied().flatten() {
            Some((g, before)) if g == generation => (position - before) / self.dt,
            _ => Vec2::ZERO,
        }
    }

    /// The mean velocity (m/s) of a track from `position` now to `last`, K steps ahead.
    fn track_velocity(&self, position: Vec2, last: Vec2) -> Vec2 {
        (last - position) / (HORIZON as f64 * self.dt)
    }

    /// Adds the half-plane that keeps `me` clear of a disc of `radius` at `position` moving
    /// with `velocity`, if it is within the neighbour distance.
    fn constrain(&mut self, me: &OrcaAgent, position: Vec2, velocity: Vec2, radius: f64) {
        if (position - me.position).norm_squared() >= self.params.neighbor_dist.powi(2) {
            return;
        }
        let human = OrcaAgent {
            position,
            velocity,
            pref_velocity: velocity,
            radius,
            max_speed: f64::INFINITY,
        };
        self.lines
            .push(orca_line_sharing(me, &human, &self.params, 1.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scenario;
    use crate::sensor::Lidar;
    use crate::sim::{Outcome, World};

    /// A world with the robot at the origin facing +x, its goal 12 m ahead, and two humans:
    /// human 0 at `human` walking at 1 m/s towards `human_goal`, human 1 far away, standing.
    fn scene(human: Vec2, human_goal: Vec2) -> (Config, World) {
        let mut config = Config::default();
        config.sim.human_count = 2;
        config.sim.goal_change_interval_s = 0.0;
        config.sim.respawn_at_goal = false;
        let mut world = World::new(&config.sim);
        world.reset(1);
        world.robot.position = Vec2::ZERO;
        world.robot.velocity = Vec2::ZERO;
        world.robot.heading = 0.0;
        world.robot.goal = Vec2::new(12.0, 0.0);
        let far = Vec2::new(-6.0, -6.0);
        for (h, (p, g)) in world
            .humans
            .iter_mut()
            .zip([(human, human_goal), (far, far)])
        {
            h.position = p;
            h.goal = g;
            h.velocity = Vec2::ZERO;
            h.radius = 0.3;
            h.v_pref = 1.0;
        }
        (config, world)
    }

    /// Drives straight at +x at full speed for up to 40 steps, through the shield or not.
    fn drive_straight(shielded: bool) -> (Option<Outcome>, u32) {
        let (config, mut world) = scene(Vec2::new(5.0, 0.02), Vec2::new(-10.0, 0.02));
        let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
        let mut scan = Scan::default();
        let mut shield = Shield::new(&config);
        let mut changed = 0;
        for _ in 0..40 {
            lidar.scan(&world, &mut scan);
            let command = Vec2::new(1.0, 0.0);
            let out = shield.filter(command, &world.robot, &scan, |_| None, std::iter::empty());
            let velocity = if shielded { out.velocity } else { command };
            changed += u32::from(out.changed);
            if let Some(outcome) = world.step(velocity).outcome {
                return (Some(outcome), changed);
            }
        }
        (None, changed)
    }

    #[test]
    fn a_robot_driving_at_a_detected_human_walking_towards_it_does_not_collide() {
        assert_eq!(drive_straight(false).0, Some(Outcome::Collision));
        let (outcome, changed) = drive_straight(true);
        assert_ne!(outcome, Some(Outcome::Collision));
        assert!(changed > 0);
    }

    #[test]
    fn with_no_human_in_view_or_in_belief_the_command_passes_bit_for_bit() {
        let (mut config, world) = scene(Vec2::new(4.5, 0.0), Vec2::new(4.5, 0.0));
        // A long horizon, so that the human straight ahead would constrain if it counted.
        config.shield.horizon_s = 10.0;
        let mut shield = Shield::new(&config);
        let empty = Scan::default();
        for command in [
            Vec2::new(0.3, -0.1),
            Vec2::new(7.0, 7.0),
            Vec2::new(-0.0, 0.0),
            Vec2::new(1e-300, -1e300),
        ] {
            let out = shield.filter(command, &world.robot, &empty, |_| None, std::iter::empty());
            assert_eq!(out.velocity.x.to_bits(), command.x.to_bits());
            assert_eq!(out.velocity.y.to_bits(), command.y.to_bits());
            assert!(!out.changed && out.change == 0.0);
        }
        // A detected human beyond the neighbour distance (4.5 m > 4 m) does not constrain;
        // within it, the same human does.
        let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
        let mut scan = Scan::default();
        lidar.scan(&world, &mut scan);
        assert!(scan.detected[0]);
        let command = Vec2::new(1.0, 0.0);
        let out = shield.filter(command, &world.robot, &scan, |_| None, std::iter::empty());
        assert_eq!(out.velocity, command);
        config.shield.neighbor_dist_m = 5.0;
        let out =
            Shield::new(&config).filter(command, &world.robot, &scan, |_| None, std::iter::empty());
        assert!(out.changed, "{out:?}");
    }

    fn belief_at(position: Vec2, age: u32) -> Belief {
        Belief::standing(0, position, age)
    }

    #[test]
    fn a_believed_human_behind_the_robot_constrains_the_command() {
        let (config, world) = scene(Vec2::new(-0.9, 0.0), Vec2::new(-0.9, 0.0));
        // The sensor is blind: only the belief tells of the human.
        let with_belief = |shield: &mut Shield, command: Vec2, belief: &Belief| {
            shield.filter(
                command,
                &world.robot,
                &Scan::default(),
                |_| None,
                [belief].into_iter(),
            )
        };
        let mut shield = Shield::new(&config);
        let backwards = Vec2::new(-1.0, 0.0);
        let belief = belief_at(Vec2::new(-0.9, 0.0), 2);
        let out = with_belief(&mut shield, backwards, &belief);
        assert!(out.changed, "{out:?}");
        assert!(
            out.velocity.x > -0.3,
            "backs into the believed human: {out:?}"
        );
        assert!((out.change - (out.velocity - backwards).norm()).abs() < 1e-12);
        // Driving away from it is left alone.
        let forwards = Vec2::new(1.0, 0.0);
        assert_eq!(
            with_belief(&mut shield, forwards, &belief).velocity,
            forwards
        );
        // Without beliefs, or once the belief is older than the limit, nothing constrains.
        let mut no_beliefs = config.clone();
        no_beliefs.shield.use_beliefs = false;
        let out = with_belief(&mut Shield::new(&no_beliefs), backwards, &belief);
        assert_eq!(out.velocity, backwards);
        let old = belief_at(Vec2::new(-0.9, 0.0), 9);
        assert_eq!(
            with_belief(&mut shield, backwards, &old).velocity,
            backwards
        );
    }

    proptest::proptest! {
        /// One detected human, not touching the robot: whatever the command, the shielded
        /// velocity is finite and inside the speed disc; and when the human stands, held for
        /// τ it keeps the robot's disc (with the margin) clear of the human's. The truncated
        /// velocity obstacle of one disc is convex, so its tangent half-plane holds no
        /// colliding velocity, and for a standing human v = 0 is in that half-plane, so the
        /// program always finds one. (A walking human can leave no clear velocity in the
        /// half-plane; then program 3 only does its best.)
        #[test]
        fn one_human_is_never_closer_than_the_radii_within_the_horizon(
            px in -3.5..3.5f64, py in -3.5..3.5f64, walk in proptest::prop_oneof![proptest::strategy::Just(0.0), 0.0..1.0f64], heading in -3.2..3.2f64,
            cx in -2.0..2.0f64, cy in -2.0..2.0f64, tau in 0.3..3.0f64,
        ) {
            let mut config = Config::default();
            config.sim.human_count = 1;
            config.shield.horizon_s = tau;
            let mut shield = Shield::new(&config);
            let combined = config.sim.robot_radius + config.shield.margin_m + config.sim.human_radius_max;
            let position = Vec2::new(px, py);
            proptest::prop_assume!(position.norm() > combined + 1e-3);
            let robot = Robot {
                position: Vec2::ZERO,
                velocity: Vec2::ZERO,
                goal: Vec2::new(10.0, 0.0),
                radius: config.sim.robot_radius,
                v_max: config.sim.robot_v_max,
                heading: 0.0,
            };
            let velocity = Vec2::from_angle(heading) * walk;
            let scan = |p: Vec2| Scan {
                time_s: 0.0,
                blind: false,
                detected: vec![true],
                humans: vec![crate::sensor::SensedHuman { id: 0, generation: 0, position: p }],
            };
            // Two decisions, so that the second knows the human's velocity from the scans.
            let command = Vec2::new(cx, cy);
            shield.filter(command, &robot, &scan(position - velocity * config.sim.dt), |_| None, std::iter::empty());
            let out = shield.filter(command, &robot, &scan(position), |_| None, std::iter::empty());
            proptest::prop_assert!(out.velocity.is_finite());
            if out.changed {
                proptest::prop_assert!(out.velocity.norm() <= config.sim.robot_v_max + 1e-9);
            } else {
                proptest::prop_assert_eq!(out.velocity, command);
            }
            let executed = out.velocity.clamp_norm(config.sim.robot_v_max);
            if walk == 0.0 {
                let gap = crate::sim::geom::closest_approach(position, velocity - executed, tau);
                proptest::prop_assert!(gap >= combined - 1e-6, "gap {gap} < {combined}: {out:?}");
            }
        }
    }

    #[test]
    fn a_predicted_track_sets_the_velocity_of_a_detected_human() {
        // A human ahead and to the right, standing by its scans but predicted to walk into
        // the robot's path within τ: the shield reacts only when it may use the prediction.
        let (mut config, world) = scene(Vec2::new(1.5, -1.0), Vec2::new(1.5, -1.0));
        let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
        let mut scan = Scan::default();
        lidar.scan(&world, &mut scan);
        let crossing = |id: usize| {
            (id == 0).then(|| std::array::from_fn(|k| [1.5, -1.0 + 0.25 * (k as f32 + 1.0)]))
        };
        let command = Vec2::new(1.0, 0.0);
        let out =
            Shield::new(&config).filter(command, &world.robot, &scan, crossing, std::iter::empty());
        assert!(out.changed, "{out:?}");
        config.shield.use_predictions = false;
        let out =
            Shield::new(&config).filter(command, &world.robot, &scan, crossing, std::iter::empty());
        assert!(!out.changed, "{out:?}");
    }
}
