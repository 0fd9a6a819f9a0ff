//! The forest owned in the 4-byte node layout (model format version 3, see
//! [`pepper_core::model::packed`]), and its conversion from the node table of
//! the trainer and of format versions 1 and 2 ([`Node`] with [`Child`] links).

use pepper_core::model::packed::{PackedNode, Side, pack_node};
use pepper_core::model::{
    Child, Forest, ForestError, MAX_PACKED_TREE_NODES, N_COMPONENTS, NODE_BYTES, Node, NodeForest,
};

/// An owned, validated forest in the 4-byte layout: node bytes and tree
/// start bytes exactly as a version 3 file holds them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ForestTable {
    nodes: Vec<u8>,
    starts: Vec<u8>,
}

impl ForestTable {
    /// Converts a node table (trees in `nodes[starts[t]..starts[t + 1]]`, root
    /// first, links forward, each node reached once; see [`NodeForest::new`])
    /// into the 4-byte pre-order layout. Each tree is laid out again from its
    /// root, node for node; the votes are the same for every code vector.
    /// Fails on a table [`NodeForest::new`] refuses, or on a tree of more
    /// than [`MAX_PACKED_TREE_NODES`] nodes (the error gives its size).
    pub fn from_nodes(nodes: &[Node], starts: &[u32]) -> Result<Self, ForestError> {
        let reference = NodeForest::new(nodes, starts)?;
        for t in 0..reference.n_trees() {
            let size = reference.tree(t).map_or(0, <[Node]>::len);
            if size > MAX_PACKED_TREE_NODES {
                return Err(ForestError::TreeTooLarge {
                    tree: t,
                    nodes: size,
                    max: MAX_PACKED_TREE_NODES,
                });
            }
        }
        let mut out = Vec::with_capacity(nodes.len() * NODE_BYTES);
        let mut out_starts = Vec::with_capacity(starts.len() * 4);
        // (index in the old tree, output node whose right link points here)
        let mut stack: Vec<(u16, Option<usize>)> = Vec::new();
        for t in 0..reference.n_trees() {
            let tree = reference.tree(t).unwrap_or(&[]);
            let base = out.len() / NODE_BYTES;
            out_starts.extend_from_slice(&(base as u32).to_le_bytes());
            // Output node i's sides, patched when its right child is placed.
            let mut sides: Vec<(Node, Side, Side)> = Vec::new();
            stack.clear();
            stack.push((0, None));
            // Each node is pushed once (a tree): at most its size.
            while let Some((old, parent)) = stack.pop() {
                let i = sides.len() as u32;
                if let Some(p) = parent {
                    sides[p].2 = Side::Node(i);
                }
                let n = tree[usize::from(old)];
                let left = match n.left.as_node() {
                    Some(_) => Side::Node(i + 1),
                    None => Side::Leaf(n.left.as_leaf() == Some(true)),
                };
                let right = match n.right.as_leaf() {
                    Some(m) => Side::Leaf(m),
                    None => Side::Node(u32::MAX), // patched when placed
                };
                sides.push((n, left, right));
                let me = sides.len() - 1;
                if let Some(r) = n.right.as_node() {
                    stack.push((r, Some(me)));
                }
                if let Some(l) = n.left.as_node() {
                    stack.push((l, None));
                }
            }
            for (i, (n, l, r)) in sides.iter().enumerate() {
                let link = PackedNode::link_for(i as u32, *l, *r).ok_or(ForestError::Child {
                    tree: t,
                    node: i,
                    child: match r {
                        Side::Node(k) => *k,
                        Side::Leaf(_) => i as u32 + 1,
                    },
                    size: sides.len(),
                })?;
                out.extend_from_slice(&pack_node(PackedNode {
                    feature: n.feature,
                    threshold: n.threshold,
                    link,
                }));
            }
        }
        Self::from_packed(out, out_starts)
    }

    /// Wraps node and tree start bytes in the 4-byte layout after
    /// [`Forest::new`]'s checks.
    pub fn from_packed(nodes: Vec<u8>, starts: Vec<u8>) -> Result<Self, ForestError> {
        Forest::new(&nodes, &starts)?;
        Ok(ForestTable { nodes, starts })
    }

    /// The borrowed forest for inference.
    pub fn forest(&self) -> Forest<'_> {
        Forest::from_validated(&self.nodes, &self.starts)
    }

    /// Node bytes (4 per node).
    pub fn node_bytes(&self) -> &[u8] {
        &self.nodes
    }

    /// Tree start bytes (a `u32` little endian per tree).
    pub fn start_bytes(&self) -> &[u8] {
        &self.starts
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len() / NODE_BYTES
    }

    /// The same forest as a node table (the layout of format versions 1 and
    /// 2): `(nodes, tree starts)`.
    pub fn to_nodes(&self) -> (Vec<Node>, Vec<u32>) {
        let f = self.forest();
        let mut nodes = Vec::with_capacity(self.n_nodes());
        let mut starts = Vec::with_capacity(f.n_trees());
        for t in 0..f.n_trees() {
            starts.push(nodes.len() as u32);
            for i in 0..f.tree_len(t).unwrap_or(0) {
                let Some(p) = f.node(t, i) else { break };
                let child = |s: Side| match s {
                    Side::Leaf(m) => Child::leaf(m),
                    // A packed tree has at most 8186 nodes: the index fits.
                    Side::Node(k) => Child::node(k as u16).unwrap_or(Child::leaf(false)),
                };
                let (l, r) = p.sides(i as u32);
                nodes.push(Node {
                    feature: p.feature.min(N_COMPONENTS as u8 - 1),
                    threshold: p.threshold,
                    left: child(l),
                    right: child(r),
                });
            }
        }
        (nodes, starts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn link(i: u16) -> Child {
        Child::node(i).unwrap()
    }

    /// A random tree of `splits` split nodes in the given layout: `bfs`
    /// numbers nodes breadth first (children far from their parent),
    /// otherwise in a shuffled but forward order.
    fn random_tree(rng: &mut rand_chacha::ChaCha8Rng, splits: usize, bfs: bool) -> Vec<Node> {
        // Shape: each split gets children; a child is a split while splits
        // remain, chosen at random.
        let mut nodes: Vec<Node> = Vec::with_capacity(splits);
        let mut queue = std::collections::VecDeque::from([0usize]);
        let mut made = 1usize;
        let mut slots: Vec<[Option<usize>; 2]> = vec![[None, None]; splits];
        while let Some(i) = if bfs {
            queue.pop_front()
        } else {
            queue.pop_back()
        } {
            for kid in slots[i].iter_mut() {
                if made < splits && rng.random_bool(0.8) {
                    *kid = Some(made);
                    queue.push_back(made);
                    made += 1;
                }
            }
        }
        for slot in slots.iter().take(made) {
            let side = |c: Option<usize>, rng: &mut rand_chacha::ChaCha8Rng| match c {
                Some(k) => link(k as u16),
                None => Child::leaf(rng.random()),
            };
            nodes.push(Node {
                feature: rng.random_range(0..N_COMPONENTS as u8),
                threshold: rng.random_range(-300..300),
                left: side(slot[0], rng),
                right: side(slot[1], rng),
            });
        }
        nodes
    }

    fn parity(nodes: &[Node], starts: &[u32], rng: &mut rand_chacha::ChaCha8Rng, samples: usize) {
        let reference = NodeForest::new(nodes, starts).unwrap();
        let table = ForestTable::from_nodes(nodes, starts).unwrap();
        let packed = table.forest();
        assert_eq!(packed.n_trees(), reference.n_trees());
        for _ in 0..samples {
            let codes: [i16; N_COMPONENTS] = std::array::from_fn(|_| {
                if rng.random_bool(0.05) {
                    *[i16::MIN, i16::MAX, -300, 300]
                        .get(rng.random_range(0..4))
                        .unwrap()
                } else {
                    rng.random_range(-320..320)
                }
            });
            for t in 0..reference.n_trees() {
                assert_eq!(
                    packed.tree_vote(t, &codes),
                    reference.tree_vote(t, &codes),
                    "tree {t}, codes {codes:?}"
                );
            }
            assert_eq!(packed.votes(&codes), reference.votes(&codes));
        }
        // And back: the node table of the packed forest votes the same.
        let (n2, s2) = table.to_nodes();
        assert_eq!(ForestTable::from_nodes(&n2, &s2).unwrap(), table);
    }

    #[test]
    fn large_random_forests_vote_exactly_as_the_node_table() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for bfs in [false, true] {
            let mut nodes = Vec::new();
            let mut starts = Vec::new();
            for t in 0..300 {
                starts.push(nodes.len() as u32);
                let splits = match t % 10 {
                    0 => 1,
                    1 => 2000,
                    _ => rng.random_range(1..200),
                };
                nodes.extend(random_tree(&mut rng, splits, bfs));
            }
            assert!(nodes.len() > 30_000, "{}", nodes.len());
            parity(&nodes, &starts, &mut rng, 300);
        }
    }

    #[test]
    fn a_deep_chain_and_the_largest_tree_convert() {
        // A chain of right children: pre-order offsets of 1 everywhere.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let n = MAX_PACKED_TREE_NODES;
        let chain: Vec<Node> = (0..n)
            .map(|i| Node {
                feature: (i % 5) as u8,
                threshold: (i as i16 % 100) - 50,
                left: Child::leaf(i % 2 == 0),
                right: if i + 1 < n {
                    link(i as u16 + 1)
                } else {
                    Child::leaf(true)
                },
            })
            .collect();
        parity(&chain, &[0], &mut rng, 50);
        // A left chain whose root's right child is the last node: the
        // largest offset (8185).
        let mut left: Vec<Node> = (0..n)
            .map(|i| Node {
                feature: 0,
                threshold: -(i as i16),
                left: if i + 2 < n {
                    link(i as u16 + 1)
                } else {
                    Child::leaf(false)
                },
                right: Child::leaf(true),
            })
            .collect();
        left[0].right = link(n as u16 - 1);
        left[n - 2].left = Child::leaf(false);
        parity(&left, &[0], &mut rng, 50);
        // One node more does not fit; the error gives the tree's size.
        let mut big = chain.clone();
        big.last_mut().unwrap().right = link(n as u16);
        big.push(chain[0]);
        big.last_mut().unwrap().right = Child::leaf(false);
        assert_eq!(
            ForestTable::from_nodes(&big, &[0]),
            Err(ForestError::TreeTooLarge {
                tree: 0,
                nodes: 8187,
                max: 8186
            })
        );
        // A valid 9000-node tree: its size, not a count where the layout
        // ran out.
        let bfs = random_tree(&mut rng, 9000, true);
        assert_eq!(bfs.len(), 9000);
        assert_eq!(
            ForestTable::from_nodes(&bfs, &[0]),
            Err(ForestError::TreeTooLarge {
                tree: 0,
                nodes: 9000,
                max: 8186
            })
        );
    }

    #[test]
    fn shared_unreachable_and_bad_tables_are_refused() {
        let nodes = [
            Node {
                feature: 1,
                threshold: 5,
                left: link(2),
                right: Child::leaf(true),
            },
            Node {
                feature: 4,
                threshold: 0,
                left: Child::leaf(true),
                right: Child::leaf(true),
            },
            Node {
                feature: 2,
                threshold: -5,
                left: Child::leaf(false),
                right: Child::leaf(true),
            },
        ];
        // Node 1 is reached from no node.
        assert_eq!(
            ForestTable::from_nodes(&nodes, &[0]),
            Err(ForestError::Unreachable { tree: 0, node: 1 })
        );
        // Node 2 reached from node 0 and node 1.
        let mut shared = nodes;
        shared[0].right = link(1);
        shared[1].left = link(2);
        assert_eq!(
            ForestTable::from_nodes(&shared, &[0]),
            Err(ForestError::Shared {
                tree: 0,
                node: 2,
                parent: 1
            })
        );
        let mut tree = nodes;
        tree[0].right = link(1);
        let t = ForestTable::from_nodes(&tree, &[0]).unwrap();
        assert_eq!(t.n_nodes(), 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        parity(&tree, &[0], &mut rng, 200);
        let mut bad = tree;
        bad[2].feature = 7;
        assert!(matches!(
            ForestTable::from_nodes(&bad, &[0]),
            Err(ForestError::Feature { feature: 7, .. })
        ));
        assert!(ForestTable::from_packed(vec![0; 5], 0u32.to_le_bytes().to_vec()).is_err());
    }
}
