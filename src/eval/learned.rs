//! Evaluation of a trained network with the same episodes and metrics as every other policy.
//!
//! The network is batched across environments, so episodes run in lockstep: up to
//! [`LOCKSTEP_ENVS`] episode slots, stepped in parallel, one predictor call and one network
//! forward per step for all of them; a slot whose episode ended takes the next episode index.
//! Actions are the Gaussian's mean (SPEC §6). Results come back in episode order, and an
//! episode's result depends only on its seed and the network — up to float rounding where a
//! width is cut to the batch's widest row (human and belief slots, GST's compacted scenes):
//! the same command always gives the same results, but an episode run beside other episodes
//! can differ in the last bits.

use std::path::Path;

use anyhow::Result;
use rayon::prelude::*;

use super::metrics::EpisodeResult;
use super::runner::EpisodeRunner;
use crate::config::{Config, Scenario};
use crate::policy::features::{ObservationBuilder, builder_for_crowd};
use crate::policy::learned::{Agent, Decision};
use crate::policy::net::{ActorCritic, WeightNoise};
use crate::sim::Outcome;
use crate::sim::seeds::mix64;
use crate::sim::{Planar, Vec2};

/// Episodes run side by side.
pub const LOCKSTEP_ENVS: usize = 64;

/// The weight samples a Bayesian network is evaluated with (`policy.bayes.eval_weights`):
/// none for the mean weights (and for deterministic networks), else 1 or N samples drawn from
/// `policy.bayes.eval_seed` — fixed for the whole evaluation, so every episode meets the same
/// networks whichever episodes run beside it.
pub fn evaluation_weight_samples(config: &Config, model: &ActorCritic) -> Vec<WeightNoise> {
    let b = &config.policy.bayes;
    (0..b.eval_weights.samples() as u64)
        .filter_map(|i| {
            let mut rng = crate::sim::seeds::rng_from(mix64(b.eval_seed ^ EVAL_WEIGHTS_TAG), i);
            model.draw_weight_noise(&mut rng)
        })
        .collect()
}

const EVAL_WEIGHTS_TAG: u64 = 0x6576_616c_7773;

/// Runs episodes `0..episodes` whose seeds `seed_of(index)` gives, with the policy of one
/// trained network, or with the ensemble of several (`models`, one architecture, in the
/// observation settings of `config`): their mean actions averaged, each network under the
/// configured weights ([`evaluation_weight_samples`], the same draws for each).
pub fn evaluate_network(
    config: &Config,
    scenario: Scenario,
    models: &[ActorCritic],
    (episodes, seed_of): (usize, &(dyn Fn(usize) -> u64 + Sync)),
    progress: bool,
    record_dir: Option<&Path>,
) -> Result<Vec<EpisodeResult>> {
    let slots = episodes.min(LOCKSTEP_ENVS);
    let pool = super::eval_pool(config)?;
    let record = record_dir.is_some();
    let mut runners: Vec<EpisodeRunner> = (0..slots)
        .map(|_| EpisodeRunner::new(config, scenario, record))
        .collect();
    // The stress scenarios change the world, never the network: a crowd larger than its
    // slots fills them with the nearest humans.
    let world_humans = scenario.apply(config).sim.human_count;
    let network_slots = crate::policy::features::slots(config.sim.human_count);
    anyhow::ensure!(
        config.policy.kind != crate::config::PolicyKind::Dsrnn || world_humans <= network_slots,
        "scenario {}: {world_humans} humans, but a dsrnn network keeps one spatial-edge state \
         per human slot ({network_slots} here), so it cannot follow more humans than that; \
         set crowd.human_count to at most {network_slots}",
        scenario.label(config)
    );
    let mut builder = builder_for_crowd(config, slots, world_humans)?;
    let (first, others) = models
        .split_first()
        .ok_or_else(|| anyhow::anyhow!("no network to evaluate"))?;
    let samples = models
        .iter()
        .map(|m| evaluation_weight_samples(config, m))
        .collect();
    let mut agent = Agent::new(first.clone(), burn::prelude::Device::flex(), slots)
        .with_ensemble(others.to_vec(), samples);
    let mut obs = builder.observations(slots);
    let mut decision = Decision::default();
    // (episode index, seed) of each slot; None once the queue is empty.
    let mut current: Vec<Option<(usize, u64)>> = vec![None; slots];
    let mut continuing = vec![false; slots];
    let mut commands = vec![Vec2::ZERO; slots];
    let mut next = 0usize;
    let mut results: Vec<Option<EpisodeResult>> = vec![None; episodes];

    let progress = super::EpisodeProgress::new(progress, episodes, config, scenario);
    // Puts the next episode of the queue into slot `s`, or empties the slot.
    let mut refill = |s: usize,
                      runner: &mut EpisodeRunner,
                      builder: &mut ObservationBuilder,
                      slot: &mut Option<(usize, u64)>| {
        *slot = (next < episodes).then(|| {
            let seed = seed_of(next);
            runner.reset(seed);
            builder.reset_env(s, runner.scan(), &runner.world().robot);
            next += 1;
            (next - 1, seed)
        });
    };
    for (s, (runner, slot)) in runners.iter_mut().zip(current.iter_mut()).enumerate() {
        refill(s, runner, &mut builder, slot);
    }
    loop {
        for (s, runner) in runners.iter().enumerate() {
            if current[s].is_some() {
                builder.write(s, &runner.observation(), &mut obs);
            }
        }
        agent.act(&obs, &continuing, None, &mut decision);
        continuing.fill(true);
        let actions = &decision.actions;
        // The shield (when on) reads the builder's tracks and beliefs, so it runs here, one
        // environment after another, rather than in the parallel step.
        for (s, runner) in runners.iter_mut().enumerate() {
            let command = Vec2::new(f64::from(actions[2 * s]), f64::from(actions[2 * s + 1]));
            commands[s] = if current[s].is_some() {
                runner.shield_command(
                    command,
                    |id| builder.predicted_track(s, id),
                    builder.beliefs(s),
                )
            } else {
                command
            };
        }
        let outcomes: Vec<Option<Outcome>> = pool.install(|| {
            runners
                .par_iter_mut()
                .zip(current.par_iter())
                .zip(commands.par_iter())
                .map(|((runner, slot), command)| slot.and_then(|_| runner.step(*command)))
                .collect()
        });
        for (s, runner) in runners.iter().enumerate() {
            if current[s].is_some() && outcomes[s].is_none() {
                builder.push(s, runner.scan(), &runner.world().robot);
            }
        }
        for s in 0..slots {
            let (Some(_), Some((index, seed))) = (outcomes[s], current[s]) else {
                continue;
            };
            let result = runners[s].finish(index, seed);
            super::save_recording(record_dir, &runners[s], index)?;
            progress.episode_done(&result);
            results[index] = Some(result);
            refill(s, &mut runners[s], &mut builder, &mut current[s]);
            continuing[s] = false;
        }
        if current.iter().all(Option::is_none) {
            break;
        }
        builder.predict_all()?;
        if record {
            for (s, runner) in runners.iter_mut().enumerate() {
                if current[s].is_some() {
                    runner.record_beliefs(builder.beliefs(s));
                }
            }
        }
    }
    progress.finish();
    Ok(results
        .into_iter()
        .map(|r| r.expect("every episode index was run"))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{PolicyKind, PredictorKind};
    use crate::rl::train::{TrainOptions, train};

    #[test]
    fn ppo_learns_to_reach_the_goal_without_humans() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Config::default();
        c.sim.human_count = 0;
        c.policy.kind = PolicyKind::GstHhAttn;
        c.predictor.kind = PredictorKind::ConstVel;
        c.reward.use_prediction = false;
        c.train.lr = 1e-3;
        c.train.total_steps = 200 * 480;
        c.train.out_dir = dir.path().to_path_buf();
        let opts = TrainOptions {
            progress: false,
            resume: false,
            max_updates: None,
            validate: None,
        };
        train(&c, opts).unwrap();
        let model = crate::policy::net::ActorCritic::load(
            &c,
            &dir.path().join("model.bpk"),
            &burn::prelude::Device::flex(),
        )
        .unwrap();
        let results = evaluate_network(
            &c,
            Scenario::Standard,
            std::slice::from_ref(&model),
            (100, &|i| super::super::test_episode_seed(0, i)),
            false,
            None,
        )
        .unwrap();
        let successes = results
            .iter()
            .filter(|r| r.outcome == Outcome::Success)
            .count();
        assert!(
            successes >= 90,
            "{successes} of 100 episodes reached the goal"
        );
    }

    fn tiny_trained(dir: &std::path::Path, kind: PolicyKind) -> (Config, ActorCritic) {
        let mut c = crate::test_support::tiny_config(dir, kind);
        c.train.total_steps = 24;
        train(
            &c,
            TrainOptions {
                progress: false,
                resume: false,
                max_updates: None,
                validate: None,
            },
        )
        .unwrap();
        let model = crate::policy::net::ActorCritic::load(
            &c,
            &dir.join("model.bpk"),
            &burn::prelude::Device::flex(),
        )
        .unwrap();
        (c, model)
    }

    #[test]
    fn lockstep_evaluation_does_not_depend_on_the_number_of_episodes() {
        for kind in [PolicyKind::Dsrnn, PolicyKind::BnbrlPlus] {
            let dir = tempfile::tempdir().unwrap();
            let (mut c, model) = tiny_trained(dir.path(), kind);
            // Two weight samples for the Bayesian kind: fixed for the whole evaluation.
            c.policy.bayes.eval_weights = crate::config::EvalWeights::MonteCarlo(2);
            let run = |episodes: usize| {
                evaluate_network(
                    &c,
                    Scenario::Blink,
                    std::slice::from_ref(&model),
                    (episodes, &|i| 1000 + i as u64),
                    false,
                    None,
                )
                .unwrap()
            };
            let (few, many) = (run(5), run(70));
            assert_eq!(many.len(), 70);
            if kind == PolicyKind::Dsrnn {
                assert_eq!(few[..], many[..5]);
            } else {
                // Attention over belief slots cut to the batch's widest row sums over a
                // batch-dependent number of (zero-weight) keys: equal up to float rounding.
                for (a, b) in few.iter().zip(&many) {
                    assert_eq!((a.outcome, a.steps), (b.outcome, b.steps), "{kind:?}");
                    assert!((a.path_length - b.path_length).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn a_network_meets_larger_and_smaller_crowds_with_its_own_slots() {
        // bnbrl flattens its belief slots into one MLP input: the most shape-bound kind.
        let dir = tempfile::tempdir().unwrap();
        let (mut c, model) = tiny_trained(dir.path(), PolicyKind::Bnbrl);
        assert_eq!(c.sim.human_count, 3);
        c.sensor.fov_deg = 360.0;
        for crowd in [8, 1] {
            c.crowd.human_count = crowd;
            let results = evaluate_network(
                &c,
                Scenario::Crowd,
                std::slice::from_ref(&model),
                (4, &|i| 70 + i as u64),
                false,
                None,
            )
            .unwrap();
            assert_eq!(results.len(), 4, "crowd {crowd}");
            assert!(results.iter().all(|r| r.path_length.is_finite()));
        }
        let dir = tempfile::tempdir().unwrap();
        let (mut c, model) = tiny_trained(dir.path(), PolicyKind::Dsrnn);
        c.crowd.human_count = 8;
        let err = evaluate_network(
            &c,
            Scenario::Crowd,
            std::slice::from_ref(&model),
            (2, &|i| i as u64),
            false,
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("crowd8") && err.contains("crowd.human_count"),
            "{err}"
        );
    }

    #[test]
    fn recordings_of_a_belief_aided_policy_hold_its_beliefs_and_their_tracks() {
        let dir = tempfile::tempdir().unwrap();
        let (mut c, model) = tiny_trained(dir.path(), PolicyKind::BnbrlPlus);
        c.sim.human_count = 3;
        c.sensor.fov_deg = 90.0;
        let rec = dir.path().join("rec");
        std::fs::create_dir_all(&rec).unwrap();
        evaluate_network(
            &c,
            Scenario::Blink,
            std::slice::from_ref(&model),
            (8, &|i| 77 + i as u64),
            false,
            Some(&rec),
        )
        .unwrap();
        let mut beliefs = 0;
        for i in 0..8 {
            let r = super::super::record::Recording::read_csv(
                &rec.join(super::super::record::episode_file_name(i)),
            )
            .unwrap();
            let count = |agent: &str| r.rows.iter().filter(|x| x.agent == agent).count();
            let b = count(super::super::record::BELIEF);
            assert_eq!(
                count(super::super::record::BELIEF_TRACK),
                b * crate::predict::HORIZON
            );
            beliefs += b;
        }
        assert!(beliefs > 0, "at FoV 90° with blinks some human is lost");
    }
}
