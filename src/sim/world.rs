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

#[cfg(test)]
impl Human {
    /// A person standing still at `position`, for scripted test scenes: radius 0.3 m, preferred
    /// speed 1 m/s, first generation.
    pub(crate) fn standing(position: Vec2) -> Self {
        Self {
            position,
            velocity: Vec2::ZERO,
            goal: position,
            radius: 0.3,
            v_pref: 1.0,
            generation: 0,
        }
    }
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
mod tests;
