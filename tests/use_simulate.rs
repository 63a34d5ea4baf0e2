//! Closed-loop simulation: trajectories, checks, sampling in D, CSV and the command's errors.

mod use_support;

use dosverify::controller::{Controller, Mode};
use dosverify::simulate::*;
use use_support::*;

fn ctrl() -> Controller {
    Controller::from_certificate(&synthetic_certificate(8)).unwrap()
}

#[test]
fn linear_region_converges_and_counts_modes() {
    let c = ctrl();
    let t = simulate_one(&c, &[0.04, 0.02], 200, Policy::Certified, 1e-6);
    assert!(t.ok(), "{t:?}");
    assert_eq!(t.states.len(), 201);
    assert_eq!(t.inputs.len(), 200);
    assert_eq!(t.mode_count(Mode::Linear), 200);
    assert_eq!(t.steps_to_ec1, Some(0));
    // `contracting` is the C1 promise seen in f64 (P = I is no Lyapunov matrix here, so it may
    // fail for the synthetic certificate): compare with an independent evaluation.
    let f = 1.0 - c.kappa;
    let floor = NU_FLOOR * c.c1;
    let want = t
        .states
        .windows(2)
        .all(|w| c.nu(&w[0]) < floor || c.nu(&w[1]) <= f * c.nu(&w[0]) * (1.0 + 1e-9) + 1e-300);
    assert_eq!(t.contracting, want);
    // ν decreases along the linear closed loop near x*.
    let nus: Vec<f64> = t.states.iter().map(|x| c.nu(x)).collect();
    assert!(nus[50] < nus[0] && nus[200] < 1e-12);
}

#[test]
fn annulus_start_uses_the_c2_witness_first() {
    let c = ctrl();
    let t = simulate_one(&c, &[0.15, 0.05], 300, Policy::Certified, 1e-6);
    assert_eq!(t.modes[0], Some(Mode::EllipsoidWitness));
    assert!(t.ok(), "{:?}", t.error);
    assert!(t.steps_to_ec1.unwrap() >= 1);
}

#[test]
fn outside_d_stops_with_a_reason() {
    let c = ctrl();
    let t = simulate_one(&c, &[0.6, 0.5], 10, Policy::Certified, 1e-3);
    assert_eq!(t.inputs.len(), 0);
    assert!(!t.converged);
    assert!(t
        .error
        .as_deref()
        .unwrap()
        .contains("outside the certified set"));
}

#[test]
fn sampling_is_deterministic_and_in_d() {
    let c = ctrl();
    let a = sample_initial_states(&c, 16, 7, 10_000);
    let b = sample_initial_states(&c, 16, 7, 10_000);
    let d = sample_initial_states(&c, 16, 8, 10_000);
    assert_eq!(a.len(), 16);
    assert_eq!(a, b);
    assert_ne!(a, d);
    for x in &a {
        assert!(c.input(x).is_ok());
    }
    // Prefix property: sample i does not depend on how many are drawn.
    assert_eq!(sample_initial_states(&c, 4, 7, 10_000), a[..4].to_vec());
}

/// A sample whose draws from X all miss the certified set goes on in the bounding box of
/// `E_c2` (a D too small to hit from X still gets trajectories): with one draw each, far more
/// samples are found than X's share of D would give, all in D, and the same for a second call.
#[test]
fn sampling_falls_back_to_the_ellipsoid_when_x_misses_d() {
    let c = ctrl();
    // The share of D in X, by a fixed grid of X: well below the share of samples asked for.
    let dom = &c.system.domain;
    let k = 100;
    let mut hits = 0;
    for i in 0..k {
        for j in 0..k {
            let x = [
                dom[0].lo + (i as f64 + 0.5) / k as f64 * (dom[0].hi - dom[0].lo),
                dom[1].lo + (j as f64 + 0.5) / k as f64 * (dom[1].hi - dom[1].lo),
            ];
            hits += c.input(&x).is_ok() as usize;
        }
    }
    let share = hits as f64 / (k * k) as f64;
    assert!(share > 0.0 && share < 0.3, "D is {share} of X");
    let xs = sample_initial_states(&c, 64, 7, 1);
    assert!(
        xs.len() as f64 >= 0.6 * 64.0,
        "{} of 64 samples with one draw each (D is {share} of X)",
        xs.len()
    );
    assert!(xs.iter().all(|x| c.input(x).is_ok()));
    let near = c.nu.bbox(c.c2, 0.0).unwrap();
    let from_near = xs
        .iter()
        .filter(|x| x.iter().zip(&near).all(|(v, b)| b.contains(*v)))
        .count();
    assert!(from_near > 0);
    assert_eq!(xs, sample_initial_states(&c, 64, 7, 1));
}

#[test]
fn csv_has_one_row_per_state() {
    let c = ctrl();
    let trajs = simulate_with(
        &c,
        &[vec![0.05, 0.0], vec![0.1, -0.1]],
        5,
        Policy::Certified,
        1e-3,
    );
    let csv = to_csv(&c, &trajs);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "traj,k,x1,x2,u,mode,nu,omega");
    assert_eq!(lines.len(), 1 + 2 * 6);
    assert!(lines[1].starts_with("0,0,0.05,0,"));
    assert!(lines[1].contains(",linear,"));
    // Last state of a trajectory: no input, no mode.
    let last: Vec<&str> = lines[6].split(',').collect();
    assert_eq!(last.len(), 8);
    assert_eq!((last[4], last[5]), ("", ""));
    let tab = table(&trajs);
    assert_eq!(tab.lines().count(), 3);
    assert!(tab.lines().next().unwrap().contains("ν↓"));
}

#[test]
fn greedy_policy_runs_and_stays_in_u() {
    let c = ctrl();
    let t = simulate_one(&c, &[0.3, -0.2], 100, Policy::Greedy { grid: 21 }, 1e-3);
    assert!(t.inputs_in_u);
    assert!(t.modes.iter().all(|m| m.is_none()));
    assert_eq!(t.inputs.len(), 100);
}

#[test]
fn parse_state_errors() {
    assert_eq!(parse_state("0.1, -0.2", 2).unwrap(), vec![0.1, -0.2]);
    assert!(parse_state("0.1", 2).unwrap_err().contains("2 states"));
    assert!(parse_state("a,b", 2).is_err());
    assert!(parse_state("nan,0", 2).is_err());
}

fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_dosverify"))
}

#[test]
fn command_line_errors_exit_2() {
    let dir = std::env::temp_dir().join(format!("use_sim_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cert = dir.join("cert.json");
    std::fs::write(
        &cert,
        serde_json::to_string(&synthetic_certificate(6)).unwrap(),
    )
    .unwrap();
    let run = |args: &[&str]| {
        let o = bin().arg("simulate").args(args).output().unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
            String::from_utf8_lossy(&o.stdout).to_string(),
        )
    };
    let c = cert.to_str().unwrap();
    let (code, err, _) = run(&[c, "--from", "0.1,0.2,0.3"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--from") && err.contains("2 states"), "{err}");
    let (code, err, _) = run(&[c, "--steps", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--steps"));
    let (code, err, _) = run(&[dir.join("missing.json").to_str().unwrap()]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("missing.json") && err.contains("cannot read"),
        "{err}"
    );
    std::fs::write(dir.join("bad.json"), "{\"format\": 3}").unwrap();
    let (code, err, _) = run(&[dir.join("bad.json").to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    // A good run writes the CSV.
    let csv = dir.join("t.csv");
    let (code, err, out) = run(&[
        c,
        "--from",
        "0.04,0.02",
        "--steps",
        "200",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("1/1 trajectories converged"), "{out}");
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 202);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn report_sampling_prefers_states_beyond_the_ellipsoid() {
    let c = ctrl();
    let beyond = sample_beyond_ellipsoid(&c, 6, 3, 20_000);
    assert_eq!(beyond.len(), 6);
    for x in &beyond {
        assert!(c.nu(x) > c.c2 && c.input(x).is_ok());
    }
    let mixed = sample_for_report(&c, 7, 3, 20_000);
    assert_eq!(mixed.len(), 7);
    assert_eq!(mixed[..3], beyond[..3]);
    assert_eq!(mixed[3..], sample_initial_states(&c, 4, 3, 20_000)[..]);
}

#[test]
fn extension_layers_drop_at_every_step() {
    let cert = synthetic_certificate_c5(8);
    let c = Controller::from_certificate(&cert).unwrap();
    let x0s = sample_extension(&c, 40, 5, 20_000);
    assert_eq!(x0s.len(), 40);
    assert_eq!(x0s, sample_extension(&c, 40, 5, 20_000), "deterministic");
    let trajs = simulate_with(&c, &x0s, 150, Policy::Certified, 1e-3);
    let (mut checked, mut steps, mut from2, mut through1) = (0, 0, 0, 0);
    for t in &trajs {
        let layers = t.layers();
        assert_eq!(layers.len(), t.inputs.len());
        let l0 = layers[0].expect("starts in D⁺ \\ D");
        assert!((1..=2).contains(&l0));
        // The first run of extension steps: strictly decreasing layers, then D.
        let run: Vec<u32> = layers.iter().map_while(|l| *l).collect();
        assert!(run.windows(2).all(|w| w[1] < w[0]), "{run:?}");
        assert!(run.len() as u32 <= l0);
        assert_eq!(t.steps_to_d, Some(run.len()));
        assert!(t.layer_violations.is_empty(), "{:?}", t.layer_violations);
        assert!(t.layers_drop());
        assert_eq!(t.extension_checked, t.mode_counts().c5);
        checked += t.extension_checked;
        steps += t.mode_counts().c5;
        from2 += usize::from(l0 == 2);
        through1 += usize::from(run == [2, 1]);
        let mc = t.mode_counts();
        assert_eq!(mc.linear + mc.c2 + mc.c4 + mc.c5, t.inputs.len());
    }
    // What was checked: every extension step, from both layers, some through layer 1.
    eprintln!(
        "extension: {} trajectories, {checked} extension steps checked, {from2} from layer 2, \
         {through1} through layer 1",
        trajs.len()
    );
    assert_eq!(checked, steps);
    assert!(checked >= 40, "{checked}");
    assert!(from2 >= 5 && through1 >= 1, "{from2} {through1}");
    let tab = table(&trajs);
    assert!(tab.lines().next().unwrap().contains("L↓"));
    assert!(!tab.contains("C5 violation"));
    // CSV names the layer.
    assert!(to_csv(&c, &trajs).contains(",c5_witness_layer_"));
}

#[test]
fn a_witness_that_does_not_drop_the_layer_is_a_violation() {
    let mut cert = synthetic_certificate_c5(8);
    let c = Controller::from_certificate(&cert).unwrap();
    // A reach leaf whose centre is outside D, and an input of U under which the centre's image
    // is neither in D nor in a lower layer.
    let leaves = leaf_boxes(cert.conditions.c5.as_ref().unwrap());
    let mut found = None;
    'search: for (i, (b, l)) in leaves.iter().enumerate() {
        if l.t != dosverify::schema::LeafKind::Reach {
            continue;
        }
        let x: Vec<f64> = b.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
        if !matches!(c.input(&x), Ok((_, Mode::Extension { .. }))) {
            continue;
        }
        let k = l.k.unwrap();
        for j in 0..=20 {
            let u = vec![-0.5 + 0.05 * j as f64];
            let mut y = [0.0; 2];
            c.system.step(&x, &u, &mut y);
            let drops = match c.input(&y) {
                Ok((_, m)) => m.layer().is_none_or(|l| l < k),
                Err(_) => false,
            };
            if !drops {
                found = Some((i, x, u, k));
                break 'search;
            }
        }
    }
    let (i, x, u, k) = found.expect("a tamperable leaf");
    let nodes = &mut cert.conditions.c5.as_mut().unwrap().nodes;
    let mut n = 0;
    for node in nodes.iter_mut() {
        if let dosverify::schema::Node::Leaf(l) = node {
            if n == i {
                std::sync::Arc::make_mut(l).u = Some(u.clone());
            }
            n += 1;
        }
    }
    let c = Controller::from_certificate(&cert).unwrap();
    let t = simulate_one(&c, &x, 50, Policy::Certified, 1e-3);
    assert_eq!(t.modes[0], Some(Mode::Extension { layer: k, hold: 1 }));
    assert_eq!(t.inputs[0], u);
    assert!(t.extension_checked >= 1);
    let v = t.layer_violations[0];
    assert_eq!((v.step, v.from), (0, k));
    assert!(v.to.is_none_or(|l| l >= k), "{v:?}");
    assert!(!t.layers_drop() && !t.ok());
    let tab = table(std::slice::from_ref(&t));
    assert!(tab.contains("C5 violation: step 0: from C5 layer"), "{tab}");
}

#[test]
fn report_sampling_includes_the_extension() {
    let c = Controller::from_certificate(&synthetic_certificate_c5(8)).unwrap();
    let xs = sample_for_report(&c, 8, 3, 20_000);
    assert_eq!(xs.len(), 8);
    let ext = sample_extension(&c, 3, 3, 20_000);
    assert_eq!(xs[..3], ext[..]);
    for x in &xs[..3] {
        assert!(matches!(c.input(x), Ok((_, Mode::Extension { .. }))));
    }
    // Then D \ E_c2 (D's controller), then D⁺.
    for x in &xs[3..5] {
        assert!(c.in_d(x) && c.nu(x) > c.c2);
    }
    assert!(xs.iter().all(|x| c.in_certified_set(x)));
    // Without an extension there is nothing to sample there.
    assert!(sample_extension(&ctrl(), 3, 3, 100).is_empty());
}

#[test]
fn systems_without_inputs_simulate_with_empty_inputs() {
    let c = Controller::from_certificate(&autonomous_certificate_c5(8)).unwrap();
    let xs = sample_for_report(&c, 6, 1, 20_000);
    assert_eq!(xs.len(), 6);
    let trajs = simulate_with(&c, &xs, 200, Policy::Certified, 1e-3);
    for t in &trajs {
        assert!(t.inputs.iter().all(|u| u.is_empty()));
        assert!(t.inputs_in_u);
        assert!(t.layers_drop(), "{:?}", t.layer_violations);
    }
    assert!(trajs.iter().any(|t| t.mode_counts().c5 > 0));
    let csv = to_csv(&c, &trajs);
    assert_eq!(csv.lines().next().unwrap(), "traj,k,x1,x2,mode,nu,omega");
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(row.len(), 7);
}
