//! Recurrent PPO (SPEC §7): rollout storage, GAE with timeout bootstrapping, and the clipped
//! policy/value update over minibatches of whole environment sequences.

use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use std::time::Instant;

use crate::config::{GradClip, TrainConfig};
use crate::nn::bayes::BayesPrior;
use crate::nn::{gaussian_entropy, gaussian_log_prob, tensor};
use crate::policy::features::FeatureBatch;
use crate::policy::learned::{Agent, Decision};
use crate::policy::net::{ACTION_DIM, ActorCritic, SeqInput, WeightNoise};
use crate::rl::envs::{EpisodeEnd, StepResult, TrainEnvs};

/// One rollout of T steps of E environments; arrays are `[T·E]`, t-major.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rollout {
    pub steps: usize,
    pub envs: usize,
    pub obs: Vec<FeatureBatch>,
    /// False where an episode starts at that step (the recurrent state resets).
    pub continuing: Vec<bool>,
    pub actions: Vec<f32>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
    /// Rewards, with γ·V(final observation) added at timeouts.
    pub rewards: Vec<f32>,
    /// The episode ended with this step.
    pub dones: Vec<bool>,
    /// `[E, S]` recurrent state at the start of the rollout.
    pub start_state: Vec<f32>,
    /// `[E]` values of the observation after the last step.
    pub last_values: Vec<f32>,
    /// The weight sample the Bayesian layers acted with (the update evaluates under it).
    pub weight_noise: Option<WeightNoise>,
}

/// One rollout collection's inputs and where its by-products go.
pub struct Collection<'a> {
    /// Steps of every environment.
    pub steps: usize,
    pub envs: &'a mut TrainEnvs,
    pub agent: &'a mut Agent,
    /// `continuing[e]` is false where env e's next observation starts an episode; updated
    /// step by step.
    pub continuing: &'a mut [bool],
    /// Actions are sampled with it; without it the agent acts with its mean action.
    pub noise: Option<&'a mut ChaCha8Rng>,
    /// Discount of the value bootstrapped at a timeout: timeouts are not terminal states,
    /// their last reward gets γ·V(last observation).
    pub gamma: f64,
    /// Rewards are stored times this (the values are in those units too).
    pub reward_scale: f64,
    /// Finished episodes are appended here.
    pub ended: &'a mut Vec<EpisodeEnd>,
    /// Time spent in the network is added here (s).
    pub acting_s: &'a mut f64,
}

impl Rollout {
    pub fn new(envs: usize) -> Self {
        Rollout {
            steps: 0,
            envs,
            obs: Vec::new(),
            continuing: Vec::new(),
            actions: Vec::new(),
            log_probs: Vec::new(),
            values: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            start_state: Vec::new(),
            last_values: Vec::new(),
            weight_noise: None,
        }
    }

    /// Runs `c.steps` steps of every environment and records them, starting from the agent's
    /// current recurrent state (see [`Collection`]).
    pub fn collect(&mut self, c: Collection<'_>) -> anyhow::Result<()> {
        let Collection {
            steps,
            envs,
            agent,
            continuing,
            mut noise,
            gamma,
            reward_scale,
            ended,
            acting_s,
        } = c;
        let n = envs.len();
        envs.forget_predictor_memory();
        self.clear(agent.state());
        self.weight_noise = agent.weight_noise().cloned();
        let mut decision = Decision::default();
        let mut step = StepResult::default();
        for _ in 0..steps {
            self.obs.push(envs.obs.clone());
            self.continuing.extend_from_slice(continuing);
            let acting = Instant::now();
            agent.act(&envs.obs, continuing, noise.as_deref_mut(), &mut decision);
            *acting_s += acting.elapsed().as_secs_f64();
            envs.step(&decision.actions, &mut step)?;
            // × 1.0 through f64 is exact, so the SPEC's scale leaves every reward unchanged.
            for r in &mut step.rewards {
                *r = (f64::from(*r) * reward_scale) as f32;
            }
            if step.timeouts.iter().any(|&x| x) {
                let acting = Instant::now();
                let v = agent.values(&envs.final_obs, &vec![true; n]);
                *acting_s += acting.elapsed().as_secs_f64();
                for ((r, &timeout), value) in step.rewards.iter_mut().zip(&step.timeouts).zip(v) {
                    if timeout {
                        *r += (gamma * f64::from(value)) as f32;
                    }
                }
            }
            self.actions.extend_from_slice(&decision.actions);
            self.log_probs.extend_from_slice(&decision.log_probs);
            self.values.extend_from_slice(&decision.values);
            self.rewards.extend_from_slice(&step.rewards);
            self.dones.extend_from_slice(&step.dones);
            self.steps += 1;
            for (k, d) in continuing.iter_mut().zip(&step.dones) {
                *k = !d;
            }
            ended.extend_from_slice(&step.ended);
        }
        self.last_values = agent.values(&envs.obs, continuing);
        Ok(())
    }

    pub fn clear(&mut self, start_state: &[f32]) {
        self.steps = 0;
        self.obs.clear();
        self.continuing.clear();
        self.actions.clear();
        self.log_probs.clear();
        self.values.clear();
        self.rewards.clear();
        self.dones.clear();
        self.start_state = start_state.to_vec();
        self.last_values.clear();
    }
}

/// Generalised advantage estimation over `[T·E]` t-major arrays. `dones[t·E + e]` ends the
/// episode after step t (no bootstrapping across it; timeouts carry their bootstrap in the
/// reward already). Returns (advantages, returns).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    envs: usize,
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let steps = rewards.len() / envs;
    let mut adv = vec![0.0f32; rewards.len()];
    for (e, &last) in last_values.iter().enumerate().take(envs) {
        let mut next_adv = 0.0f64;
        let mut next_value = f64::from(last);
        for t in (0..steps).rev() {
            let i = t * envs + e;
            let live = if dones[i] { 0.0 } else { 1.0 };
            let delta = f64::from(rewards[i]) + gamma * next_value * live - f64::from(values[i]);
            next_adv = delta + gamma * lambda * live * next_adv;
            adv[i] = next_adv as f32;
            next_value = f64::from(values[i]);
        }
    }
    let returns = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, returns)
}

/// The update's targets: GAE advantages, normalised over the whole rollout when
/// `train.normalize_advantages`, and the returns (advantage + value, from the advantages
/// before normalisation).
pub fn advantages_and_returns(rollout: &Rollout, cfg: &TrainConfig) -> (Vec<f32>, Vec<f32>) {
    let (mut adv, ret) = gae(
        &rollout.rewards,
        &rollout.values,
        &rollout.dones,
        &rollout.last_values,
        rollout.envs,
        cfg.gamma,
        cfg.gae_lambda,
    );
    if cfg.normalize_advantages {
        normalize(&mut adv);
    }
    (adv, ret)
}

/// Subtracts the mean and divides by the standard deviation (+1e-8).
pub fn normalize(x: &mut [f32]) {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let sd = var.sqrt() + 1e-8;
    for v in x {
        *v = ((f64::from(*v) - mean) / sd) as f32;
    }
}

/// 1 − Var(returns − values) / Var(returns); NaN when the returns do not vary.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let n = v.len().max(1) as f64;
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / n
    };
    let vr = var(&mut returns.iter().map(|&r| f64::from(r)));
    if vr == 0.0 {
        return f64::NAN;
    }
    let vd = var(&mut returns.iter().zip(values).map(|(&r, &v)| f64::from(r - v)));
    1.0 - vd / vr
}

/// The clipped surrogate objective's per-sample loss −min(A·r, A·clip(r, 1 ± ε)), written as
/// max(−A·r, −A·clip(r)) as in CleanRL.
pub fn clipped_policy_loss(advantages: Tensor<1>, ratio: Tensor<1>, clip: f64) -> Tensor<1> {
    let pg1 = -(advantages.clone() * ratio.clone());
    let pg2 = -(advantages * ratio.clamp(1.0 - clip, 1.0 + clip));
    pg1.max_pair(pg2)
}

/// What the PPO objective of one minibatch is computed from (`[B]` tensors, B = T·envs).
pub struct LossInputs<C: FnOnce() -> Tensor<1>> {
    /// log π(a | s) under the network being updated.
    pub new_log_probs: Tensor<1>,
    /// log π(a | s) when the rollout was collected.
    pub old_log_probs: Tensor<1>,
    /// Advantages (normalised already when `train.normalize_advantages`).
    pub advantages: Tensor<1>,
    /// V(s) under the network being updated.
    pub values: Tensor<1>,
    /// V(s) when the rollout was collected.
    pub old_values: Tensor<1>,
    /// GAE returns.
    pub returns: Tensor<1>,
    /// `[ACTION_DIM]` log σ of the action distribution.
    pub log_std: Tensor<1>,
    /// The Bayesian layers' complexity cost log q(w) − log p(w) and its coefficient. The cost
    /// is computed where the loss adds it: the autodiff graph, and so the backward pass's
    /// summation order, stays what it was before this function existed (resumes stay exact).
    pub complexity_cost: Option<(C, f64)>,
}

/// The minibatch objective and its terms (each a one-element tensor but `ratio`, `log_ratio`).
pub struct MinibatchLoss {
    /// policy + value_coef · value − entropy_coef · entropy (+ kl_coef · complexity cost).
    pub loss: Tensor<1>,
    /// Mean clipped surrogate loss.
    pub policy_loss: Tensor<1>,
    /// ½ · mean of (V − R)², with V clipped to old V ± ε first when `train.clip_value`
    /// (the larger of the clipped and unclipped errors counts, as in CleanRL).
    pub value_loss: Tensor<1>,
    /// The action distribution's entropy (nats); a larger one lowers the loss.
    pub entropy: Tensor<1>,
    /// The complexity cost that was added (before its coefficient).
    pub complexity_cost: Option<Tensor<1>>,
    pub ratio: Tensor<1>,
    pub log_ratio: Tensor<1>,
}

/// The PPO loss of one minibatch (SPEC §7), in the order CleanRL writes it.
pub fn minibatch_loss<C: FnOnce() -> Tensor<1>>(
    cfg: &TrainConfig,
    x: LossInputs<C>,
) -> MinibatchLoss {
    let clip = cfg.clip;
    let log_ratio = x.new_log_probs - x.old_log_probs;
    let ratio = log_ratio.clone().exp();
    let policy_loss = clipped_policy_loss(x.advantages, ratio.clone(), clip).mean();
    let unclipped = (x.values.clone() - x.returns.clone()).powi_scalar(2);
    let value_loss = if cfg.clip_value {
        let clipped = x.old_values.clone() + (x.values - x.old_values).clamp(-clip, clip);
        let clipped = (clipped - x.returns).powi_scalar(2);
        unclipped.max_pair(clipped).mean() * 0.5
    } else {
        unclipped.mean() * 0.5
    };
    let entropy = gaussian_entropy(x.log_std);
    let mut loss = policy_loss.clone() + value_loss.clone() * cfg.value_coef
        - entropy.clone() * cfg.entropy_coef;
    let mut complexity_cost = None;
    if let Some((cost, coef)) = x.complexity_cost {
        let cost = cost();
        complexity_cost = Some(cost.clone());
        loss = loss + cost * coef;
    }
    MinibatchLoss {
        loss,
        policy_loss,
        value_loss,
        entropy,
        complexity_cost,
        ratio,
        log_ratio,
    }
}

/// Means over one update, for progress.csv.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clipfrac: f64,
    pub explained_variance: f64,
    /// Complexity cost log q(w) − log p(w) of the rollout's weight sample (0 without
    /// Bayesian layers).
    pub kl_bnn: f64,
}

/// The Bayes-by-Backprop complexity cost term of the PPO loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComplexityTerm {
    pub prior: BayesPrior,
    pub coef: f64,
}

impl ComplexityTerm {
    pub fn from_config(c: &crate::config::BayesConfig) -> Self {
        ComplexityTerm {
            prior: BayesPrior::from_config(c),
            coef: c.kl_coef,
        }
    }
}

/// The minibatch's tensors, gathered from the rollout for envs `idx`.
struct Minibatch {
    input: SeqInput,
    state: Tensor<2>,
    actions: Tensor<2>,
    old_log_probs: Tensor<1>,
    old_values: Tensor<1>,
    advantages: Tensor<1>,
    returns: Tensor<1>,
}

fn gather(
    r: &Rollout,
    idx: &[usize],
    adv: &[f32],
    ret: &[f32],
    state_dim: usize,
    device: &Device,
) -> Minibatch {
    let (t, e, b) = (r.steps, r.envs, idx.len());
    let mut steps = Vec::with_capacity(t);
    for o in &r.obs {
        let mut sub = o.like(b);
        for (j, &i) in idx.iter().enumerate() {
            sub.copy_env_from(j, o, i);
        }
        steps.push(sub);
    }
    let refs: Vec<&FeatureBatch> = steps.iter().collect();
    let pick = |v: &[f32]| -> Vec<f32> {
        let mut out = Vec::with_capacity(t * b);
        for s in 0..t {
            for &i in idx {
                out.push(v[s * e + i]);
            }
        }
        out
    };
    let mut continuing = Vec::with_capacity(t * b);
    let mut actions = Vec::with_capacity(t * b * ACTION_DIM);
    for s in 0..t {
        for &i in idx {
            continuing.push(r.continuing[s * e + i]);
            actions.extend_from_slice(&r.actions[(s * e + i) * ACTION_DIM..][..ACTION_DIM]);
        }
    }
    let mut state = Vec::with_capacity(b * state_dim);
    for &i in idx {
        state.extend_from_slice(&r.start_state[i * state_dim..(i + 1) * state_dim]);
    }
    Minibatch {
        input: SeqInput::from_observations(&refs, &continuing, device),
        state: tensor(state, [b, state_dim], device),
        actions: tensor(actions, [t * b, ACTION_DIM], device),
        old_log_probs: tensor(pick(&r.log_probs), [t * b], device),
        old_values: tensor(pick(&r.values), [t * b], device),
        advantages: tensor(pick(adv), [t * b], device),
        returns: tensor(pick(ret), [t * b], device),
    }
}

/// Rescales every gradient of `model` in `grads` by min(1, max_norm / (‖g‖ + 10⁻⁶)), ‖g‖ the
/// L2 norm of all of them together (PyTorch's `clip_grad_norm_`); returns ‖g‖.
pub fn clip_global_norm(model: &ActorCritic, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    use burn::module::{ModuleVisitor, Param};
    struct SquaredNorm<'a> {
        grads: &'a GradientsParams,
        sum: Option<Tensor<1>>,
    }
    impl ModuleVisitor for SquaredNorm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.get::<D>(param.id) {
                let s = g.square().sum();
                self.sum = Some(match self.sum.take() {
                    Some(acc) => acc + s,
                    None => s,
                });
            }
        }
    }
    struct Scale<'a> {
        grads: &'a mut GradientsParams,
        factor: f64,
    }
    impl ModuleVisitor for Scale<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if let Some(g) = self.grads.remove::<D>(param.id) {
                self.grads.register(param.id, g * self.factor);
            }
        }
    }
    let mut norm = SquaredNorm { grads, sum: None };
    model.visit(&mut norm);
    let Some(sum) = norm.sum else { return 0.0 };
    let total = f64::from(sum.into_scalar::<f32>()).sqrt();
    let factor = max_norm / (total + 1e-6);
    if factor < 1.0 {
        model.visit(&mut Scale { grads, factor });
    }
    total
}

/// One PPO update (all epochs and minibatches) of `model` on `rollout`. Fails on a non-finite
/// loss, leaving the caller's last checkpoint as the last good state.
#[allow(clippy::too_many_arguments)]
pub fn update(
    mut model: ActorCritic,
    optim: &mut ModuleOptimizer,
    rollout: &Rollout,
    cfg: &TrainConfig,
    lr: f64,
    complexity: ComplexityTerm,
    shuffle: &mut ChaCha8Rng,
    device: &Device,
) -> anyhow::Result<(ActorCritic, UpdateStats)> {
    let (adv, ret) = advantages_and_returns(rollout, cfg);
    let state_dim = model.state_dim();
    let per_batch = rollout.envs / cfg.minibatches;
    let mut order: Vec<usize> = (0..rollout.envs).collect();
    let mut sums = UpdateStats::default();
    let mut count = 0.0;
    // The rollout's weight sample, uploaded once for every minibatch of every epoch.
    let noise = rollout
        .weight_noise
        .as_ref()
        .map(|n| model.upload_noise(n, device));
    for _ in 0..cfg.epochs {
        order.shuffle(shuffle);
        for idx in order.chunks(per_batch) {
            let mb = gather(rollout, idx, &adv, &ret, state_dim, device);
            let out = model.forward(&mb.input, mb.state, noise.as_ref());
            let log_std = model.log_std.val();
            let new_log_probs = gaussian_log_prob(out.mean, log_std.clone(), mb.actions);
            let cost = noise.as_ref().map(|n| {
                let model = &model;
                let cost = move || model.complexity_cost(n, complexity.prior, device);
                (cost, complexity.coef)
            });
            let terms = minibatch_loss(
                cfg,
                LossInputs {
                    new_log_probs,
                    old_log_probs: mb.old_log_probs,
                    advantages: mb.advantages,
                    values: out.value,
                    old_values: mb.old_values,
                    returns: mb.returns,
                    log_std,
                    complexity_cost: cost,
                },
            );
            if let Some(cost) = terms.complexity_cost {
                sums.kl_bnn += f64::from(cost.into_scalar::<f32>());
            }
            let loss_value = terms.loss.clone().into_scalar::<f32>();
            anyhow::ensure!(
                loss_value.is_finite(),
                "non-finite PPO loss ({loss_value}); training stopped"
            );
            let mut grads = GradientsParams::from_grads(terms.loss.backward(), &model);
            if cfg.grad_clip == GradClip::Global && cfg.max_grad_norm > 0.0 {
                clip_global_norm(&model, &mut grads, cfg.max_grad_norm);
            }
            model = optim.step(lr, model, grads);
            let ratio = terms.ratio.detach();
            let log_ratio = terms.log_ratio.detach();
            let approx_kl = ((ratio.clone() - 1.0) - log_ratio)
                .mean()
                .into_scalar::<f32>();
            let clipfrac = (ratio - 1.0)
                .abs()
                .greater_elem(cfg.clip)
                .float()
                .mean()
                .into_scalar::<f32>();
            sums.policy_loss += f64::from(terms.policy_loss.into_scalar::<f32>());
            sums.value_loss += f64::from(terms.value_loss.into_scalar::<f32>());
            sums.entropy += f64::from(terms.entropy.into_scalar::<f32>());
            sums.approx_kl += f64::from(approx_kl);
            sums.clipfrac += f64::from(clipfrac);
            count += 1.0;
        }
    }
    let stats = UpdateStats {
        policy_loss: sums.policy_loss / count,
        value_loss: sums.value_loss / count,
        entropy: sums.entropy / count,
        approx_kl: sums.approx_kl / count,
        clipfrac: sums.clipfrac / count,
        explained_variance: explained_variance(&rollout.values, &ret),
        kl_bnn: sums.kl_bnn / count,
    };
    Ok((model, stats))
}

#[cfg(test)]
mod tests;
