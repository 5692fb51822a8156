//! Acting with a learned actor-critic: one batched forward for all environments per step,
//! recurrent state kept per environment, Gaussian action noise from a seeded generator, the
//! weight samples of Bayesian networks, and ensembles of trained networks (evaluation).

use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::features::FeatureBatch;
use super::net::{ACTION_DIM, ActorCritic, DeviceNoise, SeqInput, WeightNoise};
use crate::nn::{gaussian_log_prob_f32, tensor};

/// What the policy did at one step, per environment.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decision {
    /// `[E, 2]` actions sent to the simulator (before its rescaling to v_max).
    pub actions: Vec<f32>,
    /// `[E]` log-probabilities of those actions.
    pub log_probs: Vec<f32>,
    /// `[E]` state values.
    pub values: Vec<f32>,
}

/// A network on the plain (non-autodiff) device and the recurrent state of each environment.
///
/// A Bayesian network acts under weight samples: in training one sample per rollout (which
/// the rollout keeps for the update); in evaluation the mean weights, or N samples run as N
/// networks side by side, each with its own recurrent state, whose mean actions are averaged.
/// An evaluation may also run several trained networks as one policy (an ensemble): every
/// network under every one of its weight samples is a member, and the members' mean actions
/// (and values) are averaged with equal weights.
pub struct Agent {
    /// The network training updates; an ensemble's first network.
    pub model: ActorCritic,
    /// An ensemble's further networks (evaluation only).
    others: Vec<ActorCritic>,
    device: Device,
    envs: usize,
    members: Vec<Member>,
    log_std: Vec<f32>,
}

/// One member's network step: `[E, 2]` means, `[E]` values, `[E, S]` new state.
struct MemberOutput {
    mean: Vec<f32>,
    value: Vec<f32>,
    state: Vec<f32>,
}

/// One network (0: `model`, i: `others[i - 1]`) under one weight sample (none: the mean
/// weights), uploaded once when it is set, and the `[E, S]` recurrent state it carries.
struct Member {
    network: usize,
    noise: Option<(WeightNoise, DeviceNoise)>,
    state: Vec<f32>,
}

impl Agent {
    pub fn new(model: ActorCritic, device: Device, envs: usize) -> Self {
        let s = model.state_dim();
        let mut agent = Agent {
            model,
            others: Vec::new(),
            device,
            envs,
            members: vec![Member {
                network: 0,
                noise: None,
                state: vec![0.0; envs * s],
            }],
            log_std: Vec::new(),
        };
        agent.refresh_log_std();
        agent
    }

    /// Acts as the ensemble of `model` and `others` from now on: network i (0: `model`) under
    /// each of the weight samples `samples[i]` (empty: its mean weights) is one member, every
    /// recurrent state zero; one network with samples is evaluation's "sample" and "mc:N".
    /// The log standard deviation stays `model`'s (evaluation acts with the mean action; it
    /// only enters the reported log-probabilities).
    pub fn with_ensemble(
        mut self,
        others: Vec<ActorCritic>,
        samples: Vec<Vec<WeightNoise>>,
    ) -> Self {
        assert_eq!(
            samples.len(),
            others.len() + 1,
            "one list of weight samples per network"
        );
        self.others = others;
        let mut members = Vec::new();
        for (network, network_samples) in samples.into_iter().enumerate() {
            let noises: Vec<Option<WeightNoise>> = if network_samples.is_empty() {
                vec![None]
            } else {
                network_samples.into_iter().map(Some).collect()
            };
            let state = vec![0.0; self.envs * self.network(network).state_dim()];
            for noise in noises {
                members.push(Member {
                    network,
                    noise: self.uploaded(network, noise),
                    state: state.clone(),
                });
            }
        }
        self.members = members;
        self
    }

    fn network(&self, index: usize) -> &ActorCritic {
        match index {
            0 => &self.model,
            i => &self.others[i - 1],
        }
    }

    /// Sets the weight sample of a single-network agent (training), keeping its state.
    pub fn set_weight_noise(&mut self, noise: Option<WeightNoise>) {
        assert_eq!(self.members.len(), 1, "training acts with one network");
        self.members[0].noise = self.uploaded(0, noise);
    }

    fn uploaded(
        &self,
        network: usize,
        noise: Option<WeightNoise>,
    ) -> Option<(WeightNoise, DeviceNoise)> {
        noise.map(|n| {
            let on_device = self.network(network).upload_noise(&n, &self.device);
            (n, on_device)
        })
    }

    /// The weight sample a single-network agent acts with.
    pub fn weight_noise(&self) -> Option<&WeightNoise> {
        self.members[0].noise.as_ref().map(|(n, _)| n)
    }

    /// Re-reads the log standard deviation after the weights were replaced.
    pub fn refresh_log_std(&mut self) {
        self.log_std = self
            .model
            .log_std
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
    }

    /// The recurrent state of every environment, `[E, S]` (of the first network).
    pub fn state(&self) -> &[f32] {
        &self.members[0].state
    }

    pub fn set_state(&mut self, state: &[f32]) {
        self.members[0].state.copy_from_slice(state);
    }

    /// One network step of every member on `obs` from its current recurrent state (which
    /// it does not change): per member (means, values, new state).
    fn step(&self, obs: &FeatureBatch, continuing: &[bool]) -> Vec<MemberOutput> {
        let input = SeqInput::from_observations(&[obs], continuing, &self.device);
        self.members
            .iter()
            .map(|m| {
                let network = self.network(m.network);
                let state = tensor(
                    m.state.clone(),
                    [self.envs, network.state_dim()],
                    &self.device,
                );
                let out = network.forward(&input, state, m.noise.as_ref().map(|(_, d)| d));
                MemberOutput {
                    mean: out.mean.into_data().try_to_vec::<f32>().unwrap(),
                    value: out.value.into_data().try_to_vec::<f32>().unwrap(),
                    state: out.state.into_data().try_to_vec::<f32>().unwrap(),
                }
            })
            .collect()
    }

    /// Averages over members (the only member's values unchanged).
    fn average(outputs: &[MemberOutput], pick: fn(&MemberOutput) -> &Vec<f32>) -> Vec<f32> {
        let mut sum = pick(&outputs[0]).clone();
        for o in &outputs[1..] {
            for (s, x) in sum.iter_mut().zip(pick(o)) {
                *s += x;
            }
        }
        let n = outputs.len() as f32;
        if outputs.len() > 1 {
            sum.iter_mut().for_each(|s| *s /= n);
        }
        sum
    }

    /// One step: `continuing[e]` is false where env e starts an episode with this observation.
    /// With `rng` the action is sampled from the Gaussian; without, it is the mean.
    pub fn act(
        &mut self,
        obs: &FeatureBatch,
        continuing: &[bool],
        rng: Option<&mut ChaCha8Rng>,
        out: &mut Decision,
    ) {
        let outputs = self.step(obs, continuing);
        let mean = Self::average(&outputs, |o| &o.mean);
        out.values = Self::average(&outputs, |o| &o.value);
        for (m, o) in self.members.iter_mut().zip(outputs) {
            m.state = o.state;
        }
        out.actions.clear();
        out.log_probs.clear();
        match rng {
            Some(rng) => {
                for m in mean.chunks(ACTION_DIM) {
                    let mut a = [0.0f32; ACTION_DIM];
                    for (i, x) in a.iter_mut().enumerate() {
                        let z: f32 = rng.sample(StandardNormal);
                        *x = m[i] + self.log_std[i].exp() * z;
                    }
                    out.log_probs
                        .push(gaussian_log_prob_f32(m, &self.log_std, &a));
                    out.actions.extend_from_slice(&a);
                }
            }
            None => {
                for m in mean.chunks(ACTION_DIM) {
                    out.log_probs
                        .push(gaussian_log_prob_f32(m, &self.log_std, m));
                }
                out.actions = mean;
            }
        }
    }

    /// Values of `obs` from the current recurrent state, without advancing it (the bootstrap
    /// value of a timed-out episode's last observation).
    pub fn values(&self, obs: &FeatureBatch, continuing: &[bool]) -> Vec<f32> {
        Self::average(&self.step(obs, continuing), |o| &o.value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{NetConfig, PolicyKind};

    const ENVS: usize = 3;
    const HUMANS: usize = 4;

    fn network(kind: PolicyKind, seed: u64) -> ActorCritic {
        crate::nn::seeded_init(
            ActorCritic::new(
                kind,
                &NetConfig::default().widths(),
                0.0,
                -5.0,
                HUMANS,
                &Device::flex(),
            ),
            seed,
        )
    }

    /// Observations whose every feature differs by step, environment and slot; every human
    /// and belief slot present.
    fn observations(kind: PolicyKind, step: usize) -> FeatureBatch {
        let mut obs = FeatureBatch::new(ENVS, HUMANS, kind.uses_beliefs());
        let wave = |v: &mut Vec<f32>, phase: usize| {
            for (i, x) in v.iter_mut().enumerate() {
                *x = ((i * 7 + phase * 13 + step * 29) as f32 * 0.37).sin();
            }
        };
        wave(&mut obs.robot, 1);
        wave(&mut obs.human, 2);
        wave(&mut obs.id_position, 3);
        wave(&mut obs.belief, 4);
        for m in [&mut obs.mask, &mut obs.id_seen, &mut obs.belief_mask] {
            m.fill(1.0);
        }
        obs
    }

    /// Mean actions and values of `agent` over three steps (the first one starting episodes).
    fn run(agent: &mut Agent, kind: PolicyKind) -> Vec<Decision> {
        (0..3)
            .map(|step| {
                let mut d = Decision::default();
                agent.act(&observations(kind, step), &[step > 0; ENVS], None, &mut d);
                d
            })
            .collect()
    }

    #[test]
    fn an_ensemble_acts_with_the_mean_of_its_networks_each_on_its_own_recurrent_state() {
        let device = Device::flex();
        for kind in [PolicyKind::GstHhAttn, PolicyKind::BnbrlPlus] {
            let (a, b) = (network(kind, 1), network(kind, 2));
            let alone_a = run(&mut Agent::new(a.clone(), device.clone(), ENVS), kind);
            let alone_b = run(&mut Agent::new(b.clone(), device.clone(), ENVS), kind);
            let mut ensemble =
                Agent::new(a, device.clone(), ENVS).with_ensemble(vec![b], vec![vec![], vec![]]);
            let together = run(&mut ensemble, kind);
            for (step, ((x, y), e)) in alone_a.iter().zip(&alone_b).zip(&together).enumerate() {
                assert_ne!(x.actions, y.actions, "{kind:?}: two different networks");
                for i in 0..e.actions.len() {
                    let mean = 0.5 * (x.actions[i] + y.actions[i]);
                    assert!(
                        (e.actions[i] - mean).abs() < 1e-5,
                        "{kind:?} step {step}: {} vs {mean}",
                        e.actions[i]
                    );
                }
                for i in 0..e.values.len() {
                    let mean = 0.5 * (x.values[i] + y.values[i]);
                    assert!((e.values[i] - mean).abs() < 1e-5, "{kind:?} step {step}");
                }
            }
        }
    }

    #[test]
    fn an_ensemble_of_one_network_with_itself_acts_like_that_network() {
        let kind = PolicyKind::BnbrlPlus;
        let device = Device::flex();
        let a = network(kind, 3);
        let alone = run(&mut Agent::new(a.clone(), device.clone(), ENVS), kind);
        let twice = run(
            &mut Agent::new(a.clone(), device.clone(), ENVS)
                .with_ensemble(vec![a], vec![vec![], vec![]]),
            kind,
        );
        for (x, y) in alone.iter().zip(&twice) {
            for (p, q) in x.actions.iter().zip(&y.actions) {
                assert!((p - q).abs() < 1e-6, "{p} vs {q}");
            }
        }
    }
}
