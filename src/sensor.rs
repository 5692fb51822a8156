//! The 2-D LiDAR with a limited field of view (SPEC §1.2) and the blink schedule.
//!
//! A human is detected when its centre bearing lies within ±FoV/2 of the robot heading
//! (boundaries included) and its edge-to-edge distance is at most the range. FoV 0° detects
//! nothing (the blind phase of the blink scenario); FoV 360° detects every bearing. Detected
//! humans come with their identity (slot and respawn generation) and position; nothing else is
//! sensed. The noisy scenario perturbs a scan afterwards ([`Lidar::perturb`]): missed
//! detections and Gaussian position noise, drawn from a generator the caller seeds per episode.

use rand::Rng;
use rand_distr::StandardNormal;

use crate::config::{BlinkConfig, Scenario, SensorConfig};
use crate::sim::geom::wrap_angle;
use crate::sim::{Planar, Vec2, World};

/// Tolerance (rad) on the FoV boundary, so a bearing computed exactly at ±FoV/2 counts as
/// inside despite rounding in `atan2`.
const BEARING_EPS: f64 = 1e-9;

/// Tolerance (s) when placing a time inside the blink cycle.
const TIME_EPS: f64 = 1e-9;

/// The repeating blink cycle: the last `blind_s` seconds of every `period_s` see nothing.
/// The cycle restarts at each episode start (t = 0 is the start of a sensing phase).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlinkSchedule {
    pub period_s: f64,
    pub blind_s: f64,
}

impl BlinkSchedule {
    pub fn from_config(c: &BlinkConfig) -> Self {
        BlinkSchedule {
            period_s: c.period_s,
            blind_s: c.blind_s,
        }
    }

    /// Whether the sensor is blind at episode time `t` (s).
    pub fn is_blind(&self, t: f64) -> bool {
        if self.blind_s <= 0.0 {
            return false;
        }
        let phase = t.rem_euclid(self.period_s);
        // A phase within TIME_EPS of the period is the next cycle's start.
        let phase = if self.period_s - phase < TIME_EPS {
            0.0
        } else {
            phase
        };
        phase >= self.period_s - self.blind_s - TIME_EPS
    }
}

/// One detected human.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensedHuman {
    /// Slot of the human in the world; stable over an episode.
    pub id: usize,
    /// Respawn generation of the slot: a new value is a new person under the same id.
    pub generation: u32,
    pub position: Vec2,
}

/// What the sensor reports at one instant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scan {
    /// Time of the scan (s since episode start).
    pub time_s: f64,
    /// True during a blink drop-out.
    pub blind: bool,
    /// Per human slot: detected or not.
    pub detected: Vec<bool>,
    /// The detected humans, in slot order.
    pub humans: Vec<SensedHuman>,
}

/// The sensor of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Lidar {
    /// Half the field of view (rad).
    half_fov: f64,
    fov_is_zero: bool,
    range: f64,
    occlusion: bool,
    blink: Option<BlinkSchedule>,
    /// Standard deviation of the position noise per axis (m).
    position_noise: f64,
    miss_probability: f64,
}

impl Lidar {
    /// Detection range, edge to edge (m).
    pub fn range(&self) -> f64 {
        self.range
    }

    pub fn new(sensor: &SensorConfig, scenario: Scenario, blink: &BlinkConfig) -> Self {
        Lidar {
            half_fov: sensor.fov_deg.to_radians() / 2.0,
            fov_is_zero: sensor.fov_deg <= 0.0,
            range: sensor.range,
            occlusion: sensor.occlusion,
            blink: (scenario == Scenario::Blink).then(|| BlinkSchedule::from_config(blink)),
            position_noise: sensor.position_noise_m,
            miss_probability: sensor.miss_probability,
        }
    }

    pub fn is_blind(&self, t: f64) -> bool {
        self.fov_is_zero || self.blink.is_some_and(|b| b.is_blind(t))
    }

    /// Whether a point at `relative` (world frame, from the robot centre) lies in the angular
    /// field of view for a robot facing `heading` (rad). Range is not checked here.
    pub fn in_fov(&self, heading: f64, relative: Vec2) -> bool {
        if self.fov_is_zero {
            return false;
        }
        if self.half_fov >= std::f64::consts::PI {
            return true;
        }
        let bearing = wrap_angle(relative.heading() - heading);
        bearing.abs() <= self.half_fov + BEARING_EPS
    }

    /// Whether a disc of `radius` centred at `relative` is inside the detection region:
    /// in the FoV and within range edge to edge. Occlusion and blink are not considered.
    pub fn in_region(&self, heading: f64, robot_radius: f64, relative: Vec2, radius: f64) -> bool {
        relative.norm() - radius - robot_radius <= self.range && self.in_fov(heading, relative)
    }

    /// Scans the world at its current time into `out`, reusing its buffers.
    pub fn scan(&self, world: &World, out: &mut Scan) {
        let robot = &world.robot;
        let time_s = world.time();
        out.time_s = time_s;
        out.blind = self.is_blind(time_s);
        out.detected.clear();
        out.humans.clear();
        // Room for every human once, so later scans allocate nothing.
        out.detected.reserve(world.humans.len());
        out.humans.reserve(world.humans.len());
        for (id, h) in world.humans.iter().enumerate() {
            let relative = h.position - robot.position;
            let visible = !out.blind
                && self.in_region(robot.heading, robot.radius, relative, h.radius)
                && !(self.occlusion && is_occluded(id, robot.position, world));
            out.detected.push(visible);
            if visible {
                out.humans.push(SensedHuman {
                    id,
                    generation: h.generation,
                    position: h.position,
                });
            }
        }
    }
}

impl Lidar {
    /// Whether [`Lidar::perturb`] changes scans (`sensor.position_noise_m` or
    /// `sensor.miss_probability` above 0).
    pub fn is_noisy(&self) -> bool {
        self.position_noise > 0.0 || self.miss_probability > 0.0
    }

    /// Perturbs the detections of `scan` in place: each detected human, in slot order, is
    /// missed with probability `miss_probability` (one uniform draw), else its position moves
    /// by N(0, σ²) per axis (two normal draws). A setting at 0 draws nothing, so a noiseless
    /// sensor leaves both `scan` and `rng` untouched. Allocates nothing.
    pub fn perturb(&self, scan: &mut Scan, rng: &mut impl Rng) {
        if !self.is_noisy() {
            return;
        }
        let (p_miss, sigma) = (self.miss_probability, self.position_noise);
        let detected = &mut scan.detected;
        scan.humans.retain_mut(|h| {
            if p_miss > 0.0 && rng.random::<f64>() < p_miss {
                detected[h.id] = false;
                return false;
            }
            if sigma > 0.0 {
                let dx: f64 = rng.sample(StandardNormal);
                let dy: f64 = rng.sample(StandardNormal);
                h.position += Vec2::new(dx, dy) * sigma;
            }
            true
        });
    }
}

/// Whether human `id`'s disc is fully hidden, as seen from `eye`, behind the disc of a single
/// nearer human (centre distance), i.e. its angular interval lies inside the other's.
fn is_occluded(id: usize, eye: Vec2, world: &World) -> bool {
    let target = &world.humans[id];
    let rel = target.position - eye;
    let d = rel.norm();
    if d <= target.radius {
        return false; // the eye is inside the disc: nothing can hide it
    }
    let half_width = (target.radius / d).asin();
    let bearing = rel.heading();
    world.humans.iter().enumerate().any(|(j, o)| {
        if j == id {
            return false;
        }
        let rel_o = o.position - eye;
        let d_o = rel_o.norm();
        if d_o >= d {
            return false;
        }
        let half_width_o = if d_o <= o.radius {
            std::f64::consts::PI
        } else {
            (o.radius / d_o).asin()
        };
        wrap_angle(bearing - rel_o.heading()).abs() + half_width <= half_width_o
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::sim::Human;

    fn lidar(fov_deg: f64) -> Lidar {
        let sensor = SensorConfig {
            fov_deg,
            ..SensorConfig::default()
        };
        Lidar::new(&sensor, Scenario::Standard, &BlinkConfig::default())
    }

    /// A world whose robot sits at the origin facing +x with the given humans (radius 0.3).
    fn world_with(humans: &[Vec2]) -> World {
        let cfg = SimConfig {
            human_count: humans.len(),
            ..SimConfig::default()
        };
        let mut w = World::new(&cfg);
        w.robot.position = Vec2::ZERO;
        w.robot.heading = 0.0;
        for (h, p) in w.humans.iter_mut().zip(humans) {
            *h = Human::standing(*p);
        }
        w
    }

    fn detected(l: &Lidar, w: &World) -> Vec<bool> {
        let mut scan = Scan::default();
        l.scan(w, &mut scan);
        scan.detected
    }

    #[test]
    fn bearings_exactly_at_half_fov_are_detected() {
        let l = lidar(90.0);
        let at = |deg: f64| Vec2::from_angle(deg.to_radians()) * 3.0;
        let w = world_with(&[at(45.0), at(-45.0), at(45.5), at(-45.5)]);
        assert_eq!(detected(&l, &w), vec![true, true, false, false]);
    }

    #[test]
    fn humans_behind_the_robot_are_not_detected_below_360() {
        let w = world_with(&[Vec2::new(-2.0, 0.0), Vec2::new(-2.0, 0.5)]);
        assert_eq!(detected(&lidar(270.0), &w), vec![false, false]);
        // At 359° only the bearing of exactly 180° is outside; (-2, 0.5) is at 166°.
        assert_eq!(detected(&lidar(359.0), &w), vec![false, true]);
        assert_eq!(detected(&lidar(360.0), &w), vec![true, true]);
    }

    #[test]
    fn range_is_measured_edge_to_edge() {
        // Robot radius 0.3, human radius 0.3, range 5: centre distance up to 5.6 m is detected.
        let w = world_with(&[Vec2::new(5.6, 0.0), Vec2::new(5.601, 0.0)]);
        assert_eq!(detected(&lidar(270.0), &w), vec![true, false]);
    }

    #[test]
    fn fov_zero_sees_nothing_and_360_sees_all_in_range() {
        let w = world_with(&[
            Vec2::new(1.0, 0.0),
            Vec2::new(-1.0, 0.0),
            Vec2::new(0.0, 4.0),
        ]);
        assert_eq!(detected(&lidar(0.0), &w), vec![false, false, false]);
        assert_eq!(detected(&lidar(360.0), &w), vec![true, true, true]);
    }

    #[test]
    fn heading_rotates_the_field_of_view() {
        let mut w = world_with(&[Vec2::new(0.0, 2.0), Vec2::new(0.0, -2.0)]);
        w.robot.heading = std::f64::consts::FRAC_PI_2;
        assert_eq!(detected(&lidar(120.0), &w), vec![true, false]);
    }

    #[test]
    fn blink_cycle_blinds_the_last_half_second_of_every_three() {
        let b = BlinkSchedule {
            period_s: 3.0,
            blind_s: 0.5,
        };
        let blind_steps: Vec<u32> = (0..36)
            .filter(|k| b.is_blind(f64::from(*k) * 0.25))
            .collect();
        assert_eq!(blind_steps, vec![10, 11, 22, 23, 34, 35]);
        // The reference's reading: 0.5 s sensing, 2.5 s blind.
        let r = BlinkSchedule {
            period_s: 3.0,
            blind_s: 2.5,
        };
        let sensing: Vec<u32> = (0..24)
            .filter(|k| !r.is_blind(f64::from(*k) * 0.25))
            .collect();
        assert_eq!(sensing, vec![0, 1, 12, 13]);
        assert!(
            !BlinkSchedule {
                period_s: 3.0,
                blind_s: 0.0
            }
            .is_blind(2.9)
        );
    }

    #[test]
    fn blink_scenario_detects_nothing_while_blind() {
        let sensor = SensorConfig {
            fov_deg: 360.0,
            ..SensorConfig::default()
        };
        let l = Lidar::new(&sensor, Scenario::Blink, &BlinkConfig::default());
        let mut w = world_with(&[Vec2::new(1.0, 1.0)]);
        let mut scan = Scan::default();
        l.scan(&w, &mut scan);
        assert!(!scan.blind && scan.detected == vec![true]);
        for _ in 0..10 {
            w.step_crowd_only();
        }
        // t = 2.5 s: blind.
        l.scan(&w, &mut scan);
        assert!(scan.blind && scan.detected == vec![false] && scan.humans.is_empty());
    }

    fn noisy_lidar(position_noise_m: f64, miss_probability: f64) -> Lidar {
        let sensor = SensorConfig {
            fov_deg: 360.0,
            position_noise_m,
            miss_probability,
            ..SensorConfig::default()
        };
        Lidar::new(&sensor, Scenario::Standard, &BlinkConfig::default())
    }

    /// 40 humans on a ring of 2 m around the robot, every one in view.
    fn ring() -> World {
        let points: Vec<Vec2> = (0..40)
            .map(|i| Vec2::from_angle(f64::from(i) * 0.157) * 2.0)
            .collect();
        world_with(&points)
    }

    #[test]
    fn a_noiseless_sensor_leaves_the_scan_and_the_generator_alone() {
        use rand::SeedableRng;
        let w = ring();
        let l = noisy_lidar(0.0, 0.0);
        assert!(!l.is_noisy());
        let (mut scan, mut rng) = (Scan::default(), rand_chacha::ChaCha8Rng::seed_from_u64(5));
        l.scan(&w, &mut scan);
        let before = scan.clone();
        l.perturb(&mut scan, &mut rng);
        assert_eq!(scan, before);
        let untouched = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        assert_eq!(rng, untouched, "no draw without noise");
    }

    #[test]
    fn missed_detections_and_position_noise_follow_their_settings_reproducibly() {
        use rand::SeedableRng;
        let w = ring();
        let perturbed = |l: &Lidar, seed: u64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut scan = Scan::default();
            let mut all = Vec::new();
            for _ in 0..50 {
                l.scan(&w, &mut scan);
                l.perturb(&mut scan, &mut rng);
                all.push(scan.clone());
            }
            all
        };
        let missing = noisy_lidar(0.0, 0.2);
        let scans = perturbed(&missing, 1);
        assert_eq!(scans, perturbed(&missing, 1), "same seed, same noise");
        assert_ne!(scans, perturbed(&missing, 2));
        let kept: usize = scans.iter().map(|s| s.humans.len()).sum();
        let share_missed = 1.0 - kept as f64 / 2000.0;
        assert!((share_missed - 0.2).abs() < 0.03, "{share_missed}");
        for s in &scans {
            let flagged = s.detected.iter().filter(|&&d| d).count();
            assert_eq!(flagged, s.humans.len(), "detected flags match the list");
            assert!(
                s.humans
                    .iter()
                    .all(|h| (h.position.norm() - 2.0).abs() < 1e-12)
            );
        }
        let blurred = perturbed(&noisy_lidar(0.1, 0.0), 3);
        let errors: Vec<f64> = blurred
            .iter()
            .flat_map(|s| &s.humans)
            .map(|h| h.position - w.humans[h.id].position)
            .flat_map(|d| [d.x, d.y])
            .collect();
        assert_eq!(
            errors.len(),
            2 * 2000,
            "nobody missed without a miss probability"
        );
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((rms - 0.1).abs() < 0.005, "per-axis σ {rms}");
    }

    #[test]
    fn occlusion_hides_only_fully_covered_discs() {
        let sensor = SensorConfig {
            fov_deg: 360.0,
            occlusion: true,
            ..SensorConfig::default()
        };
        let l = Lidar::new(&sensor, Scenario::Standard, &BlinkConfig::default());
        // Human 0 at 1 m subtends ±17.5°; human 1 at 3 m straight behind it subtends ±5.7°:
        // hidden. Human 2 at 3 m but 15° off the axis sticks out past the edge: visible.
        let off = Vec2::from_angle(15f64.to_radians()) * 3.0;
        let w = world_with(&[Vec2::new(1.0, 0.0), Vec2::new(3.0, 0.0), off]);
        assert_eq!(detected(&l, &w), vec![true, false, true]);
        // Without the option nothing is hidden.
        assert_eq!(detected(&lidar(360.0), &w), vec![true, true, true]);
    }

    #[test]
    fn scan_reports_identity_and_position_of_detected_humans_only() {
        let mut w = world_with(&[Vec2::new(2.0, 0.0), Vec2::new(-2.0, 0.0)]);
        w.humans[0].generation = 3;
        let mut scan = Scan::default();
        lidar(180.0).scan(&w, &mut scan);
        assert_eq!(
            scan.humans,
            vec![SensedHuman {
                id: 0,
                generation: 3,
                position: Vec2::new(2.0, 0.0)
            }]
        );
    }
}
