//! The paper's datasets, simulated: the plan (Table 1's class counts, the
//! validation subset, the repeatability set), the in-memory source
//! [`SimDataset`] and the writer of dataset folders.

use std::collections::HashMap;
use std::path::Path;

use indicatif::{ProgressBar, ProgressStyle};
use pepper_core::Variety;
use pepper_formats::dataset::{
    DatasetError, DatasetSource, ShotLabel, Split, VIEWPOINTS, View, format_labels, write_labels,
    write_view,
};
use pepper_formats::owned_dir::OwnedDir;
use rand::RngExt;
use rayon::prelude::*;

use crate::params::SimParams;
use crate::pepper::Pepper;
use crate::render::{Rendered, ShadowMap, render_view};
use crate::rig::Rig;
use crate::rng::{Purpose, stream};
use crate::scene::{Scene, sample_pepper};

/// Table 1: peppers per class (2, 3, 4) for red and yellow.
pub const TABLE1: [(Variety, [usize; 3]); 2] = [
    (Variety::Red, [23, 24, 22]),
    (Variety::Yellow, [23, 26, 21]),
];
/// Validation peppers per class per variety (section 2.1).
pub const VALIDATION_PER_CLASS: usize = 5;
/// Repeatability peppers per class (2, 3, 4) per variety (section 2.1).
pub const REPEATABILITY: [usize; 3] = [14, 14, 7];
/// Twist between repetitions (degrees about the vertical axis).
pub const TWIST_DEG: f64 = 120.0;

/// One pepper of the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlannedPepper {
    /// Id (1..=139), assigned in a seeded random order.
    pub id: u32,
    /// Variety.
    pub variety: Variety,
    /// Class 2..=4.
    pub class: u8,
    /// In the validation subset.
    pub validation: bool,
    /// In the repeatability set.
    pub repeatability: bool,
}

fn shuffle<T>(v: &mut [T], rng: &mut impl rand::Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// The paper's 139 peppers for dataset `seed`.
pub fn plan(seed: u64) -> Vec<PlannedPepper> {
    let mut rng = stream(seed, 0, Purpose::Plan, 0);
    let mut all = Vec::new();
    for (variety, counts) in TABLE1 {
        for (ci, &n) in counts.iter().enumerate() {
            for _ in 0..n {
                all.push((variety, ci as u8 + 2));
            }
        }
    }
    shuffle(&mut all, &mut rng);
    let mut peppers: Vec<PlannedPepper> = all
        .iter()
        .enumerate()
        .map(|(i, &(variety, class))| PlannedPepper {
            id: i as u32 + 1,
            variety,
            class,
            validation: false,
            repeatability: false,
        })
        .collect();
    for (variety, _) in TABLE1 {
        for class in 2..=4u8 {
            let mut members: Vec<usize> = (0..peppers.len())
                .filter(|&i| peppers[i].variety == variety && peppers[i].class == class)
                .collect();
            shuffle(&mut members, &mut rng);
            for &i in members.iter().take(VALIDATION_PER_CLASS) {
                peppers[i].validation = true;
            }
            shuffle(&mut members, &mut rng);
            for &i in members.iter().take(REPEATABILITY[class as usize - 2]) {
                peppers[i].repeatability = true;
            }
        }
    }
    peppers
}

/// The simulated paper dataset, rendered on demand.
pub struct SimDataset {
    seed: u64,
    params: SimParams,
    rig: Rig,
    labels: Vec<ShotLabel>,
    peppers: HashMap<u32, Pepper>,
}

impl SimDataset {
    /// The dataset of `seed`, optionally one variety only (a variety's peppers
    /// are the same whether or not the other variety is included).
    pub fn new(seed: u64, variety: Option<Variety>, params: SimParams, rig: Rig) -> Self {
        let planned: Vec<PlannedPepper> = plan(seed)
            .into_iter()
            .filter(|p| variety.is_none_or(|v| v == p.variety))
            .collect();
        let peppers: HashMap<u32, Pepper> = planned
            .par_iter()
            .map(|p| (p.id, sample_pepper(seed, p.id, p.variety, p.class, &params)))
            .collect();
        let label = |p: &PlannedPepper, split: Split, repetition: Option<u8>| ShotLabel {
            pepper_id: p.id,
            variety: p.variety,
            class: p.class,
            mature: ShotLabel::class_is_mature(p.class),
            coloured_fraction: peppers[&p.id].coloured_fraction as f32,
            split,
            repetition,
        };
        let mut labels: Vec<ShotLabel> = planned
            .iter()
            .map(|p| {
                let split = if p.validation {
                    Split::Validation
                } else {
                    Split::Train
                };
                label(p, split, None)
            })
            .collect();
        for p in planned.iter().filter(|p| p.repeatability) {
            for k in 0..3 {
                labels.push(label(p, Split::Repeatability, Some(k)));
            }
        }
        Self {
            seed,
            params,
            rig,
            labels,
            peppers,
        }
    }

    /// The paper dataset of `seed` with default parameters and the built-in
    /// `boards/sim.toml` rig.
    pub fn paper(seed: u64) -> Self {
        Self::new(seed, None, SimParams::default(), Rig::builtin())
    }

    /// The dataset seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The simulation parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The simulated pepper with this id.
    pub fn pepper(&self, id: u32) -> Option<&Pepper> {
        self.peppers.get(&id)
    }

    fn check(&self, shot: &ShotLabel) -> Result<(), DatasetError> {
        if self
            .labels
            .iter()
            .any(|l| l.pepper_id == shot.pepper_id && l.repetition == shot.repetition)
        {
            Ok(())
        } else {
            Err(DatasetError::UnknownShot {
                source_name: self.describe(),
                pepper_id: shot.pepper_id,
                repetition: shot.repetition,
            })
        }
    }

    /// The scene of a shot (the repetition twists the pepper).
    pub fn scene(&self, shot: &ShotLabel) -> Result<Scene, DatasetError> {
        self.check(shot)?;
        let pepper = self.peppers[&shot.pepper_id].clone();
        let twist = shot.repetition.map_or(0.0, |k| TWIST_DEG * k as f64);
        Ok(Scene::build(self.seed, pepper, twist, &self.params))
    }

    fn shot_index(shot: &ShotLabel) -> u64 {
        shot.repetition.map_or(0, |k| 1 + k as u64)
    }

    /// Renders viewpoints of a shot, with their ground truth.
    pub fn render(
        &self,
        shot: &ShotLabel,
        viewpoints: &[u8],
    ) -> Result<Vec<Rendered>, DatasetError> {
        let scene = self.scene(shot)?;
        let shadow = ShadowMap::new(&scene);
        viewpoints
            .iter()
            .map(|&v| {
                if v >= VIEWPOINTS {
                    return Err(DatasetError::BadViewpoint(v));
                }
                Ok(render_view(
                    &scene,
                    &shadow,
                    &self.rig,
                    v,
                    self.seed,
                    Self::shot_index(shot),
                    &self.params,
                ))
            })
            .collect()
    }
}

impl DatasetSource for SimDataset {
    fn describe(&self) -> String {
        format!("sim:{}", self.seed)
    }

    fn labels(&self) -> &[ShotLabel] {
        &self.labels
    }

    fn load_view(&self, shot: &ShotLabel, viewpoint: u8) -> Result<View, DatasetError> {
        let mut r = self.render(shot, &[viewpoint])?;
        Ok(r.remove(0).view)
    }

    /// The pepper's true centre: the origin of its frame in the scene (the
    /// aim point plus the placement error).
    fn target_centre(&self, shot: &ShotLabel) -> Result<Option<[f32; 3]>, DatasetError> {
        let c = self.scene(shot)?.pepper_pose.translation.vector;
        Ok(Some([c.x as f32, c.y as f32, c.z as f32]))
    }

    fn load_shot(&self, shot: &ShotLabel) -> Result<Vec<View>, DatasetError> {
        let all: Vec<u8> = (0..VIEWPOINTS).collect();
        Ok(self
            .render(shot, &all)?
            .into_iter()
            .map(|r| r.view)
            .collect())
    }
}

/// Writes the dataset to `out` (created if needed): `labels.csv` and every
/// shot, rendered in parallel; shows a progress bar when `progress`.
/// See [`write_shots`] for which folders are accepted.
pub fn write_dataset(ds: &SimDataset, out: &Path, progress: bool) -> Result<(), DatasetError> {
    write_shots(ds, ds.labels(), out, progress)
}

/// The marker file of an unfinished `pepper-sim dataset` output.
pub const DATASET_MARKER: &str = ".pepper-sim-dataset";

/// FNV-1a, for a short fingerprint of the settings in the marker.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Writes `shots` and their views into `out`, then `labels.csv`.
///
/// `out` must be new, empty, or this program's unfinished output with the
/// same settings (it holds the marker [`DATASET_MARKER`]); any other folder
/// is refused, so no user file is replaced. Each shot is rendered into
/// `out/.staging/` and renamed into place when complete, and `labels.csv`
/// is written last, so a stopped run never leaves labels naming missing
/// shots; run again with the same settings to finish it (complete shots are
/// kept).
pub fn write_shots(
    ds: &SimDataset,
    shots: &[ShotLabel],
    out: &Path,
    progress: bool,
) -> Result<(), DatasetError> {
    let settings = format!(
        "{}, {} shots, settings {:016x}",
        ds.describe(),
        shots.len(),
        fnv1a(&format!(
            "{:?} {:?} {}",
            ds.params,
            ds.rig,
            format_labels(shots)
        ))
    );
    let owned = OwnedDir::claim(out, "pepper-sim dataset", DATASET_MARKER, &settings)?;
    let staging = out.join(".staging");
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
    }
    std::fs::create_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
    let bar = if progress {
        let b = ProgressBar::new(shots.len() as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} shots ({eta} left)",
        ) {
            b.set_style(style.progress_chars("=> "));
        }
        b
    } else {
        ProgressBar::hidden()
    };
    shots.par_iter().try_for_each(|shot| {
        let dir = out.join(shot.shot_dir());
        if !dir.exists() {
            let tmp = staging.join(match shot.repetition {
                Some(k) => format!("r{}_{k}", shot.pepper_id),
                None => format!("p{}", shot.pepper_id),
            });
            std::fs::create_dir_all(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
            for view in ds.load_shot(shot)? {
                write_view(&tmp, &view)?;
            }
            if let Some(parent) = dir.parent() {
                std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
            }
            std::fs::rename(&tmp, &dir).map_err(|e| DatasetError::io(&dir, e))?;
        }
        bar.inc(1);
        Ok::<(), DatasetError>(())
    })?;
    bar.finish();
    write_labels(&out.join("labels.csv"), shots)?;
    std::fs::remove_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
    owned.release()?;
    Ok(())
}
