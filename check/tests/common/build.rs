//! A test-side tree builder with the checker as its oracle: a partition grows from one leaf;
//! whenever the checker's first failure is a leaf of that partition, the leaf gets its next
//! candidate kind/witness, and when none is left it is bisected along its widest side. C5 is
//! built on a uniform grid, `in_d` first, then layer by layer. The builder proves nothing by
//! itself: the certificates it makes are what the tests then check, tamper with and sample.

use super::{failing_leaf, fill_summary, leaf, volume_bounds, walk};
use dosverify_check::check;
use dosverify_check::schema::*;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Part {
    C1,
    C2,
    C3,
    C4,
    C5,
}

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::C1 => "C1",
            Part::C2 => "C2",
            Part::C3 => "C3",
            Part::C4 => "C4",
            Part::C5 => "C5",
        }
    }
}

pub fn part(c: &Certificate, p: Part) -> &Partition {
    match p {
        Part::C1 => &c.conditions.c1.partition,
        Part::C2 => &c.conditions.c2,
        Part::C3 => &c.conditions.c3,
        Part::C4 => &c.conditions.c4,
        Part::C5 => c.conditions.c5.as_ref().expect("no C5"),
    }
}

pub fn part_mut(c: &mut Certificate, p: Part) -> &mut Partition {
    match p {
        Part::C1 => &mut c.conditions.c1.partition,
        Part::C2 => &mut c.conditions.c2,
        Part::C3 => &mut c.conditions.c3,
        Part::C4 => &mut c.conditions.c4,
        Part::C5 => c.conditions.c5.as_mut().expect("no C5"),
    }
}

/// Candidate leaves for a box, in the order they are tried.
pub type Cands<'a> = &'a dyn Fn(&[[f64; 2]]) -> Vec<Leaf>;
/// Candidate witnesses for a box (`None`: no witness, for systems without inputs).
pub type Witnesses<'a> = &'a dyn Fn(&[[f64; 2]]) -> Vec<Option<Vec<f64>>>;

/// The first failure names a leaf of `p`: its index.
fn fail_in(c: &Certificate, p: Part) -> Option<usize> {
    let rep = check(c);
    rep.failure
        .as_deref()
        .and_then(|f| failing_leaf(f, p.name()))
}

/// Grow partition `p` (its region as given) until no leaf of it fails.
pub fn grow(c: &mut Certificate, p: Part, cands: Cands, max_leaves: usize) {
    let region = part(c, p).region.clone();
    part_mut(c, p).nodes = vec![Node::leaf(cands(&region).remove(0))];
    let mut tried = vec![0usize];
    while let Some(li) = fail_in(c, p) {
        let (ni, bx) = {
            let w = walk(part(c, p));
            (w[li].node, w[li].bx.clone())
        };
        let cs = cands(&bx);
        if tried[ni] + 1 < cs.len() {
            tried[ni] += 1;
            part_mut(c, p).nodes[ni] = Node::leaf(cs[tried[ni]].clone());
            continue;
        }
        let d = (0..bx.len())
            .max_by(|&a, &b| {
                (bx[a][1] - bx[a][0])
                    .partial_cmp(&(bx[b][1] - bx[b][0]))
                    .unwrap()
                    .then(b.cmp(&a))
            })
            .unwrap();
        let mid = 0.5 * (bx[d][0] + bx[d][1]);
        let (mut lo, mut hi) = (bx.clone(), bx.clone());
        lo[d][1] = mid;
        hi[d][0] = mid;
        let new = [
            Node::Split(d),
            Node::leaf(cands(&lo).remove(0)),
            Node::leaf(cands(&hi).remove(0)),
        ];
        part_mut(c, p).nodes.splice(ni..ni + 1, new);
        tried.splice(ni..ni + 1, [0, 0, 0]);
        let nl = walk(part(c, p)).len();
        assert!(
            nl <= max_leaves,
            "{}: more than {max_leaves} leaves; last failure: {:?}",
            p.name(),
            check(c).failure
        );
    }
}

/// A full bisection tree of depth `depth` per dimension (a uniform grid), every leaf `t`.
pub fn grid(n: usize, depth: usize, t: LeafKind) -> Vec<Node> {
    fn rec(level: usize, total: usize, n: usize, t: LeafKind, out: &mut Vec<Node>) {
        if level == total {
            out.push(Node::leaf(leaf(t)));
            return;
        }
        out.push(Node::Split(level % n));
        rec(level + 1, total, n, t, out);
        rec(level + 1, total, n, t, out);
    }
    let mut out = Vec::new();
    rec(0, depth * n, n, t, &mut out);
    out
}

fn set_layers(c: &mut Certificate) {
    let k = walk(part(c, Part::C5))
        .iter()
        .filter(|l| l.leaf.t == LeafKind::Reach)
        .map(|l| l.leaf.k.unwrap_or(0))
        .max()
        .unwrap_or(0);
    c.theorem.extension_layers = k;
    if let Some(e) = &mut c.summary.extension {
        e.layers = k;
    }
}

fn leaf_at(c: &mut Certificate, node: usize) -> &mut Leaf {
    match &mut part_mut(c, Part::C5).nodes[node] {
        Node::Leaf(l) => std::sync::Arc::make_mut(l),
        _ => unreachable!(),
    }
}

/// C5 on a uniform grid of `X` (depth per dimension): `in_d` where the checker accepts it, then
/// layer after layer (witness candidates from `witnesses`), the rest `none`.
pub fn grid_c5(c: &mut Certificate, depth: usize, witnesses: Witnesses, max_layers: u32) {
    let n = c.model.system.states.len();
    c.conditions.c5 = Some(Partition {
        region: c.model.system.domain.clone(),
        nodes: grid(n, depth, LeafKind::InD),
    });
    set_layers(c);
    while let Some(li) = fail_in(c, Part::C5) {
        let ni = walk(part(c, Part::C5))[li].node;
        let t = leaf_at(c, ni).t;
        assert_eq!(t, LeafKind::InD, "{:?}", check(c).failure);
        leaf_at(c, ni).t = LeafKind::None;
    }
    for k in 1..=max_layers {
        let open: Vec<(usize, Vec<[f64; 2]>)> = walk(part(c, Part::C5))
            .iter()
            .filter(|l| l.leaf.t == LeafKind::None)
            .map(|l| (l.node, l.bx.clone()))
            .collect();
        if open.is_empty() {
            break;
        }
        let mut tried = std::collections::BTreeMap::new();
        for (ni, bx) in &open {
            let l = leaf_at(c, *ni);
            l.t = LeafKind::Reach;
            l.k = Some(k);
            l.u = witnesses(bx)[0].clone();
            tried.insert(*ni, 0usize);
        }
        set_layers(c);
        while let Some(li) = fail_in(c, Part::C5) {
            let (ni, bx) = {
                let w = walk(part(c, Part::C5));
                (w[li].node, w[li].bx.clone())
            };
            let ws = witnesses(&bx);
            let tr = tried.get_mut(&ni).expect("a leaf of this layer fails");
            *tr += 1;
            let l = leaf_at(c, ni);
            if *tr < ws.len() {
                l.u = ws[*tr].clone();
            } else {
                l.t = LeafKind::None;
                l.k = None;
                l.u = None;
            }
            set_layers(c);
        }
        if c.theorem.extension_layers < k {
            break;
        }
    }
}

/// Fill in the summary and claim exactly the volume bounds the checker verifies.
pub fn finish(c: &mut Certificate) {
    fill_summary(c);
    c.summary.omega_volume_fraction = 0.0;
    c.summary.certified_volume_fraction = 0.0;
    let rep = check(c);
    assert!(
        rep.accepted,
        "built certificate rejected: {:?}",
        rep.failure
    );
    let (d, dp) = volume_bounds(&rep.facts).expect("volume bounds in the facts");
    c.summary.omega_volume_fraction = d;
    c.summary.certified_volume_fraction = dp;
    c.summary.estimated_volume_fraction = dp;
    let rep = check(c);
    assert!(rep.accepted, "{:?}", rep.failure);
}
