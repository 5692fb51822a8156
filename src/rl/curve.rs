//! The learning curve of a training folder as an SVG: success, collision and timeout rates of
//! the recent training episodes (stochastic actions) against environment steps, and the
//! validation success rate (mean action, validation seeds, full crowd) where it was measured,
//! with the stages of a crowd curriculum marked (a dashed line at each stage's end).

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;
use serde::Deserialize;

use crate::config::{Config, CurriculumStage};

/// Draws the learning curve of the training folder `dir`, run with `config`, into
/// `dir/learning_curve.svg` (what `bnbrl train` rewrites at every checkpoint and `bnbrl plot
/// --run DIR` redraws).
pub fn write_run_curve(dir: &Path, config: &Config) -> Result<()> {
    let curriculum = if config.train.curriculum.is_empty() {
        String::new()
    } else {
        ", crowd curriculum".to_string()
    };
    let title = format!(
        "{} (FoV {}°, {} humans{curriculum}): learning curve",
        config.policy.kind.name(),
        config.sensor.fov_deg,
        config.sim.human_count
    );
    // The full crowd after the last stage, labelled like the stages.
    let mut stages = config.train.curriculum.clone();
    if !stages.is_empty() {
        stages.push(CurriculumStage {
            humans: config.sim.human_count,
            until_step: usize::MAX,
        });
    }
    write_learning_curve(dir, &dir.join("learning_curve.svg"), &title, &stages)
}

#[derive(Debug, Deserialize)]
struct ProgressPoint {
    global_step: f64,
    success_rate: f64,
    collision_rate: f64,
    timeout_rate: f64,
}

#[derive(Debug, Deserialize)]
struct ValidationPoint {
    global_step: f64,
    success_rate: f64,
}

fn read<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    r.deserialize()
        .map(|row| row.with_context(|| format!("{} has a malformed row", path.display())))
        .collect()
}

/// Draws `progress.csv` (and `validation.csv` when present) of `dir` into `out`, marking the
/// ends of the `curriculum` stages (each labelled with its crowd size).
pub fn write_learning_curve(
    dir: &Path,
    out: &Path,
    title: &str,
    curriculum: &[CurriculumStage],
) -> Result<()> {
    let progress: Vec<ProgressPoint> = read(&dir.join("progress.csv"))?;
    let validation: Vec<ValidationPoint> = read(&dir.join("validation.csv"))?;
    anyhow::ensure!(
        !progress.is_empty(),
        "{} has no progress rows to plot",
        dir.display()
    );
    let max_step = progress
        .iter()
        .map(|p| p.global_step)
        .fold(1.0f64, f64::max);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<std::io::Error>| anyhow::anyhow!("drawing: {e}");
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..max_step, 0.0..1.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .y_desc("rate (last 100 training episodes)")
            .x_label_formatter(&|x| format!("{:.2e}", x))
            .draw()
            .map_err(err)?;
        let mut stage_start = 0.0;
        for stage in curriculum {
            let end = stage.until_step as f64;
            if stage_start >= max_step {
                break;
            }
            let grey = RGBColor(150, 150, 150);
            if end < max_step {
                // Dashed: 20 dashes, each half of its 0.05 slot of the unit-height axis.
                chart
                    .draw_series((0..20).map(|i| {
                        let y = f64::from(i) * 0.05;
                        PathElement::new(vec![(end, y), (end, y + 0.025)], grey)
                    }))
                    .map_err(err)?;
            }
            let middle = 0.5 * (stage_start + end.min(max_step));
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{} humans", stage.humans),
                    (middle, 0.98),
                    ("sans-serif", 12).into_font().color(&grey),
                )))
                .map_err(err)?;
            stage_start = end;
        }
        let finite = |v: f64| v.is_finite();
        type Column = fn(&ProgressPoint) -> f64;
        let series: [(&str, RGBColor, Column); 3] = [
            ("success", RGBColor(0, 130, 60), |p| p.success_rate),
            ("collision", RGBColor(200, 30, 30), |p| p.collision_rate),
            ("timeout", RGBColor(120, 120, 120), |p| p.timeout_rate),
        ];
        for (label, color, f) in series {
            chart
                .draw_series(LineSeries::new(
                    progress
                        .iter()
                        .filter(|p| finite(f(p)))
                        .map(|p| (p.global_step, f(p))),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        }
        if !validation.is_empty() {
            let blue = RGBColor(30, 80, 200);
            chart
                .draw_series(
                    validation
                        .iter()
                        .map(|v| Circle::new((v.global_step, v.success_rate), 4, blue.filled())),
                )
                .map_err(err)?
                .label("validation success (mean action, full crowd)")
                .legend(move |(x, y)| Circle::new((x + 9, y), 4, blue.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::MiddleRight)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    crate::files::write_atomic(out, svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The points of every `<polyline>` of `svg` stroked in `colour` (`#RRGGBB`), in pixels.
    fn polylines(svg: &str, colour: &str) -> Vec<Vec<(f64, f64)>> {
        svg.split("<polyline")
            .skip(1)
            .filter(|p| p.contains(&format!("stroke=\"{colour}\"")))
            .map(|p| {
                let points = p
                    .split("points=\"")
                    .nth(1)
                    .unwrap()
                    .split('"')
                    .next()
                    .unwrap();
                points
                    .split_whitespace()
                    .map(|xy| {
                        let (x, y) = xy.split_once(',').unwrap();
                        (x.parse().unwrap(), y.parse().unwrap())
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn curve_draws_every_series_where_its_data_are_and_rejects_an_empty_log() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("curve.svg");
        assert!(write_learning_curve(dir.path(), &out, "t", &[]).is_err());
        std::fs::write(
            dir.path().join("progress.csv"),
            "update,global_step,success_rate,collision_rate,timeout_rate\n\
             1,480,NaN,NaN,NaN\n2,960,0.25,0.5,0.25\n3,1440,0.5,0.25,0.25\n\
             4,1920,0.75,0.25,0.0\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("validation.csv"),
            "update,global_step,success_rate\n2,960,0.4\n",
        )
        .unwrap();
        write_learning_curve(dir.path(), &out, "t", &[]).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        // The success line (green): its three finite points (the NaN of update 1 left out),
        // equally spaced in steps, rising by equal steps of 0.25.
        let lines = polylines(&svg, "#00823C");
        let success = lines
            .iter()
            .find(|l| l.len() == 3)
            .unwrap_or_else(|| panic!("{lines:?}"));
        let [(x0, y0), (x1, y1), (x2, y2)] = [success[0], success[1], success[2]];
        assert!((x1 - x0 - (x2 - x1)).abs() <= 1.0 && x1 > x0, "{success:?}");
        assert!(y1 < y0 && (y0 - y1 - (y1 - y2)).abs() <= 1.0, "{success:?}");
        // One unit of rate is 4 steps of 0.25: the pixels per unit, for the other series.
        let per_unit = (y0 - y2) / 0.5;
        // Collision (red) falls from 0.5 to 0.25 and stays; timeout (grey) ends at 0.
        let collision = polylines(&svg, "#C81E1E");
        let collision = collision.iter().find(|l| l.len() == 3).unwrap();
        assert!(
            (collision[0].1 - (y0 - 0.25 * per_unit)).abs() <= 1.0,
            "{collision:?}"
        );
        assert!((collision[1].1 - y0).abs() <= 1.0 && (collision[2].1 - y0).abs() <= 1.0);
        let timeout = polylines(&svg, "#787878");
        let timeout = timeout.iter().find(|l| l.len() == 3).unwrap();
        assert!(
            (timeout[2].1 - (y0 + 0.25 * per_unit)).abs() <= 1.0,
            "{timeout:?}"
        );
        // The validation point: at step 960 and SR 0.4.
        // The first blue circle is the data point; the legend's is drawn after the series.
        let circle = svg
            .split("<circle")
            .find(|c| c.contains("fill=\"#1E50C8\""))
            .expect("a validation circle");
        let attr = |name: &str| -> f64 {
            circle
                .split(&format!("{name}=\""))
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .parse()
                .unwrap()
        };
        assert!((attr("cx") - x0).abs() <= 1.0, "{circle}");
        assert!(
            (attr("cy") - (y0 - 0.15 * per_unit)).abs() <= 1.0,
            "{circle}"
        );
        for label in ["success", "collision", "timeout", "validation"] {
            assert!(svg.contains(label), "{label}");
        }
        assert!(!svg.contains("humans"), "no curriculum, no stage labels");
        let stages = [
            CurriculumStage {
                humans: 0,
                until_step: 700,
            },
            CurriculumStage {
                humans: 7,
                until_step: 5000,
            },
        ];
        write_learning_curve(dir.path(), &out, "t", &stages).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(
            svg.contains("0 humans") && svg.contains("7 humans"),
            "stage labels"
        );
    }
}
