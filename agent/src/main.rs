//! The `pepper-agent` command-line program.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use pepper_agent::features::{self, FEATURE_NAMES};
use pepper_agent::outlier::OutlierParams;
use pepper_agent::pipeline::{AGENT_VOXELS, CloudPipeline, VOXEL_SIZE_M};
use pepper_agent::{ply, viewpoint};
use std::path::{Path, PathBuf};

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

#[derive(clap::Args)]
struct FilterArgs {
    /// Voxel size, metres.
    #[arg(long, default_value_t = VOXEL_SIZE_M)]
    voxel: f32,
    /// Neighbours of the statistical outlier filter (the point itself included).
    #[arg(long = "sor-k", default_value_t = 50)]
    sor_k: usize,
    /// Standard deviations above the mean distance that the filter keeps.
    #[arg(long = "sor-std", default_value_t = 1.0)]
    sor_std: f64,
}

#[derive(Subcommand)]
enum Command {
    /// Voxel-grid a PLY cloud and remove outliers; write the filtered cloud.
    Cloud {
        /// Input PLY (x y z in metres, red green blue as uchar).
        #[arg(long = "in")]
        input: PathBuf,
        /// Output PLY.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        filter: FilterArgs,
        /// Write ASCII instead of binary little-endian.
        #[arg(long)]
        ascii: bool,
    },
    /// Print the 12 colour features, the five box entropies and the chosen
    /// next viewpoint of a PLY cloud as JSON. The cloud is taken to be in the
    /// initial camera's frame (x right, y down, z forward).
    Features {
        /// Input PLY.
        #[arg(long = "in")]
        input: PathBuf,
        #[command(flatten)]
        filter: FilterArgs,
        /// The cloud is already filtered: skip voxel grid and outlier removal.
        #[arg(long)]
        no_filter: bool,
    },
}

fn pipeline(input: &Path, f: &FilterArgs) -> Result<Box<CloudPipeline<AGENT_VOXELS>>> {
    let points = ply::read(input)?;
    let params = OutlierParams {
        k: f.sor_k,
        std_ratio: f.sor_std,
    };
    let mut p = Box::new(
        CloudPipeline::<AGENT_VOXELS>::new(f.voxel, params).context("bad filter settings")?,
    );
    for q in points {
        p.add_point(q)
            .with_context(|| format!("{}", input.display()))?;
    }
    p.filter().with_context(|| format!("{}", input.display()))?;
    Ok(p)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Cloud {
            input,
            out,
            filter,
            ascii,
        } => {
            let p = pipeline(&input, &filter)?;
            ply::write(&out, p.filtered(), ascii)?;
            eprintln!(
                "{}: {} voxels, {} kept after outlier removal -> {}",
                input.display(),
                p.voxels().len(),
                p.filtered().len(),
                out.display()
            );
        }
        Command::Features {
            input,
            filter,
            no_filter,
        } => {
            let (points, pipe);
            let cloud = if no_filter {
                points = ply::read(&input)?;
                &points[..]
            } else {
                pipe = pipeline(&input, &filter)?;
                pipe.filtered()
            };
            let f = features::compute(cloud).with_context(|| format!("{}", input.display()))?;
            let e = viewpoint::box_entropies(cloud, &nalgebra::Isometry3::identity());
            let mut obj = serde_json::Map::new();
            for (name, v) in FEATURE_NAMES.iter().zip(f) {
                obj.insert(name.to_string(), serde_json::json!(v));
            }
            obj.insert("points".into(), serde_json::json!(cloud.len()));
            obj.insert("box_entropies".into(), serde_json::json!(e));
            obj.insert(
                "next_viewpoint".into(),
                serde_json::json!(viewpoint::next_best(&e)),
            );
            println!(
                "{}",
                serde_json::to_string_pretty(&serde_json::Value::Object(obj))?
            );
        }
    }
    Ok(())
}

/// Stack of the thread that runs the command. The fixed-capacity pipelines
/// are megabytes large and debug builds construct them on the stack before
/// boxing them (as rustc does for its own deep recursion, we run on a thread
/// with a stack that fits).
const STACK_BYTES: usize = 64 << 20;

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let worker = std::thread::Builder::new()
        .name("pepper-agent".into())
        .stack_size(STACK_BYTES)
        .spawn(move || run(cli));
    let result = match worker {
        Ok(handle) => handle
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the command panicked"))),
        Err(e) => Err(anyhow::anyhow!("cannot start the worker thread: {e}")),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pepper-agent: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
