//! Figures and recordings through the binary: rendering a recorded episode, the sweep and blink
//! plots, and a training folder's learning curve.

use super::*;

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
