//! Evaluation (SPEC §8): the fixed test episodes run in parallel, their metrics, the summary
//! table, the CSV rows, trajectory recordings and their rendering.

pub mod animate;
pub mod compare;
pub mod intrusion;
pub mod learned;
pub mod metrics;
pub mod paper;
pub mod plot;
pub mod plot_robustness;
pub mod record;
pub mod render;
pub mod runner;
pub mod windows;

use std::path::Path;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::Serialize;

use crate::config::{Config, EvalConfig, EvalSplit, Scenario};
use crate::policy;
use crate::sim::Outcome;
use crate::sim::seeds::{SeedPurpose, episode_seed};
use metrics::{EpisodeResult, EvalRow};
use runner::EpisodeRunner;

/// How an evaluation runs, beyond the configuration itself.
#[derive(Debug, Clone, Default)]
pub struct EvalOptions<'a> {
    /// Folder for per-episode trajectory CSVs, or none.
    pub record_dir: Option<&'a Path>,
    /// Show a progress bar (on stderr, and only on a terminal).
    pub progress: bool,
    /// The trained network for learned policy kinds; several make an ensemble (their mean
    /// actions averaged). Empty for ORCA.
    pub networks: &'a [crate::policy::net::ActorCritic],
}

/// Seed of test episode `index` for base seed `base`: the same scenario for every policy.
pub fn test_episode_seed(base: u64, index: usize) -> u64 {
    episode_seed(SeedPurpose::Test, base, index as u64)
}

/// Test episodes an evaluation runs: `eval.episodes` from each of the `eval.seed_count`
/// pooled test seeds.
pub fn pooled_episode_count(eval: &EvalConfig) -> usize {
    eval.episodes * eval.seed_count
}

/// Seed of pooled test episode `index`: episode `index % eval.episodes` of test seed
/// `eval.seed + index / eval.episodes`. The pooled set is the union of the single-seed sets
/// (with one seed, episode `index` of `eval.seed`), so a pooled figure can be checked against
/// the per-seed evaluations.
pub fn pooled_test_episode_seed(eval: &EvalConfig, index: usize) -> u64 {
    let seed = eval.seed + (index / eval.episodes) as u64;
    match eval.split {
        EvalSplit::Test => test_episode_seed(seed, index % eval.episodes),
        EvalSplit::Validation => validation_episode_seed(seed, index % eval.episodes),
    }
}

/// The test seeds of an evaluation as its CSV rows and summary name them: `0` for one seed,
/// `0-4` for seeds 0 to 4 pooled (the form `bnbrl eval --seeds` takes), prefixed `val` for
/// the validation episodes (`val0-4`).
pub fn seed_label(eval: &EvalConfig) -> String {
    let seeds = if eval.seed_count == 1 {
        eval.seed.to_string()
    } else {
        format!("{}-{}", eval.seed, eval.seed + eval.seed_count as u64 - 1)
    };
    match eval.split {
        EvalSplit::Test => seeds,
        EvalSplit::Validation => format!("val{seeds}"),
    }
}

/// The progress of an evaluation: a bar of episodes done (with the policy, scenario and FoV)
/// and live figures (success rate so far, steps/s). Shared by the parallel and lockstep runs.
pub(crate) struct EpisodeProgress {
    bar: indicatif::ProgressBar,
    started: std::time::Instant,
    successes: AtomicUsize,
    steps: AtomicU64,
}

impl EpisodeProgress {
    pub(crate) fn new(show: bool, episodes: usize, config: &Config, scenario: Scenario) -> Self {
        let bar = crate::progress::bar(
            show,
            episodes as u64,
            "{prefix} [{bar:30}] {pos}/{len} episodes  {elapsed}<{eta}  {msg}",
        );
        bar.set_prefix(format!(
            "{} {} fov {}°",
            config.policy.kind.name(),
            scenario.name(),
            config.sensor.fov_deg
        ));
        bar.enable_steady_tick(Duration::from_millis(250));
        EpisodeProgress {
            bar,
            started: std::time::Instant::now(),
            successes: AtomicUsize::new(0),
            steps: AtomicU64::new(0),
        }
    }

    /// Counts one finished episode.
    pub(crate) fn episode_done(&self, result: &EpisodeResult) {
        let success = usize::from(result.outcome == Outcome::Success);
        let ok = self.successes.fetch_add(success, Ordering::Relaxed) + success;
        let steps = u64::from(result.steps);
        let total = self.steps.fetch_add(steps, Ordering::Relaxed) + steps;
        let done = self.bar.position() + 1;
        self.bar.set_message(format!(
            "SR {:.1}%  {:.0} steps/s",
            100.0 * ok as f64 / done as f64,
            total as f64 / self.started.elapsed().as_secs_f64().max(1e-9)
        ));
        self.bar.inc(1);
    }

    pub(crate) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// The worker pool of an evaluation (`eval.threads`, 0 = every core).
pub(crate) fn eval_pool(config: &Config) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(config.eval.threads)
        .build()
        .context("cannot start the evaluation thread pool")
}

/// Writes the runner's recording of episode `index` into `record_dir`, when recording.
pub(crate) fn save_recording(
    record_dir: Option<&Path>,
    runner: &EpisodeRunner,
    index: usize,
) -> Result<()> {
    if let (Some(dir), Some(rec)) = (record_dir, runner.recording()) {
        rec.write_csv(&dir.join(record::episode_file_name(index)))?;
    }
    Ok(())
}

/// Seed of validation episode `index` (training-time evaluation; disjoint from test seeds).
pub fn validation_episode_seed(base: u64, index: usize) -> u64 {
    episode_seed(SeedPurpose::Validation, base, index as u64)
}

/// Runs the test episodes of `scenario` ([`pooled_episode_count`]: `config.eval.episodes` of
/// each pooled test seed) with the configured policy on `config.eval.threads` threads. Results
/// come back in episode order, seed by seed.
pub fn evaluate(
    config: &Config,
    scenario: Scenario,
    opts: &EvalOptions,
) -> Result<Vec<EpisodeResult>> {
    if let Some(dir) = opts.record_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let results = if config.policy.kind.is_learned() {
        anyhow::ensure!(
            !opts.networks.is_empty(),
            "policy `{}` is a trained network: evaluate it with `bnbrl eval --checkpoint DIR` \
             (a folder written by `bnbrl train`)",
            config.policy.kind.name()
        );
        learned::evaluate_network(
            config,
            scenario,
            opts.networks,
            (pooled_episode_count(&config.eval), &|i| {
                pooled_test_episode_seed(&config.eval, i)
            }),
            opts.progress,
            opts.record_dir,
        )?
    } else {
        evaluate_per_episode(config, scenario, opts)?
    };
    if let Some(dir) = opts.record_dir {
        write_episode_index(&dir.join("episodes.csv"), &results)?;
    }
    Ok(results)
}

/// Policies built per episode (ORCA): episodes in parallel, each with its own policy.
fn evaluate_per_episode(
    config: &Config,
    scenario: Scenario,
    opts: &EvalOptions,
) -> Result<Vec<EpisodeResult>> {
    policy::build(config)?; // fails early, with the reason, for policies built elsewhere
    let pool = eval_pool(config)?;
    let episodes = pooled_episode_count(&config.eval);
    let progress = EpisodeProgress::new(opts.progress, episodes, config, scenario);
    let record = opts.record_dir.is_some();
    let results = pool.install(|| {
        (0..episodes)
            .into_par_iter()
            .map_init(
                || {
                    (
                        EpisodeRunner::new(config, scenario, record),
                        policy::build(config).expect("checked before the pool started"),
                    )
                },
                |(runner, policy), index| {
                    let seed = pooled_test_episode_seed(&config.eval, index);
                    let result = runner.run(policy.as_mut(), index, seed);
                    save_recording(opts.record_dir, runner, index)?;
                    progress.episode_done(&result);
                    Ok(result)
                },
            )
            .collect()
    });
    progress.finish();
    results
}

#[derive(Serialize)]
struct EpisodeIndexRow {
    episode: usize,
    seed: u64,
    outcome: &'static str,
    steps: u32,
    time_s: f64,
    path_length_m: f64,
    itr_pct: f64,
    min_gap_m: f64,
    discomfort_steps: u32,
}

/// One line per episode (index, seed, outcome, steps, time, path length, ITR, smallest gap):
/// beside the recordings, and the outcome files of `eval --outcomes` that `bnbrl compare`
/// pairs episode by episode.
pub fn write_episode_index(path: &Path, results: &[EpisodeResult]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in results {
        w.serialize(EpisodeIndexRow {
            episode: r.index,
            seed: r.seed,
            outcome: r.outcome.name(),
            steps: r.steps,
            time_s: r.time_s,
            path_length_m: r.path_length,
            itr_pct: r.intrusion_pct(),
            min_gap_m: r.min_gap,
            discomfort_steps: r.discomfort_steps,
        })?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    // Temp file + rename: an interrupted evaluation leaves no half outcome file to compare.
    crate::files::write_atomic(path, bytes)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

fn signed(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:+.digits$}"))
}

/// The human-readable summary table of evaluation rows, with the paper's figure beside ours
/// where SPEC §9 has one.
pub fn format_table(rows: &[EvalRow]) -> String {
    let mut out = String::new();
    // Wide enough for labels such as `bnbrl_plus[mc:8]`.
    let w = rows
        .iter()
        .map(|r| r.policy.len())
        .max()
        .unwrap_or(0)
        .max(12);
    let sw = rows
        .iter()
        .map(|r| r.scenario.len())
        .max()
        .unwrap_or(0)
        .max(9);
    out.push_str(&format!(
        "{:<w$} {:<sw$} {:>5} {:>21} {:>6} {:>7} {:>6} {:>7} {:>7} {:>6} {:>8} {:>7} {:>8} {:>9}\n",
        "policy",
        "scenario",
        "FoV",
        "SR % [95% CI]",
        "CR %",
        "CR-u %",
        "TR %",
        "NT s",
        "PL m",
        "ITR %",
        "d_int m",
        "Disc %",
        "minsep m",
        "paper SR"
    ));
    for r in rows {
        let paper = match r.scenario.as_str() {
            "blink" if (r.fov_deg - 270.0).abs() < 1e-9 => {
                paper::blink(&r.policy).map(|b| b.sr_pct)
            }
            "standard" => paper::sr_at_fov(&r.policy, r.fov_deg),
            _ => None,
        };
        out.push_str(&format!(
            "{:<w$} {:<sw$} {:>5} {:>21} {:>6.1} {:>7} {:>6.1} {:>7} {:>7} {:>6.2} {:>8} {:>7} {:>8} {:>9}\n",
            r.policy,
            r.scenario,
            r.fov_deg,
            format!(
                "{:.1} [{:.1}, {:.1}]",
                r.sr_pct, r.sr_ci_low_pct, r.sr_ci_high_pct
            ),
            r.cr_pct,
            opt(r.cr_unseen_pct, 1),
            r.tr_pct,
            opt(r.nt_s, 2),
            opt(r.pl_m, 2),
            r.itr_pct,
            opt(r.intrusion_min_dist_m, 3),
            opt(r.discomfort_pct, 2),
            opt(r.min_separation_m, 3),
            opt(paper, 0),
        ));
        if r.delta_sr_pct.is_some() {
            out.push_str(&format!(
                "{:<w$} {:<sw$} {:>5} {:>21} {:>6} {:>7} {:>6} {:>7} {:>7} {:>6} {:>8}\n",
                "",
                "Δ vs std",
                "",
                signed(r.delta_sr_pct, 1),
                signed(r.delta_cr_pct, 1),
                signed(r.delta_cr_unseen_pct, 1),
                signed(r.delta_tr_pct, 1),
                signed(r.delta_nt_s, 2),
                signed(r.delta_pl_m, 2),
                signed(r.delta_itr_pct, 2),
                signed(r.delta_intrusion_min_dist_m, 3),
            ));
        }
    }
    out
}

/// Writes rows to `path`; with `append`, adds them to an existing file after checking that its
/// header is this version's.
pub fn write_rows(path: &Path, rows: &[EvalRow], append: bool) -> Result<()> {
    write_csv_rows(path, rows, append, metrics::CSV_HEADER, "evaluation")
}

/// Writes `rows` to the CSV at `path` (creating its folder), or appends them when `append` and
/// the file has content, after checking that its header is `header` (the `what` CSV of this
/// version), so an old or foreign file is never extended into one no reader accepts.
pub(crate) fn write_csv_rows<T: Serialize>(
    path: &Path,
    rows: &[T],
    append: bool,
    header: &str,
    what: &str,
) -> Result<()> {
    crate::files::ensure_parent_dir(path)?;
    let existing = append
        && path.exists()
        && std::fs::metadata(path)
            .map(|m| m.len() > 0)
            .unwrap_or(false);
    if existing {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let found = text.lines().next().unwrap_or("");
        anyhow::ensure!(
            found == header,
            "cannot append to {}: its header is not the {what} header of this version\n  found:    {found}\n  expected: {header}",
            path.display(),
        );
    }
    let file = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(existing)
        .truncate(!existing)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    let mut w = csv::WriterBuilder::new()
        .has_headers(!existing)
        .from_writer(file);
    for row in rows {
        w.serialize(row)?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_evaluation_equals_serial_evaluation() {
        let mut config = Config::default();
        config.eval.episodes = 6;
        config.eval.threads = 1;
        let serial = evaluate(&config, Scenario::Standard, &EvalOptions::default()).unwrap();
        config.eval.threads = 2;
        let parallel = evaluate(&config, Scenario::Standard, &EvalOptions::default()).unwrap();
        assert_eq!(serial, parallel);
        assert_eq!(
            serial.iter().map(|r| r.index).collect::<Vec<_>>(),
            (0..6).collect::<Vec<_>>()
        );
    }

    #[test]
    fn pooled_seeds_run_each_seeds_episodes_in_turn() {
        let mut base = Config::default();
        base.eval.episodes = 3;
        let single = |seed: u64| {
            let mut c = base.clone();
            c.eval.seed = seed;
            evaluate(&c, Scenario::Standard, &EvalOptions::default()).unwrap()
        };
        let mut config = base.clone();
        config.eval.seed = 5;
        config.eval.seed_count = 2;
        let pooled = evaluate(&config, Scenario::Standard, &EvalOptions::default()).unwrap();
        let union: Vec<EpisodeResult> = single(5).into_iter().chain(single(6)).collect();
        assert_eq!(pooled.len(), 6);
        for (i, (p, u)) in pooled.iter().zip(&union).enumerate() {
            assert_eq!(p.index, i, "pooled episodes are numbered across seeds");
            assert_eq!(EpisodeResult { index: i, ..*u }, *p);
        }
        assert_ne!(pooled[0].seed, pooled[3].seed, "seed 6 is not seed 5 again");
        assert_eq!(seed_label(&config.eval), "5-6");
        config.eval.seed_count = 1;
        assert_eq!(seed_label(&config.eval), "5");
    }

    #[test]
    fn the_validation_split_draws_validation_episodes_and_says_so() {
        let mut config = Config::default();
        config.eval.seed = 2;
        config.eval.episodes = 4;
        let test: Vec<u64> = (0..4)
            .map(|i| pooled_test_episode_seed(&config.eval, i))
            .collect();
        config.eval.split = EvalSplit::Validation;
        let validation: Vec<u64> = (0..4)
            .map(|i| pooled_test_episode_seed(&config.eval, i))
            .collect();
        assert_eq!(validation[3], validation_episode_seed(2, 3));
        assert!(validation.iter().all(|v| !test.contains(v)));
        assert_eq!(seed_label(&config.eval), "val2");
        config.eval.seed_count = 3;
        assert_eq!(seed_label(&config.eval), "val2-4");
        assert_eq!(
            pooled_test_episode_seed(&config.eval, 5),
            validation_episode_seed(3, 1)
        );
    }

    #[test]
    fn appending_checks_the_header_and_keeps_old_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/eval.csv");
        let results = [EpisodeResult {
            index: 0,
            seed: 1,
            outcome: Outcome::Success,
            steps: 40,
            time_s: 10.0,
            path_length: 9.0,
            decision_steps: 40,
            intrusion_steps: 0,
            intrusion_min_dist_sum: 0.0,
            min_gap: 0.5,
            discomfort_steps: 0,
            discomfort_gap_sum: 0.0,
            collided_unseen: false,
            shield: None,
        }];
        let row = EvalRow::new("orca", "standard", 270.0, 0, &metrics::summarize(&results));
        write_rows(&path, std::slice::from_ref(&row), true).unwrap();
        write_rows(&path, std::slice::from_ref(&row), true).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 3, "{text}");
        write_rows(&path, std::slice::from_ref(&row), false).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 2);
        std::fs::write(&path, "something,else\n").unwrap();
        let err = write_rows(&path, &[row], true).unwrap_err().to_string();
        assert!(err.contains("header"), "{err}");
    }

    #[test]
    fn table_shows_the_paper_figure_and_blink_deltas() {
        let s = metrics::summarize(&[]);
        let standard = EvalRow::new("orca", "standard", 270.0, 0, &s);
        let blink = EvalRow::new("orca", "blink", 270.0, 0, &s).with_deltas_against(&standard);
        let table = format_table(&[standard, blink]);
        let lines: Vec<&str> = table.lines().collect();
        assert!(lines[1].trim_end().ends_with("64"), "{table}");
        assert!(lines[2].trim_end().ends_with("63"), "{table}");
        assert!(lines[3].contains("Δ vs std"), "{table}");
    }
}

#[cfg(test)]
mod stress_tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Every scenario, at random settings within their allowed ranges, runs to rows whose
        /// every number is finite (or empty).
        #[test]
        fn stress_scenarios_never_panic_or_yield_non_finite_metrics(
            which in 0usize..Scenario::ALL.len(),
            humans in 0usize..40,
            speed_scale in 0.05f64..4.0,
            share in 0.01f64..1.0,
            sigma in 0.0f64..0.5,
            miss in 0.0f64..1.0,
            fov in 0.0f64..360.0,
            seed in 0u64..1000,
        ) {
            let mut c = Config::default();
            (c.eval.episodes, c.eval.threads, c.eval.seed) = (2, 1, seed);
            c.sim.time_limit_s = 5.0;
            c.sensor.fov_deg = fov;
            c.crowd.human_count = humans;
            c.fast.speed_scale = speed_scale;
            c.reactive.share = share;
            (c.noisy.position_sigma_m, c.noisy.miss_probability) = (sigma, miss);
            prop_assert!(c.validate().is_ok());
            let scenario = Scenario::ALL[which];
            let opts = EvalOptions { record_dir: None, progress: false, networks: &[] };
            let results = evaluate(&c, scenario, &opts).unwrap();
            prop_assert_eq!(results.len(), 2);
            let row = EvalRow::new("orca", &scenario.label(&c), fov, seed, &metrics::summarize(&results));
            let mut w = csv::Writer::from_writer(vec![]);
            w.serialize(&row).unwrap();
            let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
            let values = text.lines().nth(1).unwrap();
            for (name, value) in metrics::CSV_HEADER.split(',').zip(values.split(',')) {
                if let Ok(v) = value.parse::<f64>() {
                    prop_assert!(v.is_finite(), "{} = {} in {:?}", name, value, scenario);
                }
            }
        }
    }
}
