//! The robustness figure: SR with its 95 % interval per scenario (standard first, then each
//! stress level in the order of the table), one bar per policy in each group.

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;

use super::metrics::EvalRow;
use super::plot::{colour, interval_bar, policy_order, sr_by_category};

/// Draws `rows` (one per policy and scenario, e.g. `results/robustness.csv`) into `out`.
pub fn plot_robustness(rows: &[EvalRow], out: &Path) -> Result<()> {
    anyhow::ensure!(!rows.is_empty(), "the robustness CSV has no rows");
    let all: Vec<&EvalRow> = rows.iter().collect();
    let policies = policy_order(&all);
    let mut scenarios: Vec<String> = vec!["standard".into()];
    for r in rows {
        if !scenarios.contains(&r.scenario) {
            scenarios.push(r.scenario.clone());
        }
    }
    let find = |p: &str, s: &str| rows.iter().find(|r| r.policy == p && r.scenario == s);
    let mut svg = String::new();
    {
        let width = (160 * scenarios.len() as u32).max(700);
        let root = SVGBackend::with_string(&mut svg, (width, 560)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<std::io::Error>| anyhow::anyhow!("drawing: {e}");
        root.fill(&WHITE).map_err(err)?;
        let fov = rows[0].fov_deg;
        // The legend sits above 100 %: the reactive scenario's bars reach it in every group and
        // the standard ones near it, so no corner inside 0–100 % is free. About 15 px a policy
        // and 30 px of frame, on a plot ≈ 460 px high.
        let legend_px = 15.0 * policies.len() as f64 + 30.0;
        let headroom_pct = 100.0 * legend_px / (460.0 - legend_px).max(100.0);
        let mut chart = sr_by_category(
            &root,
            format!("Stress scenarios at FoV {fov}°: SR and its 95 % interval"),
            scenarios.clone(),
            headroom_pct,
        )
        .map_err(err)?;
        let width = 0.8 / policies.len() as f64;
        for (k, p) in policies.iter().enumerate() {
            let c = colour(k + 1);
            let mut bars = Vec::new();
            let mut intervals = Vec::new();
            for (i, s) in scenarios.iter().enumerate() {
                let Some(r) = find(p, s) else { continue };
                let x = i as f64 + 0.1 + width * k as f64;
                bars.push(Rectangle::new(
                    [(x + 0.05 * width, 0.0), (x + 0.95 * width, r.sr_pct)],
                    c.filled(),
                ));
                intervals.extend(interval_bar(x + width / 2.0, width / 4.0, r, BLACK));
            }
            chart
                .draw_series(bars)
                .map_err(err)?
                .label(p.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
            chart.draw_series(intervals).map_err(err)?;
        }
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
    use crate::eval::metrics::{EpisodeResult, summarize};
    use crate::sim::Outcome;

    fn row(policy: &str, scenario: &str, successes: usize) -> EvalRow {
        let results: Vec<EpisodeResult> = (0..10)
            .map(|i| EpisodeResult {
                index: i,
                seed: i as u64,
                outcome: if i < successes {
                    Outcome::Success
                } else {
                    Outcome::Collision
                },
                steps: 10,
                time_s: 2.5,
                path_length: 2.0,
                decision_steps: 10,
                intrusion_steps: 0,
                intrusion_min_dist_sum: 0.0,
                min_gap: 0.5,
                discomfort_steps: 0,
                discomfort_gap_sum: 0.0,
                collided_unseen: false,
                shield: None,
            })
            .collect();
        EvalRow::new(policy, scenario, 270.0, 0, &summarize(&results))
    }

    #[test]
    fn one_bar_per_policy_and_scenario_at_its_sr() {
        let rows = [
            row("orca", "standard", 6),
            row("orca", "crowd30", 4),
            row("bnbrl_plus", "standard", 9),
            row("bnbrl_plus", "crowd30", 8),
            row("bnbrl_plus", "noisy0.1m20pct", 7),
        ];
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("robustness.svg");
        plot_robustness(&rows, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        for label in [
            "standard",
            "crowd30",
            "noisy0.1m20pct",
            "orca",
            "bnbrl_plus",
        ] {
            assert!(svg.contains(label), "{label}");
        }
        // Five bars and the legend's two swatches.
        let bar_colours =
            [colour(1), colour(2)].map(|c| format!("fill=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2));
        let bars: usize = bar_colours
            .iter()
            .map(|c| svg.matches(c.as_str()).count())
            .sum();
        assert_eq!(bars, 5 + 2, "{svg}");
        assert!(plot_robustness(&[], &out).is_err());
    }

    /// The value of `name="…"` in `element`.
    fn attribute(element: &str, name: &str) -> f64 {
        let start = element.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        let len = element[start..].find('"').unwrap();
        element[start..start + len].parse().unwrap()
    }

    #[test]
    fn the_legend_sits_above_the_100_percent_line_clear_of_the_bars() {
        let mut rows = Vec::new();
        for p in ["orca", "gst_hh_attn", "bnbrl_plus", "bnbrl_plus+shield"] {
            for s in ["standard", "reactive", "occlusion"] {
                rows.push(row(p, s, 10));
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("robustness.svg");
        plot_robustness(&rows, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        // y of the 100 % tick label, in px from the top.
        let label = svg.find("\n100.0\n").expect("a 100.0 label");
        let text = &svg[svg[..label].rfind("<text").unwrap()..label];
        let line_100 = attribute(text, "y");
        let frame = svg
            .lines()
            .find(|l| l.starts_with("<rect") && l.contains("fill=\"none\" stroke=\"#000000\""))
            .expect("the legend's frame");
        let bottom = attribute(frame, "y") + attribute(frame, "height");
        assert!(
            bottom < line_100,
            "legend bottom {bottom} px, 100 % at {line_100} px"
        );
        assert!(!svg.contains("\n120.0\n"), "no SR labels above 100 %");
    }
}
