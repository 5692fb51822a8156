//! One recorded episode as a self-contained animated SVG: SMIL `<animate>` elements, no
//! script, so it plays in any browser and in an `<img>` tag. Every agent is one element whose
//! attributes step through the recorded states, one state per simulator step of `dt` seconds
//! (`calcMode="discrete"`: what is drawn is exactly what was recorded), looping.
//!
//! Drawn: the robot (red; ringed orange at steps whose command the shield changed) on its
//! path to the goal (green), the field-of-view wedge (blue, dark grey during a blink), each
//! human coloured by whether the sensor detected it (blue) or not (grey), each belief as a
//! purple ring with its predicted track, and a time label.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use crate::eval::record::{BELIEF, BELIEF_TRACK, HUMAN, ROBOT, RecordRow, Recording};

/// What the animation needs besides the recording.
#[derive(Debug, Clone)]
pub struct AnimateOptions {
    pub fov_deg: f64,
    /// Sensor range, edge to edge (m); the wedge reaches range + robot radius.
    pub range: f64,
    pub title: String,
    /// Draw only this state (the step's index in the recording), still: the picture the
    /// animation shows during that step.
    pub frame: Option<usize>,
}

pub const ROBOT_FILL: &str = "#e00000";
const GOAL_FILL: &str = "#2ca02c";
const SHIELDED_STROKE: &str = "#ff8c00";
const DETECTED_FILL: &str = "#1f77b4";
const UNSEEN_FILL: &str = "#c8c8c8";
const BELIEF_STROKE: &str = "#8e44ad";
const WEDGE_FILL: &str = "#cfe3f7";
const BLIND_FILL: &str = "#555555";
/// Radius of a belief's ring (m): the smallest human radius.
const BELIEF_RING_M: f64 = 0.3;
/// Height of the title and time band above the scene (m of the scene's scale).
const BAND_M: f64 = 1.2;

/// How the values of every attribute are written: all states over one loop of `dur_s`, or
/// only the state of a still `frame`.
#[derive(Clone, Copy)]
struct Timeline {
    dur_s: f64,
    frame: Option<usize>,
}

impl Timeline {
    fn values(&self, values: &[String]) -> String {
        match self.frame {
            Some(k) => values[k].clone(),
            None => values.join(";"),
        }
    }

    /// One `<animate>` of `attribute` through `values` (one per recorded state, in order).
    fn animate(&self, out: &mut String, attribute: &str, values: &[String]) {
        let _ = write!(
            out,
            r#"<animate attributeName="{attribute}" dur="{}s" repeatCount="indefinite" calcMode="discrete" values="{}"/>"#,
            self.dur_s,
            self.values(values)
        );
    }

    /// Animates `cx` and `cy` through the rows' positions.
    fn animate_position(&self, out: &mut String, rows: &[&RecordRow]) {
        self.animate(
            out,
            "cx",
            &rows.iter().map(|r| num(r.x)).collect::<Vec<_>>(),
        );
        self.animate(
            out,
            "cy",
            &rows.iter().map(|r| num(r.y)).collect::<Vec<_>>(),
        );
    }

    fn animate_transform(&self, out: &mut String, kind: &str, values: &[String]) {
        let _ = write!(
            out,
            r#"<animateTransform attributeName="transform" type="{kind}" dur="{}s" repeatCount="indefinite" calcMode="discrete" values="{}"/>"#,
            self.dur_s,
            self.values(values)
        );
    }
}

fn num(v: f64) -> String {
    let s = format!("{v:.2}");
    if s == "-0.00" { "0.00".into() } else { s }
}

/// The wedge of a `fov_deg` field of view of `radius`, apex at the origin, facing +x.
fn wedge_path(fov_deg: f64, radius: f64) -> String {
    if fov_deg >= 360.0 {
        return format!(
            "M {r} 0 A {r} {r} 0 1 1 -{r} 0 A {r} {r} 0 1 1 {r} 0 Z",
            r = num(radius)
        );
    }
    let half = fov_deg.to_radians() / 2.0;
    let (x, y) = (radius * half.cos(), radius * half.sin());
    let large = u8::from(fov_deg > 180.0);
    format!(
        "M 0 0 L {} {} A {r} {r} 0 {large} 1 {} {} Z",
        num(x),
        num(-y),
        num(x),
        num(y),
        r = num(radius)
    )
}

/// Each belief's predicted positions (k, x, y), per (human id, state index).
type Tracks = BTreeMap<(usize, usize), Vec<(u32, f64, f64)>>;

/// The animated SVG of `recording`.
pub fn animate_svg(recording: &Recording, opts: &AnimateOptions) -> Result<String> {
    let robot: Vec<&RecordRow> = recording.rows.iter().filter(|r| r.agent == ROBOT).collect();
    anyhow::ensure!(!robot.is_empty(), "the recording has no robot rows");
    let states = robot.len();
    // Step index of each recorded state (steps run 0, 1, … in a recording).
    let index: BTreeMap<u32, usize> = robot.iter().enumerate().map(|(i, r)| (r.step, i)).collect();
    let dt = if states > 1 {
        (robot[states - 1].time_s - robot[0].time_s) / (states - 1) as f64
    } else {
        0.25
    };
    anyhow::ensure!(
        dt.is_finite() && dt > 0.0,
        "the recording's times do not advance"
    );
    let dur = num(dt * states as f64).parse::<f64>().unwrap_or(dt);
    if let Some(k) = opts.frame {
        anyhow::ensure!(
            k < states,
            "frame {k} is past the episode's last step ({})",
            states - 1
        );
    }
    let tl = Timeline {
        dur_s: dur,
        frame: opts.frame,
    };

    // Scene bounds: every position, the goal and the wedge around the robot's path.
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for r in recording.rows.iter() {
        let pad = r.radius.max(if r.agent == BELIEF {
            BELIEF_RING_M
        } else {
            0.0
        });
        lo = (lo.0.min(r.x - pad), lo.1.min(r.y - pad));
        hi = (hi.0.max(r.x + pad), hi.1.max(r.y + pad));
    }
    let goal = (robot[0].goal_x, robot[0].goal_y);
    lo = (lo.0.min(goal.0 - 0.3), lo.1.min(goal.1 - 0.3));
    hi = (hi.0.max(goal.0 + 0.3), hi.1.max(goal.1 + 0.3));
    let (w, h) = (hi.0 - lo.0 + 1.0, hi.1 - lo.1 + 1.0);
    let (x0, y0) = (lo.0 - 0.5, -(hi.1 + 0.5));

    let mut svg = String::with_capacity(1 << 20);
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="{} {} {} {}" width="{}" height="{}">"#,
        num(x0),
        num(y0 - BAND_M),
        num(w),
        num(h + BAND_M),
        (w * 60.0).round(),
        ((h + BAND_M) * 60.0).round()
    );
    let _ = write!(
        svg,
        r#"<rect x="{}" y="{}" width="{}" height="{}" fill="white"/>"#,
        num(x0),
        num(y0 - BAND_M),
        num(w),
        num(h + BAND_M)
    );
    // The scene in world coordinates: y up.
    svg.push_str(r#"<g transform="scale(1 -1)">"#);
    let path: Vec<String> = robot
        .iter()
        .map(|r| format!("{},{}", num(r.x), num(r.y)))
        .collect();
    let _ = write!(
        svg,
        r##"<polyline points="{}" fill="none" stroke="#999" stroke-width="0.04" stroke-dasharray="0.1 0.08"/>"##,
        path.join(" ")
    );
    let _ = write!(
        svg,
        r#"<circle cx="{}" cy="{}" r="0.3" fill="{GOAL_FILL}" fill-opacity="0.8"/>"#,
        num(goal.0),
        num(goal.1)
    );

    // The FoV wedge follows the robot and its heading.
    let wedge_r = opts.range + robot[0].radius;
    svg.push_str("<g>");
    let translate: Vec<String> = robot
        .iter()
        .map(|r| format!("{} {}", num(r.x), num(r.y)))
        .collect();
    tl.animate_transform(&mut svg, "translate", &translate);
    svg.push_str("<g>");
    let rotate: Vec<String> = robot
        .iter()
        .map(|r| format!("{:.1}", r.heading.unwrap_or(0.0).to_degrees()))
        .collect();
    tl.animate_transform(&mut svg, "rotate", &rotate);
    let _ = write!(
        svg,
        r#"<path d="{}" fill="{WEDGE_FILL}" fill-opacity="0.6">"#,
        wedge_path(opts.fov_deg, wedge_r)
    );
    let fills: Vec<String> = robot
        .iter()
        .map(|r| if r.blind { BLIND_FILL } else { WEDGE_FILL }.to_string())
        .collect();
    tl.animate(&mut svg, "fill", &fills);
    svg.push_str("</path></g></g>");

    // Humans: one disc per slot; a slot's state is carried over a step it has no row for.
    let mut humans: BTreeMap<usize, Vec<Option<&RecordRow>>> = BTreeMap::new();
    for r in recording.rows.iter().filter(|r| r.agent == HUMAN) {
        if let Some(&i) = index.get(&r.step) {
            humans.entry(r.id).or_insert_with(|| vec![None; states])[i] = Some(r);
        }
    }
    for rows in humans.values() {
        let filled = carry(rows);
        let first = filled[0];
        let _ = write!(
            svg,
            r#"<circle cx="{}" cy="{}" r="{}" fill="{UNSEEN_FILL}">"#,
            num(first.x),
            num(first.y),
            num(first.radius)
        );
        tl.animate_position(&mut svg, &filled);
        if filled.iter().any(|r| r.radius != first.radius) {
            tl.animate(
                &mut svg,
                "r",
                &filled.iter().map(|r| num(r.radius)).collect::<Vec<_>>(),
            );
        }
        let fill: Vec<String> = filled
            .iter()
            .map(|r| {
                if r.detected == Some(true) {
                    DETECTED_FILL
                } else {
                    UNSEEN_FILL
                }
                .to_string()
            })
            .collect();
        tl.animate(&mut svg, "fill", &fill);
        svg.push_str("</circle>");
    }

    // Beliefs: one ring and one track per human id that is ever believed, shown while held.
    let mut beliefs: BTreeMap<usize, Vec<Option<&RecordRow>>> = BTreeMap::new();
    let mut tracks: Tracks = BTreeMap::new();
    for r in &recording.rows {
        let Some(&i) = index.get(&r.step) else {
            continue;
        };
        if r.agent == BELIEF {
            beliefs.entry(r.id).or_insert_with(|| vec![None; states])[i] = Some(r);
        } else if r.agent == BELIEF_TRACK {
            tracks
                .entry((r.id, i))
                .or_default()
                .push((r.k.unwrap_or(0), r.x, r.y));
        }
    }
    for (&id, rows) in &beliefs {
        let held: Vec<bool> = rows.iter().map(Option::is_some).collect();
        let filled = carry(rows);
        let opacity: Vec<String> = held
            .iter()
            .map(|&b| if b { "1" } else { "0" }.into())
            .collect();
        let _ = write!(
            svg,
            r#"<circle cx="{}" cy="{}" r="{BELIEF_RING_M}" fill="none" stroke="{BELIEF_STROKE}" stroke-width="0.06" opacity="0">"#,
            num(filled[0].x),
            num(filled[0].y)
        );
        tl.animate_position(&mut svg, &filled);
        tl.animate(&mut svg, "opacity", &opacity);
        svg.push_str("</circle>");
        // The predicted track from the believed position, k = 1 … K.
        let mut last = String::new();
        let points: Vec<String> = (0..states)
            .map(|i| {
                if let (Some(b), Some(track)) = (rows[i], tracks.get_mut(&(id, i))) {
                    track.sort_by_key(|p| p.0);
                    let mut pts = vec![format!("{},{}", num(b.x), num(b.y))];
                    pts.extend(track.iter().map(|p| format!("{},{}", num(p.1), num(p.2))));
                    last = pts.join(" ");
                }
                last.clone()
            })
            .collect();
        if points.iter().any(|p| !p.is_empty()) {
            let first = points
                .iter()
                .find(|p| !p.is_empty())
                .cloned()
                .unwrap_or_default();
            let points: Vec<String> = points
                .into_iter()
                .map(|p| if p.is_empty() { first.clone() } else { p })
                .collect();
            let _ = write!(
                svg,
                r#"<polyline points="{first}" fill="none" stroke="{BELIEF_STROKE}" stroke-width="0.04" stroke-dasharray="0.08 0.06" opacity="0">"#
            );
            tl.animate(&mut svg, "points", &points);
            tl.animate(&mut svg, "opacity", &opacity);
            svg.push_str("</polyline>");
        }
    }

    // The robot on top, ringed orange where the shield changed its command.
    let r0 = robot[0];
    let _ = write!(
        svg,
        r#"<circle cx="{}" cy="{}" r="{}" fill="{ROBOT_FILL}" stroke="black" stroke-width="0.05">"#,
        num(r0.x),
        num(r0.y),
        num(r0.radius)
    );
    tl.animate_position(&mut svg, &robot);
    if robot.iter().any(|r| r.shielded == Some(true)) {
        let stroke: Vec<String> = robot
            .iter()
            .map(|r| {
                if r.shielded == Some(true) {
                    SHIELDED_STROKE
                } else {
                    "black"
                }
                .into()
            })
            .collect();
        tl.animate(&mut svg, "stroke", &stroke);
    }
    svg.push_str("</circle></g>");

    // Title and time: one label per state, visible during its own step only.
    let text_y = y0 - BAND_M / 2.0;
    let _ = write!(
        svg,
        r#"<text x="{}" y="{}" font-family="sans-serif" font-size="0.4">{}</text>"#,
        num(x0 + 0.2),
        num(text_y - 0.05),
        xml_escape(&opts.title)
    );
    for (i, r) in robot.iter().enumerate() {
        let label = format!(
            "t = {:.2} s{}{}",
            r.time_s,
            if r.blind { " · blind" } else { "" },
            if r.shielded == Some(true) {
                " · shielded"
            } else {
                ""
            },
        );
        let (x, y) = (num(x0 + 0.2), num(text_y + 0.45));
        if let Some(k) = opts.frame {
            if k == i {
                let _ = write!(
                    svg,
                    r#"<text x="{x}" y="{y}" font-family="sans-serif" font-size="0.4">{label}</text>"#
                );
            }
            continue;
        }
        let (a, b) = (i as f64 / states as f64, (i + 1) as f64 / states as f64);
        let (values, key_times) = match (i == 0, i + 1 == states) {
            (true, true) => ("visible".to_string(), "0".to_string()),
            (true, false) => ("visible;hidden".into(), format!("0;{b:.5}")),
            (false, true) => ("hidden;visible".into(), format!("0;{a:.5}")),
            (false, false) => ("hidden;visible;hidden".into(), format!("0;{a:.5};{b:.5}")),
        };
        let _ = write!(
            svg,
            r#"<text x="{x}" y="{y}" font-family="sans-serif" font-size="0.4" visibility="{}">{label}<animate attributeName="visibility" dur="{dur}s" repeatCount="indefinite" calcMode="discrete" values="{values}" keyTimes="{key_times}"/></text>"#,
            if i == 0 { "visible" } else { "hidden" },
        );
    }
    svg.push_str("</svg>\n");
    Ok(svg)
}

/// Each state's row, the last known one carried over states without a row (before the first
/// row: the first row).
fn carry<'a>(rows: &[Option<&'a RecordRow>]) -> Vec<&'a RecordRow> {
    let first = rows
        .iter()
        .flatten()
        .next()
        .copied()
        .expect("an agent listed has at least one row");
    let mut last = first;
    rows.iter()
        .map(|r| {
            if let Some(r) = r {
                last = r;
            }
            last
        })
        .collect()
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Reads an episode recording (and the run's config.toml beside it for the FoV and range)
/// and writes its animated SVG to `out` (or the still of state `frame`).
pub fn animate_file(
    input: &Path,
    out: &Path,
    fov_override: Option<f64>,
    frame: Option<usize>,
) -> Result<()> {
    let recording = Recording::read_csv(input)?;
    let config = super::render::recording_config(input)?;
    let fov_deg = fov_override.unwrap_or(config.sensor.fov_deg);
    let name = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let opts = AnimateOptions {
        fov_deg,
        range: config.sensor.range,
        title: format!(
            "{name}: {} {}, FoV {fov_deg}°",
            config.policy.kind.name(),
            config.eval.scenario.label(&config)
        ),
        frame,
    };
    let svg = animate_svg(&recording, &opts)?;
    crate::files::write_atomic(out, svg.into_bytes())
        .with_context(|| format!("writing {}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `steps`-step episode: the robot drives along +x at 1 m/s, `humans` humans stand on
    /// a line above it (detected at even steps), human 0 believed at every third step, the
    /// sensor blind at steps 10–11 and the shield active at step 5.
    pub(crate) fn synthetic(steps: u32, humans: usize) -> Recording {
        let row = |step: u32, agent: &str, id: usize, x: f64, y: f64| RecordRow {
            step,
            time_s: 0.25 * f64::from(step),
            agent: agent.into(),
            id,
            generation: 0,
            x,
            y,
            vx: 0.0,
            vy: 0.0,
            radius: if agent == BELIEF || agent == BELIEF_TRACK {
                0.0
            } else {
                0.3
            },
            heading: (agent == ROBOT).then_some(0.0),
            detected: (agent != ROBOT).then_some(step.is_multiple_of(2) && agent == HUMAN),
            blind: (10..12).contains(&step),
            goal_x: 30.0,
            goal_y: 0.0,
            age: (agent == BELIEF).then_some(1),
            k: None,
            shielded: (agent == ROBOT).then_some(step == 5),
        };
        let mut rows = Vec::new();
        for s in 0..=steps {
            let x = 0.25 * f64::from(s) * 0.2;
            rows.push(row(s, ROBOT, 0, x, 0.0));
            for id in 0..humans {
                rows.push(row(s, HUMAN, id, id as f64 - 10.0, 3.0));
            }
            if s.is_multiple_of(3) {
                rows.push(row(s, BELIEF, 0, x + 1.0, -2.0));
                for k in 1..=5 {
                    let mut t = row(s, BELIEF_TRACK, 0, x + 1.0 + 0.2 * f64::from(k), -2.0);
                    t.k = Some(k);
                    rows.push(t);
                }
            }
        }
        Recording { rows }
    }

    fn options() -> AnimateOptions {
        AnimateOptions {
            fov_deg: 270.0,
            range: 5.0,
            title: "test <episode>".into(),
            frame: None,
        }
    }

    #[test]
    fn a_frame_is_the_animation_held_at_one_state() {
        let rec = synthetic(40, 3);
        let still = animate_svg(
            &rec,
            &AnimateOptions {
                frame: Some(5),
                ..options()
            },
        )
        .unwrap();
        assert!(
            still
                .split("values=\"")
                .skip(1)
                .all(|v| !v.split('"').next().unwrap().contains(';')),
            "one value per attribute"
        );
        assert_eq!(
            still.matches("<text").count(),
            2,
            "title and the one time label"
        );
        assert!(still.contains("t = 1.25 s · shielded"));
        assert!(still.contains(&format!(r#"values="{SHIELDED_STROKE}""#)));
        let err = animate_svg(
            &rec,
            &AnimateOptions {
                frame: Some(41),
                ..options()
            },
        )
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("past the episode's last step (40)"),
            "{err}"
        );
    }

    #[test]
    fn every_agent_steps_through_each_recorded_state_once_per_loop() {
        let svg = animate_svg(&synthetic(40, 3), &options()).unwrap();
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        assert!(!svg.contains("<script"), "no script");
        // 41 states of 0.25 s: the loop lasts 10.25 s and each animation lists 41 values.
        let robot_cx = svg
            .split(&format!(r#"fill="{ROBOT_FILL}""#))
            .nth(1)
            .unwrap()
            .split(r#"attributeName="cx""#)
            .nth(1)
            .unwrap();
        assert!(robot_cx.contains(r#"dur="10.25s""#));
        let values = robot_cx
            .split("values=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap();
        assert_eq!(values.split(';').count(), 41);
        assert_eq!(values.split(';').nth(40), Some("2.00"));
        // Three human discs, one belief ring and its track, 41 time labels, the blink and
        // the shielded step.
        assert_eq!(svg.matches(&format!(r#"fill="{UNSEEN_FILL}">"#)).count(), 3);
        assert_eq!(
            svg.matches(&format!(r#"stroke="{BELIEF_STROKE}""#)).count(),
            2
        );
        assert_eq!(svg.matches("<text").count(), 42);
        assert!(svg.contains(BLIND_FILL) && svg.contains("· blind"));
        assert!(svg.contains(SHIELDED_STROKE) && svg.contains("· shielded"));
        assert!(svg.contains("test &lt;episode&gt;"));
    }

    #[test]
    fn a_500_step_episode_with_twenty_humans_stays_under_two_megabytes() {
        let svg = animate_svg(&synthetic(500, 20), &options()).unwrap();
        assert!(svg.len() < 2_000_000, "{} bytes", svg.len());
    }

    #[test]
    fn the_wedge_opens_to_the_field_of_view() {
        assert!(
            wedge_path(90.0, 2.0).starts_with("M 0 0 L 1.41 -1.41 A 2.00 2.00 0 0 1 1.41 1.41")
        );
        assert!(
            wedge_path(270.0, 2.0).contains(" 0 1 1 "),
            "large arc beyond 180°"
        );
        assert!(
            !wedge_path(360.0, 2.0).contains("M 0 0"),
            "a full disc has no apex"
        );
    }

    #[test]
    fn an_empty_recording_is_an_error() {
        let err = animate_svg(&Recording::default(), &options()).unwrap_err();
        assert!(err.to_string().contains("no robot rows"));
    }
}
