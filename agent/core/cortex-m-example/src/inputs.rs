//! The inputs compiled into the example: a few hand-written feature vectors
//! and the golden frames' features (`golden-frames.csv`, read by `build.rs`
//! into `$OUT_DIR/golden_frames.rs`).

use pepper_core::Variety;
use pepper_core::model::{FEATURE_NAMES, N_FEATURES};
use pepper_core::viewpoint::CANDIDATES;

/// A named feature vector (hue, red, red minus green: mean, std, median,
/// 5 % trimmed mean; the order of [`FEATURE_NAMES`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vector {
    /// What the vector stands for (one word, printed).
    pub name: &'static str,
    /// The 12 features.
    pub features: [f64; N_FEATURES],
}

/// Hand-written vectors near the simulated dataset's peppers (a mature red,
/// an immature green, a half-coloured one), and one far outside any pepper's
/// range, where the quantised features and the PCA codes saturate.
pub static VECTORS: [Vector; 4] = [
    Vector {
        name: "red",
        features: [
            44.0, 1.0, 44.0, 44.0, 165.0, 27.0, 172.0, 165.5, 150.0, 23.0, 156.0, 150.5,
        ],
    },
    Vector {
        name: "green",
        features: [
            115.0, 3.0, 115.0, 115.0, 30.0, 3.0, 30.0, 30.0, -22.5, 2.5, -22.0, -22.5,
        ],
    },
    Vector {
        name: "turning",
        features: [
            68.0, 31.0, 54.0, 67.5, 84.5, 48.0, 82.0, 82.5, 50.0, 68.0, 46.0, 48.0,
        ],
    },
    Vector {
        name: "saturating",
        features: [
            1e12, 1e12, -1e12, 1e12, -1e12, 1e12, 1e12, -1e12, 1e12, 1e12, -1e12, 1e12,
        ],
    },
];

/// One pepper of the simulated dataset as the agent's perception saw it:
/// the features of viewpoint 0 alone and merged with each candidate
/// viewpoint, and viewpoint 0's box entropies (one pepper's rows of a
/// feature CSV written by `pepper-train features`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoldenFrame {
    /// The dataset's pepper id.
    pub pepper_id: u32,
    /// The ground truth (class 3 or 4).
    pub truth_mature: bool,
    /// Features of viewpoint 0.
    pub view0: [f64; N_FEATURES],
    /// Features of viewpoint 0 merged with viewpoint `j` (index `j - 1`).
    pub pairs: [[f64; N_FEATURES]; CANDIDATES],
    /// Hue entropies of boxes 1..=5 of viewpoint 0 (eq. 2).
    pub entropies: [f64; CANDIDATES],
}

include!(concat!(env!("OUT_DIR"), "/golden_frames.rs"));

/// `a == b`, at compile time.
const fn same_names(a: &[&str; N_FEATURES], b: &[&str; N_FEATURES]) -> bool {
    let mut i = 0;
    while i < N_FEATURES {
        let (x, y) = (a[i].as_bytes(), b[i].as_bytes());
        if x.len() != y.len() {
            return false;
        }
        let mut k = 0;
        while k < x.len() {
            if x[k] != y[k] {
                return false;
            }
            k += 1;
        }
        i += 1;
    }
    true
}

const _: () = assert!(
    same_names(&GOLDEN_FEATURE_COLUMNS, &FEATURE_NAMES),
    "golden-frames.csv: the feature columns are not the core's FEATURE_NAMES in order"
);
