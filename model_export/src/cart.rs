//! CART classification trees with the Gini criterion, grown on the agent's
//! `i16` PCA codes so the exported thresholds are exact.
//!
//! * Rows carry integer weights (the bootstrap multiplicity of their pepper).
//! * At each node `m_try` of the 5 components are drawn without replacement;
//!   if none of them can split the node (all codes equal), the remaining
//!   components are tried in the drawn order until one can (as scikit-learn
//!   does), so a node only becomes a leaf when it is pure or all its rows have
//!   identical codes.
//! * A split on component `f` between adjacent distinct codes `a < b` uses the
//!   threshold `t = a` and sends `x <= t` left. The best split maximises
//!   `(l0^2 + l1^2) / n_l + (r0^2 + r1^2) / n_r`, i.e. minimises the weighted
//!   Gini impurity of the children; the score is computed in `f64` and equal
//!   scores keep the first found (drawn component order, then the lowest
//!   threshold). Two splits of exactly equal impurity can round to different
//!   scores; then the higher rounding wins, not the first (a test pins such
//!   a case).
//! * Trees are fully grown (MATLAB's `TreeBagger` default, minimum leaf size 1).
//! * A leaf votes for the weighted majority; a tie is immature.

use pepper_core::model::N_COMPONENTS;
use rand::RngExt;

/// Codes of one row.
pub type Codes = [i16; N_COMPONENTS];

/// A node of a trainer-side tree (root at index 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TreeNode {
    /// A leaf voting `mature`.
    Leaf(bool),
    /// `codes[feature] <= threshold` goes to `left`, else `right`.
    Split {
        /// Component.
        feature: u8,
        /// Threshold.
        threshold: i16,
        /// Left node index.
        left: u32,
        /// Right node index.
        right: u32,
    },
}

/// A trainer-side tree; nodes are in preorder (a parent before its children).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tree {
    /// Nodes, root first.
    pub nodes: Vec<TreeNode>,
}

impl Tree {
    /// The tree's vote for one code vector.
    pub fn predict(&self, codes: &Codes) -> bool {
        let mut i = 0usize;
        loop {
            match self.nodes[i] {
                TreeNode::Leaf(m) => return m,
                TreeNode::Split {
                    feature,
                    threshold,
                    left,
                    right,
                } => {
                    i = if codes[usize::from(feature)] <= threshold {
                        left as usize
                    } else {
                        right as usize
                    }
                }
            }
        }
    }
    /// Number of split nodes.
    pub fn n_splits(&self) -> usize {
        self.nodes
            .iter()
            .filter(|n| matches!(n, TreeNode::Split { .. }))
            .count()
    }
}

/// Gini impurity `1 - sum p_k^2` of weighted class counts.
pub fn gini(w0: f64, w1: f64) -> f64 {
    let n = w0 + w1;
    if n <= 0.0 {
        return 0.0;
    }
    1.0 - (w0 / n).powi(2) - (w1 / n).powi(2)
}

/// A training set's rows sorted by each component's code (ties by row
/// index), computed once and shared by every tree grown on the set: a node
/// then finds its rows in code order by partitioning its parent's, instead
/// of sorting them for every component it tries.
#[derive(Debug, Clone)]
pub struct Presorted {
    by: [Vec<u32>; N_COMPONENTS],
}

impl Presorted {
    /// Sorts `rows` (distinct indices into `codes`) by each component.
    pub fn new(codes: &[Codes], rows: &[u32]) -> Self {
        Presorted {
            by: std::array::from_fn(|f| {
                let mut r = rows.to_vec();
                r.sort_unstable_by_key(|&i| (codes[i as usize][f], i));
                r
            }),
        }
    }
    /// All rows of `codes`.
    pub fn all(codes: &[Codes]) -> Self {
        let rows: Vec<u32> = (0..codes.len() as u32).collect();
        Self::new(codes, &rows)
    }
}

struct Grower<'a, R> {
    codes: &'a [Codes],
    labels: &'a [bool],
    weights: &'a [u32],
    m_try: usize,
    rng: &'a mut R,
    nodes: Vec<TreeNode>,
    /// The rows with weight > 0 in code order per component; a node owns
    /// the same range `lo..hi` of all five (the same rows, each in its
    /// component's order).
    ord: [Vec<u32>; N_COMPONENTS],
    /// Per row: goes left at the split being made.
    left: Vec<bool>,
    /// Scratch of the stable partition.
    tmp: Vec<u32>,
}

/// Grows one tree on the rows `rows` (distinct indices into `codes`,
/// `labels`, `weights`; rows with weight 0 are ignored).
pub fn grow<R: rand::Rng>(
    codes: &[Codes],
    labels: &[bool],
    weights: &[u32],
    rows: &[u32],
    m_try: usize,
    rng: &mut R,
) -> Tree {
    grow_presorted(
        codes,
        labels,
        weights,
        &Presorted::new(codes, rows),
        m_try,
        rng,
    )
}

/// [`grow`] on the rows of `sorted` (a forest sorts its set once for all
/// its trees). The tree is the one the straightforward per-node sort grows,
/// node for node, with the same draws from `rng`.
pub fn grow_presorted<R: rand::Rng>(
    codes: &[Codes],
    labels: &[bool],
    weights: &[u32],
    sorted: &Presorted,
    m_try: usize,
    rng: &mut R,
) -> Tree {
    // Branch-free filters and partitions: which rows a bootstrap keeps and
    // which side of a split a row goes to are coin flips to the predictor.
    let ord: [Vec<u32>; N_COMPONENTS] = std::array::from_fn(|f| {
        let mut v = vec![0u32; sorted.by[f].len()];
        let mut k = 0;
        for &r in &sorted.by[f] {
            v[k] = r;
            k += usize::from(weights[r as usize] > 0);
        }
        v.truncate(k);
        v
    });
    let n = ord[0].len();
    let mut g = Grower {
        codes,
        labels,
        weights,
        m_try: m_try.clamp(1, N_COMPONENTS),
        rng,
        nodes: Vec::new(),
        ord,
        left: vec![false; codes.len()],
        tmp: vec![0; n],
    };
    let (w0, w1) = g.counts(&g.ord[0][..]);
    g.build(0, n, w0, w1);
    Tree { nodes: g.nodes }
}

impl<R: rand::Rng> Grower<'_, R> {
    fn counts(&self, rows: &[u32]) -> (u64, u64) {
        let (mut w0, mut w1) = (0u64, 0u64);
        for &r in rows {
            let w = u64::from(self.weights[r as usize]);
            if self.labels[r as usize] {
                w1 += w;
            } else {
                w0 += w;
            }
        }
        (w0, w1)
    }

    /// Best split on feature `f` of the node `lo..hi`: (score, threshold,
    /// left class weights). Stops at a perfect split (both sides pure):
    /// its score is exactly `w0 + w1` (sums of integers below 2^53), and
    /// every other split's is at least `2 / (w0 + w1)` below that, far more
    /// than the rounding, so nothing after it can score higher and win.
    fn best_on(
        &self,
        lo: usize,
        hi: usize,
        f: usize,
        w0: u64,
        w1: u64,
    ) -> Option<(f64, i16, u64, u64)> {
        let seg = &self.ord[f][lo..hi];
        let (mut l0, mut l1) = (0u64, 0u64);
        let mut best: Option<(f64, i16, u64, u64)> = None;
        for k in 0..seg.len() - 1 {
            let r = seg[k] as usize;
            let w = u64::from(self.weights[r]);
            if self.labels[r] {
                l1 += w;
            } else {
                l0 += w;
            }
            let (a, b) = (self.codes[r][f], self.codes[seg[k + 1] as usize][f]);
            if a == b {
                continue;
            }
            let (r0, r1) = (w0 - l0, w1 - l1);
            let nl = (l0 + l1) as f64;
            let nr = (r0 + r1) as f64;
            let score = ((l0 * l0 + l1 * l1) as f64) / nl + ((r0 * r0 + r1 * r1) as f64) / nr;
            if best.is_none_or(|(s, ..)| score > s) {
                best = Some((score, a, l0, l1));
                if (l0 == 0 || l1 == 0) && (r0 == 0 || r1 == 0) {
                    break;
                }
            }
        }
        best
    }

    /// Grows the node of the rows `lo..hi` (class weights `w0`, `w1`).
    fn build(&mut self, lo: usize, hi: usize, w0: u64, w1: u64) -> u32 {
        let idx = self.nodes.len() as u32;
        if w0 == 0 || w1 == 0 {
            self.nodes.push(TreeNode::Leaf(w1 > w0));
            return idx;
        }
        let mut perm = [0u8, 1, 2, 3, 4];
        for i in 0..N_COMPONENTS - 1 {
            let j = self.rng.random_range(i..N_COMPONENTS);
            perm.swap(i, j);
        }
        let mut best: Option<(f64, u8, i16, u64, u64)> = None;
        let perfect = (w0 + w1) as f64;
        for (k, &f) in perm.iter().enumerate() {
            if k >= self.m_try && best.is_some() {
                break;
            }
            if let Some((s, t, l0, l1)) = self.best_on(lo, hi, usize::from(f), w0, w1)
                && best.is_none_or(|(bs, ..)| s > bs)
            {
                best = Some((s, f, t, l0, l1));
                // A perfect split is never beaten (see `best_on`).
                if s == perfect {
                    break;
                }
            }
        }
        let Some((_, feature, threshold, l0, l1)) = best else {
            self.nodes.push(TreeNode::Leaf(w1 > w0));
            return idx;
        };
        // In the split component's order the left rows (code <= threshold)
        // are a prefix.
        let f = usize::from(feature);
        let seg = &self.ord[f][lo..hi];
        let nl = seg.partition_point(|&r| self.codes[r as usize][f] <= threshold);
        let (r0, r1) = (w0 - l0, w1 - l1);
        // Both children pure: they are leaves and never look at the rows.
        if !((l0 == 0 || l1 == 0) && (r0 == 0 || r1 == 0)) {
            let Grower { ord, left, tmp, .. } = self;
            for (k, &r) in ord[f][lo..hi].iter().enumerate() {
                left[r as usize] = k < nl;
            }
            // Stable partitions keep the other components' orders.
            for (g, o) in ord.iter_mut().enumerate() {
                if g == f {
                    continue;
                }
                let seg = &mut o[lo..hi];
                let tmp = &mut tmp[..seg.len()];
                let (mut w, mut t) = (0, 0);
                for i in 0..seg.len() {
                    let r = seg[i];
                    let l = left[r as usize];
                    seg[w] = r;
                    tmp[t] = r;
                    w += usize::from(l);
                    t += usize::from(!l);
                }
                seg[w..].copy_from_slice(&tmp[..t]);
            }
        }
        self.nodes.push(TreeNode::Leaf(false)); // placeholder
        let left = self.build(lo, lo + nl, l0, l1);
        let right = self.build(lo + nl, hi, r0, r1);
        self.nodes[idx as usize] = TreeNode::Split {
            feature,
            threshold,
            left,
            right,
        };
        idx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn c1(x: i16) -> Codes {
        [x, 0, 0, 0, 0]
    }

    #[test]
    fn gini_by_hand() {
        assert_eq!(gini(5.0, 5.0), 0.5);
        assert_eq!(gini(3.0, 0.0), 0.0);
        assert!((gini(1.0, 3.0) - 0.375).abs() < 1e-15); // 1 - 1/16 - 9/16
        assert!((gini(2.0, 1.0) - 4.0 / 9.0).abs() < 1e-15);
    }

    #[test]
    fn separable_1d_set_is_one_split_at_the_lower_code() {
        // Codes 1..=4 immature, 10..=12 mature on component 0 only; the other
        // components are constant, so whatever is drawn, component 0 splits.
        let codes: Vec<Codes> = [1, 2, 3, 4, 10, 11, 12].map(c1).to_vec();
        let labels = [false, false, false, false, true, true, true];
        let w = [1; 7];
        let rows: Vec<u32> = (0..7).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let t = grow(&codes, &labels, &w, &rows, 1, &mut rng);
        assert_eq!(
            t.nodes,
            vec![
                TreeNode::Split {
                    feature: 0,
                    threshold: 4,
                    left: 1,
                    right: 2
                },
                TreeNode::Leaf(false),
                TreeNode::Leaf(true),
            ]
        );
        assert!(!t.predict(&c1(4)));
        assert!(t.predict(&c1(5)));
    }

    #[test]
    fn best_gini_split_by_hand() {
        // x: 1 1 2 3 3 4, y: 0 0 1 0 1 1. Candidate thresholds:
        // t=1: L {0,0} R {1,0,1,1}: score 4/2 + (1+9)/4 = 4.5
        // t=2: L {0,0,1} R {0,1,1}: (4+1)/3 + (1+4)/3 = 3.33
        // t=3: L {0,0,1,0,1} R {1}: (9+4)/5 + 1 = 3.6
        // -> t = 1, then the right side {2:1, 3:0, 3:1, 4:1} splits again.
        let codes: Vec<Codes> = [1, 1, 2, 3, 3, 4].map(c1).to_vec();
        let labels = [false, false, true, false, true, true];
        let rows: Vec<u32> = (0..6).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let t = grow(&codes, &labels, &[1; 6], &rows, 5, &mut rng);
        assert_eq!(
            t.nodes[0],
            TreeNode::Split {
                feature: 0,
                threshold: 1,
                left: 1,
                right: 2
            }
        );
        // Code 3 holds both classes: the leaf for x = 3 is a tie (1 vs 1) ->
        // immature. Training accuracy is otherwise perfect.
        assert!(!t.predict(&c1(1)));
        assert!(t.predict(&c1(2)));
        assert!(!t.predict(&c1(3)));
        assert!(t.predict(&c1(4)));
        // With weight 2 on the mature x = 3 row, x = 3 becomes mature.
        let t = grow(&codes, &labels, &[1, 1, 1, 1, 2, 1], &rows, 5, &mut rng);
        assert!(t.predict(&c1(3)));
    }

    #[test]
    fn xor_needs_two_levels_and_is_learnt_exactly() {
        // mature iff (c0 > 0) xor (c1 > 0); each quadrant twice. No single
        // split improves Gini, but a fully grown tree still separates it.
        let mut codes = Vec::new();
        let mut labels = Vec::new();
        for &(a, b) in &[
            (-5, -5),
            (-3, -4),
            (5, 5),
            (4, 3),
            (-5, 5),
            (-4, 3),
            (5, -5),
            (3, -4),
        ] {
            codes.push([a, b, 7, 7, 7]);
            labels.push((a > 0) ^ (b > 0));
        }
        let rows: Vec<u32> = (0..8).collect();
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let t = grow(&codes, &labels, &[1; 8], &rows, 2, &mut rng);
            for (c, &l) in codes.iter().zip(&labels) {
                assert_eq!(t.predict(c), l, "seed {seed}");
            }
            // Only components 0 and 1 can split.
            for n in &t.nodes {
                if let TreeNode::Split { feature, .. } = n {
                    assert!(*feature < 2);
                }
            }
            assert!(t.n_splits() >= 3);
        }
    }

    #[test]
    fn zero_weight_rows_are_ignored_and_pure_sets_are_one_leaf() {
        let codes: Vec<Codes> = [1, 2, 3].map(c1).to_vec();
        let labels = [true, false, true];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let t = grow(&codes, &labels, &[1, 0, 3], &[0, 1, 2], 1, &mut rng);
        assert_eq!(t.nodes, vec![TreeNode::Leaf(true)]);
    }
    /// A split's impurity: the children's Gini impurities weighted by their
    /// weights, `n_l G(l) + n_r G(r)`, as the exact fraction `num / den`
    /// (`n G = n (1 - (a/n)^2 - (b/n)^2) = 2 a b / n` for class weights `a`,
    /// `b` summing to `n`).
    #[derive(Debug, Clone, Copy)]
    struct Impurity {
        num: u128,
        den: u128,
    }

    impl Impurity {
        fn of((l0, l1): (u64, u64), (r0, r1): (u64, u64)) -> Self {
            let (nl, nr) = (u128::from(l0 + l1), u128::from(r0 + r1));
            let (l, r) = (2 * u128::from(l0 * l1), 2 * u128::from(r0 * r1));
            Impurity {
                num: l * nr + r * nl,
                den: nl * nr,
            }
        }

        fn less_than(self, other: Self) -> bool {
            self.num * other.den < other.num * self.den
        }
    }

    /// The module docs' score of a split, `(l0^2 + l1^2) / n_l + (r0^2 +
    /// r1^2) / n_r` (`n - ` the [`Impurity`]), evaluated in `f64` as the
    /// grower evaluates it: two splits of exactly equal impurity may round
    /// to different scores, and the higher rounding wins over the first.
    fn score((l0, l1): (u64, u64), (r0, r1): (u64, u64)) -> f64 {
        ((l0 * l0 + l1 * l1) as f64) / ((l0 + l1) as f64)
            + ((r0 * r0 + r1 * r1) as f64) / ((r0 + r1) as f64)
    }

    /// The class weights `(immature, mature)` of `rows`.
    fn class_weights(labels: &[bool], weights: &[u32], rows: &[u32]) -> (u64, u64) {
        let weight = |mature: bool| {
            rows.iter()
                .filter(|&&r| labels[r as usize] == mature)
                .map(|&r| u64::from(weights[r as usize]))
                .sum()
        };
        (weight(false), weight(true))
    }

    /// The CART grower as the module docs state it, each node on its own
    /// rows, every split tried: the tree [`grow`] must grow, node for node,
    /// with the same draws from `rng`.
    ///
    /// * Rows of weight 0 take no part.
    /// * A pure node (one class weight 0) is a leaf voting for the larger
    ///   class weight.
    /// * Otherwise the components are shuffled (Fisher-Yates: `i` swapped
    ///   with `rng.random_range(i..5)` for `i` in `0..4`); the splits of a
    ///   component are its node's distinct codes but the largest, each a
    ///   threshold `t` sending `code <= t` left; the split made has the
    ///   highest [`score`] among the splits of the first `m_try` components
    ///   drawn, or when none of them can split, of the first drawn after
    ///   them that can; of equal scores the first (component order, then the
    ///   lower threshold). It always has the least [`Impurity`] of them
    ///   (checked at every node: the `f64` rounding decides only between
    ///   exactly equal impurities). No component can split: a leaf voting
    ///   for the larger class weight (a tie is immature).
    /// * Nodes in preorder: a node, its left subtree, its right subtree.
    fn grow_spec<R: rand::Rng>(
        codes: &[Codes],
        labels: &[bool],
        weights: &[u32],
        rows: &[u32],
        m_try: usize,
        rng: &mut R,
    ) -> Tree {
        let rows: Vec<u32> = rows
            .iter()
            .copied()
            .filter(|&r| weights[r as usize] > 0)
            .collect();
        let total: u64 = rows.iter().map(|&r| u64::from(weights[r as usize])).sum();
        assert!(
            total < 1 << 25,
            "the exact impurities need weights under 2^25"
        );
        let mut nodes = Vec::new();
        let m_try = m_try.clamp(1, N_COMPONENTS);
        spec_node(&mut nodes, codes, labels, weights, &rows, m_try, rng);
        Tree { nodes }
    }

    /// Grows the node of `rows` and its subtrees into `nodes` (see
    /// [`grow_spec`]); returns its index.
    fn spec_node<R: rand::Rng>(
        nodes: &mut Vec<TreeNode>,
        codes: &[Codes],
        labels: &[bool],
        weights: &[u32],
        rows: &[u32],
        m_try: usize,
        rng: &mut R,
    ) -> u32 {
        let idx = nodes.len() as u32;
        let (w0, w1) = class_weights(labels, weights, rows);
        nodes.push(TreeNode::Leaf(w1 > w0));
        if w0 == 0 || w1 == 0 {
            return idx;
        }
        let mut order = [0u8, 1, 2, 3, 4];
        for i in 0..N_COMPONENTS - 1 {
            order.swap(i, rng.random_range(i..N_COMPONENTS));
        }
        let sides = |f: usize, t: i16| -> (Vec<u32>, Vec<u32>) {
            rows.iter().partition(|&&r| codes[r as usize][f] <= t)
        };
        let mut best: Option<(f64, Impurity, u8, i16)> = None;
        let mut least: Option<Impurity> = None;
        for (k, &f) in order.iter().enumerate() {
            if k >= m_try && best.is_some() {
                break;
            }
            let mut thresholds: Vec<i16> = rows
                .iter()
                .map(|&r| codes[r as usize][usize::from(f)])
                .collect();
            thresholds.sort_unstable();
            thresholds.dedup();
            thresholds.pop();
            for t in thresholds {
                let (left, right) = sides(usize::from(f), t);
                let (l, r) = (
                    class_weights(labels, weights, &left),
                    class_weights(labels, weights, &right),
                );
                let (s, impurity) = (score(l, r), Impurity::of(l, r));
                if best.is_none_or(|(b, ..)| s > b) {
                    best = Some((s, impurity, f, t));
                }
                if least.is_none_or(|m| impurity.less_than(m)) {
                    least = Some(impurity);
                }
            }
        }
        let Some((_, impurity, feature, threshold)) = best else {
            return idx;
        };
        let least = least.expect("a split was scored");
        assert!(
            !least.less_than(impurity),
            "node {idx}: split {feature} <= {threshold} is not the least impure"
        );
        let (left_rows, right_rows) = sides(usize::from(feature), threshold);
        let left = spec_node(nodes, codes, labels, weights, &left_rows, m_try, rng);
        let right = spec_node(nodes, codes, labels, weights, &right_rows, m_try, rng);
        nodes[idx as usize] = TreeNode::Split {
            feature,
            threshold,
            left,
            right,
        };
        idx
    }

    #[test]
    fn exactly_tied_splits_go_to_the_higher_rounding() {
        // Case 68 of `trees_meet_the_spec`, node 3 (class weights 4 and 32):
        // children (2, 4) | (2, 28) and (0, 16) | (4, 16) have the same
        // impurity, 16/6 + 56/30 = 0 + 128/20 = 6.4, but their scores 36 -
        // 6.4 round to 29.599999999999998 and 29.6. The first found scores
        // lower, so the later one is taken: the grower's tie rule holds for
        // equal `f64` scores, not for equal impurities.
        let (first, later) = (((2, 4), (2, 28)), ((0, 16), (4, 16)));
        let (a, b) = (
            Impurity::of(first.0, first.1),
            Impurity::of(later.0, later.1),
        );
        assert!(!a.less_than(b) && !b.less_than(a), "{a:?} {b:?}");
        assert!(score(first.0, first.1) < score(later.0, later.1));
    }

    #[test]
    fn weighted_gini_is_twice_the_class_product_over_the_weight() {
        // 2 a b / n = n gini(a, b), e.g. (1, 3): 6 / 4 = 4 * 0.375.
        for (a, b) in [(1u64, 3u64), (2, 1), (5, 5), (7, 0), (0, 4), (13, 2)] {
            let n = (a + b) as f64;
            let by_hand = 2.0 * (a * b) as f64 / n;
            assert!((n * gini(a as f64, b as f64) - by_hand).abs() < 1e-12);
        }
        // x 1 1 2 3 3 4, y 0 0 1 0 1 1 (`best_gini_split_by_hand`): t = 1
        // leaves L {0, 0} (0) and R {1, 0, 1, 1} (2 * 1 * 3 / 4 = 1.5); t = 2
        // L {0, 0, 1}, R {0, 1, 1}: 4/3 + 4/3 = 2.67. The least is t = 1.
        let t1 = Impurity::of((2, 0), (1, 3));
        let t2 = Impurity::of((2, 1), (1, 2));
        assert_eq!((t1.num, t1.den), (2 * 3 * 2, 2 * 4));
        assert!(t1.less_than(t2) && !t2.less_than(t1) && !t1.less_than(t1));
    }

    #[test]
    fn trees_meet_the_spec() {
        use rand::Rng;
        let mut data = ChaCha8Rng::seed_from_u64(13);
        for case in 0..120 {
            let n = data.random_range(2..400usize);
            // Narrow code ranges on some components: many ties.
            let span: [i16; N_COMPONENTS] = std::array::from_fn(|f| [3, 40, 2000, 7, 300][f]);
            let codes: Vec<Codes> = (0..n)
                .map(|_| std::array::from_fn(|f| data.random_range(-span[f]..=span[f])))
                .collect();
            let labels: Vec<bool> = codes
                .iter()
                .map(|c| (c[0] + c[1] / 10 + data.random_range(-3..=3)) > 0)
                .collect();
            let weights: Vec<u32> = (0..n).map(|_| data.random_range(0..4u32)).collect();
            let rows: Vec<u32> = (0..n as u32)
                .filter(|_| data.random_range(0..10) > 0)
                .collect();
            let m_try = 1 + case % N_COMPONENTS;
            let seed = data.next_u64();
            let mut a = ChaCha8Rng::seed_from_u64(seed);
            let mut b = ChaCha8Rng::seed_from_u64(seed);
            let fast = grow(&codes, &labels, &weights, &rows, m_try, &mut a);
            let spec = grow_spec(&codes, &labels, &weights, &rows, m_try, &mut b);
            assert_eq!(fast, spec, "case {case}: n {n}, m_try {m_try}");
            assert_eq!(a.next_u64(), b.next_u64(), "case {case}: draws differ");
            if case == 0 {
                assert!(fast.n_splits() > 5, "{}", fast.n_splits());
            }
        }
    }
}
