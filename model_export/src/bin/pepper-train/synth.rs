//! `pepper-train synth`: writes a synthetic feature CSV (paper-sized, NOT real data) for dry runs.

use crate::options::ForceArg;
use anyhow::Result;
use model_export::{records, synth};
use pepper_core::Variety;
use pepper_formats::safe_write::{FileKind, Guard};
use std::path::PathBuf;

/// The arguments of `pepper-train synth`.
#[derive(clap::Args)]
pub struct Args {
    /// Output CSV.
    #[arg(long)]
    pub csv: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-train synth`.
pub fn run(args: Args) -> Result<()> {
    let Args { csv, seed, force } = args;
    force.on(Guard::new()).check_as(&csv, FileKind::Features)?;
    let mut recs = synth::dataset(Variety::Red, &synth::SynthSpec::paper(Variety::Red), seed);
    recs.extend(synth::dataset(
        Variety::Yellow,
        &synth::SynthSpec::paper(Variety::Yellow),
        seed + 1,
    ));
    records::write_csv_file(&csv, &recs)?;
    println!(
        "wrote {} (synthetic, not real data): {} records",
        csv.display(),
        recs.len()
    );
    Ok(())
}
