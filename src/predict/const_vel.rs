//! The constant-velocity baseline: the last observed displacement, repeated. Every learned
//! predictor must beat it on the same held-out windows.

use anyhow::Result;

use super::{HORIZON, OBS_LEN, ObservationWindows, Prediction, Predictor};

pub struct ConstantVelocity {
    /// Standard deviation (m) added per predicted step, per axis, so that its NLL is defined.
    sigma_per_step: f32,
}

impl ConstantVelocity {
    pub fn new(sigma_per_step: f32) -> Self {
        ConstantVelocity { sigma_per_step }
    }
}

impl Predictor for ConstantVelocity {
    fn name(&self) -> &'static str {
        "const_vel"
    }

    fn predict(&mut self, observed: &ObservationWindows, out: &mut Prediction) -> Result<()> {
        out.resize(observed.agents());
        for agent in 0..observed.agents() {
            if !observed.is_predictable(agent) {
                continue;
            }
            out.predicted[agent] = true;
            let last = observed.position(agent, OBS_LEN - 1);
            let prev = observed.position(agent, OBS_LEN - 2);
            let step = [last[0] - prev[0], last[1] - prev[1]];
            for k in 0..HORIZON {
                let i = (agent * HORIZON + k) * 2;
                let n = (k + 1) as f32;
                out.means[i] = last[0] + n * step[0];
                out.means[i + 1] = last[1] + n * step[1];
                // Independent per-step errors: the variance grows linearly with k.
                let sigma = self.sigma_per_step * n.sqrt();
                out.sigmas[i] = sigma;
                out.sigmas[i + 1] = sigma;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_the_last_displacement_for_predictable_humans_only() {
        let mut obs = ObservationWindows::new(1, 2);
        for t in 0..OBS_LEN {
            let i = t * 2;
            obs.positions[i] = 0.25 * t as f32;
            obs.positions[i + 1] = 1.0;
            obs.visible[t] = true;
        }
        // Human 1 is visible only at the last step.
        obs.visible[OBS_LEN + OBS_LEN - 1] = true;
        let mut out = Prediction::default();
        ConstantVelocity::new(0.05).predict(&obs, &mut out).unwrap();
        assert_eq!(out.predicted, vec![true, false]);
        for k in 0..HORIZON {
            let [x, y] = out.mean(0, k);
            assert!((x - (1.0 + 0.25 * (k + 1) as f32)).abs() < 1e-6 && (y - 1.0).abs() < 1e-6);
        }
        assert_eq!(out.mean(1, 0), [0.0, 0.0]);
        assert!(
            out.sigmas[2] > out.sigmas[0],
            "uncertainty grows with the horizon"
        );
    }
}
