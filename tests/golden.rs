//! Golden regression tests: absolute results pinned in `tests/golden/`, so a change anywhere in
//! the simulator, sensor, predictor, networks, training or metrics that moves a figure fails
//! here with the episode (or update, or tensor) that changed.
//!
//! - ORCA on 60 test episodes (seed 0) at 270°, in blink and at 120°: every per-episode field
//!   and the table row (SR, its interval, CR, TR, NT, PL, ITR, …) pinned exactly. ORCA has no
//!   network, so these are the same on every x86-64 CPU.
//! - The shipped BNBRL+ on 30 test episodes at 270°: outcome and step count of each episode
//!   exact, the float fields to 1e-4 (the closest approach to 1 mm). burn's CPU kernels round
//!   differently with AVX-512 and AVX2, which now and then flips an episode far into a run; at
//!   270° none of the 26.6M model's 2,500 pooled test episodes differ between the two
//!   (docs/usage.md), so these 30 are pinned on both.
//! - A 3-update BNBRL+ training run (GST predictor, Bayesian layers, beliefs, one blink
//!   environment, 5 s episodes so timeouts bootstrap): its progress.csv losses per update and
//!   its weights, compared tensor by tensor (sum, sum of squares, first and last entry), to a
//!   relative 1e-4 — burn's weight files carry random parameter ids, so the files themselves
//!   differ from run to run.
//!
//! After an intended change, regenerate every golden file with
//!
//!     BNBRL_BLESS=1 cargo test --release --test golden
//!
//! and commit them with the change that moved them (docs/usage.md, "Tests").

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn blessing() -> bool {
    std::env::var_os("BNBRL_BLESS").is_some_and(|v| v == "1")
}

fn bnbrl(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(args)
        .output()
        .expect("the binary runs");
    assert!(
        out.status.success(),
        "bnbrl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// How two fields of a golden CSV compare.
#[derive(Clone, Copy)]
enum Field {
    Exact,
    /// |now − golden| ≤ tol · |golden| + 10⁻⁹ (relative: losses and approx-KL are small)
    Near(f64),
    /// |now − golden| ≤ tol (absolute: a distance that may be near zero, in metres)
    Within(f64),
}

fn field_matches(how: Field, golden: &str, now: &str) -> bool {
    match how {
        Field::Exact => golden == now,
        Field::Near(tol) => match (golden.parse::<f64>(), now.parse::<f64>()) {
            (Ok(g), Ok(n)) if g.is_nan() => n.is_nan(),
            (Ok(g), Ok(n)) => (n - g).abs() <= tol * g.abs() + 1e-9,
            _ => golden == now,
        },
        Field::Within(tol) => match (golden.parse::<f64>(), now.parse::<f64>()) {
            (Ok(g), Ok(n)) => (n - g).abs() <= tol,
            _ => golden == now,
        },
    }
}

/// Compares `produced` (CSV text with a header) with golden file `name`, or writes it there
/// under BNBRL_BLESS=1. `how(column)` says how a column compares; `key` names the column that
/// identifies a row in the failure message (the episode, the update, the tensor).
fn check_golden(name: &str, produced: &str, key: &str, how: &dyn Fn(&str) -> Field) {
    let path = golden_dir().join(name);
    if blessing() {
        std::fs::create_dir_all(golden_dir()).unwrap();
        std::fs::write(&path, produced).unwrap();
        return;
    }
    let golden = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; write it with BNBRL_BLESS=1 cargo test --release --test golden",
            path.display()
        )
    });
    let parse = |text: &str| -> (Vec<String>, Vec<Vec<String>>) {
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let header = r.headers().unwrap().iter().map(String::from).collect();
        let rows = r
            .records()
            .map(|row| row.unwrap().iter().map(String::from).collect())
            .collect();
        (header, rows)
    };
    let (g_header, g_rows) = parse(&golden);
    let (n_header, n_rows) = parse(produced);
    assert_eq!(g_header, n_header, "{name}: the columns changed");
    let key_col = g_header.iter().position(|c| c == key).unwrap();
    let mut changes = Vec::new();
    for (g, n) in g_rows.iter().zip(&n_rows) {
        let differing: Vec<String> = g_header
            .iter()
            .enumerate()
            .filter(|&(i, col)| !field_matches(how(col), &g[i], &n[i]))
            .map(|(i, col)| format!("{col} {} → {}", g[i], n[i]))
            .collect();
        if !differing.is_empty() {
            changes.push(format!("  {key} {}: {}", g[key_col], differing.join(", ")));
        }
    }
    if g_rows.len() != n_rows.len() {
        changes.push(format!("  {} rows → {} rows", g_rows.len(), n_rows.len()));
    }
    assert!(
        changes.is_empty(),
        "{name} changed in {} row(s):\n{}\n(if intended: BNBRL_BLESS=1 cargo test --release \
         --test golden, and commit tests/golden/ with the change)",
        changes.len(),
        changes.join("\n")
    );
}

/// Runs `bnbrl eval` with `args` and returns (per-episode outcomes, table rows) as CSV text
/// for every scenario it evaluated, named as the binary names them.
fn evaluate(args: &[&str]) -> (Vec<(String, String)>, String) {
    let dir = tempfile::tempdir().unwrap();
    let outcomes = dir.path().join("outcomes");
    let rows = dir.path().join("rows.csv");
    let mut all = vec!["eval", "--quiet", "--threads", "2"];
    all.extend_from_slice(args);
    all.extend_from_slice(&[
        "--outcomes",
        outcomes.to_str().unwrap(),
        "--csv",
        rows.to_str().unwrap(),
    ]);
    bnbrl(&all);
    let mut files: Vec<(String, String)> = std::fs::read_dir(&outcomes)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read_to_string(&p).unwrap())
        })
        .collect();
    files.sort();
    (files, std::fs::read_to_string(rows).unwrap())
}

#[test]
fn orca_outcomes_and_table_rows_are_pinned_at_270_in_blink_and_at_120() {
    let (blink, blink_rows) = evaluate(&[
        "--policy",
        "orca",
        "--episodes",
        "60",
        "--scenario",
        "blink",
    ]);
    let (narrow, narrow_rows) = evaluate(&["--policy", "orca", "--episodes", "60", "--fov", "120"]);
    let names: Vec<&str> = blink
        .iter()
        .chain(&narrow)
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "orca_blink_fov270.csv",
            "orca_standard_fov270.csv",
            "orca_standard_fov120.csv"
        ]
    );
    for (name, text) in blink.iter().chain(&narrow) {
        check_golden(name, text, "episode", &|_| Field::Exact);
    }
    check_golden("orca_rows_fov270.csv", &blink_rows, "scenario", &|_| {
        Field::Exact
    });
    check_golden("orca_rows_fov120.csv", &narrow_rows, "scenario", &|_| {
        Field::Exact
    });
}

#[test]
fn the_shipped_bnbrl_plus_outcomes_are_pinned_on_30_episodes_at_270() {
    let (files, rows) = evaluate(&["--episodes", "30"]);
    assert_eq!(files.len(), 1);
    let (name, text) = &files[0];
    assert_eq!(name, "bnbrl_plus_standard_fov270.csv");
    // The closest approach sums many rounded steps and can be near 0 m: AVX2 and AVX-512
    // kernels put it up to ≈ 4e-5 m apart, so it is compared to the millimetre.
    // For the same reason a step whose gap sits at the discomfort distance may count on one
    // machine and not on the other.
    let episode_fields = |col: &str| match col {
        "episode" | "seed" | "outcome" | "steps" | "time_s" => Field::Exact,
        "min_gap_m" => Field::Within(1e-3),
        "discomfort_steps" => Field::Within(1.0),
        _ => Field::Near(1e-4),
    };
    check_golden(name, text, "episode", &episode_fields);
    // Rates are counts of the exact outcomes; the means over episodes carry their floats.
    let row_fields = |col: &str| match col {
        "policy" | "scenario" | "fov_deg" | "episodes" | "seed" | "sr_pct" | "cr_pct"
        | "tr_pct" | "nt_s" => Field::Exact,
        "min_separation_m" => Field::Within(1e-3),
        "discomfort_pct" => Field::Within(0.05),
        "discomfort_gap_m" => Field::Within(5e-3),
        _ => Field::Near(1e-4),
    };
    check_golden("bnbrl_plus_rows_fov270.csv", &rows, "scenario", &row_fields);
}

/// The training config of the golden run: BNBRL+ with narrow layers among 5 humans.
fn golden_training_config(dir: &Path) -> PathBuf {
    let text = format!(
        "[sim]\nhuman_count = 5\ntime_limit_s = 5.0\n\
         [policy]\nkind = \"bnbrl_plus\"\n\
         [policy.net]\nhuman_hidden = 16\nhuman_embed = 16\nheads = 2\nrh_attn_dim = 16\n\
         robot_embed = 16\ngru_dim = 16\nhead_hidden = 16\nedge_dim = 16\nbelief_gru_dim = 16\n\
         [train]\nlr = 1e-3\nenvs = 4\nrollout = 16\nminibatches = 2\nepochs = 2\nthreads = 2\n\
         total_steps = 192\nblink_envs = 1\ncheckpoint_every = 10\neval_every = 0\n\
         out_dir = \"{out}\"\n",
        out = dir.join("run").display()
    );
    let path = dir.join("golden.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// One line per parameter tensor of `model`, in visiting order: shape, Σw, Σw², first, last.
fn weight_summary(model: &impl Module) -> String {
    struct Summary(String, usize);
    impl ModuleVisitor for Summary {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val();
            let shape = t
                .dims()
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join("x");
            let v = t.into_data().try_to_vec::<f32>().unwrap();
            let sum: f64 = v.iter().map(|&x| f64::from(x)).sum();
            let sq: f64 = v.iter().map(|&x| f64::from(x).powi(2)).sum();
            self.0.push_str(&format!(
                "{},{shape},{sum:?},{sq:?},{:?},{:?}\n",
                self.1,
                v[0],
                v[v.len() - 1]
            ));
            self.1 += 1;
        }
    }
    let mut s = Summary("tensor,shape,sum,sum_sq,first,last\n".to_string(), 0);
    model.visit(&mut s);
    s.0
}

#[test]
fn a_short_bnbrl_plus_training_run_has_pinned_losses_and_weights() {
    let dir = tempfile::tempdir().unwrap();
    let config = golden_training_config(dir.path());
    bnbrl(&["train", "--config", config.to_str().unwrap(), "--quiet"]);
    let run = dir.path().join("run");

    // progress.csv without its wall-clock columns.
    let mut reader = csv::Reader::from_path(run.join("progress.csv")).unwrap();
    let header = reader.headers().unwrap().clone();
    let keep: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, c)| *c != "sps")
        .map(|(i, _)| i)
        .collect();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(keep.iter().map(|&i| &header[i])).unwrap();
    let mut updates = 0;
    for row in reader.records() {
        let row = row.unwrap();
        w.write_record(keep.iter().map(|&i| &row[i])).unwrap();
        updates += 1;
    }
    assert_eq!(updates, 3, "192 steps of 4 × 16");
    let losses = String::from_utf8(w.into_inner().unwrap()).unwrap();
    let exact = |col: &str| match col {
        "update" | "global_step" | "stage" => Field::Exact,
        _ => Field::Near(1e-4),
    };
    check_golden("train_bnbrl_plus_progress.csv", &losses, "update", &exact);

    let trained = bnbrl::config::Config::load(&run.join("config.toml")).unwrap();
    let model =
        bnbrl::policy::net::ActorCritic::load(&trained, &run.join("model.bpk"), &Device::flex())
            .unwrap();
    let weights = weight_summary(&model);
    let tensor_fields = |col: &str| match col {
        "tensor" | "shape" => Field::Exact,
        _ => Field::Near(1e-4),
    };
    check_golden(
        "train_bnbrl_plus_weights.csv",
        &weights,
        "tensor",
        &tensor_fields,
    );
}
