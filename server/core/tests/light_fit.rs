//! The photometric model's share of the normal equations ([`photoservo_core::feature::Light`])
//! against the joint least squares it stands for, summed directly in f64 from the interaction
//! rows of eq. 13: the pose and the light's gain and offset as eight unknowns, each pixel's row
//! (L_I, I*, 1). Variable projection says that fitting the light first and then solving for the
//! pose with H_L − Lᵀ C⁻¹ L is that joint solve's pose part; with H_L alone it is not.

mod common;
use nalgebra::{Isometry3, SMatrix, SVector};
use photoservo_core::feature::{NormalEquations, accumulate_weighted, interaction_row};
use photoservo_core::filters::{Roi, gradient};
use photoservo_core::photometric::{affine_fit, affine_into};
use photoservo_core::{ImageF32, Projection};

/// A specimen brighter at its centre, with texture on it: a zoom on it changes the image the
/// way a gain does, which is where the light's share matters.
fn bright_centre(size: usize, zoom: f64, seed: u64) -> ImageF32 {
    let mut r = common::Lcg(seed);
    let waves: Vec<(f64, f64, f64, f64)> =
        (0..6).map(|_| (r.range(0.05, 0.3), r.range(0.05, 0.3), r.range(0.0, 6.3), r.range(2.0, 6.0))).collect();
    let c = (size as f64 - 1.0) / 2.0;
    let mut img = ImageF32::new(size, size);
    for v in 0..size {
        for u in 0..size {
            let (x, y) = ((u as f64 - c) / zoom, (v as f64 - c) / zoom);
            let mut i = 60.0 + 120.0 * (-(x * x + y * y) / (2.0 * (0.3 * size as f64).powi(2))).exp();
            for &(fx, fy, ph, a) in &waves {
                i += a * (fx * x + fy * y + ph).sin();
            }
            img.data[v * size + u] = i as f32;
        }
    }
    img
}

#[test]
fn the_step_with_the_light_fitted_first_is_the_joint_least_squares_step() {
    let size = 96;
    let cam = common::camera(Projection::Perspective, size);
    let depth = cam.depth_field(&Isometry3::translation(0.1e-3, -0.2e-3, 50e-3));
    let roi = Roi::inset(size, size, 6);
    let des = bright_centre(size, 1.0, 3);
    // The current image: zoomed by 0.3 %, brighter by 4 % and 2 grey levels.
    let mut cur = bright_centre(size, 1.003, 3);
    cur.data.iter_mut().for_each(|v| *v = 1.04 * *v + 2.0);
    let mut r = common::Lcg(9);
    let sqrt_w = ImageF32::from_vec(size, size, (0..size * size).map(|_| r.range(0.5, 1.0) as f32).collect());
    let (gx, gy) = {
        let (mut gx, mut gy) = (ImageF32::new(size, size), ImageF32::new(size, size));
        gradient(&cur, &mut gx, &mut gy);
        (gx, gy)
    };
    // The servo's way: the light fitted first, then the pose on what it leaves.
    let (a, b) = affine_fit(&cur, &des, &roi, Some(&sqrt_w), 0.0);
    let mut adj = ImageF32::new(size, size);
    affine_into(&des, a, b, &mut adj);
    let mut ne = NormalEquations::default();
    accumulate_weighted(&cam, &depth, &roi, &gx, &gy, &cur, &adj, Some(&sqrt_w), &mut ne);
    // The joint normal equations, directly: rows (L_I, I*, 1), weights w = sqrt_w².
    let k = &cam.intrinsics;
    let mut joint = SMatrix::<f64, 8, 8>::zeros();
    let mut rhs = SVector::<f64, 8>::zeros();
    for v in roi.y0..roi.y1 {
        for u in roi.x0..roi.x1 {
            let j = v * size + u;
            let (x, y) = ((u as f64 - k.u0) / k.px, (v as f64 - k.v0) / k.py);
            let l = interaction_row(
                cam.projection,
                k.px * gx.data[j] as f64,
                k.py * gy.data[j] as f64,
                x,
                y,
                depth.at(x, y),
            );
            let row = SVector::<f64, 8>::from_iterator(l.into_iter().chain([des.data[j] as f64, 1.0]));
            let w = (sqrt_w.data[j] as f64).powi(2);
            joint += row * row.transpose() * w;
            rhs += row * (w * (cur.data[j] - adj.data[j]) as f64);
        }
    }
    // Each system solved in Jacobi scaling (its entries span ten decades).
    let solve8 = |m: &SMatrix<f64, 8, 8>, v: &SVector<f64, 8>| {
        let d = m.diagonal().map(|x| 1.0 / x.sqrt());
        let scaled = SMatrix::<f64, 8, 8>::from_fn(|r, c| m[(r, c)] * d[r] * d[c]);
        scaled.lu().solve(&v.component_mul(&d)).expect("regular").component_mul(&d)
    };
    let solve6 = |m: &nalgebra::Matrix6<f64>, v: &nalgebra::Vector6<f64>| {
        let d = m.diagonal().map(|x| 1.0 / x.sqrt());
        let scaled = nalgebra::Matrix6::from_fn(|r, c| m[(r, c)] * d[r] * d[c]);
        scaled.lu().solve(&v.component_mul(&d)).expect("regular").component_mul(&d)
    };
    let joint_step = solve8(&joint, &rhs);
    let fitted = solve6(&ne.h_light_fitted(), &ne.g);
    let alone = solve6(&ne.h, &ne.g);
    // (The joint step moves the light too, by −C⁻¹ L δ: the pose's motion changes the fit.)
    // Compared by the image change they predict, ‖δ‖_S = √(δᵀ S δ) with S the fitted matrix:
    // a tilt and a translation move this image almost alike, and along that direction the
    // f32 sums' last digits move δ a long way while the image hardly changes.
    let s_fit = ne.h_light_fitted();
    let norm = |d: &nalgebra::Vector6<f64>| (d.transpose() * s_fit * d)[(0, 0)].sqrt();
    let joint_pose = joint_step.fixed_rows::<6>(0).into_owned();
    let (gap, gap_alone) = (norm(&(fitted - joint_pose)), norm(&(alone - joint_pose)));
    // The f32 sums' own floor: the pose-only step from them against the same from f64 sums.
    let direct_alone = solve6(&joint.fixed_view::<6, 6>(0, 0).into_owned(), &rhs.fixed_rows::<6>(0).into_owned());
    let floor = norm(&(alone - direct_alone));
    eprintln!("gap {gap}, floor {floor}, alone {gap_alone}, step {}", norm(&joint_pose));
    // Measured: 0.12 % of the step, where the f32 floor of the pose-only system is 4 %; H_L
    // alone is 75 % off (the light takes three quarters of what H_L says about z here).
    assert!(gap < 1e-2 * norm(&joint_pose), "the fitted step is {gap} from the joint one's {}", norm(&joint_pose));
    // And the test can tell: with H_L alone the step is not the joint one.
    assert!(gap_alone > 0.25 * norm(&joint_pose), "H_L alone is only {gap_alone} from the joint step");
    // The fitted matrix is the joint one's Schur complement A − Bᵀ C⁻¹ B (the inverse of the
    // pose block of its inverse: the bound's matrix), entry by entry in Jacobi scaling.
    let (aj, bj, cj) = (
        joint.fixed_view::<6, 6>(0, 0).into_owned(),
        joint.fixed_view::<2, 6>(6, 0).into_owned(),
        joint.fixed_view::<2, 2>(6, 6).into_owned(),
    );
    let schur = aj - bj.transpose() * cj.try_inverse().expect("regular") * bj;
    for r in 0..6 {
        for c in 0..6 {
            let d = (s_fit[(r, c)] - schur[(r, c)]).abs() / (schur[(r, r)] * schur[(c, c)]).sqrt();
            assert!(d < 1e-5, "({r}, {c}): {} vs {}", s_fit[(r, c)], schur[(r, c)]);
        }
    }
}
