//! The Gumbel Social Transformer predictor (SPEC §3), in burn.
//!
//! Per observed step: the human's displacement and position are embedded (Linear 4→64), one pre-LayerNorm
//! transformer encoder layer lets it attend to the humans with a valid displacement at that
//! step (8 heads, feed-forward 128, residuals), and an LSTM(64) carries it over time. A
//! displacement at t is valid only when the human is visible at t and t−1, and a human whose
//! displacement is invalid keeps its LSTM state. The head Linear(64→5) gives
//! (μx, μy, log σx, log σy, atanh ρ) of the next displacement; decoding is recursive for K
//! steps, feeding μ back as the next displacement among the predicted humans. Only humans
//! visible at the last two observed steps are predicted.
//!
//! Uncertainty: the head's σ and ρ at step k describe the predicted *position* at t + k (the
//! network accumulates the uncertainty itself), and training minimises the bivariate NLL of
//! the true positions. A per-step displacement NLL with σ summed over steps assumes
//! independent step errors, which mis-states the strongly correlated errors of recursive
//! decoding (a turn persists): it trained worse on ADE here.
//!
//! Documented choices beyond the SPEC: the node feature is the displacement *and* the current
//! world-frame position (with displacements alone the attention cannot tell who is near whom,
//! and the model could not beat constant velocity); displacements and positions are scaled to
//! units of 0.25 m and 5 m inside the network; and by default (`residual = true`) the head's mean is a correction added to
//! the previous displacement, so an untrained model starts at constant velocity and training
//! learns the deviations from it.
//!
//! `edge_heads ≥ 1` adds GST's edge selector: per target and edge head, a logit for every
//! candidate neighbour, a hard straight-through Gumbel-softmax sample (temperature τ), and
//! attention restricted to the sampled neighbours. Training anneals τ linearly from
//! `tau_start` to `tau_end`; inference uses the noiseless mode of the selector (a documented
//! choice: deterministic predictions for RL).
//!
//! Tensor conversion happens in one place: [`GstBatch::from_observed`] builds every input
//! tensor from the plain-Rust batch, and [`GstOutput::write_prediction`] reads results back.

use burn::prelude::*;

mod batch;
mod io;
mod lstm;
mod model;
mod runtime;

pub use batch::{GstBatch, GstOutput, gaussian_nll};
pub use io::{load_model, save_model};
pub use model::{GstModel, GumbelSampling};
pub use runtime::GstPredictor;

/// Logit used for masked-out attention entries.
pub(super) const MASKED: f32 = -1e9;

/// log σ is clamped to this range before exponentiation (σ in [2.5e-3, 20] m).
pub(super) const LOG_SIGMA_RANGE: (f32, f32) = (-6.0, 3.0);

/// |ρ| stays below this, so the bivariate NLL stays finite.
pub(super) const RHO_MAX: f32 = 0.99;

/// Displacements enter and leave the network in units of 0.25 m (one step at walking speed),
/// so the layers see values of order one.
pub(super) const DISPLACEMENT_UNIT: f64 = 0.25;

/// Positions enter the network in units of 5 m (the sensor range).
pub(super) const POSITION_UNIT: f64 = 5.0;

/// Added to the head's log σ so that an untrained head starts at σ = 5 cm per step, the
/// scale of the constant-velocity error, instead of 1 m.
pub(super) const LOG_SIGMA_OFFSET: f32 = -3.0;

/// The CPU device every network of this crate runs on by default.
pub fn cpu_device() -> Device {
    Device::flex()
}

/// Linear annealing of the Gumbel temperature from `start` to `end` over `total` updates.
pub fn temperature(start: f32, end: f32, update: usize, total: usize) -> f32 {
    if total <= 1 {
        return end;
    }
    let frac = (update.min(total - 1)) as f32 / (total - 1) as f32;
    start + (end - start) * frac
}

#[cfg(test)]
mod tests;
