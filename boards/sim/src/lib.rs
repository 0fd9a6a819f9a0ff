//! The simulated board: synthetic bell peppers on a plant in a lab (or in
//! a cluster on a glasshouse row), rendered as a RealSense D435 on a robot
//! arm sees them from the paper's six viewpoints, and written as datasets
//! the trainer and agent read exactly as they read real recordings
//! (`docs/simulation.md`, `docs/dataset-format.md`).
//!
//! * [`SimDataset`] is the paper's dataset (Table 1) as an in-memory
//!   [`pepper_formats::dataset::DatasetSource`], in the lab or the greenhouse
//!   ([`SimScene`]); [`write_dataset`] writes it.
//! * [`open_dataset`] turns a `--dataset` argument (`sim:SEED`,
//!   `sim-greenhouse:SEED` or a folder) into a source ([`open_dataset_for`]:
//!   one whose views must fit a board).
//! * [`SimParams`] holds the difficulty knobs and the physical parameters.
#![warn(missing_docs)]

pub mod colour;
pub mod dataset;
pub mod greenhouse;
pub mod mesh;
pub mod params;
pub mod pepper;
pub mod preview;
pub mod quality;
pub mod raster;
pub mod render;
pub mod rig;
pub mod rng;
pub mod scene;

pub use dataset::{SimDataset, plan, write_dataset, write_shots};
pub use params::{Difficulty, Physical, SimParams};
pub use pepper_formats::dataset::SimScene;
pub use rig::Rig;

use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetError, DatasetSource, DatasetSpec, FolderDataset};

/// Opens a `--dataset` argument: `sim:SEED` or `sim-greenhouse:SEED` (the
/// simulated paper dataset in the lab or the greenhouse, with default
/// parameters and the built-in `boards/sim.toml` rig) or a folder.
pub fn open_dataset(spec: &str) -> Result<Box<dyn DatasetSource>, DatasetError> {
    match DatasetSpec::parse(spec)? {
        DatasetSpec::Sim { seed, scene } => Ok(Box::new(SimDataset::paper_in(scene, seed))),
        DatasetSpec::Folder(path) => Ok(Box::new(FolderDataset::open(path)?)),
    }
}

/// [`open_dataset`] for frames that go through `board`'s perception
/// buffers: a view of another size is refused naming the view, the board
/// file and both sizes (a folder's views as they are read; `sim:SEED`, which
/// renders at the built-in `boards/sim.toml` camera, at once).
pub fn open_dataset_for(
    spec: &str,
    board: &BoardProfile,
) -> Result<Box<dyn DatasetSource>, DatasetError> {
    match DatasetSpec::parse(spec)? {
        DatasetSpec::Sim { seed, scene } => {
            let c = rig::builtin_profile().camera;
            board.check_frame_size(
                &format!("{spec} (rendered by the built-in boards/sim.toml camera)"),
                c.width,
                c.height,
            )?;
            Ok(Box::new(SimDataset::paper_in(scene, seed)))
        }
        DatasetSpec::Folder(path) => Ok(Box::new(FolderDataset::open(path)?.for_board(board))),
    }
}
