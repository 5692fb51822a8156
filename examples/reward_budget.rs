//! What the SPEC §5 reward pays along the ORCA robot's episodes (a navigator that succeeds in
//! ≈ 64 % of the episodes at FoV 270°): the return of each term, split by outcome. It shows
//! whether the reward itself makes a successful crossing of the crowd worth more than an early
//! collision — what PPO has to discover. R_bel (what the belief-aided kinds add) is computed
//! from a belief tracker run beside the robot.
//!
//! Measured (200 validation episodes, FoV 270°): success +5.6 (danger zone −15.9, R_pred −0.6,
//! R_bel −0.4, R_pot +12.4), collision −28.8.
//!
//! Run: `cargo run --release --example reward_budget [-- EPISODES [OFFSET]]` from the
//! repository root (it loads models/gst). OFFSET is `reward.pred_exponent_offset` (SPEC 0,
//! reference code 1).

use bnbrl::config::{Config, Scenario};
use bnbrl::policy::features::builder_for;
use bnbrl::policy::{self, PolicyInput};
use bnbrl::rl::reward::{self, StepFacts};
use bnbrl::sensor::{Lidar, Scan};
use bnbrl::sim::seeds::{SeedPurpose, episode_seed};
use bnbrl::sim::{Outcome, Planar, World};

#[derive(Default, Clone, Copy)]
struct Sums {
    episodes: usize,
    steps: usize,
    terminal: f64,
    danger: f64,
    pred: f64,
    bel: f64,
    pot: f64,
    pred_steps: usize,
    bel_steps: usize,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let episodes: usize = args.get(1).map_or(Ok(200), |a| a.parse())?;
    let mut config = Config::default();
    if let Some(o) = args.get(2) {
        config.reward.pred_exponent_offset = o.parse()?;
    }
    // Observations with predictions and beliefs (R_bel is what the belief-aided kinds add).
    config.policy.kind = bnbrl::config::PolicyKind::BnbrlPlus;
    let mut builder = builder_for(&config, 1)?;
    config.policy.kind = bnbrl::config::PolicyKind::Orca;
    let mut robot = policy::build(&config)?;
    let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
    let mut world = World::new(&config.sim);
    let mut scan = Scan::default();
    let cfg = &config.reward;
    let mut by_outcome = [Sums::default(); 3];
    for i in 0..episodes {
        world.reset(episode_seed(SeedPurpose::Validation, 0, i as u64));
        lidar.scan(&world, &mut scan);
        builder.reset_env(0, &scan, &world.robot);
        robot.reset();
        let mut s = Sums::default();
        let outcome = loop {
            let action = robot.act(&PolicyInput::new(&world, &scan));
            let before = world.robot.position.distance(world.robot.goal);
            let report = world.step(action);
            lidar.scan(&world, &mut scan);
            builder.push(0, &scan, &world.robot);
            builder.predict_all()?;
            let p = world.robot.position;
            let pred = reward::prediction_penalty(
                cfg,
                p,
                scan.humans
                    .iter()
                    .filter_map(|h| builder.predicted_track(0, h.id)),
            );
            let bel = reward::belief_penalty(cfg, p, builder.weighted_belief_tracks(0));
            let facts = StepFacts {
                outcome: report.outcome,
                min_gap: report.min_gap,
                goal_distance_before: before,
                goal_distance_after: p.distance(world.robot.goal),
                prediction_penalty: pred,
                belief_penalty: bel,
            };
            let r = reward::reward(cfg, &facts);
            s.steps += 1;
            match report.outcome {
                Some(Outcome::Success | Outcome::Collision) => s.terminal += r,
                _ if report.min_gap < cfg.danger_dist => s.danger += r,
                _ => {
                    s.pred += pred;
                    s.bel += bel;
                    s.pred_steps += usize::from(pred < 0.0);
                    s.bel_steps += usize::from(bel < 0.0);
                    s.pot += r - pred - bel;
                }
            }
            if let Some(o) = report.outcome {
                break o;
            }
        };
        let k = match outcome {
            Outcome::Success => 0,
            Outcome::Collision => 1,
            Outcome::Timeout => 2,
        };
        let t = &mut by_outcome[k];
        t.episodes += 1;
        t.steps += s.steps;
        t.terminal += s.terminal;
        t.danger += s.danger;
        t.pred += s.pred;
        t.bel += s.bel;
        t.pot += s.pot;
        t.pred_steps += s.pred_steps;
        t.bel_steps += s.bel_steps;
    }
    println!(
        "ORCA robot, {episodes} validation episodes, FoV {}°, R_pred offset {}: mean return per episode by term",
        config.sensor.fov_deg, cfg.pred_exponent_offset
    );
    println!(
        "outcome     episodes  steps  terminal  danger   R_pred    R_bel   R_pot    total  (steps with R_pred < 0, R_bel < 0)"
    );
    for (name, t) in ["success", "collision", "timeout"].iter().zip(by_outcome) {
        if t.episodes == 0 {
            continue;
        }
        let n = t.episodes as f64;
        println!(
            "{name:<10} {:>9} {:>6.1} {:>9.2} {:>7.2} {:>8.2} {:>8.2} {:>7.2} {:>8.2}  ({:.1} %, {:.1} %)",
            t.episodes,
            t.steps as f64 / n,
            t.terminal / n,
            t.danger / n,
            t.pred / n,
            t.bel / n,
            t.pot / n,
            (t.terminal + t.danger + t.pred + t.bel + t.pot) / n,
            100.0 * t.pred_steps as f64 / t.steps.max(1) as f64,
            100.0 * t.bel_steps as f64 / t.steps.max(1) as f64
        );
    }
    Ok(())
}
