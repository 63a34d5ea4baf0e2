//! Instances of the LSNC kind (VNN-COMP 2024, "Lyapunov-stable neural control"): the 2-D
//! quadrotor in closed loop with a 6-8-2 ReLU controller clamped into the thrust box, a
//! quadratic `V(x) = |R x|²`, the sin/cos dynamics inside one ONNX graph, and the property
//! "`V(x) ≤ ρ` ⇒ `V(f(x)) − V(x) ≤ 0` and `f(x)` stays in the region" on a sub-box of half the
//! region's width per axis (one axis keeps away from 0 by 0.1% of its limit, as the benchmark's
//! generator does). Guarantees: the ReLU net equals `clamp(u* + K x)` exactly (`K` halved and
//! split over 8 neurons, exact), and the graph's outputs are exactly, over the reals,
//! `Y_0 = V(x) − V(f(x))` (written as `−Σ_k (R d)_k (R s)_k` with `d = f − x`, `s = f + x`,
//! the difference of squares), `Y_1 = V(x)`, `Y_{2..7} = f(x)`. The gain and `R` come from a
//! discrete LQR design (f64: they are just the numbers of the instance).

use crate::onnx::write::{attr_int, Builder};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use std::fmt::Write as _;

pub const MASS: f64 = 0.486;
pub const INERTIA: f64 = 0.00383;
pub const ARM: f64 = 0.25;
pub const GRAVITY: f64 = 9.81;
pub const DT: f64 = 0.01;
/// The thrust box `[0, U_MAX]²`.
pub const U_MAX: f64 = 5.9596;
/// Hover thrust of each rotor (`m·g/2`).
pub const HOVER: f64 = 2.38383;
/// The region `X = Π [−L_i, L_i]` (x, y, θ, ẋ, ẏ, θ̇).
pub const LIMITS: [f64; 6] = [0.75, 0.75, 1.57, 4.0, 4.0, 3.0];
/// The violation tolerance of the benchmark.
pub const TOLERANCE: f64 = 1e-6;

/// The instance's controller gain and Lyapunov factor.
#[derive(Clone, Debug)]
pub struct Design {
    /// `u = clamp(u* + K x)`, 2×6.
    pub k: Vec<Vec<f64>>,
    /// `V(x) = |R x|²`, 6×6.
    pub r: Vec<Vec<f64>>,
}

/// The linearization at hover of the discrete dynamics (midpoint rule for the positions).
fn linearization() -> (DMatrix<f64>, DMatrix<f64>) {
    let mut ja = DMatrix::<f64>::zeros(3, 6);
    ja[(0, 2)] = -GRAVITY; // ∂ẍ/∂θ = −(u1+u2) cos θ / m = −g at hover
    let mut ju = DMatrix::<f64>::zeros(3, 2);
    ju[(1, 0)] = 1.0 / MASS;
    ju[(1, 1)] = 1.0 / MASS;
    ju[(2, 0)] = ARM / INERTIA;
    ju[(2, 1)] = -ARM / INERTIA;
    let mut a = DMatrix::<f64>::identity(6, 6);
    let mut b = DMatrix::<f64>::zeros(6, 2);
    for i in 0..3 {
        a[(i, i + 3)] += DT;
        for j in 0..6 {
            a[(i, j)] += 0.5 * DT * DT * ja[(i, j)];
            a[(i + 3, j)] += DT * ja[(i, j)];
        }
        for j in 0..2 {
            b[(i, j)] = 0.5 * DT * DT * ju[(i, j)];
            b[(i + 3, j)] = DT * ju[(i, j)];
        }
    }
    (a, b)
}

/// Discrete LQR with weights `q` (diagonal) and `r·I`, by Riccati iteration; `R` is the
/// transposed Cholesky factor of the Riccati solution.
pub fn design(q: [f64; 6], r: f64) -> Design {
    let (a, b) = linearization();
    let qm = DMatrix::from_diagonal(&DVector::from_row_slice(&q));
    let rm = DMatrix::<f64>::identity(2, 2) * r;
    let mut p = qm.clone();
    for _ in 0..200_000 {
        let btp = b.transpose() * &p;
        let s = &rm + &btp * &b;
        let k = s.clone().try_inverse().expect("invertible") * &btp * &a;
        let next = &qm + a.transpose() * &p * &a - a.transpose() * &p * &b * &k;
        let diff = (&next - &p).abs().max();
        p = next;
        if diff < 1e-12 * p.abs().max() {
            break;
        }
    }
    let btp = b.transpose() * &p;
    let k = -((&rm + &btp * &b).try_inverse().expect("invertible") * &btp * &a);
    let ps = (&p + p.transpose()) * 0.5;
    let l = ps.cholesky().expect("P positive definite").l();
    let rt = l.transpose();
    Design {
        k: (0..2)
            .map(|i| (0..6).map(|j| k[(i, j)]).collect())
            .collect(),
        r: (0..6)
            .map(|i| (0..6).map(|j| rt[(i, j)]).collect())
            .collect(),
    }
}

/// The closed-loop graph (input `X` `[1, 6]`, output `[1, 8]`: `Y_0 = V(x) − V(f(x))`,
/// `Y_1 = V(x)`, `Y_{2..7} = f(x)`), written the way PyTorch exports such a model (Gemm, MatMul
/// + Add, shape arithmetic with Shape/Gather/Unsqueeze/Concat/Reshape, ConstantOfShape).
pub fn onnx(d: &Design) -> Vec<u8> {
    let mut b = Builder::new();
    let x = "X";
    // Controller: h = relu(W1 x), W1 = [K/2; −K/2; K/2; −K/2]; u = u* + W2 h; clamp to U.
    let mut w1 = Vec::new();
    for s in [0.5, -0.5, 0.5, -0.5] {
        for row in &d.k {
            w1.push(row.iter().map(|&v| s * v).collect::<Vec<f64>>());
        }
    }
    let h = b.gemm(x, &w1, &[0.0; 8]);
    let h = b.op("Relu", &[&h], vec![]);
    // W2ᵀ (8×2) for MatMul: u_j = Σ ± h.
    let mut w2t = vec![0.0; 16];
    for (blk, s) in [1.0, -1.0, 1.0, -1.0].iter().enumerate() {
        for j in 0..2 {
            w2t[(blk * 2 + j) * 2 + j] = *s;
        }
    }
    let w2 = b.constant(&[8, 2], &w2t);
    let v = b.op("MatMul", &[&h, &w2], vec![]);
    let ustar = b.constant(&[2], &[HOVER, HOVER]);
    let v = b.op("Add", &[&v, &ustar], vec![]);
    // clamp(v, 0, U_MAX) = relu(v) − relu(v − U_MAX)
    let r1 = b.op("Relu", &[&v], vec![]);
    let umax = b.constant(&[1], &[U_MAX]);
    let vm = b.op("Sub", &[&v, &umax], vec![]);
    let r2 = b.op("Relu", &[&vm], vec![]);
    let u = b.op("Sub", &[&r1, &r2], vec![]);
    // Dynamics.
    let ax1 = b.ints(&[1]);
    let sum_u = b.op("ReduceSum", &[&u, &ax1], vec![attr_int("keepdims", 1)]);
    let pm = b.constant(&[2, 1], &[1.0, -1.0]);
    let diff_u = b.op("MatMul", &[&u, &pm], vec![]);
    let th = b.cols(x, 2, 3);
    let sth = b.op("Sin", &[&th], vec![]);
    let cth = b.op("Cos", &[&th], vec![]);
    let mass = b.constant(&[1], &[MASS]);
    let g = b.constant(&[1], &[GRAVITY]);
    let t1 = b.op("Mul", &[&sum_u, &sth], vec![]);
    let t1 = b.op("Div", &[&t1, &mass], vec![]);
    let axx = b.op("Neg", &[&t1], vec![]);
    let t2 = b.op("Mul", &[&sum_u, &cth], vec![]);
    let t2 = b.op("Div", &[&t2, &mass], vec![]);
    let ayy = b.op("Sub", &[&t2, &g], vec![]);
    let arm = b.constant(&[1], &[ARM]);
    let inertia = b.constant(&[1], &[INERTIA]);
    let t3 = b.op("Mul", &[&diff_u, &arm], vec![]);
    let att = b.op("Div", &[&t3, &inertia], vec![]);
    let acc = b.concat(&[&axx, &ayy, &att]);
    // Reshape acc to [batch, 3] with the batch size read from the input's shape.
    let shp = b.op("Shape", &[x], vec![]);
    let zero = b.ints(&[0]);
    let batch = b.op("Gather", &[&shp, &zero], vec![attr_int("axis", 0)]);
    let three = b.ints(&[3]);
    let target = b.op("Concat", &[&batch, &three], vec![attr_int("axis", 0)]);
    let acc = b.op("Reshape", &[&acc, &target], vec![]);
    let pos = b.cols(x, 0, 3);
    let vel = b.cols(x, 3, 6);
    let vshape = b.op("Shape", &[&vel], vec![]);
    let zeros = b.op("ConstantOfShape", &[&vshape], vec![]);
    let dt = b.constant(&[1], &[DT]);
    let dv = b.op("Mul", &[&acc, &dt], vec![]);
    let vel2 = b.op("Add", &[&vel, &dv], vec![]);
    let vel2 = b.op("Add", &[&vel2, &zeros], vec![]);
    let vsum = b.op("Add", &[&vel, &vel2], vec![]);
    let half_dt = b.constant(&[1], &[0.5 * DT]);
    let dp = b.op("Mul", &[&vsum, &half_dt], vec![]);
    let pos2 = b.op("Add", &[&pos, &dp], vec![]);
    let f = b.concat(&[&pos2, &vel2]);
    // V and its change.
    let rt: Vec<f64> = (0..6)
        .flat_map(|j| (0..6).map(move |i| (i, j)))
        .map(|(i, j)| d.r[i][j])
        .collect();
    let rt = b.constant(&[6, 6], &rt);
    let dd = b.op("Sub", &[&f, x], vec![]);
    let ss = b.op("Add", &[&f, x], vec![]);
    let rd = b.op("MatMul", &[&dd, &rt], vec![]);
    let rs = b.op("MatMul", &[&ss, &rt], vec![]);
    let pr = b.op("Mul", &[&rd, &rs], vec![]);
    let dvv = b.op("ReduceSum", &[&pr, &ax1], vec![attr_int("keepdims", 1)]);
    let y0 = b.op("Neg", &[&dvv], vec![]);
    let rx = b.op("MatMul", &[x, &rt], vec![]);
    let sq = b.op("Mul", &[&rx, &rx], vec![]);
    let vx = b.op("ReduceSum", &[&sq, &ax1], vec![attr_int("keepdims", 1)]);
    b.concat(&[&y0, &vx, &f]);
    b.rename_last("Y");
    b.finish(&[("X", vec![1, 6])], &[("Y", vec![1, 8])], &[])
}

/// The sub-box of instance `k` of seed `seed` (the benchmark generator's rule: half the width
/// per axis, one axis kept away from 0 by 0.1% of its limit).
pub fn sub_box(seed: u64, k: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1000).wrapping_add(k));
    let hole = rng.gen_range(0..6);
    let (mut lo, mut hi) = (Vec::new(), Vec::new());
    for (i, &l) in LIMITS.iter().enumerate() {
        let (a, b) = if i == hole {
            if rng.gen_bool(0.5) {
                (l * 0.001, l)
            } else {
                (-l, -l * 0.001)
            }
        } else {
            (-l, l)
        };
        let size = (b - a) * 0.5;
        let s: f64 = rng.gen_range(0.0..1.0);
        let start = a + s * (b - a - size);
        lo.push(start);
        hi.push(start + size);
    }
    (lo, hi)
}

/// The property (the violation): `X ∈ [lo, hi]`, `V ≤ ρ`, and `Y_0 ≤ −tol` or `f` out of the
/// region by more than `tol`.
pub fn property(lo: &[f64], hi: &[f64], rho: f64) -> String {
    let num = super::exact_decimal;
    let mut s = String::from("; LSNC-kind instance (dosverify)\n");
    for i in 0..6 {
        let _ = writeln!(s, "(declare-const X_{i} Real)");
    }
    for j in 0..8 {
        let _ = writeln!(s, "(declare-const Y_{j} Real)");
    }
    for i in 0..6 {
        let _ = writeln!(s, "(assert (<= X_{i} {}))", num(hi[i]));
        let _ = writeln!(s, "(assert (>= X_{i} {}))", num(lo[i]));
    }
    let _ = writeln!(s, "(assert (or\n  (and (<= Y_0 -{TOLERANCE:e}))");
    for (i, l) in LIMITS.iter().enumerate() {
        let _ = writeln!(s, "  (and (<= Y_{} {}))", i + 2, num(-l - TOLERANCE));
        let _ = writeln!(s, "  (and (>= Y_{} {}))", i + 2, num(l + TOLERANCE));
    }
    let _ = writeln!(s, "))\n(assert (<= Y_1 {}))", num(rho));
    s
}
