//! Simulator throughput: one environment step (20 humans, 270° FoV, sensor and intrusion
//! bookkeeping, no network), the same step through the safety shield, the shield alone, and
//! the 20-agent ORCA solve alone.
//!
//! Run: `cargo bench --bench env_step`.

use std::hint::black_box;

/// The allocator the binary uses (see src/main.rs).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use bnbrl::config::{Config, Scenario};
use bnbrl::eval::runner::EpisodeRunner;
use bnbrl::policy::shield::Shield;
use bnbrl::sim::orca::{self, OrcaAgent, OrcaParams, OrcaWorkspace};
use bnbrl::sim::{Planar, Vec2};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn env_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("env");
    group.throughput(Throughput::Elements(1));
    for (name, shielded) in [
        ("step_20_humans_fov270", false),
        ("step_20_humans_fov270_shielded", true),
    ] {
        let mut config = Config::default();
        config.shield.enabled = shielded;
        let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
        let mut seed = 0;
        runner.reset(seed);
        group.bench_function(name, |b| {
            b.iter(|| {
                // Straight to the goal: a cheap, policy-free action. Episodes that end are
                // reset (and their intrusion look-ahead completed), as a training loop would.
                let robot = runner.world().robot;
                let command = (robot.goal - robot.position).normalized();
                let action = runner.shield_command(command, |_| None, std::iter::empty());
                if runner.step(black_box(action)).is_some() {
                    black_box(runner.finish(0, seed));
                    seed += 1;
                    runner.reset(seed);
                }
            })
        });
    }
    group.finish();
}

/// The shield alone, 20 humans at 270°: on the first state of a straight drive to the goal
/// whose command it changes (the expensive case: half-planes and a linear program), and on one
/// it lets pass.
fn shield_only(c: &mut Criterion) {
    let config = Config::default();
    let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
    let mut shield = Shield::new(&config);
    let straight = |runner: &EpisodeRunner| {
        let robot = runner.world().robot;
        (robot.goal - robot.position).normalized()
    };
    let mut scenes = Vec::new();
    'episodes: for seed in 0..50 {
        runner.reset(seed);
        loop {
            let command = straight(&runner);
            let changed = Shield::new(&config)
                .filter(
                    command,
                    &runner.world().robot,
                    runner.scan(),
                    |_| None,
                    std::iter::empty(),
                )
                .changed;
            if scenes.iter().all(|(_, _, _, c)| *c != changed) {
                scenes.push((
                    runner.world().robot,
                    runner.scan().clone(),
                    command,
                    changed,
                ));
                if scenes.len() == 2 {
                    break 'episodes;
                }
            }
            if runner.step(command).is_some() {
                break;
            }
        }
    }
    for (robot, scan, command, changed) in &scenes {
        let name = if *changed { "changes" } else { "passes" };
        c.bench_function(&format!("shield/filter_20_humans_fov270_{name}"), |b| {
            b.iter(|| {
                black_box(shield.filter(
                    black_box(*command),
                    robot,
                    scan,
                    |_| None,
                    std::iter::empty(),
                ))
            })
        });
    }
}

fn orca_only(c: &mut Criterion) {
    let config = Config::default();
    let mut runner = EpisodeRunner::new(&config, Scenario::Standard, false);
    runner.reset(1);
    // A mid-episode crowd: 40 steps in.
    for _ in 0..40 {
        runner.step(Vec2::ZERO);
    }
    let agents: Vec<OrcaAgent> = runner
        .world()
        .humans
        .iter()
        .map(|h| OrcaAgent {
            position: h.position,
            velocity: h.velocity,
            pref_velocity: (h.goal - h.position).normalized(),
            radius: h.radius + 0.16,
            max_speed: h.v_pref,
        })
        .collect();
    let params = OrcaParams::from_config(&config.sim.human_orca, config.sim.dt);
    let mut ws = OrcaWorkspace::default();
    let mut out = vec![Vec2::ZERO; agents.len()];
    c.bench_function("orca/step_velocities_20_agents", |b| {
        b.iter(|| orca::step_velocities(black_box(&agents), &params, &mut ws, &mut out))
    });
}

criterion_group!(benches, env_step, shield_only, orca_only);
criterion_main!(benches);
