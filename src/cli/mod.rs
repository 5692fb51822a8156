//! Command-line interface: argument parsing and dispatch to one file per subcommand; the
//! helpers several subcommands share (config checks naming flags, run folders) live here.

use std::path::Path;

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::config::Config;

/// `println!` that returns an error instead of panicking when stdout is closed
/// (`bnbrl eval | head`); the subcommands report through it.
macro_rules! say {
    ($($arg:tt)*) => {
        writeln!(std::io::stdout().lock(), $($arg)*)?
    };
}

mod average;
mod compare;
mod eval;
mod plot;
mod predictor;
mod render;
mod train;

use average::{AverageArgs, run_average};
use compare::{CompareArgs, run_compare};
use eval::run_eval;
pub use eval::{EvalArgs, resolve_eval_config, shipped_model_dir};
use plot::{PlotArgs, run_plot};
use predictor::{PredictorCommand, run_predictor};
use render::{RenderArgs, run_render};
use train::run_train;
pub use train::{TrainArgs, resolve_train_config};

#[derive(Debug, Parser)]
#[command(
    name = "bnbrl",
    version,
    about = "Belief-aided robot navigation among humans in LiDAR blind spots: crowd simulator, \
             baselines, training and evaluation",
    long_about = None
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a learned policy (dsrnn, gst_hh_attn, bndnn, bnbrl, bnbrl_plus) with recurrent PPO.
    Train(TrainArgs),
    /// Evaluate a policy on the fixed test episodes and print (and optionally save) its metrics.
    Eval(EvalArgs),
    /// Draw one recorded episode (from `eval --record DIR`) as an SVG.
    Render(RenderArgs),
    /// Draw the FoV sweep (SR, NT, PL, ITR against FoV) and the blink comparison as SVGs.
    Plot(PlotArgs),
    /// Compare two evaluations of the same test episodes episode by episode: the SR difference
    /// with its paired 95 % interval and McNemar's exact test.
    Compare(CompareArgs),
    /// Average the parameters of several trained networks of one architecture (e.g.
    /// neighbouring checkpoints of one run) into a new training folder to evaluate.
    Average(AverageArgs),
    /// Trajectory predictor: collect windows, train GST, evaluate against constant velocity.
    Predictor {
        #[command(subcommand)]
        action: PredictorCommand,
    },
}

pub fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Train(args) => run_train(&args),
        Command::Eval(args) => run_eval(&args),
        Command::Render(args) => run_render(&args),
        Command::Plot(args) => run_plot(&args),
        Command::Compare(args) => run_compare(&args),
        Command::Average(args) => run_average(&args),
        Command::Predictor { action } => run_predictor(&action),
    }
}

/// Validates a config whose values came from `origin` (a file or the defaults), from
/// command-line `flags` (`(key, flag)` pairs) and from `--set` overrides: a violation names the
/// flag that set the offending key (a dedicated flag before a --set of the same key), the
/// origin otherwise.
fn validate_with_flags(
    config: &Config,
    origin: &str,
    flags: &[(&str, &str)],
    set: &[crate::config::KeyOverride],
) -> Result<()> {
    config.validate().map_err(|v| {
        // The dedicated flags first: they win over a --set of the same key.
        let origin = flags
            .iter()
            .find(|(key, _)| *key == v.key)
            .map(|(_, flag)| flag.to_string())
            .or_else(|| set.iter().find(|o| o.key == v.key).map(|o| o.flag()))
            .map_or(origin.to_string(), |flag| {
                format!("command-line flag {flag}")
            });
        v.with_origin(origin)
    })?;
    Ok(())
}

/// The resolved config a training run saved in `dir`.
fn checkpoint_config(dir: &Path) -> Result<Config> {
    let path = dir.join("config.toml");
    anyhow::ensure!(
        path.exists(),
        "{} is not a training folder: expected {} and model.bpk written by `bnbrl train`",
        dir.display(),
        path.display()
    );
    let config = Config::load(&path)?;
    anyhow::ensure!(
        config.policy.kind.is_learned(),
        "{} was not written by `bnbrl train` (policy.kind = {})",
        path.display(),
        config.policy.kind.name()
    );
    Ok(config)
}

fn save_config(config: &Config, path: &Path) -> Result<()> {
    crate::files::write_atomic(path, config.to_toml())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_subcommand_has_help() {
        use clap::CommandFactory;
        let mut cmd = Cli::command();
        cmd.build();
        for sub in cmd.get_subcommands() {
            assert!(sub.get_about().is_some(), "{} has no help", sub.get_name());
            for arg in sub.get_arguments().filter(|a| a.get_id() != "help") {
                assert!(
                    arg.get_help().is_some(),
                    "{} --{} has no help",
                    sub.get_name(),
                    arg.get_id()
                );
            }
        }
    }
}
