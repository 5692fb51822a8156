//! End-to-end tests of the built binary: evaluation, CSV output, recording and rendering, and
//! what bad input gets.

use std::path::Path;
use std::process::{Command, Output};

fn bnbrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs the binary until `ready` exists (a file it writes after its first update, when the
/// Ctrl-C handler is installed), sends SIGINT and waits for it to finish. It waits up to 10
/// minutes for `ready`, so a loaded machine makes the test slower, not wrong.
fn interrupted_once(args: &[&str], ready: &Path) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !ready.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("exited ({status}) before writing {}", ready.display());
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(600),
            "{} did not appear within 10 minutes",
            ready.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    child.wait_with_output().unwrap()
}

/// A predictor config in `dir`: windows at `dir/w.bin`, the model in `dir/model`.
fn predictor_config(dir: &Path, train_episodes: usize, epochs: usize) -> std::path::PathBuf {
    let d = dir.display();
    let config = dir.join("gst.toml");
    std::fs::write(
        &config,
        format!(
            "[predictor.data]\ntrain_episodes = {train_episodes}\nval_episodes = 2\npath = \"{d}/w.bin\"\n\
             [predictor.train]\nepochs = {epochs}\nbatch_size = 16\nout_dir = \"{d}/model\"\n"
        ),
    )
    .unwrap();
    config
}

/// Asserts that the command failed and that its error names every one of `needles`.
fn fails_mentioning(out: &Output, needles: &[&str]) {
    let err = stderr(out);
    assert!(!out.status.success(), "expected a failure; stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "the error does not mention {n:?}: {err}");
    }
}

fn csv_rows(path: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_path(path)
        .unwrap()
        .records()
        .map(|r| r.unwrap())
        .collect()
}

#[test]
fn orca_evaluation_writes_a_csv_row_with_every_metric() {
    let dir = tempfile::tempdir().unwrap();
    let csv_path = dir.path().join("orca.csv");
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--episodes",
        "20",
        "--quiet",
        "--csv",
        csv_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("orca") && stdout(&out).contains("SR %"),
        "{}",
        stdout(&out)
    );
    let text = std::fs::read_to_string(&csv_path).unwrap();
    assert_eq!(
        text.lines().next().unwrap(),
        bnbrl::eval::metrics::CSV_HEADER
    );
    let rows = csv_rows(&csv_path);
    assert_eq!(rows.len(), 1);
    let row = &rows[0];
    assert_eq!(
        (&row[0], &row[1], &row[2], &row[3]),
        ("orca", "standard", "270.0", "20")
    );
    let rate = |i: usize| row[i].parse::<f64>().unwrap();
    assert!(
        (rate(5) + rate(8) + rate(9) - 100.0).abs() < 1e-9,
        "SR + CR + TR = 100 %"
    );
    assert!(
        rate(6) <= rate(5) && rate(5) <= rate(7),
        "SR inside its interval"
    );
    // ORCA on these 20 episodes: CR 40 %, of which 25 points with a human behind the FoV.
    assert!(
        rate(21) > 0.0 && rate(21) <= rate(8),
        "unseen collisions are a part of all collisions"
    );
    assert!(stdout(&out).contains("CR-u %"), "{}", stdout(&out));
    assert!(
        row[24].is_empty() && row[25].is_empty(),
        "no shield, no shield columns"
    );
    assert!(
        dir.path()
            .join("orca.configs/orca_standard_fov270.toml")
            .exists(),
        "resolved config saved"
    );
}

#[test]
fn shielded_evaluation_names_its_rows_and_reports_and_records_the_shield() {
    let dir = tempfile::tempdir().unwrap();
    let csv_path = dir.path().join("shielded.csv");
    let rec = dir.path().join("rec");
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--shield",
        "--episodes",
        "6",
        "--quiet",
        "--csv",
        csv_path.to_str().unwrap(),
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("orca+shield"), "{text}");
    assert!(text.contains("shield, standard 270°: changed"), "{text}");
    let rows = csv_rows(&csv_path);
    assert_eq!(&rows[0][0], "orca+shield");
    let shield_pct: f64 = rows[0][24].parse().unwrap();
    assert!((0.0..=100.0).contains(&shield_pct));
    // Robot rows of the recording say whether the shield changed the command there.
    let episode = std::fs::read_to_string(rec.join("episode_0001.csv")).unwrap();
    let header: Vec<&str> = episode.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|c| *c == "shielded").unwrap();
    let flags: Vec<String> = episode
        .lines()
        .skip(1)
        .filter(|l| l.contains(",robot,"))
        .map(|l| l.split(',').nth(col).unwrap().to_string())
        .collect();
    assert!(flags.len() > 1);
    assert!(
        flags[..flags.len() - 1]
            .iter()
            .all(|f| f == "true" || f == "false"),
        "{flags:?}"
    );
    // Its settings come from --set (or a config file); bad ones name the flag and the key.
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--shield",
        "--episodes",
        "2",
        "--quiet",
        "--set",
        "shield.horizon_s=2.5",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--shield",
        "--set",
        "shield.horizon_s=0",
    ]);
    fails_mentioning(&out, &["--set shield.horizon_s=0", "shield.horizon_s"]);
    let out = bnbrl(&["eval", "--policy", "orca", "--set", "shield.horizn_s=1"]);
    fails_mentioning(&out, &["shield.horizn_s"]);
    // Training with the shield in the loop: it says what the shield did, the run keeps it on,
    // and a bad shield setting is refused before training, naming the key.
    let cfg = tiny_train_config(dir.path(), "bnbrl_plus");
    let c = cfg.to_str().unwrap();
    let out = bnbrl(&[
        "train",
        "--config",
        c,
        "--quiet",
        "--set",
        "shield.margin_m=-1",
    ]);
    fails_mentioning(&out, &["shield.margin_m"]);
    let out = bnbrl(&[
        "train",
        "--config",
        c,
        "--quiet",
        "--set",
        "shield.enabled=true",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("shield in the loop: it changed"),
        "{}",
        stdout(&out)
    );
    let saved = std::fs::read_to_string(dir.path().join("bnbrl_plus/config.toml")).unwrap();
    let shield = saved.split("[shield]").nth(1).unwrap();
    assert!(shield.contains("enabled = true"), "{saved}");
}

#[test]
fn blink_evaluation_adds_delta_columns_against_standard() {
    let dir = tempfile::tempdir().unwrap();
    let csv_path = dir.path().join("blink.csv");
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--scenario",
        "blink",
        "--episodes",
        "20",
        "--quiet",
        "--csv",
        csv_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let rows = csv_rows(&csv_path);
    assert_eq!(rows.len(), 2);
    assert_eq!((&rows[0][1], &rows[1][1]), ("standard", "blink"));
    assert!(rows[0][14].is_empty(), "standard row has no Δ");
    let delta: f64 = rows[1][14].parse().unwrap();
    let sr = |r: &csv::StringRecord| r[5].parse::<f64>().unwrap();
    assert!((delta - (sr(&rows[1]) - sr(&rows[0]))).abs() < 1e-9);
    // Appending a second FoV keeps the first rows.
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--fov",
        "120",
        "--episodes",
        "5",
        "--quiet",
        "--csv",
        csv_path.to_str().unwrap(),
        "--append",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(csv_rows(&csv_path).len(), 3);
}

#[test]
fn stress_scenarios_run_beside_standard_with_their_level_in_the_row() {
    let dir = tempfile::tempdir().unwrap();
    let csv_path = dir.path().join("stress.csv");
    let outcomes = dir.path().join("outcomes");
    for (scenario, set) in [
        ("crowd", "crowd.human_count=5"),
        ("fast", "fast.speed_scale=1.5"),
        ("reactive", "reactive.share=1"),
        ("noisy", "noisy.miss_probability=0.05"),
        ("occlusion", "eval.discomfort_distance_m=0.3"),
    ] {
        let out = bnbrl(&[
            "eval",
            "--policy",
            "orca",
            "--scenario",
            scenario,
            "--set",
            set,
            "--episodes",
            "6",
            "--quiet",
            "--csv",
            csv_path.to_str().unwrap(),
            "--append",
            "--outcomes",
            outcomes.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{scenario}: {}", stderr(&out));
        assert!(stdout(&out).contains("Δ vs std"), "{}", stdout(&out));
    }
    let rows = csv_rows(&csv_path);
    let names: Vec<&str> = rows.iter().map(|r| &r[1]).collect();
    assert_eq!(
        names,
        [
            "standard",
            "crowd5",
            "standard",
            "fast1.5x",
            "standard",
            "reactive1",
            "standard",
            "noisy0.1m5pct",
            "standard",
            "occlusion"
        ]
    );
    // The comfort columns are filled in every row; the stress row's Δ SR is its own minus
    // the standard row's.
    let header: Vec<&str> = bnbrl::eval::metrics::CSV_HEADER.split(',').collect();
    let col = |name: &str| header.iter().position(|c| *c == name).unwrap();
    for r in &rows {
        let disc: f64 = r[col("discomfort_pct")].parse().unwrap();
        assert!((0.0..=100.0).contains(&disc));
        assert!(r[col("min_separation_m")].parse::<f64>().unwrap() >= 0.0);
    }
    let sr = |r: &csv::StringRecord| r[col("sr_pct")].parse::<f64>().unwrap();
    let delta: f64 = rows[1][col("delta_sr_pct")].parse().unwrap();
    assert!((delta - (sr(&rows[1]) - sr(&rows[0]))).abs() < 1e-9);
    assert!(outcomes.join("orca_crowd5_fov270.csv").exists());
    // Several scenarios share one standard run.
    let listed = dir.path().join("listed.csv");
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--scenario",
        "crowd,occlusion,crowd",
        "--episodes",
        "4",
        "--quiet",
        "--csv",
        listed.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let names: Vec<String> = csv_rows(&listed).iter().map(|r| r[1].to_string()).collect();
    assert_eq!(names, ["standard", "crowd30", "occlusion"]);
    assert!(
        dir.path()
            .join("listed.configs/orca_crowd30_fov270.toml")
            .exists()
    );
    // Bad settings name their key.
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--scenario",
        "noisy",
        "--set",
        "noisy.miss_probability=2",
        "--episodes",
        "2",
    ]);
    fails_mentioning(&out, &["noisy.miss_probability", "--set"]);
}

#[test]
fn same_seed_gives_the_same_table_on_any_thread_count() {
    let a = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--episodes",
        "30",
        "--quiet",
        "--seed",
        "5",
    ]);
    let b = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--episodes",
        "30",
        "--quiet",
        "--seed",
        "5",
        "--threads",
        "1",
    ]);
    let table = |o: &Output| {
        assert!(o.status.success(), "{}", stderr(o));
        stdout(o).lines().take(2).collect::<Vec<_>>().join("\n")
    };
    let (a, b) = (table(&a), table(&b));
    assert!(a.contains("orca") && a.contains("standard"), "{a}");
    assert_eq!(a, b);
}

#[test]
fn pooled_seeds_report_the_union_of_the_single_seed_evaluations() {
    let dir = tempfile::tempdir().unwrap();
    let eval = |seeds: &[&str], name: &str| {
        let path = dir.path().join(name);
        let mut args = vec!["eval", "--policy", "orca", "--episodes", "10", "--quiet"];
        args.extend_from_slice(seeds);
        args.extend_from_slice(&["--csv", path.to_str().unwrap()]);
        let out = bnbrl(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        let mut reader = csv::Reader::from_path(&path).unwrap();
        let header = reader.headers().unwrap().clone();
        let row = reader.records().next().unwrap().unwrap();
        let column = |name: &str| {
            let i = header.iter().position(|h| h == name).unwrap();
            row[i].to_string()
        };
        (
            column("episodes"),
            column("seed"),
            column("sr_pct").parse::<f64>().unwrap(),
            column("seed_sr_pct"),
            column("pl_m"),
            stdout(&out),
        )
    };
    let five = eval(&["--seed", "5"], "five.csv");
    let six = eval(&["--seed", "6"], "six.csv");
    let pooled = eval(&["--seeds", "5-6"], "pooled.csv");
    assert_ne!(
        (five.2, &five.4),
        (six.2, &six.4),
        "another seed gives other episodes"
    );
    assert_eq!((five.0.as_str(), five.1.as_str()), ("10", "5"));
    assert!(five.3.is_empty(), "one seed has no per-seed column");
    assert_eq!((pooled.0.as_str(), pooled.1.as_str()), ("20", "5-6"));
    assert!(
        (pooled.2 - (five.2 + six.2) / 2.0).abs() < 1e-9,
        "{pooled:?}"
    );
    assert_eq!(pooled.3, format!("{:.1} {:.1}", five.2, six.2));
    assert!(
        pooled
            .5
            .contains("20 test episodes per scenario pooled (10 from each of seeds 5-6)"),
        "{}",
        pooled.5
    );
    let out = bnbrl(&["eval", "--policy", "orca", "--seed", "1", "--seeds", "0-4"]);
    fails_mentioning(&out, &["--seeds", "--seed"]);
    let out = bnbrl(&["eval", "--policy", "orca", "--seeds", "4-0"]);
    fails_mentioning(&out, &["4-0", "FIRST-LAST"]);
}

#[test]
fn compare_pairs_two_evaluations_of_the_same_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let outcomes = dir.path().join("outcomes");
    for (fov, episodes) in [("270", "12"), ("120", "12"), ("150", "5")] {
        let out = bnbrl(&[
            "eval",
            "--policy",
            "orca",
            "--fov",
            fov,
            "--episodes",
            episodes,
            "--quiet",
            "--outcomes",
            outcomes.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let file = |fov: &str| outcomes.join(format!("orca_standard_fov{fov}.csv"));
    assert!(
        !outcomes.join("orca_standard_fov270.tmp").exists(),
        "written through a temp file that is renamed"
    );
    let successes = |fov: &str| {
        csv_rows(&file(fov))
            .iter()
            .filter(|r| &r[2] == "success")
            .count()
    };
    let (wide, narrow) = (successes("270"), successes("120"));
    let table = dir.path().join("pairs.csv");
    let out = bnbrl(&[
        "compare",
        file("270").to_str().unwrap(),
        file("120").to_str().unwrap(),
        "--csv",
        table.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("paired comparison on 12 shared test episodes"),
        "{text}"
    );
    let diff = 100.0 * (wide as f64 - narrow as f64) / 12.0;
    assert!(
        text.contains(&format!("SR A − B: {diff:+.1} points")),
        "{text}"
    );
    let rows = csv_rows(&table);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0][2].parse::<usize>().unwrap(), 12);
    // Different test episodes are refused, naming the counts.
    let out = bnbrl(&[
        "compare",
        file("270").to_str().unwrap(),
        file("150").to_str().unwrap(),
    ]);
    fails_mentioning(&out, &["A has 12, B 5, 5 shared", "--seeds"]);
}

#[test]
fn recorded_episode_renders_to_svg() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let out = bnbrl(&[
        "eval",
        "--policy",
        "orca",
        "--episodes",
        "2",
        "--quiet",
        "--fov",
        "180",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(rec.join("config.toml").exists() && rec.join("episodes.csv").exists());
    let episode = rec.join("episode_0001.csv");
    let svg = dir.path().join("ep.svg");
    let out = bnbrl(&[
        "render",
        episode.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
        "--at",
        "0,3",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("FoV 180"),
        "not the expected SVG"
    );
    let out = bnbrl(&[
        "render",
        episode.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
        "--at",
        "100000",
    ]);
    fails_mentioning(&out, &["past the episode"]);
}

#[test]
fn unknown_config_key_exits_nonzero_naming_key_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[sensor]\nfov_deg = 180.0\nfield_of_view = 90\n").unwrap();
    let out = bnbrl(&[
        "eval",
        "--config",
        path.to_str().unwrap(),
        "--episodes",
        "2",
    ]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("bad.toml") && err.contains("sensor.field_of_view"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn out_of_range_values_exit_nonzero_naming_key_and_range() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("[sim]\ndt = -0.1\n", "sim.dt"),
        ("[sim]\nhuman_count = -1\n", "sim.human_count"),
        ("[sensor]\nfov_deg = 361.0\n", "0 ≤ value ≤ 360"),
        ("[sim]\ndt = \"fast\"\n", "sim.dt"),
    ];
    for (i, (text, expected)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&path, text).unwrap();
        let out = bnbrl(&[
            "eval",
            "--config",
            path.to_str().unwrap(),
            "--episodes",
            "2",
        ]);
        assert!(!out.status.success(), "{text} was accepted");
        let err = stderr(&out);
        assert!(
            err.contains(&format!("bad{i}.toml")) && err.contains(expected),
            "{text}: {err}"
        );
    }
    let out = bnbrl(&["eval", "--policy", "orca", "--fov", "-5"]);
    fails_mentioning(&out, &["--fov"]);
    let out = bnbrl(&["eval", "--config", "/nonexistent/x.toml"]);
    fails_mentioning(&out, &["/nonexistent/x.toml"]);
}

#[test]
fn help_describes_every_subcommand() {
    let out = bnbrl(&["--help"]);
    assert!(out.status.success());
    let top = stdout(&out);
    for sub in [
        "train",
        "eval",
        "render",
        "plot",
        "compare",
        "average",
        "predictor",
    ] {
        assert!(top.contains(sub), "--help does not list {sub}");
        let out = bnbrl(&[sub, "--help"]);
        assert!(out.status.success(), "{sub} --help failed");
        assert!(stdout(&out).contains("Usage"), "{sub}");
    }
    assert!(stdout(&bnbrl(&["train", "--help"])).contains("--set <KEY=VALUE>"));
    let eval_help = stdout(&bnbrl(&["eval", "--help"]));
    for flag in [
        "--scenario",
        "--policy",
        "--fov",
        "--episodes",
        "--seed",
        "--csv",
        "--record",
    ] {
        assert!(eval_help.contains(flag), "eval --help lacks {flag}");
    }
}

#[test]
fn shipped_configs_all_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            bnbrl::config::Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn predictor_collect_train_eval_round_trip_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let config = predictor_config(dir.path(), 3, 1);
    let c = config.to_str().unwrap();
    // Training before collecting names the missing file.
    let out = bnbrl(&["predictor", "train", "--config", c, "--quiet"]);
    fails_mentioning(&out, &["w.bin"]);
    let out = bnbrl(&["predictor", "collect", "--config", c, "--quiet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = bnbrl(&[
        "predictor",
        "train",
        "--config",
        c,
        "--quiet",
        "--max-updates",
        "2",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = bnbrl(&["predictor", "train", "--config", c, "--quiet", "--resume"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        dir.path().join("model/model.bpk").exists()
            && dir.path().join("model/train_log.csv").exists()
    );
    let csv_path = dir.path().join("pred.csv");
    let model_dir = dir.path().join("model");
    let out = bnbrl(&[
        "predictor",
        "eval",
        "--config",
        c,
        "--models",
        model_dir.to_str().unwrap(),
        "--csv",
        csv_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("const_vel") && stdout(&out).contains("ADE"));
    let rows = csv_rows(&csv_path);
    assert_eq!(rows.len(), 2);
    assert_eq!(&rows[0][0], "const_vel");
    let out = bnbrl(&[
        "predictor",
        "eval",
        "--config",
        c,
        "--models",
        "/nonexistent/model",
    ]);
    fails_mentioning(&out, &["/nonexistent/model"]);
}

#[test]
fn ctrl_c_stops_predictor_training_with_a_checkpoint_that_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let config = predictor_config(dir.path(), 30, 50);
    let c = config.to_str().unwrap();
    assert!(
        bnbrl(&["predictor", "collect", "--config", c, "--quiet"])
            .status
            .success()
    );
    let out = interrupted_once(
        &["predictor", "train", "--config", c, "--quiet"],
        &dir.path().join("model/train_log.csv"),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("interrupted"), "{}", stdout(&out));
    let state = std::fs::read_to_string(dir.path().join("model/checkpoint/state.toml")).unwrap();
    assert!(state.contains("updates"), "{state}");
    // The checkpoint resumes (stopped again after two more updates).
    let out = bnbrl(&[
        "predictor",
        "train",
        "--config",
        c,
        "--quiet",
        "--resume",
        "--max-updates",
        "2",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
}

/// A tiny training config: few humans, a small network, constant-velocity predictions.
fn tiny_train_config(dir: &Path, kind: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let config = dir.join(format!("{kind}.toml"));
    std::fs::write(
        &config,
        format!(
            "[sim]\nhuman_count = 3\n[policy]\nkind = \"{kind}\"\n\
             [policy.net]\nhuman_hidden = 8\nhuman_embed = 8\nheads = 2\nrh_attn_dim = 8\n\
             robot_embed = 8\ngru_dim = 8\nhead_hidden = 8\nedge_dim = 8\nbelief_gru_dim = 8\n\
             [predictor]\nkind = \"const_vel\"\n\
             [train]\nenvs = 4\nrollout = 8\nminibatches = 2\nepochs = 2\nlr = 1e-3\n\
             total_steps = 128\nout_dir = \"{}\"\neval_every = 2\neval_episodes = 4\n",
            dir.join(kind).display()
        ),
    )
    .unwrap();
    config
}

#[test]
fn train_then_evaluate_the_checkpoint_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let kinds = ["gst_hh_attn", "dsrnn", "bndnn", "bnbrl", "bnbrl_plus"];
    for kind in kinds {
        let config = tiny_train_config(dir.path(), kind);
        let out = bnbrl(&["train", "--config", config.to_str().unwrap(), "--quiet"]);
        assert!(out.status.success(), "{kind}: {}", stderr(&out));
        assert!(stdout(&out).contains(" 4 updates"), "{}", stdout(&out));
        let run = dir.path().join(kind);
        for f in [
            "model.bpk",
            "config.toml",
            "checkpoint/state.bin",
            "learning_curve.svg",
        ] {
            assert!(run.join(f).exists(), "{kind}: no {f}");
        }
        let progress = csv_rows(&run.join("progress.csv"));
        assert_eq!(progress.len(), 4);
        let header = std::fs::read_to_string(run.join("progress.csv")).unwrap();
        for col in [
            "global_step",
            "sps",
            "episodic_return",
            "success_rate",
            "approx_kl",
            "clipfrac",
            "explained_variance",
            "kl_bnn",
        ] {
            assert!(header.lines().next().unwrap().contains(col), "{col}");
        }
        assert_eq!(csv_rows(&run.join("validation.csv")).len(), 2);
        if kind == "dsrnn" {
            // Resuming a finished run says so and trains nothing.
            let c = config.to_str().unwrap();
            let out = bnbrl(&["train", "--config", c, "--quiet", "--resume"]);
            assert!(out.status.success(), "{}", stderr(&out));
            assert!(
                stdout(&out).contains("nothing to train"),
                "{}",
                stdout(&out)
            );
            assert_eq!(csv_rows(&run.join("progress.csv")).len(), 4);
        }
        let csv_path = dir.path().join("eval.csv");
        let out = bnbrl(&[
            "eval",
            "--checkpoint",
            run.to_str().unwrap(),
            "--episodes",
            "6",
            "--quiet",
            "--csv",
            csv_path.to_str().unwrap(),
            "--append",
        ]);
        assert!(out.status.success(), "{kind}: {}", stderr(&out));
        assert!(stdout(&out).contains(kind), "{}", stdout(&out));
    }
    let csv_path = dir.path().join("eval.csv");
    // A Bayesian policy evaluated with 3 weight samples is labelled so.
    let out = bnbrl(&[
        "eval",
        "--checkpoint",
        dir.path().join("bnbrl_plus").to_str().unwrap(),
        "--episodes",
        "6",
        "--weights",
        "mc:3",
        "--quiet",
        "--csv",
        csv_path.to_str().unwrap(),
        "--append",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let rows = csv_rows(&csv_path);
    let labels: Vec<&str> = rows.iter().map(|r| &r[0]).collect();
    assert_eq!(labels[..5], kinds);
    assert_eq!(labels[5], "bnbrl_plus[mc:3]");
    let out = bnbrl(&["eval", "--policy", "orca", "--weights", "mc:0", "--quiet"]);
    fails_mentioning(&out, &["mc:0", "mc:N"]);

    // A checkpoint of one kind asked to be another is a clear error.
    let run = dir.path().join("gst_hh_attn");
    let out = bnbrl(&[
        "eval",
        "--checkpoint",
        run.to_str().unwrap(),
        "--policy",
        "dsrnn",
        "--quiet",
    ]);
    fails_mentioning(&out, &["gst_hh_attn", "dsrnn"]);
    // Weights that do not fit the saved config name the file and the network expected.
    std::fs::copy(dir.path().join("dsrnn/model.bpk"), run.join("model.bpk")).unwrap();
    let out = bnbrl(&["eval", "--checkpoint", run.to_str().unwrap(), "--quiet"]);
    fails_mentioning(&out, &["model.bpk", "gst_hh_attn"]);
    // Missing folders and learned policies without a checkpoint say what is expected.
    let out = bnbrl(&["eval", "--checkpoint", "/nonexistent/run", "--quiet"]);
    fails_mentioning(&out, &["config.toml"]);
    let elsewhere = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bnbrl"))
        .args(["eval", "--policy", "dsrnn", "--quiet"])
        .current_dir(elsewhere.path())
        .env("BNBRL_HOME", elsewhere.path())
        .output()
        .unwrap();
    fails_mentioning(&out, &["models/dsrnn", "BNBRL_HOME", "--checkpoint"]);
    // Resuming a folder without a checkpoint is a clear error too.
    let config = tiny_train_config(&dir.path().join("fresh"), "dsrnn");
    let out = bnbrl(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--resume",
        "--quiet",
    ]);
    fails_mentioning(&out, &["no checkpoint"]);
}

#[test]
fn ctrl_c_stops_training_with_a_checkpoint_that_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_train_config(dir.path(), "gst_hh_attn");
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("total_steps = 128", "total_steps = 10000000");
    std::fs::write(&config, text).unwrap();
    let c = config.to_str().unwrap();
    let run = dir.path().join("gst_hh_attn");
    let out = interrupted_once(
        &["train", "--config", c, "--quiet"],
        &run.join("progress.csv"),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("interrupted"), "{}", stdout(&out));
    let done = csv_rows(&run.join("progress.csv")).len();
    assert!(done > 0 && run.join("checkpoint/state.bin").exists());
    let out = bnbrl(&[
        "train",
        "--config",
        c,
        "--quiet",
        "--resume",
        "--max-updates",
        "2",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(csv_rows(&run.join("progress.csv")).len(), done + 2);
}

#[test]
fn eval_without_a_policy_evaluates_the_shipped_bnbrl_plus() {
    let out = bnbrl(&["eval", "--scenario", "blink", "--episodes", "2", "--quiet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let table = stdout(&out);
    assert!(
        table.contains("bnbrl_plus") && table.contains("blink"),
        "{table}"
    );
    // --policy picks another shipped model.
    let out = bnbrl(&["eval", "--policy", "dsrnn", "--episodes", "2", "--quiet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("dsrnn"));
}

#[test]
fn plot_draws_the_sweep_and_blink_figures_from_eval_csvs() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("sweep.csv");
    for (fov, scenario) in [("270", "blink"), ("120", "standard")] {
        let out = bnbrl(&[
            "eval",
            "--policy",
            "orca",
            "--fov",
            fov,
            "--scenario",
            scenario,
            "--episodes",
            "3",
            "--quiet",
            "--csv",
            csv.to_str().unwrap(),
            "--append",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let figures = dir.path().join("fig");
    let out = bnbrl(&[
        "plot",
        "--sweep",
        csv.to_str().unwrap(),
        "--blink",
        csv.to_str().unwrap(),
        "--out",
        figures.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    for f in ["fov_sweep.svg", "blink.svg"] {
        let svg = std::fs::read_to_string(figures.join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("orca"), "{f}");
    }
    fails_mentioning(&bnbrl(&["plot"]), &["--sweep", "--blink"]);
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "x,y\n1,2\n").unwrap();
    fails_mentioning(
        &bnbrl(&["plot", "--sweep", bad.to_str().unwrap()]),
        &["bad.csv", "not an evaluation CSV"],
    );
}

#[test]
fn plot_run_redraws_a_training_folders_learning_curve_with_its_curriculum() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/dsrnn");
    for f in ["config.toml", "progress.csv", "validation.csv"] {
        std::fs::copy(shipped.join(f), run.join(f)).unwrap();
    }
    let out = bnbrl(&["plot", "--run", run.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let svg = std::fs::read_to_string(run.join("learning_curve.svg")).unwrap();
    // The shipped DS-RNN trained with the crowd curriculum: its stages are labelled.
    for label in [
        "crowd curriculum",
        "0 humans",
        "15 humans",
        "20 humans",
        "validation",
    ] {
        assert!(svg.contains(label), "{label}");
    }
    let missing = dir.path().join("nothing");
    fails_mentioning(
        &bnbrl(&["plot", "--run", missing.to_str().unwrap()]),
        &["nothing", "bnbrl train"],
    );
}

#[test]
fn no_curriculum_or_set_trains_the_full_crowd_and_saves_the_config_without_stages() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_train_config(dir.path(), "dsrnn");
    let mut text = std::fs::read_to_string(&config).unwrap();
    text.push_str("[[train.curriculum]]\nhumans = 0\nuntil_step = 1000000\n");
    std::fs::write(&config, text).unwrap();
    let saved =
        |run: &str| std::fs::read_to_string(dir.path().join(run).join("config.toml")).unwrap();
    for (run, flag) in [
        ("staged", None),
        ("full", Some("--no-curriculum")),
        ("set", Some("--set=train.curriculum=[]")),
    ] {
        let out_dir = dir.path().join(run);
        let mut args = vec![
            "train",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--max-updates",
            "1",
            "--quiet",
        ];
        args.extend(flag);
        let out = bnbrl(&args);
        assert!(out.status.success(), "{run}: {}", stderr(&out));
    }
    assert!(saved("staged").contains("[[train.curriculum]]"));
    assert!(
        saved("full").contains("curriculum = []"),
        "{}",
        saved("full")
    );
    // `--set` gives the same run as the dedicated flag.
    assert_eq!(saved("set").replace("/set", "/full"), saved("full"));
}

#[test]
fn average_and_ensemble_combine_networks_of_one_architecture() {
    let dir = tempfile::tempdir().unwrap();
    let path = |p: &str| dir.path().join(p).to_str().unwrap().to_string();
    let config = tiny_train_config(dir.path(), "bnbrl_plus");
    for (run, seed) in [("a", "1"), ("b", "2")] {
        let out = bnbrl(&[
            "train",
            "--config",
            config.to_str().unwrap(),
            "--out",
            &path(run),
            "--seed",
            seed,
            "--quiet",
        ]);
        assert!(out.status.success(), "{run}: {}", stderr(&out));
    }
    // `bnbrl SUBCOMMAND --checkpoint RUN … REST…` for the named runs (absolute paths stay as
    // they are).
    let with_checkpoints = |subcommand: &str, runs: &[&str], rest: Vec<String>| {
        let mut args = vec![subcommand.to_string()];
        for run in runs {
            args.extend(["--checkpoint".to_string(), path(run)]);
        }
        args.extend(rest);
        bnbrl(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    // `bnbrl eval` of the named runs (several: an ensemble) on 6 episodes.
    let eval_runs = |runs: &[&str], csv: &str| {
        let rest = ["--episodes", "6", "--quiet", "--csv"].map(String::from);
        with_checkpoints("eval", runs, [rest.to_vec(), vec![path(csv)]].concat())
    };
    let eval_row = |run: &str| {
        let csv = format!("{run}.csv");
        let out = eval_runs(&[run], &csv);
        assert!(out.status.success(), "{run}: {}", stderr(&out));
        csv_rows(&dir.path().join(&csv)).remove(0)
    };
    // `bnbrl average` of the named runs into `out`.
    let average = |sources: &[&str], out: &str| {
        with_checkpoints("average", sources, vec!["--out".to_string(), path(out)])
    };
    // The mean of a network and itself is that network, bit for bit.
    let out = average(&["a", "a"], "a_a");
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("averaged 2 `bnbrl_plus` networks"),
        "{}",
        stdout(&out)
    );
    assert_eq!(eval_row("a_a"), eval_row("a"));
    let sources = std::fs::read_to_string(dir.path().join("a_a/averaged_from.toml")).unwrap();
    assert!(
        sources.contains("checkpoints = [") && sources.contains("parameters = "),
        "{sources}"
    );
    // Two different networks average into a third that evaluates.
    let out = average(&["a", "b"], "a_b");
    assert!(out.status.success(), "{}", stderr(&out));
    eval_row("a_b");
    let a = std::fs::read(dir.path().join("a/model.bpk")).unwrap();
    let ab = std::fs::read(dir.path().join("a_b/model.bpk")).unwrap();
    assert_ne!(a, ab);
    // An existing network is never overwritten; one folder, other architectures and
    // non-training folders are refused with what was expected.
    let out = average(&["a", "b"], "a");
    fails_mentioning(&out, &["model.bpk exists already"]);
    assert_eq!(std::fs::read(dir.path().join("a/model.bpk")).unwrap(), a);
    let out = average(&["a"], "x");
    fails_mentioning(&out, &["at least two"]);
    let other = tiny_train_config(&dir.path().join("other"), "gst_hh_attn");
    let out = bnbrl(&["train", "--config", other.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = average(&["a", "other/gst_hh_attn"], "y");
    fails_mentioning(&out, &["gst_hh_attn", "bnbrl_plus", "one architecture"]);
    let out = average(&["a", "/nonexistent/run"], "z");
    fails_mentioning(&out, &["/nonexistent/run", "config.toml"]);
    assert!(!dir.path().join("y").exists() && !dir.path().join("z").exists());

    // An ensemble of a network with itself acts exactly like it; its row says `[ens:2]`.
    let out = eval_runs(&["a", "a"], "ens_a_a.csv");
    assert!(out.status.success(), "{}", stderr(&out));
    let (alone, twice) = (
        eval_row("a"),
        csv_rows(&dir.path().join("ens_a_a.csv")).remove(0),
    );
    assert_eq!(&twice[0], "bnbrl_plus[ens:2]");
    assert_eq!(
        alone.iter().skip(1).collect::<Vec<_>>(),
        twice.iter().skip(1).collect::<Vec<_>>()
    );
    // Two different networks: the resolved config beside the CSV names both folders.
    let out = eval_runs(&["a", "b"], "ens_a_b.csv");
    assert!(out.status.success(), "{}", stderr(&out));
    let resolved = bnbrl::config::Config::load(
        &dir.path()
            .join("ens_a_b.configs/bnbrl_plus[ens:2]_standard_fov270.toml"),
    )
    .unwrap();
    assert_eq!(
        resolved.eval.networks,
        [dir.path().join("a"), dir.path().join("b")]
    );
    // Networks of another architecture, or a folder that is not a run, are refused.
    let out = eval_runs(&["a", "other/gst_hh_attn"], "x.csv");
    fails_mentioning(
        &out,
        &["gst_hh_attn", "bnbrl_plus", "ensemble", "one architecture"],
    );
    let out = eval_runs(&["a", "/nonexistent/run"], "x.csv");
    fails_mentioning(&out, &["/nonexistent/run", "config.toml"]);
    assert!(!dir.path().join("x.csv").exists());
}

/// The shipped models and GST weights are found from any working directory: under
/// `$BNBRL_HOME` when it is set, else in the folder the binary was built from.
#[test]
fn shipped_models_are_found_from_any_folder() {
    let elsewhere = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let run = |home: Option<&str>| {
        let csv = elsewhere.path().join(format!("{}.csv", home.is_some()));
        let mut command = Command::new(env!("CARGO_BIN_EXE_bnbrl"));
        command
            .args([
                "eval",
                "--policy",
                "gst_hh_attn",
                "--episodes",
                "3",
                "--quiet",
            ])
            .args(["--csv", csv.to_str().unwrap()])
            .current_dir(elsewhere.path())
            .env_remove("BNBRL_HOME");
        if let Some(home) = home {
            command.env("BNBRL_HOME", home);
        }
        let out = command.output().unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        csv_rows(&csv)
    };
    let built_from = run(None);
    assert_eq!(built_from.len(), 1);
    assert_eq!(built_from, run(Some(root)));
}

/// A recipe runs every stage in one invocation; `--steps` moves its end, `--fov` is refused
/// with the reason, and a stage that does not fit names the file and the stage.
#[test]
fn a_recipe_trains_its_stages_in_one_command() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_train_config(dir.path(), "gst_hh_attn");
    let base = std::fs::read_to_string(&config).unwrap();
    // 32 steps per update: stages of 2, 1 and 1 updates.
    let recipe = base
        + "[[train.stages]]\nname = \"wide\"\nuntil_step = 64\nfov_deg = 360.0\n\
           [[train.stages]]\nuntil_step = 96\nfov_deg = 270.0\nblink_envs = 2\n\
           [[train.stages]]\nname = \"last\"\nuntil_step = 128\nlr = 3e-4\n";
    std::fs::write(&config, &recipe).unwrap();
    let path = config.to_str().unwrap();
    let out = bnbrl(&["train", "--config", path, "--quiet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains(" 4 updates"), "{}", stdout(&out));
    let run = dir.path().join("gst_hh_attn");
    let stages: Vec<String> = csv_rows(&run.join("progress.csv"))
        .iter()
        .map(|r| r.iter().next_back().unwrap().to_string())
        .collect();
    assert_eq!(stages, ["wide", "wide", "2", "last"]);
    assert!(run.join("recipe.toml").exists());
    assert!(run.join("config_until_update_2.toml").exists());

    // --steps moves the last stage: two more updates on a resume.
    let out = bnbrl(&[
        "train", "--config", path, "--resume", "--steps", "192", "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(csv_rows(&run.join("progress.csv")).len(), 6);

    let out = bnbrl(&["train", "--config", path, "--fov", "120", "--quiet"]);
    fails_mentioning(&out, &["--fov 120", "3 stages", "train.stages=[]"]);
    let bad = recipe.replace("blink_envs = 2", "blink_envs = 17");
    std::fs::write(&config, bad).unwrap();
    let out = bnbrl(&["train", "--config", path, "--quiet"]);
    fails_mentioning(
        &out,
        &[path, "train.stages[1] (stage 2)", "train.blink_envs = 17"],
    );
}
