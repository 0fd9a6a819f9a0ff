//! `pepper-agent bench`: per-stage timing of the agent's perception and
//! decision on real dataset views (issue 13).
//!
//! The views are decoded before any clock runs (PNG decoding is not the
//! agent's work on the robot: the camera hands it raw buffers). Everything
//! runs on the calling thread, over buffers allocated once. One warm-up pass
//! over all frames, then [`BenchOptions::rounds`] timed passes; each stage's
//! median and 95th percentile are over every (round, frame) sample.
//!
//! Stages, in the agent's order for viewpoint 0 ([`STAGES`]):
//! segmentation; back-projection into the voxel grid; outlier removal; the
//! 12 features; PCA + forest vote; the five box entropies; the decision
//! (the board's rule: eq. 1, or the learned policy with its colour
//! statistics); and their
//! sum, frame to verdict. `merged_six_views` is the cost of a pepper's merged
//! cloud of all six views from their masks (back-projection of six views,
//! outlier removal, features and vote), measured on the first
//! [`MERGED_SHOTS`] shots. On the same shots, with the board's
//! `[registration]` parameters but always turned on (so its cost is on the
//! table whatever the board's default): `registration_reference`, viewpoint
//! 0's filtered cloud made the reference (its normals), once per pepper, and
//! `registration_view`, one later view sampled and fitted to it (per view).
//! On the viewpoint-0 frames, what a candidate view would reveal
//! ([`pepper_core::reveal`], issue 23): `reveal_fit`, the shape fitted to
//! the filtered cloud with its seen cells and the frame's other depth
//! inserted as occluders (once per frame), and `reveal_candidate`, one
//! candidate camera's reveal (per candidate: five samples a frame, the
//! board's viewpoints 1..=5 around the fitted centre). The Markdown ends
//! with their ratios to `frame_to_verdict` of the same run and what the
//! estimate found ([`RevealStats`]: fit quality, occluders, shares).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::setup::Setup;
use pepper_core::camera::{DepthCamera, RayTable, RgbdView};
use pepper_core::cloud::{AGENT_VOXELS, PepperCloud};
use pepper_core::policy::learned::colour;
use pepper_core::policy::{Observation, ViewZeroSeen};
use pepper_core::registration::{Registrar, RegistrationParams};
use pepper_core::reveal::RevealEstimator;
use pepper_core::segment::segment;
use pepper_core::viewpoint::{CANDIDATES, camera_pose};
use pepper_formats::buffers::ScratchBuffers;
use pepper_formats::dataset::{DatasetSource, DatasetSpec, FolderDataset, VIEWPOINTS, View};

/// Stage names, in the order they run and are reported.
pub const STAGES: [&str; 13] = [
    "segmentation",
    "backprojection_voxel",
    "outlier_removal",
    "features",
    "pca_forest",
    "entropies",
    "decision",
    "frame_to_verdict",
    "merged_six_views",
    "registration_reference",
    "registration_view",
    "reveal_fit",
    "reveal_candidate",
];
/// Shots whose six views are loaded for the `merged_six_views` stage.
pub const MERGED_SHOTS: usize = 10;
/// Largest `--views` accepted (decoded frames are held in memory: 1.5 MB
/// each at 640x480).
pub const MAX_VIEWS: usize = 1000;

/// What to benchmark.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Board profile.
    pub board: PathBuf,
    /// Model file.
    pub model: PathBuf,
    /// Dataset folder or `sim:SEED`.
    pub dataset: DatasetSpec,
    /// Viewpoint-0 frames to time (the first main-dataset shots of the
    /// model's variety), `1..=MAX_VIEWS`.
    pub views: usize,
    /// Timed passes over the frames after the warm-up, `>= 1`.
    pub rounds: usize,
}

/// Median and 95th percentile of one stage.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageTiming {
    /// Stage name (one of [`STAGES`]).
    pub stage: &'static str,
    /// Samples.
    pub samples: usize,
    /// Median, milliseconds.
    pub median_ms: f64,
    /// 95th percentile (nearest rank), milliseconds.
    pub p95_ms: f64,
}

/// The bench's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// The dataset (folder or `sim:SEED`).
    pub dataset: String,
    /// The model file.
    pub model: String,
    /// Trees in the forest.
    pub trees: usize,
    /// Viewpoint-0 frames timed.
    pub frames: usize,
    /// Timed passes.
    pub rounds: usize,
    /// Mean pepper pixels per frame (what segmentation found).
    pub mean_pepper_pixels: f64,
    /// Per stage, in [`STAGES`] order.
    pub stages: Vec<StageTiming>,
    /// What the reveal stages found on the timed frames (`None` when no
    /// shape was fitted).
    pub reveal: Option<RevealStats>,
}

/// What the reveal estimate found on the bench's frames (the timed
/// passes' last round): how much there was to hide the target and how
/// well the shape fitted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RevealStats {
    /// Frames with a fitted shape.
    pub frames: usize,
    /// Mean RMS radial distance of the filtered points to the shape, mm.
    pub mean_fit_rms_mm: f64,
    /// Mean share of the points within 5 mm of the shape.
    pub mean_fit_within: f64,
    /// Mean occluder voxels (1 cm) inserted per frame.
    pub mean_occluder_voxels: f64,
    /// Mean reveal share per candidate.
    pub mean_share: f64,
    /// Of the unseen cells facing a candidate inside its image, the share
    /// hidden by occluders (over all frames and candidates).
    pub blocked_share: f64,
    /// Median distance of the fitted centre from the shot's true target
    /// centre (the dataset's `target_centre_m`), mm; `None` without truth.
    pub median_centre_error_mm: Option<f64>,
}

impl BenchReport {
    /// The timing of a stage by name.
    pub fn stage(&self, name: &str) -> Option<&StageTiming> {
        self.stages.iter().find(|s| s.stage == name)
    }

    /// A Markdown table (the per-stage tables of `docs/performance.md`).
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "{} viewpoint-0 frames of {} ({} rounds, {} trees, {:.0} pepper pixels a frame), one thread\n\n| stage | median | p95 |\n|---|---|---|\n",
            self.frames, self.dataset, self.rounds, self.trees, self.mean_pepper_pixels
        );
        for t in &self.stages {
            s.push_str(&format!(
                "| {} | {} | {} |\n",
                t.stage,
                fmt_ms(t.median_ms),
                fmt_ms(t.p95_ms)
            ));
        }
        if let (Some(fit), Some(one), Some(frame)) = (
            self.stage("reveal_fit"),
            self.stage("reveal_candidate"),
            self.stage("frame_to_verdict"),
        ) && frame.median_ms > 0.0
        {
            s.push_str(&format!(
                "\nreveal against frame to verdict (medians): fit {:.3} x, one candidate {:.3} x, fit and five candidates {:.3} x\n",
                fit.median_ms / frame.median_ms,
                one.median_ms / frame.median_ms,
                (fit.median_ms + 5.0 * one.median_ms) / frame.median_ms
            ));
        }
        if let Some(r) = &self.reveal {
            s.push_str(&format!(
                "reveal on {} frames: fit RMS {:.2} mm ({:.0}% of points within 5 mm), {:.0} occluder voxels a frame, mean share {:.3} a candidate, {:.0}% of the unseen facing cells hidden by occluders\n",
                r.frames,
                r.mean_fit_rms_mm,
                100.0 * r.mean_fit_within,
                r.mean_occluder_voxels,
                r.mean_share,
                100.0 * r.blocked_share
            ));
            if let Some(e) = r.median_centre_error_mm {
                s.push_str(&format!(
                    "fitted centre from the true target centre: median {e:.1} mm\n"
                ));
            }
        }
        s
    }
}

fn fmt_ms(ms: f64) -> String {
    if ms < 0.1 {
        format!("{:.1} us", ms * 1e3)
    } else {
        format!("{ms:.3} ms")
    }
}

/// Median and nearest-rank 95th percentile of samples (sorted in place).
fn summarise(stage: &'static str, samples: &mut [f64]) -> StageTiming {
    samples.sort_by(f64::total_cmp);
    let n = samples.len();
    let at = |q: f64| {
        if n == 0 {
            0.0
        } else {
            samples[((q * n as f64).ceil() as usize).clamp(1, n) - 1]
        }
    };
    let median = if n == 0 {
        0.0
    } else if n % 2 == 1 {
        samples[n / 2]
    } else {
        0.5 * (samples[n / 2 - 1] + samples[n / 2])
    };
    StageTiming {
        stage,
        samples: n,
        median_ms: median,
        p95_ms: at(0.95),
    }
}

/// A folder this run wrote, removed when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A dataset opened for the bench; a simulated one is rendered into a
/// temporary folder by the sibling `pepper-sim` program and removed after.
struct Opened {
    source: FolderDataset,
    _temp: Option<TempDir>,
}

fn open(spec: &DatasetSpec, variety: pepper_core::Variety) -> Result<Opened> {
    match spec {
        DatasetSpec::Folder(p) => Ok(Opened {
            source: FolderDataset::open(p)
                .with_context(|| format!("opening dataset {}", p.display()))?,
            _temp: None,
        }),
        DatasetSpec::Sim { seed, scene } => {
            let sim = crate::demo::sibling("pepper-sim")?;
            let dir =
                std::env::temp_dir().join(format!("pepper-bench-{}-{seed}", std::process::id()));
            if dir.exists() {
                bail!(
                    "{} exists already: remove it or pass a dataset folder",
                    dir.display()
                );
            }
            let temp = TempDir(dir.clone());
            let status = std::process::Command::new(&sim)
                .arg("dataset")
                .arg("--out")
                .arg(&dir)
                .arg("--seed")
                .arg(seed.to_string())
                .arg("--scene")
                .arg(scene.name())
                .arg("--variety")
                .arg(variety.name())
                .stdout(std::process::Stdio::null())
                .status()
                .with_context(|| format!("starting {}", sim.display()))?;
            if !status.success() {
                bail!(
                    "{} dataset --seed {seed} --scene {scene} failed: {status}",
                    sim.display()
                );
            }
            Ok(Opened {
                source: FolderDataset::open(&dir)
                    .with_context(|| format!("opening the rendered dataset {}", dir.display()))?,
                _temp: Some(temp),
            })
        }
    }
}

/// Working memory of one bench run, allocated once.
struct Work {
    cloud: Box<PepperCloud<AGENT_VOXELS>>,
    scratch: ScratchBuffers,
    mask: Vec<u8>,
    /// The per-pixel rays, built once per intrinsics as the agent does.
    rays: RayTable<Vec<[f32; 2]>>,
}

/// Runs the bench.
pub fn bench(opts: &BenchOptions) -> Result<BenchReport> {
    if !(1..=MAX_VIEWS).contains(&opts.views) {
        bail!("--views {}: expected 1..={MAX_VIEWS}", opts.views);
    }
    if opts.rounds == 0 {
        bail!("--rounds 0: expected at least 1");
    }
    let setup = Setup::load(&opts.board, &opts.model)?;
    let variety = setup.model.parts().variety;
    let params = setup.segment_params();
    let config = crate::classifier::ClassifierConfig::from_setup(&setup);
    let policy = setup.model.policy();
    let rule = config.decision(&setup.model, &policy, config.move_times)?;
    let opened = open(&opts.dataset, variety)?;
    let source = &opened.source;
    let shots: Vec<_> = source
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none() && l.variety == variety)
        .take(opts.views)
        .cloned()
        .collect();
    if shots.is_empty() {
        bail!(
            "dataset {} has no main-dataset shots of the model's variety ({})",
            source.describe(),
            variety.name()
        );
    }
    // Decoding happens here, before any clock runs.
    let frames: Vec<View> = shots
        .iter()
        .map(|s| source.load_view(s, 0))
        .collect::<Result<_, _>>()?;
    let merged: Vec<Vec<View>> = shots
        .iter()
        .take(MERGED_SHOTS)
        .map(|s| source.load_shot(s))
        .collect::<Result<_, _>>()?;
    // The true target centres, where the dataset records them (the
    // reveal's fit is compared with them).
    let truths: Vec<Option<[f32; 3]>> = shots
        .iter()
        .map(|s| source.target_centre(s))
        .collect::<Result<_, _>>()?;
    let (w, h) = (frames[0].width, frames[0].height);
    if frames
        .iter()
        .chain(merged.iter().flatten())
        .any(|v| v.width != w || v.height != h)
    {
        bail!("dataset {}: views of different sizes", source.describe());
    }
    let mut work = Work {
        cloud: Box::new(PepperCloud::paper()),
        scratch: ScratchBuffers::new(w, h)?,
        mask: vec![0; (w as usize) * (h as usize)],
        rays: RayTable::new(vec![[0.0; 2]; (w as usize) * (h as usize)]),
    };
    let mut registrar = Box::new(Registrar::<AGENT_VOXELS>::new());
    let registration = RegistrationParams {
        enabled: true,
        ..config.registration
    };
    let model = setup.model.model();
    let cameras: Vec<DepthCamera> = frames.iter().map(|v| v.meta().camera()).collect();
    let mut reveal = Box::<RevealEstimator>::default();
    let board_views: Vec<(f32, f32, f32)> = (1..=CANDIDATES as u8)
        .map(|i| {
            setup
                .board
                .viewpoint(i)
                .map(|v| (v.azimuth_deg, v.tilt_deg, v.distance_m))
                .with_context(|| format!("the board has no viewpoint {i}"))
        })
        .collect::<Result<_>>()?;
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); STAGES.len()];
    let mut pixels = 0u64;
    // Reveal statistics of the last round: frames, fit RMS, within share,
    // occluder voxels, share sum, blocked and revealed cells.
    let mut rs = (0usize, 0f64, 0f64, 0f64, 0f64, 0u64, 0u64);
    let mut centre_errors_mm: Vec<f64> = Vec::new();
    for round in 0..=opts.rounds {
        if round == opts.rounds {
            rs = Default::default();
            centre_errors_mm.clear();
        }
        let timed = round > 0;
        for ((view, camera), truth) in frames.iter().zip(&cameras).zip(&truths) {
            let mut t = [0f64; 7];
            let rgbd = RgbdView {
                camera: *camera,
                rgb: &view.rgb,
                depth: &view.depth,
            };
            let s = Instant::now();
            let stats = segment(&rgbd, &params, &mut work.scratch.scratch(), &mut work.mask)
                .with_context(|| format!("segmenting pepper {}", view.viewpoint))?;
            t[0] = ms(s);
            work.cloud.clear();
            let s = Instant::now();
            // As the agent: built in the warm-up pass, compared afterwards.
            let _ = work.rays.prepare(&camera.intrinsics);
            work.cloud.add_view_with_rays(
                camera,
                work.rays.rays(),
                &view.rgb,
                &view.depth,
                &work.mask,
            )?;
            t[1] = ms(s);
            let s = Instant::now();
            work.cloud.filter()?;
            t[2] = ms(s);
            let s = Instant::now();
            let Ok(features) = work.cloud.features() else {
                // No pepper left after filtering: nothing to classify.
                continue;
            };
            t[3] = ms(s);
            let s = Instant::now();
            let c = model.classify(&features);
            t[4] = ms(s);
            let s = Instant::now();
            let entropies = work.cloud.box_entropies(&camera.pose);
            t[5] = ms(s);
            let s = Instant::now();
            let colour = colour::view_colour(work.cloud.filtered(), &camera.pose, variety);
            let seen = Observation {
                votes: c.votes,
                coloured_share: colour.coloured_share,
            };
            let view0 = ViewZeroSeen {
                codes: model.codes(&features),
                entropies,
                colour,
            };
            let d = rule.first(&seen, &view0);
            t[6] = ms(s);
            std::hint::black_box(d);
            if timed {
                pixels += u64::from(stats.pixel_count);
                for (k, &x) in t.iter().enumerate() {
                    samples[k].push(x);
                }
                samples[7].push(t.iter().sum());
            }
            // What each candidate would reveal: fit and occluders once, then
            // the board's viewpoints around the fitted centre.
            let s = Instant::now();
            let fitted = reveal.fit(work.cloud.filtered(), &camera.pose).is_ok()
                && reveal
                    .add_occluders(&rgbd, &work.mask, work.rays.rays())
                    .is_ok();
            let fit_ms = ms(s);
            if let (true, Some((shape, quality))) = (fitted, reveal.shape()) {
                let centre = nalgebra::Point3::from(shape.centre.map(|x| x as f32));
                rs.0 += 1;
                rs.1 += f64::from(quality.rms_mm);
                rs.2 += f64::from(quality.within_share);
                rs.3 += f64::from(reveal.occupancy().occupied());
                if let Some(t) = truth {
                    let d: f64 = (0..3)
                        .map(|k| (shape.centre[k] - f64::from(t[k])).powi(2))
                        .sum();
                    centre_errors_mm.push(d.sqrt() * 1e3);
                }
                let mut one = [0f64; CANDIDATES];
                for (o, &(a, t, dist)) in one.iter_mut().zip(&board_views) {
                    let s = Instant::now();
                    let candidate = DepthCamera {
                        pose: camera_pose(centre, a, t, dist),
                        ..*camera
                    };
                    let r = std::hint::black_box(reveal.reveal(&candidate));
                    *o = ms(s);
                    rs.4 += f64::from(r.share);
                    rs.5 += u64::from(r.blocked);
                    rs.6 += u64::from(r.cells);
                }
                if timed {
                    samples[11].push(fit_ms);
                    samples[12].extend(one);
                }
            }
        }
        for shot in &merged {
            // Masks first (not timed: the agent has them from each view).
            let mut masks = Vec::with_capacity(shot.len());
            for v in shot {
                let rgbd = v.as_recorded();
                let camera = rgbd.camera;
                segment(&rgbd, &params, &mut work.scratch.scratch(), &mut work.mask)?;
                masks.push((camera, work.mask.clone()));
            }
            let s = Instant::now();
            work.cloud.clear();
            for (v, (camera, mask)) in shot.iter().zip(&masks) {
                let _ = work.rays.prepare(&camera.intrinsics);
                work.cloud
                    .add_view_with_rays(camera, work.rays.rays(), &v.rgb, &v.depth, mask)?;
            }
            work.cloud.filter()?;
            if let Ok(f) = work.cloud.features() {
                std::hint::black_box(model.classify(&f));
            }
            if timed {
                samples[8].push(ms(s));
            }
            // Registration: viewpoint 0's filtered cloud as the reference,
            // then each later view fitted to it.
            let (camera0, mask0) = &masks[0];
            work.cloud.clear();
            work.cloud.add_view_with_rays(
                camera0,
                work.rays.rays(),
                &shot[0].rgb,
                &shot[0].depth,
                mask0,
            )?;
            work.cloud.filter()?;
            let eye = camera0.pose.translation.vector;
            let s = Instant::now();
            registrar.set_reference(
                work.cloud.filtered().iter().map(|p| p.xyz),
                [eye.x, eye.y, eye.z],
            )?;
            if timed {
                samples[9].push(ms(s));
            }
            for (v, (camera, mask)) in shot.iter().zip(&masks).skip(1) {
                let s = Instant::now();
                registrar.load_view(
                    camera,
                    work.rays.rays(),
                    &v.depth,
                    mask,
                    registration.source_points as usize,
                )?;
                std::hint::black_box(registrar.register(&registration)?);
                if timed {
                    samples[10].push(ms(s));
                }
            }
        }
    }
    debug_assert_eq!(usize::from(VIEWPOINTS), merged.first().map_or(6, Vec::len));
    let n0 = samples[0].len().max(1);
    let stages = STAGES
        .iter()
        .zip(samples.iter_mut())
        .map(|(name, s)| summarise(name, s))
        .collect();
    Ok(BenchReport {
        dataset: match &opts.dataset {
            DatasetSpec::Folder(p) => p.display().to_string(),
            DatasetSpec::Sim { seed, scene } => scene.spec(*seed),
        },
        model: opts.model.display().to_string(),
        trees: model.forest().n_trees(),
        frames: frames.len(),
        rounds: opts.rounds,
        mean_pepper_pixels: pixels as f64 / n0 as f64,
        stages,
        reveal: (rs.0 > 0).then(|| {
            let n = rs.0 as f64;
            RevealStats {
                frames: rs.0,
                mean_fit_rms_mm: rs.1 / n,
                mean_fit_within: rs.2 / n,
                mean_occluder_voxels: rs.3 / n,
                mean_share: rs.4 / (n * CANDIDATES as f64),
                blocked_share: rs.5 as f64 / ((rs.5 + rs.6) as f64).max(1.0),
                median_centre_error_mm: (!centre_errors_mm.is_empty())
                    .then(|| summarise("centre", &mut centre_errors_mm).median_ms),
            }
        }),
    })
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Writes the report as JSON through a temporary file and a rename.
pub fn write_json(report: &BenchReport, path: &Path) -> Result<()> {
    let text = serde_json::to_string_pretty(report)?;
    pepper_formats::safe_write::write_atomic(path, (text + "\n").as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_p95_are_nearest_rank() {
        let mut s: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        let t = summarise("x", &mut s);
        assert_eq!(t.samples, 100);
        assert_eq!(t.median_ms, 50.5);
        assert_eq!(t.p95_ms, 95.0);
        let mut s = vec![3.0, 1.0, 2.0];
        let t = summarise("x", &mut s);
        assert_eq!(t.median_ms, 2.0);
        assert_eq!(t.p95_ms, 3.0);
        assert_eq!(summarise("x", &mut []).median_ms, 0.0);
    }

    #[test]
    fn bad_counts_are_refused() {
        let o = BenchOptions {
            board: "b.toml".into(),
            model: "m.pcm".into(),
            dataset: DatasetSpec::Folder("d".into()),
            views: 0,
            rounds: 1,
        };
        assert!(bench(&o).unwrap_err().to_string().contains("--views 0"));
        let o = BenchOptions {
            views: 5,
            rounds: 0,
            ..o
        };
        assert!(bench(&o).unwrap_err().to_string().contains("--rounds 0"));
    }
}
