//! `pepper-train sensitivity`: sweeps `c_pepper` and `c_robot` (Figures 8 and 9: PNG, SVG, CSV, JSON).

use crate::options::{CacheOpts, ForceArg, Needed, Source, TrainOpts, load, loo, write_json};
use anyhow::{Context, Result};
use model_export::report;
use model_export::sensitivity::{self, Sweep};
use pepper_formats::VarietyChoice;
use pepper_formats::safe_write::FileKind;
use std::path::PathBuf;

/// The arguments of `pepper-train sensitivity`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub source: Source,
    #[command(flatten)]
    pub cache: CacheOpts,
    #[arg(long, value_enum, default_value = "both")]
    pub variety: VarietyChoice,
    /// Directory for the figures and CSVs.
    #[arg(long, default_value = ".")]
    pub out_dir: PathBuf,
    /// Write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub opts: TrainOpts,
    /// `--force`: may replace a file of another kind.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Runs `pepper-train sensitivity`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        cache,
        variety,
        out_dir,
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
    let guard = force.on(source.guard(opts.board.as_deref()));
    guard.check_dir(&out_dir)?;
    // Every figure's files, before any work.
    for v in variety.varieties() {
        for fig in ["figure8", "figure9"] {
            let stem = out_dir.join(format!("{fig}_{v}"));
            for (ext, kind) in [
                ("png", FileKind::Png),
                ("svg", FileKind::Svg),
                ("csv", FileKind::Csv),
            ] {
                guard.check_as(&stem.with_extension(ext), kind)?;
            }
        }
    }
    let recs = load(
        &source,
        &cache,
        opts.board.as_deref(),
        Needed::of(variety.varieties(), false),
    )?;
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut out = Vec::new();
    for v in variety.varieties() {
        let (preds, _) = loo(&recs, v, &source, &opts)?;
        let learned = preds.iter().all(|p| p.policy.is_some()) && !preds.is_empty();
        let settings = opts.settings(v, learned)?;
        let mt = settings.move_times_s;
        let cp = sensitivity::sweep(
            &preds,
            Sweep::CPepper,
            &sensitivity::grid(Sweep::CPepper),
            settings.costs,
            &mt,
        );
        let cr = sensitivity::sweep(
            &preds,
            Sweep::CRobot,
            &sensitivity::grid(Sweep::CRobot),
            settings.costs,
            &mt,
        );
        for (which, pts, fig) in [
            (Sweep::CPepper, &cp, "figure8"),
            (Sweep::CRobot, &cr, "figure9"),
        ] {
            let stem = out_dir.join(format!("{fig}_{v}"));
            sensitivity::plot(&stem, v, which, pts)?;
            sensitivity::write_csv(&stem.with_extension("csv"), v, which, pts)?;
            println!("wrote {}.{{png,svg,csv}}", stem.display());
        }
        println!(
            "{}",
            report::sweep_table(
                &format!(
                    "{v}: c_pepper sweep (c_robot {:.2e})",
                    settings.costs.c_robot
                ),
                &cp
            )
        );
        println!(
            "{}",
            report::sweep_table(
                &format!("{v}: c_robot sweep (c_pepper {})", settings.costs.c_pepper),
                &cr
            )
        );
        out.push(report::VarietySensitivity {
            variety: v,
            settings,
            c_pepper_sweep: cp,
            c_robot_sweep: cr,
        });
    }
    if let Some(path) = json {
        write_json(
            &path,
            &report::SensitivityReport {
                schema: report::SENSITIVITY_SCHEMA,
                varieties: out,
            },
        )?;
    }
    Ok(())
}
