//! `pepper-train repeatability`: CCF and MCA on the repeatability records (Table 5).

use crate::options::{
    CacheOpts, Needed, Source, TrainOpts, has_view_sets, load, of_variety, train_main_set,
    write_json,
};
use anyhow::{Result, bail};
use model_export::evaluate::{self, PepperPrediction};
use model_export::{repeatability, report};
use pepper_formats::VarietyChoice;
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
}

/// Runs `pepper-train repeatability`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        cache,
        variety,
        json,
        opts,
    } = args;
    source.check_outputs(&cache, opts.board.as_deref(), &[json.as_deref()])?;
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
            bail!("no {v} repeatability records (rows with a repetition) in the input");
        }
        let main = of_variety(&recs, v, false);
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
