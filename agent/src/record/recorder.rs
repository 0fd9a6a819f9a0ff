//! The recorder's side of the conversation with the arm controller.
//!
//! The controller presents a pepper as in a classification run (`Classify`
//! with the camera at viewpoint 0). The recorder takes that frame, then sends
//! `MoveTo` for viewpoints 1..=5 in turn (targets from
//! [`crate::conversation::move_target`], the same geometry as `run`), takes
//! the frame after each `Arrived` with the pose the controller reports, and
//! writes every view into the shot's staging folder. With all six views the
//! shot is committed to the dataset ([`ShotBook::commit`]) and the `Classify`
//! is answered with [`ErrorCode::RECORDED`]. A failed capture or move throws
//! the shot away and answers with the failure; a controller reboot abandons
//! it. One JSON line per presented pepper goes to the record log.

use std::path::PathBuf;

use nalgebra::Isometry3;
use serde::Serialize;
use tokio::sync::watch;
use tokio::time::Instant;

use super::super::capture::{Camera, CaptureError, CaptureRequest};
use super::super::conversation::{
    Abandon, Conversation, Handler, MoveFailure, Next, SessionConfig, SessionError, ms_since,
    unix_ms,
};
use super::super::log::DecisionLog;
use super::super::visual::VisualLog;
use super::book::ShotBook;
use crate::link::Reconnect;
use pepper_core::protocol::{Classify, ErrorCode, ErrorReport, Message};
use pepper_core::segment::SegmentParams;
use pepper_formats::board::{BoardProfile, SegmentProfile};
use pepper_formats::dataset::{DatasetError, ShotLabel, VIEWPOINTS, View, write_view};

/// Settings of a recording session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordConfig {
    /// Link, timeouts and queue, as for `run`.
    pub session: SessionConfig,
    /// Stop once every labelled shot is recorded.
    pub stop_when_complete: bool,
}

impl RecordConfig {
    /// [`SessionConfig::with_nonce`]'s defaults; stop when complete.
    pub fn with_nonce(nonce: u64) -> Self {
        RecordConfig {
            session: SessionConfig::with_nonce(nonce),
            stop_when_complete: true,
        }
    }
}

/// What a recording session did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Shots committed to the dataset.
    pub recorded: u64,
    /// Peppers answered with an error (unlabelled, capture or move failed).
    pub errors: u64,
    /// Peppers abandoned because the controller rebooted.
    pub abandoned: u64,
    /// MoveTo requests sent.
    pub moves: u64,
    /// Link reconnects.
    pub reconnects: u64,
}

/// How a presented pepper ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordOutcome {
    /// All six views are in the dataset.
    Recorded,
    /// Not recorded; an error reply was sent.
    Error,
    /// The controller rebooted; nothing was sent.
    Abandoned,
}

/// One view taken.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ViewTaken {
    /// Viewpoint.
    pub viewpoint: u8,
    /// From MoveTo to Arrived, ms (none for viewpoint 0).
    pub move_ms: Option<f64>,
    /// Waiting for, reading and writing the frame, ms.
    pub capture_ms: f64,
}

/// One line of the record log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordLine {
    /// Wall-clock time of the reply, ms since the Unix epoch.
    pub time_unix_ms: u64,
    /// The controller's boot nonce (16 hex digits).
    pub controller_nonce: String,
    /// The Classify's sequence number.
    pub classify_seq: u32,
    /// The pepper.
    pub pepper_id: u32,
    /// The shot's repetition, once a labelled shot was chosen.
    pub repetition: Option<u8>,
    /// How it ended.
    pub outcome: RecordOutcome,
    /// The shot's folder in the dataset, when recorded.
    pub shot_dir: Option<PathBuf>,
    /// The views taken, in order.
    pub views: Vec<ViewTaken>,
    /// Why it was not recorded.
    pub reason: Option<String>,
    /// From the Classify to the reply, ms.
    pub total_ms: f64,
}

/// A shot in progress.
pub struct Shot {
    classify: Classify,
    controller_nonce: u64,
    label: ShotLabel,
    staged: PathBuf,
    started: Instant,
    views: Vec<ViewTaken>,
}

/// The camera, and the visual log when one was asked for (`--rerun`).
pub struct RecordWorker {
    camera: Box<dyn Camera>,
    visual: Option<Box<dyn VisualLog>>,
}

/// What a view of a shot needs: the staging folder, and the segmentation
/// thresholds of the shot's variety (for the visual log's mask).
pub struct ViewInput {
    dir: PathBuf,
    segment: SegmentParams,
}

/// Takes one frame and writes it as view `viewpoint` into `dir`.
fn take_view(
    worker: &mut RecordWorker,
    request: &CaptureRequest,
    input: &ViewInput,
) -> Result<(), String> {
    let dir = &input.dir;
    let frame = worker
        .camera
        .capture(request)
        .map_err(|e: CaptureError| format!("camera: {e}"))?;
    if let Some(visual) = &mut worker.visual {
        let key = &request.key;
        visual.frame(key.pepper_id, key.viewpoint, &frame, Some(&input.segment));
    }
    let k = &frame.camera.intrinsics;
    let view = View {
        viewpoint: request.key.viewpoint,
        camera: frame.camera,
        width: k.width,
        height: k.height,
        rgb: frame.rgb.to_vec(),
        depth: frame.depth.to_vec(),
        truth_mask: None,
        truth: None,
    };
    write_view(dir, &view).map_err(|e: DatasetError| format!("writing the view: {e}"))
}

/// Records shots and logs each presented pepper.
pub struct Recording {
    book: ShotBook,
    segment: SegmentProfile,
    log: DecisionLog,
    stop_when_complete: bool,
    stats: RecordStats,
}

impl Recording {
    fn line(&self, shot: &Shot, outcome: RecordOutcome, reason: Option<String>) -> RecordLine {
        RecordLine {
            time_unix_ms: unix_ms(),
            controller_nonce: format!("{:016x}", shot.controller_nonce),
            classify_seq: shot.classify.seq,
            pepper_id: shot.classify.pepper_id,
            repetition: shot.label.repetition,
            outcome,
            shot_dir: None,
            views: shot.views.clone(),
            reason,
            total_ms: ms_since(shot.started),
        }
    }

    /// Throws the shot away; the reply answers the Classify with `code`.
    fn fail(&mut self, shot: &Shot, code: ErrorCode, why: String) -> Message {
        tracing::warn!(pepper = shot.classify.pepper_id, "not recorded: {why}");
        self.finish(shot, RecordOutcome::Error, Some(why.clone()));
        Message::Error(ErrorReport::new(Some(shot.classify.seq), code, &why))
    }

    /// Commits the shot to the dataset; the reply says so, or why not.
    fn commit(&mut self, shot: &Shot) -> Message {
        match self.book.commit(&shot.label, &shot.staged) {
            Ok(dir) => {
                self.count(RecordOutcome::Recorded);
                let rel = dir
                    .strip_prefix(self.book.out())
                    .map(|p| p.to_path_buf())
                    .unwrap_or(dir);
                tracing::info!(
                    pepper = shot.classify.pepper_id,
                    shot = %rel.display(),
                    remaining = self.book.remaining(),
                    "recorded"
                );
                let mut line = self.line(shot, RecordOutcome::Recorded, None);
                line.shot_dir = Some(rel);
                self.append(&line);
                Message::Error(ErrorReport::new(
                    Some(shot.classify.seq),
                    ErrorCode::RECORDED,
                    "recorded 6 views",
                ))
            }
            Err(e) => self.fail(shot, ErrorCode::INTERNAL, format!("saving the shot: {e}")),
        }
    }

    /// Throws away a shot that ended without being recorded (an error or
    /// abandoned), counts it and logs it.
    fn finish(&mut self, shot: &Shot, outcome: RecordOutcome, reason: Option<String>) {
        self.book.discard(&shot.staged);
        self.count(outcome);
        let line = self.line(shot, outcome, reason);
        self.append(&line);
    }

    fn count(&mut self, outcome: RecordOutcome) {
        match outcome {
            RecordOutcome::Recorded => self.stats.recorded += 1,
            RecordOutcome::Error => self.stats.errors += 1,
            RecordOutcome::Abandoned => self.stats.abandoned += 1,
        }
    }

    /// Counts and logs a pepper no shot was claimed for.
    fn log_unclaimed(&mut self, c: &Classify, nonce: u64, outcome: RecordOutcome, why: &str) {
        self.count(outcome);
        let line = RecordLine {
            time_unix_ms: unix_ms(),
            controller_nonce: format!("{nonce:016x}"),
            classify_seq: c.seq,
            pepper_id: c.pepper_id,
            repetition: None,
            outcome,
            shot_dir: None,
            views: Vec::new(),
            reason: Some(why.to_string()),
            total_ms: 0.0,
        };
        self.append(&line);
    }

    fn append(&mut self, line: &RecordLine) {
        if let Err(e) = self.log.append(line) {
            tracing::error!("record log {}: {e}", self.log.path().display());
        }
    }
}

impl Handler for Recording {
    type Worker = RecordWorker;
    type Job = Shot;
    /// The shot's staging folder and segmentation thresholds.
    type StepInput = ViewInput;
    /// Whether the view was written, and the milliseconds it took.
    type Step = (Result<(), String>, f64);

    fn role(&self) -> &'static str {
        "recorder"
    }

    fn start(&mut self, c: &Classify, nonce: u64) -> Result<(Shot, Isometry3<f32>), ErrorReport> {
        let claimed = self
            .book
            .claim(c.pepper_id, &[])
            .map_err(|e| (ErrorCode::BAD_REQUEST, e.to_string()))
            .and_then(|label| {
                let pose = c
                    .camera
                    .to_isometry()
                    .map_err(|e| (ErrorCode::BAD_REQUEST, format!("bad camera pose: {e}")))?;
                let staged = self
                    .book
                    .stage(&label)
                    .map_err(|e| (ErrorCode::INTERNAL, e.to_string()))?;
                Ok((label, pose, staged))
            });
        match claimed {
            Ok((label, initial, staged)) => {
                let shot = Shot {
                    classify: c.clone(),
                    controller_nonce: nonce,
                    label,
                    staged,
                    started: Instant::now(),
                    views: Vec::new(),
                };
                Ok((shot, initial))
            }
            Err((code, why)) => {
                tracing::warn!(pepper = c.pepper_id, "not recorded: {why}");
                self.log_unclaimed(c, nonce, RecordOutcome::Error, &why);
                Err(ErrorReport::new(Some(c.seq), code, &why))
            }
        }
    }

    fn step_input(&self, shot: &Shot, _viewpoint: u8) -> ViewInput {
        ViewInput {
            dir: shot.staged.clone(),
            segment: *self.segment.for_variety(shot.label.variety),
        }
    }

    fn step(
        worker: &mut RecordWorker,
        input: ViewInput,
        request: &CaptureRequest,
    ) -> (Result<(), String>, f64) {
        let t = std::time::Instant::now();
        let result = take_view(worker, request, &input);
        (result, t.elapsed().as_secs_f64() * 1e3)
    }

    fn after_step(
        &mut self,
        shot: &mut Shot,
        viewpoint: u8,
        (result, capture_ms): (Result<(), String>, f64),
        move_ms: Option<f64>,
    ) -> Next {
        if let Err(why) = result {
            let why = format!("viewpoint {viewpoint}: {why}");
            return Next::Reply(self.fail(shot, ErrorCode::CAMERA, why));
        }
        shot.views.push(ViewTaken {
            viewpoint,
            move_ms,
            capture_ms,
        });
        let next = viewpoint + 1;
        if next >= VIEWPOINTS {
            Next::Reply(self.commit(shot))
        } else {
            Next::Move(next)
        }
    }

    fn move_failed(
        &mut self,
        shot: Shot,
        viewpoint: u8,
        failure: MoveFailure,
        _move_ms: Option<f64>,
    ) -> Option<Message> {
        match failure {
            MoveFailure::NoViewpoint(why) => Some(self.fail(&shot, ErrorCode::INTERNAL, why)),
            MoveFailure::NotSent(why) => {
                self.finish(&shot, RecordOutcome::Error, Some(why));
                None
            }
            MoveFailure::Failed(why) => {
                let why = format!("viewpoint {viewpoint}: {why}");
                Some(self.fail(&shot, ErrorCode::UNREACHABLE, why))
            }
        }
    }

    fn abandon(&mut self, shot: Shot, why: Abandon) {
        let why = match why {
            Abandon::Rebooted | Abandon::RebootedDuringMove => "controller rebooted",
            Abandon::LinkReset => "link reset",
            Abandon::Stopped => "stopped",
            Abandon::WorkerFailed => "capture task failed",
        };
        self.finish(&shot, RecordOutcome::Abandoned, Some(why.into()));
    }

    fn abandon_queued(&mut self, c: &Classify, nonce: u64, why: Abandon) {
        let why = match why {
            Abandon::LinkReset => "link reset",
            _ => "controller rebooted",
        };
        self.log_unclaimed(c, nonce, RecordOutcome::Abandoned, why);
    }

    fn complete(&self) -> bool {
        self.stop_when_complete && self.book.remaining() == 0
    }
}

/// The recorder on a link.
pub struct Recorder<L> {
    conversation: Conversation<L, Recording>,
    worker: RecordWorker,
}

impl<L: Reconnect> Recorder<L> {
    /// A recorder on `link` taking frames from `camera` into `book`, logging
    /// to `log`.
    pub fn new(
        link: L,
        camera: Box<dyn Camera>,
        book: ShotBook,
        log: DecisionLog,
        board: BoardProfile,
        cfg: RecordConfig,
    ) -> Self {
        tracing::info!(
            out = %book.out().display(),
            remaining = book.remaining(),
            "recording"
        );
        let handler = Recording {
            book,
            segment: board.segment,
            log,
            stop_when_complete: cfg.stop_when_complete,
            stats: RecordStats::default(),
        };
        Recorder {
            conversation: Conversation::new(link, handler, board, cfg.session),
            worker: RecordWorker {
                camera,
                visual: None,
            },
        }
    }

    /// Sends every frame taken to `visual` (`--rerun`).
    pub fn with_visual_log(mut self, visual: Box<dyn VisualLog>) -> Self {
        self.worker.visual = Some(visual);
        self
    }

    /// The dataset being recorded.
    pub fn book(&self) -> &ShotBook {
        &self.conversation.handler().book
    }

    /// Serves the controller until `shutdown` turns true or (with
    /// `stop_when_complete`) every labelled shot is recorded.
    pub async fn serve(
        self,
        shutdown: watch::Receiver<bool>,
    ) -> Result<(RecordStats, ShotBook), SessionError> {
        let (talk, handler) = self.conversation.serve(self.worker, shutdown).await?;
        let stats = RecordStats {
            moves: talk.moves,
            reconnects: talk.reconnects,
            ..handler.stats
        };
        Ok((stats, handler.book))
    }
}
