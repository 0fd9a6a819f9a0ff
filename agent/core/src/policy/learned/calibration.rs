//! Calibration: the forest's vote share as a probability that the pepper is
//! mature (issue 10, item 2). Vote shares are overconfident; the trainer fits
//! one map per number of merged views on cross-fitted (out-of-bag) votes.
//!
//! The map's input is the smoothed mature share `s = (m + 0.5) / (n + 1)` of
//! `m` mature votes out of `n` (never exactly 0 or 1, so its logit is finite):
//!
//! * **Platt**: `P = sigmoid(a * logit(s) + b)`;
//! * **isotonic**: the pool-adjacent-violators fit, stored as knots
//!   `(x_k, y_k)` with `x` strictly increasing and `y` non-decreasing in
//!   `[0, 1]`; `P` is linear between knots and constant beyond the ends;
//! * **Platt with the coloured share**: `P = sigmoid(a * logit(s) + b + c *
//!   (k - 0.5))`, `k` the coloured share of the merged cloud
//!   ([`super::colour`]): the maturity classes are defined by the coloured
//!   fraction, so the share is evidence beside the forest's votes;
//! * **identity**: `P = s` (no calibration; a v1 model, or a view count without
//!   training records).

use serde::{Deserialize, Serialize};

/// Most knots an isotonic map may have.
pub const MAX_KNOTS: usize = 256;

/// A calibration map. The knots of an isotonic map are `K`: borrowed slices
/// (`&[f64]`) where the policy runs, owned vectors where a model file is
/// read or written (the variants are serialised in this order:
/// `docs/model-format.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Calibration<K> {
    /// `P = s`.
    Identity,
    /// `P = sigmoid(a * logit(s) + b)`.
    Platt {
        /// Slope on the logit.
        a: f64,
        /// Offset.
        b: f64,
    },
    /// Piecewise linear through the knots.
    Isotonic {
        /// Knot positions, strictly increasing, in `[0, 1]`.
        x: K,
        /// Knot values, non-decreasing, in `[0, 1]`.
        y: K,
    },
    /// `P = sigmoid(a * logit(s) + b + c * (coloured - 0.5))`.
    PlattColour {
        /// Slope on the logit.
        a: f64,
        /// Offset.
        b: f64,
        /// Slope on the coloured share.
        c: f64,
    },
}

/// Why a calibration map is refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A Platt coefficient is not finite.
    #[error("Platt coefficients ({a}, {b}, {c}) are not finite")]
    Platt {
        /// Slope.
        a: f64,
        /// Offset.
        b: f64,
        /// Coloured-share slope (0 for plain Platt).
        c: f64,
    },
    /// Wrong number of knots, or `x` and `y` differ in length.
    #[error("isotonic map has {x} knot positions and {y} values, expected 1..={MAX_KNOTS} of each")]
    KnotCount {
        /// Positions.
        x: usize,
        /// Values.
        y: usize,
    },
    /// A knot is outside `[0, 1]` or not in order.
    #[error("isotonic knot {index} ({x}, {y}) is outside [0, 1] or out of order")]
    Knot {
        /// Knot index.
        index: usize,
        /// Its position.
        x: f64,
        /// Its value.
        y: f64,
    },
}

/// `(m + 0.5) / (n + 1)` of votes `[immature, mature]`.
pub fn smoothed_share(votes: [u32; 2]) -> f64 {
    let n = f64::from(votes[0]) + f64::from(votes[1]);
    (f64::from(votes[1]) + 0.5) / (n + 1.0)
}

/// `ln(p / (1 - p))` for `p` in `(0, 1)`.
pub fn logit(p: f64) -> f64 {
    libm::log(p / (1.0 - p))
}

/// `1 / (1 + e^-z)`.
pub fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + libm::exp(-z))
}

impl<K: AsRef<[f64]>> Calibration<K> {
    /// The map over borrowed knots.
    pub fn borrowed(&self) -> Calibration<&[f64]> {
        match self {
            Calibration::Identity => Calibration::Identity,
            Calibration::Platt { a, b } => Calibration::Platt { a: *a, b: *b },
            Calibration::Isotonic { x, y } => Calibration::Isotonic {
                x: x.as_ref(),
                y: y.as_ref(),
            },
            Calibration::PlattColour { a, b, c } => Calibration::PlattColour {
                a: *a,
                b: *b,
                c: *c,
            },
        }
    }

    /// Checks the map (finite Platt coefficients; knots in range and order).
    pub fn validate(&self) -> Result<(), CalibrationError> {
        match self.borrowed() {
            Calibration::Identity => Ok(()),
            Calibration::Platt { a, b } => {
                if a.is_finite() && b.is_finite() {
                    Ok(())
                } else {
                    Err(CalibrationError::Platt { a, b, c: 0.0 })
                }
            }
            Calibration::PlattColour { a, b, c } => {
                if a.is_finite() && b.is_finite() && c.is_finite() {
                    Ok(())
                } else {
                    Err(CalibrationError::Platt { a, b, c })
                }
            }
            Calibration::Isotonic { x, y } => {
                if x.len() != y.len() || x.is_empty() || x.len() > MAX_KNOTS {
                    return Err(CalibrationError::KnotCount {
                        x: x.len(),
                        y: y.len(),
                    });
                }
                for i in 0..x.len() {
                    let in_range = (0.0..=1.0).contains(&x[i]) && (0.0..=1.0).contains(&y[i]);
                    let ordered = i == 0 || (x[i] > x[i - 1] && y[i] >= y[i - 1]);
                    if !(in_range && ordered) {
                        return Err(CalibrationError::Knot {
                            index: i,
                            x: x[i],
                            y: y[i],
                        });
                    }
                }
                Ok(())
            }
        }
    }

    /// Calibrated `P(mature)` of a share `s` in `(0, 1)` and the merged
    /// cloud's coloured share `coloured` (used by [`Calibration::PlattColour`]
    /// only).
    pub fn of_share(&self, s: f64, coloured: f64) -> f64 {
        match self.borrowed() {
            Calibration::Identity => s,
            Calibration::Platt { a, b } => sigmoid(a * logit(s) + b),
            Calibration::PlattColour { a, b, c } => {
                sigmoid(a * logit(s) + b + c * (coloured - 0.5))
            }
            Calibration::Isotonic { x, y } => interpolate(x, y, s),
        }
    }

    /// Calibrated `P(mature)` of votes `[immature, mature]` on a merged cloud
    /// with coloured share `coloured`.
    pub fn p_mature(&self, votes: [u32; 2], coloured: f64) -> f64 {
        self.of_share(smoothed_share(votes), coloured)
    }
}

/// A short description (`pepper-train inspect`).
impl<K: AsRef<[f64]>> core::fmt::Display for Calibration<K> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.borrowed() {
            Calibration::Identity => write!(f, "identity (vote share)"),
            Calibration::Platt { a, b } => write!(f, "Platt sigmoid({a:.4} logit(s) + {b:.4})"),
            Calibration::PlattColour { a, b, c } => write!(
                f,
                "Platt with coloured share k: sigmoid({a:.4} logit(s) + {b:.4} + {c:.4} (k - 0.5))"
            ),
            Calibration::Isotonic { x, y } => {
                write!(f, "isotonic, {} knots:", x.len())?;
                for (x, y) in x.iter().zip(y) {
                    write!(f, " {x:.3}->{y:.3}")?;
                }
                Ok(())
            }
        }
    }
}

/// Piecewise-linear interpolation through validated knots, constant beyond
/// the ends.
fn interpolate(x: &[f64], y: &[f64], s: f64) -> f64 {
    let n = x.len().min(y.len());
    if n == 0 {
        return s;
    }
    if s <= x[0] {
        return y[0];
    }
    if s >= x[n - 1] {
        return y[n - 1];
    }
    // Binary search for the segment x[k] <= s < x[k + 1].
    let (mut lo, mut hi) = (0usize, n - 1);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if x[mid] <= s {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let t = (s - x[lo]) / (x[hi] - x[lo]);
    y[lo] + t * (y[hi] - y[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothed_share_and_logit() {
        assert_eq!(smoothed_share([0, 0]), 0.5);
        assert_eq!(smoothed_share([3, 1]), 1.5 / 5.0);
        assert_eq!(smoothed_share([0, 999]), 999.5 / 1000.0);
        assert!((logit(0.75) - 3f64.ln()).abs() < 1e-15);
        assert!((sigmoid(3f64.ln()) - 0.75).abs() < 1e-15);
    }

    #[test]
    fn platt_by_hand() {
        // a = 2, b = -1 at s = 0.75: sigmoid(2 ln 3 - 1) = 9 / (9 + e).
        let c = Calibration::<&[f64]>::Platt { a: 2.0, b: -1.0 };
        let want = 9.0 / (9.0 + core::f64::consts::E);
        assert!((c.of_share(0.75, 0.5) - want).abs() < 1e-15);
        // Identity Platt (a = 1, b = 0) returns the share.
        let id = Calibration::<&[f64]>::Platt { a: 1.0, b: 0.0 };
        assert!((id.of_share(0.3, 0.0) - 0.3).abs() < 1e-15);
        assert_eq!(
            Calibration::<&[f64]>::Identity.p_mature([1, 3], 0.2),
            3.5 / 5.0
        );
        assert!(
            Calibration::<&[f64]>::Platt {
                a: f64::NAN,
                b: 0.0
            }
            .validate()
            .is_err()
        );
        // With the coloured share: a = 2, b = -1, c = 4 at s = 0.75, k = 0.75:
        // sigmoid(2 ln 3 - 1 + 1) = 9 / 10; at k = 0.5 it is plain Platt.
        let pc = Calibration::<&[f64]>::PlattColour {
            a: 2.0,
            b: -1.0,
            c: 4.0,
        };
        assert!((pc.of_share(0.75, 0.75) - 0.9).abs() < 1e-15);
        assert!((pc.of_share(0.75, 0.5) - want).abs() < 1e-15);
        let bad = Calibration::<&[f64]>::PlattColour {
            a: 1.0,
            b: 0.0,
            c: f64::INFINITY,
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn isotonic_interpolates_between_knots() {
        let x = [0.2, 0.5, 0.9];
        let y = [0.1, 0.1, 0.7];
        let c = Calibration::Isotonic { x: &x, y: &y };
        c.validate().unwrap();
        assert_eq!(c.of_share(0.0, 0.5), 0.1);
        assert_eq!(c.of_share(0.35, 0.5), 0.1);
        // Halfway from 0.5 to 0.9: 0.1 + 0.5 * 0.6 = 0.4.
        assert!((c.of_share(0.7, 0.5) - 0.4).abs() < 1e-15);
        assert_eq!(c.of_share(0.9, 0.5), 0.7);
        assert_eq!(c.of_share(1.0, 0.5), 0.7);
        let one = [0.5];
        let c1 = Calibration::Isotonic { x: &one, y: &one };
        assert_eq!(c1.of_share(0.1, 0.5), 0.5);
    }

    #[test]
    fn isotonic_maps_are_validated() {
        let bad_order = Calibration::<&[f64]>::Isotonic {
            x: &[0.2, 0.2],
            y: &[0.1, 0.3],
        };
        assert_eq!(
            bad_order.validate(),
            Err(CalibrationError::Knot {
                index: 1,
                x: 0.2,
                y: 0.3
            })
        );
        let decreasing = Calibration::<&[f64]>::Isotonic {
            x: &[0.2, 0.4],
            y: &[0.5, 0.3],
        };
        assert!(decreasing.validate().is_err());
        let outside = Calibration::<&[f64]>::Isotonic {
            x: &[0.2, 1.5],
            y: &[0.5, 0.6],
        };
        assert!(outside.validate().is_err());
        let nan = Calibration::<&[f64]>::Isotonic {
            x: &[f64::NAN],
            y: &[0.5],
        };
        assert!(nan.validate().is_err());
        let lengths = Calibration::<&[f64]>::Isotonic {
            x: &[0.1, 0.2],
            y: &[0.5],
        };
        assert_eq!(
            lengths.validate(),
            Err(CalibrationError::KnotCount { x: 2, y: 1 })
        );
    }
}
