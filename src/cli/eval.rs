//! `bnbrl eval`: which networks, scenario, FoV and seeds to evaluate, and the report and files
//! it writes.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use super::{checkpoint_config, save_config, validate_with_flags};
use crate::config::{Config, PolicyKind, Scenario};
use crate::eval::{self, EvalOptions, metrics};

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
    /// `standard`; `blink` (intermittent sensor loss); or a stress scenario: `crowd`, `fast`,
    /// `reactive`, `noisy`, `occlusion` (settings in `[crowd]`, `[fast]`, `[reactive]`,
    /// `[noisy]`). Any but standard also runs standard, for the Δ row and `bnbrl compare`.
    /// Several, comma-separated (`--scenario crowd,fast,noisy`), share one standard run.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub scenario: Vec<Scenario>,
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
    /// `test` (default), or `validation`: the same episode count from the validation seed
    /// stream, to choose settings without touching the test episodes (sets eval.split; the
    /// seed column reads `val0`).
    #[arg(long, value_enum)]
    pub split: Option<crate::config::EvalSplit>,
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
    /// Pass every command through the safety shield (sets shield.enabled; its settings are
    /// the config's `[shield]`); rows read `KIND+shield`.
    #[arg(long)]
    pub shield: bool,
    /// Override one key of the evaluation's configuration (the config file's, else the
    /// evaluated run's own), e.g. `--set shield.horizon_s=2`; the flags above win over a --set
    /// of the same key.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<crate::config::KeyOverride>,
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
pub(super) fn ensure_one_architecture(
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
    let (mut config, mut origin) = match &args.config {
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
            origin = dir.join("config.toml").display().to_string();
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
    if !args.set.is_empty() {
        config = config.with_overrides(&args.set, &origin)?;
    }
    if let Some(w) = args.weights {
        config.policy.bayes.eval_weights = w;
    }
    if args.shield {
        config.shield.enabled = true;
    }
    if let Some(split) = args.split {
        config.eval.split = split;
    }
    let mut flags: Vec<(&str, &str)> = Vec::new();
    if let Some(kind) = args.policy {
        config.policy.kind = kind;
    }
    if let Some(&scenario) = args.scenario.first() {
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
    validate_with_flags(&config, &origin, &flags, &args.set)?;
    Ok(config)
}

/// The policy column of an evaluation's rows: the kind, and in brackets an ensemble's size
/// (`ens:N`) and a Bayesian policy's sampled weights (`sample`, `mc:N`), e.g.
/// `bnbrl_plus[ens:3,mc:4]`, then `+shield` when the safety shield is on.
fn policy_label(config: &Config) -> String {
    let label = policy_kind_label(config);
    if config.shield.enabled {
        format!("{label}+shield")
    } else {
        label
    }
}

fn policy_kind_label(config: &Config) -> String {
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

pub(super) fn run_eval(args: &EvalArgs) -> Result<()> {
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
    // The scenarios run after the standard one, each once, in the order given.
    let requested = if args.scenario.is_empty() {
        vec![config.eval.scenario]
    } else {
        args.scenario.clone()
    };
    let mut stressed: Vec<Scenario> = Vec::new();
    for s in requested {
        if s != Scenario::Standard && !stressed.contains(&s) {
            stressed.push(s);
        }
    }
    anyhow::ensure!(
        args.record.is_none() || stressed.len() <= 1,
        "--record records one scenario; --scenario lists {}",
        stressed.len()
    );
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
        let label = s.label(&config);
        if let Some(dir) = &args.outcomes {
            let path = dir.join(row_file_name(policy, &label, fov, "csv"));
            eval::write_episode_index(&path, &results)?;
        }
        Ok(metrics::EvalRow::new(
            policy,
            &label,
            fov,
            eval::seed_label(&config.eval),
            &metrics::summarize(&results),
        )
        .with_seed_success_rates(&metrics::per_seed_success_pct(
            &results,
            config.eval.episodes,
        )))
    };
    let standard = run(
        Scenario::Standard,
        args.record.as_deref().filter(|_| stressed.is_empty()),
    )?;
    let mut rows = vec![standard.clone()];
    for &s in &stressed {
        rows.push(run(s, args.record.as_deref())?.with_deltas_against(&standard));
    }
    let elapsed = started.elapsed().as_secs_f64();
    say!("{}", eval::format_table(&rows));
    for r in &rows {
        if let Some(pct) = r.shield_pct {
            say!(
                "shield, {} {}°: changed {pct:.1} % of the commands, by {} m/s on average",
                r.scenario,
                r.fov_deg,
                r.shield_change_mps
                    .map_or_else(|| "-".to_string(), |c| format!("{c:.3}"))
            );
        }
    }
    if config.sim.human_count != 20 {
        say!(
            "note: {} humans per episode; the paper's figures are for 20.",
            config.sim.human_count
        );
    }
    if stressed.contains(&Scenario::Crowd) && config.policy.kind.is_learned() {
        let crowd = Scenario::Crowd.apply(&config).sim.human_count;
        let slots = crate::policy::features::slots(config.sim.human_count);
        say!(
            "note: {crowd} humans in the {} episodes; the network keeps its {slots} human slots{}",
            Scenario::Crowd.label(&config),
            if crowd > slots {
                ", filled with the nearest detected humans (and the nearest beliefs)"
            } else {
                ""
            }
        );
    }
    let split = match config.eval.split {
        crate::config::EvalSplit::Test => "test",
        crate::config::EvalSplit::Validation => "validation",
    };
    let episodes = if config.eval.seed_count == 1 {
        format!(
            "{} {split} episode(s) per scenario, seed {}",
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
            "{} {split} episodes per scenario pooled ({} from each of seeds {})",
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
        // One resolved config per row; a stress row's names its scenario.
        let mut saved = Vec::new();
        for s in std::iter::once(Scenario::Standard).chain(stressed.iter().copied()) {
            let mut row_config = config.clone();
            row_config.eval.scenario = s;
            let config_path = config_path_beside(path, policy, &s.label(&config), fov);
            save_config(&row_config, &config_path)?;
            saved.push(config_path.display().to_string());
        }
        say!(
            "wrote {} (resolved config: {})",
            path.display(),
            saved.join(", ")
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
fn config_path_beside(csv: &Path, policy: &str, scenario: &str, fov: f64) -> PathBuf {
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
fn row_file_name(policy: &str, scenario: &str, fov: f64, ext: &str) -> String {
    format!("{policy}_{scenario}_fov{fov}.{ext}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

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
        let a = config_path_beside(Path::new("results/sweep.csv"), "orca", "standard", 120.0);
        let b = config_path_beside(Path::new("results/sweep.csv"), "orca", "standard", 150.0);
        assert_ne!(a, b);
        assert_eq!(
            a,
            Path::new("results/sweep.configs/orca_standard_fov120.toml")
        );
    }
}
