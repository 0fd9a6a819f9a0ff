//! Framing: `COBS(postcard(message) ++ crc32_le) ++ 0x00`.
//!
//! The CRC is CRC-32/ISO-HDLC (the zlib / Ethernet CRC-32: width 32, poly
//! 0x04C11DB7, init 0xFFFFFFFF, refin and refout true, xorout 0xFFFFFFFF,
//! check value of `"123456789"` 0xCBF43926), computed over the postcard bytes
//! and appended little-endian. It was chosen over a CRC-16 because every
//! controller language has it built in (`zlib.crc32`, `java.util.zip.CRC32`,
//! Go `hash/crc32.IEEE`) and because at our frame sizes (at most 68 bytes
//! before COBS) it detects all errors of up to 4 flipped bits (Hamming distance
//! 5 up to 2974 data bits, Koopman's tables) against HD 4 for CRC-16/XMODEM;
//! two more bytes per frame cost nothing on the serial link and at most one
//! more classic CAN frame.
//!
//! The [`FrameDecoder`] is a fixed-memory streaming decoder: feed it any byte
//! chunks; it resynchronises at the next 0x00 after garbage or an overlong
//! frame, and drops (and counts) frames with bad COBS, a bad CRC, a payload
//! that is not a message, or bytes after the message.

use crc::{CRC_32_ISO_HDLC, Crc};

use super::messages::Message;

/// The CRC used in every frame (CRC-32/ISO-HDLC, see the module docs).
pub const FRAME_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);
/// Bytes of CRC after the postcard message.
pub const CRC_LEN: usize = 4;
/// The longest postcard encoding of a message (the longest real one, a
/// [`Classify`](super::Classify) naming its target, tag 7, is 51 bytes; the
/// rest is headroom for messages appended later).
pub const MAX_MESSAGE_LEN: usize = 64;
/// The longest COBS-encoded frame without its delimiter: message + CRC + one
/// COBS overhead byte (one per 254 bytes, so exactly one here).
pub const MAX_ENCODED_LEN: usize = MAX_MESSAGE_LEN + CRC_LEN + 1;
/// The longest frame on the wire, delimiter included (70 bytes).
pub const MAX_FRAME_LEN: usize = MAX_ENCODED_LEN + 1;
/// The frame delimiter.
pub const DELIMITER: u8 = 0x00;

/// One encoded frame, delimiter included.
pub type WireFrame = heapless::Vec<u8, MAX_FRAME_LEN>;

/// Why a message could not be framed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The postcard encoding is longer than [`MAX_MESSAGE_LEN`].
    #[error("{kind} message encodes to more than {MAX_MESSAGE_LEN} bytes")]
    TooLong {
        /// The message kind.
        kind: &'static str,
    },
    /// postcard refused the message.
    #[error("{kind} message cannot be encoded: {source}")]
    Postcard {
        /// The message kind.
        kind: &'static str,
        /// postcard's error.
        source: postcard::Error,
    },
}

/// Why a received frame was dropped.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// More than [`MAX_ENCODED_LEN`] bytes without a delimiter; the bytes up to
    /// the next delimiter are discarded.
    #[error("frame longer than {MAX_ENCODED_LEN} bytes, discarded up to the next 0x00")]
    Overlong,
    /// The bytes between two delimiters are not valid COBS.
    #[error("frame of {len} bytes is not valid COBS")]
    BadCobs {
        /// Encoded length.
        len: usize,
    },
    /// The decoded frame is too short to hold a message and its CRC.
    #[error("decoded frame of {len} bytes is shorter than the 5-byte minimum")]
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// The CRC does not match.
    #[error("frame CRC is {found:#010x}, computed {computed:#010x}")]
    BadCrc {
        /// The CRC in the frame.
        found: u32,
        /// The CRC of the received payload.
        computed: u32,
    },
    /// The payload is not a valid message.
    #[error("frame payload is not a message: {source}")]
    BadMessage {
        /// postcard's error.
        source: postcard::Error,
    },
    /// A valid message is followed by extra bytes before the CRC.
    #[error("frame has {extra} bytes after the {kind} message")]
    TrailingBytes {
        /// The kind of the message that decoded.
        kind: &'static str,
        /// How many bytes followed it.
        extra: usize,
    },
}

/// Counts of what a [`FrameDecoder`] saw, one counter per outcome.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Frames decoded into a message.
    pub frames: u32,
    /// Frames discarded as longer than [`MAX_ENCODED_LEN`].
    pub overlong: u32,
    /// Frames with invalid COBS.
    pub bad_cobs: u32,
    /// Frames too short for a message and a CRC.
    pub too_short: u32,
    /// Frames whose CRC did not match.
    pub bad_crc: u32,
    /// Frames whose payload is not a message.
    pub bad_message: u32,
    /// Frames with bytes after the message.
    pub trailing: u32,
}

impl DecoderStats {
    /// All dropped frames.
    pub fn dropped(&self) -> u32 {
        self.overlong
            + self.bad_cobs
            + self.too_short
            + self.bad_crc
            + self.bad_message
            + self.trailing
    }

    fn count(&mut self, r: &Result<Message, FrameError>) {
        let c = match r {
            Ok(_) => &mut self.frames,
            Err(FrameError::Overlong) => &mut self.overlong,
            Err(FrameError::BadCobs { .. }) => &mut self.bad_cobs,
            Err(FrameError::TooShort { .. }) => &mut self.too_short,
            Err(FrameError::BadCrc { .. }) => &mut self.bad_crc,
            Err(FrameError::BadMessage { .. }) => &mut self.bad_message,
            Err(FrameError::TrailingBytes { .. }) => &mut self.trailing,
        };
        *c = c.saturating_add(1);
    }
}

/// Encodes `msg` as one frame, delimiter included.
pub fn encode(msg: &Message) -> Result<WireFrame, EncodeError> {
    let mut raw = [0u8; MAX_MESSAGE_LEN + CRC_LEN];
    let n = match postcard::to_slice(msg, &mut raw[..MAX_MESSAGE_LEN]) {
        Ok(s) => s.len(),
        Err(postcard::Error::SerializeBufferFull) => {
            return Err(EncodeError::TooLong { kind: msg.kind() });
        }
        Err(source) => {
            return Err(EncodeError::Postcard {
                kind: msg.kind(),
                source,
            });
        }
    };
    let crc = FRAME_CRC.checksum(&raw[..n]);
    raw[n..n + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    let mut out = [0u8; MAX_FRAME_LEN];
    // The destination holds the worst case for this source length, so the
    // encoder cannot run out of room; map the impossible case to TooLong anyway.
    let len = cobs::try_encode(&raw[..n + CRC_LEN], &mut out[..MAX_ENCODED_LEN])
        .map_err(|_| EncodeError::TooLong { kind: msg.kind() })?;
    out[len] = DELIMITER;
    let mut frame = WireFrame::new();
    // len + 1 <= MAX_FRAME_LEN by construction.
    frame
        .extend_from_slice(&out[..len + 1])
        .map_err(|_| EncodeError::TooLong { kind: msg.kind() })?;
    Ok(frame)
}

/// Decodes one COBS-encoded frame (without its delimiter) in place.
pub fn decode_frame(encoded: &mut [u8]) -> Result<Message, FrameError> {
    let len = encoded.len();
    if encoded.contains(&DELIMITER) {
        return Err(FrameError::BadCobs { len });
    }
    let n = cobs::decode_in_place(encoded).map_err(|_| FrameError::BadCobs { len })?;
    let decoded = &encoded[..n];
    if n < 1 + CRC_LEN {
        return Err(FrameError::TooShort { len: n });
    }
    let (payload, crc) = decoded.split_at(n - CRC_LEN);
    let found = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let computed = FRAME_CRC.checksum(payload);
    if found != computed {
        return Err(FrameError::BadCrc { found, computed });
    }
    let (msg, rest) = postcard::take_from_bytes::<Message>(payload)
        .map_err(|source| FrameError::BadMessage { source })?;
    if !rest.is_empty() {
        return Err(FrameError::TrailingBytes {
            kind: msg.kind(),
            extra: rest.len(),
        });
    }
    Ok(msg)
}

/// A streaming frame decoder in fixed memory ([`MAX_ENCODED_LEN`] bytes).
///
/// Unlike postcard's `CobsAccumulator`, an overlong frame is discarded whole,
/// up to the next delimiter: its tail is never decoded as a message.
#[derive(Clone, Debug)]
pub struct FrameDecoder {
    buf: [u8; MAX_ENCODED_LEN],
    len: usize,
    discarding: bool,
    stats: DecoderStats,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        FrameDecoder {
            buf: [0; MAX_ENCODED_LEN],
            len: 0,
            discarding: false,
            stats: DecoderStats {
                frames: 0,
                overlong: 0,
                bad_cobs: 0,
                too_short: 0,
                bad_crc: 0,
                bad_message: 0,
                trailing: 0,
            },
        }
    }

    /// What the decoder has seen so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Forgets a partly received frame: the next byte starts a new frame
    /// (used when the transport knows a frame was cut, e.g. a lost CAN fragment).
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = false;
    }

    /// `true` when bytes of an unfinished frame are buffered or being discarded.
    pub fn is_mid_frame(&self) -> bool {
        self.len > 0 || self.discarding
    }

    /// Pushes one byte; returns the outcome when it completes (or overflows) a
    /// frame. Empty frames (repeated delimiters) are ignored.
    pub fn push(&mut self, byte: u8) -> Option<Result<Message, FrameError>> {
        if byte == DELIMITER {
            if self.discarding {
                self.discarding = false;
                self.len = 0;
                return None;
            }
            if self.len == 0 {
                return None;
            }
            let r = decode_frame(&mut self.buf[..self.len]);
            self.len = 0;
            self.stats.count(&r);
            return Some(r);
        }
        if self.discarding {
            return None;
        }
        if self.len == self.buf.len() {
            self.discarding = true;
            self.len = 0;
            let r = Err(FrameError::Overlong);
            self.stats.count(&r);
            return Some(r);
        }
        self.buf[self.len] = byte;
        self.len += 1;
        None
    }

    /// Feeds a chunk; the returned iterator yields one outcome per completed
    /// frame. Drain it: bytes it has not reached when dropped are not consumed.
    pub fn feed<'d, 'c>(&'d mut self, chunk: &'c [u8]) -> Feed<'d, 'c> {
        Feed {
            decoder: self,
            rest: chunk,
        }
    }
}

/// The outcomes of one [`FrameDecoder::feed`] chunk.
#[must_use = "the chunk is consumed only as far as the iterator is drained"]
pub struct Feed<'d, 'c> {
    decoder: &'d mut FrameDecoder,
    rest: &'c [u8],
}

impl Iterator for Feed<'_, '_> {
    type Item = Result<Message, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some((&b, rest)) = self.rest.split_first() {
            self.rest = rest;
            if let Some(r) = self.decoder.push(b) {
                return Some(r);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::messages::*;

    fn hb(n: u32) -> Message {
        Message::Heartbeat(Heartbeat {
            nonce: 0x0123_4567_89AB_CDEF,
            peer_nonce: 0,
            count: n,
        })
    }

    #[test]
    fn crc_is_the_catalogue_crc32() {
        assert_eq!(FRAME_CRC.checksum(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn frame_has_one_delimiter_at_the_end() {
        let f = encode(&hb(1)).unwrap();
        assert_eq!(*f.last().unwrap(), 0);
        assert!(!f[..f.len() - 1].contains(&0));
    }

    #[test]
    fn decoder_round_trip_and_counts() {
        let mut d = FrameDecoder::new();
        let f = encode(&hb(5)).unwrap();
        let got: heapless::Vec<_, 4> = d.feed(&f).collect();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0], Ok(hb(5)));
        assert_eq!(d.stats().frames, 1);
        assert_eq!(d.stats().dropped(), 0);
    }

    #[test]
    fn repeated_delimiters_are_ignored() {
        let mut d = FrameDecoder::new();
        let f = encode(&hb(5)).unwrap();
        let mut bytes = heapless::Vec::<u8, 128>::new();
        bytes.extend_from_slice(&[0, 0, 0]).unwrap();
        bytes.extend_from_slice(&f).unwrap();
        bytes.extend_from_slice(&[0, 0]).unwrap();
        assert_eq!(d.feed(&bytes).count(), 1);
        assert_eq!(d.stats().dropped(), 0);
    }

    #[test]
    fn too_short_and_bad_cobs_are_counted() {
        let mut d = FrameDecoder::new();
        // "02 41" decodes to one byte: too short for message + CRC.
        assert!(matches!(
            d.feed(&[2, 0x41, 0]).next(),
            Some(Err(FrameError::TooShort { len: 1 }))
        ));
        // A code byte that claims 5 bytes with only 2 present.
        assert!(matches!(
            d.feed(&[5, 1, 2, 0]).next(),
            Some(Err(FrameError::BadCobs { len: 3 }))
        ));
        assert_eq!(d.stats().too_short, 1);
        assert_eq!(d.stats().bad_cobs, 1);
    }

    #[test]
    fn trailing_bytes_after_a_message_are_rejected() {
        // A valid Ack (02 07) followed by one extra byte, with a correct CRC.
        let payload = [2u8, 7, 9];
        let crc = FRAME_CRC.checksum(&payload).to_le_bytes();
        let raw = [
            payload[0], payload[1], payload[2], crc[0], crc[1], crc[2], crc[3],
        ];
        let mut enc = [0u8; 16];
        let n = cobs::encode(&raw, &mut enc);
        let r = decode_frame(&mut enc[..n]);
        assert_eq!(
            r,
            Err(FrameError::TrailingBytes {
                kind: "ack",
                extra: 1
            })
        );
    }

    #[test]
    fn unknown_tag_is_a_bad_message() {
        let payload = [8u8, 1];
        let crc = FRAME_CRC.checksum(&payload).to_le_bytes();
        let raw = [payload[0], payload[1], crc[0], crc[1], crc[2], crc[3]];
        let mut enc = [0u8; 16];
        let n = cobs::encode(&raw, &mut enc);
        assert!(matches!(
            decode_frame(&mut enc[..n]),
            Err(FrameError::BadMessage { .. })
        ));
    }
}
