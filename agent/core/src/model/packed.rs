//! The forest in its 4-byte node layout (model format version 3), read in
//! place from borrowed bytes: a model in flash (`include_bytes!`) or in a
//! loaded file's buffer is used without copying or allocating.
//!
//! A tree is a run of nodes in **pre-order** (a node, its left subtree, its
//! right subtree); the root is the first. A node is one `u32`, little endian:
//!
//! | bits | content |
//! |---|---|
//! | `0..16` | threshold, `i16` (two's complement): `codes[feature] <= threshold` goes left |
//! | `16..19` | feature, the PCA component tested, `< 5` |
//! | `19..32` | link `L`, 13 bits: where each side goes |
//!
//! | `L` | left | right |
//! |---|---|---|
//! | `0..=3` | leaf, class `L & 1` | leaf, class `(L >> 1) & 1` |
//! | `4`, `5` | leaf, class `L & 1` | the next node (`i + 1`) |
//! | `6`, `7` | the next node (`i + 1`) | leaf, class `L & 1` |
//! | `8..=8191` | the next node (`i + 1`) | node `i + L - 6` |
//!
//! Class 1 is mature. A leaf folds into its parent, so a tree of `k` splits is
//! `k` nodes (`4 k` bytes); a one-class tree is one node with leaves on both
//! sides. Every link points forward inside the tree, so every walk ends (no
//! cycles), and the nodes are one tree in pre-order: a node with two node
//! sides has its right child right after its left subtree, and the root's
//! subtree is the whole run, so every node is reached exactly once (none
//! shared, none left out; [`Forest::new`] checks it in O(nodes) time without
//! memory).
//! A tree holds at most [`MAX_PACKED_TREE_NODES`] nodes (the right link's
//! reach).
//!
//! Tree starts are `u32` little endian, one per tree, in a second byte run.

use super::N_COMPONENTS;
use super::forest::{Classification, ForestError};

/// Bytes per node.
pub const NODE_BYTES: usize = 4;
/// Most nodes one tree may have in the 4-byte layout (a right link reaches
/// `i + 8185`).
pub const MAX_PACKED_TREE_NODES: usize = 8186;
/// Right offset = link - this.
const LINK_BIAS: u32 = 6;

/// One side of a packed node, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// A leaf voting `mature` (true) or immature.
    Leaf(bool),
    /// Node `index` of the same tree (relative to the tree's first node).
    Node(u32),
}

/// A node of the 4-byte layout, decoded ([`pack_node`] / [`unpack_node`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PackedNode {
    /// PCA component tested, `< 5`.
    pub feature: u8,
    /// `codes[feature] <= threshold` goes left.
    pub threshold: i16,
    /// The 13-bit link (see the module docs).
    pub link: u16,
}

impl PackedNode {
    /// Where the sides of node `index` go.
    pub const fn sides(&self, index: u32) -> (Side, Side) {
        let l = self.link as u32;
        match l {
            0..=3 => (Side::Leaf(l & 1 != 0), Side::Leaf(l & 2 != 0)),
            4 | 5 => (Side::Leaf(l & 1 != 0), Side::Node(index + 1)),
            6 | 7 => (Side::Node(index + 1), Side::Leaf(l & 1 != 0)),
            _ => (Side::Node(index + 1), Side::Node(index + l - LINK_BIAS)),
        }
    }
    /// The link for these sides of node `index`: `None` if they cannot be
    /// expressed (a left node that is not `index + 1`, a right node that is
    /// not the next node when the left side is a leaf, or out of reach).
    pub fn link_for(index: u32, left: Side, right: Side) -> Option<u16> {
        let next = index.checked_add(1)?;
        let l = match (left, right) {
            (Side::Leaf(a), Side::Leaf(b)) => u32::from(a) | (u32::from(b) << 1),
            (Side::Leaf(a), Side::Node(r)) if r == next => 4 | u32::from(a),
            (Side::Node(k), Side::Leaf(b)) if k == next => 6 | u32::from(b),
            (Side::Node(k), Side::Node(r)) if k == next && r > next => {
                let l = (r - index).checked_add(LINK_BIAS)?;
                if l >= 1 << 13 {
                    return None;
                }
                l
            }
            _ => return None,
        };
        Some(l as u16)
    }
}

/// The four bytes of a node.
pub const fn pack_node(n: PackedNode) -> [u8; NODE_BYTES] {
    let w = (n.threshold as u16 as u32) | ((n.feature as u32 & 7) << 16) | ((n.link as u32) << 19);
    w.to_le_bytes()
}

/// A node from its four bytes.
pub const fn unpack_node(b: [u8; NODE_BYTES]) -> PackedNode {
    let w = u32::from_le_bytes(b);
    PackedNode {
        threshold: w as u16 as i16,
        feature: ((w >> 16) & 7) as u8,
        link: (w >> 19) as u16,
    }
}

fn word(bytes: &[u8], i: usize) -> Option<u32> {
    let b = bytes.get(i * 4..i * 4 + 4)?;
    Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// Where the rightmost path from node `from` of `tree` ends (each node's
/// right side, or its only node side): `Ok(x + 1)` at a node `x` with two
/// leaves (in a tree in pre-order, the end of `from`'s subtree), or
/// `Err(k)` at the first link to a node `k >= limit`. Links must be inside
/// the tree.
fn rightmost_end(tree: &[u8], from: u32, limit: u32) -> Result<u32, u32> {
    let mut x = from;
    loop {
        let n = unpack_node(word(tree, x as usize).unwrap_or(0).to_le_bytes());
        let next = match n.sides(x) {
            (_, Side::Node(r)) => r,
            (Side::Node(l), Side::Leaf(_)) => l,
            (Side::Leaf(_), Side::Leaf(_)) => return Ok(x + 1),
        };
        if next >= limit {
            return Err(next);
        }
        x = next;
    }
}

/// Checks that tree `t`'s nodes (links inside the tree, checked) are one
/// tree in pre-order: for each node with two node sides, the subtree of its
/// left child (`i + 1`) ends exactly at its right child; and the root's
/// subtree ends at the last node. By induction from the last node, every
/// node's subtree is then the contiguous run of its pre-order, so each node
/// is reached exactly once. Each path checked lies inside the run skipped by
/// the path of the nearest enclosing node already checked, so the paths of
/// the checks that pass are disjoint: O(nodes) steps, no memory.
fn check_pre_order(t: usize, tree: &[u8]) -> Result<(), ForestError> {
    let size = (tree.len() / NODE_BYTES) as u32;
    for i in 0..size {
        let n = unpack_node(word(tree, i as usize).unwrap_or(0).to_le_bytes());
        if let (Side::Node(_), Side::Node(right)) = n.sides(i) {
            let (left_end, links) = match rightmost_end(tree, i + 1, right) {
                Ok(end) if end == right => continue,
                Ok(end) => (end, false),
                Err(k) => (k, true),
            };
            return Err(ForestError::PreOrder {
                tree: t,
                node: i as usize,
                right,
                left_end,
                links,
            });
        }
    }
    // (Links stay inside the tree: the path ends at a node with two leaves.)
    let end = rightmost_end(tree, 0, size).unwrap_or(size);
    if end != size {
        return Err(ForestError::Unreachable {
            tree: t,
            node: end as usize,
        });
    }
    Ok(())
}

/// A validated forest in the 4-byte layout over borrowed bytes.
#[derive(Debug, Clone, Copy)]
pub struct Forest<'a> {
    nodes: &'a [u8],
    starts: &'a [u8],
}

impl<'a> Forest<'a> {
    /// Validates and wraps `nodes` (4 bytes each) and `starts` (a `u32` each,
    /// little endian): at least one tree, starts `0 < s_1 < ... < n_nodes`,
    /// trees of at most [`MAX_PACKED_TREE_NODES`] nodes, features `< 5`,
    /// every node link inside its tree, and each tree's nodes one tree in
    /// pre-order (every node reached exactly once from the root).
    pub fn new(nodes: &'a [u8], starts: &'a [u8]) -> Result<Self, ForestError> {
        if !nodes.len().is_multiple_of(NODE_BYTES) {
            return Err(ForestError::NodeBytes(nodes.len()));
        }
        if !starts.len().is_multiple_of(4) {
            return Err(ForestError::StartBytes(starts.len()));
        }
        let n_nodes = nodes.len() / NODE_BYTES;
        let n_trees = starts.len() / 4;
        let Some(first) = word(starts, 0) else {
            return Err(ForestError::NoTrees);
        };
        if first != 0 {
            return Err(ForestError::FirstStart(first));
        }
        let mut prev = 0u32;
        for t in 0..n_trees {
            let start = word(starts, t).unwrap_or(0);
            let min = if t == 0 { 0 } else { prev.saturating_add(1) };
            if start < min || start as usize >= n_nodes {
                return Err(ForestError::BadStart {
                    tree: t,
                    start,
                    min,
                    len: n_nodes,
                });
            }
            prev = start;
        }
        let f = Forest { nodes, starts };
        for t in 0..n_trees {
            let tree = f.tree_bytes(t).unwrap_or(&[]);
            let size = tree.len() / NODE_BYTES;
            if size > MAX_PACKED_TREE_NODES {
                return Err(ForestError::TreeTooLarge {
                    tree: t,
                    nodes: size,
                    max: MAX_PACKED_TREE_NODES,
                });
            }
            for i in 0..size {
                let n = unpack_node(word(tree, i).unwrap_or(0).to_le_bytes());
                if usize::from(n.feature) >= N_COMPONENTS {
                    return Err(ForestError::Feature {
                        tree: t,
                        node: i,
                        feature: n.feature,
                    });
                }
                let (l, r) = n.sides(i as u32);
                for s in [l, r] {
                    if let Side::Node(k) = s
                        && k as usize >= size
                    {
                        return Err(ForestError::Child {
                            tree: t,
                            node: i,
                            child: k,
                            size,
                        });
                    }
                }
            }
            check_pre_order(t, tree)?;
        }
        Ok(f)
    }

    /// Wraps bytes that [`Forest::new`] accepted before (an owned, checked
    /// table lends its bytes per use). Other bytes cannot make a walk panic
    /// or loop (every step moves forward and a node outside the bytes ends
    /// it), but may vote wrongly.
    pub fn from_validated(nodes: &'a [u8], starts: &'a [u8]) -> Self {
        Forest { nodes, starts }
    }
    /// Number of trees.
    pub fn n_trees(&self) -> usize {
        self.starts.len() / 4
    }
    /// Number of nodes of all trees.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len() / NODE_BYTES
    }
    /// The node bytes (4 per node).
    pub fn node_bytes(&self) -> &'a [u8] {
        self.nodes
    }
    /// The tree start bytes (a `u32` LE per tree).
    pub fn start_bytes(&self) -> &'a [u8] {
        self.starts
    }
    fn tree_bytes(&self, t: usize) -> Option<&'a [u8]> {
        let lo = word(self.starts, t)? as usize;
        let hi = word(self.starts, t + 1).map_or(self.n_nodes(), |s| s as usize);
        self.nodes.get(lo * NODE_BYTES..hi * NODE_BYTES)
    }
    /// Nodes of tree `t` (`None` past the last tree).
    pub fn tree_len(&self, t: usize) -> Option<usize> {
        self.tree_bytes(t).map(|b| b.len() / NODE_BYTES)
    }
    /// Node `i` of tree `t`, decoded.
    pub fn node(&self, t: usize, i: usize) -> Option<PackedNode> {
        word(self.tree_bytes(t)?, i).map(|w| unpack_node(w.to_le_bytes()))
    }
    /// The vote of tree `t` (true = mature); `None` past the last tree.
    pub fn tree_vote(&self, t: usize, codes: &[i16; N_COMPONENTS]) -> Option<bool> {
        self.tree_bytes(t).map(|tree| walk(tree, &pad(codes)))
    }
    /// Votes `[immature, mature]` of all trees.
    ///
    /// [`LANES`] walks run side by side (lane `k` walks trees `k`, `k +
    /// LANES`, ...), each step without a branch on the data, so that the
    /// walks' node loads overlap instead of each waiting on the one before
    /// and on a mispredicted branch. The votes are those of
    /// [`Forest::tree_vote`] for every tree of a validated forest.
    pub fn votes(&self, codes: &[i16; N_COMPONENTS]) -> [u32; 2] {
        let c = pad(codes);
        let (words, _) = self.nodes.as_chunks::<NODE_BYTES>();
        let (starts, _) = self.starts.as_chunks::<4>();
        let n_trees = starts.len();
        // Past the last tree a lane is parked past the nodes, where every
        // step is an immature leaf.
        let start = |t: usize| {
            starts
                .get(t)
                .map_or(usize::MAX, |s| u32::from_le_bytes(*s) as usize)
        };
        touch_lines(self.nodes);
        let mut tree: [usize; LANES] = core::array::from_fn(|k| k);
        let mut pos: [usize; LANES] = core::array::from_fn(start);
        let mut mature = 0u32;
        loop {
            let mut live = false;
            for k in 0..LANES {
                let w = words.get(pos[k]).map_or(0, |b| u32::from_le_bytes(*b));
                let (e, advance) = step(w, &c);
                let leaf = (e & step_bits::LEAF) as usize;
                mature += (e & step_bits::MATURE) >> 1;
                tree[k] += LANES * leaf;
                // pos = leaf ? start of the lane's next tree : pos + advance
                // (a parked lane's sum wraps and is masked off).
                let m = leaf.wrapping_neg();
                pos[k] = (start(tree[k]) & m) | (pos[k].wrapping_add(advance) & !m);
                live |= tree[k] < n_trees;
            }
            if !live {
                break;
            }
        }
        [n_trees as u32 - mature, mature]
    }
    /// The forest's classification of one code vector.
    pub fn classify(&self, codes: &[i16; N_COMPONENTS]) -> Classification {
        Classification::from_votes(self.votes(codes))
    }
}

/// The codes padded to the 3-bit feature field (unused entries never read
/// by a validated forest).
fn pad(codes: &[i16; N_COMPONENTS]) -> [i16; 8] {
    let mut c = [0i16; 8];
    c[..N_COMPONENTS].copy_from_slice(codes);
    c
}

/// Reads one byte of every 64-byte line of `bytes`, in order: on a machine
/// with caches the lines stream in ahead of the walks' scattered loads (the
/// frame's data evicts the forest between classifications: 1000 trees took
/// 0.87 x the time with this pass in `pepper-agent bench`). Bare-metal targets
/// (no cache on a Cortex-M4) skip it.
#[inline]
fn touch_lines(bytes: &[u8]) {
    if cfg!(target_os = "none") {
        return;
    }
    let mut x = 0u8;
    for b in bytes.iter().step_by(64) {
        x ^= *b;
    }
    core::hint::black_box(x);
}

/// Walks [`Forest::votes`] runs side by side.
pub const LANES: usize = 4;

/// The bits of a [`STEP`] entry.
mod step_bits {
    /// The side taken is a leaf.
    pub const LEAF: u32 = 1;
    /// That leaf is mature (set on leaves only).
    pub const MATURE: u32 = 2;
    /// The side taken is node `i + link - LINK_BIAS` (else the next node).
    pub const FAR: u32 = 4;
}

/// [`step_bits`] per `2 min(link, 8) + (side is left)`, from
/// [`PackedNode::sides`] (links from 8 on all read as 8).
const STEP: [u8; 18] = {
    let mut table = [0u8; 18];
    let mut link = 0;
    while link <= 8 {
        let node = PackedNode {
            feature: 0,
            threshold: 0,
            link,
        };
        let (l, r) = node.sides(0);
        let mut side = 0;
        while side < 2 {
            let s = if side == 1 { l } else { r };
            table[2 * link as usize + side] = match s {
                Side::Leaf(true) => (step_bits::LEAF | step_bits::MATURE) as u8,
                Side::Leaf(false) => step_bits::LEAF as u8,
                Side::Node(1) => 0,
                Side::Node(_) => step_bits::FAR as u8,
            };
            side += 1;
        }
        link += 1;
    }
    table
};

/// One step of a walk at node word `w`: the [`STEP`] entry of the side
/// taken, and how far ahead the next node is when it is not a leaf (at
/// least 1, so every walk moves forward). No branch on the data.
#[inline(always)]
fn step(w: u32, codes: &[i16; 8]) -> (u32, usize) {
    let threshold = w as u16 as i16;
    let left = u32::from(codes[((w >> 16) & 7) as usize] <= threshold);
    let link = w >> 19;
    let e = u32::from(STEP[(2 * link.min(8) + left) as usize]);
    let far = (e & step_bits::FAR) >> 2;
    let advance = 1 + (link.wrapping_sub(LINK_BIAS + 1) & far.wrapping_neg());
    (e, advance as usize)
}

/// Walks a validated tree from its root (a node outside the bytes, which
/// validation rules out, ends the walk as immature).
#[inline]
fn walk(tree: &[u8], codes: &[i16; 8]) -> bool {
    let mut i = 0usize;
    loop {
        let Some(w) = word(tree, i) else {
            return false;
        };
        let (e, advance) = step(w, codes);
        if e & step_bits::LEAF != 0 {
            return e & step_bits::MATURE != 0;
        }
        i += advance;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;
    use std::vec;
    use std::vec::Vec;

    fn n(feature: u8, threshold: i16, link: u16) -> [u8; 4] {
        pack_node(PackedNode {
            feature,
            threshold,
            link,
        })
    }

    #[test]
    fn packing_round_trips_every_field() {
        for (feature, threshold, link) in
            [(0, 0, 0), (4, -1, 8191), (3, i16::MIN, 4), (2, i16::MAX, 7)]
        {
            let p = PackedNode {
                feature,
                threshold,
                link,
            };
            assert_eq!(unpack_node(pack_node(p)), p);
        }
        assert_eq!(
            n(1, -2, 9),
            (0xFFFEu32 | (1 << 16) | (9 << 19)).to_le_bytes()
        );
    }

    #[test]
    fn links_encode_and_decode_every_shape() {
        use Side::*;
        for (l, r) in [
            (Leaf(false), Leaf(true)),
            (Leaf(true), Node(6)),
            (Node(6), Leaf(false)),
            (Node(6), Node(7)),
            (Node(6), Node(5 + 8185)),
        ] {
            let link = PackedNode::link_for(5, l, r).unwrap();
            let p = PackedNode {
                feature: 0,
                threshold: 0,
                link,
            };
            assert_eq!(p.sides(5), (l, r));
        }
        assert_eq!(PackedNode::link_for(5, Node(7), Leaf(true)), None);
        assert_eq!(PackedNode::link_for(5, Leaf(true), Node(7)), None);
        assert_eq!(PackedNode::link_for(5, Node(6), Node(5 + 8186)), None);
        assert_eq!(PackedNode::link_for(5, Node(6), Node(6)), None);
    }

    /// c0 <= 10 ? (c1 <= -5 ? mature : immature) : (c2 <= 0 ? immature : mature)
    fn three() -> Vec<u8> {
        let mut b = Vec::new();
        b.extend(n(0, 10, 6 + 2)); // left = 1, right = 2 (offset 2)
        b.extend(n(1, -5, 0b01)); // left mature, right immature
        b.extend(n(2, 0, 0b10)); // left immature, right mature
        b
    }

    #[test]
    fn hand_built_tree_votes() {
        let nodes = three();
        let s0 = 0u32.to_le_bytes();
        let f = Forest::new(&nodes, &s0).unwrap();
        let v = |c: [i16; 5]| f.tree_vote(0, &c).unwrap();
        assert!(v([10, -5, 0, 0, 0]));
        assert!(!v([10, -4, 0, 0, 0]));
        assert!(!v([11, -5, 0, 0, 0]));
        assert!(v([11, -5, 1, 0, 0]));
        assert_eq!(f.votes(&[11, -5, 1, 0, 0]), [0, 1]);
        assert_eq!(f.tree_len(0), Some(3));
        assert_eq!(f.tree_vote(1, &[0; 5]), None);
    }

    #[test]
    fn votes_count_every_tree_for_any_number_of_lanes_used() {
        // Forests of 1..=2 LANES + 1 trees: full and partial lane rounds.
        for n_trees in 1..=2 * LANES + 1 {
            let mut nodes = Vec::new();
            let mut starts = Vec::new();
            for t in 0..n_trees {
                starts.extend((nodes.len() as u32 / 4).to_le_bytes());
                let k = t as i16;
                if t % 3 == 2 {
                    // A one-node tree, leaves on both sides.
                    nodes.extend(n(3, k, 0b10));
                } else {
                    nodes.extend(n(0, 10 - k, 6 + 2));
                    nodes.extend(n(1, -5 + k, 0b01));
                    nodes.extend(n(2, k, 0b10));
                }
            }
            let f = Forest::new(&nodes, &starts).unwrap();
            for c0 in -2..14 {
                for c1 in -7..5 {
                    for c2 in [-1, 0, 3, 9] {
                        let c = [c0, c1, c2, c0 - c1, 0];
                        let mature = (0..n_trees)
                            .filter(|&t| f.tree_vote(t, &c).unwrap())
                            .count() as u32;
                        assert_eq!(f.votes(&c), [n_trees as u32 - mature, mature], "{c:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn validation_names_the_problem() {
        let good = three();
        let s0 = 0u32.to_le_bytes();
        assert_eq!(
            Forest::new(&good[..5], &s0).unwrap_err(),
            ForestError::NodeBytes(5)
        );
        assert_eq!(
            Forest::new(&good, &s0[..3]).unwrap_err(),
            ForestError::StartBytes(3)
        );
        assert_eq!(Forest::new(&good, &[]).unwrap_err(), ForestError::NoTrees);
        assert_eq!(
            Forest::new(&good, &1u32.to_le_bytes()).unwrap_err(),
            ForestError::FirstStart(1)
        );
        let mut st = Vec::new();
        st.extend(0u32.to_le_bytes());
        st.extend(3u32.to_le_bytes());
        assert!(matches!(
            Forest::new(&good, &st),
            Err(ForestError::BadStart { tree: 1, .. })
        ));
        let mut bad = good.clone();
        bad[8..12].copy_from_slice(&n(5, 0, 0));
        assert_eq!(
            Forest::new(&bad, &s0).unwrap_err(),
            ForestError::Feature {
                tree: 0,
                node: 2,
                feature: 5
            }
        );
        let mut out = good.clone();
        out[0..4].copy_from_slice(&n(0, 10, 6 + 3)); // right = 3 of 3
        assert_eq!(
            Forest::new(&out, &s0).unwrap_err(),
            ForestError::Child {
                tree: 0,
                node: 0,
                child: 3,
                size: 3
            }
        );
        let mut last = good.clone();
        last[8..12].copy_from_slice(&n(0, 0, 6)); // left = node 3 of 3
        assert!(matches!(
            Forest::new(&last, &s0),
            Err(ForestError::Child { child: 3, .. })
        ));
    }

    #[test]
    fn shared_left_out_and_out_of_order_nodes_are_refused() {
        let s0 = 0u32.to_le_bytes();
        // Node 2 shared: node 0's right child and node 1's right (next) side.
        let mut shared = three();
        shared[4..8].copy_from_slice(&n(1, -5, 4)); // left immature, right = 2
        let e = Forest::new(&shared, &s0).unwrap_err();
        assert_eq!(
            e,
            ForestError::PreOrder {
                tree: 0,
                node: 0,
                right: 2,
                left_end: 2,
                links: true
            }
        );
        assert!(
            e.to_string().contains(
                "tree 0 node 0: its right child is node 2, but its left subtree links to node 2"
            ),
            "{e}"
        );
        // Node 2 left out: the root's left and right are leaves.
        let mut orphan = three();
        orphan[0..4].copy_from_slice(&n(0, 10, 0b10));
        let e = Forest::new(&orphan, &s0).unwrap_err();
        assert_eq!(e, ForestError::Unreachable { tree: 0, node: 1 });
        assert!(
            e.to_string().contains("node 1 is reached from no node"),
            "{e}"
        );
        // Five nodes, each reached once, but not in pre-order: 0 -> (1, 3),
        // 1 -> (2, 4); pre-order would put node 1's right subtree before 3.
        // And a left subtree that ends before the right child: 0 -> (1, 3),
        // node 1 two leaves, node 2 left out.
        let mut early = Vec::new();
        early.extend(n(0, 0, 6 + 3));
        for _ in 0..3 {
            early.extend(n(2, 0, 0b01));
        }
        let e = Forest::new(&early, &s0).unwrap_err();
        assert!(
            e.to_string()
                .contains("its right child is node 3, but its left subtree ends before node 2"),
            "{e}"
        );
        let mut mixed = Vec::new();
        mixed.extend(n(0, 0, 6 + 3));
        mixed.extend(n(1, 0, 6 + 3));
        for _ in 0..3 {
            mixed.extend(n(2, 0, 0b01));
        }
        assert_eq!(
            Forest::new(&mixed, &s0).unwrap_err(),
            ForestError::PreOrder {
                tree: 0,
                node: 0,
                right: 3,
                left_end: 4,
                links: true
            }
        );
    }

    /// Every link combination of up to 5 nodes (leaf pairs, one next side,
    /// every far link): accepted
    /// exactly when a walk from the root reaches each node once.
    #[test]
    fn accepted_exactly_when_each_node_is_reached_once() {
        // Links that keep the sides inside a tree of `size` nodes: leaf
        // pairs 0..=3, the next node 4..=7 and far links 8.. up to the end.
        for size in 1u32..=5 {
            let choices = |i: u32| -> Vec<u16> {
                let mut c = vec![0, 1, 2, 3];
                if i + 1 < size {
                    c.extend([4, 7]);
                    c.extend((i + 2..size).map(|r| (r - i + LINK_BIAS) as u16));
                }
                c
            };
            let mut links = vec![0u16; size as usize];
            let mut idx = vec![0usize; size as usize];
            'all: loop {
                for i in 0..size {
                    links[i as usize] = choices(i)[idx[i as usize]];
                }
                let bytes: Vec<u8> = links.iter().flat_map(|&l| n(0, 0, l)).collect();
                // Reference: count the walks reaching each node.
                let mut reached = vec![0u32; size as usize];
                let mut stack = vec![0u32];
                while let Some(x) = stack.pop() {
                    reached[x as usize] += 1;
                    let p = unpack_node(bytes[x as usize * 4..][..4].try_into().unwrap());
                    let (l, r) = p.sides(x);
                    for s in [l, r] {
                        if let Side::Node(k) = s {
                            stack.push(k);
                        }
                    }
                }
                let tree = reached.iter().all(|&c| c == 1);
                // In a tree, pre-order is the order of a walk, left first.
                let mut order = Vec::new();
                let mut stack = vec![0u32];
                while let Some(x) = stack.pop() {
                    order.push(x);
                    let p = unpack_node(bytes[x as usize * 4..][..4].try_into().unwrap());
                    let (l, r) = p.sides(x);
                    if let Side::Node(k) = r {
                        stack.push(k);
                    }
                    if let Side::Node(k) = l {
                        stack.push(k);
                    }
                }
                let pre_order = tree && order.iter().copied().eq(0..size);
                let s0 = 0u32.to_le_bytes();
                let got = Forest::new(&bytes, &s0);
                assert_eq!(got.is_ok(), pre_order, "{links:?}: {got:?}");
                // Next combination.
                for (i, d) in idx.iter_mut().enumerate().take(size as usize) {
                    *d += 1;
                    if *d < choices(i as u32).len() {
                        continue 'all;
                    }
                    *d = 0;
                }
                break;
            }
        }
    }
}
