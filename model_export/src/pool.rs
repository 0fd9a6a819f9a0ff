//! Pooling evaluation reports of several seeds or datasets (`pepper-train
//! pool`): the methods' confusion counts, view uses and eq. 7 costs summed
//! per variety, and a paired comparison of the learned method against the
//! paper's dynamic method on the same peppers (won, lost, exact two-sided sign
//! test).

use anyhow::{Context, Result, anyhow, bail};
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write;

/// Schema of the pooled report.
pub const POOL_SCHEMA: &str = "pepper-pool-v1";

/// One method pooled over the inputs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledMethod {
    /// Method name as in the evaluation JSON.
    pub method: String,
    /// Peppers.
    pub n: u64,
    /// Confusion counts `tp, fn, tn, fp`.
    pub confusion: [u64; 4],
    /// CA.
    pub ca: f64,
    /// TP / (TP + FN).
    pub sensitivity: f64,
    /// TN / (TN + FP).
    pub specificity: f64,
    /// Additional view uses per viewpoint 1..=5.
    pub uses: [u64; 5],
    /// Extra views per pepper (sum of uses / n).
    pub extra_views_per_pepper: f64,
    /// Share of peppers with at least one extra view.
    pub share_additional: f64,
    /// Eq. 7 total, EUR.
    pub total_cost: f64,
    /// Per pepper, EUR.
    pub cost_per_pepper: f64,
}

/// Learned vs dynamic on the same peppers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Paired {
    /// Peppers compared.
    pub n: u64,
    /// Learned right, dynamic wrong.
    pub won: u64,
    /// Learned wrong, dynamic right.
    pub lost: u64,
    /// Exact two-sided sign-test p of won vs lost.
    pub sign_test_p: f64,
}

/// One variety pooled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledVariety {
    /// Variety name.
    pub variety: String,
    /// Inputs that had it.
    pub sources: Vec<String>,
    /// Methods in the first input's order.
    pub methods: Vec<PooledMethod>,
    /// Learned vs dynamic (absent without the learned method).
    pub learned_vs_dynamic: Option<Paired>,
    /// Expected calibration error (10 bins) of the learned verdicts'
    /// certainty over every pooled pepper (absent unless every input
    /// recorded the learned method's calibrated `P(mature)`).
    pub learned_verdict_ece: Option<f64>,
}

/// The pooled report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledReport {
    /// [`POOL_SCHEMA`].
    pub schema: &'static str,
    /// Per variety.
    pub varieties: Vec<PooledVariety>,
}

/// Exact two-sided sign test: `P(|W - n/2| >= |w - n/2|)` for `W ~ Bin(n, 1/2)`,
/// `n = won + lost` (ties dropped); 1 for `n = 0`.
pub fn sign_test_p(won: u64, lost: u64) -> f64 {
    let n = won + lost;
    if n == 0 {
        return 1.0;
    }
    let k = won.min(lost);
    // sum_{i=0..=k} C(n, i) / 2^n, in logs to stay finite for large n.
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    let mut ln_c = 0.0f64; // ln C(n, 0)
    let mut tail = 0.0;
    for i in 0..=k {
        if i > 0 {
            ln_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        tail += (ln_c + ln_half_n).exp();
    }
    (2.0 * tail).min(1.0)
}

fn num(v: &Value, key: &str, at: &str) -> Result<f64> {
    v.get(key)
        .and_then(Value::as_f64)
        .ok_or_else(|| anyhow!("{at}: no number {key:?}"))
}

fn majority(votes: &Value) -> Option<bool> {
    let a = votes.get(0)?.as_u64()?;
    let b = votes.get(1)?.as_u64()?;
    Some(b > a)
}

/// Which evaluated set of a transfer report (`pepper-transfer-v1`) to pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum TransferSplit {
    /// Dataset B's train split, classified by the model trained on A.
    #[default]
    Train,
    /// Dataset B's validation split, classified by the model trained on A.
    Validation,
    /// Leave-one-out on dataset B.
    Loo,
}

impl TransferSplit {
    /// The key of the set in a transfer report's variety.
    fn key(self) -> &'static str {
        match self {
            TransferSplit::Train => "train_split",
            TransferSplit::Validation => "validation_split",
            TransferSplit::Loo => "loo",
        }
    }
}

/// The per-variety evaluations of one input: an evaluation report's
/// varieties, or the chosen set of each variety of a transfer report.
fn variety_evaluations<'a>(
    name: &str,
    doc: &'a Value,
    split: TransferSplit,
) -> Result<Vec<&'a Value>> {
    let schema = doc.get("schema").and_then(Value::as_str);
    let vars = || {
        doc.get("varieties")
            .and_then(Value::as_array)
            .ok_or_else(|| anyhow!("{name}: no varieties"))
    };
    match schema {
        Some("pepper-evaluation-v1") => Ok(vars()?.iter().collect()),
        Some("pepper-transfer-v1") => vars()?
            .iter()
            .map(|v| {
                v.get(split.key())
                    .and_then(|s| s.get("evaluation"))
                    .ok_or_else(|| anyhow!("{name}: a variety without {:?}", split.key()))
            })
            .collect(),
        _ => bail!("{name}: not a pepper-evaluation-v1 or pepper-transfer-v1 report"),
    }
}

/// Pools `(name, evaluation JSON)` inputs; of a transfer report, the set `split`.
pub fn pool(inputs: &[(String, Value)], split: TransferSplit) -> Result<PooledReport> {
    let mut by: BTreeMap<String, PooledVariety> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    let mut verdicts: BTreeMap<String, Option<Vec<(f64, bool)>>> = BTreeMap::new();
    for (name, doc) in inputs {
        for v in variety_evaluations(name, doc, split)? {
            let vname = v
                .get("variety")
                .and_then(Value::as_str)
                .ok_or_else(|| anyhow!("{name}: a variety without a name"))?
                .to_string();
            let at = format!("{name} ({vname})");
            if !by.contains_key(&vname) {
                order.push(vname.clone());
            }
            let pv = by.entry(vname.clone()).or_insert(PooledVariety {
                variety: vname.clone(),
                sources: Vec::new(),
                methods: Vec::new(),
                learned_vs_dynamic: None,
                learned_verdict_ece: None,
            });
            pv.sources.push(name.clone());
            let methods = v
                .get("methods")
                .and_then(Value::as_array)
                .ok_or_else(|| anyhow!("{at}: no methods"))?;
            for m in methods {
                let mname = m
                    .get("method")
                    .and_then(Value::as_str)
                    .ok_or_else(|| anyhow!("{at}: a method without a name"))?;
                let c = m
                    .get("confusion")
                    .ok_or_else(|| anyhow!("{at}: {mname} has no confusion"))?;
                let cnt = |k: &str| -> Result<u64> {
                    c.get(k)
                        .and_then(Value::as_u64)
                        .ok_or_else(|| anyhow!("{at}: {mname} confusion has no {k}"))
                };
                let conf = [cnt("tp")?, cnt("fn")?, cnt("tn")?, cnt("fp")?];
                let n: u64 = conf.iter().sum();
                let uses_v = m
                    .get("uses")
                    .and_then(Value::as_array)
                    .ok_or_else(|| anyhow!("{at}: {mname} has no uses"))?;
                let mut uses = [0u64; 5];
                for (u, x) in uses.iter_mut().zip(uses_v) {
                    *u = x.as_u64().ok_or_else(|| anyhow!("{at}: {mname} uses"))?;
                }
                let share = num(m, "share_additional", &at)?;
                let total = num(m, "total_cost", &at)?;
                let pm = match pv.methods.iter_mut().find(|x| x.method == mname) {
                    Some(x) => x,
                    None => {
                        pv.methods.push(PooledMethod {
                            method: mname.to_string(),
                            n: 0,
                            confusion: [0; 4],
                            ca: 0.0,
                            sensitivity: 0.0,
                            specificity: 0.0,
                            uses: [0; 5],
                            extra_views_per_pepper: 0.0,
                            share_additional: 0.0,
                            total_cost: 0.0,
                            cost_per_pepper: 0.0,
                        });
                        pv.methods.last_mut().context("just pushed")?
                    }
                };
                pm.n += n;
                for (acc, c) in pm.confusion.iter_mut().zip(conf) {
                    *acc += c;
                }
                for (acc, u) in pm.uses.iter_mut().zip(uses) {
                    *acc += u;
                }
                // Accumulate shares as counts; normalised below.
                pm.share_additional += share * n as f64;
                pm.total_cost += total;
            }
            // Paired comparison from the predictions.
            let preds = v
                .get("predictions")
                .and_then(Value::as_array)
                .ok_or_else(|| anyhow!("{at}: no predictions"))?;
            let mut paired = Paired {
                n: 0,
                won: 0,
                lost: 0,
                sign_test_p: 1.0,
            };
            let mut any = false;
            let pairs = verdicts.entry(vname.clone()).or_insert(Some(Vec::new()));
            for p in preds {
                let Some(lm) = p.get("learned_mature").and_then(Value::as_bool) else {
                    *pairs = None;
                    continue;
                };
                any = true;
                let truth = p
                    .get("mature")
                    .and_then(Value::as_bool)
                    .ok_or_else(|| anyhow!("{at}: a prediction without mature"))?;
                match (
                    pairs.as_mut(),
                    p.get("learned_p_mature").and_then(Value::as_f64),
                ) {
                    (Some(v), Some(pm)) => {
                        v.push((crate::transfer::verdict_certainty(pm, lm), lm == truth))
                    }
                    _ => *pairs = None,
                }
                let dynamic = match p.get("dynamic_added").and_then(Value::as_u64) {
                    None => majority(&p["view0_votes"]),
                    Some(i) => p
                        .get("pair_votes")
                        .and_then(|pv| pv.get((i as usize).saturating_sub(1)))
                        .and_then(majority),
                }
                .ok_or_else(|| anyhow!("{at}: a prediction without votes"))?;
                paired.n += 1;
                match (lm == truth, dynamic == truth) {
                    (true, false) => paired.won += 1,
                    (false, true) => paired.lost += 1,
                    _ => {}
                }
            }
            if any {
                let prev = pv.learned_vs_dynamic.unwrap_or(Paired {
                    n: 0,
                    won: 0,
                    lost: 0,
                    sign_test_p: 1.0,
                });
                pv.learned_vs_dynamic = Some(Paired {
                    n: prev.n + paired.n,
                    won: prev.won + paired.won,
                    lost: prev.lost + paired.lost,
                    sign_test_p: 1.0,
                });
            }
        }
    }
    let mut varieties = Vec::new();
    for name in order {
        let Some(mut pv) = by.remove(&name) else {
            continue;
        };
        for m in &mut pv.methods {
            let [tp, fn_, tn, fp] = m.confusion.map(|x| x as f64);
            let n = m.n.max(1) as f64;
            m.ca = (tp + tn) / n;
            m.sensitivity = tp / (tp + fn_);
            m.specificity = tn / (tn + fp);
            m.extra_views_per_pepper = m.uses.iter().sum::<u64>() as f64 / n;
            m.share_additional /= n;
            m.cost_per_pepper = m.total_cost / n;
        }
        if let Some(p) = &mut pv.learned_vs_dynamic {
            p.sign_test_p = sign_test_p(p.won, p.lost);
        }
        pv.learned_verdict_ece = verdicts
            .remove(&name)
            .flatten()
            .filter(|v| !v.is_empty())
            .map(|v| crate::report::ece(&v));
        varieties.push(pv);
    }
    Ok(PooledReport {
        schema: POOL_SCHEMA,
        varieties,
    })
}

/// The pooled report as text.
pub fn table(r: &PooledReport) -> String {
    let mut s = String::new();
    for v in &r.varieties {
        let _ = writeln!(
            s,
            "{} peppers pooled over {} report(s): {}",
            v.variety,
            v.sources.len(),
            v.sources.join(", ")
        );
        let _ = writeln!(
            s,
            "{:<12} {:>5} {:>6} {:>6} {:>6} {:>9} {:>8} {:>11}",
            "method", "n", "CA", "sens", "spec", "EUR/pep", "share+", "views+/pep"
        );
        for m in &v.methods {
            let _ = writeln!(
                s,
                "{:<12} {:>5} {:>6.3} {:>6.3} {:>6.3} {:>9.4} {:>7.0}% {:>11.2}",
                m.method,
                m.n,
                m.ca,
                m.sensitivity,
                m.specificity,
                m.cost_per_pepper,
                100.0 * m.share_additional,
                m.extra_views_per_pepper
            );
        }
        if let Some(p) = v.learned_vs_dynamic {
            let _ = writeln!(
                s,
                "learned vs dynamic on the same {} peppers: won {}, lost {}, exact two-sided sign test p = {:.4}",
                p.n, p.won, p.lost, p.sign_test_p
            );
        }
        if let Some(e) = v.learned_verdict_ece {
            let _ = writeln!(
                s,
                "learned verdicts' expected calibration error (10 bins, every pooled pepper): {e:.3}"
            );
        }
        let _ = writeln!(s);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_test_by_hand() {
        // n = 10, k = 2: 2 (1 + 10 + 45) / 1024 = 112 / 1024.
        assert!((sign_test_p(8, 2) - 112.0 / 1024.0).abs() < 1e-12);
        assert!((sign_test_p(2, 8) - 112.0 / 1024.0).abs() < 1e-12);
        // n = 5, k = 0: 2 / 32.
        assert!((sign_test_p(5, 0) - 0.0625).abs() < 1e-12);
        // Balanced: p = 1; nothing to compare: 1.
        assert_eq!(sign_test_p(3, 3), 1.0);
        assert_eq!(sign_test_p(0, 0), 1.0);
        // n = 20, k = 5: 2 * 21700 / 2^20 = 0.041389...
        assert!((sign_test_p(15, 5) - 2.0 * 21700.0 / 1048576.0).abs() < 1e-12);
        // Large n stays finite: n = 2000 balanced-ish.
        let p = sign_test_p(1000, 990);
        assert!(p > 0.8 && p <= 1.0, "{p}");
    }

    #[test]
    fn pooling_sums_counts_and_pairs_peppers() {
        let doc = |tp: u64, learned_right: bool| {
            serde_json::json!({
                "schema": "pepper-evaluation-v1",
                "varieties": [{
                    "variety": "red",
                    "methods": [
                        {"method": "dynamic", "confusion": {"tp": tp, "fn": 1, "tn": 1, "fp": 0},
                         "uses": [1, 0, 0, 0, 0], "share_additional": 1.0 / (tp as f64 + 2.0), "total_cost": 0.5},
                        {"method": "learned", "confusion": {"tp": tp + 1, "fn": 0, "tn": 1, "fp": 0},
                         "uses": [2, 0, 0, 0, 1], "share_additional": 0.5, "total_cost": 0.25}
                    ],
                    "predictions": [
                        {"mature": true, "view0_votes": [60, 40], "pair_votes": [[10, 90], [0,0],[0,0],[0,0],[0,0]],
                         "dynamic_added": null, "learned_mature": learned_right}
                    ]
                }]
            })
        };
        let r = pool(
            &[("a".into(), doc(2, true)), ("b".into(), doc(6, false))],
            TransferSplit::Train,
        )
        .unwrap();
        let v = &r.varieties[0];
        let d = &v.methods[0];
        assert_eq!(d.n, 4 + 8);
        assert_eq!(d.confusion, [8, 2, 2, 0]);
        assert!((d.ca - 10.0 / 12.0).abs() < 1e-12);
        assert!((d.cost_per_pepper - 1.0 / 12.0).abs() < 1e-12);
        assert!((d.share_additional - 2.0 / 12.0).abs() < 1e-12);
        let l = &v.methods[1];
        assert_eq!(l.uses, [4, 0, 0, 0, 2]);
        assert!((l.extra_views_per_pepper - 6.0 / 12.0).abs() < 1e-12);
        // Dynamic kept view 0 (immature, wrong) for both: learned won once, tied once.
        let p = v.learned_vs_dynamic.unwrap();
        assert_eq!((p.n, p.won, p.lost), (2, 1, 0));
        assert_eq!(p.sign_test_p, 1.0);
        assert!(
            pool(
                &[("x".into(), serde_json::json!({"schema": "nope"}))],
                TransferSplit::Train
            )
            .is_err()
        );
    }

    #[test]
    fn a_transfer_report_pools_the_chosen_split_and_its_verdict_calibration() {
        let eval = |tp: u64, p_mature: f64| {
            serde_json::json!({
                "variety": "red",
                "methods": [
                    {"method": "learned", "confusion": {"tp": tp, "fn": 0, "tn": 1, "fp": 1},
                     "uses": [0, 0, 0, 0, 0], "share_additional": 0.0, "total_cost": 0.0}
                ],
                "predictions": [
                    {"mature": true, "view0_votes": [10, 90], "pair_votes": [[0,0],[0,0],[0,0],[0,0],[0,0]],
                     "dynamic_added": null, "learned_mature": true, "learned_p_mature": p_mature},
                    {"mature": false, "view0_votes": [90, 10], "pair_votes": [[0,0],[0,0],[0,0],[0,0],[0,0]],
                     "dynamic_added": null, "learned_mature": true, "learned_p_mature": 0.65}
                ]
            })
        };
        let doc = serde_json::json!({
            "schema": "pepper-transfer-v1",
            "varieties": [{
                "variety": "red",
                "train_split": {"split": "train", "evaluation": eval(3, 0.95)},
                "validation_split": {"split": "validation", "evaluation": eval(1, 0.85)}
            }]
        });
        let inputs = [("t".to_string(), doc)];
        let train = pool(&inputs, TransferSplit::Train).unwrap();
        let l = &train.varieties[0].methods[0];
        assert_eq!((l.n, l.confusion), (5, [3, 0, 1, 1]));
        // Certainties 0.95 (right) and 0.65 (wrong): bins 9 and 6,
        // (|0.95 - 1| + |0.65 - 0|) / 2 = 0.35.
        let e = train.varieties[0].learned_verdict_ece.unwrap();
        assert!((e - 0.35).abs() < 1e-12, "{e}");
        let val = pool(&inputs, TransferSplit::Validation).unwrap();
        assert_eq!(val.varieties[0].methods[0].n, 3);
        // 0.85 right (bin 8: 0.15) and 0.65 wrong (bin 6: 0.65): 0.4.
        let e = val.varieties[0].learned_verdict_ece.unwrap();
        assert!((e - 0.4).abs() < 1e-12, "{e}");
        // No leave-one-out in this report: named in the error.
        let err = pool(&inputs, TransferSplit::Loo).unwrap_err();
        assert!(format!("{err}").contains("\"loo\""), "{err}");
    }
}
