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

/// Whether one policy loses less than another from a change of scenario (e.g. blink against
/// standard), episode by episode: each episode's drop is its outcome under the change minus
/// its outcome without it (−1, 0 or +1 for each policy), and the difference of the two drops
/// (−2 … +2 per episode) is averaged. Also the row `compare --against --csv` appends
/// ([`DROP_CSV_HEADER`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropComparison {
    /// A and B under the change, and each one's reference (their outcome files).
    pub a: String,
    pub a0: String,
    pub b: String,
    pub b0: String,
    pub episodes: usize,
    /// SR change of A (A − A0) and of B (B − B0), points.
    pub drop_a_pct: f64,
    pub drop_b_pct: f64,
    /// (A − A0) − (B − B0), points: positive when A loses less (or gains more) than B.
    pub diff_pct: f64,
    /// Paired (Wald) 95 % interval of that difference, from the per-episode differences.
    pub diff_ci_low_pct: f64,
    pub diff_ci_high_pct: f64,
    /// Episodes whose difference of drops favours A (> 0) and B (< 0).
    pub favour_a: usize,
    pub favour_b: usize,
    /// Two-sided exact sign test on those episodes (McNemar's test is the same test on a
    /// plain paired comparison).
    pub sign_p: f64,
}

/// The header of `compare --against --csv`, kept stable for scripts (checked by a test).
pub const DROP_CSV_HEADER: &str = "a,a0,b,b0,episodes,drop_a_pct,drop_b_pct,diff_pct,diff_ci_low_pct,diff_ci_high_pct,favour_a,favour_b,sign_p";

impl DropComparison {
    /// Compares A's change from A0 with B's change from B0; all four must hold exactly the same
    /// episode seeds.
    pub fn new(
        [(a_name, a), (a0_name, a0), (b_name, b), (b0_name, b0)]: [(&str, &BTreeMap<u64, bool>); 4],
    ) -> Result<Self> {
        for (name, other) in [(a0_name, a0), (b_name, b), (b0_name, b0)] {
            let shared = a.keys().filter(|seed| other.contains_key(seed)).count();
            anyhow::ensure!(
                shared == a.len() && shared == other.len(),
                "{a_name} and {name} are not of the same test episodes: {} and {}, {} shared \
                 (evaluate all four with the same --episodes and --seed / --seeds)",
                a.len(),
                other.len(),
                shared
            );
        }
        let value = |s: bool| i64::from(s);
        let (mut sum, mut sum_sq, mut favour_a, mut favour_b) = (0i64, 0i64, 0, 0);
        let (mut drop_a, mut drop_b) = (0i64, 0i64);
        for seed in a.keys() {
            let da = value(a[seed]) - value(a0[seed]);
            let db = value(b[seed]) - value(b0[seed]);
            let d = da - db;
            drop_a += da;
            drop_b += db;
            sum += d;
            sum_sq += d * d;
            match d.cmp(&0) {
                std::cmp::Ordering::Greater => favour_a += 1,
                std::cmp::Ordering::Less => favour_b += 1,
                std::cmp::Ordering::Equal => {}
            }
        }
        let n = a.len() as f64;
        let mean = sum as f64 / n;
        // Variance of the mean of the per-episode differences: (Σd² − (Σd)²/n) / n².
        let var = (sum_sq as f64 - (sum as f64).powi(2) / n) / (n * n);
        let half = Z_95 * var.max(0.0).sqrt();
        Ok(DropComparison {
            a: a_name.to_string(),
            a0: a0_name.to_string(),
            b: b_name.to_string(),
            b0: b0_name.to_string(),
            episodes: a.len(),
            drop_a_pct: 100.0 * drop_a as f64 / n,
            drop_b_pct: 100.0 * drop_b as f64 / n,
            diff_pct: 100.0 * mean,
            diff_ci_low_pct: 100.0 * (mean - half),
            diff_ci_high_pct: 100.0 * (mean + half),
            favour_a,
            favour_b,
            sign_p: mcnemar_exact_p(favour_a, favour_b),
        })
    }
}

/// The human-readable report of a drop comparison.
pub fn format_drop_comparison(c: &DropComparison) -> String {
    format!(
        "change against the reference on {n} shared test episodes\n\
         A  {da:+.1} points  {a} against {a0}\n\
         B  {db:+.1} points  {b} against {b0}\n\
         episodes favouring A {fa}, B {fb}\n\
         (A − A0) − (B − B0): {d:+.1} points [95 % CI {lo:+.1}, {hi:+.1}] (paired); exact sign test p = {p}",
        n = c.episodes,
        a = c.a,
        a0 = c.a0,
        b = c.b,
        b0 = c.b0,
        da = c.drop_a_pct,
        db = c.drop_b_pct,
        fa = c.favour_a,
        fb = c.favour_b,
        d = c.diff_pct,
        lo = c.diff_ci_low_pct,
        hi = c.diff_ci_high_pct,
        p = format_p(c.sign_p),
    )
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
    fn drop_comparison_pairs_each_policys_change_episode_by_episode() {
        // Per episode (a, a0, b, b0): A keeps what B loses in episodes 0 and 1, both lose
        // episode 2, B gains episode 3, nothing changes in 4 and 5.
        let a = outcomes(&[true, true, false, false, true, false]);
        let a0 = outcomes(&[true, true, true, false, true, false]);
        let b = outcomes(&[false, false, false, true, true, false]);
        let b0 = outcomes(&[true, true, true, false, true, false]);
        let c = DropComparison::new([("a", &a), ("a0", &a0), ("b", &b), ("b0", &b0)]).unwrap();
        // Drops: A −1/6, B −2/6 (−3 + 1); differences d = [1, 1, 0, −1, 0, 0].
        assert!((c.drop_a_pct - (-100.0 / 6.0)).abs() < 1e-9);
        assert!((c.drop_b_pct - (-200.0 / 6.0)).abs() < 1e-9);
        assert!((c.diff_pct - 100.0 / 6.0).abs() < 1e-9);
        assert_eq!((c.favour_a, c.favour_b), (2, 1));
        // var = (3 − 1/6)/36 = 0.0787037; half = 1.959964·0.280542 = 0.549853.
        assert!((c.diff_ci_low_pct - (100.0 / 6.0 - 54.9853)).abs() < 1e-3);
        assert!((c.diff_ci_high_pct - (100.0 / 6.0 + 54.9853)).abs() < 1e-3);
        assert_eq!(c.sign_p, 1.0, "2·(1 + 3)/8, capped at 1");
        // A difference of drops where the change never matters is exactly zero.
        let none = DropComparison::new([("a", &a), ("a", &a), ("b", &b), ("b", &b)]).unwrap();
        assert_eq!(
            (none.diff_pct, none.diff_ci_high_pct, none.sign_p),
            (0.0, 0.0, 1.0)
        );
        // Episodes where one policy's change is ±1 and the other's is ∓1 count ±2.
        let flip = DropComparison::new([("b0", &b0), ("b", &b), ("b", &b), ("b0", &b0)]).unwrap();
        assert!((flip.diff_pct - 2.0 * (-c.drop_b_pct)).abs() < 1e-9);
    }

    #[test]
    fn drop_comparison_refuses_files_of_other_episodes_naming_them() {
        let a = outcomes(&[true, false, true]);
        let short = outcomes(&[true, false]);
        let e = DropComparison::new([("a", &a), ("a0", &a), ("b", &a), ("b0", &short)])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a and b0") && e.contains("3 and 2, 2 shared"),
            "{e}"
        );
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
