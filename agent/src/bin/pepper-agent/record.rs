//! `pepper-agent record`: records a labelled dataset from the board's camera and arm.

#[cfg(feature = "rerun")]
use crate::options::RerunArgs;
use crate::options::{StationArgs, init_tracing, runtime, shutdown_signal};
use anyhow::Result;
use pepper_agent::record::{RecordOptions, record};
use pepper_formats::safe_write::{FileKind, ForceArg};
use std::path::PathBuf;

/// The arguments of `pepper-agent record`.
#[derive(clap::Args)]
pub struct Args {
    /// Board profile (camera, link, viewpoints and move times).
    #[arg(long)]
    pub board: PathBuf,
    /// Output dataset folder (created; an existing one is continued).
    #[arg(long)]
    pub out: PathBuf,
    /// The shots to record with their ground truth, in the labels.csv
    /// format (the controller's pepper ids pick the rows).
    #[arg(long)]
    pub labels: PathBuf,
    /// Record log, JSON lines [default: OUT/record-log.jsonl].
    #[arg(long)]
    pub log: Option<PathBuf>,
    #[command(flatten)]
    pub station: StationArgs,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
    /// Keep serving (refusing further peppers) after every labelled shot is recorded.
    #[arg(long)]
    pub keep_serving: bool,
    #[cfg(feature = "rerun")]
    #[command(flatten)]
    pub visual: RerunArgs,
}

/// Runs `pepper-agent record`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        board,
        out,
        labels,
        log,
        station,
        keep_serving,
        force,
        #[cfg(feature = "rerun")]
        visual,
    } = args;
    init_tracing("info");
    // The record log is appended to (inside the dataset by default): only
    // its kind is checked.
    let log_path = log.clone().unwrap_or_else(|| out.join("record-log.jsonl"));
    if !force.force {
        pepper_formats::safe_write::check_replace(&log_path, FileKind::DecisionLog)?;
    }
    #[cfg(feature = "rerun")]
    let rerun = visual.target(
        &force
            .on(pepper_formats::safe_write::Guard::new())
            .input(&board)
            .input(&labels)
            .input(&out)
            .input_opt(log.as_ref()),
    )?;
    let opts = RecordOptions {
        #[cfg(feature = "rerun")]
        rerun,
        board,
        out: out.clone(),
        labels,
        log,
        arrival_timeout: station.arrival_timeout()?,
        port: station.port,
        spool: station.spool,
        keep_serving,
    };
    let r = runtime()?.block_on(async { record(opts, shutdown_signal()).await })?;
    let s = r.stats;
    eprintln!(
        "pepper-agent record: {} shots recorded ({} in {}, {} labelled shots missing), {} errors, {} abandoned, {} moves, {} reconnects",
        s.recorded,
        r.in_dataset,
        out.display(),
        r.remaining,
        s.errors,
        s.abandoned,
        s.moves,
        s.reconnects
    );
    Ok(())
}
