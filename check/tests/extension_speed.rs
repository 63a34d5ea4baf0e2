//! The C5 tree query at scale: a 2-D extension on a 256×256 grid (65,536 leaves, tens of
//! thousands of `reach` leaves over several layers) is ACCEPTED, and checking its C5 leaves stays
//! well under a second per 10^4 reach leaves (the bound asserted is loose, for loaded machines;
//! the measured figure is printed).

mod common;

use dosverify_check::check;
use dosverify_check::schema::LeafKind;

#[test]
fn large_extension_is_checked_fast() {
    let t0 = std::time::Instant::now();
    let c = common::certs::big_c5_cert(8);
    let built = t0.elapsed().as_secs_f64();
    let leaves = common::walk(c.conditions.c5.as_ref().unwrap());
    let reach = leaves
        .iter()
        .filter(|l| l.leaf.t == LeafKind::Reach)
        .count();
    let none = leaves.iter().filter(|l| l.leaf.t == LeafKind::None).count();
    assert_eq!(leaves.len(), 65536);
    assert!(reach > 30000, "{reach} reach leaves");
    assert!(c.theorem.extension_layers >= 2);
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let rep = check(&c);
        assert!(rep.accepted, "{:?}", rep.failure);
        best = best.min(rep.stats["seconds"]);
    }
    let per = best / (reach as f64 / 1e4);
    println!(
        "C5: {} leaves ({reach} reach in {} layers, {none} none); whole check {best:.3} s = {per:.3} s per 10^4 reach leaves ({} threads); built in {built:.1} s",
        leaves.len(),
        c.theorem.extension_layers,
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    );
    assert!(per < 2.0, "{per:.3} s per 10^4 reach leaves");
}
