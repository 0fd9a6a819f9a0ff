//! `pepper-agent check`: the installer's self-check.

use crate::options::{StationArgs, init_tracing, runtime};
use anyhow::Result;
use std::path::PathBuf;
use std::time::Duration;

/// The arguments of `pepper-agent check`.
#[derive(clap::Args)]
pub struct Args {
    /// Board profile.
    #[arg(long)]
    pub board: PathBuf,
    /// Model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Render a synthetic frame (a pepper at viewpoint 0's distance)
    /// instead of capturing one.
    #[arg(long)]
    pub synthetic: bool,
    /// Seconds to listen for the controller's heartbeat, 0.1..=60.
    #[arg(long, default_value_t = 2.0)]
    pub link_wait_s: f64,
    #[command(flatten)]
    pub station: StationArgs,
}

/// Runs `pepper-agent check`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        board,
        model,
        synthetic,
        link_wait_s,
        station,
    } = args;
    init_tracing("warn");
    let (lo, hi) = pepper_agent::check::LINK_WAIT_RANGE_S;
    if !(lo..=hi).contains(&link_wait_s) {
        anyhow::bail!("--link-wait-s {link_wait_s}: must be {lo}..={hi} s");
    }
    let opts = pepper_agent::check::CheckOptions {
        board,
        model,
        port: station.port,
        spool: station.spool,
        synthetic,
        link_wait: Duration::from_secs_f64(link_wait_s),
    };
    let report = runtime()?
        .block_on(async { pepper_agent::check::check(&opts, &mut std::io::stdout()).await });
    if report.failed() > 0 {
        anyhow::bail!("check: {} of the checks failed", report.failed());
    }
    Ok(())
}
