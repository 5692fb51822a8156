//! Tensor conversion, in one place: a sequence of observations into the networks' input tensors.

use burn::prelude::*;

use crate::nn::tensor;
use crate::policy::features::{BELIEF_FEATURES, FeatureBatch, HUMAN_FEATURES, ROBOT_FEATURES};

/// A sequence of observations as tensors.
pub struct SeqInput {
    pub steps: usize,
    pub envs: usize,
    pub humans: usize,
    /// `[T·B, ROBOT_FEATURES]`.
    pub robot: Tensor<2>,
    /// `[T·B, W, HUMAN_FEATURES]`: the first W ≤ H distance-sorted slots.
    pub human: Tensor<3>,
    /// `[T·B, W]`.
    pub mask: Tensor<2>,
    /// `[T·B, H, 2]`.
    pub id_position: Tensor<3>,
    /// Per step `[B, 1]`: 0 where an episode starts at that step (the recurrent state is
    /// reset). Uploaded per step, so the recurrent loop slices nothing.
    pub continuing: Vec<Tensor<2>>,
    /// DS-RNN per step `[B·H, 1]`: the episode goes on and the same person was detected at the
    /// previous step too (the spatial edge state carries over).
    pub keep_edge: Vec<Tensor<2>>,
    /// DS-RNN per step `[B, H]`: detected now.
    pub seen: Vec<Tensor<2>>,
    /// Belief-aided kinds: `[T·B, H, BELIEF_FEATURES]` (all slots; the flattened-belief MLP
    /// needs them all) and the belief mask `[T·B, H]`.
    pub belief: Option<(Tensor<3>, Tensor<2>)>,
    /// Largest number of beliefs in any row (≥ 1): attention may drop the slots after it.
    pub belief_width: usize,
}

impl SeqInput {
    /// The one place where observations become network tensors. `steps[t]` holds the B
    /// environments' observations at step t; `continuing[t·B + b]` is false where env b starts an
    /// episode at step t.
    ///
    /// The distance-sorted human slots are cut to the largest number of detected humans in
    /// the batch: detected humans fill the first slots, and every slot after them is masked
    /// everywhere, so dropping those slots changes no output (tested) and saves most of the
    /// attention work at limited FoV.
    pub fn from_observations(
        steps: &[&FeatureBatch],
        continuing: &[bool],
        device: &Device,
    ) -> Self {
        Self::build(steps, continuing, device, true)
    }

    pub(super) fn build(
        steps: &[&FeatureBatch],
        continuing: &[bool],
        device: &Device,
        cut: bool,
    ) -> Self {
        let t = steps.len();
        let (b, h) = (steps[0].envs, steps[0].humans);
        assert_eq!(
            continuing.len(),
            t * b,
            "one continuing flag per env and step"
        );
        let cat = |f: &dyn Fn(&FeatureBatch) -> &Vec<f32>| -> Vec<f32> {
            let mut v = Vec::with_capacity(t * f(steps[0]).len());
            for s in steps {
                v.extend_from_slice(f(s));
            }
            v
        };
        let width = if cut {
            steps
                .iter()
                .flat_map(|o| o.mask.chunks(h))
                .map(|row| row.iter().filter(|&&m| m > 0.5).count())
                .max()
                .unwrap_or(0)
                .max(1)
        } else {
            h
        };
        let mut human = Vec::with_capacity(t * b * width * HUMAN_FEATURES);
        let mut mask = Vec::with_capacity(t * b * width);
        for o in steps {
            for row in 0..b {
                let first = row * h;
                human.extend_from_slice(
                    &o.human[first * HUMAN_FEATURES..(first + width) * HUMAN_FEATURES],
                );
                mask.extend_from_slice(&o.mask[first..first + width]);
            }
        }
        SeqInput {
            steps: t,
            envs: b,
            humans: h,
            robot: tensor(cat(&|o| &o.robot), [t * b, ROBOT_FEATURES], device),
            human: tensor(human, [t * b, width, HUMAN_FEATURES], device),
            mask: tensor(mask, [t * b, width], device),
            id_position: tensor(cat(&|o| &o.id_position), [t * b, h, 2], device),
            continuing: (0..t)
                .map(|s| {
                    let k = continuing[s * b..(s + 1) * b].iter();
                    tensor(k.map(|&k| f32::from(u8::from(k))).collect(), [b, 1], device)
                })
                .collect(),
            keep_edge: (0..t)
                .map(|s| {
                    let o = steps[s];
                    let v = (0..b * h)
                        .map(|i| {
                            let k = continuing[s * b + i / h];
                            if k { o.id_seen_before[i] } else { 0.0 }
                        })
                        .collect();
                    tensor(v, [b * h, 1], device)
                })
                .collect(),
            seen: steps
                .iter()
                .map(|o| tensor(o.id_seen.clone(), [b, h], device))
                .collect(),
            belief: (steps[0].beliefs > 0).then(|| {
                let n = steps[0].beliefs;
                (
                    tensor(cat(&|o| &o.belief), [t * b, n, BELIEF_FEATURES], device),
                    tensor(cat(&|o| &o.belief_mask), [t * b, n], device),
                )
            }),
            belief_width: steps
                .iter()
                .flat_map(|o| o.belief_mask.chunks(o.beliefs.max(1)))
                .map(|row| row.iter().filter(|&&m| m > 0.5).count())
                .max()
                .unwrap_or(0)
                .clamp(1, steps[0].beliefs.max(1)),
        }
    }
}
