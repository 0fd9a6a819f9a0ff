//! `pepper-train train`: trains on all main-dataset peppers of a variety and writes a `.pcm` model.

use crate::options::{
    CacheOpts, ForceArg, Needed, Source, TrainOpts, has_view_sets, load, main_set, train_main_set,
};
use anyhow::{Result, bail};
use pepper_core::model::DEFAULT_CONVENTIONS;
use pepper_formats::VarietyChoice;
use pepper_formats::safe_write::FileKind;
use std::path::PathBuf;
use std::time::Instant;

/// The arguments of `pepper-train train`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub source: Source,
    #[command(flatten)]
    pub cache: CacheOpts,
    #[arg(long, value_enum)]
    pub variety: VarietyChoice,
    /// Output model file.
    #[arg(long)]
    pub out: PathBuf,
    /// Feature and hue conventions string stored in the model.
    #[arg(long, default_value = DEFAULT_CONVENTIONS)]
    pub conventions: String,
    #[command(flatten)]
    pub opts: TrainOpts,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-train train`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        cache,
        variety,
        out,
        conventions,
        opts,
        force,
    } = args;
    source.check_outputs(
        &cache,
        opts.board.as_deref(),
        force,
        &[(Some(out.as_path()), FileKind::Model)],
    )?;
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
    Ok(())
}
