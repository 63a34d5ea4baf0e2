//! Certifier end to end on the bundled 2-D model: the certificate is byte-identical on 1 and 2
//! threads and is ACCEPTED by the independent checker; a network with a planted bump (a local
//! maximum of ω in the band, where no input can decrease ω) makes the certifier shrink ω2 below
//! the bump instead of claiming it; bad settings are named.

mod use_support;
use dosverify::baseline::BaselineSettings;
use dosverify::certify::{self, CertifySettings};
use dosverify::schema::ModelFile;
use dosverify::settings::ExtensionWindow;
use std::path::Path;

fn model() -> ModelFile {
    let text =
        std::fs::read_to_string(Path::new("certs/paper_2d.model.json")).expect("bundled model");
    serde_json::from_str(&text).expect("model parses")
}

fn settings() -> (CertifySettings, BaselineSettings) {
    let m = model();
    dosverify::settings::from_model(&m, "certs/paper_2d.model.json").expect("settings")
}

/// The bundled settings with the extension C5 off (tests of C1–C4 alone).
fn settings_without_extension() -> (CertifySettings, BaselineSettings) {
    let (cs, bs) = settings();
    (
        CertifySettings {
            extension: false,
            ..cs
        },
        bs,
    )
}

fn run_with_threads(m: &ModelFile, threads: usize) -> Vec<u8> {
    let (cs, bs) = settings();
    run_settings_with_threads(m, &cs, &bs, threads)
}

/// The certificate's bytes for these settings on a pool of `threads` threads.
fn run_settings_with_threads(
    m: &ModelFile,
    cs: &CertifySettings,
    bs: &BaselineSettings,
    threads: usize,
) -> Vec<u8> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let out = pool
        .install(|| certify::certify(m, cs, bs, true))
        .expect("certify");
    serde_json::to_vec(&out.cert).unwrap()
}

#[test]
fn certificate_is_thread_independent_and_accepted() {
    let m = model();
    let one = run_with_threads(&m, 1);
    let two = run_with_threads(&m, 2);
    assert!(one == two, "certificates differ between 1 and 2 threads");
    let cert: dosverify::schema::Certificate = serde_json::from_slice(&one).unwrap();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let s = &cert.summary;
    assert!(
        s.omega1 < s.omega2,
        "band is empty: ω1 = {}, ω2 = {}",
        s.omega1,
        s.omega2
    );
    assert!(
        s.certified_volume_fraction > s.ellipsoid_volume_fraction,
        "D not larger than E_c2"
    );
    assert!(s.certified_volume_fraction <= s.estimated_volume_fraction + 0.02);
    assert!(
        s.certified_volume_fraction > s.omega_volume_fraction,
        "C5 added nothing"
    );
    reach_leaves_hold_at_sampled_points(&cert);
}

/// Every `reach` leaf of C5, sampled: its witness, held for the leaf's `s` steps, keeps each
/// point in `X` and maps it into `D` or a leaf of a strictly lower layer, evaluated in plain f64 with a margin on the strict side (a
/// point is only counted as landing in `D` when `ν ≤ c2·(1 − 1e-9)` or `ω ≤ ω2 − 1e-9`, and
/// only as landing in a layer when a leaf of lower layer contains it with room to spare).
fn reach_leaves_hold_at_sampled_points(cert: &dosverify::schema::Certificate) {
    use dosverify::partition::PartitionIndex;
    use dosverify::schema::LeafKind;
    use rand::{Rng, SeedableRng};
    let sys = dosverify::system::System::from_spec(cert.model.system.clone(), "c").unwrap();
    let th = &cert.theorem;
    let nu = dosverify::quadratic::Quadratic::at_point(&th.p, &th.x_eq);
    let net = dosverify::nn::Mlp::from_spec(&cert.model.network).unwrap();
    let c5 = cert.conditions.c5.as_ref().expect("a C5 partition");
    let idx = PartitionIndex::of(c5).unwrap();
    let in_d = |y: &[f64]| nu.eval(y) <= th.c2 * (1.0 - 1e-9) || net.omega(y) <= th.omega2 - 1e-9;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut points, mut reach) = (0usize, 0usize);
    let mut y = vec![0.0; sys.n];
    for (b, l) in idx.leaves() {
        if l.t != LeafKind::Reach {
            continue;
        }
        reach += 1;
        let k = l.k.expect("a layer");
        let u = l.u.clone().unwrap_or_default();
        for _ in 0..8 {
            let x: Vec<f64> = b.iter().map(|[lo, hi]| rng.gen_range(*lo..=*hi)).collect();
            y.copy_from_slice(&x);
            for step in 1..=l.s.unwrap_or(1) {
                let z = y.clone();
                sys.step(&z, &u, &mut y);
                assert!(
                    sys.in_domain(&y),
                    "step {step} of the hold leaves X from {x:?}"
                );
            }
            let lower = idx
                .find(&y, |m| match m.t {
                    LeafKind::InD => true,
                    LeafKind::Reach => m.k.is_some_and(|j| j < k),
                    _ => false,
                })
                .is_some();
            assert!(
                in_d(&y) || lower,
                "the reach leaf {b:?} (layer {k}) maps {x:?} to {y:?}, outside D and lower layers"
            );
            points += 1;
        }
    }
    assert!(
        reach > 100 && points == 8 * reach,
        "{reach} reach leaves, {points} points"
    );
}

#[test]
fn planted_bump_shrinks_omega2() {
    let m = model();
    let (cs, bs) = settings_without_extension();
    let honest = certify::certify(&m, &cs, &bs, true).expect("certify").cert;
    // A point in the middle of the certified band, outside the ellipsoid.
    let net = dosverify::certify::net::StateNet::new(&m.network, 2).unwrap();
    let p = &honest.theorem.p;
    let (w1, w2) = (honest.summary.omega1, honest.summary.omega2);
    let mut pick = None;
    'outer: for i in 0..200 {
        for j in 0..200 {
            let x = [-1.0 + 2.0 * i as f64 / 199.0, -1.0 + 2.0 * j as f64 / 199.0];
            let nu = dosverify::quadratic::Quadratic::at_point(p, &[0.0, 0.0]).eval(&x);
            let w = net.eval(&x);
            let interior = x[0].abs() < 0.6 && x[1].abs() < 0.6;
            if interior
                && nu > 1.5 * honest.summary.c2
                && w > w1 + 0.4 * (w2 - w1)
                && w < w2 - 0.3 * (w2 - w1)
            {
                pick = Some(x);
                break 'outer;
            }
        }
    }
    let x0 = pick.expect("a band point outside the ellipsoid");
    let bumped = use_support::with_pyramid(&m, x0, 0.08, 0.3);
    let bnet = dosverify::certify::net::StateNet::new(&bumped.network, 2).unwrap();
    let peak = bnet.eval(&x0);
    assert!(peak > net.eval(&x0) + 0.2, "the bump is in place");
    let out = certify::certify(&bumped, &cs, &bs, true).expect("certify bumped");
    let cert = out.cert;
    let rep = dosverify_check::verify::check(&cert);
    assert!(
        rep.accepted,
        "checker rejected the bumped certificate: {:?}",
        rep.failure
    );
    // Near the top of a bump ω cannot decrease: the certified band must end below the peak, and
    // the certifier must say where it failed.
    assert!(
        cert.summary.omega2 < peak,
        "ω2 = {} is not below the bump's peak {peak}",
        cert.summary.omega2
    );
    assert!(
        cert.summary.omega2 < honest.summary.omega2,
        "ω2 did not shrink: {} vs {} (peak {peak} at {x0:?}, unproved {:?})",
        cert.summary.omega2,
        honest.summary.omega2,
        cert.unproved.iter().take(3).collect::<Vec<_>>()
    );
    assert!(
        cert.unproved.iter().any(|u| u.condition == "C4"),
        "no unproved C4 region reported"
    );
}

#[test]
fn bad_settings_are_named() {
    let cs = CertifySettings {
        delta_omega: -1.0,
        ..CertifySettings::default()
    };
    let e = cs.validate("m.json").unwrap_err();
    assert!(e.to_string().contains("certification.delta_omega"), "{e}");
    for (cs, field) in [
        (
            CertifySettings {
                max_depth_c4: 0,
                ..CertifySettings::default()
            },
            "certification.max_depth_c4",
        ),
        (
            CertifySettings {
                volume_depth: Some(40),
                ..CertifySettings::default()
            },
            "certification.volume_depth",
        ),
        (
            CertifySettings {
                memory_budget_mb: Some(1),
                ..CertifySettings::default()
            },
            "certification.memory_budget_mb",
        ),
        (
            CertifySettings {
                extension_refine: Some(40),
                ..CertifySettings::default()
            },
            "certification.extension_refine",
        ),
        (
            CertifySettings {
                extension_hold: Some(0),
                ..CertifySettings::default()
            },
            "certification.extension_hold",
        ),
        (
            CertifySettings {
                extension_hold: Some(65),
                ..CertifySettings::default()
            },
            "certification.extension_hold",
        ),
        (
            CertifySettings {
                extension_refine: Some(4),
                extension_stages: vec![2, 4],
                ..CertifySettings::default()
            },
            "certification.extension_stages",
        ),
        (
            CertifySettings {
                extension_stages: vec![3, 2],
                ..CertifySettings::default()
            },
            "certification.extension_stages",
        ),
        (
            CertifySettings {
                extension_window: Some(ExtensionWindow::Factor(0.5)),
                ..CertifySettings::default()
            },
            "certification.extension_window",
        ),
        (
            CertifySettings {
                extension_window: Some(ExtensionWindow::Box(vec![[0.5, 0.1]])),
                ..CertifySettings::default()
            },
            "certification.extension_window",
        ),
    ] {
        let e = cs.validate("m.json").unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    // A window box must have one interval per state, inside X (checked against the system).
    let mut m = model();
    for w in [
        serde_json::json!([[-0.5, 0.5]]),
        serde_json::json!([[-0.5, 0.5], [-0.5, 9.0]]),
        serde_json::json!("wide"),
    ] {
        m.system.certification = Some(serde_json::json!({ "extension_window": w }));
        let e = dosverify::settings::from_model(&m, "m.json").unwrap_err();
        assert!(e.to_string().contains("extension_window"), "{e}");
    }
    m.system.certification = Some(serde_json::json!({"extension_window": 3}));
    let (cs, _) = dosverify::settings::from_model(&m, "m.json").unwrap();
    assert_eq!(cs.extension_window, Some(ExtensionWindow::Factor(3.0)));
    m.system.certification = Some(serde_json::json!({"delta_omegaa": 1e-4}));
    let e = dosverify::settings::from_model(&m, "m.json").unwrap_err();
    assert!(e.to_string().contains("delta_omegaa"), "{e}");
    let bs = BaselineSettings {
        memory_budget_mb: Some(2),
        ..BaselineSettings::default()
    };
    let e = bs.validate("s.json").unwrap_err().to_string();
    assert!(e.contains("baseline.memory_budget_mb"), "{e}");
}

#[test]
fn ellipsoid_volume_bound_is_a_tight_lower_bound() {
    use std::f64::consts::PI;
    let vol = |p: &[Vec<f64>], c: f64| {
        dosverify::quadratic::Quadratic::at_point(p, &vec![0.0; p.len()]).volume_lower(c)
    };
    // {eᵀPe ≤ c} with P = diag(4, 1), c = 2: semi-axes sqrt(2)/2 and sqrt(2): area π.
    let v = vol(&[vec![4.0, 0.0], vec![0.0, 1.0]], 2.0);
    assert!(v <= PI && v > PI * (1.0 - 1e-12), "{v}");
    // Unit ball in 3-D scaled: P = I/4 (radius 2 at c = 1): 4/3 π 8.
    let q = vec![
        vec![0.25, 0.0, 0.0],
        vec![0.0, 0.25, 0.0],
        vec![0.0, 0.0, 0.25],
    ];
    let v = vol(&q, 1.0);
    let exact = 4.0 / 3.0 * PI * 8.0;
    assert!(v <= exact && v > exact * (1.0 - 1e-12), "{v} vs {exact}");
    // Not positive definite: no claim.
    assert_eq!(vol(&[vec![1.0, 2.0], vec![2.0, 1.0]], 1.0), 0.0);
}

#[test]
fn volume_refinement_tightens_the_certified_volume() {
    // Bisecting the boxes that straddle ω2 is not needed for the proof, only for the volume
    // bound: without it the certified fraction must be lower, and both certificates must check.
    let m = model();
    // D alone (the extension is another test's business).
    let (cs, bs) = settings_without_extension();
    let coarse = CertifySettings {
        volume_depth: Some(0),
        ..cs.clone()
    };
    let fine = certify::certify(&m, &cs, &bs, true).expect("certify").cert;
    let rough = certify::certify(&m, &coarse, &bs, true)
        .expect("certify")
        .cert;
    for c in [&fine, &rough] {
        let rep = dosverify_check::verify::check(c);
        assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    }
    let (f, r) = (
        fine.summary.omega_volume_fraction,
        rough.summary.omega_volume_fraction,
    );
    assert_eq!(f, fine.summary.certified_volume_fraction, "no extension");
    assert_ne!(cs.volume_depth, Some(0));
    assert!(f > r + 0.005, "refined {f} vs coarse {r}");
    // The refined bound approaches the Monte Carlo estimate of the same set.
    assert!(f > fine.summary.estimated_volume_fraction - 0.02);
}

#[test]
fn a_model_without_any_provable_band_falls_back_to_the_ellipsoid() {
    // A fixed 2-D model (tests/data, trained with `alpha_peak` ≈ 1). Since C4 exempts E_c2 it
    // has a provable band at the default settings ([0.057, 0.192]). With δω = 0.5 (more than ω
    // drops in one step anywhere) no box outside E_c2 can be proved, and with C4's depth limited
    // to 4 the failing boxes straddle E_c2's boundary and reach below ω1, so the failures keep
    // pushing ω2 below ω1. The certificate must still be written and checkable, claim nothing
    // beyond E_c2, and list the failures.
    let text = std::fs::read_to_string(Path::new("tests/data/collapse_2d.model.json")).unwrap();
    let m: ModelFile = serde_json::from_str(&text).unwrap();
    let (mut cs, bs) = dosverify::settings::from_model(&m, "collapse_2d.model.json").unwrap();
    let band = certify::certify(&m, &cs, &bs, true).expect("certify");
    assert!(band.cert.summary.omega2 > band.cert.summary.omega1);
    cs.delta_omega = 0.5;
    cs.max_depth_c4 = 4;
    let out = certify::certify(&m, &cs, &bs, true).expect("a certificate, not an error");
    let cert = out.cert;
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let s = &cert.summary;
    assert_eq!(s.omega1, s.omega2, "the band is empty");
    let net = dosverify::certify::net::StateNet::new(&cert.model.network, 2).unwrap();
    for i in 0..50 {
        for j in 0..50 {
            let x = [-1.0 + 2.0 * i as f64 / 49.0, -1.0 + 2.0 * j as f64 / 49.0];
            assert!(net.eval(&x) > s.omega2, "ω2 is below ω everywhere on X");
        }
    }
    // D claims nothing beyond E_c2; the extension then starts from E_c2 alone.
    assert!(s.omega_volume_fraction <= s.ellipsoid_volume_fraction);
    assert!(s.omega_volume_fraction > 0.99 * s.ellipsoid_volume_fraction);
    assert!(s.certified_volume_fraction >= s.omega_volume_fraction);
    assert!(cert.unproved.iter().any(|u| u.condition == "C4"));
}

/// A tiny memory budget cuts the extension short: the certificate is partial (fewer layers, less
/// volume), says why it stopped, and is still ACCEPTED.
#[test]
fn memory_budget_gives_a_partial_accepted_certificate() {
    let m = model();
    let (mut cs, bs) = settings();
    let full = certify::certify(&m, &cs, &bs, true).expect("certify");
    cs.memory_budget_mb = Some(16);
    // 16 MiB hold fewer extension nodes than the full run needs (checked, so the cut is real).
    let cap = dosverify::settings::leaf_budget(Some(16), 2);
    let c5 = full.cert.conditions.c5.as_ref().expect("C5 ran");
    let full_nodes = c5.nodes.len() as u64;
    assert!(
        full_nodes > cap,
        "the budget ({cap}) does not cut ({full_nodes} nodes)"
    );
    let cut = certify::certify(&m, &cs, &bs, true).expect("certify within the budget");
    let rep = dosverify_check::verify::check(&cut.cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let (fs, cs_) = (&full.cert.summary, &cut.cert.summary);
    let ext = cs_.extension.as_ref().expect("extension summary");
    assert_eq!(ext.stop, "memory budget");
    assert!(ext.layers < fs.extension.as_ref().unwrap().layers);
    assert!(cs_.certified_volume_fraction < fs.certified_volume_fraction);
    assert!(cs_.certified_volume_fraction >= cs_.omega_volume_fraction);
}

/// A budget that holds the extension's grid but not its layer 0 (a fine base, deep refinement):
/// layer 0 is cut between chunks of cells, the cells past the cut claim nothing, no layer is
/// searched, and the certificate says so, is the same for 1 and 2 threads, and is ACCEPTED.
#[test]
fn memory_budget_cuts_the_extension_in_layer_0() {
    let m = model();
    let (mut cs, bs) = settings();
    cs.memory_budget_mb = Some(16);
    cs.extension_base = Some(7);
    cs.extension_refine = Some(6);
    let cap = dosverify::settings::leaf_budget(Some(16), 2);
    assert!(1 << 14 < cap, "the grid itself must fit ({cap} nodes)");
    let one = run_settings_with_threads(&m, &cs, &bs, 1);
    assert!(
        one == run_settings_with_threads(&m, &cs, &bs, 2),
        "cut certificates differ between 1 and 2 threads"
    );
    let cert: dosverify::schema::Certificate = serde_json::from_slice(&one).unwrap();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let ext = cert.summary.extension.as_ref().expect("extension summary");
    assert_eq!(ext.stop, "memory budget (layer 0)");
    assert_eq!(ext.layers, 0);
    // Layer 0 got as far as the budget: some in_d leaves, and fewer nodes than a full layer 0.
    let c5 = cert.conditions.c5.as_ref().expect("C5 tree");
    let in_d = c5
        .nodes
        .iter()
        .filter(|n| matches!(n, dosverify::schema::Node::Leaf(l) if l.t == dosverify::schema::LeafKind::InD))
        .count();
    assert!(in_d > 0, "no in_d leaf before the cut");
    assert!(
        (c5.nodes.len() as u64) < 4 * cap,
        "{} nodes against a budget of {cap}",
        c5.nodes.len()
    );
}

/// A grid with more cells than the budget has tree nodes is not started: the certificate has no
/// extension (D⁺ = D) and is ACCEPTED.
#[test]
fn memory_budget_smaller_than_the_extension_grid_skips_it() {
    let m = model();
    let (mut cs, bs) = settings();
    cs.memory_budget_mb = Some(16);
    cs.extension_base = Some(8);
    let cap = dosverify::settings::leaf_budget(Some(16), 2);
    assert!(1 << 16 > cap, "the grid must not fit ({cap} nodes)");
    let out = certify::certify(&m, &cs, &bs, true).expect("certify");
    let rep = dosverify_check::verify::check(&out.cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    assert!(out.cert.conditions.c5.is_none());
    assert!(out.cert.summary.extension.is_none());
    assert_eq!(
        out.cert.summary.certified_volume_fraction,
        out.cert.summary.omega_volume_fraction
    );
}

/// Witnesses held for up to 3 steps (`extension_hold`): the certificate is the same for 1 and
/// 2 threads, ACCEPTED, has held leaves, its reach leaves hold at sampled points (each step of a
/// hold in X), and its extension covers more than the one-step extension.
#[test]
fn held_witnesses_are_thread_independent_accepted_and_reach_further() {
    let m = model();
    let (mut cs, bs) = settings();
    cs.extension_hold = Some(3);
    let run = |threads: usize| run_settings_with_threads(&m, &cs, &bs, threads);
    let one = run(1);
    assert!(
        one == run(2),
        "held certificates differ between 1 and 2 threads"
    );
    let cert: dosverify::schema::Certificate = serde_json::from_slice(&one).unwrap();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let held = cert
        .conditions
        .c5
        .as_ref()
        .expect("a C5 partition")
        .nodes
        .iter()
        .filter(|nd| matches!(nd, dosverify::schema::Node::Leaf(l) if l.s.is_some()))
        .count();
    assert!(held > 10, "{held} held leaves");
    // One-step witnesses (the default up to 3 states is a hold of 8).
    let one_step = CertifySettings {
        extension_hold: Some(1),
        ..cs.clone()
    };
    let plain: dosverify::schema::Certificate =
        serde_json::from_slice(&run_settings_with_threads(&m, &one_step, &bs, 2)).unwrap();
    let (r, r_plain) = (
        cert.summary
            .extension
            .as_ref()
            .unwrap()
            .reach_volume_fraction,
        plain
            .summary
            .extension
            .as_ref()
            .unwrap()
            .reach_volume_fraction,
    );
    assert!(r > r_plain, "held reach {r} ≤ one-step reach {r_plain}");
    reach_leaves_hold_at_sampled_points(&cert);
    // The certified controller holds the input: from the centre of held leaves the simulation
    // repeats the witness for the hold, the layer drops after it, and the state converges.
    use dosverify::controller::{Controller, Mode};
    use dosverify::simulate::{simulate_one, Policy};
    let ctrl = Controller::from_certificate(&cert).unwrap();
    let idx =
        dosverify::partition::PartitionIndex::of(cert.conditions.c5.as_ref().unwrap()).unwrap();
    let mut simulated = 0;
    for (b, l) in idx.leaves() {
        let Some(s) = l.s else { continue };
        let x: Vec<f64> = b.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
        // Only where this leaf is the lowest-layer one containing x (shared faces aside).
        let Ok((_, Mode::Extension { hold, .. })) = ctrl.input(&x) else {
            continue;
        };
        if hold != s {
            continue;
        }
        let t = simulate_one(&ctrl, &x, 400, Policy::Certified, 1e-3);
        assert!(t.ok(), "from {x:?}: {:?} {:?}", t.error, t.layer_violations);
        assert!(t.inputs[..s as usize].windows(2).all(|w| w[0] == w[1]));
        assert!(t.extension_checked >= 1);
        simulated += 1;
        if simulated == 20 {
            break;
        }
    }
    assert_eq!(simulated, 20, "held leaves simulated");
}

/// Refinement in stages (coarse first, then the undecided boxes deeper): the certificate is the
/// same for 1 and 2 threads, ACCEPTED, its reach leaves hold at sampled points, it has layers
/// from both stages, and it covers about what the final refinement alone covers on 2-D (within
/// 0.2 % of X: the stages reach the same frontier by another path).
#[test]
fn staged_extension_is_thread_independent_and_accepted() {
    let m = model();
    let (mut cs, bs) = settings();
    cs.extension_refine = Some(4);
    cs.extension_stages = vec![3];
    let run = |threads: usize| run_settings_with_threads(&m, &cs, &bs, threads);
    let one = run(1);
    assert!(
        one == run(2),
        "staged certificates differ between 1 and 2 threads"
    );
    let cert: dosverify::schema::Certificate = serde_json::from_slice(&one).unwrap();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let plain: dosverify::schema::Certificate =
        serde_json::from_slice(&run_with_threads(&m, 2)).unwrap();
    let ext = cert.summary.extension.as_ref().expect("an extension ran");
    let ext_plain = plain.summary.extension.as_ref().expect("an extension ran");
    // The coarse stage alone converges in fewer layers than the whole staged run has.
    assert!(
        ext.layers > ext_plain.layers,
        "staged run has {} layers, plain {}",
        ext.layers,
        ext_plain.layers
    );
    assert!(
        cert.summary.certified_volume_fraction >= plain.summary.certified_volume_fraction - 2e-3,
        "staged {} < plain {}",
        cert.summary.certified_volume_fraction,
        plain.summary.certified_volume_fraction
    );
    reach_leaves_hold_at_sampled_points(&cert);
}

/// The C5 window (`extension_window` as a box, the middle of X around `x*`, at a deeper base):
/// the certificate is the same for 1 and 2 threads, ACCEPTED, its reach leaves hold at sampled
/// points, no certified C5 leaf lies outside the window, and the parts of X outside it are a few
/// `none` leaves.
#[test]
fn windowed_extension_is_thread_independent_and_accepted() {
    use dosverify::schema::LeafKind;
    let m = model();
    let (mut cs, bs) = settings();
    let window = vec![[-0.75, 0.75], [-0.75, 0.75]];
    cs.extension_window = Some(ExtensionWindow::Box(window.clone()));
    cs.extension_base = Some(7);
    cs.extension_refine = Some(3);
    let run = |threads: usize| run_settings_with_threads(&m, &cs, &bs, threads);
    let one = run(1);
    assert!(
        one == run(2),
        "windowed certificates differ between 1 and 2 threads"
    );
    let cert: dosverify::schema::Certificate = serde_json::from_slice(&one).unwrap();
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let s = &cert.summary;
    assert!(s.certified_volume_fraction > s.ellipsoid_volume_fraction);
    let c5 = cert.conditions.c5.as_ref().expect("a C5 partition");
    let idx = dosverify::partition::PartitionIndex::of(c5).unwrap();
    let mut outside = 0;
    for (b, l) in idx.leaves() {
        let within = b
            .iter()
            .zip(&window)
            .all(|(v, w)| w[0] <= v[0] && v[1] <= w[1]);
        if !within {
            assert_eq!(
                l.t,
                LeafKind::None,
                "certified leaf {b:?} outside the window"
            );
            outside += 1;
        }
    }
    assert!(
        (1..=4 * 7).contains(&outside),
        "{outside} leaves outside the window"
    );
    reach_leaves_hold_at_sampled_points(&cert);
}

/// A refuted box of a C4 pass that is not the last forces the level only below `ω` at its
/// refuted point: it is listed as the point `[x, x]`, lies above the final `ω2`, and the
/// certificate is accepted. Counts the points it checked (the 2-D model has some).
#[test]
fn refuted_boxes_of_early_passes_are_listed_at_their_points() {
    let m = model();
    let (cs, bs) = settings_without_extension();
    let cert = certify::certify(&m, &cs, &bs, true).expect("certify").cert;
    let rep = dosverify_check::verify::check(&cert);
    assert!(rep.accepted, "checker rejected: {:?}", rep.failure);
    let net = dosverify::certify::net::StateNet::new(&m.network, 2).unwrap();
    let mut points = 0;
    for u in cert.unproved.iter().filter(|u| u.lo == u.hi) {
        assert_eq!(u.kind, dosverify::schema::LeafKind::Refuted, "{u:?}");
        if u.condition == "C3" {
            // C3's MILP counterexamples (tests/milp.rs): listed at their points, above ω1.
            assert!(
                u.forced_level > cert.summary.omega1,
                "{u:?} is not above ω1"
            );
            continue;
        }
        assert_eq!(u.condition, "C4", "only C3 and C4 list points: {u:?}");
        let x: Vec<_> =
            u.lo.iter()
                .map(|&v| dosverify::interval::Interval::point(v))
                .collect();
        let lo = net.bounds(&x).lo;
        assert_eq!(
            lo, u.forced_level,
            "the forced level is ω's bound at the point"
        );
        assert!(lo > cert.summary.omega2, "{u:?} is not above ω2");
        points += 1;
    }
    assert!(
        points > 0,
        "no refuted point listed: the path was not exercised"
    );
}

/// C4 passes cut by the clock (a per-search limit of milliseconds): a pass that is not the last
/// tries a quarter of the band next instead of collapsing, and every certificate, whichever pass
/// the clock cut and whatever band it ended on, is ACCEPTED by the independent checker (the boxes
/// the clock cut off must not be listed as unproved above the final level). Counts the cut passes
/// so that the test cannot pass without any.
#[test]
fn c4_passes_cut_by_the_clock_end_on_an_accepted_certificate() {
    let dir = std::env::temp_dir().join(format!("c4_cut_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string("certs/paper_2d.model.json").unwrap();
    let (mut cut, mut runs) = (0, 0);
    for limit in [0.005, 0.02, 0.05, 0.1, 0.3] {
        let mut m: serde_json::Value = serde_json::from_str(&text).unwrap();
        let mut c = m["system"]["certification"].take();
        if !c.is_object() {
            c = serde_json::json!({});
        }
        c["time_limit_s"] = serde_json::json!(limit);
        m["system"]["certification"] = c;
        let model = dir.join(format!("model_{limit}.json"));
        let cert = dir.join(format!("cert_{limit}.json"));
        std::fs::write(&model, serde_json::to_string(&m).unwrap()).unwrap();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_dosverify"))
            .args(["certify", "--no-extension"])
            .arg(&model)
            .arg("-o")
            .arg(&cert)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "limit {limit}: {err}");
        cut += err.matches("cut by its time limit").count();
        let rep = dosverify_check::check_file(&cert).expect("readable");
        assert!(rep.accepted, "limit {limit}: {:?}", rep.failure);
        runs += 1;
    }
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(runs, 5);
    assert!(cut >= 1, "no C4 pass was cut by the clock in {runs} runs");
    eprintln!("{runs} certificates ACCEPTED; {cut} C4 passes cut by the clock");
}
