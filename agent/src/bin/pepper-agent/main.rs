//! The `pepper-agent` program. One module per command (its arguments and
//! what it does, over the library); what several share is in [`options`].

mod bench;
mod check;
mod cloud;
mod features;
mod offline;
mod options;
mod record;
mod run;

use anyhow::Result;
use clap::{Parser, Subcommand};
use pepper_agent::demo::{DemoOptions, demo};

#[derive(Parser)]
#[command(
    name = "pepper-agent",
    version,
    about = "Perception agent of a sweet-pepper harvesting robot"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Voxel-grid a PLY cloud and remove outliers; write the filtered cloud.
    Cloud(cloud::Args),
    /// Print the 12 colour features, the five box entropies and the chosen
    /// next viewpoint of a PLY cloud as JSON. The cloud is taken to be in the
    /// initial camera's frame (x right, y down, z forward).
    Features(features::Args),
    /// Serve the arm controller: classify each pepper it presents, take an
    /// extra viewpoint when eq. 1 says it pays, answer a verdict, and append
    /// one JSON line per pepper to the decision log.
    Run(run::Args),
    /// Record a labelled dataset from the board's camera and arm: for each
    /// pepper the controller presents, take viewpoint 0, move through
    /// viewpoints 1..=5, and save the six views in the dataset format.
    /// Stops when every shot of the labels file is recorded.
    Record(record::Args),
    /// Classify the peppers of a dataset folder as `run` would (viewpoint 0,
    /// eq. 1, the chosen view if it pays), without arm or link; print one
    /// JSON line per pepper.
    Offline(offline::Args),
    /// The installer's first command: load and validate board and model,
    /// open the camera and the link without moving the arm, run one frame
    /// (captured, or synthetic with --synthetic) through the whole pipeline;
    /// one PASS/FAIL line per check, exit status 1 on any failure.
    Check(check::Args),
    /// The simulated board end to end: train a model if none is given, start
    /// the emulated arm (`pepper-sim arm`) on a pty, classify N peppers, print
    /// every verdict and the summary.
    Demo(DemoOptions),
    /// Time each stage of the agent (segmentation, back-projection and voxel
    /// grid, outlier removal, features, PCA + forest, entropies, decision, and
    /// a merged six-view cloud) on the viewpoint-0 frames of a dataset, one
    /// thread, decoding excluded; print median and p95 per stage.
    Bench(bench::Args),
}

impl Command {
    fn run(self) -> Result<()> {
        match self {
            Command::Cloud(a) => cloud::run(a),
            Command::Features(a) => features::run(a),
            Command::Run(a) => run::run(a),
            Command::Record(a) => record::run(a),
            Command::Offline(a) => offline::run(a),
            Command::Check(a) => check::run(a),
            Command::Demo(opts) => {
                options::init_tracing("warn");
                options::runtime()?
                    .block_on(async { demo(opts, options::shutdown_signal()).await })?;
                Ok(())
            }
            Command::Bench(a) => bench::run(a),
        }
    }
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let worker = std::thread::Builder::new()
        .name("pepper-agent".into())
        .stack_size(options::STACK_BYTES)
        .spawn(move || cli.command.run());
    let result = match worker {
        Ok(handle) => handle
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the command panicked"))),
        Err(e) => Err(anyhow::anyhow!("cannot start the worker thread: {e}")),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "pepper-agent: {}",
                pepper_formats::error_report::one_line(e.chain())
            );
            std::process::ExitCode::FAILURE
        }
    }
}
