//! Control laws.
//!
//! - Gauss-Newton, eq. 3: q̇ = -λ J_s⁺ e = -λ (J_sᵀJ_s)⁺ J_sᵀ e.
//! - Levenberg-Marquardt-like, eq. 15: q̇ = -λ (H + μ diag(H))⁻¹ J_sᵀ e, H = J_sᵀ J_s, with μ
//!   fixed or adapted from the cost ([`AdaptiveMu`]).
//!
//! Both solve a 6 x 6 symmetric system, in Jacobi-scaled form (D A D with D = diag(A)^-1/2, which
//! makes metres and radians commensurate) through a symmetric eigendecomposition, dropping
//! eigenvalues below 1e-12 of the largest: the pseudo-inverse of eq. 3, which stays defined when
//! an axis is unobservable (z under parallel projection).

use nalgebra::{Matrix6, SymmetricEigen, Vector6};

/// Which law computes the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Law {
    GaussNewton,
    LevenbergMarquardt {
        mu: f64,
        adaptive: Option<AdaptiveMu>,
    },
}

/// μ ← μ · factor when the cost rose, μ ← μ / factor when it fell, within [min, max].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveMu {
    pub min: f64,
    pub max: f64,
    pub factor: f64,
}

impl AdaptiveMu {
    pub fn update(&self, mu: f64, cost_rose: bool) -> f64 {
        let m = if cost_rose {
            mu * self.factor
        } else {
            mu / self.factor
        };
        m.clamp(self.min, self.max)
    }
}

/// x = A⁺ b for a symmetric positive semi-definite A, Jacobi-scaled.
pub fn solve_psd(a: &Matrix6<f64>, b: &Vector6<f64>) -> Vector6<f64> {
    let mut d = Vector6::zeros();
    for i in 0..6 {
        let aii = a[(i, i)];
        d[i] = if aii > 0.0 && aii.is_finite() {
            1.0 / aii.sqrt()
        } else {
            0.0
        };
    }
    let mut s = *a;
    for i in 0..6 {
        for j in 0..6 {
            s[(i, j)] *= d[i] * d[j];
        }
    }
    let eig = SymmetricEigen::new(s);
    let max = eig.eigenvalues.iter().cloned().fold(0.0f64, f64::max);
    let db = b.component_mul(&d);
    let mut y = Vector6::zeros();
    for k in 0..6 {
        let l = eig.eigenvalues[k];
        if l > 1e-12 * max {
            let vk = eig.eigenvectors.column(k);
            y += vk * (vk.dot(&db) / l);
        }
    }
    y.component_mul(&d)
}

/// The pose step Δq = -λ (H + μ diag H)⁺ J_sᵀe (μ = 0 for Gauss-Newton).
pub fn step(h: &Matrix6<f64>, jte: &Vector6<f64>, mu: f64, lambda: f64) -> Vector6<f64> {
    let mut a = *h;
    for i in 0..6 {
        a[(i, i)] += mu * h[(i, i)];
    }
    -lambda * solve_psd(&a, jte)
}

/// Scales `step` uniformly so that no axis exceeds its limit in `max_step`, keeping the
/// direction. Returns the scale applied (1 when nothing saturated).
pub fn saturate(step: &mut Vector6<f64>, max_step: &[f64; 6]) -> f64 {
    let mut scale = 1.0f64;
    for i in 0..6 {
        let a = step[i].abs();
        if a > max_step[i] {
            scale = scale.min(max_step[i] / a);
        }
    }
    if scale < 1.0 {
        *step *= scale;
    }
    scale
}
