//! `pepper-agent cloud`: voxel-grids a PLY cloud, removes outliers and writes the filtered cloud.

use anyhow::{Context, Result};
use pepper_core::cloud::{AGENT_VOXELS, PepperCloud, VOXEL_SIZE_M};
use pepper_core::outlier::OutlierParams;
use pepper_formats::ply;
use pepper_formats::safe_write::{FileKind, ForceArg, Guard};
use std::path::{Path, PathBuf};

/// The arguments of `pepper-agent cloud`.
#[derive(clap::Args)]
pub struct Args {
    /// Input PLY (x y z in metres, red green blue as uchar).
    #[arg(long = "in")]
    pub input: PathBuf,
    /// Output PLY.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub filter: FilterArgs,
    /// Write ASCII instead of binary little-endian.
    #[arg(long)]
    pub ascii: bool,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-agent cloud`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        input,
        out,
        filter,
        ascii,
        force,
    } = args;
    force
        .on(Guard::new().input(&input))
        .check_as(&out, FileKind::Ply)?;
    let p = pipeline(&input, &filter)?;
    ply::write(&out, p.filtered(), ascii)?;
    eprintln!(
        "{}: {} voxels, {} kept after outlier removal -> {}",
        input.display(),
        p.voxels().len(),
        p.filtered().len(),
        out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
/// The voxel grid and the outlier filter of `cloud` and `features`.
pub struct FilterArgs {
    /// Voxel size, metres.
    #[arg(long, default_value_t = VOXEL_SIZE_M)]
    pub voxel: f32,
    /// Neighbours of the statistical outlier filter (the point itself included).
    #[arg(long = "sor-k", default_value_t = 50)]
    pub sor_k: usize,
    /// Standard deviations above the mean distance that the filter keeps.
    #[arg(long = "sor-std", default_value_t = 1.0)]
    pub sor_std: f64,
}

/// The cloud of `input`, voxel-gridded and filtered.
pub fn pipeline(input: &Path, f: &FilterArgs) -> Result<Box<PepperCloud<AGENT_VOXELS>>> {
    let points = ply::read(input)?;
    let params = OutlierParams {
        k: f.sor_k,
        std_ratio: f.sor_std,
    };
    let mut p =
        Box::new(PepperCloud::<AGENT_VOXELS>::new(f.voxel, params).context("bad filter settings")?);
    for q in points {
        p.add_point(q)
            .with_context(|| format!("{}", input.display()))?;
    }
    p.filter().with_context(|| format!("{}", input.display()))?;
    Ok(p)
}
