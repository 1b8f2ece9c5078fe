//! The stage pose and the SmarPod rotation convention.
//!
//! q = (x, y, z, θx, θy, θz) gives the top plate P in the base F. The rotation is
//! R(θ) = Rz(θz) · Ry(θy) · Rx(θx): rotations about the *fixed* base axes, applied first about
//! x, then y, then z (the SmarPod's documented order). Rotations act about the pivot point p:
//! - [`PivotMode::Relative`](crate::jacobian::PivotMode) (SmarPod default): p is attached to the
//!   plate, so `stage_from_plate(q) X = R (X - p) + p + t`;
//! - `Fixed`: p is fixed in the base, `stage_from_plate(q) X = R (X + t - p) + p`.
//!
//! Pose rates are not angular velocity: ω = E(θ) θ̇ with
//! E(θ) = [Rz Ry e_x, Rz e_y, e_z] ([`euler_rate_matrix`]).

use nalgebra::{Matrix3, Rotation3, Vector3, Vector6};

/// Names of the six pose coordinates, in the order used by every 6-vector.
pub const AXES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

/// A stage pose in SI units (metres, radians).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub rx: f64,
    pub ry: f64,
    pub rz: f64,
}

impl Pose {
    pub const ZERO: Pose = Pose { x: 0.0, y: 0.0, z: 0.0, rx: 0.0, ry: 0.0, rz: 0.0 };

    pub fn from_array(a: [f64; 6]) -> Self {
        Pose { x: a[0], y: a[1], z: a[2], rx: a[3], ry: a[4], rz: a[5] }
    }
    pub fn to_array(&self) -> [f64; 6] {
        [self.x, self.y, self.z, self.rx, self.ry, self.rz]
    }
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        Self::from_array([v[0], v[1], v[2], v[3], v[4], v[5]])
    }
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::from(self.to_array())
    }
    /// From the edge units: µm for translations, degrees for rotations.
    pub fn from_um_deg(a: [f64; 6]) -> Self {
        Self::from_array([
            a[0] * 1e-6,
            a[1] * 1e-6,
            a[2] * 1e-6,
            a[3].to_radians(),
            a[4].to_radians(),
            a[5].to_radians(),
        ])
    }
    /// To the edge units: µm for translations, degrees for rotations.
    pub fn to_um_deg(&self) -> [f64; 6] {
        [self.x * 1e6, self.y * 1e6, self.z * 1e6, self.rx.to_degrees(), self.ry.to_degrees(), self.rz.to_degrees()]
    }
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }
    pub fn angles(&self) -> Vector3<f64> {
        Vector3::new(self.rx, self.ry, self.rz)
    }
    /// Componentwise difference `self - other` (a pose error, as the seed reports it).
    pub fn minus(&self, other: &Pose) -> Pose {
        Pose::from_vector(&(self.to_vector() - other.to_vector()))
    }
    pub fn plus(&self, step: &Vector6<f64>) -> Pose {
        Pose::from_vector(&(self.to_vector() + step))
    }
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// R(θ) = Rz(θz) Ry(θy) Rx(θx).
pub fn rotation(rx: f64, ry: f64, rz: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), rz)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), ry)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), rx)
}

/// E(θ) such that ω = E(θ) θ̇ for R(θ) = Rz Ry Rx: columns Rz Ry e_x, Rz e_y, e_z.
pub fn euler_rate_matrix(rx: f64, ry: f64, rz: f64) -> Matrix3<f64> {
    let _ = rx;
    let (sy, cy) = ry.sin_cos();
    let (sz, cz) = rz.sin_cos();
    // Rz Ry e_x = (cz cy, sz cy, -sy); Rz e_y = (-sz, cz, 0); e_z.
    Matrix3::new(cz * cy, -sz, 0.0, sz * cy, cz, 0.0, -sy, 0.0, 1.0)
}
