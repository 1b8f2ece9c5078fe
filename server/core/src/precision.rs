//! The precision bound: with independent per-pixel noise of variance σ² in each frame, n frames
//! averaged for the current image and n* for the desired one, the error e = I - I* has variance
//! σ_eff² = σ² (1/n + 1/n*) per pixel, and any unbiased estimate of the pose from that pair has
//! covariance at least σ_eff² (J_sᵀ J_s)⁻¹ (the Cramér-Rao bound of the linearised model). Its
//! square-rooted diagonal is the best accuracy per axis that one image pair supports.

use nalgebra::Matrix6;

/// σ_eff² = σ² (1/n + 1/n*).
pub fn effective_variance(sigma: f64, frames: u32, desired_frames: u32) -> f64 {
    sigma * sigma * (1.0 / frames.max(1) as f64 + 1.0 / desired_frames.max(1) as f64)
}

/// sqrt(diag(σ_eff² H⁻¹)) in SI units (metres, radians), H = J_sᵀ J_s. An axis that H cannot
/// observe gets +∞.
pub fn bound(h: &Matrix6<f64>, sigma_eff2: f64) -> [f64; 6] {
    // Jacobi-scale for conditioning, then invert: (D S D)⁻¹ = D⁻¹ S⁻¹ D⁻¹.
    let mut d = [0f64; 6];
    for (i, di) in d.iter_mut().enumerate() {
        let hii = h[(i, i)];
        *di = if hii > 0.0 { 1.0 / hii.sqrt() } else { 0.0 };
    }
    let mut out = [f64::INFINITY; 6];
    if d.contains(&0.0) {
        return out;
    }
    let s = Matrix6::from_fn(|i, j| h[(i, j)] * d[i] * d[j]);
    let Some(inv) = s.try_inverse() else {
        return out;
    };
    for i in 0..6 {
        let v = inv[(i, i)] * d[i] * d[i] * sigma_eff2;
        out[i] = if v.is_finite() && v >= 0.0 && inv[(i, i)] < 1e12 { v.sqrt() } else { f64::INFINITY };
    }
    out
}
