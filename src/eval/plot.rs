//! Figures from evaluation CSVs (`bnbrl plot`): the FoV sweep — SR, NT, PL and ITR against
//! FoV, one line per policy, with the paper's SR (SPEC §9, seed Fig. 2) dashed in the SR
//! panel — and the blink comparison — SR without and with blink per policy, beside the
//! paper's blink SR (seed Table I).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::metrics::EvalRow;
use super::paper;

/// Reads an evaluation CSV (the columns of [`super::metrics::CSV_HEADER`]).
pub fn read_rows(path: &Path) -> Result<Vec<EvalRow>> {
    let mut r = csv::Reader::from_path(path)
        .with_context(|| format!("cannot read evaluation CSV {}", path.display()))?;
    let rows = r
        .deserialize()
        .collect::<Result<Vec<EvalRow>, _>>()
        .with_context(|| {
            format!(
                "{} is not an evaluation CSV written by `bnbrl eval --csv`",
                path.display()
            )
        })?;
    anyhow::ensure!(!rows.is_empty(), "{} has no rows", path.display());
    Ok(rows)
}

/// Reads the rows of several evaluation CSVs into one figure's rows. A figure draws one point
/// per (policy, scenario, FoV), so a second row of the same one — two sweeps of the same
/// policy, or a CSV appended twice — is an error naming both files instead of a zigzag line.
pub fn read_row_files(paths: &[std::path::PathBuf]) -> Result<Vec<EvalRow>> {
    let mut rows: Vec<EvalRow> = Vec::new();
    let mut first_seen: BTreeMap<(String, String, u64), &Path> = BTreeMap::new();
    for path in paths {
        for row in read_rows(path)? {
            let key = (
                row.policy.clone(),
                row.scenario.clone(),
                row.fov_deg.to_bits(),
            );
            if let Some(earlier) = first_seen.insert(key, path) {
                anyhow::bail!(
                    "{} and {} both hold a `{}` {} row at FoV {}°: a figure draws one point per \
                     policy, scenario and FoV (plot two models of one policy into separate figures)",
                    earlier.display(),
                    path.display(),
                    row.policy,
                    row.scenario,
                    row.fov_deg
                );
            }
            rows.push(row);
        }
    }
    Ok(rows)
}

/// Policies in the order of the paper's tables, then any others alphabetically.
pub(super) fn policy_order(rows: &[&EvalRow]) -> Vec<String> {
    let mut names: Vec<String> = rows.iter().map(|r| r.policy.clone()).collect();
    names.sort();
    names.dedup();
    let rank = |p: &str| {
        crate::config::PolicyKind::ALL
            .iter()
            .position(|k| k.name() == p)
            .unwrap_or(usize::MAX)
    };
    names.sort_by_key(|p| (rank(p), p.clone()));
    names
}

pub(super) fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(90, 90, 90),
        RGBColor(150, 100, 40),
        RGBColor(30, 110, 200),
        RGBColor(0, 150, 120),
        RGBColor(230, 130, 0),
        RGBColor(200, 30, 60),
        RGBColor(120, 60, 170),
        RGBColor(0, 0, 0),
    ];
    C[i % C.len()]
}

type Metric = fn(&EvalRow) -> Option<f64>;

/// Draws the FoV sweep of the standard-scenario rows of `rows` into `out` (SVG).
pub fn plot_sweep(rows: &[EvalRow], out: &Path) -> Result<()> {
    let standard: Vec<&EvalRow> = rows.iter().filter(|r| r.scenario == "standard").collect();
    anyhow::ensure!(
        !standard.is_empty(),
        "the sweep CSV has no standard-scenario rows"
    );
    let policies = policy_order(&standard);
    let panels: [(&str, Metric); 4] = [
        ("SR (%)", |r| Some(r.sr_pct)),
        ("NT (s)", |r| r.nt_s),
        ("PL (m)", |r| r.pl_m),
        ("ITR (%)", |r| Some(r.itr_pct)),
    ];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 900)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<std::io::Error>| anyhow::anyhow!("drawing: {e}");
        root.fill(&WHITE).map_err(err)?;
        let root = root
            .titled(
                "FoV sweep: ours (solid; bars: SR's 95 % interval) and the paper's SR (dashed)",
                ("sans-serif", 20),
            )
            .map_err(err)?;
        for (area, (name, metric)) in root.split_evenly((2, 2)).iter().zip(panels) {
            draw_panel(
                area,
                name,
                metric,
                &standard,
                &policies,
                name.starts_with("SR"),
            )
            .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    crate::files::write_atomic(out, svg)
}

/// An I-beam at `x` from the row's SR interval bottom to its top, caps `half_cap` wide (x
/// units); none for a zero-width interval (nothing to show).
pub(super) fn interval_bar(
    x: f64,
    half_cap: f64,
    r: &EvalRow,
    c: RGBColor,
) -> Option<PathElement<(f64, f64)>> {
    let (lo, hi) = (r.sr_ci_low_pct, r.sr_ci_high_pct);
    (hi > lo).then(|| {
        PathElement::new(
            vec![
                (x - half_cap, lo),
                (x + half_cap, lo),
                (x, lo),
                (x, hi),
                (x - half_cap, hi),
                (x + half_cap, hi),
            ],
            c.stroke_width(1),
        )
    })
}

fn draw_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    name: &str,
    metric: Metric,
    rows: &[&EvalRow],
    policies: &[String],
    with_paper: bool,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    let mut top = rows.iter().filter_map(|r| metric(r)).fold(0.0f64, f64::max);
    if with_paper {
        top = 100.0;
    }
    let top = (top * 1.1).max(1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(name, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(34)
        .y_label_area_size(44)
        .build_cartesian_2d(110.0..280.0, 0.0..top)?;
    chart
        .configure_mesh()
        .x_desc("FoV (°)")
        .x_labels(8)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (i, p) in policies.iter().enumerate() {
        let c = colour(i);
        let mut pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| &r.policy == p)
            .filter_map(|r| metric(r).map(|v| (r.fov_deg, v)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
            .label(p.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart.draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 3, c.filled())))?;
        if with_paper {
            // The SR's 95 % Wilson interval of every row: how far apart two lines must be.
            chart.draw_series(
                rows.iter()
                    .filter(|r| &r.policy == p)
                    .filter_map(|r| interval_bar(r.fov_deg, 1.5, r, c)),
            )?;
            let paper_pts: Vec<(f64, f64)> = paper::FOVS
                .iter()
                .filter_map(|&f| paper::sr_at_fov(p, f).map(|v| (f, v)))
                .collect();
            chart.draw_series(DashedLineSeries::new(
                paper_pts,
                5,
                4,
                c.mix(0.7).stroke_width(1),
            ))?;
        }
    }
    // SR falls with the FoV (the upper left is free); the other panels start at 0.
    let corner = if with_paper {
        SeriesLabelPosition::UpperLeft
    } else {
        SeriesLabelPosition::LowerRight
    };
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(corner)
        .label_font(("sans-serif", 11))
        .draw()?;
    Ok(())
}

/// The chart of the bar figures: one category per label on x (labelled at its middle, spanning
/// [i, i + 1)), SR 0–100 % on y, its mesh drawn. `headroom_pct` extends y above 100 % without
/// labels there: room for a legend where bars near 100 % fill every corner.
pub(super) fn sr_by_category<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: String,
    labels: Vec<String>,
    headroom_pct: f64,
) -> Result<
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    DrawingAreaErrorKind<std::io::Error>,
> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 17))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..labels.len() as f64, 0.0..100.0 + headroom_pct)?;
    let count = labels.len();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_labels(count * 2 + 1)
        .x_label_formatter(&move |x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 0.26 && i < labels.len() {
                labels[i].clone()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|y| {
            if *y <= 100.0 + 1e-9 {
                format!("{y:.1}")
            } else {
                String::new()
            }
        })
        .y_desc("SR (%)")
        .draw()?;
    Ok(chart)
}

/// Draws the blink comparison of `rows` (blink rows with their Δ against standard) into `out`:
/// per policy, SR without blink, SR with blink, and the paper's blink SR.
pub fn plot_blink(rows: &[EvalRow], out: &Path) -> Result<()> {
    let blink: Vec<&EvalRow> = rows.iter().filter(|r| r.scenario == "blink").collect();
    anyhow::ensure!(!blink.is_empty(), "the blink CSV has no blink rows");
    let policies = policy_order(&blink);
    // (standard SR, blink row) per policy: standard = blink − Δ.
    let mut bars: BTreeMap<&str, (f64, &EvalRow)> = BTreeMap::new();
    for r in &blink {
        let standard = r.delta_sr_pct.map_or(f64::NAN, |d| r.sr_pct - d);
        bars.insert(r.policy.as_str(), (standard, r));
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 560)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<std::io::Error>| anyhow::anyhow!("drawing: {e}");
        root.fill(&WHITE).map_err(err)?;
        let fov = blink[0].fov_deg;
        let mut chart = sr_by_category(
            &root,
            format!(
                "Blink scenario at FoV {fov}°: SR without / with blink, and the paper's blink SR"
            ),
            policies.clone(),
            0.0,
        )
        .map_err(err)?;
        let without = RGBColor(120, 150, 200);
        let with = RGBColor(30, 60, 160);
        let red = RGBColor(200, 30, 60);
        let mut standard_bars = Vec::new();
        let mut blink_bars = Vec::new();
        let mut paper_marks = Vec::new();
        let mut blink_intervals = Vec::new();
        for (i, p) in policies.iter().enumerate() {
            let x = i as f64;
            let (s, row) = bars[p.as_str()];
            let b = row.sr_pct;
            if s.is_finite() {
                standard_bars.push(Rectangle::new(
                    [(x + 0.15, 0.0), (x + 0.48, s)],
                    without.filled(),
                ));
            }
            blink_bars.push(Rectangle::new(
                [(x + 0.52, 0.0), (x + 0.85, b)],
                with.filled(),
            ));
            blink_intervals.extend(interval_bar(x + 0.685, 0.05, row, BLACK));
            if let Some(pb) = paper::blink(p) {
                paper_marks.push(TriangleMarker::new((x + 0.68, pb.sr_pct), 6, red.filled()));
            }
        }
        chart
            .draw_series(standard_bars)
            .map_err(err)?
            .label("standard")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], without.filled()));
        chart
            .draw_series(blink_bars)
            .map_err(err)?
            .label("blink")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], with.filled()));
        chart.draw_series(blink_intervals).map_err(err)?;
        chart
            .draw_series(paper_marks)
            .map_err(err)?
            .label("paper, blink")
            .legend(move |(x, y)| TriangleMarker::new((x + 7, y), 6, red.filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    crate::files::write_atomic(out, svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::metrics::CSV_HEADER;

    /// A rows CSV of `body`, whose lines stop at `seed_sr_pct`: the (empty) shield and
    /// comfort columns are added here.
    fn csv(dir: &Path, body: &str) -> std::path::PathBuf {
        let p = dir.join("rows.csv");
        let rows: String = body.lines().map(|l| format!("{l},,,,,\n")).collect();
        std::fs::write(&p, format!("{CSV_HEADER}\n{rows}")).unwrap();
        p
    }

    /// Numeric attribute `name` of an SVG element's text.
    fn attr(element: &str, name: &str) -> f64 {
        let value = element.split(&format!(" {name}=\"")).nth(1).unwrap();
        value.split('"').next().unwrap().parse().unwrap()
    }

    /// (cx, cy) of every `<circle>` filled with `colour`, in drawing order.
    fn circles(svg: &str, colour: &str) -> Vec<(f64, f64)> {
        svg.split("<circle")
            .skip(1)
            .filter(|c| c.contains(&format!("fill=\"{colour}\"")))
            .map(|c| (attr(c, "cx"), attr(c, "cy")))
            .collect()
    }

    /// (x, y, width, height) of every `<rect>` filled with `colour`, in drawing order.
    fn rects(svg: &str, colour: &str) -> Vec<(f64, f64, f64, f64)> {
        svg.split("<rect")
            .skip(1)
            .filter(|c| c.contains(&format!("fill=\"{colour}\"")))
            .map(|c| {
                (
                    attr(c, "x"),
                    attr(c, "y"),
                    attr(c, "width"),
                    attr(c, "height"),
                )
            })
            .collect()
    }

    #[test]
    fn the_sweep_figure_puts_each_point_at_its_fov_and_sr_and_the_blink_figure_its_bars() {
        let dir = tempfile::tempdir().unwrap();
        let body = "\
orca,standard,270.0,500,0,64.0,60.0,68.0,30.0,6.0,14.0,16.0,8.0,0.4,,,,,,,,10.0,,
orca,standard,120.0,500,0,40.0,36.0,44.0,50.0,10.0,15.0,17.0,9.0,0.4,,,,,,,,20.0,,
bnbrl_plus,standard,270.0,500,0,80.0,76.0,84.0,15.0,5.0,14.5,20.0,5.0,0.4,,,,,,,,3.0,,
bnbrl_plus,blink,270.0,500,0,75.0,71.0,79.0,20.0,5.0,14.8,20.4,5.0,0.4,-5.0,5.0,0.0,0.3,0.4,0.0,0.0,6.0,3.0,
";
        let rows = read_rows(&csv(dir.path(), body)).unwrap();
        let out = dir.path().join("sweep.svg");
        plot_sweep(&rows, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        for label in ["orca", "bnbrl_plus", "SR (%)", "ITR (%)", "FoV (°)"] {
            assert!(svg.contains(label), "{label}");
        }
        // The SR panel comes first: orca's points (grey) at 120° / 40 % and 270° / 64 %,
        // BNBRL+'s (brown) at 270° / 80 %, on one scale.
        let orca = circles(&svg, "#5A5A5A");
        let ours = circles(&svg, "#966428");
        let ((x120, y40), (x270, y64), (xb, y80)) = (orca[0], orca[1], ours[0]);
        assert!(x120 < x270 && (xb - x270).abs() <= 1.0, "{orca:?} {ours:?}");
        let px_per_pct = (y40 - y64) / 24.0;
        assert!(px_per_pct > 1.0, "SR rises upward: {orca:?}");
        assert!((y80 - (y64 - 16.0 * px_per_pct)).abs() <= 1.5, "{ours:?}");
        // 150° of FoV between the two orca points.
        let px_per_deg = (x270 - x120) / 150.0;
        assert!(px_per_deg > 1.0);

        let out = dir.path().join("blink.svg");
        plot_blink(&rows, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.contains("bnbrl_plus") && svg.contains("paper, blink"));
        // BNBRL+'s bars: standard = blink − Δ = 75 − (−5) = 80 %, blink 75 %, from one
        // baseline.
        let (standard, blink) = (rects(&svg, "#7896C8")[0], rects(&svg, "#1E3CA0")[0]);
        assert!(
            (standard.1 + standard.3 - (blink.1 + blink.3)).abs() <= 1.0,
            "one baseline"
        );
        assert!(
            (standard.3 / blink.3 - 80.0 / 75.0).abs() < 0.02,
            "{standard:?} {blink:?}"
        );
        // Rows of only one scenario say what is missing.
        let only_blink: Vec<EvalRow> = rows
            .iter()
            .filter(|r| r.scenario == "blink")
            .cloned()
            .collect();
        let e = plot_sweep(&only_blink, &out).unwrap_err().to_string();
        assert!(e.contains("standard"), "{e}");
    }

    #[test]
    fn every_row_with_an_interval_draws_its_interval_bar() {
        let dir = tempfile::tempdir().unwrap();
        let body = "\
orca,standard,270.0,500,0,64.0,60.0,68.0,30.0,6.0,14.0,16.0,8.0,0.4,,,,,,,,10.0,,
orca,standard,120.0,500,0,40.0,36.0,44.0,50.0,10.0,15.0,17.0,9.0,0.4,,,,,,,,20.0,,
orca,blink,270.0,500,0,60.0,56.0,64.0,34.0,6.0,14.0,16.0,8.0,0.4,-4.0,4.0,0.0,0.0,0.0,0.0,0.0,12.0,2.0,
";
        let mut rows = read_rows(&csv(dir.path(), body)).unwrap();
        let polylines = |rows: &[EvalRow], blink: bool| {
            let out = dir.path().join("fig.svg");
            if blink {
                plot_blink(rows, &out).unwrap();
            } else {
                plot_sweep(rows, &out).unwrap();
            }
            std::fs::read_to_string(&out)
                .unwrap()
                .matches("<polyline")
                .count()
        };
        let (sweep, blink) = (polylines(&rows, false), polylines(&rows, true));
        // Zero-width intervals draw no bar: one polyline fewer per row.
        for r in &mut rows {
            r.sr_ci_low_pct = r.sr_pct;
            r.sr_ci_high_pct = r.sr_pct;
        }
        assert_eq!(polylines(&rows, false) + 2, sweep, "two standard rows");
        assert_eq!(polylines(&rows, true) + 1, blink, "one blink row");
    }

    #[test]
    fn several_csvs_draw_together_unless_a_point_repeats() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, policy: &str| {
            let p = dir.path().join(name);
            std::fs::write(
                &p,
                format!(
                    "{CSV_HEADER}\n{policy},standard,270.0,500,0,64.0,60.0,68.0,30.0,6.0,14.0,16.0,8.0,0.4,,,,,,,,10.0,,,,,,,\n"
                ),
            )
            .unwrap();
            p
        };
        let (a, b, c) = (
            write("a.csv", "orca"),
            write("b.csv", "bnbrl_plus"),
            write("c.csv", "orca"),
        );
        let rows = read_row_files(&[a.clone(), b]).unwrap();
        assert_eq!(
            rows.iter().map(|r| r.policy.as_str()).collect::<Vec<_>>(),
            ["orca", "bnbrl_plus"]
        );
        let e = read_row_files(&[a, c]).unwrap_err().to_string();
        assert!(
            e.contains("a.csv") && e.contains("c.csv") && e.contains("`orca` standard"),
            "{e}"
        );
    }

    #[test]
    fn a_foreign_csv_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.csv");
        std::fs::write(&p, "a,b\n1,2\n").unwrap();
        let e = format!("{:#}", read_rows(&p).unwrap_err());
        assert!(e.contains("not an evaluation CSV"), "{e}");
    }
}
