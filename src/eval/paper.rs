//! The seed paper's reported figures (SPEC §9), printed beside ours. Fig. 2 values were read
//! off the plot.

/// FoVs of the paper's sweep (degrees).
pub const FOVS: [f64; 6] = [120.0, 150.0, 180.0, 210.0, 240.0, 270.0];

/// SR (%) by FoV, in the order of [`FOVS`].
const SR_BY_FOV: [(&str, [f64; 6]); 6] = [
    ("orca", [42.0, 51.0, 56.0, 54.0, 60.0, 64.0]),
    ("dsrnn", [12.0, 14.0, 12.0, 19.0, 19.0, 21.0]),
    ("gst_hh_attn", [39.0, 53.0, 58.0, 64.0, 71.0, 74.0]),
    ("bndnn", [41.0, 55.0, 62.0, 76.0, 80.0, 84.0]),
    ("bnbrl", [39.0, 55.0, 62.0, 73.0, 80.0, 83.0]),
    ("bnbrl_plus", [49.0, 61.0, 64.0, 72.0, 81.0, 83.0]),
];

/// The blink table (Table I) of one policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperBlink {
    pub sr_pct: f64,
    /// SR change against 270° without blink (points).
    pub delta_sr_pct: f64,
    pub nt_s: f64,
    pub pl_m: f64,
    pub itr_pct: f64,
}

const BLINK: [(&str, PaperBlink); 6] = [
    (
        "orca",
        PaperBlink {
            sr_pct: 63.0,
            delta_sr_pct: -1.0,
            nt_s: 14.12,
            pl_m: 16.8,
            itr_pct: 8.24,
        },
    ),
    (
        "dsrnn",
        PaperBlink {
            sr_pct: 22.0,
            delta_sr_pct: 1.0,
            nt_s: 24.16,
            pl_m: 26.26,
            itr_pct: 6.61,
        },
    ),
    (
        "gst_hh_attn",
        PaperBlink {
            sr_pct: 63.0,
            delta_sr_pct: -11.0,
            nt_s: 14.37,
            pl_m: 18.84,
            itr_pct: 5.49,
        },
    ),
    (
        "bndnn",
        PaperBlink {
            sr_pct: 68.0,
            delta_sr_pct: -16.0,
            nt_s: 17.02,
            pl_m: 22.05,
            itr_pct: 4.12,
        },
    ),
    (
        "bnbrl",
        PaperBlink {
            sr_pct: 70.0,
            delta_sr_pct: -13.0,
            nt_s: 15.66,
            pl_m: 21.02,
            itr_pct: 4.62,
        },
    ),
    (
        "bnbrl_plus",
        PaperBlink {
            sr_pct: 75.0,
            delta_sr_pct: -7.0,
            nt_s: 14.84,
            pl_m: 20.45,
            itr_pct: 4.99,
        },
    ),
];

/// The policy kind of a result label: `bnbrl_plus[mc:8]` (sampled weights) is `bnbrl_plus`.
fn kind_of(label: &str) -> &str {
    label.split('[').next().unwrap_or(label)
}

/// The paper's SR (%) for `policy` at `fov_deg`, when the sweep has that FoV.
pub fn sr_at_fov(policy: &str, fov_deg: f64) -> Option<f64> {
    let column = FOVS.iter().position(|f| (f - fov_deg).abs() < 1e-9)?;
    SR_BY_FOV
        .iter()
        .find(|(p, _)| *p == kind_of(policy))
        .map(|(_, row)| row[column])
}

/// The paper's blink row for `policy` (measured at FoV 270°).
pub fn blink(policy: &str) -> Option<PaperBlink> {
    BLINK
        .iter()
        .find(|(p, _)| *p == kind_of(policy))
        .map(|(_, b)| *b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookups_find_the_spec_figures() {
        assert_eq!(sr_at_fov("orca", 270.0), Some(64.0));
        assert_eq!(sr_at_fov("bnbrl_plus", 120.0), Some(49.0));
        assert_eq!(sr_at_fov("orca", 200.0), None);
        assert_eq!(blink("orca").unwrap().sr_pct, 63.0);
        assert_eq!(blink("teleport"), None);
        assert_eq!(sr_at_fov("bnbrl_plus[mc:8]", 270.0), Some(83.0));
    }

    /// Every cell of the tables above against the paper's figures as `docs/design.md` §9
    /// writes them (a typo in either fails here, and neither side is read from the other).
    #[test]
    fn every_figure_matches_the_design_document() {
        let doc = include_str!("../../docs/design.md");
        let section = &doc[doc.find("## 9. The paper's figures").unwrap()..];
        let names = [
            ("ORCA", "orca"),
            ("DSRNN", "dsrnn"),
            ("GST+HH Attn", "gst_hh_attn"),
            ("BNDNN", "bndnn"),
            ("BNBRL", "bnbrl"),
            ("BNBRL+", "bnbrl_plus"),
        ];
        let mut rows = 0;
        for line in section.lines().filter(|l| l.starts_with("| ")) {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            let Some(&(_, kind)) = names.iter().find(|(n, _)| *n == cells[1]) else {
                continue;
            };
            for (i, fov) in FOVS.iter().enumerate() {
                let doc_value: f64 = cells[2 + i].parse().unwrap();
                assert_eq!(sr_at_fov(kind, *fov), Some(doc_value), "{kind} at {fov}°");
            }
            rows += 1;
        }
        assert_eq!(rows, 6);
        // "ORCA 63 (−1) / 14.12 / 16.8 / 8.24; …" over the lines after "Blink (Table I)".
        let blink_text: String = section[section.find("Blink (Table I)").unwrap()..]
            .split("`src/eval/paper.rs`")
            .next()
            .unwrap()
            .replace('\n', " ");
        let entries: Vec<&str> = blink_text.split(';').collect();
        assert_eq!(entries.len(), 6);
        for (entry, (_, kind)) in entries.iter().zip(names) {
            let numbers: Vec<f64> = entry
                .replace('−', "-")
                .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+'))
                .filter_map(|t| t.trim_start_matches('+').trim_end_matches('.').parse().ok())
                .collect();
            let n = numbers.len();
            let b = blink(kind).unwrap();
            assert_eq!(
                numbers[n - 5..],
                [b.sr_pct, b.delta_sr_pct, b.nt_s, b.pl_m, b.itr_pct],
                "{kind}: {entry}"
            );
        }
    }
}
