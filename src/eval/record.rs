//! Trajectory recordings: one CSV per episode with one row per agent per step (robot and
//! humans, with the detection mask; for belief-aided policies also every belief and its K
//! predicted positions), the input of `bnbrl render`.

use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::belief::Belief;
use crate::sensor::Scan;
use crate::sim::World;

/// One agent at one step. Robot rows have `agent = "robot"`, `id = 0`, a heading and a goal;
/// human rows have `agent = "human"` and the detection flag; belief rows (`agent = "belief"`)
/// hold the believed position of human `id` and its age, and `agent = "belief_track"` rows its
/// predicted position `k` steps ahead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordRow {
    pub step: u32,
    pub time_s: f64,
    pub agent: String,
    pub id: usize,
    pub generation: u32,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub radius: f64,
    /// Robot heading (rad); empty for humans.
    pub heading: Option<f64>,
    /// Whether the sensor detected this human at this step; empty for the robot.
    pub detected: Option<bool>,
    /// Whether the sensor was blind (blink drop-out) at this step.
    pub blind: bool,
    pub goal_x: f64,
    pub goal_y: f64,
    /// Beliefs: steps since the human was lost (empty otherwise; absent in older files).
    #[serde(default)]
    pub age: Option<u32>,
    /// Belief tracks: prediction step k = 1 … K.
    #[serde(default)]
    pub k: Option<u32>,
    /// Robot rows of a shielded evaluation: whether the shield changed the command chosen at
    /// this state (empty without a shield; absent in older files).
    #[serde(default)]
    pub shielded: Option<bool>,
}

pub const ROBOT: &str = "robot";
pub const HUMAN: &str = "human";
pub const BELIEF: &str = "belief";
pub const BELIEF_TRACK: &str = "belief_track";

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    pub rows: Vec<RecordRow>,
}

impl Recording {
    pub fn clear(&mut self) {
        self.rows.clear();
    }

    /// Appends the world's current state as seen by `scan`.
    pub fn push_state(&mut self, world: &World, scan: &Scan) {
        let step = world.steps();
        let time_s = world.time();
        let r = &world.robot;
        self.rows.push(RecordRow {
            step,
            time_s,
            agent: ROBOT.into(),
            id: 0,
            generation: 0,
            x: r.position.x,
            y: r.position.y,
            vx: r.velocity.x,
            vy: r.velocity.y,
            radius: r.radius,
            heading: Some(r.heading),
            detected: None,
            blind: scan.blind,
            goal_x: r.goal.x,
            goal_y: r.goal.y,
            age: None,
            k: None,
            shielded: None,
        });
        for (id, h) in world.humans.iter().enumerate() {
            self.rows.push(RecordRow {
                step,
                time_s,
                agent: HUMAN.into(),
                id,
                generation: h.generation,
                x: h.position.x,
                y: h.position.y,
                vx: h.velocity.x,
                vy: h.velocity.y,
                radius: h.radius,
                heading: None,
                detected: Some(scan.detected.get(id).copied().unwrap_or(false)),
                blind: scan.blind,
                goal_x: h.goal.x,
                goal_y: h.goal.y,
                age: None,
                k: None,
                shielded: None,
            });
        }
    }

    /// Marks whether the shield changed the command chosen at the last recorded state.
    pub fn mark_shielded(&mut self, changed: bool) {
        if let Some(row) = self.rows.iter_mut().rev().find(|r| r.agent == ROBOT) {
            row.shielded = Some(changed);
        }
    }

    /// Appends the beliefs held at the world's current step.
    pub fn push_beliefs<'a>(
        &mut self,
        world: &World,
        blind: bool,
        beliefs: impl Iterator<Item = &'a Belief>,
    ) {
        let (step, time_s) = (world.steps(), world.time());
        for b in beliefs {
            let row = |agent: &str, p: crate::sim::Vec2, k: Option<u32>| RecordRow {
                step,
                time_s,
                agent: agent.into(),
                id: b.id,
                generation: b.generation,
                x: p.x,
                y: p.y,
                vx: 0.0,
                vy: 0.0,
                radius: 0.0,
                heading: None,
                detected: Some(false),
                blind,
                goal_x: 0.0,
                goal_y: 0.0,
                age: Some(b.age),
                k,
                shielded: None,
            };
            self.rows.push(row(BELIEF, b.position, None));
            for (k, p) in b.trajectory.iter().enumerate() {
                self.rows.push(row(BELIEF_TRACK, *p, Some(k as u32 + 1)));
            }
        }
    }

    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let mut w = csv::Writer::from_path(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        for row in &self.rows {
            w.serialize(row)?;
        }
        w.flush()
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(())
    }

    pub fn read_csv(path: &Path) -> Result<Recording> {
        let mut reader = csv::Reader::from_path(path)
            .with_context(|| format!("cannot open recording {}", path.display()))?;
        let rows = reader
            .deserialize()
            .collect::<Result<Vec<RecordRow>, _>>()
            .with_context(|| format!("{} is not a bnbrl episode recording", path.display()))?;
        anyhow::ensure!(
            rows.iter().any(|r| r.agent == ROBOT),
            "{} has no robot rows",
            path.display()
        );
        Ok(Recording { rows })
    }
}

/// File name of episode `index` in a recording folder.
pub fn episode_file_name(index: usize) -> String {
    format!("episode_{index:04}.csv")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, Scenario};
    use crate::sensor::Lidar;

    #[test]
    fn recording_round_trips_through_csv() {
        let config = Config::default();
        let mut world = World::new(&config.sim);
        world.reset(3);
        let lidar = Lidar::new(&config.sensor, Scenario::Standard, &config.blink);
        let mut scan = Scan::default();
        lidar.scan(&world, &mut scan);
        let mut rec = Recording::default();
        rec.push_state(&world, &scan);
        world.step(crate::sim::Vec2::new(1.0, 0.0));
        lidar.scan(&world, &mut scan);
        rec.push_state(&world, &scan);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(episode_file_name(7));
        rec.write_csv(&path).unwrap();
        assert_eq!(Recording::read_csv(&path).unwrap(), rec);
        assert_eq!(rec.rows.len(), 2 * 21);
    }

    #[test]
    fn reading_a_foreign_csv_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.csv");
        std::fs::write(&path, "a,b\n1,2\n").unwrap();
        let msg = format!("{:#}", Recording::read_csv(&path).unwrap_err());
        assert!(msg.contains("not a bnbrl episode recording"), "{msg}");
    }
}
