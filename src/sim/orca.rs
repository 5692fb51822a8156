//! Optimal Reciprocal Collision Avoidance with the exact semantics of the RVO2 library
//! (van den Berg et al., "Reciprocal n-body collision avoidance"; RVO2 2.0 `Agent.cpp`).
//!
//! For one agent: neighbours are the other agents whose squared centre distance is strictly
//! below `neighbor_dist²`, the `max_neighbors` nearest kept (sorted by distance, as RVO2's
//! insertion does); one half-plane per neighbour through `v + ½u`; linear program 2 inside the
//! max-speed disc, program 3 when 2 fails. New velocities of all agents are computed from one
//! frozen snapshot, so one shared solve serves every human (the reference runs one RVO2
//! simulator per human to the same effect). There are no static obstacles in this simulator.
//!
//! The functions are pure over their inputs; `OrcaWorkspace` only holds reusable buffers so
//! that a step allocates nothing once the buffers have grown to the crowd size.

use super::geom::{Planar, Vec2};
use crate::config::OrcaConfig;

/// RVO2's `RVO_EPSILON`: below this, two constraint lines count as parallel.
const RVO_EPSILON: f64 = 1e-5;

/// One agent as ORCA sees it. `radius` already includes any safety padding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrcaAgent {
    pub position: Vec2,
    pub velocity: Vec2,
    pub pref_velocity: Vec2,
    /// Radius used by ORCA (m), padding included.
    pub radius: f64,
    /// Speed limit of the new velocity (m/s).
    pub max_speed: f64,
}

/// Parameters shared by every agent of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrcaParams {
    /// Neighbour search radius, centre to centre (m).
    pub neighbor_dist: f64,
    /// Nearest neighbours kept; `usize::MAX` keeps all.
    pub max_neighbors: usize,
    /// Velocity-obstacle time horizon (s).
    pub time_horizon: f64,
    /// Simulation step (s): the horizon of the "already colliding" case.
    pub time_step: f64,
}

impl OrcaParams {
    pub fn from_config(c: &OrcaConfig, time_step: f64) -> Self {
        OrcaParams {
            neighbor_dist: c.neighbor_dist,
            max_neighbors: if c.max_neighbors == 0 {
                usize::MAX
            } else {
                c.max_neighbors
            },
            time_horizon: c.time_horizon,
            time_step,
        }
    }
}

/// A directed line; the permitted half-plane lies to its left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    pub point: Vec2,
    pub direction: Vec2,
}

/// Reusable buffers for the solver.
#[derive(Debug, Default, Clone)]
pub struct OrcaWorkspace {
    neighbors: Vec<(f64, usize)>,
    lines: Vec<Line>,
    proj_lines: Vec<Line>,
}

impl OrcaWorkspace {
    pub fn with_capacity(agents: usize) -> Self {
        let mut ws = OrcaWorkspace::default();
        ws.reserve(agents);
        ws
    }

    /// Makes room for solves among up to `agents` agents, so they allocate nothing.
    pub fn reserve(&mut self, agents: usize) {
        self.neighbors
            .reserve(agents.saturating_sub(self.neighbors.len()));
        self.lines.reserve(agents.saturating_sub(self.lines.len()));
        self.proj_lines
            .reserve(agents.saturating_sub(self.proj_lines.len()));
    }
}

/// New velocities of every agent in `agents`, each avoiding all others, from one snapshot.
pub fn step_velocities(
    agents: &[OrcaAgent],
    params: &OrcaParams,
    ws: &mut OrcaWorkspace,
    out: &mut [Vec2],
) {
    assert_eq!(agents.len(), out.len(), "one output velocity per agent");
    for (i, slot) in out.iter_mut().enumerate() {
        *slot = new_velocity(&agents[i], agents, Some(i), params, ws);
    }
}

/// New velocity of `me` avoiding the agents in `others` (skipping index `skip`, which is `me`
/// itself when `me` is part of the same slice).
pub fn new_velocity(
    me: &OrcaAgent,
    others: &[OrcaAgent],
    skip: Option<usize>,
    params: &OrcaParams,
    ws: &mut OrcaWorkspace,
) -> Vec2 {
    new_velocity_sharing(me, others, skip, params, ws, |_| 0.5)
}

/// [`new_velocity`] with `me` taking `share(j)` of the avoidance toward `others[j]` (see
/// [`orca_line_sharing`]); [`new_velocity`] is every share ½.
pub fn new_velocity_sharing(
    me: &OrcaAgent,
    others: &[OrcaAgent],
    skip: Option<usize>,
    params: &OrcaParams,
    ws: &mut OrcaWorkspace,
    share: impl Fn(usize) -> f64,
) -> Vec2 {
    select_neighbors(me, others, skip, params, &mut ws.neighbors);
    ws.lines.clear();
    for &(_, j) in &ws.neighbors {
        ws.lines
            .push(orca_line_sharing(me, &others[j], params, share(j)));
    }
    solve(
        &ws.lines,
        me.max_speed,
        me.pref_velocity,
        &mut ws.proj_lines,
    )
}

/// RVO2's neighbour query: strict `dist² < range²`, nearest first, at most `max_neighbors`;
/// once full, the search range shrinks to the farthest kept neighbour.
fn select_neighbors(
    me: &OrcaAgent,
    others: &[OrcaAgent],
    skip: Option<usize>,
    params: &OrcaParams,
    out: &mut Vec<(f64, usize)>,
) {
    out.clear();
    if params.max_neighbors == 0 {
        return;
    }
    let mut range_sq = params.neighbor_dist * params.neighbor_dist;
    for (j, other) in others.iter().enumerate() {
        if Some(j) == skip {
            continue;
        }
        let dist_sq = (me.position - other.position).norm_squared();
        if dist_sq >= range_sq {
            continue;
        }
        if out.len() < params.max_neighbors {
            out.push((dist_sq, j));
        }
        let mut i = out.len() - 1;
        while i != 0 && dist_sq < out[i - 1].0 {
            out[i] = out[i - 1];
            i -= 1;
        }
        out[i] = (dist_sq, j);
        if out.len() == params.max_neighbors {
            range_sq = out[out.len() - 1].0;
        }
    }
}

/// The ORCA half-plane that `me` takes for the pair (`me`, `other`), with half of the
/// avoidance effort (`v + ½u`).
pub fn orca_line(me: &OrcaAgent, other: &OrcaAgent, params: &OrcaParams) -> Line {
    orca_line_sharing(me, other, params, 0.5)
}

/// The ORCA half-plane through `v + share·u`: `share` = ½ is RVO2's reciprocal avoidance, 1
/// makes `me` avoid alone (for an `other` that does not react to `me`).
pub fn orca_line_sharing(
    me: &OrcaAgent,
    other: &OrcaAgent,
    params: &OrcaParams,
    share: f64,
) -> Line {
    let inv_time_horizon = 1.0 / params.time_horizon;
    let relative_position = other.position - me.position;
    let relative_velocity = me.velocity - other.velocity;
    let dist_sq = relative_position.norm_squared();
    let combined_radius = me.radius + other.radius;
    let combined_radius_sq = combined_radius * combined_radius;

    let (direction, u);
    if dist_sq > combined_radius_sq {
        // No collision: vector from the cut-off circle's centre to the relative velocity.
        let w = relative_velocity - relative_position * inv_time_horizon;
        let w_length_sq = w.norm_squared();
        let dot1 = w.dot(&relative_position);
        if dot1 < 0.0 && dot1 * dot1 > combined_radius_sq * w_length_sq {
            // Project on the cut-off circle.
            let w_length = w_length_sq.sqrt();
            let unit_w = w / w_length;
            direction = Vec2::new(unit_w.y, -unit_w.x);
            u = unit_w * (combined_radius * inv_time_horizon - w_length);
        } else {
            // Project on the legs.
            let leg = (dist_sq - combined_radius_sq).sqrt();
            let (px, py) = (relative_position.x, relative_position.y);
            direction = if relative_position.perp(&w) > 0.0 {
                // Left leg.
                Vec2::new(
                    px * leg - py * combined_radius,
                    px * combined_radius + py * leg,
                ) / dist_sq
            } else {
                // Right leg.
                -Vec2::new(
                    px * leg + py * combined_radius,
                    -px * combined_radius + py * leg,
                ) / dist_sq
            };
            let dot2 = relative_velocity.dot(&direction);
            u = direction * dot2 - relative_velocity;
        }
    } else {
        // Already overlapping: project on the cut-off circle of one time step.
        let inv_time_step = 1.0 / params.time_step;
        let w = relative_velocity - relative_position * inv_time_step;
        let w_length = w.norm();
        // RVO2 divides by |w| unguarded; |w| = 0 (coincident agents with equal velocities)
        // would give NaN, so pick a fixed direction there instead.
        let unit_w = if w_length > 0.0 {
            w / w_length
        } else {
            Vec2::new(1.0, 0.0)
        };
        direction = Vec2::new(unit_w.y, -unit_w.x);
        u = unit_w * (combined_radius * inv_time_step - w_length);
    }
    Line {
        point: me.velocity + u * share,
        direction,
    }
}

/// Whether `velocity` lies in every line's permitted half-plane (on it counts as inside), the
/// test RVO2's programs use.
pub fn satisfies_all(lines: &[Line], velocity: Vec2) -> bool {
    lines
        .iter()
        .all(|line| line.direction.perp(&(line.point - velocity)) <= 0.0)
}

/// The velocity closest to `pref_velocity` inside the speed disc that satisfies every line,
/// or, when none does, the one that least violates the worst line (RVO2 programs 2 and 3).
pub fn solve(lines: &[Line], max_speed: f64, pref_velocity: Vec2, proj: &mut Vec<Line>) -> Vec2 {
    let mut result = Vec2::ZERO;
    let fail = linear_program2(lines, max_speed, pref_velocity, false, &mut result);
    if fail < lines.len() {
        linear_program3(lines, fail, max_speed, &mut result, proj);
    }
    result
}

/// Program 1: optimum on line `line_no` subject to lines `0..line_no` and the speed disc.
/// Returns false when infeasible (`result` untouched).
fn linear_program1(
    lines: &[Line],
    line_no: usize,
    radius: f64,
    opt_velocity: Vec2,
    direction_opt: bool,
    result: &mut Vec2,
) -> bool {
    let line = lines[line_no];
    let dot = line.point.dot(&line.direction);
    let discriminant = dot * dot + radius * radius - line.point.norm_squared();
    if discriminant < 0.0 {
        // The speed disc fully invalidates this line.
        return false;
    }
    let sqrt_disc = discriminant.sqrt();
    let mut t_left = -dot - sqrt_disc;
    let mut t_right = -dot + sqrt_disc;

    for other in &lines[..line_no] {
        let denominator = line.direction.perp(&other.direction);
        let numerator = other.direction.perp(&(line.point - other.point));
        if denominator.abs() <= RVO_EPSILON {
            // (Almost) parallel lines.
            if numerator < 0.0 {
                return false;
            }
            continue;
        }
        let t = numerator / denominator;
        if denominator >= 0.0 {
            // `other` bounds this line on the right.
            t_right = t_right.min(t);
        } else {
            // `other` bounds this line on the left.
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return false;
        }
    }

    *result = if direction_opt {
        if opt_velocity.dot(&line.direction) > 0.0 {
            line.point + line.direction * t_right
        } else {
            line.point + line.direction * t_left
        }
    } else {
        let t = line.direction.dot(&(opt_velocity - line.point));
        let t = if t < t_left {
            t_left
        } else if t > t_right {
            t_right
        } else {
            t
        };
        line.point + line.direction * t
    };
    true
}

/// Program 2: incremental 2-D LP. Returns the index of the first line it could not satisfy,
/// or `lines.len()` on success.
fn linear_program2(
    lines: &[Line],
    radius: f64,
    opt_velocity: Vec2,
    direction_opt: bool,
    result: &mut Vec2,
) -> usize {
    *result = if direction_opt {
        // The optimisation velocity is a unit vector here.
        opt_velocity * radius
    } else if opt_velocity.norm_squared() > radius * radius {
        opt_velocity.normalized() * radius
    } else {
        opt_velocity
    };
    for i in 0..lines.len() {
        if lines[i].direction.perp(&(lines[i].point - *result)) > 0.0 {
            // The current result violates line i: move to the best point on it.
            let previous = *result;
            if !linear_program1(lines, i, radius, opt_velocity, direction_opt, result) {
                *result = previous;
                return i;
            }
        }
    }
    lines.len()
}

/// Program 3: minimise the largest penetration of lines `begin..`, projected per offending
/// line onto the bisectors with the lines before it.
fn linear_program3(
    lines: &[Line],
    begin: usize,
    radius: f64,
    result: &mut Vec2,
    proj: &mut Vec<Line>,
) {
    let mut distance = 0.0;
    for i in begin..lines.len() {
        let li = lines[i];
        if li.direction.perp(&(li.point - *result)) <= distance {
            continue;
        }
        // The result violates line i by more than the current worst penetration.
        proj.clear();
        for lj in &lines[..i] {
            let determinant = li.direction.perp(&lj.direction);
            let point = if determinant.abs() <= RVO_EPSILON {
                if li.direction.dot(&lj.direction) > 0.0 {
                    // Same direction: line j adds nothing.
                    continue;
                }
                // Opposite directions.
                (li.point + lj.point) * 0.5
            } else {
                li.point + li.direction * (lj.direction.perp(&(li.point - lj.point)) / determinant)
            };
            proj.push(Line {
                point,
                direction: (lj.direction - li.direction).normalized(),
            });
        }
        let previous = *result;
        let opt = Vec2::new(-li.direction.y, li.direction.x);
        if linear_program2(proj, radius, opt, true, result) < proj.len() {
            // Only floating-point error can make this fail: keep the previous result.
            *result = previous;
        }
        distance = li.direction.perp(&(li.point - *result));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn params() -> OrcaParams {
        OrcaParams {
            neighbor_dist: 10.0,
            max_neighbors: usize::MAX,
            time_horizon: 5.0,
            time_step: 0.25,
        }
    }

    fn agent(p: (f64, f64), v: (f64, f64), pref: (f64, f64)) -> OrcaAgent {
        OrcaAgent {
            position: Vec2::new(p.0, p.1),
            velocity: Vec2::new(v.0, v.1),
            pref_velocity: Vec2::new(pref.0, pref.1),
            radius: 0.4,
            max_speed: 1.0,
        }
    }

    /// Preferred velocity as the simulator sets it: unit vector to the goal, or the raw goal
    /// vector within 1 m.
    fn pref_toward(p: Vec2, goal: Vec2) -> Vec2 {
        let d = goal - p;
        if d.norm() > 1.0 { d.normalized() } else { d }
    }

    /// Runs ORCA agents toward `goals` for `steps`, returning the minimum pairwise gap seen at
    /// every step (m) and the final agents.
    fn simulate(mut agents: Vec<OrcaAgent>, goals: &[Vec2], steps: usize) -> (f64, Vec<OrcaAgent>) {
        let p = params();
        let mut ws = OrcaWorkspace::default();
        let mut out = vec![Vec2::ZERO; agents.len()];
        let mut min_gap = f64::INFINITY;
        for _ in 0..steps {
            for (a, g) in agents.iter_mut().zip(goals) {
                a.pref_velocity = pref_toward(a.position, *g);
            }
            step_velocities(&agents, &p, &mut ws, &mut out);
            for (a, v) in agents.iter_mut().zip(&out) {
                a.velocity = *v;
                a.position += *v * p.time_step;
            }
            for i in 0..agents.len() {
                for j in i + 1..agents.len() {
                    let gap = agents[i].position.distance(agents[j].position)
                        - agents[i].radius
                        - agents[j].radius;
                    min_gap = min_gap.min(gap);
                }
            }
        }
        (min_gap, agents)
    }

    #[test]
    fn head_on_agents_swap_without_contact() {
        // 1 cm of lateral offset: with perfect symmetry ORCA (like RVO2) only brakes, since the
        // relative velocity lies exactly on the velocity obstacle's axis and neither side wins.
        let goals = [Vec2::new(4.0, 0.01), Vec2::new(-4.0, 0.0)];
        let agents = vec![
            agent((-4.0, 0.01), (0.0, 0.0), (1.0, 0.0)),
            agent((4.0, 0.0), (0.0, 0.0), (-1.0, 0.0)),
        ];
        let (min_gap, end) = simulate(agents, &goals, 60);
        assert!(min_gap > 0.0, "agents touched: min gap {min_gap}");
        assert!(
            end[0].position.distance(goals[0]) < 0.2,
            "agent 0 ended at {:?}",
            end[0].position
        );
        assert!(
            end[1].position.distance(goals[1]) < 0.2,
            "agent 1 ended at {:?}",
            end[1].position
        );
    }

    #[test]
    fn symmetric_crossing_stays_symmetric() {
        // Four agents on a square swapping diagonally: the 90° rotation symmetry of the
        // setup must be preserved by the solver at every step (within float noise).
        let starts = [(3.0, 0.0), (0.0, 3.0), (-3.0, 0.0), (0.0, -3.0)];
        let agents: Vec<_> = starts
            .iter()
            .map(|&s| agent(s, (0.0, 0.0), (0.0, 0.0)))
            .collect();
        let goals: Vec<_> = starts.iter().map(|&(x, y)| Vec2::new(-x, -y)).collect();
        let p = params();
        let mut ws = OrcaWorkspace::default();
        let mut cur = agents;
        let mut out = vec![Vec2::ZERO; 4];
        for _ in 0..40 {
            for (a, g) in cur.iter_mut().zip(&goals) {
                a.pref_velocity = pref_toward(a.position, *g);
            }
            step_velocities(&cur, &p, &mut ws, &mut out);
            for (a, v) in cur.iter_mut().zip(&out) {
                a.velocity = *v;
                a.position += *v * p.time_step;
            }
            let rot = |v: Vec2| Vec2::new(-v.y, v.x);
            for i in 0..4 {
                let next = &cur[(i + 1) % 4];
                assert!(
                    rot(cur[i].position).distance(next.position) < 1e-6,
                    "positions lost symmetry"
                );
                assert!(
                    rot(cur[i].velocity).distance(next.velocity) < 1e-6,
                    "velocities lost symmetry"
                );
            }
        }
    }

    #[test]
    fn safe_preferred_velocity_is_kept() {
        // The other agent is far behind and moving away: no constraint binds.
        let me = agent((0.0, 0.0), (0.5, 0.0), (0.7, 0.1));
        let other = agent((-5.0, 3.0), (-1.0, 0.0), (-1.0, 0.0));
        let mut ws = OrcaWorkspace::default();
        let v = new_velocity(&me, &[other], None, &params(), &mut ws);
        assert!(v.distance(Vec2::new(0.7, 0.1)) < 1e-12, "got {v:?}");
    }

    #[test]
    fn preferred_velocity_is_capped_at_max_speed() {
        let me = OrcaAgent {
            max_speed: 0.6,
            ..agent((0.0, 0.0), (0.0, 0.0), (3.0, 4.0))
        };
        let mut ws = OrcaWorkspace::default();
        let v = new_velocity(&me, &[], None, &params(), &mut ws);
        assert!((v.norm() - 0.6).abs() < 1e-12);
        assert!(v.distance(Vec2::new(0.36, 0.48)) < 1e-12);
    }

    #[test]
    fn neighbour_query_is_strict_and_keeps_the_nearest() {
        let me = agent((0.0, 0.0), (0.0, 0.0), (0.0, 0.0));
        let others = [
            agent((3.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
            agent((10.0, 0.0), (0.0, 0.0), (0.0, 0.0)), // exactly at neighbor_dist: excluded
            agent((1.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
            agent((2.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        ];
        let mut out = Vec::new();
        select_neighbors(&me, &others, None, &params(), &mut out);
        assert_eq!(out.iter().map(|n| n.1).collect::<Vec<_>>(), vec![2, 3, 0]);
        let two = OrcaParams {
            max_neighbors: 2,
            ..params()
        };
        select_neighbors(&me, &others, None, &two, &mut out);
        assert_eq!(out.iter().map(|n| n.1).collect::<Vec<_>>(), vec![2, 3]);
        select_neighbors(&me, &others, Some(2), &two, &mut out);
        assert_eq!(out.iter().map(|n| n.1).collect::<Vec<_>>(), vec![3, 0]);
    }

    #[test]
    fn coincident_agents_get_finite_velocities() {
        let a = agent((1.0, 1.0), (0.2, 0.0), (1.0, 0.0));
        let mut ws = OrcaWorkspace::default();
        let mut out = [Vec2::ZERO; 2];
        step_velocities(&[a, a], &params(), &mut ws, &mut out);
        assert!(
            out.iter().all(|v| v.is_finite() && v.norm() <= 1.0 + 1e-9),
            "{out:?}"
        );
    }

    /// `tests/data/rvo2_step.csv` holds 120 scenes of 20 agents and the velocities the RVO2 C++
    /// library (2.0) computed for one `doStep` from them: `new_v*` from the library as shipped
    /// (single precision), `new_v*_f64` from the same sources built with `double`. Dense scenes
    /// reach the overlap case and linear program 3; some use a 3 m neighbour distance or 5
    /// neighbours. Inputs are exact in both precisions.
    #[test]
    fn one_step_agrees_with_the_rvo2_library() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/rvo2_step.csv");
        let mut reader = csv::Reader::from_path(path).unwrap();
        let rows: Vec<Vec<f64>> = reader
            .records()
            .map(|r| {
                r.unwrap()
                    .iter()
                    .map(|f| f.parse::<f64>().unwrap())
                    .collect()
            })
            .collect();
        let mut ws = OrcaWorkspace::default();
        let (mut diffs_f64, mut diffs_f32) = (Vec::new(), Vec::new());
        let mut scenes = 0;
        for scene in rows.chunk_by(|a, b| a[0] == b[0]) {
            scenes += 1;
            let agents: Vec<OrcaAgent> = scene
                .iter()
                .map(|r| OrcaAgent {
                    position: Vec2::new(r[2], r[3]),
                    velocity: Vec2::new(r[4], r[5]),
                    pref_velocity: Vec2::new(r[6], r[7]),
                    radius: r[8],
                    max_speed: r[9],
                })
                .collect();
            let r = &scene[0];
            let p = OrcaParams {
                neighbor_dist: r[10],
                max_neighbors: r[11] as usize,
                time_horizon: r[12],
                time_step: r[13],
            };
            let mut out = vec![Vec2::ZERO; agents.len()];
            step_velocities(&agents, &p, &mut ws, &mut out);
            for (row, v) in scene.iter().zip(&out) {
                diffs_f32.push(v.distance(Vec2::new(row[14], row[15])));
                diffs_f64.push(v.distance(Vec2::new(row[16], row[17])));
            }
        }
        assert_eq!(scenes, 120);
        let median_and_worst = |d: &mut Vec<f64>| {
            d.sort_by(f64::total_cmp);
            (d[d.len() / 2], d[d.len() - 1])
        };
        // Same algorithm in the same precision: equal to the 9 printed digits, but for the odd
        // ill-conditioned constraint intersection.
        let (median, worst) = median_and_worst(&mut diffs_f64);
        assert!(
            median < 1e-8 && worst < 1e-6,
            "vs f64 RVO2: median {median}, worst {worst} m/s"
        );
        // Against the shipped f32 library those intersections amplify f32 rounding (the f32 and
        // f64 builds of RVO2 differ from each other by up to 5e-3 m/s).
        let (median, worst) = median_and_worst(&mut diffs_f32);
        assert!(
            median < 1e-6 && worst < 1e-2,
            "vs f32 RVO2: median {median}, worst {worst} m/s"
        );
    }

    fn arb_agent() -> impl Strategy<Value = OrcaAgent> {
        (
            -8.0..8.0f64,
            -8.0..8.0f64,
            -1.5..1.5f64,
            -1.5..1.5f64,
            -2.0..2.0f64,
            -2.0..2.0f64,
            0.2..0.7f64,
            0.3..1.5f64,
        )
            .prop_map(|(px, py, vx, vy, gx, gy, r, s)| OrcaAgent {
                position: Vec2::new(px, py),
                velocity: Vec2::new(vx, vy),
                pref_velocity: Vec2::new(gx, gy),
                radius: r,
                max_speed: s,
            })
    }

    proptest! {
        #[test]
        fn random_states_give_finite_velocities_within_max_speed(agents in prop::collection::vec(arb_agent(), 1..25)) {
            let mut ws = OrcaWorkspace::default();
            let mut out = vec![Vec2::ZERO; agents.len()];
            step_velocities(&agents, &params(), &mut ws, &mut out);
            for (a, v) in agents.iter().zip(&out) {
                prop_assert!(v.is_finite(), "NaN velocity {v:?}");
                // Linear program 3 intersects nearly parallel half-planes, whose intersection
                // points can lie far from the origin; the velocity it then puts on the speed
                // circle carries rounding of order ε·|point|, as RVO2's does (this solver
                // matches RVO2 rather than clamp). One random case came out 1.06·10⁻⁹ above
                // the speed relative (kept in proptest-regressions/): a bound of 10⁻⁶ keeps
                // the test about NaNs and real overshoot, not the last bits.
                prop_assert!(v.norm() <= a.max_speed * (1.0 + 1e-6) + 1e-12, "|v| = {} > {}", v.norm(), a.max_speed);
            }
        }

        #[test]
        fn twenty_agent_circle_crossing_keeps_agents_apart(
            seed_angles in prop::collection::vec(0.0..std::f64::consts::TAU, 20),
            radii in prop::collection::vec(0.3..0.5f64, 20),
            speeds in prop::collection::vec(0.5..1.5f64, 20),
        ) {
            // Spread the starts so no two overlap initially: sort angles and keep those with
            // enough arc between them, then cross the circle for 200 steps.
            let circle = 6.0 * std::f64::consts::SQRT_2;
            let mut angles = seed_angles.clone();
            angles.sort_by(f64::total_cmp);
            let mut agents = Vec::new();
            let mut goals = Vec::new();
            for (i, &a) in angles.iter().enumerate() {
                let p = Vec2::from_angle(a) * circle;
                let r = radii[i] + 0.16;
                if agents.iter().any(|o: &OrcaAgent| o.position.distance(p) < o.radius + r + 0.1) {
                    continue;
                }
                agents.push(OrcaAgent { position: p, velocity: Vec2::ZERO, pref_velocity: Vec2::ZERO, radius: r, max_speed: speeds[i] });
                goals.push(-p);
            }
            // `simulate` measures gaps between the padded ORCA discs; the humans' own discs are
            // 0.16 m smaller each, so a padded overlap of up to 0.32 m is still no contact.
            let tolerance = 0.01;
            let (min_padded_gap, _) = simulate(agents, &goals, 200);
            let min_gap = min_padded_gap + 2.0 * 0.16;
            prop_assert!(min_gap > -tolerance, "discs overlapped by {}", -min_gap);
        }
    }
}
