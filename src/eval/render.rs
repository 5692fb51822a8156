//! Draws one recorded episode as an SVG (the seed's Fig. 3 kind): the robot's path and goal,
//! every human's path, and at chosen instants the robot, the humans (filled when detected),
//! the sensor's field-of-view wedge and — for belief-aided policies — every belief: a purple
//! ring at the believed position labelled with its age in steps, and its predicted track.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

use crate::eval::record::{BELIEF, BELIEF_TRACK, HUMAN, ROBOT, RecordRow, Recording};

/// What to draw besides the paths.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// Steps at which to draw agents and the FoV wedge; empty picks four evenly spaced ones.
    pub instants: Vec<u32>,
    pub fov_deg: f64,
    /// Sensor range, edge to edge (m); the wedge is drawn to range + robot radius.
    pub range: f64,
    pub title: String,
}

const WIDTH_PX: u32 = 900;
const DISC_SEGMENTS: usize = 40;

fn disc(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..DISC_SEGMENTS)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / DISC_SEGMENTS as f64;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

fn wedge(cx: f64, cy: f64, heading: f64, fov_deg: f64, r: f64) -> Vec<(f64, f64)> {
    let half = fov_deg.to_radians() / 2.0;
    let mut pts = Vec::with_capacity(DISC_SEGMENTS + 2);
    if fov_deg < 360.0 {
        pts.push((cx, cy));
    }
    for k in 0..=DISC_SEGMENTS {
        let a = heading - half + 2.0 * half * k as f64 / DISC_SEGMENTS as f64;
        pts.push((cx + r * a.cos(), cy + r * a.sin()));
    }
    pts
}

/// Evenly spaced instants over `[0, last]`.
pub fn default_instants(last: u32, count: u32) -> Vec<u32> {
    if last == 0 {
        return vec![0];
    }
    let mut v: Vec<u32> = (0..count).map(|k| k * last / (count - 1).max(1)).collect();
    v.dedup();
    v
}

pub fn render_svg(recording: &Recording, opts: &RenderOptions, out: &Path) -> Result<()> {
    let robot: Vec<&RecordRow> = recording.rows.iter().filter(|r| r.agent == ROBOT).collect();
    anyhow::ensure!(!robot.is_empty(), "the recording has no robot rows");
    let last_step = robot.last().map_or(0, |r| r.step);
    let instants = if opts.instants.is_empty() {
        default_instants(last_step, 4)
    } else {
        opts.instants.clone()
    };
    if let Some(bad) = instants.iter().find(|s| **s > last_step) {
        anyhow::bail!("--at {bad} is past the episode's last step ({last_step})");
    }

    // Paths per human person (slot and generation), in step order.
    let mut paths: BTreeMap<(usize, u32), Vec<(f64, f64)>> = BTreeMap::new();
    for r in recording.rows.iter().filter(|r| r.agent == HUMAN) {
        paths
            .entry((r.id, r.generation))
            .or_default()
            .push((r.x, r.y));
    }

    // A square view around everything, so distances look as they are.
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for r in recording.rows.iter().filter(|r| r.agent != BELIEF_TRACK) {
        lo = (lo.0.min(r.x - r.radius), lo.1.min(r.y - r.radius));
        hi = (hi.0.max(r.x + r.radius), hi.1.max(r.y + r.radius));
    }
    let goal = (robot[0].goal_x, robot[0].goal_y);
    lo = (lo.0.min(goal.0), lo.1.min(goal.1));
    hi = (hi.0.max(goal.0), hi.1.max(goal.1));
    let half = ((hi.0 - lo.0).max(hi.1 - lo.1) / 2.0 + 0.5).max(1.0);
    let centre = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let x_range = (centre.0 - half)..(centre.0 + half);
    let y_range = (centre.1 - half)..(centre.1 + half);

    let root = SVGBackend::new(out, (WIDTH_PX, WIDTH_PX + 40)).into_drawing_area();
    let draw_err =
        |e: DrawingAreaErrorKind<std::io::Error>| anyhow::anyhow!("drawing {}: {e}", out.display());
    root.fill(&WHITE).map_err(draw_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(&opts.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(46)
        .build_cartesian_2d(x_range, y_range)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(draw_err)?;

    // FoV wedges first, under everything else.
    let wedge_radius = opts.range + robot[0].radius;
    for &s in &instants {
        let r = robot
            .iter()
            .find(|r| r.step == s)
            .expect("instant within the episode");
        if r.blind || opts.fov_deg <= 0.0 {
            continue;
        }
        let heading = r.heading.unwrap_or(0.0);
        chart
            .draw_series(std::iter::once(Polygon::new(
                wedge(r.x, r.y, heading, opts.fov_deg, wedge_radius),
                RGBColor(255, 200, 0).mix(0.18).filled(),
            )))
            .map_err(draw_err)?;
    }

    for (k, path) in paths.values().enumerate() {
        let colour = Palette99::pick(k).mix(0.55);
        chart
            .draw_series(LineSeries::new(
                path.iter().copied(),
                colour.stroke_width(1),
            ))
            .map_err(draw_err)?;
    }

    let robot_colour = RGBColor(20, 80, 200);
    chart
        .draw_series(LineSeries::new(
            robot.iter().map(|r| (r.x, r.y)),
            robot_colour.stroke_width(3),
        ))
        .map_err(draw_err)?
        .label("robot")
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], robot_colour.stroke_width(3))
        });

    // Where the safety shield changed the command: a dot on the path at that state.
    let shield_colour = RGBColor(240, 140, 0);
    let shielded: Vec<(f64, f64)> = robot
        .iter()
        .filter(|r| r.shielded == Some(true))
        .map(|r| (r.x, r.y))
        .collect();
    if !shielded.is_empty() {
        chart
            .draw_series(
                shielded
                    .iter()
                    .map(|&p| Circle::new(p, 3, shield_colour.filled())),
            )
            .map_err(draw_err)?
            .label("shielded step")
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, shield_colour.filled()));
    }

    for (k, &s) in instants.iter().enumerate() {
        // Later instants are drawn more opaque, so the eye can order the snapshots in time.
        let fade = 0.25 + 0.75 * k as f64 / (instants.len().max(2) - 1) as f64;
        for h in recording
            .rows
            .iter()
            .filter(|r| r.agent == HUMAN && r.step == s)
        {
            let detected = h.detected.unwrap_or(false);
            let style = if detected {
                RGBColor(210, 40, 40).mix(0.85 * fade).filled()
            } else {
                RGBColor(120, 120, 120).mix(0.45 * fade).filled()
            };
            chart
                .draw_series(std::iter::once(Polygon::new(
                    disc(h.x, h.y, h.radius),
                    style,
                )))
                .map_err(draw_err)?;
        }
        draw_beliefs(&mut chart, recording, s, fade).map_err(draw_err)?;
        let r = robot
            .iter()
            .find(|r| r.step == s)
            .expect("instant within the episode");
        chart
            .draw_series(std::iter::once(Polygon::new(
                disc(r.x, r.y, r.radius),
                robot_colour.mix(0.3 + 0.7 * fade).filled(),
            )))
            .map_err(draw_err)?;
        let heading = r.heading.unwrap_or(0.0);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![
                    (r.x, r.y),
                    (r.x + 0.6 * heading.cos(), r.y + 0.6 * heading.sin()),
                ],
                BLACK.stroke_width(2),
            )))
            .map_err(draw_err)?;
        let label = if r.blind {
            format!("t={:.2}s (blind)", r.time_s)
        } else {
            format!("t={:.2}s", r.time_s)
        };
        chart
            .draw_series(std::iter::once(Text::new(
                label,
                (r.x + 0.35, r.y + 0.35),
                ("sans-serif", 13),
            )))
            .map_err(draw_err)?;
    }

    chart
        .draw_series(std::iter::once(Cross::new(
            goal,
            9,
            RGBColor(0, 150, 60).stroke_width(3),
        )))
        .map_err(draw_err)?
        .label("goal")
        .legend(|(x, y)| Cross::new((x + 10, y), 6, RGBColor(0, 150, 60).stroke_width(3)));
    chart
        .draw_series(std::iter::once(Circle::new((0.0, 0.0), 0, WHITE)))
        .map_err(draw_err)?
        .label("human: detected / not detected")
        .legend(|(x, y)| {
            EmptyElement::at((x, y))
                + Circle::new((5, 0), 5, RGBColor(210, 40, 40).filled())
                + Circle::new((17, 0), 5, RGBColor(120, 120, 120).mix(0.5).filled())
        });
    if recording.rows.iter().any(|r| r.agent == BELIEF) {
        chart
            .draw_series(std::iter::once(Circle::new((0.0, 0.0), 0, WHITE)))
            .map_err(draw_err)?
            .label("belief (age in steps) and its predicted track")
            .legend(|(x, y)| {
                EmptyElement::at((x, y))
                    + Circle::new((5, 0), 5, BELIEF_COLOUR.stroke_width(2))
                    + PathElement::new(vec![(10, 0), (22, 0)], BELIEF_COLOUR.stroke_width(1))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)?;
    Ok(())
}

const BELIEF_COLOUR: RGBColor = RGBColor(130, 40, 180);
/// Believed humans are drawn with the smallest human radius (m): their size is not known.
const BELIEF_RADIUS: f64 = 0.3;

/// The beliefs held at `step`: a ring at each believed position with its age, and the track.
fn draw_beliefs<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    recording: &Recording,
    step: u32,
    fade: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let colour = BELIEF_COLOUR.mix(0.35 + 0.65 * fade);
    for b in recording
        .rows
        .iter()
        .filter(|r| r.agent == BELIEF && r.step == step)
    {
        let mut ring = disc(b.x, b.y, BELIEF_RADIUS);
        ring.push(ring[0]);
        chart.draw_series(std::iter::once(PathElement::new(
            ring,
            colour.stroke_width(2),
        )))?;
        let track = std::iter::once((b.x, b.y)).chain(
            recording
                .rows
                .iter()
                .filter(|r| r.agent == BELIEF_TRACK && r.step == step && r.id == b.id)
                .map(|r| (r.x, r.y)),
        );
        chart.draw_series(LineSeries::new(track, colour.stroke_width(1)))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{}", b.age.unwrap_or(0)),
            (b.x + 0.3, b.y - 0.1),
            ("sans-serif", 11).into_font().color(&BELIEF_COLOUR),
        )))?;
    }
    Ok(())
}

/// Reads a recording and renders it, taking FoV and range from the run's `config.toml` beside
/// it when present (`fov_override` wins).
/// The config.toml `eval --record` saved beside an episode recording, or the defaults when
/// there is none.
pub(crate) fn recording_config(input: &Path) -> Result<crate::config::Config> {
    let config_path = input.parent().unwrap_or(Path::new(".")).join("config.toml");
    if config_path.exists() {
        crate::config::Config::load(&config_path)
            .with_context(|| format!("reading the run's config {}", config_path.display()))
    } else {
        Ok(crate::config::Config::default())
    }
}

pub fn render_file(
    input: &Path,
    out: &Path,
    instants: Vec<u32>,
    fov_override: Option<f64>,
) -> Result<()> {
    let recording = Recording::read_csv(input)?;
    let config = recording_config(input)?;
    let fov_deg = fov_override.unwrap_or(config.sensor.fov_deg);
    let name = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let last = recording.rows.last().map_or(0.0, |r| r.time_s);
    let opts = RenderOptions {
        instants,
        fov_deg,
        range: config.sensor.range,
        title: format!(
            "{name}: {} {}, FoV {fov_deg}°, {last:.2} s",
            config.policy.kind.name(),
            config.eval.scenario.label(&config)
        ),
    };
    render_svg(&recording, &opts, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_instants_span_the_episode() {
        assert_eq!(default_instants(90, 4), vec![0, 30, 60, 90]);
        assert_eq!(default_instants(2, 4), vec![0, 1, 2]);
        assert_eq!(default_instants(0, 4), vec![0]);
    }

    #[test]
    fn wedge_spans_the_field_of_view() {
        let w = wedge(0.0, 0.0, 0.0, 90.0, 2.0);
        assert_eq!(w[0], (0.0, 0.0));
        let first = w[1];
        let last = *w.last().unwrap();
        assert!((first.1.atan2(first.0) + std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!((last.1.atan2(last.0) - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    }

    #[test]
    fn beliefs_are_drawn_with_their_age_and_track() {
        use crate::eval::record::RecordRow;
        let row = |agent: &str, x: f64, age: Option<u32>, k: Option<u32>| RecordRow {
            step: 0,
            time_s: 0.0,
            agent: agent.into(),
            id: 2,
            generation: 0,
            x,
            y: 1.0,
            vx: 0.0,
            vy: 0.0,
            radius: if agent == ROBOT { 0.3 } else { 0.0 },
            heading: (agent == ROBOT).then_some(0.0),
            detected: None,
            blind: false,
            goal_x: 4.0,
            goal_y: 0.0,
            age,
            k,
            shielded: None,
        };
        let mut rec = Recording {
            rows: vec![row(ROBOT, 0.0, None, None), row(BELIEF, 2.0, Some(7), None)],
        };
        for k in 1..=5 {
            rec.rows.push(row(
                BELIEF_TRACK,
                2.0 + 0.1 * f64::from(k),
                Some(7),
                Some(k),
            ));
        }
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("b.svg");
        let opts = RenderOptions {
            instants: vec![0],
            fov_deg: 270.0,
            range: 5.0,
            title: "t".into(),
        };
        render_svg(&rec, &opts, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.contains("belief (age in steps)"), "legend");
        assert!(
            svg.contains("fill=\"#8228B4\">\n7\n</text>"),
            "the age label"
        );
        // Without belief rows there is no belief legend.
        rec.rows.truncate(1);
        render_svg(&rec, &opts, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(!svg.contains("belief"));
        assert!(!svg.contains("shielded step"));
        // A state whose command the shield changed gets a dot and a legend entry.
        rec.rows[0].shielded = Some(true);
        render_svg(&rec, &opts, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.contains("shielded step"), "legend");
        assert!(svg.contains("fill=\"#F08C00\""), "the dot");
    }
}
