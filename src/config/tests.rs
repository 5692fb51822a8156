use std::path::PathBuf;

use super::*;

fn parse_err(text: &str) -> String {
    let config = Config::parse(text, "test.toml");
    match config {
        Err(e) => e.to_string(),
        Ok(c) => match c.validate() {
            Err(v) => v.with_origin("test.toml").to_string(),
            Ok(()) => panic!("expected an error for {text:?}"),
        },
    }
}

#[test]
fn empty_file_gives_spec_defaults() {
    let c = Config::parse("", "x").unwrap();
    assert_eq!(c, Config::default());
    assert_eq!(c.sim.max_steps(), 200);
    assert_eq!(c.sim.goal_change_interval_steps(), Some(20));
    assert!((c.sim.circle_radius - 8.485_281_374).abs() < 1e-6);
    c.validate().unwrap();
}

#[test]
fn shipped_default_config_equals_built_in_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/default.toml");
    assert_eq!(Config::load(&path).unwrap(), Config::default());
}

/// A config file in a fresh temporary folder (removed when the returned guard drops).
fn write_temp_config(text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("config.toml");
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

fn set(flag: &str) -> KeyOverride {
    flag.parse().unwrap()
}

#[test]
fn missing_file_is_named_with_its_reason_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bnbrl_no_such_config.toml");
    let err = Config::load(&path).unwrap_err();
    // How main prints it: the error with its cause chain.
    let printed = format!("{:#}", anyhow::Error::from(err));
    assert!(printed.contains("bnbrl_no_such_config.toml"), "{printed}");
    assert_eq!(printed.matches("os error").count(), 1, "{printed}");
}

#[test]
fn set_overrides_replace_file_values_and_fill_omitted_tables() {
    let (_dir, path) = write_temp_config(
        "[sensor]\nfov_deg = 270.0\n[train]\nblink_envs = 10\nenv_fovs_deg = [270.0, 120.0]\n",
    );
    let c = Config::load_with_overrides(
        &path,
        &[
            set("train.blink_envs=0"),
            set("train.env_fovs_deg=[]"),
            set("sensor.fov_deg = 120"),
            set("policy.bayes.eval_weights=mc:4"),
            set("sim.human_count=5"),
        ],
    )
    .unwrap();
    assert_eq!(c.train.blink_envs, 0);
    assert!(c.train.env_fovs_deg.is_empty());
    assert_eq!(c.sensor.fov_deg, 120.0);
    assert_eq!(c.policy.bayes.eval_weights, EvalWeights::MonteCarlo(4));
    assert_eq!(c.sim.human_count, 5);
    // Everything not overridden is the file's (or the default).
    assert_eq!(c.train.lr, Config::default().train.lr);
    assert_eq!(
        Config::load_with_overrides(&path, &[]).unwrap(),
        Config::load(&path).unwrap()
    );
}

#[test]
fn set_overrides_with_unknown_keys_or_wrong_types_name_the_flag() {
    let (_dir, path) = write_temp_config("[train]\nlr = 3e-4\n");
    let err = |flag: &str| {
        Config::load_with_overrides(&path, &[set(flag)])
            .unwrap_err()
            .to_string()
    };
    let unknown = err("train.blnk_envs=0");
    assert!(unknown.contains("--set train.blnk_envs=0"), "{unknown}");
    assert!(unknown.contains("unknown field `blnk_envs`"), "{unknown}");
    let wrong_type = err("train.blink_envs=many");
    assert!(wrong_type.contains("train.blink_envs"), "{wrong_type}");
    let not_a_table = err("train.lr.max=1");
    assert!(
        not_a_table.contains("`train.lr` is a float, not a table"),
        "{not_a_table}"
    );
    for bad in ["train.lr", "=3", "train..lr=1", "train lr=1"] {
        let e = bad.parse::<KeyOverride>().unwrap_err();
        assert!(e.contains(bad), "{e}");
    }
}

#[test]
fn unknown_key_is_named_with_its_table() {
    let msg = parse_err("[sensor]\nfovv = 120\n");
    assert!(msg.contains("test.toml"), "{msg}");
    assert!(msg.contains("sensor.fovv"), "{msg}");
    assert!(msg.contains("unknown field"), "{msg}");
}

#[test]
fn wrong_type_is_named() {
    let msg = parse_err("[sim]\ndt = \"fast\"\n");
    assert!(msg.contains("sim.dt"), "{msg}");
    assert!(msg.contains("line 2"), "{msg}");
}

#[test]
fn negative_human_count_is_rejected_with_the_key() {
    let msg = parse_err("[sim]\nhuman_count = -3\n");
    assert!(msg.contains("sim.human_count"), "{msg}");
    assert!(msg.contains("whole number ≥ 0"), "{msg}");
}

#[test]
fn out_of_range_values_name_key_and_range() {
    let msg = parse_err("[sensor]\nfov_deg = 400.0\n");
    assert!(msg.contains("sensor.fov_deg = 400"), "{msg}");
    assert!(msg.contains("0 ≤ value ≤ 360"), "{msg}");
    let msg = parse_err("[sim]\ndt = 0.0\n");
    assert!(msg.contains("sim.dt = 0"), "{msg}");
    let msg = parse_err("[blink]\nperiod_s = 1.0\nblind_s = 2.0\n");
    assert!(msg.contains("blink.blind_s"), "{msg}");
    let msg = parse_err("[sim]\nhuman_radius_min = 0.5\nhuman_radius_max = 0.4\n");
    assert!(msg.contains("sim.human_radius_max"), "{msg}");
    let msg = parse_err("[predictor]\nparallel_parts = 0\n");
    assert!(msg.contains("predictor.parallel_parts = 0"), "{msg}");
    let msg = parse_err("[train]\nreward_scale = 0.0\n");
    assert!(msg.contains("train.reward_scale = 0"), "{msg}");
    let msg = parse_err("[train]\nenvs = 4\nminibatches = 2\nblink_envs = 5\n");
    assert!(msg.contains("train.blink_envs = 5"), "{msg}");
    assert!(msg.contains("0 ≤ value ≤ 4"), "{msg}");
    let msg = parse_err("[train]\nenv_fovs_deg = [270.0, 400.0]\n");
    assert!(msg.contains("train.env_fovs_deg = 400"), "{msg}");
    let msg = parse_err("[train]\nkeep_best = true\neval_every = 0\n");
    assert!(msg.contains("train.keep_best = true"), "{msg}");
    assert!(msg.contains("train.eval_every = 0"), "{msg}");
    let msg = parse_err("[train]\ngrad_clip = \"layerwise\"\n");
    assert!(msg.contains("train.grad_clip"), "{msg}");
    let msg = parse_err("[eval]\nseed_count = 0\n");
    assert!(msg.contains("eval.seed_count = 0"), "{msg}");
    let msg = parse_err("[shield]\nhorizon_s = 0.0\n");
    assert!(msg.contains("shield.horizon_s = 0"), "{msg}");
    assert!(msg.contains("0 < value ≤ 60"), "{msg}");
    let msg = parse_err("[shield]\nmargin_m = -0.1\n");
    assert!(msg.contains("shield.margin_m = -0.1"), "{msg}");
    let msg = parse_err("[shield]\nbelief_growth_m_per_s = 20.0\n");
    assert!(msg.contains("shield.belief_growth_m_per_s = 20"), "{msg}");
    let msg = parse_err("[shield]\nhorizon = 2.0\n");
    assert!(msg.contains("horizon"), "{msg}");
    // TOML integers stop at i64::MAX; a seed range past u64::MAX can only be built in code.
    let mut c = Config::default();
    c.eval.seed = u64::MAX;
    c.eval.seed_count = 2;
    assert_eq!(c.validate().unwrap_err().key, "eval.seed");
}

#[test]
fn fov_bounds_are_inclusive() {
    for fov in [0.0, 360.0] {
        let mut c = Config::default();
        c.sensor.fov_deg = fov;
        c.validate().unwrap();
    }
}

#[test]
fn unknown_policy_kind_lists_the_known_ones() {
    let msg = parse_err("[policy]\nkind = \"teleport\"\n");
    assert!(msg.contains("policy.kind"), "{msg}");
    assert!(msg.contains("orca"), "{msg}");
}

#[test]
fn resolved_config_round_trips_through_toml() {
    let mut c = Config::default();
    c.sensor.fov_deg = 123.0;
    c.eval.scenario = Scenario::Blink;
    let back = Config::parse(&c.to_toml(), "round-trip").unwrap();
    assert_eq!(back, c);
}

#[test]
fn curriculum_stages_pick_the_crowd_by_global_step_and_round_trip() {
    let text = "[train]\n[[train.curriculum]]\nhumans = 0\nuntil_step = 1000\n\
                [[train.curriculum]]\nhumans = 5\nuntil_step = 3000\n";
    let c = Config::parse(text, "x").unwrap();
    c.validate().unwrap();
    let t = &c.train;
    assert_eq!(t.crowd_size(0, 20), 0);
    assert_eq!(t.crowd_size(999, 20), 0);
    assert_eq!(t.crowd_size(1000, 20), 5);
    assert_eq!(t.crowd_size(2999, 20), 5);
    assert_eq!(t.crowd_size(3000, 20), 20);
    assert_eq!(Config::default().train.crowd_size(0, 20), 20);
    assert_eq!(Config::parse(&c.to_toml(), "round-trip").unwrap(), c);
}

#[test]
fn bad_curriculum_stages_are_named() {
    let stage =
        |h: usize, u: usize| format!("[[train.curriculum]]\nhumans = {h}\nuntil_step = {u}\n");
    let msg = parse_err(&stage(21, 100));
    assert!(msg.contains("train.curriculum.humans"), "{msg}");
    let msg = parse_err(&(stage(0, 100) + &stage(5, 100)));
    assert!(msg.contains("train.curriculum.until_step"), "{msg}");
    let msg = parse_err("[[train.curriculum]]\nhumans = 3\nuntil = 100\n");
    assert!(msg.contains("until"), "{msg}");
}
