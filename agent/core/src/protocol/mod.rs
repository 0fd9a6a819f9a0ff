//! The wire protocol between the agent and the arm controller (`no_std`).
//!
//! * [`messages`]: the messages and the wire pose;
//! * [`framing`]: `COBS(postcard ++ CRC-32) ++ 0x00` framing and the streaming
//!   decoder;
//! * [`fragment`]: the same frames over classic CAN;
//! * `wire` (private): the tag of each message on the wire, and the
//!   protocol's revisions.
//!
//! `docs/protocol.md` is the specification for the controller side.

pub mod fragment;
pub mod framing;
pub mod messages;
mod wire;

pub use fragment::{CanIds, CanPiece, Fragmenter, Reassembler, ReassemblyError, ReassemblyStats};
pub use framing::{
    DecoderStats, EncodeError, FRAME_CRC, FrameDecoder, FrameError, MAX_FRAME_LEN, MAX_MESSAGE_LEN,
    WireFrame, decode_frame, encode,
};
pub use messages::{
    Ack, Arrived, Classify, ErrorCode, ErrorReport, ErrorText, Heartbeat, Message, MoveTo, Pose,
    PoseError, TargetError, Verdict, Viewpoints,
};
