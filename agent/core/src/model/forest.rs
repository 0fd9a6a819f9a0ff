//! The forest's node-table layout of model format versions 1 and 2 and the
//! trainer ([`Node`], [`NodeForest`]): the reference the 4-byte layout of
//! [`super::packed`] must vote exactly like, and what a version 1 or 2 file
//! is converted from on load.
//!
//! A tree is a run of [`Node`]s in `nodes[start..next_start]`; its root is the
//! first. A node tests `codes[feature] <= threshold` (left) and each side is a
//! [`Child`]: either a leaf class or the index of a later node of the same tree
//! (index relative to the tree start, strictly greater than the node's own
//! index, so a walk always ends and no links form a cycle). A tree is a tree:
//! every node but the root is linked from exactly one node, so each is
//! reached once from the root (none shared, none left out). A tree whose
//! whole sample is one class is a single node with both children the same
//! leaf.
//!
//! Votes are `[immature, mature]`. The winner is the class with more votes; a
//! tie goes to **immature** (leaving a pepper on the plant for a later pass is
//! the cheaper mistake, paper section 4). The certainty is the winner's share.

use super::N_COMPONENTS;
use serde::{Deserialize, Serialize};

/// Most nodes one tree may have (child indices have 15 bits).
pub const MAX_TREE_NODES: usize = 1 << 15;

/// One side of a split: bit 0 set = leaf with class `bit 1` (1 = mature);
/// bit 0 clear = node index `raw >> 1` within the tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Child(u16);

impl Child {
    /// A leaf voting `mature`.
    pub const fn leaf(mature: bool) -> Self {
        Child(if mature { 3 } else { 1 })
    }
    /// A link to node `index` of the same tree; `None` if `index >= 2^15`.
    pub const fn node(index: u16) -> Option<Self> {
        if (index as usize) < MAX_TREE_NODES {
            Some(Child(index << 1))
        } else {
            None
        }
    }
    /// The packed value.
    pub const fn raw(self) -> u16 {
        self.0
    }
    /// From a packed value, as it was read (see [`Child::is_defined`]).
    pub const fn from_raw(raw: u16) -> Self {
        Child(raw)
    }
    /// Whether the value is one of the defined encodings: a link (bit 0
    /// clear, any index) or a leaf `1` (immature) or `3` (mature). Other odd
    /// values (`5`, `7`, ...) are refused by [`NodeForest::new`].
    pub const fn is_defined(self) -> bool {
        self.0 & 1 == 0 || self.0 == 1 || self.0 == 3
    }
    /// `Some(mature)` for a leaf.
    pub const fn as_leaf(self) -> Option<bool> {
        if self.0 & 1 == 1 {
            Some(self.0 & 2 != 0)
        } else {
            None
        }
    }
    /// `Some(index)` for a link.
    pub const fn as_node(self) -> Option<u16> {
        if self.0 & 1 == 0 {
            Some(self.0 >> 1)
        } else {
            None
        }
    }
}

/// A split node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Node {
    /// PCA component tested, `< 5`.
    pub feature: u8,
    /// `codes[feature] <= threshold` goes left.
    pub threshold: i16,
    /// Where `<=` goes.
    pub left: Child,
    /// Where `>` goes.
    pub right: Child,
}

/// Why a node table is not a forest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ForestError {
    /// No trees.
    #[error("the forest has no trees")]
    NoTrees,
    /// The node bytes are not a whole number of 4-byte nodes.
    #[error("the node table has {0} bytes, not a multiple of 4")]
    NodeBytes(usize),
    /// The tree start bytes are not a whole number of `u32`s.
    #[error("the tree start table has {0} bytes, not a multiple of 4")]
    StartBytes(usize),
    /// A tree start is outside the node table or not after the previous one.
    #[error("tree {tree} starts at node {start}, not in {min}..{len}")]
    BadStart {
        /// Tree index.
        tree: usize,
        /// Its start.
        start: u32,
        /// Smallest allowed start.
        min: u32,
        /// Number of nodes.
        len: usize,
    },
    /// The first tree does not start at node 0.
    #[error("the first tree starts at node {0}, expected 0")]
    FirstStart(u32),
    /// A tree has more nodes than its layout holds ([`MAX_TREE_NODES`],
    /// or [`super::MAX_PACKED_TREE_NODES`] in the 4-byte layout).
    #[error("tree {tree} has {nodes} nodes, the maximum is {max}")]
    TreeTooLarge {
        /// Tree index.
        tree: usize,
        /// Its size.
        nodes: usize,
        /// The layout's maximum.
        max: usize,
    },
    /// A node tests a component that does not exist.
    #[error("tree {tree} node {node} tests feature {feature}, expected < {N_COMPONENTS}")]
    Feature {
        /// Tree index.
        tree: usize,
        /// Node index within the tree.
        node: usize,
        /// The feature found.
        feature: u8,
    },
    /// A node table's child value is neither a link nor a leaf (`1`, `3`).
    #[error(
        "tree {tree} node {node}: {side} child value {value} is not a defined encoding (a leaf is 1 or 3, a link an even number)"
    )]
    ChildValue {
        /// Tree index.
        tree: usize,
        /// Node index within the tree.
        node: usize,
        /// `"left"` or `"right"`.
        side: &'static str,
        /// The value found.
        value: u16,
    },
    /// A node is linked from a second node (node tables).
    #[error(
        "tree {tree} node {node} is linked from node {parent} and from another node: in a tree every node is reached once from the root"
    )]
    Shared {
        /// Tree index.
        tree: usize,
        /// The node linked twice.
        node: usize,
        /// The second node found linking to it.
        parent: usize,
    },
    /// A node that no walk from the root reaches.
    #[error(
        "tree {tree} node {node} is reached from no node: in a tree every node is reached once from the root"
    )]
    Unreachable {
        /// Tree index.
        tree: usize,
        /// The first such node.
        node: usize,
    },
    /// The 4-byte layout's links do not form one tree in pre-order.
    #[error(
        "tree {tree} node {node}: its right child is node {right}, but its left subtree {} node {left_end}: the nodes are not one tree in pre-order (a node shared by two parents, or left out)",
        if *.links { "links to" } else { "ends before" }
    )]
    PreOrder {
        /// Tree index.
        tree: usize,
        /// The node whose sides do not meet.
        node: usize,
        /// Its right child.
        right: u32,
        /// Along the rightmost path of the left subtree (from `node + 1`):
        /// the first node at or past `right` it links to (`links`), or the
        /// node after the node with two leaves where it ends.
        left_end: u32,
        /// Whether the left subtree links to `left_end` (else it ends
        /// before it).
        links: bool,
    },
    /// A child links outside its tree or not forward.
    #[error(
        "tree {tree} node {node} links to node {child} of {size}: must be after {node} and inside the tree"
    )]
    Child {
        /// Tree index.
        tree: usize,
        /// Node index within the tree.
        node: usize,
        /// The linked index.
        child: u32,
        /// Nodes in the tree.
        size: usize,
    },
}

/// Result of a forest vote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Classification {
    /// The winning class (a tie is immature).
    pub mature: bool,
    /// Share of trees voting for the winner, `0.5..=1` (`p_class`).
    pub certainty: f64,
    /// Votes `[immature, mature]`.
    pub votes: [u32; 2],
}

impl Classification {
    /// The winner and its share from votes `[immature, mature]` (tie: immature;
    /// no votes: immature with certainty 0).
    pub fn from_votes(votes: [u32; 2]) -> Self {
        let mature = votes[1] > votes[0];
        let total = u64::from(votes[0]) + u64::from(votes[1]);
        let win = votes[usize::from(mature)];
        let certainty = if total == 0 {
            0.0
        } else {
            win as f64 / total as f64
        };
        Classification {
            mature,
            certainty,
            votes,
        }
    }
}

/// A validated forest over borrowed [`Node`]s and tree starts (the layout
/// of format versions 1 and 2; inference uses [`super::Forest`]).
#[derive(Debug, Clone, Copy)]
pub struct NodeForest<'a> {
    nodes: &'a [Node],
    starts: &'a [u32],
}

impl<'a> NodeForest<'a> {
    /// Validates and wraps a node table: at least one tree, starts `0 <
    /// s_1 < s_2 < ... < nodes.len()`, trees of at most [`MAX_TREE_NODES`]
    /// nodes, features `< 5`, child values defined ([`Child::is_defined`]),
    /// every link forward and inside its tree, and every node but the root
    /// linked from exactly one node (a tree: none shared, none unreachable).
    pub fn new(nodes: &'a [Node], starts: &'a [u32]) -> Result<Self, ForestError> {
        let Some(&first) = starts.first() else {
            return Err(ForestError::NoTrees);
        };
        if first != 0 {
            return Err(ForestError::FirstStart(first));
        }
        for t in 0..starts.len() {
            let start = starts[t];
            let min = if t == 0 {
                0
            } else {
                starts[t - 1].saturating_add(1)
            };
            if start < min || start as usize >= nodes.len() {
                return Err(ForestError::BadStart {
                    tree: t,
                    start,
                    min,
                    len: nodes.len(),
                });
            }
        }
        // Bit k: node k of the current tree is linked from some node.
        let mut linked = [0u64; MAX_TREE_NODES / 64];
        for t in 0..starts.len() {
            let lo = starts[t] as usize;
            let hi = starts.get(t + 1).map_or(nodes.len(), |&s| s as usize);
            let tree = &nodes[lo..hi];
            if tree.len() > MAX_TREE_NODES {
                return Err(ForestError::TreeTooLarge {
                    tree: t,
                    nodes: tree.len(),
                    max: MAX_TREE_NODES,
                });
            }
            for (i, n) in tree.iter().enumerate() {
                if usize::from(n.feature) >= N_COMPONENTS {
                    return Err(ForestError::Feature {
                        tree: t,
                        node: i,
                        feature: n.feature,
                    });
                }
                for (side, c) in [("left", n.left), ("right", n.right)] {
                    if !c.is_defined() {
                        return Err(ForestError::ChildValue {
                            tree: t,
                            node: i,
                            side,
                            value: c.raw(),
                        });
                    }
                    if let Some(k) = c.as_node() {
                        let k_us = usize::from(k);
                        if k_us <= i || k_us >= tree.len() {
                            return Err(ForestError::Child {
                                tree: t,
                                node: i,
                                child: u32::from(k),
                                size: tree.len(),
                            });
                        }
                    }
                }
            }
            // Links only go forward (no cycles); a tree also needs every node
            // but the root linked exactly once.
            linked[..tree.len().div_ceil(64)].fill(0);
            for (i, n) in tree.iter().enumerate() {
                for k in [n.left, n.right].into_iter().filter_map(Child::as_node) {
                    let (w, bit) = (usize::from(k) / 64, 1u64 << (k % 64));
                    if linked[w] & bit != 0 {
                        return Err(ForestError::Shared {
                            tree: t,
                            node: usize::from(k),
                            parent: i,
                        });
                    }
                    linked[w] |= bit;
                }
            }
            if let Some(k) = (1..tree.len()).find(|&k| linked[k / 64] & (1 << (k % 64)) == 0) {
                return Err(ForestError::Unreachable { tree: t, node: k });
            }
        }
        Ok(NodeForest { nodes, starts })
    }
    /// Number of trees.
    pub fn n_trees(&self) -> usize {
        self.starts.len()
    }
    /// All nodes.
    pub fn nodes(&self) -> &'a [Node] {
        self.nodes
    }
    /// Tree starts.
    pub fn starts(&self) -> &'a [u32] {
        self.starts
    }
    /// The nodes of tree `t` (`None` past the last tree).
    pub fn tree(&self, t: usize) -> Option<&'a [Node]> {
        let lo = *self.starts.get(t)? as usize;
        let hi = self
            .starts
            .get(t + 1)
            .map_or(self.nodes.len(), |&s| s as usize);
        self.nodes.get(lo..hi)
    }
    /// The vote of tree `t` (true = mature); `None` past the last tree.
    pub fn tree_vote(&self, t: usize, codes: &[i16; N_COMPONENTS]) -> Option<bool> {
        self.tree(t).map(|tree| walk(tree, codes))
    }
    /// Votes `[immature, mature]` of all trees.
    pub fn votes(&self, codes: &[i16; N_COMPONENTS]) -> [u32; 2] {
        let mut v = [0u32; 2];
        for t in 0..self.n_trees() {
            if let Some(m) = self.tree_vote(t, codes) {
                v[usize::from(m)] += 1;
            }
        }
        v
    }
    /// The forest's classification of one code vector.
    pub fn classify(&self, codes: &[i16; N_COMPONENTS]) -> Classification {
        Classification::from_votes(self.votes(codes))
    }
}

/// Walks a validated tree from its root.
fn walk(tree: &[Node], codes: &[i16; N_COMPONENTS]) -> bool {
    let mut i = 0usize;
    loop {
        // Validated: i < tree.len(), feature < 5, links forward.
        let n = &tree[i];
        let c = if codes[usize::from(n.feature)] <= n.threshold {
            n.left
        } else {
            n.right
        };
        match c.as_node() {
            Some(k) => i = usize::from(k),
            None => return c.0 & 2 != 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;

    fn link(i: u16) -> Child {
        Child::node(i).unwrap()
    }

    /// A 3-node tree: c0 <= 10 ? (c1 <= -5 ? mature : immature)
    ///                         : (c2 <= 0 ? immature : mature)
    fn three_node_tree() -> [Node; 3] {
        [
            Node {
                feature: 0,
                threshold: 10,
                left: link(1),
                right: link(2),
            },
            Node {
                feature: 1,
                threshold: -5,
                left: Child::leaf(true),
                right: Child::leaf(false),
            },
            Node {
                feature: 2,
                threshold: 0,
                left: Child::leaf(false),
                right: Child::leaf(true),
            },
        ]
    }

    #[test]
    fn child_packing() {
        assert_eq!(Child::leaf(false).as_leaf(), Some(false));
        assert_eq!(Child::leaf(true).as_leaf(), Some(true));
        assert_eq!(Child::leaf(true).as_node(), None);
        assert_eq!(link(7).as_node(), Some(7));
        assert_eq!(link(7).raw(), 14);
        assert_eq!(link(0x7FFF).as_node(), Some(0x7FFF));
        assert_eq!(Child::node(0x8000), None);
    }

    #[test]
    fn hand_built_three_node_tree() {
        let nodes = three_node_tree();
        let f = NodeForest::new(&nodes, &[0]).unwrap();
        let v = |c: [i16; 5]| f.tree_vote(0, &c).unwrap();
        assert!(v([10, -5, 0, 0, 0])); // <= on both: left, left
        assert!(!v([10, -4, 0, 0, 0]));
        assert!(!v([11, -5, 0, 0, 0])); // right, c2 = 0 <= 0 left
        assert!(v([11, -5, 1, 0, 0]));
        assert!(v([i16::MIN, i16::MIN, 0, 0, 0]));
        assert!(v([i16::MAX, 0, i16::MAX, 0, 0]));
        assert_eq!(f.tree_vote(1, &[0; 5]), None);
    }

    #[test]
    fn three_tree_vote_and_ties() {
        // Tree 0: the 3-node tree; tree 1: stump c0 <= 0 -> mature;
        // tree 2: constant immature.
        let mut nodes = three_node_tree().to_vec();
        nodes.push(Node {
            feature: 0,
            threshold: 0,
            left: Child::leaf(true),
            right: Child::leaf(false),
        });
        nodes.push(Node {
            feature: 3,
            threshold: 0,
            left: Child::leaf(false),
            right: Child::leaf(false),
        });
        let starts = [0, 3, 4];
        let f = NodeForest::new(&nodes, &starts).unwrap();
        assert_eq!(f.n_trees(), 3);
        // codes (0, -5, ..): tree0 mature, tree1 mature, tree2 immature.
        let c = f.classify(&[0, -5, 0, 0, 0]);
        assert_eq!(c.votes, [1, 2]);
        assert!(c.mature);
        assert!((c.certainty - 2.0 / 3.0).abs() < 1e-12);
        // codes (20, 0, 0): all immature.
        let c = f.classify(&[20, 0, 0, 0, 0]);
        assert_eq!(c.votes, [3, 0]);
        assert!(!c.mature);
        assert_eq!(c.certainty, 1.0);
        // Tie rule.
        let t = Classification::from_votes([500, 500]);
        assert!(!t.mature);
        assert_eq!(t.certainty, 0.5);
        assert_eq!(Classification::from_votes([0, 0]).certainty, 0.0);
    }

    #[test]
    fn validation_names_the_problem() {
        let good = three_node_tree();
        assert_eq!(
            NodeForest::new(&good, &[]).unwrap_err(),
            ForestError::NoTrees
        );
        assert_eq!(
            NodeForest::new(&good, &[1]).unwrap_err(),
            ForestError::FirstStart(1)
        );
        assert!(matches!(
            NodeForest::new(&good, &[0, 3]),
            Err(ForestError::BadStart {
                tree: 1,
                start: 3,
                ..
            })
        ));
        assert!(matches!(
            NodeForest::new(&good, &[0, 2, 2]),
            Err(ForestError::BadStart { tree: 2, .. })
        ));
        let mut bad = good;
        bad[2].feature = 5;
        assert_eq!(
            NodeForest::new(&bad, &[0]).unwrap_err(),
            ForestError::Feature {
                tree: 0,
                node: 2,
                feature: 5
            }
        );
        let mut cyc = good;
        cyc[1].left = link(0); // backwards: a cycle
        assert!(matches!(
            NodeForest::new(&cyc, &[0]),
            Err(ForestError::Child {
                node: 1,
                child: 0,
                ..
            })
        ));
        let mut own = good;
        own[1].left = link(1);
        assert!(NodeForest::new(&own, &[0]).is_err());
        let mut out = good;
        out[0].right = link(3);
        assert!(matches!(
            NodeForest::new(&out, &[0]),
            Err(ForestError::Child {
                child: 3,
                size: 3,
                ..
            })
        ));
        // Child values other than a link, 1 or 3.
        for value in [5u16, 7, 9, 0xffff] {
            let mut odd = good;
            odd[2].right = Child::from_raw(value);
            assert_eq!(
                NodeForest::new(&odd, &[0]).unwrap_err(),
                ForestError::ChildValue {
                    tree: 0,
                    node: 2,
                    side: "right",
                    value
                }
            );
        }
        // Two nodes linking one node; a node linked twice by one node; a
        // node linked from none.
        let mut shared = good;
        shared[1].right = link(2);
        assert_eq!(
            NodeForest::new(&shared, &[0]).unwrap_err(),
            ForestError::Shared {
                tree: 0,
                node: 2,
                parent: 1
            }
        );
        let mut both = good;
        both[0].left = link(2);
        let e = NodeForest::new(&both, &[0]).unwrap_err();
        assert_eq!(
            e,
            ForestError::Shared {
                tree: 0,
                node: 2,
                parent: 0
            }
        );
        assert!(
            e.to_string()
                .contains("tree 0 node 2 is linked from node 0 and from another node"),
            "{e}"
        );
        let mut orphan = good;
        orphan[0].left = Child::leaf(true);
        let e = NodeForest::new(&orphan, &[0]).unwrap_err();
        assert_eq!(e, ForestError::Unreachable { tree: 0, node: 1 });
        assert!(
            e.to_string().contains("node 1 is reached from no node"),
            "{e}"
        );
        // Split into trees [0..2] and [2..3]: node 0 links to 2, outside tree 0.
        assert!(matches!(
            NodeForest::new(&good, &[0, 2]),
            Err(ForestError::Child {
                tree: 0,
                node: 0,
                child: 2,
                size: 2
            })
        ));
    }
}
