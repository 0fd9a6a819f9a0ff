//! The simulated board's program, `pepper-sim` (`src/main.rs`): its
//! dataset, preview and IoU commands are thin over the [`pepper_sim`]
//! library; the emulated arm controller ([`arm`]) is the program's own, the
//! controller's side of the wire protocol over the agent's link layer.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod arm;
