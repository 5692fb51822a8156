//! `bnbrl train`: resolving a training config from the file and the flags, and running it.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::validate_with_flags;
use crate::config::{Config, Scenario};
use crate::eval::{self, metrics};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// TOML configuration (see configs/quick.toml, configs/bnbrl_plus.toml, configs/default.toml).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Output folder (overrides train.out_dir).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Training seed: weights, action noise, training episodes (overrides train.seed; a
    /// `--resume` must give the seed the run was trained with).
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Environment steps of the whole run (overrides train.total_steps; on a recipe, moves the
    /// end of its last stage).
    #[arg(long, value_name = "N")]
    pub steps: Option<usize>,
    /// Continue the run in the output folder from its checkpoint, exactly (in whichever
    /// stage of a recipe the checkpoint is).
    #[arg(long)]
    pub resume: bool,
    /// Stop (with a checkpoint) after this many updates in this invocation.
    #[arg(long, value_name = "N")]
    pub max_updates: Option<usize>,
    /// Sensor field of view in degrees, 0 to 360 (overrides sensor.fov_deg; e.g. one model
    /// per FoV of the sweep). With train.env_fovs_deg set, the training environments keep
    /// that list's FoVs and this sets validation's. Refused on a recipe, whose stages set
    /// their own FoV.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub fov: Option<f64>,
    /// Train in the full crowd from the first step, ignoring `train.curriculum` (e.g. to
    /// measure throughput at sim.human_count humans).
    #[arg(long)]
    pub no_curriculum: bool,
    /// Override one key of the config file, e.g. `--set train.blink_envs=0 --set
    /// train.env_fovs_deg=[]` (repeatable; VALUE is TOML, or a string when it is not). The
    /// flags above win over a --set of the same key; the resolved config saved with the run
    /// records the result.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<crate::config::KeyOverride>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Loads the training config with its `--set` overrides, applies the other flags and
/// validates the result once; a violation names the flag that set the value.
pub fn resolve_train_config(args: &TrainArgs) -> Result<Config> {
    let mut config = Config::load_with_overrides(&args.config, &args.set)?;
    let mut flags: Vec<(&str, &str)> = Vec::new();
    if let Some(out) = &args.out {
        config.train.out_dir = out.clone();
    }
    if let Some(seed) = args.seed {
        config.train.seed = seed;
    }
    if let Some(steps) = args.steps {
        config.set_total_steps(steps);
        flags.push(("train.total_steps", "--steps"));
    }
    if let Some(fov) = args.fov {
        anyhow::ensure!(
            config.train.stages.is_empty(),
            "--fov {fov}: {} is a recipe of {} stages, each with its own FoV \
             (train.stages[i].fov_deg); change the FoV of a stage in the file, or run one stage \
             with `--set train.stages=[] --fov {fov}`",
            args.config.display(),
            config.train.stages.len()
        );
        config.sensor.fov_deg = fov;
        flags.push(("sensor.fov_deg", "--fov"));
    }
    if args.no_curriculum {
        config.train.curriculum.clear();
    }
    validate_with_flags(
        &config,
        &args.config.display().to_string(),
        &flags,
        &args.set,
    )?;
    Ok(config)
}

pub(super) fn run_train(args: &TrainArgs) -> Result<()> {
    let config = resolve_train_config(args)?;
    let base = config.train.seed;
    let mut validate = |stage: &Config, model: &crate::policy::net::ActorCritic| {
        let results = eval::learned::evaluate_network(
            stage,
            Scenario::Standard,
            std::slice::from_ref(model),
            (stage.train.eval_episodes, &|i| {
                eval::validation_episode_seed(base, i)
            }),
            false,
            None,
        )?;
        let s = metrics::summarize(&results);
        Ok(crate::rl::train::Validation {
            success_rate: s.sr_pct / 100.0,
            collision_rate: s.cr_pct / 100.0,
            timeout_rate: s.tr_pct / 100.0,
            nav_time_s: s.nt_s,
        })
    };
    let started = std::time::Instant::now();
    let outcome = crate::rl::train::train(
        &config,
        crate::rl::train::TrainOptions {
            progress: !args.quiet,
            resume: args.resume,
            max_updates: args.max_updates,
            validate: Some(&mut validate),
        },
    )?;
    if outcome.interrupted && outcome.stage.count > 1 {
        say!(
            "interrupted in stage {}: checkpoint written; continue with --resume",
            outcome.stage.describe()
        );
    } else if outcome.interrupted {
        say!("interrupted: checkpoint written; continue with --resume");
    } else if outcome.steps_this_run == 0 {
        say!(
            "nothing to train: {} is already at train.total_steps ({} steps); to train further, resume with --steps N above that",
            outcome.out_dir.display(),
            outcome.global_step
        );
    }
    say!(
        "{} ({} parameters): {} updates, {} environment steps ({:.0} steps/s in this run), {:.1} s ({:.1} s over all runs); training SR over the last 100 episodes {}",
        config.policy.kind.name(),
        outcome.parameters,
        outcome.updates,
        outcome.global_step,
        outcome.steps_per_s,
        started.elapsed().as_secs_f64(),
        outcome.total_training_s,
        outcome
            .last_success_rate
            .map_or("-".into(), |sr| format!("{:.1} %", 100.0 * sr))
    );
    if let Some(w) = outcome.shield.filter(|w| w.commands > 0) {
        say!(
            "shield in the loop: it changed {:.1} % of this run's {} training commands, by {:.2} m/s on average (PPO learns from the policy's own actions)",
            100.0 * f64::from(w.tally.changed_steps) / w.commands as f64,
            w.commands,
            w.tally.change_sum / f64::from(w.tally.changed_steps.max(1))
        );
    }
    let p = &outcome.profile;
    let pct = |x: f64| 100.0 * x / p.total_s.max(1e-9);
    if config.train.overlap_rollout {
        // Rollouts ran on a second thread during the updates: the shares overlap.
        say!(
            "time (rollouts collected during the updates, so the shares overlap): simulator {:.1} %, predictor {:.1} %, acting {:.1} %, PPO updates with the rollout beside them {:.1} %",
            pct(p.simulator_s),
            pct(p.predictor_s),
            pct(p.acting_s),
            pct(p.update_s),
        );
    } else {
        say!(
            "time: simulator {:.1} %, predictor {:.1} %, acting {:.1} %, PPO updates {:.1} %, other {:.1} %",
            pct(p.simulator_s),
            pct(p.predictor_s),
            pct(p.acting_s),
            pct(p.update_s),
            pct(p.total_s - p.simulator_s - p.predictor_s - p.acting_s - p.update_s)
        );
    }
    say!(
        "wrote {} (evaluate with `bnbrl eval --checkpoint {}`)",
        outcome.out_dir.join("model.bpk").display(),
        outcome.out_dir.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn parse_train(args: &[&str]) -> TrainArgs {
        let cli = Cli::try_parse_from(
            ["bnbrl", "train", "--config"]
                .into_iter()
                .chain(args.iter().copied()),
        )
        .unwrap();
        match cli.command {
            Command::Train(a) => a,
            _ => panic!("expected train"),
        }
    }

    #[test]
    fn train_set_flags_override_the_file_and_range_errors_name_them() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.toml");
        std::fs::write(&path, "[train]\nblink_envs = 10\nlr = 3e-4\n").unwrap();
        let file = path.to_str().unwrap();
        let c = resolve_train_config(&parse_train(&[
            file,
            "--set",
            "train.blink_envs=0",
            "--set",
            "sensor.fov_deg=150",
            "--fov",
            "120",
        ]))
        .unwrap();
        // --fov wins over a --set of the same key.
        assert_eq!((c.train.blink_envs, c.sensor.fov_deg), (0, 120.0));
        assert_eq!(c.train.lr, 3e-4);
        let err = resolve_train_config(&parse_train(&[file, "--set", "train.lr=-1"]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("command-line flag --set train.lr=-1") && err.contains("train.lr"),
            "{err}"
        );
        // A key the file sets out of range is still the file's fault.
        std::fs::write(&path, "[train]\nlr = -1.0\n").unwrap();
        let err = resolve_train_config(&parse_train(&[file, "--set", "train.blink_envs=0"]))
            .unwrap_err()
            .to_string();
        assert!(err.starts_with(file), "{err}");
        assert!(
            Cli::try_parse_from(["bnbrl", "train", "--config", file, "--set", "train.lr"]).is_err()
        );
    }
}
