//! The `pepper-agent` command-line program.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use pepper_agent::demo::{DemoOptions, demo};
use pepper_agent::record::{RecordOptions, record};
use pepper_agent::run::{RunOptions, run as run_agent};
use pepper_core::features::{self, FEATURE_NAMES};
use pepper_core::outlier::OutlierParams;
use pepper_core::cloud::{AGENT_VOXELS, PepperCloud, VOXEL_SIZE_M};
use pepper_core::viewpoint;
use pepper_formats::ply;
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "pepper-agent",
    version,
    about = "Perception agent of a sweet-pepper harvesting robot"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args)]
struct FilterArgs {
    /// Voxel size, metres.
    #[arg(long, default_value_t = VOXEL_SIZE_M)]
    voxel: f32,
    /// Neighbours of the statistical outlier filter (the point itself included).
    #[arg(long = "sor-k", default_value_t = 50)]
    sor_k: usize,
    /// Standard deviations above the mean distance that the filter keeps.
    #[arg(long = "sor-std", default_value_t = 1.0)]
    sor_std: f64,
}

/// Where `run` and `record` meet the arm and the camera.
#[derive(clap::Args)]
struct StationArgs {
    /// Serial port, instead of the profile's `link.path`.
    #[arg(long)]
    port: Option<String>,
    /// Spool directory of a `sim` camera, instead of the profile's `camera.spool`.
    #[arg(long)]
    spool: Option<PathBuf>,
    /// Seconds to wait for Arrived after a move, 0.001..=3600 (default:
    /// twice the viewpoint's move time plus 5 s).
    #[arg(long, value_parser = pepper_formats::ranges::arrival_timeout_s)]
    arrival_timeout_s: Option<f64>,
}

impl StationArgs {
    /// `--arrival-timeout-s` as a duration.
    fn arrival_timeout(&self) -> Result<Option<Duration>> {
        self.arrival_timeout_s
            .map(|s| {
                Duration::try_from_secs_f64(s)
                    .with_context(|| format!("--arrival-timeout-s {s}: not a duration"))
            })
            .transpose()
    }
}

/// The visual log of `run`, `offline` and `record` (feature `rerun`).
#[cfg(feature = "rerun")]
#[derive(clap::Args)]
struct RerunArgs {
    /// Write a visual log (every frame and depth image used, the
    /// segmentation masks, the clouds, the camera poses, the boxes and the
    /// decisions, per pepper) to this Rerun recording (.rrd; written beside
    /// it as .NAME.tmp-PID and renamed when the command ends, replacing an
    /// existing file; open it with `rerun FILE.rrd`).
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    /// Stream the visual log to a running Rerun viewer instead: HOST:PORT of
    /// its gRPC server (the viewer's default is 127.0.0.1:9876), or a
    /// `rerun+http://HOST:PORT/proxy` URL.
    #[arg(long, value_name = "ADDR", conflicts_with = "rerun")]
    rerun_connect: Option<String>,
}

#[cfg(feature = "rerun")]
impl RerunArgs {
    /// The target, with `--rerun FILE` checked against the command's inputs.
    fn target(
        self,
        inputs: &pepper_formats::safe_write::Guard,
    ) -> Result<Option<pepper_agent::rerun_log::RerunTarget>> {
        if let Some(f) = &self.rerun {
            inputs.check(f).context("--rerun")?;
        }
        Ok(pepper_agent::rerun_log::RerunTarget::from_flags(
            self.rerun,
            self.rerun_connect,
        ))
    }
}

#[derive(Subcommand)]
enum Command {
    /// Voxel-grid a PLY cloud and remove outliers; write the filtered cloud.
    Cloud {
        /// Input PLY (x y z in metres, red green blue as uchar).
        #[arg(long = "in")]
        input: PathBuf,
        /// Output PLY.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        filter: FilterArgs,
        /// Write ASCII instead of binary little-endian.
        #[arg(long)]
        ascii: bool,
    },
    /// Print the 12 colour features, the five box entropies and the chosen
    /// next viewpoint of a PLY cloud as JSON. The cloud is taken to be in the
    /// initial camera's frame (x right, y down, z forward).
    Features {
        /// Input PLY.
        #[arg(long = "in")]
        input: PathBuf,
        #[command(flatten)]
        filter: FilterArgs,
        /// The cloud is already filtered: skip voxel grid and outlier removal.
        #[arg(long)]
        no_filter: bool,
    },
    /// Serve the arm controller: classify each pepper it presents, take an
    /// extra viewpoint when eq. 1 says it pays, answer a verdict, and append
    /// one JSON line per pepper to the decision log.
    Run {
        /// Board profile (camera, viewpoints, costs, link).
        #[arg(long)]
        board: PathBuf,
        /// Model file (.pcm, from `pepper-train train`).
        #[arg(long)]
        model: PathBuf,
        /// Decision log, JSON lines (appended, never truncated).
        #[arg(long, default_value = "pepper-decisions.jsonl")]
        log: PathBuf,
        #[command(flatten)]
        station: StationArgs,
        #[cfg(feature = "rerun")]
        #[command(flatten)]
        visual: RerunArgs,
    },
    /// Record a labelled dataset from the board's camera and arm: for each
    /// pepper the controller presents, take viewpoint 0, move through
    /// viewpoints 1..=5, and save the six views in the dataset format.
    /// Stops when every shot of the labels file is recorded.
    Record {
        /// Board profile (camera, link, viewpoints and move times).
        #[arg(long)]
        board: PathBuf,
        /// Output dataset folder (created; an existing one is continued).
        #[arg(long)]
        out: PathBuf,
        /// The shots to record with their ground truth, in the labels.csv
        /// format (the controller's pepper ids pick the rows).
        #[arg(long)]
        labels: PathBuf,
        /// Record log, JSON lines [default: OUT/record-log.jsonl].
        #[arg(long)]
        log: Option<PathBuf>,
        #[command(flatten)]
        station: StationArgs,
        /// Keep serving (refusing further peppers) after every labelled shot is recorded.
        #[arg(long)]
        keep_serving: bool,
        #[cfg(feature = "rerun")]
        #[command(flatten)]
        visual: RerunArgs,
    },
    /// Classify the peppers of a dataset folder as `run` would (viewpoint 0,
    /// eq. 1, the chosen view if it pays), without arm or link; print one
    /// JSON line per pepper.
    Offline {
        /// Board profile (segmentation thresholds, costs, move times).
        #[arg(long)]
        board: PathBuf,
        /// Model file.
        #[arg(long)]
        model: PathBuf,
        /// Dataset folder.
        #[arg(long)]
        dataset: PathBuf,
        /// Only the first N main-dataset shots of the model's variety (N >= 1).
        #[arg(long, value_parser = pepper_formats::ranges::at_least_one)]
        peppers: Option<usize>,
        #[cfg(feature = "rerun")]
        #[command(flatten)]
        visual: RerunArgs,
    },
    /// The installer's first command: load and validate board and model,
    /// open the camera and the link without moving the arm, run one frame
    /// (captured, or synthetic with --synthetic) through the whole pipeline;
    /// one PASS/FAIL line per check, exit status 1 on any failure.
    Check {
        /// Board profile.
        #[arg(long)]
        board: PathBuf,
        /// Model file.
        #[arg(long)]
        model: PathBuf,
        /// Render a synthetic frame (a pepper at viewpoint 0's distance)
        /// instead of capturing one.
        #[arg(long)]
        synthetic: bool,
        /// Seconds to listen for the controller's heartbeat, 0.1..=60.
        #[arg(long, default_value_t = 2.0)]
        link_wait_s: f64,
        #[command(flatten)]
        station: StationArgs,
    },
    /// The simulated board end to end: train a model if none is given, start
    /// the emulated arm (`pepper-sim arm`) on a pty, classify N peppers, print
    /// every verdict and the summary.
    Demo(DemoOptions),
    /// Time each stage of the agent (segmentation, back-projection and voxel
    /// grid, outlier removal, features, PCA + forest, entropies, decision, and
    /// a merged six-view cloud) on the viewpoint-0 frames of a dataset, one
    /// thread, decoding excluded; print median and p95 per stage.
    Bench {
        /// Board profile (segmentation thresholds, costs, move times).
        #[arg(long)]
        board: PathBuf,
        /// Model file.
        #[arg(long)]
        model: PathBuf,
        /// Dataset folder, or sim:SEED (rendered by the sibling `pepper-sim`
        /// into a temporary folder, removed after).
        #[arg(long)]
        dataset: String,
        /// Frames to time: the first N main-dataset shots of the model's
        /// variety, 1..=1000.
        #[arg(long, default_value_t = 60)]
        views: usize,
        /// Timed passes over the frames after one warm-up pass, 1..=100.
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u16).range(1..=100))]
        rounds: u16,
        /// Also write the report as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// A flag that turns true on SIGINT or SIGTERM.
fn shutdown_signal() -> tokio::sync::watch::Receiver<bool> {
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = match signal(SignalKind::terminate()) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("no SIGTERM handler: {e}");
                let _ = tokio::signal::ctrl_c().await;
                let _ = tx.send(true);
                return;
            }
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        tracing::info!("shutting down");
        let _ = tx.send(true);
        // Keep the sender alive so receivers see `true`, not a closed channel.
        std::future::pending::<()>().await;
    });
    rx
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .thread_stack_size(STACK_BYTES)
        .max_blocking_threads(4)
        .build()
        .context("starting the async runtime")
}

fn init_tracing(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(pepper_formats::error_report::use_colour())
        .with_writer(std::io::stderr)
        .try_init();
}

fn pipeline(input: &Path, f: &FilterArgs) -> Result<Box<PepperCloud<AGENT_VOXELS>>> {
    let points = ply::read(input)?;
    let params = OutlierParams {
        k: f.sor_k,
        std_ratio: f.sor_std,
    };
    let mut p = Box::new(
        PepperCloud::<AGENT_VOXELS>::new(f.voxel, params).context("bad filter settings")?,
    );
    for q in points {
        p.add_point(q)
            .with_context(|| format!("{}", input.display()))?;
    }
    p.filter().with_context(|| format!("{}", input.display()))?;
    Ok(p)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Cloud {
            input,
            out,
            filter,
            ascii,
        } => {
            pepper_formats::safe_write::Guard::new()
                .input(&input)
                .check(&out)?;
            let p = pipeline(&input, &filter)?;
            ply::write(&out, p.filtered(), ascii)?;
            eprintln!(
                "{}: {} voxels, {} kept after outlier removal -> {}",
                input.display(),
                p.voxels().len(),
                p.filtered().len(),
                out.display()
            );
        }
        Command::Features {
            input,
            filter,
            no_filter,
        } => {
            let (points, pipe);
            let cloud = if no_filter {
                points = ply::read(&input)?;
                &points[..]
            } else {
                pipe = pipeline(&input, &filter)?;
                pipe.filtered()
            };
            let f = features::compute(cloud).with_context(|| format!("{}", input.display()))?;
            let e = viewpoint::box_entropies(cloud, &nalgebra::Isometry3::identity());
            let mut obj = serde_json::Map::new();
            for (name, v) in FEATURE_NAMES.iter().zip(f) {
                obj.insert(name.to_string(), serde_json::json!(v));
            }
            obj.insert("points".into(), serde_json::json!(cloud.len()));
            obj.insert("box_entropies".into(), serde_json::json!(e));
            obj.insert(
                "next_viewpoint".into(),
                serde_json::json!(viewpoint::next_best(&e)),
            );
            println!(
                "{}",
                serde_json::to_string_pretty(&serde_json::Value::Object(obj))?
            );
        }
        Command::Run {
            board,
            model,
            log,
            station,
            #[cfg(feature = "rerun")]
            visual,
        } => {
            init_tracing("info");
            #[cfg(feature = "rerun")]
            let rerun = visual.target(
                &pepper_formats::safe_write::Guard::new()
                    .input(&board)
                    .input(&model)
                    .input(&log),
            )?;
            let opts = RunOptions {
                #[cfg(feature = "rerun")]
                rerun,
                board,
                model,
                log,
                arrival_timeout: station.arrival_timeout()?,
                port: station.port,
                spool: station.spool,
            };
            let stats = runtime()?.block_on(async { run_agent(opts, shutdown_signal()).await })?;
            eprintln!(
                "pepper-agent: {} verdicts ({} degraded), {} errors, {} abandoned, {} moves, {} reconnects",
                stats.verdicts,
                stats.degraded,
                stats.errors,
                stats.abandoned,
                stats.moves,
                stats.reconnects
            );
        }
        Command::Record {
            board,
            out,
            labels,
            log,
            station,
            keep_serving,
            #[cfg(feature = "rerun")]
            visual,
        } => {
            init_tracing("info");
            #[cfg(feature = "rerun")]
            let rerun = visual.target(
                &pepper_formats::safe_write::Guard::new()
                    .input(&board)
                    .input(&labels)
                    .input(&out)
                    .input_opt(log.as_ref()),
            )?;
            let opts = RecordOptions {
                #[cfg(feature = "rerun")]
                rerun,
                board,
                out: out.clone(),
                labels,
                log,
                arrival_timeout: station.arrival_timeout()?,
                port: station.port,
                spool: station.spool,
                keep_serving,
            };
            let r = runtime()?.block_on(async { record(opts, shutdown_signal()).await })?;
            let s = r.stats;
            eprintln!(
                "pepper-agent record: {} shots recorded ({} in {}, {} labelled shots missing), {} errors, {} abandoned, {} moves, {} reconnects",
                s.recorded,
                r.in_dataset,
                out.display(),
                r.remaining,
                s.errors,
                s.abandoned,
                s.moves,
                s.reconnects
            );
        }
        Command::Offline {
            board,
            model,
            dataset,
            peppers,
            #[cfg(feature = "rerun")]
            visual,
        } => {
            #[cfg(feature = "rerun")]
            let visual = {
                init_tracing("warn");
                visual.target(
                    &pepper_formats::safe_write::Guard::new()
                        .input(&board)
                        .input(&model)
                        .input(&dataset),
                )?
            };
            let classifier = offline_classifier(&board, &model)?;
            #[cfg(feature = "rerun")]
            let classifier = with_visual_log(classifier, visual.as_ref())?;
            offline(classifier, &model, &dataset, peppers)?
        }
        Command::Bench {
            board,
            model,
            dataset,
            views,
            rounds,
            json,
        } => {
            use pepper_agent::bench::{BenchOptions, bench, write_json};
            let opts = BenchOptions {
                board,
                model,
                dataset: pepper_formats::dataset::DatasetSpec::parse(&dataset)?,
                views,
                rounds: usize::from(rounds),
            };
            let report = bench(&opts)?;
            print!("{}", report.markdown());
            if let Some(path) = json {
                write_json(&report, &path)?;
            }
        }
        Command::Check {
            board,
            model,
            synthetic,
            link_wait_s,
            station,
        } => {
            init_tracing("warn");
            let (lo, hi) = pepper_agent::check::LINK_WAIT_RANGE_S;
            if !(lo..=hi).contains(&link_wait_s) {
                anyhow::bail!("--link-wait-s {link_wait_s}: must be {lo}..={hi} s");
            }
            let opts = pepper_agent::check::CheckOptions {
                board,
                model,
                port: station.port,
                spool: station.spool,
                synthetic,
                link_wait: Duration::from_secs_f64(link_wait_s),
            };
            let report = runtime()?.block_on(async {
                pepper_agent::check::check(&opts, &mut std::io::stdout()).await
            });
            if report.failed() > 0 {
                anyhow::bail!("check: {} of the checks failed", report.failed());
            }
        }
        Command::Demo(opts) => {
            init_tracing("warn");
            runtime()?.block_on(async { demo(opts, shutdown_signal()).await })?;
        }
    }
    Ok(())
}

/// The classifier `offline` runs: board and model loaded.
fn offline_classifier(
    board: &Path,
    model: &Path,
) -> Result<pepper_agent::classifier::PepperClassifier> {
    use pepper_agent::classifier::{ClassifierConfig, PepperClassifier};
    use pepper_agent::setup::Setup;
    let setup = Setup::load(board, model)?;
    let c = &setup.board.camera;
    let config = ClassifierConfig::from_setup(&setup);
    Ok(PepperClassifier::new(
        std::sync::Arc::new(setup.model.clone()),
        config,
        c.width,
        c.height,
    )?)
}

/// `classifier` with the visual log `target` names, if any.
#[cfg(feature = "rerun")]
fn with_visual_log(
    mut classifier: pepper_agent::classifier::PepperClassifier,
    target: Option<&pepper_agent::rerun_log::RerunTarget>,
) -> Result<pepper_agent::classifier::PepperClassifier> {
    if let Some(t) = target {
        let visual = pepper_agent::rerun_log::RerunLog::open(t, "pepper-agent")?;
        classifier.set_visual_log(Box::new(visual));
    }
    Ok(classifier)
}

fn offline(
    mut classifier: pepper_agent::classifier::PepperClassifier,
    model: &Path,
    dataset: &Path,
    peppers: Option<usize>,
) -> Result<()> {
    use pepper_agent::classifier::classify_offline;
    use pepper_agent::log::LoggedStep;
    use pepper_formats::dataset::{DatasetSource, FolderDataset};
    let source = FolderDataset::open(dataset)?;
    let variety = classifier.model().parts().variety;
    let config = *classifier.config();
    let shots = source
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none() && l.variety == variety)
        .take(peppers.unwrap_or(usize::MAX));
    let mut printed = 0;
    for shot in shots {
        printed += 1;
        let v = classify_offline(&mut classifier, &source, shot)?;
        let line = serde_json::json!({
            "pepper_id": v.pepper_id,
            "truth_mature": shot.mature,
            "mature": v.mature,
            "certainty": v.certainty,
            "viewpoints": v.viewpoints,
            "rule": v.first.rule,
            "chosen_box": v.first.viewpoint,
            "entropies": v.first.entropies,
            "policy": config.rule.name(),
            "steps": v
                .learned_steps()
                .iter()
                .map(LoggedStep::from)
                .collect::<Vec<_>>(),
        });
        println!("{line}");
    }
    if printed == 0 {
        anyhow::bail!(
            "{}: no main-set shot of {} (the variety of {}) to classify",
            dataset.display(),
            variety,
            model.display()
        );
    }
    Ok(())
}

/// Stack of the thread that runs the command. The fixed-capacity pipelines
/// are megabytes large and debug builds construct them on the stack before
/// boxing them (as rustc does for its own deep recursion, we run on a thread
/// with a stack that fits).
const STACK_BYTES: usize = 64 << 20;

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let worker = std::thread::Builder::new()
        .name("pepper-agent".into())
        .stack_size(STACK_BYTES)
        .spawn(move || run(cli));
    let result = match worker {
        Ok(handle) => handle
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the command panicked"))),
        Err(e) => Err(anyhow::anyhow!("cannot start the worker thread: {e}")),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "pepper-agent: {}",
                pepper_formats::error_report::one_line(e.chain())
            );
            std::process::ExitCode::FAILURE
        }
    }
}
