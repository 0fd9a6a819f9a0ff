//! `pepper-agent bench`: per-stage timing of the agent on a dataset's frames.

use anyhow::Result;
use pepper_formats::safe_write::{FileKind, ForceArg, Guard};
use std::path::PathBuf;

/// The arguments of `pepper-agent bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Board profile (segmentation thresholds, costs, move times).
    #[arg(long)]
    pub board: PathBuf,
    /// Model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Dataset folder, or sim:SEED (rendered by the sibling `pepper-sim`
    /// into a temporary folder, removed after).
    #[arg(long)]
    pub dataset: String,
    /// Frames to time: the first N main-dataset shots of the model's
    /// variety, 1..=1000.
    #[arg(long, default_value_t = 60)]
    pub views: usize,
    /// Timed passes over the frames after one warm-up pass, 1..=100.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u16).range(1..=100))]
    pub rounds: u16,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-agent bench`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        board,
        model,
        dataset,
        views,
        rounds,
        json,
        force,
    } = args;
    if let Some(path) = &json {
        force
            .on(Guard::new().input(&board).input(&model).input(&dataset))
            .check_as(path, FileKind::Json)?;
    }
    use pepper_agent::bench::{BenchOptions, bench, write_json};
    let opts = BenchOptions {
        board,
        model,
        dataset: pepper_formats::dataset::DatasetSpec::parse(&dataset)?,
        views,
        rounds: usize::from(rounds),
    };
    let report = bench(&opts)?;
    print!("{}", report.markdown());
    if let Some(path) = json {
        write_json(&report, &path)?;
    }
    Ok(())
}
