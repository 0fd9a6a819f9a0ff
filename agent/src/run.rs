//! `pepper-agent run`: load, open, serve.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use tokio::sync::watch;

use super::backoff::Backoff;
use super::capture;
use super::classifier::{ClassifierConfig, PepperClassifier};
use super::conversation::SessionConfig;
use super::log::DecisionLog;
use super::serve::{Server, SessionStats, Worker};
use super::setup::Setup;
use super::station::{StationTarget, open_station};
use crate::link::endpoint::fresh_nonce;

/// What `pepper-agent run` is told.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Board profile.
    pub board: PathBuf,
    /// Model file.
    pub model: PathBuf,
    /// Decision log (appended).
    pub log: PathBuf,
    /// Serial port, overriding the profile's `link.path`.
    pub port: Option<String>,
    /// Spool directory of a `sim` camera, overriding `camera.spool`.
    pub spool: Option<PathBuf>,
    /// Arrival timeout for every move, overriding twice the move time + 5 s.
    pub arrival_timeout: Option<Duration>,
    /// The arm's moves take this multiple of the real time they stand for
    /// (`--arm-time-scale`, 1 for a real arm; [`SessionConfig::arm_time_scale`]).
    pub arm_time_scale: f64,
    /// The visual log (`--rerun`, `--rerun-connect`), if any.
    #[cfg(feature = "rerun")]
    pub rerun: Option<pepper_visual::RerunTarget>,
}

/// Loads the model and board, opens camera, log and link, and serves until
/// `shutdown` turns true.
pub async fn run(opts: RunOptions, mut shutdown: watch::Receiver<bool>) -> Result<SessionStats> {
    let setup = Setup::load(&opts.board, &opts.model)?;
    let target = StationTarget::of(&setup.board.link, opts.port.as_deref());
    let camera = capture::open(&setup.board, opts.spool.as_deref())?;
    let model = Arc::new(setup.model.clone());
    let c = &setup.board.camera;
    let classifier = PepperClassifier::new(
        model,
        ClassifierConfig::from_setup(&setup),
        c.width,
        c.height,
    )
    .context("perception buffers")?;
    #[cfg_attr(not(feature = "rerun"), allow(unused_mut))]
    let mut visual: Option<Box<dyn super::visual::VisualLog>> = None;
    #[cfg(feature = "rerun")]
    if let Some(t) = &opts.rerun {
        let log = pepper_visual::RerunLog::open(t, "pepper-agent")?;
        tracing::info!("visual log to {}", log.target());
        visual = Some(Box::new(log));
    }
    let log = DecisionLog::open(&opts.log)
        .with_context(|| format!("decision log {}", opts.log.display()))?;
    tracing::info!(
        model = %opts.model.display(),
        board = %opts.board.display(),
        camera = camera.name(),
        log = %opts.log.display(),
        "agent ready; opening {}",
        target.describe()
    );
    super::notify::ready(&shutdown);
    let Some(link) = open_station(&target, &opts.board, Backoff::default(), &mut shutdown).await?
    else {
        return Ok(SessionStats::default());
    };
    let mut cfg = SessionConfig::with_nonce(fresh_nonce());
    cfg.arrival_timeout = opts.arrival_timeout;
    cfg.arm_time_scale = opts.arm_time_scale;
    let server = Server::new(
        link,
        Worker {
            camera,
            classifier,
            visual,
        },
        log,
        setup.board.clone(),
        cfg,
    );
    Ok(server.serve(shutdown).await?)
}
