//! Inference: the predictor the belief tracker and the policies call, which compacts scenes to
//! their seen humans, splits a batch across threads, and reuses the encoder steps a scene
//! shares with its previous call.

use anyhow::Result;
use burn::module::Module;
use burn::prelude::*;

use crate::config::PredictorConfig;
use crate::predict::{HORIZON, OBS_LEN, ObservationWindows, Prediction, Predictor};

use super::lstm::CellMath;
use super::{GstBatch, GstModel, cpu_device, load_model};

/// Inference wrapper: the model in validation mode on the plain CPU device.
///
/// Humans invisible at every observed step neither are predicted nor influence anyone, so
/// each call first compacts every scene to its humans seen at least once (typically well under
/// half of them at FoV ≤ 270°), runs the network on that smaller batch, and scatters the
/// results back.
///
/// A batch is split into `parts` runs of whole scenes, one per thread of rayon's global pool
/// (`predictor.parallel_parts`): a training run is otherwise one thread of burn calls and
/// leaves the second core idle. Scenes never see each other, so a part predicts its scenes
/// as the whole batch would, up to float rounding where its compacted width differs; the
/// split depends only on the number of scenes and parts, never on the machine.
pub struct GstPredictor {
    pub(super) parts: Vec<BatchPart>,
}

/// One part's model handle and buffers.
pub(super) struct BatchPart {
    pub(super) model: GstModel,
    pub(super) device: Device,
    /// Scenes `first..first + count` of the batch.
    pub(super) first: usize,
    pub(super) count: usize,
    pub(super) compact: ObservationWindows,
    pub(super) compact_out: Prediction,
    pub(super) kept: Vec<Vec<usize>>,
    pub(super) memory: StepMemory,
}

/// Observed displacement steps per window (L − 1).
pub(super) const STEPS: usize = OBS_LEN - 1;

/// What a part keeps of its last `predict_next` call, per scene and human slot of the whole
/// batch: the network input of every observed displacement step (the 4 features and the
/// validity) and the LSTM input gates computed from it.
///
/// Why this is exact: a step's input gates depend only on that step's inputs of every human
/// of the scene (embedding, attention among the humans valid at that step, projection), never
/// on the window around it. When all of a scene's slots show at steps 0‥L−3 exactly the
/// inputs they showed at steps 1‥L−2 of the last call, those steps' gates are the kept ones,
/// and only the newest step goes through the spatial layer; any other scene (a new episode,
/// a respawned human, another batch) is computed afresh. Kept gates come from a batch of
/// another compacted width, so they can differ from a fresh computation by float rounding;
/// a run is deterministic as long as its sequence of calls is (training forgets at every
/// rollout start, where a resumed run starts).
#[derive(Default)]
pub(super) struct StepMemory {
    /// Scenes `first..first + count` of batches `humans` slots wide; empty when nothing is kept.
    pub(super) first: usize,
    pub(super) count: usize,
    pub(super) humans: usize,
    /// Per scene: whether its rows below hold a call.
    pub(super) filled: Vec<bool>,
    /// `[scene][human][step]`: features ×4, validity.
    pub(super) inputs: Vec<[f32; 5]>,
    /// `[scene][human][step][4·lstm]`.
    pub(super) gates: Vec<f32>,
    /// The next call's `inputs` and `gates`, written while the kept ones are read, then
    /// swapped in (reused buffers: no fresh pages per call).
    pub(super) next_inputs: Vec<[f32; 5]>,
    pub(super) next_gates: Vec<f32>,
    /// Scenes that continued a kept call so far (a diagnostic).
    pub(super) continued: u64,
}

impl StepMemory {
    pub(super) fn forget(&mut self) {
        self.filled.fill(false);
    }

    /// Fits the memory to scenes `first..first + count` of `humans` slots, forgetting
    /// everything if the shape changed.
    pub(super) fn fit(&mut self, first: usize, count: usize, humans: usize, gate_width: usize) {
        if (self.first, self.count, self.humans) != (first, count, humans) {
            (self.first, self.count, self.humans) = (first, count, humans);
            self.filled.clear();
            self.filled.resize(count, false);
            self.inputs.clear();
            self.inputs.resize(count * humans * STEPS, [0.0; 5]);
            self.gates.clear();
            self.gates.resize(count * humans * STEPS * gate_width, 0.0);
        }
    }
}

impl GstPredictor {
    pub fn load(config: &PredictorConfig) -> Result<Self> {
        let device = cpu_device();
        let weights = crate::files::shipped(&config.weights);
        let model = load_model(&config.gst, &weights, &device)?.valid();
        Ok(GstPredictor::from_model(model, device).with_parts(config.parallel_parts))
    }

    /// A predictor that runs every batch as one part (see [`GstPredictor::with_parts`]).
    pub fn from_model(model: GstModel, device: Device) -> Self {
        GstPredictor {
            parts: vec![BatchPart::new(model.valid(), device)],
        }
    }

    /// Splits every batch into up to `parts` (≥ 1) parts run in parallel.
    pub fn with_parts(mut self, parts: usize) -> Self {
        let first = &self.parts[0];
        let (model, device) = (first.model.clone(), first.device.clone());
        self.parts.resize_with(parts.max(1), || {
            BatchPart::new(model.clone(), device.clone())
        });
        self
    }
}

impl BatchPart {
    pub(super) fn new(model: GstModel, device: Device) -> Self {
        BatchPart {
            model,
            device,
            first: 0,
            count: 0,
            compact: ObservationWindows::default(),
            compact_out: Prediction::default(),
            kept: Vec::new(),
            memory: StepMemory::default(),
        }
    }

    /// Fills `self.compact` with the humans of this part's scenes that are visible at some
    /// step.
    pub(super) fn compact_scenes(&mut self, observed: &ObservationWindows) {
        let n = observed.humans;
        self.kept.resize_with(self.count, Vec::new);
        for (j, kept) in self.kept.iter_mut().enumerate() {
            let s = self.first + j;
            kept.clear();
            kept.extend((0..n).filter(|h| (0..OBS_LEN).any(|t| observed.is_visible(s * n + h, t))));
        }
        let width = self.kept.iter().map(Vec::len).max().unwrap_or(0).max(1);
        self.compact.scenes = self.count;
        self.compact.humans = width;
        self.compact.positions.clear();
        self.compact
            .positions
            .resize(self.count * width * OBS_LEN * 2, 0.0);
        self.compact.visible.clear();
        self.compact
            .visible
            .resize(self.count * width * OBS_LEN, false);
        for (j, kept) in self.kept.iter().enumerate() {
            for (i, &h) in kept.iter().enumerate() {
                let (src, dst) = ((self.first + j) * n + h, j * width + i);
                let (p, v) = (OBS_LEN * 2, OBS_LEN);
                self.compact.positions[dst * p..(dst + 1) * p]
                    .copy_from_slice(&observed.positions[src * p..(src + 1) * p]);
                self.compact.visible[dst * v..(dst + 1) * v]
                    .copy_from_slice(&observed.visible[src * v..(src + 1) * v]);
            }
        }
    }

    /// Predicts this part's scenes into `self.compact_out`; with `continuing`, reuses and
    /// updates the kept steps (see [`StepMemory`]).
    pub(super) fn run(&mut self, observed: &ObservationWindows, continuing: bool) -> Result<()> {
        self.compact_scenes(observed);
        let batch = GstBatch::from_observed(&self.compact, &self.device);
        let output = if continuing {
            let gates = self.gates_with_memory(&batch, observed.humans)?;
            self.model
                .forward_from_gates(&batch, gates, None, CellMath::Host)?
        } else {
            self.model.forward_inference(&batch)?
        };
        output.write_prediction(&batch, &mut self.compact_out)
    }

    /// Compact human `i`'s input at step `t` of scene `j` of `batch`.
    pub(super) fn input_at(batch: &GstBatch, j: usize, i: usize, t: usize) -> [f32; 5] {
        let a = (j * batch.humans + i) * STEPS + t;
        let f = &batch.features_host[a * 4..a * 4 + 4];
        [f[0], f[1], f[2], f[3], batch.valid_host[a]]
    }

    /// The observed steps' input gates of `batch` (this part's compacted scenes of a batch
    /// `humans` slots wide), from memory where a scene continues the last call; then
    /// remembers this call's.
    pub(super) fn gates_with_memory(
        &mut self,
        batch: &GstBatch,
        humans: usize,
    ) -> Result<Vec<Tensor<3>>> {
        let (scenes, width) = (batch.scenes, batch.humans);
        let g = 4 * self.model.lstm.dim;
        let memory = &mut self.memory;
        memory.fit(self.first, self.count, humans, g);
        let slot = |j: usize, h: usize, t: usize| (j * humans + h) * STEPS + t;
        // A scene continues when every slot's steps 0‥L−3 are the kept steps 1‥L−2 (slots
        // not in the compacted batch are invisible throughout: all-zero inputs).
        let continues: Vec<bool> = (0..scenes)
            .map(|j| {
                memory.filled[j]
                    && (0..humans).all(|h| {
                        let i = self.kept[j].iter().position(|&k| k == h);
                        (0..STEPS - 1).all(|t| {
                            let now = i.map_or([0.0; 5], |i| Self::input_at(batch, j, i, t));
                            now.map(f32::to_bits)
                                == memory.inputs[slot(j, h, t + 1)].map(f32::to_bits)
                        })
                    })
            })
            .collect();
        let read = |t: Tensor<3>| -> Result<Vec<f32>> {
            t.into_data()
                .try_into_vec::<f32>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))
        };
        let newest = read(self.model.observed_input_gates(batch, STEPS - 1))?;
        // The older steps of the scenes that do not continue, computed for those scenes only
        // (`fresh_row[j]`: scene j's row in them); all of the batch when none continues.
        let missed: Vec<usize> = (0..scenes).filter(|&j| !continues[j]).collect();
        let mut fresh_row = vec![usize::MAX; scenes];
        for (r, &j) in missed.iter().enumerate() {
            fresh_row[j] = r;
        }
        let fresh: Vec<Vec<f32>> = if missed.is_empty() {
            Vec::new()
        } else if missed.len() == scenes {
            (0..STEPS - 1)
                .map(|t| read(self.model.observed_input_gates(batch, t)))
                .collect::<Result<_>>()?
        } else {
            (0..STEPS - 1)
                .map(|t| read(self.model.observed_input_gates_of(batch, t, &missed)))
                .collect::<Result<_>>()?
        };
        // `[t][scene][compact human][g]`, and the memory rewritten for this call (slots not
        // in the compacted batch keep zeros: invisible throughout, their gates are never used).
        let mut gates = vec![0.0f32; STEPS * scenes * width * g];
        let (mut kept_gates, mut kept_inputs) = (
            std::mem::take(&mut memory.next_gates),
            std::mem::take(&mut memory.next_inputs),
        );
        kept_gates.clear();
        kept_gates.resize(scenes * humans * STEPS * g, 0.0);
        kept_inputs.clear();
        kept_inputs.resize(scenes * humans * STEPS, [0.0; 5]);
        for (j, (kept, &continued)) in self.kept.iter().zip(&continues).enumerate() {
            for (i, &h) in kept.iter().enumerate() {
                let row = (j * width + i) * g;
                for t in 0..STEPS {
                    let source = if t == STEPS - 1 {
                        &newest[row..row + g]
                    } else if continued {
                        let k = slot(j, h, t + 1) * g;
                        &memory.gates[k..k + g]
                    } else {
                        let fresh_at = (fresh_row[j] * width + i) * g;
                        &fresh.get(t).expect("fresh gates of every older step")
                            [fresh_at..fresh_at + g]
                    };
                    let at = t * scenes * width * g + row;
                    gates[at..at + g].copy_from_slice(source);
                    let k = slot(j, h, t);
                    kept_gates[k * g..(k + 1) * g].copy_from_slice(source);
                    kept_inputs[k] = Self::input_at(batch, j, i, t);
                }
            }
        }
        memory.continued += continues.iter().filter(|&&c| c).count() as u64;
        memory.next_gates = std::mem::replace(&mut memory.gates, kept_gates);
        memory.next_inputs = std::mem::replace(&mut memory.inputs, kept_inputs);
        memory.filled.fill(true);
        let all = Tensor::<1>::from_data(
            TensorData::new(gates, [STEPS * scenes * width * g]),
            &self.device,
        )
        .reshape([STEPS, scenes, width, g]);
        Ok((0..STEPS)
            .map(|t| all.clone().narrow(0, t, 1).reshape([scenes, width, g]))
            .collect())
    }

    /// Scatters this part's predictions into the whole batch's `out`.
    pub(super) fn scatter(&self, humans: usize, out: &mut Prediction) {
        let width = self.compact.humans;
        for (j, kept) in self.kept.iter().enumerate() {
            for (i, &h) in kept.iter().enumerate() {
                let (src, dst) = (j * width + i, (self.first + j) * humans + h);
                let c = &self.compact_out;
                out.predicted[dst] = c.predicted[src];
                let (m, k) = (HORIZON * 2, HORIZON);
                out.means[dst * m..(dst + 1) * m].copy_from_slice(&c.means[src * m..(src + 1) * m]);
                out.sigmas[dst * m..(dst + 1) * m]
                    .copy_from_slice(&c.sigmas[src * m..(src + 1) * m]);
                out.rhos[dst * k..(dst + 1) * k].copy_from_slice(&c.rhos[src * k..(src + 1) * k]);
            }
        }
    }
}

impl Predictor for GstPredictor {
    fn name(&self) -> &'static str {
        "gst"
    }

    fn predict(&mut self, observed: &ObservationWindows, out: &mut Prediction) -> Result<()> {
        self.run_parts(observed, false, out)
    }

    fn predict_next(&mut self, observed: &ObservationWindows, out: &mut Prediction) -> Result<()> {
        self.run_parts(observed, true, out)
    }

    fn forget(&mut self) {
        for part in &mut self.parts {
            part.memory.forget();
        }
    }
}

impl GstPredictor {
    /// How many scenes [`Predictor::predict_next`] has continued from kept steps so far.
    pub fn continued_scenes(&self) -> u64 {
        self.parts.iter().map(|p| p.memory.continued).sum()
    }

    pub(super) fn run_parts(
        &mut self,
        observed: &ObservationWindows,
        continuing: bool,
        out: &mut Prediction,
    ) -> Result<()> {
        use rayon::prelude::*;
        let scenes = observed.scenes;
        let used = self.parts.len().min(scenes).max(1);
        for (i, part) in self.parts.iter_mut().enumerate() {
            // Even shares of whole scenes; parts beyond `used` get none.
            part.first = (i * scenes / used).min(scenes);
            part.count = if i < used {
                (i + 1) * scenes / used - part.first
            } else {
                0
            };
        }
        let parts = &mut self.parts[..used];
        if used == 1 {
            parts[0].run(observed, continuing)?;
        } else {
            parts
                .par_iter_mut()
                .map(|p| p.run(observed, continuing))
                .collect::<Result<Vec<()>>>()?;
        }
        out.resize(observed.agents());
        for part in parts.iter() {
            part.scatter(observed.humans, out);
        }
        Ok(())
    }
}
