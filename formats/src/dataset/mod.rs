//! Datasets of pepper shots: the labels, the views of each shot, and the
//! sources they come from (a folder on disk, or the simulator in memory).
//!
//! The on-disk layout is described in `docs/dataset-format.md`: a
//! `labels.csv`, and per shot a folder with `view<i>_color.png`,
//! `view<i>_depth.png`, an optional `view<i>_mask.png` and `view<i>.json` for
//! the six viewpoints; a RealSense recording `view<i>.bag` may stand in for
//! the two PNGs ([`ViewFiles::images`], [`read_recorded_view`]). The trainer
//! and the agent read every dataset through [`DatasetSource`], so simulated
//! data and real recordings look the same.

mod error;
mod folder;
mod labels;
mod png_io;
mod subset;
mod truth;
mod view_json;

pub use error::DatasetError;
pub use folder::{
    FolderDataset, RecordedImages, RecordingKind, ViewFiles, ViewImages, read_recorded_view,
    view_files, write_view,
};
pub use labels::{
    LABELS_HEADER, ShotLabel, Split, format_labels, parse_labels, read_labels, write_labels,
};
pub use png_io::{
    ExpectedSize, GRAY8, GRAY16, PngFormat, RGB8, decode_into, gray16_samples, write_gray8,
    write_gray16, write_rgb8,
};
pub use subset::Subset;
pub use truth::{MAX_NEIGHBOURS, PoseRecord, ViewTruth, label};
pub use view_json::{TARGET_CENTRE, ViewMeta, distortion_name, read_target_centre};

use std::path::PathBuf;

use pepper_core::camera::{DepthCamera, RgbdView};

/// Number of viewpoints per shot (paper section 2.1).
pub const VIEWPOINTS: u8 = 6;

/// One RGB-D view of one shot, as the agent consumes it.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// Viewpoint number (0..=5).
    pub viewpoint: u8,
    /// The camera as the robot reports it (intrinsics, depth scale, pose).
    pub camera: DepthCamera,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Colour, 8-bit RGB, row-major (`3 * width * height` bytes).
    pub rgb: Vec<u8>,
    /// Depth aligned to colour, in depth units, 0 = no data (`width * height`).
    pub depth: Vec<u16>,
    /// Ground-truth mask of visible pepper pixels (255 = pepper), when known.
    pub truth_mask: Option<Vec<u8>>,
    /// Further truth (visible fraction, neighbours, labels, true poses) of
    /// simulated greenhouse views; `None` for the lab and real recordings.
    pub truth: Option<ViewTruth>,
}

impl View {
    /// The metadata written to `view<i>.json` for this view.
    pub fn meta(&self) -> ViewMeta {
        ViewMeta::from_camera(self.viewpoint, &self.camera)
    }

    /// The colour and depth images with [`View::camera`].
    pub fn rgbd(&self) -> RgbdView<'_> {
        RgbdView {
            camera: self.camera,
            rgb: &self.rgb,
            depth: &self.depth,
        }
    }

    /// The images with the camera as `view<i>.json` records it: what the
    /// agent gets from a spooled or recorded frame.
    pub fn as_recorded(&self) -> RgbdView<'_> {
        RgbdView {
            camera: self.meta().camera(),
            rgb: &self.rgb,
            depth: &self.depth,
        }
    }
}

/// A source of labelled pepper shots: a folder of recordings, or the simulator.
pub trait DatasetSource: Send + Sync {
    /// A short human-readable name (a path, or `sim:SEED`) used in messages.
    fn describe(&self) -> String;

    /// All shots, in a fixed order.
    fn labels(&self) -> &[ShotLabel];

    /// Loads one view of one shot.
    fn load_view(&self, shot: &ShotLabel, viewpoint: u8) -> Result<View, DatasetError>;

    /// Loads all six views of one shot, in viewpoint order.
    fn load_shot(&self, shot: &ShotLabel) -> Result<Vec<View>, DatasetError> {
        (0..VIEWPOINTS).map(|v| self.load_view(shot, v)).collect()
    }

    /// The true centre of the shot's pepper (metres, robot base frame), when
    /// the source knows it: the simulator does; a folder does when the
    /// shot's `view0.json` has the optional `target_centre_m`. The emulated
    /// arm names its target from it (`pepper-sim arm`).
    fn target_centre(&self, shot: &ShotLabel) -> Result<Option<[f32; 3]>, DatasetError> {
        let _ = shot;
        Ok(None)
    }
}

/// Which simulated scene a `sim` dataset shows (`docs/simulation.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum SimScene {
    /// The paper's lab: one pepper on a plant stem in front of a wall.
    #[default]
    Lab,
    /// A glasshouse row: clustered, occluded peppers in sunlight.
    Greenhouse,
}

impl SimScene {
    /// Both scenes.
    pub const ALL: [SimScene; 2] = [SimScene::Lab, SimScene::Greenhouse];

    /// The scene's name on the command line (`lab`, `greenhouse`).
    pub fn name(self) -> &'static str {
        match self {
            SimScene::Lab => "lab",
            SimScene::Greenhouse => "greenhouse",
        }
    }

    /// The prefix of its `--dataset` specification (`sim`, `sim-greenhouse`).
    pub fn spec_prefix(self) -> &'static str {
        match self {
            SimScene::Lab => "sim",
            SimScene::Greenhouse => "sim-greenhouse",
        }
    }

    /// The `--dataset` specification of seed `seed` (`sim:1`, `sim-greenhouse:1`).
    pub fn spec(self, seed: u64) -> String {
        format!("{}:{seed}", self.spec_prefix())
    }

    /// The scene named `name` (`lab` or `greenhouse`).
    pub fn from_name(name: &str) -> Option<SimScene> {
        SimScene::ALL.into_iter().find(|s| s.name() == name)
    }
}

impl std::fmt::Display for SimScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SimScene {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SimScene::from_name(s).ok_or_else(|| format!("{s:?} is not a scene (lab or greenhouse)"))
    }
}

/// What a `--dataset` argument names: a folder, or the simulator with a seed
/// (`sim:SEED` for the lab, `sim-greenhouse:SEED` for the greenhouse). The
/// simulator itself lives in the `pepper-sim` crate, which turns a
/// [`DatasetSpec::Sim`] into a source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DatasetSpec {
    /// A dataset folder with `labels.csv`.
    Folder(PathBuf),
    /// The simulated paper dataset with this seed.
    Sim {
        /// The dataset seed.
        seed: u64,
        /// The scene.
        scene: SimScene,
    },
}

impl DatasetSpec {
    /// Parses `sim:SEED`, `sim-greenhouse:SEED` or a folder path.
    pub fn parse(spec: &str) -> Result<Self, DatasetError> {
        let sim = SimScene::ALL.into_iter().find_map(|scene| {
            spec.strip_prefix(scene.spec_prefix())
                .and_then(|rest| rest.strip_prefix(':'))
                .map(|seed| (scene, seed))
        });
        match sim {
            Some((scene, seed)) => seed
                .parse()
                .map(|seed| DatasetSpec::Sim { seed, scene })
                .map_err(|_| DatasetError::BadSpec {
                    spec: spec.to_string(),
                    message: format!(
                        "{seed:?} is not a u64 seed (use {}:SEED)",
                        scene.spec_prefix()
                    ),
                }),
            None if spec.is_empty() => Err(DatasetError::BadSpec {
                spec: spec.to_string(),
                message: "empty; give a dataset folder, sim:SEED or sim-greenhouse:SEED"
                    .to_string(),
            }),
            None => Ok(DatasetSpec::Folder(PathBuf::from(spec))),
        }
    }
}

#[cfg(test)]
mod tests;
