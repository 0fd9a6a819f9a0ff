//! Carrying frames over classic CAN (8 data bytes per CAN frame).
//!
//! # Identifier scheme
//! Standard 11-bit identifiers. A robot is given a base id `B` (even, default
//! [`DEFAULT_CAN_BASE_ID`]); the controller transmits on `B` and the agent on
//! `B + 1` ([`CanIds`]). The controller's frames have the lower id and so win
//! arbitration. Frames with other ids are ignored.
//!
//! # Fragmentation
//! The unit carried is the complete serial frame (`COBS(message ++ crc) ++
//! 0x00`, see [`framing`](super::framing)), so the frame CRC covers the whole
//! transfer. It is cut into pieces of at most 7 bytes; each CAN frame is one
//! header byte followed by its piece:
//!
//! * header bits 7..4: the transfer number, 0..=15, incremented per frame sent
//!   by this node (wrapping);
//! * header bits 3..0: the fragment index, 0 for the first piece.
//!
//! The last piece ends with the 0x00 delimiter, which marks the end of the
//! transfer (no length field is needed). A frame is at most
//! [`MAX_FRAME_LEN`] = 70 bytes, so at most [`MAX_FRAGMENTS`] = 10 CAN frames.
//!
//! The receiver accepts fragment 0 of any transfer (abandoning an unfinished
//! one), then only fragment `i + 1` of the same transfer; anything else drops
//! the unfinished transfer and waits for the next fragment 0.

use super::framing::{DELIMITER, FrameDecoder, FrameError, MAX_FRAME_LEN};
use super::messages::Message;

/// Data bytes in a classic CAN frame.
pub const CAN_DATA_LEN: usize = 8;
/// Wire-frame bytes carried by one CAN frame (after the header byte).
pub const PIECE_LEN: usize = CAN_DATA_LEN - 1;
/// CAN frames for the longest frame.
pub const MAX_FRAGMENTS: usize = MAX_FRAME_LEN.div_ceil(PIECE_LEN);
/// The default base identifier (controller 0x120, agent 0x121).
pub const DEFAULT_CAN_BASE_ID: u16 = 0x120;

const _: () = assert!(MAX_FRAGMENTS <= 16, "fragment index is 4 bits");

/// The two identifiers of one agent/controller pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanIds {
    /// Identifier of frames sent by the controller.
    pub controller: u16,
    /// Identifier of frames sent by the agent.
    pub agent: u16,
}

impl CanIds {
    /// The ids for base `base`: controller `base & !1`, agent that plus 1.
    /// `None` when the agent id would not fit in 11 bits.
    pub fn from_base(base: u16) -> Option<Self> {
        let controller = base & !1;
        let agent = controller + 1;
        (agent <= 0x7FF).then_some(CanIds { controller, agent })
    }
}

impl Default for CanIds {
    fn default() -> Self {
        CanIds {
            controller: DEFAULT_CAN_BASE_ID,
            agent: DEFAULT_CAN_BASE_ID + 1,
        }
    }
}

/// The data of one CAN frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanPiece {
    data: [u8; CAN_DATA_LEN],
    len: u8,
}

impl CanPiece {
    /// The CAN data bytes (header byte, then up to 7 frame bytes).
    pub fn bytes(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// Splits frames into CAN pieces, numbering the transfers.
#[derive(Clone, Debug, Default)]
pub struct Fragmenter {
    transfer: u8,
}

impl Fragmenter {
    /// A fragmenter whose first transfer is number 0.
    pub const fn new() -> Self {
        Fragmenter { transfer: 0 }
    }

    /// The pieces of `frame` (one encoded frame, delimiter included, at most
    /// [`MAX_FRAME_LEN`] bytes; longer input is cut at 16 pieces, which the
    /// receiver then drops for lack of a delimiter).
    pub fn split<'f>(&mut self, frame: &'f [u8]) -> Pieces<'f> {
        let transfer = self.transfer;
        self.transfer = (self.transfer + 1) & 0x0F;
        Pieces {
            rest: frame,
            transfer,
            index: 0,
        }
    }
}

/// The CAN pieces of one frame, in order.
pub struct Pieces<'f> {
    rest: &'f [u8],
    transfer: u8,
    index: u8,
}

impl Iterator for Pieces<'_> {
    type Item = CanPiece;

    fn next(&mut self) -> Option<CanPiece> {
        if self.rest.is_empty() || self.index > 0x0F {
            return None;
        }
        let n = self.rest.len().min(PIECE_LEN);
        let mut data = [0u8; CAN_DATA_LEN];
        data[0] = (self.transfer << 4) | self.index;
        data[1..=n].copy_from_slice(&self.rest[..n]);
        self.rest = &self.rest[n..];
        self.index += 1;
        Some(CanPiece {
            data,
            len: n as u8 + 1,
        })
    }
}

/// What a [`Reassembler`] dropped, besides the frame-level counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReassemblyStats {
    /// CAN frames with no data or more than 8 bytes.
    pub malformed: u32,
    /// Fragments that were not the next one of the current transfer.
    pub out_of_order: u32,
    /// Transfers abandoned because a new one began before their delimiter.
    pub abandoned: u32,
    /// Wire-frame bytes after the delimiter within the same CAN frame.
    pub after_delimiter: u32,
}

/// Why a CAN piece did not give a message.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReassemblyError {
    /// The CAN frame has no data, or more than 8 bytes.
    #[error("CAN frame with {len} data bytes (expected 1..=8)")]
    Malformed {
        /// Its data length.
        len: usize,
    },
    /// A fragment arrived out of order (a fragment was lost or repeated).
    #[error("CAN fragment {index} of transfer {transfer} is out of order")]
    OutOfOrder {
        /// Its transfer number.
        transfer: u8,
        /// Its fragment index.
        index: u8,
    },
    /// The reassembled frame was dropped.
    #[error(transparent)]
    Frame(#[from] FrameError),
}

#[derive(Clone, Copy, Debug)]
enum State {
    Idle,
    InTransfer { transfer: u8, next: u8 },
}

/// Rebuilds messages from the CAN pieces of one sender, in fixed memory.
#[derive(Clone, Debug)]
pub struct Reassembler {
    decoder: FrameDecoder,
    state: State,
    stats: ReassemblyStats,
}

impl Default for Reassembler {
    fn default() -> Self {
        Self::new()
    }
}

impl Reassembler {
    /// An idle reassembler.
    pub const fn new() -> Self {
        Reassembler {
            decoder: FrameDecoder::new(),
            state: State::Idle,
            stats: ReassemblyStats {
                malformed: 0,
                out_of_order: 0,
                abandoned: 0,
                after_delimiter: 0,
            },
        }
    }

    /// The fragment-level counts.
    pub fn stats(&self) -> ReassemblyStats {
        self.stats
    }

    /// The frame-level counts of the inner decoder.
    pub fn decoder_stats(&self) -> crate::protocol::DecoderStats {
        self.decoder.stats()
    }

    /// Forgets an unfinished transfer.
    pub fn reset(&mut self) {
        self.decoder.reset();
        self.state = State::Idle;
    }

    /// Pushes the data of one CAN frame (from the peer's id); returns the
    /// outcome when it completes a transfer or is refused.
    pub fn push(&mut self, data: &[u8]) -> Option<Result<Message, ReassemblyError>> {
        let Some((&header, piece)) = data.split_first().filter(|_| data.len() <= CAN_DATA_LEN)
        else {
            self.stats.malformed = self.stats.malformed.saturating_add(1);
            self.reset();
            return Some(Err(ReassemblyError::Malformed { len: data.len() }));
        };
        let (transfer, index) = (header >> 4, header & 0x0F);
        match (self.state, index) {
            (State::InTransfer { .. }, 0) => {
                self.stats.abandoned = self.stats.abandoned.saturating_add(1);
                self.decoder.reset();
            }
            (_, 0) => {}
            (State::InTransfer { transfer: t, next }, i) if t == transfer && i == next => {}
            // A gap, a repeat, another transfer's piece, or a continuation
            // while idle: the transfer cannot be trusted.
            _ => {
                self.reset();
                self.stats.out_of_order = self.stats.out_of_order.saturating_add(1);
                return Some(Err(ReassemblyError::OutOfOrder { transfer, index }));
            }
        }
        self.state = State::InTransfer {
            transfer,
            next: index + 1,
        };
        for (k, &b) in piece.iter().enumerate() {
            if let Some(r) = self.decoder.push(b) {
                // A delimiter ended the frame, or it overflowed (then the
                // transfer cannot yield a message any more).
                if b == DELIMITER && k + 1 < piece.len() {
                    self.stats.after_delimiter = self.stats.after_delimiter.saturating_add(1);
                }
                self.reset();
                return Some(r.map_err(ReassemblyError::from));
            }
        }
        if !self.decoder.is_mid_frame() {
            // The piece ended on a delimiter of an empty frame (only 0x00s).
            self.state = State::Idle;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::framing::encode;
    use crate::protocol::messages::*;

    fn verdict() -> Message {
        let mut vps = Viewpoints::new();
        vps.extend_from_slice(&[0, 3]).unwrap();
        Message::Verdict(Verdict {
            seq: 300,
            pepper_id: 70_000,
            mature: true,
            certainty: 0.875,
            viewpoints: vps,
            expected_gain_eur: 0.0125,
            cost_eur: 0.000952,
            degraded: false,
        })
    }

    #[test]
    fn ids_from_base() {
        assert_eq!(
            CanIds::from_base(0x121),
            Some(CanIds {
                controller: 0x120,
                agent: 0x121
            })
        );
        assert_eq!(CanIds::from_base(0x7FE).map(|i| i.agent), Some(0x7FF));
        assert_eq!(CanIds::from_base(0x800), None);
        assert_eq!(MAX_FRAGMENTS, 10);
    }

    #[test]
    fn pieces_carry_headers_and_the_whole_frame() {
        let f = encode(&verdict()).unwrap();
        let mut fr = Fragmenter::new();
        let _ = fr.split(&f); // transfer 0 is used up
        let pieces: heapless::Vec<CanPiece, 16> = fr.split(&f).collect();
        assert_eq!(pieces.len(), f.len().div_ceil(7));
        let mut joined = heapless::Vec::<u8, 128>::new();
        for (i, p) in pieces.iter().enumerate() {
            assert_eq!(p.bytes()[0], 0x10 | i as u8);
            joined.extend_from_slice(&p.bytes()[1..]).unwrap();
        }
        assert_eq!(&joined[..], &f[..]);
    }

    #[test]
    fn reassembles_and_recovers_from_a_lost_fragment() {
        let f = encode(&verdict()).unwrap();
        let mut fr = Fragmenter::new();
        let mut re = Reassembler::new();
        // Transfer 0 loses its second piece.
        let lossy: heapless::Vec<CanPiece, 16> = fr.split(&f).collect();
        let mut outcomes = heapless::Vec::<_, 16>::new();
        for (i, p) in lossy.iter().enumerate() {
            if i == 1 {
                continue;
            }
            if let Some(r) = re.push(p.bytes()) {
                outcomes.push(r).unwrap();
            }
        }
        assert!(matches!(
            outcomes[0],
            Err(ReassemblyError::OutOfOrder {
                transfer: 0,
                index: 2
            })
        ));
        // Transfer 1 is whole.
        let mut got = None;
        for p in fr.split(&f) {
            if let Some(r) = re.push(p.bytes()) {
                got = Some(r);
            }
        }
        assert_eq!(got, Some(Ok(verdict())));
        assert!(re.stats().out_of_order >= 1);
        assert_eq!(re.decoder_stats().frames, 1);
    }

    #[test]
    fn a_new_transfer_abandons_an_unfinished_one() {
        let f = encode(&verdict()).unwrap();
        let mut fr = Fragmenter::new();
        let mut re = Reassembler::new();
        let first: heapless::Vec<CanPiece, 16> = fr.split(&f).collect();
        assert_eq!(re.push(first[0].bytes()), None);
        let mut got = None;
        for p in fr.split(&f) {
            if let Some(r) = re.push(p.bytes()) {
                got = Some(r);
            }
        }
        assert_eq!(got, Some(Ok(verdict())));
        assert_eq!(re.stats().abandoned, 1);
    }

    #[test]
    fn malformed_can_frames() {
        let mut re = Reassembler::new();
        assert_eq!(
            re.push(&[]),
            Some(Err(ReassemblyError::Malformed { len: 0 }))
        );
        assert_eq!(
            re.push(&[0; 9]),
            Some(Err(ReassemblyError::Malformed { len: 9 }))
        );
        assert_eq!(re.stats().malformed, 2);
    }
}
