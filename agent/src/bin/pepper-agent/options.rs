//! What several commands of `pepper-agent` share: where `run` and `record`
//! meet the arm and the camera, the visual log's flags, the async runtime,
//! the shutdown signal and the log output.

use anyhow::{Context, Result};
use std::path::PathBuf;
use std::time::Duration;

/// Stack of the thread that runs the command. The fixed-capacity pipelines
/// are megabytes large and debug builds construct them on the stack before
/// boxing them (as rustc does for its own deep recursion, we run on a thread
/// with a stack that fits).
pub const STACK_BYTES: usize = 64 << 20;

/// Where `run` and `record` meet the arm and the camera.
#[derive(clap::Args)]
pub struct StationArgs {
    /// Serial port, instead of the profile's `link.path`.
    #[arg(long)]
    pub port: Option<String>,
    /// Spool directory of a `sim` camera, instead of the profile's `camera.spool`.
    #[arg(long)]
    pub spool: Option<PathBuf>,
    /// Seconds to wait for Arrived after a move, 0.001..=3600 (default:
    /// twice the viewpoint's move time plus 5 s).
    #[arg(long, value_parser = pepper_formats::ranges::arrival_timeout_s)]
    pub arrival_timeout_s: Option<f64>,
}

impl StationArgs {
    /// `--arrival-timeout-s` as a duration.
    pub fn arrival_timeout(&self) -> Result<Option<Duration>> {
        self.arrival_timeout_s
            .map(|s| {
                Duration::try_from_secs_f64(s)
                    .with_context(|| format!("--arrival-timeout-s {s}: not a duration"))
            })
            .transpose()
    }
}

/// The visual log of `run`, `offline` and `record` (feature `rerun`).
#[cfg(feature = "rerun")]
#[derive(clap::Args)]
pub struct RerunArgs {
    /// Write a visual log (every frame and depth image used, the
    /// segmentation masks, the clouds, the camera poses, the boxes and the
    /// decisions, per pepper) to this Rerun recording (.rrd; written beside
    /// it as .NAME.tmp-PID and renamed when the command ends, replacing an
    /// existing file; open it with `rerun FILE.rrd`).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Stream the visual log to a running Rerun viewer instead: HOST:PORT of
    /// its gRPC server (the viewer's default is 127.0.0.1:9876), or a
    /// `rerun+http://HOST:PORT/proxy` URL.
    #[arg(long, value_name = "ADDR", conflicts_with = "rerun")]
    pub rerun_connect: Option<String>,
}

#[cfg(feature = "rerun")]
impl RerunArgs {
    /// The target, with `--rerun FILE` checked against the command's inputs.
    pub fn target(
        self,
        inputs: &pepper_formats::safe_write::Guard,
    ) -> Result<Option<pepper_visual::RerunTarget>> {
        if let Some(f) = &self.rerun {
            inputs
                .check_as(f, pepper_formats::safe_write::FileKind::Rerun)
                .context("--rerun")?;
        }
        Ok(pepper_visual::RerunTarget::from_flags(
            self.rerun,
            self.rerun_connect,
        ))
    }
}

/// A flag that turns true on SIGINT or SIGTERM.
pub fn shutdown_signal() -> tokio::sync::watch::Receiver<bool> {
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = match signal(SignalKind::terminate()) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("no SIGTERM handler: {e}");
                let _ = tokio::signal::ctrl_c().await;
                let _ = tx.send(true);
                return;
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        tracing::info!("shutting down");
        let _ = tx.send(true);
        // Keep the sender alive so receivers see `true`, not a closed channel.
        std::future::pending::<()>().await;
    });
    rx
}

pub fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .thread_stack_size(STACK_BYTES)
        .max_blocking_threads(4)
        .build()
        .context("starting the async runtime")
}

pub fn init_tracing(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(pepper_formats::error_report::use_colour())
        .with_writer(std::io::stderr)
        .try_init();
}
