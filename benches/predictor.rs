//! Batched predictor inference for RL: all 320 humans of 16 environments in one call, run
//! whole or as two parts on parallel threads (`predictor.parallel_parts`).
//!
//! Run: `cargo bench --bench predictor`.

use std::hint::black_box;

/// The allocator the binary uses (see src/main.rs).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use bnbrl::config::{Config, GstConfig};
use bnbrl::predict::const_vel::ConstantVelocity;
use bnbrl::predict::gst::{GstPredictor, cpu_device};
use bnbrl::predict::{ObservationWindows, Prediction, Predictor};
use criterion::{Criterion, criterion_group, criterion_main};

/// 16 scenes of 20 humans from real episodes at FoV 270°, with their real visibility
/// (`all_visible = false`, what RL sees) or with every human visible (the worst case).
fn batch(all_visible: bool) -> ObservationWindows {
    let config = Config::default();
    let mut obs = ObservationWindows::new(16, config.sim.human_count);
    for s in 0..16 {
        let set = bnbrl::eval::windows::episode_windows(&config, 100 + s as u64, 4);
        let (one, _, _) = set.batch(&[0]);
        let (p, v) = (one.positions.len(), one.visible.len());
        obs.positions[s * p..(s + 1) * p].copy_from_slice(&one.positions);
        if all_visible {
            obs.visible[s * v..(s + 1) * v].fill(true);
        } else {
            obs.visible[s * v..(s + 1) * v].copy_from_slice(&one.visible);
        }
    }
    obs
}

fn predictors(c: &mut Criterion) {
    let mut out = Prediction::default();
    let device = cpu_device();
    device.seed(1);
    for (label, all_visible) in [("fov270", false), ("all_visible", true)] {
        let obs = batch(all_visible);
        for edge_heads in [0, 2] {
            let model = GstConfig {
                edge_heads,
                ..GstConfig::default()
            }
            .init(&device);
            // One part (one thread) and the default two parts on rayon's pool.
            for parts in [1, 2] {
                let mut gst =
                    GstPredictor::from_model(model.clone(), device.clone()).with_parts(parts);
                c.bench_function(
                    &format!(
                        "gst/edge_heads_{edge_heads}/16_envs_320_humans_{label}/parts_{parts}"
                    ),
                    |b| b.iter(|| gst.predict(black_box(&obs), &mut out).unwrap()),
                );
            }
        }
    }
    // Consecutive steps through the predictor's per-call entry point for a continuing batch.
    let calls = bnbrl::eval::windows::consecutive_batches(&Config::default(), 100, 16, 60);
    let model = GstConfig::default().init(&device);
    let mut gst = GstPredictor::from_model(model, device.clone()).with_parts(2);
    let mut call = 0;
    c.bench_function(
        "gst/edge_heads_0/16_envs_consecutive_steps_fov270/parts_2",
        |b| {
            b.iter(|| {
                call = (call + 1) % calls.len();
                gst.predict_next(black_box(&calls[call]), &mut out).unwrap()
            })
        },
    );
    let obs = batch(false);
    let mut cv = ConstantVelocity::new(0.05);
    c.bench_function("const_vel/16_envs_320_humans", |b| {
        b.iter(|| cv.predict(black_box(&obs), &mut out).unwrap())
    });
}

criterion_group!(benches, predictors);
criterion_main!(benches);
