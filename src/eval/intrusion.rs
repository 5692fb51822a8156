//! Intrusion ratio bookkeeping (SPEC §8): a decision step t intrudes when some human detected
//! at t has its true position at t+1 … t+K within `threshold` of the robot's position at t.
//!
//! Humans never react to the robot, so their recorded future is the ground truth; after the
//! episode ends the crowd is advanced K more steps to complete the last windows. A respawned
//! human (new generation in the same slot) is a different person and does not count for the
//! one detected before.

use crate::sensor::Scan;
use crate::sim::{Human, Planar, Vec2};

/// K: look-ahead of the intrusion test (steps), the predictor's horizon.
pub const INTRUSION_HORIZON: usize = 5;
/// Distance (m) between the robot's position at t and a human's future centre that counts as
/// an intrusion.
pub const INTRUSION_THRESHOLD: f64 = 0.6;

#[derive(Debug, Clone)]
struct Window {
    active: bool,
    /// Future steps observed so far.
    age: usize,
    robot: Vec2,
    /// Generation of each slot's human at t, or `None` when it was not detected at t.
    watched: Vec<Option<u32>>,
    min_dist: f64,
}

/// Tracks the open look-ahead windows of one episode. Allocates only when constructed.
#[derive(Debug, Clone)]
pub struct IntrusionTracker {
    windows: Vec<Window>,
    next: usize,
    pub decision_steps: u32,
    pub intrusion_steps: u32,
    /// Sum over intrusion steps of the minimum intruding distance (m).
    pub min_dist_sum: f64,
}

impl IntrusionTracker {
    pub fn new(humans: usize) -> Self {
        let window = Window {
            active: false,
            age: 0,
            robot: Vec2::ZERO,
            watched: vec![None; humans],
            min_dist: f64::INFINITY,
        };
        IntrusionTracker {
            windows: vec![window; INTRUSION_HORIZON],
            next: 0,
            decision_steps: 0,
            intrusion_steps: 0,
            min_dist_sum: 0.0,
        }
    }

    pub fn reset(&mut self) {
        for w in &mut self.windows {
            w.active = false;
        }
        self.next = 0;
        self.decision_steps = 0;
        self.intrusion_steps = 0;
        self.min_dist_sum = 0.0;
    }

    /// Opens the window of a decision step: the robot at `robot` acts on `scan`.
    pub fn begin_step(&mut self, robot: Vec2, scan: &Scan, humans: &[Human]) {
        let w = &mut self.windows[self.next];
        debug_assert!(!w.active, "a window outlived its horizon");
        self.next = (self.next + 1) % INTRUSION_HORIZON;
        w.active = true;
        w.age = 0;
        w.robot = robot;
        w.min_dist = f64::INFINITY;
        for (slot, (watch, h)) in w.watched.iter_mut().zip(humans).enumerate() {
            *watch = scan
                .detected
                .get(slot)
                .copied()
                .unwrap_or(false)
                .then_some(h.generation);
        }
        self.decision_steps += 1;
    }

    /// Feeds the crowd one step later; closes windows that have seen their K future steps.
    pub fn observe(&mut self, humans: &[Human]) {
        for w in self.windows.iter_mut().filter(|w| w.active) {
            w.age += 1;
            for (watch, h) in w.watched.iter().zip(humans) {
                if *watch == Some(h.generation) {
                    w.min_dist = w.min_dist.min(h.position.distance(w.robot));
                }
            }
            if w.age == INTRUSION_HORIZON {
                w.active = false;
                if w.min_dist < INTRUSION_THRESHOLD {
                    self.intrusion_steps += 1;
                    self.min_dist_sum += w.min_dist;
                }
            }
        }
    }

    /// Whether some window still waits for future steps.
    pub fn has_open_windows(&self) -> bool {
        self.windows.iter().any(|w| w.active)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn human(x: f64, generation: u32) -> Human {
        Human {
            generation,
            ..Human::standing(Vec2::new(x, 0.0))
        }
    }

    fn scan(detected: &[bool]) -> Scan {
        Scan {
            detected: detected.to_vec(),
            ..Scan::default()
        }
    }

    #[test]
    fn detected_human_passing_within_threshold_in_the_horizon_intrudes() {
        let mut t = IntrusionTracker::new(1);
        t.begin_step(Vec2::ZERO, &scan(&[true]), &[human(3.0, 0)]);
        // The human walks in: 2.5, 2.0, 1.5, 1.0, 0.5 m — the 5th future step is within 0.6 m.
        for k in 1..=5 {
            t.observe(&[human(3.0 - 0.5 * f64::from(k), 0)]);
        }
        assert_eq!((t.decision_steps, t.intrusion_steps), (1, 1));
        assert!((t.min_dist_sum - 0.5).abs() < 1e-12);
        assert!(!t.has_open_windows());
    }

    #[test]
    fn the_threshold_is_strict_a_human_at_exactly_0_6_m_does_not_intrude() {
        for (x, intrudes) in [(INTRUSION_THRESHOLD, 0), (INTRUSION_THRESHOLD - 1e-9, 1)] {
            let mut t = IntrusionTracker::new(1);
            t.begin_step(Vec2::ZERO, &scan(&[true]), &[human(3.0, 0)]);
            for _ in 0..5 {
                t.observe(&[human(x, 0)]);
            }
            assert_eq!(t.intrusion_steps, intrudes, "human at {x} m");
        }
    }

    #[test]
    fn undetected_or_too_late_or_respawned_humans_do_not_count() {
        // Not detected at t.
        let mut t = IntrusionTracker::new(1);
        t.begin_step(Vec2::ZERO, &scan(&[false]), &[human(1.0, 0)]);
        for _ in 0..5 {
            t.observe(&[human(0.1, 0)]);
        }
        assert_eq!(t.intrusion_steps, 0);
        // Arrives only at t+6, beyond the horizon.
        let mut t = IntrusionTracker::new(1);
        t.begin_step(Vec2::ZERO, &scan(&[true]), &[human(3.0, 0)]);
        for _ in 0..5 {
            t.observe(&[human(2.0, 0)]);
        }
        t.observe(&[human(0.1, 0)]);
        assert_eq!(t.intrusion_steps, 0);
        // The slot is a new person (respawned) when it comes close.
        let mut t = IntrusionTracker::new(1);
        t.begin_step(Vec2::ZERO, &scan(&[true]), &[human(3.0, 0)]);
        for _ in 0..5 {
            t.observe(&[human(0.1, 1)]);
        }
        assert_eq!(t.intrusion_steps, 0);
    }

    #[test]
    fn overlapping_windows_are_counted_per_decision_step() {
        // Human stays 0.4 m from a robot that stands still: every step intrudes.
        let mut t = IntrusionTracker::new(1);
        for _ in 0..8 {
            t.begin_step(Vec2::ZERO, &scan(&[true]), &[human(0.4, 0)]);
            t.observe(&[human(0.4, 0)]);
        }
        assert_eq!(
            t.intrusion_steps, 4,
            "windows of steps 0..4 are closed after 8 observations"
        );
        while t.has_open_windows() {
            t.observe(&[human(0.4, 0)]);
        }
        assert_eq!((t.decision_steps, t.intrusion_steps), (8, 8));
        t.reset();
        assert_eq!(
            (t.decision_steps, t.intrusion_steps, t.min_dist_sum),
            (0, 0, 0.0)
        );
    }
}
