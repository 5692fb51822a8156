use super::*;
use crate::config::NetConfig;
use crate::nn::tensor;
use crate::policy::features::{BELIEF_FEATURES, FeatureBatch};

fn obs(envs: usize, humans: usize, salt: f32) -> FeatureBatch {
    let mut o = FeatureBatch::new(envs, humans, true);
    for (i, v) in o.robot.iter_mut().enumerate() {
        *v = (i as f32 * 0.3 + salt).sin();
    }
    for (i, v) in o.human.iter_mut().enumerate() {
        *v = (i as f32 * 0.11 + salt).cos() * 3.0;
    }
    for (i, v) in o.id_position.iter_mut().enumerate() {
        *v = (i as f32 * 0.17 + salt).sin() * 2.0;
    }
    for (i, v) in o.belief.iter_mut().enumerate() {
        *v = (i as f32 * 0.23 + salt).sin() * 2.0;
    }
    o.mask.fill(1.0);
    o.id_seen.fill(1.0);
    o.id_seen_before.fill(1.0);
    o.belief_mask.fill(1.0);
    o
}

const ALL_KINDS: [PolicyKind; 5] = [
    PolicyKind::GstHhAttn,
    PolicyKind::Dsrnn,
    PolicyKind::Bndnn,
    PolicyKind::Bnbrl,
    PolicyKind::BnbrlPlus,
];

fn run(model: &ActorCritic, steps: &[FeatureBatch], device: &Device) -> Vec<f32> {
    run_with(model, steps, None, device)
}

fn run_with(
    model: &ActorCritic,
    steps: &[FeatureBatch],
    noise: Option<&WeightNoise>,
    device: &Device,
) -> Vec<f32> {
    let refs: Vec<&FeatureBatch> = steps.iter().collect();
    let b = steps[0].envs;
    let input = SeqInput::from_observations(&refs, &vec![true; steps.len() * b], device);
    let noise = noise.map(|n| model.upload_noise(n, device));
    let state = Tensor::zeros([b, model.state_dim()], device);
    let out = model.forward(&input, state, noise.as_ref());
    let mut v = out.mean.into_data().try_to_vec::<f32>().unwrap();
    v.extend(out.value.into_data().try_to_vec::<f32>().unwrap());
    v
}

fn close(a: &[f32], b: &[f32]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
}

#[test]
fn a_masked_human_changes_nothing() {
    let device = Device::flex();
    device.seed(3);
    let w = NetConfig::default().widths();
    for kind in [PolicyKind::GstHhAttn, PolicyKind::Dsrnn] {
        let model = ActorCritic::new(kind, &w, 0.0, -5.0, 4, &device);
        let mut a = obs(2, 4, 0.0);
        a.mask[3] = 0.0;
        a.id_seen[3] = 0.0;
        let mut b = a.clone();
        for v in &mut b.human[3 * HUMAN_FEATURES..4 * HUMAN_FEATURES] {
            *v += 7.0;
        }
        b.id_position[6] += 4.0;
        let (ra, rb) = (
            run(&model, &[a.clone()], &device),
            run(&model, &[b], &device),
        );
        assert!(close(&ra, &rb), "{kind:?}: masked slot leaked");
        // …while a detected human does matter.
        let mut c = a.clone();
        for v in &mut c.human[..HUMAN_FEATURES] {
            *v += 1.0;
        }
        c.id_position[0] += 1.0;
        assert!(!close(&ra, &run(&model, &[c], &device)), "{kind:?}");
    }
}

#[test]
fn squashed_means_stay_inside_the_speed_disc_and_keep_their_direction() {
    let device = Device::flex();
    let m = tensor(vec![3.0, 4.0, 0.03, -0.04, 0.0, 0.0], [3, 2], &device);
    let out = squash_radially(m, 1.0)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let t5 = 5.0f32.tanh();
    assert!(close(&out[..2], &[0.6 * t5, 0.8 * t5]), "{out:?}");
    // ‖m‖ = 0.05: tanh(0.05) / 0.05 = 0.99917.
    assert!(
        close(&out[2..4], &[0.03 * 0.99917, -0.04 * 0.99917]),
        "{out:?}"
    );
    assert_eq!(&out[4..], &[0.0, 0.0]);
    let big = tensor(vec![40.0, -30.0], [1, 2], &device);
    let out = squash_radially(big, 2.0)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!((out[0].hypot(out[1]) - 2.0).abs() < 1e-5 && out[0] > 0.0 && out[1] < 0.0);
}

#[test]
fn a_mean_bound_squashes_the_network_means_and_leaves_values_alone() {
    let device = Device::flex();
    device.seed(9);
    let w = NetConfig::default().widths();
    let free = ActorCritic::new(PolicyKind::GstHhAttn, &w, 0.0, -5.0, 3, &device);
    let bounded = free.clone().with_mean_bound(0.05);
    let steps = [obs(2, 3, 0.5)];
    let (a, b) = (run(&free, &steps, &device), run(&bounded, &steps, &device));
    let expected = squash_radially(tensor(a[..4].to_vec(), [2, 2], &device), 0.05)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(close(&b[..4], &expected), "{b:?} vs {expected:?}");
    assert!(b[..4].chunks(2).all(|m| m[0].hypot(m[1]) < 0.05));
    assert!(close(&a[4..], &b[4..]), "values changed");
}

#[test]
fn a_sequence_equals_its_steps_run_one_by_one_with_resets() {
    let device = Device::flex();
    device.seed(5);
    let w = NetConfig::default().widths();
    for kind in ALL_KINDS {
        let model = ActorCritic::new(kind, &w, 0.0, -5.0, 3, &device);
        let steps = [obs(2, 3, 0.0), obs(2, 3, 1.0), obs(2, 3, 2.0)];
        // Env 1 starts a new episode at step 2.
        let continuing = [true, true, true, true, true, false];
        let refs: Vec<&FeatureBatch> = steps.iter().collect();
        let whole = model.forward(
            &SeqInput::from_observations(&refs, &continuing, &device),
            Tensor::zeros([2, model.state_dim()], &device),
            None,
        );
        let whole_mean = whole.mean.into_data().try_to_vec::<f32>().unwrap();
        let mut state = Tensor::zeros([2, model.state_dim()], &device);
        for (t, s) in steps.iter().enumerate() {
            let out = model.forward(
                &SeqInput::from_observations(&[s], &continuing[t * 2..t * 2 + 2], &device),
                state,
                None,
            );
            let m = out.mean.into_data().try_to_vec::<f32>().unwrap();
            assert!(
                close(&m, &whole_mean[t * 4..t * 4 + 4]),
                "{kind:?} step {t}"
            );
            state = out.state;
        }
        // The reset env's last step equals a fresh start on that observation.
        let fresh = model.forward(
            &SeqInput::from_observations(&[&steps[2]], &[true, true], &device),
            Tensor::zeros([2, model.state_dim()], &device),
            None,
        );
        let f = fresh.mean.into_data().try_to_vec::<f32>().unwrap();
        assert!(close(&f[2..4], &whole_mean[10..12]), "{kind:?} reset");
    }
}

#[test]
fn cutting_the_always_masked_slots_changes_no_output() {
    let device = Device::flex();
    device.seed(9);
    let w = NetConfig::default().widths();
    let model = ActorCritic::new(PolicyKind::GstHhAttn, &w, 0.0, -5.0, 5, &device);
    let mut steps = [obs(3, 5, 0.0), obs(3, 5, 1.0)];
    // At most 3 detected humans anywhere: slots 3 and 4 are masked in every row.
    for o in &mut steps {
        for row in 0..3 {
            for slot in 0..5 {
                let detected = slot < 3 - row % 2;
                o.mask[row * 5 + slot] = if detected { 1.0 } else { 0.0 };
            }
        }
    }
    let refs: Vec<&FeatureBatch> = steps.iter().collect();
    let continuing = [true; 6];
    let cut = SeqInput::from_observations(&refs, &continuing, &device);
    assert_eq!(cut.human.dims(), [6, 3, HUMAN_FEATURES]);
    let full = SeqInput::build(&refs, &continuing, &device, false);
    let zeros = || Tensor::zeros([3, model.state_dim()], &device);
    let a = model
        .forward(&cut, zeros(), None)
        .mean
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let b = model
        .forward(&full, zeros(), None)
        .mean
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(close(&a, &b), "{a:?} vs {b:?}");
}

#[test]
fn paper_preset_has_the_reference_scale() {
    let device = Device::flex();
    let cfg = NetConfig {
        preset: crate::config::NetPreset::Paper,
        ..NetConfig::default()
    };
    let n = parameter_count(&ActorCritic::new(
        PolicyKind::GstHhAttn,
        &cfg.widths(),
        0.0,
        -5.0,
        20,
        &device,
    ));
    assert!((1_500_000..3_500_000).contains(&n), "{n}");
}

#[test]
fn a_masked_belief_changes_nothing_in_the_attention_kinds() {
    let device = Device::flex();
    device.seed(4);
    let w = NetConfig::default().widths();
    for kind in [PolicyKind::Bndnn, PolicyKind::BnbrlPlus] {
        let model = ActorCritic::new(kind, &w, 0.0, -3.0, 4, &device);
        let noise = model.draw_weight_noise(&mut crate::sim::seeds::rng_from(1, 1));
        // The last belief slot is empty in both rows (so it is also cut away).
        let mut a = obs(2, 4, 0.0);
        a.belief_mask[3] = 0.0;
        a.belief_mask[7] = 0.0;
        let mut b = a.clone();
        for v in &mut b.belief[3 * BELIEF_FEATURES..4 * BELIEF_FEATURES] {
            *v += 5.0;
        }
        let ra = run_with(&model, &[a.clone()], noise.as_ref(), &device);
        let rb = run_with(&model, &[b], noise.as_ref(), &device);
        assert!(close(&ra, &rb), "{kind:?}: masked belief leaked");
        let mut c = a.clone();
        for v in &mut c.belief[..BELIEF_FEATURES] {
            *v += 1.0;
        }
        assert!(
            !close(&ra, &run_with(&model, &[c], noise.as_ref(), &device)),
            "{kind:?}: a present belief must matter"
        );
    }
}

#[test]
fn bayesian_kinds_act_on_their_mean_weights_without_noise_and_differ_under_a_sample() {
    let device = Device::flex();
    device.seed(6);
    let w = NetConfig::default().widths();
    for kind in [PolicyKind::Bnbrl, PolicyKind::BnbrlPlus] {
        let model = ActorCritic::new(kind, &w, 0.0, -1.0, 3, &device);
        assert!(model.is_bayesian());
        let o = [obs(2, 3, 0.5)];
        let sample = model
            .draw_weight_noise(&mut crate::sim::seeds::rng_from(2, 0))
            .unwrap();
        let zero = WeightNoise {
            layers: sample
                .layers
                .iter()
                .map(|(w, b)| (vec![0.0; w.len()], vec![0.0; b.len()]))
                .collect(),
        };
        let mean = run(&model, &o, &device);
        assert!(close(&mean, &run_with(&model, &o, Some(&zero), &device)));
        let sampled = run_with(&model, &o, Some(&sample), &device);
        assert!(!close(&mean, &sampled), "{kind:?}");
        assert_eq!(sampled, run_with(&model, &o, Some(&sample), &device));
    }
    let bndnn = ActorCritic::new(PolicyKind::Bndnn, &w, 0.0, -1.0, 3, &device);
    assert!(!bndnn.is_bayesian());
    assert!(
        bndnn
            .draw_weight_noise(&mut crate::sim::seeds::rng_from(2, 0))
            .is_none()
    );
}

/// Every float parameter's values, in visiting order.
fn parameter_values(model: &ActorCritic) -> Vec<Vec<f32>> {
    struct Values(Vec<Vec<f32>>);
    impl burn::module::ModuleVisitor for Values {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0
                .push(param.val().into_data().try_to_vec::<f32>().unwrap());
        }
    }
    let mut v = Values(Vec::new());
    model.visit(&mut v);
    v.0
}

#[test]
fn weight_files_from_before_the_core_enum_load_exactly_and_resave_in_the_current_paths() {
    let device = Device::flex();
    for kind in ["gst_hh_attn", "dsrnn", "bnbrl_plus"] {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(kind);
        let config = crate::config::Config::load(&dir.join("config.toml")).unwrap();
        let old_file = dir.join("model.bpk");
        let old_names = burn_pack::Reader::from_file(&old_file)
            .unwrap()
            .tensor_names()
            .len();
        assert!(
            burn_pack::Reader::from_file(&old_file)
                .unwrap()
                .tensor_names()
                .iter()
                .any(|n| n.starts_with("hh_attn.") || n.starts_with("dsrnn.")),
            "{kind}: the shipped file is in the old layout (else this test tests nothing)"
        );
        let model = ActorCritic::load(&config, &old_file, &device).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let new_file = tmp.path().join("model.bpk");
        crate::files::save_module(&model, &new_file).unwrap();
        let reader = burn_pack::Reader::from_file(&new_file).unwrap();
        let names = reader.tensor_names();
        assert_eq!(names.len(), old_names, "{kind}");
        assert!(
            names
                .iter()
                .all(|n| !n.starts_with("hh_attn.") && !n.starts_with("dsrnn."))
        );
        assert!(names.iter().any(|n| n.starts_with("core.")), "{names:?}");
        let reloaded = ActorCritic::load(&config, &new_file, &device).unwrap();
        let (a, b) = (parameter_values(&model), parameter_values(&reloaded));
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert!(
                x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
                "{kind}: a tensor changed"
            );
        }
        // And the fresh network it loaded into was overwritten, not kept.
        let fresh = parameter_values(&ActorCritic::from_config(&config, &device));
        assert!(a.iter().zip(&fresh).any(|(x, y)| x != y), "{kind}");
    }
}
