//! Principal components of images around the desired pose as a feature (ViSP's
//! `vpLuminancePCA`, lagadic/visp PR #1359; Marchand, "Subspace-based direct visual
//! servoing", RA-L 2019).
//!
//! From M training images x_m (the region's N pixels each, M ≤ N) with mean μ, the basis is
//! the first k left singular vectors of the centred N × M matrix X = [x_1 − μ, …, x_M − μ],
//! and the feature is s = Φ (x − μ), Φ = [u_1 … u_k]ᵀ (k × N, orthonormal rows). ViSP takes
//! the SVD of X; here the same vectors come from the M × M Gram matrix (the snapshot method):
//! XᵀX v_i = λ_i v_i, u_i = X v_i / √λ_i, λ_i the squared singular values, in descending
//! order. The explained variance of component i is λ_i / Σ λ (ViSP's
//! `getExplainedVariance`). Each u_i is fixed up to its sign; the servo only ever compares
//! s with s* under one basis.

use nalgebra::{DMatrix, SymmetricEigen};

/// Why a basis cannot be learned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PcaError {
    #[error("{images} training images cannot give {components} components (at most one fewer than the images)")]
    TooFewImages { images: usize, components: usize },
    #[error("training image {index} has {got} pixels, the first has {want}")]
    SizeMismatch { index: usize, got: usize, want: usize },
    #[error("the training images vary in only {rank} directions; {components} components asked")]
    Degenerate { rank: usize, components: usize },
}

/// A learned basis ([module doc](self)).
#[derive(Clone, Debug)]
pub struct Pca {
    n: usize,
    /// Φ, k × N row-major.
    basis: Vec<f32>,
    /// Φ μ: subtracted from Φ x so that s = Φ (x − μ).
    basis_mean: Vec<f64>,
    explained: Vec<f64>,
}

impl Pca {
    /// Learns `k` components from `images` (each the region's pixels in row order).
    pub fn learn(images: &[Vec<f32>], k: usize) -> Result<Pca, PcaError> {
        let m = images.len();
        if k == 0 || k + 1 > m {
            return Err(PcaError::TooFewImages { images: m, components: k });
        }
        let n = images[0].len();
        if let Some((index, im)) = images.iter().enumerate().find(|(_, im)| im.len() != n) {
            return Err(PcaError::SizeMismatch { index, got: im.len(), want: n });
        }
        let mut mean = vec![0f64; n];
        for im in images {
            for (a, &p) in mean.iter_mut().zip(im) {
                *a += p as f64;
            }
        }
        mean.iter_mut().for_each(|a| *a /= m as f64);
        let centred: Vec<Vec<f32>> =
            images.iter().map(|im| im.iter().zip(&mean).map(|(&p, &mu)| (p as f64 - mu) as f32).collect()).collect();
        // The Gram matrix XᵀX, summed in f64.
        let mut gram = DMatrix::<f64>::zeros(m, m);
        for a in 0..m {
            for b in a..m {
                let dot: f64 = centred[a].iter().zip(&centred[b]).map(|(&x, &y)| x as f64 * y as f64).sum();
                gram[(a, b)] = dot;
                gram[(b, a)] = dot;
            }
        }
        let eig = SymmetricEigen::new(gram);
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let total: f64 = eig.eigenvalues.iter().map(|l| l.max(0.0)).sum();
        let largest = eig.eigenvalues[order[0]].max(0.0);
        let rank = order.iter().filter(|&&i| eig.eigenvalues[i] > 1e-9 * largest.max(1e-300)).count();
        if rank < k || total <= 0.0 {
            return Err(PcaError::Degenerate { rank, components: k });
        }
        let mut basis = vec![0f32; k * n];
        let mut explained = Vec::with_capacity(k);
        for (c, &i) in order.iter().take(k).enumerate() {
            let lambda = eig.eigenvalues[i];
            let v = eig.eigenvectors.column(i);
            let mut u = vec![0f64; n];
            for (mi, im) in centred.iter().enumerate() {
                let w = v[mi];
                for (a, &x) in u.iter_mut().zip(im) {
                    *a += w * x as f64;
                }
            }
            let s = lambda.sqrt();
            for (dst, a) in basis[c * n..(c + 1) * n].iter_mut().zip(&u) {
                *dst = (a / s) as f32;
            }
            explained.push(lambda / total);
        }
        let basis_mean =
            (0..k).map(|c| basis[c * n..(c + 1) * n].iter().zip(&mean).map(|(&b, &mu)| b as f64 * mu).sum()).collect();
        Ok(Pca { n, basis, basis_mean, explained })
    }

    pub fn size(&self) -> usize {
        self.explained.len()
    }

    /// Each component's share of the training images' variance, λ_i / Σ λ.
    pub fn explained_variance(&self) -> &[f64] {
        &self.explained
    }

    /// Row `c` of Φ.
    pub fn component(&self, c: usize) -> &[f32] {
        &self.basis[c * self.n..(c + 1) * self.n]
    }

    /// Φ p for the region whose row `i` `row(i)` gives (`rows` rows of `cols`), minus Φ μ when
    /// `centred` (an image; a plane of L_I is not).
    pub fn project<'a>(
        &self,
        rows: usize,
        cols: usize,
        row: impl Fn(usize) -> &'a [f32],
        centred: bool,
        out: &mut [f64],
    ) {
        assert_eq!(rows * cols, self.n, "the region the basis was learned on");
        assert_eq!(out.len(), self.size(), "one output per component");
        out.iter_mut().for_each(|o| *o = 0.0);
        for i in 0..rows {
            let r = row(i);
            for (c, o) in out.iter_mut().enumerate() {
                let b = &self.basis[c * self.n + i * cols..c * self.n + (i + 1) * cols];
                *o += super::dot(b, r);
            }
        }
        if centred {
            for (o, bm) in out.iter_mut().zip(&self.basis_mean) {
                *o -= bm;
            }
        }
    }
}

/// One input of [`Pca::project_all`]: a region `rows` × `cols` of `data` starting at
/// (`x0`, `y0`) with row stride `stride`, centred (an image) or not (a plane of L_I).
#[derive(Clone, Copy)]
pub struct Source<'a> {
    pub data: &'a [f32],
    pub stride: usize,
    pub x0: usize,
    pub y0: usize,
    pub centred: bool,
}

impl Pca {
    /// Φ of every source in one pass over the basis, into `out` (k values per source, in the
    /// sources' order): the basis (k N floats, tens of MB) is read once per iteration, not once
    /// per source, which is what bounds the projection's time.
    pub fn project_all(&self, rows: usize, cols: usize, sources: &[Source], out: &mut [f64]) {
        let k = self.size();
        assert_eq!(rows * cols, self.n, "the region the basis was learned on");
        assert_eq!(out.len(), k * sources.len(), "k outputs per source");
        out.iter_mut().for_each(|o| *o = 0.0);
        for i in 0..rows {
            for c in 0..k {
                let b = &self.basis[c * self.n + i * cols..c * self.n + (i + 1) * cols];
                for (si, src) in sources.iter().enumerate() {
                    let start = (src.y0 + i) * src.stride + src.x0;
                    out[si * k + c] += super::dot(b, &src.data[start..start + cols]);
                }
            }
        }
        for (si, src) in sources.iter().enumerate() {
            if src.centred {
                for (o, bm) in out[si * k..(si + 1) * k].iter_mut().zip(&self.basis_mean) {
                    *o -= bm;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Images built as μ + a₁ e₁ + a₂ e₂ (two orthogonal patterns with uncorrelated coefficients
    /// of variance 9 : 1): the two components span the patterns, the first the larger, the explained
    /// variance splits about 9 : 1, and Φ has orthonormal rows; the projection of a training
    /// image recovers its coefficients up to the components' signs.
    #[test]
    fn recovers_the_generating_patterns() {
        let n = 64;
        let e1: Vec<f64> = (0..n).map(|p| if p < 32 { 1.0 } else { -1.0 } / 8.0).collect();
        let e2: Vec<f64> = (0..n).map(|p| if p % 2 == 0 { 1.0 } else { -1.0 } / 8.0).collect();
        let mut images = Vec::new();
        let mut coeffs = Vec::new();
        for m in 0..40 {
            // Uncorrelated over the 40 images, mean zero, variances 4.5 and 0.5.
            let t = 2.0 * std::f64::consts::PI * m as f64 / 40.0;
            let (a1, a2) = (3.0 * t.cos(), t.sin());
            coeffs.push((a1, a2));
            images.push((0..n).map(|p| (100.0 + a1 * e1[p] + a2 * e2[p]) as f32).collect::<Vec<f32>>());
        }
        let pca = Pca::learn(&images, 2).unwrap();
        let ev = pca.explained_variance();
        assert!(ev[0] > ev[1] && (ev[0] + ev[1] - 1.0).abs() < 1e-6, "explained {ev:?}");
        for c in 0..2 {
            for d in 0..2 {
                let dot: f64 = pca.component(c).iter().zip(pca.component(d)).map(|(&a, &b)| a as f64 * b as f64).sum();
                assert!((dot - if c == d { 1.0 } else { 0.0 }).abs() < 1e-5, "Φ Φᵀ[{c}][{d}] = {dot}");
            }
        }
        let along = |c: usize, e: &[f64]| pca.component(c).iter().zip(e).map(|(&a, &b)| a as f64 * b).sum::<f64>();
        assert!((along(0, &e1).abs() - 1.0).abs() < 1e-4 && (along(1, &e2).abs() - 1.0).abs() < 1e-4);
        let mut s = vec![0.0; 2];
        pca.project(8, 8, |i| &images[5][i * 8..(i + 1) * 8], true, &mut s);
        assert!((s[0].abs() - coeffs[5].0.abs()).abs() < 1e-3, "s {s:?} vs {:?}", coeffs[5]);
        assert!((s[1].abs() - coeffs[5].1.abs()).abs() < 1e-3, "s {s:?} vs {:?}", coeffs[5]);
    }

    /// One pass over the basis for several sources gives what each projection alone gives.
    #[test]
    fn projecting_all_at_once_is_projecting_each() {
        let images: Vec<Vec<f32>> =
            (0..12).map(|m| (0..48).map(|p| ((p * (m + 3) * 7919) % 101) as f32).collect()).collect();
        let pca = Pca::learn(&images, 5).unwrap();
        let (a, b) = (&images[2], &images[7]);
        let mut all = vec![0.0; 10];
        let sa = Source { data: a, stride: 8, x0: 0, y0: 0, centred: true };
        let sb = Source { data: b, stride: 8, x0: 0, y0: 0, centred: false };
        pca.project_all(6, 8, &[sa, sb], &mut all);
        let (mut pa, mut pb) = (vec![0.0; 5], vec![0.0; 5]);
        pca.project(6, 8, |i| &a[i * 8..(i + 1) * 8], true, &mut pa);
        pca.project(6, 8, |i| &b[i * 8..(i + 1) * 8], false, &mut pb);
        for (x, y) in all.iter().zip(pa.iter().chain(&pb)) {
            assert!((x - y).abs() < 1e-6 * y.abs().max(1.0), "{all:?} vs {pa:?} {pb:?}");
        }
    }

    #[test]
    fn refuses_too_few_or_mismatched_images() {
        let im = vec![vec![1f32; 16], vec![2f32; 16]];
        assert_eq!(Pca::learn(&im, 2).unwrap_err(), PcaError::TooFewImages { images: 2, components: 2 });
        let bad = vec![vec![1f32; 16], vec![2f32; 15], vec![0f32; 16]];
        assert_eq!(Pca::learn(&bad, 1).unwrap_err(), PcaError::SizeMismatch { index: 1, got: 15, want: 16 });
    }
}
