//! The training environments: `train.envs` worlds stepped in parallel on a rayon pool, their
//! observations built in one batch (one predictor call for all humans of all environments),
//! rewards, and automatic reset into the next training episode.
//!
//! Training episode j of environment e has seed `episode_seed(Train, train.seed, e·2³² + j)`,
//! a stream disjoint from validation and test episodes. Each environment remembers the actions
//! its world executed in the current episode (the shield's where `shield.enabled` changed a
//! command), so a checkpoint can rebuild the exact state by replaying them from the episode's
//! seed (episodes are pure functions of seed and executed actions).
//!
//! With the shield in the loop the policy's own action stays what PPO learns from (its
//! log-probability is the sampled action's): the shield is part of the environment the
//! policy acts in, as it is when the policy is evaluated with `--shield`.

use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Config, RewardConfig, Scenario};
use crate::policy::PolicyInput;
use crate::policy::features::{BuilderState, FeatureBatch, ObservationBuilder, builder_for};
use crate::policy::shield::{Shield, ShieldTally};
use crate::rl::reward::{self, StepFacts};
use crate::sensor::{Lidar, Scan};
use crate::sim::seeds::{SeedPurpose, episode_seed};
use crate::sim::{Outcome, Planar, StepReport, Vec2, World};

/// One finished training episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEnd {
    pub outcome: Outcome,
    pub episode_return: f64,
    pub steps: u32,
}

/// What an environment needs to be rebuilt exactly (saved in checkpoints).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EnvSnapshot {
    pub episode: u64,
    pub actions: Vec<[f32; 2]>,
    pub episode_return: f64,
}

/// What the safety shield did to the training commands (`shield.enabled` in training).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShieldWork {
    /// Commands it saw.
    pub commands: u64,
    /// The commands it changed and by how much.
    pub tally: ShieldTally,
}

struct Env {
    world: World,
    lidar: Lidar,
    scan: Scan,
    /// With `shield.enabled`: the shield between the policy's command and the world.
    shield: Option<Shield>,
    snapshot: EnvSnapshot,
    report: StepReport,
    goal_distance_before: f64,
}

/// Per-step results for every environment.
#[derive(Debug, Clone, Default)]
pub struct StepResult {
    pub rewards: Vec<f32>,
    /// The episode ended with this step (any outcome).
    pub dones: Vec<bool>,
    /// It ended by the time limit: its value is bootstrapped from `final_obs`.
    pub timeouts: Vec<bool>,
    pub ended: Vec<EpisodeEnd>,
}

pub struct TrainEnvs {
    envs: Vec<Env>,
    builder: ObservationBuilder,
    /// The observation each policy acts on next (after automatic resets).
    pub obs: FeatureBatch,
    /// The last observation of episodes that just ended (rows of other envs are stale).
    pub final_obs: FeatureBatch,
    reward: RewardConfig,
    base_seed: u64,
    /// Humans of the episodes begun from now on (the curriculum's current stage).
    crowd_size: usize,
    pool: rayon::ThreadPool,
    /// The velocities the worlds execute this step: the commands, or the shield's.
    executed: Vec<[f32; 2]>,
    /// The shield's work in this process (`None` without the shield).
    pub shield_work: Option<ShieldWork>,
    /// Wall time spent in the simulator+sensor and in the predictor (s), for profiling.
    pub sim_seconds: f64,
    pub predictor_seconds: f64,
}

/// The scenario training environment `env` runs: blink for the first `train.blink_envs`.
pub fn training_scenario(train: &crate::config::TrainConfig, env: usize) -> Scenario {
    if env < train.blink_envs {
        Scenario::Blink
    } else {
        Scenario::Standard
    }
}

/// The sensor of training environment `env`: `sensor` with its FoV replaced by the
/// environment's entry of `train.env_fovs_deg` (cycled) when that list is not empty.
pub fn training_sensor(
    train: &crate::config::TrainConfig,
    sensor: &crate::config::SensorConfig,
    env: usize,
) -> crate::config::SensorConfig {
    let mut sensor = sensor.clone();
    if !train.env_fovs_deg.is_empty() {
        sensor.fov_deg = train.env_fovs_deg[env % train.env_fovs_deg.len()];
    }
    sensor
}

impl TrainEnvs {
    /// The environments of `config.train`, observed as `config.policy.kind` observes (its
    /// predictor, and belief trackers for the belief-aided kinds).
    pub fn new(config: &Config) -> Result<Self> {
        let n = config.train.envs;
        let envs = (0..n)
            .map(|i| Env {
                world: World::new(&config.sim),
                lidar: Lidar::new(
                    &training_sensor(&config.train, &config.sensor, i),
                    training_scenario(&config.train, i),
                    &config.blink,
                ),
                scan: Scan::default(),
                shield: config.shield.enabled.then(|| Shield::new(config)),
                snapshot: EnvSnapshot::default(),
                report: StepReport {
                    outcome: None,
                    min_gap: f64::INFINITY,
                    robot_distance: 0.0,
                    collided_with: None,
                },
                goal_distance_before: 0.0,
            })
            .collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(config.train.threads)
            .build()
            .context("cannot start the environment thread pool")?;
        let builder = builder_for(config, n)?;
        Ok(TrainEnvs {
            envs,
            obs: builder.observations(n),
            final_obs: builder.observations(n),
            builder,
            reward: config.reward.clone(),
            base_seed: config.train.seed,
            crowd_size: config.sim.human_count,
            pool,
            executed: Vec::with_capacity(n),
            shield_work: config.shield.enabled.then(ShieldWork::default),
            sim_seconds: 0.0,
            predictor_seconds: 0.0,
        })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    fn seed(&self, env: usize, episode: u64) -> u64 {
        episode_seed(
            SeedPurpose::Train,
            self.base_seed,
            ((env as u64) << 32) | episode,
        )
    }

    /// Episodes that begin from now on have `humans` humans (at most `sim.human_count`);
    /// episodes under way keep theirs.
    pub fn set_crowd_size(&mut self, humans: usize) {
        self.crowd_size = humans;
    }

    /// The humans of each environment's current episode (saved beside the snapshots).
    pub fn crowd_sizes(&self) -> Vec<usize> {
        self.envs.iter().map(|e| e.world.crowd_size()).collect()
    }

    pub fn snapshots(&self) -> Vec<EnvSnapshot> {
        self.envs.iter().map(|e| e.snapshot.clone()).collect()
    }

    /// What the observation builder carries between steps, to save with the snapshots.
    pub fn observer_state(&self) -> BuilderState {
        self.builder.state()
    }

    /// Drops what the predictor keeps between calls. Called at every rollout start, the
    /// point where a resumed run begins with a fresh predictor, so a resumed run predicts
    /// exactly as an uninterrupted one.
    pub fn forget_predictor_memory(&mut self) {
        self.builder.forget_predictor_memory();
    }

    /// Starts every environment at its first episode.
    pub fn reset_all(&mut self) -> Result<()> {
        let snapshots = vec![EnvSnapshot::default(); self.envs.len()];
        let crowds = vec![self.crowd_size; self.envs.len()];
        self.restore(&snapshots, &crowds, None)
    }

    /// Rebuilds every environment from its snapshot by replaying its episode's executed
    /// actions (the shield's, where it changed a command) in a crowd of `crowds[e]` humans.
    /// With `observer` (saved with the snapshots) the histories, predictions and beliefs
    /// continue exactly; without (checkpoints from before it was saved) they are rebuilt from
    /// the replay, with one prediction at its end, so beliefs formed during the replayed part
    /// of an episode are missing.
    pub fn restore(
        &mut self,
        snapshots: &[EnvSnapshot],
        crowds: &[usize],
        observer: Option<BuilderState>,
    ) -> Result<()> {
        anyhow::ensure!(
            snapshots.len() == self.envs.len() && crowds.len() == self.envs.len(),
            "the checkpoint holds {} environments but train.envs = {}",
            snapshots.len(),
            self.envs.len()
        );
        for (e, snapshot) in snapshots.iter().enumerate() {
            self.begin_episode(e, snapshot.episode, crowds[e]);
            let env = &mut self.envs[e];
            env.snapshot = snapshot.clone();
            for a in &snapshot.actions {
                if let Some(shield) = &mut env.shield {
                    shield.remember(&env.scan);
                }
                let report = env.world.step(Vec2::new(f64::from(a[0]), f64::from(a[1])));
                anyhow::ensure!(
                    report.outcome.is_none(),
                    "the checkpoint's episode of environment {e} ends before its recorded actions do"
                );
                env.lidar.scan(&env.world, &mut env.scan);
                self.builder.push(e, &env.scan, &env.world.robot);
            }
        }
        match observer {
            Some(state) => self.builder.set_state(state)?,
            None => self.builder.predict_all()?,
        }
        for e in 0..self.envs.len() {
            let env = &self.envs[e];
            self.builder
                .write(e, &PolicyInput::new(&env.world, &env.scan), &mut self.obs);
        }
        Ok(())
    }

    /// Starts training episode `episode` in environment `e` with `crowd` humans: world, first
    /// scan, fresh observation history and an empty snapshot.
    fn begin_episode(&mut self, e: usize, episode: u64, crowd: usize) {
        let seed = self.seed(e, episode);
        let env = &mut self.envs[e];
        env.world.set_crowd_size(crowd);
        env.snapshot = EnvSnapshot {
            episode,
            actions: Vec::new(),
            episode_return: 0.0,
        };
        env.world.reset(seed);
        if let Some(shield) = &mut env.shield {
            shield.reset();
        }
        env.lidar.scan(&env.world, &mut env.scan);
        self.builder.reset_env(e, &env.scan, &env.world.robot);
    }

    /// The velocity each world executes for the policies' `actions`: the shield's (with
    /// `shield.enabled`), given each environment's scan, predicted tracks and beliefs, else
    /// the action. The shield reads the observation builder, so it runs here, one environment
    /// after another, before the parallel step.
    fn shield_actions(&mut self, actions: &[f32]) {
        self.executed.clear();
        for (e, env) in self.envs.iter_mut().enumerate() {
            let a = [actions[2 * e], actions[2 * e + 1]];
            let (Some(shield), Some(work)) = (&mut env.shield, &mut self.shield_work) else {
                self.executed.push(a);
                continue;
            };
            let builder = &self.builder;
            let out = shield.filter(
                Vec2::new(f64::from(a[0]), f64::from(a[1])),
                &env.world.robot,
                &env.scan,
                |id| builder.predicted_track(e, id),
                builder.beliefs(e),
            );
            work.commands += 1;
            work.tally.record(&out);
            if out.changed {
                // In f32, as the snapshot records it, so a replay executes the same velocity.
                self.executed
                    .push([out.velocity.x as f32, out.velocity.y as f32]);
            } else {
                self.executed.push(a);
            }
        }
    }

    /// Applies `actions` (`[E, 2]`, through the shield with `shield.enabled`) to every
    /// environment, computes rewards, and resets the environments whose episode ended.
    pub fn step(&mut self, actions: &[f32], out: &mut StepResult) -> Result<()> {
        let n = self.envs.len();
        let started = std::time::Instant::now();
        self.shield_actions(actions);
        let executed = &self.executed;
        self.pool.install(|| {
            self.envs.par_iter_mut().enumerate().for_each(|(e, env)| {
                let a = executed[e];
                env.goal_distance_before = env.world.robot.position.distance(env.world.robot.goal);
                env.report = env.world.step(Vec2::new(f64::from(a[0]), f64::from(a[1])));
                env.snapshot.actions.push(a);
                env.lidar.scan(&env.world, &mut env.scan);
            });
        });
        self.sim_seconds += started.elapsed().as_secs_f64();
        for (e, env) in self.envs.iter().enumerate() {
            self.builder.push(e, &env.scan, &env.world.robot);
        }
        let started = std::time::Instant::now();
        self.builder.predict_all()?;
        self.predictor_seconds += started.elapsed().as_secs_f64();
        out.rewards.clear();
        out.dones.clear();
        out.timeouts.clear();
        out.ended.clear();
        for e in 0..n {
            let env = &self.envs[e];
            self.builder
                .write(e, &PolicyInput::new(&env.world, &env.scan), &mut self.obs);
            let robot = env.world.robot.position;
            let penalty = if self.reward.use_prediction {
                let builder = &self.builder;
                reward::prediction_penalty(
                    &self.reward,
                    robot,
                    env.scan
                        .humans
                        .iter()
                        .filter_map(|s| builder.predicted_track(e, s.id)),
                )
            } else {
                0.0
            };
            // R_bel: every believed trajectory of the new observation (belief-aided kinds).
            let belief_penalty =
                reward::belief_penalty(&self.reward, robot, self.builder.weighted_belief_tracks(e));
            let r = reward::reward(
                &self.reward,
                &StepFacts {
                    outcome: env.report.outcome,
                    min_gap: env.report.min_gap,
                    goal_distance_before: env.goal_distance_before,
                    goal_distance_after: robot.distance(env.world.robot.goal),
                    prediction_penalty: penalty,
                    belief_penalty,
                },
            );
            out.rewards.push(r as f32);
            out.dones.push(env.report.outcome.is_some());
            out.timeouts
                .push(env.report.outcome == Some(Outcome::Timeout));
        }
        for e in 0..n {
            self.envs[e].snapshot.episode_return += f64::from(out.rewards[e]);
            let Some(outcome) = self.envs[e].report.outcome else {
                continue;
            };
            self.final_obs.copy_env_from(e, &self.obs, e);
            out.ended.push(EpisodeEnd {
                outcome,
                episode_return: self.envs[e].snapshot.episode_return,
                steps: self.envs[e].world.steps(),
            });
            self.begin_episode(e, self.envs[e].snapshot.episode + 1, self.crowd_size);
            let env = &self.envs[e];
            self.builder
                .write(e, &PolicyInput::new(&env.world, &env.scan), &mut self.obs);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> Config {
        let mut c = Config::default();
        c.train.envs = 3;
        c.train.threads = 1;
        c.sim.human_count = 4;
        c.predictor.kind = crate::config::PredictorKind::ConstVel;
        c
    }

    fn envs(c: &Config) -> TrainEnvs {
        let mut e = TrainEnvs::new(c).unwrap();
        e.reset_all().unwrap();
        e
    }

    /// Humans environment `env`'s next observation shows as detected.
    fn humans_seen(e: &TrainEnvs, env: usize) -> usize {
        e.obs.mask[env * e.obs.humans..(env + 1) * e.obs.humans]
            .iter()
            .filter(|&&m| m > 0.0)
            .count()
    }

    #[test]
    fn restoring_a_snapshot_rebuilds_the_same_observations() {
        let c = config();
        let mut a = envs(&c);
        let mut out = StepResult::default();
        for t in 0..37 {
            let actions: Vec<f32> = (0..6).map(|i| ((t * 7 + i) as f32 * 0.9).sin()).collect();
            a.step(&actions, &mut out).unwrap();
        }
        let mut b = envs(&c);
        b.restore(&a.snapshots(), &a.crowd_sizes(), None).unwrap();
        assert_eq!(a.obs, b.obs);
        let actions = vec![0.5f32; 6];
        let mut out_b = StepResult::default();
        a.step(&actions, &mut out).unwrap();
        b.step(&actions, &mut out_b).unwrap();
        assert_eq!(out.rewards, out_b.rewards);
        assert_eq!(a.obs, b.obs);
    }

    #[test]
    fn restoring_with_the_observer_state_continues_beliefs_exactly() {
        let mut c = config();
        c.policy.kind = crate::config::PolicyKind::BnbrlPlus;
        c.sim.human_count = 8;
        c.sensor.fov_deg = 90.0;
        let mut a = envs(&c);
        let mut out = StepResult::default();
        let mut believed_at_some_step = false;
        for t in 0..37 {
            // Turning on the spot sweeps the narrow field of view past the humans.
            let angle = t as f32 * 0.8;
            let actions: Vec<f32> = (0..3).flat_map(|_| [angle.cos(), angle.sin()]).collect();
            a.step(&actions, &mut out).unwrap();
            believed_at_some_step |= a.obs.belief_mask.iter().any(|&m| m > 0.0);
        }
        assert!(believed_at_some_step, "the scene must make beliefs");
        let mut exact = envs(&c);
        exact
            .restore(&a.snapshots(), &a.crowd_sizes(), Some(a.observer_state()))
            .unwrap();
        assert_eq!(a.obs, exact.obs);
        assert_eq!(a.observer_state(), exact.observer_state());
        let actions = vec![0.3f32; 6];
        let mut out_b = StepResult::default();
        let mut replayed = envs(&c);
        replayed
            .restore(&a.snapshots(), &a.crowd_sizes(), None)
            .unwrap();
        assert_ne!(
            a.observer_state(),
            replayed.observer_state(),
            "a replay alone loses the beliefs formed during the episode"
        );
        for _ in 0..5 {
            a.step(&actions, &mut out).unwrap();
            exact.step(&actions, &mut out_b).unwrap();
            assert_eq!(out.rewards, out_b.rewards);
            assert_eq!(a.obs, exact.obs);
        }
    }

    #[test]
    fn a_new_crowd_size_applies_to_episodes_that_begin_later_and_survives_restore() {
        let mut c = config();
        c.sim.time_limit_s = 1.0; // 4 steps
        let mut a = envs(&c);
        a.set_crowd_size(1);
        let mut out = StepResult::default();
        a.step(&[0.0; 6], &mut out).unwrap();
        assert_eq!(
            a.crowd_sizes(),
            vec![4, 4, 4],
            "episodes under way keep their crowd"
        );
        for _ in 0..4 {
            a.step(&[0.0; 6], &mut out).unwrap();
        }
        assert_eq!(a.crowd_sizes(), vec![1, 1, 1]);
        let visible = |e: &TrainEnvs| e.obs.mask.iter().filter(|&&m| m > 0.0).count();
        assert!(visible(&a) <= 3, "at most one human per env is observed");
        let mut b = envs(&c);
        b.restore(&a.snapshots(), &a.crowd_sizes(), None).unwrap();
        assert_eq!(a.obs, b.obs);
        assert_eq!(b.crowd_sizes(), vec![1, 1, 1]);
    }

    /// One environment whose robot stands at the origin with its goal 10 m below, and one
    /// human 2 m to its right walking left at 1 m/s (humans ignore the robot).
    fn scripted_scene(c: &Config) -> TrainEnvs {
        let mut e = envs(c);
        let world = &mut e.envs[0].world;
        world.robot.position = Vec2::new(0.0, 0.0);
        world.robot.goal = Vec2::new(0.0, -10.0);
        let human = &mut world.humans[0];
        (human.position, human.velocity) = (Vec2::new(2.0, 0.0), Vec2::new(-1.0, 0.0));
        (human.goal, human.v_pref) = (Vec2::new(-20.0, 0.0), 1.0);
        e
    }

    #[test]
    fn a_real_step_reward_is_r_pred_of_the_next_observation_plus_the_potential() {
        let mut c = config();
        (c.train.envs, c.sim.human_count, c.sensor.fov_deg) = (1, 1, 360.0);
        let mut e = scripted_scene(&c);
        let mut out = StepResult::default();
        // Step 1: the robot waits (no progress); the human reaches x = 1.75. Its first
        // displacement runs from where it spawned, so its prediction is not checked here.
        e.step(&[0.0, 0.0], &mut out).unwrap();
        // Step 2: the robot moves 0.25 m toward its goal, to (0, −0.25); the human reaches
        // x = 1.5, and constant velocity predicts x = 1.25, 1.0, 0.75, 0.5, … at k = 1, 2, …
        e.step(&[0.0, -1.0], &mut out).unwrap();
        let human = e.envs[0].world.humans[0].position;
        assert!((human - Vec2::new(1.5, 0.0)).norm() < 1e-9, "{human:?}");
        let robot = e.envs[0].world.robot.position;
        assert!((robot - Vec2::new(0.0, -0.25)).norm() < 1e-9, "{robot:?}");
        let track = e
            .builder
            .predicted_track(0, 0)
            .expect("the human is predicted");
        for (k, p) in track.iter().take(4).enumerate() {
            let x = 1.5 - 0.25 * (k + 1) as f64;
            assert!(
                (f64::from(p[0]) - x).abs() < 1e-5 && p[1].abs() < 1e-5,
                "{track:?}"
            );
        }
        // |(0.75, 0) − robot| = 0.79 m, |(0.5, 0) − robot| = 0.56 m < 0.6 m: the first
        // predicted position inside pred_radius is k = 4, R_pred = −10 / 2⁴. The smallest gap,
        // 1.52 − 0.6 = 0.92 m, is outside the 0.5 m danger zone. R_pot = 1.5 · 0.25.
        let expected = -10.0 / 16.0 + 1.5 * 0.25;
        assert!(
            (f64::from(out.rewards[0]) - expected).abs() < 1e-5,
            "{:?}",
            out.rewards
        );

        // Without the prediction term only the potential is left.
        c.reward.use_prediction = false;
        let mut e = scripted_scene(&c);
        e.step(&[0.0, 0.0], &mut out).unwrap();
        e.step(&[0.0, -1.0], &mut out).unwrap();
        assert!(
            (f64::from(out.rewards[0]) - 0.375).abs() < 1e-5,
            "{:?}",
            out.rewards
        );
    }

    #[test]
    fn a_shielded_training_robot_driving_at_a_human_is_steered_clear_of_it() {
        let mut c = config();
        (c.train.envs, c.sim.human_count, c.sensor.fov_deg) = (1, 1, 360.0);
        let drive = |shield: bool| {
            let mut c = c.clone();
            c.shield.enabled = shield;
            let mut e = scripted_scene(&c);
            let env = &mut e.envs[0];
            env.lidar.scan(&env.world, &mut env.scan);
            let mut out = StepResult::default();
            for _ in 0..8 {
                // Straight at the human walking towards the robot at 1 m/s.
                e.step(&[1.0, 0.0], &mut out).unwrap();
                if let Some(end) = out.ended.first() {
                    return (Some(end.outcome), e);
                }
            }
            (None, e)
        };
        let (unshielded, plain) = drive(false);
        assert_eq!(unshielded, Some(Outcome::Collision));
        assert_eq!(plain.shield_work, None);
        let (shielded, e) = drive(true);
        assert_eq!(shielded, None, "the shield must keep the robot clear");
        let work = e.shield_work.unwrap();
        assert_eq!(work.commands, 8);
        assert!(
            work.tally.changed_steps > 0 && work.tally.change_sum > 0.0,
            "{work:?}"
        );
        // The snapshot holds what the world executed, not the command.
        assert!(e.envs[0].snapshot.actions.iter().any(|a| *a != [1.0, 0.0]));
    }

    #[test]
    fn a_shielded_run_restores_exactly_from_the_executed_actions() {
        let mut c = config();
        c.policy.kind = crate::config::PolicyKind::BnbrlPlus;
        c.sim.human_count = 8;
        c.sensor.fov_deg = 180.0;
        c.shield.enabled = true;
        // Velocities from the last two scans, so the shield's own memory must be restored.
        c.shield.use_predictions = false;
        let mut a = envs(&c);
        let mut out = StepResult::default();
        for t in 0..41 {
            let angle = t as f32 * 0.45;
            let actions: Vec<f32> = (0..3)
                .flat_map(|i| [(angle + i as f32).cos(), (angle + i as f32).sin()])
                .collect();
            a.step(&actions, &mut out).unwrap();
        }
        assert!(
            a.shield_work.unwrap().tally.changed_steps > 0,
            "the scene must be shielded"
        );
        let mut b = envs(&c);
        b.restore(&a.snapshots(), &a.crowd_sizes(), Some(a.observer_state()))
            .unwrap();
        assert_eq!(a.obs, b.obs);
        let mut out_b = StepResult::default();
        for t in 0..12 {
            let actions: Vec<f32> = (0..6).map(|i| ((t * 5 + i) as f32 * 0.7).sin()).collect();
            a.step(&actions, &mut out).unwrap();
            b.step(&actions, &mut out_b).unwrap();
            assert_eq!(out.rewards, out_b.rewards, "step {t}");
            assert_eq!(a.obs, b.obs, "step {t}");
        }
        assert_eq!(a.snapshots(), b.snapshots());
    }

    #[test]
    fn a_human_the_sensor_does_not_detect_adds_no_prediction_penalty() {
        let mut c = config();
        (c.train.envs, c.sim.human_count) = (1, 1);
        // The robot heads for its goal straight down; a 90° field of view does not see the
        // human on its right.
        c.sensor.fov_deg = 90.0;
        let mut e = scripted_scene(&c);
        e.envs[0].world.robot.heading = -std::f64::consts::FRAC_PI_2;
        let mut out = StepResult::default();
        e.step(&[0.0, -1.0], &mut out).unwrap();
        e.step(&[0.0, -1.0], &mut out).unwrap();
        assert!(e.envs[0].scan.humans.is_empty(), "{:?}", e.envs[0].scan);
        assert!(
            (f64::from(out.rewards[0]) - 0.375).abs() < 1e-5,
            "{:?}",
            out.rewards
        );
    }

    #[test]
    fn ended_episodes_reset_into_the_next_training_episode() {
        let mut c = config();
        c.sim.time_limit_s = 1.0; // 4 steps
        let mut e = envs(&c);
        let mut out = StepResult::default();
        for _ in 0..3 {
            e.step(&[0.0; 6], &mut out).unwrap();
            assert!(out.dones.iter().all(|d| !d));
        }
        e.step(&[0.0; 6], &mut out).unwrap();
        assert!(out.timeouts.iter().all(|&t| t), "{:?}", out.timeouts);
        assert_eq!(out.ended.len(), 3);
        assert!(
            e.snapshots()
                .iter()
                .all(|s| s.episode == 1 && s.actions.is_empty())
        );
        assert!(out.ended.iter().all(|x| x.steps == 4));
    }

    #[test]
    fn blink_envs_go_blind_in_the_blink_phase_while_the_others_keep_seeing() {
        let mut c = config();
        c.sensor.fov_deg = 360.0;
        c.sim.time_limit_s = 10.0;
        c.train.blink_envs = 1;
        let mut e = envs(&c);
        let mut out = StepResult::default();
        // [blink] defaults: period 3 s, the last 0.5 s blind; steps of 0.25 s. After step n
        // the scan is at t = 0.25 n: blind at t = 2.5, 2.75 (n = 10, 11), seeing at t = 2.25.
        let mut by_step = Vec::new();
        for _ in 0..11 {
            e.step(&[0.0; 6], &mut out).unwrap();
            by_step.push((humans_seen(&e, 0), humans_seen(&e, 1), humans_seen(&e, 2)));
        }
        let (blink_before, standard_before, _) = by_step[8];
        let (blink_blind, standard_blind, other_blind) = by_step[9];
        assert!(blink_before > 0 && standard_before > 0, "{by_step:?}");
        assert_eq!(blink_blind, 0, "env 0 runs blink: {by_step:?}");
        assert!(standard_blind > 0 && other_blind > 0, "{by_step:?}");
        assert_eq!(training_scenario(&c.train, 0), Scenario::Blink);
        assert_eq!(training_scenario(&c.train, 1), Scenario::Standard);
    }

    #[test]
    fn env_fovs_give_each_environment_its_own_field_of_view() {
        let mut c = config();
        c.sensor.fov_deg = 360.0;
        // Environment 1 looks through a 1° slit, 0 and 2 all around (the list is cycled).
        c.train.env_fovs_deg = vec![360.0, 1.0];
        let mut e = envs(&c);
        let mut out = StepResult::default();
        let mut seen = [0usize; 3];
        for _ in 0..4 {
            e.step(&[0.0; 6], &mut out).unwrap();
            for (env, n) in seen.iter_mut().enumerate() {
                *n += humans_seen(&e, env);
            }
        }
        assert!(seen[0] > seen[1] && seen[2] > seen[1], "{seen:?}");
        assert_eq!(training_sensor(&c.train, &c.sensor, 2).fov_deg, 360.0);
        assert_eq!(training_sensor(&c.train, &c.sensor, 3).fov_deg, 1.0);
        c.train.env_fovs_deg.clear();
        assert_eq!(training_sensor(&c.train, &c.sensor, 3).fov_deg, 360.0);
    }
}
