//! The learning stack's costs: one batched policy step for 16 environments, one PPO update
//! (5 epochs × 2 minibatches of 8 whole 30-step sequences), and end-to-end training
//! throughput of `gst_hh_attn` and `bnbrl_plus` (compact) with the shipped GST predictor,
//! simulator included.
//!
//! Run: `cargo bench --bench training` (from the repository root: it loads models/gst).

use std::hint::black_box;

/// The allocator the binary uses (see src/main.rs).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
use std::time::Duration;

use bnbrl::config::{Config, PolicyKind, PredictorKind};
use bnbrl::policy::learned::{Agent, Decision};
use bnbrl::policy::net::ActorCritic;
use bnbrl::rl::envs::TrainEnvs;
use bnbrl::rl::ppo::{self, Collection, Rollout};
use bnbrl::rl::train::{TrainOptions, train};
use bnbrl::sim::seeds::rng_from;
use burn::optim::AdamConfig;
use burn::prelude::*;
use criterion::{BatchSize, Criterion, criterion_group, criterion_main};

fn config(kind: PolicyKind) -> Config {
    let mut c = Config::default();
    c.policy.kind = kind;
    c.predictor.kind = PredictorKind::ConstVel;
    c
}

/// One rollout of 30 steps of 16 environments with a fresh network.
fn rollout(c: &Config) -> Rollout {
    let device = Device::flex();
    let mut envs = TrainEnvs::new(c).unwrap();
    envs.reset_all().unwrap();
    let n = envs.len();
    let model = ActorCritic::from_config(c, &device);
    let noise = model.draw_weight_noise(&mut rng_from(5, 6));
    let mut agent = Agent::new(model, device, n);
    agent.set_weight_noise(noise);
    let mut r = Rollout::new(n);
    let (mut continuing, mut ended, mut acting) = (vec![false; n], Vec::new(), 0.0);
    r.collect(Collection {
        steps: c.train.rollout,
        envs: &mut envs,
        agent: &mut agent,
        continuing: &mut continuing,
        noise: Some(&mut rng_from(1, 2)),
        gamma: c.train.gamma,
        reward_scale: c.train.reward_scale,
        ended: &mut ended,
        acting_s: &mut acting,
    })
    .unwrap();
    r
}

fn learning(c: &mut Criterion) {
    for kind in [
        PolicyKind::GstHhAttn,
        PolicyKind::Dsrnn,
        PolicyKind::BnbrlPlus,
    ] {
        let cfg = config(kind);
        let complexity = ppo::ComplexityTerm::from_config(&cfg.policy.bayes);
        let r = rollout(&cfg);
        let device = Device::flex();
        let model = ActorCritic::from_config(&cfg, &device);
        let noise = model.draw_weight_noise(&mut rng_from(5, 6));
        let mut agent = Agent::new(model, device, 16);
        agent.set_weight_noise(noise);
        let mut d = Decision::default();
        let continuing = vec![true; 16];
        c.bench_function(&format!("policy/{}/act_16_envs", kind.name()), |b| {
            b.iter(|| agent.act(black_box(&r.obs[10]), &continuing, None, &mut d))
        });
        let ad = Device::flex().autodiff();
        let mut group = c.benchmark_group("ppo");
        group.sample_size(10);
        group.bench_function(format!("{}/update_480_steps", kind.name()), |b| {
            b.iter_batched(
                || {
                    (
                        ActorCritic::from_config(&cfg, &ad),
                        AdamConfig::new().init(),
                        rng_from(3, 4),
                    )
                },
                |(model, mut optim, mut shuffle)| {
                    let lr = 3e-4;
                    ppo::update(
                        model,
                        &mut optim,
                        &r,
                        &cfg.train,
                        lr,
                        complexity,
                        &mut shuffle,
                        &ad,
                    )
                    .unwrap()
                },
                BatchSize::PerIteration,
            )
        });
        group.finish();
    }
    // End to end, as `bnbrl train --config configs/<kind>.toml` runs it (FoV 270°).
    let mut group = c.benchmark_group("train");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    for kind in ["gst_hh_attn", "bnbrl_plus"] {
        let dir = tempfile::tempdir().unwrap();
        let path = format!("configs/{kind}.toml");
        let mut cfg = Config::load(std::path::Path::new(&path)).unwrap();
        cfg.train.out_dir = dir.path().to_path_buf();
        cfg.train.total_steps = cfg.train.envs * cfg.train.rollout;
        cfg.train.eval_every = 0;
        group.bench_function(format!("{kind}/one_update_480_env_steps_with_gst"), |b| {
            b.iter(|| {
                train(
                    &cfg,
                    TrainOptions {
                        progress: false,
                        resume: false,
                        max_updates: None,
                        validate: None,
                    },
                )
                .unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, learning);
criterion_main!(benches);
