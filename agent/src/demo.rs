//! `pepper-agent demo`: the simulated board end to end.
//!
//! 1. a model: `--model`, or one trained once with `pepper-train train
//!    --dataset sim:SEED` (cached next to the executable);
//! 2. the emulated arm, `pepper-sim arm --create-pty`, as a second process on
//!    a pty it publishes in a work directory, rendering the peppers of
//!    `sim:SEED+1` (peppers the model has not seen) and spooling frames;
//! 3. the agent's session ([`super::run::run`]) in this process on that pty;
//! 4. the arm's report (truth and verdicts) read back: every verdict, then
//!    the accuracy, the share of peppers with an extra view and the cost of
//!    eq. 7.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use tokio::sync::watch;

use super::run::{RunOptions, run};
use pepper_core::Variety;
use pepper_formats::board::BoardProfile;

/// The simulated board's profile, built in so the demo runs from anywhere.
pub const SIM_BOARD: &str = include_str!("../../boards/sim.toml");

/// What `pepper-agent demo` is told (also its command-line arguments).
#[derive(Debug, Clone, clap::Args)]
pub struct DemoOptions {
    /// Peppers to classify, at least 1.
    #[arg(long, default_value_t = 30, value_parser = pepper_formats::ranges::at_least_one)]
    pub peppers: usize,
    /// Seed: the model trains on sim:SEED, the arm shows sim:SEED+1.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Variety.
    #[arg(long, value_parser = pepper_formats::variety_choice::variety_parser(), default_value = "red")]
    pub variety: Variety,
    /// Decision log, appended [default: pepper-demo-decisions.jsonl].
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Use this model instead of training one.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Board profile (default: the built-in boards/sim.toml).
    #[arg(long)]
    pub board: Option<PathBuf>,
    /// Arm move times are multiplied by this, 0..=100.
    #[arg(long, default_value_t = 0.02, value_parser = pepper_formats::ranges::time_scale)]
    pub time_scale: f64,
    /// Trees of the trained model.
    #[arg(long, default_value_t = 300)]
    pub trees: usize,
    /// Peppers shown by the arm (default sim:SEED+1).
    #[arg(long)]
    pub dataset: Option<String>,
    /// Faults for the emulated arm, KIND[=RATE] (see `pepper-sim arm --help`).
    #[arg(long = "fault")]
    pub faults: Vec<String>,
    /// Keep the work files (pty, spool, report) here [default: a fresh
    /// folder under the temp dir, removed after].
    #[arg(long)]
    pub work: Option<PathBuf>,
    /// `--force`: the decision log may replace a file of another kind.
    #[command(flatten)]
    pub force: pepper_formats::safe_write::ForceArg,
}

impl DemoOptions {
    /// The decision log the demo appends to.
    fn log_path(&self) -> PathBuf {
        self.log
            .clone()
            .unwrap_or_else(|| PathBuf::from("pepper-demo-decisions.jsonl"))
    }
}

/// One line of the arm's report about a pepper.
#[derive(Debug, Clone, Deserialize)]
pub struct ReportedPepper {
    /// The pepper.
    pub pepper_id: u32,
    /// The truth.
    pub mature: bool,
    /// Maturity class.
    pub class: u8,
    /// `verdict`, `error` or `lost`.
    pub outcome: String,
    /// The verdict received.
    pub verdict: Option<ReportedVerdict>,
    /// The agent's error.
    pub error: Option<String>,
}

/// A verdict as the arm received it.
#[derive(Debug, Clone, Deserialize)]
pub struct ReportedVerdict {
    /// Mature.
    pub mature: bool,
    /// Certainty.
    pub certainty: f32,
    /// Viewpoints used.
    pub viewpoints: Vec<u8>,
    /// Degraded.
    pub degraded: bool,
}

/// The demo's result.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSummary {
    /// Peppers reported by the arm.
    pub peppers: usize,
    /// Peppers with a verdict.
    pub verdicts: usize,
    /// Correct verdicts.
    pub correct: usize,
    /// Verdicts (peppers) that used at least one extra view.
    pub extra_view_peppers: usize,
    /// Extra views taken, over all peppers.
    pub extra_views: usize,
    /// Degraded verdicts.
    pub degraded: usize,
    /// Eq. 7: misclassification part, EUR.
    pub misclassification_eur: f64,
    /// Eq. 7: sensing part, EUR.
    pub sensing_eur: f64,
    /// True positives, false positives, false negatives, true negatives.
    pub confusion: [usize; 4],
}

/// Finds a program of the workspace next to the running executable.
pub fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let dir = exe.parent().context("the executable has no directory")?;
    // Test binaries live in target/<profile>/deps; the programs one level up.
    for d in [dir, dir.parent().unwrap_or(dir)] {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "cannot find `{name}` next to {}: build the whole workspace first (`cargo build --release --workspace`)",
        exe.display()
    )
}

fn read_report(path: &Path) -> Vec<ReportedPepper> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v.get("type").and_then(|t| t.as_str()) == Some("pepper"))
        .filter_map(|v| serde_json::from_value(v).ok())
        .collect()
}

fn print_pepper(p: &ReportedPepper) {
    let truth = if p.mature { "mature" } else { "immature" };
    match &p.verdict {
        Some(v) => {
            let said = if v.mature { "mature" } else { "immature" };
            let ok = if v.mature == p.mature { "ok" } else { "WRONG" };
            let views: Vec<String> = v.viewpoints.iter().map(|x| x.to_string()).collect();
            println!(
                "pepper {:>4}  class {}  truth {:<8}  verdict {:<8} {:<5}  certainty {:.3}  views {:<4} {}",
                p.pepper_id,
                p.class,
                truth,
                said,
                ok,
                v.certainty,
                views.join("+"),
                if v.degraded { "DEGRADED" } else { "" }
            );
        }
        None => println!(
            "pepper {:>4}  class {}  truth {:<8}  no verdict: {} {}",
            p.pepper_id,
            p.class,
            truth,
            p.outcome,
            p.error.as_deref().unwrap_or("")
        ),
    }
}

/// Counts and eq. 7 over the arm's report.
pub fn summarise(
    peppers: &[ReportedPepper],
    board: &BoardProfile,
    variety: Variety,
) -> DemoSummary {
    let costs = board.costs.for_variety(variety);
    let mut s = DemoSummary {
        peppers: peppers.len(),
        verdicts: 0,
        correct: 0,
        extra_view_peppers: 0,
        extra_views: 0,
        degraded: 0,
        misclassification_eur: 0.0,
        sensing_eur: 0.0,
        confusion: [0; 4],
    };
    for p in peppers {
        let Some(v) = &p.verdict else { continue };
        s.verdicts += 1;
        let i = match (v.mature, p.mature) {
            (true, true) => 0,
            (true, false) => 1,
            (false, true) => 2,
            (false, false) => 3,
        };
        s.confusion[i] += 1;
        if v.mature == p.mature {
            s.correct += 1;
        } else {
            s.misclassification_eur += costs.c_pepper;
        }
        if v.degraded {
            s.degraded += 1;
        }
        if v.viewpoints.len() > 1 {
            s.extra_view_peppers += 1;
        }
        for &j in v.viewpoints.iter().skip(1) {
            s.extra_views += 1;
            let t = board.viewpoint(j).map_or(0.0, |x| x.move_time_s);
            s.sensing_eur += t * costs.c_robot;
        }
    }
    s
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// How many peppers took an extra view, and how many views were taken.
fn extra_view_line(s: &DemoSummary) -> String {
    format!(
        "extra views for {} of {} peppers ({:.0} %), {} extra views in all ({:.2} a pepper), degraded {}",
        s.extra_view_peppers,
        s.verdicts,
        100.0 * ratio(s.extra_view_peppers, s.verdicts),
        s.extra_views,
        ratio(s.extra_views, s.verdicts),
        s.degraded
    )
}

fn print_summary(s: &DemoSummary) {
    let [tp, fp, fnn, tn] = s.confusion;
    println!();
    println!(
        "{} peppers, {} verdicts: accuracy {:.3} ({}/{}), sensitivity {:.3}, specificity {:.3}",
        s.peppers,
        s.verdicts,
        ratio(s.correct, s.verdicts),
        s.correct,
        s.verdicts,
        ratio(tp, tp + fnn),
        ratio(tn, tn + fp)
    );
    println!("{}", extra_view_line(s));
    println!(
        "cost (eq. 7): EUR {:.3} = misclassification EUR {:.3} + sensing EUR {:.4}",
        s.misclassification_eur + s.sensing_eur,
        s.misclassification_eur,
        s.sensing_eur
    );
}

async fn train(model: &Path, board: &Path, opts: &DemoOptions) -> Result<()> {
    let trainer = sibling("pepper-train")?;
    eprintln!(
        "demo: training a {}-tree {} model on sim:{} (once; cached at {})",
        opts.trees,
        opts.variety,
        opts.seed,
        model.display()
    );
    if let Some(dir) = model.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let tmp = model.with_extension("pcm.tmp");
    let status = tokio::process::Command::new(&trainer)
        .arg("train")
        .arg("--dataset")
        .arg(format!("sim:{}", opts.seed))
        .arg("--variety")
        .arg(opts.variety.name())
        .arg("--trees")
        .arg(opts.trees.to_string())
        .arg("--board")
        .arg(board)
        .arg("--out")
        .arg(&tmp)
        .stdout(Stdio::null())
        .status()
        .await
        .with_context(|| format!("running {}", trainer.display()))?;
    if !status.success() {
        bail!("{} train failed ({status})", trainer.display());
    }
    std::fs::rename(&tmp, model).with_context(|| format!("writing {}", model.display()))?;
    Ok(())
}

/// The peppers the arm shows: `--dataset`, else sim:SEED+1.
fn arm_dataset(opts: &DemoOptions) -> Result<String> {
    match &opts.dataset {
        Some(d) => Ok(d.clone()),
        None => match opts.seed.checked_add(1) {
            Some(s) => Ok(format!("sim:{s}")),
            None => bail!(
                "--seed {}: the arm shows sim:SEED+1, so the seed must be below {}",
                opts.seed,
                u64::MAX
            ),
        },
    }
}

/// The marker of a demo's work folder.
pub const WORK_MARKER: &str = ".pepper-demo";

/// Runs the demo; returns its summary.
pub async fn demo(opts: DemoOptions, shutdown: watch::Receiver<bool>) -> Result<DemoSummary> {
    arm_dataset(&opts)?;
    // The log is appended to: it must be a decision log already (or nothing).
    opts.force
        .on(pepper_formats::safe_write::Guard::new()
            .input_opt(opts.model.as_deref())
            .input_opt(opts.board.as_deref()))
        .check_as(
            &opts.log_path(),
            pepper_formats::safe_write::FileKind::DecisionLog,
        )?;
    let fresh_work = opts.work.is_none();
    let work = opts.work.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("pepper-demo-{}", std::process::id()))
    });
    // A work folder given by the user must be new, empty or an earlier
    // demo's: the demo replaces its board copy, report, pty link and spool.
    pepper_formats::owned_dir::OwnedDir::claim(
        &work,
        "pepper-agent demo",
        WORK_MARKER,
        "demo work folder",
    )?;
    let result = demo_in(&opts, &work, shutdown).await;
    if fresh_work {
        let _ = std::fs::remove_dir_all(&work);
    }
    result
}

async fn demo_in(
    opts: &DemoOptions,
    work: &Path,
    shutdown: watch::Receiver<bool>,
) -> Result<DemoSummary> {
    let board_path = match &opts.board {
        Some(b) => b.clone(),
        None => {
            let p = work.join("sim.toml");
            std::fs::write(&p, SIM_BOARD).with_context(|| format!("writing {}", p.display()))?;
            p
        }
    };
    let board = BoardProfile::load(&board_path)?;
    let model = match &opts.model {
        Some(m) => m.clone(),
        None => {
            let exe = std::env::current_exe()?;
            let cache = exe
                .parent()
                .unwrap_or(Path::new("."))
                .join("pepper-demo-cache")
                .join(format!(
                    "{}-seed{}-trees{}.pcm",
                    opts.variety, opts.seed, opts.trees
                ));
            if !cache.is_file() {
                train(&cache, &board_path, opts).await?;
            }
            cache
        }
    };
    let arm_bin = sibling("pepper-sim")?;
    let tty = work.join("arm.tty");
    let spool = work.join("spool");
    let report = work.join("arm-report.jsonl");
    let log = opts.log_path();
    let dataset = arm_dataset(opts)?;
    let _ = std::fs::remove_file(&report);
    let mut arm = tokio::process::Command::new(&arm_bin);
    arm.arg("arm")
        .arg("--port")
        .arg(&tty)
        .arg("--create-pty")
        .arg("--dataset")
        .arg(&dataset)
        .arg("--spool")
        .arg(&spool)
        .arg("--board")
        .arg(&board_path)
        .arg("--time-scale")
        .arg(opts.time_scale.to_string())
        .arg("--variety")
        .arg(opts.variety.name())
        .arg("--peppers")
        .arg(opts.peppers.to_string())
        .arg("--report")
        .arg(&report)
        .kill_on_drop(true);
    for f in &opts.faults {
        arm.arg("--fault").arg(f);
    }
    if std::env::var_os("RUST_LOG").is_none() {
        arm.env("RUST_LOG", "warn");
    }
    let mut child = arm
        .spawn()
        .with_context(|| format!("starting {}", arm_bin.display()))?;
    eprintln!(
        "demo: {} {} peppers of {dataset} on the emulated arm (move times x {}), log {}",
        opts.peppers,
        opts.variety,
        opts.time_scale,
        log.display()
    );
    // Start the agent once the arm has published its pty.
    let published = std::time::Instant::now();
    while !tty.exists() {
        if let Some(s) = child.try_wait().context("waiting for the arm")? {
            bail!("the emulated arm exited at start ({s}); see its messages above");
        }
        if published.elapsed() > Duration::from_secs(30) {
            bail!(
                "the emulated arm did not publish {} within 30 s",
                tty.display()
            );
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (stop_agent, agent_shutdown) = watch::channel(false);
    let run_log = log.clone();
    let run_opts = RunOptions {
        board: board_path.clone(),
        model,
        log,
        port: Some(tty.display().to_string()),
        spool: Some(spool),
        arrival_timeout: Some(Duration::from_secs_f64(
            (2.0 * 11.29 * opts.time_scale).max(0.5) + 2.0,
        )),
        // The emulated arm's clock (0: instant moves, not timed).
        arm_time_scale: opts.time_scale,
        #[cfg(feature = "rerun")]
        rerun: None,
    };
    let agent = tokio::spawn(run(run_opts, agent_shutdown));
    let mut shutdown = shutdown;
    let mut printed = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(200));
    let status = loop {
        tokio::select! {
            s = child.wait() => break Some(s.context("waiting for the arm")?),
            _ = tick.tick() => {
                let peppers = read_report(&report);
                for p in &peppers[printed.min(peppers.len())..] {
                    print_pepper(p);
                }
                printed = printed.max(peppers.len());
                if agent.is_finished() {
                    break None;
                }
            }
            _ = shutdown.changed() => break None,
        }
    };
    let _ = stop_agent.send(true);
    let _ = child.start_kill();
    let agent_result = agent.await.context("agent task")?;
    let stats = agent_result?;
    match status {
        Some(s) if s.success() => {}
        Some(s) => bail!("the emulated arm failed ({s}); see its messages above"),
        None => bail!("the demo was interrupted"),
    }
    let peppers = read_report(&report);
    for p in &peppers[printed.min(peppers.len())..] {
        print_pepper(p);
    }
    let summary = summarise(&peppers, &board, opts.variety);
    print_summary(&summary);
    println!("decision log (appended): {}", run_log.display());
    tracing::debug!(?stats, "agent session");
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pepper(id: u32, truth: bool, said: bool, views: Vec<u8>) -> ReportedPepper {
        ReportedPepper {
            pepper_id: id,
            mature: truth,
            class: if truth { 3 } else { 2 },
            outcome: "verdict".into(),
            verdict: Some(ReportedVerdict {
                mature: said,
                certainty: 0.8,
                viewpoints: views,
                degraded: false,
            }),
            error: None,
        }
    }

    #[test]
    fn eq_7_by_hand() {
        let board = BoardProfile::from_toml(SIM_BOARD, Path::new("sim.toml")).unwrap();
        let peppers = vec![
            pepper(1, true, true, vec![0]),
            pepper(2, true, false, vec![0, 1]),
            pepper(3, false, false, vec![0, 3]),
            pepper(4, false, true, vec![0]),
        ];
        let s = summarise(&peppers, &board, Variety::Red);
        assert_eq!(s.confusion, [1, 1, 1, 1]);
        assert_eq!((s.correct, s.extra_view_peppers, s.extra_views), (2, 2, 2));
        // Two misclassified red peppers at EUR 0.196; views 1 (6.5 s) and 3
        // (8.5 s) at EUR 4.76e-4 per second: 15 * 4.76e-4 = 0.00714.
        assert!((s.misclassification_eur - 0.392).abs() < 1e-12);
        assert!((s.sensing_eur - 0.00714).abs() < 1e-12);
    }

    /// Issue 24: peppers with extra views and views are counted apart (the
    /// summary once said "extra view for 37 of 30 (123 %)").
    #[test]
    fn peppers_with_extra_views_and_views_are_counted_apart() {
        let board = BoardProfile::from_toml(SIM_BOARD, Path::new("sim.toml")).unwrap();
        let peppers = vec![
            pepper(1, true, true, vec![0, 2, 5]),
            pepper(2, true, true, vec![0, 1, 3, 4]),
            pepper(3, false, false, vec![0]),
            pepper(4, false, false, vec![0, 1]),
        ];
        let s = summarise(&peppers, &board, Variety::Red);
        assert_eq!((s.verdicts, s.extra_view_peppers, s.extra_views), (4, 3, 6));
        assert_eq!(
            extra_view_line(&s),
            "extra views for 3 of 4 peppers (75 %), 6 extra views in all (1.50 a pepper), degraded 0"
        );
    }
}
