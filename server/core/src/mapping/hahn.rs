//! The weighted Hahn polynomials, orthonormal on the grid x = 0, 1, …, N (N + 1 points): the 1-D
//! basis of Hahn moments (Zhou, Shu, Zhu, Toumoulin and Luo, "Image analysis by discrete
//! orthogonal Hahn moments", Pattern Recognition Letters 26, 2005; Yap, Paramesran and Ong,
//! "Image analysis using Hahn moments", IEEE T-PAMI 29(11), 2007). Their parameters α, β > −1
//! shape the weight w(x) = C(α + x, x) C(β + N − x, N − x), about x^α (N − x)^β: α = β = 0 is
//! the uniform weight and gives the Tchebichef polynomials; α = β > 0 a window over the whole
//! region that falls to zero at its edges (so the pixels that enter and leave the region as the
//! image moves weigh little); α ≠ β moves its centre. They span the Tchebichef moments' global
//! view and the Krawtchouk moments' local one.
//!
//! The polynomials (Koekoek, Lesky and Swarttouw, "Hypergeometric orthogonal polynomials", §9.5):
//!
//! Q_n(x; α, β, N) = ₃F₂(−n, n + α + β + 1, −x; α + 1, −N; 1),
//!
//! with the three-term recurrence (9.5.3)
//!
//! −x Q_n = A_n Q_{n+1} − (A_n + C_n) Q_n + C_n Q_{n−1},
//! A_n = (n + α + β + 1)(n + α + 1)(N − n) / ((2n + α + β + 1)(2n + α + β + 2)),
//! C_n = n (n + α + β + N + 1)(n + β) / ((2n + α + β)(2n + α + β + 1)),
//!
//! Q_0 = 1, and the weighted ones h̄_n = Q_n √(w / d_n²) normalised on the grid
//! ([`super::weighted`]); the tests check the grid's norms against the closed form (9.5.2). As
//! the DCT's rows they make a separable orthonormal feature in zigzag order
//! ([`super::dct::Dct::hahn`]).

use super::weighted;

/// Rows h̄_0 … h̄_{rows−1} on `n` points (N = n − 1), row-major ([module doc](self)).
pub fn rows(n: usize, rows: usize, alpha: f64, beta: f64) -> Vec<f64> {
    assert!(rows <= n, "at most n polynomials on n points");
    assert!(alpha > -1.0 && beta > -1.0, "α, β > −1");
    let nn = (n - 1) as f64;
    let (a, b) = (alpha, beta);
    let mut q = vec![0.0; rows * n];
    for r in 0..rows {
        if r == 0 {
            q[..n].iter_mut().for_each(|v| *v = 1.0);
            continue;
        }
        let m = (r - 1) as f64;
        let an = (m + a + b + 1.0) * (m + a + 1.0) * (nn - m) / ((2.0 * m + a + b + 1.0) * (2.0 * m + a + b + 2.0));
        // C_0 multiplies Q_{−1}: 0 (its formula is 0/0 when α + β = 0).
        let cn = if r == 1 {
            0.0
        } else {
            m * (m + a + b + nn + 1.0) * (m + b) / ((2.0 * m + a + b) * (2.0 * m + a + b + 1.0))
        };
        for i in 0..n {
            let x = i as f64;
            let prev2 = if r >= 2 { q[(r - 2) * n + i] } else { 0.0 };
            q[r * n + i] = ((an + cn - x) * q[(r - 1) * n + i] - cn * prev2) / an;
        }
    }
    let (up_a, up_b) = (weighted::ln_binomial_up(a, n), weighted::ln_binomial_up(b, n));
    let ln_w: Vec<f64> = (0..n).map(|x| up_a[x] + up_b[n - 1 - x]).collect();
    weighted::normalise(q, &ln_w)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ₃F₂(−n, n + α + β + 1, −x; α + 1, −N; 1) summed term by term: the definition.
    fn hypergeometric(n: usize, x: usize, big_n: usize, a: f64, b: f64) -> f64 {
        let (mut term, mut sum) = (1.0, 1.0);
        for k in 0..n.min(x) {
            let kf = k as f64;
            term *= (kf - n as f64) * (kf + n as f64 + a + b + 1.0) * (kf - x as f64)
                / ((kf + a + 1.0) * (kf - big_n as f64) * (kf + 1.0));
            sum += term;
        }
        sum
    }

    /// (c)_n, the rising factorial.
    fn rising(c: f64, n: usize) -> f64 {
        (0..n).map(|j| c + j as f64).product()
    }

    /// The rows are the definition ₃F₂ times √w, with the closed-form norm: Koekoek et al.'s
    /// (9.5.2) as a ratio to n = 0, d_n²/d_0² = (α+β+N+2)_n (β+1)_n (α+β+1) /
    /// ((α+β+1)_n (α+1)_n (2n+α+β+1) C(N, n)); on 31 points, up to order 9, for a uniform, a
    /// centred and a shifted weight.
    #[test]
    fn the_rows_are_the_hypergeometric_definition_with_its_norm() {
        let n = 31;
        let big_n = n - 1;
        for (a, b) in [(0.0, 0.0), (4.0, 4.0), (6.5, 1.5)] {
            let h = rows(n, 10, a, b);
            let w = |x: usize| {
                let c = |s: f64, k: usize| rising(s + 1.0, k) / rising(1.0, k); // C(s + k, k)
                c(a, x) * c(b, big_n - x)
            };
            let total: f64 = (0..n).map(w).sum(); // d_0², Q_0 = 1
            for r in 0..10 {
                let binom = (0..r).map(|j| (big_n - j) as f64 / (j + 1) as f64).product::<f64>();
                let ratio = rising(a + b + big_n as f64 + 2.0, r) * rising(b + 1.0, r) * (a + b + 1.0)
                    / (rising(a + b + 1.0, r) * rising(a + 1.0, r) * (2.0 * r as f64 + a + b + 1.0) * binom);
                let d2 = total * ratio;
                for x in 0..n {
                    let want = hypergeometric(r, x, big_n, a, b) * (w(x) / d2).sqrt();
                    let got = h[r * n + x];
                    assert!((got - want).abs() < 1e-10, "α {a} β {b}: h̄{r}({x}) = {got} vs {want}");
                }
            }
        }
    }

    /// Orthonormal on the grid up to order 24 on 512 points, order 16 on 1024.
    #[test]
    fn the_rows_are_orthonormal() {
        for (n, order, a, b) in [(512, 24, 0.0, 0.0), (512, 24, 4.0, 4.0), (512, 24, 20.0, 5.0), (1024, 16, 4.0, 4.0)] {
            let worst = weighted::orthonormality_error(&rows(n, order, a, b), n, order);
            assert!(worst < 1e-9, "n {n} α {a} β {b}: off by {worst:e}");
        }
    }

    /// α = β = 0 is the Tchebichef family ([`super::super::tchebichef`], its own recurrence):
    /// h̄_n = (−1)ⁿ t_n (Q_n's leading coefficient has the sign (−1)ⁿ). And α ↔ β mirrors the
    /// functions, h̄_n(N − x; β, α) = (−1)ⁿ h̄_n(x; α, β) (Yap et al. 2007).
    #[test]
    fn the_uniform_weight_is_tchebichef_and_swapping_the_parameters_mirrors() {
        let n = 300;
        let (h, t) = (rows(n, 12, 0.0, 0.0), super::super::tchebichef::rows(n, 12));
        for r in 0..12 {
            let sign = if r % 2 == 0 { 1.0 } else { -1.0 };
            for x in 0..n {
                assert!((h[r * n + x] - sign * t[r * n + x]).abs() < 1e-10, "n {r}, x {x}");
            }
        }
        let (f, g) = (rows(n, 8, 9.0, 2.0), rows(n, 8, 2.0, 9.0));
        for r in 0..8 {
            let sign = if r % 2 == 0 { 1.0 } else { -1.0 };
            for x in 0..n {
                assert!((g[r * n + (n - 1 - x)] - sign * f[r * n + x]).abs() < 1e-12, "n {r}, x {x}");
            }
        }
    }
}
