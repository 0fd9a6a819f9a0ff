//! The serial link over a pty pair (`SerialStream::pair`), and byte-stream
//! links over in-memory pipes.

use std::time::Duration;

use pepper_agent::link::{Link, LinkError, SerialLink, StreamLink};
use pepper_core::protocol::*;
use tokio::io::AsyncWriteExt;
use tokio::time::timeout;
use tokio_serial::SerialStream;

fn messages() -> Vec<Message> {
    let mut vps = Viewpoints::new();
    vps.extend_from_slice(&[0, 4]).unwrap();
    vec![
        Message::Classify(Classify {
            seq: 1,
            pepper_id: 42,
            camera: Pose::IDENTITY,
            target: None,
        }),
        Message::Classify(Classify {
            seq: 2,
            pepper_id: 43,
            camera: Pose::IDENTITY,
            target: Some([0.6, -0.02, 0.91]),
        }),
        Message::MoveTo(MoveTo {
            seq: 2,
            viewpoint: 4,
            target: Pose {
                xyz: [0.1, 0.2, 0.3],
                xyzw: [0.0, 1.0, 0.0, 0.0],
            },
        }),
        Message::Ack(Ack { seq: 2 }),
        Message::Arrived(Arrived {
            seq: 2,
            reached: Pose::IDENTITY,
        }),
        Message::Verdict(Verdict {
            seq: 1,
            pepper_id: 42,
            mature: false,
            certainty: 0.6,
            viewpoints: vps,
            expected_gain_eur: 0.02,
            cost_eur: 0.001,
            degraded: true,
        }),
        Message::Error(ErrorReport::new(Some(2), ErrorCode::UNREACHABLE, "too far")),
        Message::Heartbeat(Heartbeat {
            nonce: 99,
            peer_nonce: 7,
            count: 3,
        }),
    ]
}

const T: Duration = Duration::from_secs(5);

#[tokio::test]
async fn pty_pair_carries_every_message_and_drops_garbage() {
    let (a, b) = SerialStream::pair().expect("pty pair");
    let mut agent = SerialLink::from_stream(a, "pty-agent");
    let mut arm = SerialLink::from_stream(b, "pty-arm");
    // Garbage (closed by a delimiter) and a corrupted frame before the real ones.
    let mut bad = encode(&Message::Ack(Ack { seq: 5 })).unwrap();
    bad[2] ^= 0x01;
    arm.port_mut()
        .unwrap()
        .write_all(b"\x7f\x01noise\x00")
        .await
        .unwrap();
    arm.port_mut().unwrap().write_all(&bad).await.unwrap();
    for m in messages() {
        arm.send(&m).await.unwrap();
    }
    for m in messages() {
        assert_eq!(timeout(T, agent.recv()).await.unwrap().unwrap(), m);
    }
    let s = agent.stats();
    assert_eq!(s.received, messages().len() as u64);
    assert_eq!(s.frames.frames, messages().len() as u32);
    assert_eq!(s.frames.dropped(), 2, "{s:?}");
    assert_eq!(s.frames.bad_crc, 1, "{s:?}");
    // And the other way.
    agent.send(&messages()[4]).await.unwrap();
    assert_eq!(
        timeout(T, arm.recv()).await.unwrap().unwrap(),
        messages()[4]
    );
    assert_eq!(arm.stats().sent, messages().len() as u64);
}

#[tokio::test]
async fn a_closed_peer_is_a_typed_disconnect_not_a_panic() {
    let (a, b) = SerialStream::pair().expect("pty pair");
    let mut agent = SerialLink::from_stream(a, "pty-agent");
    let arm = SerialLink::from_stream(b, "pty-arm");
    drop(arm);
    let err = timeout(T, agent.recv())
        .await
        .expect("recv returns")
        .unwrap_err();
    assert!(err.is_disconnect(), "{err}");
    assert!(
        err.to_string().starts_with("pty-agent: disconnected"),
        "{err}"
    );
    // A link not opened by path cannot be reopened, and says so.
    let e = agent.reopen().unwrap_err();
    assert!(matches!(e, LinkError::Open { .. }), "{e}");
}

#[tokio::test]
async fn the_other_side_of_the_pty_sees_the_disconnect_too() {
    let (a, b) = SerialStream::pair().expect("pty pair");
    let arm = SerialLink::from_stream(a, "pty-arm");
    let mut agent = SerialLink::from_stream(b, "pty-agent");
    drop(arm);
    let err = timeout(T, agent.recv())
        .await
        .expect("recv returns")
        .unwrap_err();
    assert!(err.is_disconnect(), "{err}");
}

#[tokio::test]
async fn opening_a_missing_port_names_it() {
    let e = SerialLink::open("/dev/does-not-exist-pepper", 115_200).unwrap_err();
    assert!(matches!(e, LinkError::Open { .. }));
    assert!(e.to_string().contains("/dev/does-not-exist-pepper"), "{e}");
}

#[tokio::test]
async fn a_serial_link_opened_by_path_reopens() {
    use tokio_serial::SerialPort;
    let (master, slave) = SerialStream::pair().expect("pty pair");
    let path = slave.name().expect("pty name");
    drop(slave);
    let mut agent = SerialLink::open(&path, 115_200).expect("open pty by path");
    let mut arm = StreamLink::new(master, "master");
    arm.send(&messages()[2]).await.unwrap();
    assert_eq!(
        timeout(T, agent.recv()).await.unwrap().unwrap(),
        messages()[2]
    );
    agent.reopen().expect("reopen");
    arm.send(&messages()[3]).await.unwrap();
    assert_eq!(
        timeout(T, agent.recv()).await.unwrap().unwrap(),
        messages()[3]
    );
}

#[tokio::test]
async fn chunked_stream() {
    // An in-memory pipe written one byte at a time.
    let (a, mut b) = tokio::io::duplex(64);
    let mut link = StreamLink::new(a, "duplex");
    let msgs = messages();
    let writer = tokio::spawn(async move {
        for m in messages() {
            for byte in encode(&m).unwrap() {
                b.write_all(&[byte]).await.unwrap();
            }
        }
        b
    });
    for m in &msgs {
        assert_eq!(&timeout(T, link.recv()).await.unwrap().unwrap(), m);
    }
    assert_eq!(link.name(), "duplex");
    drop(writer.await.unwrap());
    assert!(
        timeout(T, link.recv())
            .await
            .unwrap()
            .unwrap_err()
            .is_disconnect()
    );
}

#[tokio::test]
async fn a_failed_reopen_leaves_a_closed_link_that_reports_disconnects() {
    use tokio_serial::SerialPort;
    let (master, slave) = SerialStream::pair().expect("pty pair");
    let path = slave.name().expect("pty name");
    drop(slave);
    let mut agent = SerialLink::open(&path, 115_200).expect("open pty by path");
    drop(master); // the pty goes away, as an unplugged USB adapter
    assert!(
        timeout(T, agent.recv())
            .await
            .unwrap()
            .unwrap_err()
            .is_disconnect()
    );
    let e = agent.reopen().unwrap_err();
    assert!(matches!(e, LinkError::Open { .. }), "{e}");
    assert!(agent.port_mut().is_none());
    assert!(
        timeout(T, agent.recv())
            .await
            .unwrap()
            .unwrap_err()
            .is_disconnect()
    );
    assert!(
        agent
            .send(&messages()[2])
            .await
            .unwrap_err()
            .is_disconnect()
    );
}
