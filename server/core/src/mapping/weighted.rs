//! Orthonormal rows from a family of polynomials orthogonal under a weight on the grid
//! x = 0, 1, …, N − 1: the weighted functions h̄_n(x) = Q_n(x) √w(x) / ‖Q_n √w‖ (Yap, Paramesran
//! and Ong's weighted Krawtchouk polynomials, IEEE T-IP 2003, eq. 9; Yap et al.'s weighted Hahn
//! polynomials, IEEE T-PAMI 2007). Σ_x w Q_m Q_n = 0 for m ≠ n makes the h̄_n orthonormal, so
//! their separable products are orthonormal images and white pixel noise stays white in the
//! moments, as with the DCT's rows.
//!
//! The norm is summed on the grid itself, not taken from the family's closed form, so a weight
//! known up to a constant is enough (its logarithm, shifted so that its largest value is 0, keeps
//! a binomial weight of N = 1024 inside f64); the families' tests check the sums against the
//! closed-form norms.

/// The rows h̄_n, n < rows, row-major (`rows` × n): `q` holds Q_n(x) row-major, `ln_w` the
/// weight's logarithm at each x up to a constant ([module doc](self)).
pub fn normalise(mut q: Vec<f64>, ln_w: &[f64]) -> Vec<f64> {
    let n = ln_w.len();
    assert!(n > 0 && q.len() % n == 0, "whole rows of the grid's size");
    let top = ln_w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sqrt_w: Vec<f64> = ln_w.iter().map(|l| (0.5 * (l - top)).exp()).collect();
    for row in q.chunks_mut(n) {
        row.iter_mut().zip(&sqrt_w).for_each(|(v, s)| *v *= s);
        let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(norm > 0.0 && norm.is_finite(), "a row of zero or non-finite norm");
        row.iter_mut().for_each(|v| *v /= norm);
    }
    q
}

/// ln C(a + x, x) for x = 0 … n − 1 and a real a > −1, by the ratio C(a + x + 1, x + 1) /
/// C(a + x, x) = (a + x + 1)/(x + 1) (no gamma function needed).
pub fn ln_binomial_up(a: f64, n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    let mut acc = 0.0;
    for x in 0..n {
        out.push(acc);
        acc += ((a + x as f64 + 1.0) / (x as f64 + 1.0)).ln();
    }
    out
}

/// The largest |⟨r_a, r_b⟩ − δ_ab| over the first `k` rows of size `n` (row-major): how far
/// a family's rows are from orthonormal (the families' tests bound it).
#[cfg(test)]
pub(crate) fn orthonormality_error(rows: &[f64], n: usize, k: usize) -> f64 {
    let mut worst = 0.0f64;
    for a in 0..k {
        for b in 0..=a {
            let dot: f64 = (0..n).map(|i| rows[a * n + i] * rows[b * n + i]).sum();
            worst = worst.max((dot - if a == b { 1.0 } else { 0.0 }).abs());
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ln C(a + x, x) against the binomial coefficients themselves (integer a) and against
    /// Γ's ratio for a = ½: C(x − ½, x) = (2x)! / (4^x x!²).
    #[test]
    fn the_log_binomials_are_the_binomials() {
        let l = ln_binomial_up(3.0, 8);
        for (x, v) in l.iter().enumerate() {
            let c = ((x + 1)..=(x + 3)).product::<usize>() as f64 / 6.0; // C(x + 3, 3)
            assert!((v.exp() - c).abs() < 1e-9 * c, "C({} , {x}) = {} vs {c}", x + 3, v.exp());
        }
        let h = ln_binomial_up(-0.5, 10);
        for (x, v) in h.iter().enumerate() {
            let f = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
            let c = f(2 * x) / (4f64.powi(x as i32) * f(x) * f(x));
            assert!((v.exp() - c).abs() < 1e-12, "x {x}: {} vs {c}", v.exp());
        }
    }
}
