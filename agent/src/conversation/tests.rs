//! The driver's state machine on paused tokio time: a scripted handler on
//! the agent's side, a controller endpoint on the other end of an in-memory
//! pipe.

use std::path::Path;
use std::sync::{Arc, Mutex, mpsc};

use tokio::io::DuplexStream;
use tokio::time::timeout;

use super::*;
use crate::link::{Link, LinkStats, StreamLink};
use pepper_core::protocol::{Arrived, MoveTo};

/// One side of the in-memory pipe; a reopen takes the spare stream if one
/// was put there (a new "cable"), else changes nothing.
struct Pipe(StreamLink<DuplexStream>, Spare);

type Spare = Arc<Mutex<Option<DuplexStream>>>;

impl Link for Pipe {
    async fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        self.0.send(msg).await
    }
    async fn recv(&mut self) -> Result<Message, LinkError> {
        self.0.recv().await
    }
    fn stats(&self) -> LinkStats {
        self.0.stats()
    }
    fn name(&self) -> &str {
        self.0.name()
    }
}

impl Reconnect for Pipe {
    fn reconnect(&mut self) -> Result<(), LinkError> {
        if let Some(stream) = self.1.lock().unwrap().take() {
            self.0 = StreamLink::new(stream, "agent");
        }
        Ok(())
    }
}

fn pipe(stream: DuplexStream, name: &str) -> Pipe {
    Pipe(StreamLink::new(stream, name), Spare::default())
}

type Journal = Arc<Mutex<Vec<String>>>;

/// A handler that visits `tour` after viewpoint 0, then replies
/// `RECORDED`; it writes what it was told into the journal.
struct Script {
    journal: Journal,
    tour: Vec<u8>,
}

/// The fake camera: panics on one viewpoint, or waits for a go; notes the
/// named target of every request.
struct FakeWorker {
    panic_on: Option<u8>,
    gate: Option<mpsc::Receiver<()>>,
    targets: Targets,
}

/// `(viewpoint, CaptureRequest::target)` of each view taken.
type Targets = Arc<Mutex<Vec<(u8, Option<[f32; 3]>)>>>;

impl Script {
    fn note(&self, s: String) {
        self.journal.lock().unwrap().push(s);
    }
}

fn done(seq: u32, code: ErrorCode, why: &str) -> Message {
    Message::Error(ErrorReport::new(Some(seq), code, why))
}

impl Handler for Script {
    type Worker = FakeWorker;
    type Job = (Classify, Vec<u8>);
    type StepInput = ();
    type Step = u8;

    fn role(&self) -> &'static str {
        "script"
    }

    fn start(
        &mut self,
        c: &Classify,
        _nonce: u64,
    ) -> Result<(Self::Job, Isometry3<f32>), ErrorReport> {
        self.note(format!("start {}", c.pepper_id));
        if c.pepper_id == 0 {
            return Err(ErrorReport::new(
                Some(c.seq),
                ErrorCode::NO_PEPPER,
                "pepper 0",
            ));
        }
        Ok(((c.clone(), Vec::new()), c.camera.to_isometry().unwrap()))
    }

    fn step_input(&self, _job: &Self::Job, _viewpoint: u8) {}

    fn step(worker: &mut FakeWorker, _: (), request: &CaptureRequest) -> u8 {
        let v = request.key.viewpoint;
        worker.targets.lock().unwrap().push((v, request.target));
        if worker.panic_on == Some(v) {
            panic!("camera on fire at viewpoint {v}");
        }
        if let Some(gate) = &worker.gate {
            let _ = gate.recv();
        }
        v
    }

    fn after_step(
        &mut self,
        job: &mut Self::Job,
        viewpoint: u8,
        step: u8,
        move_ms: Option<f64>,
    ) -> Next {
        assert_eq!(step, viewpoint);
        self.note(format!("view {viewpoint} moved={}", move_ms.is_some()));
        job.1.push(viewpoint);
        match self.tour.get(job.1.len() - 1) {
            Some(&next) => Next::Move(next),
            None => Next::Reply(done(job.0.seq, ErrorCode::RECORDED, "done")),
        }
    }

    fn move_failed(
        &mut self,
        job: Self::Job,
        viewpoint: u8,
        failure: MoveFailure,
        _move_ms: Option<f64>,
    ) -> Option<Message> {
        self.note(format!("move {viewpoint} failed: {}", failure.why()));
        Some(done(job.0.seq, ErrorCode::UNREACHABLE, failure.why()))
    }

    fn abandon(&mut self, job: Self::Job, why: Abandon) {
        self.note(format!("abandon {} {why:?}", job.0.pepper_id));
    }

    fn abandon_queued(&mut self, c: &Classify, _nonce: u64, why: Abandon) {
        self.note(format!("abandon queued {} {why:?}", c.pepper_id));
    }
}

fn board() -> BoardProfile {
    BoardProfile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml")).unwrap()
}

fn node_cfg(nonce: u64) -> NodeConfig {
    NodeConfig::with_nonce(nonce)
}

struct Bench {
    controller: Endpoint<Pipe>,
    journal: Journal,
    shutdown: watch::Sender<bool>,
    session: JoinHandle<Result<(ConversationStats, Script), SessionError>>,
    /// The agent's next stream after a reopen.
    spare: Spare,
}

fn bench(tour: &[u8], worker: FakeWorker, queue_limit: usize) -> Bench {
    let (a, b) = tokio::io::duplex(4096);
    let journal = Journal::default();
    let script = Script {
        journal: journal.clone(),
        tour: tour.to_vec(),
    };
    let cfg = SessionConfig {
        arrival_timeout: Some(Duration::from_secs(3)),
        queue_limit,
        ..SessionConfig::with_nonce(0xA9E)
    };
    let agent_link = pipe(a, "agent");
    let spare = agent_link.1.clone();
    let talk = Conversation::new(agent_link, script, board(), cfg);
    let (shutdown, rx) = watch::channel(false);
    let session = tokio::spawn(talk.serve(worker, rx));
    Bench {
        controller: Endpoint::new(pipe(b, "controller"), node_cfg(0xC0)),
        spare,
        journal,
        shutdown,
        session,
    }
}

fn plain() -> FakeWorker {
    FakeWorker {
        panic_on: None,
        gate: None,
        targets: Targets::default(),
    }
}

fn classify(pepper_id: u32) -> Request {
    let pose = camera_pose(Point3::new(0.6, 0.0, 1.0), 0.0, 0.0, 0.25);
    Request::Classify {
        pepper_id,
        camera: Pose::from(&pose),
        target: None,
    }
}

/// The controller's next event that is not about heartbeats.
async fn next(c: &mut Endpoint<Pipe>) -> Event {
    loop {
        let ev = timeout(Duration::from_secs(60), c.next_event())
            .await
            .expect("an event within a minute")
            .expect("link up");
        if !matches!(ev, Event::PeerUp { .. } | Event::PeerDown) {
            return ev;
        }
    }
}

/// Answers each MoveTo with Arrived at its target until the Classify's reply.
async fn serve_moves(c: &mut Endpoint<Pipe>) -> (Vec<MoveTo>, Message) {
    let mut moves = Vec::new();
    loop {
        match next(c).await {
            Event::Request(Message::MoveTo(m)) => {
                moves.push(m.clone());
                let arrived = Arrived {
                    seq: m.seq,
                    reached: m.target,
                };
                c.reply(Message::Arrived(arrived)).await.unwrap();
            }
            Event::Reply { reply, .. } => return (moves, reply),
            Event::Failed { reason, .. } => return (moves, reason_message(reason)),
            other => panic!("unexpected {other:?}"),
        }
    }
}

fn reason_message(reason: FailReason) -> Message {
    match reason {
        FailReason::Refused(e) => Message::Error(e),
        other => panic!("classify failed: {other:?}"),
    }
}

/// The reply to a Classify: a verdict-like reply, or the error it was
/// refused with.
async fn outcome(c: &mut Endpoint<Pipe>) -> Message {
    match next(c).await {
        Event::Reply { reply, .. } => reply,
        Event::Failed { reason, .. } => reason_message(reason),
        other => panic!("unexpected {other:?}"),
    }
}

async fn stop(b: Bench) -> (ConversationStats, Vec<String>) {
    b.shutdown.send(true).unwrap();
    let (stats, _) = b.session.await.unwrap().unwrap();
    let j = b.journal.lock().unwrap().clone();
    (stats, j)
}

#[tokio::test(start_paused = true)]
async fn a_pepper_takes_two_extra_views_then_gets_its_reply() {
    let mut b = bench(&[3, 1], plain(), 8);
    let seq = b
        .controller
        .request(classify(7), Duration::from_secs(30))
        .await
        .unwrap();
    let (moves, reply) = serve_moves(&mut b.controller).await;
    assert_eq!(
        moves.iter().map(|m| m.viewpoint).collect::<Vec<_>>(),
        [3, 1]
    );
    // Each target follows the viewpoint geometry from the initial pose.
    let initial = classify(7);
    let Request::Classify { camera, .. } = initial else {
        unreachable!()
    };
    for m in &moves {
        let want = move_target(&board(), &camera.to_isometry().unwrap(), m.viewpoint).unwrap();
        assert_eq!(m.target, Pose::from(&want));
    }
    assert_eq!(reply, done(seq, ErrorCode::RECORDED, "done"));
    let (stats, j) = stop(b).await;
    assert_eq!(
        j,
        [
            "start 7",
            "view 0 moved=false",
            "view 3 moved=true",
            "view 1 moved=true"
        ]
    );
    assert_eq!((stats.moves, stats.reconnects), (2, 0));
}

#[tokio::test(start_paused = true)]
async fn a_named_target_reaches_every_view_of_its_pepper_only() {
    let targets = Targets::default();
    let worker = FakeWorker {
        targets: targets.clone(),
        ..plain()
    };
    let mut b = bench(&[3], worker, 8);
    let Request::Classify {
        pepper_id, camera, ..
    } = classify(7)
    else {
        unreachable!()
    };
    let target = [0.61, -0.02, 0.99];
    let named = Request::Classify {
        pepper_id,
        camera,
        target: Some(target),
    };
    // Sent as tag 7; then a pepper without a target (tag 0).
    let seq = b
        .controller
        .request(named, Duration::from_secs(30))
        .await
        .unwrap();
    let (moves, reply) = serve_moves(&mut b.controller).await;
    assert_eq!(
        (moves.len(), reply),
        (1, done(seq, ErrorCode::RECORDED, "done"))
    );
    let seq = b
        .controller
        .request(classify(8), Duration::from_secs(30))
        .await
        .unwrap();
    let (_, reply) = serve_moves(&mut b.controller).await;
    assert_eq!(reply, done(seq, ErrorCode::RECORDED, "done"));
    let (stats, j) = stop(b).await;
    assert_eq!(stats.moves, 2);
    assert_eq!(j.len(), 6, "{j:?}");
    assert_eq!(
        *targets.lock().unwrap(),
        [(0, Some(target)), (3, Some(target)), (0, None), (3, None)]
    );
}

#[tokio::test(start_paused = true)]
async fn a_refused_or_silent_move_ends_the_pepper_through_the_handler() {
    let mut b = bench(&[2], plain(), 8);
    let seq = b
        .controller
        .request(classify(4), Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Request(Message::MoveTo(m)) = next(&mut b.controller).await else {
        panic!("a move")
    };
    let refusal = ErrorReport::new(Some(m.seq), ErrorCode::UNREACHABLE, "joint limit");
    b.controller.reply(Message::Error(refusal)).await.unwrap();
    let (_, reply) = serve_moves(&mut b.controller).await;
    let why = "move refused: code 1 joint limit";
    assert_eq!(reply, done(seq, ErrorCode::UNREACHABLE, why));
    // A move acknowledged but never answered runs out of time.
    let seq = b
        .controller
        .request(classify(5), Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Request(Message::MoveTo(_)) = next(&mut b.controller).await else {
        panic!("a move")
    };
    let t0 = Instant::now();
    let Message::Error(e) = outcome(&mut b.controller).await else {
        panic!("an error reply")
    };
    assert_eq!((e.seq, e.code), (Some(seq), ErrorCode::UNREACHABLE));
    assert!(
        ["arrival timeout", "no arrival"].contains(&e.text.as_str()),
        "{}",
        e.text
    );
    assert!(
        t0.elapsed() >= Duration::from_millis(2900),
        "{:?}",
        t0.elapsed()
    );
    let (stats, j) = stop(b).await;
    assert_eq!(j[2], format!("move 2 failed: {why}"));
    assert_eq!(stats.moves, 2);
}

#[tokio::test(start_paused = true)]
async fn refusals_busy_and_wrong_requests_get_error_replies() {
    let (tx, rx) = mpsc::channel();
    let gated = FakeWorker {
        panic_on: None,
        gate: Some(rx),
        targets: Targets::default(),
    };
    let mut b = bench(&[], gated, 1);
    // Pepper 0 is refused by the handler when it starts.
    let s0 = b
        .controller
        .request(classify(0), Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Failed { reason, .. } = next(&mut b.controller).await else {
        panic!("refused")
    };
    assert_eq!(
        reason,
        FailReason::Refused(ErrorReport::new(Some(s0), ErrorCode::NO_PEPPER, "pepper 0"))
    );
    // Pepper 1 is being processed (the worker waits), pepper 2 fills the
    // queue of one, pepper 3 is refused as busy. (While the worker waits,
    // paused time stands still: nothing below needs a timer.)
    let s1 = b
        .controller
        .request(classify(1), Duration::from_secs(30))
        .await
        .unwrap();
    let s2 = b
        .controller
        .request(classify(2), Duration::from_secs(30))
        .await
        .unwrap();
    let s3 = b
        .controller
        .request(classify(3), Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Failed { reason, .. } = next(&mut b.controller).await else {
        panic!("busy")
    };
    let busy = ErrorReport::new(Some(s3), ErrorCode::BUSY, "script queue full");
    assert_eq!(reason, FailReason::Refused(busy));
    // A request the agent does not take.
    let mv = Request::MoveTo {
        viewpoint: 1,
        target: Pose::IDENTITY,
    };
    let s4 = b
        .controller
        .request(mv, Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Failed { reason, .. } = next(&mut b.controller).await else {
        panic!("bad request")
    };
    let bad = ErrorReport::new(
        Some(s4),
        ErrorCode::BAD_REQUEST,
        "agent takes Classify only",
    );
    assert_eq!(reason, FailReason::Refused(bad));
    tx.send(()).unwrap();
    tx.send(()).unwrap();
    for want in [s1, s2] {
        assert_eq!(
            outcome(&mut b.controller).await,
            done(want, ErrorCode::RECORDED, "done")
        );
    }
    let (_, j) = stop(b).await;
    assert_eq!(
        j,
        [
            "start 0",
            "start 1",
            "view 0 moved=false",
            "start 2",
            "view 0 moved=false"
        ]
    );
}

#[tokio::test(start_paused = true)]
async fn a_controller_reboot_abandons_the_pepper_in_progress_and_the_queue() {
    let (tx, rx) = mpsc::channel();
    let gated = FakeWorker {
        panic_on: None,
        gate: Some(rx),
        targets: Targets::default(),
    };
    let mut b = bench(&[], gated, 8);
    // Pepper 0 (refused at once) brings both sides in sync; then pepper 1 is
    // processed (the worker waits) and pepper 2 queued. While the worker
    // waits, paused time stands still: nothing below needs a timer.
    b.controller
        .request(classify(0), Duration::from_secs(30))
        .await
        .unwrap();
    assert!(matches!(
        next(&mut b.controller).await,
        Event::Failed { .. }
    ));
    b.controller
        .request(classify(1), Duration::from_secs(30))
        .await
        .unwrap();
    b.controller
        .request(classify(2), Duration::from_secs(30))
        .await
        .unwrap();
    // The controller reboots: same link, new nonce. The agent's heartbeat
    // back comes after it has handled the reboot.
    let link = b.controller.into_link();
    b.controller = Endpoint::new(link, node_cfg(0xC1));
    let ev = b.controller.next_event().await.unwrap();
    assert!(matches!(ev, Event::PeerUp { nonce: 0xA9E }), "{ev:?}");
    tx.send(()).unwrap();
    let s = b
        .controller
        .request(classify(3), Duration::from_secs(30))
        .await
        .unwrap();
    tx.send(()).unwrap();
    assert_eq!(
        outcome(&mut b.controller).await,
        done(s, ErrorCode::RECORDED, "done")
    );
    let (_, j) = stop(b).await;
    assert_eq!(
        j,
        [
            "start 0",
            "start 1",
            "abandon queued 2 Rebooted",
            "abandon 1 Rebooted",
            "start 3",
            "view 0 moved=false"
        ]
    );
}

#[tokio::test(start_paused = true)]
async fn a_worker_panic_ends_the_session_with_an_error_not_a_fake_link_error() {
    let burning = FakeWorker {
        panic_on: Some(2),
        gate: None,
        targets: Targets::default(),
    };
    let mut b = bench(&[2], burning, 8);
    b.controller
        .request(classify(9), Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Request(Message::MoveTo(m)) = next(&mut b.controller).await else {
        panic!("a move")
    };
    let arrived = Arrived {
        seq: m.seq,
        reached: m.target,
    };
    b.controller.reply(Message::Arrived(arrived)).await.unwrap();
    let err = timeout(Duration::from_secs(60), b.session)
        .await
        .unwrap()
        .unwrap()
        .err()
        .expect("the session fails");
    assert!(
        matches!(&err, SessionError::WorkerFailed { role: "script", reason } if reason.contains("panicked")),
        "{err}"
    );
    assert_eq!(
        journal_of(&b.journal),
        ["start 9", "view 0 moved=false", "abandon 9 WorkerFailed"]
    );
}

fn journal_of(j: &Journal) -> Vec<String> {
    j.lock().unwrap().clone()
}

#[tokio::test(start_paused = true)]
async fn shutdown_waits_for_the_pepper_in_progress() {
    let mut b = bench(&[5], plain(), 8);
    let seq = b
        .controller
        .request(classify(6), Duration::from_secs(30))
        .await
        .unwrap();
    let Event::Request(Message::MoveTo(m)) = next(&mut b.controller).await else {
        panic!("a move")
    };
    b.shutdown.send(true).unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(!b.session.is_finished(), "still moving for pepper 6");
    let arrived = Arrived {
        seq: m.seq,
        reached: m.target,
    };
    b.controller.reply(Message::Arrived(arrived)).await.unwrap();
    assert_eq!(
        outcome(&mut b.controller).await,
        done(seq, ErrorCode::RECORDED, "done")
    );
    let (stats, _) = timeout(Duration::from_secs(10), b.session)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(stats.moves, 1);
    assert_eq!(
        journal_of(&b.journal),
        ["start 6", "view 0 moved=false", "view 5 moved=true"]
    );
}

#[tokio::test(start_paused = true)]
async fn a_link_reset_abandons_the_pepper_with_error_8_and_the_next_copy_gets_it_too() {
    let mut b = bench(&[2, 4], plain(), 8);
    let s = b
        .controller
        .request(classify(1), Duration::from_secs(30))
        .await
        .unwrap();
    // The agent asks for its first move; the controller does not answer:
    // the cable is pulled (the agent's next reopen gets a new one).
    let m = match next(&mut b.controller).await {
        Event::Request(Message::MoveTo(m)) => m,
        other => panic!("expected a MoveTo, got {other:?}"),
    };
    assert_eq!(m.viewpoint, 2);
    let (a2, b2) = tokio::io::duplex(4096);
    *b.spare.lock().unwrap() = Some(a2);
    drop(b.controller);
    // On the new cable the agent answers the Classify with Error 8, and a
    // copy of it (same number) gets that reply again from the cache.
    let mut c = pipe(b2, "controller");
    async fn error_reply(c: &mut Pipe) -> ErrorReport {
        loop {
            let m = timeout(Duration::from_secs(60), c.recv())
                .await
                .expect("a message within a minute")
                .expect("link up");
            if let Message::Error(e) = m {
                return e;
            }
        }
    }
    let got = error_reply(&mut c).await;
    assert_eq!((got.seq, got.code), (Some(s), ErrorCode::ABANDONED));
    let camera = match classify(1) {
        Request::Classify { camera, .. } => camera,
        Request::MoveTo { .. } => unreachable!("classify() makes a Classify"),
    };
    let copy = Message::Classify(Classify {
        seq: s,
        pepper_id: 1,
        camera,
        target: None,
    });
    c.send(&copy).await.unwrap();
    assert_eq!(error_reply(&mut c).await, got);
    let c = Endpoint::new(c, node_cfg(0xC0));
    b.controller = c;
    let (stats, j) = stop(b).await;
    assert_eq!(stats.reconnects, 1);
    assert_eq!(j, ["start 1", "view 0 moved=false", "abandon 1 LinkReset"]);
}
