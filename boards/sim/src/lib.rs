//! The simulated board.
#![warn(missing_docs)]

pub mod arm;
