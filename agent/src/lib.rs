//! The `std` side of the sweet-pepper perception agent: everything that
//! needs an operating system around the `no_std` core ([`pepper_core`]).
//!
//! * Files: board profiles ([`board`]), the dataset format and loader
//!   ([`dataset`]), the `.pcm` model file ([`model_file`]), PLY clouds
//!   ([`ply`]), RealSense recordings (`realsense`, feature `realsense`),
//!   and owned buffers for the core's borrowed-memory APIs ([`buffers`]).
//!   Every program writes its outputs through [`safe_write`] (never over an
//!   input, never half a file).
//!   These are what the trainer and the simulator use.
//! * The runtime (feature `runtime`, on by default): the serial and CAN links
//!   with the reliability layer ([`link`]), cameras, the conversation with
//!   the arm controller, the decision log and the `pepper-agent` program
//!   ([`runtime`]).
//!
//! The method is the paper "Dynamic Viewpoint Selection for Sweet Pepper
//! Maturity Classification Using Online Economic Decisions" (`shared/paper.md`).
#![warn(missing_docs)]
#![cfg_attr(not(feature = "realsense"), forbid(unsafe_code))]
#![cfg_attr(feature = "realsense", deny(unsafe_code))]

pub mod board;
pub mod buffers;
pub mod dataset;
pub mod error_report;
pub mod forest_table;
#[cfg(feature = "runtime")]
pub mod link;
pub mod model_file;
pub mod owned_dir;
pub mod ply;
pub mod policy_section;
pub mod ranges;
#[cfg(feature = "realsense")]
pub mod realsense;
#[cfg(feature = "runtime")]
pub mod runtime;
pub mod safe_write;
pub mod variety_choice;

pub use variety_choice::VarietyChoice;
