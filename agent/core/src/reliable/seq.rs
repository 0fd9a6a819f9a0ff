//! Request numbers and requests before they have one.

use crate::protocol::{Classify, Message, MoveTo, Pose};

/// Hands out request sequence numbers: 1, 2, ... wrapping to 1 (0 is never used).
#[derive(Clone, Debug)]
pub struct SeqAllocator {
    next: u32,
}

impl Default for SeqAllocator {
    fn default() -> Self {
        Self::new()
    }
}

impl SeqAllocator {
    /// Starts at 1.
    pub fn new() -> Self {
        SeqAllocator { next: 1 }
    }

    /// Starts at `first` (0 is taken as 1).
    pub fn starting_at(first: u32) -> Self {
        SeqAllocator { next: first.max(1) }
    }

    /// The next number.
    pub fn allocate(&mut self) -> u32 {
        let n = self.next;
        self.next = match self.next.wrapping_add(1) {
            0 => 1,
            m => m,
        };
        n
    }
}

/// The kind of a request: duplicates are recognised by kind and number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RequestKind {
    /// Controller to agent.
    Classify,
    /// Agent to controller.
    MoveTo,
}

impl RequestKind {
    /// The kind of `m`, if it is a request.
    pub fn of(m: &Message) -> Option<Self> {
        match m {
            Message::Classify(_) => Some(RequestKind::Classify),
            Message::MoveTo(_) => Some(RequestKind::MoveTo),
            _ => None,
        }
    }

    /// Whether `reply` is a reply this kind of request can get: `Verdict`
    /// for `Classify`, `Arrived` for `MoveTo`, an `Error` tied to a request
    /// for either.
    pub fn answered_by(self, reply: &Message) -> bool {
        matches!(
            (self, reply),
            (RequestKind::Classify, Message::Verdict(_))
                | (RequestKind::MoveTo, Message::Arrived(_))
                | (
                    _,
                    Message::Error(crate::protocol::ErrorReport { seq: Some(_), .. })
                )
        )
    }

    /// The kind of request `reply` answers, when its kind says (an `Error`
    /// does not).
    pub fn answered_kind(reply: &Message) -> Option<Self> {
        match reply {
            Message::Verdict(_) => Some(RequestKind::Classify),
            Message::Arrived(_) => Some(RequestKind::MoveTo),
            _ => None,
        }
    }
}

/// How far `seq` lies behind `newest` in serial arithmetic modulo 2^32
/// (numbers wrap from `u32::MAX` to 1): `Some(d)` with `d >= 1` when `seq` is
/// older, `None` when it is the same or newer (less than 2^31 ahead).
pub fn behind(newest: u32, seq: u32) -> Option<u32> {
    let d = newest.wrapping_sub(seq);
    // Numbering skips 0: a distance across the wrap counts one less.
    let d = if seq > newest { d.wrapping_sub(1) } else { d };
    (d != 0 && d < 1 << 31).then_some(d)
}

/// A request of ours, before it has a sequence number.
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// Controller to agent: classify the pepper in view.
    Classify {
        /// The pepper's id.
        pepper_id: u32,
        /// The camera pose.
        camera: Pose,
        /// The pepper meant, base frame ([`Classify::target`]); `None`: the
        /// one nearest the optical axis.
        target: Option<[f32; 3]>,
    },
    /// Agent to controller: move the camera.
    MoveTo {
        /// The paper's viewpoint id.
        viewpoint: u8,
        /// The target camera pose.
        target: Pose,
    },
}

impl Request {
    /// The message with sequence number `seq`.
    pub fn into_message(self, seq: u32) -> Message {
        match self {
            Request::Classify {
                pepper_id,
                camera,
                target,
            } => Message::Classify(Classify {
                seq,
                pepper_id,
                camera,
                target,
            }),
            Request::MoveTo { viewpoint, target } => Message::MoveTo(MoveTo {
                seq,
                viewpoint,
                target,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_numbers_skip_zero_on_wrap() {
        let mut s = SeqAllocator::new();
        assert_eq!((s.allocate(), s.allocate()), (1, 2));
        let mut s = SeqAllocator::starting_at(u32::MAX);
        assert_eq!((s.allocate(), s.allocate()), (u32::MAX, 1));
        assert_eq!(SeqAllocator::starting_at(0).allocate(), 1);
    }

    #[test]
    fn distances_wrap_over_the_skipped_zero() {
        assert_eq!(behind(10, 3), Some(7));
        assert_eq!(behind(10, 10), None);
        assert_eq!(behind(3, 10), None);
        // After u32::MAX comes 1: 1 is one ahead, u32::MAX one behind.
        assert_eq!(behind(1, u32::MAX), Some(1));
        assert_eq!(behind(u32::MAX, 1), None);
        assert_eq!(behind(5, u32::MAX - 2), Some(7));
    }

    #[test]
    fn replies_match_request_kinds() {
        use crate::protocol::{Arrived, ErrorCode, ErrorReport, Pose};
        let arrived = Message::Arrived(Arrived {
            seq: 1,
            reached: Pose::IDENTITY,
        });
        let refused = Message::Error(ErrorReport::new(Some(1), ErrorCode::BUSY, "busy"));
        let notice = Message::Error(ErrorReport::new(None, ErrorCode::BUSY, "busy"));
        assert!(RequestKind::MoveTo.answered_by(&arrived));
        assert!(!RequestKind::Classify.answered_by(&arrived));
        assert!(RequestKind::Classify.answered_by(&refused));
        assert!(RequestKind::MoveTo.answered_by(&refused));
        assert!(!RequestKind::MoveTo.answered_by(&notice));
        assert_eq!(
            RequestKind::answered_kind(&arrived),
            Some(RequestKind::MoveTo)
        );
        assert_eq!(RequestKind::answered_kind(&refused), None);
    }
}
