//! `pepper-train evaluate --train A --test B`: one model trained on dataset A
//! classifies dataset B, beside leave-one-out on B (`model_export::transfer`).

use crate::options::{
    CacheOpts, Needed, Source, TrainOpts, bar, has_view_sets, load, loo, main_set, write_json,
};
use anyhow::{Result, bail};
use model_export::transfer::{self, SplitEvaluation, TransferReport, VarietyTransfer};
use pepper_formats::VarietyChoice;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What `--train` and `--test` name: a feature CSV (a path ending in `.csv`)
/// or a dataset (a folder or `sim:SEED`).
pub fn source_of(spec: &str) -> Source {
    let path = Path::new(spec);
    if !path.is_dir()
        && path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        Source {
            dataset: None,
            features: Some(PathBuf::from(spec)),
        }
    } else {
        Source {
            dataset: Some(spec.to_string()),
            features: None,
        }
    }
}

/// The transfer evaluation's inputs and options.
pub struct Transfer<'a> {
    /// Dataset A (trained on).
    pub train: &'a Source,
    /// Dataset B (classified).
    pub test: &'a Source,
    /// Feature cache of both.
    pub cache: &'a CacheOpts,
    /// Varieties evaluated.
    pub variety: VarietyChoice,
    /// Training and cost options.
    pub opts: &'a TrainOpts,
    /// Skip leave-one-out on B.
    pub no_loo: bool,
    /// JSON report.
    pub json: Option<&'a Path>,
}

/// Runs the transfer evaluation (the outputs were checked by the caller).
pub fn run(t: Transfer<'_>) -> Result<()> {
    let (a, b) = (t.train.describe(), t.test.describe());
    if a == b {
        bail!(
            "--train and --test both name {a}: a model classifying its own training peppers \
             measures nothing; give two datasets, or --dataset {a} for leave-one-out"
        );
    }
    let varieties = t.variety.varieties();
    let board = t.opts.board.as_deref();
    let recs_a = load(
        t.train,
        t.cache,
        board,
        Needed::of(varieties.clone(), false),
    )?;
    let recs_b = load(t.test, t.cache, board, Needed::of(varieties.clone(), false))?;
    let t0 = Instant::now();
    let mut out = Vec::new();
    for v in varieties {
        let train_set = main_set(&recs_a, v, t.train, 2, "training (--train)")?;
        let test_set = main_set(&recs_b, v, t.test, 1, "classifying (--test)")?;
        let learned = has_view_sets(&train_set) && has_view_sets(&test_set);
        if !learned {
            eprintln!("{v}: the records have only the paper's 7 view sets: no learned method");
        }
        let policy = if learned {
            Some(t.opts.policy_options(v)?)
        } else {
            None
        };
        let settings = t.opts.settings(v, learned)?;
        let params = t.opts.params(v)?;
        let pb = bar(params.n_trees as u64, &format!("{v} trees on {a}"));
        let t1 = Instant::now();
        let preds =
            transfer::transfer_predictions(&train_set, &test_set, params, policy, Some(&pb))?;
        pb.finish_and_clear();
        let secs = t1.elapsed().as_secs_f64();
        println!(
            "{v}: trained {} trees on {} peppers of {a}, classified {} of {b} in {secs:.2} s",
            params.n_trees,
            train_set.len(),
            test_set.len()
        );
        let loo = if t.no_loo {
            None
        } else {
            let (p, s) = loo(&recs_b, v, t.test, t.opts)?;
            Some(SplitEvaluation::new("loo", v, &p, settings, s))
        };
        let result = VarietyTransfer {
            variety: v,
            train: a.clone(),
            test: b.clone(),
            loo,
            train_split: SplitEvaluation::new("train", v, &preds.train_split, settings, secs),
            validation_split: SplitEvaluation::new(
                "validation",
                v,
                &preds.validation_split,
                settings,
                secs,
            ),
        };
        println!("\n{}", transfer::comparison_table(&result));
        out.push(result);
    }
    println!(
        "total transfer evaluation time {:.2} s on {} threads",
        t0.elapsed().as_secs_f64(),
        t.opts.threads
    );
    if let Some(path) = t.json {
        write_json(
            path,
            &TransferReport {
                schema: transfer::TRANSFER_SCHEMA,
                varieties: out,
            },
        )?;
    }
    Ok(())
}
