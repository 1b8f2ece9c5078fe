//! What the servo is told: its parameters ([`ServoParams`], with the plain law as their
//! default) and what it believes of the bench ([`Geometry`]).

use crate::camera::CameraModel;
use crate::control::{self, Law};
use crate::defocus::BelievedOptics;
use crate::filters::Gradient;
use crate::jacobian::EyeToHand;
use crate::pose::Pose;
use nalgebra::Isometry3;

/// Where the interaction matrix is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatrixAt {
    Desired,
    Current,
    Mean,
}

/// The depth used in L_I.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthModel {
    /// 1/Z = A x + B y + C from the specimen plane (exact for a planar specimen).
    Plane,
    /// A constant Z*, the plane's depth at the principal point.
    Constant,
}

/// What the law drives to zero ([`crate::mapping`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Feature {
    /// The pixels' intensities, e = I − I* (eq. 8): the seed's feature.
    Luminance,
    /// The first `size` DCT coefficients in zigzag order ([`crate::mapping::dct`]).
    Dct { size: usize },
    /// The first `size` Tchebichef moments in zigzag order ([`crate::mapping::tchebichef`]).
    Tchebichef { size: usize },
    /// The first `size` weighted Krawtchouk moments in zigzag order, centred at p of the region
    /// on each axis ([`crate::mapping::krawtchouk`]).
    Krawtchouk { size: usize, p: f64 },
    /// The first `size` weighted Hahn moments in zigzag order, weight parameters α, β
    /// ([`crate::mapping::hahn`]).
    Hahn { size: usize, alpha: f64, beta: f64 },
    /// `size` principal components learned from images around the desired pose
    /// ([`crate::mapping::pca`]); the basis is given to [`super::Servo::new_mapped`].
    Pca { size: usize },
    /// Photometric moments' decoupled set (x_n, y_n, a_n, α, s_x, s_y: x, y, z, θz, θx, θy;
    /// [`crate::mapping::moments`]).
    Moments,
    /// Photometric Gaussian mixtures ([`crate::mapping::pgm`]) from extension `lambda_px`
    /// (None: [`crate::mapping::pgm::default_lambda`] of the image's width) to
    /// `lambda_min_px` in at most `levels` steps of the authors' schedule, each moved on from
    /// by [`crate::mapping::Mapped::advance_schedule`] (`switch_after`: the run's iterations
    /// before the authors' residual rule applies).
    Pgm { lambda_px: Option<f64>, lambda_min_px: f64, levels: usize, switch_after: usize },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoParams {
    /// The feature; a mapped one (DCT, PCA) works at full resolution only: the pyramid is one
    /// level, and a global step, when asked, still goes first.
    pub feature: Feature,
    pub law: Law,
    pub matrix: MatrixAt,
    pub lambda: f64,
    /// Per-axis step limits, SI.
    pub max_step: [f64; 6],
    pub pyramid_levels: usize,
    pub level_switch_px: f64,
    pub level_max_iterations: usize,
    /// Gaussian σ (in the level's pixels) applied to both images at every level but the finest,
    /// widening the basin of convergence there; 0 for none.
    pub coarse_blur_sigma: f64,
    /// Pixels excluded at each border of the full-resolution image.
    pub border: usize,
    /// Global first steps (x, y by phase correlation at the 256-pixel level) before the dense
    /// law, at most this many; 0 for none.
    pub global_steps: usize,
    /// Carry each global step on the current image alone: the servo on it warped by the
    /// plane's homography, all six axes, before the stage moves ([`super::virtual_step`]).
    pub global_refine: bool,
    /// Affine photometric model: the error is I − (a I* + b), with gain a and offset b fitted by
    /// least squares at every iteration, so that a change of illumination is not a motion.
    pub photometric: bool,
    /// Robust weights ([`crate::robust`]: Tukey's biweight on the residual, clipped pixels and
    /// blob edges rejected), so that dust and glints do not bias the pose; current and mean
    /// matrices only.
    pub robust: bool,
    pub depth: DepthModel,
    /// Where eq. 15 damps (LM only).
    pub damping: control::Damping,
    /// The image gradient's kernel (eq. 10's ∇I).
    pub gradient: Gradient,
    /// Model the defocus blur in the interaction matrix ([`crate::defocus`]) with the believed
    /// optics ([`Geometry::optics`]): depth is then seen through blur, z observable under
    /// parallel projection. No effect for a believed infinite depth of field.
    pub defocus: bool,
}

/// The plain law: the luminance feature, Gauss-Newton (eq. 3) at full resolution on the mean matrix, gain λ = 1, no
/// pyramid, global step, photometric model, robust weights or defocus; steps at most 2 mm,
/// 2 mm, 4 mm and 0.1, 0.1, 0.2 rad; 8 border pixels. The methods' presets (the app's config)
/// start from their own values; tests and benches start here and name what they change.
impl Default for ServoParams {
    fn default() -> Self {
        ServoParams {
            feature: Feature::Luminance,
            law: Law::GaussNewton,
            matrix: MatrixAt::Mean,
            lambda: 1.0,
            max_step: [2e-3, 2e-3, 4e-3, 0.1, 0.1, 0.2],
            pyramid_levels: 1,
            level_switch_px: 0.3,
            level_max_iterations: 6,
            coarse_blur_sigma: 0.0,
            border: 8,
            global_steps: 0,
            global_refine: false,
            photometric: false,
            robust: false,
            depth: DepthModel::Plane,
            damping: control::Damping::Pose,
            gradient: Gradient::FivePoint,
            defocus: false,
        }
    }
}

/// What the servo believes of the bench: camera, eye-to-hand geometry, specimen placement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    pub camera: CameraModel,
    pub eye: EyeToHand,
    pub plate_from_specimen: Isometry3<f64>,
    /// The depth of field and focus (used by the defocus term only).
    pub optics: BelievedOptics,
}

impl Geometry {
    pub fn camera_from_specimen(&self, q: &Pose) -> Isometry3<f64> {
        self.eye.camera_from_plate(q) * self.plate_from_specimen
    }

    /// The depth of the specimen surface on the optical axis at pose `q`, metres.
    pub fn surface_depth_on_axis(&self, q: &Pose) -> f64 {
        let d = self.camera.depth_field(&self.camera_from_specimen(q)).at(0.0, 0.0);
        match self.camera.projection {
            crate::camera::Projection::Perspective => 1.0 / d,
            crate::camera::Projection::Parallel => d,
        }
    }
}
