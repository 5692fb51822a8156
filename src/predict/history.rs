//! Rolling per-environment observation history: the last L scans of every human slot, as the
//! predictor's input. A respawned human (new generation) starts a fresh history.

use super::{OBS_LEN, ObservationWindows};
use crate::sensor::Scan;

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct History {
    humans: usize,
    /// `[human][t]` with t = OBS_LEN − 1 the newest.
    positions: Vec<[f32; 2]>,
    visible: Vec<bool>,
    generation: Vec<Option<u32>>,
}

impl History {
    pub fn new(humans: usize) -> Self {
        History {
            humans,
            positions: vec![[0.0; 2]; humans * OBS_LEN],
            visible: vec![false; humans * OBS_LEN],
            generation: vec![None; humans],
        }
    }

    /// Human slots.
    pub fn humans(&self) -> usize {
        self.humans
    }

    pub fn clear(&mut self) {
        self.visible.fill(false);
        self.generation.fill(None);
    }

    /// Shifts every human's history by one step and appends `scan`.
    pub fn push(&mut self, scan: &Scan) {
        for h in 0..self.humans {
            let row = h * OBS_LEN;
            self.positions.copy_within(row + 1..row + OBS_LEN, row);
            self.visible.copy_within(row + 1..row + OBS_LEN, row);
            self.visible[row + OBS_LEN - 1] = false;
        }
        for s in &scan.humans {
            if s.id >= self.humans {
                continue;
            }
            let row = s.id * OBS_LEN;
            if self.generation[s.id] != Some(s.generation) {
                // A new person in this slot: nothing before now belongs to them.
                self.visible[row..row + OBS_LEN].fill(false);
                self.generation[s.id] = Some(s.generation);
            }
            self.positions[row + OBS_LEN - 1] = [s.position.x as f32, s.position.y as f32];
            self.visible[row + OBS_LEN - 1] = true;
        }
    }

    /// Whether human `id` (the same person as now) was visible at the step before the newest.
    pub fn seen_at_previous_step(&self, id: usize) -> bool {
        self.visible[id * OBS_LEN + OBS_LEN - 2]
    }

    /// Writes this history as scene `scene` of `out` (which must have the same human count).
    pub fn write_scene(&self, out: &mut ObservationWindows, scene: usize) {
        assert_eq!(out.humans, self.humans, "scene width");
        let base = scene * self.humans * OBS_LEN;
        for (i, p) in self.positions.iter().enumerate() {
            out.positions[(base + i) * 2] = p[0];
            out.positions[(base + i) * 2 + 1] = p[1];
        }
        out.visible[base..base + self.humans * OBS_LEN].copy_from_slice(&self.visible);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::SensedHuman;
    use crate::sim::Vec2;

    fn scan(humans: &[(usize, u32, f64)]) -> Scan {
        Scan {
            humans: humans
                .iter()
                .map(|&(id, generation, x)| SensedHuman {
                    id,
                    generation,
                    position: Vec2::new(x, 0.0),
                })
                .collect(),
            ..Scan::default()
        }
    }

    #[test]
    fn keeps_the_last_obs_len_scans_and_resets_on_respawn() {
        let mut h = History::new(2);
        for t in 0..7 {
            h.push(&scan(&[(0, 0, f64::from(t))]));
        }
        let mut obs = ObservationWindows::new(1, 2);
        h.write_scene(&mut obs, 0);
        assert_eq!(obs.position(0, 0), [2.0, 0.0]);
        assert_eq!(obs.position(0, OBS_LEN - 1), [6.0, 0.0]);
        assert!(obs.is_predictable(0) && !obs.is_visible(1, OBS_LEN - 1));
        h.push(&scan(&[(0, 1, 50.0)]));
        h.write_scene(&mut obs, 0);
        assert!(
            obs.is_visible(0, OBS_LEN - 1) && !obs.is_visible(0, OBS_LEN - 2),
            "respawn starts afresh"
        );
        h.push(&scan(&[]));
        h.write_scene(&mut obs, 0);
        assert!(!obs.is_visible(0, OBS_LEN - 1) && obs.is_visible(0, OBS_LEN - 2));
    }
}
