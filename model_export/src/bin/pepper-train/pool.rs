//! `pepper-train pool`: pools evaluation or transfer JSONs (several seeds or datasets) into tables per variety and the paired comparison of the learned policy with the paper's rule.

use crate::options::{ForceArg, write_json};
use anyhow::{Context, Result};
use model_export::pool;
use pepper_formats::safe_write::{FileKind, Guard};
use std::path::PathBuf;

/// The arguments of `pepper-train pool`.
#[derive(clap::Args)]
pub struct Args {
    /// Evaluation JSONs written by `evaluate --json`.
    #[arg(required = true)]
    pub jsons: Vec<PathBuf>,
    /// Write the pooled JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Of a transfer report (`evaluate --train A --test B --json`), the set
    /// pooled: B's train split, its validation split, or leave-one-out on B.
    #[arg(long, value_enum, default_value = "train")]
    pub split: pool::TransferSplit,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-train pool`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        jsons,
        json,
        split,
        force,
    } = args;
    let guard = force.on(jsons.iter().fold(Guard::new(), |g, j| g.input(j)));
    if let Some(out) = &json {
        guard.check_as(out, FileKind::Json)?;
    }
    let mut inputs = Vec::new();
    for p in &jsons {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", p.display()))?;
        inputs.push((p.display().to_string(), v));
    }
    let pooled = pool::pool(&inputs, split)?;
    println!("{}", pool::table(&pooled));
    if let Some(path) = json {
        write_json(&path, &pooled)?;
    }
    Ok(())
}
