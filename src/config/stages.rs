//! Training recipes: `[[train.stages]]`, a sequence of stages one `bnbrl train` runs from
//! nothing to the end.
//!
//! A stage ends at its `until_step` (environment steps of the whole run) and may change the
//! sensor's FoV, the per-environment FoV mix, the blink environments, the learning rate and its
//! schedule, the crowd curriculum and validation. A key a stage does not set keeps the value
//! it had in the stage before (the first stage inherits from `[train]` and `[sensor]`). Each
//! stage resolves to an ordinary one-stage config whose `train.total_steps` is the stage's
//! `until_step`, so an annealed rate decays to 0 at the end of each stage, and a stage
//! boundary is a checkpoint followed by `--resume` with the next stage's config: exactly the
//! hand-chained invocations a recipe replaces.

use serde::{Deserialize, Serialize};

use super::{Config, CurriculumStage, RangeViolation};

/// One `[[train.stages]]` table. `None` keeps the previous stage's value.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainStage {
    /// Shown in the progress bar, `progress.csv` and error messages; "" names the stage by
    /// its number.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub name: String,
    /// The stage trains until this many environment steps of the run (rounded up to whole
    /// PPO updates).
    #[serde(deserialize_with = "super::whole_number")]
    pub until_step: usize,
    /// `sensor.fov_deg` during the stage (also the FoV validation runs at).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fov_deg: Option<f64>,
    /// `train.env_fovs_deg` during the stage.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub env_fovs_deg: Option<Vec<f64>>,
    /// `train.blink_envs` during the stage.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub blink_envs: Option<usize>,
    /// `train.lr`: with `lr_anneal` the rate decays linearly from `lr` at step 0 to 0 at the
    /// stage's `until_step` (so a stage starting at step s begins at lr·(1 − s/until_step)).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lr: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lr_anneal: Option<bool>,
    /// `train.curriculum` during the stage.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub curriculum: Option<Vec<CurriculumStage>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_every: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_episodes: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub keep_best: Option<bool>,
}

impl TrainStage {
    /// `name`, or the 1-based stage number when it has none.
    pub fn label(&self, index: usize) -> String {
        if self.name.is_empty() {
            (index + 1).to_string()
        } else {
            self.name.clone()
        }
    }
}

/// Where a stage is in its recipe, for the progress bar, `progress.csv` and the summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageInfo {
    /// 0-based.
    pub index: usize,
    pub count: usize,
    pub label: String,
}

impl StageInfo {
    /// The only stage of a config without `[[train.stages]]`.
    pub fn single() -> StageInfo {
        StageInfo {
            index: 0,
            count: 1,
            label: "1".into(),
        }
    }

    /// "fov270 (2/3)".
    pub fn describe(&self) -> String {
        format!("{} ({}/{})", self.label, self.index + 1, self.count)
    }
}

/// The stage, among stages ending after `ends` updates, that update `update` belongs to (the
/// last one past the end).
pub fn stage_at(ends: &[usize], update: usize) -> usize {
    ends.iter()
        .position(|&end| update < end)
        .unwrap_or(ends.len() - 1)
}

impl Config {
    /// Stages of the run: `[[train.stages]]`, or the whole config as its one stage.
    pub fn stage_count(&self) -> usize {
        self.train.stages.len().max(1)
    }

    /// The one-stage config stage `index` trains with: `[train]` and `[sensor]` with the
    /// settings of stages 0..=index applied in order, `train.total_steps` = the stage's
    /// `until_step`, and no stages of its own. Without stages, the config itself.
    pub fn stage(&self, index: usize) -> Config {
        let mut c = self.clone();
        c.train.stages.clear();
        for s in self.train.stages.iter().take(index + 1) {
            c.train.total_steps = s.until_step;
            if let Some(v) = s.fov_deg {
                c.sensor.fov_deg = v;
            }
            if let Some(v) = &s.env_fovs_deg {
                c.train.env_fovs_deg = v.clone();
            }
            if let Some(v) = s.blink_envs {
                c.train.blink_envs = v;
            }
            if let Some(v) = s.lr {
                c.train.lr = v;
            }
            if let Some(v) = s.lr_anneal {
                c.train.lr_anneal = v;
            }
            if let Some(v) = &s.curriculum {
                c.train.curriculum = v.clone();
            }
            if let Some(v) = s.eval_every {
                c.train.eval_every = v;
            }
            if let Some(v) = s.eval_episodes {
                c.train.eval_episodes = v;
            }
            if let Some(v) = s.keep_best {
                c.train.keep_best = v;
            }
        }
        c
    }

    pub fn stage_info(&self, index: usize) -> StageInfo {
        match self.train.stages.get(index) {
            Some(s) => StageInfo {
                index,
                count: self.train.stages.len(),
                label: s.label(index),
            },
            None => StageInfo::single(),
        }
    }

    /// PPO updates at the end of each stage.
    pub fn stage_end_updates(&self) -> Vec<usize> {
        let per_update = (self.train.envs * self.train.rollout).max(1);
        let end_steps: Vec<usize> = if self.train.stages.is_empty() {
            vec![self.train.total_steps]
        } else {
            self.train.stages.iter().map(|s| s.until_step).collect()
        };
        end_steps
            .iter()
            .map(|steps| steps.div_ceil(per_update))
            .collect()
    }

    /// The stage a run that has completed `update` updates trains next (the last stage once
    /// the run is complete).
    pub fn stage_at_update(&self, update: usize) -> usize {
        stage_at(&self.stage_end_updates(), update)
    }

    /// Moves the end of the last stage (and `train.total_steps`) to `steps`: `--steps` on a
    /// recipe.
    pub fn set_total_steps(&mut self, steps: usize) {
        self.train.total_steps = steps;
        if let Some(last) = self.train.stages.last_mut() {
            last.until_step = steps;
        }
    }

    /// The recipe's own checks: stage ends in increasing order, `train.total_steps` equal to
    /// the last stage's end, and each resolved stage valid. A violation names the stage.
    pub(super) fn validate_stages(&self) -> Result<(), RangeViolation> {
        let stages = &self.train.stages;
        let Some(last) = stages.last() else {
            return Ok(());
        };
        // " (stage 2, \"narrow\")": which stage a message is about, in the user's terms.
        let which = |i: usize| -> String {
            match stages[i].name.as_str() {
                "" => format!(" (stage {})", i + 1),
                name => format!(" (stage {}, \"{name}\")", i + 1),
            }
        };
        let mut previous_end = 0;
        for (i, s) in stages.iter().enumerate() {
            if s.until_step <= previous_end {
                return Err(RangeViolation {
                    key: format!("train.stages[{i}].until_step{}", which(i)),
                    value: s.until_step.to_string(),
                    allowed: format!(
                        "a whole number more than the previous stage's until_step ({previous_end})"
                    ),
                });
            }
            previous_end = s.until_step;
        }
        if self.train.total_steps != last.until_step {
            return Err(RangeViolation {
                key: "train.total_steps".into(),
                value: self.train.total_steps.to_string(),
                allowed: format!(
                    "the last stage's until_step ({}) when train.stages is set (--steps moves \
                     both)",
                    last.until_step
                ),
            });
        }
        for i in 0..stages.len() {
            self.stage(i).validate().map_err(|v| RangeViolation {
                key: format!("train.stages[{i}]{} resolves to {}", which(i), v.key),
                ..v
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    const ENVS: &str = "[train]\nenvs = 4\nrollout = 10\nminibatches = 2\n";

    fn stage(until: usize, extra: &str) -> String {
        format!("[[train.stages]]\nuntil_step = {until}\n{extra}")
    }

    fn parse(text: &str) -> Result<Config, String> {
        let c = Config::parse(text, "recipe.toml").map_err(|e| e.to_string())?;
        c.validate()
            .map_err(|v| v.with_origin("recipe.toml").to_string())?;
        Ok(c)
    }

    #[test]
    fn stages_inherit_what_they_do_not_set_and_end_at_their_until_step() {
        let text = format!(
            "[sensor]\nfov_deg = 270.0\n{ENVS}lr = 3e-4\nlr_anneal = true\ntotal_steps = 300\n{}{}{}",
            stage(100, "name = \"wide\"\nfov_deg = 360.0\n"),
            stage(200, "lr = 1e-4\nblink_envs = 2\n"),
            stage(300, "fov_deg = 120.0\nkeep_best = true\neval_every = 5\n"),
        );
        let c = parse(&text).unwrap();
        let s: Vec<Config> = (0..3).map(|i| c.stage(i)).collect();
        assert_eq!(
            s.iter()
                .map(|c| (c.sensor.fov_deg, c.train.lr, c.train.blink_envs))
                .collect::<Vec<_>>(),
            [(360.0, 3e-4, 0), (360.0, 1e-4, 2), (120.0, 1e-4, 2)]
        );
        assert_eq!(
            s.iter().map(|c| c.train.total_steps).collect::<Vec<_>>(),
            [100, 200, 300]
        );
        assert!(
            s.iter()
                .all(|c| c.train.stages.is_empty() && c.train.lr_anneal)
        );
        assert_eq!((s[1].train.keep_best, s[2].train.keep_best), (false, true));
        // 40 steps per update: 100 steps end after 3 updates (120 steps), 200 after 5.
        assert_eq!(c.stage_end_updates(), [3, 5, 8]);
        let at: Vec<usize> = [0, 2, 3, 4, 5, 7, 8, 100]
            .iter()
            .map(|&u| c.stage_at_update(u))
            .collect();
        assert_eq!(at, [0, 0, 1, 1, 2, 2, 2, 2]);
        assert_eq!(c.stage_info(0).describe(), "wide (1/3)");
        assert_eq!(c.stage_info(1).describe(), "2 (2/3)");
        // Without stages the config is its own single stage.
        let plain = parse(ENVS).unwrap();
        assert_eq!(plain.stage(0), plain);
        assert_eq!(plain.stage_info(0), StageInfo::single());
        assert_eq!(Config::parse(&c.to_toml(), "round-trip").unwrap(), c);
    }

    #[test]
    fn steps_move_the_end_of_the_last_stage() {
        let text = format!(
            "{ENVS}total_steps = 200\n{}{}",
            stage(100, ""),
            stage(200, "")
        );
        let mut c = parse(&text).unwrap();
        c.set_total_steps(500);
        c.validate().unwrap();
        assert_eq!(c.stage(1).train.total_steps, 500);
        assert_eq!(c.stage(0).train.total_steps, 100);
    }

    #[test]
    fn a_recipe_that_does_not_add_up_is_an_error_naming_the_stage() {
        let two = |a: &str, b: &str, total: usize| {
            format!(
                "{ENVS}total_steps = {total}\n{}{}",
                stage(1000, a),
                stage(500, b)
            )
        };
        let msg = parse(&two("", "name = \"narrow\"\n", 500)).unwrap_err();
        assert!(
            msg.contains("train.stages[1].until_step (stage 2, \"narrow\") = 500")
                && msg.contains("previous stage's until_step (1000)"),
            "{msg}"
        );
        let ok = |a: &str| {
            format!(
                "{ENVS}total_steps = 2000\n{}{}",
                stage(1000, a),
                stage(2000, "")
            )
        };
        let msg = parse(&ok("fov_deg = 400.0\n")).unwrap_err();
        assert!(
            msg.contains("train.stages[0] (stage 1) resolves to sensor.fov_deg = 400"),
            "{msg}"
        );
        let msg = parse(&ok("env_fovs_deg = [270.0, -5.0]\n")).unwrap_err();
        assert!(msg.contains("train.env_fovs_deg = -5"), "{msg}");
        let msg = parse(&ok("blink_envs = 17\n")).unwrap_err();
        assert!(
            msg.contains("(stage 1) resolves to train.blink_envs = 17") && msg.contains("≤ 4"),
            "{msg}"
        );
        let msg = parse(&ok("keep_best = true\n")).unwrap_err();
        assert!(msg.contains("resolves to train.keep_best"), "{msg}");
        let msg = parse(&ok("fov = 120.0\n")).unwrap_err();
        assert!(msg.contains("train.stages") && msg.contains("fov"), "{msg}");
        let msg = parse(&format!("{ENVS}total_steps = 999\n{}", stage(1000, ""))).unwrap_err();
        assert!(
            msg.contains("train.total_steps = 999") && msg.contains("until_step (1000)"),
            "{msg}"
        );
    }

    /// The recipe-trained models keep the config of each stage they ran, and
    /// configs/KIND.toml's three stages are exactly those configs (the shipped BNBRL+ was
    /// trained by hand-chained invocations before recipes existed, BNDNN's first stage by a
    /// one-stage config).
    #[test]
    fn the_recipe_models_resolve_to_the_configs_they_were_trained_with() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for kind in ["bnbrl_plus", "bndnn", "bnbrl"] {
            let recipe = Config::load(&root.join(format!("configs/{kind}.toml"))).unwrap();
            let model = root.join(format!("models/{kind}"));
            let trained = [
                "config_until_update_5209.toml",
                "config_until_update_7709.toml",
                "config.toml",
            ];
            assert_eq!(recipe.stage_end_updates(), [5209, 7709, 55417], "{kind}");
            for (i, file) in trained.iter().enumerate() {
                let mut saved = Config::load(&model.join(file)).unwrap();
                saved.train.out_dir = recipe.train.out_dir.clone();
                assert_eq!(
                    recipe.stage(i),
                    saved,
                    "{kind}: stage {} against {file}",
                    i + 1
                );
            }
        }
    }

    /// Every learned kind's config trains the same recipe, so their models compare.
    #[test]
    fn the_five_learned_kinds_share_one_recipe() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let load = |kind: &str| Config::load(&root.join(format!("configs/{kind}.toml"))).unwrap();
        let reference = load("bnbrl_plus");
        for kind in ["dsrnn", "gst_hh_attn", "bndnn", "bnbrl"] {
            let c = load(kind);
            assert_eq!(c.train.stages, reference.train.stages, "{kind}");
            let mut t = c.train.clone();
            t.out_dir = reference.train.out_dir.clone();
            assert_eq!(t, reference.train, "{kind}");
            assert_eq!(c.sensor, reference.sensor, "{kind}");
        }
    }

    /// DS-RNN ships at the paper's protocol budget (1.5M steps at 270° from the start,
    /// synchronous PPO): its TRAINED.md rebuilds it from the recipe config with
    /// `--set train.stages=[] --set train.overlap_rollout=false --steps 1500000`.
    #[test]
    fn the_protocol_model_is_the_recipe_config_without_stages() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let set = |flag: &str| flag.parse::<super::super::KeyOverride>().unwrap();
        let mut c = Config::load_with_overrides(
            &root.join("configs/dsrnn.toml"),
            &[set("train.stages=[]"), set("train.overlap_rollout=false")],
        )
        .unwrap();
        c.set_total_steps(1_500_000);
        let mut saved = Config::load(&root.join("models/dsrnn/config.toml")).unwrap();
        saved.train.out_dir = c.train.out_dir.clone();
        assert_eq!(c, saved);
    }
}
