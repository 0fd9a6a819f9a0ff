//! Deterministic random streams: every pepper, shot and view has its own
//! ChaCha stream derived from (dataset seed, pepper id, purpose, index), so
//! peppers can be rendered in parallel and in any order with identical bytes.

use std::sync::OnceLock;

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a stream is used for (keeps streams independent).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// The dataset plan (class assignment, splits).
    Plan = 1,
    /// A pepper's shape, colours and colour field.
    Pepper = 2,
    /// The plant around a pepper.
    Plant = 3,
    /// The lighting of a pepper's session.
    Light = 4,
    /// Arm error and sensor noise of one view of one shot.
    View = 5,
    /// Greenhouse: the row around a target (stems, leaves, canopy, other rows).
    GhPlant = 6,
    /// Greenhouse: neighbour k's pepper and where it hangs.
    GhNeighbour = 7,
    /// Greenhouse: the session's sun, sky, roof and hand-eye error.
    GhLight = 8,
    /// Greenhouse: the drawn occlusion and the occluders placed for it.
    GhOcclusion = 9,
    /// Greenhouse: arm error, plant sway and sensor noise of one view.
    GhView = 10,
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The stream for `(seed, pepper id, purpose, index)`.
pub fn stream(seed: u64, pepper_id: u32, purpose: Purpose, index: u64) -> ChaCha8Rng {
    let mut h = splitmix(seed);
    h = splitmix(h ^ pepper_id as u64);
    h = splitmix(h ^ purpose as u64);
    h = splitmix(h ^ index);
    ChaCha8Rng::seed_from_u64(h)
}

/// A uniform sample in `[lo, hi)`.
pub fn uniform(rng: &mut (impl Rng + ?Sized), lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A standard normal sample (Box-Muller; used for scene parameters).
pub fn normal(rng: &mut (impl Rng + ?Sized)) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A Gamma(`shape`, 1) sample (Marsaglia and Tsang's method; shapes below
/// 1 through `Gamma(shape + 1) * U^(1/shape)`).
pub fn gamma(rng: &mut (impl Rng + ?Sized), shape: f64) -> f64 {
    if shape < 1.0 {
        let u = 1.0 - rng.random::<f64>();
        return gamma(rng, shape + 1.0) * u.powf(1.0 / shape);
    }
    let d = shape - 1.0 / 3.0;
    let c = 1.0 / (9.0 * d).sqrt();
    loop {
        let x = normal(rng);
        let v = (1.0 + c * x).powi(3);
        if v <= 0.0 {
            continue;
        }
        let u = 1.0 - rng.random::<f64>();
        if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
            return d * v;
        }
    }
}

/// A Beta(`a`, `b`) sample in 0..=1.
pub fn beta(rng: &mut (impl Rng + ?Sized), a: f64, b: f64) -> f64 {
    let x = gamma(rng, a);
    let y = gamma(rng, b);
    if x + y > 0.0 { x / (x + y) } else { 0.5 }
}

/// An index drawn with probability proportional to `weights` (not all zero).
pub fn weighted(rng: &mut (impl Rng + ?Sized), weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut x = rng.random::<f64>() * total;
    for (i, w) in weights.iter().enumerate() {
        if x < *w {
            return i;
        }
        x -= w;
    }
    weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
}

/// Inverse normal CDF (Acklam's rational approximation, |error| < 1.2e-9).
fn probit(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Entries of the normal quantile table (small enough to stay in L1 cache).
const TABLE_BITS: u32 = 12;

/// A table of 4097 normal quantiles, for fast per-pixel sensor noise: one
/// 16-bit draw gives one standard normal sample (12 bits pick the entry, 4
/// bits interpolate; tails clipped at ~3.6 sigma).
pub fn normal_table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << TABLE_BITS;
        (0..=n)
            .map(|i| probit((i as f64 + 0.5) / (n + 1) as f64) as f32)
            .collect()
    })
}

/// Per-pixel noise: four 16-bit draws per 64-bit word.
pub struct PixelNoise {
    rng: ChaCha8Rng,
    word: u64,
    left: u32,
    table: &'static [f32],
}

impl PixelNoise {
    /// Noise from a stream.
    pub fn new(rng: ChaCha8Rng) -> Self {
        Self {
            rng,
            word: 0,
            left: 0,
            table: normal_table(),
        }
    }

    fn draw16(&mut self) -> u16 {
        if self.left == 0 {
            self.word = self.rng.next_u64();
            self.left = 4;
        }
        let v = self.word as u16;
        self.word >>= 16;
        self.left -= 1;
        v
    }

    /// A standard normal sample.
    pub fn normal(&mut self) -> f32 {
        let r = self.draw16();
        let i = (r >> (16 - TABLE_BITS)) as usize;
        let frac = (r & ((1 << (16 - TABLE_BITS)) - 1)) as f32 / (1 << (16 - TABLE_BITS)) as f32;
        let (a, b) = (self.table[i], self.table[i + 1]);
        a + (b - a) * frac
    }

    /// A uniform sample in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        self.draw16() as f32 / 65536.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_every_key() {
        let a = stream(1, 2, Purpose::Pepper, 0).next_u64();
        assert_eq!(a, stream(1, 2, Purpose::Pepper, 0).next_u64());
        assert_ne!(a, stream(2, 2, Purpose::Pepper, 0).next_u64());
        assert_ne!(a, stream(1, 3, Purpose::Pepper, 0).next_u64());
        assert_ne!(a, stream(1, 2, Purpose::Plant, 0).next_u64());
        assert_ne!(a, stream(1, 2, Purpose::Pepper, 1).next_u64());
    }

    #[test]
    fn beta_and_weighted_draws_have_their_moments() {
        let mut rng = stream(5, 0, Purpose::GhOcclusion, 0);
        for (a, b) in [(1.5, 1.5), (2.0, 5.0), (0.5, 0.8)] {
            let n = 40_000;
            let xs: Vec<f64> = (0..n).map(|_| beta(&mut rng, a, b)).collect();
            let mean = xs.iter().sum::<f64>() / n as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
            let (m, v) = (a / (a + b), a * b / ((a + b).powi(2) * (a + b + 1.0)));
            assert!((mean - m).abs() < 0.01, "Beta({a}, {b}) mean {mean} vs {m}");
            assert!((var - v).abs() < 0.1 * v, "Beta({a}, {b}) var {var} vs {v}");
            assert!(xs.iter().all(|x| (0.0..=1.0).contains(x)));
        }
        let mut counts = [0usize; 4];
        for _ in 0..40_000 {
            counts[weighted(&mut rng, &[0.4, 0.2, 0.0, 0.4])] += 1;
        }
        assert_eq!(counts[2], 0);
        assert!(
            (counts[0] as f64 / 40_000.0 - 0.4).abs() < 0.01,
            "{counts:?}"
        );
    }

    #[test]
    fn table_noise_is_standard_normal() {
        let mut n = PixelNoise::new(stream(7, 0, Purpose::View, 0));
        let xs: Vec<f64> = (0..200_000).map(|_| n.normal() as f64).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.03, "{var}");
        // probit is the inverse of the normal CDF: Phi(1.959964) = 0.975.
        assert!((probit(0.975) - 1.959_964).abs() < 1e-5);
        assert!((probit(0.001) + 3.090_232).abs() < 1e-5);
    }
}
