//! `bnbrl predictor`: collecting trajectory data, training the GST predictor and scoring it.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use crate::config::Config;

#[derive(Debug, Subcommand)]
pub enum PredictorCommand {
    /// Run the ORCA robot with the FoV mask and write train/validation windows (predictor.data.path).
    Collect(PredictorArgs),
    /// Train GST on the collected windows; writes weights, log and config to predictor.train.out_dir.
    Train(PredictorTrainArgs),
    /// ADE/FDE/NLL on the validation windows for constant velocity and each GST model.
    Eval(PredictorEvalArgs),
}

#[derive(Debug, Args)]
pub struct PredictorArgs {
    /// TOML configuration (see configs/gst.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct PredictorTrainArgs {
    #[command(flatten)]
    pub common: PredictorArgs,
    /// Continue from the checkpoint in predictor.train.out_dir.
    #[arg(long)]
    pub resume: bool,
    /// Stop (with a checkpoint) after this many updates.
    #[arg(long, value_name = "N")]
    pub max_updates: Option<usize>,
}

#[derive(Debug, Args)]
pub struct PredictorEvalArgs {
    #[command(flatten)]
    pub common: PredictorArgs,
    /// Model folders to evaluate (each with model.bpk and config.toml from `predictor train`);
    /// default: the folder of predictor.weights.
    #[arg(long, value_name = "DIR", value_delimiter = ',')]
    pub models: Vec<PathBuf>,
    /// Write one CSV row per predictor here.
    #[arg(long, value_name = "PATH")]
    pub csv: Option<PathBuf>,
}

fn load_config(path: Option<&Path>) -> Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    })
}

#[derive(serde::Serialize)]
struct PredictorRow<'a> {
    predictor: &'a str,
    edge_heads: usize,
    ade_m: f64,
    fde_m: f64,
    nll: f64,
    humans: usize,
}

pub(super) fn run_predictor(action: &PredictorCommand) -> Result<()> {
    use crate::predict::{data, gst, train};
    match action {
        PredictorCommand::Collect(args) => {
            let config = load_config(args.config.as_deref())?;
            let started = std::time::Instant::now();
            let file = crate::eval::windows::collect(&config, !args.quiet);
            let path = &config.predictor.data.path;
            file.save(path)?;
            say!(
                "wrote {}: {} train and {} validation windows ({} and {} episodes, FoV {}°) in {:.1} s",
                path.display(),
                file.train.windows,
                file.val.windows,
                config.predictor.data.train_episodes,
                config.predictor.data.val_episodes,
                file.fov_deg,
                started.elapsed().as_secs_f64()
            );
        }
        PredictorCommand::Train(args) => {
            let config = load_config(args.common.config.as_deref())?;
            let file = data::WindowFile::load(&config.predictor.data.path)?;
            let opts = train::TrainOptions {
                progress: !args.common.quiet,
                resume: args.resume,
                max_updates: args.max_updates,
            };
            let started = std::time::Instant::now();
            let outcome = train::train(&config, &file.train, &file.val, &opts)?;
            if outcome.interrupted {
                say!("interrupted: checkpoint written; continue with --resume");
            }
            if let Some(m) = outcome.last_val {
                say!(
                    "validation: ADE {:.3} m, FDE {:.3} m, NLL {:.3} over {} humans",
                    m.ade_m,
                    m.fde_m,
                    m.nll,
                    m.humans
                );
            }
            say!(
                "wrote {} in {:.1} s",
                outcome.model_path.display(),
                started.elapsed().as_secs_f64()
            );
        }
        PredictorCommand::Eval(args) => {
            let config = load_config(args.common.config.as_deref())?;
            let file = data::WindowFile::load(&config.predictor.data.path)?;
            let mut rows = Vec::new();
            let mut cv =
                crate::predict::const_vel::ConstantVelocity::new(config.predictor.const_vel_sigma);
            let m = train::evaluate(&mut cv, &file.val, 256)?;
            rows.push(("const_vel".to_string(), 0, m));
            let dirs = if args.models.is_empty() {
                vec![
                    config
                        .predictor
                        .weights
                        .parent()
                        .unwrap_or(Path::new("."))
                        .to_path_buf(),
                ]
            } else {
                args.models.clone()
            };
            for dir in dirs {
                let model_config = Config::load(&dir.join("config.toml")).with_context(|| {
                    format!(
                        "{} has no usable config.toml from `predictor train`",
                        dir.display()
                    )
                })?;
                let mut pc = model_config.predictor.clone();
                pc.weights = dir.join("model.bpk");
                let mut p = gst::GstPredictor::load(&pc)?;
                let m = train::evaluate(&mut p, &file.val, 256)?;
                rows.push((format!("gst ({})", dir.display()), pc.gst.edge_heads, m));
            }
            say!(
                "{:<28} {:>10} {:>8} {:>8} {:>8} {:>8}",
                "predictor",
                "edge heads",
                "ADE m",
                "FDE m",
                "NLL",
                "humans"
            );
            for (name, e, m) in &rows {
                say!(
                    "{:<28} {:>10} {:>8.3} {:>8.3} {:>8.3} {:>8}",
                    name,
                    e,
                    m.ade_m,
                    m.fde_m,
                    m.nll,
                    m.humans
                );
            }
            say!(
                "(validation windows of {}, horizon {} steps)",
                config.predictor.data.path.display(),
                crate::predict::HORIZON
            );
            if let Some(path) = &args.csv {
                crate::files::ensure_parent_dir(path)?;
                let mut w = csv::Writer::from_path(path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                for (name, e, m) in &rows {
                    w.serialize(PredictorRow {
                        predictor: name,
                        edge_heads: *e,
                        ade_m: m.ade_m,
                        fde_m: m.fde_m,
                        nll: m.nll,
                        humans: m.humans,
                    })?;
                }
                w.flush()?;
                say!("wrote {}", path.display());
            }
        }
    }
    Ok(())
}
