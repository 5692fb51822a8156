//! Evaluation of a trained network with the same episodes and metrics as every other policy.
//!
//! The network is batched across environments, so episodes run in lockstep: up to
//! [`LOCKSTEP_ENVS`] episode slots, stepped in parallel, one predictor call and one network
//! forward per step for all of them; a slot whose episode ended takes the next episode index.
//! Actions are the Gaussian's mean (SPEC §6). Results come back in episode order, and an
//! episode's result depends only on its seed and the network.

use std::path::Path;

use anyhow::Result;
use rayon::prelude::*;

use super::metrics::EpisodeResult;
use super::runner::EpisodeRunner;
use crate::config::{Config, Scenario};
use crate::policy::features::{ObservationBuilder, Observations, predictor_for};
use crate::policy::learned::{Agent, Decision};
use crate::policy::net::ActorCritic;
use crate::sim::Outcome;
use crate::sim::Vec2;

/// Episodes run side by side.
pub const LOCKSTEP_ENVS: usize = 64;

/// Runs episodes `0..config.eval.episodes` whose seeds `seed_of(index)` gives.
pub fn evaluate_network(
    config: &Config,
    scenario: Scenario,
    model: &ActorCritic,
    seed_of: &(dyn Fn(usize) -> u64 + Sync),
    progress: bool,
    record_dir: Option<&Path>,
) -> Result<Vec<EpisodeResult>> {
    let episodes = config.eval.episodes;
    let slots = episodes.min(LOCKSTEP_ENVS);
    let humans = config.sim.human_count;
    let pool = super::eval_pool(config)?;
    let record = record_dir.is_some();
    let mut runners: Vec<EpisodeRunner> = (0..slots)
        .map(|_| EpisodeRunner::new(config, scenario, record))
        .collect();
    let mut builder = ObservationBuilder::new(slots, humans, predictor_for(config)?);
    let mut agent = Agent::new(model.clone(), burn::prelude::Device::flex(), slots);
    let mut obs = Observations::new(slots, humans);
    let mut decision = Decision::default();
    // (episode index, seed) of each slot; None once the queue is empty.
    let mut current: Vec<Option<(usize, u64)>> = vec![None; slots];
    let mut keep = vec![false; slots];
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
            builder.reset_env(s, runner.scan());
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
        agent.act(&obs, &keep, None, &mut decision);
        keep.fill(true);
        let actions = &decision.actions;
        let outcomes: Vec<Option<Outcome>> = pool.install(|| {
            runners
                .par_iter_mut()
                .zip(current.par_iter())
                .enumerate()
                .map(|(s, (runner, slot))| {
                    slot.and_then(|_| {
                        runner.step(Vec2::new(
                            f64::from(actions[2 * s]),
                            f64::from(actions[2 * s + 1]),
                        ))
                    })
                })
                .collect()
        });
        for (s, runner) in runners.iter().enumerate() {
            if current[s].is_some() && outcomes[s].is_none() {
                builder.push(s, runner.scan());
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
            keep[s] = false;
        }
        if current.iter().all(Option::is_none) {
            break;
        }
        builder.predict_all()?;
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
        let model = crate::rl::train::load_model(
            &c,
            &dir.path().join("model.bpk"),
            &burn::prelude::Device::flex(),
        )
        .unwrap();
        c.eval.episodes = 100;
        let results = evaluate_network(
            &c,
            Scenario::Standard,
            &model,
            &|i| super::super::test_episode_seed(0, i),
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

    #[test]
    fn lockstep_evaluation_does_not_depend_on_the_number_of_episodes() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = crate::rl::train::tests::tiny_config(dir.path(), PolicyKind::Dsrnn);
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
        let model = crate::rl::train::load_model(
            &c,
            &dir.path().join("model.bpk"),
            &burn::prelude::Device::flex(),
        )
        .unwrap();
        let run = |episodes: usize| {
            let mut c = c.clone();
            c.eval.episodes = episodes;
            evaluate_network(
                &c,
                Scenario::Blink,
                &model,
                &|i| 1000 + i as u64,
                false,
                None,
            )
            .unwrap()
        };
        let (few, many) = (run(5), run(70));
        assert_eq!(few[..], many[..5]);
        assert_eq!(many.len(), 70);
    }
}
