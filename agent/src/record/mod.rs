//! `pepper-agent record`: capture a labelled dataset (the dataset format of
//! `docs/dataset-format.md`) from the board's camera and arm, as the paper's
//! lab did: the controller presents each pepper at viewpoint 0, the recorder
//! moves the camera through viewpoints 1..=5 and saves all six views.
//!
//! * [`book`]: which labelled shots are wanted and recorded, and how a shot
//!   lands in the dataset whole;
//! * [`recorder`]: what the recorder does with each presented pepper (the
//!   [`conversation`](super::conversation) does the talking).

pub mod book;
pub mod recorder;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use tokio::sync::watch;

use super::backoff::Backoff;
use super::capture;
use super::log::DecisionLog;
use super::station::{StationTarget, open_station};
use crate::link::endpoint::fresh_nonce;
pub use book::{ShotBook, Unwanted};
use pepper_formats::board::BoardProfile;
pub use recorder::{RecordConfig, RecordLine, RecordOutcome, RecordStats, Recorder};

/// What `pepper-agent record` is told.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Board profile (camera, link, viewpoints and their move times).
    pub board: PathBuf,
    /// The output dataset folder (created; an existing one is continued).
    pub out: PathBuf,
    /// The shots to record, in the `labels.csv` format.
    pub labels: PathBuf,
    /// The record log (default `<out>/record-log.jsonl`).
    pub log: Option<PathBuf>,
    /// Serial port, overriding the profile's `link.path`.
    pub port: Option<String>,
    /// Spool directory of a `sim` camera, overriding `camera.spool`.
    pub spool: Option<PathBuf>,
    /// Arrival timeout for every move, overriding twice the move time + 5 s.
    pub arrival_timeout: Option<Duration>,
    /// Keep serving after every labelled shot is recorded.
    pub keep_serving: bool,
    /// The visual log (`--rerun`, `--rerun-connect`), if any.
    #[cfg(feature = "rerun")]
    pub rerun: Option<pepper_visual::RerunTarget>,
}

/// What a recording did, and the dataset it left.
#[derive(Debug)]
pub struct RecordReport {
    /// Counters of this run.
    pub stats: RecordStats,
    /// Shots in the dataset now (this run's and earlier runs').
    pub in_dataset: usize,
    /// Labelled shots still missing.
    pub remaining: usize,
}

/// Loads the board and the labels, opens camera, log and link, and records
/// until every labelled shot is in the dataset or `shutdown` turns true.
pub async fn record(
    opts: RecordOptions,
    mut shutdown: watch::Receiver<bool>,
) -> Result<RecordReport> {
    let board = BoardProfile::load(&opts.board)?;
    let target = StationTarget::of(&board.link, opts.port.as_deref());
    let book = ShotBook::open(&opts.out, &opts.labels)?;
    if book.remaining() == 0 {
        return Ok(RecordReport {
            stats: RecordStats::default(),
            in_dataset: book.recorded().len(),
            remaining: 0,
        });
    }
    let camera = capture::open(&board, opts.spool.as_deref())?;
    #[cfg(feature = "rerun")]
    let visual = opts
        .rerun
        .as_ref()
        .map(|t| pepper_visual::RerunLog::open(t, "pepper-agent"))
        .transpose()?;
    let log_path = opts
        .log
        .clone()
        .unwrap_or_else(|| opts.out.join("record-log.jsonl"));
    let log = DecisionLog::open(&log_path)
        .with_context(|| format!("record log {}", log_path.display()))?;
    tracing::info!(
        board = %opts.board.display(),
        camera = camera.name(),
        out = %opts.out.display(),
        remaining = book.remaining(),
        "recorder ready; opening {}",
        target.describe()
    );
    let Some(link) = open_station(&target, &opts.board, Backoff::default(), &mut shutdown).await?
    else {
        return Ok(RecordReport {
            stats: RecordStats::default(),
            in_dataset: book.recorded().len(),
            remaining: book.remaining(),
        });
    };
    let mut cfg = RecordConfig::with_nonce(fresh_nonce());
    cfg.session.arrival_timeout = opts.arrival_timeout;
    cfg.stop_when_complete = !opts.keep_serving;
    let recorder = Recorder::new(link, camera, book, log, board, cfg);
    #[cfg(feature = "rerun")]
    let recorder = match visual {
        Some(visual) => recorder.with_visual_log(Box::new(visual)),
        None => recorder,
    };
    let (stats, book) = recorder.serve(shutdown).await?;
    Ok(RecordReport {
        stats,
        in_dataset: book.recorded().len(),
        remaining: book.remaining(),
    })
}
