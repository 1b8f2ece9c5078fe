//! The precision bound: with independent per-pixel noise of variance σ² in each frame, n frames
//! averaged for the current image and n* for the desired one, the error e = I - I* has variance
//! σ_eff² = v(n) + v(n*) per pixel, and any unbiased estimate of the pose from that pair has
//! covariance at least σ_eff² (J_sᵀ J_s)⁻¹ (the Cramér-Rao bound of the linearised model). Its
//! square-rooted diagonal is the best accuracy per axis that one image pair supports.
//!
//! σ includes the 8-bit quantisation (q² = 1/12 grey level²): σ² = σ_s² + q² with σ_s the
//! sensor's own noise. The sensor part averages as 1/n; the quantisation part only as far as
//! the sensor noise dithers it — n identical noiseless frames round identically:
//! v(n) = σ_s²/n + q²/n_q, n_q = min(n, 1 + 4σ_s²).

use nalgebra::Matrix6;

/// The quantisation variance of 8-bit grey levels, q² = 1/12.
pub const QUANTISATION_VARIANCE: f64 = 1.0 / 12.0;

/// v(n): the per-pixel variance of the mean of n frames with per-frame σ (quantisation
/// included), see the module doc.
pub fn mean_variance(sigma: f64, frames: u32) -> f64 {
    let n = frames.max(1) as f64;
    let q2 = QUANTISATION_VARIANCE.min(sigma * sigma);
    let s2 = sigma * sigma - q2;
    s2 / n + q2 / n.min(1.0 + 4.0 * s2)
}

/// σ_eff² = v(n) + v(n*).
pub fn effective_variance(sigma: f64, frames: u32, desired_frames: u32) -> f64 {
    mean_variance(sigma, frames) + mean_variance(sigma, desired_frames)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Averaging reduces sensor noise as 1/n; noiseless 8-bit frames gain nothing from it;
    /// strongly dithered quantisation averages like noise.
    #[test]
    fn averaging_follows_the_noise_model() {
        let q2 = QUANTISATION_VARIANCE;
        let s = (4.0 + q2).sqrt();
        assert!((mean_variance(s, 1) - (4.0 + q2)).abs() < 1e-12);
        assert!((mean_variance(s, 8) - (4.0 + q2) / 8.0).abs() < 1e-12);
        assert!((mean_variance(q2.sqrt(), 8) - q2).abs() < 1e-12);
        assert!((effective_variance(s, 4, 8) - (4.0 + q2) * (0.25 + 0.125)).abs() < 1e-12);
    }
}
