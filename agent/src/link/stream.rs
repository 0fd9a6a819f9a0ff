//! Links over byte streams: a serial port, a pty, a TCP socket, an in-memory
//! duplex pipe.

use std::collections::VecDeque;
use std::pin::Pin;
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

use super::{Link, LinkError, LinkStats};
use pepper_core::protocol::{FrameDecoder, Message, encode};

/// Bytes read from the stream at a time.
const READ_CHUNK: usize = 256;

/// A [`Link`] over any async byte stream, with the frame decoder inside.
#[derive(Debug)]
pub struct StreamLink<S> {
    io: S,
    name: String,
    decoder: FrameDecoder,
    inbox: VecDeque<Message>,
    sent: u64,
    received: u64,
}

impl<S: AsyncRead + AsyncWrite + Unpin + Send> StreamLink<S> {
    /// Wraps `io`; `name` appears in errors.
    pub fn new(io: S, name: impl Into<String>) -> Self {
        StreamLink {
            io,
            name: name.into(),
            decoder: FrameDecoder::new(),
            inbox: VecDeque::new(),
            sent: 0,
            received: 0,
        }
    }

    /// Swaps in a new stream (after a reconnect): the partial frame and the
    /// undelivered messages of the old stream are dropped; counters are kept.
    pub fn replace_io(&mut self, io: S) -> S {
        self.decoder.reset();
        self.inbox.clear();
        std::mem::replace(&mut self.io, io)
    }

    /// The stream.
    pub fn get_ref(&self) -> &S {
        &self.io
    }

    /// The stream, mutably (e.g. to write raw bytes in tests).
    pub fn get_mut(&mut self) -> &mut S {
        &mut self.io
    }
}

impl<S: AsyncRead + AsyncWrite + Unpin + Send> Link for StreamLink<S> {
    async fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        let frame = encode(msg).map_err(|source| LinkError::Encode {
            link: self.name.clone(),
            source,
        })?;
        self.io
            .write_all(&frame)
            .await
            .map_err(|e| LinkError::from_io(&self.name, e))?;
        self.io
            .flush()
            .await
            .map_err(|e| LinkError::from_io(&self.name, e))?;
        self.sent += 1;
        Ok(())
    }

    async fn recv(&mut self) -> Result<Message, LinkError> {
        loop {
            if let Some(m) = self.inbox.pop_front() {
                self.received += 1;
                return Ok(m);
            }
            let mut buf = [0u8; READ_CHUNK];
            let n = self
                .io
                .read(&mut buf)
                .await
                .map_err(|e| LinkError::from_io(&self.name, e))?;
            if n == 0 {
                return Err(LinkError::Disconnected {
                    link: self.name.clone(),
                    detail: "end of stream".into(),
                });
            }
            for outcome in self.decoder.feed(&buf[..n]) {
                match outcome {
                    Ok(m) => self.inbox.push_back(m),
                    Err(e) => tracing::debug!(link = %self.name, "dropped frame: {e}"),
                }
            }
        }
    }

    fn stats(&self) -> LinkStats {
        LinkStats {
            sent: self.sent,
            received: self.received,
            frames: self.decoder.stats(),
            fragments: None,
        }
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// The port of a [`SerialLink`]: empty between closing the old port and
/// opening the new one (reads and writes then fail as "not connected").
#[derive(Debug, Default)]
pub struct PortSlot(Option<Port>);

/// An open port: through `tokio-serial`, or through POSIX `termios` where
/// `termios2` is missing (see [`super::termios`]).
#[derive(Debug)]
enum Port {
    Serial(SerialStream),
    #[cfg(unix)]
    Termios(super::termios::TermiosPort),
}

/// Runs `$e` on the open port `$p` whichever kind it is.
macro_rules! on_port {
    ($slot:expr, $p:ident => $e:expr) => {
        match &mut $slot.get_mut().0 {
            Some(Port::Serial($p)) => $e,
            #[cfg(unix)]
            Some(Port::Termios($p)) => $e,
            None => Poll::Ready(Err(not_connected())),
        }
    };
}

fn not_connected() -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::NotConnected, "serial port closed")
}

impl AsyncRead for PortSlot {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        on_port!(self, p => Pin::new(p).poll_read(cx, buf))
    }
}

impl AsyncWrite for PortSlot {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        on_port!(self, p => Pin::new(p).poll_write(cx, buf))
    }
    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        on_port!(self, p => Pin::new(p).poll_flush(cx))
    }
    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        match &mut self.get_mut().0 {
            Some(Port::Serial(p)) => Pin::new(p).poll_shutdown(cx),
            #[cfg(unix)]
            Some(Port::Termios(p)) => Pin::new(p).poll_shutdown(cx),
            None => Poll::Ready(Ok(())),
        }
    }
}

/// A serial-port link (`tokio-serial`), reopenable after a disconnect.
#[derive(Debug)]
pub struct SerialLink {
    inner: StreamLink<PortSlot>,
    /// Path and baud rate when opened by path (so [`SerialLink::reopen`] works).
    origin: Option<(String, u32)>,
}

/// Opens `path` with `tokio-serial`; where that fails for a reason other
/// than a missing, busy or forbidden device (qemu-user, for one, does not
/// emulate the `termios2` ioctls it sets the baud rate with, and answers
/// `ENOTTY`), opens it again with POSIX `termios` (unix only).
fn open_port(path: &str, baud: u32) -> Result<Port, LinkError> {
    let e = match tokio_serial::new(path, baud).open_native_async() {
        Ok(p) => return Ok(Port::Serial(p)),
        Err(e) => e,
    };
    let failed = |detail: String| LinkError::Open {
        link: path.to_string(),
        detail,
    };
    #[cfg(unix)]
    if e.kind() == tokio_serial::ErrorKind::Unknown {
        return match super::termios::open(path, baud) {
            Ok(p) => {
                tracing::warn!(
                    link = path,
                    "opened with POSIX termios: the serial library failed ({e}); \
                     is this an emulator without termios2?"
                );
                Ok(Port::Termios(p))
            }
            Err(posix) => Err(failed(format!("{e}; with POSIX termios: {posix}"))),
        };
    }
    Err(failed(e.to_string()))
}

impl SerialLink {
    /// Opens `path` (e.g. `/dev/ttyACM0`) at `baud`, 8N1, no flow control,
    /// exclusively. Where the serial library cannot set the port up (no
    /// `termios2`, as under qemu-user) a terminal at a standard baud rate is
    /// opened with POSIX `termios` instead, with a warning.
    pub fn open(path: &str, baud: u32) -> Result<Self, LinkError> {
        Ok(SerialLink {
            inner: StreamLink::new(PortSlot(Some(open_port(path, baud)?)), path),
            origin: Some((path.to_string(), baud)),
        })
    }

    /// Wraps an open stream (e.g. one end of `SerialStream::pair()`); such a
    /// link cannot be reopened by path.
    pub fn from_stream(stream: SerialStream, name: impl Into<String>) -> Self {
        SerialLink {
            inner: StreamLink::new(PortSlot(Some(Port::Serial(stream))), name),
            origin: None,
        }
    }

    /// Closes the port and opens it again (after a [`LinkError::Disconnected`]).
    /// The partial frame and undelivered messages are dropped; counters are
    /// kept. If opening fails the port stays closed (sends and receives return
    /// [`LinkError::Disconnected`]) and `reopen` can be retried.
    pub fn reopen(&mut self) -> Result<(), LinkError> {
        let Some((path, baud)) = self.origin.clone() else {
            return Err(LinkError::Open {
                link: self.inner.name.clone(),
                detail: "not opened by path, cannot reopen".into(),
            });
        };
        // The old port holds an exclusive lock until it is closed.
        drop(self.inner.replace_io(PortSlot(None)));
        let port = open_port(&path, baud)?;
        self.inner.get_mut().0 = Some(port);
        Ok(())
    }

    /// The port, mutably (for raw writes in tests, or port settings); `None`
    /// after a failed [`SerialLink::reopen`], or when the port had to be
    /// opened with POSIX `termios` (see [`SerialLink::open`]).
    pub fn port_mut(&mut self) -> Option<&mut SerialStream> {
        match self.inner.get_mut().0.as_mut() {
            Some(Port::Serial(p)) => Some(p),
            _ => None,
        }
    }
}
impl Link for SerialLink {
    fn send(&mut self, msg: &Message) -> impl Future<Output = Result<(), LinkError>> + Send {
        self.inner.send(msg)
    }
    fn recv(&mut self) -> impl Future<Output = Result<Message, LinkError>> + Send {
        self.inner.recv()
    }
    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}
