//! Acting with a learned actor-critic: one batched forward for all environments per step,
//! recurrent state kept per environment, Gaussian action noise from a seeded generator, and
//! the weight samples of Bayesian networks.

use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::features::Observations;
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
pub struct Agent {
    pub model: ActorCritic,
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

/// One weight sample (none: the mean weights), uploaded once when it is set, and the
/// `[E, S]` recurrent state it carries.
struct Member {
    noise: Option<(WeightNoise, DeviceNoise)>,
    state: Vec<f32>,
}

impl Agent {
    pub fn new(model: ActorCritic, device: Device, envs: usize) -> Self {
        let s = model.state_dim();
        let mut agent = Agent {
            model,
            device,
            envs,
            members: vec![Member {
                noise: None,
                state: vec![0.0; envs * s],
            }],
            log_std: Vec::new(),
        };
        agent.refresh_log_std();
        agent
    }

    /// Acts with these weight samples from now on, one network each, every recurrent state
    /// zero (evaluation's "sample" and "mc:N"). An empty list means the mean weights.
    pub fn with_weight_samples(mut self, samples: Vec<WeightNoise>) -> Self {
        let zeros = vec![0.0; self.envs * self.model.state_dim()];
        let noises: Vec<Option<WeightNoise>> = if samples.is_empty() {
            vec![None]
        } else {
            samples.into_iter().map(Some).collect()
        };
        self.members = noises
            .into_iter()
            .map(|n| Member {
                noise: self.uploaded(n),
                state: zeros.clone(),
            })
            .collect();
        self
    }

    /// Sets the weight sample of a single-network agent (training), keeping its state.
    pub fn set_weight_noise(&mut self, noise: Option<WeightNoise>) {
        assert_eq!(self.members.len(), 1, "training acts with one network");
        self.members[0].noise = self.uploaded(noise);
    }

    fn uploaded(&self, noise: Option<WeightNoise>) -> Option<(WeightNoise, DeviceNoise)> {
        noise.map(|n| {
            let on_device = self.model.upload_noise(&n, &self.device);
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
    fn step(&self, obs: &Observations, keep: &[bool]) -> Vec<MemberOutput> {
        let input = SeqInput::from_observations(&[obs], keep, &self.device);
        self.members
            .iter()
            .map(|m| {
                let state = tensor(
                    m.state.clone(),
                    [self.envs, self.model.state_dim()],
                    &self.device,
                );
                let out = self
                    .model
                    .forward(&input, state, m.noise.as_ref().map(|(_, d)| d));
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

    /// One step: `keep[e]` is false where env e starts an episode with this observation.
    /// With `rng` the action is sampled from the Gaussian; without, it is the mean.
    pub fn act(
        &mut self,
        obs: &Observations,
        keep: &[bool],
        rng: Option<&mut ChaCha8Rng>,
        out: &mut Decision,
    ) {
        let outputs = self.step(obs, keep);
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
    pub fn values(&self, obs: &Observations, keep: &[bool]) -> Vec<f32> {
        Self::average(&self.step(obs, keep), |o| &o.value)
    }
}
