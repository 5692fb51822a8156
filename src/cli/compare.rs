//! `bnbrl compare`: paired comparison of two policies on the same test episodes.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::eval::{self};

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Outcome file of evaluation A (`eval --outcomes DIR` writes them; `eval --record DIR`'s
    /// episodes.csv works too).
    pub a: PathBuf,
    /// Outcome file of evaluation B, of the same test episodes (same --episodes and --seed or
    /// --seeds).
    pub b: PathBuf,
    /// Compare how much A and B change from their own references instead (e.g. A and B in
    /// blink against A0 and B0 in the standard scenario, the same episodes): the difference of
    /// the two drops, (A − A0) − (B − B0), with its paired interval and an exact sign test.
    #[arg(long, num_args = 2, value_names = ["A0", "B0"])]
    pub against: Option<Vec<PathBuf>>,
    /// Append one row (files, counts, SRs, difference and interval, p-value) to this CSV; with
    /// `--against`, the drop comparison's row, under its own header.
    #[arg(long, value_name = "PATH")]
    pub csv: Option<PathBuf>,
}

pub(super) fn run_compare(args: &CompareArgs) -> Result<()> {
    use eval::compare::{PairedComparison, format_comparison, read_outcomes};
    if let Some(references) = &args.against {
        return run_drop_comparison(args, references);
    }
    let (a, b) = (args.a.display().to_string(), args.b.display().to_string());
    let comparison = PairedComparison::new(
        (&a, &read_outcomes(&args.a)?),
        (&b, &read_outcomes(&args.b)?),
    )
    .with_context(|| format!("comparing {a} with {b}"))?;
    let text = format_comparison(&comparison);
    report(
        args,
        &text,
        comparison,
        (eval::compare::CSV_HEADER, "comparison"),
    )
}

/// `compare A B --against A0 B0`: A's change from A0 against B's change from B0.
fn run_drop_comparison(args: &CompareArgs, references: &[PathBuf]) -> Result<()> {
    use eval::compare::{DropComparison, format_drop_comparison, read_outcomes};
    let paths = [&args.a, &references[0], &args.b, &references[1]];
    let names = paths.map(|p| p.display().to_string());
    let outcomes = paths
        .iter()
        .map(|p| read_outcomes(p))
        .collect::<Result<Vec<_>>>()?;
    let comparison =
        DropComparison::new(std::array::from_fn(|i| (names[i].as_str(), &outcomes[i])))
            .with_context(|| {
                format!(
                    "comparing {} and {} against {} and {}",
                    names[0], names[2], names[1], names[3]
                )
            })?;
    let text = format_drop_comparison(&comparison);
    let csv = (eval::compare::DROP_CSV_HEADER, "drop comparison");
    report(args, &text, comparison, csv)
}

/// Prints a comparison's report and, with `--csv`, appends its row under `header` (the `what`
/// CSV of this version).
fn report<T: serde::Serialize>(
    args: &CompareArgs,
    text: &str,
    row: T,
    (header, what): (&str, &str),
) -> Result<()> {
    say!("{text}");
    if let Some(path) = &args.csv {
        eval::write_csv_rows(path, &[row], true, header, what)?;
        say!("appended to {}", path.display());
    }
    Ok(())
}
