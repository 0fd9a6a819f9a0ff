//! The sweet-pepper perception agent on the robot (std), around the `no_std`
//! core ([`pepper_core`]) and the file formats ([`pepper_formats`]): load the
//! model and the board profile, take frames from a [`capture::Camera`],
//! classify peppers with [`classifier::PepperClassifier`], talk to the arm
//! controller through a [`link::endpoint::Endpoint`] ([`conversation`]), and
//! append one JSON line per pepper to the [`log::DecisionLog`].
//!
//! `docs/runtime.md` describes the session state machine, the timeouts, the
//! decision log schema and the frame spool of the simulated board.
//!
//! * [`setup`]: model and board loading with errors naming file, key and why;
//! * [`capture`]: one [`capture::Camera`] trait for the spool, a recording folder
//!   and (feature `realsense`) the D435;
//! * [`classifier`]: perception, model and the core's decision rule over
//!   buffers allocated once, and [`classifier::classify_offline`], the same
//!   decisions without a link; what it concludes is in [`results`];
//! * [`log`]: the decision log;
//! * [`target`]: the pepper the controller names (`Classify.target`) as the
//!   agent sees it;
//! * [`link`]: the serial and CAN links with the reliability layer;
//! * [`conversation`]: the conversation with the controller, one driver for
//!   `run` and `record` (queue, moves, replies, reboots, reconnects);
//! * [`serve`]: what `run` does with each pepper (classify, verdict, log);
//! * [`backoff`]: opening and reopening links with backoff;
//! * [`station`]: the link to the controller a board profile names (serial,
//!   or CAN with the `can` feature);
//! * [`run`]: `pepper-agent run`;
//! * [`bench`](mod@bench): `pepper-agent bench`, per-stage timing on dataset views;
//! * [`notify`]: READY, WATCHDOG and STOPPING for systemd (`Type=notify`);
//! * [`check`]: `pepper-agent check`, the installer's self-check;
//! * [`demo`]: the simulated board end to end (`pepper-agent demo`);
//! * [`record`]: `pepper-agent record`, a labelled dataset from camera and arm;
//! * [`visual`]: the hook of a visual log (`--rerun`), a no-op unless asked
//!   for; with the feature `rerun`, the `pepper-visual` crate writes it for
//!   the Rerun viewer.
//!
//! The method is the paper "Dynamic Viewpoint Selection for Sweet Pepper
//! Maturity Classification Using Online Economic Decisions" (`shared/paper.md`).
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod backoff;
pub mod bench;
pub mod capture;
pub mod check;
pub mod classifier;
pub mod conversation;
pub mod demo;
pub mod link;
pub mod log;
pub mod notify;
pub mod record;
pub mod results;
pub mod run;
pub mod serve;
pub mod setup;
pub mod station;
pub mod target;
pub mod visual;
