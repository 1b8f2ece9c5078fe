//! A geometry for tests and benches: the seed's bench as the simulated lab
//! builds it, a perspective camera 50 mm above the specimen surface (p = 50 mm / 20 µm), looking
//! down, turned `turn_deg` about its axis and tilted `tilt_deg`, principal point at the image
//! centre, pivot at the plate's origin, a 0.8 mm specimen.

use crate::servo::Geometry;
use crate::{CameraModel, EyeToHand, Intrinsics, PivotMode, Projection};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

pub fn bench_geometry(size: usize, turn_deg: f64, tilt_deg: f64) -> Geometry {
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn_deg.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians());
    let r = turn * down.inverse();
    let t = -(r * Vector3::new(0.0, 0.0, 50.8e-3));
    let c = (size as f64 - 1.0) / 2.0;
    Geometry {
        camera: CameraModel {
            projection: Projection::Perspective,
            intrinsics: Intrinsics { px: 2500.0, py: 2500.0, u0: c, v0: c },
            width: size,
            height: size,
        },
        eye: EyeToHand {
            camera_from_stage: Isometry3::from_parts(Translation3::from(t), r),
            pivot: Vector3::zeros(),
            pivot_mode: PivotMode::Relative,
        },
        plate_from_specimen: Isometry3::translation(0.0, 0.0, 0.8e-3),
        optics: Default::default(),
    }
}
