//! `bnbrl render`: an episode drawn as an SVG, still or animated.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::eval::{self};

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// An episode CSV written by `eval --record DIR` (DIR/episode_0000.csv, …).
    pub episode: PathBuf,
    /// Output SVG (default: the episode file with .svg).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Steps at which to draw the agents and the FoV wedge, e.g. `--at 0,20,40` (default: four
    /// evenly spaced instants).
    #[arg(long, value_name = "STEPS", value_delimiter = ',')]
    pub at: Vec<u32>,
    /// FoV of the wedge in degrees (default: the run's config.toml beside the episode).
    #[arg(long, value_name = "DEG")]
    pub fov: Option<f64>,
    /// Write a self-contained animated SVG instead (plays in any browser, no script): every
    /// step of the episode in real time, looping, with detections, beliefs, the FoV wedge
    /// (dark during a blink), shielded steps and the time.
    #[arg(long, conflicts_with = "at")]
    pub animate: bool,
    /// With --animate: write the still picture the animation shows during this step.
    #[arg(long, value_name = "STEP", requires = "animate")]
    pub frame: Option<usize>,
}

pub(super) fn run_render(args: &RenderArgs) -> Result<()> {
    if let Some(fov) = args.fov {
        anyhow::ensure!(
            (0.0..=360.0).contains(&fov),
            "--fov {fov} is out of range; allowed: 0 ≤ value ≤ 360"
        );
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.episode.with_extension("svg"));
    if args.animate {
        eval::animate::animate_file(&args.episode, &out, args.fov, args.frame)?;
    } else {
        eval::render::render_file(&args.episode, &out, args.at.clone(), args.fov)?;
    }
    say!("wrote {}", out.display());
    Ok(())
}
