//! Predictor training data collected from episodes: the ORCA robot drives (whatever policy
//! the config names), the sensor masks the crowd, and every window keeps the humans' true
//! future positions.

use indicatif::ProgressBar;
use rayon::prelude::*;

use crate::config::{Config, Scenario};
use crate::policy::orca::OrcaRobot;
use crate::policy::{Policy, PolicyInput};
use crate::predict::data::{WindowFile, WindowSet};
use crate::predict::history::History;
use crate::predict::{HORIZON, OBS_LEN, ObservationWindows};
use crate::sensor::{Lidar, Scan};
use crate::sim::World;
use crate::sim::seeds::{SeedPurpose, episode_seed};

/// Runs one episode with the ORCA robot and returns its windows (every `stride` steps from the
/// first full history on; windows with nobody to predict are skipped).
pub fn episode_windows(config: &Config, seed: u64, stride: usize) -> WindowSet {
    let n = config.sim.human_count;
    let mut world = World::new(&config.sim);
    let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
    // Windows always come from the ORCA robot, whatever policy the config names.
    let mut robot = OrcaRobot::new(&config.policy.orca, config.sim.dt);
    let mut history = History::new(n);
    let mut scan = Scan::default();
    world.reset(seed);
    robot.reset();
    // True positions and generations at every step, the look-ahead after the end included.
    let mut truth: Vec<Vec<(f32, f32, u32)>> = Vec::new();
    let mut taken: Vec<(usize, ObservationWindows)> = Vec::new();
    let record_truth = |w: &World| {
        w.humans
            .iter()
            .map(|h| (h.position.x as f32, h.position.y as f32, h.generation))
            .collect()
    };
    loop {
        lidar.scan(&world, &mut scan);
        history.push(&scan);
        truth.push(record_truth(&world));
        let t = truth.len() - 1;
        if t + 1 >= OBS_LEN && (t + 1 - OBS_LEN).is_multiple_of(stride) {
            let mut obs = ObservationWindows::new(1, n);
            history.write_scene(&mut obs, 0);
            if (0..n).any(|a| obs.is_predictable(a)) {
                taken.push((t, obs));
            }
        }
        if world.outcome().is_some() {
            break;
        }
        let action = robot.act(&PolicyInput::new(&world, &scan));
        world.step(action);
    }
    for _ in 0..HORIZON {
        world.step_crowd_only();
        truth.push(record_truth(&world));
    }
    let mut set = WindowSet::empty(n);
    for (t, obs) in taken {
        set.windows += 1;
        set.positions.extend_from_slice(&obs.positions);
        set.visible.extend_from_slice(&obs.visible);
        for (h, &(_, _, generation)) in truth[t].iter().enumerate() {
            for k in 1..=HORIZON {
                let (x, y, g) = truth[t + k][h];
                set.future.extend_from_slice(&[x, y]);
                set.future_valid.push(g == generation);
            }
        }
    }
    set
}

/// `calls` consecutive batches of `scenes` scenes as RL sees them: scene s steps one step per
/// call through the ORCA-robot episode of seed `first_seed + s` (its stride-1 windows), and
/// wraps to its first window when the episode's windows run out.
pub fn consecutive_batches(
    config: &Config,
    first_seed: u64,
    scenes: usize,
    calls: usize,
) -> Vec<ObservationWindows> {
    let sets: Vec<WindowSet> = (0..scenes)
        .map(|s| episode_windows(config, first_seed + s as u64, 1))
        .collect();
    (0..calls)
        .map(|call| {
            let mut obs = ObservationWindows::new(scenes, config.sim.human_count);
            for (s, set) in sets.iter().enumerate() {
                let (one, _, _) = set.batch(&[call % set.windows]);
                let (p, v) = (one.positions.len(), one.visible.len());
                obs.positions[s * p..(s + 1) * p].copy_from_slice(&one.positions);
                obs.visible[s * v..(s + 1) * v].copy_from_slice(&one.visible);
            }
            obs
        })
        .collect()
}

fn collect_split(
    config: &Config,
    purpose_offset: u64,
    episodes: usize,
    bar: &ProgressBar,
) -> WindowSet {
    let d = &config.predictor.data;
    let sets: Vec<WindowSet> = (0..episodes)
        .into_par_iter()
        .map(|i| {
            let seed = episode_seed(
                SeedPurpose::PredictorData,
                d.seed,
                purpose_offset + i as u64,
            );
            let set = episode_windows(config, seed, d.stride);
            bar.inc(1);
            set
        })
        .collect();
    let mut all = WindowSet::empty(config.sim.human_count);
    for s in sets {
        all.append(s);
    }
    all
}

/// Collects the train and validation windows in parallel. Validation episodes use seeds after
/// the training ones in the predictor-data stream, so the splits never share an episode.
pub fn collect(config: &Config, progress: bool) -> WindowFile {
    let d = &config.predictor.data;
    let bar = crate::progress::bar(
        progress,
        (d.train_episodes + d.val_episodes) as u64,
        "collecting windows [{bar:30}] {pos}/{len} episodes  {elapsed}<{eta}",
    );
    let train = collect_split(config, 0, d.train_episodes, &bar);
    let val = collect_split(config, d.train_episodes as u64, d.val_episodes, &bar);
    bar.finish_and_clear();
    WindowFile::new(config.sensor.fov_deg, d.seed, train, val)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_hold_true_futures_of_the_same_person() {
        let config = Config::default();
        let set = episode_windows(&config, 12, 1);
        assert!(set.windows > 0);
        let n = config.sim.human_count;
        assert_eq!(set.positions.len(), set.windows * n * OBS_LEN * 2);
        assert_eq!(set.future_valid.len(), set.windows * n * HORIZON);
        let (obs, future, valid) = set.batch(&[0]);
        // A predictable human's first future step is one step (≤ 1.5 m/s · 0.25 s) away.
        for a in (0..n).filter(|&a| obs.is_predictable(a)) {
            if valid[a * HORIZON] {
                let last = obs.position(a, OBS_LEN - 1);
                let step = ((future[a * HORIZON * 2] - last[0]).powi(2)
                    + (future[a * HORIZON * 2 + 1] - last[1]).powi(2))
                .sqrt();
                assert!(step <= 1.5 * 0.25 + 1e-4, "a future step of {step} m");
            }
        }
    }

    #[test]
    fn window_file_round_trips_and_rejects_other_files() {
        let mut config = Config::default();
        config.predictor.data.train_episodes = 2;
        config.predictor.data.val_episodes = 1;
        let file = collect(&config, false);
        assert!(file.train.windows > 0 && file.val.windows > 0);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.bin");
        file.save(&path).unwrap();
        assert_eq!(WindowFile::load(&path).unwrap(), file);
        std::fs::write(&path, b"not windows").unwrap();
        assert!(WindowFile::load(&path).is_err());
    }
}
