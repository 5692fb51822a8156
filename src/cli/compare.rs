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
    /// Append one row (files, counts, SRs, difference and interval, p-value) to this CSV.
    #[arg(long, value_name = "PATH")]
    pub csv: Option<PathBuf>,
}

pub(super) fn run_compare(args: &CompareArgs) -> Result<()> {
    use eval::compare::{PairedComparison, format_comparison, read_outcomes};
    let (a, b) = (args.a.display().to_string(), args.b.display().to_string());
    let comparison = PairedComparison::new(
        (&a, &read_outcomes(&args.a)?),
        (&b, &read_outcomes(&args.b)?),
    )
    .with_context(|| format!("comparing {a} with {b}"))?;
    say!("{}", format_comparison(&comparison));
    if let Some(path) = &args.csv {
        eval::write_csv_rows(
            path,
            &[comparison],
            true,
            eval::compare::CSV_HEADER,
            "comparison",
        )?;
        say!("appended to {}", path.display());
    }
    Ok(())
}
