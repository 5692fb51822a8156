//! The belief tracker of one environment (SPEC §4, the seed's Algorithm 1): where humans the
//! sensor has lost probably are.
//!
//! Per human id, at every step t (after the scan and the predictions of the detected humans):
//! 1. a human detected at t−1 and not at t becomes a belief, placed on its last predicted
//!    trajectory Û (at Û_t); each following step the belief advances one step along it;
//! 2. once a belief has two steps of history, the predictor re-predicts it from its belief
//!    history: B̂_{t+1:t+K} = f(B_{t−L:t−1}, N_{t−L:t−1}) ([`BeliefTracker::write_histories`],
//!    [`BeliefTracker::apply_predictions`]);
//! 3. a belief is dropped when its position falls inside the current detection region (it would
//!    be seen if it were there) — except while the sensor is blind — or farther than sensor
//!    range + 2ρ; it is replaced by the real track when the human is detected again; all beliefs
//!    are cleared at episode start;
//! 4. its age (steps since it became a belief) discounts its reward term by γ_bel^age.
//!
//! Choices where the SPEC is silent: a human detected at t−1 but not predicted then (seen at
//! only one step) leaves no belief — it has no trajectory to follow; "would be seen" tests a
//! disc of the smallest human radius (a human of any allowed size there would be detected); a
//! belief whose trajectory runs out before it is re-predicted continues at its last step's
//! displacement; a respawned person (new generation) never inherits the old person's belief.
//! Allocates nothing per step after construction.

use crate::predict::{HORIZON, OBS_LEN, ObservationWindows, Prediction};
use crate::sensor::{Lidar, Scan};
use crate::sim::{Robot, Vec2};

/// One believed human.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Belief {
    pub id: usize,
    pub generation: u32,
    /// Believed position now (world frame, m).
    pub position: Vec2,
    /// Believed positions at t + 1 … t + K.
    pub trajectory: [Vec2; HORIZON],
    /// Steps since it became a belief (0 at the step it did).
    pub age: u32,
    /// Belief positions of the last `OBS_LEN` steps, oldest first (`None`: not a belief then).
    history: [Option<Vec2>; OBS_LEN],
}

impl Belief {
    /// γ_bel^age: how much this belief's reward term counts.
    pub fn weight(&self, discount: f64) -> f64 {
        discount.powi(self.age as i32)
    }

    /// A belief that human `id` stands at `position`, `age` steps old, with no history: a
    /// fixture for the layers that read beliefs.
    #[cfg(test)]
    pub(crate) fn standing(id: usize, position: Vec2, age: u32) -> Belief {
        Belief {
            id,
            generation: 0,
            position,
            trajectory: [position; HORIZON],
            age,
            history: [None; OBS_LEN],
        }
    }

    /// Steps of belief history within the last `OBS_LEN`.
    pub fn history_len(&self) -> usize {
        self.history.iter().filter(|p| p.is_some()).count()
    }

    fn advance(&mut self) {
        let last = self.trajectory[HORIZON - 1];
        let before = if HORIZON >= 2 {
            self.trajectory[HORIZON - 2]
        } else {
            self.position
        };
        self.position = self.trajectory[0];
        self.trajectory.copy_within(1.., 0);
        self.trajectory[HORIZON - 1] = last + (last - before);
        self.age += 1;
        self.push_history();
    }

    fn push_history(&mut self) {
        self.history.copy_within(1.., 0);
        self.history[OBS_LEN - 1] = Some(self.position);
    }
}

/// Beliefs of one environment, one slot per human id.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BeliefTracker {
    beliefs: Vec<Option<Belief>>,
    /// Latest trajectory predicted for each detected human, with its generation.
    last_track: Vec<Option<(u32, [Vec2; HORIZON])>>,
    /// Generation of each human detected at the previous step.
    seen_before: Vec<Option<u32>>,
    seen_now: Vec<Option<u32>>,
    /// Radius of the disc tested by "it would be seen if it were there" (m).
    probe_radius: f64,
}

impl BeliefTracker {
    /// `probe_radius`: the smallest human radius (m).
    pub fn new(humans: usize, probe_radius: f64) -> Self {
        BeliefTracker {
            beliefs: vec![None; humans],
            last_track: vec![None; humans],
            seen_before: vec![None; humans],
            seen_now: vec![None; humans],
            probe_radius,
        }
    }

    /// Forgets everything (episode start).
    pub fn clear(&mut self) {
        self.beliefs.fill(None);
        self.last_track.fill(None);
        self.seen_before.fill(None);
    }

    pub fn beliefs(&self) -> impl Iterator<Item = &Belief> {
        self.beliefs.iter().flatten()
    }

    /// Whether some belief has the two steps of history its re-prediction needs.
    pub fn has_ready_beliefs(&self) -> bool {
        self.beliefs().any(|b| b.history_len() >= 2)
    }

    /// Updates the beliefs with the scan at t, then records the trajectories predicted at t
    /// for the detected humans (`predicted(id)`: positions at t + 1 … t + K, if predicted).
    /// Equivalent to [`BeliefTracker::observe`] followed by [`BeliefTracker::record_tracks`].
    pub fn update(
        &mut self,
        scan: &Scan,
        predicted: impl Fn(usize) -> Option<[Vec2; HORIZON]>,
        robot: &Robot,
        lidar: &Lidar,
    ) {
        self.observe(scan, robot, lidar);
        self.record_tracks(scan.humans.iter().map(|s| (s.id, s.generation)), predicted);
    }

    /// First half of a step, before this step's predictor call: advances the beliefs, lets
    /// detected humans replace theirs, turns humans lost at t into beliefs on the trajectory
    /// predicted at their last sighting, and drops beliefs by the rules of §4. Afterwards the
    /// belief histories of t are complete, so they can join the same predictor call as the
    /// detected humans' histories.
    pub fn observe(&mut self, scan: &Scan, robot: &Robot, lidar: &Lidar) {
        let n = self.beliefs.len();
        for b in self.beliefs.iter_mut().flatten() {
            b.advance();
        }
        self.seen_now.fill(None);
        for s in scan.humans.iter().filter(|s| s.id < n) {
            self.seen_now[s.id] = Some(s.generation);
            // The real track replaces any belief.
            self.beliefs[s.id] = None;
        }
        for id in 0..n {
            let (Some(generation), None) = (self.seen_before[id], self.seen_now[id]) else {
                continue;
            };
            // Lost at this step: follow its last predicted trajectory, if it had one.
            if let Some((g, track)) = self.last_track[id].take()
                && g == generation
            {
                let mut b = Belief {
                    id,
                    generation,
                    position: track[0],
                    trajectory: track,
                    age: 0,
                    history: [None; OBS_LEN],
                };
                // `track[0]` is the prediction for now: shift the rest forward.
                b.trajectory.copy_within(1.., 0);
                let (last, before) = (track[HORIZON - 1], track[HORIZON.saturating_sub(2)]);
                b.trajectory[HORIZON - 1] = last + (last - before);
                b.push_history();
                self.beliefs[id] = Some(b);
            }
        }
        let max_distance = lidar.range() + 2.0 * robot.radius;
        for slot in self.beliefs.iter_mut() {
            let Some(b) = slot else { continue };
            let rel = b.position - robot.position;
            let would_be_seen =
                !scan.blind && lidar.in_region(robot.heading, robot.radius, rel, self.probe_radius);
            if would_be_seen || rel.norm() > max_distance {
                *slot = None;
            }
        }
        std::mem::swap(&mut self.seen_before, &mut self.seen_now);
    }

    /// Second half of a step, after the predictor call: remembers the trajectory predicted at
    /// t for every human detected at t, given as (id, generation) (what a belief follows if
    /// the human is lost at t + 1).
    pub fn record_tracks(
        &mut self,
        detected: impl Iterator<Item = (usize, u32)>,
        predicted: impl Fn(usize) -> Option<[Vec2; HORIZON]>,
    ) {
        let n = self.last_track.len();
        for (id, generation) in detected.filter(|&(id, _)| id < n) {
            self.last_track[id] = predicted(id).map(|t| (generation, t));
        }
    }

    /// Writes the belief histories as scene `scene` of `out` (slot = human id): beliefs with at
    /// least two steps of history get their positions and visibility flags; every other slot
    /// is invisible, so the predictor predicts exactly the beliefs ready for re-prediction.
    pub fn write_histories(&self, out: &mut ObservationWindows, scene: usize) {
        let n = out.humans;
        for id in 0..n {
            let agent = scene * n + id;
            let vis = &mut out.visible[agent * OBS_LEN..(agent + 1) * OBS_LEN];
            vis.fill(false);
            let Some(b) = self.beliefs.get(id).copied().flatten() else {
                continue;
            };
            if b.history_len() < 2 {
                continue;
            }
            for (t, p) in b.history.iter().enumerate() {
                if let Some(p) = p {
                    vis[t] = true;
                    let i = (agent * OBS_LEN + t) * 2;
                    out.positions[i] = p.x as f32;
                    out.positions[i + 1] = p.y as f32;
                }
            }
        }
    }

    /// Replaces the trajectories of the beliefs the predictor predicted in scene `scene`.
    pub fn apply_predictions(&mut self, prediction: &Prediction, scene: usize, humans: usize) {
        for (id, slot) in self.beliefs.iter_mut().enumerate().take(humans) {
            let agent = scene * humans + id;
            let Some(b) = slot else { continue };
            if b.history_len() < 2 || prediction.predicted.get(agent) != Some(&true) {
                continue;
            }
            for k in 0..HORIZON {
                let m = prediction.mean(agent, k);
                b.trajectory[k] = Vec2::new(f64::from(m[0]), f64::from(m[1]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BlinkConfig, Scenario, SensorConfig};
    use crate::predict::Predictor;
    use crate::predict::const_vel::ConstantVelocity;
    use crate::sensor::SensedHuman;
    use crate::sim::Planar;

    fn robot() -> Robot {
        Robot {
            position: Vec2::ZERO,
            velocity: Vec2::ZERO,
            goal: Vec2::new(5.0, 0.0),
            radius: 0.3,
            v_max: 1.0,
            heading: 0.0,
        }
    }

    fn lidar(fov: f64) -> Lidar {
        let sensor = SensorConfig {
            fov_deg: fov,
            ..SensorConfig::default()
        };
        Lidar::new(&sensor, Scenario::Standard, &BlinkConfig::default())
    }

    fn scan(humans: &[(usize, u32, Vec2)], blind: bool) -> Scan {
        Scan {
            blind,
            humans: humans
                .iter()
                .map(|&(id, generation, position)| SensedHuman {
                    id,
                    generation,
                    position,
                })
                .collect(),
            ..Scan::default()
        }
    }

    /// The robot facing −x: humans at +x are outside a 90° FoV.
    fn facing_away() -> Robot {
        Robot {
            heading: std::f64::consts::PI,
            ..robot()
        }
    }

    /// Human `id` (generation 0) seen at `p`, predicted to move by `v` per step.
    fn sighted(b: &mut BeliefTracker, id: usize, p: Vec2, v: Vec2, r: &Robot, l: &Lidar) {
        b.update(&scan(&[(id, 0, p)], false), |_| Some(track(p, v)), r, l);
    }

    /// A straight trajectory from `p` with `v` per step.
    fn track(p: Vec2, v: Vec2) -> [Vec2; HORIZON] {
        std::array::from_fn(|k| p + v * (k + 1) as f64)
    }

    #[test]
    fn a_lost_human_follows_its_last_predicted_trajectory_one_step_per_step() {
        let (r, l) = (robot(), lidar(90.0));
        let mut b = BeliefTracker::new(2, 0.3);
        let p = Vec2::new(3.0, 0.5);
        let v = Vec2::new(0.0, 0.25);
        b.update(&scan(&[(0, 0, p)], false), |_| Some(track(p, v)), &r, &l);
        assert_eq!(b.beliefs().count(), 0, "a detected human is no belief");
        // Lost behind the robot's back (FoV 90°): heading 0, so put the belief outside the
        // wedge by turning the robot instead.
        let r2 = Robot {
            heading: std::f64::consts::PI,
            ..r
        };
        b.update(&scan(&[], false), |_| None, &r2, &l);
        let belief = *b.beliefs().next().expect("a belief");
        assert_eq!((belief.id, belief.age), (0, 0));
        assert!((belief.position - (p + v)).norm() < 1e-12);
        b.update(&scan(&[], false), |_| None, &r2, &l);
        let belief = *b.beliefs().next().unwrap();
        assert_eq!(belief.age, 1);
        assert!((belief.position - (p + v * 2.0)).norm() < 1e-12);
        assert!((belief.weight(0.9) - 0.9).abs() < 1e-12);
    }

    #[test]
    fn a_belief_inside_the_detection_region_is_dropped_unless_the_sensor_is_blind() {
        let (r, l) = (robot(), lidar(90.0));
        let p = Vec2::new(3.0, 0.0);
        let lost = |blind: bool| {
            let mut b = BeliefTracker::new(1, 0.3);
            b.update(
                &scan(&[(0, 0, p)], false),
                |_| Some(track(p, Vec2::ZERO)),
                &r,
                &l,
            );
            // Not detected although it stands in plain view: occluded, or the sensor is blind.
            b.update(&scan(&[], blind), |_| None, &r, &l);
            b.beliefs().count()
        };
        assert_eq!(lost(false), 0, "it would have been seen there");
        assert_eq!(lost(true), 1, "blind: nothing could be seen");
    }

    #[test]
    fn a_belief_beyond_range_plus_two_radii_is_dropped() {
        let r = facing_away();
        let l = lidar(90.0);
        let mut b = BeliefTracker::new(1, 0.3);
        let p = Vec2::new(5.4, 0.0);
        sighted(&mut b, 0, p, Vec2::new(0.15, 0.0), &r, &l);
        b.update(&scan(&[], false), |_| None, &r, &l);
        assert_eq!(b.beliefs().count(), 1, "5.55 m ≤ 5 + 2 · 0.3");
        b.update(&scan(&[], false), |_| None, &r, &l);
        assert_eq!(b.beliefs().count(), 0, "5.7 m > 5.6 m");
    }

    #[test]
    fn redetection_replaces_the_belief_and_clear_forgets_everything() {
        let r = facing_away();
        let l = lidar(90.0);
        let p = Vec2::new(2.0, 0.0);
        let mut b = BeliefTracker::new(1, 0.3);
        sighted(&mut b, 0, p, Vec2::ZERO, &r, &l);
        b.update(&scan(&[], false), |_| None, &r, &l);
        assert_eq!(b.beliefs().count(), 1);
        b.update(&scan(&[(0, 0, p)], false), |_| None, &r, &l);
        assert_eq!(b.beliefs().count(), 0);
        b.update(&scan(&[], false), |_| None, &r, &l);
        assert_eq!(
            b.beliefs().count(),
            0,
            "not predicted at its last sighting: no trajectory"
        );
        sighted(&mut b, 0, p, Vec2::ZERO, &r, &l);
        b.update(&scan(&[], false), |_| None, &r, &l);
        assert_eq!(b.beliefs().count(), 1);
        b.clear();
        assert_eq!(b.beliefs().count(), 0);
    }

    #[test]
    fn a_person_seen_once_leaves_no_belief_even_after_a_predicted_predecessor() {
        let r = facing_away();
        let l = lidar(90.0);
        let p = Vec2::new(2.0, 0.0);
        let mut b = BeliefTracker::new(1, 0.3);
        sighted(&mut b, 0, p, Vec2::ZERO, &r, &l);
        // Generation 1 seen without a prediction, then lost: no trajectory of its own.
        b.update(&scan(&[(0, 1, p)], false), |_| None, &r, &l);
        b.update(&scan(&[], false), |_| None, &r, &l);
        assert_eq!(b.beliefs().count(), 0);
    }

    #[test]
    fn beliefs_with_two_steps_of_history_are_re_predicted() {
        let r = facing_away();
        let l = lidar(90.0);
        let p = Vec2::new(2.0, 1.0);
        let v = Vec2::new(0.2, 0.0);
        let mut b = BeliefTracker::new(3, 0.3);
        b.update(&scan(&[(1, 0, p)], false), |_| Some(track(p, v)), &r, &l);
        b.update(&scan(&[], false), |_| None, &r, &l);
        let mut obs = ObservationWindows::new(1, 3);
        b.write_histories(&mut obs, 0);
        assert!(
            !obs.visible.iter().any(|&x| x),
            "one step of history: not yet"
        );
        b.update(&scan(&[], false), |_| None, &r, &l);
        b.write_histories(&mut obs, 0);
        assert!(obs.is_predictable(1) && !obs.is_visible(0, OBS_LEN - 1));
        let mut pred = Prediction::default();
        ConstantVelocity::new(0.05)
            .predict(&obs, &mut pred)
            .unwrap();
        // Move the prediction sideways to see that it is applied.
        for k in 0..HORIZON {
            pred.means[(HORIZON + k) * 2 + 1] += 1.0;
        }
        b.apply_predictions(&pred, 0, 3);
        let belief = b.beliefs().next().unwrap();
        assert!((belief.trajectory[0] - (p + v * 3.0 + Vec2::new(0.0, 1.0))).norm() < 1e-5);
    }

    #[test]
    fn a_belief_is_dropped_once_the_robot_turns_its_sensor_onto_the_believed_spot() {
        let l = lidar(90.0);
        let (facing, away) = (robot(), facing_away());
        let p = Vec2::new(2.0, 0.0);
        let mut b = BeliefTracker::new(1, 0.3);
        // Standing still in front of the robot, then lost when the robot turns away.
        sighted(&mut b, 0, p, Vec2::ZERO, &facing, &l);
        for age in 0..3 {
            b.update(&scan(&[], false), |_| None, &away, &l);
            let belief = b.beliefs().next().expect("kept while out of view");
            assert_eq!(belief.age, age);
            assert!((belief.position - p).norm() < 1e-12);
        }
        // A blink while facing it again does not drop it: nothing could be seen.
        b.update(&scan(&[], true), |_| None, &facing, &l);
        assert_eq!(b.beliefs().count(), 1, "survives a blink");
        // Facing it with the sensor working and nobody there: the belief goes.
        b.update(&scan(&[], false), |_| None, &facing, &l);
        assert_eq!(b.beliefs().count(), 0);
    }
}
