//! The wire protocol between the agent and the arm controller (`no_std`).
//!
//! * [`messages`]: the messages and the wire pose;
//! * [`frame`]: `COBS(postcard ++ CRC-32) ++ 0x00` framing and the streaming
//!   decoder;
//! * [`fragment`]: the same frames over classic CAN.
//!
//! `docs/protocol.md` is the specification for the controller side.

pub mod fragment;
pub mod framing;
pub mod messages;

pub use fragment::{CanIds, CanPiece, Fragmenter, Reassembler, ReassemblyError, ReassemblyStats};
pub use framing::{
    DecoderStats, EncodeError, FRAME_CRC, FrameDecoder, FrameError, MAX_FRAME_LEN, MAX_MESSAGE_LEN,
    WireFrame, decode_frame, encode,
};
pub use messages::{
    Ack, Arrived, Classify, ErrorCode, ErrorReport, ErrorText, Heartbeat, Message, MoveTo, Pose,
    PoseError, Verdict, Viewpoints,
};
