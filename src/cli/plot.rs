//! `bnbrl plot`: SVG figures from the sweep tables and training logs.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::config::Config;
use crate::eval::{self};

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// FoV sweep CSV (scripts/fov_sweep.sh writes results/fov_sweep.csv); repeat to draw the
    /// rows of several sweeps in one figure (e.g. two models' own sweeps).
    #[arg(long, value_name = "CSV")]
    pub sweep: Vec<PathBuf>,
    /// Blink CSV with Δ columns (scripts/fov_sweep.sh --blink writes results/blink.csv);
    /// repeatable like --sweep.
    #[arg(long, value_name = "CSV")]
    pub blink: Vec<PathBuf>,
    /// Robustness CSV (scripts/robustness.sh writes results/robustness.csv): SR per stress
    /// scenario and policy, drawn to robustness.svg; repeatable like --sweep.
    #[arg(long, value_name = "CSV")]
    pub robustness: Vec<PathBuf>,
    /// A training folder written by `bnbrl train`: redraws its learning_curve.svg from its
    /// progress.csv, validation.csv and config.toml (curriculum stages marked).
    #[arg(long, value_name = "DIR")]
    pub run: Option<PathBuf>,
    /// Folder for fov_sweep.svg, blink.svg and robustness.svg.
    #[arg(long, value_name = "DIR", default_value = "results/figures")]
    pub out: PathBuf,
}

pub(super) fn run_plot(args: &PlotArgs) -> Result<()> {
    anyhow::ensure!(
        !args.sweep.is_empty()
            || !args.blink.is_empty()
            || !args.robustness.is_empty()
            || args.run.is_some(),
        "nothing to plot: give --sweep CSV, --blink CSV, --robustness CSV and/or --run DIR"
    );
    if let Some(dir) = &args.run {
        let config = Config::load(&dir.join("config.toml")).with_context(|| {
            format!(
                "--run {}: expected a folder written by `bnbrl train` (config.toml, progress.csv)",
                dir.display()
            )
        })?;
        crate::rl::curve::write_run_curve(dir, &config)?;
        say!("wrote {}", dir.join("learning_curve.svg").display());
        if args.sweep.is_empty() && args.blink.is_empty() && args.robustness.is_empty() {
            return Ok(());
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    if !args.sweep.is_empty() {
        let out = args.out.join("fov_sweep.svg");
        eval::plot::plot_sweep(&eval::plot::read_row_files(&args.sweep)?, &out)?;
        say!("wrote {}", out.display());
    }
    if !args.robustness.is_empty() {
        let out = args.out.join("robustness.svg");
        eval::plot_robustness::plot_robustness(
            &eval::plot::read_row_files(&args.robustness)?,
            &out,
        )?;
        say!("wrote {}", out.display());
    }
    if !args.blink.is_empty() {
        let out = args.out.join("blink.svg");
        eval::plot::plot_blink(&eval::plot::read_row_files(&args.blink)?, &out)?;
        say!("wrote {}", out.display());
    }
    Ok(())
}
