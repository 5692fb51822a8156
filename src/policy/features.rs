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
//! - beliefs `B̂_t` (belief-aided policies only) in slots sorted by distance, [`BELIEF_FEATURES`]
//!   values each: believed relative position, the K predicted relative positions, and the
//!   belief's weight γ_bel^age (1 when it was just lost, shrinking with age: bounded, unlike the
//!   age in steps); the belief mask `N_t` is 1 for present beliefs.
//!
//! One [`ObservationBuilder::predict_all`] call runs the trajectory predictor for every
//! environment at once: one batch of the detected humans of all E environments and, with
//! beliefs, a second batch of the belief histories of the environments that have beliefs ready
//! for re-prediction. Two batches rather than one because GST pads every scene of a batch to
//! the widest: the few ready beliefs would otherwise cost a second full-width batch
//! (docs/performance.md).

use anyhow::Result;

use super::PolicyInput;
use crate::belief::{Belief, BeliefTracker};
use crate::predict::{self, HORIZON, ObservationWindows, Prediction, Predictor, history::History};
use crate::sensor::{Lidar, Scan};
use crate::sim::{Robot, Vec2};

pub const ROBOT_FEATURES: usize = 10;
pub const HUMAN_FEATURES: usize = 2 * (HORIZON + 1);
pub const BELIEF_FEATURES: usize = HUMAN_FEATURES + 1;

/// Observations of a batch of environments, row-major per environment (serialisable: a
/// rollout collected ahead is saved with the training checkpoint).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeatureBatch {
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
    /// Belief slots per environment: H with beliefs, 0 without.
    pub beliefs: usize,
    /// `[E, beliefs, BELIEF_FEATURES]`, sorted by distance.
    pub belief: Vec<f32>,
    /// `[E, beliefs]`: 1 for a present belief in that sorted slot.
    pub belief_mask: Vec<f32>,
}

/// Human slots of the networks: the crowd size, but at least one (always masked when there
/// are no humans) so that tensors never have a zero-sized dimension.
pub fn slots(human_count: usize) -> usize {
    human_count.max(1)
}

impl FeatureBatch {
    /// Observations of `envs` environments; with `beliefs`, one belief slot per human slot.
    pub fn new(envs: usize, human_count: usize, beliefs: bool) -> Self {
        let humans = slots(human_count);
        FeatureBatch::shaped(envs, humans, if beliefs { humans } else { 0 })
    }

    /// Observations of `envs` environments with `humans` human slots and `b` belief slots
    /// (fewer than `humans` for a network trained on a smaller crowd than it now meets).
    pub fn shaped(envs: usize, humans: usize, b: usize) -> Self {
        FeatureBatch {
            envs,
            humans,
            robot: vec![0.0; envs * ROBOT_FEATURES],
            human: vec![0.0; envs * humans * HUMAN_FEATURES],
            mask: vec![0.0; envs * humans],
            id_position: vec![0.0; envs * humans * 2],
            id_seen: vec![0.0; envs * humans],
            id_seen_before: vec![0.0; envs * humans],
            beliefs: b,
            belief: vec![0.0; envs * b * BELIEF_FEATURES],
            belief_mask: vec![0.0; envs * b],
        }
    }

    /// Observations of `envs` environments shaped like these.
    pub fn like(&self, envs: usize) -> Self {
        FeatureBatch::shaped(envs, self.humans, self.beliefs)
    }

    /// Copies environment `src_env` of `other` into environment `env` of `self`.
    pub fn copy_env_from(&mut self, env: usize, other: &FeatureBatch, src_env: usize) {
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
        let b = self.beliefs;
        copy(&mut self.belief, &other.belief, b * BELIEF_FEATURES);
        copy(&mut self.belief_mask, &other.belief_mask, b);
    }
}

/// What the belief trackers of an [`ObservationBuilder`] need.
#[derive(Debug, Clone)]
pub struct BeliefSetup {
    /// The sensor's geometry: "would it be seen there", and its range.
    pub lidar: Lidar,
    /// The smallest human radius (m).
    pub probe_radius: f64,
    /// γ_bel.
    pub discount: f64,
}

/// Per-environment belief tracking inside the builder.
struct Beliefs {
    setup: BeliefSetup,
    trackers: Vec<BeliefTracker>,
    /// The belief batch: one scene per environment in `scene_env` (slot = human id).
    observed: ObservationWindows,
    prediction: Prediction,
    scene_env: Vec<usize>,
    /// (id, generation) of the humans each environment detects now.
    detected: Vec<Vec<(usize, u32)>>,
    order: Vec<(f32, usize)>,
    snapshot: Vec<Belief>,
}

/// What an [`ObservationBuilder`] carries from one step to the next, for training
/// checkpoints: the observation histories, the last predictions and the belief trackers.
/// Replaying an episode's actions rebuilds the world exactly but not these (beliefs are made
/// from the prediction of every step, and the predictor's batches differ in a replay).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuilderState {
    histories: Vec<History>,
    prediction: Prediction,
    prediction_fresh: Vec<bool>,
    trackers: Option<Vec<BeliefTracker>>,
}

/// Turns scans into [`FeatureBatch`]: a rolling history per environment and one batched
/// predictor call. Allocates nothing per step after construction.
pub struct ObservationBuilder {
    humans: usize,
    /// The network's slots: at most this many detected humans (the nearest) and beliefs fill
    /// an observation; `humans` unless the world holds more humans than the network was
    /// trained for.
    slot_limit: usize,
    histories: Vec<History>,
    predictor: Option<Box<dyn Predictor>>,
    observed: ObservationWindows,
    prediction: Prediction,
    /// Whether `prediction` rows of an environment belong to its current history.
    prediction_fresh: Vec<bool>,
    order: Vec<(f32, usize)>,
    beliefs: Option<Beliefs>,
}

impl ObservationBuilder {
    /// `predictor`: none for policies that see current positions only (their predicted slots
    /// repeat the current position).
    pub fn new(envs: usize, human_count: usize, predictor: Option<Box<dyn Predictor>>) -> Self {
        let humans = slots(human_count);
        ObservationBuilder {
            humans,
            slot_limit: humans,
            histories: (0..envs).map(|_| History::new(humans)).collect(),
            predictor,
            observed: ObservationWindows::new(envs, humans),
            prediction: Prediction::default(),
            prediction_fresh: vec![false; envs],
            order: Vec::with_capacity(humans),
            beliefs: None,
        }
    }

    /// Tracks beliefs about lost humans in every environment (belief-aided policies); their
    /// histories are re-predicted in a second batch of the same predictor.
    pub fn with_beliefs(mut self, setup: BeliefSetup) -> Self {
        let (envs, h) = (self.envs(), self.humans);
        self.beliefs = Some(Beliefs {
            observed: ObservationWindows::new(envs, h),
            prediction: Prediction::default(),
            scene_env: Vec::with_capacity(envs),
            trackers: (0..envs)
                .map(|_| BeliefTracker::new(h, setup.probe_radius))
                .collect(),
            setup,
            detected: (0..envs).map(|_| Vec::with_capacity(h)).collect(),
            order: Vec::with_capacity(h),
            snapshot: Vec::with_capacity(h),
        });
        self
    }

    /// Fills at most `slots` human and belief slots of each observation, with the nearest
    /// (a network with `slots` slots in a larger crowd). Histories, predictions and beliefs
    /// still cover every human.
    pub fn with_slot_limit(mut self, slots: usize) -> Self {
        self.slot_limit = slots.clamp(1, self.humans);
        self
    }

    /// Empty observations of `envs` environments in this builder's shape.
    pub fn observations(&self, envs: usize) -> FeatureBatch {
        let beliefs = if self.beliefs.is_some() {
            self.slot_limit
        } else {
            0
        };
        FeatureBatch::shaped(envs, self.humans, beliefs)
    }

    /// The beliefs of environment `env` now (none without belief tracking).
    pub fn beliefs(&self, env: usize) -> impl Iterator<Item = &Belief> {
        self.beliefs
            .as_ref()
            .into_iter()
            .flat_map(move |b| b.trackers[env].beliefs())
    }

    /// Environment `env`'s believed trajectories with their weights γ_bel^age: what R_bel
    /// scores (nothing without belief tracking).
    pub fn weighted_belief_tracks(
        &self,
        env: usize,
    ) -> impl Iterator<Item = ([[f32; 2]; HORIZON], f64)> + '_ {
        let discount = self.belief_discount();
        self.beliefs(env).map(move |b| {
            let track = b.trajectory.map(|p| [p.x as f32, p.y as f32]);
            (track, b.weight(discount))
        })
    }

    /// γ_bel of the trackers (1 without belief tracking).
    fn belief_discount(&self) -> f64 {
        self.beliefs.as_ref().map_or(1.0, |b| b.setup.discount)
    }

    pub fn envs(&self) -> usize {
        self.histories.len()
    }

    /// The state carried between steps (see [`BuilderState`]).
    pub fn state(&self) -> BuilderState {
        BuilderState {
            histories: self.histories.clone(),
            prediction: self.prediction.clone(),
            prediction_fresh: self.prediction_fresh.clone(),
            trackers: self.beliefs.as_ref().map(|b| b.trackers.clone()),
        }
    }

    /// Continues from `state`, saved by a builder of the same shape.
    pub fn set_state(&mut self, state: BuilderState) -> Result<()> {
        anyhow::ensure!(
            state.histories.len() == self.histories.len()
                && state.prediction_fresh.len() == self.prediction_fresh.len()
                && state.trackers.as_ref().map(Vec::len)
                    == self.beliefs.as_ref().map(|b| b.trackers.len())
                && state.histories.first().map(History::humans)
                    == self.histories.first().map(History::humans),
            "the saved observation state does not fit {} environments with {} human slots{}",
            self.histories.len(),
            self.humans,
            if self.beliefs.is_some() {
                " and beliefs"
            } else {
                ""
            }
        );
        self.histories = state.histories;
        self.prediction = state.prediction;
        self.prediction_fresh = state.prediction_fresh;
        if let (Some(b), Some(t)) = (self.beliefs.as_mut(), state.trackers) {
            b.trackers = t;
        }
        Ok(())
    }

    /// Makes the predictor drop what it keeps between calls (see [`Predictor::forget`]).
    pub fn forget_predictor_memory(&mut self) {
        if let Some(p) = self.predictor.as_mut() {
            p.forget();
        }
    }

    pub fn has_predictor(&self) -> bool {
        self.predictor.is_some()
    }

    /// Starts environment `env`'s episode with its first scan (`robot`: the robot then).
    pub fn reset_env(&mut self, env: usize, scan: &Scan, robot: &Robot) {
        self.histories[env].clear();
        if let Some(b) = self.beliefs.as_mut() {
            b.trackers[env].clear();
        }
        self.push(env, scan, robot);
    }

    /// Appends environment `env`'s new scan (`robot`: the robot when it was taken) and
    /// updates its beliefs (first half of Algorithm 1's step; the rest follows the
    /// predictor call in [`ObservationBuilder::predict_all`]).
    pub fn push(&mut self, env: usize, scan: &Scan, robot: &Robot) {
        self.histories[env].push(scan);
        self.prediction_fresh[env] = false;
        if let Some(b) = self.beliefs.as_mut() {
            b.trackers[env].observe(scan, robot, &b.setup.lidar);
            let d = &mut b.detected[env];
            d.clear();
            d.extend(scan.humans.iter().map(|s| (s.id, s.generation)));
        }
    }

    /// Predicts every environment's humans — and beliefs ready for re-prediction — in one
    /// call (no-op without a predictor), then lets the trackers take the new trajectories.
    pub fn predict_all(&mut self) -> Result<()> {
        let Some(predictor) = self.predictor.as_mut() else {
            return Ok(());
        };
        for (e, h) in self.histories.iter().enumerate() {
            h.write_scene(&mut self.observed, e);
        }
        // The visible batch continues the previous call's (same environments, one step
        // later); the belief batch's scenes change from call to call.
        predictor.predict_next(&self.observed, &mut self.prediction)?;
        self.prediction_fresh.fill(true);
        if let Some(b) = self.beliefs.as_mut() {
            let h = self.humans;
            b.scene_env.clear();
            b.scene_env
                .extend((0..b.trackers.len()).filter(|&e| b.trackers[e].has_ready_beliefs()));
            if !b.scene_env.is_empty() {
                b.observed.set_scenes(b.scene_env.len());
                for (scene, &e) in b.scene_env.iter().enumerate() {
                    b.trackers[e].write_histories(&mut b.observed, scene);
                }
                predictor.predict(&b.observed, &mut b.prediction)?;
                for (scene, &e) in b.scene_env.iter().enumerate() {
                    b.trackers[e].apply_predictions(&b.prediction, scene, h);
                }
            }
            let prediction = &self.prediction;
            for (e, t) in b.trackers.iter_mut().enumerate() {
                t.record_tracks(b.detected[e].iter().copied(), |id| {
                    let track = prediction.track(e * h + id)?;
                    Some(track.map(|m| Vec2::new(f64::from(m[0]), f64::from(m[1]))))
                });
            }
        }
        Ok(())
    }

    /// The predicted world-frame positions of human `id` of `env` at t + 1 … t + K, if it was
    /// predicted from its current history.
    pub fn predicted_track(&self, env: usize, id: usize) -> Option<[[f32; 2]; HORIZON]> {
        if !self.prediction_fresh[env] {
            return None;
        }
        self.prediction.track(env * self.humans + id)
    }

    /// Writes environment `env`'s observation (robot state and current scan) into `out`.
    pub fn write(&mut self, env: usize, obs: &PolicyInput, out: &mut FeatureBatch) {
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
        self.order.truncate(self.slot_limit);
        for (slot, &(_, i)) in self.order.iter().enumerate() {
            let s = &obs.scan.humans[i];
            let row = &mut human[slot * HUMAN_FEATURES..(slot + 1) * HUMAN_FEATURES];
            let rel = [
                (s.position.x - here.x) as f32,
                (s.position.y - here.y) as f32,
            ];
            row[0] = rel[0];
            row[1] = rel[1];
            let track = self.predicted_track(env, s.id);
            for k in 0..HORIZON {
                let p = match track {
                    Some(t) => [t[k][0] - here.x as f32, t[k][1] - here.y as f32],
                    None => rel,
                };
                row[2 + 2 * k] = p[0];
                row[3 + 2 * k] = p[1];
            }
            out.mask[env * h + slot] = 1.0;
        }
        self.write_beliefs(env, here, out);
    }

    fn write_beliefs(&mut self, env: usize, here: Vec2, out: &mut FeatureBatch) {
        let Some(b) = self.beliefs.as_mut() else {
            return;
        };
        let n = out.beliefs;
        let rows = &mut out.belief[env * n * BELIEF_FEATURES..(env + 1) * n * BELIEF_FEATURES];
        rows.fill(0.0);
        out.belief_mask[env * n..(env + 1) * n].fill(0.0);
        b.snapshot.clear();
        b.snapshot.extend(b.trackers[env].beliefs().copied());
        b.order.clear();
        for (i, belief) in b.snapshot.iter().enumerate() {
            b.order.push(((belief.position - here).norm() as f32, i));
        }
        b.order.sort_by(|x, y| x.0.total_cmp(&y.0));
        for (slot, &(_, i)) in b.order.iter().take(n).enumerate() {
            let belief = &b.snapshot[i];
            let row = &mut rows[slot * BELIEF_FEATURES..(slot + 1) * BELIEF_FEATURES];
            let rel = |p: Vec2| [(p.x - here.x) as f32, (p.y - here.y) as f32];
            row[..2].copy_from_slice(&rel(belief.position));
            for (k, p) in belief.trajectory.iter().enumerate() {
                row[2 + 2 * k..4 + 2 * k].copy_from_slice(&rel(*p));
            }
            row[HUMAN_FEATURES] = belief.weight(b.setup.discount) as f32;
            out.belief_mask[env * n + slot] = 1.0;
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
    if config.policy.kind.sees_predictions() || config.reward.use_prediction {
        Ok(Some(predict::build(&config.predictor)?))
    } else {
        Ok(None)
    }
}

/// The observation builder of `config`'s policy for `envs` environments: its predictor, and
/// belief trackers for the belief-aided kinds.
pub fn builder_for(config: &crate::config::Config, envs: usize) -> Result<ObservationBuilder> {
    let builder = ObservationBuilder::new(envs, config.sim.human_count, predictor_for(config)?);
    Ok(if config.policy.kind.uses_beliefs() {
        builder.with_beliefs(BeliefSetup {
            lidar: Lidar::new(
                &config.sensor,
                crate::config::Scenario::Standard,
                &config.blink,
            ),
            probe_radius: config.sim.human_radius_min,
            discount: config.reward.belief_discount,
        })
    } else {
        builder
    })
}

/// [`builder_for`] for episodes with `world_humans` humans, for `config`'s network: the
/// builder follows every human, and the network's `config.sim.human_count` slots hold the
/// nearest detected ones and the nearest beliefs.
pub fn builder_for_crowd(
    config: &crate::config::Config,
    envs: usize,
    world_humans: usize,
) -> Result<ObservationBuilder> {
    let network_slots = slots(config.sim.human_count);
    if world_humans <= network_slots {
        return builder_for(config, envs);
    }
    let mut wide = config.clone();
    wide.sim.human_count = world_humans;
    Ok(builder_for(&wide, envs)?.with_slot_limit(network_slots))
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
        b.reset_env(0, &scan(&[(0, 5.0, 1.0), (2, 2.0, 1.0)]), &robot());
        let s = scan(&[(0, 5.0, 1.5), (2, 2.5, 1.0)]);
        b.push(0, &s, &robot());
        b.predict_all().unwrap();
        let mut out = FeatureBatch::new(1, 3, false);
        let obs = PolicyInput {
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
    fn a_slot_limit_keeps_the_nearest_detected_humans() {
        let mut b = ObservationBuilder::new(1, 4, None).with_slot_limit(2);
        // Ids 3 and 1 are the nearest of four (robot at (1, 1)).
        let s = scan(&[(0, 4.0, 0.0), (1, 2.0, 0.0), (2, 3.0, 0.0), (3, 1.0, 0.0)]);
        b.reset_env(0, &s, &robot());
        let mut out = b.observations(1);
        assert_eq!((out.humans, out.beliefs), (4, 0));
        let obs = PolicyInput {
            time_s: 0.0,
            dt: 0.25,
            robot: robot(),
            scan: &s,
        };
        b.write(0, &obs, &mut out);
        assert_eq!(out.mask, vec![1.0, 1.0, 0.0, 0.0]);
        let x = |slot: usize| out.human[slot * HUMAN_FEATURES] + robot().position.x as f32;
        assert_eq!((x(0), x(1)), (1.0, 2.0));
        // The id-indexed inputs still follow every human.
        assert_eq!(out.id_seen, vec![1.0; 4]);
    }

    #[test]
    fn a_human_seen_once_repeats_its_current_position_as_prediction() {
        let mut b = ObservationBuilder::new(1, 2, Some(Box::new(ConstantVelocity::new(0.05))));
        let s = scan(&[(1, 3.0, 1.0)]);
        b.reset_env(0, &s, &robot());
        b.predict_all().unwrap();
        let mut out = FeatureBatch::new(1, 2, false);
        let obs = PolicyInput {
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

    /// Constant velocity that also reports, per call, its scenes and how many agents it
    /// was asked to predict.
    struct Spy {
        inner: ConstantVelocity,
        calls: std::sync::Arc<std::sync::Mutex<Vec<(usize, usize)>>>,
    }

    impl Predictor for Spy {
        fn name(&self) -> &'static str {
            "spy"
        }
        fn predict(&mut self, observed: &ObservationWindows, out: &mut Prediction) -> Result<()> {
            let predictable = (0..observed.agents())
                .filter(|&a| observed.is_predictable(a))
                .count();
            self.calls
                .lock()
                .unwrap()
                .push((observed.scenes, predictable));
            self.inner.predict(observed, out)
        }
    }

    #[test]
    fn beliefs_are_re_predicted_in_one_batch_stay_in_their_environment_and_clear_on_reset() {
        use crate::config::{BlinkConfig, Scenario, SensorConfig};
        let calls = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let spy = Spy {
            inner: ConstantVelocity::new(0.05),
            calls: calls.clone(),
        };
        let sensor = SensorConfig {
            fov_deg: 90.0,
            ..SensorConfig::default()
        };
        let mut b = ObservationBuilder::new(2, 2, Some(Box::new(spy))).with_beliefs(BeliefSetup {
            lidar: Lidar::new(&sensor, Scenario::Standard, &BlinkConfig::default()),
            probe_radius: 0.3,
            discount: 0.9,
        });
        let facing = robot(); // at (1, 1), heading 0: sees +x
        let away = Robot {
            heading: std::f64::consts::PI,
            ..facing
        };
        // Env 0 sees human 1 walk +y at x = 3 for two steps; env 1 sees nobody.
        b.reset_env(0, &scan(&[(1, 3.0, 1.0)]), &facing);
        b.reset_env(1, &scan(&[]), &facing);
        b.predict_all().unwrap();
        b.push(0, &scan(&[(1, 3.0, 1.25)]), &facing);
        b.push(1, &scan(&[]), &facing);
        b.predict_all().unwrap();
        // The robot turns away: human 1 is lost and becomes a belief at its predicted spot.
        let mut out = b.observations(2);
        for step in 0..3 {
            b.push(0, &scan(&[]), &away);
            b.push(1, &scan(&[]), &away);
            calls.lock().unwrap().clear();
            b.predict_all().unwrap();
            let obs = PolicyInput {
                time_s: 0.0,
                dt: 0.25,
                robot: away,
                scan: &Scan::default(),
            };
            b.write(0, &obs, &mut out);
            b.write(1, &obs, &mut out);
            assert_eq!(out.belief_mask, vec![1.0, 0.0, 0.0, 0.0], "step {step}");
            let y = 1.25 + 0.25 * (step + 1) as f32;
            assert!(
                (out.belief[1] - (y - 1.0)).abs() < 1e-5,
                "{:?}",
                &out.belief[..2]
            );
            assert!((out.belief[0] - 2.0).abs() < 1e-5);
            let weight = out.belief[HUMAN_FEATURES];
            assert!((weight - 0.9f32.powi(step)).abs() < 1e-6, "γ^age: {weight}");
            // From two steps of belief history on, the belief is re-predicted: a second batch
            // holding only the environment with a ready belief.
            let expected = if step >= 1 {
                vec![(2, 0), (1, 1)]
            } else {
                vec![(2, 0)]
            };
            assert_eq!(*calls.lock().unwrap(), expected, "step {step}");
        }
        assert_eq!(b.beliefs(0).count(), 1);
        assert_eq!(b.beliefs(1).count(), 0);
        b.reset_env(0, &scan(&[]), &away);
        assert_eq!(
            b.beliefs(0).count(),
            0,
            "a new episode starts without beliefs"
        );
    }
}
