//! Repeatability (paper sections 2.3.1 and 3.3, Table 5): the consistent
//! classification factor (CCF: share of peppers whose three repetitions get
//! the same class) and the majority classification accuracy (MCA: accuracy of
//! the most common class of the repetitions; an even split counts as
//! immature), per class and method, with a model trained on the whole
//! train + validation set.

use crate::evaluate::{Method, PepperPrediction, outcomes};
use crate::metrics::ratio;
use pepper_core::policy::paper::Costs;
use pepper_core::viewpoint::CANDIDATES;
use serde::Serialize;
use std::collections::BTreeMap;

/// The methods of Table 5 (and `learned` when the predictions carry it).
pub const METHODS: [Method; 4] = [
    Method::Single,
    Method::Dynamic,
    Method::All,
    Method::UpperBound,
];

/// One cell group of Table 5.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepeatabilityRow {
    /// Method.
    pub method: Method,
    /// Class 2..=4, or `None` for all classes.
    pub class: Option<u8>,
    /// Peppers (each with all its repetitions).
    pub n_peppers: u32,
    /// Peppers whose repetitions all agree.
    pub consistent: u32,
    /// Peppers whose majority class is right.
    pub majority_correct: u32,
    /// `consistent / n_peppers`.
    pub ccf: f64,
    /// `majority_correct / n_peppers`.
    pub mca: f64,
}

/// CCF and MCA per method and class from predictions of repetition records.
pub fn table(
    preds: &[PepperPrediction],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
    seed: u64,
) -> Vec<RepeatabilityRow> {
    let mut rows = Vec::new();
    let learned = !preds.is_empty() && preds.iter().all(|p| p.policy.is_some());
    for m in METHODS
        .into_iter()
        .chain(learned.then_some(Method::Learned))
    {
        let outs = outcomes(m, preds, costs, move_times, seed);
        // pepper id -> (class, truth, predicted per repetition)
        let mut by: BTreeMap<u32, (u8, bool, Vec<bool>)> = BTreeMap::new();
        for (p, o) in preds.iter().zip(&outs) {
            by.entry(p.pepper_id)
                .or_insert((p.class, p.mature, Vec::new()))
                .2
                .push(o.predicted_mature);
        }
        for class in [Some(2), Some(3), Some(4), None] {
            let (mut n, mut cons, mut maj) = (0u32, 0u32, 0u32);
            for (c, truth, reps) in by.values() {
                if class.is_some_and(|k| k != *c) {
                    continue;
                }
                n += 1;
                cons += u32::from(reps.iter().all(|&r| r == reps[0]));
                let mature = reps.iter().filter(|&&r| r).count();
                let majority = 2 * mature > reps.len();
                maj += u32::from(majority == *truth);
            }
            rows.push(RepeatabilityRow {
                method: m,
                class,
                n_peppers: n,
                consistent: cons,
                majority_correct: maj,
                ccf: ratio(cons, n),
                mca: ratio(maj, n),
            });
        }
    }
    rows
}
