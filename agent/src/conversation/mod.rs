//! The conversation with the arm controller, one driver for `run` (the
//! agent classifying peppers) and `record` (the recorder saving views).
//! `docs/runtime.md` has the state machine.
//!
//! The controller presents a pepper with `Classify` (camera at viewpoint 0).
//! The driver queues it, takes the frame and has the [`Handler`] process it
//! on a blocking thread (the worker, with all its buffers, moves there and
//! back), so heartbeats and acknowledgements go on meanwhile. After each
//! view the handler says what next: another viewpoint ([`Next::Move`]: a
//! `MoveTo`, then the frame after `Arrived`) or the reply ([`Next::Reply`]).
//!
//! ```text
//! Idle --Classify--> Stepping(view 0) --Next::Reply--> reply, Idle
//!                        |
//!                        +--Next::Move(j)--> Moving --Arrived--> Stepping(view j) --> ...
//!                                              |
//!                                              +--timeout / Error / link reset--> Handler::move_failed
//! ```
//!
//! A controller reboot abandons its peppers without a reply; a disconnect is
//! recovered by reopening the link with backoff, and the move in flight,
//! failed by the endpoint, is not replayed. Each state owns what it needs:
//! the worker is at home while idle or moving and inside the task while a
//! frame is processed.

#[cfg(test)]
mod tests;

use std::collections::VecDeque;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use nalgebra::{Isometry3, Point3, Vector3};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio::time::{Instant, sleep_until};

use super::backoff::{Backoff, reopen_endpoint};
use super::capture::CaptureRequest;
use crate::link::endpoint::Endpoint;
use crate::link::{LinkError, Reconnect};
use pepper_core::protocol::{Classify, ErrorCode, ErrorReport, Message, Pose};
use pepper_core::reliable::{Event, FailReason, NodeConfig, Request};
use pepper_core::viewpoint::camera_pose;
use pepper_formats::board::BoardProfile;
use pepper_formats::spool::{FrameKey, FrameRequest};

/// How long a complete handler keeps answering before the session stops: a
/// controller that lost the last reply asks again and gets it from the
/// endpoint's reply cache.
const LINGER: Duration = Duration::from_secs(2);

/// Settings of a session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionConfig {
    /// Endpoint settings (nonce, resends, heartbeats).
    pub endpoint: NodeConfig,
    /// How long to wait for Arrived after a MoveTo; `None`: twice the
    /// viewpoint's move time plus 5 s.
    pub arrival_timeout: Option<Duration>,
    /// Reopen delays.
    pub backoff: Backoff,
    /// Classify requests queued while busy before further ones are refused
    /// with `busy`.
    pub queue_limit: usize,
    /// The arm's clock: its moves take this multiple of the real time they
    /// stand for (1 for a real arm; an emulated arm's `--time-scale`).
    /// A measured move time is divided by it before it updates the move-time
    /// estimate; 0: the moves are instant and not timed (`--arm-time-scale`,
    /// 0..=100).
    pub arm_time_scale: f64,
}

impl SessionConfig {
    /// Defaults with `nonce`.
    pub fn with_nonce(nonce: u64) -> Self {
        SessionConfig {
            endpoint: NodeConfig::with_nonce(nonce),
            arrival_timeout: None,
            backoff: Backoff::default(),
            queue_limit: 8,
            arm_time_scale: 1.0,
        }
    }

    /// How long to wait for Arrived after a MoveTo to `viewpoint`: the
    /// configured timeout, else twice the board's move time plus 5 s.
    pub fn arrival_timeout(&self, board: &BoardProfile, viewpoint: u8) -> Duration {
        self.arrival_timeout.unwrap_or_else(|| {
            let t = board.viewpoint(viewpoint).map_or(0.0, |v| v.move_time_s);
            Duration::from_secs_f64(2.0 * t + 5.0)
        })
    }
}

/// What to do after a view.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Take this viewpoint next (a `MoveTo`).
    Move(u8),
    /// The pepper is done: send this reply to its `Classify` (a `Verdict` or
    /// an `Error`).
    Reply(Message),
}

/// Why a move did not bring a view.
#[derive(Debug, Clone, PartialEq)]
pub enum MoveFailure {
    /// The board profile has no such viewpoint; nothing was sent.
    NoViewpoint(String),
    /// The `MoveTo` could not be sent; the link is reopened next, so a reply
    /// may be lost.
    NotSent(String),
    /// The controller refused it, never acknowledged it, never arrived, sent
    /// a bad pose, or the link was reset meanwhile.
    Failed(String),
}

impl MoveFailure {
    /// The reason, for logs and replies.
    pub fn why(&self) -> &str {
        match self {
            MoveFailure::NoViewpoint(w) | MoveFailure::NotSent(w) | MoveFailure::Failed(w) => w,
        }
    }
}

/// Why a pepper ends without a reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Abandon {
    /// The controller rebooted (it no longer knows the pepper).
    Rebooted,
    /// The controller rebooted while the arm was moving for it.
    RebootedDuringMove,
    /// The session is stopping.
    Stopped,
    /// The worker's blocking task failed (the session ends).
    WorkerFailed,
    /// The link was reopened: the controller treats the request as failed
    /// (`docs/protocol.md` section 3.1) and presents the pepper again; it is
    /// answered with Error 8 (abandoned).
    LinkReset,
}

/// What differs between serving `run` and `record`: what a view is for, and
/// what is logged. The [`Conversation`] does the talking.
pub trait Handler: Send {
    /// The camera and whatever processes its frames; it moves to a blocking
    /// thread for each view.
    type Worker: Send + 'static;
    /// One pepper in progress.
    type Job: Send + 'static;
    /// What a job lends the blocking task for one view.
    type StepInput: Send + 'static;
    /// What processing one view gave.
    type Step: Send + 'static;

    /// Who serves ("agent", "recorder"), for messages.
    fn role(&self) -> &'static str;

    /// A `Classify` leaves the queue: a job and the camera pose at viewpoint
    /// 0, or the error reply that refuses it (the handler has logged it).
    fn start(
        &mut self,
        classify: &Classify,
        controller_nonce: u64,
    ) -> Result<(Self::Job, Isometry3<f32>), ErrorReport>;

    /// What the blocking task needs to process `viewpoint` of `job`.
    fn step_input(&self, job: &Self::Job, viewpoint: u8) -> Self::StepInput;

    /// Runs on a blocking thread: capture the frame and process it.
    fn step(
        worker: &mut Self::Worker,
        input: Self::StepInput,
        request: &CaptureRequest,
    ) -> Self::Step;

    /// A view was processed (`move_ms`: the move before it, if any).
    fn after_step(
        &mut self,
        job: &mut Self::Job,
        viewpoint: u8,
        step: Self::Step,
        move_ms: Option<f64>,
    ) -> Next;

    /// The move to `viewpoint` failed: the reply to send, if any (the job
    /// ends either way).
    fn move_failed(
        &mut self,
        job: Self::Job,
        viewpoint: u8,
        failure: MoveFailure,
        move_ms: Option<f64>,
    ) -> Option<Message>;

    /// The job ends without a reply.
    fn abandon(&mut self, job: Self::Job, why: Abandon);

    /// A queued `Classify` that never started is dropped (the controller
    /// rebooted, or the link was reset).
    fn abandon_queued(&mut self, classify: &Classify, controller_nonce: u64, why: Abandon);

    /// `true` once the handler wants no more work: the session lingers
    /// briefly, then stops.
    fn complete(&self) -> bool {
        false
    }
}

/// Why a session ended early.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A link error that reopening cannot mend.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The worker's blocking task panicked: the camera and the classifier
    /// are lost with it.
    #[error("{role}'s worker failed: {reason}")]
    WorkerFailed {
        /// "agent" or "recorder".
        role: &'static str,
        /// The task's failure.
        reason: String,
    },
}

/// What the driver counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ConversationStats {
    /// `MoveTo` requests sent (or attempted).
    pub moves: u64,
    /// Link reconnects.
    pub reconnects: u64,
}

/// A pepper in progress, as the driver sees it.
struct Active<J> {
    job: J,
    classify: Classify,
    initial: Isometry3<f32>,
}

enum State<H: Handler> {
    Idle {
        worker: H::Worker,
    },
    Stepping {
        active: Box<Active<H::Job>>,
        viewpoint: u8,
        move_ms: Option<f64>,
        /// The controller rebooted or the link was reset meanwhile: drop
        /// the result (answering Error 8 after a reset).
        abandoned: Option<Abandon>,
        task: JoinHandle<(H::Worker, H::Step)>,
    },
    Moving {
        active: Box<Active<H::Job>>,
        worker: H::Worker,
        seq: u32,
        viewpoint: u8,
        sent: Instant,
        deadline: Instant,
    },
}

impl<H: Handler> State<H> {
    fn is_idle(&self) -> bool {
        matches!(self, State::Idle { .. })
    }
}

// A short-lived value on the stack; boxing the step would allocate per frame.
#[allow(clippy::large_enum_variant)]
enum Wake<H: Handler> {
    Event(Result<Event, LinkError>),
    Step(Result<(H::Worker, H::Step), tokio::task::JoinError>),
    Deadline,
    /// The shutdown flag changed (`true`: its sender is gone).
    Shutdown(bool),
}

/// What handling a wake-up gave: the next state, and a link error if one
/// interrupted it (the state is consistent either way); or the error that
/// ends the session.
type Handled<H> = Result<(State<H>, Result<(), LinkError>), SessionError>;

/// Whether a session's link error is worth a reopen: a port that vanished
/// reports EIO/EOF (a disconnect) or another I/O error; encoding errors and a
/// full outbox are bugs a reopen would not mend.
pub(crate) fn recoverable(e: &LinkError) -> bool {
    !matches!(
        e,
        LinkError::Encode { .. } | LinkError::TooManyPending { .. }
    )
}

/// Wall-clock milliseconds since the Unix epoch (0 if the clock is before it).
pub(crate) fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// Milliseconds since `t`.
pub(crate) fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The camera pose of `viewpoint` for the pepper seen from `initial` (the
/// camera at viewpoint 0): the pepper centre is `distance_0` along the
/// initial optical axis, and azimuths count from the initial heading.
pub fn move_target(
    board: &BoardProfile,
    initial: &Isometry3<f32>,
    viewpoint: u8,
) -> Option<Isometry3<f32>> {
    let v0 = board.viewpoint(0)?;
    let v = board.viewpoint(viewpoint)?;
    let eye = Point3::from(initial.translation.vector);
    let forward = initial.rotation * Vector3::z();
    let centre = eye + forward * v0.distance_m;
    let heading = libm::atan2f(forward.y, forward.x).to_degrees();
    Some(camera_pose(
        centre,
        heading + v.azimuth_deg - v0.azimuth_deg,
        v.tilt_deg,
        v.distance_m,
    ))
}

/// The text of a failed move.
/// The reply to a `Classify` abandoned after a link reset.
fn abandoned_reply(seq: u32) -> Message {
    Message::Error(ErrorReport::new(
        Some(seq),
        ErrorCode::ABANDONED,
        "abandoned after a link reset",
    ))
}

fn fail_reason(reason: &FailReason) -> String {
    match reason {
        FailReason::Refused(e) => format!("move refused: code {} {}", e.code.0, e.text),
        FailReason::NoAck => "move not acknowledged".into(),
        FailReason::NoReply => "no arrival".into(),
        FailReason::PeerRebooted => "controller rebooted".into(),
        FailReason::LinkReset => "link reset during the move".into(),
    }
}

/// Awaits the task if there is one, else never completes (a `select!` arm).
async fn join_if_any<T>(task: Option<&mut JoinHandle<T>>) -> Result<T, tokio::task::JoinError> {
    match task {
        Some(t) => t.await,
        None => std::future::pending().await,
    }
}

/// Sleeps until the deadline if there is one, else never completes.
async fn sleep_until_if_any(deadline: Option<Instant>) {
    match deadline {
        Some(d) => sleep_until(d).await,
        None => std::future::pending().await,
    }
}

/// The conversation with the controller over one link, for one handler.
pub struct Conversation<L, H> {
    endpoint: Endpoint<L>,
    handler: H,
    board: BoardProfile,
    cfg: SessionConfig,
    queue: VecDeque<(Classify, u64)>,
    stats: ConversationStats,
}

impl<L: Reconnect, H: Handler> Conversation<L, H> {
    /// A conversation on `link` for `handler`, with the board's viewpoints.
    pub fn new(link: L, handler: H, board: BoardProfile, cfg: SessionConfig) -> Self {
        Conversation {
            endpoint: Endpoint::new(link, cfg.endpoint),
            handler,
            board,
            cfg,
            queue: VecDeque::new(),
            stats: ConversationStats::default(),
        }
    }

    /// The endpoint (for its counters and nonces).
    pub fn endpoint(&self) -> &Endpoint<L> {
        &self.endpoint
    }

    /// The handler.
    pub fn handler(&self) -> &H {
        &self.handler
    }

    /// Serves `Classify` requests with `worker` until `shutdown` turns true
    /// (after the pepper in progress) or the handler is complete. Link
    /// errors are recovered by reopening the link; returns the counts and
    /// the handler.
    pub async fn serve(
        mut self,
        worker: H::Worker,
        mut shutdown: watch::Receiver<bool>,
    ) -> Result<(ConversationStats, H), SessionError> {
        tracing::info!(
            link = self.endpoint.link().name(),
            nonce = format_args!("{:016x}", self.endpoint.nonce()),
            "{} session started",
            self.handler.role()
        );
        let mut state = State::Idle { worker };
        let mut stopping = false;
        let mut linger_until: Option<Instant> = None;
        loop {
            let mut result = Ok(());
            if state.is_idle() {
                if stopping || linger_until.is_some_and(|t| Instant::now() >= t) {
                    break;
                }
                if self.handler.complete() && linger_until.is_none() {
                    tracing::info!("{}: complete", self.handler.role());
                    linger_until = Some(Instant::now() + LINGER);
                }
                (state, result) = self.start_next(state).await;
            }
            if result.is_ok() {
                let wake = {
                    let (task, deadline) = match &mut state {
                        State::Stepping { task, .. } => (Some(task), None),
                        State::Moving { deadline, .. } => (None, Some(*deadline)),
                        State::Idle { .. } => (None, linger_until),
                    };
                    let has_task = task.is_some();
                    tokio::select! {
                        r = self.endpoint.next_event() => Wake::Event(r),
                        r = join_if_any(task), if has_task => Wake::Step(r),
                        _ = sleep_until_if_any(deadline) => Wake::Deadline,
                        r = shutdown.changed(), if !stopping => Wake::Shutdown(r.is_err()),
                    }
                };
                if let Wake::Shutdown(gone) = wake {
                    stopping = gone || *shutdown.borrow();
                } else {
                    (state, result) = self.on_wake(state, wake).await?;
                }
            }
            if let Err(e) = result {
                if !recoverable(&e) {
                    self.end(state, Abandon::Stopped);
                    return Err(e.into());
                }
                if linger_until.is_some() {
                    // Complete, and the controller has gone: done.
                    tracing::info!("link closed after the work was complete: {e}");
                    break;
                }
                if !reopen_endpoint(&mut self.endpoint, self.cfg.backoff, &mut shutdown).await {
                    break;
                }
                self.stats.reconnects += 1;
                let result;
                (state, result) = self.abandon_after_reset(state).await;
                if let Err(e) = result {
                    tracing::warn!("answering abandoned requests after the reset: {e}");
                }
            }
            if stopping && state.is_idle() {
                break;
            }
        }
        self.end(state, Abandon::Stopped);
        tracing::info!(stats = ?self.stats, "{} session ended", self.handler.role());
        Ok((self.stats, self.handler))
    }

    /// Abandons the pepper in progress, if any, as the session ends.
    fn end(&mut self, state: State<H>, why: Abandon) {
        match state {
            State::Idle { .. } => {}
            State::Moving { active, .. } => self.handler.abandon(active.job, why),
            State::Stepping { active, .. } => {
                // The task finishes on its own; its result is not wanted.
                self.handler.abandon(active.job, why)
            }
        }
    }

    async fn on_wake(&mut self, state: State<H>, wake: Wake<H>) -> Handled<H> {
        match wake {
            Wake::Event(Ok(ev)) => self.on_event(state, ev).await,
            Wake::Event(Err(e)) => Ok((state, Err(e))),
            Wake::Step(Ok((worker, step))) => self.on_step(state, worker, step).await,
            Wake::Step(Err(e)) => {
                tracing::error!("{} worker failed: {e}", self.handler.role());
                if let State::Stepping { active, .. } = state {
                    self.handler.abandon(active.job, Abandon::WorkerFailed);
                }
                Err(SessionError::WorkerFailed {
                    role: self.handler.role(),
                    reason: e.to_string(),
                })
            }
            Wake::Deadline => match state {
                State::Moving { .. } => Ok(self
                    .fail_move(state, MoveFailure::Failed("arrival timeout".into()))
                    .await),
                other => Ok((other, Ok(()))),
            },
            Wake::Shutdown(_) => Ok((state, Ok(()))),
        }
    }

    /// Starts the next queued pepper, answering those that cannot start.
    async fn start_next(&mut self, state: State<H>) -> (State<H>, Result<(), LinkError>) {
        let State::Idle { worker } = state else {
            return (state, Ok(()));
        };
        while let Some((classify, nonce)) = self.queue.pop_front() {
            match self.handler.start(&classify, nonce) {
                Ok((job, initial)) => {
                    let active = Box::new(Active {
                        job,
                        classify,
                        initial,
                    });
                    let key = FrameKey {
                        request: FrameRequest::Classify,
                        nonce,
                        seq: active.classify.seq,
                        pepper_id: active.classify.pepper_id,
                        viewpoint: 0,
                    };
                    return (self.begin_step(active, worker, key, initial, None), Ok(()));
                }
                Err(refusal) => {
                    if let Err(e) = self.endpoint.reply(Message::Error(refusal)).await {
                        return (State::Idle { worker }, Err(e));
                    }
                }
            }
        }
        (State::Idle { worker }, Ok(()))
    }

    /// Hands the worker to a blocking task for one view.
    fn begin_step(
        &mut self,
        active: Box<Active<H::Job>>,
        mut worker: H::Worker,
        key: FrameKey,
        pose: Isometry3<f32>,
        move_ms: Option<f64>,
    ) -> State<H> {
        let input = self.handler.step_input(&active.job, key.viewpoint);
        let request = CaptureRequest {
            key,
            reported_pose: pose,
            target: active.classify.target,
        };
        let task = tokio::task::spawn_blocking(move || {
            let step = H::step(&mut worker, input, &request);
            (worker, step)
        });
        State::Stepping {
            active,
            viewpoint: key.viewpoint,
            move_ms,
            abandoned: None,
            task,
        }
    }

    async fn on_event(&mut self, state: State<H>, ev: Event) -> Handled<H> {
        let role = self.handler.role();
        match ev {
            Event::Request(Message::Classify(c)) => {
                if self.queue.len() >= self.cfg.queue_limit {
                    let why = format!("{role} queue full");
                    let e = ErrorReport::new(Some(c.seq), ErrorCode::BUSY, &why);
                    return Ok((state, self.endpoint.reply(Message::Error(e)).await));
                }
                let nonce = self.endpoint.peer_nonce().unwrap_or(0);
                self.queue.push_back((c, nonce));
            }
            Event::Request(other) => {
                let seq = other.request_seq();
                tracing::warn!("unexpected request from the controller: {other:?}");
                let e = ErrorReport::new(seq, ErrorCode::BAD_REQUEST, "agent takes Classify only");
                return Ok((state, self.endpoint.reply(Message::Error(e)).await));
            }
            Event::Reply {
                request: Message::MoveTo(m),
                reply: Message::Arrived(a),
            } => {
                let State::Moving {
                    active,
                    worker,
                    seq,
                    viewpoint,
                    sent,
                    deadline,
                } = state
                else {
                    tracing::debug!(seq = m.seq, "late Arrived ignored");
                    return Ok((state, Ok(())));
                };
                if seq != m.seq {
                    tracing::debug!(seq = m.seq, "late Arrived ignored");
                    let state = State::Moving {
                        active,
                        worker,
                        seq,
                        viewpoint,
                        sent,
                        deadline,
                    };
                    return Ok((state, Ok(())));
                }
                let move_ms = Some(ms_since(sent));
                match a.reached.to_isometry() {
                    Ok(reached) => {
                        let key = FrameKey {
                            request: FrameRequest::MoveTo,
                            nonce: self.endpoint.nonce(),
                            seq,
                            pepper_id: active.classify.pepper_id,
                            viewpoint,
                        };
                        return Ok((
                            self.begin_step(active, worker, key, reached, move_ms),
                            Ok(()),
                        ));
                    }
                    Err(e) => {
                        let failure = MoveFailure::Failed(format!("bad reached pose: {e}"));
                        let state = State::Moving {
                            active,
                            worker,
                            seq,
                            viewpoint,
                            sent,
                            deadline,
                        };
                        return Ok(self.fail_move(state, failure).await);
                    }
                }
            }
            Event::Reply { request, reply } => {
                tracing::debug!("unexpected reply {reply:?} to {request:?}");
            }
            Event::Failed {
                request: Message::MoveTo(m),
                reason,
            } if matches!(&state, State::Moving { seq, .. } if *seq == m.seq) => {
                if reason == FailReason::PeerRebooted {
                    // The controller no longer knows this pepper: no reply.
                    // (Event::PeerRebooted follows and abandons the queue.)
                    if let State::Moving { active, worker, .. } = state {
                        self.handler
                            .abandon(active.job, Abandon::RebootedDuringMove);
                        return Ok((State::Idle { worker }, Ok(())));
                    }
                    return Ok((state, Ok(())));
                }
                let failure = MoveFailure::Failed(fail_reason(&reason));
                return Ok(self.fail_move(state, failure).await);
            }
            Event::Failed { request, reason } => {
                tracing::debug!("request {request:?} failed: {reason:?}");
            }
            Event::PeerRebooted { old, new } => {
                tracing::warn!(
                    "controller rebooted ({old:016x} -> {new:016x}): abandoning its requests"
                );
                return Ok((self.abandon_all(state), Ok(())));
            }
            Event::PeerUp { nonce } => tracing::info!("controller up ({nonce:016x})"),
            Event::PeerDown => tracing::warn!("controller silent: down"),
            Event::PeerError(e) => {
                tracing::warn!("controller error notice: {} {}", e.code.0, e.text)
            }
        }
        Ok((state, Ok(())))
    }

    /// The link was reopened: the pepper in progress and the queued ones are
    /// abandoned and answered with Error 8, the reply a copy of their
    /// `Classify` gets too (`docs/protocol.md` section 3.1). A frame being
    /// processed is answered when its task returns.
    async fn abandon_after_reset(&mut self, state: State<H>) -> (State<H>, Result<(), LinkError>) {
        let (state, seqs) = self.abandon_presented(state, Abandon::LinkReset);
        let mut result = Ok(());
        for seq in seqs {
            result = result.and(self.endpoint.reply(abandoned_reply(seq)).await);
        }
        (state, result)
    }

    /// The controller rebooted: every pepper it presented is abandoned.
    fn abandon_all(&mut self, state: State<H>) -> State<H> {
        self.abandon_presented(state, Abandon::Rebooted).0
    }

    /// Abandons the queued peppers and the one in progress for `why`; a
    /// frame still being processed is dropped when its task returns (a
    /// reboot wins over a reset). Returns the numbers of the `Classify`
    /// requests abandoned now, in order.
    fn abandon_presented(&mut self, state: State<H>, why: Abandon) -> (State<H>, Vec<u32>) {
        let mut seqs = Vec::new();
        for (c, nonce) in std::mem::take(&mut self.queue) {
            self.handler.abandon_queued(&c, nonce, why);
            seqs.push(c.seq);
        }
        let state = match state {
            State::Idle { worker } => State::Idle { worker },
            State::Stepping {
                active,
                viewpoint,
                move_ms,
                task,
                abandoned,
            } => State::Stepping {
                active,
                viewpoint,
                move_ms,
                abandoned: match abandoned {
                    Some(Abandon::Rebooted) => Some(Abandon::Rebooted),
                    _ => Some(why),
                },
                task,
            },
            State::Moving { active, worker, .. } => {
                seqs.push(active.classify.seq);
                self.handler.abandon(active.job, why);
                State::Idle { worker }
            }
        };
        (state, seqs)
    }

    async fn on_step(&mut self, state: State<H>, worker: H::Worker, step: H::Step) -> Handled<H> {
        let State::Stepping {
            mut active,
            viewpoint,
            move_ms,
            abandoned,
            ..
        } = state
        else {
            // Only a stepping state has a task to finish.
            return Ok((State::Idle { worker }, Ok(())));
        };
        if let Some(why) = abandoned {
            let seq = active.classify.seq;
            self.handler.abandon(active.job, why);
            if why == Abandon::LinkReset {
                let e = abandoned_reply(seq);
                return Ok((State::Idle { worker }, self.endpoint.reply(e).await));
            }
            return Ok((State::Idle { worker }, Ok(())));
        }
        match self
            .handler
            .after_step(&mut active.job, viewpoint, step, move_ms)
        {
            Next::Reply(reply) => Ok((State::Idle { worker }, self.endpoint.reply(reply).await)),
            Next::Move(next) => Ok(self.request_move(active, worker, next).await),
        }
    }

    /// Sends `MoveTo` for `viewpoint`, its target from the camera pose at
    /// viewpoint 0 ([`move_target`]). Within the arrival timeout the request
    /// is sent again a few times (same number: never executed twice), so
    /// that a lost Arrived is recovered from the controller's reply cache.
    async fn request_move(
        &mut self,
        active: Box<Active<H::Job>>,
        worker: H::Worker,
        viewpoint: u8,
    ) -> (State<H>, Result<(), LinkError>) {
        let Some(target) = move_target(&self.board, &active.initial, viewpoint) else {
            let why = format!("board profile has no viewpoint {viewpoint}");
            return self
                .finish_failed(
                    active,
                    worker,
                    viewpoint,
                    MoveFailure::NoViewpoint(why),
                    None,
                )
                .await;
        };
        let timeout = self.cfg.arrival_timeout(&self.board, viewpoint);
        let resend_after = timeout / self.cfg.endpoint.retry.max_sends.max(1);
        let request = Request::MoveTo {
            viewpoint,
            target: Pose::from(&target),
        };
        self.stats.moves += 1;
        match self.endpoint.request(request, resend_after).await {
            Ok(seq) => {
                let now = Instant::now();
                let state = State::Moving {
                    active,
                    worker,
                    seq,
                    viewpoint,
                    sent: now,
                    deadline: now + timeout,
                };
                (state, Ok(()))
            }
            Err(e) => {
                let failure = MoveFailure::NotSent(format!("move not sent: {e}"));
                let (state, sent) = self
                    .finish_failed(active, worker, viewpoint, failure, None)
                    .await;
                // Reopen the link (unless answering failed in its own way).
                (state, sent.and(Err(e)))
            }
        }
    }

    /// The move in flight failed.
    async fn fail_move(
        &mut self,
        state: State<H>,
        failure: MoveFailure,
    ) -> (State<H>, Result<(), LinkError>) {
        let State::Moving {
            active,
            worker,
            viewpoint,
            sent,
            ..
        } = state
        else {
            return (state, Ok(()));
        };
        let move_ms = Some(ms_since(sent));
        self.finish_failed(active, worker, viewpoint, failure, move_ms)
            .await
    }

    /// Ends a job whose move failed, replying as the handler says.
    async fn finish_failed(
        &mut self,
        active: Box<Active<H::Job>>,
        worker: H::Worker,
        viewpoint: u8,
        failure: MoveFailure,
        move_ms: Option<f64>,
    ) -> (State<H>, Result<(), LinkError>) {
        let reply = self
            .handler
            .move_failed(active.job, viewpoint, failure, move_ms);
        let sent = match reply {
            Some(reply) => self.endpoint.reply(reply).await,
            None => Ok(()),
        };
        (State::Idle { worker }, sent)
    }
}
