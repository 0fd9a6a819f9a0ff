//! The part of the Cortex-M example that is the same on every target: the
//! model file in flash, the inputs compiled in ([`inputs`]), their
//! classification and the economic decision ([`report::classify_all`]), and
//! the lines that report them ([`report::write_report`]). `src/main.rs`
//! runs it on a Cortex-M4F under semihosting and, built for the host, on
//! x86; `scripts/cortex-m-example.sh` compares the two outputs line by line.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod inputs;
pub mod report;

/// The model file, in flash (`PEPPER_MODEL` names it at build time).
pub static MODEL: &[u8] = include_bytes!(env!("PEPPER_MODEL"));
