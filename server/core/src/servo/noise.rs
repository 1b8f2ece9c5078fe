//! The image noise's own biases, as the servo takes them out (issue 28): the gradients' noise
//! inflates J_sᵀJ_s by v_g G in expectation, G = Σ (p_x² L_xᵀL_x + p_y² L_yᵀL_y) over the ROI
//! (the geometry alone: what unit white noise in both gradient components adds), v_g the
//! gradient kernel's [`Gradient::noise_gain`] times the noise variance of the image the matrix
//! is taken at. Known only once the caller has said the desired image's noise
//! ([`NoiseModel::set_desired`]); until then nothing is corrected.

use crate::camera::{CameraModel, DepthField};
use crate::feature::{NormalEquations, accumulate_defocused};
use crate::filters::{Gradient, Roi};
use crate::image::ImageF32;
use crate::precision;
use crate::servo::MatrixAt;
use nalgebra::Matrix6;

/// The share of H_L a step's noise correction must leave in every direction (see
/// [`NoiseModel::denoised`]). Where the gradient's noise is nearly all of H_L (a low-contrast
/// specimen under heavy noise), H_L − v_g G is a small difference of two large matrices, its
/// own noise far above what is left, and the step it gives amplifies that noise: on retina at
/// contrast 0.15 and σ 4 the full correction left 4-26 % of H_L's diagonal and the runs ended
/// 20-40 bounds off; keeping a tenth (the correction halved there) gives RMS(error / bound)
/// 2.2-3.7, what the halved correction gave before; with the noisy matrix's term in the bound
/// (`Servo::bound_model`) it reads 1.74, the one cell without vignetting still inconsistent.
/// Corrections that leave more than a tenth are taken whole, as before.
pub(super) const STEP_KEEP: f64 = 0.1;

#[derive(Clone, Debug)]
pub(super) struct NoiseModel {
    /// G at full resolution.
    geometry: Matrix6<f64>,
    /// Per-frame σ, when known.
    sigma: Option<f64>,
    /// The desired image's noise variance per pixel (grey levels²), when known.
    desired: Option<f64>,
    /// Its part that a current image does not share ([`precision::independent_variance`]).
    desired_independent: f64,
    /// The current image's, for the frames it averages.
    current: f64,
}

impl NoiseModel {
    /// G through the same accumulation as the photometric normal equations: unit gradients
    /// along u, then along v, no error.
    pub(super) fn new(cam: &CameraModel, depth: &DepthField, roi: &Roi) -> Self {
        let (w, h) = (cam.width, cam.height);
        let (one, zero) = (ImageF32::from_vec(w, h, vec![1.0; w * h]), ImageF32::new(w, h));
        let mut geometry = Matrix6::zeros();
        for (gx, gy) in [(&one, &zero), (&zero, &one)] {
            let mut n = NormalEquations::default();
            accumulate_defocused(cam, depth, roi, gx, gy, None, &zero, &zero, None, &mut n);
            geometry += n.h;
        }
        NoiseModel { geometry, sigma: None, desired: None, desired_independent: 0.0, current: 0.0 }
    }

    pub(super) fn set_desired(&mut self, sigma: f64, desired_frames: u32) {
        self.sigma = Some(sigma);
        self.desired = Some(precision::mean_variance(sigma, desired_frames));
        self.desired_independent = precision::independent_variance(sigma, desired_frames);
        self.current = precision::mean_variance(sigma, 1);
    }

    pub(super) fn set_current_frames(&mut self, frames: u32) {
        if let Some(s) = self.sigma {
            self.current = precision::mean_variance(s, frames);
        }
    }

    /// v_g G at full resolution for unit noise variance, camera units: what unit white noise
    /// adds to H through the `gradient` kernel.
    pub(super) fn unit_noise(&self, gradient: Gradient) -> Matrix6<f64> {
        self.geometry * gradient.noise_gain()
    }

    /// The desired image's noise variance, when known.
    pub(super) fn desired(&self) -> Option<f64> {
        self.desired
    }

    /// The desired image's noise variance that a current image does not share (0 while
    /// unknown): what attenuates the photometric gain ([`crate::photometric::affine_fit`]).
    pub(super) fn desired_independent(&self) -> f64 {
        self.desired_independent
    }

    /// `h` − f v_g G with v_g for an image of noise `variance`, for the largest f of
    /// `fractions` that leaves it positive definite with `keep` h to spare (`h` − f v_g G −
    /// `keep` h positive definite); None when none does. A camera axis that
    /// no pixel observes (a zero row of `h`: depth under parallel projection) has no noise
    /// term either, stays zero and is left out of the test: it makes the others' bound no
    /// worse.
    pub(super) fn denoised(
        &self,
        h: &Matrix6<f64>,
        gradient: Gradient,
        variance: f64,
        fractions: &[f64],
        keep: f64,
    ) -> Option<Matrix6<f64>> {
        let noise = self.geometry * (gradient.noise_gain() * variance);
        let unseen: [bool; 6] = std::array::from_fn(|i| h[(i, i)] == 0.0 && noise[(i, i)] == 0.0);
        let definite = |d: &Matrix6<f64>| {
            let mut t = *d;
            for i in (0..6).filter(|&i| unseen[i]) {
                t[(i, i)] = 1.0;
            }
            t.cholesky().is_some()
        };
        fractions.iter().map(|f| h - noise * *f).find(|d| definite(&(d - h * keep)))
    }

    /// The noise variance of the image a step's matrix is taken at, with photometric `gain`:
    /// the mean ½(I + a I* + b), I, or a I*; zero while the noise is unknown.
    pub(super) fn step_variance(&self, matrix: MatrixAt, gain: f64) -> f64 {
        let Some(des) = self.desired else { return 0.0 };
        let (cur, des) = (self.current, gain * gain * des);
        match matrix {
            MatrixAt::Mean => 0.25 * (cur + des),
            MatrixAt::Current => cur,
            MatrixAt::Desired => des,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form on diagonal matrices: with H = 10 I and the noise term v_g G = k I, the
    /// correction f = 1 leaves 10 − k; it is taken whole when that is more than a tenth of H,
    /// halved when halving leaves more, and with no margin (the bound's use) whole as long as
    /// anything is left.
    #[test]
    fn the_steps_noise_correction_leaves_a_tenth_of_h_in_every_direction() {
        let nm = NoiseModel {
            geometry: Matrix6::identity(),
            sigma: None,
            desired: None,
            desired_independent: 0.0,
            current: 0.0,
        };
        let g = Gradient::FivePoint;
        let h = Matrix6::identity() * 10.0;
        let fractions = [1.0, 0.5, 0.25];
        let left = |k: f64, keep: f64| nm.denoised(&h, g, k / g.noise_gain(), &fractions, keep).map(|d| d[(0, 0)]);
        let near = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-9);
        assert!(near(left(8.5, STEP_KEEP), 1.5), "15 % left: whole");
        assert!(near(left(9.5, STEP_KEEP), 10.0 - 4.75), "5 % left: halved");
        assert!(near(left(9.5, 0.0), 0.5), "no margin: whole");
        assert!(near(left(19.0, STEP_KEEP), 10.0 - 4.75), "the half leaves 5 % too: quartered");
        assert_eq!(left(50.0, STEP_KEEP), None, "even a quarter leaves too little");
    }
}
