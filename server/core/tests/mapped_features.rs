//! The compressed photometric features (DCT, PCA, moments, Gaussian mixtures;
//! `photoservo_core::mapping`) against truth
//! they do not share: their interaction matrix L_s = Φ L_I against finite differences of the
//! feature over images the renderer draws at poses either side (ds/dq = −L_s M, eq. 4), and
//! the servo on each feature converging on rendered images to the pose the desired image was
//! drawn at.

mod common;
use photoservo_core::feature::fill_planes;
use photoservo_core::filters::{Gradient, gradient_with};
use photoservo_core::mapping::{Dct, Mapped, Mapping, Moments, Pca, Pgm};
use photoservo_core::render::{Texture, render};
use photoservo_core::servo::{DepthModel, Feature, Geometry, MatrixAt, Servo, ServoParams};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};

const SIZE: usize = 128;

fn bench() -> (Geometry, Texture) {
    (common::geometry(Projection::Perspective, SIZE, PivotMode::Relative), common::smooth_texture(5))
}

fn image(g: &Geometry, tex: &Texture, q: &Pose) -> ImageF32 {
    let mut im = ImageF32::new(SIZE, SIZE);
    render(&g.camera, &g.camera_from_specimen(q), tex, 60.0, &mut im);
    im
}

/// Each column of −L_s M (the mapped feature's Jacobian in pose space, L_s from the image's
/// gradient at q0) against the central difference of s over rendered images at q0 ± h e_i,
/// for the DCT's 32 coefficients, 32 Tchebichef, Krawtchouk (p ½) and Hahn (α = β = 4)
/// moments, a PCA basis of 12, the ten weighted
/// raw moments with the region's brightness, and Gaussian mixtures of extension 2.5 px (dense
/// samples) and 9 px (every 4 pixels).
#[test]
fn the_mapped_interaction_matrix_matches_finite_differences() {
    let (g, tex) = bench();
    let params = ServoParams { border: 10, depth: DepthModel::Plane, ..ServoParams::default() };
    let roi = Servo::roi_for(&params, SIZE, SIZE);
    let q0 = Pose { x: 3e-6, y: -2e-6, rz: 0.1f64.to_radians(), ..Pose::ZERO };
    let i0 = image(&g, &tex, &q0);
    let (mut gx, mut gy) = (ImageF32::new(SIZE, SIZE), ImageF32::new(SIZE, SIZE));
    gradient_with(Gradient::FivePoint, &i0, &mut gx, &mut gy);
    let depth = g.camera.depth_field(&g.camera_from_specimen(&q0));
    let mut planes = vec![0f32; 6 * roi.count()];
    fill_planes(&g.camera, &depth, &roi, &gx, &gy, None, &mut planes);
    let region = |im: &ImageF32| -> Vec<f32> {
        (roi.y0..roi.y1).flat_map(|v| im.data[v * SIZE + roi.x0..v * SIZE + roi.x1].to_vec()).collect()
    };
    let mut rng = common::Lcg(8);
    let training: Vec<Vec<f32>> = (0..30).map(|_| region(&image(&g, &tex, &rng.pose(20e-6, 0.004, 0.01)))).collect();
    let mappings = [
        ("dct", Mapping::Dct(Dct::new(roi.y1 - roi.y0, roi.x1 - roi.x0, 32))),
        ("tchebichef", Mapping::Dct(Dct::tchebichef(roi.y1 - roi.y0, roi.x1 - roi.x0, 32))),
        ("krawtchouk", Mapping::Dct(Dct::krawtchouk(roi.y1 - roi.y0, roi.x1 - roi.x0, 32, 0.5))),
        ("hahn", Mapping::Dct(Dct::hahn(roi.y1 - roi.y0, roi.x1 - roi.x0, 32, 4.0, 4.0))),
        ("pca", Mapping::Pca(Pca::learn(&training, 12).unwrap())),
        ("moments", Mapping::Moments(Moments::new(&g.camera, &roi, g.surface_depth_on_axis(&Pose::ZERO)))),
        ("pgm 2.5", Mapping::Pgm(Pgm::new(roi.y1 - roi.y0, roi.x1 - roi.x0, vec![2.5]))),
        ("pgm 9", Mapping::Pgm(Pgm::new(roi.y1 - roi.y0, roi.x1 - roi.x0, vec![9.0]))),
    ];
    let m = g.eye.camera_twist_from_pose_rate(&q0);
    let steps = [1e-6, 1e-6, 4e-6, 2e-4, 2e-4, 2e-4];
    for (name, mapping) in mappings {
        let mapped = Mapped::new(mapping.clone(), roi, &i0, &planes);
        let ls = mapped.desired_interaction();
        let mut mapping = mapping;
        let k = mapping.size();
        let (mut sp, mut sm) = (vec![0.0; k], vec![0.0; k]);
        for (axis, &h) in steps.iter().enumerate() {
            let mut dq = [0.0; 6];
            dq[axis] = h;
            let qp = Pose::from_array(std::array::from_fn(|i| q0.to_array()[i] + dq[i]));
            let qm = Pose::from_array(std::array::from_fn(|i| q0.to_array()[i] - dq[i]));
            mapping.project_image(&image(&g, &tex, &qp), &roi, &mut sp);
            mapping.project_image(&image(&g, &tex, &qm), &roi, &mut sm);
            let fd: Vec<f64> = sp.iter().zip(&sm).map(|(a, b)| (a - b) / (2.0 * h)).collect();
            let an: Vec<f64> = ls.iter().map(|row| -(0..6).map(|c| row[c] * m[(c, axis)]).sum::<f64>()).collect();
            let err = fd.iter().zip(&an).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            let norm = an.iter().map(|a| a * a).sum::<f64>().sqrt();
            assert!(err < 0.05 * norm, "{name} axis {axis}: |fd − analytic| = {err:e}, |analytic| = {norm:e}");
        }
    }
}

/// 15 µm, 20 µm and 0.1-0.3° off on every axis.
const START: Pose = Pose { x: 15e-6, y: -10e-6, z: 20e-6, rx: 0.2 * DEG, ry: -0.1 * DEG, rz: 0.3 * DEG };
const DEG: f64 = std::f64::consts::PI / 180.0;

/// The servo from `start` on noise-free images until every axis is within `tol` (metres,
/// radians) of the desired pose, at most 60 iterations: the pose reached, the iterations, and
/// the servo's precision bound there (σ 1, one frame).
fn converge(
    params: ServoParams,
    mapping: Option<Mapping>,
    g: &Geometry,
    tex: &Texture,
    start: Pose,
    tol: (f64, f64),
) -> (Pose, usize, [f64; 6]) {
    let des = image(g, tex, &Pose::ZERO);
    let mut servo = match mapping {
        Some(m) => Servo::new_mapped(params, *g, &des, Pose::ZERO, m),
        None => Servo::new(params, *g, &des, Pose::ZERO),
    };
    let mut q = start;
    let mut its = 60;
    for it in 0..60 {
        let r = servo.step(&image(g, tex, &q), &q);
        q = Pose::from_array(std::array::from_fn(|i| q.to_array()[i] + r.step[i]));
        let e = q.to_array();
        if e[..3].iter().all(|v| v.abs() < tol.0) && e[3..].iter().all(|v| v.abs() < tol.1) {
            its = it + 1;
            break;
        }
    }
    (q, its, servo.precision_bound(1.0, 1, 1))
}

/// Gauss-Newton on each mapped feature, the matrix at the current image (ViSP's choice),
/// from 15 µm, 0.2° off: each (DCT, Tchebichef, Hahn, PCA, mixtures) reaches the desired pose
/// within 2 nm and 2 µrad, as the luminance does, on noise-free images. The Krawtchouk moments
/// (p ½) see the central ~50 pixels of this 108-pixel region, through which a tilt is 12 times
/// less observable than through the whole image (its bound 6·10⁴ µrad per grey level against
/// the luminance's 5·10³): they reach the pose within 50 nm and 40 µrad, where the gradient's
/// error leaves their noise-free end dithering (measured: 1.5-26 µrad about x and y over
/// iterations 5-60, x, y under 10 nm).
#[test]
fn the_servo_converges_on_each_mapped_feature() {
    let (g, tex) = bench();
    let base = ServoParams { border: 10, matrix: MatrixAt::Current, ..ServoParams::default() };
    let roi = Servo::roi_for(&base, SIZE, SIZE);
    let region = |im: &ImageF32| -> Vec<f32> {
        (roi.y0..roi.y1).flat_map(|v| im.data[v * SIZE + roi.x0..v * SIZE + roi.x1].to_vec()).collect()
    };
    let mut rng = common::Lcg(3);
    let training: Vec<Vec<f32>> = (0..60).map(|_| region(&image(&g, &tex, &rng.pose(20e-6, 0.004, 0.008)))).collect();
    let cases = [
        ("luminance", ServoParams { feature: Feature::Luminance, ..base }, None),
        ("dct", ServoParams { feature: Feature::Dct { size: 32 }, ..base }, None),
        ("tchebichef", ServoParams { feature: Feature::Tchebichef { size: 32 }, ..base }, None),
        ("hahn", ServoParams { feature: Feature::Hahn { size: 32, alpha: 4.0, beta: 4.0 }, ..base }, None),
        (
            "pca",
            ServoParams { feature: Feature::Pca { size: 24 }, ..base },
            Some(Mapping::Pca(Pca::learn(&training, 24).unwrap())),
        ),
        (
            "pgm",
            ServoParams {
                feature: Feature::Pgm { lambda_px: Some(6.0), lambda_min_px: 1.0, levels: 9, switch_after: 0 },
                ..base
            },
            None,
        ),
    ];
    for (name, params, mapping) in cases {
        let (q, its, _) = converge(params, mapping, &g, &tex, START, (2e-9, 2e-6));
        assert!(its < 60, "{name}: not converged in 60 iterations, at {q:?}");
    }
    let krawtchouk = ServoParams { feature: Feature::Krawtchouk { size: 32, p: 0.5 }, ..base };
    let (q, its, _) = converge(krawtchouk, None, &g, &tex, START, (50e-9, 40e-6));
    assert!(its < 60, "krawtchouk: not converged in 60 iterations, at {q:?}");
}

/// The moments' set from [`START`]: the servo reaches the desired pose the images were drawn
/// at within 20 nm and 20 µrad on every axis (the weighted centroid of a textured image moves
/// little with the texture, and only the third-order invariants see the tilts; measured after
/// 60 iterations: 2.5-16 nm, 9 µrad about x and y from 3.5 and 1.7 mrad), and bounds every
/// axis.
#[test]
fn the_moments_set_servos_all_six_axes() {
    let (g, tex) = bench();
    let params =
        ServoParams { border: 10, matrix: MatrixAt::Current, feature: Feature::Moments, ..ServoParams::default() };
    let (q, its, b) = converge(params, None, &g, &tex, START, (20e-9, 20e-6));
    assert!(its < 60, "moments: not converged in 60 iterations, at {q:?}");
    assert!(b.iter().all(|v| v.is_finite()), "an axis unbounded: {b:?}");
}

/// A mixture's precision bound against a Monte Carlo of its own estimate: 300 current images
/// at the desired pose with white noise σ = 2 (the desired image noise-free), each one's
/// Gauss-Newton correction; their spread per axis is the sandwich bound
/// σ √diag((A (L_sᵀΦΦᵀL_s)⁻¹ A)⁻¹) within 15 % (measured: 0.96-1.00 of it). The white-noise
/// formula with each sample's own variance σ² Σg² (right for uncorrelated samples; an
/// orthonormal Φ's σ √diag(A⁻¹)) would promise less than half of it: the neighbouring samples
/// share their pixels' noise.
#[test]
fn the_mixture_bound_is_the_spread_of_its_estimate() {
    let (g, tex) = bench();
    let feature = Feature::Pgm { lambda_px: Some(2.5), lambda_min_px: 2.5, levels: 1, switch_after: 0 };
    let params =
        ServoParams { border: 10, matrix: MatrixAt::Desired, photometric: false, feature, ..ServoParams::default() };
    let des = image(&g, &tex, &Pose::ZERO);
    let mut servo = Servo::new(params, g, &des, Pose::ZERO);
    let sigma = 2.0;
    let bound = servo.precision_bound(sigma, 1, u32::MAX);
    // The white-noise formula on the same matrix: A alone.
    let roi = servo.roi();
    let (mut gx, mut gy) = (ImageF32::new(SIZE, SIZE), ImageF32::new(SIZE, SIZE));
    gradient_with(params.gradient, &des, &mut gx, &mut gy);
    let depth = g.camera.depth_field(&g.camera_from_specimen(&Pose::ZERO));
    let mut planes = vec![0f32; 6 * roi.count()];
    fill_planes(&g.camera, &depth, &roi, &gx, &gy, None, &mut planes);
    let mapped = Mapped::new(Mapping::Pgm(Pgm::new(roi.y1 - roi.y0, roi.x1 - roi.x0, vec![2.5])), roi, &des, &planes);
    let m = g.eye.camera_twist_from_pose_rate(&Pose::ZERO);
    let mut a = nalgebra::Matrix6::<f64>::zeros();
    for row in mapped.desired_interaction() {
        let r = nalgebra::Vector6::from_row_slice(row);
        a += r * r.transpose();
    }
    let white = (m.transpose() * a * m).try_inverse().unwrap();
    // Each sample's own noise, σ √(Σ g²) over its window (½-px rounding as the authors'), its
    // neighbours' correlation left out.
    let g2: f64 = (-8..=8).map(|d: i32| (-(d * d) as f64 / (2.0 * 2.5 * 2.5)).exp().powi(2)).sum();

    let mut rng = common::Lcg(21);
    let trials = 300;
    let mut sum2 = [0.0; 6];
    for _ in 0..trials {
        let mut cur = des.clone();
        for v in cur.data.iter_mut() {
            // Box-Muller.
            let (u1, u2) = (rng.next().max(1e-12), rng.next());
            *v += (sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32;
        }
        let r = servo.step(&cur, &Pose::ZERO);
        for (s2, c) in sum2.iter_mut().zip(r.correction.iter()) {
            *s2 += c * c;
        }
    }
    for axis in 0..6 {
        let spread = (sum2[axis] / trials as f64).sqrt();
        let naive = sigma * g2 * white[(axis, axis)].sqrt();
        assert!((spread / bound[axis] - 1.0).abs() < 0.15, "axis {axis}: spread {spread:e}, bound {:e}", bound[axis]);
        assert!(naive < 0.5 * spread, "axis {axis}: the white-noise formula {naive:e} against spread {spread:e}");
    }
}
