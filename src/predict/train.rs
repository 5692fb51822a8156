//! Training and evaluation of the trajectory predictor: Gaussian NLL, Adam with cosine decay,
//! validation each epoch, a CSV log, atomic checkpoints every epoch and on Ctrl-C, and exact
//! resumption (the shuffle and the Gumbel noise of each epoch are derived from (seed, epoch),
//! so a resumed run replays the same batches).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use super::data::WindowSet;
use super::gst::{self, GstBatch, GstModel, GumbelSampling, cpu_device, gaussian_nll, temperature};
use super::{HORIZON, ObservationWindows, Prediction, Predictor};
use crate::config::Config;
use crate::sim::seeds::{mix64, rng_from};

/// Accuracy of a predictor on a set of windows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PredictionMetrics {
    /// Average displacement error over the K steps (m).
    pub ade_m: f64,
    /// Final displacement error at step K (m).
    pub fde_m: f64,
    /// Mean bivariate Gaussian NLL of the true positions (nats per step).
    pub nll: f64,
    /// Humans evaluated: predicted, with all K future positions of the same person.
    pub humans: usize,
}

/// True future positions `[W, N, K, 2]` and their mask `[W, N, K]` for a batch: the mask is set
/// for predicted humans at the steps that still belong to the same person (no respawn).
fn position_targets(
    obs: &ObservationWindows,
    future: &[f32],
    valid: &[bool],
) -> (Vec<f32>, Vec<f32>) {
    let agents = obs.agents();
    let mut mask = vec![0.0f32; agents * HORIZON];
    for a in 0..agents {
        if !obs.is_predictable(a) {
            continue;
        }
        for k in 0..HORIZON {
            let i = a * HORIZON + k;
            if !valid[i] {
                break;
            }
            mask[i] = 1.0;
        }
    }
    (future.to_vec(), mask)
}

/// ADE, FDE and NLL of `predictor` on every window of `set`, in batches of `batch` windows.
pub fn evaluate(
    predictor: &mut dyn Predictor,
    set: &WindowSet,
    batch: usize,
) -> Result<PredictionMetrics> {
    let (mut ade, mut fde, mut nll, mut humans, mut nll_terms) = (0.0, 0.0, 0.0, 0usize, 0usize);
    let mut out = Prediction::default();
    let indices: Vec<usize> = (0..set.windows).collect();
    for chunk in indices.chunks(batch.max(1)) {
        let (obs, future, valid) = set.batch(chunk);
        predictor.predict(&obs, &mut out)?;
        for a in 0..obs.agents() {
            if !out.predicted[a] || !(0..HORIZON).all(|k| valid[a * HORIZON + k]) {
                continue;
            }
            humans += 1;
            let mut sum = 0.0;
            for k in 0..HORIZON {
                let i = a * HORIZON + k;
                let (px, py) = (f64::from(out.means[i * 2]), f64::from(out.means[i * 2 + 1]));
                let (tx, ty) = (f64::from(future[i * 2]), f64::from(future[i * 2 + 1]));
                let err = ((px - tx).powi(2) + (py - ty).powi(2)).sqrt();
                sum += err;
                if k == HORIZON - 1 {
                    fde += err;
                }
                let (sx, sy) = (
                    f64::from(out.sigmas[i * 2]).max(1e-4),
                    f64::from(out.sigmas[i * 2 + 1]).max(1e-4),
                );
                let rho = f64::from(out.rhos[i]).clamp(-0.99, 0.99);
                let (zx, zy) = ((tx - px) / sx, (ty - py) / sy);
                let one_minus = 1.0 - rho * rho;
                nll += (2.0 * std::f64::consts::PI).ln()
                    + sx.ln()
                    + sy.ln()
                    + 0.5 * one_minus.ln()
                    + (zx * zx + zy * zy - 2.0 * rho * zx * zy) / (2.0 * one_minus);
                nll_terms += 1;
            }
            ade += sum / HORIZON as f64;
        }
    }
    anyhow::ensure!(humans > 0, "no window has a human to evaluate");
    Ok(PredictionMetrics {
        ade_m: ade / humans as f64,
        fde_m: fde / humans as f64,
        nll: nll / nll_terms as f64,
        humans,
    })
}

/// Progress of a training run, saved with every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainProgress {
    /// Epoch in progress (0-based) and the batches of it already done.
    pub epoch: usize,
    pub batch: usize,
    /// Optimiser updates so far.
    pub updates: usize,
    pub best_val_nll: f64,
}

/// One line of `train_log.csv`.
#[derive(Debug, Serialize)]
struct LogRow {
    epoch: usize,
    updates: usize,
    train_nll: f64,
    val_nll: f64,
    val_ade_m: f64,
    val_fde_m: f64,
    lr: f64,
    tau: f32,
    seconds: f64,
}

pub struct TrainOptions {
    pub progress: bool,
    pub resume: bool,
    /// Stop after this many updates in this invocation (tests, and splitting long runs).
    pub max_updates: Option<usize>,
}

/// What a training run leaves behind.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    pub model_path: PathBuf,
    pub last_val: Option<PredictionMetrics>,
    pub interrupted: bool,
}

struct Paths {
    model: PathBuf,
    checkpoint_model: PathBuf,
    checkpoint_optim: PathBuf,
    checkpoint_state: PathBuf,
    log: PathBuf,
    config: PathBuf,
}

impl Paths {
    fn new(out: &Path) -> Self {
        let ck = out.join("checkpoint");
        Paths {
            model: out.join("model.bpk"),
            checkpoint_model: ck.join("model.bpk"),
            checkpoint_optim: ck.join("optimizer.bpk"),
            checkpoint_state: ck.join("state.toml"),
            log: out.join("train_log.csv"),
            config: out.join("config.toml"),
        }
    }
}

fn cosine_lr(lr: f64, lr_final: f64, update: usize, total: usize) -> f64 {
    let frac = (update as f64 / total.max(1) as f64).min(1.0);
    lr_final + 0.5 * (lr - lr_final) * (1.0 + (std::f64::consts::PI * frac).cos())
}

/// Trains the GST predictor on `train`, validating on `val` after every epoch.
pub fn train(
    config: &Config,
    train: &WindowSet,
    val: &WindowSet,
    opts: &TrainOptions,
) -> Result<TrainOutcome> {
    let t = &config.predictor.train;
    let paths = Paths::new(&t.out_dir);
    std::fs::create_dir_all(t.out_dir.join("checkpoint"))
        .with_context(|| format!("cannot create {}", t.out_dir.display()))?;
    anyhow::ensure!(
        train.windows > 0 && val.windows > 0,
        "the window file has an empty split"
    );
    anyhow::ensure!(
        train.humans == config.sim.human_count,
        "the windows have {} humans per scene but the config has sim.human_count = {}",
        train.humans,
        config.sim.human_count
    );

    let device = cpu_device().autodiff();
    // Initial weights from the run's own generator: burn's process-wide one is shared with
    // whatever else runs in the process (tests in parallel), so `device.seed` alone did not
    // make them a function of `train.seed`.
    let mut model: GstModel = crate::nn::seeded_init(config.predictor.gst.init(&device), t.seed);
    let clip = (t.grad_clip_norm > 0.0).then_some(
        burn::grad_clipping::GradientClippingConfig::Norm(t.grad_clip_norm),
    );
    let mut optim = AdamConfig::new().with_grad_clipping(clip).init();
    let mut progress = TrainProgress {
        epoch: 0,
        batch: 0,
        updates: 0,
        best_val_nll: f64::INFINITY,
    };
    if opts.resume {
        anyhow::ensure!(
            paths.checkpoint_state.exists(),
            "--resume: no checkpoint in {} (expected checkpoint/state.toml, model.bpk, optimizer.bpk)",
            t.out_dir.display()
        );
        let text = std::fs::read_to_string(&paths.checkpoint_state)?;
        progress = toml::from_str(&text).with_context(|| {
            format!(
                "{} is not a training state",
                paths.checkpoint_state.display()
            )
        })?;
        model = gst::load_model(&config.predictor.gst, &paths.checkpoint_model, &device)?;
        optim = optim.load(&paths.checkpoint_optim).map_err(|e| {
            anyhow::anyhow!(
                "cannot load optimizer state {}: {e}",
                paths.checkpoint_optim.display()
            )
        })?;
    } else {
        crate::files::write_atomic(&paths.config, config.to_toml())?;
        let mut w = csv::Writer::from_path(&paths.log)?;
        w.write_record([
            "epoch",
            "updates",
            "train_nll",
            "val_nll",
            "val_ade_m",
            "val_fde_m",
            "lr",
            "tau",
            "seconds",
        ])?;
        w.flush()?;
    }

    crate::progress::interrupt_requested(); // installs the Ctrl-C handler

    let batches_per_epoch = train.windows.div_ceil(t.batch_size);
    let total_updates = batches_per_epoch * t.epochs;
    let bar = crate::progress::bar(
        opts.progress,
        total_updates as u64,
        "training GST [{bar:30}] {pos}/{len} updates  {elapsed}<{eta}  {msg}",
    );
    bar.set_position(progress.updates as u64);
    let started = std::time::Instant::now();
    let mut updates_this_run = 0usize;
    let mut last_val = None;
    let save_checkpoint = |model: &GstModel,
                           optim: &burn::optim::ModuleOptimizer,
                           progress: &TrainProgress|
     -> Result<()> {
        gst::save_model(model, &paths.checkpoint_model)?;
        crate::files::save_optimizer(optim, &paths.checkpoint_optim)?;
        crate::files::write_atomic(&paths.checkpoint_state, toml::to_string(progress)?)
    };

    while progress.epoch < t.epochs {
        let epoch = progress.epoch;
        let mut order: Vec<usize> = (0..train.windows).collect();
        order.shuffle(&mut rng_from(mix64(t.seed ^ 0x5348_5546), epoch as u64));
        let mut gumbel_rng = rng_from(mix64(t.seed ^ 0x4755_4d42), epoch as u64);
        let (mut nll_sum, mut nll_n) = (0.0, 0usize);
        for (b, chunk) in order.chunks(t.batch_size).enumerate() {
            // Gumbel draws of skipped batches are replayed so a resumed epoch sees the same noise.
            let tau = temperature(
                config.predictor.gst.tau_start,
                config.predictor.gst.tau_end,
                progress.updates,
                total_updates,
            );
            let (obs, future, valid) = train.batch(chunk);
            if b < progress.batch {
                if config.predictor.gst.edge_heads > 0 {
                    let batch = GstBatch::from_observed(&obs, &cpu_device());
                    let _ = model.valid().forward(
                        &batch,
                        Some(GumbelSampling {
                            rng: &mut gumbel_rng,
                            tau,
                        }),
                    );
                }
                continue;
            }
            let batch = GstBatch::from_observed(&obs, &device);
            let (target, mask) = position_targets(&obs, &future, &valid);
            let (w, n) = (obs.scenes, obs.humans);
            let target =
                Tensor::<4>::from_data(TensorData::new(target, [w, n, HORIZON, 2]), &device);
            let mask = Tensor::<3>::from_data(TensorData::new(mask, [w, n, HORIZON]), &device);
            let gumbel = (config.predictor.gst.edge_heads > 0).then_some(GumbelSampling {
                rng: &mut gumbel_rng,
                tau,
            });
            let out = model.forward(&batch, gumbel);
            let loss = gaussian_nll(&out, target, mask, t.nll_beta);
            let loss_value: f32 = loss.clone().into_scalar::<f32>();
            anyhow::ensure!(
                loss_value.is_finite(),
                "non-finite training loss at epoch {epoch}, batch {b}; the last good checkpoint is in {}",
                t.out_dir.join("checkpoint").display()
            );
            let lr = cosine_lr(t.lr, t.lr_final, progress.updates, total_updates);
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(lr, model, grads);
            nll_sum += f64::from(loss_value);
            nll_n += 1;
            progress.updates += 1;
            progress.batch = b + 1;
            updates_this_run += 1;
            bar.inc(1);
            bar.set_message(format!(
                "NLL {:.3}  {:.1} updates/s",
                nll_sum / nll_n as f64,
                updates_this_run as f64 / started.elapsed().as_secs_f64()
            ));
            let limit = opts.max_updates.is_some_and(|m| updates_this_run >= m);
            if crate::progress::interrupt_requested() || limit {
                save_checkpoint(&model, &optim, &progress)?;
                gst::save_model(&model, &paths.model)?;
                bar.finish_and_clear();
                return Ok(TrainOutcome {
                    model_path: paths.model,
                    last_val,
                    interrupted: !limit,
                });
            }
        }
        // End of epoch: validate, log, checkpoint.
        let mut predictor = gst::GstPredictor::from_model(model.valid(), cpu_device());
        let metrics = evaluate(&mut predictor, val, 256)?;
        let lr = cosine_lr(t.lr, t.lr_final, progress.updates, total_updates);
        let tau = temperature(
            config.predictor.gst.tau_start,
            config.predictor.gst.tau_end,
            progress.updates,
            total_updates,
        );
        let mut log = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(std::fs::OpenOptions::new().append(true).open(&paths.log)?);
        log.serialize(LogRow {
            epoch,
            updates: progress.updates,
            train_nll: if nll_n > 0 {
                nll_sum / nll_n as f64
            } else {
                f64::NAN
            },
            val_nll: metrics.nll,
            val_ade_m: metrics.ade_m,
            val_fde_m: metrics.fde_m,
            lr,
            tau,
            seconds: started.elapsed().as_secs_f64(),
        })?;
        log.flush()?;
        progress.best_val_nll = progress.best_val_nll.min(metrics.nll);
        progress.epoch += 1;
        progress.batch = 0;
        last_val = Some(metrics);
        save_checkpoint(&model, &optim, &progress)?;
        gst::save_model(&model, &paths.model)?;
        bar.println(format!(
            "epoch {epoch}: val NLL {:.3}, ADE {:.3} m, FDE {:.3} m",
            metrics.nll, metrics.ade_m, metrics.fde_m
        ));
    }
    bar.finish_and_clear();
    Ok(TrainOutcome {
        model_path: paths.model,
        last_val,
        interrupted: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::predict::OBS_LEN;

    #[test]
    fn cosine_schedule_hits_both_ends() {
        assert!((cosine_lr(1e-3, 1e-4, 0, 100) - 1e-3).abs() < 1e-12);
        assert!((cosine_lr(1e-3, 1e-4, 100, 100) - 1e-4).abs() < 1e-12);
        assert!(cosine_lr(1e-3, 1e-4, 50, 100) < 1e-3);
    }

    #[test]
    fn position_targets_stop_at_respawns_and_skip_unpredicted_humans() {
        let mut obs = ObservationWindows::new(1, 2);
        for t in 0..OBS_LEN {
            obs.visible[t] = true;
        }
        let future = vec![1.0f32; 2 * HORIZON * 2];
        let mut valid = vec![true; 2 * HORIZON];
        valid[2] = false; // human 0 respawned at k = 2
        let (target, mask) = position_targets(&obs, &future, &valid);
        assert_eq!(&mask[..HORIZON], &[1.0, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(target, future);
        assert!(
            mask[HORIZON..].iter().all(|m| *m == 0.0),
            "human 1 is never visible"
        );
    }
}

#[cfg(test)]
mod training_tests {
    use super::*;
    use crate::eval::windows::collect;

    fn tiny_config(out: &Path) -> Config {
        let mut c = Config::default();
        c.predictor.data.train_episodes = 12;
        c.predictor.data.val_episodes = 3;
        c.predictor.train.epochs = 2;
        c.predictor.train.batch_size = 32;
        c.predictor.train.lr = 3e-3;
        c.predictor.train.out_dir = out.to_path_buf();
        c
    }

    #[test]
    fn a_few_epochs_on_a_tiny_set_lower_validation_nll() {
        let dir = tempfile::tempdir().unwrap();
        let config = tiny_config(dir.path());
        let file = collect(&config, false);
        let device = cpu_device();
        device.seed(config.predictor.train.seed);
        let untrained = config.predictor.gst.init(&device);
        let before = evaluate(
            &mut gst::GstPredictor::from_model(untrained, device),
            &file.val,
            64,
        )
        .unwrap();
        let opts = TrainOptions {
            progress: false,
            resume: false,
            max_updates: None,
        };
        let outcome = train(&config, &file.train, &file.val, &opts).unwrap();
        let after = outcome.last_val.unwrap();
        assert!(
            after.nll < before.nll,
            "validation NLL {} → {}",
            before.nll,
            after.nll
        );
        let log = std::fs::read_to_string(dir.path().join("train_log.csv")).unwrap();
        assert_eq!(log.lines().count(), 1 + 2, "header + one row per epoch");
        assert!(dir.path().join("config.toml").exists() && dir.path().join("model.bpk").exists());
    }

    #[test]
    fn interrupted_then_resumed_training_equals_an_uninterrupted_run() {
        let run = |split: bool| -> Vec<f32> {
            let dir = tempfile::tempdir().unwrap();
            let mut config = tiny_config(dir.path());
            config.predictor.data.train_episodes = 4;
            config.predictor.train.epochs = 2;
            let file = collect(&config, false);
            let per_epoch = file
                .train
                .windows
                .div_ceil(config.predictor.train.batch_size);
            if split {
                // Stop in the middle of the first epoch, then resume to the end.
                let opts = TrainOptions {
                    progress: false,
                    resume: false,
                    max_updates: Some(per_epoch / 2 + 1),
                };
                train(&config, &file.train, &file.val, &opts).unwrap();
                let opts = TrainOptions {
                    progress: false,
                    resume: true,
                    max_updates: None,
                };
                train(&config, &file.train, &file.val, &opts).unwrap();
            } else {
                let opts = TrainOptions {
                    progress: false,
                    resume: false,
                    max_updates: None,
                };
                train(&config, &file.train, &file.val, &opts).unwrap();
            }
            let m = gst::load_model(
                &config.predictor.gst,
                &dir.path().join("model.bpk"),
                &cpu_device(),
            )
            .unwrap();
            m.head.weight.val().into_data().try_to_vec::<f32>().unwrap()
        };
        assert_eq!(run(false), run(true));
    }

    #[test]
    fn resume_without_a_checkpoint_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let config = tiny_config(dir.path());
        let file = collect(&config, false);
        let opts = TrainOptions {
            progress: false,
            resume: true,
            max_updates: None,
        };
        let err = train(&config, &file.train, &file.val, &opts)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no checkpoint"), "{err}");
    }
}
