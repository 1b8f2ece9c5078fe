//! The discrete cosine transform's lowest frequencies as a feature (ViSP's `vpLuminanceDCT`,
//! lagadic/visp PR #1359).
//!
//! Over an H × W region the orthonormal DCT-II matrix of size n is
//! D_n[0][i] = 1/√n, D_n[u][i] = √(2/n) cos((2i + 1) u π / (2n)) for u ≥ 1, and the image's
//! coefficients are C = D_H P D_Wᵀ, C[u][v] = Σ_i Σ_j D_H[u][i] P[i][j] D_W[v][j] (u the
//! vertical frequency, v the horizontal). The feature is the first k coefficients in zigzag
//! order (JPEG's: (0,0), (0,1), (1,0), (2,0), (1,1), (0,2), (0,3), ...), DC included, as ViSP
//! takes them. Every basis image D_H[u] ⊗ D_W[v] has unit norm and they are orthogonal, so
//! white pixel noise of variance σ² gives each coefficient variance σ².
//!
//! The same separable form with the discrete Tchebichef polynomials for D ([`super::tchebichef`],
//! [`Dct::tchebichef`]) gives Tchebichef moments, and with the weighted Krawtchouk or Hahn
//! polynomials ([`Dct::krawtchouk`], [`Dct::hahn`]) their moments: the same zigzag, the same two
//! passes.
//!
//! Only the rows of D_H and D_W the k coefficients use are stored, and the transform is done
//! in two passes: T[u][j] = Σ_i D_H[u][i] P[i][j] for the U rows used (one pass over the
//! pixels, U multiply-adds each), then C[u][v] = Σ_j T[u][j] D_W[v][j].

/// The orthonormal DCT-II row `u` of size `n` ([module doc](self)) at index `i`.
pub fn dct_basis(n: usize, u: usize, i: usize) -> f64 {
    let n_f = n as f64;
    if u == 0 {
        1.0 / n_f.sqrt()
    } else {
        (2.0 / n_f).sqrt() * ((2 * i + 1) as f64 * u as f64 * std::f64::consts::PI / (2.0 * n_f)).cos()
    }
}

/// The first `k` (row, column) frequency pairs of an `h` × `w` transform in zigzag order: along
/// anti-diagonals d = u + v, the odd ones from the top row down, the even ones from the left
/// column up, entries outside the region skipped (JPEG's order on 8 × 8; ViSP's on the first
/// min(h, w) diagonals).
pub fn zigzag(h: usize, w: usize, k: usize) -> Vec<(usize, usize)> {
    assert!(k <= h * w, "more coefficients than pixels");
    let mut out = Vec::with_capacity(k);
    let mut d = 0;
    while out.len() < k {
        for step in 0..=d {
            let u = if d % 2 == 1 { step } else { d - step };
            let v = d - u;
            if u < h && v < w && out.len() < k {
                out.push((u, v));
            }
        }
        d += 1;
    }
    out
}

/// The DCT feature of an `h` × `w` region, or its Tchebichef counterpart ([module doc](self)).
#[derive(Clone, Debug)]
pub struct Dct {
    h: usize,
    w: usize,
    /// The zigzag pairs (u, v) of the k coefficients.
    pairs: Vec<(usize, usize)>,
    /// D_H[u][i] for u < `rows_used`, row-major (`rows_used` × h).
    dh: Vec<f64>,
    /// D_W[v][j] for v < `cols_used`, row-major (`cols_used` × w).
    dw: Vec<f64>,
    rows_used: usize,
    /// T = D_H[..U] P, U × w: the first pass's result.
    t: Vec<f64>,
}

impl Dct {
    /// The first `k` DCT coefficients of an `h` × `w` region (1 ≤ k ≤ h w).
    pub fn new(h: usize, w: usize, k: usize) -> Self {
        Self::with_rows(h, w, k, |n, rows| (0..rows).flat_map(|u| (0..n).map(move |i| dct_basis(n, u, i))).collect())
    }

    /// The first `k` Tchebichef moments of an `h` × `w` region, t_u(i) t_v(j) in zigzag order
    /// ([`super::tchebichef`]).
    pub fn tchebichef(h: usize, w: usize, k: usize) -> Self {
        Self::with_rows(h, w, k, super::tchebichef::rows)
    }

    /// The first `k` Krawtchouk moments of an `h` × `w` region, K̄_u(i; p) K̄_v(j; p) in zigzag
    /// order ([`super::krawtchouk`]; the same p on both axes centres them alike).
    pub fn krawtchouk(h: usize, w: usize, k: usize, p: f64) -> Self {
        Self::with_rows(h, w, k, |n, rows| super::krawtchouk::rows(n, rows, p))
    }

    /// The first `k` Hahn moments of an `h` × `w` region, h̄_u(i; α, β) h̄_v(j; α, β) in zigzag
    /// order ([`super::hahn`]).
    pub fn hahn(h: usize, w: usize, k: usize, alpha: f64, beta: f64) -> Self {
        Self::with_rows(h, w, k, |n, rows| super::hahn::rows(n, rows, alpha, beta))
    }

    /// The first `k` products of an orthonormal 1-D basis whose first `rows` rows of size `n`
    /// `basis(n, rows)` gives (row-major).
    fn with_rows(h: usize, w: usize, k: usize, basis: impl Fn(usize, usize) -> Vec<f64>) -> Self {
        assert!(k >= 1, "at least one coefficient");
        let pairs = zigzag(h, w, k);
        let rows_used = pairs.iter().map(|p| p.0).max().unwrap_or(0) + 1;
        let cols_used = pairs.iter().map(|p| p.1).max().unwrap_or(0) + 1;
        let (dh, dw) = (basis(h, rows_used), basis(w, cols_used));
        Dct { h, w, pairs, dh, dw, rows_used, t: vec![0.0; rows_used * w] }
    }

    pub fn size(&self) -> usize {
        self.pairs.len()
    }

    /// The coefficients' (u, v) pairs, in the feature's order.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// The k coefficients of the region whose row `i` (of `h`, each `w` long) `row(i)` gives,
    /// into `out` (k long).
    pub fn project<'a>(&mut self, row: impl Fn(usize) -> &'a [f32], out: &mut [f64]) {
        assert_eq!(out.len(), self.pairs.len(), "one output per coefficient");
        let (h, w, ur) = (self.h, self.w, self.rows_used);
        self.t.iter_mut().for_each(|t| *t = 0.0);
        for i in 0..h {
            let r = row(i);
            debug_assert_eq!(r.len(), w);
            for u in 0..ur {
                let c = self.dh[u * h + i];
                let t = &mut self.t[u * w..(u + 1) * w];
                for (t, &p) in t.iter_mut().zip(r) {
                    *t += c * p as f64;
                }
            }
        }
        for (o, &(u, v)) in out.iter_mut().zip(&self.pairs) {
            let t = &self.t[u * w..(u + 1) * w];
            let d = &self.dw[v * w..(v + 1) * w];
            *o = t.iter().zip(d).map(|(a, b)| a * b).sum();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The zigzag's first 36 entries are JPEG's standard scan order of an 8 × 8 block (ITU-T
    /// T.81, figure 5: indices row·8 + column), on a region larger than 8 × 8 and not square.
    #[test]
    fn zigzag_is_jpegs_scan_order() {
        const JPEG: [usize; 36] = [
            0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20, 13, 6, 7,
            14, 21, 28, 35, 42, 49, 56,
        ];
        let z = zigzag(240, 320, 36);
        let idx: Vec<usize> = z.iter().map(|&(u, v)| u * 8 + v).collect();
        assert_eq!(idx, JPEG);
        // On an 8 × 8 block the whole scan is a permutation ending at (7, 7).
        let full = zigzag(8, 8, 64);
        let mut seen: Vec<usize> = full.iter().map(|&(u, v)| u * 8 + v).collect();
        assert_eq!(*full.last().unwrap(), (7, 7));
        seen.sort();
        assert_eq!(seen, (0..64).collect::<Vec<_>>());
    }

    /// The transform against its definition summed directly (the double sum over pixels of
    /// D_H[u][i] D_W[v][j] P[i][j]), and Parseval: all h w coefficients of a region keep its
    /// energy (the basis is orthonormal).
    #[test]
    fn coefficients_match_the_double_sum_and_keep_the_energy() {
        let (h, w) = (12, 10);
        let pix: Vec<f32> = (0..h * w).map(|p| ((p * 37 % 101) as f32) * 0.7 - 20.0).collect();
        let mut dct = Dct::new(h, w, h * w);
        let mut c = vec![0.0; h * w];
        dct.project(|i| &pix[i * w..(i + 1) * w], &mut c);
        for (k, &(u, v)) in dct.pairs().iter().enumerate().take(20) {
            let mut direct = 0.0;
            for i in 0..h {
                for j in 0..w {
                    direct += dct_basis(h, u, i) * dct_basis(w, v, j) * pix[i * w + j] as f64;
                }
            }
            assert!((c[k] - direct).abs() < 1e-9, "coefficient ({u}, {v}): {} vs {direct}", c[k]);
        }
        let energy: f64 = pix.iter().map(|&p| (p as f64).powi(2)).sum();
        let kept: f64 = c.iter().map(|x| x * x).sum();
        assert!((kept - energy).abs() < 1e-9 * energy, "Parseval: {kept} vs {energy}");
    }

    /// A cosine pattern at frequency (u, v) has one nonzero coefficient, at (u, v), of value
    /// √(h w / 4) times its amplitude (closed form of the orthonormal basis).
    #[test]
    fn a_cosine_pattern_is_one_coefficient() {
        let (h, w, u, v) = (16, 24, 2, 3);
        let pix: Vec<f32> = (0..h * w)
            .map(|p| {
                let (i, j) = (p / w, p % w);
                let a = ((2 * i + 1) as f64 * u as f64 * std::f64::consts::PI / (2.0 * h as f64)).cos();
                let b = ((2 * j + 1) as f64 * v as f64 * std::f64::consts::PI / (2.0 * w as f64)).cos();
                (5.0 * a * b) as f32
            })
            .collect();
        let mut dct = Dct::new(h, w, 40);
        let mut c = vec![0.0; 40];
        dct.project(|i| &pix[i * w..(i + 1) * w], &mut c);
        let at = dct.pairs().iter().position(|&p| p == (u, v)).unwrap();
        let want = 5.0 * ((h * w) as f64 / 4.0).sqrt();
        for (k, &x) in c.iter().enumerate() {
            let expect = if k == at { want } else { 0.0 };
            assert!((x - expect).abs() < 1e-4, "coefficient {k} {:?}: {x}, expected {expect}", dct.pairs()[k]);
        }
    }
}
