use super::batch::*;
use super::lstm::*;
use super::model::*;
use super::runtime::*;
use super::*;
use crate::config::GstConfig;
use crate::predict::const_vel::ConstantVelocity;
use crate::predict::data::WindowSet;
use crate::predict::{HORIZON, OBS_LEN, ObservationWindows, Prediction, Predictor};

fn model(edge_heads: usize, seed: u64) -> (GstModel, Device) {
    let device = cpu_device();
    device.seed(seed);
    let config = GstConfig {
        edge_heads,
        ..GstConfig::default()
    };
    (config.init(&device), device)
}

/// Three humans walking in a scene; `hidden` (if < 3) is invisible at every step and placed
/// at `hidden_x`.
fn scene(hidden: usize, hidden_x: f32) -> ObservationWindows {
    let mut obs = ObservationWindows::new(1, 3);
    for a in 0..3 {
        for t in 0..OBS_LEN {
            let i = (a * OBS_LEN + t) * 2;
            obs.positions[i] = a as f32 + 0.2 * t as f32;
            obs.positions[i + 1] = 0.5 * a as f32 - 0.1 * t as f32;
            obs.visible[a * OBS_LEN + t] = a != hidden;
        }
    }
    if hidden < 3 {
        for t in 0..OBS_LEN {
            obs.positions[(hidden * OBS_LEN + t) * 2] = hidden_x;
        }
    }
    obs
}

fn predict(model: &GstModel, device: &Device, obs: &ObservationWindows) -> Prediction {
    let mut p = GstPredictor::from_model(model.clone(), device.clone());
    let mut out = Prediction::default();
    p.predict(obs, &mut out).unwrap();
    out
}

/// `calls` consecutive batches of `scenes` real FoV-270° episodes (20 human slots).
fn consecutive_batches(scenes: usize, calls: usize) -> Vec<ObservationWindows> {
    crate::eval::windows::consecutive_batches(&crate::config::Config::default(), 40, scenes, calls)
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_host_lstm_cell_predicts_bit_identically_to_the_tensor_cell() {
    let bits = |t: Vec<f32>| t.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let host_of = |d: TensorData| bits(d.try_into_vec::<f32>().unwrap());
    for edge_heads in [0, 2] {
        let (m, device) = model(edge_heads, 11);
        let mut compared = 0;
        for obs in consecutive_batches(6, 4) {
            let batch = GstBatch::from_observed(&obs, &device);
            let a = m.forward(&batch, None);
            let b = m.forward_inference(&batch).unwrap();
            let positions = host_of(a.positions.into_data());
            assert!(positions.iter().any(|&p| p != 0), "the scenes must predict");
            assert_eq!(positions, host_of(b.positions.into_data()));
            assert_eq!(host_of(a.sigma.into_data()), host_of(b.sigma.into_data()));
            assert_eq!(host_of(a.rho.into_data()), host_of(b.rho.into_data()));
            compared += 1;
        }
        assert_eq!(compared, 4);
    }
}

#[test]
fn a_scenes_gates_computed_alone_equal_its_gates_in_the_whole_batch_bit_for_bit() {
    // What lets predict_next compute only the scenes that do not continue.
    for edge_heads in [0, 2] {
        let (m, device) = model(edge_heads, 5);
        for obs in consecutive_batches(6, 2) {
            let batch = GstBatch::from_observed(&obs, &device);
            let g = 4 * m.lstm.dim;
            let per_scene = batch.humans * g;
            let picked = [1usize, 3, 4];
            for t in 0..STEPS {
                let whole = m.observed_input_gates(&batch, t).into_data();
                let whole = whole.as_slice::<f32>().unwrap();
                let alone = m.observed_input_gates_of(&batch, t, &picked).into_data();
                let alone = alone.as_slice::<f32>().unwrap();
                assert_eq!(alone.len(), picked.len() * per_scene);
                for (r, &j) in picked.iter().enumerate() {
                    let want = &whole[j * per_scene..(j + 1) * per_scene];
                    let got = &alone[r * per_scene..(r + 1) * per_scene];
                    assert!(want.iter().any(|&v| v != 0.0));
                    assert!(
                        want.iter()
                            .zip(got)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "edge heads {edge_heads}, step {t}, scene {j}"
                    );
                }
            }
        }
    }
}

#[test]
fn tanh_via_sigmoid_matches_tanh() {
    let device = cpu_device();
    let xs: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.05).collect();
    let t = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &device);
    let got = tanh_via_sigmoid(t).into_data().try_to_vec::<f32>().unwrap();
    let want: Vec<f32> = xs.iter().map(|x| x.tanh()).collect();
    assert!(
        max_difference(&got, &want) < 3e-7,
        "{}",
        max_difference(&got, &want)
    );
}

#[test]
fn predict_next_on_consecutive_steps_reuses_kept_steps_and_predicts_as_afresh() {
    for (edge_heads, parts) in [(0, 1), (0, 2), (2, 2)] {
        let (m, device) = model(edge_heads, 3);
        let calls = consecutive_batches(6, 30);
        let mut next = GstPredictor::from_model(m.clone(), device.clone()).with_parts(parts);
        let mut fresh = GstPredictor::from_model(m.clone(), device.clone()).with_parts(parts);
        let (mut a, mut b) = (Prediction::default(), Prediction::default());
        for (k, obs) in calls.iter().enumerate() {
            next.predict_next(obs, &mut a).unwrap();
            fresh.predict(obs, &mut b).unwrap();
            // Kept gates were computed in batches of other compacted widths: equal up to
            // float rounding (a stale or shifted gate would move predictions by cm).
            assert_eq!(a.predicted, b.predicted);
            for (x, y) in [
                (&a.means, &b.means),
                (&a.sigmas, &b.sigmas),
                (&a.rhos, &b.rhos),
            ] {
                let d = max_difference(x, y);
                assert!(
                    d < 1e-4,
                    "edge heads {edge_heads}, {parts} parts, call {k}: {d}"
                );
            }
        }
        // All but the first call continue, except where an episode ends or a human
        // respawns.
        let continued = next.continued_scenes();
        assert!(
            continued >= 6 * 25,
            "edge heads {edge_heads}, {parts} parts: {continued}"
        );
        assert_eq!(fresh.continued_scenes(), 0);
    }
}

#[test]
fn predict_next_computes_afresh_what_does_not_continue_and_after_forget() {
    let (m, device) = model(0, 5);
    let calls = consecutive_batches(2, 6);
    let mut next = GstPredictor::from_model(m.clone(), device.clone()).with_parts(2);
    let mut fresh = GstPredictor::from_model(m, device).with_parts(2);
    let (mut a, mut b) = (Prediction::default(), Prediction::default());
    next.predict_next(&calls[0], &mut a).unwrap();
    fresh.predict(&calls[0], &mut b).unwrap();
    assert_eq!(a, b, "a first call is a fresh prediction");
    next.predict_next(&calls[1], &mut a).unwrap();
    assert_eq!(
        next.continued_scenes(),
        2,
        "step 1 continues step 0 in both scenes"
    );
    // Step 4 does not continue step 1: computed afresh, bit for bit.
    next.predict_next(&calls[4], &mut a).unwrap();
    fresh.predict(&calls[4], &mut b).unwrap();
    assert_eq!(next.continued_scenes(), 2);
    assert_eq!(a, b);
    // Step 5 would continue step 4, but not after forget.
    next.forget();
    next.predict_next(&calls[5], &mut a).unwrap();
    fresh.predict(&calls[5], &mut b).unwrap();
    assert_eq!(
        next.continued_scenes(),
        2,
        "nothing is continued after forget"
    );
    assert_eq!(a, b);
}

#[test]
fn invisible_human_never_influences_another_prediction() {
    for edge_heads in [0, 2] {
        let (m, device) = model(edge_heads, 1);
        let a = predict(&m, &device, &scene(2, 0.3));
        let b = predict(&m, &device, &scene(2, -40.0));
        assert_eq!(a.predicted, vec![true, true, false]);
        assert_eq!(
            a.means, b.means,
            "edge heads {edge_heads}: the hidden human moved the others' predictions"
        );
        // A visible neighbour does influence (the test can fail).
        let mut c = scene(2, 0.3);
        c.positions[0] += 0.5;
        let c = predict(&m, &device, &c);
        assert_ne!(a.mean(1, 0), c.mean(1, 0));
    }
}

#[test]
fn a_batch_split_into_parts_predicts_what_the_whole_batch_does() {
    let (m, device) = model(0, 4);
    // Five scenes of four slots: scene s hides human s % 4 and shifts everyone by s m, so
    // the scenes' compacted widths and predictions differ.
    let (scenes, humans) = (5, 4);
    let mut obs = ObservationWindows::new(scenes, humans);
    for s in 0..scenes {
        for a in 0..humans {
            let agent = s * humans + a;
            for t in 0..OBS_LEN {
                let i = (agent * OBS_LEN + t) * 2;
                obs.positions[i] = s as f32 + a as f32 + 0.2 * t as f32;
                obs.positions[i + 1] = 0.4 * a as f32 - 0.1 * (t * s) as f32;
                obs.visible[agent * OBS_LEN + t] = a != s % 4 && !(a == 3 && t == 0);
            }
        }
    }
    let whole = predict(&m, &device, &obs);
    assert_eq!(whole.predicted.iter().filter(|&&p| p).count(), 15);
    for parts in [2, 3, 8] {
        let mut p = GstPredictor::from_model(m.clone(), device.clone()).with_parts(parts);
        let mut out = Prediction::default();
        p.predict(&obs, &mut out).unwrap();
        assert_eq!(out.predicted, whole.predicted, "{parts} parts");
        for (field, (a, b)) in [
            ("means", (&out.means, &whole.means)),
            ("sigmas", (&out.sigmas, &whole.sigmas)),
        ] {
            assert!(
                a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4),
                "{parts} parts: {field} differ"
            );
        }
        // A second call with fewer scenes than parts reuses the buffers correctly.
        let mut one = ObservationWindows::new(1, humans);
        one.positions
            .copy_from_slice(&obs.positions[..humans * OBS_LEN * 2]);
        one.visible
            .copy_from_slice(&obs.visible[..humans * OBS_LEN]);
        p.predict(&one, &mut out).unwrap();
        assert_eq!(out.predicted, whole.predicted[..humans].to_vec());
        assert!(
            out.means
                .iter()
                .zip(&whole.means)
                .all(|(x, y)| (x - y).abs() < 1e-4)
        );
    }
}

#[test]
fn human_seen_at_only_one_of_the_last_two_steps_is_not_predicted() {
    let (m, device) = model(0, 2);
    let mut obs = scene(9, 0.0);
    obs.visible[OBS_LEN - 2] = false; // human 0 missed at t−1
    obs.visible[OBS_LEN + OBS_LEN - 1] = false; // human 1 missed at t
    let out = predict(&m, &device, &obs);
    assert_eq!(out.predicted, vec![false, false, true]);
    assert!(out.means[..2 * HORIZON * 2].iter().all(|v| *v == 0.0));
}

#[test]
fn recursion_covers_the_horizon_for_every_human() {
    let (m, device) = model(0, 3);
    let obs = scene(9, 0.0);
    let batch = GstBatch::from_observed(&obs, &device);
    let out = m.forward(&batch, None);
    assert_eq!(out.positions.dims(), [1, 3, HORIZON, 2]);
    assert_eq!(out.sigma.dims(), [1, 3, HORIZON, 2]);
    let p = predict(&m, &device, &obs);
    assert_eq!(p.predicted, [true; 3]);
}

/// The shipped weights continue a lone human's straight walk at 1 m/s: each of the five
/// predicted positions lies within 10 cm of the straight line's, and the uncertainty grows
/// with the horizon.
#[test]
fn the_shipped_model_continues_a_straight_walk() {
    let config = crate::config::Config::default();
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(&config.predictor.weights);
    let device = cpu_device();
    let m = load_model(&config.predictor.gst, &weights, &device)
        .unwrap()
        .valid();
    let dt = config.sim.dt as f32;
    let (start, velocity) = ([1.0f32, -2.0], [0.8f32, 0.6]);
    let mut obs = ObservationWindows::new(1, 1);
    for t in 0..OBS_LEN {
        for d in 0..2 {
            obs.positions[t * 2 + d] = start[d] + velocity[d] * dt * t as f32;
        }
        obs.visible[t] = true;
    }
    let out = predict(&m, &device, &obs);
    assert!(out.predicted[0]);
    let last = OBS_LEN as f32 - 1.0;
    for k in 0..HORIZON {
        let steps = last + (k + 1) as f32;
        let error = (0..2)
            .map(|d| (out.means[k * 2 + d] - (start[d] + velocity[d] * dt * steps)).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(error < 0.10, "step {}: {error} m off the line", k + 1);
    }
    assert!(
        out.sigmas[(HORIZON - 1) * 2] > out.sigmas[0],
        "{:?}",
        out.sigmas
    );
}

#[test]
fn scenes_in_one_batch_do_not_see_each_other() {
    let (m, device) = model(0, 4);
    let one = scene(9, 0.0);
    let mut two = ObservationWindows::new(2, 3);
    let other = scene(1, 3.0);
    let half = one.positions.len();
    two.positions[..half].copy_from_slice(&one.positions);
    two.positions[half..].copy_from_slice(&other.positions);
    let hv = one.visible.len();
    two.visible[..hv].copy_from_slice(&one.visible);
    two.visible[hv..].copy_from_slice(&other.visible);
    let alone = predict(&m, &device, &one);
    let batched = predict(&m, &device, &two);
    for (a, b) in alone.means.iter().zip(&batched.means) {
        assert!(
            (a - b).abs() < 1e-5,
            "block-diagonal batching changed a prediction"
        );
    }
}

#[test]
fn gumbel_samples_are_one_hot_and_temperature_hits_its_end_points() {
    let device = cpu_device();
    let scores = Tensor::<4>::from_data(
        TensorData::new(vec![0.1f32, 2.0, -1.0, 0.5, 0.4, 0.3], [1, 1, 2, 3]),
        &device,
    );
    let hard = hard_one_hot(scores)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert_eq!(hard, vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
    assert_eq!(temperature(0.5, 0.03, 0, 100), 0.5);
    assert!((temperature(0.5, 0.03, 99, 100) - 0.03).abs() < 1e-7);
    assert!((temperature(0.5, 0.03, 1000, 100) - 0.03).abs() < 1e-7);
}

#[test]
fn edge_selector_trains_through_the_straight_through_estimator() {
    let device = cpu_device().autodiff();
    device.seed(5);
    let config = GstConfig {
        edge_heads: 2,
        ..GstConfig::default()
    };
    let m = config.init(&device);
    let batch = GstBatch::from_observed(&scene(9, 0.0), &device);
    let mut rng = crate::sim::seeds::rng_from(1, 0);
    let out = m.forward(
        &batch,
        Some(GumbelSampling {
            rng: &mut rng,
            tau: 0.5,
        }),
    );
    let loss = out.positions.clone().sum();
    let grads = loss.backward();
    let edges = m.spatial.edges.as_ref().unwrap();
    let g = edges
        .query
        .weight
        .val()
        .grad(&grads)
        .expect("the edge selector gets a gradient");
    let g = g.into_data().try_to_vec::<f32>().unwrap();
    assert!(g.iter().any(|v| *v != 0.0) && g.iter().all(|v| v.is_finite()));
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let (m, device) = model(2, 6);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.bpk");
    save_model(&m, &path).unwrap();
    let config = GstConfig {
        edge_heads: 2,
        ..GstConfig::default()
    };
    let loaded = load_model(&config, &path, &device).unwrap();
    let obs = scene(9, 0.0);
    assert_eq!(predict(&m, &device, &obs), predict(&loaded, &device, &obs));
    let wrong = GstConfig {
        embed_dim: 32,
        heads: 4,
        ..GstConfig::default()
    };
    let err = load_model(&wrong, &path, &device).unwrap_err().to_string();
    assert!(err.contains("do not fit") && err.contains("m.bpk"), "{err}");
    let err = load_model(&config, &dir.path().join("missing.bpk"), &device)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("not found") && err.contains("missing.bpk"),
        "{err}"
    );
}

/// Held-out windows that no training run used (the test seed stream).
fn held_out_windows(episodes: u64) -> WindowSet {
    let config = crate::config::Config::default();
    let mut set = WindowSet::empty(config.sim.human_count);
    for i in 0..episodes {
        let seed = crate::sim::seeds::episode_seed(crate::sim::seeds::SeedPurpose::Test, 77, i);
        set.append(crate::eval::windows::episode_windows(&config, seed, 3));
    }
    set
}

/// On held-out windows the shipped model beats constant velocity both in its means (lower
/// ADE) and as a probabilistic predictor (lower NLL), and meets the absolute accuracy
/// targets (ADE ≤ 0.15 m, FDE ≤ 0.30 m).
#[test]
fn shipped_weights_beat_constant_velocity_in_ade_and_nll_on_held_out_windows() {
    let config = crate::config::Config::default();
    let mut pc = config.predictor.clone();
    pc.weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(&pc.weights);
    let mut gst = GstPredictor::load(&pc).expect("shipped weights load");
    let set = held_out_windows(30);
    let g = crate::predict::train::evaluate(&mut gst, &set, 128).unwrap();
    let cv =
        crate::predict::train::evaluate(&mut ConstantVelocity::new(pc.const_vel_sigma), &set, 128)
            .unwrap();
    assert!(
        g.ade_m < cv.ade_m,
        "GST ADE {} vs constant velocity {}",
        g.ade_m,
        cv.ade_m
    );
    assert!(
        g.nll < cv.nll,
        "GST NLL {} vs constant velocity {}",
        g.nll,
        cv.nll
    );
    assert!(
        g.ade_m <= 0.15 && g.fde_m <= 0.30,
        "ADE {} FDE {}",
        g.ade_m,
        g.fde_m
    );
}
