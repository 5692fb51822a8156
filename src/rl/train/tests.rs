use std::path::Path;

use burn::prelude::*;

use super::run_folder::*;
use super::*;
use crate::config::Config;
use crate::config::PolicyKind;
use crate::test_support::tiny_config;

/// Outputs of a saved network on a fixed observation sequence (bit-exact comparison).
fn fingerprint(config: &Config, path: &Path) -> Vec<f32> {
    use crate::policy::features::FeatureBatch;
    use crate::policy::net::SeqInput;
    let device = Device::flex();
    let model = ActorCritic::load(config, path, &device).unwrap();
    let mut steps = Vec::new();
    for t in 0..3 {
        let mut o = FeatureBatch::new(2, config.sim.human_count, config.policy.kind.uses_beliefs());
        for (i, v) in o.robot.iter_mut().enumerate() {
            *v = ((i + 7 * t) as f32 * 0.7).sin();
        }
        for (i, v) in o.human.iter_mut().enumerate() {
            *v = ((i + t) as f32 * 0.3).cos();
        }
        o.mask.fill(1.0);
        o.id_seen.fill(1.0);
        o.id_seen_before.fill(1.0);
        steps.push(o);
    }
    let refs: Vec<&FeatureBatch> = steps.iter().collect();
    let input = SeqInput::from_observations(&refs, &[true; 6], &device);
    let out = model.forward(&input, Tensor::zeros([2, model.state_dim()], &device), None);
    let mut v = out.mean.into_data().try_to_vec::<f32>().unwrap();
    v.extend(out.value.into_data().try_to_vec::<f32>().unwrap());
    v.extend(model.log_std.val().into_data().try_to_vec::<f32>().unwrap());
    v
}

/// The rows of a progress.csv with the speed column (wall-clock dependent) blanked.
fn progress_without_speed(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f[2] = "";
            f.join(",")
        })
        .collect()
}

/// Asserts that a run stopped and resumed (`split`) ends with the weights of the
/// uninterrupted one (`whole`), bit for bit; returns their fingerprint. Burnpack files carry
/// random parameter ids, so what the weights compute is compared, not the files.
fn assert_same_weights(whole: &Config, split: &Config, what: &str) -> Vec<f32> {
    let a = fingerprint(whole, &whole.train.out_dir.join("model.bpk"));
    let b = fingerprint(split, &split.train.out_dir.join("model.bpk"));
    assert_eq!(a, b, "{what}: resumed weights differ");
    a
}

/// Asserts that two runs wrote the same progress.csv beyond the wall-clock speed column.
fn assert_same_progress(whole: &Config, split: &Config, what: &str) {
    let log = |c: &Config| progress_without_speed(&c.train.out_dir.join("progress.csv"));
    assert_eq!(
        log(whole),
        log(split),
        "{what}: the logs differ beyond the speed column"
    );
}

fn opts(resume: bool, max_updates: Option<usize>) -> TrainOptions<'static> {
    TrainOptions {
        progress: false,
        resume,
        max_updates,
        validate: None,
    }
}

/// Trains `config` with a validator that reports the scripted success rates in turn and
/// saves the weights it was shown as `seen_<update>.bpk` in `dir`.
fn train_with_scripted_validation(
    config: &Config,
    resume: bool,
    max_updates: Option<usize>,
    rates: &[f64],
    dir: &Path,
) {
    let mut calls = 0;
    let start = if resume {
        std::fs::read_to_string(config.train.out_dir.join("validation.csv"))
            .unwrap()
            .lines()
            .count()
            - 1
    } else {
        0
    };
    let mut validate = |_: &Config, m: &ActorCritic| -> Result<Validation> {
        let k = start + calls;
        calls += 1;
        crate::files::save_module(m, &dir.join(format!("seen_{}.bpk", k + 1)))?;
        Ok(Validation {
            success_rate: rates[k],
            collision_rate: 1.0 - rates[k],
            timeout_rate: 0.0,
            nav_time_s: None,
        })
    };
    let o = TrainOptions {
        progress: false,
        resume,
        max_updates,
        validate: Some(&mut validate),
    };
    train(config, o).unwrap();
}

fn best_record(out: &Path) -> ValidationRow {
    toml::from_str(&std::fs::read_to_string(out.join("best/validation.toml")).unwrap()).unwrap()
}

#[test]
fn keep_best_holds_the_weights_of_the_best_validation_across_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut c = tiny_config(&out, PolicyKind::GstHhAttn);
    (c.train.eval_every, c.train.keep_best) = (1, true);
    // Validation after updates 1..4: the best (0.6) comes at update 2, before the stop.
    let rates = [0.2, 0.6, 0.4, 0.5];
    train_with_scripted_validation(&c, false, Some(3), &rates, dir.path());
    assert_eq!(best_record(&out).update, 2);
    train_with_scripted_validation(&c, true, None, &rates, dir.path());
    let best = best_record(&out);
    assert_eq!((best.update, best.success_rate), (2, 0.6));
    let kept = fingerprint(&c, &out.join("best/model.bpk"));
    assert_eq!(kept, fingerprint(&c, &dir.path().join("seen_2.bpk")));
    assert_ne!(kept, fingerprint(&c, &out.join("model.bpk")));
    // best/ is a run folder eval can load: the resolved config sits beside the weights.
    let saved = Config::load(&out.join("best/config.toml")).unwrap();
    assert_eq!(saved.policy, c.policy);

    // A later, better validation replaces it; a fresh run starts the selection afresh.
    let rates = [0.1, 0.3, 0.9, 0.2];
    train_with_scripted_validation(&c, false, None, &rates, dir.path());
    assert_eq!(best_record(&out).update, 3);
    let kept = fingerprint(&c, &out.join("best/model.bpk"));
    assert_eq!(kept, fingerprint(&c, &dir.path().join("seen_3.bpk")));
}

#[test]
fn resumed_training_equals_an_uninterrupted_run() {
    for kind in [
        PolicyKind::GstHhAttn,
        PolicyKind::Dsrnn,
        PolicyKind::BnbrlPlus,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let whole = tiny_config(&dir.path().join("whole"), kind);
        let out = train(&whole, opts(false, None)).unwrap();
        assert_eq!(out.updates, 4);
        assert_eq!(out.steps_this_run, out.global_step);

        // Stopped after one update, in mid-episode with beliefs formed (bnbrl_plus): the
        // observation state must be saved, a replay of the episode does not rebuild it.
        let split = tiny_config(&dir.path().join("split"), kind);
        assert_eq!(train(&split, opts(false, Some(1))).unwrap().updates, 1);
        assert_eq!(train(&split, opts(true, None)).unwrap().updates, 4);
        let a = assert_same_weights(&whole, &split, &format!("{kind:?}"));
        let fresh = fingerprint(&whole, &dir.path().join("whole/checkpoint/model.bpk"));
        assert_eq!(a, fresh);
        assert_same_progress(&whole, &split, &format!("{kind:?}"));

        // Resuming a finished run trains nothing and leaves its weights as they were.
        let again = train(&whole, opts(true, None)).unwrap();
        assert_eq!((again.updates, again.steps_this_run), (4, 0));
        assert_eq!(fingerprint(&whole, &dir.path().join("whole/model.bpk")), a);
    }
}

/// A three-stage recipe (FoV, blink environments and learning rate change) for the tiny
/// network: 2 updates at 360°, 2 at 270° with 2 blink environments, 2 at a FoV mix.
fn tiny_recipe(out: &Path, kind: PolicyKind) -> Config {
    let mut c = tiny_config(out, kind);
    c.train.lr_anneal = true;
    c.train.overlap_rollout = true;
    let per_update = c.train.envs * c.train.rollout;
    let stage = |name: &str, updates: usize| crate::config::TrainStage {
        name: name.into(),
        until_step: updates * per_update,
        ..Default::default()
    };
    c.train.stages = vec![
        crate::config::TrainStage {
            fov_deg: Some(360.0),
            ..stage("wide", 2)
        },
        crate::config::TrainStage {
            fov_deg: Some(270.0),
            blink_envs: Some(2),
            ..stage("narrow", 4)
        },
        crate::config::TrainStage {
            env_fovs_deg: Some(vec![270.0, 120.0]),
            lr: Some(3e-4),
            ..stage("mix", 6)
        },
    ];
    c.train.total_steps = 6 * per_update;
    c.validate().unwrap();
    c
}

#[test]
fn a_recipe_interrupted_in_any_stage_resumes_to_the_uninterrupted_weights() {
    for kind in [PolicyKind::GstHhAttn, PolicyKind::BnbrlPlus] {
        let dir = tempfile::tempdir().unwrap();
        let whole = tiny_recipe(&dir.path().join("whole"), kind);
        let out = train(&whole, opts(false, None)).unwrap();
        assert_eq!((out.updates, out.updates_this_run), (6, 6));
        assert_eq!(out.stage.describe(), "mix (3/3)");
        let expected = fingerprint(&whole, &dir.path().join("whole/model.bpk"));
        // Stops after updates 1 (stage 1), 3 (stage 2) and 5 (stage 3), each resumed.
        let split = tiny_recipe(&dir.path().join("split"), kind);
        let first = train(&split, opts(false, Some(1))).unwrap();
        assert_eq!((first.updates, first.stage.label.as_str()), (1, "wide"));
        let second = train(&split, opts(true, Some(2))).unwrap();
        assert_eq!((second.updates, second.stage.label.as_str()), (3, "narrow"));
        let third = train(&split, opts(true, Some(2))).unwrap();
        assert_eq!((third.updates, third.stage.label.as_str()), (5, "mix"));
        assert_eq!(train(&split, opts(true, None)).unwrap().updates, 6);
        assert_same_weights(&whole, &split, &format!("{kind:?}"));
        assert_same_progress(&whole, &split, &format!("{kind:?}"));
        assert_eq!(
            expected,
            fingerprint(&split, &dir.path().join("split/model.bpk"))
        );
        // The log says which stage each update belongs to; recipe.toml keeps the recipe.
        let stages: Vec<String> = std::fs::read_to_string(dir.path().join("whole/progress.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.rsplit(',').next().unwrap().to_string())
            .collect();
        assert_eq!(stages, ["wide", "wide", "narrow", "narrow", "mix", "mix"]);
        let recipe = Config::load(&dir.path().join("whole/recipe.toml")).unwrap();
        assert_eq!(recipe, whole);
    }
}

/// A recipe is the hand-chained invocations it replaces: train stage 1's config, then
/// `--resume` with stage 2's config, and so on.
#[test]
fn a_recipe_gives_the_weights_of_the_hand_chained_invocations() {
    let dir = tempfile::tempdir().unwrap();
    let recipe = tiny_recipe(&dir.path().join("recipe"), PolicyKind::BnbrlPlus);
    train(&recipe, opts(false, None)).unwrap();
    let chained_dir = dir.path().join("chained");
    let mut chained = recipe.clone();
    chained.train.out_dir = chained_dir.clone();
    for i in 0..3 {
        train(&chained.stage(i), opts(i > 0, None)).unwrap();
    }
    let final_stage = chained.stage(2);
    assert_eq!(
        fingerprint(&recipe, &dir.path().join("recipe/model.bpk")),
        fingerprint(&final_stage, &chained_dir.join("model.bpk"))
    );
    // The same rows but for the stage column, which names the stage only in a recipe.
    let without_stage = |path: &Path| -> Vec<String> {
        progress_without_speed(path)
            .iter()
            .map(|l| l[..l.rfind(',').unwrap()].to_string())
            .collect()
    };
    assert_eq!(
        without_stage(&dir.path().join("recipe/progress.csv")),
        without_stage(&chained_dir.join("progress.csv")),
    );
    // The hand chain kept each earlier stage's config beside the run, as a recipe does.
    for (update, i) in [(2, 0), (4, 1)] {
        let kept = chained_dir.join(format!("config_until_update_{update}.toml"));
        assert_eq!(Config::load(&kept).unwrap(), chained.stage(i));
    }
}

/// A run trained before progress.csv had a `stage` column resumes with the column added
/// and each earlier row labelled with its stage.
#[test]
fn a_log_without_the_stage_column_gains_it_on_resume() {
    let dir = tempfile::tempdir().unwrap();
    let c = tiny_recipe(&dir.path().join("run"), PolicyKind::GstHhAttn);
    train(&c, opts(false, Some(3))).unwrap();
    let path = dir.path().join("run/progress.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let old: String = text
        .lines()
        .map(|l| format!("{}\n", &l[..l.rfind(',').unwrap()]))
        .collect();
    std::fs::write(&path, old).unwrap();
    train(&c, opts(true, Some(1))).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let labels: Vec<&str> = text
        .lines()
        .map(|l| l.rsplit(',').next().unwrap())
        .collect();
    assert_eq!(labels, ["stage", "wide", "wide", "narrow", "narrow"]);
}

#[test]
fn resumed_training_with_the_gst_predictor_equals_an_uninterrupted_run() {
    // With the GST predictor, whose kept steps (`predict_next`) are live during every
    // rollout and absent when a resumed run starts (both runs drop them at rollout
    // starts). 20 humans, so the compacted widths vary from call to call.
    let dir = tempfile::tempdir().unwrap();
    let config = |name: &str| {
        let mut c = tiny_config(&dir.path().join(name), PolicyKind::GstHhAttn);
        c.predictor = crate::config::PredictorConfig::default();
        c.sim.human_count = 20;
        c.train.rollout = 10;
        c.train.total_steps = 4 * 10 * 12;
        c
    };
    let whole = config("whole");
    assert_eq!(train(&whole, opts(false, None)).unwrap().updates, 12);
    let split = config("split");
    assert_eq!(train(&split, opts(false, Some(6))).unwrap().updates, 6);
    assert_eq!(train(&split, opts(true, None)).unwrap().updates, 12);
    assert_same_weights(&whole, &split, "GST predictor");
}

#[test]
fn overlapped_rollouts_resume_exactly_and_are_saved_with_the_checkpoint() {
    for kind in [PolicyKind::GstHhAttn, PolicyKind::BnbrlPlus] {
        let dir = tempfile::tempdir().unwrap();
        let mut whole = tiny_config(&dir.path().join("whole"), kind);
        whole.train.overlap_rollout = true;
        assert_eq!(train(&whole, opts(false, None)).unwrap().updates, 4);

        let mut split = tiny_config(&dir.path().join("split"), kind);
        split.train.overlap_rollout = true;
        assert_eq!(train(&split, opts(false, Some(2))).unwrap().updates, 2);
        let ahead = dir.path().join("split/checkpoint/rollout_ahead.bin");
        assert!(
            ahead.exists(),
            "a stopped overlapped run keeps its next rollout"
        );
        assert_eq!(train(&split, opts(true, None)).unwrap().updates, 4);
        assert!(!ahead.exists(), "a finished run has no rollout ahead");
        let what = format!("{kind:?}, overlapped");
        assert_same_weights(&whole, &split, &what);
        assert_same_progress(&whole, &split, &what);
    }
}

#[test]
fn overlap_trains_later_updates_on_rollouts_acted_one_update_earlier() {
    let dir = tempfile::tempdir().unwrap();
    let sync = tiny_config(&dir.path().join("sync"), PolicyKind::GstHhAttn);
    let mut lagged = tiny_config(&dir.path().join("lagged"), PolicyKind::GstHhAttn);
    lagged.train.overlap_rollout = true;
    let weights = |c: &Config| fingerprint(c, &c.train.out_dir.join("model.bpk"));
    // The first update trains on rollout 0, acted by the initial weights, either way.
    train(&sync, opts(false, Some(1))).unwrap();
    train(&lagged, opts(false, Some(1))).unwrap();
    assert_eq!(weights(&sync), weights(&lagged));
    // Rollout 1 was acted by the initial weights instead of the updated ones.
    train(&sync, opts(true, Some(1))).unwrap();
    train(&lagged, opts(true, Some(1))).unwrap();
    assert_ne!(weights(&sync), weights(&lagged));
    // Rollout 2, collected during update 1, waits in the checkpoint for update 2.
    let ahead = load_rollout_ahead(
        &lagged.train.out_dir.join("checkpoint/rollout_ahead.bin"),
        2,
    )
    .unwrap()
    .expect("rollout 2 was collected ahead");
    assert_eq!(ahead.steps, lagged.train.rollout);
}

#[test]
fn resuming_with_more_steps_records_the_new_config_and_keeps_the_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny_config(&dir.path().join("run"), PolicyKind::GstHhAttn);
    train(&config, opts(false, None)).unwrap();
    let run = dir.path().join("run");
    let before = std::fs::read_to_string(run.join("config.toml")).unwrap();
    // Same config: nothing is rewritten or kept.
    train(&config, opts(true, None)).unwrap();
    assert_eq!(
        std::fs::read_to_string(run.join("config.toml")).unwrap(),
        before
    );
    assert!(!run.join("config_until_update_4.toml").exists());
    config.train.total_steps *= 2;
    assert_eq!(train(&config, opts(true, None)).unwrap().updates, 8);
    assert_eq!(Config::load(&run.join("config.toml")).unwrap(), config);
    assert_eq!(
        std::fs::read_to_string(run.join("config_until_update_4.toml")).unwrap(),
        before
    );
}

#[test]
fn a_curriculum_changes_the_crowd_mid_run_and_resumes_exactly() {
    use crate::config::CurriculumStage;
    let dir = tempfile::tempdir().unwrap();
    let with_stage = |out: &str| {
        let mut c = tiny_config(&dir.path().join(out), PolicyKind::GstHhAttn);
        // 24 steps per update: updates 0 and 1 start episodes with one human.
        c.train.curriculum = vec![CurriculumStage {
            humans: 1,
            until_step: 48,
        }];
        c
    };
    let whole = with_stage("whole");
    train(&whole, opts(false, None)).unwrap();
    let split = with_stage("split");
    train(&split, opts(false, Some(2))).unwrap();
    train(&split, opts(true, None)).unwrap();
    let a = assert_same_weights(&whole, &split, "curriculum");
    let plain = tiny_config(&dir.path().join("plain"), PolicyKind::GstHhAttn);
    train(&plain, opts(false, None)).unwrap();
    assert_ne!(
        a,
        fingerprint(&plain, &dir.path().join("plain/model.bpk")),
        "the curriculum's smaller crowd changed nothing"
    );
}

#[test]
fn a_checkpoint_without_its_observation_state_or_with_a_damaged_state_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let c = tiny_config(&dir.path().join("run"), PolicyKind::GstHhAttn);
    train(&c, opts(false, Some(1))).unwrap();
    let paths = RunPaths::new(&c.train.out_dir);
    let observer = std::fs::read(&paths.checkpoint_observer).unwrap();
    std::fs::remove_file(&paths.checkpoint_observer).unwrap();
    let err = format!("{:#}", train(&c, opts(true, None)).unwrap_err());
    assert!(
        err.contains("observer.bin") && err.contains("missing"),
        "{err}"
    );
    std::fs::write(&paths.checkpoint_observer, observer).unwrap();
    let state = std::fs::read(&paths.checkpoint_state).unwrap();
    std::fs::write(&paths.checkpoint_state, &state[..5]).unwrap();
    let err = format!("{:#}", train(&c, opts(true, None)).unwrap_err());
    assert!(
        err.contains("state.bin") && err.contains("not a training state"),
        "{err}"
    );
    std::fs::write(&paths.checkpoint_state, state).unwrap();
    assert_eq!(train(&c, opts(true, None)).unwrap().updates, 4);
}

#[test]
fn a_run_with_the_shield_in_the_loop_resumes_exactly_and_reports_its_work() {
    let dir = tempfile::tempdir().unwrap();
    let config = |name: &str| {
        let mut c = tiny_config(&dir.path().join(name), PolicyKind::BnbrlPlus);
        c.sim.human_count = 12;
        c.shield.enabled = name != "plain";
        c
    };
    let whole = config("whole");
    let out = train(&whole, opts(false, None)).unwrap();
    let work = out.shield.expect("the shield's work is reported");
    assert_eq!(work.commands, out.steps_this_run);
    assert!(work.tally.changed_steps > 0, "{work:?}");
    let split = config("split");
    assert_eq!(train(&split, opts(false, Some(2))).unwrap().updates, 2);
    assert_eq!(train(&split, opts(true, None)).unwrap().updates, 4);
    assert_same_weights(&whole, &split, "shield in the loop");
    assert_same_progress(&whole, &split, "shield in the loop");
    // The shield changes what the worlds execute, so the run differs from an unshielded one.
    let plain = config("plain");
    assert_eq!(train(&plain, opts(false, None)).unwrap().shield, None);
    let a = fingerprint(&whole, &whole.train.out_dir.join("model.bpk"));
    let b = fingerprint(&plain, &plain.train.out_dir.join("model.bpk"));
    assert_ne!(a, b);
}

#[test]
fn the_orca_policy_cannot_be_trained_and_a_changed_config_cannot_resume() {
    let dir = tempfile::tempdir().unwrap();
    let c = tiny_config(dir.path(), PolicyKind::Orca);
    let err = train(&c, opts(false, None)).unwrap_err().to_string();
    assert!(err.contains("orca"), "{err}");
    let c = tiny_config(dir.path(), PolicyKind::Dsrnn);
    train(&c, opts(false, Some(1))).unwrap();
    let mut other = c.clone();
    other.policy.net.gru_dim = Some(16);
    let err = train(&other, opts(true, None)).unwrap_err().to_string();
    assert!(err.contains("differs"), "{err}");
}

#[test]
fn resuming_with_another_seed_names_the_seed_the_run_was_trained_with() {
    let dir = tempfile::tempdir().unwrap();
    let c = tiny_config(dir.path(), PolicyKind::Dsrnn);
    train(&c, opts(false, Some(1))).unwrap();
    let mut other = c.clone();
    other.train.seed = c.train.seed + 1;
    let err = format!("{:#}", train(&other, opts(true, None)).unwrap_err());
    let expected = format!("resume with `--seed {}`", c.train.seed);
    assert!(err.contains(&expected), "{err}");
    assert!(
        err.contains(&format!("train.seed is {}", other.train.seed)),
        "{err}"
    );
    // The same seed still resumes.
    assert_eq!(train(&c, opts(true, None)).unwrap().updates, 4);
}
