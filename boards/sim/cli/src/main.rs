//! The `pepper-sim` program: write simulated datasets and preview sheets.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use pepper_formats::VarietyChoice;
use pepper_formats::dataset::Subset;
use pepper_formats::dataset::{DatasetSource, write_rgb8};
use pepper_formats::safe_write::{FileKind, ForceArg};
use pepper_sim::preview::{
    contact_sheet, depth_false_colour, labels_overlay, mask_overlay, side_by_side,
};
use pepper_sim::rig::profile_or_default;
use pepper_sim::{Rig, SimDataset, SimParams, SimScene, quality, write_dataset};
use pepper_sim_cli::arm::target;

#[derive(Parser)]
#[command(
    name = "pepper-sim",
    about = "Simulated pepper lab and greenhouse: datasets and previews"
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
    /// The scene [default: lab; `preview` without it shows both side by side].
    #[arg(long, value_enum)]
    scene: Option<SceneArg>,
}

/// `--scene` values.
#[derive(Clone, Copy, clap::ValueEnum)]
enum SceneArg {
    /// The paper's lab (`sim:SEED`).
    Lab,
    /// A glasshouse row (`sim-greenhouse:SEED`).
    Greenhouse,
}

impl From<SceneArg> for SimScene {
    fn from(s: SceneArg) -> Self {
        match s {
            SceneArg::Lab => SimScene::Lab,
            SceneArg::Greenhouse => SimScene::Greenhouse,
        }
    }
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
    /// Write a contact sheet (one pepper per variety and class; without
    /// `--scene`, the lab and the greenhouse side by side).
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
    /// Write full-resolution pictures (colour, false-colour depth, mask or
    /// labels) of one shot.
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
    /// In the greenhouse each shot's pepper is named as the emulated arm
    /// names it (its true centre plus the detector's error,
    /// `--target-sigma-m`) unless `--no-target`; in the lab, whose one pepper
    /// the agent finds without a name, only with `--named`. With a greenhouse
    /// truth, one line per occlusion band (IoU median and 10th percentile,
    /// wrong-pepper and miss rates) comes first.
    Iou {
        /// At most this many shots of each variety, class and split (at least 1).
        #[arg(long, default_value_t = 4, value_parser = pepper_formats::ranges::at_least_one)]
        per_class: usize,
        /// Name no target: segmentation takes the pepper nearest the optical
        /// axis (what an agent without a target, or a revision-1 Classify, does).
        #[arg(long, conflicts_with_all = ["target_sigma_m", "target_seed", "named"])]
        no_target: bool,
        /// Name the target in the lab scene too (the greenhouse's default).
        #[arg(long)]
        named: bool,
        /// Standard deviation of the named target's error on each base-frame
        /// axis, metres, 0..=0.1 (as `pepper-sim arm --target-sigma-m`).
        #[arg(long, default_value_t = target::DEFAULT_SIGMA_M, value_parser = target::sigma_m)]
        target_sigma_m: f64,
        /// Seed of the target errors (as `pepper-sim arm --target-seed`).
        #[arg(long, default_value_t = 1)]
        target_seed: u64,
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
    open_in(c, c.scene.map_or(SimScene::Lab, SimScene::from))
}

fn open_in(c: &Common, scene: SimScene) -> Result<SimDataset> {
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
    Ok(SimDataset::new_in(scene, c.seed, variety, params, rig))
}

/// The target `pepper-sim arm` would name for `shot` (the dataset's true
/// centre plus the detector's error); `None` with `no_target` or when the
/// dataset knows no centre.
fn named_target(
    source: &dyn DatasetSource,
    detector: &target::Detector,
    shot: &pepper_formats::dataset::ShotLabel,
    no_target: bool,
) -> Result<Option<[f32; 3]>> {
    if no_target {
        return Ok(None);
    }
    let Some(truth) = source
        .target_centre(shot)
        .with_context(|| format!("the true centre of pepper {}", shot.pepper_id))?
    else {
        return Ok(None);
    };
    let e = detector.error(shot);
    Ok(Some(std::array::from_fn(|i| {
        (f64::from(truth[i]) + e[i]) as f32
    })))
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
        Command::Iou {
            per_class,
            no_target,
            named,
            target_sigma_m,
            target_seed,
            common,
        } => {
            let lab = matches!(
                common.scene.map_or(SimScene::Lab, SimScene::from),
                SimScene::Lab
            );
            let no_target = no_target || (lab && !named);
            let ds = open(&common)?;
            let board = profile_or_default(common.board.as_deref())?;
            let shots = Subset::first_per_class(&ds, per_class);
            let t0 = Instant::now();
            let detector = target::Detector {
                sigma_m: target_sigma_m,
                seed: target_seed,
            };
            let targets = shots
                .labels()
                .iter()
                .map(|shot| named_target(&shots, &detector, shot, no_target))
                .collect::<Result<Vec<_>>>()?;
            let ious = quality::segmentation_iou_named(&shots, &board, shots.labels(), &targets)?;
            for b in quality::bands(&ious).iter().filter(|b| b.views > 0) {
                println!(
                    "  occlusion {:>2}-{:<2} %: {:4} views, IoU median {:.3}, p10 {:.3}, wrong pepper {:.1} %, missed {:.1} %",
                    (b.range.0 * 100.0).round(),
                    (b.range.1 * 100.0).round(),
                    b.views,
                    b.median,
                    b.p10,
                    100.0 * b.wrong_pepper,
                    100.0 * b.missed
                );
            }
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
            let sheet = match common.scene {
                Some(scene) => contact_sheet(&open_in(&common, scene.into())?)?,
                None => side_by_side(
                    &open_in(&common, SimScene::Lab)?,
                    &open_in(&common, SimScene::Greenhouse)?,
                )?,
            };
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
                    "no shot of pepper {pepper} repetition {repetition:?} in {}",
                    ds.describe()
                );
            };
            let name =
                |viewpoint: u8, s: &str| out.join(format!("p{pepper}_view{viewpoint}_{s}.png"));
            // Every picture's path (labels: greenhouse shots), before any is rendered.
            for viewpoint in 0..pepper_formats::dataset::VIEWPOINTS {
                for s in ["color", "depth", "mask", "labels"] {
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
                if let Some(t) = &v.truth {
                    write_rgb8(&name("labels"), w, h, &labels_overlay(&v))?;
                    eprintln!(
                        "  view {}: visible fraction {:.3} ({} of {} px), neighbours {:?}, drawn occlusion {:.3}",
                        v.viewpoint,
                        t.visible_fraction,
                        t.target_pixels,
                        t.silhouette_pixels,
                        t.neighbour_classes,
                        t.occlusion_drawn
                    );
                }
            }
            eprintln!(
                "pepper {pepper}: {} class {}, coloured fraction {:.3}",
                label.variety, label.class, label.coloured_fraction
            );
        }
    }
    Ok(())
}
