//! The agent's side of `run`: classify each presented pepper (viewpoint 0,
//! eq. 1, the chosen viewpoint if it pays), answer with a `Verdict`, and log
//! one line per pepper. The [`Conversation`] does the talking. Each move the
//! arm makes updates the estimate of its viewpoint's move time
//! ([`MoveTimes`]); a pepper's views are priced at the estimates as they
//! stood when it started.

use std::time::Instant as StdInstant;

use tokio::sync::watch;
use tokio::time::Instant;

use super::capture::{Camera, CaptureError, CaptureRequest};
use super::classifier::{ClassifyError, PepperClassifier};
use super::conversation::{
    Abandon, Conversation, Handler, MoveFailure, Next, SessionConfig, SessionError, ms_since,
    unix_ms,
};
use super::log::{
    DecisionLog, LaterView, LogRecord, LoggedMoveTimes, LoggedStep, LoggedTarget, LoggedVerdict,
    Outcome, PepperTimings,
};
use super::results::{Classified, FirstLook, LaterLook};
use super::visual::{self, VisualLog};
use crate::link::Reconnect;
use crate::link::endpoint::Endpoint;
use nalgebra::Isometry3;
use pepper_core::policy::{Decided, MoveTimes};
use pepper_core::protocol::{Classify, ErrorCode, ErrorReport, Message, Verdict, Viewpoints};
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::board::BoardProfile;

/// What a session did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionStats {
    /// Verdicts sent.
    pub verdicts: u64,
    /// Of which degraded.
    pub degraded: u64,
    /// Error replies sent.
    pub errors: u64,
    /// Peppers abandoned after a controller reboot.
    pub abandoned: u64,
    /// Moves requested.
    pub moves: u64,
    /// Link reconnects.
    pub reconnects: u64,
}

/// The camera and the classifier: everything a frame needs, moved to a
/// blocking thread for each view.
pub struct Worker {
    /// Where frames come from.
    pub camera: Box<dyn Camera>,
    /// Perception and model.
    pub classifier: PepperClassifier,
    /// The visual log (`--rerun`), told of every view classified.
    pub visual: Option<Box<dyn VisualLog>>,
}

/// Why a view gave no classification.
#[derive(Debug)]
pub enum StepError {
    /// The frame could not be taken.
    Capture(CaptureError),
    /// The frame could not be classified.
    Classify(ClassifyError),
}

impl StepError {
    fn code(&self) -> ErrorCode {
        match self {
            StepError::Capture(_) => ErrorCode::CAMERA,
            StepError::Classify(ClassifyError::NoPepper(_)) => ErrorCode::NO_PEPPER,
            StepError::Classify(_) => ErrorCode::INTERNAL,
        }
    }
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::Capture(e) => write!(f, "camera: {e}"),
            StepError::Classify(e) => write!(f, "{e}"),
        }
    }
}

/// One view taken and classified.
pub enum StepResult {
    /// Viewpoint 0: the classification and the decision on an extra view.
    First(Result<FirstLook, StepError>),
    /// An extra view merged into the cloud.
    Extra(Result<LaterLook, StepError>),
}

/// What the blocking task is given for one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewInput {
    /// The viewpoint to take (0: a new pepper).
    pub viewpoint: u8,
    /// The move times the pepper's views are priced at, s (viewpoints 1..=5).
    pub move_times: [f64; CANDIDATES],
}

/// What the blocking task returns for one view.
pub struct StepOutcome {
    capture_ms: f64,
    result: StepResult,
}

/// One pepper in progress.
pub struct Job {
    classify: Classify,
    controller_nonce: u64,
    started: Instant,
    first: Option<FirstLook>,
    /// The decision after the last view classified.
    last: Option<Decided>,
    views: Vec<u8>,
    certainties: Vec<f64>,
    /// The learned policy's step after each view, when it decides.
    steps: Vec<LoggedStep>,
    /// The move times its views are priced at (the estimates when it
    /// started).
    move_times: LoggedMoveTimes,
    timings: PepperTimings,
}

/// Classifies peppers and logs the decisions.
pub struct Classifying {
    log: DecisionLog,
    variety: String,
    /// `paper` or `learned`.
    policy: &'static str,
    stats: SessionStats,
    /// What the arm's moves take, per viewpoint.
    moves: MoveTimes,
    /// Measured move times are divided by this ([`SessionConfig::arm_time_scale`]).
    arm_time_scale: f64,
}

impl Classifying {
    fn new_job(&self, classify: Classify, controller_nonce: u64) -> Job {
        Job {
            classify,
            controller_nonce,
            started: Instant::now(),
            first: None,
            last: None,
            views: Vec::new(),
            certainties: Vec::new(),
            steps: Vec::new(),
            move_times: LoggedMoveTimes::from(&self.moves),
            timings: PepperTimings::default(),
        }
    }

    /// A move to `viewpoint` arrived after `move_ms` of real time: the
    /// estimate of its move time learns it. Returns the time on the arm's
    /// clock, s.
    fn moved(&mut self, viewpoint: u8, move_ms: f64) -> Option<f64> {
        // An arm whose moves are instant (time scale 0) tells nothing.
        if self.arm_time_scale <= 0.0 {
            return None;
        }
        let took_s = move_ms / 1e3 / self.arm_time_scale;
        let before = self.moves.priced();
        let estimate = self.moves.observe(viewpoint, took_s)?;
        let i = usize::from(viewpoint) - 1;
        let priced = self.moves.priced()[i];
        tracing::debug!(viewpoint, took_s, estimate, priced, "move time");
        if priced != before[i] {
            tracing::info!(
                viewpoint,
                board_s = self.moves.board()[i],
                priced_s = priced,
                moves = self.moves.moves()[i],
                "move time priced anew"
            );
        }
        Some(took_s)
    }

    /// The reply with the last decision (`degraded` when a decided view was
    /// not taken).
    fn verdict(&mut self, job: &Job, degraded: bool, reason: Option<String>) -> Next {
        let Some(decided) = job.last else {
            // A verdict always follows a classified view.
            let why = reason.unwrap_or_else(|| "no view was classified".into());
            return self.error(job, ErrorCode::INTERNAL, why);
        };
        let mut viewpoints = Viewpoints::new();
        for &v in &job.views {
            // One view per viewpoint at most: cannot overflow six.
            let _ = viewpoints.push(v);
        }
        let verdict = Verdict {
            seq: job.classify.seq,
            pepper_id: job.classify.pepper_id,
            mature: decided.mature,
            certainty: decided.certainty as f32,
            viewpoints,
            expected_gain_eur: decided.prices.expected_gain as f32,
            cost_eur: decided.prices.cost as f32,
            degraded,
        };
        let logged = LoggedVerdict {
            mature: verdict.mature,
            certainty: decided.certainty,
            viewpoints: job.views.clone(),
        };
        self.stats.verdicts += 1;
        if degraded {
            self.stats.degraded += 1;
        }
        tracing::info!(
            pepper = verdict.pepper_id,
            mature = verdict.mature,
            certainty = verdict.certainty,
            views = ?job.views,
            degraded,
            "verdict"
        );
        self.log_job(job, Outcome::Verdict, Some(logged), degraded, reason);
        Next::Reply(Message::Verdict(verdict))
    }

    /// After a view: move on to the next view the rule asks for, or answer.
    fn decided(&mut self, job: &mut Job, decided: Decided) -> Next {
        job.last = Some(decided);
        if let Some(l) = decided.learned {
            job.steps.push(LoggedStep::from(&l));
        }
        match decided.next {
            Some(j) => Next::Move(j),
            None => self.verdict(job, false, None),
        }
    }

    /// The reply to a pepper that gave no classification.
    fn error(&mut self, job: &Job, code: ErrorCode, why: String) -> Next {
        self.log_job(job, Outcome::Error, None, false, Some(why.clone()));
        self.stats.errors += 1;
        let r = ErrorReport::new(Some(job.classify.seq), code, &why);
        Next::Reply(Message::Error(r))
    }

    fn log_job(
        &mut self,
        job: &Job,
        outcome: Outcome,
        verdict: Option<LoggedVerdict>,
        degraded: bool,
        reason: Option<String>,
    ) {
        if outcome == Outcome::Abandoned {
            self.stats.abandoned += 1;
        }
        let mut timings = job.timings.clone();
        timings.total_ms = ms_since(job.started);
        let record = LogRecord {
            time_unix_ms: unix_ms(),
            controller_nonce: format!("{:016x}", job.controller_nonce),
            classify_seq: job.classify.seq,
            pepper_id: job.classify.pepper_id,
            target: LoggedTarget::new(&job.classify, job.first.and_then(|f| f.target_offset_m)),
            variety: self.variety.clone(),
            policy: self.policy,
            outcome,
            views: job.views.clone(),
            certainties: job.certainties.clone(),
            rule: job.first.map(|f| f.paper.eq1),
            chosen_box: job.first.map(|f| f.paper.viewpoint),
            entropies: job.first.map(|f| f.entropies),
            steps: job.steps.clone(),
            move_times: job.move_times,
            verdict,
            degraded,
            reason,
            timings,
        };
        if let Err(e) = self.log.append(&record) {
            tracing::error!("decision log {}: {e}", self.log.path().display());
        }
    }
}

impl Handler for Classifying {
    type Worker = Worker;
    type Job = Job;
    type StepInput = ViewInput;
    type Step = StepOutcome;

    fn role(&self) -> &'static str {
        "agent"
    }

    fn start(
        &mut self,
        c: &Classify,
        controller_nonce: u64,
    ) -> Result<(Job, Isometry3<f32>), ErrorReport> {
        let job = self.new_job(c.clone(), controller_nonce);
        let checked = c
            .camera
            .to_isometry()
            .map_err(|e| format!("bad camera pose: {e}"))
            .and_then(|pose| {
                c.target_in_camera(&pose)
                    .map_err(|e| e.to_string())
                    .map(|_| pose)
            });
        match checked {
            Ok(pose) => Ok((job, pose)),
            Err(why) => {
                self.log_job(&job, Outcome::Error, None, false, Some(why.clone()));
                self.stats.errors += 1;
                Err(ErrorReport::new(Some(c.seq), ErrorCode::BAD_REQUEST, &why))
            }
        }
    }

    fn step_input(&self, job: &Job, viewpoint: u8) -> ViewInput {
        ViewInput {
            viewpoint: if job.first.is_none() { 0 } else { viewpoint },
            move_times: job.move_times.priced_s,
        }
    }

    fn step(worker: &mut Worker, input: ViewInput, request: &CaptureRequest) -> StepOutcome {
        let ViewInput {
            viewpoint,
            move_times,
        } = input;
        worker.classifier.price_moves(move_times);
        let first = viewpoint == 0;
        let t = StdInstant::now();
        let frame = worker.camera.capture(request);
        let capture_ms = t.elapsed().as_secs_f64() * 1e3;
        let result = match frame {
            Err(e) if first => StepResult::First(Err(StepError::Capture(e))),
            Err(e) => StepResult::Extra(Err(StepError::Capture(e))),
            Ok(frame) if first => {
                let look = worker.classifier.first_view(&frame, request.target);
                if let (Ok(l), Some(v)) = (&look, worker.visual.as_deref_mut()) {
                    let pepper = request.key.pepper_id;
                    visual::show(
                        v,
                        &worker.classifier,
                        pepper,
                        0,
                        &frame,
                        Classified::First(l),
                    );
                }
                StepResult::First(look.map_err(StepError::Classify))
            }
            Ok(frame) => {
                let look = worker.classifier.add_view(&frame, viewpoint);
                if let (Ok(l), Some(v)) = (&look, worker.visual.as_deref_mut()) {
                    let (pepper, result) = (request.key.pepper_id, Classified::Later(l));
                    visual::show(v, &worker.classifier, pepper, viewpoint, &frame, result);
                }
                StepResult::Extra(look.map_err(StepError::Classify))
            }
        };
        StepOutcome { capture_ms, result }
    }

    fn after_step(
        &mut self,
        job: &mut Job,
        viewpoint: u8,
        step: StepOutcome,
        move_ms: Option<f64>,
    ) -> Next {
        match step.result {
            StepResult::First(Err(e)) => {
                job.timings.capture0_ms = step.capture_ms;
                let why = e.to_string();
                tracing::warn!(pepper = job.classify.pepper_id, "{why}");
                self.error(job, e.code(), why)
            }
            StepResult::First(Ok(first)) => {
                job.timings.capture0_ms = step.capture_ms;
                job.timings.view0 = first.look.timings;
                job.timings.decide_ms = first.decide_ms;
                job.views.push(0);
                job.certainties.push(first.look.classification.certainty);
                job.first = Some(first);
                self.decided(job, first.decided)
            }
            StepResult::Extra(result) => {
                let took_s = move_ms.and_then(|ms| self.moved(viewpoint, ms));
                let mut later = LaterView {
                    viewpoint,
                    move_ms,
                    priced_s: job.move_times.priced_at(viewpoint),
                    took_s,
                    capture_ms: Some(step.capture_ms),
                    view: None,
                    decide_ms: None,
                    registration: None,
                };
                match result {
                    Ok(look) => {
                        later.view = Some(look.look.timings);
                        later.decide_ms = Some(look.decide_ms);
                        later.registration = look.look.view.registration.as_ref().map(Into::into);
                        if let Some(why) = later.registration.and_then(|r| r.fallback) {
                            tracing::info!(
                                pepper = job.classify.pepper_id,
                                viewpoint,
                                "registration fell back to the reported pose: {why}"
                            );
                        }
                        job.timings.record_later(later);
                        job.views.push(viewpoint);
                        job.certainties.push(look.look.classification.certainty);
                        self.decided(job, look.decided)
                    }
                    Err(e) => {
                        job.timings.record_later(later);
                        let why = format!("extra view {viewpoint}: {e}");
                        tracing::warn!(pepper = job.classify.pepper_id, "{why}");
                        self.verdict(job, true, Some(why))
                    }
                }
            }
        }
    }

    fn move_failed(
        &mut self,
        mut job: Job,
        viewpoint: u8,
        failure: MoveFailure,
        move_ms: Option<f64>,
    ) -> Option<Message> {
        job.timings.record_later(LaterView {
            viewpoint,
            move_ms,
            priced_s: job.move_times.priced_at(viewpoint),
            // It did not arrive: how long it would have taken is unknown,
            // and the estimate does not learn from it.
            took_s: None,
            capture_ms: None,
            view: None,
            decide_ms: None,
            registration: None,
        });
        if let MoveFailure::Failed(why) = &failure {
            tracing::warn!(pepper = job.classify.pepper_id, "{why}: degraded verdict");
        }
        let why = failure.why().to_string();
        // A move always follows a classified view: `verdict` answers with it.
        let next = self.verdict(&job, true, Some(why));
        match next {
            Next::Reply(m) => Some(m),
            Next::Move(_) => None,
        }
    }

    fn abandon(&mut self, job: Job, why: Abandon) {
        let why = match why {
            Abandon::Rebooted => "controller rebooted",
            Abandon::RebootedDuringMove => "controller rebooted during the move",
            Abandon::Stopped => "agent stopped",
            Abandon::WorkerFailed => "perception task failed",
            Abandon::LinkReset => "link reset: the controller treats the request as failed",
        };
        self.log_job(&job, Outcome::Abandoned, None, false, Some(why.into()));
    }

    fn abandon_queued(&mut self, c: &Classify, controller_nonce: u64, why: Abandon) {
        let job = self.new_job(c.clone(), controller_nonce);
        self.abandon(job, why);
    }
}

/// `run`'s session with the controller over a link: classify peppers until
/// shut down.
pub struct Server<L> {
    conversation: Conversation<L, Classifying>,
    worker: Worker,
}

impl<L: Reconnect> Server<L> {
    /// A session on `link`, with the worker (camera + classifier), the
    /// decision log and the board profile.
    pub fn new(
        link: L,
        worker: Worker,
        log: DecisionLog,
        board: BoardProfile,
        cfg: SessionConfig,
    ) -> Self {
        let config = *worker.classifier.config();
        let handler = Classifying {
            log,
            variety: worker.classifier.model().parts().variety.to_string(),
            policy: config.rule.name(),
            stats: SessionStats::default(),
            moves: MoveTimes::new(config.move_times, board.moves),
            arm_time_scale: cfg.arm_time_scale,
        };
        Server {
            conversation: Conversation::new(link, handler, board, cfg),
            worker,
        }
    }

    /// The endpoint (for its counters and nonces).
    pub fn endpoint(&self) -> &Endpoint<L> {
        self.conversation.endpoint()
    }

    /// Serves Classify requests until `shutdown` turns true (after the
    /// pepper in progress). Link disconnects and other I/O errors are
    /// recovered by reopening the link.
    pub async fn serve(
        self,
        shutdown: watch::Receiver<bool>,
    ) -> Result<SessionStats, SessionError> {
        let (talk, handler) = self.conversation.serve(self.worker, shutdown).await?;
        Ok(SessionStats {
            moves: talk.moves,
            reconnects: talk.reconnects,
            ..handler.stats
        })
    }
}
