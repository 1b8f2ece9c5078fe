//! The discrete Tchebichef polynomials, orthonormal on the grid x = 0, 1, …, N − 1: the 1-D basis
//! of Tchebichef moments (Mukundan, Ong and Lee, "Image analysis by Tchebichef moments", IEEE
//! T-IP 2001), a discrete orthogonal moment family that needs no coordinate normalisation and
//! no numerical quadrature: its moments are exact sums over the pixels.
//!
//! The orthonormal polynomials t_p follow from the recurrence in p (Mukundan et al., eq. 14-17,
//! in its normalised form):
//!
//! t_0(x) = 1/√N,  t_1(x) = (2x + 1 − N) √(3 / (N (N² − 1))),
//! t_p(x) = (α₁ x + α₂) t_{p−1}(x) + α₃ t_{p−2}(x), with
//! α₁ = (2/p) √((4p² − 1) / (N² − p²)),  α₂ = ((1 − N)/p) √((4p² − 1) / (N² − p²)),
//! α₃ = ((1 − p)/p) √((2p + 1)/(2p − 3)) √((N² − (p − 1)²) / (N² − p²)).
//!
//! As the DCT's rows, they are an orthonormal basis of the grid's functions, so the feature of
//! the first k products t_p(i) t_q(j) in zigzag order ([`super::dct::Dct::tchebichef`]) has
//! orthonormal rows and white pixel noise stays white in it. The recurrence in p is stable for
//! the low orders a feature takes (the tests check orthonormality to 1e-9 up to order 40 on
//! 1024 points).

/// Rows t_0 … t_{rows−1} of size `n`, row-major (`rows` × n) ([module doc](self)).
pub fn rows(n: usize, rows: usize) -> Vec<f64> {
    assert!(rows <= n, "at most n polynomials on n points");
    let nf = n as f64;
    let mut t = vec![0.0; rows * n];
    for p in 0..rows {
        for i in 0..n {
            let x = i as f64;
            t[p * n + i] = match p {
                0 => 1.0 / nf.sqrt(),
                1 => (2.0 * x + 1.0 - nf) * (3.0 / (nf * (nf * nf - 1.0))).sqrt(),
                _ => {
                    let pf = p as f64;
                    let r = ((4.0 * pf * pf - 1.0) / (nf * nf - pf * pf)).sqrt();
                    let (a1, a2) = (2.0 / pf * r, (1.0 - nf) / pf * r);
                    let a3 = (1.0 - pf) / pf
                        * ((2.0 * pf + 1.0) / (2.0 * pf - 3.0)).sqrt()
                        * ((nf * nf - (pf - 1.0).powi(2)) / (nf * nf - pf * pf)).sqrt();
                    (a1 * x + a2) * t[(p - 1) * n + i] + a3 * t[(p - 2) * n + i]
                }
            };
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows are orthonormal on the grid, for odd and even sizes and up to order 40 on 1024
    /// points (the recurrence's error does not grow past 1e-9 there).
    #[test]
    fn the_polynomials_are_orthonormal() {
        for (n, k) in [(5, 5), (64, 20), (501, 32), (1024, 40)] {
            let worst = super::super::weighted::orthonormality_error(&rows(n, k), n, k);
            assert!(worst < 1e-9, "n {n}: off by {worst:e}");
        }
    }

    /// t_p is a polynomial of degree p: the first three against their closed forms, normalised
    /// here by brute force (t_2 ∝ 6x² − 6(N − 1)x + (N − 1)(N − 2), the discrete Chebyshev
    /// polynomial of Abramowitz and Stegun 22.17), each with a positive leading coefficient.
    #[test]
    fn the_first_polynomials_are_the_closed_forms() {
        let n = 37;
        let t = rows(n, 3);
        let nf = n as f64;
        let closed: [Box<dyn Fn(f64) -> f64>; 3] = [
            Box::new(|_| 1.0),
            Box::new(|x| 2.0 * x + 1.0 - nf),
            Box::new(|x| 6.0 * x * x - 6.0 * (nf - 1.0) * x + (nf - 1.0) * (nf - 2.0)),
        ];
        for (p, f) in closed.iter().enumerate() {
            let norm = (0..n).map(|i| f(i as f64).powi(2)).sum::<f64>().sqrt();
            for i in 0..n {
                let want = f(i as f64) / norm;
                assert!((t[p * n + i] - want).abs() < 1e-12, "t{p}({i}) = {} vs {want}", t[p * n + i]);
            }
        }
    }
}
