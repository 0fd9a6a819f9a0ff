//! The wire tags: how a [`Message`] maps onto postcard's enum variants.
//!
//! postcard writes an enum variant as its index (a varint) followed by its
//! fields, so the tags are the declaration order of [`Tagged`], the one
//! place they are written down. [`Message`] is serialised through it
//! (`#[serde(into, from)]`, a copy of at most a few dozen bytes, no
//! allocation):
//!
//! | tag | variant | since |
//! | --- | --- | --- |
//! | 0 | `Classify` (no target) | revision 1 |
//! | 1..=6 | `MoveTo`, `Ack`, `Arrived`, `Verdict`, `Error`, `Heartbeat` | revision 1 |
//! | 7 | `ClassifyTarget` (a `Classify` naming its target) | revision 2 |
//!
//! A revision-1 peer decodes no tag above 6: it drops such a frame as "not a
//! message" and never acknowledges it (`docs/protocol.md` section 4.1).
//! A `Classify` without a target therefore keeps tag 0 and its revision-1
//! bytes, and only a controller that names a target uses tag 7.

use serde::{Deserialize, Serialize};

use super::messages::{
    Ack, Arrived, Classify, ErrorReport, Heartbeat, Message, MoveTo, Pose, Verdict,
};

/// Tag 0: a [`Classify`] without a target (revision 1's fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct ClassifyPlain {
    seq: u32,
    pepper_id: u32,
    camera: Pose,
}

/// Tag 7: a [`Classify`] with its target, the fields of tag 0 then
/// `target: [f32; 3]` (12 bytes, no length).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct ClassifyTarget {
    seq: u32,
    pepper_id: u32,
    camera: Pose,
    target: [f32; 3],
}

/// The messages as postcard sees them: the variant index is the tag.
/// Variants are only ever appended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) enum Tagged {
    /// Tag 0.
    Classify(ClassifyPlain),
    /// Tag 1.
    MoveTo(MoveTo),
    /// Tag 2.
    Ack(Ack),
    /// Tag 3.
    Arrived(Arrived),
    /// Tag 4.
    Verdict(Verdict),
    /// Tag 5.
    Error(ErrorReport),
    /// Tag 6.
    Heartbeat(Heartbeat),
    /// Tag 7 (revision 2).
    ClassifyTarget(ClassifyTarget),
}

impl From<Message> for Tagged {
    fn from(m: Message) -> Self {
        match m {
            Message::Classify(Classify {
                seq,
                pepper_id,
                camera,
                target: None,
            }) => Tagged::Classify(ClassifyPlain {
                seq,
                pepper_id,
                camera,
            }),
            Message::Classify(Classify {
                seq,
                pepper_id,
                camera,
                target: Some(target),
            }) => Tagged::ClassifyTarget(ClassifyTarget {
                seq,
                pepper_id,
                camera,
                target,
            }),
            Message::MoveTo(m) => Tagged::MoveTo(m),
            Message::Ack(m) => Tagged::Ack(m),
            Message::Arrived(m) => Tagged::Arrived(m),
            Message::Verdict(m) => Tagged::Verdict(m),
            Message::Error(m) => Tagged::Error(m),
            Message::Heartbeat(m) => Tagged::Heartbeat(m),
        }
    }
}

impl From<Tagged> for Message {
    fn from(t: Tagged) -> Self {
        match t {
            Tagged::Classify(ClassifyPlain {
                seq,
                pepper_id,
                camera,
            }) => Message::Classify(Classify {
                seq,
                pepper_id,
                camera,
                target: None,
            }),
            Tagged::ClassifyTarget(ClassifyTarget {
                seq,
                pepper_id,
                camera,
                target,
            }) => Message::Classify(Classify {
                seq,
                pepper_id,
                camera,
                target: Some(target),
            }),
            Tagged::MoveTo(m) => Message::MoveTo(m),
            Tagged::Ack(m) => Message::Ack(m),
            Tagged::Arrived(m) => Message::Arrived(m),
            Tagged::Verdict(m) => Message::Verdict(m),
            Tagged::Error(m) => Message::Error(m),
            Tagged::Heartbeat(m) => Message::Heartbeat(m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(m: &Message) -> heapless::Vec<u8, 64> {
        let mut buf = [0u8; 64];
        let n = postcard::to_slice(m, &mut buf).unwrap().len();
        heapless::Vec::from_slice(&buf[..n]).unwrap()
    }

    fn classify(target: Option<[f32; 3]>) -> Message {
        Message::Classify(Classify {
            seq: 2,
            pepper_id: 301,
            camera: Pose::IDENTITY,
            target,
        })
    }

    #[test]
    fn a_classify_without_target_keeps_the_revision_1_bytes() {
        // Tag 0, seq 2, pepper 301 = ad 02, then the 28 pose bytes: nothing
        // else, so a revision-1 agent reads it as before.
        let b = bytes(&classify(None));
        assert_eq!(&b[..4], &[0, 2, 0xad, 0x02]);
        assert_eq!(b.len(), 4 + 28);
    }

    #[test]
    fn a_classify_with_target_is_tag_7_with_the_target_last() {
        let b = bytes(&classify(Some([0.5, -0.25, 1.0])));
        assert_eq!(&b[..4], &[7, 2, 0xad, 0x02]);
        assert_eq!(b.len(), 4 + 28 + 12);
        // 0.5 = 3f000000, -0.25 = be800000, 1.0 = 3f800000, little-endian.
        assert_eq!(
            &b[32..],
            &[0, 0, 0, 0x3f, 0, 0, 0x80, 0xbe, 0, 0, 0x80, 0x3f]
        );
    }

    #[test]
    fn both_tags_decode_to_classify() {
        for target in [None, Some([0.5, -0.25, 1.0])] {
            let m = classify(target);
            let back: Message = postcard::from_bytes(&bytes(&m)).unwrap();
            assert_eq!(back, m);
        }
    }

    #[test]
    fn tags_above_7_and_a_short_target_are_not_messages() {
        let mut b = bytes(&classify(Some([0.5, -0.25, 1.0])));
        // One target byte missing.
        assert!(postcard::from_bytes::<Message>(&b[..b.len() - 1]).is_err());
        b[0] = 8;
        assert!(postcard::from_bytes::<Message>(&b).is_err());
    }
}
