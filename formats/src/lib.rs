//! The files of the sweet-pepper perception agent, shared by the agent
//! (`pepper-agent`), the trainer (`model-export`) and the simulator
//! (`pepper-sim`): what each reads and writes, parsed with errors that name
//! the file, the field or the byte, never a panic.
//!
//! * [`board`]: board profiles (camera, link, viewpoints and move times,
//!   costs, decision rule, segmentation thresholds);
//! * [`dataset`]: the dataset format (labels, views as PNGs or RealSense
//!   recordings) and the [`dataset::DatasetSource`] every reader goes through;
//! * [`model_file`]: the `.pcm` model file (forest, PCA, regression, policy
//!   section: [`policy_section`]; the trainer's node tables: [`forest_table`]);
//! * [`ply`]: PLY point clouds;
//! * [`spool`]: the frame spool between the emulated arm and the agent's
//!   `sim` camera;
//! * `realsense` (feature `realsense`): RealSense recordings and the live
//!   D435 through librealsense2;
//! * [`buffers`]: owned memory for the core's borrowed-memory perception;
//! * [`safe_write`] and [`owned_dir`]: every program writes its outputs
//!   through these (never over an input, never half a file, never into a
//!   folder it did not make);
//! * [`ranges`], [`variety_choice`], [`error_report`]: the documented ranges
//!   of numbers read from files and flags, and what the command lines share.
//!
//! Not here: links, cameras, the conversation with the controller and the
//! logs (`pepper-agent`); training (`model-export`); rendering (`pepper-sim`).
#![warn(missing_docs)]
#![cfg_attr(not(feature = "realsense"), forbid(unsafe_code))]
#![cfg_attr(feature = "realsense", deny(unsafe_code))]

pub mod board;
pub mod buffers;
pub mod dataset;
pub mod error_report;
pub mod forest_table;
pub mod model_file;
pub mod owned_dir;
pub mod ply;
pub mod policy_section;
pub mod ranges;
#[cfg(feature = "realsense")]
pub mod realsense;
pub mod safe_write;
pub mod spool;
pub mod variety_choice;

pub use variety_choice::VarietyChoice;
