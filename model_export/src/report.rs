//! JSON reports (schema in `docs/evaluation.md`) and the paper-style text tables.

use crate::evaluate::{self, LearnedSettings, Method, MethodResult, PepperPrediction, outcomes};
use crate::metrics::ratio;
use crate::occlusion::{self, BandEvaluation};
use crate::repeatability::{METHODS, RepeatabilityRow};
use crate::sensitivity::SweepPoint;
use pepper_core::Variety;
use pepper_core::model::Classification;
use pepper_core::model::Regression;
use pepper_core::policy::learned::verdict::bayes;
use pepper_core::policy::paper::Costs;
use pepper_core::policy::{MAX_VIEWS, VIEW_SETS, view_count};
use pepper_core::viewpoint::CANDIDATES;
use serde::Serialize;
use std::fmt::Write;

/// Schema name of the evaluation JSON.
pub const EVALUATION_SCHEMA: &str = "pepper-evaluation-v1";
/// Schema name of the sensitivity JSON.
pub const SENSITIVITY_SCHEMA: &str = "pepper-sensitivity-v1";
/// Schema name of the repeatability JSON.
pub const REPEATABILITY_SCHEMA: &str = "pepper-repeatability-v1";

/// Training settings echoed in reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Settings {
    /// Trees.
    pub trees: usize,
    /// Components per split.
    pub m_try: usize,
    /// Seed.
    pub seed: u64,
    /// Costs.
    pub costs: Costs,
    /// Move times of viewpoints 1..=5, s.
    pub move_times_s: [f64; CANDIDATES],
    /// The learned method's error costs and view limit (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned: Option<LearnedSettings>,
}

/// One left-out pepper, as classified.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PredictionRecord {
    /// Pepper id.
    pub pepper_id: u32,
    /// Repetition or null.
    pub repetition: Option<u8>,
    /// Class.
    pub class: u8,
    /// Truth.
    pub mature: bool,
    /// Votes `[immature, mature]` of view 0.
    pub view0_votes: [u32; 2],
    /// Votes of 0+1..0+5.
    pub pair_votes: [[u32; 2]; CANDIDATES],
    /// Votes of all six.
    pub all_votes: [u32; 2],
    /// Regression of the fold's model.
    pub regression: Regression,
    /// The dynamic method's added viewpoint, or null.
    pub dynamic_added: Option<u8>,
    /// The upper bound's added viewpoint, or null.
    pub upper_bound_added: Option<u8>,
    /// The learned method's added viewpoints in order (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned_added: Option<Vec<u8>>,
    /// The learned method's verdict.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned_mature: Option<bool>,
    /// The learned method's calibrated P(mature) at its verdict.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned_p_mature: Option<f64>,
    /// Votes `[immature, mature]` of every view set (index: bit `i - 1` =
    /// viewpoint `i`), absent without the learned method.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub set_votes: Option<Vec<[u32; 2]>>,
    /// Visible fraction of the target in viewpoint 0 by the dataset's truth,
    /// absent without truth (lab and real datasets).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub visible_fraction: Option<f32>,
    /// What each candidate 1..=5 would reveal from viewpoint 0, absent
    /// without reveal shares.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reveal: Option<[f32; CANDIDATES]>,
    /// The reveal method's added viewpoint, or null; absent without reveal
    /// shares.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reveal_added: Option<Option<u8>>,
}

/// The evaluation of one variety.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VarietyEvaluation {
    /// Variety.
    pub variety: Variety,
    /// Left-out peppers.
    pub n_test_peppers: usize,
    /// Settings.
    pub settings: Settings,
    /// Methods in table order.
    pub methods: Vec<MethodResult>,
    /// The methods per occlusion band of the target from viewpoint 0
    /// ([`crate::occlusion`]); absent unless every test pepper has truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub occlusion_bands: Option<Vec<BandEvaluation>>,
    /// Share of fired peppers where dynamic picked the upper bound's viewpoint.
    pub dynamic_matches_upper_bound: f64,
    /// Mean regression over the folds.
    pub mean_regression: Regression,
    /// Expected calibration error of the test predictions by view count,
    /// before (vote share, majority) and after (calibrated, Bayes verdict);
    /// absent without the learned method.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Vec<EceRow>>,
    /// Per-pepper predictions.
    pub predictions: Vec<PredictionRecord>,
    /// Wall time of the leave-one-out run, s.
    pub seconds: f64,
}

/// Expected calibration error of one view count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct EceRow {
    /// Views merged (1, 2, 3, 6, ...).
    pub views: usize,
    /// Test classifications (peppers x view sets of that count).
    pub n: usize,
    /// ECE of the winner's vote share against the majority vote's correctness.
    pub before: f64,
    /// ECE of the calibrated probability of the Bayes verdict against its correctness.
    pub after: f64,
}

/// The ECE rows as a text table.
pub fn ece_table(rows: &[EceRow]) -> String {
    let mut s = String::from(
        "Expected calibration error (test predictions, 10 bins)\nviews      n  before   after\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:>5} {:>6} {:>7} {:>7}",
            r.views,
            r.n,
            f3(r.before),
            f3(r.after)
        );
    }
    s
}

/// Bins of [`ece`].
pub const ECE_BINS: usize = 10;

/// Expected calibration error of (confidence, correct) pairs: 10 equal-width
/// bins on [0, 1] (a confidence of exactly 1 in the last),
/// `sum_b n_b / n * |mean confidence_b - accuracy_b|`; NaN for no pairs.
pub fn ece(pairs: &[(f64, bool)]) -> f64 {
    if pairs.is_empty() {
        return f64::NAN;
    }
    let mut bins = [(0.0f64, 0.0f64, 0u32); ECE_BINS];
    for &(c, ok) in pairs {
        let b = ((c * ECE_BINS as f64) as usize).min(ECE_BINS - 1);
        bins[b].0 += c;
        bins[b].1 += f64::from(u8::from(ok));
        bins[b].2 += 1;
    }
    let n = pairs.len() as f64;
    bins.iter()
        .filter(|b| b.2 > 0)
        .map(|b| f64::from(b.2) / n * ((b.0 - b.1) / f64::from(b.2)).abs())
        .sum()
}

/// ECE before and after calibration of the test predictions, per view count
/// (each pepper's every view set, classified by its fold's model and calibrated
/// by its fold's maps).
pub fn calibration_rows(preds: &[PepperPrediction], costs: Costs) -> Option<Vec<EceRow>> {
    if preds.is_empty() || preds.iter().any(|p| p.policy.is_none()) {
        return None;
    }
    let mut rows = Vec::new();
    for k in 1..=MAX_VIEWS {
        let (mut before, mut after) = (Vec::new(), Vec::new());
        for p in preds {
            let Some(l) = &p.policy else { continue };
            let policy = l.fitted.policy();
            let d = l.settings.resolve(costs);
            for m in 0..VIEW_SETS as u8 {
                if view_count(m) != k {
                    continue;
                }
                let votes = l.record.votes[usize::from(m)];
                let c = Classification::from_votes(votes);
                before.push((c.certainty, c.mature == p.mature));
                let v = bayes(
                    policy.p_mature(m, votes, l.record.coloured[usize::from(m)]),
                    &d,
                );
                after.push((v.p_right, v.mature == p.mature));
            }
        }
        rows.push(EceRow {
            views: k,
            n: before.len(),
            before: ece(&before),
            after: ece(&after),
        });
    }
    Some(rows)
}

/// The evaluation JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvaluationReport {
    /// [`EVALUATION_SCHEMA`].
    pub schema: &'static str,
    /// Per variety.
    pub varieties: Vec<VarietyEvaluation>,
}

/// Builds the evaluation of one variety from its LOO predictions.
pub fn variety_evaluation(
    variety: Variety,
    preds: &[PepperPrediction],
    settings: Settings,
    seconds: f64,
) -> VarietyEvaluation {
    let Settings {
        costs,
        move_times_s: mt,
        seed,
        ..
    } = settings;
    let n = preds.len().max(1) as f64;
    let methods = evaluate::all_methods(preds, costs, &mt, seed);
    let names: Vec<Method> = methods.iter().map(|m| m.method).collect();
    VarietyEvaluation {
        variety,
        n_test_peppers: preds.len(),
        settings,
        occlusion_bands: occlusion::band_evaluations(preds, &names, costs, &mt, seed),
        methods,
        dynamic_matches_upper_bound: evaluate::dynamic_matches_upper_bound(preds, costs, &mt),
        mean_regression: Regression {
            intercept: preds.iter().map(|p| p.regression.intercept).sum::<f64>() / n,
            slope: preds.iter().map(|p| p.regression.slope).sum::<f64>() / n,
        },
        calibration: calibration_rows(preds, costs),
        predictions: prediction_records(preds, settings),
        seconds,
    }
}

/// The per-pepper records of `preds`, with the viewpoints the dynamic method,
/// the upper bound and (with reveal shares) the reveal method add at
/// `settings`.
pub fn prediction_records(preds: &[PepperPrediction], settings: Settings) -> Vec<PredictionRecord> {
    let Settings {
        costs,
        move_times_s: mt,
        seed,
        ..
    } = settings;
    let dyn_o = outcomes(Method::Dynamic, preds, costs, &mt, seed);
    let ub_o = outcomes(Method::UpperBound, preds, costs, &mt, seed);
    let le_o = outcomes(Method::Learned, preds, costs, &mt, seed);
    let re_o = outcomes(Method::Reveal, preds, costs, &mt, seed);
    preds
        .iter()
        .zip(dyn_o.iter().zip(&ub_o))
        .zip(le_o.iter().zip(&re_o))
        .map(|((p, (d, u)), (l, r))| PredictionRecord {
            pepper_id: p.pepper_id,
            repetition: p.repetition,
            class: p.class,
            mature: p.mature,
            view0_votes: p.view0.votes,
            pair_votes: p.pairs.map(|c| c.votes),
            all_votes: p.all.votes,
            regression: p.regression,
            dynamic_added: d.added,
            upper_bound_added: u.added,
            learned_added: p.policy.as_ref().map(|_| l.learned_added()),
            learned_mature: p.policy.as_ref().map(|_| l.predicted_mature),
            learned_p_mature: l.p_mature,
            set_votes: p.policy.as_ref().map(|l| l.record.votes.to_vec()),
            visible_fraction: p.visible_fraction,
            reveal: p.reveal,
            reveal_added: p.reveal.map(|_| r.added),
        })
        .collect()
}

fn f3(x: f64) -> String {
    if x.is_nan() {
        "  -  ".into()
    } else {
        format!("{x:.3}")
    }
}

/// Table 3 (CA, sensitivity, specificity; CA per class for dynamic).
pub fn table3(e: &VarietyEvaluation) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Table 3 ({} peppers, n = {}): CA, sensitivity TP/(TP+FN), specificity TN/(TN+FP)",
        e.variety, e.n_test_peppers
    );
    let _ = writeln!(
        s,
        "{:<29} {:<5} {:>6} {:>6} {:>6}   TP FN TN FP",
        "Method", "Class", "CA", "Sens.", "Spec."
    );
    for m in &e.methods {
        if m.method == Method::Dynamic {
            for (class, c) in &m.per_class {
                let ca = ratio(c.correct, c.n);
                let _ = writeln!(s, "{:<29} {:<5} {:>6}", m.method.title(), class, f3(ca));
            }
        }
        let c = m.confusion;
        let _ = writeln!(
            s,
            "{:<29} {:<5} {:>6} {:>6} {:>6}   {:>2} {:>2} {:>2} {:>2}",
            m.method.title(),
            "All",
            f3(m.ca),
            f3(m.sensitivity),
            f3(m.specificity),
            c.tp,
            c.fn_,
            c.tn,
            c.fp
        );
    }
    s
}

/// Table 4 (additional viewpoints, cycle time, costs).
pub fn table4(e: &VarietyEvaluation) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Table 4 ({} peppers, c_pepper {} EUR, c_robot {:.3e} EUR/s)",
        e.variety, e.settings.costs.c_pepper, e.settings.costs.c_robot
    );
    let _ = write!(s, "{:<40}", "");
    for m in &e.methods {
        let _ = write!(s, " {:>12}", m.method.short());
    }
    let _ = writeln!(s);
    let row = |s: &mut String, name: &str, f: &dyn Fn(&MethodResult) -> String| {
        let _ = write!(s, "{name:<40}");
        for m in &e.methods {
            let _ = write!(s, " {:>12}", f(m));
        }
        let _ = writeln!(s);
    };
    row(&mut s, "Peppers using additional viewpoint(s) (%)", &|m| {
        format!("{:.0}%", 100.0 * m.share_additional)
    });
    row(&mut s, "Average additional cycle time (s)", &|m| {
        format!("{:.2}", m.mean_additional_time_s)
    });
    row(&mut s, "Costs: misclassification (EUR)", &|m| {
        format!("{:.2}", m.misclassification_cost)
    });
    row(&mut s, "Costs: additional sensing (EUR)", &|m| {
        format!("{:.2}", m.sensing_cost)
    });
    row(&mut s, "Costs: total (EUR)", &|m| {
        format!("{:.2}", m.total_cost)
    });
    row(&mut s, "Costs per pepper (EUR/piece)", &|m| {
        format!("{:.3}", m.cost_per_pepper)
    });
    if e.dynamic_matches_upper_bound.is_finite() {
        let _ = writeln!(
            s,
            "Dynamic chose the upper bound's viewpoint for {:.0}% of the peppers it added one for",
            100.0 * e.dynamic_matches_upper_bound
        );
    } else {
        let _ = writeln!(
            s,
            "Dynamic added no viewpoint, so there is no share of its choices to compare with the upper bound's"
        );
    }
    s
}

/// A sensitivity sweep as a short text table (every 10th point; the learned
/// method's CA and average views when the points carry it).
pub fn sweep_table(title: &str, points: &[SweepPoint]) -> String {
    let learned = !points.is_empty() && points.iter().all(|p| p.ca_learned.is_some());
    let mut s = format!(
        "{title}\n{:>10} {:>10} {:>8} {:>8} {:>8}",
        "c_pepper", "c_robot", "views", "CA dyn", "CA ub"
    );
    if learned {
        let _ = write!(s, " {:>8} {:>10}", "CA lrn", "views lrn");
    }
    s.push('\n');
    for p in points
        .iter()
        .step_by(10.max(points.len() / 10))
        .chain(points.last())
    {
        let _ = write!(
            s,
            "{:>10.3} {:>10.2e} {:>8.3} {:>8} {:>8}",
            p.c_pepper,
            p.c_robot,
            p.avg_viewpoints,
            f3(p.ca_dynamic),
            f3(p.ca_upper_bound)
        );
        if let (Some(ca), Some(v)) = (p.ca_learned, p.avg_viewpoints_learned) {
            let _ = write!(s, " {:>8} {:>10.3}", f3(ca), v);
        }
        s.push('\n');
    }
    s
}

/// The sensitivity JSON of one variety.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VarietySensitivity {
    /// Variety.
    pub variety: Variety,
    /// Settings (the fixed cost of each sweep is taken from here).
    pub settings: Settings,
    /// `c_pepper` sweep (Figure 8).
    pub c_pepper_sweep: Vec<SweepPoint>,
    /// `c_robot` sweep (Figure 9).
    pub c_robot_sweep: Vec<SweepPoint>,
}

/// The sensitivity JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensitivityReport {
    /// [`SENSITIVITY_SCHEMA`].
    pub schema: &'static str,
    /// Per variety.
    pub varieties: Vec<VarietySensitivity>,
}

/// The repeatability JSON of one variety.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VarietyRepeatability {
    /// Variety.
    pub variety: Variety,
    /// Settings.
    pub settings: Settings,
    /// Table 5 rows.
    pub rows: Vec<RepeatabilityRow>,
    /// Per-repetition predictions.
    pub predictions: Vec<PredictionRecord>,
}

/// The repeatability JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RepeatabilityReport {
    /// [`REPEATABILITY_SCHEMA`].
    pub schema: &'static str,
    /// Per variety.
    pub varieties: Vec<VarietyRepeatability>,
}

/// Table 5 (CCF and MCA per class and method).
pub fn table5(variety: Variety, rows: &[RepeatabilityRow]) -> String {
    let mut s = format!("Table 5 ({variety} peppers): CCF / MCA\n{:<6}", "Class");
    let methods: Vec<Method> = METHODS
        .into_iter()
        .chain(
            rows.iter()
                .any(|r| r.method == Method::Learned)
                .then_some(Method::Learned),
        )
        .collect();
    for &m in &methods {
        let _ = write!(s, " {:>13}", m.short());
    }
    let _ = writeln!(s);
    for class in [Some(2u8), Some(3), Some(4), None] {
        let name = class.map_or("All".to_string(), |c| c.to_string());
        let _ = write!(s, "{name:<6}");
        for &m in &methods {
            if let Some(r) = rows.iter().find(|r| r.method == m && r.class == class) {
                let cell = format!("{:.2} / {:.2}", r.ccf, r.mca);
                let _ = write!(s, " {cell:>13}");
            }
        }
        let n = rows
            .iter()
            .find(|r| r.class == class)
            .map_or(0, |r| r.n_peppers);
        let _ = writeln!(s, "   (n = {n})");
    }
    s
}
