//! `pepper-train evaluate`: leave-one-out evaluation of every method (Tables 3
//! and 4), or with `--train A --test B` the transfer from one dataset to
//! another (`crate::transfer`).

use crate::options::{CacheOpts, ForceArg, Needed, Source, TrainOpts, load, loo, write_json};
use crate::transfer;
#[cfg(feature = "rerun")]
use anyhow::Context;
use anyhow::Result;
use model_export::report;
use pepper_formats::VarietyChoice;
use pepper_formats::safe_write::FileKind;
use std::path::PathBuf;
use std::time::Instant;

/// The arguments of `pepper-train evaluate`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub source: Source,
    #[command(flatten)]
    pub cache: CacheOpts,
    #[arg(long, value_enum, default_value = "both")]
    pub variety: VarietyChoice,
    /// Write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub opts: TrainOpts,
    /// Write each test pepper's six views (colour, depth, mask, pose,
    /// cloud) with what each method decided to this Rerun recording
    /// (.rrd, written beside it as .NAME.tmp-PID and renamed at the end,
    /// replacing an existing file; needs --dataset).
    #[cfg(feature = "rerun")]
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
    /// Transfer mode: train one model on every main-set pepper of dataset A
    /// (a dataset folder, `sim:SEED`, or a feature CSV ending in .csv), as
    /// `train` does, classify both splits of dataset B (--test) with it, and
    /// compare with leave-one-out on B. Instead of --dataset/--features.
    #[arg(long, value_name = "A", group = "Source", requires = "test")]
    pub train: Option<String>,
    /// Transfer mode: dataset B, classified by the model trained on --train.
    #[arg(long, value_name = "B", requires = "train")]
    pub test: Option<String>,
    /// Transfer mode: leave out leave-one-out on B (the slow part).
    #[arg(long, requires = "train")]
    pub no_loo: bool,
}

/// Runs `pepper-train evaluate`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        cache,
        variety,
        json,
        opts,
        #[cfg(feature = "rerun")]
        rerun,
        force,
        train,
        test,
        no_loo,
    } = args;
    #[allow(unused_mut)] // without the rerun feature, the JSON is the only output
    let mut outputs = vec![(json.as_deref(), FileKind::Json)];
    #[cfg(feature = "rerun")]
    outputs.push((rerun.as_deref(), FileKind::Rerun));
    if let (Some(train), Some(test)) = (train, test) {
        #[cfg(feature = "rerun")]
        if rerun.is_some() {
            anyhow::bail!("--rerun shows a leave-one-out evaluation: not with --train/--test");
        }
        let (a, b) = (transfer::source_of(&train), transfer::source_of(&test));
        for s in [&a, &b] {
            s.check_outputs(&cache, opts.board.as_deref(), force, &outputs)?;
        }
        return transfer::run(transfer::Transfer {
            train: &a,
            test: &b,
            cache: &cache,
            variety,
            opts: &opts,
            no_loo,
            json: json.as_deref(),
        });
    }
    source.check_outputs(&cache, opts.board.as_deref(), force, &outputs)?;
    #[cfg(feature = "rerun")]
    let mut visual = match &rerun {
        Some(path) => Some(EvalRerun::open(path, &source, opts.board.as_deref())?),
        None => None,
    };
    let recs = load(
        &source,
        &cache,
        opts.board.as_deref(),
        Needed::of(variety.varieties(), false),
    )?;
    let t0 = Instant::now();
    let mut out = Vec::new();
    for v in variety.varieties() {
        let (preds, secs) = loo(&recs, v, &source, &opts)?;
        let learned = preds.iter().all(|p| p.policy.is_some()) && !preds.is_empty();
        let settings = opts.settings(v, learned)?;
        #[cfg(feature = "rerun")]
        if let Some(r) = visual.as_mut() {
            r.log(v, &preds, &settings)?;
        }
        let e = report::variety_evaluation(v, &preds, settings, secs);
        if let Some(rows) = &e.calibration {
            println!("{}", report::ece_table(rows));
        }
        println!("\n{}\n{}", report::table3(&e), report::table4(&e));
        if let Some(bands) = &e.occlusion_bands {
            println!(
                "{}",
                model_export::occlusion::band_table(v, bands, &e.methods)
            );
        }
        out.push(e);
    }
    println!(
        "total evaluation time {:.2} s on {} threads",
        t0.elapsed().as_secs_f64(),
        opts.threads
    );
    if let Some(path) = json {
        write_json(
            &path,
            &report::EvaluationReport {
                schema: report::EVALUATION_SCHEMA,
                varieties: out,
            },
        )?;
    }
    #[cfg(feature = "rerun")]
    if let Some(r) = visual {
        r.log.close()?;
    }
    Ok(())
}

/// `evaluate --rerun`: the log, the dataset whose views it shows and the
/// board that segments them.
#[cfg(feature = "rerun")]
struct EvalRerun {
    log: pepper_visual::RerunLog,
    source: Box<dyn pepper_formats::dataset::DatasetSource>,
    board: pepper_formats::board::BoardProfile,
}

#[cfg(feature = "rerun")]
impl EvalRerun {
    fn open(
        path: &std::path::Path,
        source: &Source,
        board_path: Option<&std::path::Path>,
    ) -> Result<Self> {
        use anyhow::bail;
        use pepper_visual::{RerunLog, RerunTarget};
        let Some(spec) = &source.dataset else {
            bail!("--rerun shows the views of a dataset: give --dataset, not --features");
        };
        let log = RerunLog::open(&RerunTarget::File(path.to_path_buf()), "pepper-train")?;
        let board = crate::options::board(board_path)?;
        Ok(EvalRerun {
            log,
            source: crate::options::open_dataset(spec, &board)?,
            board,
        })
    }

    /// Logs one variety's test peppers, on a thread with room for the
    /// perception buffers.
    fn log(
        &mut self,
        v: pepper_core::Variety,
        preds: &[model_export::evaluate::PepperPrediction],
        settings: &model_export::report::Settings,
    ) -> Result<()> {
        let EvalRerun { log, source, board } = self;
        let source = source.as_ref();
        std::thread::scope(|s| {
            std::thread::Builder::new()
                .stack_size(64 << 20)
                .spawn_scoped(s, || {
                    model_export::rerun_eval::log_predictions(
                        log, source, board, v, preds, settings,
                    )
                })
                .context("starting the rerun log thread")?
                .join()
                .unwrap_or_else(|_| anyhow::bail!("the rerun log panicked"))
        })
    }
}
