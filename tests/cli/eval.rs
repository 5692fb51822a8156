//! Evaluation through the binary: the CSV row and its metrics, the shield, blink and the stress
//! scenarios, thread counts, pooled seeds, paired comparison, and the shipped models.

use super::*;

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
    // The difference of drops: A = 120° against A0 = 270°, B = B0 = 270° (no change), so it is
    // A's own drop; its row needs a file of its own header.
    let drops = dir.path().join("drops.csv");
    let against = |csv: &Path| {
        bnbrl(&[
            "compare",
            file("120").to_str().unwrap(),
            file("270").to_str().unwrap(),
            "--against",
            file("270").to_str().unwrap(),
            file("270").to_str().unwrap(),
            "--csv",
            csv.to_str().unwrap(),
        ])
    };
    let out = against(&drops);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let drop = 100.0 * (narrow as f64 - wide as f64) / 12.0;
    assert!(
        text.contains(&format!("(A − A0) − (B − B0): {drop:+.1} points")),
        "{text}"
    );
    let rows = csv_rows(&drops);
    assert_eq!(rows.len(), 1);
    assert!((rows[0][7].parse::<f64>().unwrap() - drop).abs() < 1e-9);
    fails_mentioning(&against(&table), &["drop comparison header", "pairs.csv"]);
    let out = bnbrl(&[
        "compare",
        file("270").to_str().unwrap(),
        file("270").to_str().unwrap(),
        "--against",
        file("270").to_str().unwrap(),
        file("150").to_str().unwrap(),
    ]);
    fails_mentioning(&out, &["12 and 5, 5 shared", "orca_standard_fov150.csv"]);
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
