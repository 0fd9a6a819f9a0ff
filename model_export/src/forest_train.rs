//! Random forest training: bootstrap by pepper, one CART per tree, trees in
//! parallel, deterministic by seed whatever the thread count.
//!
//! Tree `t` draws from `ChaCha8Rng::seed_from_u64(seed)` on stream `t`: it
//! draws `n_peppers` peppers with replacement (a pepper's rows are all in the
//! sample, weighted by how often it was drawn, or all out) and then grows the
//! tree with the same generator.

use crate::cart::{self, Codes, Presorted, Tree, TreeNode};
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use pepper_core::model::{Child, Classification, MAX_TREE_NODES, Node};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Rows to train on: codes, labels and the pepper (group) of each row.
#[derive(Debug, Clone, Copy)]
pub struct TrainSet<'a> {
    /// Codes per row.
    pub codes: &'a [Codes],
    /// Mature per row.
    pub labels: &'a [bool],
    /// Pepper index (0..n_groups) per row.
    pub group: &'a [u32],
    /// Number of peppers.
    pub n_groups: usize,
}

/// Forest hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ForestParams {
    /// Number of trees (the paper: 1000).
    pub n_trees: usize,
    /// Components drawn per split (the paper: 1 for red, 2 for yellow).
    pub m_try: usize,
    /// Seed.
    pub seed: u64,
    /// Weight of an immature row beside a mature row's 1 in every tree's
    /// split impurity and leaf majority (class weighting), 1..=10; 1 is the
    /// paper's unweighted forest.
    pub immature_weight: u32,
}

/// A trained forest with the bootstrap multiplicity of each pepper per tree.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainedForest {
    /// Trees.
    pub trees: Vec<Tree>,
    /// `in_bag[t][g]`: how often tree `t` drew pepper `g`.
    pub in_bag: Vec<Vec<u16>>,
}

/// The generator of tree `t`.
pub fn tree_rng(seed: u64, t: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(t as u64);
    r
}

/// Draws `n` peppers with replacement: multiplicity per pepper.
pub fn bootstrap_peppers(n: usize, rng: &mut ChaCha8Rng) -> Vec<u16> {
    let mut counts = vec![0u16; n];
    for _ in 0..n {
        counts[rng.random_range(0..n)] += 1;
    }
    counts
}

fn train_tree(
    set: &TrainSet,
    sorted: &Presorted,
    params: &ForestParams,
    t: usize,
) -> (Tree, Vec<u16>) {
    let mut rng = tree_rng(params.seed, t);
    let counts = bootstrap_peppers(set.n_groups, &mut rng);
    let weights: Vec<u32> = set
        .group
        .iter()
        .zip(set.labels)
        .map(|(&g, &mature)| {
            let class = if mature { 1 } else { params.immature_weight };
            u32::from(counts[g as usize]) * class
        })
        .collect();
    let tree = cart::grow_presorted(
        set.codes,
        set.labels,
        &weights,
        sorted,
        params.m_try,
        &mut rng,
    );
    (tree, counts)
}

/// Trains a forest on the current rayon pool; `progress` advances per tree.
pub fn train(
    set: &TrainSet,
    params: &ForestParams,
    progress: Option<&ProgressBar>,
) -> Result<TrainedForest> {
    if params.n_trees == 0 {
        bail!("the forest needs at least one tree");
    }
    if set.n_groups == 0 || set.codes.is_empty() {
        bail!("no training rows");
    }
    if set.codes.len() != set.labels.len() || set.codes.len() != set.group.len() {
        bail!("codes, labels and groups differ in length");
    }
    if set.group.iter().any(|&g| g as usize >= set.n_groups) {
        bail!("a row's pepper index is out of range");
    }
    // Every tree grows on the same rows: sorted by each component once.
    let sorted = Presorted::all(set.codes);
    let (trees, in_bag) = (0..params.n_trees)
        .into_par_iter()
        .map(|t| {
            let r = train_tree(set, &sorted, params, t);
            if let Some(p) = progress {
                p.inc(1);
            }
            r
        })
        .unzip();
    Ok(TrainedForest { trees, in_bag })
}

/// A tree node for [`descend`]: `next[0]` if `codes[feature] <= threshold`,
/// else `next[1]`; a leaf goes to itself (threshold `i16::MAX`).
#[derive(Debug, Clone, Copy)]
struct Step {
    feature: u8,
    threshold: i16,
    next: [u32; 2],
    mature: bool,
}

/// Code vectors [`descend`] takes through a tree side by side.
const LANES: usize = 8;

/// `tree` as [`Step`]s into `out`; returns its depth (edges on the longest
/// path from the root).
fn flatten(tree: &Tree, out: &mut Vec<Step>) -> usize {
    out.clear();
    let mut depth = vec![0usize; tree.nodes.len()];
    let mut max = 0;
    for (i, n) in tree.nodes.iter().enumerate() {
        out.push(match *n {
            TreeNode::Leaf(mature) => {
                max = max.max(depth[i]);
                Step {
                    feature: 0,
                    threshold: i16::MAX,
                    next: [i as u32; 2],
                    mature,
                }
            }
            TreeNode::Split {
                feature,
                threshold,
                left,
                right,
            } => {
                // Preorder: children come after their parent.
                depth[left as usize] = depth[i] + 1;
                depth[right as usize] = depth[i] + 1;
                Step {
                    feature,
                    threshold,
                    next: [left, right],
                    mature: false,
                }
            }
        });
    }
    max
}

/// The votes of the tree `steps` (of depth `depth`) on up to [`LANES`] code
/// vectors at once (lanes past `codes.len()` vote on zeros and are to be
/// ignored): every lane takes `depth` steps (a leaf steps to itself),
/// branch-free, the lanes' loads overlapping. The same leaves as
/// [`Tree::predict`].
fn descend(steps: &[Step], depth: usize, codes: &[Codes]) -> [bool; LANES] {
    // Eight codes a lane: `feature & 7` needs no bounds check.
    let mut lanes = [[0i16; 8]; LANES];
    for (l, c) in lanes.iter_mut().zip(codes) {
        l[..c.len()].copy_from_slice(c);
    }
    let mut at = [0usize; LANES];
    for _ in 0..depth {
        for (a, l) in at.iter_mut().zip(&lanes) {
            let s = &steps[*a];
            *a = s.next[usize::from(l[usize::from(s.feature & 7)] > s.threshold)] as usize;
        }
    }
    at.map(|a| steps[a].mature)
}

impl TrainedForest {
    /// Votes `[immature, mature]` of all trees.
    pub fn votes(&self, codes: &Codes) -> [u32; 2] {
        let mut v = [0; 2];
        for t in &self.trees {
            v[usize::from(t.predict(codes))] += 1;
        }
        v
    }
    /// The forest's classification.
    pub fn classify(&self, codes: &Codes) -> Classification {
        Classification::from_votes(self.votes(codes))
    }
    /// Votes of the trees for which pepper `group` was out of bag.
    pub fn oob_votes(&self, group: usize, codes: &Codes) -> [u32; 2] {
        let mut v = [0; 2];
        for (t, bag) in self.trees.iter().zip(&self.in_bag) {
            if bag[group] == 0 {
                v[usize::from(t.predict(codes))] += 1;
            }
        }
        v
    }
    /// [`oob_votes`](Self::oob_votes) of several code vectors of pepper
    /// `group` at once: one pass over the trees (vote counts do not depend
    /// on the order they are counted in).
    pub fn oob_votes_many<const N: usize>(
        &self,
        group: usize,
        codes: &[Codes; N],
    ) -> [[u32; 2]; N] {
        let mut v = [[0; 2]; N];
        for (t, bag) in self.trees.iter().zip(&self.in_bag) {
            if bag[group] == 0 {
                for (v, c) in v.iter_mut().zip(codes) {
                    v[usize::from(t.predict(c))] += 1;
                }
            }
        }
        v
    }
    /// [`oob_votes`](Self::oob_votes) of many code vectors of every pepper
    /// at once: `codes[g]` are pepper `g`'s vectors, the result's `[g][k]`
    /// the out-of-bag votes on `codes[g][k]`. Trees are the outer loop (one
    /// tree's nodes stay in cache while every out-of-bag pepper goes through
    /// it) and a pepper's equal vectors go down each tree once; the counts
    /// are the same as one vector at a time (counting order does not matter).
    pub fn oob_votes_groups(&self, codes: &[Vec<Codes>]) -> Vec<Vec<[u32; 2]>> {
        // Per pepper: its distinct vectors and where each input went.
        let uniq: Vec<(Vec<Codes>, Vec<usize>)> = codes
            .iter()
            .map(|cs| {
                let mut u: Vec<Codes> = Vec::with_capacity(cs.len());
                let at = cs
                    .iter()
                    .map(|c| match u.iter().position(|x| x == c) {
                        Some(i) => i,
                        None => {
                            u.push(*c);
                            u.len() - 1
                        }
                    })
                    .collect();
                (u, at)
            })
            .collect();
        let mut votes: Vec<Vec<[u32; 2]>> =
            uniq.iter().map(|(u, _)| vec![[0; 2]; u.len()]).collect();
        let mut steps = Vec::new();
        for (t, bag) in self.trees.iter().zip(&self.in_bag) {
            let depth = flatten(t, &mut steps);
            for (g, ((u, _), v)) in uniq.iter().zip(votes.iter_mut()).enumerate() {
                if bag[g] == 0 {
                    for (v, c) in v.chunks_mut(LANES).zip(u.chunks(LANES)) {
                        for (v, m) in v.iter_mut().zip(descend(&steps, depth, c)) {
                            v[usize::from(m)] += 1;
                        }
                    }
                }
            }
        }
        uniq.iter()
            .zip(&votes)
            .map(|((_, at), v)| at.iter().map(|&i| v[i]).collect())
            .collect()
    }
    /// Packs the trees into the agent's node table: `(nodes, tree_starts)`.
    pub fn pack(&self) -> Result<(Vec<Node>, Vec<u32>)> {
        let mut nodes = Vec::new();
        let mut starts = Vec::with_capacity(self.trees.len());
        for (ti, tree) in self.trees.iter().enumerate() {
            starts.push(nodes.len() as u32);
            // Split nodes keep their preorder; leaves fold into their parents.
            let mut index = vec![u16::MAX; tree.nodes.len()];
            let mut k = 0usize;
            for (i, n) in tree.nodes.iter().enumerate() {
                if matches!(n, TreeNode::Split { .. }) {
                    if k >= MAX_TREE_NODES {
                        bail!("tree {ti} has more than {MAX_TREE_NODES} splits");
                    }
                    index[i] = k as u16;
                    k += 1;
                }
            }
            let child = |i: u32| -> Child {
                match tree.nodes[i as usize] {
                    TreeNode::Leaf(m) => Child::leaf(m),
                    TreeNode::Split { .. } => {
                        Child::node(index[i as usize]).unwrap_or(Child::leaf(false))
                    }
                }
            };
            if k == 0 {
                // A single-leaf tree: one node with the leaf on both sides.
                let m = matches!(tree.nodes.first(), Some(TreeNode::Leaf(true)));
                nodes.push(Node {
                    feature: 0,
                    threshold: 0,
                    left: Child::leaf(m),
                    right: Child::leaf(m),
                });
            } else {
                for n in &tree.nodes {
                    if let &TreeNode::Split {
                        feature,
                        threshold,
                        left,
                        right,
                    } = n
                    {
                        nodes.push(Node {
                            feature,
                            threshold,
                            left: child(left),
                            right: child(right),
                        });
                    }
                }
            }
        }
        Ok((nodes, starts))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn oob_votes_many_equals_one_at_a_time() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 120;
        let codes: Vec<Codes> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.random_range(-50..50i16)))
            .collect();
        let labels: Vec<bool> = codes.iter().map(|c| c[0] + c[1] > 0).collect();
        let group: Vec<u32> = (0..n as u32).map(|i| i / 4).collect();
        let set = TrainSet {
            codes: &codes,
            labels: &labels,
            group: &group,
            n_groups: n / 4,
        };
        let params = ForestParams {
            n_trees: 40,
            m_try: 2,
            seed: 3,
            immature_weight: 1,
        };
        let forest = train(&set, &params, None).unwrap();
        let probes: Vec<Vec<Codes>> = (0..n / 4)
            .map(|g| (0..9).map(|k| codes[(g * 4 + (k % 6) * 7) % n]).collect())
            .collect();
        let grouped = forest.oob_votes_groups(&probes);
        for g in 0..n / 4 {
            for (k, c) in probes[g].iter().enumerate() {
                assert_eq!(
                    grouped[g][k],
                    forest.oob_votes(g, c),
                    "grouped: group {g} probe {k}"
                );
            }
            let probe: [Codes; 6] = std::array::from_fn(|k| codes[(g * 4 + k * 7) % n]);
            let many = forest.oob_votes_many(g, &probe);
            for (k, c) in probe.iter().enumerate() {
                assert_eq!(many[k], forest.oob_votes(g, c), "group {g} probe {k}");
            }
            assert!(many[0][0] + many[0][1] > 0, "group {g} is out of some bags");
        }
    }

    #[test]
    fn immature_weight_turns_the_leaf_majority() {
        // Every row has the same codes, so every tree is one leaf: the
        // weighted majority of its bootstrap. 30 peppers, half mature.
        let n = 30;
        let codes = vec![[0i16; 5]; n];
        let labels: Vec<bool> = (0..n).map(|i| i % 2 == 0).collect();
        let group: Vec<u32> = (0..n as u32).collect();
        let set = TrainSet {
            codes: &codes,
            labels: &labels,
            group: &group,
            n_groups: n,
        };
        let mature_share = |w: u32| {
            let params = ForestParams {
                n_trees: 400,
                m_try: 1,
                seed: 8,
                immature_weight: w,
            };
            let f = train(&set, &params, None).unwrap();
            assert!(f.trees.iter().all(|t| t.nodes.len() == 1));
            f.trees.iter().filter(|t| t.predict(&codes[0])).count() as f64 / 400.0
        };
        // Unweighted: a tree votes mature when its bootstrap drew more mature
        // than immature peppers (a tie is immature): a bit under one half.
        let even = mature_share(1);
        assert!((0.35..0.5).contains(&even), "{even}");
        // Weight 3: mature needs more than three times as many mature draws,
        // P(Bin(30, 1/2) > 22.5) < 0.01.
        let weighted = mature_share(3);
        assert!(weighted < 0.02, "{weighted}");
    }
}
