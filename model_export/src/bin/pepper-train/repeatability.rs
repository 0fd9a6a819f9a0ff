//! `pepper-train repeatability`: CCF and MCA on the repeatability records (Table 5).

use crate::options::{
    CacheOpts, ForceArg, Needed, Source, TrainOpts, has_view_sets, load, main_set, of_variety,
    train_main_set, write_json,
};
use anyhow::{Result, bail};
use model_export::evaluate::{self, PepperPrediction};
use model_export::{repeatability, report};
use pepper_formats::VarietyChoice;
use pepper_formats::safe_write::FileKind;
use std::path::PathBuf;

/// The arguments of `pepper-train repeatability`.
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
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-train repeatability`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        cache,
        variety,
        json,
        opts,
        force,
    } = args;
    source.check_outputs(
        &cache,
        opts.board.as_deref(),
        force,
        &[(json.as_deref(), FileKind::Json)],
    )?;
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
        let trained = train_main_set(&recs, v, opts.params(v)?, popts.as_ref().map(|p| &p.0))?;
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
    Ok(())
}
