//! Duplicate suppression of incoming requests: execute each (kind, number)
//! once, replay the reply to copies, and never run a number that fell out of
//! the window again.

use heapless::Deque;

use super::seq::{RequestKind, behind};
use crate::protocol::Message;

/// Incoming request numbers a [`DedupTable`] can remember.
pub const MAX_DEDUP: usize = 32;

/// What the [`DedupTable`] knows of an incoming request.
#[derive(Clone, Debug, PartialEq)]
pub enum Seen {
    /// First time: execute it.
    New,
    /// Being executed: acknowledge again, do nothing else.
    InProgress,
    /// Answered: acknowledge again and resend this reply.
    Done(Message),
    /// At least `capacity` numbers older than the newest of its kind and no
    /// longer remembered: acknowledge, never execute (it was executed long
    /// ago, or is a stray copy).
    TooOld,
}

#[derive(Clone, Debug)]
struct Entry {
    kind: RequestKind,
    seq: u32,
    reply: Option<Message>,
}

/// The last `capacity` (at most [`MAX_DEDUP`]) incoming requests and their
/// replies, keyed by request kind and number, and the newest number of each
/// kind.
#[derive(Clone, Debug)]
pub struct DedupTable {
    capacity: usize,
    entries: Deque<Entry, MAX_DEDUP>,
    newest: [Option<u32>; 2],
}

fn slot(kind: RequestKind) -> usize {
    match kind {
        RequestKind::Classify => 0,
        RequestKind::MoveTo => 1,
    }
}

impl DedupTable {
    /// A table remembering `capacity` requests, clamped to `1..=MAX_DEDUP`.
    pub fn new(capacity: usize) -> Self {
        DedupTable {
            capacity: capacity.clamp(1, MAX_DEDUP),
            entries: Deque::new(),
            newest: [None; 2],
        }
    }

    /// Looks request (`kind`, `seq`) up; a new one is recorded as in progress
    /// (the oldest entry is forgotten when full).
    pub fn check(&mut self, kind: RequestKind, seq: u32) -> Seen {
        match self.find(kind, seq) {
            Some(Entry {
                reply: Some(reply), ..
            }) => return Seen::Done(reply.clone()),
            Some(_) => return Seen::InProgress,
            None => {}
        }
        let newest = &mut self.newest[slot(kind)];
        match newest.and_then(|n| behind(n, seq)) {
            Some(d) if d as usize >= self.capacity => return Seen::TooOld,
            // Older but inside the window: a request that arrived late.
            Some(_) => {}
            None => *newest = Some(seq),
        }
        self.remember(kind, seq, None);
        Seen::New
    }

    /// Records the reply to request (`kind`, `seq`) (recording it too if it
    /// was forgotten).
    pub fn complete(&mut self, kind: RequestKind, seq: u32, reply: Message) {
        match self
            .entries
            .iter_mut()
            .find(|e| e.kind == kind && e.seq == seq)
        {
            Some(e) => e.reply = Some(reply),
            None => self.remember(kind, seq, Some(reply)),
        }
    }

    /// The kind of the unanswered request numbered `seq` (the newest if both
    /// kinds have one), to file an `Error` reply under.
    pub fn in_progress_kind(&self, seq: u32) -> Option<RequestKind> {
        self.entries
            .iter()
            .rev()
            .find(|e| e.seq == seq && e.reply.is_none())
            .map(|e| e.kind)
    }

    /// Forgets everything (the peer rebooted: its numbers restart).
    pub fn clear(&mut self) {
        self.entries.clear();
        self.newest = [None; 2];
    }

    fn find(&self, kind: RequestKind, seq: u32) -> Option<&Entry> {
        self.entries.iter().find(|e| e.kind == kind && e.seq == seq)
    }

    fn remember(&mut self, kind: RequestKind, seq: u32, reply: Option<Message>) {
        if self.entries.len() >= self.capacity {
            self.entries.pop_front();
        }
        // Room was made above: capacity <= MAX_DEDUP.
        let _ = self.entries.push_back(Entry { kind, seq, reply });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Arrived, ErrorCode, ErrorReport, Pose};

    const C: RequestKind = RequestKind::Classify;
    const M: RequestKind = RequestKind::MoveTo;

    #[test]
    fn dedup_runs_once_and_replays_the_reply() {
        let mut d = DedupTable::new(2);
        let arrived = Message::Arrived(Arrived {
            seq: 1,
            reached: Pose::IDENTITY,
        });
        assert_eq!(d.check(M, 1), Seen::New);
        assert_eq!(d.check(M, 1), Seen::InProgress);
        d.complete(M, 1, arrived.clone());
        assert_eq!(d.check(M, 1), Seen::Done(arrived.clone()));
        assert_eq!(d.check(M, 2), Seen::New);
        assert_eq!(d.check(M, 3), Seen::New); // forgets 1
        // 1 is 2 behind the newest, 3: outside a window of 2.
        assert_eq!(d.check(M, 1), Seen::TooOld);
        d.clear();
        assert_eq!(d.check(M, 3), Seen::New);
        assert_eq!(d.check(M, 1), Seen::TooOld);
    }

    #[test]
    fn kinds_are_told_apart() {
        let mut d = DedupTable::new(8);
        let refused = Message::Error(ErrorReport::new(Some(4), ErrorCode::BAD_REQUEST, "no"));
        assert_eq!(d.check(M, 4), Seen::New);
        assert_eq!(d.in_progress_kind(4), Some(M));
        d.complete(M, 4, refused.clone());
        // A Classify with the number of that MoveTo is a new request.
        assert_eq!(d.check(C, 4), Seen::New);
        assert_eq!(d.in_progress_kind(4), Some(C));
        assert_eq!(d.check(M, 4), Seen::Done(refused));
        // Each kind has its own window.
        assert_eq!(d.check(C, 100), Seen::New);
        assert_eq!(d.check(M, 5), Seen::New);
    }

    #[test]
    fn late_copies_beyond_the_window_never_run_again() {
        let mut d = DedupTable::new(MAX_DEDUP);
        for seq in 1..=40 {
            assert_eq!(d.check(C, seq), Seen::New);
            d.complete(C, seq, Message::Ack(crate::protocol::Ack { seq }));
        }
        // 8 was forgotten (40 - 32) and is 32 behind: too old.
        assert_eq!(d.check(C, 8), Seen::TooOld);
        assert_eq!(d.check(C, 1), Seen::TooOld);
        // 9 is still remembered.
        assert!(matches!(d.check(C, 9), Seen::Done(_)));
        // A request that arrives out of order inside the window is new.
        let mut d = DedupTable::new(MAX_DEDUP);
        assert_eq!(d.check(C, 6), Seen::New);
        assert_eq!(d.check(C, 5), Seen::New);
        assert_eq!(d.check(C, 5), Seen::InProgress);
        // Across the wrap from u32::MAX to 1.
        let mut d = DedupTable::new(4);
        assert_eq!(d.check(C, u32::MAX), Seen::New);
        assert_eq!(d.check(C, 1), Seen::New);
        assert_eq!(d.check(C, 2), Seen::New);
        assert_eq!(d.check(C, u32::MAX - 5), Seen::TooOld);
    }

    #[test]
    fn capacity_is_clamped_to_the_table() {
        for (asked, kept) in [(0, 1), (5, 5), (MAX_DEDUP + 10, MAX_DEDUP)] {
            let mut d = DedupTable::new(asked);
            for seq in 0..=kept as u32 {
                assert_eq!(d.check(C, seq + 1), Seen::New);
            }
            // The newest numbers are remembered, the first was forgotten.
            assert_eq!(
                d.check(C, kept as u32 + 1),
                Seen::InProgress,
                "asked {asked}"
            );
            assert_eq!(d.check(C, 2), Seen::InProgress, "asked {asked}");
            assert_eq!(d.check(C, 1), Seen::TooOld, "asked {asked}");
        }
    }
}
