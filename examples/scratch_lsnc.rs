use dosverify::onnx::read;
use dosverify::vnnlib::lsnc;
use rand::{Rng, SeedableRng};
fn main() {
    let k: u64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let rho: f64 = std::env::args().nth(2).unwrap().parse().unwrap();
    let d = lsnc::design([0.02; 6], 0.02);
    let imp = read::decode(&lsnc::onnx(&d), "x").unwrap();
    let g = &imp.graph;
    let (lo, hi) = lsnc::sub_box(2024, k);
    println!("box {:?}\n    {:?}", lo, hi);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut worst, mut at, mut inside) = (f64::NEG_INFINITY, vec![], 0);
    let mut minv = f64::INFINITY;
    for _ in 0..2_000_000 {
        let x: Vec<f64> = (0..6).map(|i| rng.gen_range(lo[i]..=hi[i])).collect();
        let y = g.outputs_f64(&x);
        minv = minv.min(y[1]);
        if y[1] <= rho {
            inside += 1;
            // ratio of dV to V: how close to violation
            let r = -y[0] / y[1];
            if r > worst { worst = r; at = x.clone(); }
        }
    }
    println!("min V in box {minv:.4e}; inside {inside}; worst dV/V {worst:.4e} at {at:?}");
}
