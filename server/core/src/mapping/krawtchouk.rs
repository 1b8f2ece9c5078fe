//! The weighted Krawtchouk polynomials, orthonormal on the grid x = 0, 1, …, N (N + 1 points):
//! the 1-D basis of Krawtchouk moments (Yap, Paramesran and Ong, "Image analysis by Krawtchouk
//! moments", IEEE T-IP 12(11) 2003), discrete orthogonal moments whose parameter p ∈ (0, 1)
//! places the functions' centre at about x = N p: p = ½ looks at the middle of the region, and
//! the low orders see a band about √(N p (1 − p)) wide around it, more with the order. They are
//! local where the Tchebichef moments are global.
//!
//! The polynomials (Yap et al., eq. 2; Koekoek, Lesky and Swarttouw, "Hypergeometric orthogonal
//! polynomials", §9.11):
//!
//! K_n(x; p, N) = ₂F₁(−n, −x; −N; 1/p) = Σ_k (−n)_k (−x)_k / ((−N)_k k!) p^(−k),
//!
//! orthogonal under the binomial weight w(x) = C(N, x) pˣ (1 − p)^(N − x), with
//! Σ_x w K_n² = ((1 − p)/p)ⁿ / C(N, n). They follow from the three-term recurrence in n
//! (Yap et al., eq. 12, unweighted):
//!
//! p (N − n) K_{n+1}(x) = (N p − 2 n p + n − x) K_n(x) − n (1 − p) K_{n−1}(x),
//! K_0 = 1, K_1 = 1 − x / (N p),
//!
//! and the weighted ones K̄_n = K_n √(w / ρ_n) (eq. 9) are normalised on the grid
//! ([`super::weighted`]). As the DCT's rows they make a separable orthonormal feature in zigzag
//! order ([`super::dct::Dct::krawtchouk`]).

use super::weighted;

/// Rows K̄_0 … K̄_{rows−1} on `n` points (N = n − 1), row-major ([module doc](self)).
pub fn rows(n: usize, rows: usize, p: f64) -> Vec<f64> {
    assert!(rows <= n, "at most n polynomials on n points");
    assert!(p > 0.0 && p < 1.0, "p in (0, 1)");
    let nn = (n - 1) as f64;
    let mut k = vec![0.0; rows * n];
    for r in 0..rows {
        for i in 0..n {
            let x = i as f64;
            k[r * n + i] = match r {
                0 => 1.0,
                1 => 1.0 - x / (nn * p),
                _ => {
                    let m = (r - 1) as f64;
                    ((nn * p - 2.0 * m * p + m - x) * k[(r - 1) * n + i] - m * (1.0 - p) * k[(r - 2) * n + i])
                        / (p * (nn - m))
                }
            };
        }
    }
    // ln w(x) = ln C(N, x) + x ln p + (N − x) ln(1 − p), C(N, x + 1) = C(N, x) (N − x)/(x + 1).
    let mut ln_w = Vec::with_capacity(n);
    let mut ln_c = 0.0;
    for i in 0..n {
        let x = i as f64;
        ln_w.push(ln_c + x * p.ln() + (nn - x) * (1.0 - p).ln());
        ln_c += ((nn - x) / (x + 1.0)).ln();
    }
    weighted::normalise(k, &ln_w)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ₂F₁(−n, −x; −N; 1/p) summed term by term: the polynomials' definition, and the sum of
    /// its terms' magnitudes (the alternating sum's rounding is about 1e-16 of that).
    fn hypergeometric(n: usize, x: usize, big_n: usize, p: f64) -> (f64, f64) {
        let (mut term, mut sum, mut size) = (1.0f64, 1.0, 1.0);
        for k in 0..n.min(x) {
            let kf = k as f64;
            term *= (kf - n as f64) * (kf - x as f64) / ((kf - big_n as f64) * (kf + 1.0) * p);
            sum += term;
            size += term.abs();
        }
        (sum, size)
    }

    /// The rows are the definition ₂F₁ times √w, normalised: on 41 points for p = 0.5, 0.3 and
    /// 0.8, up to order 10, each against the hypergeometric sum weighted by the binomial
    /// weight and the closed-form norm ((1 − p)/p)ⁿ / C(N, n), not the grid's sum.
    #[test]
    fn the_rows_are_the_hypergeometric_definition_with_its_norm() {
        let n = 41;
        let big_n = n - 1;
        for p in [0.5, 0.3, 0.8] {
            let k = rows(n, 11, p);
            for r in 0..11 {
                let binom_n_r = (0..r).map(|j| (big_n - j) as f64 / (j + 1) as f64).product::<f64>();
                let rho = ((1.0 - p) / p).powi(r as i32) / binom_n_r;
                let mut c = 1.0; // C(N, x)
                for x in 0..n {
                    let w = c * p.powi(x as i32) * (1.0 - p).powi((big_n - x) as i32);
                    let ((f, size), scale) = (hypergeometric(r, x, big_n, p), (w / rho).sqrt());
                    let (want, got) = (f * scale, k[r * n + x]);
                    // Within the reference's own rounding (its terms reach 1e5 at order 9).
                    let tol = 1e-12 + 1e-14 * size * scale;
                    assert!((got - want).abs() < tol, "p {p}, K̄{r}({x}) = {got} vs {want} (±{tol:e})");
                    c *= (big_n - x) as f64 / (x + 1) as f64;
                }
            }
        }
    }

    /// Orthonormal on the grid up to order 24 on 512 points and order 40 on 101 (the recurrence
    /// keeps 1e-9 there), for a centred and two shifted p.
    #[test]
    fn the_rows_are_orthonormal() {
        for (n, order, p) in [(101, 40, 0.5), (512, 24, 0.5), (512, 24, 0.25), (1024, 16, 0.7)] {
            let worst = weighted::orthonormality_error(&rows(n, order, p), n, order);
            assert!(worst < 1e-9, "n {n} p {p}: off by {worst:e}");
        }
    }

    /// What Yap et al. show of the family (their fig. 1 and eq. 13): K̄_0 peaks at the binomial's
    /// mode ⌊(N + 1) p⌋, and p ↔ 1 − p mirrors the functions, K̄_n(N − x; 1 − p) = (−1)ⁿ K̄_n(x; p).
    #[test]
    fn p_places_the_functions_and_its_complement_mirrors_them() {
        let n = 200;
        for p in [0.2, 0.5, 0.65] {
            let k = rows(n, 6, p);
            let peak = (0..n).max_by(|&a, &b| k[a].total_cmp(&k[b])).unwrap();
            assert_eq!(peak, ((n as f64) * p).floor() as usize, "p {p}");
            let m = rows(n, 6, 1.0 - p);
            for r in 0..6 {
                let sign = if r % 2 == 0 { 1.0 } else { -1.0 };
                for x in 0..n {
                    let (a, b) = (m[r * n + (n - 1 - x)], sign * k[r * n + x]);
                    assert!((a - b).abs() < 1e-12, "p {p}, n {r}, x {x}: {a} vs {b}");
                }
            }
        }
    }
}
