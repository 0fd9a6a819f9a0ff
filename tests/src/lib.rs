//! Shared helpers of the bench tests: build the two programs, make a small
//! dataset and a small model, run `pepper-agent run` and `pepper-sim arm` as
//! two processes on a pty the arm publishes, and read back what each side
//! recorded (the decision log, the arm's report).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use pepper_core::Variety;
use pepper_core::camera::{DepthCamera, Intrinsics};
use pepper_core::viewpoint::{PAPER_VIEWPOINTS, camera_pose};
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{ShotLabel, Split, View, write_labels, write_view};
use serde_json::Value;

#[allow(dead_code, missing_docs)]
#[path = "../../agent/core/src/segment/test_scene.rs"]
pub mod test_scene;

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `boards/sim.toml`.
pub fn sim_board() -> PathBuf {
    repo_root().join("boards/sim.toml")
}

/// A temporary folder that lives as long as this test process and is
/// removed when it ends, however it ends.
///
/// A static fixture's [`tempfile::TempDir`] is never dropped (Rust runs no
/// destructors of statics, and the test harness offers no hook at exit), so
/// the folder is handed to a watcher process ([`remove_at_exit`]) that
/// removes it once this process has exited: normally, by a panic that
/// aborts, or killed. If no watcher can be started, or the watcher itself is
/// killed, the folder stays until the next run: the folders are named
/// `pepper-bench-<pid>-XXXXXX`, and each new one first removes those of
/// processes that are gone (on Linux, where `/proc` tells). Only folders of
/// that name, which this crate made, are ever removed.
pub fn process_temp_dir() -> tempfile::TempDir {
    const PREFIX: &str = "pepper-bench-";
    let tmp = std::env::temp_dir();
    if Path::new("/proc/self").exists()
        && let Ok(entries) = std::fs::read_dir(&tmp)
    {
        for entry in entries.flatten() {
            let name = entry.file_name();
            let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(PREFIX)) else {
                continue;
            };
            // `<pid>-<tempfile's 6 random characters>`, nothing else.
            let Some((pid, random)) = rest.split_once('-') else {
                continue;
            };
            let Ok(pid) = pid.parse::<u32>() else {
                continue;
            };
            if random.len() != 6 || !random.bytes().all(|b| b.is_ascii_alphanumeric()) {
                continue;
            }
            if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
    }
    let dir = tempfile::Builder::new()
        .prefix(&format!("{PREFIX}{}-", std::process::id()))
        .tempdir()
        .expect("a temporary folder for the bench fixture");
    remove_at_exit(dir.path());
    dir
}

/// Starts a watcher that removes `dir` once this process has exited.
///
/// The watcher (`sh`: `cat` until end of input, then `rm -rf`) reads a pipe
/// whose only write end this process holds, kept open in a static until
/// the process exits; the kernel closes it then, however the process ends,
/// and the watcher removes the folder. (The standard library opens pipes
/// close-on-exec, so the programs the tests start do not hold it open.) The
/// watcher runs in its own process group, so a Ctrl-C at the terminal that
/// stops the tests does not stop it. Nothing unsafe, no `atexit`.
pub fn remove_at_exit(dir: &Path) {
    use std::os::unix::process::CommandExt;
    static WATCHERS: std::sync::Mutex<Vec<std::process::ChildStdin>> =
        std::sync::Mutex::new(Vec::new());
    let spawned = Command::new("sh")
        .arg("-c")
        .arg(r#"cat >/dev/null; exec rm -rf -- "$1""#)
        .arg("pepper-bench-cleanup")
        .arg(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn();
    match spawned {
        // The watcher outlives this process: its handle is not waited for.
        Ok(mut child) => {
            if let Some(pipe) = child.stdin.take() {
                WATCHERS
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(pipe);
            }
        }
        Err(e) => eprintln!(
            "{} stays after this test process ({e}); the next run removes it",
            dir.display()
        ),
    }
}

/// The programs under test, built in release and copied to a private
/// directory (the shared target directory may be rebuilt meanwhile).
#[derive(Debug)]
pub struct Binaries {
    /// Holds the copies.
    _dir: tempfile::TempDir,
    /// `pepper-agent`.
    pub agent: PathBuf,
    /// `pepper-sim`.
    pub sim: PathBuf,
    /// `pepper-train`.
    pub train: PathBuf,
    /// `bench-dataset` (this crate's dataset writer).
    pub dataset: PathBuf,
}

/// Builds the programs once (release: perception, rendering and PNG
/// coding are slow in debug) and returns their paths. With this crate's
/// `realsense` feature they are built with the agent's and the trainer's
/// `realsense` feature (they read `view<i>.bag` views).
pub fn binaries() -> &'static Binaries {
    static BINS: OnceLock<Binaries> = OnceLock::new();
    BINS.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut build = Command::new(cargo);
        build.current_dir(repo_root()).args([
            "build",
            "-q",
            "--release",
            "-p",
            "pepper-agent",
            "-p",
            "pepper-sim-cli",
            "-p",
            "model-export",
            "-p",
            "pepper-bench-tests",
            "--bins",
        ]);
        if cfg!(feature = "realsense") {
            build.args([
                "--features",
                "pepper-agent/realsense,model-export/realsense",
            ]);
        }
        let status = build.status().expect("running cargo build");
        assert!(
            status.success(),
            "cargo build --release of the programs failed"
        );
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| repo_root().join("target"));
        let dir = process_temp_dir();
        let copy = |name: &str| {
            let to = dir.path().join(name);
            std::fs::copy(target.join("release").join(name), &to)
                .unwrap_or_else(|e| panic!("copying {name}: {e}"));
            to
        };
        Binaries {
            agent: copy("pepper-agent"),
            sim: copy("pepper-sim"),
            train: copy("pepper-train"),
            dataset: copy("bench-dataset"),
            _dir: dir,
        }
    })
}

/// Writes a small dataset folder (`labels.csv` plus six views per pepper)
/// of synthetic scenes: the segmentation tests' pepper, coloured between
/// green and red by its class, seen from the paper's six viewpoints.
/// Classes alternate 2, 3, 4; the coloured fractions overlap near 0.5 so
/// that some peppers are uncertain.
pub fn write_dataset(dir: &Path, peppers: u32, seed: u64) -> Result<Vec<ShotLabel>> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (640, 480);
    let intrinsics = Intrinsics::pinhole(w, h, 615.0, 615.0, 320.0, 240.0);
    let centre = nalgebra::Point3::new(0.6, 0.0, 1.0);
    let mut labels = Vec::new();
    for id in 1..=peppers {
        let class = 2 + ((id - 1) % 3) as u8;
        let fraction: f32 = match class {
            2 => rng.random_range(0.05..0.6),
            3 => rng.random_range(0.4..0.95),
            _ => rng.random_range(0.8..1.0),
        };
        let label = ShotLabel {
            pepper_id: id,
            variety: Variety::Red,
            class,
            mature: ShotLabel::class_is_mature(class),
            coloured_fraction: fraction,
            split: Split::Train,
            repetition: None,
        };
        let shot = dir.join(label.shot_dir());
        std::fs::create_dir_all(&shot)?;
        for (vp, az, tilt) in PAPER_VIEWPOINTS {
            // Each side shows a different share of colour.
            let f = (fraction + rng.random_range(-0.25f32..0.25)).clamp(0.0, 1.0);
            let green = [60.0, 120.0, 35.0];
            let red = [190.0, 25.0, 20.0];
            let rgb = std::array::from_fn(|c| green[c] + (red[c] - green[c]) * f);
            let mut cfg =
                test_scene::SceneConfig::red(w, h, seed ^ (u64::from(id) << 8) ^ u64::from(vp));
            cfg.pepper_rgb = rgb;
            let scene = test_scene::render(&cfg);
            let mut pose = camera_pose(centre, az, tilt, 0.285);
            // The arm's repeatability: a fraction of a millimetre.
            pose.translation.vector.x += rng.random_range(-0.0005f32..0.0005);
            let view = View {
                viewpoint: vp,
                camera: DepthCamera {
                    intrinsics,
                    depth_scale: 0.001,
                    pose,
                },
                width: w,
                height: h,
                rgb: scene.rgb,
                depth: scene.depth,
                truth_mask: None,
                truth: None,
            };
            write_view(&shot, &view)?;
        }
        labels.push(label);
    }
    write_labels(&dir.join("labels.csv"), &labels)?;
    Ok(labels)
}

/// Writes a dataset folder of `per_class` immature and `per_class` mature
/// red training peppers of the simulated board (`pepper_sim::SimDataset`
/// with seed `seed`, default parameters, the built-in `boards/sim.toml`
/// rig: 640x480), interleaved; returns their labels.
pub fn write_sim_dataset(dir: &Path, seed: u64, per_class: usize) -> Result<Vec<ShotLabel>> {
    use pepper_formats::dataset::DatasetSource;
    let ds = pepper_sim::SimDataset::new(
        seed,
        Some(Variety::Red),
        pepper_sim::SimParams::default(),
        pepper_sim::Rig::builtin(),
    );
    let pick = |mature: bool| {
        ds.labels()
            .iter()
            .filter(move |l| {
                l.variety == Variety::Red
                    && l.split == Split::Train
                    && l.repetition.is_none()
                    && l.mature == mature
            })
            .take(per_class)
            .copied()
    };
    let shots: Vec<ShotLabel> = pick(false)
        .zip(pick(true))
        .flat_map(|(a, b)| [a, b])
        .collect();
    if shots.len() != 2 * per_class {
        bail!("sim:{seed} has fewer than {per_class} red training peppers of each maturity");
    }
    pepper_sim::write_shots(&ds, &shots, dir, false)?;
    Ok(shots)
}

/// Runs `cmd` and returns its stdout; fails with its stderr if it fails.
pub fn run_ok(cmd: &mut Command) -> Result<String> {
    let out = cmd.output().with_context(|| format!("running {cmd:?}"))?;
    if !out.status.success() {
        bail!(
            "{cmd:?} failed ({}):\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Trains a `trees`-tree red model on the dataset folder with the release
/// `pepper-train` (the agent's own perception) and writes it to `out`.
pub fn train_model(dataset: &Path, board: &Path, trees: usize, out: &Path) -> Result<()> {
    run_ok(
        Command::new(&binaries().train)
            .arg("train")
            .arg("--dataset")
            .arg(dataset)
            .arg("--variety")
            .arg("red")
            .arg("--trees")
            .arg(trees.to_string())
            .arg("--board")
            .arg(board)
            .arg("--out")
            .arg(out),
    )?;
    Ok(())
}

/// The agent's in-process verdicts (`pepper-agent offline`) for the first
/// `n` peppers of the fixture: one JSON object per pepper.
pub fn offline_verdicts(n: usize) -> Result<Vec<Value>> {
    let f = fixture();
    offline_verdicts_of(&f.board, &f.model, Path::new(&f.dataset), n)
}

/// `pepper-agent offline` on `dataset` with `board` and `model`, first `n`
/// peppers: one JSON object per pepper.
pub fn offline_verdicts_of(
    board: &Path,
    model: &Path,
    dataset: &Path,
    n: usize,
) -> Result<Vec<Value>> {
    let text = run_ok(
        Command::new(&binaries().agent)
            .arg("offline")
            .arg("--board")
            .arg(board)
            .arg("--model")
            .arg(model)
            .arg("--dataset")
            .arg(dataset)
            .arg("--peppers")
            .arg(n.to_string()),
    )?;
    text.lines()
        .map(|l| serde_json::from_str(l).with_context(|| l.to_string()))
        .collect()
}

/// A dataset and a model shared by the tests of one test binary.
#[derive(Debug)]
pub struct Fixture {
    /// Holds the files.
    pub dir: tempfile::TempDir,
    /// The dataset folder (or `sim:SEED`).
    pub dataset: String,
    /// The model.
    pub model: PathBuf,
    /// The board profile the bench runs use (the sim board with costs that
    /// make extra views pay often, so that the move faults are exercised).
    pub board: PathBuf,
    /// Peppers in the dataset.
    pub peppers: usize,
}

/// The shared fixture: 36 synthetic peppers, a 50-tree model.
pub fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = process_temp_dir();
        let data = dir.path().join("dataset");
        let n = 36;
        run_ok(
            Command::new(&binaries().dataset)
                .arg(&data)
                .arg(n.to_string())
                .arg("7"),
        )
        .expect("writing the dataset");
        let text = std::fs::read_to_string(sim_board()).expect("sim board");
        // Cheap robot time: eq. 1 fires whenever the regression predicts a gain.
        let text = text.replace("c_robot = 4.76e-4", "c_robot = 1.0e-6");
        let board_path = dir.path().join("bench.toml");
        std::fs::write(&board_path, text).expect("writing the board");
        BoardProfile::load(&board_path).expect("bench board");
        let model = dir.path().join("model.pcm");
        train_model(&data, &board_path, 50, &model).expect("training");
        Fixture {
            dataset: data.display().to_string(),
            dir,
            model,
            board: board_path,
            peppers: n as usize,
        }
    })
}

/// One bench run's settings.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Peppers.
    pub peppers: usize,
    /// Skip this many first.
    pub skip: usize,
    /// `--fault` arguments.
    pub faults: Vec<String>,
    /// Fault seed.
    pub fault_seed: u64,
    /// Arm time scale.
    pub time_scale: f64,
    /// Tell the agent the arm's time scale (`--arm-time-scale`), so that its
    /// move-time estimate reads the arm's moves in board seconds; `false`
    /// for an agent from before move-time estimates (no such flag).
    pub agent_knows_time_scale: bool,
    /// What the agent is told instead of `time_scale`: with `time_scale`
    /// twice this, an arm twice as slow as the board profile says.
    pub agent_time_scale: Option<f64>,
    /// Agent arrival timeout, s.
    pub arrival_timeout_s: f64,
    /// Arm delay for `delay`, s.
    pub delay_s: f64,
    /// Give up after this long.
    pub timeout: Duration,
    /// What the arm shows (default: the fixture's dataset folder).
    pub dataset: Option<String>,
    /// The board profile of both sides (default: the fixture's).
    pub board: Option<PathBuf>,
    /// The agent's model (default: the fixture's).
    pub model: Option<PathBuf>,
    /// The agent's program and leading arguments instead of the x86 build,
    /// e.g. `["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu", ".../pepper-agent"]`.
    pub agent_command: Option<Vec<String>>,
    /// More arguments of `pepper-sim arm` (e.g. `--target-sigma-m 0`).
    pub arm_args: Vec<String>,
    /// The emulated arm's program instead of this build's `pepper-sim`
    /// (another build's, for the compatibility tests).
    pub arm_program: Option<PathBuf>,
}

impl Default for RunSpec {
    fn default() -> Self {
        RunSpec {
            peppers: 6,
            skip: 0,
            faults: Vec::new(),
            fault_seed: 1,
            time_scale: 0.01,
            agent_knows_time_scale: true,
            agent_time_scale: None,
            arrival_timeout_s: 1.0,
            delay_s: 1.5,
            // A hang guard, not a speed target: a lost verdict costs the
            // arm's resend period (classify timeout 30 s / 4 sends), and a
            // 20% drop run of 6 peppers loses a few; a shared 2-core machine
            // adds its own stalls.
            timeout: Duration::from_secs(180),
            dataset: None,
            board: None,
            model: None,
            agent_command: None,
            arm_args: Vec::new(),
            arm_program: None,
        }
    }
}

/// What one bench run left behind.
#[derive(Debug)]
pub struct RunResult {
    /// The arm's pepper lines.
    pub peppers: Vec<Value>,
    /// The arm's summary line.
    pub summary: Value,
    /// The agent's decision log lines.
    pub log: Vec<Value>,
    /// The agent's stderr.
    pub agent_stderr: String,
    /// The arm's stderr.
    pub arm_stderr: String,
    /// Wall time of the run.
    pub elapsed: Duration,
}

fn json_lines(path: &Path) -> Result<Vec<Value>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    text.lines()
        .map(|l| serde_json::from_str(l).with_context(|| format!("{}: {l}", path.display())))
        .collect()
}

fn wait_for(child: &mut Child, timeout: Duration) -> Result<std::process::ExitStatus> {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait()? {
            return Ok(s);
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            bail!("process did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn terminate(child: &mut Child) {
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    if wait_for(child, Duration::from_secs(5)).is_err() {
        let _ = child.kill();
        let _ = child.wait();
    }
}

fn read_all(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// The agent process, started on its own (for the fuzz test).
pub struct AgentProcess {
    /// The process.
    pub child: Child,
    /// Its stderr file.
    pub stderr: PathBuf,
}

impl AgentProcess {
    /// Starts `pepper-agent run` on `port` with the fixture's board and model.
    pub fn start(dir: &Path, port: &Path, arrival_timeout_s: f64) -> Result<Self> {
        let f = fixture();
        Self::start_with(dir, port, arrival_timeout_s, &f.board, &f.model)
    }

    /// Starts `pepper-agent run` on `port` with `board` and `model`.
    pub fn start_with(
        dir: &Path,
        port: &Path,
        arrival_timeout_s: f64,
        board: &Path,
        model: &Path,
    ) -> Result<Self> {
        Self::start_command(dir, port, arrival_timeout_s, board, model, None, None)
    }

    /// As [`AgentProcess::start_with`], with `command` (program and leading
    /// arguments, e.g. an emulator and a cross-built agent) instead of the
    /// release build of this machine, and `--arm-time-scale` if given.
    pub fn start_command(
        dir: &Path,
        port: &Path,
        arrival_timeout_s: f64,
        board: &Path,
        model: &Path,
        command: Option<&[String]>,
        arm_time_scale: Option<f64>,
    ) -> Result<Self> {
        let stderr = dir.join("agent.stderr");
        let mut cmd = match command {
            Some([program, args @ ..]) => {
                let mut c = Command::new(program);
                c.args(args);
                c
            }
            _ => Command::new(&binaries().agent),
        };
        cmd.arg("run");
        if let Some(scale) = arm_time_scale {
            cmd.arg("--arm-time-scale").arg(scale.to_string());
        }
        let child = cmd
            .arg("--board")
            .arg(board)
            .arg("--model")
            .arg(model)
            .arg("--log")
            .arg(dir.join("decisions.jsonl"))
            .arg("--port")
            .arg(port)
            .arg("--spool")
            .arg(dir.join("spool"))
            .arg("--arrival-timeout-s")
            .arg(arrival_timeout_s.to_string())
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr)?)
            .spawn()
            .context("starting pepper-agent")?;
        Ok(AgentProcess { child, stderr })
    }

    /// Stops it with SIGTERM.
    pub fn stop(mut self) -> String {
        terminate(&mut self.child);
        read_all(&self.stderr)
    }
}

/// The emulated arm (`pepper-sim arm`) on a pty it publishes in `dir`.
pub struct ArmProcess {
    /// The process.
    pub child: Child,
    /// The published pty (the agent's `--port`).
    pub tty: PathBuf,
    /// Its spool directory (the agent's `--spool`).
    pub spool: PathBuf,
    /// Its report, JSON lines.
    pub report: PathBuf,
    /// Its stderr file.
    pub stderr: PathBuf,
}

impl ArmProcess {
    /// Starts the arm on `dataset` with `board` and the spec's faults.
    pub fn start(spec: &RunSpec, dir: &Path, dataset: &str, board: &Path) -> Result<Self> {
        let tty = dir.join("arm.tty");
        let spool = dir.join("spool");
        let report = dir.join("report.jsonl");
        let stderr = dir.join("arm.stderr");
        let mut arm = Command::new(spec.arm_program.as_ref().unwrap_or(&binaries().sim));
        arm.arg("arm")
            .arg("--port")
            .arg(&tty)
            .arg("--create-pty")
            .arg("--dataset")
            .arg(spec.dataset.as_deref().unwrap_or(dataset))
            .arg("--spool")
            .arg(&spool)
            .arg("--board")
            .arg(board)
            .arg("--time-scale")
            .arg(spec.time_scale.to_string())
            .arg("--peppers")
            .arg(spec.peppers.to_string())
            .arg("--skip")
            .arg(spec.skip.to_string())
            .arg("--fault-seed")
            .arg(spec.fault_seed.to_string())
            .arg("--delay-s")
            .arg(spec.delay_s.to_string())
            .arg("--classify-timeout-s")
            .arg("20")
            .arg("--report")
            .arg(&report)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr)?);
        for fault in &spec.faults {
            arm.arg("--fault").arg(fault);
        }
        arm.args(&spec.arm_args);
        let child = arm.spawn().context("starting pepper-sim arm")?;
        Ok(ArmProcess {
            child,
            tty,
            spool,
            report,
            stderr,
        })
    }
}

/// The arm's report: its pepper lines and its summary line.
pub fn arm_report(report: &Path) -> Result<(Vec<Value>, Value)> {
    let lines = json_lines(report)?;
    let summary = lines
        .iter()
        .find(|l| l["type"] == "summary")
        .cloned()
        .context("no summary line in the arm's report")?;
    let peppers = lines
        .into_iter()
        .filter(|l| l["type"] == "pepper")
        .collect();
    Ok((peppers, summary))
}

/// Runs the agent and the emulated arm as two processes until the arm has
/// presented every pepper.
pub fn run_bench(spec: &RunSpec) -> Result<RunResult> {
    // The fixture only for what the spec does not give.
    let dataset = match &spec.dataset {
        Some(d) => d.clone(),
        None => fixture().dataset.clone(),
    };
    let board = spec
        .board
        .clone()
        .unwrap_or_else(|| fixture().board.clone());
    let model = spec
        .model
        .clone()
        .unwrap_or_else(|| fixture().model.clone());
    let dir = tempfile::tempdir()?;
    let start = Instant::now();
    let arm = ArmProcess::start(spec, dir.path(), &dataset, &board)?;
    let (tty, report, arm_err) = (arm.tty.clone(), arm.report.clone(), arm.stderr.clone());
    let mut arm = arm.child;
    let agent = AgentProcess::start_command(
        dir.path(),
        &tty,
        spec.arrival_timeout_s,
        &board,
        &model,
        spec.agent_command.as_deref(),
        spec.agent_knows_time_scale
            .then(|| spec.agent_time_scale.unwrap_or(spec.time_scale)),
    )?;
    let status = wait_for(&mut arm, spec.timeout);
    let agent_stderr = agent.stop();
    let arm_stderr = read_all(&arm_err);
    let status = status.with_context(|| format!("arm:\n{arm_stderr}\nagent:\n{agent_stderr}"))?;
    if !status.success() {
        bail!("arm failed ({status}):\n{arm_stderr}\nagent:\n{agent_stderr}");
    }
    let (peppers, summary) = arm_report(&report)?;
    let log_path = dir.path().join("decisions.jsonl");
    let log = if log_path.exists() {
        json_lines(&log_path)?
    } else {
        Vec::new()
    };
    Ok(RunResult {
        peppers,
        summary,
        log,
        agent_stderr,
        arm_stderr,
        elapsed: start.elapsed(),
    })
}

/// The invariants of every run, faults or not: every pepper got a verdict,
/// no move was executed twice, and the decision log has one line per
/// Classify the agent executed, among them every verdict the arm accepted,
/// with the same values.
pub fn check_invariants(r: &RunResult, peppers: usize) -> Result<()> {
    let ctx = || format!("arm:\n{}\nagent:\n{}", r.arm_stderr, r.agent_stderr);
    if r.peppers.len() != peppers {
        bail!(
            "{} pepper lines, expected {peppers}\n{}",
            r.peppers.len(),
            ctx()
        );
    }
    for p in &r.peppers {
        if p["outcome"] != "verdict" {
            bail!("pepper without a verdict: {p}\n{}", ctx());
        }
    }
    for m in r.summary["moves"].as_array().context("moves")? {
        if m["executions"] != 1 {
            bail!("a move was executed {} times: {m}", m["executions"]);
        }
    }
    let mut seen = std::collections::HashSet::new();
    for l in &r.log {
        let key = (
            l["controller_nonce"].as_str().unwrap_or("").to_string(),
            l["classify_seq"].as_u64(),
        );
        if !seen.insert(key.clone()) {
            bail!("decision log has two lines for classify {key:?}");
        }
    }
    for p in &r.peppers {
        let v = &p["verdict"];
        // A cost is never negative on the wire, not even -0 (issue 24).
        let cost = v["cost_eur"].as_f64().context("verdict cost_eur")?;
        if cost.is_sign_negative() {
            bail!("verdict with cost_eur {cost}: {p}");
        }
        let matching: Vec<&Value> = r
            .log
            .iter()
            .filter(|l| {
                l["pepper_id"] == p["pepper_id"]
                    && l["classify_seq"] == v["seq"]
                    && l["outcome"] == "verdict"
            })
            .collect();
        let [line] = matching[..] else {
            bail!(
                "pepper {}: {} log lines for the accepted verdict (seq {})\n{}",
                p["pepper_id"],
                matching.len(),
                v["seq"],
                ctx()
            );
        };
        let logged = &line["verdict"];
        if logged["mature"] != v["mature"]
            || logged["viewpoints"] != v["viewpoints"]
            || line["degraded"] != v["degraded"]
            || (logged["certainty"].as_f64().unwrap_or(-1.0) as f32 as f64
                - v["certainty"].as_f64().unwrap_or(-2.0))
            .abs()
                > 1e-6
        {
            bail!(
                "pepper {}: log {line} differs from the verdict {v}",
                p["pepper_id"]
            );
        }
        // A pepper asked once has exactly one line.
        let lines = r
            .log
            .iter()
            .filter(|l| l["pepper_id"] == p["pepper_id"])
            .count();
        let attempts = p["attempts"].as_u64().unwrap_or(0) as usize;
        if lines == 0 || lines > attempts {
            bail!(
                "pepper {}: {lines} log lines for {attempts} attempts",
                p["pepper_id"]
            );
        }
    }
    Ok(())
}

/// Total faults of `kind` the arm injected (dice rolls that fired).
pub fn injected(r: &RunResult, kind: &str) -> u64 {
    r.summary["faults"][kind].as_u64().unwrap_or(0)
}

/// What one `pepper-agent record` run against the emulated arm left behind.
#[derive(Debug)]
pub struct RecordRun {
    /// The arm's pepper lines.
    pub peppers: Vec<Value>,
    /// The arm's summary line.
    pub summary: Value,
    /// The recorder's log lines (`OUT/record-log.jsonl`, all runs so far).
    pub log: Vec<Value>,
    /// The recorder exited by itself (every labelled shot recorded) with
    /// this status; `None`: it was still serving after the arm finished.
    pub recorder_exit: Option<std::process::ExitStatus>,
    /// The recorder's stderr.
    pub recorder_stderr: String,
    /// The arm's stderr.
    pub arm_stderr: String,
}

/// Runs `pepper-agent record --labels LABELS --out OUT [EXTRA...]` against
/// the emulated arm presenting `spec`'s peppers of `dataset`, with the
/// spec's board (default: the sim board).
pub fn run_record(
    spec: &RunSpec,
    dataset: &Path,
    labels: &Path,
    out: &Path,
    extra: &[&str],
) -> Result<RecordRun> {
    let dir = tempfile::tempdir()?;
    let board = spec.board.clone().unwrap_or_else(sim_board);
    let arm = ArmProcess::start(spec, dir.path(), &dataset.display().to_string(), &board)?;
    let recorder_err = dir.path().join("record.stderr");
    let mut recorder = Command::new(&binaries().agent)
        .arg("record")
        .arg("--board")
        .arg(&board)
        .arg("--out")
        .arg(out)
        .arg("--labels")
        .arg(labels)
        .arg("--port")
        .arg(&arm.tty)
        .arg("--spool")
        .arg(&arm.spool)
        .arg("--arrival-timeout-s")
        .arg(spec.arrival_timeout_s.to_string())
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&recorder_err)?)
        .spawn()
        .context("starting pepper-agent record")?;
    let mut arm_child = arm.child;
    let status = wait_for(&mut arm_child, spec.timeout);
    let arm_stderr = read_all(&arm.stderr);
    // A complete recording stops by itself a moment after its last reply
    // (unless told to keep serving).
    let grace = if extra.contains(&"--keep-serving") {
        Duration::ZERO
    } else {
        Duration::from_secs(10)
    };
    let recorder_exit = wait_for(&mut recorder, grace).ok();
    if recorder_exit.is_none() {
        terminate(&mut recorder);
    }
    let recorder_stderr = read_all(&recorder_err);
    let ctx = || format!("arm:\n{arm_stderr}\nrecorder:\n{recorder_stderr}");
    let status = status.with_context(ctx)?;
    if !status.success() {
        bail!("arm failed ({status}):\n{}", ctx());
    }
    let (peppers, summary) = arm_report(&arm.report)?;
    let log_path = out.join("record-log.jsonl");
    let log = if log_path.exists() {
        json_lines(&log_path)?
    } else {
        Vec::new()
    };
    Ok(RecordRun {
        peppers,
        summary,
        log,
        recorder_exit,
        recorder_stderr,
        arm_stderr,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn process_temp_dirs_of_gone_processes_are_removed_and_nothing_else() {
        if !Path::new("/proc/self").exists() {
            return;
        }
        let tmp = std::env::temp_dir();
        // No process has this number (Linux pids stay below 2^22).
        let gone = tmp.join("pepper-bench-4294967295-AbC123");
        // Not the shape this crate names its folders: kept.
        let odd = tmp.join("pepper-bench-4294967295-leftover");
        let mine = tmp.join(format!("pepper-bench-{}-mine", std::process::id()));
        let other = tmp.join("pepper-benchmark-4294967295");
        for d in [&gone, &odd, &mine, &other] {
            std::fs::create_dir_all(d.join("inner")).unwrap();
        }
        let fresh = process_temp_dir();
        let fresh_name = fresh
            .path()
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .to_owned();
        assert!(fresh_name.starts_with(&format!("pepper-bench-{}-", std::process::id())));
        assert!(!gone.exists(), "a gone process's folder stays");
        assert!(
            odd.exists() && mine.exists() && other.exists(),
            "a folder not to remove was removed"
        );
        std::fs::remove_dir_all(&odd).unwrap();
        std::fs::remove_dir_all(&mine).unwrap();
        std::fs::remove_dir_all(&other).unwrap();
    }

    /// Set in the environment of this test binary run again as a child.
    const CHILD: &str = "PEPPER_BENCH_TEMP_CHILD";

    /// Run as a child by the test below: makes a process folder with a file
    /// in it, prints its path, then exits (`exit`) or waits to be killed.
    #[test]
    fn child_makes_a_process_temp_dir() {
        let Ok(how) = std::env::var(CHILD) else {
            return;
        };
        let dir = process_temp_dir();
        std::fs::write(dir.path().join("copy"), vec![0u8; 1 << 20]).unwrap();
        // Not dropped, as a static fixture's folder.
        let dir = Box::leak(Box::new(dir));
        println!("DIR {}", dir.path().display());
        if how == "wait" {
            std::thread::sleep(Duration::from_secs(60));
        }
    }

    /// Issue 24: the folders of a test process are gone once it has ended,
    /// whether it exited or was killed.
    #[test]
    fn process_temp_dirs_are_removed_when_the_process_ends() {
        use std::io::BufRead;
        for how in ["exit", "wait"] {
            let mut child = Command::new(std::env::current_exe().unwrap())
                .args([
                    "--exact",
                    "tests::child_makes_a_process_temp_dir",
                    "--nocapture",
                    "--test-threads",
                    "1",
                ])
                .env(CHILD, how)
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
            let mut dir = None;
            let mut line = String::new();
            while out.read_line(&mut line).unwrap() > 0 {
                // (After the harness's `test ... ` on the same line.)
                if let Some((_, d)) = line.trim_end().split_once("DIR ") {
                    dir = Some(PathBuf::from(d));
                    break;
                }
                line.clear();
            }
            let dir = dir.expect("the child prints its folder");
            assert!(dir.join("copy").is_file(), "{}", dir.display());
            if how == "wait" {
                child.kill().unwrap();
            }
            child.wait().unwrap();
            let t0 = Instant::now();
            while dir.exists() && t0.elapsed() < Duration::from_secs(20) {
                std::thread::sleep(Duration::from_millis(20));
            }
            assert!(!dir.exists(), "{how}: {} stays", dir.display());
        }
    }
}
