//! The predictor's commands through the binary: collect, train, evaluate, and Ctrl-C.

use super::*;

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
