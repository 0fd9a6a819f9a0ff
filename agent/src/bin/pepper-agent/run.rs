//! `pepper-agent run`: serves the arm controller.

#[cfg(feature = "rerun")]
use crate::options::RerunArgs;
use crate::options::{StationArgs, init_tracing, runtime, shutdown_signal};
use anyhow::Result;
use pepper_agent::run::{RunOptions, run as run_agent};
use pepper_formats::safe_write::{FileKind, ForceArg, Guard};
use std::path::PathBuf;

/// The arguments of `pepper-agent run`.
#[derive(clap::Args)]
pub struct Args {
    /// Board profile (camera, viewpoints, costs, link).
    #[arg(long)]
    pub board: PathBuf,
    /// Model file (.pcm, from `pepper-train train`).
    #[arg(long)]
    pub model: PathBuf,
    /// Decision log, JSON lines (appended, never truncated).
    #[arg(long, default_value = "pepper-decisions.jsonl")]
    pub log: PathBuf,
    #[command(flatten)]
    pub station: StationArgs,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
    /// The arm's moves take this multiple of real time, 0..=100: an emulated
    /// arm's `--time-scale` (measured move times are divided by it before
    /// they update the move-time estimate; 0: moves are not timed, the
    /// board's times are priced; docs/runtime.md).
    #[arg(long, default_value_t = 1.0, value_parser = pepper_formats::ranges::time_scale)]
    pub arm_time_scale: f64,
    #[cfg(feature = "rerun")]
    #[command(flatten)]
    pub visual: RerunArgs,
}

/// Runs `pepper-agent run`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        board,
        model,
        log,
        station,
        force,
        arm_time_scale,
        #[cfg(feature = "rerun")]
        visual,
    } = args;
    init_tracing("info");
    // The decision log is appended to: it must be one already (or nothing).
    force
        .on(Guard::new().input(&board).input(&model))
        .check_as(&log, FileKind::DecisionLog)?;
    #[cfg(feature = "rerun")]
    let rerun = visual.target(
        &force
            .on(Guard::new())
            .input(&board)
            .input(&model)
            .input(&log),
    )?;
    let opts = RunOptions {
        #[cfg(feature = "rerun")]
        rerun,
        board,
        model,
        log,
        arrival_timeout: station.arrival_timeout()?,
        arm_time_scale,
        port: station.port,
        spool: station.spool,
    };
    let stats = runtime()?.block_on(async { run_agent(opts, shutdown_signal()).await })?;
    eprintln!(
        "pepper-agent: {} verdicts ({} degraded), {} errors, {} abandoned, {} moves, {} reconnects",
        stats.verdicts,
        stats.degraded,
        stats.errors,
        stats.abandoned,
        stats.moves,
        stats.reconnects
    );
    Ok(())
}
