//! What bad input gets: unknown keys and out-of-range values name the file, key and range; the
//! help describes every subcommand; every shipped config loads.

use super::*;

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
