//! Paired comparison of two evaluations of the same test episodes (`bnbrl compare`).
//!
//! Episode *i* of a test seed is the same scenario for every policy, so two policies (or two
//! checkpoints) evaluated on the same episodes differ only where one succeeds and the other
//! does not. Counting those discordant episodes gives a much tighter answer to "is A better
//! than B?" than two overlapping per-policy intervals: the SR difference with its paired 95 %
//! interval and McNemar's exact test.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::metrics::Z_95;
use crate::sim::Outcome;

/// The per-episode columns `compare` needs from an outcome file (`eval --outcomes DIR`, or the
/// `episodes.csv` of `eval --record DIR`); other columns are ignored.
#[derive(Debug, Deserialize)]
struct OutcomeRow {
    seed: u64,
    outcome: String,
}

/// Reads an outcome file into (episode seed → succeeded).
pub fn read_outcomes(path: &Path) -> Result<BTreeMap<u64, bool>> {
    let mut reader = csv::Reader::from_path(path)
        .with_context(|| format!("cannot read outcome file {}", path.display()))?;
    let mut outcomes = BTreeMap::new();
    for row in reader.deserialize::<OutcomeRow>() {
        let row = row.with_context(|| {
            format!(
                "{} is not an outcome file (expected the per-episode CSV of `bnbrl eval \
                 --outcomes DIR` or `--record DIR`, with `seed` and `outcome` columns)",
                path.display()
            )
        })?;
        let Some(outcome) = Outcome::ALL.into_iter().find(|o| o.name() == row.outcome) else {
            anyhow::bail!(
                "{}: outcome `{}` of episode seed {} is not success, collision or timeout",
                path.display(),
                row.outcome,
                row.seed
            );
        };
        let success = outcome == Outcome::Success;
        anyhow::ensure!(
            outcomes.insert(row.seed, success).is_none(),
            "{}: episode seed {} appears twice",
            path.display(),
            row.seed
        );
    }
    anyhow::ensure!(!outcomes.is_empty(), "{} has no episodes", path.display());
    Ok(outcomes)
}

/// Two evaluations of the same episodes, episode by episode; also the row `compare --csv`
/// appends ([`CSV_HEADER`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedComparison {
    /// What A and B are (their outcome files).
    pub a: String,
    pub b: String,
    pub episodes: usize,
    /// Episodes both reached the goal in.
    pub both: usize,
    /// Episodes only A reached the goal in.
    pub only_a: usize,
    /// Episodes only B reached the goal in.
    pub only_b: usize,
    pub neither: usize,
    pub sr_a_pct: f64,
    pub sr_b_pct: f64,
    /// SR of A minus SR of B (points).
    pub diff_pct: f64,
    /// Paired (Wald) 95 % interval of the difference (points).
    pub diff_ci_low_pct: f64,
    pub diff_ci_high_pct: f64,
    /// Two-sided exact McNemar p-value: how likely so lopsided a split of the discordant
    /// episodes is if A and B were equally good.
    pub mcnemar_p: f64,
}

/// The header of `compare --csv`, kept stable for scripts (checked by a test).
pub const CSV_HEADER: &str = "a,b,episodes,both,only_a,only_b,neither,sr_a_pct,sr_b_pct,diff_pct,diff_ci_low_pct,diff_ci_high_pct,mcnemar_p";

impl PairedComparison {
    /// Compares evaluation A (named `a_name`) with B on their episodes; both must hold exactly
    /// the same episode seeds.
    pub fn new(
        (a_name, a): (&str, &BTreeMap<u64, bool>),
        (b_name, b): (&str, &BTreeMap<u64, bool>),
    ) -> Result<Self> {
        let shared = a.keys().filter(|seed| b.contains_key(seed)).count();
        anyhow::ensure!(
            shared == a.len() && shared == b.len(),
            "the two evaluations are not of the same test episodes: A has {}, B {}, {} shared \
             (evaluate both with the same --episodes and --seed / --seeds)",
            a.len(),
            b.len(),
            shared
        );
        let (mut both, mut only_a, mut only_b, mut neither) = (0, 0, 0, 0);
        for (seed, &sa) in a {
            match (sa, b[seed]) {
                (true, true) => both += 1,
                (true, false) => only_a += 1,
                (false, true) => only_b += 1,
                (false, false) => neither += 1,
            }
        }
        let n = a.len() as f64;
        let d = (only_a as f64 - only_b as f64) / n;
        // Variance of the paired difference of proportions: (b + c − (b − c)²/n) / n².
        let discordant = (only_a + only_b) as f64;
        let var = (discordant - (only_a as f64 - only_b as f64).powi(2) / n) / (n * n);
        let half = Z_95 * var.max(0.0).sqrt();
        Ok(PairedComparison {
            a: a_name.to_string(),
            b: b_name.to_string(),
            episodes: a.len(),
            both,
            only_a,
            only_b,
            neither,
            sr_a_pct: 100.0 * (both + only_a) as f64 / n,
            sr_b_pct: 100.0 * (both + only_b) as f64 / n,
            diff_pct: 100.0 * d,
            diff_ci_low_pct: 100.0 * (d - half),
            diff_ci_high_pct: 100.0 * (d + half),
            mcnemar_p: mcnemar_exact_p(only_a, only_b),
        })
    }
}

/// Two-sided exact McNemar test: P(a split at least as lopsided as `b`:`c`) for the `b + c`
/// discordant episodes under Binomial(b + c, ½), i.e. min(1, 2·P(X ≤ min(b, c))).
pub fn mcnemar_exact_p(b: usize, c: usize) -> f64 {
    let m = b + c;
    if m == 0 {
        return 1.0;
    }
    // ln C(m, k) − m ln 2, summed in log space (m reaches thousands).
    let ln_half_m = -(m as f64) * std::f64::consts::LN_2;
    let mut ln_choose = 0.0; // ln C(m, 0)
    let mut tail = 0.0;
    for k in 0..=b.min(c) {
        if k > 0 {
            ln_choose += ((m - k + 1) as f64).ln() - (k as f64).ln();
        }
        tail += (ln_choose + ln_half_m).exp();
    }
    (2.0 * tail).min(1.0)
}

/// The human-readable report of a comparison.
pub fn format_comparison(c: &PairedComparison) -> String {
    format!(
        "paired comparison on {n} shared test episodes\n\
         A  SR {sa:5.1} %  {a}\n\
         B  SR {sb:5.1} %  {b}\n\
         both reached the goal {both}, only A {oa}, only B {ob}, neither {ne}\n\
         SR A − B: {d:+.1} points [95 % CI {lo:+.1}, {hi:+.1}] (paired); McNemar exact p = {p}",
        n = c.episodes,
        a = c.a,
        b = c.b,
        sa = c.sr_a_pct,
        sb = c.sr_b_pct,
        both = c.both,
        oa = c.only_a,
        ob = c.only_b,
        ne = c.neither,
        d = c.diff_pct,
        lo = c.diff_ci_low_pct,
        hi = c.diff_ci_high_pct,
        p = format_p(c.mcnemar_p),
    )
}

/// A p-value to three decimals, or in scientific notation below 0.001 (a bare 0.000 would read
/// as impossible).
fn format_p(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcomes(successes: &[bool]) -> BTreeMap<u64, bool> {
        successes
            .iter()
            .enumerate()
            .map(|(i, &s)| (100 + i as u64, s))
            .collect()
    }

    #[test]
    fn mcnemar_exact_p_matches_hand_computed_binomial_tails() {
        // 1 vs 9 discordant: 2·(1 + 10)/1024 = 0.021484375.
        assert!((mcnemar_exact_p(1, 9) - 0.021484375).abs() < 1e-12);
        assert!((mcnemar_exact_p(9, 1) - 0.021484375).abs() < 1e-12);
        // 0 vs 5: 2/32.
        assert!((mcnemar_exact_p(0, 5) - 0.0625).abs() < 1e-12);
        // An even split, or none at all, is no evidence.
        assert_eq!(mcnemar_exact_p(5, 5), 1.0);
        assert_eq!(mcnemar_exact_p(0, 0), 1.0);
        // Large counts stay finite: 400 vs 300 (z ≈ 3.8) is significant, 350 vs 340 is not.
        let p = mcnemar_exact_p(400, 300);
        assert!(p > 0.0 && p < 1e-3, "{p}");
        assert!(mcnemar_exact_p(350, 340) > 0.5);
    }

    #[test]
    fn small_p_values_are_written_in_scientific_notation() {
        assert_eq!(format_p(0.244), "0.244");
        assert_eq!(format_p(1.0), "1.000");
        assert_eq!(format_p(0.000_012_3), "1.2e-5");
    }

    #[test]
    fn paired_counts_difference_and_interval_on_hand_built_outcomes() {
        // Episodes: both, both, only A, only A, only A, only B, neither, neither.
        let a = outcomes(&[true, true, true, true, true, false, false, false]);
        let b = outcomes(&[true, true, false, false, false, true, false, false]);
        let c = PairedComparison::new(("a", &a), ("b", &b)).unwrap();
        assert_eq!((c.both, c.only_a, c.only_b, c.neither), (2, 3, 1, 2));
        assert_eq!((c.sr_a_pct, c.sr_b_pct, c.diff_pct), (62.5, 37.5, 25.0));
        // var = (4 − 4/8)/64 = 0.0546875; half = 1.959964·0.233854 = 0.458345.
        assert!((c.diff_ci_low_pct - (25.0 - 45.8345)).abs() < 1e-3);
        assert!((c.diff_ci_high_pct - (25.0 + 45.8345)).abs() < 1e-3);
        assert!((c.mcnemar_p - 0.625).abs() < 1e-12, "2·(1 + 4)/16");
        // The same outcomes: no difference, certainly.
        let same = PairedComparison::new(("a", &a), ("a", &a)).unwrap();
        assert_eq!(
            (same.diff_pct, same.diff_ci_low_pct, same.mcnemar_p),
            (0.0, 0.0, 1.0)
        );
    }

    #[test]
    fn comparison_rows_append_under_a_stable_header() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cmp/pairs.csv");
        let a = outcomes(&[true, false]);
        let c = PairedComparison::new(("x.csv", &a), ("y.csv", &a)).unwrap();
        for _ in 0..2 {
            crate::eval::write_csv_rows(
                &path,
                std::slice::from_ref(&c),
                true,
                CSV_HEADER,
                "comparison",
            )
            .unwrap();
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[0], CSV_HEADER);
        assert!(
            lines[1].starts_with("x.csv,y.csv,2,1,0,0,1,50.0,50.0,0.0"),
            "{text}"
        );
        std::fs::write(&path, "policy,scenario\n").unwrap();
        let e = crate::eval::write_csv_rows(&path, &[c], true, CSV_HEADER, "comparison")
            .unwrap_err()
            .to_string();
        assert!(e.contains("comparison header"), "{e}");
    }

    #[test]
    fn evaluations_of_other_episodes_are_not_compared() {
        let a = outcomes(&[true, false, true]);
        let mut b = outcomes(&[true, false]);
        let e = PairedComparison::new(("a", &a), ("b", &b))
            .unwrap_err()
            .to_string();
        assert!(e.contains("A has 3, B 2, 2 shared"), "{e}");
        b.insert(999, true);
        let e = PairedComparison::new(("a", &a), ("b", &b))
            .unwrap_err()
            .to_string();
        assert!(e.contains("A has 3, B 3, 2 shared"), "{e}");
    }

    #[test]
    fn outcome_files_are_read_by_seed_and_bad_ones_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("o.csv");
        std::fs::write(
            &path,
            "episode,seed,outcome,steps\n0,11,success,40\n1,12,collision,20\n2,13,timeout,200\n",
        )
        .unwrap();
        let o = read_outcomes(&path).unwrap();
        assert_eq!(
            o.into_iter().collect::<Vec<_>>(),
            [(11, true), (12, false), (13, false)]
        );
        std::fs::write(&path, "episode,seed,outcome\n0,11,teleported\n").unwrap();
        let e = format!("{:#}", read_outcomes(&path).unwrap_err());
        assert!(e.contains("teleported") && e.contains("o.csv"), "{e}");
        std::fs::write(&path, "episode,seed,outcome\n0,11,success\n1,11,success\n").unwrap();
        let e = format!("{:#}", read_outcomes(&path).unwrap_err());
        assert!(e.contains("appears twice"), "{e}");
        std::fs::write(&path, "a,b\n1,2\n").unwrap();
        let e = format!("{:#}", read_outcomes(&path).unwrap_err());
        assert!(e.contains("not an outcome file"), "{e}");
    }
}
