//! One side of the conversation (agent or controller) as a sans-IO state
//! machine: what arrives and the time go in; what to send and what to handle
//! come out.

use core::time::Duration;

use heapless::Deque;

use super::{
    DedupTable, FailReason, HeartbeatConfig, HeartbeatSender, MAX_PENDING, Outbox, OutboxAction,
    OutboxFull, PeerChange, PeerMonitor, Request, RequestKind, RetryPolicy, Seen, SeqAllocator,
    Timestamp,
};
use crate::protocol::{Ack, ErrorReport, Message};

/// Room for messages to send and events to handle between two drains: one
/// call adds at most a heartbeat, an acknowledgement and a reply, or one
/// resend or failure per pending request.
const QUEUE: usize = 2 * MAX_PENDING + 4;

/// Something the session must handle.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A new request from the peer (already acknowledged). Answer it with
    /// [`Node::reply`]; copies of it are acknowledged but not reported.
    Request(Message),
    /// The reply ([`Message::Arrived`] or [`Message::Verdict`]) to a request of ours.
    Reply {
        /// Our request.
        request: Message,
        /// The peer's reply.
        reply: Message,
    },
    /// A request of ours failed; it will not be sent again.
    Failed {
        /// Our request.
        request: Message,
        /// Why.
        reason: FailReason,
    },
    /// An error notice not tied to a request.
    PeerError(ErrorReport),
    /// The peer is up: first heartbeat, or heartbeats again after [`Event::PeerDown`].
    PeerUp {
        /// Its boot nonce.
        nonce: u64,
    },
    /// The peer restarted. Pending requests were failed just before this event
    /// ([`FailReason::PeerRebooted`]) and the duplicate table was cleared.
    PeerRebooted {
        /// The nonce before.
        old: u64,
        /// The new nonce.
        new: u64,
    },
    /// The peer missed `miss_limit` heartbeats.
    PeerDown,
}

/// A node's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig {
    /// Our boot nonce: random per boot, never 0.
    pub nonce: u64,
    /// Resend policy for our requests.
    pub retry: RetryPolicy,
    /// Heartbeat timing.
    pub heartbeat: HeartbeatConfig,
    /// Incoming request numbers remembered for duplicate suppression
    /// (`1..=`[`super::MAX_DEDUP`]).
    pub dedup_capacity: usize,
}

impl NodeConfig {
    /// Defaults ([`RetryPolicy::default`], [`HeartbeatConfig::default`], 32
    /// remembered requests) with `nonce`.
    pub fn with_nonce(nonce: u64) -> Self {
        NodeConfig {
            nonce,
            retry: RetryPolicy::default(),
            heartbeat: HeartbeatConfig::default(),
            dedup_capacity: 32,
        }
    }
}

/// Counts kept by a [`Node`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeStats {
    /// Resends of our requests.
    pub resends: u64,
    /// Duplicate incoming requests (acknowledged again, not executed).
    pub duplicates: u64,
    /// Cached replies sent again for duplicate requests.
    pub replies_resent: u64,
    /// Acks and replies for requests that were not pending (late or repeated).
    pub stale: u64,
    /// Requests ignored (not acknowledged) because the peer had not yet echoed
    /// our nonce: possibly meant for an earlier boot of ours.
    pub unsynced: u64,
    /// Messages or events dropped because their queue was full (a caller
    /// that does not drain the node after each call; 0 in the runtime).
    pub overflows: u64,
    /// Requests never executed for their number: 0 (never used; not
    /// acknowledged), or too old for the duplicate window (acknowledged).
    pub refused_numbers: u64,
}

/// One side of the conversation over fixed memory.
///
/// Feed it every message that arrives ([`Node::on_message`]) and call
/// [`Node::poll`] by [`Node::next_deadline`]; after each call send what
/// [`Node::pop_outgoing`] gives, in order, and handle what
/// [`Node::pop_event`] gives.
#[derive(Clone, Debug)]
pub struct Node<I> {
    cfg: NodeConfig,
    seq: SeqAllocator,
    outbox: Outbox<I>,
    dedup: DedupTable,
    peer: PeerMonitor<I>,
    heartbeat: HeartbeatSender<I>,
    outgoing: Deque<Message, QUEUE>,
    events: Deque<Event, QUEUE>,
    stats: NodeStats,
    /// The peer's last heartbeat echoed our nonce.
    synced: bool,
}

impl<I: Timestamp> Node<I> {
    /// A node whose first heartbeat is due at `now`.
    pub fn new(cfg: NodeConfig, now: I) -> Self {
        Node {
            cfg,
            seq: SeqAllocator::new(),
            outbox: Outbox::new(cfg.retry),
            dedup: DedupTable::new(cfg.dedup_capacity),
            peer: PeerMonitor::new(cfg.heartbeat),
            heartbeat: HeartbeatSender::new(cfg.nonce, cfg.heartbeat.interval, now),
            outgoing: Deque::new(),
            events: Deque::new(),
            stats: NodeStats::default(),
            synced: false,
        }
    }

    /// Numbers and tracks a request and queues it for sending (after a
    /// heartbeat, if one is due); its outcome comes later as [`Event::Reply`]
    /// or [`Event::Failed`]. The reply is expected within `reply_timeout` of
    /// the acknowledgement, else the request is sent again.
    pub fn request(
        &mut self,
        req: Request,
        reply_timeout: Duration,
        now: I,
    ) -> Result<u32, OutboxFull> {
        if !self.outbox.has_room() {
            return Err(OutboxFull);
        }
        self.heartbeat_if_due(now);
        let seq = self.seq.allocate();
        let msg = req.into_message(seq);
        self.outbox.track(msg.clone(), reply_timeout, now)?;
        self.send(msg);
        Ok(seq)
    }

    /// Forgets request `seq` without an event (it could not be sent: it must
    /// not be resent later).
    pub fn withdraw(&mut self, seq: u32) {
        self.outbox.withdraw(seq);
    }

    /// Queues the reply to a peer's request ([`Message::Arrived`],
    /// [`Message::Verdict`], or an [`ErrorReport`] with `seq: Some`) and
    /// remembers it for copies of that request. Other messages are just queued.
    pub fn reply(&mut self, reply: Message) {
        if let Some(seq) = reply.reply_seq() {
            let kind = RequestKind::answered_kind(&reply)
                .or_else(|| self.dedup.in_progress_kind(seq))
                .unwrap_or(RequestKind::Classify);
            self.dedup.complete(kind, seq, reply.clone());
        }
        self.send(reply);
    }

    /// Queues a message outside the request/reply scheme (an error notice).
    pub fn notify(&mut self, msg: Message) {
        self.send(msg);
    }

    /// Does what is due at `now`: a heartbeat, resends, requests given up,
    /// the peer declared down.
    pub fn poll(&mut self, now: I) {
        self.heartbeat_if_due(now);
        for action in self.outbox.poll(now) {
            match action {
                OutboxAction::Resend(m) => {
                    self.stats.resends += 1;
                    self.send(m);
                }
                OutboxAction::GaveUp { request, reason } => {
                    self.event(Event::Failed { request, reason });
                }
            }
        }
        if let Some(PeerChange::Down) = self.peer.poll(now) {
            self.event(Event::PeerDown);
        }
    }

    /// When [`Node::poll`] next has something to do.
    pub fn next_deadline(&self) -> I {
        let mut deadline = self.heartbeat.next_due();
        for d in [self.outbox.next_deadline(), self.peer.deadline()]
            .into_iter()
            .flatten()
        {
            deadline = deadline.min(d);
        }
        deadline
    }

    /// A message arrived at `now`.
    pub fn on_message(&mut self, m: Message, now: I) {
        if let (Some(seq), Some(kind)) = (m.request_seq(), RequestKind::of(&m)) {
            if seq == 0 {
                // Never a number: not acknowledged, never executed.
                self.stats.refused_numbers += 1;
                return;
            }
            if !self.synced {
                // Not acknowledged: if it is for this boot, the peer resends
                // it once it has heard (and echoed) our nonce.
                self.stats.unsynced += 1;
                return;
            }
            self.send(Message::Ack(Ack { seq }));
            match self.dedup.check(kind, seq) {
                Seen::New => self.event(Event::Request(m)),
                Seen::TooOld => self.stats.refused_numbers += 1,
                Seen::InProgress => self.stats.duplicates += 1,
                Seen::Done(reply) => {
                    self.stats.duplicates += 1;
                    self.stats.replies_resent += 1;
                    self.send(reply);
                }
            }
            return;
        }
        match m {
            Message::Ack(a) => {
                if !self.outbox.on_ack(a.seq, now) {
                    self.stats.stale += 1;
                }
            }
            Message::Heartbeat(hb) => {
                let change = self.peer.on_heartbeat(&hb, now);
                self.synced = hb.peer_nonce != 0 && hb.peer_nonce == self.cfg.nonce;
                self.on_peer_change(change, now);
            }
            Message::Error(e) if e.seq.is_none() => self.event(Event::PeerError(e)),
            reply => {
                let seq = reply.reply_seq().unwrap_or(0);
                match self.outbox.on_reply(seq, &reply) {
                    Some(request) => self.event(match reply {
                        Message::Error(e) => Event::Failed {
                            request,
                            reason: FailReason::Refused(e),
                        },
                        reply => Event::Reply { request, reply },
                    }),
                    None => self.stats.stale += 1,
                }
            }
        }
    }

    /// The link was reopened at `now`: pending requests fail with
    /// [`FailReason::LinkReset`] (they are not replayed), messages not yet
    /// sent are dropped, a heartbeat is due at once, and the peer's silence
    /// clock restarts.
    pub fn reconnected(&mut self, now: I) {
        self.outgoing.clear();
        for request in self.outbox.abandon_all() {
            self.event(Event::Failed {
                request,
                reason: FailReason::LinkReset,
            });
        }
        self.heartbeat.send_now(now);
        self.peer.restart_clock(now);
    }

    /// The next message to send.
    pub fn pop_outgoing(&mut self) -> Option<Message> {
        self.outgoing.pop_front()
    }

    /// The next event to handle.
    pub fn pop_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    /// `true` while events wait to be handled.
    pub fn has_events(&self) -> bool {
        !self.events.is_empty()
    }

    /// `true` once the peer's heartbeats echo our nonce: its requests are
    /// executed only then (earlier ones are ignored and resent by the peer).
    pub fn is_synced(&self) -> bool {
        self.synced
    }

    /// Our boot nonce.
    pub fn nonce(&self) -> u64 {
        self.cfg.nonce
    }

    /// The peer's boot nonce, once heard.
    pub fn peer_nonce(&self) -> Option<u64> {
        self.peer.nonce()
    }

    /// `true` while the peer's heartbeats arrive in time.
    pub fn peer_is_up(&self) -> bool {
        self.peer.is_up()
    }

    /// Requests of ours still pending.
    pub fn pending(&self) -> usize {
        self.outbox.len()
    }

    /// Counters.
    pub fn stats(&self) -> NodeStats {
        self.stats
    }

    fn heartbeat_if_due(&mut self, now: I) {
        if let Some(hb) = self.heartbeat.due(now, self.peer.nonce()) {
            self.send(Message::Heartbeat(hb));
        }
    }

    fn on_peer_change(&mut self, change: Option<PeerChange>, now: I) {
        match change {
            Some(PeerChange::Rebooted { old, new }) => {
                for request in self.outbox.abandon_all() {
                    self.event(Event::Failed {
                        request,
                        reason: FailReason::PeerRebooted,
                    });
                }
                self.dedup.clear();
                self.event(Event::PeerRebooted { old, new });
                // Echo the new nonce at once so the peer may execute requests.
                self.heartbeat.send_now(now);
            }
            Some(PeerChange::Up { nonce }) => {
                self.event(Event::PeerUp { nonce });
                self.heartbeat.send_now(now);
            }
            _ => {}
        }
    }

    fn send(&mut self, m: Message) {
        if self.outgoing.push_back(m).is_err() {
            self.stats.overflows += 1;
        }
    }

    fn event(&mut self, e: Event) {
        if self.events.push_back(e).is_err() {
            self.stats.overflows += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Arrived, Heartbeat, Pose};
    use std::time::Instant;
    use std::vec::Vec;

    const NONCE: u64 = 0xA6E47;
    const PEER: u64 = 0xC0417;

    fn cfg() -> NodeConfig {
        NodeConfig {
            retry: RetryPolicy {
                ack_timeout: Duration::from_millis(100),
                max_sends: 3,
            },
            heartbeat: HeartbeatConfig {
                interval: Duration::from_millis(500),
                miss_limit: 3,
            },
            ..NodeConfig::with_nonce(NONCE)
        }
    }

    fn drain(n: &mut Node<Instant>) -> Vec<Message> {
        core::iter::from_fn(|| n.pop_outgoing()).collect()
    }

    fn hb(nonce: u64, peer_nonce: u64) -> Message {
        hb_n(nonce, peer_nonce, 0)
    }

    fn hb_n(nonce: u64, peer_nonce: u64, count: u32) -> Message {
        Message::Heartbeat(Heartbeat {
            nonce,
            peer_nonce,
            count,
        })
    }

    fn mv() -> Request {
        Request::MoveTo {
            viewpoint: 2,
            target: Pose::IDENTITY,
        }
    }

    /// A node that has heard the peer echo its nonce.
    fn synced(t0: Instant) -> Node<Instant> {
        let mut n = Node::new(cfg(), t0);
        n.poll(t0);
        n.on_message(hb(PEER, NONCE), t0);
        assert_eq!(n.pop_event(), Some(Event::PeerUp { nonce: PEER }));
        n.poll(t0);
        drain(&mut n);
        n
    }

    fn classify_n(seq: u32) -> Message {
        Request::Classify {
            pepper_id: 3,
            camera: Pose::IDENTITY,
            target: None,
        }
        .into_message(seq)
    }

    #[test]
    fn number_zero_kinds_and_the_window_decide_what_runs() {
        let t0 = Instant::now();
        let mut n = synced(t0);
        // Seq 0 is never a number: no Ack, no event.
        n.on_message(classify_n(0), t0);
        assert_eq!((drain(&mut n), n.pop_event()), (Vec::new(), None));
        assert_eq!(n.stats().refused_numbers, 1);
        // A wrong-direction MoveTo 5, refused; then a Classify 5 is new.
        let wrong = mv().into_message(5);
        n.on_message(wrong.clone(), t0);
        assert_eq!(n.pop_event(), Some(Event::Request(wrong.clone())));
        let refused = Message::Error(ErrorReport::new(
            Some(5),
            crate::protocol::ErrorCode::BAD_REQUEST,
            "agent takes Classify only",
        ));
        n.reply(refused.clone());
        drain(&mut n);
        n.on_message(classify_n(5), t0);
        assert_eq!(n.pop_event(), Some(Event::Request(classify_n(5))));
        assert_eq!(drain(&mut n), [Message::Ack(Ack { seq: 5 })]);
        // The MoveTo's copy still gets its own cached refusal.
        n.on_message(wrong, t0);
        assert_eq!(drain(&mut n), [Message::Ack(Ack { seq: 5 }), refused]);
        // 40 more classifies: a copy of 5 now is too old: acknowledged,
        // never run again.
        for seq in 6..=45 {
            n.on_message(classify_n(seq), t0);
            assert_eq!(n.pop_event(), Some(Event::Request(classify_n(seq))));
        }
        drain(&mut n);
        n.on_message(classify_n(5), t0);
        assert_eq!(drain(&mut n), [Message::Ack(Ack { seq: 5 })]);
        assert_eq!(n.pop_event(), None);
        assert_eq!(n.stats().refused_numbers, 2);
    }

    #[test]
    fn a_reply_of_the_wrong_kind_does_not_end_a_request() {
        let t0 = Instant::now();
        let mut n = synced(t0);
        let seq = n.request(mv(), Duration::from_secs(5), t0).unwrap();
        drain(&mut n);
        let verdict = Message::Verdict(crate::protocol::Verdict {
            seq,
            pepper_id: 1,
            mature: true,
            certainty: 1.0,
            viewpoints: crate::protocol::Viewpoints::new(),
            expected_gain_eur: 0.0,
            cost_eur: 0.0,
            degraded: false,
        });
        n.on_message(verdict, t0);
        assert_eq!((n.pop_event(), n.stats().stale, n.pending()), (None, 1, 1));
        let arrived = Message::Arrived(Arrived {
            seq,
            reached: Pose::IDENTITY,
        });
        n.on_message(arrived.clone(), t0);
        assert_eq!(
            n.pop_event(),
            Some(Event::Reply {
                request: mv().into_message(seq),
                reply: arrived
            })
        );
    }

    #[test]
    fn heartbeats_echo_the_peer_and_requests_wait_for_the_echo() {
        let t0 = Instant::now();
        let mut n = Node::new(cfg(), t0);
        n.poll(t0);
        assert_eq!(drain(&mut n), [hb(NONCE, 0)]);
        // A request before the peer has echoed our nonce is ignored.
        let classify = Request::Classify {
            pepper_id: 3,
            camera: Pose::IDENTITY,
            target: None,
        }
        .into_message(1);
        n.on_message(classify.clone(), t0);
        assert_eq!((drain(&mut n), n.pop_event()), (Vec::new(), None));
        assert_eq!(n.stats().unsynced, 1);
        // The peer's heartbeat echoes us: up, and our heartbeat goes at once.
        n.on_message(hb(PEER, NONCE), t0);
        assert!(n.is_synced());
        assert_eq!(n.pop_event(), Some(Event::PeerUp { nonce: PEER }));
        n.poll(t0);
        assert_eq!(drain(&mut n), [hb_n(NONCE, PEER, 1)]);
        // Now acknowledged and reported once; a copy is acknowledged only,
        // and after the reply a copy gets the reply again.
        n.on_message(classify.clone(), t0);
        n.on_message(classify.clone(), t0);
        let ack = Message::Ack(Ack { seq: 1 });
        assert_eq!(drain(&mut n), [ack.clone(), ack.clone()]);
        assert_eq!(n.pop_event(), Some(Event::Request(classify.clone())));
        assert_eq!(n.pop_event(), None);
        let err = Message::Error(ErrorReport::new(
            Some(1),
            crate::protocol::ErrorCode::NO_PEPPER,
            "none",
        ));
        n.reply(err.clone());
        n.on_message(classify, t0);
        assert_eq!(drain(&mut n), [err.clone(), ack, err]);
        assert_eq!((n.stats().duplicates, n.stats().replies_resent), (2, 1));
    }

    #[test]
    fn a_request_is_resent_until_acked_and_then_replied() {
        let t0 = Instant::now();
        let mut n = synced(t0);
        let seq = n.request(mv(), Duration::from_secs(2), t0).unwrap();
        let sent = drain(&mut n);
        assert_eq!(sent, [mv().into_message(seq)]);
        assert_eq!(n.next_deadline(), t0 + Duration::from_millis(100));
        n.poll(t0 + Duration::from_millis(100));
        assert_eq!(drain(&mut n), sent);
        n.on_message(Message::Ack(Ack { seq }), t0 + Duration::from_millis(150));
        assert_eq!(n.next_deadline(), t0 + Duration::from_millis(500));
        let arrived = Message::Arrived(Arrived {
            seq,
            reached: Pose::IDENTITY,
        });
        n.on_message(arrived.clone(), t0 + Duration::from_secs(1));
        assert_eq!(
            n.pop_event(),
            Some(Event::Reply {
                request: mv().into_message(seq),
                reply: arrived.clone()
            })
        );
        // A late copy of the reply is stale.
        n.on_message(arrived, t0 + Duration::from_secs(1));
        assert_eq!((n.pop_event(), n.stats().stale), (None, 1));
        assert_eq!((n.pending(), n.stats().resends), (0, 1));
    }

    #[test]
    fn a_reboot_or_a_reconnect_fails_pending_requests_without_replay() {
        let t0 = Instant::now();
        let mut n = synced(t0);
        let a = n.request(mv(), Duration::from_secs(2), t0).unwrap();
        n.on_message(hb(PEER + 1, 0), t0);
        assert_eq!(
            n.pop_event(),
            Some(Event::Failed {
                request: mv().into_message(a),
                reason: FailReason::PeerRebooted
            })
        );
        assert_eq!(
            n.pop_event(),
            Some(Event::PeerRebooted {
                old: PEER,
                new: PEER + 1
            })
        );
        assert!(!n.is_synced());
        let b = n.request(mv(), Duration::from_secs(2), t0).unwrap();
        n.reconnected(t0);
        assert_eq!(drain(&mut n), []);
        assert_eq!(
            n.pop_event(),
            Some(Event::Failed {
                request: mv().into_message(b),
                reason: FailReason::LinkReset
            })
        );
        // Nothing is resent later.
        n.poll(t0 + Duration::from_secs(10));
        assert!(
            drain(&mut n)
                .iter()
                .all(|m| matches!(m, Message::Heartbeat(_)))
        );
    }

    #[test]
    fn the_outbox_limit_is_refused_not_overflowed() {
        let t0 = Instant::now();
        let mut n = synced(t0);
        for _ in 0..MAX_PENDING {
            n.request(mv(), Duration::from_secs(2), t0).unwrap();
            drain(&mut n);
        }
        assert_eq!(n.request(mv(), Duration::from_secs(2), t0), Err(OutboxFull));
        // Every pending request resends, then gives up, in one poll: all of
        // it fits between drains.
        for k in 1..=3 {
            n.poll(t0 + Duration::from_millis(100 * k));
            let sent = drain(&mut n);
            assert_eq!(sent.len(), if k < 3 { MAX_PENDING } else { 0 }, "poll {k}");
        }
        assert_eq!(core::iter::from_fn(|| n.pop_event()).count(), MAX_PENDING);
        assert_eq!(n.stats().overflows, 0);
        n.withdraw(1);
        assert_eq!(n.pending(), 0);
    }
}
