//! What the servo's desired image promises: its J_sᵀJ_s, with and without the gradient's own
//! noise, and the precision bound's model built from it ([`precision::BoundModel`]).

use super::Servo;
use crate::precision;
use nalgebra::Matrix6;

impl Servo {
    /// J_sᵀJ_s at the desired image and pose, full resolution (pose units): of the pixels, or
    /// L_s*ᵀL_s* for a mapped feature.
    pub fn desired_hessian(&self) -> Matrix6<f64> {
        let m = self.geometry.eye.camera_twist_from_pose_rate(&self.desired_pose);
        let h = self.mapped.as_ref().map_or(self.levels[0].desired_normal.h, |mp| mp.desired_h());
        m.transpose() * h * m
    }

    /// J_sᵀJ_s at the desired image as the noise-free image would give it: the desired image's
    /// gradient carries its own noise (variance `gain` v(n*) per component, `gain` the kernel's
    /// [`Gradient::noise_gain`]), which adds v_g Σ (p_x² L_xᵀL_x + p_y² L_yᵀL_y) to H in
    /// expectation, and most on a noisy low-contrast specimen: the bound from the raw H
    /// promised more than the image holds (2.5 bounds on a micrograph at σ = 2.5). That term is
    /// taken out; where the rest is not positive definite the noise hides the signal and the
    /// bound is infinite on every axis.
    /// A mapped feature's matrix is taken as it is: its k smooth coefficients average the
    /// gradient's noise over the whole image.
    pub fn desired_hessian_denoised(&self, variance: f64) -> Option<Matrix6<f64>> {
        if self.mapped.is_some() {
            return Some(self.desired_hessian());
        }
        let h = self.noise.denoised(&self.levels[0].desired_normal.h, self.params.gradient, variance, &[1.0], 0.0)?;
        let m = self.geometry.eye.camera_twist_from_pose_rate(&self.desired_pose);
        Some(m.transpose() * h * m)
    }

    /// The bound's model of this desired image ([`precision::BoundModel`]) for per-frame noise
    /// σ, n* desired frames and a stage landing with `stage` ([`precision::stage_spread`]): of
    /// [`Self::desired_hessian_denoised`] when the desired image's noise is known, else of the
    /// raw [`Self::desired_hessian`].
    ///
    /// With the noise known, and for the pixels (a mapped feature averages the gradient's noise
    /// away), it also counts what the noisy interaction matrix adds to the end's spread
    /// ([`precision::BoundModel::with_crossed`]): the step's matrix is L + ΔL, ΔL the
    /// gradients' noise, so the end solves (L + ΔL)ᵀ(L δ + e) = 0 with e = n − n* and
    /// δ = −H⁻¹(Lᵀe + ΔLᵀe). ΔLᵀe is a sum of products of the gradient's noise and the error's
    /// noise. Each image's noise against its own gradient sums by parts to the geometry's
    /// gradient alone (Σ a_p n_p (n_{p+1} − n_{p−1}) = Σ n_p n_{p+1} (a_p − a_{p+1})), so what is
    /// left are the cross products of the current image's noise and the desired one's:
    /// Var(ΔLᵀe) = v_g v(n) v(n*) G whichever image the matrix is taken at (mean, current or
    /// desired: the kernel is antisymmetric), and the end's covariance gains
    /// v(n) v(n*) H⁻¹ v_g G H⁻¹. It varies from visit to visit (it takes the current noise).
    /// Where the gradient's noise is most of H (a noisy, low-contrast specimen) it is most of
    /// the bound: on retina at contrast 0.15 and σ 4 it is what the bound lacked (issue 28).
    pub fn bound_model(&self, sigma: f64, desired_frames: u32, stage: [f64; 6]) -> precision::BoundModel {
        let h = match self.noise.desired() {
            None => Some(self.desired_hessian()),
            Some(des) => self.desired_hessian_denoised(des),
        };
        let Some(h) = h else {
            return precision::BoundModel::unobservable(sigma, desired_frames, stage);
        };
        let model = precision::BoundModel::new(&h, sigma, desired_frames, stage);
        if self.mapped.is_some() || self.noise.desired().is_none() {
            return model;
        }
        let m = self.geometry.eye.camera_twist_from_pose_rate(&self.desired_pose);
        let g = m.transpose() * self.noise.unit_noise(self.params.gradient) * m;
        model.with_crossed(precision::sandwich_diagonal(&h, &g))
    }

    /// The images' precision bound per axis (SI) for per-frame noise σ and n, n* frames
    /// averaged, a perfect stage: [`Self::bound_model`]'s total.
    pub fn precision_bound(&self, sigma: f64, frames: u32, desired_frames: u32) -> [f64; 6] {
        self.bound_model(sigma, desired_frames, [0.0; 6]).total(frames)
    }
}
