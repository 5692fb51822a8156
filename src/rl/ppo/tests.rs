use super::*;

#[test]
fn gae_matches_a_hand_computed_rollout_with_a_terminal_and_a_timeout() {
    // One env, 4 steps, γ = 0.9, λ = 0.5. Step 1 is a collision (terminal); step 3 a
    // timeout whose reward already carries γ·V(final) = 0.9 · 2.0.
    let rewards = [1.0, -10.0, 0.5, 0.2 + 0.9 * 2.0];
    let values = [0.5, 0.4, 0.3, 0.6];
    let dones = [false, true, false, true];
    let (adv, ret) = gae(&rewards, &values, &dones, &[7.0], 1, 0.9, 0.5);
    let d3 = (0.2 + 1.8) - 0.6; // no bootstrap past the timeout: it is in the reward
    let d2 = 0.5 + 0.9 * 0.6 - 0.3;
    let a2 = d2 + 0.45 * d3;
    let d1 = -10.0 - 0.4;
    let d0 = 1.0 + 0.9 * 0.4 - 0.5;
    let a0 = d0 + 0.45 * d1;
    let expected = [a0, d1, a2, d3];
    for (a, e) in adv.iter().zip(expected) {
        assert!((f64::from(*a) - e).abs() < 1e-5, "{adv:?} vs {expected:?}");
    }
    assert!((ret[2] - (a2 as f32 + 0.3)).abs() < 1e-5);
    // Without a done the last value bootstraps.
    let (adv, _) = gae(&[1.0], &[0.5], &[false], &[7.0], 1, 0.9, 0.5);
    assert!((adv[0] - (1.0 + 6.3 - 0.5)).abs() < 1e-5);
}

#[test]
fn each_loss_term_has_its_hand_computed_value_sign_and_coefficient() {
    let device = Device::flex().autodiff();
    let t = |v: Vec<f32>| tensor(v.clone(), [v.len()], &device);
    let cfg = TrainConfig {
        clip: 0.2,
        value_coef: 0.5,
        entropy_coef: 0.01,
        clip_value: true,
        ..TrainConfig::default()
    };
    let log_std = t(vec![-0.5, 0.0]).require_grad();
    let values = t(vec![1.0, 0.0]).require_grad();
    let inputs = |cost: Option<f32>| LossInputs {
        // Ratios 1.5 and 0.9 on advantages +1 and −2.
        new_log_probs: t(vec![1.5f32.ln(), 0.9f32.ln()]),
        old_log_probs: t(vec![0.0, 0.0]),
        advantages: t(vec![1.0, -2.0]),
        values: values.clone(),
        old_values: t(vec![0.5, 0.5]),
        returns: t(vec![2.0, 0.0]),
        log_std: log_std.clone(),
        complexity_cost: cost.map(|c| (move || t(vec![c]), 1e-3)),
    };
    let scalar = |x: Tensor<1>| f64::from(x.into_scalar::<f32>());
    let out = minibatch_loss(&cfg, inputs(None));
    // Policy: max(−A·r, −A·clip(r)) = max(−1.5, −1.2) and max(1.8, 1.8): mean 0.3.
    assert!((scalar(out.policy_loss.clone()) - 0.3).abs() < 1e-6);
    // Value: V clipped to 0.5 ± 0.2 gives 0.7 and 0.3; errors max(1, 1.69), max(0, 0.09);
    // ½ · mean = 0.445.
    assert!((scalar(out.value_loss.clone()) - 0.445).abs() < 1e-6);
    // Entropy: Σ (log σ + ½ ln(2πe)) = −0.5 + ln(2πe).
    let entropy = -0.5 + (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
    assert!((scalar(out.entropy.clone()) - entropy).abs() < 1e-5);
    let total = 0.3 + 0.5 * 0.445 - 0.01 * entropy;
    assert!((scalar(out.loss.clone()) - total).abs() < 1e-5);
    assert!(out.complexity_cost.is_none());
    // A larger σ lowers the loss by the entropy coefficient per unit of log σ.
    let grads = out.loss.backward();
    let g = log_std.grad(&grads).unwrap().into_data();
    assert_eq!(g.try_to_vec::<f32>().unwrap(), vec![-0.01, -0.01]);
    // Both value errors are on the clipped side, beyond the clip: no value gradient.
    let g = values.grad(&grads).unwrap().into_data();
    assert_eq!(g.try_to_vec::<f32>().unwrap(), vec![0.0, 0.0]);

    // The complexity cost joins the loss times its coefficient (kl_coef).
    let with_cost = minibatch_loss(&cfg, inputs(Some(100.0)));
    assert!((scalar(with_cost.loss) - (total + 0.1)).abs() < 1e-5);
    assert_eq!(with_cost.complexity_cost.map(scalar), Some(100.0));

    // Unclipped value loss: ½ · mean((V − R)²) = ½ · ½, and its gradient value_coef·(V − R)/B.
    let plain = TrainConfig {
        clip_value: false,
        ..cfg.clone()
    };
    let out = minibatch_loss(&plain, inputs(None));
    assert!((scalar(out.value_loss.clone()) - 0.25).abs() < 1e-6);
    let grads = out.loss.backward();
    let g = values.grad(&grads).unwrap().into_data();
    assert_eq!(g.try_to_vec::<f32>().unwrap(), vec![-0.25, 0.0]);
}

#[test]
fn advantages_are_normalised_over_the_rollout_and_returns_are_not() {
    let mut r = Rollout::new(2);
    r.steps = 2;
    r.rewards = vec![1.0, -3.0, 0.5, 2.0];
    r.values = vec![0.2, 0.1, -0.4, 0.3];
    r.dones = vec![false, true, false, false];
    r.last_values = vec![1.0, -1.0];
    let mut cfg = TrainConfig {
        gamma: 0.9,
        gae_lambda: 0.8,
        normalize_advantages: false,
        ..TrainConfig::default()
    };
    let (raw, raw_ret) = advantages_and_returns(&r, &cfg);
    let (expected, expected_ret) = gae(&r.rewards, &r.values, &r.dones, &[1.0, -1.0], 2, 0.9, 0.8);
    assert_eq!((raw.clone(), raw_ret.clone()), (expected, expected_ret));
    cfg.normalize_advantages = true;
    let (adv, ret) = advantages_and_returns(&r, &cfg);
    assert_eq!(ret, raw_ret, "returns come from the raw advantages");
    let mean = adv.iter().map(|&a| f64::from(a)).sum::<f64>() / 4.0;
    let var = adv
        .iter()
        .map(|&a| (f64::from(a) - mean).powi(2))
        .sum::<f64>()
        / 4.0;
    assert!(
        mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5,
        "{mean} {var}"
    );
    // An affine map: the order and the ratios of differences are kept.
    let ratio = |v: &[f32]| f64::from(v[1] - v[0]) / f64::from(v[3] - v[2]);
    assert!((ratio(&adv) - ratio(&raw)).abs() < 1e-4);
}

#[test]
fn gae_keeps_environments_apart() {
    // Two envs interleaved t-major; env 1 is env 0 shifted.
    let (a, _) = gae(
        &[1.0, 2.0, 3.0, 4.0],
        &[0.0; 4],
        &[false; 4],
        &[0.0, 0.0],
        2,
        1.0,
        1.0,
    );
    assert_eq!(a, vec![4.0, 6.0, 3.0, 4.0]);
}

#[test]
fn clipping_stops_the_incentive_beyond_the_trust_region() {
    let device = Device::flex().autodiff();
    let adv = tensor(vec![1.0, 1.0, -1.0, -1.0], [4], &device);
    let ratio = tensor(vec![1.5, 1.1, 0.5, 1.5], [4], &device).require_grad();
    let loss = clipped_policy_loss(adv, ratio.clone(), 0.2);
    let values = loss.clone().into_data().try_to_vec::<f32>().unwrap();
    let expected = [-1.2, -1.1, 0.8, 1.5];
    for (v, e) in values.iter().zip(expected) {
        assert!((v - e).abs() < 1e-6, "{values:?}");
    }
    let grads = loss.sum().backward();
    let g = ratio
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    // Beyond the trust region in the advantage's direction (ratio 1.5 on a good action,
    // 0.5 on a bad one): no gradient at all; inside it, or against the advantage (a ratio
    // that grew on a bad action), the full −A.
    assert_eq!(g, vec![0.0, -1.0, 0.0, 1.0]);
}

/// `steps` steps of a fresh network's mean actions in `c`'s environments.
fn mean_action_rollout(c: &crate::config::Config, steps: usize, reward_scale: f64) -> Rollout {
    let device = Device::flex();
    let mut envs = crate::rl::envs::TrainEnvs::new(c).unwrap();
    envs.reset_all().unwrap();
    let n = envs.len();
    let model = crate::policy::net::ActorCritic::from_config(c, &device);
    let mut agent = Agent::new(model, device, n);
    let mut r = Rollout::new(n);
    let (mut continuing, mut ended, mut acting) = (vec![false; n], Vec::new(), 0.0);
    r.collect(Collection {
        steps,
        envs: &mut envs,
        agent: &mut agent,
        continuing: &mut continuing,
        noise: None,
        gamma: 0.99,
        reward_scale,
        ended: &mut ended,
        acting_s: &mut acting,
    })
    .unwrap();
    r
}

#[test]
fn a_timeout_bootstraps_from_the_last_observation_before_the_reset() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = crate::test_support::tiny_config(dir.path(), crate::config::PolicyKind::Dsrnn);
    c.sim.time_limit_s = 1.0; // 4 steps of 0.25 s: every episode times out at step 4
    let gamma = 0.9;
    let device = Device::flex();
    let model = crate::policy::net::ActorCritic::from_config(&c, &device);
    let new_envs = || {
        let mut e = crate::rl::envs::TrainEnvs::new(&c).unwrap();
        e.reset_all().unwrap();
        e
    };
    let (mut envs, n) = (new_envs(), c.train.envs);
    let mut agent = Agent::new(model.clone(), device.clone(), n);
    let mut r = Rollout::new(n);
    let (mut continuing, mut ended, mut acting) = (vec![false; n], Vec::new(), 0.0);
    r.collect(Collection {
        steps: 4,
        envs: &mut envs,
        agent: &mut agent,
        continuing: &mut continuing,
        noise: None,
        gamma,
        reward_scale: 1.0,
        ended: &mut ended,
        acting_s: &mut acting,
    })
    .unwrap();

    // The same four steps by hand, with the environment's own rewards.
    let mut envs = new_envs();
    let mut agent = Agent::new(model, device, n);
    let (mut continuing, mut decision, mut step) =
        (vec![false; n], Decision::default(), StepResult::default());
    let mut rewards = Vec::new();
    for _ in 0..4 {
        agent.act(&envs.obs, &continuing, None, &mut decision);
        envs.step(&decision.actions, &mut step).unwrap();
        rewards.extend_from_slice(&step.rewards);
        continuing = step.dones.iter().map(|d| !d).collect();
    }
    assert!(step.timeouts.iter().all(|&t| t), "{:?}", step.timeouts);
    assert!(
        r.dones[3 * n..].iter().all(|&d| d),
        "a timeout ends the episode for GAE"
    );
    // Steps before the timeout carry the environment's reward alone.
    assert_eq!(r.rewards[..3 * n], rewards[..3 * n]);
    let final_values = agent.values(&envs.final_obs, &vec![true; n]);
    let reset_values = agent.values(&envs.obs, &vec![true; n]);
    for e in 0..n {
        // r + γ·V, the bootstrap rounded to f32 first as the rollout stores rewards.
        let expected = rewards[3 * n + e] + (gamma * f64::from(final_values[e])) as f32;
        assert_eq!(r.rewards[3 * n + e], expected, "env {e}");
        assert_ne!(
            final_values[e], reset_values[e],
            "the test needs the next episode's first observation to be valued otherwise"
        );
    }
}

#[test]
fn reward_scale_multiplies_every_stored_reward_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let c = crate::test_support::tiny_config(dir.path(), crate::config::PolicyKind::Dsrnn);
    let (plain, scaled) = (
        mean_action_rollout(&c, 4, 1.0),
        mean_action_rollout(&c, 4, 0.25),
    );
    assert!(plain.rewards.iter().any(|&x| x != 0.0));
    for (p, s) in plain.rewards.iter().zip(&scaled.rewards) {
        assert!((p * 0.25 - s).abs() < 1e-6, "{p} vs {s}");
    }
    assert_eq!(plain.actions, scaled.actions);
    assert_eq!(plain.values, scaled.values);
}

#[test]
fn a_non_finite_loss_is_an_error_not_a_step() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = crate::test_support::tiny_config(dir.path(), crate::config::PolicyKind::Dsrnn);
    c.train.rollout = 3;
    let mut r = mean_action_rollout(&c, 3, 1.0);
    let n = r.envs;
    assert_eq!(
        (r.steps, r.rewards.len(), r.last_values.len()),
        (3, 3 * n, n)
    );
    r.rewards[1] = f32::NAN;
    let ad = Device::flex().autodiff();
    let mut optim = burn::optim::AdamConfig::new().init();
    let err = update(
        crate::policy::net::ActorCritic::from_config(&c, &ad),
        &mut optim,
        &r,
        &c.train,
        1e-3,
        ComplexityTerm::from_config(&c.policy.bayes),
        &mut crate::sim::seeds::rng_from(1, 1),
        &ad,
    )
    .expect_err("a NaN reward must stop the update");
    assert!(err.to_string().contains("non-finite"), "{err}");
}

/// Every gradient of `model` in `grads`, flattened in visiting order.
fn flat_grads(model: &ActorCritic, grads: &GradientsParams) -> Vec<f32> {
    use burn::module::{ModuleVisitor, Param};
    struct Collect<'a>(&'a GradientsParams, Vec<f32>);
    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.0.get::<D>(param.id) {
                self.1.extend(g.into_data().try_to_vec::<f32>().unwrap());
            }
        }
    }
    let mut c = Collect(grads, Vec::new());
    model.visit(&mut c);
    c.1
}

#[test]
fn global_clipping_scales_all_gradients_together_to_the_bound() {
    let dir = tempfile::tempdir().unwrap();
    let c = crate::test_support::tiny_config(dir.path(), crate::config::PolicyKind::GstHhAttn);
    let r = mean_action_rollout(&c, 3, 1.0);
    let ad = Device::flex().autodiff();
    let model = crate::policy::net::ActorCritic::from_config(&c, &ad);
    let mb = gather(&r, &[0, 1], &r.rewards, &r.rewards, model.state_dim(), &ad);
    let out = model.forward(&mb.input, mb.state, None);
    let loss = (out.mean.sum() + out.value.sum()) * 100.0;
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    let before = flat_grads(&model, &grads);
    let norm = |v: &[f32]| v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
    let total = norm(&before);
    assert!(
        total > 1.0,
        "the test needs a gradient above the bound ({total})"
    );

    let mut clipped = grads;
    let reported = clip_global_norm(&model, &mut clipped, 0.5);
    assert!((reported - total).abs() < 1e-3 * total);
    let after = flat_grads(&model, &clipped);
    assert!((norm(&after) - 0.5).abs() < 1e-4, "{}", norm(&after));
    // One factor for every tensor: the direction of the whole gradient is kept.
    let factor = 0.5 / (total + 1e-6);
    for (a, b) in after.iter().zip(&before) {
        assert!((f64::from(*a) - f64::from(*b) * factor).abs() < 1e-6);
    }
    // Below the bound nothing changes.
    let mut untouched = clipped;
    clip_global_norm(&model, &mut untouched, 10.0);
    assert_eq!(flat_grads(&model, &untouched), after);
}

#[test]
fn explained_variance_is_one_for_perfect_values() {
    let r = [1.0, 2.0, 3.0];
    assert!((explained_variance(&r, &r) - 1.0).abs() < 1e-12);
    assert!(explained_variance(&[0.0; 3], &r) < 1e-9);
}

#[test]
fn the_update_recomputes_the_stored_log_probs_under_the_rollouts_weight_sample() {
    use crate::config::PolicyKind;
    for kind in [PolicyKind::Bnbrl, PolicyKind::BnbrlPlus] {
        let dir = tempfile::tempdir().unwrap();
        let mut c = crate::test_support::tiny_config(dir.path(), kind);
        c.policy.bayes.rho_init = -1.0; // noise large enough to matter
        let device = Device::flex();
        let mut envs = crate::rl::envs::TrainEnvs::new(&c).unwrap();
        envs.reset_all().unwrap();
        let n = envs.len();
        let model = crate::policy::net::ActorCritic::from_config(&c, &device);
        let sample = model.draw_weight_noise(&mut crate::sim::seeds::rng_from(3, 0));
        let mut agent = Agent::new(model.clone(), device.clone(), n);
        agent.set_weight_noise(sample.clone());
        let mut r = Rollout::new(n);
        let (mut continuing, mut ended, mut acting) = (vec![false; n], Vec::new(), 0.0);
        let mut action_rng = crate::sim::seeds::rng_from(4, 0);
        r.collect(Collection {
            steps: 6,
            envs: &mut envs,
            agent: &mut agent,
            continuing: &mut continuing,
            noise: Some(&mut action_rng),
            gamma: 0.99,
            reward_scale: 1.0,
            ended: &mut ended,
            acting_s: &mut acting,
        })
        .unwrap();
        assert_eq!(
            r.weight_noise, sample,
            "the rollout keeps its weight sample"
        );
        // What the update computes for the whole batch before any optimizer step.
        let idx: Vec<usize> = (0..n).collect();
        let zeros = vec![0.0; r.rewards.len()];
        let log_probs = |noise: Option<&WeightNoise>| -> Vec<f32> {
            let mb = gather(&r, &idx, &zeros, &zeros, model.state_dim(), &device);
            let noise = noise.map(|n| model.upload_noise(n, &device));
            let out = model.forward(&mb.input, mb.state, noise.as_ref());
            gaussian_log_prob(out.mean, model.log_std.val(), mb.actions)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        };
        let max_diff = |a: &[f32]| {
            a.iter()
                .zip(&r.log_probs)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max)
        };
        assert!(
            max_diff(&log_probs(r.weight_noise.as_ref())) < 1e-4,
            "{kind:?}"
        );
        // Another sample (what resampling between acting and updating would give) does not.
        let other = model.draw_weight_noise(&mut crate::sim::seeds::rng_from(5, 0));
        assert!(max_diff(&log_probs(other.as_ref())) > 1e-3, "{kind:?}");
    }
}
