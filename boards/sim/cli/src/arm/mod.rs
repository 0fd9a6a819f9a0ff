//! The emulated arm controller (`pepper-sim arm`): the controller side of the
//! wire protocol (`docs/protocol.md`) on a serial port, owning the scene as
//! real hardware would.
//!
//! For each pepper it places the camera at viewpoint 0, takes that view from
//! its [`DatasetSource`] (the simulator renders it on demand; a folder of
//! recordings works too), sends `Classify` naming the pepper (its centre
//! with a detector error, [`target`]; none with `--no-target`) and spools
//! the frame (see `pepper_formats::spool`). On `MoveTo` it waits the board's move time
//! for that viewpoint (scaled by `--time-scale`), spools that viewpoint's view
//! and answers `Arrived` with the pose reached: the view's own pose, which
//! includes the arm's repeatability error. The view is loaded (or rendered)
//! and spooled while the arm moves, so that `Arrived` comes after the move
//! time, not after the move time plus the emulation's own work (the agent
//! measures move times: `docs/runtime.md`); only a view that takes longer to
//! prepare than the scaled move makes the arrival late. It counts how often each move
//! request is executed, retries a pepper whose request failed (after a
//! disconnect or a reboot), injects the faults of [`faults`], and writes a
//! report with the truth, the verdicts and the counts ([`report`]).

pub mod cli;
pub mod faults;
pub mod port;
pub mod report;
pub mod target;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use pepper_agent::link::endpoint::{Endpoint, fresh_nonce};
use pepper_agent::link::{FaultyLink, StreamLink};
use pepper_core::Variety;
use pepper_core::protocol::{Arrived, ErrorCode, ErrorReport, Message, Pose};
use pepper_core::reliable::{Event, FailReason, NodeConfig, Request};
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, DatasetSpec, FolderDataset, ShotLabel, View};
use pepper_formats::spool::{self, FrameKey, FrameRequest};
use tokio::time::{Instant, sleep, sleep_until};
use tokio_serial::SerialStream;

use faults::{FaultKind, FaultPlan, FaultSpec, FaultyIo, SharedPlan};
use port::ArmPort;
use report::{MoveRecord, PepperOutcome, PepperRecord, Report, Summary};
use target::{Detector, NamedTarget};

/// The emulated arm's link: frames through the fault wrapper, incoming
/// messages through the drop filter.
pub type ArmLink = FaultyLink<StreamLink<FaultyIo<SerialStream>>>;

/// Everything `pepper-sim arm` is told.
#[derive(Debug, Clone)]
pub struct ArmConfig {
    /// The serial port (or where to publish the pty).
    pub port: PathBuf,
    /// Create a pty and publish its slave at `port`.
    pub create_pty: bool,
    /// Baud rate of a real port.
    pub baud: u32,
    /// `sim:SEED` or a dataset folder.
    pub dataset: String,
    /// Spool directory for the frames.
    pub spool: PathBuf,
    /// The board: move times and viewpoints.
    pub board: BoardProfile,
    /// Move times are multiplied by this.
    pub time_scale: f64,
    /// Faults to inject.
    pub faults: Vec<FaultSpec>,
    /// Seed of the fault dice.
    pub fault_seed: u64,
    /// How much later than the move time a `delay` fault arrives.
    pub delay: Duration,
    /// How long a `disconnect` keeps the port closed.
    pub disconnect_gap: Duration,
    /// Only peppers of this variety.
    pub variety: Option<Variety>,
    /// At most this many peppers (main-dataset shots in dataset order).
    pub peppers: Option<usize>,
    /// Skip this many peppers first.
    pub skip: usize,
    /// How long to wait for a verdict after the Classify was acknowledged.
    pub classify_timeout: Duration,
    /// Attempts per pepper before it counts as lost.
    pub max_attempts: u32,
    /// The report file (JSON lines).
    pub report: Option<PathBuf>,
    /// How the arm names each pepper in its `Classify`; `None`: it names
    /// none (protocol revision 1's `Classify`, `--no-target`).
    pub target: Option<Detector>,
}

/// Attempts in a row whose `Classify` naming a target went unacknowledged,
/// the agent's heartbeats in sync all along and no such `Classify` ever
/// answered by that agent, after which the agent is taken for a revision-1
/// one that drops tag 7 (`docs/protocol.md` section 4.1). Three: a lossy
/// line loses all 4 sends of 3 requests in a row only with odds below 1e-5
/// even at a 20 % frame loss.
const UNACKED_TARGETS_BEFORE_GIVING_UP: u32 = 3;

/// Opens a `--dataset` argument: `sim:SEED` (the lab) or
/// `sim-greenhouse:SEED` renders the simulated paper dataset on demand with
/// the arm's own board (camera and viewpoints), a folder is read as recorded.
pub fn open_source(spec: &str, board: &BoardProfile) -> Result<Box<dyn DatasetSource>> {
    match DatasetSpec::parse(spec)? {
        DatasetSpec::Folder(dir) => Ok(Box::new(
            FolderDataset::open(&dir).with_context(|| format!("dataset {}", dir.display()))?,
        )),
        DatasetSpec::Sim { seed, scene } => Ok(Box::new(pepper_sim::SimDataset::new_in(
            scene,
            seed,
            None,
            pepper_sim::SimParams::default(),
            pepper_sim::Rig::from_profile(board),
        ))),
    }
}

fn make_link(stream: SerialStream, plan: &SharedPlan, name: &str) -> ArmLink {
    let incoming = plan.clone();
    FaultyLink::new(StreamLink::new(FaultyIo::new(stream, plan.clone()), name))
        .lose_incoming(move |_| roll(&incoming, FaultKind::Drop))
}

fn roll(plan: &SharedPlan, kind: FaultKind) -> bool {
    plan.lock().map(|mut p| p.roll(kind)).unwrap_or(false)
}

struct PendingMove {
    seq: u32,
    viewpoint: u8,
    due: Instant,
    /// Its view, being loaded and spooled: an index into the pepper's
    /// [`Prepared`] list.
    view: usize,
}

/// A view loaded and spooled while the arm moves: its spool folder and the
/// pose reached.
type Prepared = tokio::task::JoinHandle<Result<(PathBuf, Pose)>>;

enum SessionFault {
    Reboot,
    Disconnect,
}

enum Wake {
    Event(Result<Event, pepper_agent::link::LinkError>),
    MoveDue,
    Fault,
}

/// The controller.
pub struct Arm {
    cfg: ArmConfig,
    source: Arc<dyn DatasetSource>,
    port: ArmPort,
    plan: SharedPlan,
    endpoint: Endpoint<ArmLink>,
    report: Report,
    moves: BTreeMap<(u64, u32), MoveRecord>,
    reboots: u32,
    disconnects: u32,
    /// The agent boot (nonce) that has answered a `Classify` naming a target.
    targets_understood_by: Option<u64>,
    /// Attempts in a row whose `Classify` naming a target got no Ack.
    unacked_targets: u32,
}

fn endpoint_config() -> NodeConfig {
    NodeConfig::with_nonce(fresh_nonce())
}

impl Arm {
    /// Opens the dataset, the port and the report.
    pub fn new(cfg: ArmConfig) -> Result<Self> {
        let source: Arc<dyn DatasetSource> = Arc::from(open_source(&cfg.dataset, &cfg.board)?);
        // The error names the folder.
        spool::clear(&cfg.spool)?;
        let plan = FaultPlan::new(&cfg.faults, cfg.fault_seed).shared();
        let mut port = ArmPort::new(&cfg.port, cfg.baud, cfg.create_pty);
        let stream = port
            .open()
            .with_context(|| format!("port {}", cfg.port.display()))?;
        let name = cfg.port.display().to_string();
        let endpoint = Endpoint::new(make_link(stream, &plan, &name), endpoint_config());
        let report = Report::create(cfg.report.as_deref())?;
        Ok(Arm {
            cfg,
            source,
            port,
            plan,
            endpoint,
            report,
            moves: BTreeMap::new(),
            reboots: 0,
            disconnects: 0,
            targets_understood_by: None,
            unacked_targets: 0,
        })
    }

    /// The peppers this run classifies.
    pub fn shots(&self) -> Vec<ShotLabel> {
        let v = self.cfg.variety;
        self.source
            .labels()
            .iter()
            .filter(|l| l.repetition.is_none() && v.is_none_or(|v| l.variety == v))
            .skip(self.cfg.skip)
            .take(self.cfg.peppers.unwrap_or(usize::MAX))
            .copied()
            .collect()
    }

    async fn load(&self, shot: ShotLabel, viewpoint: u8) -> Result<View> {
        let source = self.source.clone();
        tokio::task::spawn_blocking(move || source.load_view(&shot, viewpoint))
            .await
            .context("view loader")?
            .with_context(|| format!("pepper {} viewpoint {viewpoint}", shot.pepper_id))
    }

    /// The target to name for `shot` (its truth may take a scene build:
    /// off the executor).
    async fn name_target(
        &self,
        detector: Detector,
        shot: ShotLabel,
        view0: &View,
    ) -> Result<NamedTarget> {
        let source = self.source.clone();
        let board = self.cfg.board.clone();
        let camera = view0.camera.pose;
        tokio::task::spawn_blocking(move || detector.name(&*source, &board, &shot, &camera))
            .await
            .context("target truth")?
    }

    /// A `Classify` naming a target got no Ack: after
    /// [`UNACKED_TARGETS_BEFORE_GIVING_UP`] such attempts in a row from an
    /// agent in sync that never answered one, it is a revision-1 agent and
    /// the run stops with an error that says so.
    fn unacknowledged_target(&mut self) -> Result<()> {
        let agent = self.endpoint.peer_nonce();
        let in_sync = self.endpoint.is_synced() && self.endpoint.peer_is_up();
        if !in_sync || agent.is_none() || self.targets_understood_by == agent {
            return Ok(());
        }
        self.unacked_targets += 1;
        if self.unacked_targets >= UNACKED_TARGETS_BEFORE_GIVING_UP {
            bail!(
                "the agent on {} never acknowledged a Classify naming its target (tag 7) in {} \
                 attempts, its heartbeats in sync all along: it speaks protocol revision 1, \
                 which has no targets (docs/protocol.md section 4.1); run the arm with --no-target",
                self.port.path().display(),
                self.unacked_targets
            );
        }
        Ok(())
    }

    /// The agent answered `c`: if it named a target, this agent boot
    /// understands revision 2.
    fn target_answered(&mut self, c: &pepper_core::protocol::Classify) {
        if c.target.is_some() {
            self.targets_understood_by = self.endpoint.peer_nonce();
            self.unacked_targets = 0;
        }
    }

    async fn spool_view(&self, key: FrameKey, view: View) -> Result<PathBuf> {
        let dir = self.cfg.spool.clone();
        tokio::task::spawn_blocking(move || spool::write_frame(&dir, &key, &view))
            .await
            .context("spool writer")?
            .with_context(|| format!("spool {}", self.cfg.spool.display()))
    }

    /// Classifies every pepper, then writes the summary.
    pub async fn run(mut self) -> Result<Summary> {
        let shots = self.shots();
        if shots.is_empty() {
            bail!("{}: no peppers to classify", self.source.describe());
        }
        tracing::info!(
            "arm: {} peppers from {}",
            shots.len(),
            self.source.describe()
        );
        for shot in shots {
            let record = self.pepper(shot).await?;
            self.report.pepper(&record)?;
        }
        let summary = Summary {
            peppers: self.report.peppers(),
            moves: self.moves.values().cloned().collect(),
            faults: self
                .plan
                .lock()
                .map(|p| {
                    p.injected()
                        .into_iter()
                        .map(|(k, n)| (k.to_string(), n))
                        .collect()
                })
                .unwrap_or_default(),
            reboots: self.reboots,
            disconnects: self.disconnects,
            resends: self.endpoint.stats().resends,
            duplicates: self.endpoint.stats().duplicates,
        };
        self.report.summary(&summary)?;
        // Let the last acknowledgements go out before the port closes.
        let linger = sleep(Duration::from_millis(200));
        tokio::pin!(linger);
        loop {
            tokio::select! {
                _ = &mut linger => break,
                r = self.endpoint.next_event() => if r.is_err() { break },
            }
        }
        Ok(summary)
    }

    /// Pumps events until the agent's heartbeats echo our nonce.
    async fn wait_synced(&mut self) -> Result<()> {
        let mut warned = Instant::now();
        while !(self.endpoint.is_synced() && self.endpoint.peer_is_up()) {
            if warned.elapsed() > Duration::from_secs(10) {
                tracing::warn!(
                    "arm: waiting for the agent on {}",
                    self.port.path().display()
                );
                warned = Instant::now();
            }
            // Becoming synchronised is not an event: look again every 10 ms.
            let ev = tokio::select! {
                ev = self.endpoint.next_event() => ev,
                _ = sleep(Duration::from_millis(10)) => continue,
            };
            match ev {
                Ok(Event::Request(m)) => self.refuse(&m, "no pepper in progress").await?,
                Ok(ev) => tracing::debug!("arm: waiting for sync: {ev:?}"),
                Err(e) => {
                    tracing::debug!("arm link: {e}");
                    sleep(Duration::from_millis(50)).await;
                }
            }
        }
        Ok(())
    }

    async fn refuse(&mut self, m: &Message, why: &str) -> Result<()> {
        let e = ErrorReport::new(m.request_seq(), ErrorCode::BAD_REQUEST, why);
        self.endpoint
            .reply(Message::Error(e))
            .await
            .map_err(anyhow::Error::from)
    }

    async fn pepper(&mut self, shot: ShotLabel) -> Result<PepperRecord> {
        let mut record = PepperRecord::new(&shot);
        let view0 = self.load(shot, 0).await?;
        let pose0 = Pose::from(&view0.camera.pose);
        if let Some(detector) = self.cfg.target {
            record.target = Some(self.name_target(detector, shot, &view0).await?);
        }
        let target = record.target.as_ref().map(|t| t.sent_m);
        let mut spooled: Vec<PathBuf> = Vec::new();
        // Views of moves being made (taken at arrival; a move the pepper
        // ended before is awaited at its end, so its frame is removed).
        let mut preparing: Vec<Option<Prepared>> = Vec::new();
        'attempt: loop {
            record.attempts += 1;
            if record.attempts > self.cfg.max_attempts {
                record.outcome = PepperOutcome::Lost;
                break;
            }
            self.wait_synced().await?;
            tracing::debug!("arm: pepper {} attempt {}", shot.pepper_id, record.attempts);
            let fault = if record.attempts == 1 {
                if roll(&self.plan, FaultKind::Reboot) {
                    Some(SessionFault::Reboot)
                } else if roll(&self.plan, FaultKind::Disconnect) {
                    Some(SessionFault::Disconnect)
                } else {
                    None
                }
            } else {
                None
            };
            let seq = match self
                .endpoint
                .request(
                    Request::Classify {
                        pepper_id: shot.pepper_id,
                        camera: pose0,
                        target,
                    },
                    self.cfg.classify_timeout,
                )
                .await
            {
                Ok(seq) => seq,
                Err(e) => {
                    tracing::warn!("arm: classify not sent: {e}");
                    sleep(Duration::from_millis(50)).await;
                    continue 'attempt;
                }
            };
            let key = FrameKey {
                request: FrameRequest::Classify,
                nonce: self.endpoint.nonce(),
                seq,
                pepper_id: shot.pepper_id,
                viewpoint: 0,
            };
            spooled.push(self.spool_view(key, view0.clone()).await?);
            tracing::debug!("arm: classify {seq} sent, frame spooled");
            // A session fault strikes while the agent works on the pepper:
            // within 20 ms of the Classify, or at once when a move comes.
            let mut fault_at = fault.as_ref().map(|_| {
                let ms = self.plan.lock().map(|mut p| p.below(20)).unwrap_or(0);
                Instant::now() + Duration::from_millis(ms)
            });
            let mut fault = fault;
            let mut moving: Option<PendingMove> = None;
            loop {
                let wake = {
                    let due = moving.as_ref().map(|m| m.due);
                    let move_due = async move {
                        match due {
                            Some(d) => sleep_until(d).await,
                            None => std::future::pending().await,
                        }
                    };
                    let armed = fault.is_some();
                    let fault_due = async move {
                        match fault_at {
                            Some(d) if armed => sleep_until(d).await,
                            _ => std::future::pending().await,
                        }
                    };
                    tokio::select! {
                        r = self.endpoint.next_event() => Wake::Event(r),
                        _ = move_due => Wake::MoveDue,
                        _ = fault_due => Wake::Fault,
                    }
                };
                match wake {
                    Wake::Event(Err(e)) => {
                        tracing::debug!("arm link: {e}");
                        sleep(Duration::from_millis(50)).await;
                    }
                    Wake::Event(Ok(ev)) => match ev {
                        Event::Request(Message::MoveTo(m)) => {
                            let agent_nonce = self.endpoint.peer_nonce().unwrap_or(0);
                            let rec =
                                self.moves
                                    .entry((agent_nonce, m.seq))
                                    .or_insert(MoveRecord {
                                        agent_nonce: format!("{agent_nonce:016x}"),
                                        seq: m.seq,
                                        pepper_id: shot.pepper_id,
                                        viewpoint: m.viewpoint,
                                        executions: 0,
                                        outcome: String::new(),
                                    });
                            rec.executions += 1;
                            if moving.is_some() {
                                rec.outcome = "refused: busy".into();
                                let e =
                                    ErrorReport::new(Some(m.seq), ErrorCode::BUSY, "arm is moving");
                                self.endpoint.reply(Message::Error(e)).await?;
                                continue;
                            }
                            let Some(vp) = self.cfg.board.viewpoint(m.viewpoint).copied() else {
                                rec.outcome = "refused: unknown viewpoint".into();
                                // Spec section 3.1: a viewpoint above 5 is a bad request.
                                let e = ErrorReport::new(
                                    Some(m.seq),
                                    ErrorCode::BAD_REQUEST,
                                    "unknown viewpoint",
                                );
                                self.endpoint.reply(Message::Error(e)).await?;
                                continue;
                            };
                            record.moves += 1;
                            if roll(&self.plan, FaultKind::NoArrival) {
                                rec.outcome = "no arrival (fault)".into();
                                continue;
                            }
                            let mut t =
                                Duration::from_secs_f64(vp.move_time_s * self.cfg.time_scale);
                            if roll(&self.plan, FaultKind::Delay) {
                                rec.outcome = "delayed (fault)".into();
                                t += self.cfg.delay;
                            } else {
                                rec.outcome = "arrived".into();
                            }
                            if fault.is_some() {
                                fault_at = Some(Instant::now());
                            }
                            let key = FrameKey {
                                request: FrameRequest::MoveTo,
                                nonce: agent_nonce,
                                seq: m.seq,
                                pepper_id: shot.pepper_id,
                                viewpoint: m.viewpoint,
                            };
                            let due = Instant::now() + t;
                            preparing.push(Some(self.prepare_view(shot, key)));
                            moving = Some(PendingMove {
                                seq: m.seq,
                                viewpoint: m.viewpoint,
                                due,
                                view: preparing.len() - 1,
                            });
                        }
                        Event::Request(other) => {
                            self.refuse(&other, "controller takes MoveTo only").await?
                        }
                        Event::Reply {
                            request: Message::Classify(c),
                            reply: Message::Verdict(v),
                        } if c.seq == seq => {
                            self.target_answered(&c);
                            record.verdict = Some(v.into());
                            record.outcome = PepperOutcome::Verdict;
                            break 'attempt;
                        }
                        Event::Failed {
                            request: Message::Classify(c),
                            reason,
                        } if c.seq == seq => {
                            if matches!(reason, FailReason::Refused(_)) {
                                self.target_answered(&c);
                            }
                            match reason {
                                FailReason::NoAck if c.target.is_some() => {
                                    self.unacknowledged_target()?;
                                    record.retries.push(format!("{:?}", FailReason::NoAck));
                                    continue 'attempt;
                                }
                                FailReason::Refused(e) if e.code == ErrorCode::BUSY => {
                                    sleep(Duration::from_millis(100)).await;
                                    continue 'attempt;
                                }
                                FailReason::Refused(e) if e.code == ErrorCode::ABANDONED => {
                                    // The agent dropped it after a link reset:
                                    // present the pepper again (a new number).
                                    record.retries.push("Abandoned".into());
                                    continue 'attempt;
                                }
                                FailReason::Refused(e) if e.code == ErrorCode::RECORDED => {
                                    record.outcome = PepperOutcome::Recorded;
                                    break 'attempt;
                                }
                                FailReason::Refused(e) => {
                                    record.outcome = PepperOutcome::Error;
                                    record.error = Some(format!("code {}: {}", e.code.0, e.text));
                                    break 'attempt;
                                }
                                other => {
                                    tracing::info!(
                                        "arm: pepper {} classify {seq} failed ({other:?}); asking again",
                                        shot.pepper_id
                                    );
                                    record.retries.push(format!("{other:?}"));
                                    continue 'attempt;
                                }
                            }
                        }
                        _ => {}
                    },
                    Wake::MoveDue => {
                        let Some(m) = moving.take() else { continue };
                        let Some(view) = preparing.get_mut(m.view).and_then(Option::take) else {
                            continue;
                        };
                        let (dir, reached) = view.await.context("view preparation")??;
                        spooled.push(dir);
                        tracing::debug!(seq = m.seq, viewpoint = m.viewpoint, "arm: arrived");
                        self.endpoint
                            .reply(Message::Arrived(Arrived {
                                seq: m.seq,
                                reached,
                            }))
                            .await?;
                    }
                    Wake::Fault => match fault.take() {
                        Some(SessionFault::Reboot) => {
                            self.reboots += 1;
                            record.faults.push("reboot".into());
                            let cfg = endpoint_config();
                            tracing::warn!("arm: rebooting (new nonce {:016x})", cfg.nonce);
                            let placeholder =
                                Endpoint::new(self.placeholder_link()?, endpoint_config());
                            let link =
                                std::mem::replace(&mut self.endpoint, placeholder).into_link();
                            self.endpoint = Endpoint::new(link, cfg);
                            continue 'attempt;
                        }
                        Some(SessionFault::Disconnect) => {
                            self.disconnects += 1;
                            record.faults.push("disconnect".into());
                            self.disconnect().await?;
                        }
                        None => {}
                    },
                }
            }
        }
        for view in preparing.into_iter().flatten() {
            if let Ok(Ok((dir, _))) = view.await {
                spooled.push(dir);
            }
        }
        for dir in spooled {
            let _ = std::fs::remove_dir_all(dir);
        }
        Ok(record)
    }

    /// Loads (or renders) `key`'s view of `shot` and spools it, off the
    /// executor, while the arm moves.
    fn prepare_view(&self, shot: ShotLabel, key: FrameKey) -> Prepared {
        let source = self.source.clone();
        let spool = self.cfg.spool.clone();
        tokio::task::spawn_blocking(move || {
            let viewpoint = key.viewpoint;
            let view = source
                .load_view(&shot, viewpoint)
                .with_context(|| format!("pepper {} viewpoint {viewpoint}", shot.pepper_id))?;
            let reached = Pose::from(&view.camera.pose);
            let dir = spool::write_frame(&spool, &key, &view)
                .with_context(|| format!("spool {}", spool.display()))?;
            Ok((dir, reached))
        })
    }

    /// A link on a throwaway pty, to hold the endpoint's place while the
    /// real port is closed.
    fn placeholder_link(&self) -> Result<ArmLink> {
        let (master, _slave) = SerialStream::pair().context("placeholder pty")?;
        Ok(make_link(master, &self.plan, "closed"))
    }

    /// Closes the port, waits, and opens it again; the endpoint fails its
    /// pending requests (not replayed).
    async fn disconnect(&mut self) -> Result<()> {
        tracing::warn!(
            "arm: closing {} for {:?}",
            self.port.path().display(),
            self.cfg.disconnect_gap
        );
        let old = self.endpoint.replace_link(self.placeholder_link()?);
        drop(old);
        self.port.close();
        sleep(self.cfg.disconnect_gap).await;
        let stream = self
            .port
            .open()
            .with_context(|| format!("reopening {}", self.port.path().display()))?;
        let name = self.cfg.port.display().to_string();
        self.endpoint
            .replace_link(make_link(stream, &self.plan, &name));
        Ok(())
    }
}
