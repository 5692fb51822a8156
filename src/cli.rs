//! Command-line interface: argument parsing and the subcommands' top-level flow.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};

use crate::config::{Config, PolicyKind, Scenario};
use crate::eval::{self, EvalOptions, metrics};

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

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// TOML configuration; keys it omits take their defaults (see configs/default.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A folder written by `bnbrl train` (config.toml + model.bpk): evaluates that network.
    /// Repeated, the networks (of one architecture) act as one policy, an ensemble: their
    /// mean actions averaged, each with its own recurrent state; the row reads `KIND[ens:N]`.
    #[arg(long = "checkpoint", value_name = "DIR")]
    pub checkpoints: Vec<PathBuf>,
    /// Policy to evaluate (overrides policy.kind). A learned kind without --checkpoint
    /// evaluates its shipped model in models/KIND; with no policy, config or checkpoint at
    /// all, the shipped bnbrl_plus is evaluated.
    #[arg(long, value_enum)]
    pub policy: Option<PolicyKind>,
    /// `standard`, or `blink` (intermittent sensor loss; also runs standard for the Δ columns).
    #[arg(long, value_enum)]
    pub scenario: Option<Scenario>,
    /// Sensor field of view in degrees, 0 to 360 (overrides sensor.fov_deg).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub fov: Option<f64>,
    /// Number of test episodes (default 500); episode i is the same scenario for every policy.
    #[arg(long, value_name = "N")]
    pub episodes: Option<usize>,
    /// Base seed of the test episodes (default 0; test seeds never overlap training seeds).
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Pool several sets of test episodes: `--seeds 0-4` runs --episodes episodes of each of
    /// test seeds 0 to 4 (2,500 with the default 500) and reports one SR and interval over all
    /// of them, with each seed's SR beside it (sets eval.seed and eval.seed_count).
    #[arg(long, value_name = "FIRST-LAST", value_parser = parse_seed_range, conflicts_with = "seed")]
    pub seeds: Option<(u64, usize)>,
    /// Write one CSV row per (policy, scenario, FoV) here; the resolved config goes beside it.
    #[arg(long, value_name = "PATH")]
    pub csv: Option<PathBuf>,
    /// Append to the CSV instead of replacing it (its header must match).
    #[arg(long, requires = "csv")]
    pub append: bool,
    /// Write each episode's outcome (seed, success/collision/timeout, time, path, ITR) into
    /// DIR/<policy>_<scenario>_fov<F>.csv, for `bnbrl compare`.
    #[arg(long, value_name = "DIR")]
    pub outcomes: Option<PathBuf>,
    /// Write every episode's trajectory (robot, humans, detections) as CSV into this folder.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Worker threads (default: every core).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Weights of a Bayesian policy (bnbrl, bnbrl_plus): `mean`, `sample` or `mc:N` (N weight
    /// samples averaged; overrides policy.bayes.eval_weights).
    #[arg(long, value_name = "MODE", value_parser = parse_eval_weights)]
    pub weights: Option<crate::config::EvalWeights>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `FIRST-LAST` (inclusive) or one seed → (first seed, number of seeds).
fn parse_seed_range(s: &str) -> Result<(u64, usize), String> {
    let seed = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|_| format!("`{s}` is not a seed range: expected FIRST-LAST, e.g. 0-4"))
    };
    let (first, last) = match s.split_once('-') {
        Some((a, b)) => (seed(a)?, seed(b)?),
        None => (seed(s)?, seed(s)?),
    };
    if last < first {
        return Err(format!(
            "`{s}`: the last seed is below the first; expected FIRST-LAST with FIRST ≤ LAST, e.g. 0-4"
        ));
    }
    usize::try_from(last - first)
        .ok()
        .and_then(|n| n.checked_add(1))
        .map(|count| (first, count))
        .ok_or_else(|| format!("`{s}`: too many seeds"))
}

fn parse_eval_weights(s: &str) -> Result<crate::config::EvalWeights, String> {
    crate::config::EvalWeights::try_from(s.to_string())
}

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
    /// A training folder written by `bnbrl train`: redraws its learning_curve.svg from its
    /// progress.csv, validation.csv and config.toml (curriculum stages marked).
    #[arg(long, value_name = "DIR")]
    pub run: Option<PathBuf>,
    /// Folder for fov_sweep.svg and blink.svg.
    #[arg(long, value_name = "DIR", default_value = "results/figures")]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Outcome file of evaluation A (`eval --outcomes DIR` writes them; `eval --record DIR`'s
    /// episodes.csv works too).
    pub a: PathBuf,
    /// Outcome file of evaluation B, of the same test episodes (same --episodes and --seed or
    /// --seeds).
    pub b: PathBuf,
    /// Append one row (files, counts, SRs, difference and interval, p-value) to this CSV.
    #[arg(long, value_name = "PATH")]
    pub csv: Option<PathBuf>,
}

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
}

/// `println!` that reports a closed stdout (e.g. piped into `head`) as an error instead of
/// panicking.
macro_rules! say {
    ($($arg:tt)*) => {
        writeln!(std::io::stdout().lock(), $($arg)*)?
    };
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

/// Where the shipped trained model of `kind` lives: `models/KIND` under `$BNBRL_HOME` (or the
/// source folder the binary was built from), whatever the working directory.
pub fn shipped_model_dir(kind: PolicyKind) -> PathBuf {
    crate::files::home().join("models").join(kind.name())
}

/// The network folders an evaluation uses: the `--checkpoint`s, else the config file's
/// `eval.networks`, else the shipped model of the learned policy asked for (`--policy`, the
/// config's `policy.kind`, or — with no policy, config or checkpoint at all — the seed's
/// method, `bnbrl_plus`); none for ORCA. `file`: the `--config` file's config, when one was
/// given.
fn network_dirs(args: &EvalArgs, file: Option<&Config>) -> Result<Vec<PathBuf>> {
    if !args.checkpoints.is_empty() {
        return Ok(args.checkpoints.clone());
    }
    if let Some(c) = file.filter(|c| !c.eval.networks.is_empty()) {
        return Ok(c.eval.networks.clone());
    }
    let kind = args
        .policy
        .or(file.map(|c| c.policy.kind))
        .unwrap_or(PolicyKind::BnbrlPlus);
    if !kind.is_learned() {
        return Ok(Vec::new());
    }
    let dir = shipped_model_dir(kind);
    anyhow::ensure!(
        dir.join("config.toml").exists(),
        "policy `{}` is a trained network and no shipped model is at {} (set BNBRL_HOME to \
         the folder holding models/): evaluate a run of yours with `--checkpoint DIR` (a \
         folder written by `bnbrl train`), or pick `--policy orca`",
        kind.name(),
        dir.display()
    );
    Ok(vec![dir])
}

/// Refuses a network (the run `config` saved in `dir`) whose architecture differs from the
/// first one's (`first` in `first_dir`): networks are combined parameter by parameter
/// (`average`) or fed the same observations (an ensemble), so policy kind, widths and crowd
/// size must agree. `purpose` ends the message ("… only networks of one architecture …").
fn ensure_one_architecture(
    (first_dir, first): (&Path, &Config),
    (dir, config): (&Path, &Config),
    purpose: &str,
) -> Result<()> {
    anyhow::ensure!(
        config.policy.kind == first.policy.kind
            && config.policy.net == first.policy.net
            && config.sim.human_count == first.sim.human_count,
        "{} holds a `{}` network (widths {:?}, {} human slots) but {} a `{}` one (widths {:?}, \
         {} human slots); {purpose}",
        dir.display(),
        config.policy.kind.name(),
        config.policy.net.widths(),
        config.sim.human_count,
        first_dir.display(),
        first.policy.kind.name(),
        first.policy.net.widths(),
        first.sim.human_count
    );
    Ok(())
}

/// Loads the config file (or the defaults), applies the command-line overrides and validates
/// the result once. A violation names the flag when a flag set the value. The folders of the
/// networks to evaluate ([`network_dirs`]) are the result's `eval.networks` (empty for ORCA).
pub fn resolve_eval_config(args: &EvalArgs) -> Result<Config> {
    let (mut config, origin) = match &args.config {
        Some(path) => (Config::load(path)?, path.display().to_string()),
        None => (Config::default(), "built-in defaults".to_string()),
    };
    let networks = network_dirs(args, args.config.is_some().then_some(&config))?;
    if let Some(dir) = networks.first() {
        let run = checkpoint_config(dir)?;
        if args.config.is_none() {
            // The run's own settings (sim, sensor, predictor) are the evaluation's defaults.
            config = run.clone();
            config.eval = crate::config::EvalConfig::default();
        }
        if let Some(kind) = args.policy {
            anyhow::ensure!(
                kind == run.policy.kind,
                "{} holds a `{}` network, but --policy {} was requested",
                dir.display(),
                run.policy.kind.name(),
                kind.name()
            );
        }
        if args.config.is_some() && config.policy.kind.is_learned() {
            anyhow::ensure!(
                config.policy.kind == run.policy.kind && config.policy.net == run.policy.net,
                "{} holds a `{}` network ({:?}) but {origin} configures a `{}` one ({:?})",
                dir.display(),
                run.policy.kind.name(),
                run.policy.net.widths(),
                config.policy.kind.name(),
                config.policy.net.widths()
            );
        }
        for other in &networks[1..] {
            ensure_one_architecture(
                (dir, &run),
                (other, &checkpoint_config(other)?),
                "an ensemble takes networks of one architecture",
            )?;
        }
        config.policy = run.policy;
        config.sim.human_count = run.sim.human_count;
        config.eval.networks = networks;
    }
    if let Some(w) = args.weights {
        config.policy.bayes.eval_weights = w;
    }
    let mut flags: Vec<(&str, &str)> = Vec::new();
    if let Some(kind) = args.policy {
        config.policy.kind = kind;
    }
    if let Some(scenario) = args.scenario {
        config.eval.scenario = scenario;
    }
    if let Some(fov) = args.fov {
        config.sensor.fov_deg = fov;
        flags.push(("sensor.fov_deg", "--fov"));
    }
    if let Some(n) = args.episodes {
        config.eval.episodes = n;
        flags.push(("eval.episodes", "--episodes"));
    }
    if let Some(seed) = args.seed {
        config.eval.seed = seed;
    }
    if let Some((first, count)) = args.seeds {
        config.eval.seed = first;
        config.eval.seed_count = count;
        flags.push(("eval.seed", "--seeds"));
        flags.push(("eval.seed_count", "--seeds"));
    }
    if let Some(threads) = args.threads {
        config.eval.threads = threads;
        flags.push(("eval.threads", "--threads"));
    }
    validate_with_flags(&config, &origin, &flags)?;
    Ok(config)
}

/// Validates a config whose values came from `origin` (a file or the defaults) and from
/// command-line `flags` (`(key, flag)` pairs): a violation names the flag when a flag set the
/// offending key, the origin otherwise.
fn validate_with_flags(config: &Config, origin: &str, flags: &[(&str, &str)]) -> Result<()> {
    config.validate().map_err(|v| {
        let origin = flags
            .iter()
            .find(|(key, _)| *key == v.key)
            .map_or(origin.to_string(), |(_, flag)| {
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
    // After the dedicated flags, so that a range error names them first when both set a key.
    let set_flags: Vec<(String, String)> =
        args.set.iter().map(|o| (o.key.clone(), o.flag())).collect();
    flags.extend(
        set_flags
            .iter()
            .map(|(key, flag)| (key.as_str(), flag.as_str())),
    );
    validate_with_flags(&config, &args.config.display().to_string(), &flags)?;
    Ok(config)
}

fn run_train(args: &TrainArgs) -> Result<()> {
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

/// The policy column of an evaluation's rows: the kind, and in brackets an ensemble's size
/// (`ens:N`) and a Bayesian policy's sampled weights (`sample`, `mc:N`), e.g.
/// `bnbrl_plus[ens:3,mc:4]`.
fn policy_label(config: &Config) -> String {
    let mut tags = Vec::new();
    if config.eval.networks.len() > 1 {
        tags.push(format!("ens:{}", config.eval.networks.len()));
    }
    let weights = config.policy.bayes.eval_weights;
    if config.policy.kind.is_bayesian() && weights != crate::config::EvalWeights::Mean {
        tags.push(String::from(weights));
    }
    if tags.is_empty() {
        config.policy.kind.name().to_string()
    } else {
        format!("{}[{}]", config.policy.kind.name(), tags.join(","))
    }
}

fn run_eval(args: &EvalArgs) -> Result<()> {
    let config = resolve_eval_config(args)?;
    let networks = config
        .eval
        .networks
        .iter()
        .map(|dir| {
            crate::policy::net::ActorCritic::load(
                &config,
                &dir.join("model.bpk"),
                &burn::prelude::Device::flex(),
            )
        })
        .collect::<Result<Vec<_>>>()?;
    let policy = policy_label(&config);
    let policy = policy.as_str();
    let fov = config.sensor.fov_deg;
    let scenario = config.eval.scenario;
    let progress = !args.quiet;
    if let Some(dir) = &args.record {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        save_config(&config, &dir.join("config.toml"))?;
    }
    let started = std::time::Instant::now();
    let run = |s: Scenario, record_dir: Option<&Path>| -> Result<metrics::EvalRow> {
        let results = eval::evaluate(
            &config,
            s,
            &EvalOptions {
                record_dir,
                progress,
                networks: &networks,
            },
        )?;
        if let Some(dir) = &args.outcomes {
            let path = dir.join(row_file_name(policy, s, fov, "csv"));
            eval::write_episode_index(&path, &results)?;
        }
        Ok(metrics::EvalRow::new(
            policy,
            s.name(),
            fov,
            eval::seed_label(&config.eval),
            &metrics::summarize(&results),
        )
        .with_seed_success_rates(&metrics::per_seed_success_pct(
            &results,
            config.eval.episodes,
        )))
    };
    let rows = match scenario {
        Scenario::Standard => vec![run(Scenario::Standard, args.record.as_deref())?],
        Scenario::Blink => {
            let standard = run(Scenario::Standard, None)?;
            let blink =
                run(Scenario::Blink, args.record.as_deref())?.with_deltas_against(&standard);
            vec![standard, blink]
        }
    };
    let elapsed = started.elapsed().as_secs_f64();
    say!("{}", eval::format_table(&rows));
    if config.sim.human_count != 20 {
        say!(
            "note: {} humans per episode; the paper's figures are for 20.",
            config.sim.human_count
        );
    }
    let episodes = if config.eval.seed_count == 1 {
        format!(
            "{} test episode(s) per scenario, seed {}",
            config.eval.episodes, config.eval.seed
        )
    } else {
        for r in &rows {
            say!(
                "SR % per test seed ({}), {} {}°: {}",
                eval::seed_label(&config.eval),
                r.scenario,
                r.fov_deg,
                r.seed_sr_pct.as_deref().unwrap_or("-")
            );
        }
        format!(
            "{} test episodes per scenario pooled ({} from each of seeds {})",
            eval::pooled_episode_count(&config.eval),
            config.eval.episodes,
            eval::seed_label(&config.eval)
        )
    };
    say!(
        "{episodes}, {:.2} s on {} thread(s). Paper SR: docs/design.md §9 (the paper's Fig. 2 / Table I).",
        elapsed,
        if config.eval.threads == 0 {
            rayon::current_num_threads()
        } else {
            config.eval.threads
        }
    );
    if let Some(path) = &args.csv {
        eval::write_rows(path, &rows, args.append)?;
        let config_path = config_path_beside(path, policy, scenario, fov);
        save_config(&config, &config_path)?;
        say!(
            "wrote {} (resolved config: {})",
            path.display(),
            config_path.display()
        );
    }
    if let Some(dir) = &args.record {
        say!(
            "recorded {} episode(s) in {} (draw one with `bnbrl render`)",
            eval::pooled_episode_count(&config.eval),
            dir.display()
        );
    }
    Ok(())
}

/// `results/x.csv` → `results/x.configs/<policy>_<scenario>_fov<deg>.toml`: one resolved
/// config per row written, so appended sweeps keep the provenance of every row.
fn config_path_beside(csv: &Path, policy: &str, scenario: Scenario, fov: f64) -> PathBuf {
    let stem = csv
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "eval".into());
    let dir = csv
        .parent()
        .unwrap_or(Path::new(""))
        .join(format!("{stem}.configs"));
    dir.join(row_file_name(policy, scenario, fov, "toml"))
}

/// `<policy>_<scenario>_fov<deg>.<ext>`: the name of a file belonging to one evaluation row
/// (its resolved config, its per-episode outcomes).
fn row_file_name(policy: &str, scenario: Scenario, fov: f64, ext: &str) -> String {
    format!("{policy}_{}_fov{fov}.{ext}", scenario.name())
}

fn save_config(config: &Config, path: &Path) -> Result<()> {
    crate::files::write_atomic(path, config.to_toml())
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

fn run_predictor(action: &PredictorCommand) -> Result<()> {
    use crate::predict::{data, gst, train};
    match action {
        PredictorCommand::Collect(args) => {
            let config = load_config(args.config.as_deref())?;
            let started = std::time::Instant::now();
            let file = data::collect(&config, !args.quiet);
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

fn run_plot(args: &PlotArgs) -> Result<()> {
    anyhow::ensure!(
        !args.sweep.is_empty() || !args.blink.is_empty() || args.run.is_some(),
        "nothing to plot: give --sweep CSV, --blink CSV and/or --run DIR"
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
        if args.sweep.is_empty() && args.blink.is_empty() {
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
    if !args.blink.is_empty() {
        let out = args.out.join("blink.svg");
        eval::plot::plot_blink(&eval::plot::read_row_files(&args.blink)?, &out)?;
        say!("wrote {}", out.display());
    }
    Ok(())
}

fn run_compare(args: &CompareArgs) -> Result<()> {
    use eval::compare::{PairedComparison, format_comparison, read_outcomes};
    let (a, b) = (args.a.display().to_string(), args.b.display().to_string());
    let comparison = PairedComparison::new(
        (&a, &read_outcomes(&args.a)?),
        (&b, &read_outcomes(&args.b)?),
    )
    .with_context(|| format!("comparing {a} with {b}"))?;
    say!("{}", format_comparison(&comparison));
    if let Some(path) = &args.csv {
        eval::write_csv_rows(
            path,
            &[comparison],
            true,
            eval::compare::CSV_HEADER,
            "comparison",
        )?;
        say!("appended to {}", path.display());
    }
    Ok(())
}

/// The source list written beside an averaged network.
#[derive(serde::Serialize)]
struct AveragedFrom {
    /// The training folders averaged, in the order given.
    checkpoints: Vec<String>,
    /// Parameters per network.
    parameters: usize,
}

fn run_average(args: &AverageArgs) -> Result<()> {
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

fn run_render(args: &RenderArgs) -> Result<()> {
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
    eval::render::render_file(&args.episode, &out, args.at.clone(), args.fov)?;
    say!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> EvalArgs {
        let cli =
            Cli::try_parse_from(std::iter::once("bnbrl").chain(args.iter().copied())).unwrap();
        match cli.command {
            Command::Eval(a) => a,
            _ => panic!("expected eval"),
        }
    }

    #[test]
    fn flags_override_the_config_and_bad_flags_are_named() {
        let c = resolve_eval_config(&parse(&[
            "eval",
            "--policy",
            "orca",
            "--fov",
            "120",
            "--scenario",
            "blink",
            "--episodes",
            "7",
        ]))
        .unwrap();
        assert_eq!(
            (c.sensor.fov_deg, c.eval.scenario, c.eval.episodes),
            (120.0, Scenario::Blink, 7)
        );
        let err = resolve_eval_config(&parse(&["eval", "--policy", "orca", "--fov", "400"]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("--fov") && err.contains("sensor.fov_deg") && err.contains("360"),
            "{err}"
        );
        let err = resolve_eval_config(&parse(&["eval", "--policy", "orca", "--episodes", "0"]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("--episodes"), "{err}");
    }

    /// A folder holding the resolved config of a `kind` run (all an eval resolution reads).
    fn run_folder(root: &Path, name: &str, kind: PolicyKind, humans: usize) -> PathBuf {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let mut c = Config::default();
        c.policy.kind = kind;
        c.sim.human_count = humans;
        save_config(&c, &dir.join("config.toml")).unwrap();
        dir
    }

    #[test]
    fn networks_come_from_checkpoint_flags_else_the_config_file_and_are_recorded() {
        let root = tempfile::tempdir().unwrap();
        let a = run_folder(root.path(), "a", PolicyKind::BnbrlPlus, 20);
        let b = run_folder(root.path(), "b", PolicyKind::BnbrlPlus, 20);
        let (a_str, b_str) = (a.to_str().unwrap(), b.to_str().unwrap());
        let both = ["eval", "--checkpoint", a_str, "--checkpoint", b_str];
        let c = resolve_eval_config(&parse(&both)).unwrap();
        assert_eq!(c.eval.networks, [a.clone(), b.clone()]);
        assert_eq!(policy_label(&c), "bnbrl_plus[ens:2]");
        // A config file's eval.networks stands for the flags; a flag replaces it.
        let file = root.path().join("e.toml");
        std::fs::write(
            &file,
            format!("[policy]\nkind = \"bnbrl_plus\"\n[eval]\nnetworks = [{a_str:?}, {b_str:?}]\n"),
        )
        .unwrap();
        let file = file.to_str().unwrap();
        let c = resolve_eval_config(&parse(&["eval", "--config", file])).unwrap();
        assert_eq!(c.eval.networks, [a.clone(), b.clone()]);
        let c = resolve_eval_config(&parse(&["eval", "--config", file, "--checkpoint", b_str]))
            .unwrap();
        assert_eq!(c.eval.networks, std::slice::from_ref(&b));
        assert_eq!(policy_label(&c), "bnbrl_plus");
        let c = resolve_eval_config(&parse(&[&both[..], &["--weights", "mc:4"]].concat())).unwrap();
        assert_eq!(policy_label(&c), "bnbrl_plus[ens:2,mc:4]");
    }

    #[test]
    fn an_ensemble_of_other_architectures_is_refused_naming_both_folders() {
        let root = tempfile::tempdir().unwrap();
        let a = run_folder(root.path(), "a", PolicyKind::BnbrlPlus, 20);
        for (name, kind, humans) in [
            ("other_kind", PolicyKind::GstHhAttn, 20),
            ("other_crowd", PolicyKind::BnbrlPlus, 5),
        ] {
            let other = run_folder(root.path(), name, kind, humans);
            let err = resolve_eval_config(&parse(&[
                "eval",
                "--checkpoint",
                a.to_str().unwrap(),
                "--checkpoint",
                other.to_str().unwrap(),
            ]))
            .unwrap_err()
            .to_string();
            for needle in [name, "/a ", "ensemble", "one architecture"] {
                assert!(err.contains(needle), "{needle:?} missing in: {err}");
            }
        }
    }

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

    #[test]
    fn seed_ranges_parse_to_the_first_seed_and_the_count() {
        assert_eq!(parse_seed_range("0-4"), Ok((0, 5)));
        assert_eq!(parse_seed_range("7"), Ok((7, 1)));
        assert_eq!(parse_seed_range("3-3"), Ok((3, 1)));
        for bad in ["4-0", "a-b", "1-", "-1", ""] {
            let err = parse_seed_range(bad).unwrap_err();
            assert!(err.contains(&format!("`{bad}`")), "{err}");
        }
        let c =
            resolve_eval_config(&parse(&["eval", "--policy", "orca", "--seeds", "2-4"])).unwrap();
        assert_eq!((c.eval.seed, c.eval.seed_count), (2, 3));
        let err = resolve_eval_config(&parse(&["eval", "--policy", "orca", "--seeds", "0-1000"]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("--seeds") && err.contains("eval.seed_count"),
            "{err}"
        );
    }

    #[test]
    fn config_files_of_appended_rows_do_not_collide() {
        let a = config_path_beside(
            Path::new("results/sweep.csv"),
            "orca",
            Scenario::Standard,
            120.0,
        );
        let b = config_path_beside(
            Path::new("results/sweep.csv"),
            "orca",
            Scenario::Standard,
            150.0,
        );
        assert_ne!(a, b);
        assert_eq!(
            a,
            Path::new("results/sweep.configs/orca_standard_fov120.toml")
        );
    }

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
