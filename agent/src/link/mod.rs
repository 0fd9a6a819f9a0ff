//! Links to the arm controller (std, tokio): one [`Link`] trait over serial
//! ([`SerialLink`], or any byte stream with [`StreamLink`]) and CAN
//! ([`can::CanLink`]), plus [`endpoint::Endpoint`], which runs the core's
//! reliability layer (`pepper_core::reliable`) over any of them, so session
//! logic does not know which link it has.
//!
//! A link sends and receives [`Message`]s; it frames them
//! ([`protocol::framing`](pepper_core::protocol::framing)), drops bad frames and counts
//! them ([`LinkStats`]). Errors are typed: a [`LinkError::Disconnected`] (EOF,
//! EIO, a closed channel) is recoverable by reopening the link.

pub mod can;
pub mod endpoint;
mod fault;
mod stream;
#[cfg(unix)]
mod termios;

use std::future::Future;

pub use fault::FaultyLink;
pub use stream::{PortSlot, SerialLink, StreamLink};

use pepper_core::protocol::{DecoderStats, EncodeError, Message, ReassemblyStats};
use pepper_core::reliable::OutboxFull;

/// What a link has done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Messages sent.
    pub sent: u64,
    /// Valid messages received.
    pub received: u64,
    /// The frame decoder's counts (good and dropped frames by reason).
    pub frames: DecoderStats,
    /// CAN fragment counts (`None` for byte-stream links).
    pub fragments: Option<ReassemblyStats>,
}

/// A link failure.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The other end went away (EOF, EIO, a hang-up, a closed channel). Reopen
    /// the link (e.g. [`SerialLink::reopen`]) and tell the endpoint
    /// ([`endpoint::Endpoint::reconnected`]).
    #[error("{link}: disconnected: {detail}")]
    Disconnected {
        /// The link's name (device path, interface).
        link: String,
        /// What was observed.
        detail: String,
    },
    /// The link could not be opened.
    #[error("{link}: cannot open: {detail}")]
    Open {
        /// The device path or interface.
        link: String,
        /// The system's reason.
        detail: String,
    },
    /// Another I/O error.
    #[error("{link}: I/O error: {source}")]
    Io {
        /// The link's name.
        link: String,
        /// The error.
        source: std::io::Error,
    },
    /// A message could not be framed.
    #[error("{link}: {source}")]
    Encode {
        /// The link's name.
        link: String,
        /// The framing error.
        source: EncodeError,
    },
    /// Too many requests of ours await a reply: none was sent.
    #[error("{link}: {source}")]
    TooManyPending {
        /// The link's name.
        link: String,
        /// The limit.
        source: OutboxFull,
    },
}

impl LinkError {
    /// `true` for [`LinkError::Disconnected`]: reopen and carry on.
    pub fn is_disconnect(&self) -> bool {
        matches!(self, LinkError::Disconnected { .. })
    }

    /// Classifies an I/O error: hang-ups (EIO, ENXIO, broken pipe, reset,
    /// unexpected EOF, not connected) are disconnects, the rest I/O errors.
    pub fn from_io(link: &str, e: std::io::Error) -> Self {
        use std::io::ErrorKind as K;
        const EIO: i32 = 5;
        const ENXIO: i32 = 6;
        let hangup = matches!(e.raw_os_error(), Some(EIO | ENXIO))
            || matches!(
                e.kind(),
                K::BrokenPipe
                    | K::ConnectionReset
                    | K::ConnectionAborted
                    | K::NotConnected
                    | K::UnexpectedEof
            );
        if hangup {
            LinkError::Disconnected {
                link: link.to_string(),
                detail: e.to_string(),
            }
        } else {
            LinkError::Io {
                link: link.to_string(),
                source: e,
            }
        }
    }
}

/// A message link to the peer.
///
/// `recv` is cancel-safe (a partly received frame stays in the link's
/// decoder), so it can sit in a `tokio::select!` with timers. `send` is not:
/// cancelling it may leave half a frame on the wire, which the peer drops as a
/// bad frame (the reliability layer resends).
pub trait Link: Send {
    /// Sends one message.
    fn send(&mut self, msg: &Message) -> impl Future<Output = Result<(), LinkError>> + Send;
    /// The next valid message; bad frames are dropped and counted in [`Link::stats`].
    fn recv(&mut self) -> impl Future<Output = Result<Message, LinkError>> + Send;
    /// Counters.
    fn stats(&self) -> LinkStats;
    /// A name for messages (device path, interface).
    fn name(&self) -> &str;
}

/// A link that can be reopened after a disconnect (the session's reconnect
/// with backoff calls this).
pub trait Reconnect: Link {
    /// Closes and reopens the link.
    fn reconnect(&mut self) -> Result<(), LinkError>;
}

impl Reconnect for SerialLink {
    fn reconnect(&mut self) -> Result<(), LinkError> {
        self.reopen()
    }
}
