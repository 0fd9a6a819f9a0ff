//! Our requests awaiting acknowledgement or reply: resends and give-ups.

use core::time::Duration;

use heapless::Vec;

use super::Timestamp;
use super::seq::RequestKind;
use crate::protocol::{ErrorReport, Message};

/// Requests of ours that can be pending at once (the agent has at most one
/// move in flight, a controller one classify per pepper in view).
pub const MAX_PENDING: usize = 8;

/// When to resend a request and when to give up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RetryPolicy {
    /// How long to wait for an `Ack` before resending.
    pub ack_timeout: Duration,
    /// Sends of one request at most, the first included (>= 1).
    pub max_sends: u32,
}

impl Default for RetryPolicy {
    /// 250 ms, 4 sends.
    fn default() -> Self {
        RetryPolicy {
            ack_timeout: Duration::from_millis(250),
            max_sends: 4,
        }
    }
}

/// Why a request of ours failed.
#[derive(Clone, Debug, PartialEq)]
pub enum FailReason {
    /// No acknowledgement after `max_sends` sends.
    NoAck,
    /// Acknowledged, but no reply after `max_sends` sends.
    NoReply,
    /// The peer answered with an error report.
    Refused(ErrorReport),
    /// The peer rebooted (new nonce); the request was dropped, not replayed.
    PeerRebooted,
    /// The link was reconnected; the request was dropped, not replayed.
    LinkReset,
}

#[derive(Clone, Debug)]
struct Pending<I> {
    seq: u32,
    request: Message,
    sends: u32,
    acked: bool,
    deadline: I,
    reply_timeout: Duration,
}

/// What the [`Outbox`] wants done now.
#[derive(Clone, Debug, PartialEq)]
pub enum OutboxAction {
    /// Send this request again (same sequence number).
    Resend(Message),
    /// Stop: the request failed.
    GaveUp {
        /// The request.
        request: Message,
        /// [`FailReason::NoAck`] or [`FailReason::NoReply`].
        reason: FailReason,
    },
}

/// [`Outbox::track`] refused a request: [`MAX_PENDING`] are pending already.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{MAX_PENDING} requests are pending already")]
pub struct OutboxFull;

/// Our requests awaiting acknowledgement or reply, at most [`MAX_PENDING`].
#[derive(Clone, Debug)]
pub struct Outbox<I> {
    policy: RetryPolicy,
    pending: Vec<Pending<I>, MAX_PENDING>,
}

impl<I: Timestamp> Outbox<I> {
    /// An empty outbox.
    pub fn new(policy: RetryPolicy) -> Self {
        Outbox {
            policy,
            pending: Vec::new(),
        }
    }

    /// Tracks `request` (a classify or move), just sent for the first time at
    /// `now`; its reply is due `reply_timeout` after the acknowledgement.
    /// Returns `Ok(false)` (and tracks nothing) for a message that is not a
    /// request; a request with the number of a pending one replaces it.
    pub fn track(
        &mut self,
        request: Message,
        reply_timeout: Duration,
        now: I,
    ) -> Result<bool, OutboxFull> {
        let Some(seq) = request.request_seq() else {
            return Ok(false);
        };
        self.pending.retain(|p| p.seq != seq);
        self.pending
            .push(Pending {
                seq,
                request,
                sends: 1,
                acked: false,
                deadline: now + self.policy.ack_timeout,
                reply_timeout,
            })
            .map_err(|_| OutboxFull)?;
        Ok(true)
    }

    /// `true` when another request can be tracked.
    pub fn has_room(&self) -> bool {
        !self.pending.is_full()
    }

    /// An acknowledgement of `seq` arrived; `false` if it was not pending.
    pub fn on_ack(&mut self, seq: u32, now: I) -> bool {
        match self.pending.iter_mut().find(|p| p.seq == seq) {
            Some(p) => {
                if !p.acked {
                    p.acked = true;
                    p.deadline = now + p.reply_timeout;
                }
                true
            }
            None => false,
        }
    }

    /// A reply to `seq` arrived: when it is a reply the pending request's kind
    /// can get ([`RequestKind::answered_by`]) the request is done and returned;
    /// `None` for a stale, duplicate or mismatched reply (the request stays).
    pub fn on_reply(&mut self, seq: u32, reply: &Message) -> Option<Message> {
        let i = self.pending.iter().position(|p| {
            p.seq == seq && RequestKind::of(&p.request).is_some_and(|k| k.answered_by(reply))
        })?;
        Some(self.pending.swap_remove(i).request)
    }

    /// Forgets request `seq` (it could not be sent); `true` if it was pending.
    pub fn withdraw(&mut self, seq: u32) -> bool {
        let before = self.pending.len();
        self.pending.retain(|p| p.seq != seq);
        self.pending.len() != before
    }

    /// Resends and failures due at `now`, one per pending request at most.
    pub fn poll(&mut self, now: I) -> Vec<OutboxAction, MAX_PENDING> {
        let mut out = Vec::new();
        let policy = self.policy;
        self.pending.retain_mut(|p| {
            if p.deadline > now {
                return true;
            }
            let (action, keep) = if p.sends >= policy.max_sends {
                let reason = if p.acked {
                    FailReason::NoReply
                } else {
                    FailReason::NoAck
                };
                let request = p.request.clone();
                (OutboxAction::GaveUp { request, reason }, false)
            } else {
                p.sends += 1;
                p.acked = false;
                p.deadline = now + policy.ack_timeout;
                (OutboxAction::Resend(p.request.clone()), true)
            };
            // One action per pending request: `out` has room for all.
            let _ = out.push(action);
            keep
        });
        out
    }

    /// The earliest resend or give-up time.
    pub fn next_deadline(&self) -> Option<I> {
        self.pending.iter().map(|p| p.deadline).min()
    }

    /// Drops every pending request (they are not to be replayed); returns them
    /// by deadline (ties keep their order in the table).
    pub fn abandon_all(&mut self) -> Vec<Message, MAX_PENDING> {
        let mut v: Vec<(usize, Pending<I>), MAX_PENDING> = core::mem::take(&mut self.pending)
            .into_iter()
            .enumerate()
            .collect();
        v.sort_unstable_by_key(|(i, p)| (p.deadline, *i));
        v.into_iter().map(|(_, p)| p.request).collect()
    }

    /// Pending requests.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// `true` when nothing is pending.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// How many times request `seq` has been sent, if pending.
    pub fn sends(&self, seq: u32) -> Option<u32> {
        self.pending.iter().find(|p| p.seq == seq).map(|p| p.sends)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Ack, Pose};
    use crate::reliable::Request;
    use std::time::Instant;

    fn mv(seq: u32) -> Message {
        Request::MoveTo {
            viewpoint: 1,
            target: Pose::IDENTITY,
        }
        .into_message(seq)
    }

    fn actions(v: Vec<OutboxAction, MAX_PENDING>) -> std::vec::Vec<OutboxAction> {
        v.into_iter().collect()
    }

    #[test]
    fn outbox_resends_same_request_then_gives_up() {
        let t0 = Instant::now();
        let ack = Duration::from_millis(100);
        let mut o = Outbox::new(RetryPolicy {
            ack_timeout: ack,
            max_sends: 3,
        });
        assert_eq!(o.track(mv(9), Duration::from_secs(5), t0), Ok(true));
        assert_eq!(
            o.track(Message::Ack(Ack { seq: 1 }), Duration::ZERO, t0),
            Ok(false)
        );
        assert_eq!(actions(o.poll(t0 + ack / 2)), []);
        assert_eq!(actions(o.poll(t0 + ack)), [OutboxAction::Resend(mv(9))]);
        assert_eq!(actions(o.poll(t0 + 2 * ack)), [OutboxAction::Resend(mv(9))]);
        assert_eq!(o.sends(9), Some(3));
        assert_eq!(
            actions(o.poll(t0 + 3 * ack)),
            [OutboxAction::GaveUp {
                request: mv(9),
                reason: FailReason::NoAck
            }]
        );
        assert!(o.is_empty());
    }

    #[test]
    fn outbox_waits_for_the_reply_after_the_ack() {
        let t0 = Instant::now();
        let ack = Duration::from_millis(100);
        let reply = Duration::from_secs(2);
        let mut o = Outbox::new(RetryPolicy {
            ack_timeout: ack,
            max_sends: 2,
        });
        o.track(mv(4), reply, t0).unwrap();
        assert!(o.on_ack(4, t0 + ack / 2));
        assert!(!o.on_ack(5, t0));
        assert_eq!(o.next_deadline(), Some(t0 + ack / 2 + reply));
        assert_eq!(actions(o.poll(t0 + ack * 3)), []);
        // The reply is late: a resend (2nd send); acked again and late again,
        // it gives up as NoReply.
        assert_eq!(
            actions(o.poll(t0 + ack / 2 + reply)),
            [OutboxAction::Resend(mv(4))]
        );
        let t1 = t0 + ack / 2 + reply;
        assert!(o.on_ack(4, t1));
        assert_eq!(
            actions(o.poll(t1 + reply)),
            [OutboxAction::GaveUp {
                request: mv(4),
                reason: FailReason::NoReply
            }]
        );
        o.track(mv(6), reply, t0).unwrap();
        let arrived = Message::Arrived(crate::protocol::Arrived {
            seq: 6,
            reached: crate::protocol::Pose::IDENTITY,
        });
        let verdict_like = Message::Verdict(crate::protocol::Verdict {
            seq: 6,
            pepper_id: 1,
            mature: true,
            certainty: 1.0,
            viewpoints: crate::protocol::Viewpoints::new(),
            expected_gain_eur: 0.0,
            cost_eur: 0.0,
            degraded: false,
        });
        // A Verdict does not answer a MoveTo: the move stays pending.
        assert_eq!(o.on_reply(6, &verdict_like), None);
        assert_eq!(o.on_reply(6, &arrived), Some(mv(6)));
        assert_eq!(o.on_reply(6, &arrived), None);
    }

    #[test]
    fn a_full_outbox_refuses_and_abandons_in_deadline_order() {
        let t0 = Instant::now();
        let mut o = Outbox::new(RetryPolicy::default());
        // Tracked at decreasing times: deadlines run opposite to numbers,
        // and 1 and 2 tie.
        for seq in 1..=MAX_PENDING as u32 {
            let at = t0 + Duration::from_millis(100 * u64::from(MAX_PENDING as u32 - seq.max(2)));
            o.track(mv(seq), Duration::from_secs(1), at).unwrap();
        }
        assert!(!o.has_room());
        assert_eq!(o.track(mv(99), Duration::ZERO, t0), Err(OutboxFull));
        // Re-tracking a pending number replaces it and needs no room.
        assert_eq!(
            o.track(mv(3), Duration::from_secs(1), t0 + Duration::from_secs(9)),
            Ok(true)
        );
        let order: std::vec::Vec<u32> = o
            .abandon_all()
            .iter()
            .map(|m| m.request_seq().unwrap())
            .collect();
        let mut want: std::vec::Vec<u32> = (4..=MAX_PENDING as u32).rev().collect();
        want.extend([1, 2, 3]);
        assert_eq!(order, want);
        assert!(o.is_empty() && o.has_room());
    }
}
