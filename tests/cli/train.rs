//! Training through the binary: a run and its checkpoint, Ctrl-C and resume, the curriculum and
//! overrides, averaging and ensembles, and recipes.

use super::*;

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
