//! The `pepper-sim` program: write simulated datasets and preview sheets.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use pepper_formats::VarietyChoice;
use pepper_formats::dataset::Subset;
use pepper_formats::dataset::{DatasetSource, write_rgb8};
use pepper_formats::safe_write::{FileKind, ForceArg};
use pepper_sim::preview::{contact_sheet, depth_false_colour, mask_overlay};
use pepper_sim::rig::profile_or_default;
use pepper_sim::{Rig, SimDataset, SimParams, quality, write_dataset};

#[derive(Parser)]
#[command(
    name = "pepper-sim",
    about = "Simulated pepper lab: datasets and previews"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args)]
struct Common {
    /// Dataset seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Board profile with the camera intrinsics and viewpoints [default:
    /// boards/sim.toml, or the copy built into the program when that file is
    /// not in the current directory].
    #[arg(long)]
    board: Option<PathBuf>,
    /// TOML file overriding simulation parameters (`[difficulty]`, `[physical]`).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Which varieties.
    #[arg(long, value_enum, default_value = "both")]
    variety: VarietyChoice,
}

#[derive(Subcommand)]
enum Command {
    /// Emulate the arm controller on a serial port (or a pty it creates).
    Arm(pepper_sim_cli::arm::cli::ArmArgs),
    /// Write the paper's dataset (139 peppers plus the repeatability set).
    Dataset {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        common: Common,
    },
    /// Write a contact sheet (one pepper per variety and class).
    Preview {
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        common: Common,
        /// `--force`: may replace a file of another kind.
        #[command(flatten)]
        force: ForceArg,
    },
    /// Write full-resolution pictures (colour, false-colour depth, mask) of one shot.
    Frames {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Pepper id.
        #[arg(long)]
        pepper: u32,
        /// Repetition (repeatability set) instead of the main shot.
        #[arg(long)]
        repetition: Option<u8>,
        #[command(flatten)]
        common: Common,
        /// `--force`: the pictures may replace files of another kind.
        #[command(flatten)]
        force: ForceArg,
    },
    /// Measure the agent's segmentation against the ground-truth masks (IoU).
    Iou {
        /// At most this many shots of each variety, class and split (at least 1).
        #[arg(long, default_value_t = 4, value_parser = pepper_formats::ranges::at_least_one)]
        per_class: usize,
        #[command(flatten)]
        common: Common,
    },
}

impl Common {
    /// The inputs that outputs must not overwrite.
    fn guard(&self) -> pepper_formats::safe_write::Guard {
        pepper_formats::safe_write::Guard::new()
            .input_opt(self.board.as_deref())
            .input_opt(self.params.as_deref())
    }
}

fn open(c: &Common) -> Result<SimDataset> {
    let rig = Rig::from_profile(&profile_or_default(c.board.as_deref())?);
    let params = match &c.params {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            SimParams::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => SimParams::default(),
    };
    let variety = c.variety.only();
    Ok(SimDataset::new(c.seed, variety, params, rig))
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "pepper-sim: {}",
                pepper_formats::error_report::one_line(e.chain())
            );
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Arm(args) => pepper_sim_cli::arm::cli::run(args)?,
        Command::Iou { per_class, common } => {
            let ds = open(&common)?;
            let board = profile_or_default(common.board.as_deref())?;
            let shots = Subset::first_per_class(&ds, per_class);
            let t0 = Instant::now();
            let ious = quality::segmentation_iou(&shots, &board, shots.labels())?;
            let q = |x| quality::quantile(&ious, x);
            println!(
                "segmentation IoU over {} views of {} shots: median {:.3}, p10 {:.3}, p90 {:.3}, min {:.3} ({:.1} s)",
                ious.len(),
                shots.labels().len(),
                q(0.5),
                q(0.1),
                q(0.9),
                q(0.0),
                t0.elapsed().as_secs_f64()
            );
            for v in 0..6u8 {
                let of: Vec<_> = ious.iter().filter(|x| x.viewpoint == v).copied().collect();
                println!("  viewpoint {v}: median {:.3}", quality::quantile(&of, 0.5));
            }
        }
        Command::Dataset { out, common } => {
            let start = Instant::now();
            let ds = open(&common)?;
            write_dataset(&ds, &out, true)?;
            let shots = ds.labels().len();
            eprintln!(
                "wrote {} shots ({} views) to {} in {:.1} s",
                shots,
                shots * 6,
                out.display(),
                start.elapsed().as_secs_f64()
            );
        }
        Command::Preview { out, common, force } => {
            force.on(common.guard()).check_as(&out, FileKind::Png)?;
            let ds = open(&common)?;
            let sheet = contact_sheet(&ds)?;
            write_rgb8(&out, sheet.width as u32, sheet.height as u32, &sheet.rgb)?;
            eprintln!("wrote {}", out.display());
        }
        Command::Frames {
            out,
            pepper,
            repetition,
            common,
            force,
        } => {
            let guard = force.on(common.guard());
            guard.check_dir(&out)?;
            let ds = open(&common)?;
            let Some(label) = ds
                .labels()
                .iter()
                .find(|l| l.pepper_id == pepper && l.repetition == repetition)
                .copied()
            else {
                bail!(
                    "no shot of pepper {pepper} repetition {repetition:?} in sim:{}",
                    common.seed
                );
            };
            let name =
                |viewpoint: u8, s: &str| out.join(format!("p{pepper}_view{viewpoint}_{s}.png"));
            // Every picture's path, before any is rendered.
            for viewpoint in 0..pepper_formats::dataset::VIEWPOINTS {
                for s in ["color", "depth", "mask"] {
                    guard.check_as(&name(viewpoint, s), FileKind::Png)?;
                }
            }
            std::fs::create_dir_all(&out)?;
            for v in ds.load_shot(&label)? {
                let (w, h) = (v.width, v.height);
                let name = |s: &str| name(v.viewpoint, s);
                write_rgb8(&name("color"), w, h, &v.rgb)?;
                write_rgb8(&name("depth"), w, h, &depth_false_colour(&v))?;
                write_rgb8(&name("mask"), w, h, &mask_overlay(&v))?;
            }
            eprintln!(
                "pepper {pepper}: {} class {}, coloured fraction {:.3}",
                label.variety, label.class, label.coloured_fraction
            );
        }
    }
    Ok(())
}
