use super::*;

fn world(cfg: SimConfig, seed: u64) -> World {
    let mut w = World::new(&cfg);
    w.reset(seed);
    w
}

fn no_humans() -> SimConfig {
    SimConfig {
        human_count: 0,
        ..SimConfig::default()
    }
}

#[test]
fn same_seed_gives_identical_episode() {
    let run = |seed| {
        let mut w = world(SimConfig::default(), seed);
        let mut trace = Vec::new();
        for k in 0..120 {
            let a = Vec2::from_angle(0.05 * k as f64);
            w.step(a);
            trace.push((w.robot, w.humans.clone()));
        }
        trace
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

#[test]
fn reset_respects_start_goal_distance_and_spawn_clearance() {
    // The SPEC's 0.5 m clearance cannot be met for all 20 humans in most resets (measured:
    // 46 of 500 resets meet it, ~1.9 best-draw fallbacks per reset); 0.25 m almost always
    // can (481 of 500), so the exact rule is checked there.
    let cfg = SimConfig {
        spawn_clearance: 0.25,
        ..SimConfig::default()
    };
    let mut strict_resets = 0;
    for seed in 0..50 {
        let w = world(cfg.clone(), seed);
        // When a draw had to fall back to the best of its tries, the rule could not be met
        // (see `spawns_never_overlap_with_the_default_clearance`); every other reset must
        // meet it exactly.
        let strict = w.spawn_fallbacks() == 0;
        strict_resets += usize::from(strict);
        assert!(w.robot.position.distance(w.robot.goal) >= cfg.min_start_goal_distance);
        assert!(w.robot.position.x.abs() <= 6.0 && w.robot.goal.y.abs() <= 6.0);
        assert_eq!(w.humans.len(), 20);
        for (i, h) in w.humans.iter().enumerate() {
            assert!((0.3..=0.5).contains(&h.radius) && (0.5..=1.5).contains(&h.v_pref));
            assert_eq!(h.goal, -h.position);
            let r = h.position.norm();
            assert!((r - cfg.circle_radius).abs() <= 1.5, "spawn radius {r}");
            if !strict {
                continue;
            }
            let min_robot = h.radius + cfg.robot_radius + cfg.spawn_clearance;
            assert!(h.position.distance(w.robot.position) >= min_robot);
            assert!(h.position.distance(w.robot.goal) >= min_robot);
            for other in &w.humans[..i] {
                let min = h.radius + other.radius + cfg.spawn_clearance;
                assert!(h.position.distance(other.position) >= min);
                assert!(h.position.distance(other.goal) >= min);
            }
        }
        let expected_heading = (w.robot.goal - w.robot.position).heading();
        assert!((w.robot.heading - expected_heading).abs() < 1e-12);
    }
    assert!(
        strict_resets >= 40,
        "only {strict_resets} of 50 resets met the clearance rule"
    );
}

#[test]
fn spawns_never_overlap_with_the_default_clearance() {
    let mut fallbacks = 0;
    let mut w = World::new(&SimConfig::default());
    for seed in 0..100 {
        w.reset(seed);
        fallbacks += w.spawn_fallbacks();
        for (i, h) in w.humans.iter().enumerate() {
            assert!(h.position.distance(w.robot.position) > h.radius + 0.3);
            for other in &w.humans[..i] {
                assert!(
                    h.position.distance(other.position) > h.radius + other.radius,
                    "seed {seed}"
                );
            }
        }
    }
    // The best-draw fallback is the exception, not the rule.
    assert!(
        fallbacks < 100 * 20 / 4,
        "{fallbacks} fallbacks in 100 resets"
    );
}

#[test]
fn robot_action_is_rescaled_to_v_max() {
    let mut w = world(no_humans(), 1);
    let start = w.robot.position;
    w.step(Vec2::new(3.0, 4.0));
    assert!((w.robot.velocity.norm() - 1.0).abs() < 1e-12);
    assert!(
        w.robot
            .position
            .distance(start + Vec2::new(0.6, 0.8) * 0.25)
            < 1e-12
    );
    // Shorter actions are kept as they are.
    w.step(Vec2::new(0.2, 0.0));
    assert_eq!(w.robot.velocity, Vec2::new(0.2, 0.0));
}

#[test]
fn heading_follows_last_non_zero_velocity() {
    let mut w = world(no_humans(), 2);
    w.step(Vec2::new(0.0, 1.0));
    assert!((w.robot.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    w.step(Vec2::ZERO);
    assert!(
        (w.robot.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
        "standing still keeps heading"
    );
}

/// `humans` humans that keep their goals and never respawn (scripted scenes).
fn frozen_crowd(humans: usize) -> SimConfig {
    SimConfig {
        human_count: humans,
        goal_change_interval_s: 0.0,
        respawn_at_goal: false,
        ..SimConfig::default()
    }
}

/// A world with one scripted human, goal changes and respawns off.
fn scripted(human: Human, robot_pos: Vec2, goal: Vec2) -> World {
    let mut w = world(frozen_crowd(1), 3);
    w.robot.position = robot_pos;
    w.robot.goal = goal;
    w.humans[0] = human;
    w
}

#[test]
fn pass_through_within_one_step_is_a_collision() {
    // A fast robot jumps from x = 0 to x = 2 in one step past a human standing at x = 1:
    // both end points are 1 m from the human's centre (gap 0.4 m), the midpoint is on it.
    let mut w = scripted(
        Human::standing(Vec2::new(1.0, 0.0)),
        Vec2::new(0.0, 0.0),
        Vec2::new(5.0, 5.0),
    );
    w.robot.v_max = 8.0;
    let report = w.step(Vec2::new(8.0, 0.0));
    assert_eq!(report.outcome, Some(Outcome::Collision));
    assert!(report.min_gap < 0.0);
    assert!(
        w.robot.position.distance(w.humans[0].position) - 0.6 > 0.0,
        "end points do not overlap"
    );
}

#[test]
fn a_collision_names_the_human_touched_first() {
    let mut w = world(frozen_crowd(2), 3);
    w.robot.position = Vec2::ZERO;
    w.robot.goal = Vec2::new(-5.0, 5.0);
    w.robot.v_max = 8.0;
    // Both lie on the robot's path; slot 1 is nearer, so it is touched first.
    w.humans[0] = Human::standing(Vec2::new(1.5, 0.0));
    w.humans[1] = Human::standing(Vec2::new(0.9, 0.0));
    let report = w.step(Vec2::new(8.0, 0.0));
    assert_eq!(report.outcome, Some(Outcome::Collision));
    assert_eq!(report.collided_with, Some(1));
    // No collision, no human named.
    let mut w = scripted(
        Human::standing(Vec2::new(-5.0, -5.0)),
        Vec2::ZERO,
        Vec2::new(5.0, 5.0),
    );
    assert_eq!(w.step(Vec2::new(1.0, 0.0)).collided_with, None);
}

#[test]
fn passing_the_goal_within_one_step_is_a_success() {
    let mut w = scripted(
        Human::standing(Vec2::new(-5.0, -5.0)),
        Vec2::new(0.0, 0.0),
        Vec2::new(0.125, 0.0),
    );
    assert_eq!(w.step(Vec2::new(1.0, 0.0)).outcome, Some(Outcome::Success));
    // Overshoot: the step ends 1 m beyond the goal, farther than the robot radius.
    let mut w = scripted(
        Human::standing(Vec2::new(-5.0, -5.0)),
        Vec2::new(0.0, 0.0),
        Vec2::new(1.0, 0.0),
    );
    w.robot.v_max = 8.0;
    let report = w.step(Vec2::new(8.0, 0.0));
    assert!(
        w.robot.position.distance(w.robot.goal) >= 0.3,
        "ends beyond the goal"
    );
    assert_eq!(report.outcome, Some(Outcome::Success));
}

#[test]
fn earlier_event_decides_when_both_happen_in_one_step() {
    // Goal at x = 0.5, human beyond it at x = 1.5: the goal is reached first.
    let mut w = scripted(
        Human::standing(Vec2::new(1.5, 0.0)),
        Vec2::new(0.0, 0.0),
        Vec2::new(0.5, 0.0),
    );
    w.robot.v_max = 8.0;
    assert_eq!(w.step(Vec2::new(8.0, 0.0)).outcome, Some(Outcome::Success));
    // Human at x = 0.5, goal beyond it: collision first.
    let mut w = scripted(
        Human::standing(Vec2::new(0.5, 0.0)),
        Vec2::new(-0.7, 0.0),
        Vec2::new(1.5, 0.0),
    );
    w.robot.v_max = 8.0;
    assert_eq!(
        w.step(Vec2::new(8.0, 0.0)).outcome,
        Some(Outcome::Collision)
    );
}

#[test]
fn time_limit_ends_in_timeout_after_max_steps() {
    let mut w = world(no_humans(), 4);
    for _ in 0..199 {
        assert_eq!(w.step(Vec2::ZERO).outcome, None);
    }
    assert_eq!(w.step(Vec2::ZERO).outcome, Some(Outcome::Timeout));
    assert_eq!(w.steps(), 200);
    assert!((w.time() - 50.0).abs() < 1e-12);
    // A finished episode stays finished.
    assert_eq!(w.step(Vec2::new(1.0, 0.0)).outcome, Some(Outcome::Timeout));
    assert_eq!(w.steps(), 200);
}

#[test]
fn human_reaching_its_goal_is_respawned_with_new_generation() {
    let cfg = SimConfig {
        human_count: 3,
        goal_change_interval_s: 0.0,
        ..SimConfig::default()
    };
    let mut w = world(cfg.clone(), 5);
    let near_goal = Human {
        position: Vec2::new(2.0, 2.0),
        goal: Vec2::new(2.1, 2.0),
        ..w.humans[1]
    };
    w.humans[1] = near_goal;
    w.robot.position = Vec2::new(-3.0, -3.0);
    w.step(Vec2::ZERO);
    let h = w.humans[1];
    assert_eq!(h.generation, 1);
    assert!(
        (h.position.norm() - cfg.circle_radius).abs() <= 1.5,
        "respawned on the circle"
    );
    assert_eq!(h.goal, -h.position);
    assert_eq!(h.velocity, Vec2::ZERO);
    assert_eq!(w.humans[0].generation, 0);
}

#[test]
fn goal_changes_happen_only_at_interval_instants() {
    let cfg = SimConfig {
        goal_change_probability: 1.0,
        respawn_at_goal: false,
        ..SimConfig::default()
    };
    let mut w = world(cfg.clone(), 6);
    let goals = |w: &World| w.humans.iter().map(|h| h.goal).collect::<Vec<_>>();
    let initial = goals(&w);
    for _ in 0..19 {
        w.step_crowd_only();
        assert_eq!(goals(&w), initial, "goals changed before 5 s");
    }
    w.step_crowd_only(); // t = 5 s
    let changed = goals(&w);
    assert!(
        changed.iter().zip(&initial).all(|(a, b)| a != b),
        "with probability 1 every goal changes"
    );
    for g in &changed {
        assert!(
            (g.norm() - cfg.circle_radius).abs() <= 1.5,
            "new goal on the circle"
        );
    }
    let cfg = SimConfig {
        goal_change_probability: 0.0,
        respawn_at_goal: false,
        ..cfg
    };
    let mut w = world(cfg, 6);
    let initial = goals(&w);
    for _ in 0..40 {
        w.step_crowd_only();
    }
    assert_eq!(goals(&w), initial, "with probability 0 no goal changes");
}

#[test]
fn humans_ignore_the_robot() {
    // The same crowd, once with a robot driving through it and once advanced alone: the
    // robot sits far from every spawn and goal so no redraw depends on it, and its goal is
    // out of reach so the episode does not end.
    let mut a = world(SimConfig::default(), 9);
    let mut b = world(SimConfig::default(), 9);
    for w in [&mut a, &mut b] {
        w.robot.position = Vec2::new(40.0, 40.0);
        w.robot.goal = Vec2::new(80.0, 80.0);
    }
    for k in 0..120 {
        assert_eq!(a.step(Vec2::from_angle(k as f64)).outcome, None);
        b.step_crowd_only();
    }
    assert!(a.humans == b.humans, "crowd motion depended on the robot");
}

#[test]
fn reactive_humans_give_way_to_a_robot_in_their_path() {
    // A human walking at 1 m/s along x toward a robot standing 4 m ahead, on its line.
    let walker = || {
        let mut h = Human::standing(Vec2::new(-4.0, 0.0));
        h.goal = Vec2::new(8.0, 0.0);
        h
    };
    let run = |share: f64| {
        let mut w = scripted(walker(), Vec2::ZERO, Vec2::new(0.0, 30.0));
        w.cfg.human_robot_share = share;
        let mut closest = f64::INFINITY;
        // Contact after 3.4 s (13.6 steps) for a human that ignores the robot.
        for _ in 0..24 {
            let report = w.step(Vec2::ZERO);
            closest = closest.min(report.min_gap);
            if report.outcome.is_some() {
                break;
            }
        }
        (closest, w.outcome())
    };
    let (ignoring, outcome) = run(0.0);
    assert!(ignoring < 0.0 && outcome == Some(Outcome::Collision));
    for share in [0.5, 1.0] {
        let (gap, outcome) = run(share);
        assert!(
            gap > 0.0 && outcome.is_none(),
            "share {share}: gap {gap}, {outcome:?}"
        );
    }
}

#[test]
fn humans_cruise_at_their_preferred_speed_only_when_asked() {
    let mut fast = Human::standing(Vec2::new(-4.0, 3.0));
    fast.goal = Vec2::new(8.0, 3.0);
    fast.v_pref = 2.0;
    let speed = |cruise: bool| {
        let mut w = scripted(fast, Vec2::new(0.0, -3.0), Vec2::new(0.0, -30.0));
        w.cfg.humans_cruise_at_v_pref = cruise;
        w.step(Vec2::ZERO);
        w.humans[0].velocity.norm()
    };
    assert!((speed(false) - 1.0).abs() < 1e-9, "unit preferred velocity");
    assert!((speed(true) - 2.0).abs() < 1e-9, "cruising at v_pref");
}

#[test]
fn human_pref_velocity_is_unit_far_and_raw_near() {
    let mut h = Human::standing(Vec2::ZERO);
    h.goal = Vec2::new(3.0, 4.0);
    assert!((human_pref_velocity(&h).norm() - 1.0).abs() < 1e-12);
    h.goal = Vec2::new(0.3, 0.4);
    assert_eq!(human_pref_velocity(&h), Vec2::new(0.3, 0.4));
}

#[test]
fn a_smaller_crowd_spawns_fewer_humans_from_the_next_reset_and_steps_them() {
    let mut w = world(SimConfig::default(), 3);
    w.set_crowd_size(5);
    assert_eq!(w.humans.len(), 20, "the episode under way keeps its crowd");
    w.reset(3);
    assert_eq!(w.humans.len(), 5);
    assert!(w.humans.iter().all(|h| h.generation == 0));
    let before: Vec<Vec2> = w.humans.iter().map(|h| h.position).collect();
    for _ in 0..40 {
        w.step(Vec2::ZERO);
    }
    assert_eq!(w.humans.len(), 5);
    assert!(w.humans.iter().zip(&before).all(|(h, p)| h.position != *p));
    w.set_crowd_size(0);
    w.reset(3);
    assert!(w.humans.is_empty());
    w.step(Vec2::new(1.0, 0.0));
    w.set_crowd_size(99);
    assert_eq!(w.crowd_size(), 20, "capped at sim.human_count");
}
