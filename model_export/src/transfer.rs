//! Transfer evaluation: train on one dataset, classify another (issue 23 §3).
//!
//! A robot is trained once and then used for a season on peppers it has never
//! seen, from another field, another light and another year. Leave-one-out on
//! one dataset (the paper's evaluation, [`crate::evaluate`]) measures peppers
//! that share everything with their training peppers but themselves; this
//! module measures the robot's case instead:
//!
//! * one model (PCA, forest, regression and, where the records have every view
//!   set, the learned policy with its nested cross-fitted calibration) is
//!   trained on **all** main-set peppers of dataset A (both splits, as
//!   `pepper-train train` does);
//! * it classifies every main-set pepper of dataset B, and the methods of
//!   [`crate::evaluate::Method`] run on those predictions exactly as they run
//!   on leave-one-out predictions;
//! * B's two splits are reported apart (the train split, whose classes follow
//!   Table 1, and the class-balanced validation split), beside leave-one-out on
//!   B, so that the cost of transfer is the difference of two numbers measured
//!   on the same peppers.
//!
//! The certainty the agent reports with a learned verdict is measured by
//! [`verdict_ece`]: the expected calibration error of `P(verdict right)` at the
//! verdict against whether it was right.

use crate::evaluate::{LearnedSettings, Method, Outcome, PepperPrediction, outcomes, predict_with};
use crate::policy_fit::PolicyOptions;
use crate::records::{PepperFeatures, main_set};
use crate::report::{self, Settings, VarietyEvaluation, ece};
use crate::train::{self, TrainParams};
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use pepper_core::Variety;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write;

/// The transfer report's schema name (`pepper-train evaluate --train A --test B --json`).
pub const TRANSFER_SCHEMA: &str = "pepper-transfer-v1";

/// Predictions of one model trained on dataset A for dataset B's main set.
#[derive(Debug, Clone)]
pub struct TransferPredictions {
    /// B's train split (non-validation peppers), in B's order.
    pub train_split: Vec<PepperPrediction>,
    /// B's validation split, in B's order.
    pub validation_split: Vec<PepperPrediction>,
}

/// Trains one model on every main-set pepper of `train` (one variety, both
/// splits; repeatability records are ignored) and classifies every main-set
/// pepper of `test` with it. `learned`: fit the learned policy too (needs
/// every view set in the training records) and give the test peppers its
/// input. Trees run on the current rayon pool; `progress` advances per tree.
pub fn transfer_predictions(
    train: &[PepperFeatures],
    test: &[PepperFeatures],
    params: TrainParams,
    learned: Option<(PolicyOptions, LearnedSettings)>,
    progress: Option<&ProgressBar>,
) -> Result<TransferPredictions> {
    let (train_set, test_set) = (main_set(train), main_set(test));
    let variety = match train_set.first() {
        Some(p) => p.variety,
        None => bail!("no main-set peppers to train on"),
    };
    if let Some(p) = train_set
        .iter()
        .chain(&test_set)
        .find(|p| p.variety != variety)
    {
        bail!(
            "transfer needs records of one variety: {variety} and {} (pepper {})",
            p.variety,
            p.pepper_id
        );
    }
    if test_set.is_empty() {
        bail!("no main-set {variety} peppers to test on");
    }
    let model =
        train::train_with_policy(&train_set, params, learned.as_ref().map(|l| &l.0), progress)?;
    let settings = learned.map(|l| l.1);
    let preds: Vec<(bool, PepperPrediction)> = test_set
        .par_iter()
        .map(|p| (p.validation, predict_with(&model, p, settings)))
        .collect();
    let (validation, train_split): (Vec<_>, Vec<_>) = preds.into_iter().partition(|(v, _)| *v);
    Ok(TransferPredictions {
        train_split: train_split.into_iter().map(|(_, p)| p).collect(),
        validation_split: validation.into_iter().map(|(_, p)| p).collect(),
    })
}

/// Expected calibration error ([`ece`], 10 bins) of the learned method's
/// verdicts: the certainty it reports, `P(verdict right)` (the calibrated
/// `P(mature)` for a mature verdict, its complement for an immature one),
/// against whether the verdict was right. `None` without the learned method
/// or without peppers.
pub fn verdict_ece(preds: &[PepperPrediction], settings: &Settings) -> Option<f64> {
    if preds.is_empty() || preds.iter().any(|p| p.policy.is_none()) {
        return None;
    }
    let outs = outcomes(
        Method::Learned,
        preds,
        settings.costs,
        &settings.move_times_s,
        settings.seed,
    );
    verdict_pairs(preds, &outs).map(|p| ece(&p))
}

/// The certainty a verdict reports, `P(verdict right)`: the calibrated
/// `p_mature` for a mature verdict, its complement for an immature one.
pub fn verdict_certainty(p_mature: f64, called_mature: bool) -> f64 {
    if called_mature {
        p_mature
    } else {
        1.0 - p_mature
    }
}

/// The learned method's (certainty, right) pair of every pepper: `outs` are
/// its outcomes on `preds`; `None` if one has no calibrated `P(mature)`.
pub fn verdict_pairs(preds: &[PepperPrediction], outs: &[Outcome]) -> Option<Vec<(f64, bool)>> {
    preds
        .iter()
        .zip(outs)
        .map(|(p, o)| {
            let certainty = verdict_certainty(o.p_mature?, o.predicted_mature);
            Some((certainty, o.predicted_mature == p.mature))
        })
        .collect()
}

/// One set of predictions, evaluated: every method, and the verdict ECE.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitEvaluation {
    /// What was classified: `loo` (leave-one-out on B's train split),
    /// `train` or `validation` (B's split, by the model trained on A).
    pub split: &'static str,
    /// The methods' figures on it, as `pepper-train evaluate` reports them.
    pub evaluation: VarietyEvaluation,
    /// [`verdict_ece`]; absent without the learned method.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verdict_ece: Option<f64>,
}

impl SplitEvaluation {
    /// Evaluates `preds` at `settings`.
    pub fn new(
        split: &'static str,
        variety: Variety,
        preds: &[PepperPrediction],
        settings: Settings,
        seconds: f64,
    ) -> Self {
        SplitEvaluation {
            split,
            evaluation: report::variety_evaluation(variety, preds, settings, seconds),
            verdict_ece: verdict_ece(preds, &settings),
        }
    }
}

/// The transfer evaluation of one variety.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VarietyTransfer {
    /// Variety.
    pub variety: Variety,
    /// Dataset A, trained on (as given on the command line).
    pub train: String,
    /// Dataset B, classified.
    pub test: String,
    /// Leave-one-out on B (absent with `--no-loo`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loo: Option<SplitEvaluation>,
    /// B's train split, classified by A's model.
    pub train_split: SplitEvaluation,
    /// B's validation split, classified by A's model.
    pub validation_split: SplitEvaluation,
}

/// The transfer JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransferReport {
    /// [`TRANSFER_SCHEMA`].
    pub schema: &'static str,
    /// Per variety.
    pub varieties: Vec<VarietyTransfer>,
}

impl VarietyTransfer {
    /// The evaluated sets in table order: leave-one-out (if run), then B's
    /// train and validation splits.
    pub fn splits(&self) -> impl Iterator<Item = &SplitEvaluation> {
        self.loo
            .iter()
            .chain([&self.train_split, &self.validation_split])
    }
}

/// The comparison as a text table: per method and evaluated set, CA,
/// sensitivity, specificity and eq. 7 cost per pepper, and the transfer's CA
/// minus leave-one-out's; the learned method's verdict ECE last.
pub fn comparison_table(t: &VarietyTransfer) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Transfer ({}): trained on {}, classified {}",
        t.variety, t.train, t.test
    );
    let _ = writeln!(
        s,
        "{:<30} {:<10} {:>4} {:>6} {:>6} {:>6} {:>7} {:>7}",
        "method", "set", "n", "CA", "sens", "spec", "EUR/pep", "CA-LOO"
    );
    let loo_ca = |m: Method| {
        t.loo.as_ref().and_then(|l| {
            l.evaluation
                .methods
                .iter()
                .find(|r| r.method == m)
                .map(|r| r.ca)
        })
    };
    let methods: Vec<Method> = t
        .train_split
        .evaluation
        .methods
        .iter()
        .map(|r| r.method)
        .collect();
    for m in methods {
        for split in t.splits() {
            let Some(r) = split.evaluation.methods.iter().find(|r| r.method == m) else {
                continue;
            };
            // Leave-one-out classifies B's train split: only that split's
            // difference compares the same peppers.
            let delta = match (split.split, loo_ca(m)) {
                ("train", Some(l)) => format!("{:+.3}", r.ca - l),
                _ => String::from("-"),
            };
            let _ = writeln!(
                s,
                "{:<30} {:<10} {:>4} {:>6} {:>6} {:>6} {:>7.3} {:>7}",
                m.title(),
                split.split,
                split.evaluation.n_test_peppers,
                f3(r.ca),
                f3(r.sensitivity),
                f3(r.specificity),
                r.cost_per_pepper,
                delta
            );
        }
    }
    for split in t.splits() {
        if let Some(e) = split.verdict_ece {
            let _ = writeln!(
                s,
                "learned verdict ECE ({}, 10 bins): {}",
                split.split,
                f3(e)
            );
        }
    }
    s
}

fn f3(x: f64) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{x:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::predict;
    use crate::synth::{self, SynthSpec};
    use pepper_core::viewpoint::CANDIDATES;

    fn params() -> TrainParams {
        TrainParams {
            n_trees: 40,
            m_try: 2,
            seed: 3,
            immature_weight: 1,
        }
    }

    #[test]
    fn every_main_set_pepper_of_b_lands_in_its_split_in_order() {
        let a = synth::dataset(Variety::Red, &SynthSpec::small(), 1);
        let b = synth::dataset(Variety::Red, &SynthSpec::small(), 2);
        let t = transfer_predictions(&a, &b, params(), None, None).unwrap();
        let main = main_set(&b);
        let ids = |v: bool| -> Vec<u32> {
            main.iter()
                .filter(|p| p.validation == v)
                .map(|p| p.pepper_id)
                .collect()
        };
        let got = |s: &[PepperPrediction]| -> Vec<u32> { s.iter().map(|p| p.pepper_id).collect() };
        // SynthSpec::small: 17 main peppers, one validation pepper per class.
        assert_eq!(got(&t.validation_split), ids(true));
        assert_eq!(t.validation_split.len(), 3);
        assert_eq!(got(&t.train_split), ids(false));
        assert_eq!(t.train_split.len(), 14);
        assert!(t.train_split.iter().all(|p| p.repetition.is_none()));
    }

    #[test]
    fn the_model_is_the_one_train_makes_from_all_of_a() {
        let a = synth::dataset(Variety::Yellow, &SynthSpec::small(), 4);
        let b = synth::dataset(Variety::Yellow, &SynthSpec::small(), 5);
        let t = transfer_predictions(&a, &b, params(), None, None).unwrap();
        let model = train::train_with_policy(&main_set(&a), params(), None, None).unwrap();
        let want: Vec<PepperPrediction> = b
            .iter()
            .filter(|p| p.repetition.is_none() && !p.validation)
            .map(|p| predict(&model, p))
            .collect();
        assert_eq!(t.train_split, want);
    }

    #[test]
    fn mixed_varieties_and_empty_sets_are_refused() {
        let red = synth::dataset(Variety::Red, &SynthSpec::small(), 1);
        let yellow = synth::dataset(Variety::Yellow, &SynthSpec::small(), 2);
        let e = transfer_predictions(&red, &yellow, params(), None, None).unwrap_err();
        assert!(format!("{e}").contains("one variety"), "{e}");
        let e = transfer_predictions(&red, &[], params(), None, None).unwrap_err();
        assert!(
            format!("{e}").contains("no main-set red peppers to test"),
            "{e}"
        );
        let e = transfer_predictions(&[], &red, params(), None, None).unwrap_err();
        assert!(
            format!("{e}").contains("no main-set peppers to train"),
            "{e}"
        );
    }

    fn outcome(predicted_mature: bool, p_mature: Option<f64>) -> Outcome {
        Outcome {
            predicted_mature,
            added: None,
            all_views: false,
            learned: [0; CANDIDATES],
            p_mature,
        }
    }

    #[test]
    fn a_verdict_reports_the_certainty_of_what_it_called() {
        let b = synth::dataset(Variety::Red, &SynthSpec::small(), 2);
        let a = synth::dataset(Variety::Red, &SynthSpec::small(), 1);
        let t = transfer_predictions(&a, &b, params(), None, None).unwrap();
        // Two peppers: pick one mature and one immature.
        let m = t.train_split.iter().find(|p| p.mature).unwrap().clone();
        let i = t.train_split.iter().find(|p| !p.mature).unwrap().clone();
        let preds = [m.clone(), i.clone(), m, i];
        let outs = [
            outcome(true, Some(0.9)),   // mature called mature at 0.9: (0.9, right)
            outcome(false, Some(0.3)),  // immature called immature at P = 0.7: right
            outcome(false, Some(0.25)), // mature called immature at 0.75: wrong
            outcome(true, Some(0.6)),   // immature called mature at 0.6: wrong
        ];
        let pairs = verdict_pairs(&preds, &outs).unwrap();
        let want = [(0.9, true), (0.7, true), (0.75, false), (0.6, false)];
        for (g, w) in pairs.iter().zip(want) {
            assert!((g.0 - w.0).abs() < 1e-12 && g.1 == w.1, "{g:?} vs {w:?}");
        }
        // Bins: 0.6 -> [0.6, 0.7): |0.6 - 0| = 0.6; 0.7 and 0.75 -> [0.7, 0.8):
        // |0.725 - 0.5| = 0.225 (x2 peppers); 0.9 -> |0.9 - 1| = 0.1.
        let want_ece = (0.6 + 2.0 * 0.225 + 0.1) / 4.0;
        assert!((ece(&pairs) - want_ece).abs() < 1e-12, "{}", ece(&pairs));
        // A pepper without a calibrated probability: no verdict ECE.
        assert_eq!(verdict_pairs(&preds[..1], &[outcome(true, None)]), None);
    }
}
