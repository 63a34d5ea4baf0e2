//! Tensor grids over boxes (states or inputs): the one home of grid-index decoding. Points are
//! `lo + (hi − lo)·(i/(k−1))` with the last point exactly `hi`, dimension 0 varying fastest.
//! Guarantee: every point lies in the box; grids are hints (sampling, candidates), never claims.

use crate::interval::Interval;

/// Coordinate `i` of `k ≥ 2` grid points over `[lo, hi]`.
#[inline]
pub fn coord(b: Interval, k: usize, i: usize) -> f64 {
    if i + 1 >= k {
        b.hi
    } else {
        let t = i as f64 / (k - 1) as f64;
        (b.lo + (b.hi - b.lo) * t).clamp(b.lo, b.hi)
    }
}

/// Multi-index of flat index `idx` for `per_dim` points per dimension (dimension 0 fastest).
pub fn multi_index(mut idx: usize, per_dim: &[usize]) -> Vec<usize> {
    per_dim
        .iter()
        .map(|&k| {
            let i = idx % k;
            idx /= k;
            i
        })
        .collect()
}

/// Write grid point `idx` of a grid with `k` points per dimension over `b` into `out`.
#[inline]
pub fn point_into(b: &[Interval], k: usize, mut idx: usize, out: &mut [f64]) {
    for (o, d) in out.iter_mut().zip(b) {
        *o = coord(*d, k, idx % k);
        idx /= k;
    }
}

/// Grid point `idx` (see `point_into`).
pub fn point(b: &[Interval], k: usize, idx: usize) -> Vec<f64> {
    let mut x = vec![0.0; b.len()];
    point_into(b, k, idx, &mut x);
    x
}

/// Number of points of a grid with `k` points in each of `dims` dimensions (saturating).
pub fn count(k: usize, dims: usize) -> usize {
    k.checked_pow(dims as u32).unwrap_or(usize::MAX)
}

/// All points of the tensor grid with `k ≥ 2` points per dimension (ends included).
pub fn points(b: &[Interval], k: usize) -> Vec<Vec<f64>> {
    let k = k.max(2);
    (0..count(k, b.len())).map(|i| point(b, k, i)).collect()
}

/// Candidate inputs: the tensor grid of `k` points per input over `U`, with `k` lowered until
/// there are at most about a thousand candidates whatever the number of inputs. An empty `U`
/// (an autonomous system) has the single empty input.
pub fn input_grid(u: &[Interval], k: usize) -> Vec<Vec<f64>> {
    let m = u.len();
    let mut k = k.max(2);
    while k > 2 && count(k, m) > 1000 {
        k -= 1;
    }
    points(u, k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_hit_the_ends_and_stay_inside() {
        let b = [Interval::new(-0.3, 0.7), Interval::new(1.0, 2.0)];
        let g = points(&b, 5);
        assert_eq!(g.len(), 25);
        assert_eq!(g[0], vec![-0.3, 1.0]);
        assert_eq!(g[24], vec![0.7, 2.0]);
        for x in &g {
            assert!(b[0].contains(x[0]) && b[1].contains(x[1]));
        }
        assert_eq!(multi_index(7, &[5, 5]), vec![2, 1]);
        assert_eq!(input_grid(&[], 11), vec![Vec::<f64>::new()]);
        assert!(input_grid(&[Interval::new(-1.0, 1.0); 4], 11).len() <= 1000);
    }
}
