//! `dosverify export-controller`: the exported C99 and no_std Rust controllers are compiled
//! (`cc -std=c99 -O2 -ffp-contract=off -fno-fast-math`, `rustc -O`) and run on seeded sampled
//! states — uniform in a box 10 % wider than X, states with a coordinate on a split of the C4 or
//! C5 tree (shared faces: tie order), states near x*, and non-finite states — and every output
//! (status, C5 layer and hold, the bits of u) must equal `Controller::input` of the tool. On
//! the golden paper_2d certificate (10^5 states), on copies of it with a policy on half of its
//! C5 reach leaves (centred and not) and with C2's saturated band, and on the golden
//! pendulum_upright and vdp_reversed (no inputs, no C5). `controller.json` must be no larger
//! than the certificate. Skipped, saying so, only if no C compiler is found.

use dosverify::controller::Controller;
use dosverify::export::{self, Tables};
use dosverify::schema::{Certificate, LayerSpec, MlpSpec, Node, PolicySpec};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

fn certs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("certs")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dosverify-export-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cc() -> Option<String> {
    ["cc", "gcc", "clang"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .map(String::from)
}

fn export(cert: &Path, format: &str, dir: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
        .args(["export-controller"])
        .arg(cert)
        .args(["--format", format, "-o"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "export {format}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

const MAIN_C: &str = r#"#include "dosverify_controller.h"
#include <stdio.h>
int main(int argc, char **argv) {
    FILE *in, *out;
    double x[DOSVERIFY_N], u[DOSVERIFY_M + 1];
    if (argc != 3) return 2;
    in = fopen(argv[1], "rb");
    out = fopen(argv[2], "wb");
    if (!in || !out) return 2;
    while (fread(x, sizeof(double), DOSVERIFY_N, in) == DOSVERIFY_N) {
        uint32_t layer = 7, hold = 7;
        int32_t st;
        int i;
        for (i = 0; i < DOSVERIFY_M + 1; i++) u[i] = 0.0;
        st = dosverify_control(x, u, &layer, &hold);
        fwrite(&st, 4, 1, out);
        fwrite(&layer, 4, 1, out);
        fwrite(&hold, 4, 1, out);
        fwrite(u, sizeof(double), DOSVERIFY_M, out);
    }
    fclose(out);
    return 0;
}
"#;

fn main_rs(dir: &Path) -> String {
    format!(
        r#"#[allow(unused_attributes)]
#[path = "{}"]
mod ctl;
fn main() {{
    let a: Vec<String> = std::env::args().collect();
    let data = std::fs::read(&a[1]).unwrap();
    let mut out = Vec::new();
    for ch in data.chunks_exact(8 * ctl::N) {{
        let mut x = [0.0f64; ctl::N];
        for i in 0..ctl::N {{
            x[i] = f64::from_le_bytes(ch[8 * i..8 * i + 8].try_into().unwrap());
        }}
        let mut u = [0.0f64; ctl::M];
        let (s, l, h) = ctl::control(&x, &mut u);
        out.extend(s.to_le_bytes());
        out.extend(l.to_le_bytes());
        out.extend(h.to_le_bytes());
        for v in u {{
            out.extend(v.to_le_bytes());
        }}
    }}
    std::fs::write(&a[2], out).unwrap();
}}
"#,
        dir.join("dosverify_controller.rs").display()
    )
}

/// Seeded states: 70 % uniform in X widened by 10 %, 15 % with one coordinate on a split
/// midpoint of the C4 or C5 tree, 10 % near x* (the linear and saturated bands), and a few
/// non-finite ones.
fn states(t: &Tables, count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mids: Vec<(usize, f64)> = [Some(&t.c4_tree), t.c5_tree.as_ref()]
        .into_iter()
        .flatten()
        .flat_map(|tr| {
            tr.dim
                .iter()
                .zip(&tr.mid)
                .filter(|(d, _)| **d >= 0)
                .map(|(d, m)| (*d as usize, *m))
        })
        .collect();
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let mut x: Vec<f64> = t
            .x_box
            .iter()
            .map(|[lo, hi]| {
                let w = 0.05 * (hi - lo);
                rng.gen_range(lo - w..=hi + w)
            })
            .collect();
        match i % 20 {
            0..=2 if !mids.is_empty() => {
                let (d, m) = mids[rng.gen_range(0..mids.len())];
                x[d] = m;
            }
            3 | 4 => {
                for (v, (e, [lo, hi])) in x.iter_mut().zip(t.x_eq.iter().zip(&t.x_box)) {
                    *v = e + rng.gen_range(-0.2..0.2) * (hi - lo);
                }
            }
            _ => {}
        }
        if i % 5003 == 17 {
            x[0] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][i % 3];
        }
        out.push(x);
    }
    out
}

/// Run a compiled controller on `xs`: per state (status, layer, hold, u bits).
fn run_bin(bin: &Path, dir: &Path, xs: &[Vec<f64>], m: usize) -> Vec<(i32, u32, u32, Vec<u64>)> {
    let inp = dir.join("states.bin");
    let outp = dir.join("out.bin");
    let bytes: Vec<u8> = xs.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&inp, bytes).unwrap();
    let o = Command::new(bin).arg(&inp).arg(&outp).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let data = std::fs::read(&outp).unwrap();
    let rec = 12 + 8 * m;
    assert_eq!(data.len(), rec * xs.len(), "one record per state");
    data.chunks_exact(rec)
        .map(|r| {
            let w = |i: usize| u32::from_le_bytes(r[i..i + 4].try_into().unwrap());
            let u = (0..m)
                .map(|j| u64::from_le_bytes(r[12 + 8 * j..20 + 8 * j].try_into().unwrap()))
                .collect();
            (w(0) as i32, w(4), w(8), u)
        })
        .collect()
}

/// Mismatches between the tool's controller and `got` (statuses, layers, holds, u bits).
fn compare(
    ctrl: &Controller,
    xs: &[Vec<f64>],
    got: &[(i32, u32, u32, Vec<u64>)],
    what: &str,
) -> (usize, std::collections::BTreeMap<i32, usize>) {
    let mut bad = 0;
    let mut by_status = std::collections::BTreeMap::new();
    for (x, g) in xs.iter().zip(got) {
        let r = ctrl.input(x);
        let (s, layer, hold) = export::status(&r);
        *by_status.entry(s).or_insert(0) += 1;
        let u: Vec<u64> = match &r {
            Ok((u, _)) => u.iter().map(|v| v.to_bits()).collect(),
            Err(_) => g.3.clone(),
        };
        if (s, layer, hold, &u) != (g.0, g.1, g.2, &g.3) {
            if bad < 5 {
                eprintln!("{what}: x = {x:?}: tool ({s}, {layer}, {hold}, {u:?}), exported {g:?}");
            }
            bad += 1;
        }
    }
    (bad, by_status)
}

/// Export `cert` (written to a file), compile C and Rust, compare on `count` states. Returns
/// the states compared per variant.
fn check_export(name: &str, cert_path: &Path, cert: &Certificate, count: usize) -> usize {
    let Some(cc) = cc() else {
        eprintln!("SKIPPED {name}: no C compiler (cc, gcc, clang) found");
        return 0;
    };
    let dir = scratch(name);
    let t0 = std::time::Instant::now();
    for f in ["c", "rust", "json"] {
        export(cert_path, f, &dir);
    }
    let export_s = t0.elapsed().as_secs_f64();
    let cert_len = std::fs::metadata(cert_path).unwrap().len();
    let json_len = std::fs::metadata(dir.join("controller.json"))
        .unwrap()
        .len();
    assert!(
        json_len <= cert_len,
        "{name}: controller.json {json_len} B > certificate {cert_len} B"
    );
    let text = std::fs::read(cert_path).unwrap();
    let ctrl = Controller::from_certificate(cert).unwrap();
    let t = export::tables(cert, &ctrl, export::sha256_hex(&text));
    let xs = states(&t, count, 27);

    std::fs::write(dir.join("main.c"), MAIN_C).unwrap();
    let cbin = dir.join("ctl_c");
    let t1 = std::time::Instant::now();
    let o = Command::new(&cc)
        .args([
            "-std=c99",
            "-O2",
            "-ffp-contract=off",
            "-fno-fast-math",
            "-Wall",
            "-Werror",
        ])
        .arg(dir.join("main.c"))
        .arg(dir.join("dosverify_controller.c"))
        .arg("-lm")
        .arg("-o")
        .arg(&cbin)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cc_s = t1.elapsed().as_secs_f64();
    let got = run_bin(&cbin, &dir, &xs, t.m);
    let (bad_c, by_status) = compare(&ctrl, &xs, &got, &format!("{name} (C)"));

    std::fs::write(dir.join("main.rs"), main_rs(&dir)).unwrap();
    let rbin = dir.join("ctl_rs");
    let t2 = std::time::Instant::now();
    let o = Command::new("rustc")
        .args(["--edition", "2021", "-O", "-o"])
        .arg(&rbin)
        .arg(dir.join("main.rs"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rs_s = t2.elapsed().as_secs_f64();
    // And as the no_std library it is meant to be.
    let o = Command::new("rustc")
        .args(["--edition", "2021", "--crate-type", "lib", "-o"])
        .arg(dir.join("libctl.rlib"))
        .arg(dir.join("dosverify_controller.rs"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got_rs = run_bin(&rbin, &dir, &xs, t.m);
    let (bad_rs, _) = compare(&ctrl, &xs, &got_rs, &format!("{name} (Rust)"));
    let size = |f: &str| std::fs::metadata(dir.join(f)).unwrap().len();
    eprintln!(
        "{name}: {} states, mismatches C {bad_c}, Rust {bad_rs}; statuses {by_status:?}; \
         certificate {cert_len} B, controller.json {json_len} B, .c {} B, .rs {} B; export (3 \
         formats) {export_s:.2} s, cc {cc_s:.2} s, rustc {rs_s:.2} s",
        xs.len(),
        size("dosverify_controller.c"),
        size("dosverify_controller.rs"),
    );
    assert_eq!(bad_c, 0, "{name}: C mismatches");
    assert_eq!(bad_rs, 0, "{name}: Rust mismatches");
    std::fs::remove_dir_all(&dir).ok();
    // Every policy leaf kind the certificate has must have been reached (else the comparison
    // says nothing about it).
    let has = |kind: dosverify::schema::LeafKind, p: &dosverify::schema::Partition| {
        p.nodes.iter().any(|nd| {
            matches!(nd, Node::Leaf(l) if l.t == kind && l.w == Some(dosverify::schema::WitnessKind::Policy))
        })
    };
    if has(dosverify::schema::LeafKind::Proved, &cert.conditions.c4) {
        assert!(
            by_status.get(&export::C4_POLICY).is_some_and(|&k| k > 0),
            "{name}: no state reached a C4 policy leaf"
        );
    }
    if cert
        .conditions
        .c5
        .as_ref()
        .is_some_and(|p| has(dosverify::schema::LeafKind::Reach, p))
    {
        assert!(
            by_status.get(&export::C5_POLICY).is_some_and(|&k| k > 0),
            "{name}: no state reached a C5 policy leaf"
        );
    }
    xs.len()
}

fn read(p: &Path) -> Certificate {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn the_golden_paper_2d_controller_is_bit_identical_in_c_and_rust() {
    let p = certs().join("paper_2d.cert.json");
    let n = check_export("paper_2d", &p, &read(&p), 100_000);
    if cc().is_some() {
        assert!(n >= 100_000, "{n} states compared");
    }
}

#[test]
fn other_golden_controllers_are_bit_identical() {
    let mut n = 0;
    for name in ["pendulum_upright", "vdp_reversed"] {
        let p = certs().join(format!("{name}.cert.json"));
        n += check_export(name, &p, &read(&p), 20_000);
    }
    if cc().is_some() {
        assert_eq!(n, 40_000);
    }
}

/// paper_2d with a policy `2 → 6 → 1` (seeded weights) as the witness of every other C5 reach
/// leaf and of every other proved C4 leaf, and C2's saturated band up to the middle of `[c1, c2]` (structure only: the controller
/// does not re-check proofs, so neither does this comparison).
fn with_policy(centre: &str) -> Certificate {
    let mut c = read(&certs().join("paper_2d.cert.json"));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut layer = |fin: usize, fout: usize| LayerSpec {
        weights: (0..fout)
            .map(|_| (0..fin).map(|_| rng.gen_range(-1.0..1.0)).collect())
            .collect(),
        biases: (0..fout).map(|_| rng.gen_range(-0.5..0.5)).collect(),
    };
    c.model.policy = Some(PolicySpec {
        network: MlpSpec {
            layers: vec![layer(2, 6), layer(6, 5), layer(5, 1)],
        },
        centre: centre.into(),
    });
    let mut flip = false;
    for nd in c.conditions.c5.as_mut().unwrap().nodes.iter_mut() {
        if let Node::Leaf(l) = nd {
            if l.t == dosverify::schema::LeafKind::Reach {
                flip = !flip;
                if flip {
                    let l = std::sync::Arc::make_mut(l);
                    l.u = None;
                    l.w = Some(dosverify::schema::WitnessKind::Policy);
                }
            }
        }
    }
    // And every other proved C4 leaf (C4_POLICY).
    let mut flip = false;
    for nd in c.conditions.c4.nodes.iter_mut() {
        if let Node::Leaf(l) = nd {
            if l.t == dosverify::schema::LeafKind::Proved {
                flip = !flip;
                if flip {
                    let l = std::sync::Arc::make_mut(l);
                    l.u = None;
                    l.w = Some(dosverify::schema::WitnessKind::Policy);
                }
            }
        }
    }
    let th = &c.theorem;
    c.conditions.c2_matrix = Some(dosverify::schema::C2Matrix {
        level: 0.5 * (th.c1 + th.c2),
        kappa: 0.01,
        h: th.k.clone(),
        partition: c.conditions.c1.partition.clone(),
    });
    c
}

#[test]
fn controllers_with_a_policy_and_a_saturated_band_are_bit_identical() {
    let mut n = 0;
    for centre in ["equilibrium", "none"] {
        let c = with_policy(centre);
        let dir = scratch(&format!("policy-{centre}"));
        let p = dir.join("cert.json");
        std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
        n += check_export(&format!("paper_2d + policy ({centre})"), &p, &c, 20_000);
        std::fs::remove_dir_all(&dir).ok();
    }
    if cc().is_some() {
        assert_eq!(n, 40_000);
    }
}

#[test]
fn bad_arguments_exit_2_naming_the_field() {
    let dir = scratch("bad");
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_dosverify"))
            .arg("export-controller")
            .args(args)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let golden = certs().join("paper_2d.cert.json");
    let out = dir.join("out");
    let (code, err) = run(&[
        golden.to_str().unwrap(),
        "--format",
        "fortran",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--format") && err.contains("fortran"), "{err}");
    let model = certs().join("paper_2d.model.json");
    let (code, err) = run(&[model.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("paper_2d.model.json"), "{err}");
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}
