//! What a learned policy observes (SPEC §2), as plain arrays for a batch of environments.
//!
//! Frame choice: world-frame axes, positions relative to the robot (so the network need not
//! learn translation invariance) — the robot's absolute position is also given, because the
//! arena is bounded.
//!
//! - robot `w_t`, [`ROBOT_FEATURES`] values: goal − position (m), velocity (m/s), v_max (m/s),
//!   cos θ, sin θ, radius (m), position (m);
//! - humans `U_t` in slots sorted by distance (nearest first), [`HUMAN_FEATURES`] values each:
//!   current relative position and the K predicted relative positions; a detected human that
//!   is not predicted (seen at only one of the last two steps) repeats its current position
//!   as its prediction; the detection mask `M_t` is 1 for detected slots and 0 for the rest,
//!   whose features are zeros that the networks mask out;
//! - per human *slot id* (for DS-RNN's per-human edge GRUs, which must follow one person):
//!   relative position, detected now, detected at the previous step.
//!
//! One [`ObservationBuilder::predict_all`] call runs the trajectory predictor for every
//! environment at once.

use anyhow::Result;

use super::Observation;
use crate::predict::{self, HORIZON, Observed, Prediction, Predictor, history::History};
use crate::sensor::Scan;
use crate::sim::Robot;

pub const ROBOT_FEATURES: usize = 10;
pub const HUMAN_FEATURES: usize = 2 * (HORIZON + 1);

/// Observations of a batch of environments, row-major per environment.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observations {
    pub envs: usize,
    pub humans: usize,
    /// `[E, ROBOT_FEATURES]`.
    pub robot: Vec<f32>,
    /// `[E, H, HUMAN_FEATURES]`, sorted by distance.
    pub human: Vec<f32>,
    /// `[E, H]`: 1 for a detected human in that sorted slot.
    pub mask: Vec<f32>,
    /// `[E, H, 2]`: relative position by human id (zeros when not detected).
    pub id_position: Vec<f32>,
    /// `[E, H]`: human id detected now.
    pub id_seen: Vec<f32>,
    /// `[E, H]`: human id (same person) detected at the previous step too.
    pub id_seen_before: Vec<f32>,
}

/// Human slots of the networks: the crowd size, but at least one (always masked when there
/// are no humans) so that tensors never have a zero-sized dimension.
pub fn slots(human_count: usize) -> usize {
    human_count.max(1)
}

impl Observations {
    pub fn new(envs: usize, human_count: usize) -> Self {
        let humans = slots(human_count);
        Observations {
            envs,
            humans,
            robot: vec![0.0; envs * ROBOT_FEATURES],
            human: vec![0.0; envs * humans * HUMAN_FEATURES],
            mask: vec![0.0; envs * humans],
            id_position: vec![0.0; envs * humans * 2],
            id_seen: vec![0.0; envs * humans],
            id_seen_before: vec![0.0; envs * humans],
        }
    }

    /// Copies environment `src_env` of `other` into environment `env` of `self`.
    pub fn copy_env_from(&mut self, env: usize, other: &Observations, src_env: usize) {
        let h = self.humans;
        let copy = |dst: &mut [f32], src: &[f32], width: usize| {
            dst[env * width..(env + 1) * width]
                .copy_from_slice(&src[src_env * width..(src_env + 1) * width]);
        };
        copy(&mut self.robot, &other.robot, ROBOT_FEATURES);
        copy(&mut self.human, &other.human, h * HUMAN_FEATURES);
        copy(&mut self.mask, &other.mask, h);
        copy(&mut self.id_position, &other.id_position, h * 2);
        copy(&mut self.id_seen, &other.id_seen, h);
        copy(&mut self.id_seen_before, &other.id_seen_before, h);
    }
}

/// Turns scans into [`Observations`]: a rolling history per environment and one batched
/// predictor call. Allocates nothing per step after construction.
pub struct ObservationBuilder {
    humans: usize,
    histories: Vec<History>,
    predictor: Option<Box<dyn Predictor>>,
    observed: Observed,
    prediction: Prediction,
    /// Whether `prediction` rows of an environment belong to its current history.
    prediction_fresh: Vec<bool>,
    order: Vec<(f32, usize)>,
}

impl ObservationBuilder {
    /// `predictor`: none for policies that see current positions only (their predicted slots
    /// repeat the current position).
    pub fn new(envs: usize, human_count: usize, predictor: Option<Box<dyn Predictor>>) -> Self {
        let humans = slots(human_count);
        ObservationBuilder {
            humans,
            histories: (0..envs).map(|_| History::new(humans)).collect(),
            predictor,
            observed: Observed::new(envs, humans),
            prediction: Prediction::default(),
            prediction_fresh: vec![false; envs],
            order: Vec::with_capacity(humans),
        }
    }

    pub fn envs(&self) -> usize {
        self.histories.len()
    }

    pub fn has_predictor(&self) -> bool {
        self.predictor.is_some()
    }

    /// Starts environment `env`'s episode with its first scan.
    pub fn reset_env(&mut self, env: usize, scan: &Scan) {
        self.histories[env].clear();
        self.histories[env].push(scan);
        // A one-step history predicts nobody.
        self.prediction_fresh[env] = false;
    }

    /// Appends environment `env`'s new scan.
    pub fn push(&mut self, env: usize, scan: &Scan) {
        self.histories[env].push(scan);
        self.prediction_fresh[env] = false;
    }

    /// Predicts every environment's humans in one call (no-op without a predictor).
    pub fn predict_all(&mut self) -> Result<()> {
        let Some(predictor) = self.predictor.as_mut() else {
            return Ok(());
        };
        for (e, h) in self.histories.iter().enumerate() {
            h.write_scene(&mut self.observed, e);
        }
        predictor.predict(&self.observed, &mut self.prediction)?;
        self.prediction_fresh.fill(true);
        Ok(())
    }

    /// The predicted world-frame position of human `id` of `env` at t + k + 1, if predicted.
    pub fn predicted(&self, env: usize, id: usize, k: usize) -> Option<[f32; 2]> {
        let agent = env * self.humans + id;
        (self.prediction_fresh[env] && self.prediction.predicted.get(agent) == Some(&true))
            .then(|| self.prediction.mean(agent, k))
    }

    /// Writes environment `env`'s observation (robot state and current scan) into `out`.
    pub fn write(&mut self, env: usize, obs: &Observation, out: &mut Observations) {
        let h = self.humans;
        let robot = &obs.robot;
        write_robot(
            robot,
            &mut out.robot[env * ROBOT_FEATURES..(env + 1) * ROBOT_FEATURES],
        );
        let here = robot.position;
        let human = &mut out.human[env * h * HUMAN_FEATURES..(env + 1) * h * HUMAN_FEATURES];
        human.fill(0.0);
        out.mask[env * h..(env + 1) * h].fill(0.0);
        out.id_position[env * h * 2..(env + 1) * h * 2].fill(0.0);
        out.id_seen[env * h..(env + 1) * h].fill(0.0);
        for id in 0..h {
            out.id_seen_before[env * h + id] =
                f32::from(u8::from(self.histories[env].seen_at_previous_step(id)));
        }
        self.order.clear();
        for (i, s) in obs.scan.humans.iter().enumerate() {
            if s.id >= h {
                continue;
            }
            let rel = s.position - here;
            self.order.push((rel.norm() as f32, i));
            let k = env * h + s.id;
            out.id_position[k * 2] = rel.x as f32;
            out.id_position[k * 2 + 1] = rel.y as f32;
            out.id_seen[k] = 1.0;
        }
        self.order.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (slot, &(_, i)) in self.order.iter().enumerate() {
            let s = &obs.scan.humans[i];
            let row = &mut human[slot * HUMAN_FEATURES..(slot + 1) * HUMAN_FEATURES];
            let rel = [
                (s.position.x - here.x) as f32,
                (s.position.y - here.y) as f32,
            ];
            row[0] = rel[0];
            row[1] = rel[1];
            for k in 0..HORIZON {
                let p = match self.predicted(env, s.id, k) {
                    Some(p) => [p[0] - here.x as f32, p[1] - here.y as f32],
                    None => rel,
                };
                row[2 + 2 * k] = p[0];
                row[3 + 2 * k] = p[1];
            }
            out.mask[env * h + slot] = 1.0;
        }
    }
}

fn write_robot(r: &Robot, out: &mut [f32]) {
    let to_goal = r.goal - r.position;
    let v = [
        to_goal.x,
        to_goal.y,
        r.velocity.x,
        r.velocity.y,
        r.v_max,
        r.heading.cos(),
        r.heading.sin(),
        r.radius,
        r.position.x,
        r.position.y,
    ];
    for (o, x) in out.iter_mut().zip(v) {
        *o = x as f32;
    }
}

/// The predictor the policy's observations use: the configured one for policies that see
/// predictions, none for DS-RNN (current positions only). R_pred needs one as well.
pub fn predictor_for(config: &crate::config::Config) -> Result<Option<Box<dyn Predictor>>> {
    use crate::config::PolicyKind;
    let sees_predictions = matches!(config.policy.kind, PolicyKind::GstHhAttn);
    if sees_predictions || config.reward.use_prediction {
        Ok(Some(predict::build(&config.predictor)?))
    } else {
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::predict::const_vel::ConstantVelocity;
    use crate::sensor::SensedHuman;
    use crate::sim::Vec2;

    fn robot() -> Robot {
        Robot {
            position: Vec2::new(1.0, 1.0),
            velocity: Vec2::new(0.5, 0.0),
            goal: Vec2::new(4.0, 5.0),
            radius: 0.3,
            v_max: 1.0,
            heading: 0.0,
        }
    }

    fn scan(humans: &[(usize, f64, f64)]) -> Scan {
        Scan {
            humans: humans
                .iter()
                .map(|&(id, x, y)| SensedHuman {
                    id,
                    generation: 0,
                    position: Vec2::new(x, y),
                })
                .collect(),
            ..Scan::default()
        }
    }

    #[test]
    fn slots_are_sorted_by_distance_with_predictions_and_masks() {
        let mut b = ObservationBuilder::new(1, 3, Some(Box::new(ConstantVelocity::new(0.05))));
        let r = robot();
        b.reset_env(0, &scan(&[(0, 5.0, 1.0), (2, 2.0, 1.0)]));
        let s = scan(&[(0, 5.0, 1.5), (2, 2.5, 1.0)]);
        b.push(0, &s);
        b.predict_all().unwrap();
        let mut out = Observations::new(1, 3);
        let obs = Observation {
            time_s: 0.25,
            dt: 0.25,
            robot: r,
            scan: &s,
        };
        b.write(0, &obs, &mut out);
        assert_eq!(&out.robot[..4], &[3.0, 4.0, 0.5, 0.0]);
        assert_eq!(out.mask, vec![1.0, 1.0, 0.0]);
        // Nearest first: id 2 at (1.5, 0) moving +0.5 m per step in x.
        assert_eq!(&out.human[..4], &[1.5, 0.0, 2.0, 0.0]);
        assert_eq!(
            &out.human[HUMAN_FEATURES..HUMAN_FEATURES + 4],
            &[4.0, 0.5, 4.0, 1.0]
        );
        assert!(out.human[2 * HUMAN_FEATURES..].iter().all(|&x| x == 0.0));
        assert_eq!(out.id_seen, vec![1.0, 0.0, 1.0]);
        assert_eq!(out.id_seen_before, vec![1.0, 0.0, 1.0]);
        assert_eq!(&out.id_position[4..6], &[1.5, 0.0]);
    }

    #[test]
    fn a_human_seen_once_repeats_its_current_position_as_prediction() {
        let mut b = ObservationBuilder::new(1, 2, Some(Box::new(ConstantVelocity::new(0.05))));
        let s = scan(&[(1, 3.0, 1.0)]);
        b.reset_env(0, &s);
        b.predict_all().unwrap();
        let mut out = Observations::new(1, 2);
        let obs = Observation {
            time_s: 0.0,
            dt: 0.25,
            robot: robot(),
            scan: &s,
        };
        b.write(0, &obs, &mut out);
        for k in 0..=HORIZON {
            assert_eq!(&out.human[2 * k..2 * k + 2], &[2.0, 0.0]);
        }
        assert_eq!(out.id_seen_before, vec![0.0, 0.0]);
    }
}
