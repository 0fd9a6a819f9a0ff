//! `pepper-train features`: writes the per-pepper feature CSV.

use crate::options::{CacheOpts, ForceArg, Needed, Source, load};
use anyhow::Result;
use model_export::records;
use pepper_formats::safe_write::FileKind;
use std::path::PathBuf;

/// The arguments of `pepper-train features`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub source: Source,
    #[command(flatten)]
    pub cache: CacheOpts,
    /// Board profile: camera size and segmentation thresholds (default:
    /// the built-in boards/sim.toml).
    #[arg(long)]
    pub board: Option<PathBuf>,
    /// Output CSV.
    #[arg(long)]
    pub csv: PathBuf,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-train features`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        cache,
        board,
        csv,
        force,
    } = args;
    source.check_outputs(
        &cache,
        board.as_deref(),
        force,
        &[(Some(csv.as_path()), FileKind::Features)],
    )?;
    let recs = load(&source, &cache, board.as_deref(), Needed::all())?;
    records::write_csv_file(&csv, &recs)?;
    let rows = if recs.iter().all(|r| r.policy.is_some()) {
        32
    } else {
        7
    };
    println!(
        "wrote {}: {} peppers, {} rows",
        csv.display(),
        recs.len(),
        rows * recs.len()
    );
    Ok(())
}
