//! The frame, rotation and twist conventions of the crate doc, each checked against an
//! independent computation (finite differences of the transforms themselves).

mod common;
use nalgebra::{Matrix3, Vector3, Vector6};
use photoservo_core::jacobian::{skew, twist_transform};
use photoservo_core::pose::{euler_rate_matrix, rotation};
use photoservo_core::{PivotMode, Pose, Projection};

fn rand_pose(r: &mut common::Lcg) -> Pose {
    Pose::from_array([
        r.range(-3e-3, 3e-3),
        r.range(-3e-3, 3e-3),
        r.range(-2e-3, 2e-3),
        r.range(-0.15, 0.15),
        r.range(-0.15, 0.15),
        r.range(-0.3, 0.3),
    ])
}

/// R = Rz Ry Rx: a rotation about x alone turns y into z (right-handed), and the order holds.
#[test]
fn rotation_order_is_z_y_x_about_fixed_axes() {
    let r = rotation(0.3, 0.0, 0.0);
    assert!((r * Vector3::y() - Vector3::new(0.0, 0.3f64.cos(), 0.3f64.sin())).norm() < 1e-12);
    let (a, b, c) = (0.1, -0.2, 0.3);
    let composed = rotation(0.0, 0.0, c) * rotation(0.0, b, 0.0) * rotation(a, 0.0, 0.0);
    assert!((rotation(a, b, c).matrix() - composed.matrix()).norm() < 1e-12);
}

/// ω = E(θ) θ̇, checked against Ṙ Rᵀ = [ω]× by central differences along random rates.
#[test]
fn euler_rate_matrix_matches_finite_differences_of_r() {
    let mut r = common::Lcg(3);
    for _ in 0..50 {
        let th = Vector3::new(r.range(-0.2, 0.2), r.range(-0.2, 0.2), r.range(-0.4, 0.4));
        let rate = Vector3::new(r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0));
        let h = 1e-6;
        let rp = rotation(th.x + h * rate.x, th.y + h * rate.y, th.z + h * rate.z).into_inner();
        let rm = rotation(th.x - h * rate.x, th.y - h * rate.y, th.z - h * rate.z).into_inner();
        let rdot = (rp - rm) / (2.0 * h);
        let w: Matrix3<f64> = rdot * rotation(th.x, th.y, th.z).into_inner().transpose();
        let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
        let e = euler_rate_matrix(th.x, th.y, th.z) * rate;
        assert!((omega - e).norm() < 1e-8, "{omega} vs {e}");
    }
}

/// Relative pivot: a pure rotation leaves the pivot where it is; a translation carries it.
/// Fixed pivot: the pivot stays put under rotation after the translation is applied.
#[test]
fn rotations_are_about_the_pivot() {
    let g = common::geometry(Projection::Perspective, 64, PivotMode::Relative);
    let p = g.eye.pivot;
    let q = Pose { rx: 0.1, ry: -0.05, rz: 0.2, ..Pose::ZERO };
    let moved = g.eye.stage_from_plate(&q) * nalgebra::Point3::from(p);
    assert!((moved.coords - p).norm() < 1e-15);
    let q2 = Pose { x: 1e-3, y: -2e-3, z: 0.5e-3, ..q };
    let moved = g.eye.stage_from_plate(&q2) * nalgebra::Point3::from(p);
    assert!((moved.coords - (p + q2.translation())).norm() < 1e-15);
    let gf = common::geometry(Projection::Perspective, 64, PivotMode::Fixed);
    let x = nalgebra::Point3::from(p - q2.translation()); // the plate point brought onto p
    let moved = gf.eye.stage_from_plate(&q2) * x;
    assert!((moved.coords - p).norm() < 1e-15);
}

/// FJ_n(q) and V(camera_from_stage): the twist they give moves plate points, seen in the camera
/// frame, exactly as finite differences of camera_from_plate(q) do.
#[test]
fn pose_rates_map_to_the_camera_frame_twist() {
    let mut r = common::Lcg(11);
    for mode in [PivotMode::Relative, PivotMode::Fixed] {
        let g = common::geometry(Projection::Perspective, 64, mode);
        for _ in 0..30 {
            let q = rand_pose(&mut r);
            let qd = Vector6::from_fn(|_, _| r.range(-1.0, 1.0));
            let x_p = nalgebra::Point3::new(r.range(-5e-3, 5e-3), r.range(-5e-3, 5e-3), 0.8e-3);
            let h = 1e-7;
            let xp = g.eye.camera_from_plate(&q.plus(&(qd * h))) * x_p;
            let xm = g.eye.camera_from_plate(&q.plus(&(qd * -h))) * x_p;
            let fd = (xp.coords - xm.coords) / (2.0 * h);
            let tw = g.eye.camera_twist_from_pose_rate(&q) * qd;
            let (v, w) = (tw.fixed_rows::<3>(0), tw.fixed_rows::<3>(3));
            let x_c = g.eye.camera_from_plate(&q) * x_p;
            let an = v + w.cross(&x_c.coords);
            assert!((fd - an).norm() < 1e-7 * fd.norm().max(1e-3), "{mode:?}: {fd} vs {an}");
        }
    }
}

/// V(a_from_b) maps the velocity field of a twist in b to the same field seen from a.
#[test]
fn twist_transform_is_the_adjoint() {
    let g = common::geometry(Projection::Perspective, 64, PivotMode::Relative);
    let a_from_b = g.eye.camera_from_stage;
    let tw_b = Vector6::new(1e-3, -2e-3, 0.5e-3, 0.1, -0.3, 0.2);
    let tw_a = twist_transform(&a_from_b) * tw_b;
    let x_b = Vector3::new(0.01, -0.02, 0.03);
    let vel_b = tw_b.fixed_rows::<3>(0) + tw_b.fixed_rows::<3>(3).cross(&x_b);
    let x_a = a_from_b * nalgebra::Point3::from(x_b);
    let vel_a = tw_a.fixed_rows::<3>(0) + tw_a.fixed_rows::<3>(3).cross(&x_a.coords);
    assert!((a_from_b.rotation * vel_b - vel_a).norm() < 1e-12);
    let a = Vector3::new(1.0, 2.0, 3.0);
    assert!((skew(&a) * Vector3::new(-1.0, 0.5, 2.0) - a.cross(&Vector3::new(-1.0, 0.5, 2.0))).norm() < 1e-12);
}

/// The plane-to-image homography, the projection of eq. 5-7 and the depth field agree.
#[test]
fn homography_projection_and_depth_agree() {
    let mut r = common::Lcg(5);
    for proj in [Projection::Perspective, Projection::Parallel] {
        let g = common::geometry(proj, 512, PivotMode::Relative);
        for _ in 0..20 {
            let q = rand_pose(&mut r);
            let c_from_o = g.camera_from_specimen(&q);
            let h = g.camera.image_from_plane(&c_from_o);
            let depth = g.camera.depth_field(&c_from_o);
            let (s, t) = (r.range(-4e-3, 4e-3), r.range(-4e-3, 4e-3));
            let x_c = c_from_o * nalgebra::Point3::new(s, t, 0.0);
            let (u, v) = g.camera.project(&x_c.coords).unwrap();
            let w = h * Vector3::new(s, t, 1.0);
            assert!((w.x / w.z - u).abs() < 1e-9 && (w.y / w.z - v).abs() < 1e-9);
            let (x, y) = g.camera.normalized(u, v);
            let expect = match proj {
                Projection::Perspective => 1.0 / x_c.z,
                Projection::Parallel => x_c.z,
            };
            assert!((depth.at(x, y) - expect).abs() < 1e-9 * expect.abs(), "{proj:?}");
        }
    }
}
