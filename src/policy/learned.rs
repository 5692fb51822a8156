//! Acting with a learned actor-critic: one batched forward for all environments per step,
//! recurrent state kept per environment, Gaussian action noise from a seeded generator.

use burn::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::features::Observations;
use super::net::{ACTION_DIM, ActorCritic, SeqInput, SeqOutput};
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
pub struct Agent {
    pub model: ActorCritic,
    device: Device,
    envs: usize,
    /// `[E, S]`.
    state: Vec<f32>,
    log_std: Vec<f32>,
}

impl Agent {
    pub fn new(model: ActorCritic, device: Device, envs: usize) -> Self {
        let s = model.state_dim();
        let mut agent = Agent {
            model,
            device,
            envs,
            state: vec![0.0; envs * s],
            log_std: Vec::new(),
        };
        agent.refresh_log_std();
        agent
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

    /// The recurrent state of every environment, `[E, S]`.
    pub fn state(&self) -> &[f32] {
        &self.state
    }

    pub fn set_state(&mut self, state: &[f32]) {
        self.state.copy_from_slice(state);
    }

    /// One network step on `obs` from the current recurrent state (which it does not change).
    fn step(&self, obs: &Observations, keep: &[bool]) -> SeqOutput {
        let state = tensor(
            self.state.clone(),
            [self.envs, self.model.state_dim()],
            &self.device,
        );
        let input = SeqInput::from_observations(&[obs], keep, &self.device);
        self.model.forward(&input, state)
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
        let output = self.step(obs, keep);
        let mean = output.mean.into_data().try_to_vec::<f32>().unwrap();
        out.values = output.value.into_data().try_to_vec::<f32>().unwrap();
        self.state = output.state.into_data().try_to_vec::<f32>().unwrap();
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
        self.step(obs, keep)
            .value
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    }
}
