//! The CAN link over the in-process transport, and (opt-in) a real bus.

use std::time::Duration;

use pepper_agent::link::can::{CanData, CanLink, CanTransport, ChannelCan, Role};
use pepper_agent::link::{Link, LinkError};
use pepper_core::protocol::*;
use tokio::time::timeout;

const T: Duration = Duration::from_secs(5);

fn verdict(seq: u32) -> Message {
    let mut vps = Viewpoints::new();
    vps.extend_from_slice(&[0, 1]).unwrap();
    Message::Verdict(Verdict {
        seq,
        pepper_id: 12,
        mature: true,
        certainty: 0.9,
        viewpoints: vps,
        expected_gain_eur: 0.01,
        cost_eur: 0.0009,
        degraded: false,
    })
}

fn pair() -> (CanLink<ChannelCan>, CanLink<ChannelCan>) {
    let (a, c) = ChannelCan::pair(64);
    let ids = CanIds::default();
    (
        CanLink::new(a, ids, Role::Agent, "can-agent"),
        CanLink::new(c, ids, Role::Controller, "can-arm"),
    )
}

#[tokio::test]
async fn messages_cross_in_both_directions() {
    let (mut agent, mut arm) = pair();
    let msgs = [
        Message::Classify(Classify {
            seq: 1,
            pepper_id: 12,
            camera: Pose::IDENTITY,
            target: None,
        }),
        // A Classify naming its target (tag 7), the longest kind of message.
        Message::Classify(Classify {
            seq: 2,
            pepper_id: 13,
            camera: Pose::IDENTITY,
            target: Some([0.6, -0.02, 0.91]),
        }),
        Message::Ack(Ack { seq: 1 }),
        Message::Heartbeat(Heartbeat {
            nonce: u64::MAX,
            peer_nonce: 5,
            count: 1,
        }),
        Message::Error(ErrorReport::new(
            None,
            ErrorCode::INTERNAL,
            "0123456789abcdef0123456789abcdef",
        )),
    ];
    for m in &msgs {
        arm.send(m).await.unwrap();
    }
    for m in &msgs {
        assert_eq!(&timeout(T, agent.recv()).await.unwrap().unwrap(), m);
    }
    agent.send(&verdict(1)).await.unwrap();
    assert_eq!(timeout(T, arm.recv()).await.unwrap().unwrap(), verdict(1));
    assert_eq!(agent.stats().fragments.unwrap(), Default::default());
}

#[tokio::test]
async fn the_agent_sends_on_base_plus_one_in_pieces_of_eight() {
    let (a, mut raw) = ChannelCan::pair(64);
    let mut agent = CanLink::new(
        a,
        CanIds::from_base(0x300).unwrap(),
        Role::Agent,
        "can-agent",
    );
    agent.send(&verdict(7)).await.unwrap();
    let frame = encode(&verdict(7)).unwrap();
    let mut joined = Vec::new();
    for i in 0..frame.len().div_ceil(7) {
        let f = raw.recv_can().await.unwrap();
        assert_eq!(f.id, 0x301);
        assert!(f.data.len() <= 8);
        assert_eq!(f.data[0], i as u8, "transfer 0, index {i}");
        joined.extend_from_slice(&f.data[1..]);
    }
    assert_eq!(joined, frame.to_vec());
}

/// A transport that loses one chosen CAN frame and injects a foreign one.
struct Lossy {
    inner: ChannelCan,
    sent: usize,
    lose: usize,
}

impl CanTransport for Lossy {
    async fn send_can(&mut self, id: u16, data: &[u8]) -> std::io::Result<()> {
        self.sent += 1;
        if self.sent == self.lose {
            // Another node's frame goes out instead.
            return self.inner.send_can(0x555, &[0xAA; 8]).await;
        }
        self.inner.send_can(id, data).await
    }
    async fn recv_can(&mut self) -> std::io::Result<CanData> {
        self.inner.recv_can().await
    }
}

#[tokio::test]
async fn a_lost_piece_loses_one_message_and_foreign_ids_are_ignored() {
    let (a, c) = ChannelCan::pair(64);
    let ids = CanIds::default();
    let mut arm = CanLink::new(
        Lossy {
            inner: c,
            sent: 0,
            lose: 3,
        },
        ids,
        Role::Controller,
        "can-arm",
    );
    let mut agent = CanLink::new(a, ids, Role::Agent, "can-agent");
    let first = Message::Classify(Classify {
        seq: 1,
        pepper_id: 1,
        camera: Pose::IDENTITY,
        target: None,
    });
    let second = Message::Classify(Classify {
        seq: 2,
        pepper_id: 2,
        camera: Pose::IDENTITY,
        target: None,
    });
    arm.send(&first).await.unwrap();
    arm.send(&second).await.unwrap();
    assert_eq!(timeout(T, agent.recv()).await.unwrap().unwrap(), second);
    let s = agent.stats();
    assert_eq!(s.frames.frames, 1);
    assert!(s.fragments.unwrap().out_of_order >= 1, "{s:?}");
}

#[tokio::test]
async fn a_closed_bus_is_a_disconnect() {
    let (mut agent, arm) = pair();
    drop(arm);
    let e = timeout(T, agent.recv()).await.unwrap().unwrap_err();
    assert!(matches!(e, LinkError::Disconnected { .. }), "{e}");
    assert!(agent.send(&verdict(1)).await.unwrap_err().is_disconnect());
}

/// Opt-in: `PEPPER_CAN_IFACE=vcan0 cargo test -p pepper-agent
/// --test link_can -- --ignored` on a machine with SocketCAN (two sockets on
/// one interface see each other's frames).
#[cfg(target_os = "linux")]
#[tokio::test]
#[ignore = "needs a SocketCAN interface named in PEPPER_CAN_IFACE"]
async fn real_bus_round_trip() {
    use pepper_agent::link::can::SocketCanTransport;
    let iface = std::env::var("PEPPER_CAN_IFACE").expect("set PEPPER_CAN_IFACE, e.g. vcan0");
    let ids = CanIds::default();
    let a = SocketCanTransport::open(&iface, ids.controller).expect("open agent socket");
    let c = SocketCanTransport::open(&iface, ids.agent).expect("open controller socket");
    let mut agent = CanLink::new(a, ids, Role::Agent, iface.clone());
    let mut arm = CanLink::new(c, ids, Role::Controller, iface);
    agent.send(&verdict(3)).await.unwrap();
    assert_eq!(timeout(T, arm.recv()).await.unwrap().unwrap(), verdict(3));
}
