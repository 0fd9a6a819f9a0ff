//! The pepper core on a Cortex-M4F: the model file lies in flash
//! (`include_bytes!`), is checked in place by
//! [`pepper_core::model::file::ModelBytes::parse`] (envelope, CRC, every
//! field, the forest's bounds) without copying or allocating, and classifies
//! one pre-computed feature vector (a red pepper's 12 colour features).
//! The verdict is left in `VERDICT`: 0 = the model was refused, 1 =
//! immature, 2 = mature; the number of mature votes in `MATURE_VOTES`.

#![no_std]
#![no_main]

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m_rt::entry;
use panic_halt as _;
use pepper_core::model::N_FEATURES;
use pepper_core::model::file::ModelBytes;

/// The model file, in flash.
static MODEL: &[u8] = include_bytes!(env!("PEPPER_MODEL"));

/// The 12 features of one view of a mature red pepper (hue, red and
/// red-minus-green: mean, std, median, 5% trimmed mean).
static FEATURES: [f64; N_FEATURES] = [
    8.5, 6.0, 7.0, 8.2, 170.0, 25.0, 172.0, 171.0, 120.0, 22.0, 122.0, 121.0,
];

/// 0 = model refused, 1 = immature, 2 = mature.
static VERDICT: AtomicU32 = AtomicU32::new(0);
/// Mature votes of the forest.
static MATURE_VOTES: AtomicU32 = AtomicU32::new(0);

#[entry]
fn main() -> ! {
    let model = core::hint::black_box(MODEL);
    let features = core::hint::black_box(&FEATURES);
    if let Ok(view) = ModelBytes::parse(model) {
        let c = view.model().classify(features);
        MATURE_VOTES.store(c.votes[1], Ordering::Relaxed);
        VERDICT.store(if c.mature { 2 } else { 1 }, Ordering::Relaxed);
    }
    loop {
        core::hint::spin_loop();
    }
}
