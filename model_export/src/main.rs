//! The `pepper-train` program: trains, exports, inspects and evaluates models.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use model_export::evaluate::{self, LearnedSettings, PepperPrediction};
use model_export::policy_fit::{CalibrationKind, PolicyOptions};
use model_export::records::{self, PepperFeatures};
use model_export::report::{self, Settings};
use model_export::sensitivity::{self, Sweep};
use model_export::train::{self, TrainParams, Trained};
use model_export::{extract, feature_cache, pool, repeatability, synth};
use pepper_core::Variety;
use pepper_core::model::DEFAULT_CONVENTIONS;
use pepper_core::policy::paper::{C_PEPPER_RED_EUR, C_PEPPER_YELLOW_EUR, C_ROBOT_EUR_PER_S, Costs};
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::VarietyChoice;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, DatasetSpec, ShotLabel, Subset};
use pepper_formats::model_file::ModelFile;
use pepper_formats::policy_section::CostSemantics;
use pepper_formats::ranges;
use pepper_formats::safe_write::{self, Guard};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "pepper-train",
    version,
    about = "Train, export and evaluate the pepper maturity model"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args, Clone)]
#[group(required = true, multiple = false)]
struct Source {
    /// A dataset: a folder in the dataset format, or `sim:SEED` for the
    /// simulated board in memory. Features come from the agent's perception.
    #[arg(long)]
    dataset: Option<String>,
    /// A feature CSV as written by `pepper-train features`.
    #[arg(long)]
    features: Option<PathBuf>,
}

/// The feature cache (`model_export::feature_cache`): features extracted
/// from a dataset are kept, by content hash, and read back next time.
#[derive(Args, Clone, Default)]
struct CacheOpts {
    /// Feature cache directory (default: $XDG_CACHE_HOME/pepper-train/features,
    /// else $HOME/.cache/pepper-train/features); never inside the dataset.
    #[arg(long)]
    feature_cache: Option<PathBuf>,
    /// Extract the features afresh and do not write them to the cache.
    #[arg(long, conflicts_with = "feature_cache")]
    no_feature_cache: bool,
}

#[derive(Args, Clone)]
struct TrainOpts {
    /// Trees per forest, at least 1.
    #[arg(long, default_value_t = 1000, value_parser = ranges::at_least_one)]
    trees: usize,
    /// Components drawn per split (default: 1 for red, 2 for yellow).
    #[arg(long)]
    m_try: Option<usize>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads, at least 1.
    #[arg(long, default_value_t = 2, value_parser = ranges::at_least_one)]
    threads: usize,
    /// Move times of viewpoints 1..=5 in seconds, comma separated (default:
    /// the board profile's), each finite and in 0..=600.
    #[arg(long, value_delimiter = ',', num_args = 1, value_parser = ranges::move_time_s)]
    move_times: Option<Vec<f64>>,
    /// Board profile: move times, and for --dataset the camera size and
    /// segmentation thresholds (default: the built-in boards/sim.toml).
    #[arg(long)]
    board: Option<PathBuf>,
    /// Cost of misclassifying a pepper, EUR, finite and > 0 (default: the
    /// variety's 2019 mean price).
    #[arg(long, value_parser = ranges::positive)]
    c_pepper: Option<f64>,
    /// Cost of a second of robot time, EUR/s, finite and >= 0.
    #[arg(long, default_value_t = C_ROBOT_EUR_PER_S, value_parser = ranges::non_negative)]
    c_robot: f64,
    /// The learned method: cost of calling an immature pepper mature, EUR,
    /// finite and > 0 (default: the board's `[costs] c_false_mature`, else c_pepper).
    #[arg(long, value_parser = ranges::positive)]
    c_false_mature: Option<f64>,
    /// The learned method: cost of calling a mature pepper immature, EUR,
    /// finite and > 0 (default: the board's `[costs] c_false_immature`, else c_pepper).
    #[arg(long, value_parser = ranges::positive)]
    c_false_immature: Option<f64>,
    /// The learned method: most additional views, 0..=5 (default: the board's
    /// `[decision] max_extra_views`, 2).
    #[arg(long)]
    max_extra_views: Option<u8>,
    /// The learned method's calibration maps (default: Platt with the merged
    /// cloud's coloured share).
    #[arg(long, value_enum, default_value = "platt-colour")]
    calibration: CalibrationKind,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train on all main-dataset peppers of a variety and write a .pcm model.
    Train {
        #[command(flatten)]
        source: Source,
        #[command(flatten)]
        cache: CacheOpts,
        #[arg(long, value_enum)]
        variety: VarietyChoice,
        /// Output model file.
        #[arg(long)]
        out: PathBuf,
        /// Feature and hue conventions string stored in the model.
        #[arg(long, default_value = DEFAULT_CONVENTIONS)]
        conventions: String,
        #[command(flatten)]
        opts: TrainOpts,
    },
    /// Leave-one-out evaluation: Tables 3 and 4.
    Evaluate {
        #[command(flatten)]
        source: Source,
        #[command(flatten)]
        cache: CacheOpts,
        #[arg(long, value_enum, default_value = "both")]
        variety: VarietyChoice,
        /// Write the JSON report here.
        #[arg(long)]
        json: Option<PathBuf>,
        #[command(flatten)]
        opts: TrainOpts,
        /// Write each test pepper's six views (colour, depth, mask, pose,
        /// cloud) with what each method decided to this Rerun recording
        /// (.rrd, written beside it as .NAME.tmp-PID and renamed at the end,
        /// replacing an existing file; needs --dataset).
        #[cfg(feature = "rerun")]
        #[arg(long, value_name = "FILE.rrd")]
        rerun: Option<PathBuf>,
    },
    /// Print a model file's contents and size.
    Inspect {
        /// The model file.
        model: PathBuf,
    },
    /// Write the per-pepper feature CSV.
    Features {
        #[command(flatten)]
        source: Source,
        #[command(flatten)]
        cache: CacheOpts,
        /// Board profile: camera size and segmentation thresholds (default:
        /// the built-in boards/sim.toml).
        #[arg(long)]
        board: Option<PathBuf>,
        /// Output CSV.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Sweep c_pepper and c_robot: Figures 8 and 9 (PNG, SVG, CSV, JSON).
    Sensitivity {
        #[command(flatten)]
        source: Source,
        #[command(flatten)]
        cache: CacheOpts,
        #[arg(long, value_enum, default_value = "both")]
        variety: VarietyChoice,
        /// Directory for the figures and CSVs.
        #[arg(long, default_value = ".")]
        out_dir: PathBuf,
        /// Write the JSON report here.
        #[arg(long)]
        json: Option<PathBuf>,
        #[command(flatten)]
        opts: TrainOpts,
    },
    /// CCF and MCA on the repeatability records: Table 5.
    Repeatability {
        #[command(flatten)]
        source: Source,
        #[command(flatten)]
        cache: CacheOpts,
        #[arg(long, value_enum, default_value = "both")]
        variety: VarietyChoice,
        /// Write the JSON report here.
        #[arg(long)]
        json: Option<PathBuf>,
        #[command(flatten)]
        opts: TrainOpts,
    },
    /// Pool evaluation JSONs (several seeds or datasets): pooled tables per
    /// variety and the paired comparison learned vs dynamic (sign test).
    Pool {
        /// Evaluation JSONs written by `evaluate --json`.
        #[arg(required = true)]
        jsons: Vec<PathBuf>,
        /// Write the pooled JSON report here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Write a synthetic feature CSV (paper-sized, NOT real data) for dry runs.
    Synth {
        /// Output CSV.
        #[arg(long)]
        csv: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
}

/// The simulated board's profile, built in so that the trainer runs anywhere.
const SIM_BOARD: &str = include_str!("../../boards/sim.toml");

fn board(path: Option<&Path>) -> Result<BoardProfile> {
    Ok(match path {
        Some(p) => BoardProfile::load(p)?,
        None => BoardProfile::from_toml(SIM_BOARD, Path::new("boards/sim.toml (built in)"))?,
    })
}

/// Which shots of a dataset a command needs (the others are not extracted).
struct Needed {
    varieties: Vec<Variety>,
    repetitions: bool,
}

impl Needed {
    /// The main sets of `varieties`, with their repeatability shots if `repetitions`.
    fn of(varieties: Vec<Variety>, repetitions: bool) -> Self {
        Needed {
            varieties,
            repetitions,
        }
    }

    /// Every shot.
    fn all() -> Self {
        Needed::of(Variety::ALL.to_vec(), true)
    }

    fn keeps(&self, l: &ShotLabel) -> bool {
        self.varieties.contains(&l.variety) && (self.repetitions || l.repetition.is_none())
    }

    fn describe(&self) -> String {
        let names: Vec<&str> = self.varieties.iter().map(|v| v.name()).collect();
        let sets = if self.repetitions {
            "main and repeatability sets"
        } else {
            "main set"
        };
        format!("{}, {sets}", names.join(" and "))
    }
}

fn load(
    source: &Source,
    cache: &CacheOpts,
    board_path: Option<&Path>,
    needed: Needed,
) -> Result<Vec<PepperFeatures>> {
    match (&source.features, &source.dataset) {
        (Some(csv), _) => records::read_csv_file(csv),
        (None, Some(spec)) => {
            let board = board(board_path)?;
            let all = open_dataset(spec, &board)?;
            let source: Box<dyn DatasetSource> = if all.labels().iter().all(|l| needed.keeps(l)) {
                all
            } else {
                let what = needed.describe();
                Box::new(Subset::new(all, &what, |l| needed.keeps(l)))
            };
            let dir =
                feature_cache::directory(cache.feature_cache.as_deref(), cache.no_feature_cache);
            let entry = match &dir {
                Some(d) => {
                    let t0 = Instant::now();
                    // (check_outputs refused a directory inside the dataset.)
                    let parsed = DatasetSpec::parse(spec)?;
                    let key = match feature_cache::key(&parsed, source.labels(), &board) {
                        Ok(k) => Some(k),
                        Err(err) => {
                            eprintln!("feature cache not used: {err:#}");
                            None
                        }
                    };
                    let e = key.map(|k| feature_cache::entry(d, k));
                    if let Some(e) = e.as_ref().filter(|e| e.is_file()) {
                        match feature_cache::read(e, source.labels()) {
                            Ok(recs) => {
                                eprintln!(
                                    "{}: features of {} shots from the cache {} in {:.1} s",
                                    source.describe(),
                                    recs.len(),
                                    e.display(),
                                    t0.elapsed().as_secs_f64()
                                );
                                return Ok(recs);
                            }
                            // A cache only saves time: extract afresh and replace the entry.
                            Err(err) => eprintln!(
                                "feature cache entry ignored (extracted afresh and replaced): {err:#}"
                            ),
                        }
                    }
                    e
                }
                None => None,
            };
            let pb = bar(source.labels().len() as u64, "features");
            let t0 = Instant::now();
            let recs = extract::records(
                source.as_ref(),
                &board,
                rayon::current_num_threads(),
                &|| pb.inc(1),
            )?;
            pb.finish_and_clear();
            eprintln!(
                "{}: features of {} shots in {:.1} s",
                source.describe(),
                recs.len(),
                t0.elapsed().as_secs_f64()
            );
            if let Some(e) = entry
                && let Err(err) = feature_cache::write(&e, &recs)
            {
                // The features are computed: a cache that cannot be written
                // costs the next run time, not this one its results.
                eprintln!("feature cache not written: {}: {err:#}", e.display());
            }
            Ok(recs)
        }
        (None, None) => bail!("give --dataset DIR|sim:SEED or --features FILE.csv"),
    }
}

/// `evaluate --rerun`: the log, the dataset whose views it shows and the
/// board that segments them.
#[cfg(feature = "rerun")]
struct EvalRerun {
    log: pepper_visual::RerunLog,
    source: Box<dyn DatasetSource>,
    board: BoardProfile,
}

#[cfg(feature = "rerun")]
impl EvalRerun {
    fn open(path: &Path, source: &Source, board_path: Option<&Path>) -> Result<Self> {
        use pepper_visual::{RerunLog, RerunTarget};
        let Some(spec) = &source.dataset else {
            bail!("--rerun shows the views of a dataset: give --dataset, not --features");
        };
        let log = RerunLog::open(&RerunTarget::File(path.to_path_buf()), "pepper-train")?;
        let board = board(board_path)?;
        Ok(EvalRerun {
            log,
            source: open_dataset(spec, &board)?,
            board,
        })
    }

    /// Logs one variety's test peppers, on a thread with room for the
    /// perception buffers.
    fn log(&mut self, v: Variety, preds: &[PepperPrediction], settings: &Settings) -> Result<()> {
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
                .unwrap_or_else(|_| bail!("the rerun log panicked"))
        })
    }
}

/// The dataset `spec`, its views refused unless they fit `board`'s camera.
fn open_dataset(spec: &str, board: &BoardProfile) -> Result<Box<dyn DatasetSource>> {
    Ok(pepper_sim::open_dataset_for(spec, board)?)
}

impl TrainOpts {
    fn params(&self, v: Variety) -> Result<TrainParams> {
        let mut p = TrainParams::paper(v);
        p.n_trees = self.trees;
        p.seed = self.seed;
        if let Some(m) = self.m_try {
            if !(1..=5).contains(&m) {
                bail!("--m-try {m}: expected 1..=5");
            }
            p.m_try = m;
        }
        if p.n_trees == 0 {
            bail!("--trees must be at least 1");
        }
        Ok(p)
    }
    fn move_times(&self) -> Result<[f64; CANDIDATES]> {
        match &self.move_times {
            None => Ok(board(self.board.as_deref())?.move_times()),
            Some(v) => {
                let t: [f64; CANDIDATES] = v
                    .as_slice()
                    .try_into()
                    .map_err(|_| anyhow::anyhow!("--move-times needs 5 values, got {}", v.len()))?;
                for x in t {
                    ranges::duration_s(x, &ranges::MOVE_TIME_S, "--move-times")
                        .map_err(anyhow::Error::msg)?;
                }
                Ok(t)
            }
        }
    }
    fn costs(&self, v: Variety) -> Costs {
        Costs {
            c_pepper: self.c_pepper.unwrap_or(match v {
                Variety::Red => C_PEPPER_RED_EUR,
                Variety::Yellow => C_PEPPER_YELLOW_EUR,
            }),
            c_robot: self.c_robot,
        }
    }
    fn learned_settings(&self) -> Result<LearnedSettings> {
        let b = board(self.board.as_deref())?;
        let c_false_mature = self.c_false_mature.or(b.costs.c_false_mature);
        let c_false_immature = self.c_false_immature.or(b.costs.c_false_immature);
        for (key, v) in [
            ("--c-false-mature", c_false_mature),
            ("--c-false-immature", c_false_immature),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                bail!("{key} {v}: a cost must be finite and > 0");
            }
        }
        let max_extra_views = self.max_extra_views.unwrap_or(b.decision.max_extra_views);
        if max_extra_views > 5 {
            bail!("--max-extra-views {max_extra_views}: expected 0..=5");
        }
        Ok(LearnedSettings {
            c_false_mature,
            c_false_immature,
            max_extra_views,
        })
    }
    fn policy_options(&self, v: Variety) -> Result<(PolicyOptions, LearnedSettings)> {
        let s = self.learned_settings()?;
        let costs = s.resolve(self.costs(v));
        costs
            .validate()
            .map_err(|e| anyhow::anyhow!("the learned method's {e}"))?;
        Ok((
            PolicyOptions {
                calibration: self.calibration,
                semantics: CostSemantics {
                    costs,
                    max_extra_views: s.max_extra_views,
                },
            },
            s,
        ))
    }
    fn settings(&self, v: Variety, learned: bool) -> Result<Settings> {
        let p = self.params(v)?;
        Ok(Settings {
            trees: p.n_trees,
            m_try: p.m_try,
            seed: p.seed,
            costs: self.costs(v),
            move_times_s: self.move_times()?,
            learned: if learned {
                Some(self.learned_settings()?)
            } else {
                None
            },
        })
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>18} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

fn of_variety(recs: &[PepperFeatures], v: Variety, repetitions: bool) -> Vec<PepperFeatures> {
    recs.iter()
        .filter(|r| r.variety == v && r.repetition.is_some() == repetitions)
        .cloned()
        .collect()
}

/// The main-set peppers of `v` in `recs` read from `source`, refused (naming
/// the input, the variety and the count) unless `what` has the `min` it needs.
fn main_set(
    recs: &[PepperFeatures],
    v: Variety,
    source: &Source,
    min: usize,
    what: &str,
) -> Result<Vec<PepperFeatures>> {
    let main = of_variety(recs, v, false);
    if main.len() < min {
        bail!(
            "{}: {} {v} peppers in the main set (rows without a repetition), {what} needs at least {min}",
            source.describe(),
            main.len()
        );
    }
    Ok(main)
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let bytes =
        serde_json::to_vec_pretty(value).with_context(|| format!("writing {}", path.display()))?;
    safe_write::write_atomic(path, &bytes)?;
    println!("wrote {}", path.display());
    Ok(())
}

impl Source {
    /// The input, for messages: the feature CSV or the dataset.
    fn describe(&self) -> String {
        match (&self.features, &self.dataset) {
            (Some(f), _) => f.display().to_string(),
            (None, Some(d)) => d.clone(),
            (None, None) => "no input".into(),
        }
    }

    /// The inputs that outputs must not overwrite.
    fn guard(&self, board: Option<&Path>) -> Guard {
        Guard::new()
            .input_opt(self.features.as_deref())
            .input_opt(self.dataset.as_deref())
            .input_opt(board)
    }
}

/// Refuses, before any work is done, outputs that would overwrite an input
/// of `cmd` or lie inside an input dataset.
fn check_outputs(cmd: &Cmd) -> Result<()> {
    let check = |g: &Guard, out: Option<&PathBuf>| -> Result<()> {
        if let Some(o) = out {
            g.check(o)?;
        }
        Ok(())
    };
    // The feature cache is an output too: never inside the dataset.
    if let Cmd::Train { source, cache, .. }
    | Cmd::Evaluate { source, cache, .. }
    | Cmd::Repeatability { source, cache, .. }
    | Cmd::Sensitivity { source, cache, .. }
    | Cmd::Features { source, cache, .. } = cmd
        && source.dataset.is_some()
        && let Some(d) =
            feature_cache::directory(cache.feature_cache.as_deref(), cache.no_feature_cache)
    {
        Guard::new()
            .input_opt(source.dataset.as_deref())
            .check_dir(&d)
            .context("--feature-cache")?;
    }
    match cmd {
        Cmd::Train {
            source, out, opts, ..
        } => check(&source.guard(opts.board.as_deref()), Some(out)),
        #[cfg(feature = "rerun")]
        Cmd::Evaluate {
            source,
            json,
            opts,
            rerun,
            ..
        } => {
            let g = source.guard(opts.board.as_deref());
            check(&g, rerun.as_ref())?;
            check(&g, json.as_ref())
        }
        #[cfg(not(feature = "rerun"))]
        Cmd::Evaluate {
            source, json, opts, ..
        } => check(&source.guard(opts.board.as_deref()), json.as_ref()),
        Cmd::Repeatability {
            source, json, opts, ..
        } => check(&source.guard(opts.board.as_deref()), json.as_ref()),
        Cmd::Sensitivity {
            source,
            out_dir,
            json,
            opts,
            ..
        } => {
            let g = source.guard(opts.board.as_deref());
            g.check_dir(out_dir)?;
            check(&g, json.as_ref())
        }
        Cmd::Features {
            source, board, csv, ..
        } => check(&source.guard(board.as_deref()), Some(csv)),
        Cmd::Pool { jsons, json } => {
            let g = jsons.iter().fold(Guard::new(), |g, j| g.input(j));
            check(&g, json.as_ref())
        }
        Cmd::Synth { csv, .. } => check(&Guard::new(), Some(csv)),
        Cmd::Inspect { .. } => Ok(()),
    }
}

/// Trains on all main-dataset peppers of `v` in `recs`, with a progress bar per tree.
fn train_main_set(
    recs: &[PepperFeatures],
    v: Variety,
    params: TrainParams,
    policy: Option<&PolicyOptions>,
) -> Result<Trained> {
    let main = of_variety(recs, v, false);
    let refs: Vec<&PepperFeatures> = main.iter().collect();
    let pb = bar(params.n_trees as u64, &format!("{v} trees"));
    let trained = train::train_with_policy(&refs, params, policy, Some(&pb))?;
    pb.finish_and_clear();
    Ok(trained)
}

/// Whether every record has the learned policy's view sets.
fn has_view_sets(recs: &[PepperFeatures]) -> bool {
    !recs.is_empty() && recs.iter().all(|r| r.policy.is_some())
}

fn loo(
    recs: &[PepperFeatures],
    v: Variety,
    source: &Source,
    opts: &TrainOpts,
) -> Result<(Vec<PepperPrediction>, f64)> {
    // Each fold trains on the other peppers: at least 2 of them.
    let main = main_set(recs, v, source, 3, "leave-one-out")?;
    let tests = main.iter().filter(|r| !r.validation).count();
    let learned = if has_view_sets(&main) {
        Some(opts.policy_options(v)?)
    } else {
        eprintln!("{v}: the records have only the paper's 7 view sets: no learned method");
        None
    };
    let pb = bar(tests as u64, &format!("{v} LOO folds"));
    let t0 = Instant::now();
    let preds = evaluate::loo_predictions_with(&main, opts.params(v)?, learned, Some(&pb))?;
    pb.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{v}: {} folds x {} trees on {} peppers in {secs:.2} s",
        preds.len(),
        opts.trees,
        main.len() - 1
    );
    Ok((preds, secs))
}

fn run(cmd: Cmd) -> Result<()> {
    check_outputs(&cmd)?;
    match cmd {
        Cmd::Train {
            source,
            cache,
            variety,
            out,
            conventions,
            opts,
        } => {
            let [v] = variety.varieties()[..] else {
                bail!("--variety both: train one variety at a time");
            };
            let recs = load(
                &source,
                &cache,
                opts.board.as_deref(),
                Needed::of(vec![v], false),
            )?;
            let params = opts.params(v)?;
            let t0 = Instant::now();
            let main = main_set(&recs, v, &source, 2, "training")?;
            let popts = if has_view_sets(&main) {
                Some(opts.policy_options(v)?)
            } else {
                None
            };
            let trained = train_main_set(&recs, v, params, popts.as_ref().map(|p| &p.0))?;
            let secs = t0.elapsed().as_secs_f64();
            let file = trained.model_file(v, &conventions, opts.move_times()?)?;
            file.write(&out)?;
            let bytes = file.to_bytes().len();
            let ex = trained.pca.explained();
            println!(
                "{v}: trained {} trees on {} peppers ({} rows) in {secs:.2} s",
                params.n_trees, trained.n_peppers, trained.n_rows
            );
            println!(
                "PCA explained variance: {} (sum {:.4})",
                ex.map(|x| format!("{x:.4}")).join(" "),
                ex.iter().sum::<f64>()
            );
            println!(
                "p_adv = {:.4} + {:.4} p_class ({} OOB pairs)",
                trained.regression.intercept, trained.regression.slope, trained.n_regression_pairs
            );
            println!(
                "wrote {}: {bytes} bytes, {} nodes ({:.1} bytes/node)",
                out.display(),
                file.parts().forest.n_nodes(),
                bytes as f64 / file.parts().forest.n_nodes() as f64
            );
        }
        Cmd::Inspect { model } => {
            let bytes = std::fs::metadata(&model)
                .with_context(|| format!("reading {}", model.display()))?
                .len();
            let f = ModelFile::read(&model)?;
            let p = f.parts();
            let m = f.model();
            println!(
                "{}: {bytes} bytes, format version {}{}",
                model.display(),
                f.read_version(),
                if f.read_version() < f.version() {
                    format!(
                        " (node table converted on load to the version {} layout)",
                        f.version()
                    )
                } else {
                    String::new()
                }
            );
            println!("variety      {}", p.variety);
            println!("conventions  {}", p.conventions);
            let sizes: Vec<usize> = (0..m.forest().n_trees())
                .filter_map(|t| m.forest().tree_len(t))
                .collect();
            let (mn, mx) = (
                sizes.iter().min().copied().unwrap_or(0),
                sizes.iter().max().copied().unwrap_or(0),
            );
            println!(
                "forest       {} trees, {} nodes of 4 bytes (per tree {mn}..{mx}, mean {:.1})",
                sizes.len(),
                p.forest.n_nodes(),
                p.forest.n_nodes() as f64 / sizes.len().max(1) as f64
            );
            println!(
                "regression   p_adv = {:.4} + {:.4} p_class",
                p.regression.intercept, p.regression.slope
            );
            println!("pca shift    {:?}", p.pca.shift());
            println!(
                "explained    {:?}",
                p.training
                    .explained_variance
                    .map(|x| (x * 1e4).round() / 1e4)
            );
            println!(
                "training     seed {}, m_try {}, {} peppers, {} rows",
                p.training.seed, p.training.m_try, p.training.n_peppers, p.training.n_rows
            );
            for vp in &p.viewpoints {
                println!("viewpoint {}  t_av {:.3} s", vp.id, vp.t_av);
            }
            match &p.policy {
                None => println!("policy       none: the paper's rule (eq. 1, hue-entropy view)"),
                Some(pol) => {
                    let c = pol.semantics.costs;
                    println!(
                        "policy       learned value of information, at most {} extra views",
                        pol.semantics.max_extra_views
                    );
                    println!(
                        "costs        verdict = Bayes decision on calibrated P(mature): c_false_mature {} EUR, c_false_immature {} EUR, c_robot {:.3e} EUR/s",
                        c.c_false_mature, c.c_false_immature, c.c_robot
                    );
                    for (k, m) in pol.calibrations.iter().enumerate() {
                        println!("calibration  {} view(s): {}", k + 1, m);
                    }
                    for (name, m) in [("first", &pol.first), ("further", &pol.further)] {
                        println!(
                            "model        {name}: intercepts of target sets 0+1..0+5: {}",
                            (0..5)
                                .map(|i| format!("{:.3}", m.intercept[1 << i]))
                                .collect::<Vec<_>>()
                                .join(" ")
                        );
                        for (l, w) in m.weights.iter().enumerate() {
                            let ws: Vec<String> =
                                pepper_core::policy::learned::model::Inputs::NAMES
                                    .iter()
                                    .zip(w)
                                    .map(|(n, w)| format!("{n} {w:.3}"))
                                    .collect();
                            println!(
                                "model        {name}, {}-view plans: {}",
                                l + 1,
                                ws.join(", ")
                            );
                        }
                    }
                }
            }
        }
        Cmd::Features {
            source,
            cache,
            csv,
            board,
        } => {
            let recs = load(&source, &cache, board.as_deref(), Needed::all())?;
            records::write_csv_file(&csv, &recs)?;
            let rows = if recs.iter().all(|r| r.policy.is_some()) {
                32
            } else {
                7
            };
            println!(
                "wrote {}: {} peppers, {} rows",
                csv.display(),
                recs.len(),
                rows * recs.len()
            );
        }
        Cmd::Pool { jsons, json } => {
            let mut inputs = Vec::new();
            for p in &jsons {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                let v: serde_json::Value = serde_json::from_str(&text)
                    .with_context(|| format!("{}: not JSON", p.display()))?;
                inputs.push((p.display().to_string(), v));
            }
            let pooled = pool::pool(&inputs)?;
            println!("{}", pool::table(&pooled));
            if let Some(path) = json {
                write_json(&path, &pooled)?;
            }
        }
        Cmd::Synth { csv, seed } => {
            let mut recs =
                synth::dataset(Variety::Red, &synth::SynthSpec::paper(Variety::Red), seed);
            recs.extend(synth::dataset(
                Variety::Yellow,
                &synth::SynthSpec::paper(Variety::Yellow),
                seed + 1,
            ));
            records::write_csv_file(&csv, &recs)?;
            println!(
                "wrote {} (synthetic, not real data): {} records",
                csv.display(),
                recs.len()
            );
        }
        Cmd::Evaluate {
            source,
            cache,
            variety,
            json,
            opts,
            #[cfg(feature = "rerun")]
            rerun,
        } => {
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
        }
        Cmd::Sensitivity {
            source,
            cache,
            variety,
            out_dir,
            json,
            opts,
        } => {
            let recs = load(
                &source,
                &cache,
                opts.board.as_deref(),
                Needed::of(variety.varieties(), false),
            )?;
            std::fs::create_dir_all(&out_dir)
                .with_context(|| format!("creating {}", out_dir.display()))?;
            let guard = source.guard(opts.board.as_deref());
            let mut out = Vec::new();
            for v in variety.varieties() {
                let (preds, _) = loo(&recs, v, &source, &opts)?;
                let learned = preds.iter().all(|p| p.policy.is_some()) && !preds.is_empty();
                let settings = opts.settings(v, learned)?;
                let mt = settings.move_times_s;
                let cp = sensitivity::sweep(
                    &preds,
                    Sweep::CPepper,
                    &sensitivity::grid(Sweep::CPepper),
                    settings.costs,
                    &mt,
                );
                let cr = sensitivity::sweep(
                    &preds,
                    Sweep::CRobot,
                    &sensitivity::grid(Sweep::CRobot),
                    settings.costs,
                    &mt,
                );
                for (which, pts, fig) in [
                    (Sweep::CPepper, &cp, "figure8"),
                    (Sweep::CRobot, &cr, "figure9"),
                ] {
                    let stem = out_dir.join(format!("{fig}_{v}"));
                    for ext in ["png", "svg", "csv"] {
                        guard.check(&stem.with_extension(ext))?;
                    }
                    sensitivity::plot(&stem, v, which, pts)?;
                    sensitivity::write_csv(&stem.with_extension("csv"), v, which, pts)?;
                    println!("wrote {}.{{png,svg,csv}}", stem.display());
                }
                println!(
                    "{}",
                    report::sweep_table(
                        &format!(
                            "{v}: c_pepper sweep (c_robot {:.2e})",
                            settings.costs.c_robot
                        ),
                        &cp
                    )
                );
                println!(
                    "{}",
                    report::sweep_table(
                        &format!("{v}: c_robot sweep (c_pepper {})", settings.costs.c_pepper),
                        &cr
                    )
                );
                out.push(report::VarietySensitivity {
                    variety: v,
                    settings,
                    c_pepper_sweep: cp,
                    c_robot_sweep: cr,
                });
            }
            if let Some(path) = json {
                write_json(
                    &path,
                    &report::SensitivityReport {
                        schema: report::SENSITIVITY_SCHEMA,
                        varieties: out,
                    },
                )?;
            }
        }
        Cmd::Repeatability {
            source,
            cache,
            variety,
            json,
            opts,
        } => {
            let recs = load(
                &source,
                &cache,
                opts.board.as_deref(),
                Needed::of(variety.varieties(), true),
            )?;
            let mut out = Vec::new();
            for v in variety.varieties() {
                let reps = of_variety(&recs, v, true);
                if reps.is_empty() {
                    bail!(
                        "{}: no {v} repeatability records (rows with a repetition)",
                        source.describe()
                    );
                }
                let main = main_set(&recs, v, &source, 2, "training")?;
                let learned = has_view_sets(&main) && has_view_sets(&reps);
                let popts = if learned {
                    Some(opts.policy_options(v)?)
                } else {
                    None
                };
                let trained =
                    train_main_set(&recs, v, opts.params(v)?, popts.as_ref().map(|p| &p.0))?;
                let preds: Vec<PepperPrediction> = reps
                    .iter()
                    .map(|r| evaluate::predict_with(&trained, r, popts.map(|p| p.1)))
                    .collect();
                let settings = opts.settings(v, learned)?;
                let rows = repeatability::table(
                    &preds,
                    settings.costs,
                    &settings.move_times_s,
                    settings.seed,
                );
                println!("{}", report::table5(v, &rows));
                out.push(report::VarietyRepeatability {
                    variety: v,
                    settings,
                    rows,
                    predictions: report::prediction_records(&preds, settings),
                });
            }
            if let Some(path) = json {
                write_json(
                    &path,
                    &report::RepeatabilityReport {
                        schema: report::REPEATABILITY_SCHEMA,
                        varieties: out,
                    },
                )?;
            }
        }
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    match run_cli(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "pepper-train: {}",
                pepper_formats::error_report::one_line(e.chain())
            );
            std::process::ExitCode::FAILURE
        }
    }
}

fn run_cli(cli: Cli) -> Result<()> {
    let threads = match &cli.cmd {
        Cmd::Train { opts, .. }
        | Cmd::Evaluate { opts, .. }
        | Cmd::Sensitivity { opts, .. }
        | Cmd::Repeatability { opts, .. } => opts.threads,
        _ => 1,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    pool.install(|| run(cli.cmd))
}
