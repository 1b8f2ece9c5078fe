//! The eye-to-hand Jacobian of eq. 4: J_s = -L_I · cV_F · FJ_n(q).
//!
//! - `camera_from_stage` (cT_F) places the fixed camera with respect to the hexapod base.
//! - [`EyeToHand::plate_twist_from_pose_rate`] is FJ_n(q): it maps pose rates q̇ to the plate's
//!   twist in F, taken at F's origin. With the pivot attached to the plate
//!   (`X_F = R (X_P - p) + p + t`), a plate point moves as Ẋ = ṫ + ω × (X - (p + t)), so
//!   v₀ = ṫ + [p + t]× E θ̇ and ω = E θ̇. With the pivot fixed in F (`X_F = R (X_P + t - p) + p`),
//!   v₀ = R ṫ + [p]× E θ̇.
//! - [`twist_transform`] is V(a_from_b) = [[R, [t]× R], [0, R]], mapping a twist at b's origin in
//!   b to the same motion at a's origin in a.
//!
//! The product M(q) = V(camera_from_stage) FJ_n(q) gives the object's twist in the camera frame;
//! the camera-velocity convention of eq. 10 then sees the object's motion as a camera twist
//! -M q̇, which is the minus sign of eq. 4.

use crate::pose::{Pose, euler_rate_matrix, rotation};
use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3};

/// Where the stage's rotations are centred.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PivotMode {
    /// The pivot is attached to the plate and follows its translations (SmarPod default).
    Relative,
    /// The pivot is fixed in the base.
    Fixed,
}

/// Eye-to-hand geometry: where the camera is and how the stage moves the plate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EyeToHand {
    pub camera_from_stage: Isometry3<f64>,
    /// The pivot point p in plate coordinates (equal to base coordinates at q = 0), metres.
    pub pivot: Vector3<f64>,
    pub pivot_mode: PivotMode,
}

/// The skew matrix [a]× with [a]× b = a × b.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// V(a_from_b) = [[R, [t]× R], [0, R]].
pub fn twist_transform(a_from_b: &Isometry3<f64>) -> Matrix6<f64> {
    let r = a_from_b.rotation.to_rotation_matrix().into_inner();
    let t = a_from_b.translation.vector;
    let mut v = Matrix6::zeros();
    v.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    v.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&t) * r));
    v.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    v
}

impl EyeToHand {
    /// stage_from_plate(q): the plate's placement in the base at pose q.
    pub fn stage_from_plate(&self, q: &Pose) -> Isometry3<f64> {
        let r = rotation(q.rx, q.ry, q.rz);
        let p = self.pivot;
        let t = q.translation();
        let trans = match self.pivot_mode {
            PivotMode::Relative => p + t - r * p,
            PivotMode::Fixed => r * (t - p) + p,
        };
        Isometry3::from_parts(Translation3::from(trans), UnitQuaternion::from_rotation_matrix(&r))
    }

    /// camera_from_plate(q) = camera_from_stage · stage_from_plate(q).
    pub fn camera_from_plate(&self, q: &Pose) -> Isometry3<f64> {
        self.camera_from_stage * self.stage_from_plate(q)
    }

    /// FJ_n(q): pose rates to the plate twist in F at F's origin.
    pub fn plate_twist_from_pose_rate(&self, q: &Pose) -> Matrix6<f64> {
        let e = euler_rate_matrix(q.rx, q.ry, q.rz);
        let mut j = Matrix6::zeros();
        match self.pivot_mode {
            PivotMode::Relative => {
                j.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
                let c = self.pivot + q.translation();
                j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&c) * e));
            }
            PivotMode::Fixed => {
                let r = rotation(q.rx, q.ry, q.rz).into_inner();
                j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
                j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&self.pivot) * e));
            }
        }
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&e);
        j
    }

    /// M(q) = V(camera_from_stage) · FJ_n(q): pose rates to the object's twist in the camera frame.
    pub fn camera_twist_from_pose_rate(&self, q: &Pose) -> Matrix6<f64> {
        twist_transform(&self.camera_from_stage) * self.plate_twist_from_pose_rate(q)
    }
}
