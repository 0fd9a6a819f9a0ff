//! `pepper-agent features`: the 12 colour features, the five box entropies and the next viewpoint of a PLY cloud, as JSON.

use crate::cloud::{FilterArgs, pipeline};
use anyhow::{Context, Result};
use pepper_core::features::{self, FEATURE_NAMES};
use pepper_core::viewpoint;
use pepper_formats::ply;
use std::path::PathBuf;

/// The arguments of `pepper-agent features`.
#[derive(clap::Args)]
pub struct Args {
    /// Input PLY.
    #[arg(long = "in")]
    pub input: PathBuf,
    #[command(flatten)]
    pub filter: FilterArgs,
    /// The cloud is already filtered: skip voxel grid and outlier removal.
    #[arg(long)]
    pub no_filter: bool,
}

/// Runs `pepper-agent features`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        input,
        filter,
        no_filter,
    } = args;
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
        serde_json::json!(pepper_core::policy::paper::next_best(&e)),
    );
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::Value::Object(obj))?
    );
    Ok(())
}
