//! `[predictor]`: the trajectory predictor, its architecture, its training data and its training.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::errors::Checker;
use super::whole_number;

/// Which trajectory predictor the belief tracker, observations and rewards use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum PredictorKind {
    Gst,
    ConstVel,
}

/// The trajectory predictor (SPEC §3) and how it is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorConfig {
    pub kind: PredictorKind,
    /// GST weights (burnpack). A relative path that does not exist from the working directory
    /// is looked up under `$BNBRL_HOME` (default: the source folder the binary was built
    /// from).
    pub weights: PathBuf,
    /// Per-step standard deviation (m) the constant-velocity baseline reports, for its NLL.
    pub const_vel_sigma: f32,
    /// GST inference splits each batch into this many parts of whole scenes, run on parallel
    /// threads (**beyond the SPEC**; 1 runs it whole). Predictions differ from a whole-batch
    /// run in the last float bits at most; a run is reproducible for a fixed value on any
    /// machine.
    pub parallel_parts: usize,
    pub gst: GstConfig,
    pub data: PredictorDataConfig,
    pub train: PredictorTrainConfig,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        PredictorConfig {
            kind: PredictorKind::Gst,
            weights: PathBuf::from("models/gst/model.bpk"),
            const_vel_sigma: 0.05,
            parallel_parts: 2,
            gst: GstConfig::default(),
            data: PredictorDataConfig::default(),
            train: PredictorTrainConfig::default(),
        }
    }
}

/// GST architecture: the reference checkpoint's widths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GstConfig {
    #[serde(deserialize_with = "whole_number")]
    pub embed_dim: usize,
    #[serde(deserialize_with = "whole_number")]
    pub heads: usize,
    #[serde(deserialize_with = "whole_number")]
    pub ff_dim: usize,
    #[serde(deserialize_with = "whole_number")]
    pub lstm_dim: usize,
    /// 0: full attention among visible humans (the reference); ≥ 1: Gumbel edge selector heads.
    #[serde(deserialize_with = "whole_number")]
    pub edge_heads: usize,
    /// Width of each edge head's query/key projection.
    #[serde(deserialize_with = "whole_number")]
    pub edge_dim: usize,
    /// Gumbel-softmax temperature, annealed linearly over training.
    pub tau_start: f32,
    pub tau_end: f32,
    /// Head predicts the change from the previous displacement (constant velocity + learned
    /// correction) instead of the displacement itself.
    pub residual: bool,
}

impl Default for GstConfig {
    fn default() -> Self {
        GstConfig {
            embed_dim: 64,
            heads: 8,
            ff_dim: 128,
            lstm_dim: 64,
            edge_heads: 0,
            edge_dim: 8,
            tau_start: 0.5,
            tau_end: 0.03,
            residual: true,
        }
    }
}

/// Window collection for the predictor: ORCA-driven robot, FoV mask of `[sensor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorDataConfig {
    #[serde(deserialize_with = "whole_number")]
    pub train_episodes: usize,
    #[serde(deserialize_with = "whole_number")]
    pub val_episodes: usize,
    /// A window is taken every this many steps.
    #[serde(deserialize_with = "whole_number")]
    pub stride: usize,
    /// Base seed; predictor data has its own seed stream, disjoint from RL's.
    pub seed: u64,
    /// Output file of `bnbrl predictor collect`, input of `predictor train` / `eval`.
    pub path: PathBuf,
}

impl Default for PredictorDataConfig {
    fn default() -> Self {
        PredictorDataConfig {
            train_episodes: 1000,
            val_episodes: 100,
            stride: 2,
            seed: 3,
            path: PathBuf::from("data/gst_windows.bin"),
        }
    }
}

/// Predictor training: Gaussian NLL, Adam, cosine learning-rate decay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorTrainConfig {
    #[serde(deserialize_with = "whole_number")]
    pub epochs: usize,
    /// Windows (scenes) per minibatch.
    #[serde(deserialize_with = "whole_number")]
    pub batch_size: usize,
    pub lr: f64,
    /// Learning rate at the end of the cosine decay.
    pub lr_final: f64,
    /// Seed of weight initialisation, shuffling and Gumbel noise.
    pub seed: u64,
    /// Where weights, checkpoints, the training log and the resolved config go.
    pub out_dir: PathBuf,
    /// β of the β-NLL loss: 0 is the plain Gaussian NLL; larger values weight the terms by
    /// (σx·σy)^β so that the means keep learning on hard cases.
    pub nll_beta: f32,
    /// Each parameter tensor's gradient is rescaled to at most this L2 norm before the Adam
    /// step (burn clips per tensor); 0 disables.
    pub grad_clip_norm: f32,
}

impl Default for PredictorTrainConfig {
    fn default() -> Self {
        PredictorTrainConfig {
            epochs: 10,
            batch_size: 64,
            lr: 1e-3,
            lr_final: 1e-4,
            seed: 425,
            out_dir: PathBuf::from("models/gst"),
            nll_beta: 0.5,
            grad_clip_norm: 1.0,
        }
    }
}

impl PredictorConfig {
    pub(super) fn check(&self, c: &mut Checker) {
        let p = self;
        c.count("predictor.parallel_parts", p.parallel_parts, 1, 64);
        c.closed(
            "predictor.const_vel_sigma",
            f64::from(p.const_vel_sigma),
            1e-4,
            10.0,
        );
        c.count("predictor.gst.embed_dim", p.gst.embed_dim, 1, 4096);
        c.count("predictor.gst.heads", p.gst.heads, 1, 64);
        if !p.gst.embed_dim.is_multiple_of(p.gst.heads.max(1)) {
            c.fail(
                "predictor.gst.heads",
                p.gst.heads.to_string(),
                format!("a divisor of predictor.gst.embed_dim ({})", p.gst.embed_dim),
            );
        }
        c.count("predictor.gst.ff_dim", p.gst.ff_dim, 1, 16384);
        c.count("predictor.gst.lstm_dim", p.gst.lstm_dim, 1, 4096);
        c.count("predictor.gst.edge_heads", p.gst.edge_heads, 0, 64);
        c.count("predictor.gst.edge_dim", p.gst.edge_dim, 1, 1024);
        c.open_closed(
            "predictor.gst.tau_start",
            f64::from(p.gst.tau_start),
            0.0,
            100.0,
        );
        c.open_closed(
            "predictor.gst.tau_end",
            f64::from(p.gst.tau_end),
            0.0,
            100.0,
        );
        c.count(
            "predictor.data.train_episodes",
            p.data.train_episodes,
            1,
            10_000_000,
        );
        c.count(
            "predictor.data.val_episodes",
            p.data.val_episodes,
            1,
            10_000_000,
        );
        c.count("predictor.data.stride", p.data.stride, 1, 10_000);
        c.count("predictor.train.epochs", p.train.epochs, 1, 100_000);
        c.count(
            "predictor.train.batch_size",
            p.train.batch_size,
            1,
            1_000_000,
        );
        c.open_closed("predictor.train.lr", p.train.lr, 0.0, 10.0);
        c.open_closed("predictor.train.lr_final", p.train.lr_final, 0.0, 10.0);
        c.closed(
            "predictor.train.nll_beta",
            f64::from(p.train.nll_beta),
            0.0,
            2.0,
        );
    }
}
