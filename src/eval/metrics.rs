//! Episode results and the table metrics of SPEC §8: SR with its 95 % Wilson interval, CR, TR,
//! NT and PL over successful episodes, ITR, and the mean minimum distance during intrusions;
//! and the crowd-navigation literature's comfort metrics: discomfort frequency, the mean
//! separation during discomfort and each episode's minimum separation (`docs/design.md` §8).

use serde::{Deserialize, Serialize};

use crate::sim::Outcome;

/// Everything the tables need from one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeResult {
    /// Index in the test set (episode i is the same scenario for every policy).
    pub index: usize,
    pub seed: u64,
    pub outcome: Outcome,
    /// Steps until the episode ended.
    pub steps: u32,
    /// Episode time at its end (s): steps · dt.
    pub time_s: f64,
    /// Distance the robot travelled (m), the final step included.
    pub path_length: f64,
    /// Decision steps (observations acted on).
    pub decision_steps: u32,
    /// Decision steps at which some detected human intruded within the threshold of the
    /// robot's position during the next K steps.
    pub intrusion_steps: u32,
    /// Sum over intrusion steps of the minimum intruding distance (m).
    pub intrusion_min_dist_sum: f64,
    /// Smallest robot–human gap over the episode (m, edge to edge; negative on collision,
    /// +∞ without humans).
    pub min_gap: f64,
    /// Steps without collision whose smallest robot–human gap was below the discomfort
    /// distance (`eval.discomfort_distance_m`).
    pub discomfort_steps: u32,
    /// Sum over those steps of the step's smallest gap (m).
    pub discomfort_gap_sum: f64,
    /// The episode ended in a collision with a human the sensor did not detect in the scan
    /// the robot acted on (a blind-spot, out-of-range or blink collision).
    pub collided_unseen: bool,
    /// What the safety shield did, when it was on.
    pub shield: Option<ShieldTally>,
}

/// The safety shield's work over one episode.
pub use crate::policy::shield::ShieldTally;

impl EpisodeResult {
    /// This episode's ITR (%).
    pub fn intrusion_pct(&self) -> f64 {
        if self.decision_steps == 0 {
            0.0
        } else {
            100.0 * f64::from(self.intrusion_steps) / f64::from(self.decision_steps)
        }
    }
}

/// Aggregate metrics over a set of episodes. Rates are percentages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    pub episodes: usize,
    pub sr_pct: f64,
    pub sr_ci_pct: (f64, f64),
    pub cr_pct: f64,
    /// Episodes ending in a collision with a human undetected at the robot's last decision.
    pub cr_unseen_pct: f64,
    pub tr_pct: f64,
    /// Mean time to goal over successful episodes (s); `None` without successes.
    pub nt_s: Option<f64>,
    /// Mean path length over successful episodes (m); `None` without successes.
    pub pl_m: Option<f64>,
    /// Mean over episodes of each episode's intrusion percentage.
    pub itr_pct: f64,
    /// Mean over all intrusion steps of the minimum intruding distance (m); `None` without
    /// intrusions.
    pub intrusion_min_dist_m: Option<f64>,
    /// Share of decision steps whose command the shield changed (%); `None` without a shield.
    pub shield_pct: Option<f64>,
    /// Mean ‖executed − command‖ over the changed steps (m/s); `None` without a shield or
    /// without a change.
    pub shield_change_mps: Option<f64>,
    /// Share of all steps that were discomfort steps (%).
    pub discomfort_pct: f64,
    /// Mean smallest gap over the discomfort steps (m); `None` without one.
    pub discomfort_gap_m: Option<f64>,
    /// Mean over episodes of the episode's minimum separation (m, edge to edge, 0 for a
    /// collision); episodes without humans are left out, `None` when none is left.
    pub min_separation_m: Option<f64>,
}

/// z for a two-sided 95 % interval.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for `successes` out of `n` (fractions in [0, 1]).
pub fn wilson_interval(successes: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let n = n as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

pub fn summarize(results: &[EpisodeResult]) -> Summary {
    let n = results.len();
    let count = |o: Outcome| results.iter().filter(|r| r.outcome == o).count();
    let pct = |k: usize| {
        if n == 0 {
            0.0
        } else {
            100.0 * k as f64 / n as f64
        }
    };
    let successes = count(Outcome::Success);
    let (lo, hi) = wilson_interval(successes, n, Z_95);
    let succeeded = || results.iter().filter(|r| r.outcome == Outcome::Success);
    let intrusions: u32 = results.iter().map(|r| r.intrusion_steps).sum();
    let intrusion_dist: f64 = results.iter().map(|r| r.intrusion_min_dist_sum).sum();
    let shielded = results.iter().any(|r| r.shield.is_some());
    let tally = results
        .iter()
        .filter_map(|r| r.shield)
        .fold(ShieldTally::default(), ShieldTally::plus);
    let decisions: u32 = results.iter().map(|r| r.decision_steps).sum();
    let steps: u64 = results.iter().map(|r| u64::from(r.steps)).sum();
    let discomfort: u64 = results.iter().map(|r| u64::from(r.discomfort_steps)).sum();
    let discomfort_gap: f64 = results.iter().map(|r| r.discomfort_gap_sum).sum();
    Summary {
        episodes: n,
        sr_pct: pct(successes),
        sr_ci_pct: (100.0 * lo, 100.0 * hi),
        cr_pct: pct(count(Outcome::Collision)),
        cr_unseen_pct: pct(results.iter().filter(|r| r.collided_unseen).count()),
        tr_pct: pct(count(Outcome::Timeout)),
        nt_s: mean(succeeded().map(|r| r.time_s)),
        pl_m: mean(succeeded().map(|r| r.path_length)),
        itr_pct: mean(results.iter().map(|r| r.intrusion_pct())).unwrap_or(0.0),
        intrusion_min_dist_m: (intrusions > 0).then(|| intrusion_dist / f64::from(intrusions)),
        shield_pct: shielded
            .then(|| 100.0 * f64::from(tally.changed_steps) / f64::from(decisions.max(1))),
        shield_change_mps: (tally.changed_steps > 0)
            .then(|| tally.change_sum / f64::from(tally.changed_steps)),
        discomfort_pct: if steps == 0 {
            0.0
        } else {
            100.0 * discomfort as f64 / steps as f64
        },
        discomfort_gap_m: (discomfort > 0).then(|| discomfort_gap / discomfort as f64),
        min_separation_m: mean(
            results
                .iter()
                .filter(|r| r.min_gap.is_finite())
                .map(|r| r.min_gap.max(0.0)),
        ),
    }
}

/// SR (%) of each consecutive block of `episodes_per_seed` results: the per-seed success rates
/// of a pooled evaluation, whose results come seed by seed.
pub fn per_seed_success_pct(results: &[EpisodeResult], episodes_per_seed: usize) -> Vec<f64> {
    results
        .chunks(episodes_per_seed.max(1))
        .map(|block| {
            let ok = block
                .iter()
                .filter(|r| r.outcome == Outcome::Success)
                .count();
            100.0 * ok as f64 / block.len() as f64
        })
        .collect()
}

/// One row of the evaluation CSV: one (policy, scenario, FoV). The Δ columns are filled for
/// blink rows (blink minus the same policy's standard run) and empty otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    pub policy: String,
    pub scenario: String,
    pub fov_deg: f64,
    /// Episodes over all pooled seeds.
    pub episodes: usize,
    /// The test seeds: `0`, or `0-4` for seeds 0 to 4 pooled (see `eval::seed_label`).
    pub seed: String,
    pub sr_pct: f64,
    pub sr_ci_low_pct: f64,
    pub sr_ci_high_pct: f64,
    pub cr_pct: f64,
    pub tr_pct: f64,
    pub nt_s: Option<f64>,
    pub pl_m: Option<f64>,
    pub itr_pct: f64,
    pub intrusion_min_dist_m: Option<f64>,
    pub delta_sr_pct: Option<f64>,
    pub delta_cr_pct: Option<f64>,
    pub delta_tr_pct: Option<f64>,
    pub delta_nt_s: Option<f64>,
    pub delta_pl_m: Option<f64>,
    pub delta_itr_pct: Option<f64>,
    pub delta_intrusion_min_dist_m: Option<f64>,
    /// Collisions with an undetected human (%); last so that older CSVs without it still load.
    #[serde(default)]
    pub cr_unseen_pct: Option<f64>,
    #[serde(default)]
    pub delta_cr_unseen_pct: Option<f64>,
    /// With pooled test seeds, each seed's SR (%, one decimal), space-separated in seed order,
    /// so the spread between sets of test episodes is on record; empty for one seed.
    #[serde(default)]
    pub seed_sr_pct: Option<String>,
    /// Shielded rows: the share of decision steps whose command the shield changed (%) and
    /// the mean size of the change (m/s); empty without a shield.
    #[serde(default)]
    pub shield_pct: Option<f64>,
    #[serde(default)]
    pub shield_change_mps: Option<f64>,
    /// Discomfort frequency (%), the mean gap during discomfort (m) and the mean minimum
    /// separation per episode (m); empty in rows written before them.
    #[serde(default)]
    pub discomfort_pct: Option<f64>,
    #[serde(default)]
    pub discomfort_gap_m: Option<f64>,
    #[serde(default)]
    pub min_separation_m: Option<f64>,
}

/// The CSV header, kept stable for scripts (checked by a test).
pub const CSV_HEADER: &str = "policy,scenario,fov_deg,episodes,seed,sr_pct,sr_ci_low_pct,sr_ci_high_pct,cr_pct,tr_pct,nt_s,pl_m,itr_pct,intrusion_min_dist_m,delta_sr_pct,delta_cr_pct,delta_tr_pct,delta_nt_s,delta_pl_m,delta_itr_pct,delta_intrusion_min_dist_m,cr_unseen_pct,delta_cr_unseen_pct,seed_sr_pct,shield_pct,shield_change_mps,discomfort_pct,discomfort_gap_m,min_separation_m";

fn diff(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    Some(a? - b?)
}

impl EvalRow {
    pub fn new(
        policy: &str,
        scenario: &str,
        fov_deg: f64,
        seed: impl ToString,
        s: &Summary,
    ) -> Self {
        EvalRow {
            policy: policy.to_string(),
            scenario: scenario.to_string(),
            fov_deg,
            episodes: s.episodes,
            seed: seed.to_string(),
            sr_pct: s.sr_pct,
            sr_ci_low_pct: s.sr_ci_pct.0,
            sr_ci_high_pct: s.sr_ci_pct.1,
            cr_pct: s.cr_pct,
            tr_pct: s.tr_pct,
            nt_s: s.nt_s,
            pl_m: s.pl_m,
            itr_pct: s.itr_pct,
            intrusion_min_dist_m: s.intrusion_min_dist_m,
            delta_sr_pct: None,
            delta_cr_pct: None,
            delta_tr_pct: None,
            delta_nt_s: None,
            delta_pl_m: None,
            delta_itr_pct: None,
            delta_intrusion_min_dist_m: None,
            cr_unseen_pct: Some(s.cr_unseen_pct),
            delta_cr_unseen_pct: None,
            seed_sr_pct: None,
            shield_pct: s.shield_pct,
            shield_change_mps: s.shield_change_mps,
            discomfort_pct: Some(s.discomfort_pct),
            discomfort_gap_m: s.discomfort_gap_m,
            min_separation_m: s.min_separation_m,
        }
    }

    /// Records each pooled seed's SR (`per_seed_sr_pct`); one seed records nothing, its SR
    /// being the row's.
    pub fn with_seed_success_rates(mut self, per_seed_sr_pct: &[f64]) -> Self {
        self.seed_sr_pct = (per_seed_sr_pct.len() > 1).then(|| {
            per_seed_sr_pct
                .iter()
                .map(|sr| format!("{sr:.1}"))
                .collect::<Vec<_>>()
                .join(" ")
        });
        self
    }

    /// Fills the Δ columns with this row minus `reference` (the standard scenario).
    pub fn with_deltas_against(mut self, reference: &EvalRow) -> Self {
        self.delta_sr_pct = Some(self.sr_pct - reference.sr_pct);
        self.delta_cr_pct = Some(self.cr_pct - reference.cr_pct);
        self.delta_tr_pct = Some(self.tr_pct - reference.tr_pct);
        self.delta_nt_s = diff(self.nt_s, reference.nt_s);
        self.delta_pl_m = diff(self.pl_m, reference.pl_m);
        self.delta_itr_pct = Some(self.itr_pct - reference.itr_pct);
        self.delta_intrusion_min_dist_m =
            diff(self.intrusion_min_dist_m, reference.intrusion_min_dist_m);
        self.delta_cr_unseen_pct = diff(self.cr_unseen_pct, reference.cr_unseen_pct);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_seed_success_rates_split_pooled_results_seed_by_seed() {
        let episode = |outcome| EpisodeResult {
            index: 0,
            seed: 0,
            outcome,
            steps: 10,
            time_s: 2.5,
            path_length: 3.0,
            decision_steps: 10,
            intrusion_steps: 0,
            intrusion_min_dist_sum: 0.0,
            min_gap: 0.2,
            discomfort_steps: 1,
            discomfort_gap_sum: 0.1,
            collided_unseen: false,
            shield: None,
        };
        let results = [
            episode(Outcome::Success),
            episode(Outcome::Collision),
            episode(Outcome::Success),
            episode(Outcome::Success),
        ];
        let per_seed = per_seed_success_pct(&results, 2);
        assert_eq!(per_seed, vec![50.0, 100.0]);
        let row = EvalRow::new("orca", "standard", 270.0, "0-1", &summarize(&results))
            .with_seed_success_rates(&per_seed);
        assert_eq!(row.seed_sr_pct.as_deref(), Some("50.0 100.0"));
        assert_eq!(row.sr_pct, 75.0);
        let one = row.with_seed_success_rates(&[75.0]);
        assert_eq!(
            one.seed_sr_pct, None,
            "one seed: the row's SR is the seed's"
        );
    }

    fn episode(
        outcome: Outcome,
        steps: u32,
        path_length: f64,
        intrusion_steps: u32,
        dist_sum: f64,
    ) -> EpisodeResult {
        EpisodeResult {
            index: 0,
            seed: 0,
            outcome,
            steps,
            time_s: f64::from(steps) * 0.25,
            path_length,
            decision_steps: steps,
            intrusion_steps,
            intrusion_min_dist_sum: dist_sum,
            min_gap: 1.0,
            discomfort_steps: 1,
            discomfort_gap_sum: 0.15,
            collided_unseen: false,
            shield: None,
        }
    }

    #[test]
    fn wilson_interval_matches_hand_computed_values() {
        // 8 of 10: centre (0.8 + 0.19208)/1.38415 = 0.71674, half 0.22707 (z = 1.96).
        let (lo, hi) = wilson_interval(8, 10, Z_95);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "({lo}, {hi})"
        );
        // Edge cases stay inside [0, 1] and are not degenerate.
        let (lo, hi) = wilson_interval(0, 20, Z_95);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.1611).abs() < 1e-3);
        let (lo, hi) = wilson_interval(20, 20, Z_95);
        assert!((lo - 0.8389).abs() < 1e-3 && hi == 1.0);
    }

    #[test]
    fn rates_and_success_only_means_on_hand_built_episodes() {
        let results = [
            episode(Outcome::Success, 40, 11.0, 4, 2.0),   // ITR 10 %
            episode(Outcome::Success, 60, 15.0, 0, 0.0),   // ITR 0 %
            episode(Outcome::Collision, 20, 5.0, 10, 3.0), // ITR 50 %
            episode(Outcome::Timeout, 200, 30.0, 0, 0.0),  // ITR 0 %
        ];
        let s = summarize(&results);
        assert_eq!(s.episodes, 4);
        assert_eq!((s.sr_pct, s.cr_pct, s.tr_pct), (50.0, 25.0, 25.0));
        assert_eq!(s.nt_s, Some(12.5)); // (10 s + 15 s) / 2, successes only
        assert_eq!(s.pl_m, Some(13.0)); // (11 + 15) / 2, successes only
        assert!((s.itr_pct - 15.0).abs() < 1e-12); // mean of 10, 0, 50, 0
        assert!((s.intrusion_min_dist_m.unwrap() - 5.0 / 14.0).abs() < 1e-12);
        let (lo, hi) = wilson_interval(2, 4, Z_95);
        assert_eq!(s.sr_ci_pct, (100.0 * lo, 100.0 * hi));
    }

    #[test]
    fn unseen_collisions_are_a_share_of_all_episodes() {
        let mut unseen = episode(Outcome::Collision, 20, 5.0, 0, 0.0);
        unseen.collided_unseen = true;
        let results = [
            unseen,
            episode(Outcome::Collision, 20, 5.0, 0, 0.0),
            episode(Outcome::Success, 40, 11.0, 0, 0.0),
            episode(Outcome::Timeout, 200, 30.0, 0, 0.0),
        ];
        let s = summarize(&results);
        assert_eq!((s.cr_pct, s.cr_unseen_pct), (50.0, 25.0));
        let row = EvalRow::new("orca", "standard", 270.0, 0, &s);
        assert_eq!(row.cr_unseen_pct, Some(25.0));
        let blink = EvalRow::new("orca", "blink", 270.0, 0, &summarize(&results[..2]))
            .with_deltas_against(&row);
        assert_eq!(blink.delta_cr_unseen_pct, Some(25.0));
    }

    #[test]
    fn rows_written_before_the_unseen_column_still_load() {
        let old = "policy,scenario,fov_deg,episodes,seed,sr_pct,sr_ci_low_pct,sr_ci_high_pct,cr_pct,tr_pct,nt_s,pl_m,itr_pct,intrusion_min_dist_m,delta_sr_pct,delta_cr_pct,delta_tr_pct,delta_nt_s,delta_pl_m,delta_itr_pct,delta_intrusion_min_dist_m\norca,standard,270.0,500,0,63.8,59.5,67.9,35.6,0.6,16.7,13.1,7.1,0.42,,,,,,,\n";
        let rows: Vec<EvalRow> = csv::Reader::from_reader(old.as_bytes())
            .deserialize()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(rows[0].cr_pct, 35.6);
        assert_eq!(rows[0].cr_unseen_pct, None);
    }

    #[test]
    fn comfort_metrics_pool_steps_and_average_episode_minima() {
        let mut a = episode(Outcome::Success, 40, 11.0, 0, 0.0);
        (a.discomfort_steps, a.discomfort_gap_sum, a.min_gap) = (4, 0.4, 0.05);
        let mut b = episode(Outcome::Collision, 10, 3.0, 0, 0.0);
        (b.discomfort_steps, b.discomfort_gap_sum, b.min_gap) = (1, 0.15, -0.2);
        let mut empty = episode(Outcome::Success, 50, 12.0, 0, 0.0);
        (empty.discomfort_steps, empty.discomfort_gap_sum) = (0, 0.0);
        empty.min_gap = f64::INFINITY; // no human in the episode
        let s = summarize(&[a, b, empty]);
        assert!((s.discomfort_pct - 100.0 * 5.0 / 100.0).abs() < 1e-12);
        assert!((s.discomfort_gap_m.unwrap() - 0.55 / 5.0).abs() < 1e-12);
        // (0.05 + 0, the collision counting as contact) / 2; the empty episode is left out.
        assert!((s.min_separation_m.unwrap() - 0.025).abs() < 1e-12);
        let none = summarize(&[empty]);
        assert_eq!(
            (
                none.discomfort_pct,
                none.discomfort_gap_m,
                none.min_separation_m
            ),
            (0.0, None, None)
        );
    }

    #[test]
    fn no_successes_leave_nt_and_pl_empty() {
        let s = summarize(&[episode(Outcome::Collision, 10, 2.0, 0, 0.0)]);
        assert_eq!((s.nt_s, s.pl_m, s.intrusion_min_dist_m), (None, None, None));
    }

    #[test]
    fn csv_header_is_stable() {
        let row = EvalRow::new(
            "orca",
            "standard",
            270.0,
            0,
            &summarize(&[episode(Outcome::Success, 4, 1.0, 1, 0.2)]),
        );
        let mut w = csv::Writer::from_writer(vec![]);
        w.serialize(&row).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next().unwrap(), CSV_HEADER);
        let fields: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
        let header: Vec<&str> = CSV_HEADER.split(',').collect();
        for (name, value) in header.iter().zip(&fields) {
            assert_eq!(
                value.is_empty(),
                name.starts_with("delta_") || *name == "seed_sr_pct" || name.starts_with("shield_"),
                "one seed's unshielded standard rows fill every column but the Δ ones, the \
                 per-seed SRs and the shield's ({name} = {value:?})"
            );
        }
    }

    #[test]
    fn deltas_are_blink_minus_standard() {
        let standard = EvalRow::new(
            "orca",
            "standard",
            270.0,
            0,
            &summarize(&[episode(Outcome::Success, 40, 10.0, 0, 0.0)]),
        );
        let blink_summary = summarize(&[
            episode(Outcome::Success, 48, 12.0, 0, 0.0),
            episode(Outcome::Collision, 8, 2.0, 0, 0.0),
        ]);
        let blink =
            EvalRow::new("orca", "blink", 270.0, 0, &blink_summary).with_deltas_against(&standard);
        assert_eq!(blink.delta_sr_pct, Some(-50.0));
        assert_eq!(blink.delta_cr_pct, Some(50.0));
        assert_eq!(blink.delta_nt_s, Some(2.0));
        assert_eq!(blink.delta_pl_m, Some(2.0));
        assert_eq!(blink.delta_intrusion_min_dist_m, None);
    }
}
