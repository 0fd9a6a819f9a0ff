//! Confusion counts, the paper's performance measures (eq. 4, and standard
//! sensitivity/specificity, which is what its Table 3 reports under the
//! mislabelled eq. 5-6) and costs (eq. 7).

use serde::Serialize;

/// Confusion counts with mature as the positive class (paper Table 2).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    /// Mature predicted mature.
    pub tp: u32,
    /// Mature predicted immature.
    #[serde(rename = "fn")]
    pub fn_: u32,
    /// Immature predicted immature.
    pub tn: u32,
    /// Immature predicted mature.
    pub fp: u32,
}

/// `a / b`, NaN when `b` is 0 (a measure of no peppers).
pub fn ratio(a: u32, b: u32) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        f64::from(a) / f64::from(b)
    }
}

impl Confusion {
    /// Counts one prediction.
    pub fn add(&mut self, actual_mature: bool, predicted_mature: bool) {
        match (actual_mature, predicted_mature) {
            (true, true) => self.tp += 1,
            (true, false) => self.fn_ += 1,
            (false, false) => self.tn += 1,
            (false, true) => self.fp += 1,
        }
    }
    /// Number of peppers.
    pub fn n(&self) -> u32 {
        self.tp + self.fn_ + self.tn + self.fp
    }
    /// Misclassified peppers.
    pub fn errors(&self) -> u32 {
        self.fn_ + self.fp
    }
    /// Classification accuracy (eq. 4); NaN for no peppers.
    pub fn ca(&self) -> f64 {
        ratio(self.tp + self.tn, self.n())
    }
    /// Sensitivity TP / (TP + FN) (Table 3's "TPR").
    pub fn sensitivity(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }
    /// Specificity TN / (TN + FP) (Table 3's "TNR").
    pub fn specificity(&self) -> f64 {
        ratio(self.tn, self.tn + self.fp)
    }
    /// Misclassification cost `(FN + FP) * c_pepper` (eq. 7, first term).
    pub fn misclassification_cost(&self, c_pepper: f64) -> f64 {
        f64::from(self.errors()) * c_pepper
    }
}

/// Sensing cost `sum_i n_i t_i c_robot` (eq. 7, second term): `n[i]` uses of
/// viewpoint `i + 1` with move time `t[i]`.
pub fn sensing_cost(n: &[u32; 5], t: &[f64; 5], c_robot: f64) -> f64 {
    sensing_time(n, t) * c_robot
}

/// Total move time `sum_i n_i t_i`, s: `n[i]` uses of viewpoint `i + 1` with
/// move time `t[i]`.
pub fn sensing_time(n: &[u32; 5], t: &[f64; 5]) -> f64 {
    n.iter().zip(t).map(|(&n, &t)| f64::from(n) * t).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pepper_core::policy::paper::{C_PEPPER_RED_EUR, C_ROBOT_EUR_PER_S};

    #[test]
    fn paper_red_single_viewpoint_numbers() {
        // Red test set: 36 mature, 18 immature; TP 34, FN 2, TN 15, FP 3
        // (Table 3 single viewpoint and Table 4 misclassification cost).
        let c = Confusion {
            tp: 34,
            fn_: 2,
            tn: 15,
            fp: 3,
        };
        assert_eq!(c.n(), 54);
        assert_eq!((c.ca() * 1000.0).round() / 1000.0, 0.907);
        assert_eq!((c.sensitivity() * 1000.0).round() / 1000.0, 0.944);
        assert_eq!((c.specificity() * 1000.0).round() / 1000.0, 0.833);
        assert!((c.misclassification_cost(C_PEPPER_RED_EUR) - 0.98).abs() < 1e-12);
    }

    #[test]
    fn paper_all_viewpoints_sensing_cost() {
        // 54 peppers x all five extra viewpoints, 44.08 s in total -> EUR 1.13.
        let t = [8.0, 9.0, 10.0, 9.08, 8.0];
        assert!((t.iter().sum::<f64>() - 44.08).abs() < 1e-12);
        let cost = sensing_cost(&[54; 5], &t, C_ROBOT_EUR_PER_S);
        assert_eq!((cost * 100.0).round() / 100.0, 1.13);
        // Red dynamic: 3.14 s average over 54 peppers -> EUR 0.08.
        let mean_time_s = 314.0 / 100.0; // Table 4's 3.14 s, not pi
        let dyn_cost = 54.0 * mean_time_s * C_ROBOT_EUR_PER_S;
        assert_eq!((dyn_cost * 100.0).round() / 100.0, 0.08);
    }

    #[test]
    fn counting_and_empty_sets() {
        let mut c = Confusion::default();
        assert!(c.ca().is_nan());
        c.add(true, true);
        c.add(true, false);
        c.add(false, true);
        c.add(false, false);
        c.add(false, false);
        assert_eq!(
            c,
            Confusion {
                tp: 1,
                fn_: 1,
                tn: 2,
                fp: 1
            }
        );
        assert_eq!(c.ca(), 0.6);
        assert_eq!(c.sensitivity(), 0.5);
        assert!((c.specificity() - 2.0 / 3.0).abs() < 1e-15);
    }
}
