//! The agent's session over CAN: the same `Agent` that `pepper-agent run`
//! serves on a board with `[link] kind = "can"`, here on an in-process CAN
//! bus (`ChannelCan`, 8-byte frames with the protocol's ids and
//! fragmentation), against a controller endpoint that presents the bench
//! fixture's peppers and answers moves with the dataset's poses. The verdicts
//! must be the in-process (`pepper-agent offline`) ones. (No SocketCAN in
//! this kernel; the real-bus round trip is opt-in in `agent/tests/link_can.rs`.)

use std::sync::Arc;
use std::time::Duration;

use pepper_agent::capture::FolderCamera;
use pepper_agent::classifier::{ClassifierConfig, PepperClassifier};
use pepper_agent::conversation::SessionConfig;
use pepper_agent::link::can::{CanLink, ChannelCan, Role};
use pepper_agent::link::endpoint::Endpoint;
use pepper_agent::link::{Link, LinkError, LinkStats, Reconnect};
use pepper_agent::log::DecisionLog;
use pepper_agent::serve::{Server, Worker};
use pepper_agent::setup::Setup;
use pepper_bench_tests::{fixture, offline_verdicts};
use pepper_core::protocol::{Arrived, CanIds, Message, Pose};
use pepper_core::reliable::{Event, NodeConfig, Request};
use pepper_formats::dataset::{DatasetSource, FolderDataset};
use tokio::time::timeout;

/// The agent's end of the in-process bus. It cannot be reopened: a reopen
/// attempt fails and the session retries with backoff, as with a missing
/// interface.
struct Bus(CanLink<ChannelCan>);

impl Link for Bus {
    async fn send(&mut self, msg: &Message) -> Result<(), LinkError> {
        self.0.send(msg).await
    }
    async fn recv(&mut self) -> Result<Message, LinkError> {
        self.0.recv().await
    }
    fn stats(&self) -> LinkStats {
        self.0.stats()
    }
    fn name(&self) -> &str {
        self.0.name()
    }
}

impl Reconnect for Bus {
    fn reconnect(&mut self) -> Result<(), LinkError> {
        Err(LinkError::Disconnected {
            link: "in-process CAN bus".into(),
            detail: "cannot be reopened".into(),
        })
    }
}

#[test]
fn the_session_over_can_gives_the_offline_verdicts() {
    let n = 8;
    let f = fixture();
    let want = offline_verdicts(n).unwrap();
    let setup = Setup::load(&f.board, &f.model).unwrap();
    let dataset = FolderDataset::open(&f.dataset).unwrap();
    let shots: Vec<_> = dataset.labels()[..n].to_vec();
    // The cloud pipeline needs a large stack in debug builds.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_stack_size(64 << 20)
        .enable_all()
        .build()
        .unwrap();
    let (agent_bus, controller_bus) = ChannelCan::pair(256);
    let ids = CanIds::default();
    let log_dir = tempfile::tempdir().unwrap();
    let got = rt.block_on(async {
        let c = &setup.board.camera;
        let worker = Worker {
            camera: Box::new(FolderCamera::open(&f.dataset, c.width, c.height).unwrap()),
            classifier: PepperClassifier::new(
                Arc::new(setup.model.clone()),
                ClassifierConfig::from_setup(&setup),
                c.width,
                c.height,
            )
            .unwrap(),
            visual: None,
        };
        let log = DecisionLog::open(&log_dir.path().join("decisions.jsonl")).unwrap();
        let server = Server::new(
            Bus(CanLink::new(agent_bus, ids, Role::Agent, "agent")),
            worker,
            log,
            setup.board.clone(),
            SessionConfig::with_nonce(0xA6E7),
        );
        let (stop, shutdown) = tokio::sync::watch::channel(false);
        let serving = tokio::spawn(server.serve(shutdown));

        let link = CanLink::new(controller_bus, ids, Role::Controller, "controller");
        let mut ctl = Endpoint::new(link, NodeConfig::with_nonce(0xC0417));
        while !(ctl.is_synced() && ctl.peer_is_up()) {
            let _ = timeout(Duration::from_millis(10), ctl.next_event()).await;
        }
        let mut verdicts = Vec::new();
        for shot in &shots {
            let view0 = dataset.load_view(shot, 0).unwrap();
            let seq = ctl
                .request(
                    Request::Classify {
                        pepper_id: shot.pepper_id,
                        camera: Pose::from(&view0.camera.pose),
                        target: None,
                    },
                    Duration::from_secs(30),
                )
                .await
                .unwrap();
            loop {
                let ev = timeout(Duration::from_secs(60), ctl.next_event())
                    .await
                    .expect("the agent answers within a minute")
                    .unwrap();
                match ev {
                    Event::Request(Message::MoveTo(m)) => {
                        let view = dataset.load_view(shot, m.viewpoint).unwrap();
                        let reached = Pose::from(&view.camera.pose);
                        ctl.reply(Message::Arrived(Arrived {
                            seq: m.seq,
                            reached,
                        }))
                        .await
                        .unwrap();
                    }
                    Event::Reply {
                        request: Message::Classify(c),
                        reply: Message::Verdict(v),
                    } if c.seq == seq => {
                        verdicts.push(v);
                        break;
                    }
                    Event::Failed { request, reason } => {
                        panic!("{request:?} failed: {reason:?}")
                    }
                    _ => {}
                }
            }
        }
        let stats = ctl.link().stats();
        stop.send(true).unwrap();
        let agent_stats = serving.await.unwrap().unwrap();
        (verdicts, stats, agent_stats)
    });
    let (verdicts, stats, agent_stats) = got;
    assert_eq!(verdicts.len(), n);
    let (mut extra, mut moves) = (0, 0);
    for (v, w) in verdicts.iter().zip(&want) {
        let id = &w["pepper_id"];
        assert_eq!(v.pepper_id as u64, id.as_u64().unwrap());
        assert_eq!(v.mature, w["mature"], "pepper {id}");
        assert_eq!(
            v.certainty,
            w["certainty"].as_f64().unwrap() as f32,
            "pepper {id}"
        );
        let views: Vec<u64> = v.viewpoints.iter().map(|&x| u64::from(x)).collect();
        let want_views: Vec<u64> = w["viewpoints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect();
        assert_eq!(views, want_views, "pepper {id}");
        assert!(!v.degraded, "pepper {id}");
        extra += usize::from(views.len() > 1);
        // The learned policy may take two extra views: one move each.
        moves += views.len() - 1;
    }
    assert!(extra > 0, "no extra view: moves over CAN are untested");
    assert_eq!(agent_stats.verdicts, n as u64);
    assert_eq!(agent_stats.moves, moves as u64);
    // Every message crossed as whole reassembled CAN transfers.
    let pieces = stats.fragments.expect("a CAN link counts its fragments");
    eprintln!("controller: {stats:?}");
    assert!(stats.received >= n as u64, "{stats:?}");
    assert_eq!(
        (pieces.malformed, pieces.out_of_order, pieces.abandoned),
        (0, 0, 0),
        "{pieces:?}"
    );
    assert_eq!(stats.frames.bad_crc, 0, "{stats:?}");
}
