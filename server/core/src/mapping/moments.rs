//! Photometric moments (Bakthavatchalam, Tahri, Chaumette, "A direct dense visual servoing
//! approach using photometric moments", T-RO 2018; the features of Tahri and Chaumette, T-RO
//! 2005): the decoupled set for all six axes.
//!
//! The moments are m_pq = Σ w(x, y) x^p y^q I(x, y) over the region, (x, y) the pixel's
//! normalised coordinates, for p + q ≤ 3, with a radial weight that falls to e^−5 at the
//! region's inscribed circle, w = exp(−5 ρ⁴) (ρ the distance from the region's centre over
//! half its smaller side), of the paper's form, so that texture entering and leaving at the
//! border changes them little. Beside them the region's brightness under the wider weight √w,
//! b = Σ √w I(x, y). Their interaction matrix is L_m = Φ L_I, the rows of Φ the weighted
//! monomials and √w: the windowed sum's own derivative (the paper's closed form by Green's
//! theorem drops the border terms; this keeps them). From them, with x_g = m10/m00,
//! y_g = m01/m00, the centred moments μ_pq about (x_g, y_g) and the area a = m00 / b:
//!
//! s = (x_n, y_n, a_n, α, s_x, s_y), a_n = Z* √(a*/a), x_n = a_n x_g, y_n = a_n y_g,
//! α = ½ atan2(2μ11, μ20 − μ02),
//!
//! and for θx and θy the two invariants to translation, rotation about the optical axis and
//! scale that Tahri and Chaumette (T-RO 2005, §V) build from the second and third orders, in
//! their normalised form (ViSP's `vpMomentCInvariant`, `calcSxSyNormalized`): with
//! n_pq = μ_pq / (μ20 + μ02) for p + q = 2 and n_pq = μ_pq √m00 / (μ20 + μ02)^{3/2} for
//! p + q = 3, c₁ = n20 − n02, s₁ = 2 n11, c₂ = n03 − 3 n21, s₂ = n30 − 3 n12,
//! c₃ = c₁² − s₁², s₃ = 2 s₁ c₁,
//!
//! s_x = (c₂ c₃ + s₂ s₃) / (c₁² + s₁²), s_y = (s₂ c₃ − c₂ s₃) / (c₁² + s₁²).
//!
//! The paper's area is m00 alone, which a change of light moves as much as a change of depth:
//! a gain of 1 % on the light reads as 0.5 % of Z*. Over b it is the share of the light under
//! √w that falls under w, which a gain leaves alone and a depth still changes (the texture flows
//! outwards under the two weights differently). Every other feature is a ratio of moments of
//! equal degree in I, so the whole set is invariant to a gain on the light (a test shows it);
//! an offset on the light still moves it. Why √w, measured: an unweighted b reads most of a
//! shading that stays in the image (vignetting), whose gradient L_I takes for texture, near the
//! region's edge (on the real bench file, from 500 µm in z, the worst axis's RMS of error over
//! bound 2.4 in 8 trials against 2.0 in 24 with √w); a narrower one (w², w³) leaves the set
//! another solution near the desired pose (noise-free, from 0.2° about x the servo settles
//! 0.5-0.9° away), which √w and wider do not; √w gives the smallest bound of those that
//! converge (the simulated lab: x 0.99 µm, where Σ I gave 3.4 and m00 alone 3.2).
//!
//! L_s = (∂s/∂m) L_m, ∂s/∂m carried exactly through every operation by forward-mode
//! derivatives over the eleven linear measurements ([`Dual`]).
//!
//! White pixel noise σ² gives cov(m) = σ² Φ Φᵀ and cov(s) = σ² D C Dᵀ (D = ∂s/∂m at the
//! desired moments, C = Φ Φᵀ); the servo whitens e and L_s by that covariance's Cholesky
//! factor (Gauss-Markov), so the precision bound is the pixel formula's, σ √diag(H⁻¹).

use crate::camera::CameraModel;
use crate::filters::Roi;
use nalgebra::{Matrix6, SMatrix};

/// Raw moments m00, m10, m01, m20, m11, m02, m30, m21, m12, m03, in that order.
pub const ORDERS: [(u32, u32); 10] = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2), (0, 3)];

/// The number of linear measurements: the raw moments, then the region's brightness b.
pub const LINEAR: usize = ORDERS.len() + 1;

const K: usize = LINEAR;

/// Where b is among the linear measurements.
const BRIGHTNESS: usize = ORDERS.len();

/// The weighted monomial basis over a region and the brightness's weight ([module doc](self)).
#[derive(Clone, Debug)]
pub struct Moments {
    n: usize,
    /// Φ, [`LINEAR`] × N row-major: the weighted monomials, then √w.
    basis: Vec<f32>,
    /// C = Φ Φᵀ.
    gram: Box<SMatrix<f64, K, K>>,
    /// Z*, the desired depth on the optical axis (1 under parallel projection).
    z_star: f64,
}

/// ∂s/∂m, 6 × 11.
pub type FeatureJacobian = SMatrix<f64, 6, K>;

/// A value and its derivatives with respect to the eleven linear measurements (forward mode).
#[derive(Clone, Copy, Debug)]
struct Dual {
    v: f64,
    d: [f64; K],
}

impl Dual {
    fn constant(v: f64) -> Self {
        Dual { v, d: [0.0; K] }
    }
    fn moment(m: &[f64], j: usize) -> Self {
        let mut d = [0.0; K];
        d[j] = 1.0;
        Dual { v: m[j], d }
    }
    /// f(self) with f' = `slope` at self.
    fn chain(self, v: f64, slope: f64) -> Self {
        Dual { v, d: self.d.map(|x| slope * x) }
    }
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r)
    }
}

impl std::ops::Add for Dual {
    type Output = Dual;
    fn add(self, o: Dual) -> Dual {
        Dual { v: self.v + o.v, d: std::array::from_fn(|j| self.d[j] + o.d[j]) }
    }
}
impl std::ops::Sub for Dual {
    type Output = Dual;
    fn sub(self, o: Dual) -> Dual {
        Dual { v: self.v - o.v, d: std::array::from_fn(|j| self.d[j] - o.d[j]) }
    }
}
impl std::ops::Mul for Dual {
    type Output = Dual;
    /// The product rule.
    #[allow(clippy::suspicious_arithmetic_impl)]
    fn mul(self, o: Dual) -> Dual {
        Dual { v: self.v * o.v, d: std::array::from_fn(|j| self.d[j] * o.v + self.v * o.d[j]) }
    }
}
impl std::ops::Mul<Dual> for f64 {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        o.chain(self * o.v, self)
    }
}
impl std::ops::Div for Dual {
    type Output = Dual;
    /// The quotient rule.
    #[allow(clippy::suspicious_arithmetic_impl)]
    fn div(self, o: Dual) -> Dual {
        let q = self.v / o.v;
        Dual { v: q, d: std::array::from_fn(|j| (self.d[j] - q * o.d[j]) / o.v) }
    }
}

/// ½ atan2(a, b) with its derivatives.
fn half_angle(a: Dual, b: Dual) -> Dual {
    let r2 = (a.v * a.v + b.v * b.v).max(1e-300);
    Dual { v: 0.5 * a.v.atan2(b.v), d: std::array::from_fn(|j| 0.5 * (b.v * a.d[j] - a.v * b.d[j]) / r2) }
}

impl Moments {
    /// The basis of `cam`'s region `roi`, with Z* = `z_star`.
    pub fn new(cam: &CameraModel, roi: &Roi, z_star: f64) -> Self {
        let k = &cam.intrinsics;
        let (cols, rows) = (roi.x1 - roi.x0, roi.y1 - roi.y0);
        let n = rows * cols;
        let (cu, cv) = ((roi.x0 + roi.x1 - 1) as f64 / 2.0, (roi.y0 + roi.y1 - 1) as f64 / 2.0);
        let half = (rows.min(cols) as f64) / 2.0;
        let mut basis = vec![0f32; K * n];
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
                basis[BRIGHTNESS * n + idx] = w.sqrt() as f32;
                idx += 1;
            }
        }
        let gram = SMatrix::<f64, K, K>::from_fn(|a, b| {
            basis[a * n..(a + 1) * n].iter().zip(&basis[b * n..(b + 1) * n]).map(|(&x, &y)| x as f64 * y as f64).sum()
        });
        Moments { n, basis, gram: Box::new(gram), z_star }
    }

    /// Φ p over the region whose row `i` `row(i)` gives (`cols` wide), into `out` ([`LINEAR`]
    /// long).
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

    /// The area a = m00 / b of linear measurements `m` ([module doc](self)).
    pub fn area(m: &[f64]) -> f64 {
        m[0].max(1e-300) / m[BRIGHTNESS].max(1e-300)
    }

    /// s = (x_n, y_n, a_n, α, s_x, s_y) of linear measurements `m` against the desired area
    /// `a_star` ([`Self::area`]), and ∂s/∂m.
    pub fn features(&self, m: &[f64], a_star: f64) -> ([f64; 6], FeatureJacobian) {
        let mm: [Dual; K] = std::array::from_fn(|j| Dual::moment(m, j));
        // A black image has no centroid: m00 and b kept positive so that nothing is NaN (its
        // features then carry no information and its bound says so).
        let positive = |j: usize| if m[j] > 1e-300 { mm[j] } else { Dual::constant(1e-300) };
        let (m00, b) = (positive(0), positive(BRIGHTNESS));
        let [_, m10, m01, m20, m11, m02, m30, m21, m12, m03, _] = mm;
        let (xg, yg) = (m10 / m00, m01 / m00);
        let an = self.z_star * (Dual::constant(a_star) * b / m00).sqrt();
        // Centred moments about the centroid, from the raw ones.
        let mu20 = m20 - m00 * xg * xg;
        let mu02 = m02 - m00 * yg * yg;
        let mu11 = m11 - m00 * xg * yg;
        let mu30 = m30 - 3.0 * xg * m20 + 2.0 * m00 * xg * xg * xg;
        let mu03 = m03 - 3.0 * yg * m02 + 2.0 * m00 * yg * yg * yg;
        let mu21 = m21 - 2.0 * xg * m11 - yg * m20 + 2.0 * m00 * xg * xg * yg;
        let mu12 = m12 - 2.0 * yg * m11 - xg * m02 + 2.0 * m00 * xg * yg * yg;
        let alpha = half_angle(2.0 * mu11, mu20 - mu02);
        // The tilt invariants, normalised (module doc).
        let spread = mu20 + mu02;
        let third = m00.sqrt() / (spread * spread.sqrt());
        let (c1, s1) = ((mu20 - mu02) / spread, 2.0 * mu11 / spread);
        let (c2, s2) = ((mu03 - 3.0 * mu21) * third, (mu30 - 3.0 * mu12) * third);
        let (c3, s3) = (c1 * c1 - s1 * s1, 2.0 * s1 * c1);
        let anisotropy = c1 * c1 + s1 * s1;
        let sx = (c2 * c3 + s2 * s3) / anisotropy;
        let sy = (s2 * c3 - c2 * s3) / anisotropy;
        let s = [an * xg, an * yg, an, alpha, sx, sy];
        (s.map(|f| f.v), FeatureJacobian::from_fn(|i, j| s[i].d[j]))
    }

    /// The whitening W = L⁻¹ of cov(s)/σ² = D C Dᵀ = L Lᵀ at the desired moments, so that
    /// W e has unit covariance per σ². Where the set is degenerate there (α and the tilt
    /// invariants are undefined on an image with no second-order anisotropy) a ridge of 1e-9
    /// of the covariance's trace keeps the factor finite, and the bound on the axis shows how
    /// little is seen.
    pub fn whitening(&self, desired: &[f64]) -> Matrix6<f64> {
        let (_, d) = self.features(desired, Self::area(desired));
        let mut cov: Matrix6<f64> = d * *self.gram * d.transpose();
        let ridge = 1e-9 * cov.trace().max(1e-300);
        for i in 0..6 {
            cov[(i, i)] += ridge;
        }
        let l = cov
            .cholesky()
            .map(|c| c.l())
            .unwrap_or_else(|| Matrix6::from_diagonal(&cov.diagonal().map(|v| v.max(ridge).sqrt())));
        l.try_inverse().unwrap_or_else(Matrix6::identity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn basis() -> Moments {
        let cam = crate::camera::CameraModel {
            projection: crate::camera::Projection::Perspective,
            intrinsics: crate::camera::Intrinsics { px: 800.0, py: 800.0, u0: 31.5, v0: 31.5 },
            width: 64,
            height: 64,
        };
        Moments::new(&cam, &Roi::inset(64, 64, 4), 0.5)
    }

    /// The linear measurements of points (x, y, I) whose weight is in I: the raw moments, then
    /// b (w = 1, so Σ I).
    fn raw(points: &[(f64, f64, f64)]) -> [f64; K] {
        let mut m = [0.0; K];
        for (o, &(p, q)) in m.iter_mut().zip(&ORDERS) {
            *o = points.iter().map(|&(x, y, i)| i * x.powi(p as i32) * y.powi(q as i32)).sum();
        }
        m[BRIGHTNESS] = points.iter().map(|&(_, _, i)| i).sum();
        m
    }

    /// A gain on the light multiplies every linear measurement by it; no feature moves (the
    /// paper's area m00 alone would move a_n by 1/√gain).
    #[test]
    fn a_gain_on_the_light_moves_no_feature() {
        let mo = basis();
        let pts: Vec<(f64, f64, f64)> = (0..50)
            .map(|k| ((k as f64 * 0.41).sin() * 0.02, (k as f64 * 0.23).cos() * 0.02, 1.0 + (k % 6) as f64))
            .collect();
        let m = raw(&pts);
        let a_star = 0.9 * Moments::area(&m);
        let (s0, _) = mo.features(&m, a_star);
        let (s1, _) = mo.features(&m.map(|v| 1.07 * v), a_star);
        for i in 0..6 {
            assert!((s1[i] - s0[i]).abs() <= 1e-12 * s0[i].abs().max(1e-9), "s{i}: {} vs {}", s1[i], s0[i]);
        }
        // Not by construction of the test: the brightness is what makes the area invariant.
        let mut only_m00 = m.map(|v| 1.07 * v);
        only_m00[BRIGHTNESS] = m[BRIGHTNESS];
        assert!((mo.features(&only_m00, a_star).0[2] / s0[2] - 1.07f64.powf(-0.5)).abs() < 1e-12);
    }

    /// ∂s/∂m against central differences of s over the moments (relative step 1e-6).
    #[test]
    fn the_feature_jacobian_matches_finite_differences() {
        let mo = basis();
        let pts: Vec<(f64, f64, f64)> = (0..40)
            .map(|k| ((k as f64 * 0.37).sin() * 0.02, (k as f64 * 0.71).cos() * 0.015, 1.0 + (k % 7) as f64))
            .collect();
        let m = raw(&pts);
        let (_, d) = mo.features(&m, 1.1 * Moments::area(&m));
        for j in 0..K {
            let h = 1e-6 * m[j].abs().max(1e-9);
            let (mut p, mut q) = (m, m);
            p[j] += h;
            q[j] -= h;
            let (sp, _) = mo.features(&p, 1.1 * Moments::area(&m));
            let (sq, _) = mo.features(&q, 1.1 * Moments::area(&m));
            for i in 0..6 {
                let fd = (sp[i] - sq[i]) / (2.0 * h);
                let scale = fd.abs().max(d[(i, j)].abs()).max(1e-6);
                assert!((fd - d[(i, j)]).abs() <= 1e-5 * scale, "∂s{i}/∂m{j}: {fd} vs {}", d[(i, j)]);
            }
        }
    }

    /// The tilt invariants' closed-form behaviour under the image's similarities, on weighted
    /// points: a translation and a scale change neither s_x nor s_y; a rotation by φ about the
    /// optical axis turns α by φ and the pair s_y + i s_x by φ (it is conj(Σ(x+iy)³I)·z₁²/|z₁|²,
    /// normalised, with z₁ = Σ(x+iy)²I), its length unchanged.
    #[test]
    fn the_tilt_invariants_ignore_translation_and_scale_and_turn_with_the_rotation() {
        let mo = basis();
        let pts: Vec<(f64, f64, f64)> = (0..60)
            .map(|k| ((k as f64 * 0.53).sin() * 0.03 + 0.004, (k as f64 * 0.29).cos() * 0.01, 1.0 + (k % 5) as f64))
            .collect();
        let feats = |f: &dyn Fn(f64, f64) -> (f64, f64)| {
            let moved: Vec<_> = pts.iter().map(|&(x, y, i)| (f(x, y).0, f(x, y).1, i)).collect();
            let m = raw(&moved);
            mo.features(&m, Moments::area(&m)).0
        };
        let s0 = feats(&|x, y| (x, y));
        let shifted = feats(&|x, y| (x + 0.007, y - 0.004));
        let scaled = feats(&|x, y| (1.3 * x, 1.3 * y));
        for s in [shifted, scaled] {
            for i in 4..6 {
                assert!((s[i] - s0[i]).abs() <= 1e-9 * s0[i].abs().max(1e-12), "s{i}: {} vs {}", s[i], s0[i]);
            }
        }
        let phi = 0.4f64;
        let r = feats(&|x, y| (phi.cos() * x - phi.sin() * y, phi.sin() * x + phi.cos() * y));
        let wrap = |a: f64, period: f64| (a + period / 2.0).rem_euclid(period) - period / 2.0;
        assert!(wrap(r[3] - s0[3] - phi, std::f64::consts::PI).abs() < 1e-9, "α turned by {}", r[3] - s0[3]);
        let (a0, ar) = (s0[4].atan2(s0[5]), r[4].atan2(r[5]));
        assert!(wrap(ar - a0 - phi, std::f64::consts::TAU).abs() < 1e-9, "(s_y, s_x) turned by {}", ar - a0);
        assert!((s0[4].hypot(s0[5]) - r[4].hypot(r[5])).abs() < 1e-9 * s0[4].hypot(s0[5]), "its length changed");
    }
}
