//! `pepper-train synth`: writes a synthetic feature CSV (paper-sized, NOT real data) for dry runs.

use anyhow::Result;
use model_export::{records, synth};
use pepper_core::Variety;
use pepper_formats::safe_write::Guard;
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
}

/// Runs `pepper-train synth`.
pub fn run(args: Args) -> Result<()> {
    let Args { csv, seed } = args;
    Guard::new().check(&csv)?;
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
