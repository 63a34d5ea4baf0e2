//! The non-formal reference DOS estimate on systems whose DOS is known analytically.

mod use_support;

use dosverify::controller::Controller;
use dosverify::reference::*;
use dosverify::schema::SystemSpec;
use dosverify::system::System;

fn sys(json: &str) -> System {
    let spec: SystemSpec = serde_json::from_str(json).unwrap();
    System::from_spec(spec, "test").unwrap()
}

/// `x+ = 2x + u`, `|u| ≤ 1`, `X = [−2, 2]`: the DOS is `(−1, 1)` (±1 are fixed points).
#[test]
fn scalar_unstable_system_has_half_of_x() {
    let s = sys(
        r#"{"name":"s","states":["x"],"inputs":["u"],"dynamics":["2*x + u"],
        "input_box":[[-1,1]],"domain":[[-2,2]]}"#,
    );
    let e = estimate(&s, |x| x[0].abs() <= 0.01, &ReferenceSettings::default()).unwrap();
    let h = e.width(0);
    assert!(
        (e.volume_fraction - 0.5).abs() <= 2.0 * h / 4.0 + 1e-12,
        "{}",
        e.volume_fraction
    );
    assert!(e.contains(&[0.99 - h]) && e.contains(&[-0.99 + h]));
    assert!(!e.contains(&[1.0 + 2.0 * h]) && !e.contains(&[-1.0 - 2.0 * h]));
    assert!(!e.contains(&[2.5]));
    // Depth grows towards the boundary (escape from near ±1 is slow).
    assert!(e.depth[e.cell_of(&[0.9]).unwrap()] > e.depth[e.cell_of(&[0.3]).unwrap()]);
}

/// Decoupled 2-D: `x1+ = 2x1 + u`, `x2+ = 0.5x2`: the DOS is `(−1, 1) × [−2, 2]`.
#[test]
fn decoupled_planar_system() {
    let s = sys(r#"{"name":"s","states":["x1","x2"],"inputs":["u"],
        "dynamics":["2*x1 + u", "0.5*x2"],"input_box":[[-1,1]],"domain":[[-2,2],[-2,2]]}"#);
    let set = ReferenceSettings {
        cells_per_dim: Some(101),
        ..Default::default()
    };
    let e = estimate(&s, |x| x[0] * x[0] + x[1] * x[1] <= 0.01, &set).unwrap();
    assert_eq!(e.total_cells(), 101 * 101);
    assert!(
        (e.volume_fraction - 0.5).abs() < 0.03,
        "{}",
        e.volume_fraction
    );
    assert!(e.contains(&[0.8, 1.9]) && e.contains(&[-0.8, -1.9]));
    assert!(!e.contains(&[1.2, 0.0]));
    let again = estimate(&s, |x| x[0] * x[0] + x[1] * x[1] <= 0.01, &set).unwrap();
    assert_eq!(e.depth, again.depth, "deterministic");
}

/// With no admissible input the DOS is just the seed: `x+ = 2x` (input without effect).
#[test]
fn no_control_authority_gives_only_the_seed() {
    let s = sys(
        r#"{"name":"s","states":["x"],"inputs":["u"],"dynamics":["2*x + 0*u"],
        "input_box":[[-1,1]],"domain":[[-2,2]]}"#,
    );
    let e = estimate(
        &s,
        |_| false,
        &ReferenceSettings {
            cells_per_dim: Some(101),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(e.seed_cells, 1);
    assert_eq!(e.in_cells, 1);
}

#[test]
fn paper_system_estimate_contains_the_ellipsoid_and_is_fast() {
    let c = Controller::from_certificate(&use_support::synthetic_certificate(6)).unwrap();
    let t = std::time::Instant::now();
    let e = estimate_for_controller(&c, &ReferenceSettings::default()).unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert!(secs < 10.0, "{secs}");
    // The paper's DOS is a band around the stable manifold, far larger than E_c2.
    assert!(
        e.volume_fraction > 0.2 && e.volume_fraction < 0.95,
        "{}",
        e.volume_fraction
    );
    assert!(e.contains(&[0.15, 0.05]));
    let cov = e.covered_fraction(|x| x[0] * x[0] + x[1] * x[1] <= use_support::C2);
    assert!(cov > 0.0 && cov < 0.2, "{cov}");
    eprintln!(
        "paper 2-D reference: fraction {:.4} in {secs:.2}s, depth {}",
        e.volume_fraction, e.max_depth
    );
}

#[test]
fn rejects_n_above_3() {
    let s = sys(r#"{"name":"s","states":["a","b","c","d"],"inputs":["u"],
        "dynamics":["a","b","c","d+u"],"input_box":[[-1,1]],"domain":[[-1,1],[-1,1],[-1,1],[-1,1]]}"#);
    assert!(estimate(&s, |_| true, &ReferenceSettings::default())
        .unwrap_err()
        .contains("n ≤ 3"));
}
