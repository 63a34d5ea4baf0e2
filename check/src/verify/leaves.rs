//! Step 5 for C1–C4, and the unproved regions: every leaf's attributes (`u` only where a witness
//! is required, `d` only on C4, `k` only on C5 `reach`, `x` only on `refuted` and inside the box),
//! every leaf's claim by its kind (SCHEMA.md "Leaf kinds"), and every region listed in
//! `unproved` excluded at the final levels; plus the deterministic thread pool all leaf checks
//! (C5's too) run on. Guarantees: each leaf's claim holds for every point of its closed box; the
//! failure reported is the one of the smallest leaf index in tree order, whatever the thread
//! count.

use super::ctx::{Cond, Ctx, How, HowCounts, Scratch, HOWS};
use super::trees::{LeafBox, Tree, Trees};
use super::{box_subset, fmt_box, fmt_vec};
use crate::interval::rnd::sub_up;
use crate::interval::I;
use crate::net::{h4_crown, h4_crown_alphas, h4_difference, h4_mean_value};
use crate::policy::Witness;
use crate::schema::{Certificate, Leaf, LeafKind};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Attribute rules common to all conditions (SCHEMA.md "Leaf kinds").
/// The longest hold of a C5 witness the checker accepts (each step is one image to bound).
pub(crate) const MAX_HOLD: u32 = 64;

pub(crate) fn attributes(cond: Cond, lb: &LeafBox, n: usize) -> Result<(), String> {
    let leaf = lb.leaf;
    let t = leaf.t;
    if leaf.d.is_some() && cond != Cond::C4 {
        return Err("the `d` flag is only allowed on C4 leaves".into());
    }
    if leaf.k.is_some() && !(cond == Cond::C5 && t == LeafKind::Reach) {
        return Err("a layer `k` is only allowed on C5 reach leaves".into());
    }
    match leaf.s {
        Some(_) if !(cond == Cond::C5 && t == LeafKind::Reach) => {
            return Err("a hold `s` is only allowed on C5 reach leaves".into())
        }
        Some(s) if s < 2 => {
            return Err(format!(
                "a hold `s` must be at least 2, not {s} (a one-step witness has no `s`)"
            ))
        }
        Some(s) if s > MAX_HOLD => {
            return Err(format!("a hold `s` must be at most {MAX_HOLD}, not {s}"))
        }
        _ => {}
    }
    let needs_witness = matches!(
        (cond, t),
        (Cond::C2 | Cond::C4, LeafKind::Proved) | (Cond::C5, LeafKind::Reach)
    );
    if leaf.w.is_some()
        && !matches!(
            (cond, t),
            (Cond::C4, LeafKind::Proved) | (Cond::C5, LeafKind::Reach)
        )
    {
        return Err(format!(
            "the policy as witness (`w`) is only allowed on proved leaves of C4 and reach leaves of C5, not on a {t} leaf of {}",
            cond.name()
        ));
    }
    if leaf.u.is_some() && !needs_witness {
        return Err(format!(
            "a witness `u` is only allowed on proved leaves of C2 and C4 and reach leaves of C5, not on a {t} leaf of {}",
            cond.name()
        ));
    }
    if (leaf.al.is_some() || leaf.au.is_some())
        && !(matches!(cond, Cond::C3 | Cond::C4) && t == LeafKind::Excluded)
        && !(cond == Cond::C4 && t == LeafKind::Proved)
    {
        return Err(format!(
            "slopes `al` / `au` are only allowed on excluded leaves of C3 and C4 and proved leaves of C4, not on a {t} leaf of {}",
            cond.name()
        ));
    }
    if cond == Cond::C4 && t == LeafKind::Proved && leaf.al.is_some() != leaf.au.is_some() {
        return Err(
            "a proved C4 leaf carries slopes for both ends (`al` over the box, `au` over the image) or none"
                .into(),
        );
    }
    if let Some(x) = &leaf.x {
        if t != LeafKind::Refuted {
            return Err("a point `x` is only allowed on refuted leaves".into());
        }
        if x.len() != n || !x.iter().zip(lb.bx).all(|(v, i)| i.contains(*v)) {
            return Err(format!(
                "refuted point x = {} is not in the leaf box",
                fmt_vec(x)
            ));
        }
    }
    Ok(())
}

/// Upper bound on `sup_B ν(z(x)) − s·ν(x)` (`s = 1` for h2, `1−κ` for h1) with the image data in
/// `img`: natural form, then the mean-value form; returns (best, how).
fn nu_decrease_upper(ctx: &Ctx, b: &[I], sc: &Scratch, s: I, target: f64) -> (f64, How) {
    let n = ctx.n;
    let img = &sc.img;
    let natural = (ctx.nu(&img.z) - s * ctx.nu(b)).hi;
    if natural <= target {
        return (natural, How::Natural);
    }
    let mut sz = [I::ZERO; crate::eval::MAXD];
    let mut sb = [I::ZERO; crate::eval::MAXD];
    ctx.nu_slope(&img.z, &mut sz[..n]);
    ctx.nu_slope(b, &mut sb[..n]);
    let cb: Vec<I> = img.c.iter().map(|&c| I::point(c)).collect();
    let mut h = ctx.nu(&img.fc) - s * ctx.nu(&cb);
    for k in 0..n {
        let mut g = -(s * sb[k]);
        for i in 0..n {
            g = g + sz[i] * img.jac[i * n + k];
        }
        h = h + g * (b[k] - cb[k]);
    }
    if h.hi < natural {
        (h.hi, How::MeanValue)
    } else {
        (natural, How::Natural)
    }
}

/// The `excluded` test of a condition (also required of `unknown` and `refuted` leaves and of the
/// unproved regions); `leaf` gives the slopes `al` / `au` when a leaf carries them.
pub(crate) fn excluded(
    ctx: &Ctx,
    cond: Cond,
    b: &[I],
    sc: &mut Scratch,
    t: &str,
    leaf: Option<&Leaf>,
) -> Result<How, String> {
    match cond {
        Cond::C1 => {
            let nu = ctx.nu(b);
            if !(nu.lo > ctx.c1) {
                return Err(format!(
                    "{t} leaf needs ν_lo(B) > c1, but ν_lo(B) = {:e} ≤ c1 = {:e}",
                    nu.lo, ctx.c1
                ));
            }
        }
        Cond::C2 => {
            let nu = ctx.nu(b);
            // c2 = c1: the annulus is the level set ν = c1 ⊆ E_c1, where C1 already proves the
            // contraction, so C2 claims nothing and every leaf may be excluded. With the matrix
            // argument (step 4b) the same holds for boxes inside E_cm, and for all when cm = c2.
            let by_matrix = ctx.matrix && (nu.hi <= ctx.cm || ctx.cm == ctx.c2);
            if !(nu.lo > ctx.c2 || nu.hi < ctx.c1 || ctx.c1 == ctx.c2 || by_matrix) {
                return Err(format!(
                    "{t} leaf needs ν_lo(B) > c2, ν_hi(B) < c1 or ν_hi(B) ≤ cm (or c2 = c1, c2 = cm), but ν(B) ⊆ [{:e}, {:e}], c1 = {:e}, cm = {:e}, c2 = {:e}",
                    nu.lo, nu.hi, ctx.c1, ctx.cm, ctx.c2
                ));
            }
        }
        Cond::C3 => {
            let w1 = ctx.w1;
            let (mut ok, mut w) = ctx.omega_until(b, sc, |w| w.lo > w1);
            if !ok {
                if let Some(lo) = ctx.omega_end_alpha(sc, leaf, true)? {
                    w.lo = w.lo.max(lo);
                    ok = w.lo > w1;
                }
            }
            if !ok {
                return Err(format!(
                    "{t} leaf needs ω_lo(B) > ω1, but ω_lo(B) = {:e} ≤ ω1 = {:e}",
                    w.lo, w1
                ));
            }
        }
        Cond::C4 => {
            // Inside E_c2 the switching controller uses C1/C2: C4 is not needed there.
            let nu = ctx.nu(b);
            if nu.hi <= ctx.c2 {
                return Ok(How::Excluded);
            }
            let (w1, w2) = (ctx.w1, ctx.w2);
            let (mut ok, mut w) = ctx.omega_until(b, sc, |w| w.lo > w2 || w.hi < w1);
            if !ok {
                if let Some(lo) = ctx.omega_end_alpha(sc, leaf, true)? {
                    w.lo = w.lo.max(lo);
                }
                if let Some(hi) = ctx.omega_end_alpha(sc, leaf, false)? {
                    w.hi = w.hi.min(hi);
                }
                ok = w.lo > w2 || w.hi < w1;
            }
            if !ok {
                return Err(format!(
                    "{t} leaf needs ν_hi(B) ≤ c2, ω_lo(B) > ω2 or ω_hi(B) < ω1, but ν_hi(B) = {:e} > c2 = {:e} and ω(B) ⊆ [{:e}, {:e}], ω1 = {:e}, ω2 = {:e}",
                    nu.hi, ctx.c2, w.lo, w.hi, w1, w2
                ));
            }
        }
        Cond::C5 => return Err("C5 has no excluded leaves".into()),
    }
    Ok(How::Excluded)
}

/// `sup h4(B) ≤ −δω` by the tightest of: natural (ω bounds), mean-value form, composed CROWN,
/// each first with IBP hidden bounds and then with CROWN-refined ones, and last composed CROWN
/// on the refined bounds with the leaf's slopes (`al`, `au`) when it carries them.
fn h4_proved(ctx: &Ctx, b: &[I], sc: &mut Scratch, leaf: &Leaf) -> Result<How, String> {
    let target = -ctx.dw;
    let net = &ctx.net;
    let s = &mut sc.h4;
    let img = &sc.img;
    let wb = net.ibp(b, &mut s.bb);
    let wz = net.ibp(&img.z, &mut s.bz);
    let mut best = sub_up(wz.hi, wb.lo);
    if best <= target {
        return Ok(How::Natural);
    }
    for round in 0..2 {
        if round == 1 {
            if net.layers.len() < 3 {
                break;
            }
            net.refine(&mut s.bb);
            net.refine(&mut s.bz);
        }
        let mv = h4_mean_value(net, s, b, img);
        best = best.min(mv);
        if mv <= target {
            return Ok(How::MeanValue);
        }
        let cr = h4_crown(net, s, b, img);
        best = best.min(cr);
        if cr <= target {
            return Ok(How::Crown);
        }
        let df = h4_difference(net, s, b, img);
        best = best.min(df);
        if df <= target {
            return Ok(How::Difference);
        }
        let wb = net.tighten_out(&mut s.bb);
        let wz = net.tighten_out(&mut s.bz);
        let nat = sub_up(wz.hi, wb.lo);
        best = best.min(nat);
        if nat <= target {
            return Ok(How::Natural);
        }
    }
    if let (Some(al), Some(au)) = (&leaf.al, &leaf.au) {
        let al = net.parse_alphas(al).map_err(|e| format!("`al`: {e}"))?;
        let au = net.parse_alphas(au).map_err(|e| format!("`au`: {e}"))?;
        let cr = h4_crown_alphas(net, s, b, img, &al, &au);
        best = best.min(cr);
        if cr <= target {
            return Ok(How::Crown);
        }
    }
    Err(format!(
        "upper bound on sup h4(B) = sup ω(f(x,u)) − ω(x) is {best:e} > −δω = {target:e} (best of natural, mean-value, CROWN and difference bounds)"
    ))
}

/// One leaf of C1–C4.
fn check_leaf(ctx: &Ctx, cond: Cond, lb: &LeafBox, sc: &mut Scratch) -> Result<How, String> {
    attributes(cond, lb, ctx.n)?;
    let b = &lb.bx;
    let leaf = lb.leaf;
    let t = leaf.t;
    let how = match (cond, t) {
        (_, LeafKind::Excluded | LeafKind::Unknown | LeafKind::Refuted) => {
            excluded(ctx, cond, b, sc, t.name(), Some(leaf))?
        }
        (Cond::C1, LeafKind::Local) => {
            if !box_subset(b, &ctx.local) {
                return Err(format!(
                    "local leaf is not inside the local box L = {}",
                    fmt_box(&ctx.local)
                ));
            }
            How::Local
        }
        (Cond::C1, LeafKind::Proved) => {
            ctx.closed_loop_image(b, &mut sc.img);
            let (ub, how) = nu_decrease_upper(ctx, b, sc, ctx.one_m_kappa, 0.0);
            if !(ub <= 0.0) {
                return Err(format!(
                    "upper bound on sup h1(B) = sup ν(f(x, u*+K(x−x*))) − (1−κ)ν(x) is {ub:e} > 0"
                ));
            }
            how
        }
        (Cond::C2, LeafKind::Proved) => {
            let u = ctx.witness(leaf, "proved")?;
            ctx.dynm.image_fixed_u(b, u, &mut sc.img);
            ctx.image_in_domain(&sc.img)?;
            let target = -ctx.dnu;
            let (ub, how) = nu_decrease_upper(ctx, b, sc, I::ONE, target);
            if !(ub <= target) {
                return Err(format!(
                    "upper bound on sup h2(B) = sup ν(f(x,u)) − ν(x) is {ub:e} > −δν = {target:e}"
                ));
            }
            how
        }
        (Cond::C3, LeafKind::Proved) => {
            let nu = ctx.nu(b);
            if !(nu.hi <= ctx.c2) {
                return Err(format!(
                    "ν_hi(B) = {:e} > c2 = {:e} (C3 proved needs ν ≤ c2 on the box)",
                    nu.hi, ctx.c2
                ));
            }
            How::Level
        }
        (Cond::C4, LeafKind::Proved) => {
            match ctx.c5_witness(leaf, "proved")? {
                Witness::Const(u) => ctx.dynm.image_fixed_u(b, u, &mut sc.img),
                Witness::Policy(p) => crate::policy::image(&ctx.dynm, p, b, &mut sc.img),
            }
            ctx.image_in_domain(&sc.img)?;
            h4_proved(ctx, b, sc, leaf)?
        }
        (c, k) => {
            return Err(format!(
                "leaf kind \"{k}\" is not allowed in condition {}",
                c.name()
            ))
        }
    };
    if cond == Cond::C4 && leaf.d == Some(true) {
        // d: the leaf lies in D = {ω ≤ ω2} ∪ E_c2.
        if let Err((nu, w)) = ctx.in_d(b, sc) {
            return Err(format!(
                "marked d (inside D) but ω_hi(B) = {w:e} > ω2 = {:e} and ν_hi(B) = {nu:e} > c2 = {:e}",
                ctx.w2, ctx.c2
            ));
        }
    }
    Ok(how)
}

fn threads() -> usize {
    if let Ok(v) = std::env::var("DOSVERIFY_CHECK_THREADS") {
        if let Ok(t) = v.parse::<usize>() {
            return t.max(1);
        }
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Check every leaf of `tree` with `f` in parallel (chunks of 64 leaves handed out in order);
/// the failure with the smallest leaf index wins, whatever the thread count or timing.
pub(crate) fn pool<F>(ctx: &Ctx, tree: &Tree, f: F) -> Result<HowCounts, String>
where
    F: Fn(&LeafBox, &mut Scratch) -> Result<How, String> + Sync,
{
    const CHUNK: usize = 64;
    let nchunks = tree.len().div_ceil(CHUNK);
    let next = AtomicUsize::new(0);
    let min_fail = AtomicUsize::new(usize::MAX);
    let fails: Mutex<Vec<(usize, String)>> = Mutex::new(Vec::new());
    let counts: Mutex<HowCounts> = Mutex::new([0; HOWS.len()]);
    let nt = threads().min(nchunks.max(1));
    let work = || {
        let mut sc = Scratch::new(ctx);
        let mut local: HowCounts = [0; HOWS.len()];
        loop {
            let c = next.fetch_add(1, Ordering::Relaxed);
            if c >= nchunks {
                break;
            }
            let start = c * CHUNK;
            // Chunks are handed out in order, so every later chunk starts beyond an
            // already found failure too.
            if start > min_fail.load(Ordering::Relaxed) {
                break;
            }
            for i in start..(start + CHUNK).min(tree.len()) {
                match f(&tree.leaf(i), &mut sc) {
                    Ok(h) => local[h.idx()] += 1,
                    Err(msg) => {
                        min_fail.fetch_min(i, Ordering::Relaxed);
                        if let Ok(mut fl) = fails.lock() {
                            fl.push((i, msg));
                        }
                        break;
                    }
                }
            }
        }
        if let Ok(mut c) = counts.lock() {
            for (a, b) in c.iter_mut().zip(local) {
                *a += b;
            }
        }
    };
    std::thread::scope(|scope| {
        // Helper threads where the system gives them (under a tight address-space limit it may
        // not: each thread reserves a stack and a malloc arena); this thread works too, so the
        // pass always ends, with the same result.
        for _ in 1..nt {
            if std::thread::Builder::new()
                .spawn_scoped(scope, work)
                .is_err()
            {
                break;
            }
        }
        work();
    });
    let fails = fails.into_inner().unwrap_or_default();
    if let Some((i, msg)) = fails.into_iter().min_by_key(|f| f.0) {
        let lb = tree.leaf(i);
        return Err(format!(
            "condition {}, leaf {i} (box {}, kind {}): {msg}",
            tree.cond.name(),
            fmt_box(lb.bx),
            lb.leaf.t
        ));
    }
    Ok(counts.into_inner().unwrap_or([0; HOWS.len()]))
}

/// Record a condition's counts by bound in `stats` and a fact.
pub(crate) fn record(
    cond: Cond,
    nleaves: usize,
    c: &HowCounts,
    facts: &mut Vec<String>,
    stats: &mut BTreeMap<String, f64>,
) {
    let how: Vec<String> = HOWS
        .iter()
        .filter(|h| c[h.idx()] > 0)
        .map(|h| format!("{} {}", c[h.idx()], h.name()))
        .collect();
    for h in HOWS {
        stats.insert(format!("{}.{}", cond.key(), h.name()), c[h.idx()] as f64);
    }
    facts.push(format!(
        "condition {}: all {nleaves} leaves verified ({})",
        cond.name(),
        how.join(", ")
    ));
}

/// Step 5 for C1–C4.
pub(super) fn check(
    ctx: &Ctx,
    trees: &Trees,
    facts: &mut Vec<String>,
    stats: &mut BTreeMap<String, f64>,
) -> Result<(), String> {
    for tree in &trees.c {
        let c = pool(ctx, tree, |lb, sc| check_leaf(ctx, tree.cond, lb, sc))?;
        record(tree.cond, tree.len(), &c, facts, stats);
    }
    Ok(())
}

/// The unproved regions listed apart from the trees: each passes its condition's excluded test.
pub(super) fn check_unproved(
    cert: &Certificate,
    ctx: &Ctx,
    facts: &mut Vec<String>,
) -> Result<(), String> {
    let mut sc = Scratch::new(ctx);
    for (i, r) in cert.unproved.iter().enumerate() {
        let cond = match r.condition.as_str() {
            "C1" => Cond::C1,
            "C2" => Cond::C2,
            "C3" => Cond::C3,
            "C4" => Cond::C4,
            c => return Err(format!("unproved[{i}]: unknown condition \"{c}\"")),
        };
        if !matches!(r.kind, LeafKind::Unknown | LeafKind::Refuted) {
            return Err(format!(
                "unproved[{i}]: kind \"{}\" is not unknown/refuted",
                r.kind
            ));
        }
        if r.lo.len() != ctx.n
            || r.hi.len() != ctx.n
            || r.lo.iter().zip(&r.hi).any(|(a, b)| !(a <= b))
        {
            return Err(format!(
                "unproved[{i}]: lo/hi must be {} ordered pairs",
                ctx.n
            ));
        }
        let bx: Vec<I> =
            r.lo.iter()
                .zip(&r.hi)
                .map(|(&a, &b)| I::new(a, b))
                .collect();
        excluded(ctx, cond, &bx, &mut sc, "unproved", None).map_err(|e| {
            format!(
                "unproved[{i}] (condition {}, box {}): {e}",
                cond.name(),
                fmt_box(&bx)
            )
        })?;
    }
    if !cert.unproved.is_empty() {
        facts.push(format!(
            "{} unproved regions listed apart from the trees lie outside the certified set (excluded test at the final levels)",
            cert.unproved.len()
        ));
    }
    Ok(())
}
