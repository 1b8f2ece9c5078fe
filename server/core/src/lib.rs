//! photoservo-core: the pure mathematics of 6-DoF photometric visual servoing
//! (Cui, Marchand, Haliyo, Régnier, AIM 2014 — "the seed"; equation numbers are the seed's).
//!
//! No devices, no I/O, no async: everything here is a function of its arguments, and the
//! functions that run once per servo iteration write into buffers their caller owns.
//!
//! # What lives where
//! - [`pose`]: the stage pose q = (x, y, z, θx, θy, θz), the SmarPod rotation convention, and
//!   the plate's motion `stage_from_plate(q)` about the pivot point.
//! - [`camera`]: perspective (eq. 5-7) and parallel projection, intrinsics, the depth of the
//!   specimen plane per pixel, and the plane-to-image homography.
//! - [`image`]: image buffers and the mean of n frames (eq. 16).
//! - [`filters`]: w x w median (eq. 17), Gaussian, the image gradient, 2x downsampling.
//! - [`flat_field`]: the optics' vignetting F as a smooth surface, measured from shifted images
//!   of the specimen itself, and the gradient of what moves, ∇I − I ∇ln F.
//! - [`jacobian`]: the eye-to-hand Jacobian of eq. 4 (`camera_from_stage`, pivot, pose rates
//!   to plate twist) and velocity-screw transforms `V(a_from_b)`.
//! - [`defocus`]: the image's change with depth through its blur (a finite depth of field),
//!   the defocus term of the interaction row, and how its sign is known.
//! - [`feature`]: the photometric feature's interaction matrix L_I (eq. 10-14) and its normal
//!   equations, accumulated without forming the N x 6 matrix.
//! - [`mapping`]: compressed photometric features, s = Φ (I − μ) with L_s = Φ L_I: the DCT's
//!   lowest frequencies and a PCA basis learned around the desired pose (ViSP's mappings).
//! - [`control`]: Gauss-Newton (eq. 3) and Levenberg-Marquardt-like (eq. 15) steps, saturation.
//! - [`criteria`]: stop criteria and divergence detection.
//! - [`precision`]: the per-axis precision bound sqrt(diag(σ_eff² (J_sᵀJ_s)⁻¹)).
//! - [`register`]: dense registration of two images of a plane (homography, gain, offset),
//!   coarse to fine: the image motion of a known move, for calibration.
//! - [`render`]: the exact image of a textured plane (a homography, or an affine map under
//!   parallel projection) with bilinear interpolation.
//! - [`global`]: FFT and phase correlation, a global first estimate of the image translation.
//! - [`fourier_mellin`]: a global estimate of rotation, scale and translation (log-polar
//!   phase correlation of magnitude spectra).
//! - [`robust`]: robust per-pixel weights (Tukey, clipping, rejection of blob edges).
//! - [`photometric`]: the affine photometric model cur ≈ a · des + b and RMS image errors.
//! - [`mean_matrix`]: the default method's normal equations at the mean image in one pass over
//!   memory (photometric model and gradient computed on the fly).
//! - [`par`]: every core on one image, in fixed row bands summed in band order (results do not
//!   depend on the core count), on a persistent pool, without allocation.
//! - `testing`: the bench geometry shared by benches and tests.
//! - [`servo`]: the servo engine that ties these together, coarse-to-fine over an image
//!   pyramid, allocation-free per iteration.
//!
//! # Conventions (stated once, tested in `tests/conventions.rs`)
//! - SI units inside: metres, radians, seconds. µm and degrees only at the edges.
//! - Transforms are named `a_from_b`: they map a point expressed in frame b into frame a.
//! - Frames: F the hexapod base (fixed, z up), P the top plate (moves with q), o the specimen
//!   (fixed on P), c the camera (fixed, eye-to-hand, optical axis z_c toward the specimen).
//! - 6-vectors over pose coordinates are ordered (x, y, z, θx, θy, θz) ([`pose::AXES`]).
//! - Twists are (v, ω): v the velocity of the point at the frame's origin, ω angular velocity.
//! - The interaction matrix L_I uses the usual camera-velocity convention of eq. 10 (a camera
//!   moving with twist v sees a static point move); the eye-to-hand case moves the object, hence
//!   the minus sign of eq. 4.
//! - Pixel (i, j) has its centre at u = i, v = j; `u` grows along a row, `v` down the columns.

pub mod camera;
pub mod control;
pub mod criteria;
pub mod defocus;
pub mod feature;
pub mod filters;
pub mod flat_field;
pub mod fourier_mellin;
pub mod global;
pub mod image;
pub mod jacobian;
pub mod mapping;
pub mod mean_matrix;
pub mod par;
pub mod photometric;
pub mod pose;
pub mod precision;
pub mod register;
pub mod render;
pub mod robust;
pub mod servo;

pub mod testing;

pub use camera::{CameraModel, DepthField, Intrinsics, Projection};
pub use image::{FrameAverager, Image, ImageF32, ImageU8};
pub use jacobian::{EyeToHand, PivotMode};
pub use pose::Pose;
