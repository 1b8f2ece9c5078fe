//! Photometric moments (Bakthavatchalam, Tahri, Chaumette, "A direct dense visual servoing
//! approach using photometric moments", T-RO 2018; the features of Tahri and Chaumette, T-RO
//! 2005): the decoupled set for x, y, z and θz.
//!
//! The moments are m_pq = Σ w(x, y) x^p y^q I(x, y) over the region, (x, y) the pixel's
//! normalised coordinates, for p + q ≤ 2, with a radial weight that falls to e^−5 at the
//! region's inscribed circle, w = exp(−5 ρ⁴) (ρ the distance from the region's centre over
//! half its smaller side), of the paper's form, so that texture entering and leaving at the
//! border changes them little. Their interaction matrix is L_m = Φ L_I, the rows of Φ the
//! weighted monomials: the windowed sum's own derivative (the paper's closed form by Green's
//! theorem drops the border terms; this keeps them). From them, with a = m00, x_g = m10/a,
//! y_g = m01/a, μ20 = m20 − a x_g², μ02 = m02 − a y_g², μ11 = m11 − a x_g y_g:
//!
//! s = (x_n, y_n, a_n, α), a_n = Z* √(a*/a), x_n = a_n x_g, y_n = a_n y_g,
//! α = ½ atan2(2μ11, μ20 − μ02),
//!
//! and L_s = (∂s/∂m) L_m. The set does not observe θx and θy (the paper's two further
//! features, from third- and fifth-order invariants, are not built): the servo holds them.
//!
//! White pixel noise σ² gives cov(m) = σ² Φ Φᵀ and cov(s) = σ² D C Dᵀ (D = ∂s/∂m at the
//! desired moments, C = Φ Φᵀ); the servo whitens e and L_s by that covariance's Cholesky
//! factor (Gauss-Markov), so the precision bound is the pixel formula's, σ √diag(H⁻¹).

use crate::camera::CameraModel;
use crate::filters::Roi;
use nalgebra::{Matrix4, Matrix6, SMatrix};

/// Raw moments m00, m10, m01, m20, m11, m02, in that order.
pub const ORDERS: [(u32, u32); 6] = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)];

/// The weighted monomial basis over a region ([module doc](self)).
#[derive(Clone, Debug)]
pub struct Moments {
    n: usize,
    /// Φ, 6 × N row-major.
    basis: Vec<f32>,
    /// C = Φ Φᵀ.
    gram: Box<Matrix6<f64>>,
    /// Z*, the desired depth on the optical axis (1 under parallel projection).
    z_star: f64,
}

/// ∂s/∂m, 4 × 6.
pub type FeatureJacobian = SMatrix<f64, 4, 6>;

impl Moments {
    /// The basis of `cam`'s region `roi`, with Z* = `z_star`.
    pub fn new(cam: &CameraModel, roi: &Roi, z_star: f64) -> Self {
        let k = &cam.intrinsics;
        let (cols, rows) = (roi.x1 - roi.x0, roi.y1 - roi.y0);
        let n = rows * cols;
        let (cu, cv) = ((roi.x0 + roi.x1 - 1) as f64 / 2.0, (roi.y0 + roi.y1 - 1) as f64 / 2.0);
        let half = (rows.min(cols) as f64) / 2.0;
        let mut basis = vec![0f32; 6 * n];
        let mut idx = 0;
        for v in roi.y0..roi.y1 {
            let y = (v as f64 - k.v0) / k.py;
            for u in roi.x0..roi.x1 {
                let x = (u as f64 - k.u0) / k.px;
                let rho2 = ((u as f64 - cu).powi(2) + (v as f64 - cv).powi(2)) / (half * half);
                let w = (-5.0 * rho2 * rho2).exp();
                for (r, &(p, q)) in ORDERS.iter().enumerate() {
                    basis[r * n + idx] = (w * x.powi(p as i32) * y.powi(q as i32)) as f32;
                }
                idx += 1;
            }
        }
        let gram = Matrix6::from_fn(|a, b| {
            basis[a * n..(a + 1) * n].iter().zip(&basis[b * n..(b + 1) * n]).map(|(&x, &y)| x as f64 * y as f64).sum()
        });
        Moments { n, basis, gram: Box::new(gram), z_star }
    }

    /// Φ p over the region whose row `i` `row(i)` gives (`cols` wide), into `out` (6 long).
    pub fn project<'a>(&self, rows: usize, cols: usize, row: impl Fn(usize) -> &'a [f32], out: &mut [f64]) {
        assert_eq!(rows * cols, self.n, "the region the basis was built on");
        out.iter_mut().for_each(|o| *o = 0.0);
        for i in 0..rows {
            let r = row(i);
            for (c, o) in out.iter_mut().enumerate() {
                let b = &self.basis[c * self.n + i * cols..c * self.n + (i + 1) * cols];
                *o += super::dot(b, r);
            }
        }
    }

    /// s = (x_n, y_n, a_n, α) of moments `m` against the desired area `a_star`, and ∂s/∂m.
    pub fn features(&self, m: &[f64], a_star: f64) -> ([f64; 4], FeatureJacobian) {
        // A black image has no centroid: m00 kept positive so that nothing is NaN (its
        // features then carry no information and its bound says so).
        let [m00, m10, m01, m20, m11, m02] = [m[0].max(1e-300), m[1], m[2], m[3], m[4], m[5]];
        let (xg, yg) = (m10 / m00, m01 / m00);
        let an = self.z_star * (a_star / m00).sqrt();
        let d_an = [-an / (2.0 * m00), 0.0, 0.0, 0.0, 0.0, 0.0];
        let d_xg = [-xg / m00, 1.0 / m00, 0.0, 0.0, 0.0, 0.0];
        let d_yg = [-yg / m00, 0.0, 1.0 / m00, 0.0, 0.0, 0.0];
        let mu20 = m20 - m10 * m10 / m00;
        let mu02 = m02 - m01 * m01 / m00;
        let mu11 = m11 - m10 * m01 / m00;
        let d_mu20 = [(m10 / m00).powi(2), -2.0 * m10 / m00, 0.0, 1.0, 0.0, 0.0];
        let d_mu02 = [(m01 / m00).powi(2), 0.0, -2.0 * m01 / m00, 0.0, 0.0, 1.0];
        let d_mu11 = [m10 * m01 / (m00 * m00), -m01 / m00, -m10 / m00, 0.0, 1.0, 0.0];
        let (a, b) = (2.0 * mu11, mu20 - mu02);
        let alpha = 0.5 * a.atan2(b);
        let r2 = (a * a + b * b).max(1e-300);
        let mut d = FeatureJacobian::zeros();
        for j in 0..6 {
            d[(0, j)] = xg * d_an[j] + an * d_xg[j];
            d[(1, j)] = yg * d_an[j] + an * d_yg[j];
            d[(2, j)] = d_an[j];
            d[(3, j)] = 0.5 * (b * 2.0 * d_mu11[j] - a * (d_mu20[j] - d_mu02[j])) / r2;
        }
        ([an * xg, an * yg, an, alpha], d)
    }

    /// The whitening W = L⁻¹ of cov(s)/σ² = D C Dᵀ = L Lᵀ at the desired moments, so that
    /// W e has unit covariance per σ². Where the set is degenerate there (α is undefined on an
    /// image with no second-order anisotropy) a ridge of 1e-9 of the covariance's trace keeps
    /// the factor finite, and the bound on the axis shows how little is seen.
    pub fn whitening(&self, desired: &[f64]) -> Matrix4<f64> {
        let (_, d) = self.features(desired, desired[0]);
        let mut cov: Matrix4<f64> = d * *self.gram * d.transpose();
        let ridge = 1e-9 * cov.trace().max(1e-300);
        for i in 0..4 {
            cov[(i, i)] += ridge;
        }
        let l = cov
            .cholesky()
            .map(|c| c.l())
            .unwrap_or_else(|| Matrix4::from_diagonal(&cov.diagonal().map(|v| v.max(ridge).sqrt())));
        l.try_inverse().unwrap_or_else(Matrix4::identity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∂s/∂m against central differences of s over the moments (relative step 1e-6).
    #[test]
    fn the_feature_jacobian_matches_finite_differences() {
        let cam = crate::camera::CameraModel {
            projection: crate::camera::Projection::Perspective,
            intrinsics: crate::camera::Intrinsics { px: 800.0, py: 800.0, u0: 31.5, v0: 31.5 },
            width: 64,
            height: 64,
        };
        let mo = Moments::new(&cam, &Roi::inset(64, 64, 4), 0.5);
        let m = [1000.0, 3.0, -2.0, 0.9, 0.05, 0.7];
        let (_, d) = mo.features(&m, 1100.0);
        for j in 0..6 {
            let h = 1e-6 * m[j].abs().max(1e-3);
            let (mut p, mut q) = (m, m);
            p[j] += h;
            q[j] -= h;
            let (sp, _) = mo.features(&p, 1100.0);
            let (sq, _) = mo.features(&q, 1100.0);
            for i in 0..4 {
                let fd = (sp[i] - sq[i]) / (2.0 * h);
                assert!((fd - d[(i, j)]).abs() <= 1e-6 * fd.abs().max(1e-6), "∂s{i}/∂m{j}: {fd} vs {}", d[(i, j)]);
            }
        }
    }
}
