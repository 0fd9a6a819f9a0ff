//! Synthetic feature records for tests, benches and dry runs: peppers whose six
//! sides have different coloured fractions, so a single viewpoint can mislead
//! and an extra one helps, as in the paper's Figure 1. Not real data.

use crate::records::{Features, PepperFeatures};
use pepper_core::Variety;
use pepper_core::viewpoint::CANDIDATES;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Sizes and noise of a synthetic dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSpec {
    /// Main-dataset peppers of class 2, 3, 4.
    pub per_class: [usize; 3],
    /// Of those, validation peppers per class.
    pub validation_per_class: usize,
    /// Repeatability peppers of class 2, 3, 4 (three repetitions each).
    pub repeat_per_class: [usize; 3],
    /// Spread of the coloured fraction between the sides of one pepper.
    pub side_spread: f64,
    /// Measurement noise, as a share of each feature's range.
    pub noise: f64,
}

impl SynthSpec {
    /// The paper's red dataset sizes (Table 1, section 2.1).
    pub fn paper(variety: Variety) -> Self {
        SynthSpec {
            per_class: match variety {
                Variety::Red => [23, 24, 22],
                Variety::Yellow => [23, 26, 21],
            },
            validation_per_class: 5,
            repeat_per_class: [14, 14, 7],
            side_spread: 0.22,
            noise: 0.03,
        }
    }
    /// A small dataset for unit tests.
    pub fn small() -> Self {
        SynthSpec {
            per_class: [6, 6, 5],
            validation_per_class: 1,
            repeat_per_class: [2, 2, 1],
            side_spread: 0.22,
            noise: 0.03,
        }
    }
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller.
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Channel values (coloured, green) per variety: hue, red, red - green.
fn palette(variety: Variety) -> [(f64, f64); 3] {
    match variety {
        Variety::Red => [(12.0, 70.0), (190.0, 80.0), (140.0, -40.0)],
        Variety::Yellow => [(42.0, 70.0), (215.0, 90.0), (25.0, -40.0)],
    }
}

/// Features of a cloud whose coloured share is `f`.
fn features(variety: Variety, f: f64, noise: f64, rng: &mut ChaCha8Rng) -> Features {
    let mut out = [0.0; 12];
    for (c, &(a, b)) in palette(variety).iter().enumerate() {
        let sigma = 6.0;
        let mean = f * a + (1.0 - f) * b;
        let std = (sigma * sigma + f * (1.0 - f) * (a - b) * (a - b)).sqrt();
        let median = b + (a - b) / (1.0 + (-(f - 0.5) * 12.0).exp());
        let trim = 0.9 * mean + 0.1 * median;
        let range = (a - b).abs();
        for (k, v) in [mean, std, median, trim].into_iter().enumerate() {
            out[4 * c + k] = v + noise * range * normal(rng);
        }
    }
    out
}

fn entropy_of(f: f64, rng: &mut ChaCha8Rng) -> f64 {
    let f = f.clamp(1e-6, 1.0 - 1e-6);
    3.0 + 2.0 * -(f * f.ln() + (1.0 - f) * (1.0 - f).ln()) + 0.1 * normal(rng)
}

/// Records of one pepper whose sides 0..6 have coloured shares `sides`.
#[allow(clippy::too_many_arguments)]
fn pepper(
    variety: Variety,
    id: u32,
    class: u8,
    validation: bool,
    repetition: Option<u8>,
    sides: [f64; 6],
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> PepperFeatures {
    // A merged cloud: the added view contributes about half new points.
    let pair = |i: usize| (sides[0] + 0.5 * sides[i]) / 1.5;
    let all = (sides[0] + 0.5 * sides[1..].iter().sum::<f64>()) / 3.5;
    let mut pairs = [[0.0; 12]; CANDIDATES];
    for (i, p) in pairs.iter_mut().enumerate() {
        *p = features(variety, pair(i + 1), noise, rng);
    }
    PepperFeatures {
        pepper_id: id,
        variety,
        class,
        mature: class >= 3,
        validation,
        repetition,
        view0: features(variety, sides[0], noise, rng),
        pairs,
        all: features(variety, all, noise, rng),
        entropies: std::array::from_fn(|i| entropy_of(sides[i + 1], rng)),
        policy: None,
        visible_fraction: None,
        reveal: None,
    }
}

fn sides_for(class: u8, spread: f64, rng: &mut ChaCha8Rng) -> [f64; 6] {
    let (lo, hi) = match class {
        2 => (0.05, 0.5),
        3 => (0.5, 0.95),
        _ => (0.95, 1.0),
    };
    let c: f64 = rng.random_range(lo..hi);
    let s = if class == 4 { spread * 0.1 } else { spread };
    std::array::from_fn(|_| (c + s * normal(rng)).clamp(0.0, 1.0))
}

/// A synthetic dataset: main peppers (ids 1..) then repeatability peppers
/// (ids 1001.., three repetitions each, the sides turned by two places).
pub fn dataset(variety: Variety, spec: &SynthSpec, seed: u64) -> Vec<PepperFeatures> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    let mut id = 1;
    for (k, &n) in spec.per_class.iter().enumerate() {
        let class = k as u8 + 2;
        for j in 0..n {
            let sides = sides_for(class, spec.side_spread, &mut rng);
            let validation = j < spec.validation_per_class;
            out.push(pepper(
                variety, id, class, validation, None, sides, spec.noise, &mut rng,
            ));
            id += 1;
        }
    }
    let mut id = 1001;
    for (k, &n) in spec.repeat_per_class.iter().enumerate() {
        let class = k as u8 + 2;
        for _ in 0..n {
            let sides = sides_for(class, spec.side_spread, &mut rng);
            for r in 0..3u8 {
                let turned = std::array::from_fn(|v| sides[(v + 2 * usize::from(r)) % 6]);
                out.push(pepper(
                    variety,
                    id,
                    class,
                    false,
                    Some(r + 1),
                    turned,
                    spec.noise,
                    &mut rng,
                ));
            }
            id += 1;
        }
    }
    out
}

/// Adds every view set to synthetic records (for tests of the learned
/// policy; NOT data): a set's features are the mean of its pairs' features
/// (view 0 alone and all six as recorded), its coloured share falls linearly
/// with the hue mean, view 0's boxes follow the box entropies.
pub fn with_view_sets(mut recs: Vec<PepperFeatures>) -> Vec<PepperFeatures> {
    use crate::records::PolicyRecord;
    use pepper_core::policy::VIEW_SETS;
    use pepper_core::policy::learned::ViewColour;
    for r in &mut recs {
        let features: [[f64; 12]; VIEW_SETS] = std::array::from_fn(|m| match m {
            0 => r.view0,
            31 => r.all,
            _ => {
                let ids: Vec<usize> = (0..CANDIDATES).filter(|i| m & (1 << i) != 0).collect();
                std::array::from_fn(|k| {
                    ids.iter().map(|&i| r.pairs[i][k]).sum::<f64>() / ids.len() as f64
                })
            }
        });
        let coloured = features.map(|f| ((128.0 - f[0]) / 85.0).clamp(0.0, 1.0));
        let mut colour0 = ViewColour {
            coloured_share: coloured[0],
            ..ViewColour::default()
        };
        for i in 0..CANDIDATES {
            colour0.boxes.coloured[i] = (coloured[1 << i] + r.entropies[i] / 10.0).min(1.0);
            colour0.boxes.share[i] = 0.1 + 0.01 * i as f64;
        }
        r.policy = Some(PolicyRecord {
            features,
            coloured,
            colour0,
        });
    }
    recs
}
