//! `bnbrl average`: one model whose weights are the mean of several checkpoints' weights.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::eval::ensure_one_architecture;
use super::{checkpoint_config, save_config};
use crate::config::Config;

#[derive(Debug, Args)]
pub struct AverageArgs {
    /// Training folders (config.toml + model.bpk, as `bnbrl train` writes them, or their
    /// `best/`) to average; at least two, all of one policy, widths and crowd size.
    #[arg(long = "checkpoint", value_name = "DIR", required = true)]
    pub checkpoints: Vec<PathBuf>,
    /// Folder to write: model.bpk, config.toml (the first checkpoint's) and averaged_from.toml
    /// (the sources). It must not hold a model.bpk already.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// The source list written beside an averaged network.
#[derive(serde::Serialize)]
struct AveragedFrom {
    /// The training folders averaged, in the order given.
    checkpoints: Vec<String>,
    /// Parameters per network.
    parameters: usize,
}

pub(super) fn run_average(args: &AverageArgs) -> Result<()> {
    anyhow::ensure!(
        args.checkpoints.len() >= 2,
        "averaging needs at least two --checkpoint folders (got {})",
        args.checkpoints.len()
    );
    let model_path = args.out.join("model.bpk");
    anyhow::ensure!(
        !model_path.exists(),
        "{} exists already; averaging writes a new folder and never overwrites a network",
        model_path.display()
    );
    let device = burn::prelude::Device::flex();
    let configs = args
        .checkpoints
        .iter()
        .map(|dir| checkpoint_config(dir))
        .collect::<Result<Vec<Config>>>()?;
    let first = &configs[0];
    let mut networks = Vec::with_capacity(configs.len());
    for (dir, config) in args.checkpoints.iter().zip(&configs) {
        // Parameters are matched by position, so the architectures must agree exactly.
        ensure_one_architecture(
            (&args.checkpoints[0], first),
            (dir, config),
            "only networks of one architecture average",
        )?;
        networks.push(crate::policy::net::ActorCritic::load(
            config,
            &dir.join("model.bpk"),
            &device,
        )?);
    }
    let parameters = crate::policy::net::parameter_count(&networks[0]);
    let averaged =
        crate::policy::average::average_parameters(networks).map_err(anyhow::Error::msg)?;
    crate::files::save_module(&averaged, &model_path)?;
    save_config(first, &args.out.join("config.toml"))?;
    let sources = AveragedFrom {
        checkpoints: args
            .checkpoints
            .iter()
            .map(|d| d.display().to_string())
            .collect(),
        parameters,
    };
    crate::files::write_atomic(
        &args.out.join("averaged_from.toml"),
        toml::to_string(&sources)?,
    )?;
    say!(
        "averaged {} `{}` networks ({parameters} parameters each) into {} (evaluate with `bnbrl eval --checkpoint {}`)",
        args.checkpoints.len(),
        first.policy.kind.name(),
        model_path.display(),
        args.out.display()
    );
    Ok(())
}
