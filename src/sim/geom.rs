//! 2-D geometry in metres (positions) and metres per second (velocities), on nalgebra's
//! `Vector2<f64>`.
//!
//! nalgebra supplies the arithmetic, `dot`, `norm`, `norm_squared` and `perp` (the 2-D cross
//! product x₁y₂ − y₁x₂); [`Planar`] adds what the simulator needs beyond them. Each of these
//! computes with the same operations in the same order as the hand-written vector the
//! simulator started with, so ORCA's results did not move by a bit when it switched
//! (`docs/choices.md`).

/// A position (m) or velocity (m/s) in the world frame.
pub type Vec2 = nalgebra::Vector2<f64>;

/// What the simulator needs of a 2-D vector beyond nalgebra's own methods.
pub trait Planar: Sized {
    /// The zero vector, usable in `const` items.
    const ZERO: Self;
    /// Unit vector at `angle` radians from +x.
    fn from_angle(angle: f64) -> Self;
    /// Unit vector in the same direction; the zero vector stays zero (nalgebra's `normalize`
    /// would give NaN).
    fn normalized(self) -> Self;
    /// Direction in radians in (-π, π].
    fn heading(self) -> f64;
    /// Rescaled to length `max_len` when longer; shorter vectors are returned unchanged.
    fn clamp_norm(self, max_len: f64) -> Self;
    /// Euclidean distance to `other`.
    fn distance(self, other: Self) -> f64;
    /// Both components finite.
    fn is_finite(&self) -> bool;
}

impl Planar for Vec2 {
    const ZERO: Vec2 = Vec2::new(0.0, 0.0);

    fn from_angle(angle: f64) -> Vec2 {
        Vec2::new(angle.cos(), angle.sin())
    }

    fn normalized(self) -> Vec2 {
        let n = self.norm();
        if n > 0.0 { self / n } else { Vec2::ZERO }
    }

    fn heading(self) -> f64 {
        self.y.atan2(self.x)
    }

    fn clamp_norm(self, max_len: f64) -> Vec2 {
        let n_sq = self.norm_squared();
        if n_sq > max_len * max_len {
            self * (max_len / n_sq.sqrt())
        } else {
            self
        }
    }

    fn distance(self, other: Vec2) -> f64 {
        (self - other).norm()
    }

    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

/// Wraps an angle in radians to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r > std::f64::consts::PI {
        r -= two_pi;
    } else if r <= -std::f64::consts::PI {
        r += two_pi;
    }
    r
}

/// Earliest time `s` in `[0, horizon]` at which a point starting at `p0` (relative position, m)
/// moving with constant relative velocity `v` (m/s) comes strictly closer than `radius` to the
/// origin, or `None` if it never does within the horizon.
///
/// Used for collision (relative motion of two discs, `radius` = sum of radii) and for goal
/// reaching (robot centre against the goal point, `radius` = robot radius): both are checked
/// along the whole step rather than only at its end points.
pub fn first_entry_time(p0: Vec2, v: Vec2, radius: f64, horizon: f64) -> Option<f64> {
    let r_sq = radius * radius;
    let c = p0.norm_squared() - r_sq;
    if c < 0.0 {
        return Some(0.0);
    }
    let a = v.norm_squared();
    if a == 0.0 {
        return None;
    }
    let b = p0.dot(&v);
    if b >= 0.0 {
        // Moving apart (or tangentially): the distance only grows from its start value.
        return None;
    }
    let disc = b * b - a * c;
    if disc <= 0.0 {
        // The closest approach only touches (or misses) the circle: the gap never goes negative.
        return None;
    }
    let s = (-b - disc.sqrt()) / a;
    if s <= horizon { Some(s.max(0.0)) } else { None }
}

/// Smallest distance (m) from the origin of a point moving from `p0` with velocity `v` during
/// `[0, horizon]`.
pub fn closest_approach(p0: Vec2, v: Vec2, horizon: f64) -> f64 {
    let a = v.norm_squared();
    if a == 0.0 {
        return p0.norm();
    }
    let s = (-p0.dot(&v) / a).clamp(0.0, horizon);
    (p0 + v * s).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The analytic entry time agrees with dense sampling of the motion: before it the
        /// point is outside, right after it inside; with no entry, no sample is inside.
        #[test]
        fn first_entry_time_agrees_with_sampling(
            px in -3.0..3.0f64, py in -3.0..3.0f64, vx in -8.0..8.0f64, vy in -8.0..8.0f64, r in 0.1..1.0f64,
        ) {
            let (p0, v, horizon) = (Vec2::new(px, py), Vec2::new(vx, vy), 0.25);
            let inside = |s: f64| (p0 + v * s).norm() < r;
            let samples: Vec<f64> = (0..=2000).map(|k| horizon * k as f64 / 2000.0).collect();
            match first_entry_time(p0, v, r, horizon) {
                Some(t) => {
                    prop_assert!((0.0..=horizon).contains(&t));
                    prop_assert!(samples.iter().filter(|s| **s < t - 1e-9).all(|s| !inside(*s)));
                    prop_assert!(t == 0.0 || (p0 + v * t).norm() <= r + 1e-9);
                }
                None => prop_assert!(samples.iter().all(|s| !inside(*s) || (p0 + v * *s).norm() > r - 1e-9)),
            }
            let d = closest_approach(p0, v, horizon);
            prop_assert!(samples.iter().all(|s| (p0 + v * *s).norm() >= d - 1e-9));
        }
    }

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-2.0 * PI - 0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn clamp_norm_rescales_only_long_vectors() {
        assert_eq!(Vec2::new(0.3, 0.4).clamp_norm(1.0), Vec2::new(0.3, 0.4));
        let v = Vec2::new(3.0, 4.0).clamp_norm(1.0);
        assert!((v.norm() - 1.0).abs() < 1e-12);
        assert!((v.x - 0.6).abs() < 1e-12);
    }

    #[test]
    fn first_entry_time_finds_pass_through_inside_the_step() {
        // Starts 2 m to the left, moves right at 16 m/s: passes through a 0.5 m circle at
        // s = 1.5 / 16 although both end points of a 0.25 s step are outside it.
        let s = first_entry_time(Vec2::new(-2.0, 0.0), Vec2::new(16.0, 0.0), 0.5, 0.25).unwrap();
        assert!((s - 1.5 / 16.0).abs() < 1e-12);
        assert!(closest_approach(Vec2::new(-2.0, 0.0), Vec2::new(16.0, 0.0), 0.25) < 1e-12);
    }

    #[test]
    fn first_entry_time_ignores_misses_and_receding_motion() {
        assert_eq!(
            first_entry_time(Vec2::new(-2.0, 1.0), Vec2::new(16.0, 0.0), 0.5, 0.25),
            None
        );
        assert_eq!(
            first_entry_time(Vec2::new(2.0, 0.0), Vec2::new(1.0, 0.0), 0.5, 0.25),
            None
        );
        assert_eq!(
            first_entry_time(Vec2::new(-2.0, 0.0), Vec2::new(1.0, 0.0), 0.5, 0.25),
            None
        );
        assert_eq!(
            first_entry_time(Vec2::new(0.1, 0.0), Vec2::ZERO, 0.5, 0.25),
            Some(0.0)
        );
    }
}
