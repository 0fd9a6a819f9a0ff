//! The link over classic CAN: frames cut into 8-byte CAN frames
//! ([`protocol::fragment`](pepper_core::protocol::fragment) has the id scheme and
//! fragmentation rules).
//!
//! [`CanLink`] works over any [`CanTransport`]: [`ChannelCan`] (in-process,
//! tokio channels, for tests and the emulated arm) or, with the `can` feature,
//! `SocketCanTransport` (Linux SocketCAN, feature `can`).

use std::future::Future;
use std::io;

use tokio::sync::mpsc;

use super::{Link, LinkError, LinkStats};
use pepper_core::protocol::fragment::CAN_DATA_LEN;
use pepper_core::protocol::{CanIds, Fragmenter, Message, Reassembler, encode};

/// One received CAN data frame (standard id).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CanData {
    /// The 11-bit identifier.
    pub id: u16,
    /// The data bytes (0..=8).
    pub data: heapless::Vec<u8, CAN_DATA_LEN>,
}

/// Sends and receives classic CAN data frames with standard ids.
pub trait CanTransport: Send {
    /// Sends one data frame (`data.len() <= 8`).
    fn send_can(&mut self, id: u16, data: &[u8]) -> impl Future<Output = io::Result<()>> + Send;
    /// The next data frame (any id). Must be cancel-safe.
    fn recv_can(&mut self) -> impl Future<Output = io::Result<CanData>> + Send;
}

/// Which end of the pair this node is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The perception agent (sends on [`CanIds::agent`]).
    Agent,
    /// The arm controller (sends on [`CanIds::controller`]).
    Controller,
}

/// A [`Link`] over a [`CanTransport`].
pub struct CanLink<T> {
    transport: T,
    name: String,
    tx_id: u16,
    rx_id: u16,
    fragmenter: Fragmenter,
    reassembler: Reassembler,
    sent: u64,
    received: u64,
}

impl<T: CanTransport> CanLink<T> {
    /// A link for `role` using `ids`.
    pub fn new(transport: T, ids: CanIds, role: Role, name: impl Into<String>) -> Self {
        let (tx_id, rx_id) = match role {
            Role::Agent => (ids.agent, ids.controller),
            Role::Controller => (ids.controller, ids.agent),
        };
        CanLink {
            transport,
            name: name.into(),
            tx_id,
            rx_id,
            fragmenter: Fragmenter::new(),
            reassembler: Reassembler::new(),
            sent: 0,
            received: 0,
        }
    }

    /// Swaps in a new transport (after a reconnect); an unfinished transfer is dropped.
    pub fn replace_transport(&mut self, transport: T) -> T {
        self.reassembler.reset();
        std::mem::replace(&mut self.transport, transport)
    }

    /// The transport, mutably (e.g. to inject frames in tests).
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }
}

impl<T: CanTransport> Link for CanLink<T> {
    async fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        let frame = encode(msg).map_err(|source| LinkError::Encode {
            link: self.name.clone(),
            source,
        })?;
        for piece in self.fragmenter.split(&frame) {
            self.transport
                .send_can(self.tx_id, piece.bytes())
                .await
                .map_err(|e| LinkError::from_io(&self.name, e))?;
        }
        self.sent += 1;
        Ok(())
    }

    async fn recv(&mut self) -> Result<Message, LinkError> {
        loop {
            let f = self
                .transport
                .recv_can()
                .await
                .map_err(|e| LinkError::from_io(&self.name, e))?;
            if f.id != self.rx_id {
                continue;
            }
            match self.reassembler.push(&f.data) {
                Some(Ok(m)) => {
                    self.received += 1;
                    return Ok(m);
                }
                Some(Err(e)) => tracing::debug!(link = %self.name, "dropped CAN transfer: {e}"),
                None => {}
            }
        }
    }

    fn stats(&self) -> LinkStats {
        LinkStats {
            sent: self.sent,
            received: self.received,
            frames: self.reassembler.decoder_stats(),
            fragments: Some(self.reassembler.stats()),
        }
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// An in-process CAN "bus" between two nodes over tokio channels: each node
/// receives the frames the other sends (whatever their id).
pub struct ChannelCan {
    tx: mpsc::Sender<CanData>,
    rx: mpsc::Receiver<CanData>,
}

impl ChannelCan {
    /// Two connected nodes; each direction buffers `capacity` CAN frames.
    pub fn pair(capacity: usize) -> (ChannelCan, ChannelCan) {
        let (a_tx, b_rx) = mpsc::channel(capacity);
        let (b_tx, a_rx) = mpsc::channel(capacity);
        (
            ChannelCan { tx: a_tx, rx: a_rx },
            ChannelCan { tx: b_tx, rx: b_rx },
        )
    }
}

impl CanTransport for ChannelCan {
    async fn send_can(&mut self, id: u16, data: &[u8]) -> io::Result<()> {
        let data = heapless::Vec::from_slice(data).map_err(|_| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{} CAN data bytes > 8", data.len()),
            )
        })?;
        self.tx
            .send(CanData { id, data })
            .await
            .map_err(|_| io::Error::new(io::ErrorKind::BrokenPipe, "CAN channel closed"))
    }

    async fn recv_can(&mut self) -> io::Result<CanData> {
        self.rx
            .recv()
            .await
            .ok_or_else(|| io::Error::new(io::ErrorKind::UnexpectedEof, "CAN channel closed"))
    }
}

#[cfg(target_os = "linux")]
pub use socket::{SocketCanLink, SocketCanTransport};

#[cfg(target_os = "linux")]
mod socket {
    use std::io;

    use socketcan::tokio::CanSocket;
    use socketcan::{CanFilter, EmbeddedFrame, Frame, SocketOptions, StandardId};

    use super::{CanData, CanLink, CanTransport, Role};
    use crate::link::{Link, LinkError, LinkStats, Reconnect};
    use pepper_core::protocol::{CanIds, Message};

    /// The agent's link on a SocketCAN interface, reopened on a reconnect
    /// (an interface that went down and came back, a replugged adapter).
    pub struct SocketCanLink {
        link: CanLink<SocketCanTransport>,
        interface: String,
        ids: CanIds,
    }

    impl SocketCanLink {
        /// Opens `interface` as the agent end with `ids`. Needs a tokio
        /// runtime (the socket registers with its reactor).
        pub fn open(interface: &str, ids: CanIds) -> Result<Self, LinkError> {
            let transport = Self::transport(interface, ids)?;
            Ok(SocketCanLink {
                link: CanLink::new(transport, ids, Role::Agent, interface),
                interface: interface.to_string(),
                ids,
            })
        }

        fn transport(interface: &str, ids: CanIds) -> Result<SocketCanTransport, LinkError> {
            SocketCanTransport::open(interface, ids.controller).map_err(|e| LinkError::Io {
                link: format!("CAN interface {interface}"),
                source: e,
            })
        }
    }

    impl Link for SocketCanLink {
        async fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
            self.link.send(msg).await
        }
        async fn recv(&mut self) -> Result<Message, LinkError> {
            self.link.recv().await
        }
        fn stats(&self) -> LinkStats {
            self.link.stats()
        }
        fn name(&self) -> &str {
            self.link.name()
        }
    }

    impl Reconnect for SocketCanLink {
        fn reconnect(&mut self) -> Result<(), LinkError> {
            let transport = Self::transport(&self.interface, self.ids)?;
            self.link.replace_transport(transport);
            Ok(())
        }
    }

    /// Linux SocketCAN (`socketcan` crate, tokio flavour), classic frames.
    pub struct SocketCanTransport {
        socket: CanSocket,
    }

    impl SocketCanTransport {
        /// Opens interface `ifname` (e.g. `can0`) and filters in only `rx_id`.
        pub fn open(ifname: &str, rx_id: u16) -> io::Result<Self> {
            let socket = CanSocket::open(ifname)?;
            socket.set_filters(&[CanFilter::new(u32::from(rx_id), 0x7FF)])?;
            Ok(SocketCanTransport { socket })
        }
    }

    impl CanTransport for SocketCanTransport {
        async fn send_can(&mut self, id: u16, data: &[u8]) -> io::Result<()> {
            let sid = StandardId::new(id).ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("CAN id {id:#x} > 0x7FF"),
                )
            })?;
            let frame = socketcan::CanFrame::new(sid, data).ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("{} CAN data bytes > 8", data.len()),
                )
            })?;
            self.socket.write_frame(frame).await
        }

        async fn recv_can(&mut self) -> io::Result<CanData> {
            loop {
                let frame = self.socket.read_frame().await?;
                if let socketcan::CanFrame::Data(d) = frame {
                    if d.is_extended() {
                        continue;
                    }
                    let data = heapless::Vec::from_slice(d.data()).map_err(|_| {
                        io::Error::new(io::ErrorKind::InvalidData, "CAN frame longer than 8 bytes")
                    })?;
                    return Ok(CanData {
                        id: d.raw_id() as u16,
                        data,
                    });
                }
            }
        }
    }
}
