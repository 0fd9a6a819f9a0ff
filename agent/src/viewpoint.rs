//! Next-best-viewpoint selection (paper section 2.2.3.3): split the initial
//! view's cloud into boxes, one per candidate viewpoint, and pick the box whose
//! hue histogram has the highest Shannon entropy.
//!
//! (Box assignment and entropy are being written; `next_best` is final.)

/// Number of candidate additional viewpoints (1..=5).
pub const CANDIDATES: usize = 5;

/// The viewpoint id (1..=5) with the highest entropy; ties go to the lowest id
/// (eq. 3). `entropies[i]` belongs to viewpoint `i + 1`.
pub fn next_best(entropies: &[f64; CANDIDATES]) -> u8 {
    let mut best = 0;
    for i in 1..CANDIDATES {
        if entropies[i] > entropies[best] {
            best = i;
        }
    }
    best as u8 + 1
}
