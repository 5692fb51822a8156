//! Trajectory prediction (SPEC §3): Û_{t+1:t+K} = f(U_{t−L:t−1}, M_{t−L:t−1}).
//!
//! Every predictor takes a batch of scenes (one scene per environment, a fixed number of human
//! slots each) with L observed positions and visibility flags per human, and returns K future
//! positions in the world frame, their accumulated standard deviations and correlations, and
//! which humans were predicted at all (visible at the last two observed steps). Scenes never
//! see each other: batching scenes is the block-diagonal mask across environments.

pub mod const_vel;
pub mod data;
pub mod gst;
pub mod history;
pub mod train;

use anyhow::Result;

use crate::config::{PredictorConfig, PredictorKind};

/// L: observed steps per window.
pub const OBS_LEN: usize = 5;
/// K: predicted steps (1.25 s at dt = 0.25 s).
pub const HORIZON: usize = 5;

/// A batch of observation windows. Layouts are row-major:
/// `positions[((s * humans + h) * OBS_LEN + t) * 2 + xy]`, `visible[(s * humans + h) * OBS_LEN + t]`,
/// with t = 0 the oldest step and t = OBS_LEN − 1 the current one. Positions of invisible
/// entries are ignored.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObservationWindows {
    pub scenes: usize,
    pub humans: usize,
    pub positions: Vec<f32>,
    pub visible: Vec<bool>,
}

impl ObservationWindows {
    pub fn new(scenes: usize, humans: usize) -> Self {
        ObservationWindows {
            scenes,
            humans,
            positions: vec![0.0; scenes * humans * OBS_LEN * 2],
            visible: vec![false; scenes * humans * OBS_LEN],
        }
    }

    /// Changes the number of scenes (reusing the buffers: no allocation below the largest
    /// size seen).
    pub fn set_scenes(&mut self, scenes: usize) {
        self.scenes = scenes;
        self.positions
            .resize(scenes * self.humans * OBS_LEN * 2, 0.0);
        self.visible.resize(scenes * self.humans * OBS_LEN, false);
    }

    pub fn agents(&self) -> usize {
        self.scenes * self.humans
    }

    pub fn position(&self, agent: usize, t: usize) -> [f32; 2] {
        let i = (agent * OBS_LEN + t) * 2;
        [self.positions[i], self.positions[i + 1]]
    }

    pub fn is_visible(&self, agent: usize, t: usize) -> bool {
        self.visible[agent * OBS_LEN + t]
    }

    /// Whether an agent is predicted: visible at the last two observed steps.
    pub fn is_predictable(&self, agent: usize) -> bool {
        self.is_visible(agent, OBS_LEN - 1) && self.is_visible(agent, OBS_LEN - 2)
    }
}

/// Predictions for a batch. `means[(agent * HORIZON + k) * 2 + xy]` is the world-frame
/// position at t + k + 1; `sigmas` the accumulated standard deviation per axis (m); `rhos` the
/// per-step correlation; entries of agents that are not `predicted` are zero.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prediction {
    pub means: Vec<f32>,
    pub sigmas: Vec<f32>,
    pub rhos: Vec<f32>,
    pub predicted: Vec<bool>,
}

impl Prediction {
    pub fn resize(&mut self, agents: usize) {
        self.means.clear();
        self.means.resize(agents * HORIZON * 2, 0.0);
        self.sigmas.clear();
        self.sigmas.resize(agents * HORIZON * 2, 0.0);
        self.rhos.clear();
        self.rhos.resize(agents * HORIZON, 0.0);
        self.predicted.clear();
        self.predicted.resize(agents, false);
    }

    pub fn mean(&self, agent: usize, k: usize) -> [f32; 2] {
        let i = (agent * HORIZON + k) * 2;
        [self.means[i], self.means[i + 1]]
    }

    /// The world-frame positions of `agent` at t + 1 … t + K, if it was predicted.
    pub fn track(&self, agent: usize) -> Option<[[f32; 2]; HORIZON]> {
        (self.predicted.get(agent) == Some(&true))
            .then(|| std::array::from_fn(|k| self.mean(agent, k)))
    }
}

/// Something that predicts trajectories for a whole batch in one call.
///
/// `Send`: with `train.overlap_rollout` the environments (and their predictor) collect a
/// rollout on a second thread.
pub trait Predictor: Send {
    fn name(&self) -> &'static str;
    fn predict(&mut self, observed: &ObservationWindows, out: &mut Prediction) -> Result<()>;

    /// Predicts a batch that usually continues this predictor's previous `predict_next` batch
    /// (the same scenes, one step later), reusing the work both windows share where it can:
    /// GST keeps each observed step's encoder input from one call to the next. Every scene is
    /// checked against what was kept, so a batch that does not continue is still predicted
    /// correctly. Without memory this is [`Predictor::predict`].
    fn predict_next(&mut self, observed: &ObservationWindows, out: &mut Prediction) -> Result<()> {
        self.predict(observed, out)
    }

    /// Drops what `predict_next` keeps between calls, so the next call starts as if it were
    /// the first (training does this at every rollout start, where a resumed run begins).
    fn forget(&mut self) {}
}

/// The predictor the configuration names, with its weights loaded for GST.
pub fn build(config: &PredictorConfig) -> Result<Box<dyn Predictor>> {
    Ok(match config.kind {
        PredictorKind::ConstVel => {
            Box::new(const_vel::ConstantVelocity::new(config.const_vel_sigma))
        }
        PredictorKind::Gst => Box::new(gst::GstPredictor::load(config)?),
    })
}
