//! Where constant velocity's error comes from in this simulator (issue 3's accuracy target).
//!
//! Runs ORCA-robot episodes on the predictor-data seed stream and, for every human seen at
//! the last two steps by the FoV-270° sensor, compares over the 5-step horizon:
//! - constant velocity (last two positions, as `predict::const_vel`), and
//! - a goal oracle that knows each human's current goal and steers at the preferred
//!   velocity toward it, ignoring other humans;
//! - an ORCA oracle that knows the true state and goal of the humans the sensor sees at t and
//!   runs the simulator's own ORCA among *them* only (what a model of the dynamics could do at
//!   best from what the sensor shows), and the same among *all* humans (the harness check:
//!   near zero without events).
//!
//! Windows are split by whether the human's goal changed or it respawned within the horizon:
//! those events are random draws of the simulator, unpredictable from any history.
//!
//! Run: `cargo run --release --example cv_error_budget`.

use bnbrl::config::{Config, Scenario};
use bnbrl::policy::{Policy, PolicyInput, orca::OrcaRobot};
use bnbrl::sensor::{Lidar, Scan};
use bnbrl::sim::orca::{OrcaAgent, OrcaParams, OrcaWorkspace, step_velocities};
use bnbrl::sim::seeds::{SeedPurpose, episode_seed};
use bnbrl::sim::world::human_pref_velocity;
use bnbrl::sim::{Human, Planar, Vec2, World};

const K: usize = 5;

fn main() {
    let config = Config::default();
    let dt = config.sim.dt;
    let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
    // Per class (0: no event in the horizon, 1: goal change or respawn): sums of CV ADE,
    // oracle ADE, window counts.
    let mut cv = [0.0f64; 2];
    let mut oracle = [0.0f64; 2];
    let mut count = [0usize; 2];
    let mut orca_seen = [0.0f64; 2];
    let mut orca_all = [0.0f64; 2];
    let params = OrcaParams::from_config(&config.sim.human_orca, dt);
    let pad = config.sim.human_orca.radius_padding;
    let mut ws = OrcaWorkspace::with_capacity(config.sim.human_count);
    for episode in 0..200u64 {
        let seed = episode_seed(SeedPurpose::PredictorData, 99, episode);
        let mut world = World::new(&config.sim);
        world.reset(seed);
        let mut robot = OrcaRobot::new(&config.policy.orca, dt);
        robot.reset();
        let mut scan = Scan::default();
        lidar.scan(&world, &mut scan);
        let mut states: Vec<Vec<Human>> = vec![world.humans.clone()];
        let mut seen: Vec<Vec<bool>> = vec![seen_flags(&scan, world.humans.len())];
        loop {
            let action = robot.act(&PolicyInput::new(&world, &scan));
            let done = world.step(action).outcome.is_some();
            lidar.scan(&world, &mut scan);
            states.push(world.humans.clone());
            seen.push(seen_flags(&scan, world.humans.len()));
            if done {
                break;
            }
        }
        for t in 1..states.len().saturating_sub(K) {
            let all: Vec<usize> = (0..states[t].len()).collect();
            let visible: Vec<usize> = all.iter().copied().filter(|&h| seen[t][h]).collect();
            let rollout_all = orca_rollout(&states[t], &all, &params, pad, dt, &mut ws);
            let rollout_seen = orca_rollout(&states[t], &visible, &params, pad, dt, &mut ws);
            for h in 0..states[t].len() {
                let same = |a: &Human, b: &Human| a.generation == b.generation;
                if !(seen[t][h] && seen[t - 1][h] && same(&states[t][h], &states[t - 1][h])) {
                    continue;
                }
                let now = states[t][h];
                let v = now.position - states[t - 1][h].position;
                let event = (1..=K).any(|k| {
                    let f = &states[t + k][h];
                    !same(f, &now) || f.goal != now.goal
                });
                if (1..=K).any(|k| !same(&states[t + k][h], &now)) {
                    continue; // a respawned slot has no ground truth for this person
                }
                let class = usize::from(event);
                let mut p_oracle = now;
                let (mut e_cv, mut e_or) = (0.0, 0.0);
                for k in 1..=K {
                    let truth = states[t + k][h].position;
                    e_cv += (now.position + v * k as f64).distance(truth);
                    // ORCA without neighbours: the preferred velocity capped at v_pref.
                    let step: Vec2 = human_pref_velocity(&p_oracle).clamp_norm(now.v_pref);
                    p_oracle.position += step * dt;
                    e_or += p_oracle.position.distance(truth);
                }
                let j = visible.iter().position(|&x| x == h).expect("seen at t");
                let ade = |r: &[Vec<Vec2>], i: usize| -> f64 {
                    (1..=K)
                        .map(|k| r[k - 1][i].distance(states[t + k][h].position))
                        .sum::<f64>()
                        / K as f64
                };
                orca_seen[class] += ade(&rollout_seen, j);
                orca_all[class] += ade(&rollout_all, h);
                cv[class] += e_cv / K as f64;
                oracle[class] += e_or / K as f64;
                count[class] += 1;
            }
        }
    }
    let total_cv = cv[0] + cv[1];
    let n = (count[0] + count[1]) as f64;
    println!(
        "windows: {} without an event in the horizon, {} with a goal change",
        count[0], count[1]
    );
    for (name, c) in [("no event", 0), ("goal change in horizon", 1)] {
        let m = count[c].max(1) as f64;
        println!(
            "{name:>24}: CV ADE {:.4} m, goal oracle {:.4} m, ORCA oracle (seen humans) {:.4} m, \
             ORCA oracle (all humans) {:.4} m; share of CV's total error {:.1} %",
            cv[c] / m,
            oracle[c] / m,
            orca_seen[c] / m,
            orca_all[c] / m,
            100.0 * cv[c] / total_cv
        );
    }
    println!(
        "all: CV ADE {:.4} m; goal oracle {:.4} m; ORCA oracle (seen) {:.4} m; ORCA oracle (all) {:.4} m",
        total_cv / n,
        (oracle[0] + oracle[1]) / n,
        (orca_seen[0] + orca_seen[1]) / n,
        (orca_all[0] + orca_all[1]) / n
    );
}

/// K future positions of the humans `ids` of `humans` under ORCA among themselves only, with
/// their true goals (no goal changes): `out[k][i]` for `ids[i]`.
fn orca_rollout(
    humans: &[Human],
    ids: &[usize],
    params: &OrcaParams,
    pad: f64,
    dt: f64,
    ws: &mut OrcaWorkspace,
) -> Vec<Vec<Vec2>> {
    let mut hs: Vec<Human> = ids.iter().map(|&i| humans[i]).collect();
    let mut out = Vec::with_capacity(K);
    let mut v = vec![Vec2::ZERO; hs.len()];
    for _ in 0..K {
        let agents: Vec<OrcaAgent> = hs
            .iter()
            .map(|h| OrcaAgent {
                position: h.position,
                velocity: h.velocity,
                pref_velocity: human_pref_velocity(h),
                radius: h.radius + pad,
                max_speed: h.v_pref,
            })
            .collect();
        step_velocities(&agents, params, ws, &mut v);
        for (h, vel) in hs.iter_mut().zip(&v) {
            h.velocity = *vel;
            h.position += *vel * dt;
        }
        out.push(hs.iter().map(|h| h.position).collect());
    }
    out
}

fn seen_flags(scan: &Scan, n: usize) -> Vec<bool> {
    let mut v = vec![false; n];
    for s in &scan.humans {
        if s.id < n {
            v[s.id] = true;
        }
    }
    v
}
