//! The reliability layer end to end, on paused tokio time: an agent endpoint
//! and a controller endpoint over an in-memory byte pipe, with losses.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use pepper_agent::link::endpoint::*;
use pepper_agent::link::{FaultyLink, Link, StreamLink};
use pepper_core::protocol::*;
use pepper_core::reliable::*;
use tokio::io::DuplexStream;
use tokio::time::Instant;

type Pipe = FaultyLink<StreamLink<DuplexStream>>;

const ACK: Duration = Duration::from_millis(100);
const MOVE_TIME: Duration = Duration::from_secs(2);

fn cfg(nonce: u64) -> NodeConfig {
    NodeConfig {
        nonce,
        retry: RetryPolicy {
            ack_timeout: ACK,
            max_sends: 4,
        },
        heartbeat: HeartbeatConfig {
            interval: Duration::from_millis(200),
            miss_limit: 3,
        },
        dedup_capacity: 8,
    }
}

fn pipes() -> (Pipe, Pipe) {
    let (a, b) = tokio::io::duplex(4096);
    (
        FaultyLink::new(StreamLink::new(a, "agent")),
        FaultyLink::new(StreamLink::new(b, "arm")),
    )
}

fn move_req() -> Request {
    Request::MoveTo {
        viewpoint: 3,
        target: Pose {
            xyz: [0.4, 0.0, 0.9],
            xyzw: [0.0, 0.0, 0.0, 1.0],
        },
    }
}

/// An emulated arm: executes each new move (counting executions), takes
/// MOVE_TIME, then replies Arrived. Runs until the agent side is dropped.
async fn run_arm<L: Link>(mut arm: Endpoint<L>, executed: Arc<AtomicU32>) -> Endpoint<L> {
    loop {
        match arm.next_event().await {
            Ok(Event::Request(Message::MoveTo(m))) => {
                executed.fetch_add(1, Ordering::SeqCst);
                let deadline = Instant::now() + MOVE_TIME;
                // Keep servicing the link (heartbeats, duplicate acks) while moving.
                loop {
                    tokio::select! {
                        _ = tokio::time::sleep_until(deadline) => break,
                        ev = arm.next_event() => if ev.is_err() { return arm; },
                    }
                }
                let reply = Message::Arrived(Arrived {
                    seq: m.seq,
                    reached: m.target,
                });
                if arm.reply(reply).await.is_err() {
                    return arm;
                }
            }
            Ok(_) => {}
            Err(_) => return arm,
        }
    }
}

/// Runs the agent's side for 50 ms so heartbeats (and nonce echoes) cross.
async fn warm_up<L: Link>(agent: &mut Endpoint<L>) {
    let _ = tokio::time::timeout(Duration::from_millis(50), async {
        loop {
            agent.next_event().await.unwrap();
        }
    })
    .await;
    assert!(agent.is_synced());
}

/// Drives the agent until its request gets an outcome; returns it and the time taken.
async fn outcome<L: Link>(agent: &mut Endpoint<L>) -> (Event, Duration) {
    let t0 = Instant::now();
    loop {
        let e = agent.next_event().await.unwrap();
        if matches!(e, Event::Reply { .. } | Event::Failed { .. }) {
            return (e, t0.elapsed());
        }
    }
}

#[tokio::test(start_paused = true)]
async fn a_move_round_trip_without_losses() {
    let (a, c) = pipes();
    let executed = Arc::new(AtomicU32::new(0));
    let arm = tokio::spawn(run_arm(Endpoint::new(c, cfg(2)), executed.clone()));
    let mut agent = Endpoint::new(a, cfg(1));
    warm_up(&mut agent).await;
    let seq = agent.request(move_req(), MOVE_TIME * 2).await.unwrap();
    assert_eq!(seq, 1);
    let (ev, took) = outcome(&mut agent).await;
    match ev {
        Event::Reply {
            request,
            reply: Message::Arrived(r),
        } => {
            assert_eq!(request.request_seq(), Some(1));
            assert_eq!(r.seq, 1);
            assert_eq!(r.reached.xyz, [0.4, 0.0, 0.9]);
        }
        other => panic!("{other:?}"),
    }
    assert!(took >= MOVE_TIME && took < MOVE_TIME + ACK, "{took:?}");
    assert_eq!(executed.load(Ordering::SeqCst), 1);
    assert_eq!(agent.stats().resends, 0);
    assert_eq!(agent.peer_nonce(), Some(2));
    arm.abort();
}

#[tokio::test(start_paused = true)]
async fn a_lost_request_is_resent_with_the_same_number() {
    let (a, c) = pipes();
    // The first copy of the move is lost on the wire.
    let mut lost = 0;
    let a = a.lose_outgoing(move |m| {
        if matches!(m, Message::MoveTo(_)) && lost == 0 {
            lost += 1;
            return true;
        }
        false
    });
    let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen2 = seen.clone();
    let c = c.lose_incoming(move |m| {
        if let Message::MoveTo(mv) = m {
            seen2.lock().unwrap().push(mv.seq);
        }
        false
    });
    let executed = Arc::new(AtomicU32::new(0));
    let arm = tokio::spawn(run_arm(Endpoint::new(c, cfg(2)), executed.clone()));
    let mut agent = Endpoint::new(a, cfg(1));
    warm_up(&mut agent).await;
    agent.request(move_req(), MOVE_TIME * 2).await.unwrap();
    let (ev, took) = outcome(&mut agent).await;
    assert!(matches!(ev, Event::Reply { .. }), "{ev:?}");
    assert!(took >= ACK + MOVE_TIME, "{took:?}");
    assert_eq!(
        *seen.lock().unwrap(),
        vec![1],
        "the resend carries number 1"
    );
    assert_eq!(agent.stats().resends, 1);
    assert_eq!(executed.load(Ordering::SeqCst), 1);
    arm.abort();
}

#[tokio::test(start_paused = true)]
async fn lost_acks_and_a_lost_reply_cause_resends_but_one_execution() {
    let (a, c) = pipes();
    // The arm's acks are all lost, and its first Arrived too: the agent
    // resends; the arm acks again, runs the move once, and replays Arrived.
    let mut arrived = 0;
    let c = c.lose_outgoing(move |m| match m {
        Message::Ack(_) => true,
        Message::Arrived(_) => {
            arrived += 1;
            arrived == 1
        }
        _ => false,
    });
    let executed = Arc::new(AtomicU32::new(0));
    let arm_ep = Endpoint::new(c, cfg(2));
    let arm = tokio::spawn(run_arm(arm_ep, executed.clone()));
    let mut agent = Endpoint::new(
        a,
        NodeConfig {
            retry: RetryPolicy {
                ack_timeout: Duration::from_millis(800),
                max_sends: 4,
            },
            ..cfg(1)
        },
    );
    warm_up(&mut agent).await;
    agent.request(move_req(), MOVE_TIME * 2).await.unwrap();
    let (ev, _) = outcome(&mut agent).await;
    assert!(matches!(ev, Event::Reply { .. }), "{ev:?}");
    assert_eq!(executed.load(Ordering::SeqCst), 1, "at-most-once execution");
    // Sends at 0, 0.8, 1.6 s (in progress, re-acked), 2.4 s (done: Arrived replayed).
    assert_eq!(agent.stats().resends, 3);
    arm.abort();
}

#[tokio::test(start_paused = true)]
async fn retries_are_bounded() {
    let (a, c) = pipes();
    // The arm hears nothing at all.
    let c = c.lose_incoming(|m| matches!(m, Message::MoveTo(_)));
    let executed = Arc::new(AtomicU32::new(0));
    let arm = tokio::spawn(run_arm(Endpoint::new(c, cfg(2)), executed.clone()));
    let mut agent = Endpoint::new(a, cfg(1));
    warm_up(&mut agent).await;
    agent.request(move_req(), MOVE_TIME * 2).await.unwrap();
    let (ev, took) = outcome(&mut agent).await;
    match ev {
        Event::Failed { request, reason } => {
            assert_eq!(reason, FailReason::NoAck);
            assert_eq!(request.request_seq(), Some(1));
        }
        other => panic!("{other:?}"),
    }
    // 4 sends, ACK apart, then one more ACK of waiting.
    assert_eq!(took, ACK * 4);
    assert_eq!(agent.stats().resends, 3);
    assert_eq!(agent.pending(), 0);
    assert_eq!(executed.load(Ordering::SeqCst), 0);
    arm.abort();
}

#[tokio::test(start_paused = true)]
async fn a_refusal_fails_the_request_with_the_report() {
    let (a, c) = pipes();
    let arm = tokio::spawn(async move {
        let mut arm = Endpoint::new(c, cfg(2));
        loop {
            if let Ok(Event::Request(m)) = arm.next_event().await {
                let seq = m.request_seq().unwrap();
                arm.reply(Message::Error(ErrorReport::new(
                    Some(seq),
                    ErrorCode::UNREACHABLE,
                    "joint limit",
                )))
                .await
                .unwrap();
            }
        }
    });
    let mut agent = Endpoint::new(a, cfg(1));
    warm_up(&mut agent).await;
    agent.request(move_req(), MOVE_TIME).await.unwrap();
    let (ev, _) = outcome(&mut agent).await;
    match ev {
        Event::Failed {
            reason: FailReason::Refused(e),
            ..
        } => assert_eq!(
            (e.code, e.text.as_str()),
            (ErrorCode::UNREACHABLE, "joint limit")
        ),
        other => panic!("{other:?}"),
    }
    arm.abort();
}

#[tokio::test(start_paused = true)]
async fn the_peer_is_declared_down_after_missed_heartbeats_and_up_again() {
    let (a, c) = pipes();
    let mut agent = Endpoint::new(a, cfg(1));
    let mut arm = Endpoint::new(c, cfg(2));
    // Both run for a second.
    let run_for = |d| tokio::time::sleep(d);
    tokio::select! {
        _ = run_for(Duration::from_secs(1)) => {}
        _ = async { loop { let _ = arm.next_event().await.unwrap(); } } => {}
        _ = async { loop { let _ = agent.next_event().await.unwrap(); } } => {}
    }
    assert!(agent.peer_is_up() && arm.peer_is_up());
    // The arm stops servicing the link (hung): no more heartbeats. The agent
    // sees PeerDown 3 intervals after the last one (sent at 1.0 s at the latest).
    let t0 = Instant::now();
    let ev = agent.next_event().await.unwrap();
    assert_eq!(ev, Event::PeerDown);
    let quiet = t0.elapsed();
    assert!(
        quiet <= Duration::from_millis(600) && quiet >= Duration::from_millis(400),
        "{quiet:?}"
    );
    assert!(!agent.peer_is_up());
    // The arm comes back: PeerUp with the same nonce, no reboot.
    let back = tokio::select! {
        ev = agent.next_event() => ev.unwrap(),
        _ = async { loop { let _ = arm.next_event().await.unwrap(); } } => unreachable!(),
    };
    assert_eq!(back, Event::PeerUp { nonce: 2 });
}

#[tokio::test(start_paused = true)]
async fn after_a_controller_reboot_old_moves_are_not_executed_and_numbers_restart() {
    let (a, c) = pipes();
    let mut agent = Endpoint::new(a, cfg(1));
    // Old controller boot (nonce 2): classify seq 1, answered by the agent.
    let mut old = Endpoint::new(c, cfg(2));
    old.request(
        Request::Classify {
            pepper_id: 5,
            camera: Pose::IDENTITY,
            target: None,
        },
        Duration::from_secs(30),
    )
    .await
    .unwrap();
    let req = loop {
        tokio::select! {
            ev = agent.next_event() => if let Event::Request(m) = ev.unwrap() { break m; },
            _ = old.next_event() => {}
        }
    };
    assert_eq!(req.request_seq(), Some(1));
    let mut vps = Viewpoints::new();
    vps.push(0).unwrap();
    let verdict = Message::Verdict(Verdict {
        seq: 1,
        pepper_id: 5,
        mature: true,
        certainty: 0.95,
        viewpoints: vps,
        expected_gain_eur: 0.0,
        cost_eur: 0.001,
        degraded: false,
    });
    agent.reply(verdict).await.unwrap();
    // The agent asks for a move; the controller reboots before reading it: a
    // new boot (nonce 3) takes over the wire, and the stale move is still in
    // the pipe for it to read.
    agent.request(move_req(), MOVE_TIME).await.unwrap();
    let mut new = Endpoint::new(old.into_link(), cfg(3));
    let mut failed = Vec::new();
    let mut controller_events = Vec::new();
    let rebooted = loop {
        tokio::select! {
            ev = agent.next_event() => match ev.unwrap() {
                Event::Failed { request, reason } => failed.push((request, reason)),
                e @ Event::PeerRebooted { .. } => break e,
                _ => {}
            },
            ev = new.next_event() => controller_events.push(ev.unwrap()),
        }
    };
    assert_eq!(rebooted, Event::PeerRebooted { old: 2, new: 3 });
    assert_eq!(failed.len(), 1);
    assert_eq!(failed[0].1, FailReason::PeerRebooted);
    assert_eq!(agent.pending(), 0);
    let resends_at_reboot = agent.stats().resends;
    // The new boot numbers from 1 again: that classify is new to the agent
    // (not answered from the old boot's cache).
    new.request(
        Request::Classify {
            pepper_id: 6,
            camera: Pose::IDENTITY,
            target: None,
        },
        Duration::from_secs(30),
    )
    .await
    .unwrap();
    let fresh = loop {
        tokio::select! {
            ev = agent.next_event() => if let Event::Request(m) = ev.unwrap() { break m; },
            ev = new.next_event() => controller_events.push(ev.unwrap()),
        }
    };
    match fresh {
        Message::Classify(c) => assert_eq!((c.seq, c.pepper_id), (1, 6)),
        other => panic!("{other:?}"),
    }
    // Run a while longer: the abandoned move is never sent again, and the new
    // boot never executes the stale copy it read (it was not yet synced).
    tokio::select! {
        _ = tokio::time::sleep(Duration::from_secs(5)) => {}
        _ = async { loop { let _ = agent.next_event().await.unwrap(); } } => {}
        _ = async { loop { controller_events.push(new.next_event().await.unwrap()); } } => {}
    }
    assert_eq!(agent.stats().resends, resends_at_reboot);
    assert!(
        !controller_events
            .iter()
            .any(|e| matches!(e, Event::Request(Message::MoveTo(_)))),
        "{controller_events:?}"
    );
    assert!(
        new.stats().unsynced >= 1,
        "the stale move was read and ignored: {:?}",
        new.stats()
    );
}

#[tokio::test(start_paused = true)]
async fn after_a_reconnect_pending_moves_fail_and_are_not_replayed() {
    let (a, c) = pipes();
    let mut agent = Endpoint::new(a, cfg(1));
    // The arm never answers on the first wire.
    let c = c.lose_outgoing(|m| matches!(m, Message::Ack(_) | Message::Arrived(_)));
    let mut arm = Endpoint::new(c, cfg(2));
    agent.request(move_req(), MOVE_TIME).await.unwrap();
    tokio::select! {
        _ = tokio::time::sleep(ACK * 2) => {}
        _ = async { loop { let _ = arm.next_event().await.unwrap(); } } => {}
    }
    // Reconnect the agent to a fresh wire (a new serial port, say).
    let (a2, c2) = pipes();
    let moves = Arc::new(AtomicU32::new(0));
    let m2 = moves.clone();
    let c2 = c2.lose_incoming(move |m| {
        if matches!(m, Message::MoveTo(_)) {
            m2.fetch_add(1, Ordering::SeqCst);
        }
        false
    });
    drop(agent.replace_link(a2));
    let mut arm2 = Endpoint::new(c2, cfg(2));
    let ev = agent.next_event().await.unwrap();
    match ev {
        Event::Failed { request, reason } => {
            assert_eq!(reason, FailReason::LinkReset);
            assert_eq!(request.request_seq(), Some(1));
        }
        other => panic!("{other:?}"),
    }
    tokio::select! {
        _ = tokio::time::sleep(Duration::from_secs(3)) => {}
        _ = async { loop { let _ = agent.next_event().await.unwrap(); } } => {}
        _ = async { loop { let _ = arm2.next_event().await.unwrap(); } } => {}
    }
    assert_eq!(
        moves.load(Ordering::SeqCst),
        0,
        "the old move was not replayed"
    );
    // Numbers go on (no reuse of 1 within this boot).
    assert_eq!(agent.request(move_req(), MOVE_TIME).await.unwrap(), 2);
}

#[tokio::test(start_paused = true)]
async fn the_endpoint_works_over_can_too() {
    use pepper_agent::link::can::{CanLink, ChannelCan, Role};
    let (a, c) = ChannelCan::pair(256);
    let agent_link = CanLink::new(a, CanIds::default(), Role::Agent, "can-agent");
    let arm_link = CanLink::new(c, CanIds::default(), Role::Controller, "can-arm");
    let executed = Arc::new(AtomicU32::new(0));
    let arm = tokio::spawn(run_arm(Endpoint::new(arm_link, cfg(2)), executed.clone()));
    let mut agent = Endpoint::new(agent_link, cfg(1));
    warm_up(&mut agent).await;
    agent.request(move_req(), MOVE_TIME * 2).await.unwrap();
    let (ev, _) = outcome(&mut agent).await;
    assert!(matches!(ev, Event::Reply { .. }), "{ev:?}");
    assert_eq!(executed.load(Ordering::SeqCst), 1);
    arm.abort();
}
