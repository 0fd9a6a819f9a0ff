//! The evaluation by occlusion of the target (issue 22 section 5): every
//! method's figures over the test peppers of each occlusion band.
//!
//! A pepper's occlusion is `1 - visible fraction` of its target in viewpoint
//! 0, from the dataset's truth (simulated greenhouse shots,
//! `docs/dataset-format.md`); the bands are 0-20, 20-40, 40-60, 60-80 % and
//! 80-100 % (the few shots the view's pose errors and sway push past the
//! scene's 80 % limit), each closed below and open above, the last closed at
//! 100 %. Lab and real datasets have no truth, so their evaluation has no
//! bands (not one band of everything): an occlusion never measured is not 0.

use crate::evaluate::{self, Method, MethodResult, PepperPrediction};
use pepper_core::policy::paper::Costs;
use pepper_core::viewpoint::CANDIDATES;
use serde::Serialize;
use std::fmt::Write;

/// Number of occlusion bands.
pub const BANDS: usize = 5;

/// The bands' occlusion limits, percent: band `k` holds occlusions in
/// `[BAND_PERCENT[k], BAND_PERCENT[k + 1])`, the last also 100 %.
pub const BAND_PERCENT: [u8; BANDS + 1] = [0, 20, 40, 60, 80, 100];

/// The visible fractions at the bands' lower occlusion limits 20..=80 %:
/// band `k` holds visible fractions `f` with `VISIBLE_AT[k] < f <=
/// VISIBLE_AT[k - 1]`.
const VISIBLE_AT: [f32; BANDS - 1] = [0.8, 0.6, 0.4, 0.2];

/// The band (0..BANDS) of a target with `visible_fraction` (0..=1) visible
/// in viewpoint 0: occlusion exactly 20 % is in band 1 (20-40 %).
///
/// The comparison is on the `f32` fraction against the `f32` limits, which is
/// exact for fractions of pixel counts: a `target / silhouette` ratio of a
/// silhouette of `s` pixels differs from 0.8, 0.6, 0.4 or 0.2 by at least
/// `1 / (5 s)` unless equal, more than half an `f32` step there for `s`
/// below 6 million pixels, and rounding to `f32` hits the limit exactly when
/// equal.
pub fn band_of(visible_fraction: f32) -> usize {
    VISIBLE_AT
        .iter()
        .filter(|&&at| visible_fraction <= at)
        .count()
}

/// A band's name, `0-20` .. `80-100` (percent occlusion).
pub fn band_name(band: usize) -> String {
    format!("{}-{}", BAND_PERCENT[band], BAND_PERCENT[band + 1])
}

/// Every method's figures over the test peppers of one band.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BandEvaluation {
    /// `0-20`, `20-40`, `40-60`, `60-80`, `80-100` (percent occlusion).
    pub band: String,
    /// Lower occlusion limit (included), 0..=1.
    pub occlusion_min: f64,
    /// Upper occlusion limit (excluded, but for the last band), 0..=1.
    pub occlusion_max: f64,
    /// Test peppers in the band.
    pub n: usize,
    /// The methods of the whole evaluation, in its order, over these peppers
    /// (CA `null` for an empty band).
    pub methods: Vec<MethodResult>,
}

/// The bands of `preds` (all five, empty ones with `n` 0), each with
/// `methods` at the evaluation's costs, move times and seed; `None` unless
/// every prediction has a visible fraction (and there is one at least). The
/// bands' confusion counts, uses and costs add up to the whole evaluation's.
pub fn band_evaluations(
    preds: &[PepperPrediction],
    methods: &[Method],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
    seed: u64,
) -> Option<Vec<BandEvaluation>> {
    let fractions: Vec<f32> = preds
        .iter()
        .map(|p| p.visible_fraction)
        .collect::<Option<_>>()?;
    if fractions.is_empty() {
        return None;
    }
    Some(
        (0..BANDS)
            .map(|band| {
                let in_band: Vec<PepperPrediction> = preds
                    .iter()
                    .zip(&fractions)
                    .filter(|&(_, &f)| band_of(f) == band)
                    .map(|(p, _)| p.clone())
                    .collect();
                BandEvaluation {
                    band: band_name(band),
                    occlusion_min: f64::from(BAND_PERCENT[band]) / 100.0,
                    occlusion_max: f64::from(BAND_PERCENT[band + 1]) / 100.0,
                    n: in_band.len(),
                    methods: methods
                        .iter()
                        .map(|&m| {
                            let outs = evaluate::outcomes(m, &in_band, costs, move_times, seed);
                            evaluate::summarise(m, &in_band, &outs, costs, move_times)
                        })
                        .collect(),
                }
            })
            .collect(),
    )
}

/// The bands as a text table: per band its peppers and each method's CA and
/// cost per pepper (EUR), then the overall row.
pub fn band_table(
    variety: pepper_core::Variety,
    bands: &[BandEvaluation],
    overall: &[MethodResult],
) -> String {
    let mut s = format!(
        "CA / cost per pepper (EUR) by occlusion of the target from viewpoint 0 \
         ({variety} peppers; occlusion = 1 - visible fraction by the truth)\n{:<10} {:>4}",
        "occlusion", "n"
    );
    for m in overall {
        let _ = write!(s, " {:>15}", m.method.short());
    }
    s.push('\n');
    let cell = |m: &MethodResult| {
        let ca = if m.ca.is_nan() {
            "  -  ".to_string()
        } else {
            format!("{:.3}", m.ca)
        };
        format!("{ca} / {:.3}", m.cost_per_pepper)
    };
    for b in bands {
        let _ = write!(s, "{:<10} {:>4}", format!("{} %", b.band), b.n);
        for m in &b.methods {
            let _ = write!(s, " {:>15}", cell(m));
        }
        s.push('\n');
    }
    let n: usize = bands.iter().map(|b| b.n).sum();
    let _ = write!(s, "{:<10} {:>4}", "all", n);
    for m in overall {
        let _ = write!(s, " {:>15}", cell(m));
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::all_methods;
    use pepper_core::model::{Classification, Regression};

    #[test]
    fn band_edges_by_hand() {
        // Occlusion 0 and 100 %.
        assert_eq!(band_of(1.0), 0);
        assert_eq!(band_of(0.0), 4);
        // Exactly 20/40/60/80 % occluded: the upper band.
        assert_eq!(band_of(0.8), 1);
        assert_eq!(band_of(0.6), 2);
        assert_eq!(band_of(0.4), 3);
        assert_eq!(band_of(0.2), 4);
        // As the truth computes fractions of pixel counts: 4000 of 5000
        // pixels is 20 % occluded, one pixel more or less crosses the edge,
        // even for a silhouette the size of a whole 640 x 480 frame.
        let f = pepper_formats::dataset::ViewTruth::fraction;
        assert_eq!(band_of(f(4000, 5000)), 1);
        assert_eq!(band_of(f(4001, 5000)), 0);
        assert_eq!(band_of(f(3999, 5000)), 1);
        assert_eq!(band_of(f(245_760, 307_200)), 1);
        assert_eq!(band_of(f(245_761, 307_200)), 0);
        assert_eq!(band_of(f(61_440, 307_200)), 4);
        assert_eq!(band_of(f(61_441, 307_200)), 3);
        assert_eq!(band_of(f(3, 5)), 2);
        assert_eq!(band_of(f(2, 5)), 3);
        // A target never seen (empty silhouette: fraction 0) is fully occluded.
        assert_eq!(band_of(f(0, 0)), 4);
        assert_eq!(
            (0..BANDS).map(band_name).collect::<Vec<_>>(),
            ["0-20", "20-40", "40-60", "60-80", "80-100"]
        );
    }

    fn cls(mature_votes: u32) -> Classification {
        Classification::from_votes([100 - mature_votes, mature_votes])
    }

    /// A certain pepper (no extra view) with `visible_fraction`, right or
    /// wrong from view 0.
    fn pred(id: u32, visible_fraction: Option<f32>, right: bool) -> PepperPrediction {
        let v = if right { 95 } else { 5 };
        PepperPrediction {
            pepper_id: id,
            repetition: None,
            class: 4,
            mature: true,
            entropies: [0.0; CANDIDATES],
            view0: cls(v),
            pairs: [cls(v); CANDIDATES],
            all: cls(95),
            regression: Regression {
                intercept: 0.0,
                slope: 1.0,
            },
            policy: None,
            visible_fraction,
            reveal: None,
        }
    }

    const COSTS: Costs = Costs {
        c_pepper: 0.196,
        c_robot: 4.76e-4,
    };
    const TIMES: [f64; CANDIDATES] = [6.5, 11.29, 8.5, 11.29, 6.5];

    #[test]
    fn bands_split_the_peppers_and_add_up() {
        // Occlusions 5 %, 20 %, 25 %, 25 % (wrong), 90 % (wrong).
        let preds = [
            pred(1, Some(0.95), true),
            pred(2, Some(0.8), true),
            pred(3, Some(0.75), true),
            pred(4, Some(0.75), false),
            pred(5, Some(0.1), false),
        ];
        let methods = Method::ALL;
        let bands = band_evaluations(&preds, &methods, COSTS, &TIMES, 1).unwrap();
        assert_eq!(
            bands.iter().map(|b| b.n).collect::<Vec<_>>(),
            [1, 3, 0, 0, 1]
        );
        assert_eq!(bands[1].band, "20-40");
        assert_eq!((bands[1].occlusion_min, bands[1].occlusion_max), (0.2, 0.4));
        let single = |b: &BandEvaluation| b.methods[0].clone();
        assert_eq!(single(&bands[0]).ca, 1.0);
        assert!((single(&bands[1]).ca - 2.0 / 3.0).abs() < 1e-12);
        assert!(single(&bands[2]).ca.is_nan());
        assert_eq!(single(&bands[4]).ca, 0.0);
        // One wrong red pepper in band 20-40: EUR 0.196 over 3 peppers, no
        // extra view for the single method.
        assert!((single(&bands[1]).cost_per_pepper - 0.196 / 3.0).abs() < 1e-12);
        let overall = all_methods(&preds, COSTS, &TIMES, 1);
        for (k, m) in overall.iter().enumerate() {
            let sum = |f: &dyn Fn(&MethodResult) -> f64| -> f64 {
                bands.iter().map(|b| f(&b.methods[k])).sum()
            };
            assert_eq!(bands[0].methods[k].method, m.method);
            assert!((sum(&|r| r.total_cost) - m.total_cost).abs() < 1e-12);
            assert_eq!(
                bands
                    .iter()
                    .map(|b| b.methods[k].confusion.errors())
                    .sum::<u32>(),
                m.confusion.errors()
            );
        }
        let table = band_table(pepper_core::Variety::Red, &bands, &overall);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 2 + BANDS + 1, "{table}");
        assert!(
            lines[3].starts_with("20-40 %       3   0.667 / 0.065"),
            "{table}"
        );
        assert!(
            lines[4].starts_with("40-60 %       0     -   / 0.000"),
            "{table}"
        );
        assert!(
            lines[7].starts_with("all           5   0.600 / 0.078"),
            "{table}"
        );
    }

    #[test]
    fn evaluation_json_has_bands_only_with_truth() {
        use crate::report::{Settings, variety_evaluation};
        let settings = Settings {
            trees: 10,
            m_try: 1,
            seed: 1,
            costs: COSTS,
            move_times_s: TIMES,
            learned: None,
        };
        let json = |preds: &[PepperPrediction]| {
            serde_json::to_value(variety_evaluation(
                pepper_core::Variety::Red,
                preds,
                settings,
                0.0,
            ))
            .unwrap()
        };
        // The lab: no new key anywhere, so its JSON is as before (no
        // `calibration` either: these predictions have no learned method).
        let lab = json(&[pred(1, None, true), pred(2, None, false)]);
        assert!(lab.get("occlusion_bands").is_none());
        assert!(lab["predictions"][0].get("visible_fraction").is_none());
        let mut keys: Vec<&String> = lab.as_object().unwrap().keys().collect();
        keys.sort();
        assert_eq!(
            keys,
            [
                "dynamic_matches_upper_bound",
                "mean_regression",
                "methods",
                "n_test_peppers",
                "predictions",
                "seconds",
                "settings",
                "variety"
            ]
        );
        // The greenhouse: five bands of the same method objects, and each
        // pepper's fraction.
        let gh = json(&[pred(1, Some(0.5), true), pred(2, Some(0.9), false)]);
        let bands = gh["occlusion_bands"].as_array().unwrap();
        assert_eq!(bands.len(), BANDS);
        assert_eq!(bands[0]["band"], "0-20");
        assert_eq!(bands[0]["occlusion_min"], 0.0);
        assert_eq!(bands[0]["occlusion_max"], 0.2);
        assert_eq!(bands[0]["n"], 1);
        assert_eq!(bands[2]["n"], 1);
        let method_keys = |v: &serde_json::Value| -> Vec<String> {
            v.as_object().unwrap().keys().cloned().collect()
        };
        assert_eq!(
            method_keys(&bands[0]["methods"][0]),
            method_keys(&gh["methods"][0])
        );
        assert_eq!(bands[0]["methods"][0]["ca"], 0.0);
        assert_eq!(bands[1]["methods"][0]["ca"], serde_json::Value::Null);
        assert_eq!(bands[2]["methods"][0]["ca"], 1.0);
        assert_eq!(gh["predictions"][0]["visible_fraction"], 0.5);
    }

    #[test]
    fn no_bands_without_truth_for_every_pepper() {
        let methods = Method::ALL;
        let lab = [pred(1, None, true), pred(2, None, false)];
        assert_eq!(band_evaluations(&lab, &methods, COSTS, &TIMES, 1), None);
        let mixed = [pred(1, Some(0.5), true), pred(2, None, false)];
        assert_eq!(band_evaluations(&mixed, &methods, COSTS, &TIMES, 1), None);
        assert_eq!(band_evaluations(&[], &methods, COSTS, &TIMES, 1), None);
    }
}
