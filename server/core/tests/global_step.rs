//! The servo's global step (Fourier-Mellin, see `fourier_mellin`) undoes most of a large
//! rotation about the optical axis, a zoom and a translation in one step, judged against the
//! true pose the images were rendered at. Perspective and parallel projection (where stage z
//! does not zoom, so the step leaves it).

mod common;
use photoservo_core::render::render;
use photoservo_core::servo::{Servo, ServoParams};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};

fn params() -> ServoParams {
    ServoParams { pyramid_levels: 2, coarse_blur_sigma: 1.0, global_steps: 1, ..ServoParams::default() }
}

fn first_step(projection: Projection, q: Pose) -> Pose {
    let g = common::geometry(projection, 256, PivotMode::Relative);
    let tex = common::smooth_texture(5);
    let (mut des, mut cur) = (ImageF32::new(256, 256), ImageF32::new(256, 256));
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    render(&g.camera, &g.camera_from_specimen(&q), &tex, 60.0, &mut cur);
    let mut servo = Servo::new(params(), g, &des, Pose::ZERO);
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
