//! The holonomic crowd world (SPEC §1): one robot and circle-crossing humans driven by ORCA.
//!
//! Order of one step, from the state at time t:
//! 1. every human's new velocity is solved by ORCA from the frozen snapshot at t (humans see
//!    each other, and the robot only when `sim.human_robot_share` > 0: the reactive scenario);
//! 2. the robot's action is rescaled to at most `robot_v_max`;
//! 3. collision (any robot–human gap < 0) and success (robot centre strictly within its radius
//!    of the goal) are checked along the whole step, from the two linear motions; when both
//!    happen in one step the earlier one decides (a tie counts as a collision);
//! 4. everybody moves (p ← p + v·dt), the clock advances;
//! 5. goal changes (every `goal_change_interval_s`, each human with the configured probability)
//!    and respawns of humans that reached their goal;
//! 6. the time limit turns a still-running episode into a timeout.
//!
//! Randomness: the scenario generator (robot start and goal) and one generator per human slot
//! are all seeded from the episode seed. Keeping one stream per human means a human's draws do
//! not depend on how often another human was redrawn, so scenarios stay as similar as possible
//! across policies: only the rejection tests of spawns and goals look at the robot.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::geom::{Planar, Vec2, closest_approach, first_entry_time};
use super::orca::{self, OrcaAgent, OrcaParams, OrcaWorkspace};
use super::seeds::rng_from;
use crate::config::SimConfig;

/// Upper bound on redraws of a spawn position or goal before the last draw is accepted, so a
/// crowded configuration can never hang the simulator.
const MAX_SPAWN_TRIES: usize = 1000;

/// Speeds below this (m/s) do not change the robot's heading.
const HEADING_SPEED_EPS: f64 = 1e-9;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Human {
    pub position: Vec2,
    pub velocity: Vec2,
    pub goal: Vec2,
    pub radius: f64,
    /// Preferred speed (m/s): ORCA's speed limit for this human.
    pub v_pref: f64,
    /// Increments each time this slot is respawned as a new person.
    pub generation: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    pub position: Vec2,
    pub velocity: Vec2,
    pub goal: Vec2,
    pub radius: f64,
    pub v_max: f64,
    /// Direction of the last non-zero velocity (rad); faces the goal at episode start.
    pub heading: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Outcome {
    Success,
    Collision,
    Timeout,
}

impl Outcome {
    pub const ALL: [Outcome; 3] = [Outcome::Success, Outcome::Collision, Outcome::Timeout];

    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::Timeout => "timeout",
        }
    }
}

/// What happened during one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Set when this step ended the episode.
    pub outcome: Option<Outcome>,
    /// Smallest robot–human gap (edge to edge, m) along the step; +∞ without humans.
    pub min_gap: f64,
    /// Distance travelled by the robot during the step (m).
    pub robot_distance: f64,
    /// On a collision: the slot of the human the robot touched first during the step.
    pub collided_with: Option<usize>,
}

pub struct World {
    cfg: SimConfig,
    orca_params: OrcaParams,
    max_steps: u32,
    goal_change_every: Option<u32>,
    pub robot: Robot,
    pub humans: Vec<Human>,
    steps: u32,
    outcome: Option<Outcome>,
    spawn_fallbacks: u32,
    scenario_rng: ChaCha8Rng,
    human_rngs: Vec<ChaCha8Rng>,
    /// Humans spawned at the next reset (≤ `cfg.human_count`; a training curriculum lowers it).
    crowd_size: usize,
    // Reused buffers: a step allocates nothing.
    orca_agents: Vec<OrcaAgent>,
    new_velocities: Vec<Vec2>,
    orca_ws: OrcaWorkspace,
}

impl World {
    /// A world for `cfg`; call [`World::reset`] before stepping.
    pub fn new(cfg: &SimConfig) -> World {
        let n = cfg.human_count;
        let mut world = World {
            cfg: cfg.clone(),
            orca_params: OrcaParams::from_config(&cfg.human_orca, cfg.dt),
            max_steps: cfg.max_steps(),
            goal_change_every: cfg.goal_change_interval_steps(),
            robot: Robot {
                position: Vec2::ZERO,
                velocity: Vec2::ZERO,
                goal: Vec2::ZERO,
                radius: cfg.robot_radius,
                v_max: cfg.robot_v_max,
                heading: 0.0,
            },
            humans: Vec::with_capacity(n),
            steps: 0,
            outcome: None,
            spawn_fallbacks: 0,
            scenario_rng: rng_from(0, 0),
            human_rngs: (0..n).map(|i| rng_from(0, i as u64 + 1)).collect(),
            crowd_size: n,
            orca_agents: Vec::with_capacity(n + 1),
            new_velocities: vec![Vec2::ZERO; n],
            orca_ws: OrcaWorkspace::with_capacity(n + 1),
        };
        world.reset(0);
        world
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    pub fn dt(&self) -> f64 {
        self.cfg.dt
    }

    /// Steps taken since the reset.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Simulated time since the reset (s).
    pub fn time(&self) -> f64 {
        f64::from(self.steps) * self.cfg.dt
    }

    pub fn max_steps(&self) -> u32 {
        self.max_steps
    }

    /// The episode's end, once reached.
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// Spawns and goals this episode that could not meet the clearance rule in
    /// `MAX_SPAWN_TRIES` draws and took the best draw instead.
    pub fn spawn_fallbacks(&self) -> u32 {
        self.spawn_fallbacks
    }

    /// Episodes from the next [`World::reset`] on have `humans` humans (at most
    /// `sim.human_count`, which bounds every buffer): slots `0..humans` of the full crowd, so
    /// an episode is a pure function of (config, crowd size, seed).
    pub fn set_crowd_size(&mut self, humans: usize) {
        self.crowd_size = humans.min(self.cfg.human_count);
    }

    /// Humans spawned at each reset.
    pub fn crowd_size(&self) -> usize {
        self.crowd_size
    }

    /// Starts the episode of `seed`: a pure function of (config, crowd size, seed).
    pub fn reset(&mut self, seed: u64) {
        self.scenario_rng = rng_from(seed, 0);
        for (i, rng) in self.human_rngs.iter_mut().enumerate() {
            *rng = rng_from(seed, i as u64 + 1);
        }
        self.steps = 0;
        self.outcome = None;

        let half = self.cfg.arena_half_width;
        self.spawn_fallbacks = 0;
        let min_distance = self.cfg.min_start_goal_distance;
        let rng = &mut self.scenario_rng;
        let (start, goal) = best_draw(MAX_SPAWN_TRIES, &mut self.spawn_fallbacks, || {
            let s = Vec2::new(
                rng.random_range(-half..=half),
                rng.random_range(-half..=half),
            );
            let g = Vec2::new(
                rng.random_range(-half..=half),
                rng.random_range(-half..=half),
            );
            ((s, g), s.distance(g) - min_distance)
        });
        self.robot.position = start;
        self.robot.goal = goal;
        self.robot.velocity = Vec2::ZERO;
        self.robot.heading = (goal - start).heading();

        self.humans.clear();
        for i in 0..self.crowd_size {
            let human = self.spawn_circle_crossing(i, 0);
            self.humans.push(human);
        }
    }

    /// A new circle-crossing human for slot `slot` (attributes drawn afresh), placed so that it
    /// keeps clear of every other agent's position and goal, robot included.
    fn spawn_circle_crossing(&mut self, slot: usize, generation: u32) -> Human {
        let cfg = &self.cfg;
        let rng = &mut self.human_rngs[slot];
        let radius = lerp(
            cfg.human_radius_min,
            cfg.human_radius_max,
            rng.random::<f64>(),
        );
        let v_pref = lerp(
            cfg.human_v_pref_min,
            cfg.human_v_pref_max,
            rng.random::<f64>(),
        );
        let humans = &self.humans;
        let robot = &self.robot;
        let position = best_draw(MAX_SPAWN_TRIES, &mut self.spawn_fallbacks, || {
            let p = circle_point(rng, cfg.circle_radius, v_pref * cfg.spawn_noise_scale);
            let margin =
                clearance_margin(p, radius, slot, humans, robot, cfg.spawn_clearance, |h| {
                    [h.position, h.goal]
                });
            (p, margin)
        });
        Human {
            position,
            velocity: Vec2::ZERO,
            goal: -position,
            radius,
            v_pref,
            generation,
        }
    }

    /// A new goal on the circle for human `slot`, clear of every other agent's goal.
    fn new_goal(&mut self, slot: usize) -> Vec2 {
        let cfg = &self.cfg;
        let rng = &mut self.human_rngs[slot];
        let me = self.humans[slot];
        let humans = &self.humans;
        let robot = &self.robot;
        best_draw(MAX_SPAWN_TRIES, &mut self.spawn_fallbacks, || {
            let g = circle_point(rng, cfg.circle_radius, me.v_pref * cfg.spawn_noise_scale);
            let margin = clearance_margin(
                g,
                me.radius,
                slot,
                humans,
                robot,
                cfg.spawn_clearance,
                |h| [h.goal, h.goal],
            );
            (g, margin)
        })
    }

    /// Solves ORCA for every human from the current snapshot into `new_velocities`.
    fn solve_human_velocities(&mut self) {
        let pad = self.cfg.human_orca.radius_padding;
        let cruise = self.cfg.humans_cruise_at_v_pref;
        self.orca_agents.clear();
        self.orca_agents
            .extend(self.humans.iter().map(|h| OrcaAgent {
                position: h.position,
                velocity: h.velocity,
                pref_velocity: if cruise {
                    human_pref_velocity(h) * h.v_pref
                } else {
                    human_pref_velocity(h)
                },
                radius: h.radius + pad,
                max_speed: h.v_pref,
            }));
        let n = self.humans.len();
        let share = self.cfg.human_robot_share;
        if share <= 0.0 {
            orca::step_velocities(
                &self.orca_agents,
                &self.orca_params,
                &mut self.orca_ws,
                &mut self.new_velocities[..n],
            );
            return;
        }
        // Humans that see the robot: it is one more ORCA neighbour (last in the list), moving
        // with the velocity it executed last step, toward which they take `share` of the
        // avoidance (½ toward each other, as before).
        self.orca_agents.push(OrcaAgent {
            position: self.robot.position,
            velocity: self.robot.velocity,
            pref_velocity: self.robot.velocity,
            radius: self.robot.radius + pad,
            max_speed: self.robot.v_max,
        });
        for i in 0..n {
            self.new_velocities[i] = orca::new_velocity_sharing(
                &self.orca_agents[i],
                &self.orca_agents,
                Some(i),
                &self.orca_params,
                &mut self.orca_ws,
                |j| if j == n { share } else { 0.5 },
            );
        }
    }

    /// Moves every human with its solved velocity and advances the clock, then applies goal
    /// changes and respawns.
    fn advance_crowd(&mut self) {
        let dt = self.cfg.dt;
        for (h, v) in self.humans.iter_mut().zip(&self.new_velocities) {
            h.velocity = *v;
            h.position += *v * dt;
        }
        self.steps += 1;
        if let Some(every) = self.goal_change_every
            && self.steps.is_multiple_of(every)
        {
            for slot in 0..self.humans.len() {
                let change =
                    self.human_rngs[slot].random::<f64>() < self.cfg.goal_change_probability;
                if change {
                    self.humans[slot].goal = self.new_goal(slot);
                }
            }
        }
        if self.cfg.respawn_at_goal {
            for slot in 0..self.humans.len() {
                let h = self.humans[slot];
                if h.position.distance(h.goal) < h.radius {
                    self.humans[slot] = self.spawn_circle_crossing(slot, h.generation + 1);
                }
            }
        }
    }

    /// One step with the robot commanding velocity `action` (m/s, rescaled to at most v_max).
    /// Stepping a finished episode changes nothing and reports its outcome again.
    pub fn step(&mut self, action: Vec2) -> StepReport {
        if let Some(outcome) = self.outcome {
            return StepReport {
                outcome: Some(outcome),
                min_gap: f64::INFINITY,
                robot_distance: 0.0,
                collided_with: None,
            };
        }
        let dt = self.cfg.dt;
        self.solve_human_velocities();
        // A non-finite command is a policy bug; the robot stands still rather than teleporting.
        let v_robot = if action.is_finite() {
            action.clamp_norm(self.robot.v_max)
        } else {
            Vec2::ZERO
        };

        // (time of first contact within the step (s), human slot).
        let mut first_contact: Option<(f64, usize)> = None;
        let mut min_gap = f64::INFINITY;
        for (i, (h, v_h)) in self.humans.iter().zip(&self.new_velocities).enumerate() {
            let rel_p = h.position - self.robot.position;
            let rel_v = *v_h - v_robot;
            let reach = h.radius + self.robot.radius;
            if let Some(s) = first_entry_time(rel_p, rel_v, reach, dt)
                && first_contact.is_none_or(|(c, _)| s < c)
            {
                first_contact = Some((s, i));
            }
            min_gap = min_gap.min(closest_approach(rel_p, rel_v, dt) - reach);
        }
        let goal_time = first_entry_time(
            self.robot.position - self.robot.goal,
            v_robot,
            self.robot.radius,
            dt,
        );

        self.robot.position += v_robot * dt;
        self.robot.velocity = v_robot;
        if v_robot.norm() > HEADING_SPEED_EPS {
            self.robot.heading = v_robot.heading();
        }
        self.advance_crowd();

        let collision_time = first_contact.map(|(s, _)| s);
        self.outcome = match (collision_time, goal_time) {
            (Some(c), Some(g)) if g < c => Some(Outcome::Success),
            (Some(_), _) => Some(Outcome::Collision),
            (None, Some(_)) => Some(Outcome::Success),
            (None, None) if self.steps >= self.max_steps => Some(Outcome::Timeout),
            (None, None) => None,
        };
        StepReport {
            outcome: self.outcome,
            min_gap,
            robot_distance: v_robot.norm() * dt,
            collided_with: first_contact
                .filter(|_| self.outcome == Some(Outcome::Collision))
                .map(|(_, i)| i),
        }
    }

    /// Advances only the crowd by one step, the robot frozen where it is. Standard humans never
    /// react to the robot, so this continues their true future after the episode has ended
    /// (reactive ones see a robot that stands still there) (used for
    /// the intrusion metric's look-ahead).
    pub fn step_crowd_only(&mut self) {
        self.solve_human_velocities();
        self.advance_crowd();
    }
}

/// Preferred velocity of a human: the unit vector toward its goal when it is more than 1 m
/// away, else the raw goal vector (reference behaviour; ORCA then caps the speed at v_pref).
pub fn human_pref_velocity(h: &Human) -> Vec2 {
    let to_goal = h.goal - h.position;
    if to_goal.norm() > 1.0 {
        to_goal.normalized()
    } else {
        to_goal
    }
}

fn lerp(lo: f64, hi: f64, u: f64) -> f64 {
    lo + (hi - lo) * u
}

/// A point on the circle of `radius` at a uniform angle, plus U(-0.5, 0.5)·`noise` per axis.
fn circle_point(rng: &mut ChaCha8Rng, radius: f64, noise: f64) -> Vec2 {
    let angle = rng.random::<f64>() * std::f64::consts::TAU;
    let nx = (rng.random::<f64>() - 0.5) * noise;
    let ny = (rng.random::<f64>() - 0.5) * noise;
    Vec2::from_angle(angle) * radius + Vec2::new(nx, ny)
}

/// Clearance margin (m) of point `p` for a human of `radius` in slot `slot`: the smallest
/// `distance − (r_i + r_j + clearance)` over the points `points_of` gives for every other human
/// and over the robot's position and goal. Non-negative means the point is acceptable.
fn clearance_margin(
    p: Vec2,
    radius: f64,
    slot: usize,
    humans: &[Human],
    robot: &Robot,
    clearance: f64,
    points_of: impl Fn(&Human) -> [Vec2; 2],
) -> f64 {
    let robot_min = radius + robot.radius + clearance;
    let mut margin =
        (p.distance(robot.position) - robot_min).min(p.distance(robot.goal) - robot_min);
    for (j, h) in humans.iter().enumerate() {
        if j != slot {
            let min = radius + h.radius + clearance;
            for q in points_of(h) {
                margin = margin.min(p.distance(q) - min);
            }
        }
    }
    margin
}

/// Draws until `draw` returns a non-negative margin, at most `tries` times. When no draw is
/// acceptable, the one with the largest margin is kept and `fallbacks` counts it: with 20
/// humans and the SPEC's 0.5 m clearance the rule is sometimes infeasible (the reference then
/// loops forever).
fn best_draw<T>(tries: usize, fallbacks: &mut u32, mut draw: impl FnMut() -> (T, f64)) -> T {
    let mut best = draw();
    for _ in 1..tries {
        if best.1 >= 0.0 {
            return best.0;
        }
        let next = draw();
        if next.1 > best.1 {
            best = next;
        }
    }
    if best.1 < 0.0 {
        *fallbacks += 1;
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(cfg: SimConfig, seed: u64) -> World {
        let mut w = World::new(&cfg);
        w.reset(seed);
        w
    }

    fn no_humans() -> SimConfig {
        SimConfig {
            human_count: 0,
            ..SimConfig::default()
        }
    }

    #[test]
    fn same_seed_gives_identical_episode() {
        let run = |seed| {
            let mut w = world(SimConfig::default(), seed);
            let mut trace = Vec::new();
            for k in 0..120 {
                let a = Vec2::from_angle(0.05 * k as f64);
                w.step(a);
                trace.push((w.robot, w.humans.clone()));
            }
            trace
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn reset_respects_start_goal_distance_and_spawn_clearance() {
        // The SPEC's 0.5 m clearance cannot be met for all 20 humans in most resets (measured:
        // 46 of 500 resets meet it, ~1.9 best-draw fallbacks per reset); 0.25 m almost always
        // can (481 of 500), so the exact rule is checked there.
        let cfg = SimConfig {
            spawn_clearance: 0.25,
            ..SimConfig::default()
        };
        let mut strict_resets = 0;
        for seed in 0..50 {
            let w = world(cfg.clone(), seed);
            // When a draw had to fall back to the best of its tries, the rule could not be met
            // (see `spawns_never_overlap_with_the_default_clearance`); every other reset must
            // meet it exactly.
            let strict = w.spawn_fallbacks() == 0;
            strict_resets += usize::from(strict);
            assert!(w.robot.position.distance(w.robot.goal) >= cfg.min_start_goal_distance);
            assert!(w.robot.position.x.abs() <= 6.0 && w.robot.goal.y.abs() <= 6.0);
            assert_eq!(w.humans.len(), 20);
            for (i, h) in w.humans.iter().enumerate() {
                assert!((0.3..=0.5).contains(&h.radius) && (0.5..=1.5).contains(&h.v_pref));
                assert_eq!(h.goal, -h.position);
                let r = h.position.norm();
                assert!((r - cfg.circle_radius).abs() <= 1.5, "spawn radius {r}");
                if !strict {
                    continue;
                }
                let min_robot = h.radius + cfg.robot_radius + cfg.spawn_clearance;
                assert!(h.position.distance(w.robot.position) >= min_robot);
                assert!(h.position.distance(w.robot.goal) >= min_robot);
                for other in &w.humans[..i] {
                    let min = h.radius + other.radius + cfg.spawn_clearance;
                    assert!(h.position.distance(other.position) >= min);
                    assert!(h.position.distance(other.goal) >= min);
                }
            }
            let expected_heading = (w.robot.goal - w.robot.position).heading();
            assert!((w.robot.heading - expected_heading).abs() < 1e-12);
        }
        assert!(
            strict_resets >= 40,
            "only {strict_resets} of 50 resets met the clearance rule"
        );
    }

    #[test]
    fn spawns_never_overlap_with_the_default_clearance() {
        let mut fallbacks = 0;
        let mut w = World::new(&SimConfig::default());
        for seed in 0..100 {
            w.reset(seed);
            fallbacks += w.spawn_fallbacks();
            for (i, h) in w.humans.iter().enumerate() {
                assert!(h.position.distance(w.robot.position) > h.radius + 0.3);
                for other in &w.humans[..i] {
                    assert!(
                        h.position.distance(other.position) > h.radius + other.radius,
                        "seed {seed}"
                    );
                }
            }
        }
        // The best-draw fallback is the exception, not the rule.
        assert!(
            fallbacks < 100 * 20 / 4,
            "{fallbacks} fallbacks in 100 resets"
        );
    }

    #[test]
    fn robot_action_is_rescaled_to_v_max() {
        let mut w = world(no_humans(), 1);
        let start = w.robot.position;
        w.step(Vec2::new(3.0, 4.0));
        assert!((w.robot.velocity.norm() - 1.0).abs() < 1e-12);
        assert!(
            w.robot
                .position
                .distance(start + Vec2::new(0.6, 0.8) * 0.25)
                < 1e-12
        );
        // Shorter actions are kept as they are.
        w.step(Vec2::new(0.2, 0.0));
        assert_eq!(w.robot.velocity, Vec2::new(0.2, 0.0));
    }

    #[test]
    fn heading_follows_last_non_zero_velocity() {
        let mut w = world(no_humans(), 2);
        w.step(Vec2::new(0.0, 1.0));
        assert!((w.robot.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        w.step(Vec2::ZERO);
        assert!(
            (w.robot.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "standing still keeps heading"
        );
    }

    /// `humans` humans that keep their goals and never respawn (scripted scenes).
    fn frozen_crowd(humans: usize) -> SimConfig {
        SimConfig {
            human_count: humans,
            goal_change_interval_s: 0.0,
            respawn_at_goal: false,
            ..SimConfig::default()
        }
    }

    /// A world with one scripted human, goal changes and respawns off.
    fn scripted(human: Human, robot_pos: Vec2, goal: Vec2) -> World {
        let mut w = world(frozen_crowd(1), 3);
        w.robot.position = robot_pos;
        w.robot.goal = goal;
        w.humans[0] = human;
        w
    }

    fn standing_human(p: Vec2) -> Human {
        Human {
            position: p,
            velocity: Vec2::ZERO,
            goal: p,
            radius: 0.3,
            v_pref: 1.0,
            generation: 0,
        }
    }

    #[test]
    fn pass_through_within_one_step_is_a_collision() {
        // A fast robot jumps from x = 0 to x = 2 in one step past a human standing at x = 1:
        // both end points are 1 m from the human's centre (gap 0.4 m), the midpoint is on it.
        let mut w = scripted(
            standing_human(Vec2::new(1.0, 0.0)),
            Vec2::new(0.0, 0.0),
            Vec2::new(5.0, 5.0),
        );
        w.robot.v_max = 8.0;
        let report = w.step(Vec2::new(8.0, 0.0));
        assert_eq!(report.outcome, Some(Outcome::Collision));
        assert!(report.min_gap < 0.0);
        assert!(
            w.robot.position.distance(w.humans[0].position) - 0.6 > 0.0,
            "end points do not overlap"
        );
    }

    #[test]
    fn a_collision_names_the_human_touched_first() {
        let mut w = world(frozen_crowd(2), 3);
        w.robot.position = Vec2::ZERO;
        w.robot.goal = Vec2::new(-5.0, 5.0);
        w.robot.v_max = 8.0;
        // Both lie on the robot's path; slot 1 is nearer, so it is touched first.
        w.humans[0] = standing_human(Vec2::new(1.5, 0.0));
        w.humans[1] = standing_human(Vec2::new(0.9, 0.0));
        let report = w.step(Vec2::new(8.0, 0.0));
        assert_eq!(report.outcome, Some(Outcome::Collision));
        assert_eq!(report.collided_with, Some(1));
        // No collision, no human named.
        let mut w = scripted(
            standing_human(Vec2::new(-5.0, -5.0)),
            Vec2::ZERO,
            Vec2::new(5.0, 5.0),
        );
        assert_eq!(w.step(Vec2::new(1.0, 0.0)).collided_with, None);
    }

    #[test]
    fn passing_the_goal_within_one_step_is_a_success() {
        let mut w = scripted(
            standing_human(Vec2::new(-5.0, -5.0)),
            Vec2::new(0.0, 0.0),
            Vec2::new(0.125, 0.0),
        );
        assert_eq!(w.step(Vec2::new(1.0, 0.0)).outcome, Some(Outcome::Success));
        // Overshoot: the step ends 1 m beyond the goal, farther than the robot radius.
        let mut w = scripted(
            standing_human(Vec2::new(-5.0, -5.0)),
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
        );
        w.robot.v_max = 8.0;
        let report = w.step(Vec2::new(8.0, 0.0));
        assert!(
            w.robot.position.distance(w.robot.goal) >= 0.3,
            "ends beyond the goal"
        );
        assert_eq!(report.outcome, Some(Outcome::Success));
    }

    #[test]
    fn earlier_event_decides_when_both_happen_in_one_step() {
        // Goal at x = 0.5, human beyond it at x = 1.5: the goal is reached first.
        let mut w = scripted(
            standing_human(Vec2::new(1.5, 0.0)),
            Vec2::new(0.0, 0.0),
            Vec2::new(0.5, 0.0),
        );
        w.robot.v_max = 8.0;
        assert_eq!(w.step(Vec2::new(8.0, 0.0)).outcome, Some(Outcome::Success));
        // Human at x = 0.5, goal beyond it: collision first.
        let mut w = scripted(
            standing_human(Vec2::new(0.5, 0.0)),
            Vec2::new(-0.7, 0.0),
            Vec2::new(1.5, 0.0),
        );
        w.robot.v_max = 8.0;
        assert_eq!(
            w.step(Vec2::new(8.0, 0.0)).outcome,
            Some(Outcome::Collision)
        );
    }

    #[test]
    fn time_limit_ends_in_timeout_after_max_steps() {
        let mut w = world(no_humans(), 4);
        for _ in 0..199 {
            assert_eq!(w.step(Vec2::ZERO).outcome, None);
        }
        assert_eq!(w.step(Vec2::ZERO).outcome, Some(Outcome::Timeout));
        assert_eq!(w.steps(), 200);
        assert!((w.time() - 50.0).abs() < 1e-12);
        // A finished episode stays finished.
        assert_eq!(w.step(Vec2::new(1.0, 0.0)).outcome, Some(Outcome::Timeout));
        assert_eq!(w.steps(), 200);
    }

    #[test]
    fn human_reaching_its_goal_is_respawned_with_new_generation() {
        let cfg = SimConfig {
            human_count: 3,
            goal_change_interval_s: 0.0,
            ..SimConfig::default()
        };
        let mut w = world(cfg.clone(), 5);
        let near_goal = Human {
            position: Vec2::new(2.0, 2.0),
            goal: Vec2::new(2.1, 2.0),
            ..w.humans[1]
        };
        w.humans[1] = near_goal;
        w.robot.position = Vec2::new(-3.0, -3.0);
        w.step(Vec2::ZERO);
        let h = w.humans[1];
        assert_eq!(h.generation, 1);
        assert!(
            (h.position.norm() - cfg.circle_radius).abs() <= 1.5,
            "respawned on the circle"
        );
        assert_eq!(h.goal, -h.position);
        assert_eq!(h.velocity, Vec2::ZERO);
        assert_eq!(w.humans[0].generation, 0);
    }

    #[test]
    fn goal_changes_happen_only_at_interval_instants() {
        let cfg = SimConfig {
            goal_change_probability: 1.0,
            respawn_at_goal: false,
            ..SimConfig::default()
        };
        let mut w = world(cfg.clone(), 6);
        let goals = |w: &World| w.humans.iter().map(|h| h.goal).collect::<Vec<_>>();
        let initial = goals(&w);
        for _ in 0..19 {
            w.step_crowd_only();
            assert_eq!(goals(&w), initial, "goals changed before 5 s");
        }
        w.step_crowd_only(); // t = 5 s
        let changed = goals(&w);
        assert!(
            changed.iter().zip(&initial).all(|(a, b)| a != b),
            "with probability 1 every goal changes"
        );
        for g in &changed {
            assert!(
                (g.norm() - cfg.circle_radius).abs() <= 1.5,
                "new goal on the circle"
            );
        }
        let cfg = SimConfig {
            goal_change_probability: 0.0,
            respawn_at_goal: false,
            ..cfg
        };
        let mut w = world(cfg, 6);
        let initial = goals(&w);
        for _ in 0..40 {
            w.step_crowd_only();
        }
        assert_eq!(goals(&w), initial, "with probability 0 no goal changes");
    }

    #[test]
    fn humans_ignore_the_robot() {
        // The same crowd, once with a robot driving through it and once advanced alone: the
        // robot sits far from every spawn and goal so no redraw depends on it, and its goal is
        // out of reach so the episode does not end.
        let mut a = world(SimConfig::default(), 9);
        let mut b = world(SimConfig::default(), 9);
        for w in [&mut a, &mut b] {
            w.robot.position = Vec2::new(40.0, 40.0);
            w.robot.goal = Vec2::new(80.0, 80.0);
        }
        for k in 0..120 {
            assert_eq!(a.step(Vec2::from_angle(k as f64)).outcome, None);
            b.step_crowd_only();
        }
        assert!(a.humans == b.humans, "crowd motion depended on the robot");
    }

    #[test]
    fn reactive_humans_give_way_to_a_robot_in_their_path() {
        // A human walking at 1 m/s along x toward a robot standing 4 m ahead, on its line.
        let walker = || {
            let mut h = standing_human(Vec2::new(-4.0, 0.0));
            h.goal = Vec2::new(8.0, 0.0);
            h
        };
        let run = |share: f64| {
            let mut w = scripted(walker(), Vec2::ZERO, Vec2::new(0.0, 30.0));
            w.cfg.human_robot_share = share;
            let mut closest = f64::INFINITY;
            // Contact after 3.4 s (13.6 steps) for a human that ignores the robot.
            for _ in 0..24 {
                let report = w.step(Vec2::ZERO);
                closest = closest.min(report.min_gap);
                if report.outcome.is_some() {
                    break;
                }
            }
            (closest, w.outcome())
        };
        let (ignoring, outcome) = run(0.0);
        assert!(ignoring < 0.0 && outcome == Some(Outcome::Collision));
        for share in [0.5, 1.0] {
            let (gap, outcome) = run(share);
            assert!(
                gap > 0.0 && outcome.is_none(),
                "share {share}: gap {gap}, {outcome:?}"
            );
        }
    }

    #[test]
    fn humans_cruise_at_their_preferred_speed_only_when_asked() {
        let mut fast = standing_human(Vec2::new(-4.0, 3.0));
        fast.goal = Vec2::new(8.0, 3.0);
        fast.v_pref = 2.0;
        let speed = |cruise: bool| {
            let mut w = scripted(fast, Vec2::new(0.0, -3.0), Vec2::new(0.0, -30.0));
            w.cfg.humans_cruise_at_v_pref = cruise;
            w.step(Vec2::ZERO);
            w.humans[0].velocity.norm()
        };
        assert!((speed(false) - 1.0).abs() < 1e-9, "unit preferred velocity");
        assert!((speed(true) - 2.0).abs() < 1e-9, "cruising at v_pref");
    }

    #[test]
    fn human_pref_velocity_is_unit_far_and_raw_near() {
        let mut h = standing_human(Vec2::ZERO);
        h.goal = Vec2::new(3.0, 4.0);
        assert!((human_pref_velocity(&h).norm() - 1.0).abs() < 1e-12);
        h.goal = Vec2::new(0.3, 0.4);
        assert_eq!(human_pref_velocity(&h), Vec2::new(0.3, 0.4));
    }

    #[test]
    fn a_smaller_crowd_spawns_fewer_humans_from_the_next_reset_and_steps_them() {
        let mut w = world(SimConfig::default(), 3);
        w.set_crowd_size(5);
        assert_eq!(w.humans.len(), 20, "the episode under way keeps its crowd");
        w.reset(3);
        assert_eq!(w.humans.len(), 5);
        assert!(w.humans.iter().all(|h| h.generation == 0));
        let before: Vec<Vec2> = w.humans.iter().map(|h| h.position).collect();
        for _ in 0..40 {
            w.step(Vec2::ZERO);
        }
        assert_eq!(w.humans.len(), 5);
        assert!(w.humans.iter().zip(&before).all(|(h, p)| h.position != *p));
        w.set_crowd_size(0);
        w.reset(3);
        assert!(w.humans.is_empty());
        w.step(Vec2::new(1.0, 0.0));
        w.set_crowd_size(99);
        assert_eq!(w.crowd_size(), 20, "capped at sim.human_count");
    }
}
