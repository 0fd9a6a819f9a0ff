//! What several commands of `pepper-train` share: where the peppers come
//! from (a dataset, `sim:SEED` or a feature CSV, with the feature cache), the
//! training and cost options, and loading, training and leave-one-out with
//! progress bars.

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use model_export::evaluate::{self, LearnedSettings, PepperPrediction};
use model_export::policy_fit::{CalibrationKind, PolicyOptions};
use model_export::records::{self, PepperFeatures};
use model_export::report::Settings;
use model_export::train::{self, TrainParams, Trained};
use model_export::{extract, feature_cache};
use pepper_core::Variety;
use pepper_core::policy::paper::{C_PEPPER_RED_EUR, C_PEPPER_YELLOW_EUR, C_ROBOT_EUR_PER_S, Costs};
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, DatasetSpec, ShotLabel, Subset};
use pepper_formats::policy_section::CostSemantics;
use pepper_formats::ranges;
pub use pepper_formats::safe_write::ForceArg;
use pepper_formats::safe_write::{self, FileKind, Guard};
use std::path::Path;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Clone)]
#[group(required = true, multiple = false)]
pub struct Source {
    /// A dataset: a folder in the dataset format, or `sim:SEED` for the
    /// simulated board in memory. Features come from the agent's perception.
    #[arg(long)]
    pub dataset: Option<String>,
    /// A feature CSV as written by `pepper-train features`.
    #[arg(long)]
    pub features: Option<PathBuf>,
}

/// The feature cache (`model_export::feature_cache`): features extracted
/// from a dataset are kept, by content hash, and read back next time.
#[derive(Args, Clone, Default)]
pub struct CacheOpts {
    /// Feature cache directory (default: $XDG_CACHE_HOME/pepper-train/features,
    /// else $HOME/.cache/pepper-train/features); never inside the dataset.
    #[arg(long)]
    pub feature_cache: Option<PathBuf>,
    /// Extract the features afresh and do not write them to the cache.
    #[arg(long, conflicts_with = "feature_cache")]
    pub no_feature_cache: bool,
}

#[derive(Args, Clone)]
pub struct TrainOpts {
    /// Trees per forest, at least 1.
    #[arg(long, default_value_t = 1000, value_parser = ranges::at_least_one)]
    pub trees: usize,
    /// Components drawn per split (default: 1 for red, 2 for yellow).
    #[arg(long)]
    pub m_try: Option<usize>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Class weight of an immature row beside a mature row's 1 in the
    /// forest's splits and leaves, 1..=10 (1: the paper's unweighted forest).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10))]
    pub immature_weight: u32,
    /// Worker threads, at least 1.
    #[arg(long, default_value_t = 2, value_parser = ranges::at_least_one)]
    pub threads: usize,
    /// Move times of viewpoints 1..=5 in seconds, comma separated (default:
    /// the board profile's), each finite and in 0..=600.
    #[arg(long, value_delimiter = ',', num_args = 1, value_parser = ranges::move_time_s)]
    pub move_times: Option<Vec<f64>>,
    /// Board profile: move times, and for --dataset the camera size and
    /// segmentation thresholds (default: the built-in boards/sim.toml).
    #[arg(long)]
    pub board: Option<PathBuf>,
    /// Cost of misclassifying a pepper, EUR, finite and > 0 (default: the
    /// variety's 2019 mean price).
    #[arg(long, value_parser = ranges::positive)]
    pub c_pepper: Option<f64>,
    /// Cost of a second of robot time, EUR/s, finite and >= 0.
    #[arg(long, default_value_t = C_ROBOT_EUR_PER_S, value_parser = ranges::non_negative)]
    pub c_robot: f64,
    /// The learned method: cost of calling an immature pepper mature, EUR,
    /// finite and > 0 (default: the board's `[costs] c_false_mature`, else c_pepper).
    #[arg(long, value_parser = ranges::positive)]
    pub c_false_mature: Option<f64>,
    /// The learned method: cost of calling a mature pepper immature, EUR,
    /// finite and > 0 (default: the board's `[costs] c_false_immature`, else c_pepper).
    #[arg(long, value_parser = ranges::positive)]
    pub c_false_immature: Option<f64>,
    /// The learned method: most additional views, 0..=5 (default: the board's
    /// `[decision] max_extra_views`, 2).
    #[arg(long)]
    pub max_extra_views: Option<u8>,
    /// The learned method's calibration maps (default: Platt with the merged
    /// cloud's coloured share).
    #[arg(long, value_enum, default_value = "platt-colour")]
    pub calibration: CalibrationKind,
}

/// The simulated board's profile, built in so that the trainer runs anywhere.
pub const SIM_BOARD: &str = include_str!("../../../../boards/sim.toml");

pub fn board(path: Option<&Path>) -> Result<BoardProfile> {
    Ok(match path {
        Some(p) => BoardProfile::load(p)?,
        None => BoardProfile::from_toml(SIM_BOARD, Path::new("boards/sim.toml (built in)"))?,
    })
}

/// Which shots of a dataset a command needs (the others are not extracted).
pub struct Needed {
    varieties: Vec<Variety>,
    repetitions: bool,
}

impl Needed {
    /// The main sets of `varieties`, with their repeatability shots if `repetitions`.
    pub fn of(varieties: Vec<Variety>, repetitions: bool) -> Self {
        Needed {
            varieties,
            repetitions,
        }
    }

    /// Every shot.
    pub fn all() -> Self {
        Needed::of(Variety::ALL.to_vec(), true)
    }

    pub fn keeps(&self, l: &ShotLabel) -> bool {
        self.varieties.contains(&l.variety) && (self.repetitions || l.repetition.is_none())
    }

    pub fn describe(&self) -> String {
        let names: Vec<&str> = self.varieties.iter().map(|v| v.name()).collect();
        let sets = if self.repetitions {
            "main and repeatability sets"
        } else {
            "main set"
        };
        format!("{}, {sets}", names.join(" and "))
    }
}

pub fn load(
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

/// The dataset `spec`, its views refused unless they fit `board`'s camera.
pub fn open_dataset(spec: &str, board: &BoardProfile) -> Result<Box<dyn DatasetSource>> {
    Ok(pepper_sim::open_dataset_for(spec, board)?)
}

impl TrainOpts {
    pub fn params(&self, v: Variety) -> Result<TrainParams> {
        let mut p = TrainParams::paper(v);
        p.n_trees = self.trees;
        p.seed = self.seed;
        p.immature_weight = self.immature_weight;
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
    pub fn move_times(&self) -> Result<[f64; CANDIDATES]> {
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
    pub fn costs(&self, v: Variety) -> Costs {
        Costs {
            c_pepper: self.c_pepper.unwrap_or(match v {
                Variety::Red => C_PEPPER_RED_EUR,
                Variety::Yellow => C_PEPPER_YELLOW_EUR,
            }),
            c_robot: self.c_robot,
        }
    }
    pub fn learned_settings(&self) -> Result<LearnedSettings> {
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
    pub fn policy_options(&self, v: Variety) -> Result<(PolicyOptions, LearnedSettings)> {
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
    pub fn settings(&self, v: Variety, learned: bool) -> Result<Settings> {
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

pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>18} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

pub fn of_variety(recs: &[PepperFeatures], v: Variety, repetitions: bool) -> Vec<PepperFeatures> {
    recs.iter()
        .filter(|r| r.variety == v && r.repetition.is_some() == repetitions)
        .cloned()
        .collect()
}

/// The main-set peppers of `v` in `recs` read from `source`, refused (naming
/// the input, the variety and the count) unless `what` has the `min` it needs.
pub fn main_set(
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

pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let bytes =
        serde_json::to_vec_pretty(value).with_context(|| format!("writing {}", path.display()))?;
    safe_write::write_atomic(path, &bytes)?;
    println!("wrote {}", path.display());
    Ok(())
}

impl Source {
    /// The input, for messages: the feature CSV or the dataset.
    pub fn describe(&self) -> String {
        match (&self.features, &self.dataset) {
            (Some(f), _) => f.display().to_string(),
            (None, Some(d)) => d.clone(),
            (None, None) => "no input".into(),
        }
    }

    /// The inputs that outputs must not overwrite.
    pub fn guard(&self, board: Option<&Path>) -> Guard {
        Guard::new()
            .input_opt(self.features.as_deref())
            .input_opt(self.dataset.as_deref())
            .input_opt(board)
    }
}

/// Trains on all main-dataset peppers of `v` in `recs`, with a progress bar per tree.
pub fn train_main_set(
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
pub fn has_view_sets(recs: &[PepperFeatures]) -> bool {
    !recs.is_empty() && recs.iter().all(|r| r.policy.is_some())
}

pub fn loo(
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

impl Source {
    /// Refuses, before any work is done, outputs that would overwrite an
    /// input (the source, `board`), lie inside an input dataset, or (unless
    /// `--force`) replace a file of another kind than the one written there;
    /// the feature cache is an output too.
    pub fn check_outputs(
        &self,
        cache: &CacheOpts,
        board: Option<&Path>,
        force: ForceArg,
        outputs: &[(Option<&Path>, FileKind)],
    ) -> Result<()> {
        if self.dataset.is_some()
            && let Some(d) =
                feature_cache::directory(cache.feature_cache.as_deref(), cache.no_feature_cache)
        {
            Guard::new()
                .input_opt(self.dataset.as_deref())
                .check_dir(&d)
                .context("--feature-cache")?;
        }
        let guard = force.on(self.guard(board));
        for (out, kind) in outputs {
            if let Some(out) = out {
                guard.check_as(out, *kind)?;
            }
        }
        Ok(())
    }
}
