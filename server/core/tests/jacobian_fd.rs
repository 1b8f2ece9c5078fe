//! The analytic eye-to-hand Jacobian J_s = -L_I M(q) (eq. 4, 10-14) against central finite
//! differences of the rendered image with respect to each pose coordinate, for 20 random poses
//! under both projections: each column must agree within 3% (relative L2 over the pixels).
//!
//! The texture is smooth at the pixel scale, so the five-point image gradient is accurate; what
//! is left is the first-order model itself, which is exact for the derivative.

mod common;
use photoservo_core::feature::interaction_row;
use photoservo_core::filters::{Roi, gradient};
use photoservo_core::render::render;
use photoservo_core::{ImageF32, PivotMode, Projection};

fn check(proj: Projection, mode: PivotMode, seed: u64) {
    let size = 200;
    let g = common::geometry(proj, size, mode);
    // Texels of 5 µm (a quarter pixel): the finite differences of small motions see the
    // bilinear cells' slopes, whose error shrinks with the texel.
    let tex = common::smooth_texture_at(seed, 5.0);
    let mut r = common::Lcg(seed * 7 + 1);
    let roi = Roi::inset(size, size, 8);
    let cam = &g.camera;
    let k = cam.intrinsics;
    // Steps of about half a pixel of image motion: large enough to average over the texture's
    // bilinear cells, small enough that the second-order terms stay negligible.
    let steps = [10e-6, 10e-6, 50e-6, 2e-3, 2e-3, 5e-3];
    let (mut img, mut gx, mut gy) = (ImageF32::new(size, size), ImageF32::new(size, size), ImageF32::new(size, size));
    let (mut ip, mut im) = (ImageF32::new(size, size), ImageF32::new(size, size));
    let mut worst = [0f64; 6];
    for _ in 0..20 {
        let q = r.pose(1e-3, 0.05, 0.1);
        let c_from_o = g.camera_from_specimen(&q);
        render(cam, &c_from_o, &tex, 0.0, &mut img);
        gradient(&img, &mut gx, &mut gy);
        let depth = cam.depth_field(&c_from_o);
        let m = g.eye.camera_twist_from_pose_rate(&q);
        for axis in 0..6 {
            let mut d = [0.0; 6];
            d[axis] = steps[axis];
            let dq = nalgebra::Vector6::from(d);
            render(cam, &g.camera_from_specimen(&q.plus(&dq)), &tex, 0.0, &mut ip);
            render(cam, &g.camera_from_specimen(&q.plus(&-dq)), &tex, 0.0, &mut im);
            let (mut num, mut den) = (0f64, 0f64);
            for v in roi.y0..roi.y1 {
                for u in roi.x0..roi.x1 {
                    let p = v * size + u;
                    let fd = (ip.data[p] as f64 - im.data[p] as f64) / (2.0 * steps[axis]);
                    let (x, y) = cam.normalized(u as f64, v as f64);
                    let l =
                        interaction_row(proj, k.px * gx.data[p] as f64, k.py * gy.data[p] as f64, x, y, depth.at(x, y));
                    // J_s = -L_I M: column `axis`.
                    let an: f64 = -(0..6).map(|c| l[c] * m[(c, axis)]).sum::<f64>();
                    num += (an - fd).powi(2);
                    den += fd * fd;
                }
            }
            let rel = (num / den).sqrt();
            worst[axis] = worst[axis].max(rel);
        }
    }
    for (axis, w) in worst.iter().enumerate() {
        eprintln!("{proj:?} {mode:?} column {axis}: {:.3}%", w * 100.0);
        assert!(*w < 0.03, "{proj:?} {mode:?}: column {axis} differs by {:.2}% from finite differences", w * 100.0);
    }
}

#[test]
fn perspective_jacobian_matches_finite_differences() {
    check(Projection::Perspective, PivotMode::Relative, 1);
}

#[test]
fn parallel_jacobian_matches_finite_differences() {
    check(Projection::Parallel, PivotMode::Relative, 2);
}

#[test]
fn fixed_pivot_jacobian_matches_finite_differences() {
    check(Projection::Perspective, PivotMode::Fixed, 3);
}
