//! Reading a certificate's bisection trees (SCHEMA.md "Partitions"): the tool's one compact form
//! of a tree, its reader, validation, the leaves with their boxes, point location and box
//! queries — the one tree walker of the tool (the checker has its own). Guarantees: a
//! `PartitionIndex` is read from a certificate's `{"region", "nodes"}` (schema 2, node by node,
//! each by the checker's strict node reader) or `{"region", "leaves", "tree"}` (schema 3, the
//! checker's tree decoder; both in `dosverify_check::nodes`) into 8 bytes a node plus one row per
//! distinct leaf, never a `Vec<Node>` of the whole tree; it is usable only after
//! `PartitionIndex::new` (or `of`) accepted it: splits strictly inside their boxes, the node list
//! consumed exactly. Leaf boxes are rebuilt by the SCHEMA.md bisection rule, so they tile the
//! region exactly. Clones share the tree (an `Arc`).

use crate::error::InputError;
use crate::interval::Interval;
use crate::schema::{Certificate, Leaf, Node, Partition};
use dosverify_check::nodes::{decode_tree, Token};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use std::collections::HashMap;
use std::fmt;
use std::hash::{Hash, Hasher};
use std::sync::Arc;

/// A certificate as the tool reads it: the partitions in compact form (`PartitionIndex`).
pub type Cert = Certificate<PartitionIndex>;

/// A node's code: a split dimension, or `LEAF | row` (the row in `Tree::leaves`).
const LEAF: u32 = 1 << 31;

/// A node as seen through the index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NodeRef<'a> {
    Split(usize),
    Leaf(&'a Leaf),
}

#[derive(Debug, Default, PartialEq)]
struct Tree {
    /// Per node: the split dimension or `LEAF | row`.
    code: Vec<u32>,
    /// Per node: one past the last node of its subtree (so point location is O(depth)).
    end: Vec<u32>,
    /// The distinct leaves (equal to the bit).
    leaves: Vec<Leaf>,
    /// What was wrong with the tree as read: (field below the partition, message).
    error: Option<(String, String)>,
}

/// A bisection tree (SCHEMA.md "Partitions") with, per node, the end of its subtree.
#[derive(Clone, Debug, PartialEq)]
pub struct PartitionIndex {
    pub region: Vec<[f64; 2]>,
    tree: Arc<Tree>,
}

/// A hash of a leaf's fields, bit for bit (rows are merged only when also equal bit for bit).
fn leaf_hash(l: &Leaf) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (
        l.t,
        l.d,
        l.m.map(|m| m.name()),
        l.k,
        l.s,
        l.w.is_some(),
        &l.why,
        &l.al,
        &l.au,
    )
        .hash(&mut h);
    for v in [&l.u, &l.x] {
        v.as_ref().map(|v| v.len()).hash(&mut h);
        for x in v.iter().flatten() {
            x.to_bits().hash(&mut h);
        }
    }
    h.finish()
}

fn same_leaf(a: &Leaf, b: &Leaf) -> bool {
    let bits = |v: &Option<Vec<f64>>| {
        v.as_ref()
            .map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
    };
    (a.t, a.d, a.m, a.k, a.s, a.w, &a.why, &a.al, &a.au)
        == (b.t, b.d, b.m, b.k, b.s, b.w, &b.why, &b.al, &b.au)
        && bits(&a.u) == bits(&b.u)
        && bits(&a.x) == bits(&b.x)
}

/// Collects nodes into codes and distinct leaves.
struct Builder {
    code: Vec<u32>,
    leaves: Vec<Leaf>,
    /// Leaf hash → its row (on a hash collision between different leaves the second gets a row
    /// of its own: only equal leaves ever share one).
    rows: HashMap<u64, u32>,
    /// The field the nodes were read from (`.nodes`, or `.tree` for schema 3), for messages.
    field: &'static str,
}

impl Default for Builder {
    fn default() -> Builder {
        Builder {
            code: Vec::new(),
            leaves: Vec::new(),
            rows: HashMap::new(),
            field: ".nodes",
        }
    }
}

impl Builder {
    fn push(&mut self, node: Node) -> Result<(), String> {
        let c = match node {
            Node::Split(d) => u32::try_from(d)
                .ok()
                .filter(|d| *d < LEAF)
                .ok_or_else(|| format!("split dimension {d} is too large"))?,
            Node::Leaf(l) => LEAF | self.row(Arc::unwrap_or_clone(l))?,
        };
        self.push_code(c)
    }

    fn push_code(&mut self, c: u32) -> Result<(), String> {
        if self.code.len() >= u32::MAX as usize - 1 {
            return Err(format!("more than {} nodes", u32::MAX - 2));
        }
        self.code.push(c);
        Ok(())
    }

    /// The row of a leaf (a new one unless an equal leaf has one).
    fn row(&mut self, l: Leaf) -> Result<u32, String> {
        let h = leaf_hash(&l);
        Ok(match self.rows.get(&h) {
            Some(&r) if same_leaf(&self.leaves[r as usize], &l) => r,
            other => {
                if self.leaves.len() >= (LEAF - 1) as usize {
                    return Err("too many distinct leaves".into());
                }
                let r = self.leaves.len() as u32;
                self.leaves.push(l);
                if other.is_none() {
                    self.rows.insert(h, r);
                }
                r
            }
        })
    }

    /// A schema-3 partition: its leaf table and tree string (`dosverify_check::nodes`).
    fn from_tree(table: Vec<Leaf>, tree: &str) -> Result<Builder, String> {
        let mut b = Builder {
            field: ".tree",
            ..Builder::default()
        };
        let mut rows = Vec::new();
        for l in table {
            rows.push(b.row(l)?);
        }
        let mut used = vec![false; rows.len()];
        // Sized once, so the code is never held twice while it doubles or shrinks.
        b.code
            .reserve_exact(dosverify_check::nodes::tree_nodes(tree));
        decode_tree(tree, |t| match t {
            Token::Split(d) => b.push_code(d as u32),
            Token::Leaf(i) => {
                let r = rows
                    .get(i)
                    .ok_or_else(|| format!("leaf {i}, but the table has {} leaves", rows.len()))?;
                used[i] = true;
                b.push_code(LEAF | r)
            }
        })
        .map_err(|e| format!("`tree`: {e}"))?;
        if let Some(i) = used.iter().position(|u| !u) {
            return Err(format!("`leaves[{i}]`: not used by `tree`"));
        }
        Ok(b)
    }

    /// The index of the tree over `region`; a malformed tree is recorded, to be reported by
    /// `PartitionIndex::new` with the field's path.
    fn finish(self, region: Vec<[f64; 2]>) -> PartitionIndex {
        let mut leaves = self.leaves;
        leaves.shrink_to_fit();
        let mut code = self.code;
        code.shrink_to_fit();
        let (end, error) = match structure(&region, &code, self.field) {
            Ok(end) => (end, None),
            Err(e) => (Vec::new(), Some(e)),
        };
        PartitionIndex {
            region,
            tree: Arc::new(Tree {
                code,
                end,
                leaves,
                error,
            }),
        }
    }
}

/// Walk the preorder `code` over `region` by the bisection rule: `end` per node, or the first
/// fault (field below the partition, message).
fn structure(region: &[[f64; 2]], code: &[u32], field: &str) -> Result<Vec<u32>, (String, String)> {
    // Node `pos` of the list: `.nodes[pos]`, or `.tree` with the node's number.
    let node = |pos: usize| {
        if field == ".nodes" {
            (format!(".nodes[{pos}]"), String::new())
        } else {
            (field.to_string(), format!("node {pos} "))
        }
    };
    let n = region.len();
    for (i, [lo, hi]) in region.iter().enumerate() {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err((
                format!(".region[{i}]"),
                format!("[{lo}, {hi}] is not a finite interval"),
            ));
        }
    }
    let len = code.len();
    let mut end = vec![0u32; len];
    let mut bx = region.to_vec();
    // (split node, dimension, saved interval, upper half started)
    let mut stack: Vec<(usize, usize, [f64; 2], bool)> = Vec::new();
    let mut pos = 0usize;
    'outer: loop {
        if pos >= len {
            return Err((
                field.to_string(),
                format!("ends after {len} nodes before the tree is complete"),
            ));
        }
        let c = code[pos];
        if c & LEAF == 0 {
            let d = c as usize;
            if d >= n {
                let (at, which) = node(pos);
                return Err((at, format!("{which}splits dimension {d} but there are {n}")));
            }
            let [lo, hi] = bx[d];
            let mid = 0.5 * (lo + hi);
            if !(lo < mid && mid < hi) {
                let (at, which) = node(pos);
                return Err((
                    at,
                    format!("{which}cannot split [{lo}, {hi}] at its midpoint"),
                ));
            }
            stack.push((pos, d, bx[d], false));
            bx[d] = [lo, mid];
            pos += 1;
        } else {
            end[pos] = pos as u32 + 1;
            pos += 1;
            loop {
                match stack.last_mut() {
                    None => break 'outer,
                    Some(top) => {
                        let (idx, d, saved, upper) = *top;
                        if !upper {
                            top.3 = true;
                            bx[d] = [0.5 * (saved[0] + saved[1]), saved[1]];
                            break;
                        }
                        end[idx] = pos as u32;
                        bx[d] = saved;
                        stack.pop();
                    }
                }
            }
        }
    }
    if pos != len {
        return Err((
            field.to_string(),
            format!("the tree ends at node {pos} but there are {len} nodes"),
        ));
    }
    Ok(end)
}

impl<'de> serde::Deserialize<'de> for PartitionIndex {
    /// Reads `{"region": […], "nodes": […]}` (any order, no other key) node by node.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<PartitionIndex, D::Error> {
        d.deserialize_map(PartitionVisitor)
    }
}

struct PartitionVisitor;

impl<'de> Visitor<'de> for PartitionVisitor {
    type Value = PartitionIndex;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a partition {\"region\", \"leaves\", \"tree\"} or {\"region\", \"nodes\"}")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<PartitionIndex, A::Error> {
        const KEYS: &[&str] = &["region", "nodes", "leaves", "tree"];
        let mut region: Option<Vec<[f64; 2]>> = None;
        let mut nodes: Option<Builder> = None;
        let mut leaves: Option<Vec<Leaf>> = None;
        let mut tree: Option<String> = None;
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "region" if region.is_none() => region = Some(map.next_value()?),
                "nodes" if nodes.is_none() => nodes = Some(map.next_value_seed(NodesSeed)?),
                "leaves" if leaves.is_none() => leaves = Some(map.next_value()?),
                "tree" if tree.is_none() => tree = Some(map.next_value()?),
                k if KEYS.contains(&k) => {
                    return Err(de::Error::custom(format!("`{k}` occurs twice")))
                }
                k => return Err(de::Error::unknown_field(k, KEYS)),
            }
        }
        let region = region.ok_or_else(|| de::Error::missing_field("region"))?;
        let b = match (nodes, leaves, tree) {
            (Some(b), None, None) => b,
            (None, Some(l), Some(t)) => Builder::from_tree(l, &t).map_err(de::Error::custom)?,
            (None, Some(_), None) => return Err(de::Error::missing_field("tree")),
            (None, _, _) => return Err(de::Error::missing_field("leaves")),
            _ => {
                return Err(de::Error::custom(
                    "a partition has either `nodes` or `leaves` and `tree`, not both",
                ))
            }
        };
        Ok(b.finish(region))
    }
}

/// The `nodes` array, read one node at a time (never a `Vec<Node>`).
struct NodesSeed;

impl<'de> de::DeserializeSeed<'de> for NodesSeed {
    type Value = Builder;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Builder, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for NodesSeed {
    type Value = Builder;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of nodes")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Builder, A::Error> {
        let mut b = Builder::default();
        while let Some(node) = seq.next_element::<Node>()? {
            b.push(node).map_err(de::Error::custom)?;
        }
        Ok(b)
    }
}

/// A partition the index can be built from: a certificate's own (`PartitionIndex`, validated and
/// shared) or one held as its node list (`Partition`, converted).
pub trait AsIndex {
    fn index(&self, n: usize, file: &str, field: &str) -> Result<PartitionIndex, InputError>;
}

impl AsIndex for PartitionIndex {
    fn index(&self, n: usize, file: &str, field: &str) -> Result<PartitionIndex, InputError> {
        PartitionIndex::new(self, n, file, field)
    }
}

impl AsIndex for Partition {
    fn index(&self, n: usize, file: &str, field: &str) -> Result<PartitionIndex, InputError> {
        PartitionIndex::new(&PartitionIndex::from_partition(self), n, file, field)
    }
}

/// A certificate held with its node lists (as `certify` makes it) in the tool's compact form.
pub fn compact(cert: &Certificate) -> Cert {
    let c = &cert.conditions;
    let f = PartitionIndex::from_partition;
    Cert {
        format: cert.format.clone(),
        schema_version: cert.schema_version,
        tool_version: cert.tool_version.clone(),
        model_sha256: cert.model_sha256.clone(),
        model: cert.model.clone(),
        settings: cert.settings.clone(),
        theorem: cert.theorem.clone(),
        conditions: crate::schema::Conditions {
            c1: crate::schema::C1Proof {
                local_radius: c.c1.local_radius.clone(),
                local_method: c.c1.local_method,
                partition: f(&c.c1.partition),
            },
            c2: f(&c.c2),
            c2_matrix: c.c2_matrix.as_ref().map(|m| crate::schema::C2Matrix {
                level: m.level,
                kappa: m.kappa,
                h: m.h.clone(),
                partition: f(&m.partition),
            }),
            c3: f(&c.c3),
            c4: f(&c.c4),
            c5: c.c5.as_ref().map(f),
        },
        summary: cert.summary.clone(),
        unproved: cert.unproved.clone(),
    }
}

/// Read a certificate file into the tool's compact form (the strict reader of
/// `crate::error::read_json`: duplicate keys, unknown fields and mistyped leaves are named).
pub fn read_cert(path: &std::path::Path) -> Result<Cert, InputError> {
    crate::error::read_json(path)
}

impl PartitionIndex {
    /// The compact form of a node list (not yet validated: see `new`).
    pub fn from_partition(p: &Partition) -> PartitionIndex {
        let mut b = Builder::default();
        let mut fault = None;
        for (i, node) in p.nodes.iter().enumerate() {
            if let Err(e) = b.push(node.clone()) {
                fault = Some((format!(".nodes[{i}]"), e));
                break;
            }
        }
        let mut idx = b.finish(p.region.clone());
        if let Some(e) = fault {
            Arc::get_mut(&mut idx.tree).expect("not shared yet").error = Some(e);
        }
        idx
    }

    /// The validated tree (dimensions, strict splits, exact consumption of `nodes`); errors name
    /// `file` and the field below `field`. Shares `p`'s tree.
    pub fn new(p: &PartitionIndex, n: usize, file: &str, field: &str) -> Result<Self, InputError> {
        p.validated(n)
            .map_err(|(f, msg)| InputError::new(file, format!("{field}{f}"), msg))
    }

    /// As `new`, with the error as text (for trees the tool itself just built).
    pub fn of(p: &Partition) -> Result<Self, String> {
        PartitionIndex::from_partition(p)
            .validated(p.region.len())
            .map_err(|(f, msg)| format!("partition{f}: {msg}"))
    }

    fn validated(&self, n: usize) -> Result<Self, (String, String)> {
        if self.region.len() != n {
            return Err((
                ".region".to_string(),
                format!("has {} entries, expected {n}", self.region.len()),
            ));
        }
        if let Some(e) = &self.tree.error {
            return Err(e.clone());
        }
        Ok(self.clone())
    }

    fn node_at(&self, pos: usize) -> NodeRef<'_> {
        let c = self.tree.code[pos];
        if c & LEAF == 0 {
            NodeRef::Split(c as usize)
        } else {
            NodeRef::Leaf(&self.tree.leaves[(c & !LEAF) as usize])
        }
    }

    /// The node at `pos` (preorder).
    pub fn node(&self, pos: usize) -> NodeRef<'_> {
        self.node_at(pos)
    }

    fn end(&self, pos: usize) -> usize {
        self.tree.end[pos] as usize
    }

    /// The distinct leaves (each node's leaf is one of them).
    pub fn distinct_leaves(&self) -> &[Leaf] {
        &self.tree.leaves
    }

    /// The first leaf (lower halves first) whose closed box contains `x` and satisfies `pred`,
    /// with its node index and box. Both children are visited only when `x` lies on a split.
    pub fn find<F: Fn(&Leaf) -> bool>(
        &self,
        x: &[f64],
        pred: F,
    ) -> Option<(usize, &Leaf, Vec<[f64; 2]>)> {
        if x.len() != self.region.len()
            || !x
                .iter()
                .zip(&self.region)
                .all(|(v, [lo, hi])| *lo <= *v && *v <= *hi)
        {
            return None;
        }
        let mut stack = vec![(0usize, self.region.clone())];
        while let Some((pos, bx)) = stack.pop() {
            match self.node_at(pos) {
                NodeRef::Leaf(l) => {
                    if pred(l) {
                        return Some((pos, l, bx));
                    }
                }
                NodeRef::Split(d) => {
                    let [lo, hi] = bx[d];
                    let mid = 0.5 * (lo + hi);
                    if x[d] >= mid {
                        let mut b = bx.clone();
                        b[d] = [mid, hi];
                        stack.push((self.end(pos + 1), b));
                    }
                    if x[d] <= mid {
                        let mut b = bx;
                        b[d] = [lo, mid];
                        stack.push((pos + 1, b));
                    }
                }
            }
        }
        None
    }

    /// All leaves with their boxes, in preorder (one box per leaf in memory: for small trees;
    /// `for_each_leaf` walks a large one).
    pub fn leaves(&self) -> Vec<(Vec<[f64; 2]>, &Leaf)> {
        self.walk(|_| true)
            .into_iter()
            .map(|(_, l, bx)| (bx, l))
            .collect()
    }

    /// `f(node index, leaf, box)` on every leaf, in preorder, without collecting them.
    pub fn for_each_leaf<'a>(&'a self, mut f: impl FnMut(usize, &'a Leaf, &[[f64; 2]])) {
        self.visit(
            |_| true,
            |pos, l, bx| {
                f(pos, l, &bx);
                true
            },
        );
    }

    /// Every leaf whose closed box meets the closed box `b`, with its node index and box.
    pub fn intersecting(&self, b: &[[f64; 2]]) -> Vec<(usize, &Leaf, Vec<[f64; 2]>)> {
        if b.len() != self.region.len() {
            return Vec::new();
        }
        self.walk(|bx| bx.iter().zip(b).all(|(x, y)| x[0] <= y[1] && y[0] <= x[1]))
    }

    /// Whether some leaf whose closed box meets the closed box `b` satisfies `pred` (the leaves
    /// of `intersecting`, without collecting them: it stops at the first).
    pub fn any_intersecting(&self, b: &[[f64; 2]], pred: impl Fn(&Leaf) -> bool) -> bool {
        if b.len() != self.region.len() {
            return false;
        }
        let mut found = false;
        self.visit(
            |bx| bx.iter().zip(b).all(|(x, y)| x[0] <= y[1] && y[0] <= x[1]),
            |_, l, _| {
                found = pred(l);
                !found
            },
        );
        found
    }

    /// The leaves, in preorder, of the subtrees whose boxes pass `keep` (the root included).
    fn walk(&self, keep: impl Fn(&[[f64; 2]]) -> bool) -> Vec<(usize, &Leaf, Vec<[f64; 2]>)> {
        let mut out = Vec::new();
        self.visit(keep, |pos, l, bx| {
            out.push((pos, l, bx));
            true
        });
        out
    }

    /// `leaf(pos, leaf, box)` on the leaves, in preorder, of the subtrees whose boxes pass `keep`
    /// (the root included), until it returns `false`.
    fn visit<'a>(
        &'a self,
        keep: impl Fn(&[[f64; 2]]) -> bool,
        mut leaf: impl FnMut(usize, &'a Leaf, Vec<[f64; 2]>) -> bool,
    ) {
        if self.tree.code.is_empty() || !keep(&self.region) {
            return;
        }
        let mut stack = vec![(0usize, self.region.clone())];
        while let Some((pos, bx)) = stack.pop() {
            match self.node_at(pos) {
                NodeRef::Leaf(l) => {
                    if !leaf(pos, l, bx) {
                        return;
                    }
                }
                NodeRef::Split(d) => {
                    let [lo, hi] = bx[d];
                    let mid = 0.5 * (lo + hi);
                    let mut up = bx.clone();
                    up[d] = [mid, hi];
                    let mut low = bx;
                    low[d] = [lo, mid];
                    if keep(&up) {
                        stack.push((self.end(pos + 1), up));
                    }
                    if keep(&low) {
                        stack.push((pos + 1, low));
                    }
                }
            }
        }
    }

    /// The children of the split node at `pos` (lower half, upper half), `None` for a leaf.
    pub fn children(&self, pos: usize) -> Option<(usize, usize)> {
        match self.node_at(pos) {
            NodeRef::Split(_) => Some((pos + 1, self.end(pos + 1))),
            NodeRef::Leaf(_) => None,
        }
    }

    pub fn node_count(&self) -> usize {
        self.tree.code.len()
    }
}

/// Visit every leaf of `p` with its box (preorder, lower halves first); errors if the tree is
/// malformed.
pub fn for_each_leaf(
    p: &Partition,
    mut visit: impl FnMut(&[Interval], &Leaf),
) -> Result<(), String> {
    let idx = PartitionIndex::of(p)?;
    idx.for_each_leaf(|_, l, b| {
        let bx: Vec<Interval> = b.iter().map(|[lo, hi]| Interval::new(*lo, *hi)).collect();
        visit(&bx, l);
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::LeafKind;

    fn leaf(t: LeafKind) -> Node {
        Node::leaf(Leaf::bare(t))
    }

    #[test]
    fn queries_find_the_right_leaves() {
        // [0,1]²: split x at 0.5, the upper half split y at 0.5.
        let p = Partition {
            region: vec![[0.0, 1.0], [0.0, 1.0]],
            nodes: vec![
                Node::Split(0),
                leaf(LeafKind::Excluded),
                Node::Split(1),
                leaf(LeafKind::Proved),
                leaf(LeafKind::Local),
            ],
        };
        let idx = PartitionIndex::of(&p).unwrap();
        assert_eq!(idx.leaves().len(), 3);
        let hit = idx.intersecting(&[[0.6, 0.7], [0.4, 0.6]]);
        let kinds: Vec<LeafKind> = hit.iter().map(|(_, l, _)| l.t).collect();
        assert_eq!(kinds, vec![LeafKind::Proved, LeafKind::Local]);
        let (_, l, _) = idx.find(&[0.2, 0.9], |_| true).unwrap();
        assert_eq!(l.t, LeafKind::Excluded);
        assert!(idx.intersecting(&[[2.0, 3.0], [0.0, 1.0]]).is_empty());
        // `any_intersecting` answers what `intersecting` lists, on boxes meeting one, two or
        // three leaves (closed faces count), for every kind.
        let boxes = [
            [[0.6, 0.7], [0.4, 0.6]],
            [[0.1, 0.2], [0.1, 0.2]],
            [[0.5, 0.5], [0.5, 0.5]],
            [[0.9, 1.0], [0.9, 1.0]],
            [[2.0, 3.0], [0.0, 1.0]],
        ];
        let mut compared = 0;
        for b in &boxes {
            for t in [LeafKind::Excluded, LeafKind::Proved, LeafKind::Local] {
                let listed = idx.intersecting(b).iter().any(|(_, l, _)| l.t == t);
                assert_eq!(idx.any_intersecting(b, |l| l.t == t), listed, "{b:?} {t:?}");
                compared += listed as usize;
            }
        }
        assert_eq!(compared, 7);
        let mut count = 0;
        for_each_leaf(&p, |_, _| count += 1).unwrap();
        assert_eq!(count, 3);
        let bad = Partition {
            region: vec![[0.0, 1.0]],
            nodes: vec![Node::Split(0)],
        };
        assert!(PartitionIndex::of(&bad).is_err());
        let extra = Partition {
            region: vec![[0.0, 1.0]],
            nodes: vec![leaf(LeafKind::Excluded), leaf(LeafKind::Excluded)],
        };
        assert!(PartitionIndex::of(&extra).is_err());
    }

    #[test]
    fn the_json_reader_reads_what_the_node_list_holds() {
        // Three leaves, two of them equal: one row for both; the boxes and kinds as written.
        let mut proved = Leaf::bare(LeafKind::Proved);
        proved.u = Some(vec![0.5, -0.0]);
        let p = Partition {
            region: vec![[0.0, 1.0], [-1.0, 1.0]],
            nodes: vec![
                Node::Split(0),
                Node::leaf(proved.clone()),
                Node::Split(1),
                Node::leaf(proved.clone()),
                leaf(LeafKind::Excluded),
            ],
        };
        let text = serde_json::to_string(&p).unwrap();
        let read: PartitionIndex = serde_json::from_str(&text).unwrap();
        let read = PartitionIndex::new(&read, 2, "f", "c4").unwrap();
        let direct = PartitionIndex::of(&p).unwrap();
        assert_eq!(read, direct);
        assert_eq!(read.distinct_leaves().len(), 2);
        assert_eq!(read.node_count(), 5);
        let mut seen = Vec::new();
        read.for_each_leaf(|pos, l, b| seen.push((pos, l.clone(), b.to_vec())));
        let listed: Vec<_> = direct
            .leaves()
            .into_iter()
            .zip([1usize, 3, 4])
            .map(|((b, l), pos)| (pos, l.clone(), b))
            .collect();
        assert_eq!(seen, listed);
        // -0.0 and 0.0 are different witnesses (rows merge bit for bit only).
        let mut other = proved.clone();
        other.u = Some(vec![0.5, 0.0]);
        let q = Partition {
            region: vec![[0.0, 1.0]],
            nodes: vec![Node::Split(0), Node::leaf(proved), Node::leaf(other)],
        };
        let q = PartitionIndex::of(&q).unwrap();
        assert_eq!(q.distinct_leaves().len(), 2);
        // A malformed tree reads, and is refused by `new` with the field's path.
        let bad = r#"{"region": [[0, 1]], "nodes": [0, {"t": "none"}]}"#;
        let idx: PartitionIndex = serde_json::from_str(bad).unwrap();
        let e = PartitionIndex::new(&idx, 1, "f.json", "conditions.c5").unwrap_err();
        assert_eq!(e.field, "conditions.c5.nodes");
        let e = PartitionIndex::new(&idx, 2, "f.json", "conditions.c5").unwrap_err();
        assert_eq!(e.field, "conditions.c5.region");
        // Unknown and missing keys are errors of the reader.
        for text in [
            r#"{"region": [[0, 1]], "nodes": [{"t": "none"}], "x": 1}"#,
            r#"{"nodes": [{"t": "none"}]}"#,
            r#"{"region": [[0, 1]], "nodes": [{"t": "none", "s": -1}]}"#,
        ] {
            assert!(
                serde_json::from_str::<PartitionIndex>(text).is_err(),
                "{text}"
            );
        }
    }
}
