//! Reliability over an unreliable link, without I/O: sequence numbers,
//! resends with the same number, duplicate suppression, heartbeats and
//! reboot detection (`docs/protocol.md` section 5 has the full text).
//!
//! Everything here is a state machine over fixed-capacity memory, driven by
//! explicit `now` instants of any clock type ([`Timestamp`]: tokio's or std's
//! `Instant` on a host, a tick counter on a microcontroller):
//!
//! * [`SeqAllocator`] numbers our requests, [`Outbox`] resends them and gives
//!   up; [`DedupTable`] executes each incoming number once and replays its
//!   reply; [`PeerMonitor`] and [`HeartbeatSender`] keep the heartbeats;
//! * [`Node`] composes them into one side of the conversation (agent or
//!   controller): feed it what arrives ([`Node::on_message`]) and the time
//!   ([`Node::poll`]); take what to send ([`Node::pop_outgoing`]) and what to
//!   handle ([`Node::pop_event`]). `pepper_agent::link::endpoint::Endpoint`
//!   pumps a `Node` over an async link.
//!
//! Semantics:
//! * a request (classify, move) is sent with a fresh number and resent with the
//!   **same** number every `ack_timeout` until acknowledged, then again if no
//!   reply comes within its reply timeout, at most `max_sends` times in all;
//! * the receiver acknowledges every copy but executes a number once; a copy of
//!   an answered request gets the cached reply again (at-least-once delivery,
//!   at-most-once execution);
//! * each side sends a heartbeat with its boot nonce every `interval`; the peer
//!   is declared down after `miss_limit` intervals without one; a new nonce
//!   means the peer rebooted: every pending request fails (it is not replayed)
//!   and the duplicate table is cleared (the peer's numbers restart);
//! * each heartbeat also echoes the peer's nonce; a node ignores (does not
//!   acknowledge) requests until the peer echoes its current nonce, so a
//!   request meant for an earlier boot is never executed after a reboot;
//! * after a reconnect ([`Node::reconnected`]) pending requests fail too.

mod dedup;
mod heartbeat;
mod node;
mod outbox;
mod seq;

pub use dedup::{DedupTable, MAX_DEDUP, Seen};
pub use heartbeat::{HeartbeatConfig, HeartbeatSender, PeerChange, PeerMonitor};
pub use node::{Event, Node, NodeConfig, NodeStats};
pub use outbox::{FailReason, MAX_PENDING, Outbox, OutboxAction, OutboxFull, RetryPolicy};
pub use seq::{Request, RequestKind, SeqAllocator, behind};

use core::ops::Add;
use core::time::Duration;

/// A point in time of the clock that drives the state machines: ordered,
/// copyable, and advanced by a [`Duration`]. Every `Instant` type of std and
/// tokio is one; a microcontroller can use a newtype over its tick counter.
pub trait Timestamp: Copy + Ord + Add<Duration, Output = Self> {}

impl<T: Copy + Ord + Add<Duration, Output = T>> Timestamp for T {}
