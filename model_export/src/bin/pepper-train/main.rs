//! The `pepper-train` program: trains, exports, inspects and evaluates
//! models. One module per command (its arguments and what it does); what
//! several share is in [`options`].

mod evaluate;
mod features;
mod inspect;
mod options;
mod pool;
mod repeatability;
mod sensitivity;
mod synth;
mod train;
mod transfer;

use anyhow::Result;
use clap::{Parser, Subcommand};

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

#[derive(Subcommand)]
enum Cmd {
    /// Train on all main-dataset peppers of a variety and write a .pcm model.
    Train(train::Args),
    /// Leave-one-out evaluation: Tables 3 and 4.
    Evaluate(evaluate::Args),
    /// Print a model file's contents and size.
    Inspect(inspect::Args),
    /// Write the per-pepper feature CSV.
    Features(features::Args),
    /// Sweep c_pepper and c_robot: Figures 8 and 9 (PNG, SVG, CSV, JSON).
    Sensitivity(sensitivity::Args),
    /// CCF and MCA on the repeatability records: Table 5.
    Repeatability(repeatability::Args),
    /// Pool evaluation JSONs (several seeds or datasets): pooled tables per
    /// variety and the paired comparison learned vs dynamic (sign test).
    Pool(pool::Args),
    /// Write a synthetic feature CSV (paper-sized, NOT real data) for dry runs.
    Synth(synth::Args),
}

impl Cmd {
    /// The worker threads the command asks for (1 for those that train nothing).
    fn threads(&self) -> usize {
        match self {
            Cmd::Train(a) => a.opts.threads,
            Cmd::Evaluate(a) => a.opts.threads,
            Cmd::Sensitivity(a) => a.opts.threads,
            Cmd::Repeatability(a) => a.opts.threads,
            Cmd::Inspect(_) | Cmd::Features(_) | Cmd::Pool(_) | Cmd::Synth(_) => 1,
        }
    }

    fn run(self) -> Result<()> {
        match self {
            Cmd::Train(a) => train::run(a),
            Cmd::Evaluate(a) => evaluate::run(a),
            Cmd::Inspect(a) => inspect::run(a),
            Cmd::Features(a) => features::run(a),
            Cmd::Sensitivity(a) => sensitivity::run(a),
            Cmd::Repeatability(a) => repeatability::run(a),
            Cmd::Pool(a) => pool::run(a),
            Cmd::Synth(a) => synth::run(a),
        }
    }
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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cli.cmd.threads().max(1))
        .build()?;
    pool.install(|| cli.cmd.run())
}
