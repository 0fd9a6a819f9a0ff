//! `pepper-sim arm`: the arguments and the program.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use pepper_formats::VarietyChoice;
use pepper_formats::board::LinkProfile;
use pepper_formats::safe_write::{FileKind, ForceArg, Guard};

use super::faults::FaultSpec;
use super::target::{self, Detector};
use super::{Arm, ArmConfig};

/// Arguments of `pepper-sim arm`.
#[derive(Args, Debug, Clone)]
pub struct ArmArgs {
    /// Serial port of the controller side; with --create-pty, where to
    /// publish the pty (a symlink to its slave) for the agent to open.
    #[arg(long)]
    port: PathBuf,
    /// Create a pseudo-terminal and publish it at --port.
    #[arg(long)]
    create_pty: bool,
    /// The peppers: `sim:SEED` (rendered on demand) or a dataset folder.
    #[arg(long)]
    dataset: String,
    /// Spool directory where the frames go (the agent's --spool).
    #[arg(long)]
    spool: PathBuf,
    /// Board profile: viewpoints and move times [default: boards/sim.toml,
    /// or the copy built into the program].
    #[arg(long)]
    board: Option<PathBuf>,
    /// Move times are multiplied by this (0.01: a 6.5 s move takes 65 ms), 0..=100.
    #[arg(long, default_value_t = 1.0, value_parser = pepper_formats::ranges::time_scale)]
    time_scale: f64,
    /// A fault to inject, `KIND[=RATE]`: drop, corrupt, duplicate, garbage
    /// (per frame), delay, no-arrival (per move), reboot, disconnect (per
    /// pepper). Repeatable.
    #[arg(long = "fault")]
    faults: Vec<FaultSpec>,
    /// Seed of the fault dice.
    #[arg(long, default_value_t = 1)]
    fault_seed: u64,
    /// How much later than its move time a delayed arrival comes, seconds.
    #[arg(long, default_value_t = 3.0)]
    delay_s: f64,
    /// How long a disconnect keeps the port closed, seconds.
    #[arg(long, default_value_t = 0.3)]
    disconnect_s: f64,
    /// Which varieties.
    #[arg(long, value_enum, default_value = "both")]
    variety: VarietyChoice,
    /// At most this many peppers.
    #[arg(long)]
    peppers: Option<usize>,
    /// Skip this many peppers first.
    #[arg(long, default_value_t = 0)]
    skip: usize,
    /// Seconds to wait for a verdict after the Classify was acknowledged.
    #[arg(long, default_value_t = 30.0)]
    classify_timeout_s: f64,
    /// Write the report (truth, verdicts, move executions) here, JSON lines.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Name no target in Classify (protocol revision 1's message, for an
    /// agent that predates targets): the agent takes the pepper nearest the
    /// optical axis.
    #[arg(long, conflicts_with_all = ["target_sigma_m", "target_seed"])]
    no_target: bool,
    /// Standard deviation of the named target's error on each base-frame
    /// axis, metres, 0..=0.1 (the emulated detector: truth + N(0, sigma)).
    #[arg(long, default_value_t = target::DEFAULT_SIGMA_M, value_parser = target::sigma_m)]
    target_sigma_m: f64,
    /// Seed of the target errors (one draw per pepper and repetition).
    #[arg(long, default_value_t = 1)]
    target_seed: u64,
    /// `--force`: the report may replace a file of another kind.
    #[command(flatten)]
    force: ForceArg,
}

fn seconds(name: &str, v: f64) -> Result<Duration> {
    Duration::try_from_secs_f64(v)
        .with_context(|| format!("--{name} {v}: not a duration in seconds"))
}

/// Runs `pepper-sim arm`.
pub fn run(a: ArmArgs) -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(pepper_formats::error_report::use_colour())
        .init();
    if let Some(report) = &a.report {
        a.force
            .on(Guard::new().input_opt(a.board.as_deref()).input(&a.dataset))
            .check_as(report, FileKind::JsonLines)
            .context("--report")?;
    }
    let board = pepper_sim::rig::profile_or_default(a.board.as_deref())?;
    let baud = match &board.link {
        LinkProfile::Serial { baud, .. } => *baud,
        LinkProfile::Can { .. } => 115_200,
    };
    let cfg = ArmConfig {
        port: a.port,
        create_pty: a.create_pty,
        baud,
        dataset: a.dataset,
        spool: a.spool,
        board,
        time_scale: a.time_scale,
        faults: a.faults,
        fault_seed: a.fault_seed,
        delay: seconds("delay-s", a.delay_s)?,
        disconnect_gap: seconds("disconnect-s", a.disconnect_s)?,
        variety: a.variety.only(),
        peppers: a.peppers,
        skip: a.skip,
        classify_timeout: seconds("classify-timeout-s", a.classify_timeout_s)?,
        max_attempts: 10,
        report: a.report,
        target: (!a.no_target).then_some(Detector {
            sigma_m: a.target_sigma_m,
            seed: a.target_seed,
        }),
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let summary = Arm::new(cfg)?.run().await?;
        let reused: Vec<_> = summary.moves.iter().filter(|m| m.executions != 1).collect();
        eprintln!(
            "arm: {} peppers, {} moves ({} executed more than once), faults {:?}",
            summary.peppers,
            summary.moves.len(),
            reused.len(),
            summary.faults
        );
        Ok(())
    })
}
