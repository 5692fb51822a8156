//! The ORCA robot baseline (SPEC §6, `orca`): RVO2's ORCA toward the goal, on what the sensor
//! gives. Each detected human's velocity is estimated from its last two sensed positions; a
//! human no longer detected is extrapolated at constant velocity for `memory_s`, then
//! forgotten. The sensor reports no size, so every human is assumed to have
//! `assumed_human_radius`. As in the reference, the robot takes half of the avoidance effort
//! (ORCA's reciprocity assumption) although the humans never react to it.

use crate::config::OrcaPolicyConfig;
use crate::policy::{Policy, PolicyInput};
use crate::sim::orca::{self, OrcaAgent, OrcaParams, OrcaWorkspace};
use crate::sim::{Planar, Vec2};

/// Tolerance (s) when comparing sensing times.
const TIME_EPS: f64 = 1e-9;

/// What the robot remembers of one human.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    generation: u32,
    /// Last sensed position (m) and when it was sensed (s).
    position: Vec2,
    seen_at: f64,
    /// Velocity estimate from the last two sensed positions (m/s); zero after one sighting.
    velocity: Vec2,
}

pub struct OrcaRobot {
    cfg: OrcaPolicyConfig,
    params: OrcaParams,
    /// Indexed by the sensor's human id.
    tracks: Vec<Option<Track>>,
    neighbours: Vec<OrcaAgent>,
    ws: OrcaWorkspace,
}

impl OrcaRobot {
    pub fn new(cfg: &OrcaPolicyConfig, dt: f64) -> Self {
        OrcaRobot {
            cfg: cfg.clone(),
            params: OrcaParams::from_config(&cfg.orca, dt),
            tracks: Vec::new(),
            neighbours: Vec::new(),
            ws: OrcaWorkspace::default(),
        }
    }

    /// Folds the scan into the tracks and drops those unseen for longer than the memory.
    fn update_tracks(&mut self, obs: &PolicyInput) {
        let now = obs.time_s;
        // One track slot per human slot of the scan, sized once (no allocation per step).
        let slots = obs
            .scan
            .detected
            .len()
            .max(obs.scan.humans.iter().map(|h| h.id + 1).max().unwrap_or(0));
        if self.tracks.len() < slots {
            self.tracks.resize(slots, None);
            self.neighbours.reserve(slots);
            self.ws.reserve(slots);
        }
        for h in &obs.scan.humans {
            let slot = &mut self.tracks[h.id];
            let velocity = match slot {
                Some(t) if t.generation == h.generation && now - t.seen_at > TIME_EPS => {
                    (h.position - t.position) / (now - t.seen_at)
                }
                _ => Vec2::ZERO,
            };
            *slot = Some(Track {
                generation: h.generation,
                position: h.position,
                seen_at: now,
                velocity,
            });
        }
        for slot in &mut self.tracks {
            if slot.is_some_and(|t| now - t.seen_at > self.cfg.memory_s + TIME_EPS) {
                *slot = None;
            }
        }
    }
}

impl Policy for OrcaRobot {
    fn name(&self) -> &'static str {
        "orca"
    }

    fn reset(&mut self) {
        self.tracks.fill(None);
    }

    fn act(&mut self, obs: &PolicyInput) -> Vec2 {
        self.update_tracks(obs);
        let now = obs.time_s;
        let pad = self.cfg.orca.radius_padding;
        self.neighbours.clear();
        for t in self.tracks.iter().flatten() {
            // Extrapolated at constant velocity since it was last sensed (zero for humans seen now).
            let position = t.position + t.velocity * (now - t.seen_at);
            self.neighbours.push(OrcaAgent {
                position,
                velocity: t.velocity,
                pref_velocity: t.velocity,
                radius: self.cfg.assumed_human_radius + pad,
                max_speed: t.velocity.norm(),
            });
        }
        let r = &obs.robot;
        let to_goal = r.goal - r.position;
        // Reference rule, scaled to the robot's speed: full speed toward a goal more than 1 m
        // away, the raw goal vector closer in.
        let pref_velocity = if to_goal.norm() > 1.0 {
            to_goal.normalized() * r.v_max
        } else {
            to_goal
        };
        let me = OrcaAgent {
            position: r.position,
            velocity: r.velocity,
            pref_velocity,
            radius: r.radius + pad,
            max_speed: r.v_max,
        };
        orca::new_velocity(&me, &self.neighbours, None, &self.params, &mut self.ws)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::{Scan, SensedHuman};
    use crate::sim::Robot;

    fn robot_at_origin(goal: Vec2) -> Robot {
        Robot {
            position: Vec2::ZERO,
            velocity: Vec2::ZERO,
            goal,
            radius: 0.3,
            v_max: 1.0,
            heading: 0.0,
        }
    }

    fn scan(time_s: f64, humans: &[(usize, Vec2)]) -> Scan {
        Scan {
            time_s,
            blind: false,
            detected: vec![],
            humans: humans
                .iter()
                .map(|&(id, position)| SensedHuman {
                    id,
                    generation: 0,
                    position,
                })
                .collect(),
        }
    }

    fn act(p: &mut OrcaRobot, time_s: f64, robot: Robot, humans: &[(usize, Vec2)]) -> Vec2 {
        let s = scan(time_s, humans);
        p.act(&PolicyInput {
            time_s,
            dt: 0.25,
            robot,
            scan: &s,
        })
    }

    #[test]
    fn free_space_heads_straight_to_the_goal_at_full_speed() {
        let mut p = OrcaRobot::new(&OrcaPolicyConfig::default(), 0.25);
        let v = act(&mut p, 0.0, robot_at_origin(Vec2::new(3.0, 4.0)), &[]);
        assert!(v.distance(Vec2::new(0.6, 0.8)) < 1e-12);
        let v = act(&mut p, 0.25, robot_at_origin(Vec2::new(0.3, 0.4)), &[]);
        assert!(
            v.distance(Vec2::new(0.3, 0.4)) < 1e-12,
            "slows down within 1 m of the goal"
        );
    }

    #[test]
    fn velocity_is_estimated_from_the_last_two_sightings() {
        let mut p = OrcaRobot::new(&OrcaPolicyConfig::default(), 0.25);
        let goal = Vec2::new(10.0, 0.0);
        act(
            &mut p,
            0.0,
            robot_at_origin(goal),
            &[(2, Vec2::new(5.0, 3.0))],
        );
        assert_eq!(
            p.tracks[2].unwrap().velocity,
            Vec2::ZERO,
            "one sighting: no velocity yet"
        );
        act(
            &mut p,
            0.25,
            robot_at_origin(goal),
            &[(2, Vec2::new(5.0, 2.75))],
        );
        assert!(p.tracks[2].unwrap().velocity.distance(Vec2::new(0.0, -1.0)) < 1e-12);
    }

    #[test]
    fn lost_humans_are_extrapolated_then_forgotten() {
        let cfg = OrcaPolicyConfig {
            memory_s: 0.5,
            ..OrcaPolicyConfig::default()
        };
        let mut p = OrcaRobot::new(&cfg, 0.25);
        let goal = Vec2::new(10.0, 0.0);
        act(
            &mut p,
            0.0,
            robot_at_origin(goal),
            &[(0, Vec2::new(4.0, 2.0))],
        );
        act(
            &mut p,
            0.25,
            robot_at_origin(goal),
            &[(0, Vec2::new(4.0, 1.75))],
        );
        // Unseen at 0.5 s and 0.75 s: still tracked, extrapolated downward.
        act(&mut p, 0.5, robot_at_origin(goal), &[]);
        act(&mut p, 0.75, robot_at_origin(goal), &[]);
        assert_eq!(p.neighbours.len(), 1);
        assert!(p.neighbours[0].position.distance(Vec2::new(4.0, 1.25)) < 1e-12);
        // 0.75 s after the last sighting (> 0.5 s memory): forgotten.
        act(&mut p, 1.0, robot_at_origin(goal), &[]);
        assert!(p.neighbours.is_empty());
        p.reset();
        assert!(p.tracks.iter().all(Option::is_none));
    }

    #[test]
    fn a_human_straight_ahead_makes_the_robot_deviate() {
        let mut p = OrcaRobot::new(&OrcaPolicyConfig::default(), 0.25);
        let goal = Vec2::new(10.0, 0.0);
        let human = Vec2::new(2.0, 0.05);
        let v = act(&mut p, 0.0, robot_at_origin(goal), &[(0, human)]);
        assert!(
            v.y.abs() > 0.05 || v.x < 0.9,
            "ORCA ignored a human 2 m ahead: {v:?}"
        );
        assert!(v.norm() <= 1.0 + 1e-12);
    }
}
