//! Random bytes on the serial line of a running agent for a bounded time
//! (10 s; `PEPPER_SERIAL_FUZZ_SECS=60` for a full minute): the agent must not
//! crash and must still answer a good Classify afterwards.

use std::path::Path;
use std::time::{Duration, Instant};

use pepper_agent::link::StreamLink;
use pepper_agent::link::endpoint::{Endpoint, fresh_nonce};
use pepper_bench_tests::{AgentProcess, fixture};
use pepper_core::protocol::{Message, Pose};
use pepper_core::reliable::{Event, NodeConfig, Request};
use pepper_formats::dataset::{DatasetSource, FolderDataset, view_files};
use pepper_formats::spool::{FrameKey, FrameRequest};
use rand::{RngExt, SeedableRng};
use tokio::io::AsyncWriteExt;
use tokio_serial::{SerialPort, SerialStream};

/// Spools a dataset view by copying its files (no PNG re-encoding).
fn copy_view(from_shot: &Path, to: &Path, viewpoint: u8) {
    std::fs::create_dir_all(to).unwrap();
    let src = view_files(from_shot, viewpoint);
    let dst = view_files(to, viewpoint);
    for (a, b) in [
        (src.json, dst.json),
        (src.color, dst.color),
        (src.depth, dst.depth),
    ] {
        std::fs::copy(a, b).unwrap();
    }
}

#[test]
fn random_bytes_do_not_crash_the_agent() {
    let secs: u64 = std::env::var("PEPPER_SERIAL_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let (mut master, slave) = SerialStream::pair().unwrap();
        let tty = dir.path().join("fuzz.tty");
        std::os::unix::fs::symlink(slave.name().unwrap(), &tty).unwrap();
        let mut agent = AgentProcess::start(dir.path(), &tty, 2.0).unwrap();
        // Random bytes, in random bursts, for `secs` seconds.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
        let start = Instant::now();
        let mut sent = 0usize;
        while start.elapsed() < Duration::from_secs(secs) {
            let n = rng.random_range(1..512);
            let burst: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            master.write_all(&burst).await.unwrap();
            sent += n;
            tokio::time::sleep(Duration::from_millis(rng.random_range(0..5))).await;
            assert!(
                agent.child.try_wait().unwrap().is_none(),
                "the agent exited after {sent} random bytes"
            );
        }
        // Now a well-behaved controller on the same line.
        let mut ep = Endpoint::new(
            StreamLink::new(master, "fuzz master"),
            NodeConfig::with_nonce(fresh_nonce()),
        );
        let deadline = Instant::now() + Duration::from_secs(10);
        while !(ep.is_synced() && ep.peer_is_up()) {
            assert!(
                Instant::now() < deadline,
                "no heartbeat exchange after the noise"
            );
            tokio::select! {
                r = ep.next_event() => { r.unwrap(); }
                _ = tokio::time::sleep(Duration::from_millis(10)) => {}
            }
        }
        let source = FolderDataset::open(&f.dataset).unwrap();
        let shot = source.labels()[0];
        let view = source.load_view(&shot, 0).unwrap();
        let seq = ep
            .request(
                Request::Classify {
                    pepper_id: shot.pepper_id,
                    camera: Pose::from(&view.camera.pose),
                    target: None,
                },
                Duration::from_secs(10),
            )
            .await
            .unwrap();
        let key = FrameKey {
            request: FrameRequest::Classify,
            nonce: ep.nonce(),
            seq,
            pepper_id: shot.pepper_id,
            viewpoint: 0,
        };
        let spool = dir.path().join("spool");
        let tmp = spool.join("tmp-frame");
        let shot_dir = Path::new(&f.dataset).join(shot.shot_dir());
        copy_view(&shot_dir, &tmp, 0);
        std::fs::rename(&tmp, key.dir(&spool)).unwrap();
        let verdict = loop {
            assert!(
                Instant::now() < deadline + Duration::from_secs(20),
                "no verdict"
            );
            match ep.next_event().await.unwrap() {
                Event::Reply {
                    reply: Message::Verdict(v),
                    ..
                } => break v,
                Event::Request(Message::MoveTo(m)) => {
                    // Answer moves with the dataset's view, as the arm would.
                    let meta = pepper_formats::dataset::ViewMeta::read(
                        &view_files(&shot_dir, m.viewpoint).json,
                    )
                    .unwrap();
                    let key = FrameKey {
                        request: FrameRequest::MoveTo,
                        nonce: ep.peer_nonce().unwrap(),
                        seq: m.seq,
                        pepper_id: shot.pepper_id,
                        viewpoint: m.viewpoint,
                    };
                    let tmp = spool.join("tmp-move");
                    copy_view(&shot_dir, &tmp, m.viewpoint);
                    std::fs::rename(&tmp, key.dir(&spool)).unwrap();
                    ep.reply(Message::Arrived(pepper_core::protocol::Arrived {
                        seq: m.seq,
                        reached: Pose::from(&meta.camera().pose),
                    }))
                    .await
                    .unwrap();
                }
                Event::Failed { reason, .. } => panic!("classify failed: {reason:?}"),
                _ => {}
            }
        };
        assert_eq!(verdict.seq, seq);
        assert_eq!(verdict.pepper_id, shot.pepper_id);
        assert!(!verdict.degraded);
        let stderr = agent.stop();
        eprintln!("{sent} random bytes in {secs} s, then verdict {verdict:?}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        drop(slave);
    });
}
