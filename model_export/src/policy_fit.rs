//! Fitting the learned policy (issue 10, items 1-3) on cross-fitted records.
//!
//! Records: for every training pepper, the forest's **out-of-bag** votes on
//! every view set (view 0, each 0+i, each 0+i+j, ..., all six): only trees
//! whose bootstrap left the pepper out vote, so no vote has seen the pepper.
//!
//! 1. **Calibration**, one map per view count, on (smoothed mature share,
//!    mature) of every record with that many views: Platt (default) or
//!    isotonic ([`fit_platt`], [`fit_isotonic`]).
//! 2. **Policy labels**: whether the Bayes verdict on the calibrated
//!    `P(mature)` of `S + j` is right. The calibrated values used for the
//!    policy's inputs and labels are themselves cross-fitted: pepper `p`'s come
//!    from maps fitted on the other inner folds (5 folds by pepper).
//! 3. **Policy models**: the first extra view (`S` = view 0 alone, every
//!    candidate) and further views (every `S` with 1..=4 extra views, every
//!    `j` not in `S`): a logistic regression per candidate, shrunk towards a
//!    shared one ([`fit_logistic`]).
//!
//! Called per leave-one-out fold on that fold's training peppers only, and
//! once on all peppers for the model file.

use anyhow::{Result, bail};
use nalgebra::{DMatrix, DVector};
use pepper_core::model::N_COMPONENTS;
use pepper_core::policy::learned::calibration::{MAX_KNOTS, logit, sigmoid, smoothed_share};
use pepper_core::policy::learned::model::{MAX_PLAN, N_INPUTS, Standing, inputs};
use pepper_core::policy::learned::verdict::bayes;
use pepper_core::policy::learned::{PolicyModel, ViewColour, ViewZero};
use pepper_core::policy::{MAX_VIEWS, VIEW_SETS, ViewSet, view_count};
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::policy_section::{CalibrationMap, CostSemantics, PolicySection};

/// Which calibration map to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CalibrationKind {
    /// Logistic on the logit of the share (2 parameters).
    Platt,
    /// Pool-adjacent-violators.
    Isotonic,
    /// Platt with the merged cloud's coloured share as a second input.
    PlattColour,
}

/// What the policy is fitted for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyOptions {
    /// Calibration map kind.
    pub calibration: CalibrationKind,
    /// Costs (the verdict threshold of the labels) and `max_extra_views`.
    pub semantics: CostSemantics,
}

/// One pepper's cross-fitted record.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyRecordVotes {
    /// Votes `[immature, mature]` of every view set.
    pub votes: [[u32; 2]; VIEW_SETS],
    /// Coloured share of every view set's cloud.
    pub coloured: [f64; VIEW_SETS],
    /// View 0's PCA codes.
    pub codes0: [i16; N_COMPONENTS],
    /// View 0's box entropies.
    pub entropies: [f64; CANDIDATES],
    /// View 0's colour statistics.
    pub colour0: ViewColour,
    /// Truth.
    pub mature: bool,
}

impl PolicyRecordVotes {
    /// View 0 as the policy sees it, with calibrated `P(mature)` `p0`.
    pub fn view_zero(&self, p0: f64) -> ViewZero {
        ViewZero {
            codes: self.codes0,
            entropies: self.entropies,
            colour: self.colour0,
            p_mature: p0,
        }
    }
}

/// Platt scaling: `P = sigmoid(a logit(s) + b)` by Newton's method on the
/// log-loss with a small ridge (1e-3) on `a` and `b`. `samples`: (share, mature).
pub fn fit_platt(samples: &[(f64, bool)]) -> CalibrationMap {
    let (mut a, mut b) = (1.0f64, 0.0f64);
    let ridge = 1e-3;
    for _ in 0..50 {
        let (mut ga, mut gb, mut haa, mut hab, mut hbb) =
            (ridge * (a - 1.0), ridge * b, ridge, 0.0, ridge);
        for &(s, y) in samples {
            let x = logit(s);
            let p = sigmoid(a * x + b);
            let r = p - f64::from(u8::from(y));
            let w = (p * (1.0 - p)).max(1e-12);
            ga += r * x;
            gb += r;
            haa += w * x * x;
            hab += w * x;
            hbb += w;
        }
        let det = haa * hbb - hab * hab;
        if !(det.is_finite() && det > 0.0) {
            break;
        }
        let da = (hbb * ga - hab * gb) / det;
        let db = (haa * gb - hab * ga) / det;
        a -= da;
        b -= db;
        if da.abs() + db.abs() < 1e-12 {
            break;
        }
    }
    if a.is_finite() && b.is_finite() {
        CalibrationMap::Platt { a, b }
    } else {
        CalibrationMap::Identity
    }
}

/// Isotonic calibration: pool-adjacent-violators on the samples sorted by
/// share (equal shares pooled first); each block becomes a knot at its mean
/// share with value `(k + 0.5) / (n + 1)` (`k` mature of `n`, so never 0 or
/// 1), made non-decreasing. Blocks beyond [`MAX_KNOTS`] are merged pairwise.
pub fn fit_isotonic(samples: &[(f64, bool)]) -> CalibrationMap {
    if samples.is_empty() {
        return CalibrationMap::Identity;
    }
    let mut sorted: Vec<(f64, bool)> = samples.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Blocks: (sum of shares, mature count, n).
    let mut blocks: Vec<(f64, f64, f64)> = Vec::new();
    let mut last = f64::NAN;
    for &(s, y) in &sorted {
        let y = f64::from(u8::from(y));
        match blocks.last_mut() {
            Some(b) if s == last => {
                b.0 += s;
                b.1 += y;
                b.2 += 1.0;
            }
            _ => blocks.push((s, y, 1.0)),
        }
        last = s;
        // Pool while the last block's mean is below the previous one's.
        while blocks.len() > 1 {
            let n = blocks.len();
            let (p, q) = (blocks[n - 2], blocks[n - 1]);
            if q.1 / q.2 < p.1 / p.2 {
                blocks[n - 2] = (p.0 + q.0, p.1 + q.1, p.2 + q.2);
                blocks.pop();
            } else {
                break;
            }
        }
    }
    while blocks.len() > MAX_KNOTS {
        blocks = blocks
            .chunks(2)
            .map(|c| {
                c.iter()
                    .fold((0.0, 0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2))
            })
            .collect();
    }
    let x: Vec<f64> = blocks.iter().map(|b| b.0 / b.2).collect();
    let mut y: Vec<f64> = blocks.iter().map(|b| (b.1 + 0.5) / (b.2 + 1.0)).collect();
    for i in 1..y.len() {
        y[i] = y[i].max(y[i - 1]);
    }
    CalibrationMap::Isotonic { x, y }
}

/// Platt scaling with the coloured share `k`: `P = sigmoid(a logit(s) + b +
/// c (k - 0.5))` by Newton's method on the log-loss with a small ridge (1e-3;
/// `a` towards 1). `samples`: (share, coloured share, mature).
pub fn fit_platt_colour(samples: &[(f64, f64, bool)]) -> CalibrationMap {
    let mut t = [1.0f64, 0.0, 0.0];
    let ridge = 1e-3;
    for _ in 0..50 {
        let mut g = [ridge * (t[0] - 1.0), ridge * t[1], ridge * t[2]];
        let mut h = nalgebra::Matrix3::<f64>::identity() * ridge;
        for &(s, k, y) in samples {
            let x = [logit(s), 1.0, k - 0.5];
            let p = sigmoid(t[0] * x[0] + t[1] + t[2] * x[2]);
            let r = p - f64::from(u8::from(y));
            let w = (p * (1.0 - p)).max(1e-12);
            for i in 0..3 {
                g[i] += r * x[i];
                for j in 0..3 {
                    h[(i, j)] += w * x[i] * x[j];
                }
            }
        }
        let Some(ch) = h.cholesky() else { break };
        let d = ch.solve(&nalgebra::Vector3::from(g));
        for i in 0..3 {
            t[i] -= d[i];
        }
        if d.amax() < 1e-12 {
            break;
        }
    }
    if t.iter().all(|v| v.is_finite()) {
        CalibrationMap::PlattColour {
            a: t[0],
            b: t[1],
            c: t[2],
        }
    } else {
        CalibrationMap::Identity
    }
}

fn fit_map(kind: CalibrationKind, samples: &[(f64, f64, bool)]) -> CalibrationMap {
    if samples.is_empty() {
        return CalibrationMap::Identity;
    }
    let plain: Vec<(f64, bool)> = samples.iter().map(|&(s, _, y)| (s, y)).collect();
    match kind {
        CalibrationKind::Platt => fit_platt(&plain),
        CalibrationKind::Isotonic => fit_isotonic(&plain),
        CalibrationKind::PlattColour => fit_platt_colour(samples),
    }
}

/// The calibration maps by view count from the records `recs`.
pub fn fit_calibrations(
    kind: CalibrationKind,
    recs: &[&PolicyRecordVotes],
) -> [CalibrationMap; MAX_VIEWS] {
    std::array::from_fn(|k| {
        let mut samples = Vec::new();
        for r in recs {
            for m in 0..VIEW_SETS {
                let v = r.votes[m];
                if view_count(m as ViewSet) == k + 1 && v[0] + v[1] > 0 {
                    samples.push((smoothed_share(v), r.coloured[m], r.mature));
                }
            }
        }
        fit_map(kind, &samples)
    })
}

/// Ridge penalties of [`fit_logistic`] on standardised inputs: on the bias.
pub const RIDGE_BIAS: f64 = 0.01;
/// On the per-viewpoint intercept terms.
pub const RIDGE_VIEW: f64 = 1.0;
/// On the input weights. Strong: about 70 training peppers per fold (chosen
/// among 1 to 10000 on simulator seeds 1 and 2).
pub const RIDGE_SHARED: f64 = 100.0;
/// On each target set's intercept deviation.
pub const RIDGE_DEVIATION: f64 = 100.0;

/// One training sample: inputs, target set `T`, plan length `|D|`, label.
pub type Sample = ([f64; N_INPUTS], ViewSet, usize, bool);

/// One row of [`fit_logistic`]'s design matrix: entries equal to 1 (the bias,
/// the target set's deviation, the per-viewpoint terms of `T`, in this order)
/// and the standardised inputs at `block..block + N_INPUTS`.
struct DesignRow {
    ones: [usize; 2 + CANDIDATES],
    n_ones: usize,
    block: usize,
    x: [f64; N_INPUTS],
    y: f64,
}

/// One Newton step's gradient `g` (added to) and Hessian `hs` (column-major,
/// `dim` x `dim`, added to) of the log-loss at `theta` over `rows`.
///
/// Every entry receives exactly the terms it would from the dense sparse-row
/// product `h[(i, k)] += (w v_i) v_k`, row after row, in the same order, so
/// the sums are bit for bit those of the straightforward loop (the tests
/// hold the fit to the minimiser of the stated loss, computed with dense
/// matrices). What is saved is the work: entries with a 1
/// on either side are symmetric (`(w 1) v = (w v) 1`), so they are summed
/// once and mirrored at the end; the inputs' 17 x 17 block is a contiguous
/// column update the compiler vectorises.
fn accumulate_hessian(
    rows: &[DesignRow],
    theta: &DVector<f64>,
    g: &mut DVector<f64>,
    hs: &mut [f64],
    dim: usize,
) {
    // The ones' columns against the input blocks, mirrored below.
    let mut touched = vec![false; dim * dim];
    for r in rows {
        let ones = &r.ones[..r.n_ones];
        let xs = &r.x;
        let z: f64 = ones
            .iter()
            .map(|&i| theta[i] * 1.0)
            .chain(xs.iter().enumerate().map(|(k, &v)| theta[r.block + k] * v))
            .sum();
        let p = sigmoid(z);
        let w = (p * (1.0 - p)).max(1e-10);
        let e = p - r.y;
        for &i in ones {
            g[i] += e * 1.0;
        }
        for (k, &v) in xs.iter().enumerate() {
            g[r.block + k] += e * v;
        }
        let wx: [f64; N_INPUTS] = std::array::from_fn(|k| w * xs[k]);
        let w1 = w * 1.0;
        // Ones against ones: (w 1) 1.
        for &k in ones {
            let col = &mut hs[k * dim..(k + 1) * dim];
            for &i in ones {
                col[i] += w1 * 1.0;
            }
        }
        // Inputs (rows) against ones (columns): (w x_i) 1; the transposed
        // entries (w 1) x_i are the same numbers.
        for &k in ones {
            let col = &mut hs[k * dim + r.block..k * dim + r.block + N_INPUTS];
            for (c, &a) in col.iter_mut().zip(&wx) {
                *c += a * 1.0;
            }
            touched[k * dim + r.block] = true;
        }
        // Inputs against inputs: (w x_i) x_k.
        for (k, &vk) in xs.iter().enumerate() {
            let c0 = (r.block + k) * dim + r.block;
            let col = &mut hs[c0..c0 + N_INPUTS];
            for (c, &a) in col.iter_mut().zip(&wx) {
                *c += a * vk;
            }
        }
    }
    for k in 0..dim {
        for b in 0..dim {
            if touched[k * dim + b] {
                for i in b..b + N_INPUTS {
                    hs[i * dim + k] = hs[k * dim + i];
                }
            }
        }
    }
}

/// The logistic policy model of [`PolicyModel`]:
/// `z = bias + sum_{d in T} beta_d + dev_T + w_{|D|} . x_std`, penalised
/// (halved squares) by [`RIDGE_BIAS`], [`RIDGE_VIEW`], [`RIDGE_DEVIATION`] and
/// [`RIDGE_SHARED`], fitted by Newton's method. The stored intercept of `T` is
/// `bias + sum beta_d + dev_T`.
pub fn fit_logistic(samples: &[Sample]) -> Result<PolicyModel> {
    if samples.is_empty() {
        bail!("no samples to fit a policy model on");
    }
    let n = samples.len() as f64;
    let mut mean = [0.0; N_INPUTS];
    let mut scale = [1.0; N_INPUTS];
    for k in 0..N_INPUTS {
        mean[k] = samples.iter().map(|s| s.0[k]).sum::<f64>() / n;
        let var = samples
            .iter()
            .map(|s| (s.0[k] - mean[k]).powi(2))
            .sum::<f64>()
            / n;
        if var.sqrt() > 1e-9 {
            scale[k] = var.sqrt();
        }
    }
    let (views0, sets0, w0) = (1, 1 + CANDIDATES, 1 + CANDIDATES + VIEW_SETS);
    let dim = w0 + MAX_PLAN * N_INPUTS;
    let mut theta = DVector::<f64>::zeros(dim);
    let penalty = DVector::<f64>::from_fn(dim, |i, _| {
        if i < views0 {
            RIDGE_BIAS
        } else if i < sets0 {
            RIDGE_VIEW
        } else if i < w0 {
            RIDGE_DEVIATION
        } else {
            RIDGE_SHARED
        }
    });
    let rows: Vec<DesignRow> = samples
        .iter()
        .map(|(x, t, len, y)| {
            let mut ones = [0usize; 2 + CANDIDATES];
            ones[0] = 0;
            ones[1] = sets0 + usize::from(*t);
            let mut n_ones = 2;
            for d in 0..CANDIDATES {
                if t & (1 << d) != 0 {
                    ones[n_ones] = views0 + d;
                    n_ones += 1;
                }
            }
            DesignRow {
                ones,
                n_ones,
                block: w0 + N_INPUTS * (len.clamp(&1, &MAX_PLAN) - 1),
                x: std::array::from_fn(|k| (x[k] - mean[k]) / scale[k]),
                y: f64::from(u8::from(*y)),
            }
        })
        .collect();
    for _ in 0..30 {
        let mut g = penalty.component_mul(&theta);
        let mut h = DMatrix::<f64>::from_diagonal(&penalty);
        accumulate_hessian(&rows, &theta, &mut g, h.as_mut_slice(), dim);
        let Some(ch) = h.cholesky() else {
            bail!("the policy model's Hessian is not positive definite");
        };
        let step = ch.solve(&g);
        theta -= &step;
        if step.amax() < 1e-9 {
            break;
        }
    }
    if theta.iter().any(|v| !v.is_finite()) {
        bail!("the policy model did not converge");
    }
    let intercept = std::array::from_fn(|t| {
        let views: f64 = (0..CANDIDATES)
            .filter(|d| t & (1 << d) != 0)
            .map(|d| theta[views0 + d])
            .sum();
        theta[0] + views + theta[sets0 + t]
    });
    let weights = std::array::from_fn(|l| std::array::from_fn(|k| theta[w0 + N_INPUTS * l + k]));
    Ok(PolicyModel {
        mean,
        scale,
        intercept,
        weights,
    })
}

/// Inner folds of the cross-fitted calibrated values.
pub const INNER_FOLDS: usize = 5;

/// Fits the whole policy on the records of one training set.
pub fn fit_policy(recs: &[PolicyRecordVotes], opts: &PolicyOptions) -> Result<PolicySection> {
    if recs.len() < INNER_FOLDS {
        bail!(
            "the policy needs at least {INNER_FOLDS} training peppers, got {}",
            recs.len()
        );
    }
    let all: Vec<&PolicyRecordVotes> = recs.iter().collect();
    let calibrations = fit_calibrations(opts.calibration, &all);
    // Cross-fitted calibrated P(mature) of every record and view set.
    let mut q = vec![[0.0f64; VIEW_SETS]; recs.len()];
    for f in 0..INNER_FOLDS {
        let others: Vec<&PolicyRecordVotes> = recs
            .iter()
            .enumerate()
            .filter(|(i, _)| i % INNER_FOLDS != f)
            .map(|(_, r)| r)
            .collect();
        let maps = fit_calibrations(opts.calibration, &others);
        for (i, r) in recs
            .iter()
            .enumerate()
            .filter(|(i, _)| i % INNER_FOLDS == f)
        {
            for m in 0..VIEW_SETS {
                q[i][m] = maps[view_count(m as ViewSet) - 1]
                    .borrowed()
                    .p_mature(r.votes[m], r.coloured[m]);
            }
        }
    }
    let costs = &opts.semantics.costs;
    let right = |r: &PolicyRecordVotes, qm: f64| bayes(qm, costs).mature == r.mature;
    let (mut first, mut further) = (Vec::new(), Vec::new());
    for (i, r) in recs.iter().enumerate() {
        let v0 = r.view_zero(q[i][0]);
        for s in 0..VIEW_SETS as u8 {
            let now = Standing {
                views: s,
                p_mature: q[i][usize::from(s)],
                coloured_share: r.coloured[usize::from(s)],
            };
            // Every plan of one or two views not taken yet.
            for d in 1..VIEW_SETS as u8 {
                let len = d.count_ones() as usize;
                if d & s != 0 || len > MAX_PLAN {
                    continue;
                }
                let t = s | d;
                let sample = (
                    inputs(&v0, &now, d).to_array(),
                    t,
                    len,
                    right(r, q[i][usize::from(t)]),
                );
                if s == 0 {
                    first.push(sample);
                } else {
                    further.push(sample);
                }
            }
        }
    }
    Ok(PolicySection {
        calibrations,
        first: fit_logistic(&first)?,
        further: fit_logistic(&further)?,
        semantics: opts.semantics,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isotonic_pools_violators_by_hand() {
        // Shares 0.1 (immature), 0.2 (mature), 0.3 (immature), 0.4 (mature):
        // 0.2 and 0.3 violate and pool to one block at 0.25 with 1 of 2.
        let m = fit_isotonic(&[(0.1, false), (0.2, true), (0.3, false), (0.4, true)]);
        let CalibrationMap::Isotonic { x, y } = m else {
            panic!("{m:?}")
        };
        assert_eq!(x, [0.1, 0.25, 0.4]);
        // (k + 0.5) / (n + 1): 0.5 / 2, 1.5 / 3, 1.5 / 2.
        assert_eq!(y, [0.25, 0.5, 0.75]);
        // Equal shares pool first: two samples at 0.5, one mature.
        let m = fit_isotonic(&[(0.5, true), (0.5, false), (0.9, true)]);
        assert_eq!(
            m,
            CalibrationMap::Isotonic {
                x: vec![0.5, 0.9],
                y: vec![0.5, 0.75]
            }
        );
        // A decreasing run pools to a single block.
        // (mature, mature, immature) at 0.25, 0.5, 0.75: one block at 0.5.
        let m = fit_isotonic(&[(0.25, true), (0.5, true), (0.75, false)]);
        assert_eq!(
            m,
            CalibrationMap::Isotonic {
                x: vec![0.5],
                y: vec![2.5 / 4.0]
            }
        );
        m.validate().unwrap();
    }

    #[test]
    fn platt_recovers_a_known_map() {
        // Shares whose true P(mature) is sigmoid(2 logit(s) - 0.5): with
        // 20000 samples per share at exactly that frequency the MLE is (2, -0.5).
        let mut samples = Vec::new();
        for s in [0.2, 0.35, 0.5, 0.65, 0.8, 0.95] {
            let p = sigmoid(2.0 * logit(s) - 0.5);
            let k = (p * 20000.0).round() as usize;
            samples.extend((0..20000).map(|i| (s, i < k)));
        }
        let CalibrationMap::Platt { a, b } = fit_platt(&samples) else {
            panic!()
        };
        assert!((a - 2.0).abs() < 2e-3 && (b + 0.5).abs() < 2e-3, "{a} {b}");
    }

    #[test]
    fn platt_with_the_coloured_share_recovers_a_known_map() {
        // P = sigmoid(1.5 logit(s) - 0.2 + 3 (k - 0.5)) on a grid, 4000
        // samples per cell at exactly that frequency: the MLE is (1.5, -0.2, 3).
        let mut samples = Vec::new();
        for s in [0.2, 0.5, 0.8, 0.95] {
            for k in [0.1, 0.4, 0.6, 0.9] {
                let p = sigmoid(1.5 * logit(s) - 0.2 + 3.0 * (k - 0.5));
                let n = (p * 4000.0).round() as usize;
                samples.extend((0..4000).map(|i| (s, k, i < n)));
            }
        }
        let CalibrationMap::PlattColour { a, b, c } = fit_platt_colour(&samples) else {
            panic!()
        };
        assert!(
            (a - 1.5).abs() < 5e-3 && (b + 0.2).abs() < 5e-3 && (c - 3.0).abs() < 1e-2,
            "{a} {b} {c}"
        );
    }

    #[test]
    fn logistic_learns_which_candidate_helps() {
        // Adding view 2 is right 90% of the time, the others 30%; the inputs
        // carry nothing. The fitted intercepts approach the logits.
        let mut samples = Vec::new();
        for j in 1..=5u8 {
            let p = if j == 2 { 0.9 } else { 0.3 };
            for i in 0..1000 {
                let mut x = [0.0; N_INPUTS];
                x[0] = f64::from(i % 7);
                samples.push((x, 1 << (j - 1), 1, f64::from(i) < p * 1000.0));
            }
        }
        let m = fit_logistic(&samples).unwrap();
        let x = [0.0; N_INPUTS];
        let p2 = m.predict(2, 1, &x);
        let p4 = m.predict(8, 1, &x);
        assert!(p2 > 0.85 && p2 < 0.93, "{p2}");
        assert!(p4 > 0.26 && p4 < 0.34, "{p4}");
    }

    /// [`fit_logistic`]'s problem as its docs state it, with dense matrices:
    /// the design matrix `x` (a row per sample; columns: the bias, `beta_d`
    /// per viewpoint `d`, `dev_T` per target set `T`, then the weights of
    /// each plan length), the labels `y` and the ridge penalty per column.
    struct Stated {
        x: DMatrix<f64>,
        y: DVector<f64>,
        ridge: DVector<f64>,
        mean: [f64; N_INPUTS],
        scale: [f64; N_INPUTS],
    }

    /// The columns of `beta_d`, `dev_T` and the weights.
    const BETA: usize = 1;
    const DEV: usize = BETA + CANDIDATES;
    const WEIGHTS: usize = DEV + VIEW_SETS;

    /// Inputs standardised by their mean and population standard deviation
    /// (1 where that is at most 1e-9); a sample's row has a 1 for the bias,
    /// for each `d` in `T` and for `dev_T`, and the standardised inputs in
    /// the block of its plan length (clamped to `1..=MAX_PLAN`).
    fn stated(samples: &[Sample]) -> Stated {
        let n = samples.len();
        let mean: [f64; N_INPUTS] =
            std::array::from_fn(|k| samples.iter().map(|s| s.0[k]).sum::<f64>() / n as f64);
        let scale: [f64; N_INPUTS] = std::array::from_fn(|k| {
            let var = samples
                .iter()
                .map(|s| (s.0[k] - mean[k]).powi(2))
                .sum::<f64>()
                / n as f64;
            if var.sqrt() > 1e-9 { var.sqrt() } else { 1.0 }
        });
        let dim = WEIGHTS + MAX_PLAN * N_INPUTS;
        let mut x = DMatrix::<f64>::zeros(n, dim);
        for (i, (inputs, t, len, _)) in samples.iter().enumerate() {
            x[(i, 0)] = 1.0;
            for d in 0..CANDIDATES {
                if t & (1 << d) != 0 {
                    x[(i, BETA + d)] = 1.0;
                }
            }
            x[(i, DEV + usize::from(*t))] = 1.0;
            let block = WEIGHTS + N_INPUTS * (len.clamp(&1, &MAX_PLAN) - 1);
            for k in 0..N_INPUTS {
                x[(i, block + k)] = (inputs[k] - mean[k]) / scale[k];
            }
        }
        let y = DVector::from_iterator(n, samples.iter().map(|s| f64::from(u8::from(s.3))));
        let ridge = DVector::from_fn(dim, |j, _| match j {
            0 => RIDGE_BIAS,
            j if j < DEV => RIDGE_VIEW,
            j if j < WEIGHTS => RIDGE_DEVIATION,
            _ => RIDGE_SHARED,
        });
        Stated {
            x,
            y,
            ridge,
            mean,
            scale,
        }
    }

    impl Stated {
        /// The gradient of the penalised log-loss `sum_i log(1 + e^z_i) -
        /// y_i z_i + sum_j ridge_j theta_j^2 / 2`, `z = x theta`:
        /// `x^T (sigmoid(z) - y) + ridge theta`.
        fn gradient(&self, theta: &DVector<f64>) -> DVector<f64> {
            let p = (&self.x * theta).map(sigmoid);
            self.x.transpose() * (p - &self.y) + self.ridge.component_mul(theta)
        }

        /// Its Hessian `x^T diag(p (1 - p)) x + diag(ridge)`.
        fn hessian(&self, theta: &DVector<f64>) -> DMatrix<f64> {
            let p = (&self.x * theta).map(sigmoid);
            let mut wx = self.x.clone();
            for (i, mut row) in wx.row_iter_mut().enumerate() {
                row *= p[i] * (1.0 - p[i]);
            }
            self.x.transpose() * wx + DMatrix::from_diagonal(&self.ridge)
        }

        /// The minimiser: Newton steps until the gradient vanishes (below
        /// `1e-10` in every entry; the loss is strictly convex).
        fn minimise(&self) -> DVector<f64> {
            let mut theta = DVector::zeros(self.ridge.len());
            for _ in 0..100 {
                let g = self.gradient(&theta);
                if g.amax() < 1e-10 {
                    return theta;
                }
                let h = self.hessian(&theta).cholesky().expect("positive definite");
                theta -= h.solve(&g);
            }
            panic!("Newton did not converge");
        }

        /// The model of `theta`: a target set's intercept is
        /// `bias + sum_{d in T} beta_d + dev_T`.
        fn model(&self, theta: &DVector<f64>) -> PolicyModel {
            PolicyModel {
                mean: self.mean,
                scale: self.scale,
                intercept: std::array::from_fn(|t| {
                    let views: f64 = (0..CANDIDATES)
                        .filter(|d| t & (1 << d) != 0)
                        .map(|d| theta[BETA + d])
                        .sum();
                    theta[0] + views + theta[DEV + t]
                }),
                weights: std::array::from_fn(|l| {
                    std::array::from_fn(|k| theta[WEIGHTS + N_INPUTS * l + k])
                }),
            }
        }
    }

    /// Asserts `a` and `b` agree within `tol` in every parameter.
    fn assert_models_close(a: &PolicyModel, b: &PolicyModel, tol: f64, what: &str) {
        let flat = |m: &PolicyModel| -> Vec<f64> {
            let mut v: Vec<f64> = m
                .mean
                .iter()
                .chain(&m.scale)
                .chain(&m.intercept)
                .copied()
                .collect();
            v.extend(m.weights.iter().flatten());
            v
        };
        for (k, (x, y)) in flat(a).iter().zip(flat(b)).enumerate() {
            assert!(
                (x - y).abs() <= tol * (1.0 + y.abs()),
                "{what}: parameter {k}: {x} vs {y}"
            );
        }
    }

    #[test]
    fn logistic_by_hand_with_uninformative_inputs() {
        // n samples, all with the same inputs (standardised to 0, so the
        // weights get no gradient and stay 0), target {view 2} (mask 2), plan
        // length 1, k of them right. The gradient in the bias, beta_1 and
        // dev_2 is (n p - k) + ridge_j theta_j, so theta_j = (k - n p) /
        // ridge_j, and z = bias + beta_1 + dev_2 solves
        // z = (k - n sigmoid(z)) (1 / RIDGE_BIAS + 1 / RIDGE_VIEW + 1 / RIDGE_DEVIATION).
        let (n, k) = (10usize, 7usize);
        let x = [0.5; N_INPUTS];
        let samples: Vec<Sample> = (0..n).map(|i| (x, 2, 1, i < k)).collect();
        let spread = 1.0 / RIDGE_BIAS + 1.0 / RIDGE_VIEW + 1.0 / RIDGE_DEVIATION;
        let excess = |z: f64| z - (k as f64 - n as f64 * sigmoid(z)) * spread;
        let (mut lo, mut hi) = (-50.0f64, 50.0f64);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if excess(mid) > 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let z = 0.5 * (lo + hi);
        // sigmoid(z) a little under 0.7: the ridge pulls towards 0.
        assert!(z > 0.8 && z < 0.85, "{z}");
        let m = fit_logistic(&samples).unwrap();
        let e = k as f64 - n as f64 * sigmoid(z);
        assert!(
            (m.intercept[2] - z).abs() < 1e-9,
            "{} vs {z}",
            m.intercept[2]
        );
        // T = {view 1} (mask 1) shares only the bias; T = {1, 2} (mask 3) the
        // bias and beta_1.
        assert!((m.intercept[1] - e / RIDGE_BIAS).abs() < 1e-9);
        assert!((m.intercept[3] - e * (1.0 / RIDGE_BIAS + 1.0 / RIDGE_VIEW)).abs() < 1e-9);
        assert!(m.weights.iter().flatten().all(|&w| w == 0.0));
        assert_eq!((m.mean, m.scale), ([0.5; N_INPUTS], [1.0; N_INPUTS]));
    }

    #[test]
    fn logistic_is_the_minimiser_of_the_stated_loss() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for case in 0..6 {
            let n = 200 + 150 * case;
            let samples: Vec<Sample> = (0..n)
                .map(|i| {
                    let x: [f64; N_INPUTS] = std::array::from_fn(|k| {
                        if k == 6 {
                            f64::from(rng.random_range(0..5u8))
                        } else {
                            rng.random_range(-2.0..2.0) * (1.0 + k as f64)
                        }
                    });
                    let t: ViewSet = rng.random_range(1..VIEW_SETS as u8);
                    let len = rng.random_range(1..=MAX_PLAN);
                    let y = rng.random_range(0.0..1.0)
                        < 0.3 + 0.1 * x[0].tanh() + 0.05 * (i % 3) as f64;
                    (x, t, len, y)
                })
                .collect();
            let problem = stated(&samples);
            let theta = problem.minimise();
            let fitted = fit_logistic(&samples).unwrap();
            assert_models_close(
                &fitted,
                &problem.model(&theta),
                1e-8,
                &format!("case {case}"),
            );
            assert!(fitted.weights[0].iter().any(|&w| w.abs() > 1e-3));
        }
    }
}
