//! The servo's global step (Fourier-Mellin, see `fourier_mellin`) undoes most of a large
//! rotation about the optical axis, a zoom and a translation in one step, judged against the
//! true pose the images were rendered at. Perspective and parallel projection (where stage z
//! does not zoom, so the step leaves it). Refined on the current image alone (the servo on it
//! warped by the specimen plane's homography, `servo::virtual_step`), the same one step undoes
//! the tilts too.

mod common;
use photoservo_core::render::render;
use photoservo_core::servo::{Servo, ServoParams};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};

fn params() -> ServoParams {
    ServoParams { pyramid_levels: 2, coarse_blur_sigma: 1.0, global_steps: 1, ..ServoParams::default() }
}

fn first_step(projection: Projection, q: Pose) -> Pose {
    first_step_with(projection, q, params())
}

fn first_step_with(projection: Projection, q: Pose, params: ServoParams) -> Pose {
    let g = common::geometry(projection, 256, PivotMode::Relative);
    let tex = common::smooth_texture(5);
    let (mut des, mut cur) = (ImageF32::new(256, 256), ImageF32::new(256, 256));
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    render(&g.camera, &g.camera_from_specimen(&q), &tex, 60.0, &mut cur);
    let mut servo = Servo::new(params, g, &des, Pose::ZERO);
    let r = servo.step(&cur, &q);
    q.plus(&r.step)
}

#[test]
fn perspective_global_step_undoes_rotation_zoom_and_shift() {
    let q = Pose { x: 300e-6, y: -200e-6, z: 2e-3, rz: 5f64.to_radians(), ..Pose::ZERO };
    let after = first_step(Projection::Perspective, q);
    assert!(after.rz.abs() < 0.1 * q.rz.abs(), "θz {:.3}° left of 5°", after.rz.to_degrees());
    assert!(after.x.abs() < 0.2 * q.x.abs() && after.y.abs() < 0.2 * q.y.abs(), "x, y left {after:?}");
    assert!(after.z.abs() < 0.5 * q.z.abs(), "z {:.0} µm left of 2000", after.z * 1e6);
    assert!(after.rx.abs() < 1e-9 && after.ry.abs() < 1e-9, "the global step leaves the tilts alone");
}

#[test]
fn parallel_global_step_undoes_rotation_and_shift() {
    let q = Pose { x: -250e-6, y: 150e-6, rz: -4f64.to_radians(), ..Pose::ZERO };
    let after = first_step(Projection::Parallel, q);
    assert!(after.rz.abs() < 0.1 * q.rz.abs(), "θz {:.3}° left of −4°", after.rz.to_degrees());
    assert!(after.x.abs() < 0.2 * q.x.abs() && after.y.abs() < 0.2 * q.y.abs(), "x, y left {after:?}");
    assert!(after.z.abs() < 1e-9, "stage z does not zoom a parallel projection: the step leaves it");
}

/// From a start off on all six axes (300 µm, −200 µm, 1 mm, 1.5°, −1°, 3°), one refined global
/// step leaves under 2 % of each translation's and θz's offset and under 40 % of each tilt's,
/// where the similarity alone leaves the tilts whole, judged against the pose the current image
/// was rendered at (perspective: under parallel projection a tilt's first-order image is a
/// translation, which the similarity has already undone). (On this 256-pixel field a degree of tilt moves the image's edge by about
/// 0.1 pixel beyond what a translation undoes: the first image pins the tilts only so far, and
/// the dense law does the rest.)
#[test]
fn the_refined_global_step_undoes_the_tilts_in_the_same_move() {
    let q =
        Pose { x: 300e-6, y: -200e-6, z: 1e-3, rx: 1.5f64.to_radians(), ry: -1f64.to_radians(), rz: 3f64.to_radians() };
    let plain = first_step(Projection::Perspective, q);
    assert!((plain.rx - q.rx).abs() < 1e-12 && (plain.ry - q.ry).abs() < 1e-12, "the similarity moved a tilt");
    let after = first_step_with(Projection::Perspective, q, ServoParams { global_refine: true, ..params() });
    let (a, s) = (after.to_array(), q.to_array());
    for axis in 0..6 {
        let share = if axis == 3 || axis == 4 { 0.4 } else { 0.02 };
        assert!(a[axis].abs() < share * s[axis].abs(), "axis {axis}: {} left of {}", a[axis], s[axis]);
    }
}
