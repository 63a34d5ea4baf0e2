//! MILP counterexamples of C3 (`certify/milp.rs`): a false level is refuted by a re-verified
//! point and the certifier ends below it in fewer passes than without the MILP; at a true level
//! the MILP claims nothing; every re-verified point really has `ν > c2` and `ω` in its bound.

mod use_support;
use dosverify::certify::milp::{verify, C3Milp, MilpLimits, MilpNet};
use dosverify::certify::net::StateNet;
use dosverify::certify::{self, CertifySettings};
use dosverify::interval::Interval;
use dosverify::quadratic::Quadratic;
use dosverify::schema::{Certificate, LeafKind, ModelFile};
use rand::{Rng, SeedableRng};
use std::path::Path;

fn model() -> ModelFile {
    let text = std::fs::read_to_string(Path::new("certs/paper_2d.model.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn golden() -> Certificate {
    let text = std::fs::read_to_string(Path::new("certs/paper_2d.cert.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn false_level_is_refuted_and_costs_fewer_passes() {
    let base = model();
    let cert = golden();
    let c2 = cert.summary.c2;
    let nu = Quadratic::at_point(&cert.theorem.p, &cert.theorem.x_eq);
    let net = StateNet::new(&base.network, 2).unwrap();
    // A dyadic point well outside E_c2 (the bisection's corners hit it, so the dip's floor is
    // provable exactly), dug down to ω = 0.1, below the minimum of ω on the ellipsoid (0.2597).
    let p = [[0.75, -0.75], [-0.75, 0.75], [0.75, 0.75], [-0.75, -0.75]]
        .into_iter()
        .find(|p| nu.eval(p) > 1.5 * c2 && net.eval(p) > 0.15)
        .expect("a dyadic point outside the ellipsoid");
    let m = use_support::with_pyramid(&base, p, 0.1, -(net.eval(&p) - 0.1));
    let (cs, bs) = dosverify::settings::from_model(&m, "paper_2d").unwrap();
    let level = 0.3;
    let run = |milp: bool| {
        let cs = CertifySettings {
            extension: false,
            omega1: Some(level),
            milp,
            ..cs.clone()
        };
        certify::certify(&m, &cs, &bs, true).expect("certify")
    };
    let on = run(true);
    let off = run(false);
    let dip_net = StateNet::new(&m.network, 2).unwrap();
    // The refutation: a listed C3 point, re-checked here in f64 and in intervals.
    let refuted: Vec<_> = on
        .cert
        .unproved
        .iter()
        .filter(|u| u.condition == "C3" && u.kind == LeafKind::Refuted)
        .collect();
    assert_eq!(refuted.len(), 1, "one MILP point refutes ω1 = {level}");
    let x = &refuted[0].lo;
    assert_eq!(&refuted[0].hi, x, "listed as its point");
    let xb: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
    let (w, n) = (dip_net.bounds(&xb), nu.bound(&xb));
    assert!(
        n.lo > c2 && nu.eval(x) > c2,
        "ν(x) = {n:?} must exceed c2 = {c2}"
    );
    assert!(w.hi <= level && dip_net.eval(x) <= level, "ω(x) = {w:?}");
    let omega1 = on.cert.summary.omega1;
    assert!(omega1 < w.lo, "ω1 = {omega1} must end below ω(x) = {w:?}");
    assert_eq!(on.c3_search.refuted.len(), 1);
    assert_eq!(off.c3_search.refuted.len(), 0);
    let (p_on, p_off) = (on.c3_search.passes.len(), off.c3_search.passes.len());
    assert!(
        p_on < p_off,
        "passes with the MILP {p_on}, without {p_off} ({:?} vs {:?})",
        on.c3_search.passes,
        off.c3_search.passes
    );
    assert_eq!(on.c3_search.false_level_leaves(), 0);
    // Without the MILP the first pass ran at the false level.
    assert!(off.c3_search.passes[0].level >= w.hi && !off.c3_search.passes[0].proved);
    // The C3 search with the MILP ends no lower (here a few ulps higher: its bound is at the
    // point, not over a box), and the checker accepts the certificate with the listed point.
    let last = |o: &certify::CertifyOutcome| o.c3_search.passes.last().unwrap().level;
    assert!(last(&on) >= last(&off), "{} < {}", last(&on), last(&off));
    let rep = dosverify_check::verify::check(&on.cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
}

fn search_setup() -> (StateNet, MilpNet, Quadratic, f64, Vec<Interval>) {
    let m = model();
    let cert = golden();
    let net = StateNet::new(&m.network, 2).unwrap();
    let milp = MilpNet::new(&m.network, 2);
    let nu = Quadratic::new(
        &cert.theorem.p,
        cert.theorem
            .centre
            .iter()
            .map(|c| Interval::new(c[0], c[1]))
            .collect(),
    );
    let region = m
        .system
        .domain
        .iter()
        .map(|d| Interval::new(d[0], d[1]))
        .collect();
    (net, milp, nu, cert.summary.c2, region)
}

#[test]
fn true_level_gets_no_claim_and_false_target_is_refuted() {
    let (net, milp, nu, c2, region) = search_setup();
    let cert = golden();
    // ω1 of the golden certificate is proved (the checker accepts it), the sampled target above
    // it is not: C3 fails there.
    let (proved, target) = (
        cert.summary.omega1,
        cert.summary.conditions["c3"].target_level,
    );
    assert!(proved < target);
    let search = C3Milp {
        milp: &milp,
        net: &net,
        nu: &nu,
        c2,
        region: &region,
        limits: MilpLimits::default(),
        deadline: None,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let starts: Vec<Vec<f64>> = (0..4000)
        .map(|_| vec![rng.gen_range(-1.0..=1.0), rng.gen_range(-1.0..=1.0)])
        .filter(|x| nu.eval(x) > c2)
        .collect();
    let mut best: Vec<(f64, usize)> = starts
        .iter()
        .enumerate()
        .map(|(i, x)| (net.eval(x), i))
        .collect();
    best.sort_by(|a, b| a.0.total_cmp(&b.0));
    let starts: Vec<Vec<f64>> = best
        .iter()
        .take(3)
        .map(|&(_, i)| starts[i].clone())
        .collect();
    let mut runs = 0;
    let cx = search
        .search(&starts, &mut Vec::new(), |_| runs += 1)
        .expect("points outside E_c2 exist");
    assert!(runs > 0);
    assert!(
        cx.omega.lo > proved,
        "a point with ω = {:?} would refute the proved level {proved}",
        cx.omega
    );
    assert!(
        cx.omega.hi <= target,
        "the false target {target} is refuted (ω = {:?})",
        cx.omega
    );
}

#[test]
fn every_verified_point_has_nu_above_c2_and_omega_in_its_bound() {
    let (net, milp, nu, c2, region) = search_setup();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut checked = 0;
    let mut check = |x: &[f64]| {
        if let Some(cx) = verify(&net, &nu, c2, x) {
            assert!(nu.eval(x) > c2, "ν({x:?}) = {} ≤ c2", nu.eval(x));
            let w = net.eval(x);
            assert!(
                cx.omega.lo <= w && w <= cx.omega.hi,
                "ω({x:?}) = {w} ∉ {:?}",
                cx.omega
            );
            checked += 1;
        }
    };
    for _ in 0..2000 {
        let x = [rng.gen_range(-1.0..=1.0), rng.gen_range(-1.0..=1.0)];
        check(&x);
    }
    // And the MILP's own points from random starts.
    let search = C3Milp {
        milp: &milp,
        net: &net,
        nu: &nu,
        c2,
        region: &region,
        limits: MilpLimits {
            rounds: 2,
            ..MilpLimits::default()
        },
        deadline: None,
    };
    let starts: Vec<Vec<f64>> = (0..6)
        .map(|_| vec![rng.gen_range(-1.0..=1.0), rng.gen_range(-1.0..=1.0)])
        .collect();
    let mut points = Vec::new();
    search.search(&starts, &mut Vec::new(), |r| {
        if let Some(q) = &r.point {
            points.push(q.x.clone());
        }
    });
    assert!(!points.is_empty(), "the MILP proposed no point");
    for x in &points {
        check(x);
    }
    assert!(checked > 100, "only {checked} points re-verified");
}

#[test]
fn a_bad_milp_setting_names_the_field() {
    let mut m = model();
    let mut checked = 0;
    for bad in [serde_json::json!("yes"), serde_json::json!(1)] {
        m.system.certification = Some(serde_json::json!({ "milp": bad }));
        let e = dosverify::settings::from_model(&m, "sys.json").expect_err("rejected");
        let text = e.to_string();
        assert!(text.contains("milp"), "{text}");
        checked += 1;
    }
    m.system.certification = Some(serde_json::json!({ "milp": false }));
    let (cs, _) = dosverify::settings::from_model(&m, "sys.json").unwrap();
    assert!(!cs.milp);
    assert_eq!(checked, 2);
}
