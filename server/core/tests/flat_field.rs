//! The flat field measured from shifted images of the specimen (`flat_field`), judged against
//! the vignetting the images were made with: an off-centre cos⁴ falloff, 1 / (1 + ρ²/f²)², whose
//! log is not a polynomial (the estimator's model is one), 30 % darker at the farthest corner,
//! on a noisy specimen (σ 2 grey levels per image). And with the servo: on a vignetted image
//! the measured field takes the shading's gradient out of the interaction matrix, and the step
//! from a known offset is then the unvignetted image's step.

mod common;
use nalgebra::Matrix3;
use photoservo_core::ImageF32;
use photoservo_core::filters::Roi;
use photoservo_core::flat_field::{FlatFieldError, estimate, measure};
use photoservo_core::render::render;
use photoservo_core::servo::{Geometry, Servo, ServoParams};
use photoservo_core::{PivotMode, Pose, Projection};

const SIZE: usize = 256;

/// The true transmission: cos⁴ about (0.65 W, 0.4 H), 30 % lost at the farthest corner.
fn truth(u: f64, v: f64) -> f64 {
    let (cu, cv) = (0.65 * SIZE as f64, 0.4 * SIZE as f64);
    let far = [(0.0, 0.0), (SIZE as f64, 0.0), (0.0, SIZE as f64), (SIZE as f64, SIZE as f64)]
        .iter()
        .map(|&(a, b)| (a - cu).hypot(b - cv))
        .fold(0.0, f64::max);
    // 1 / (1 + (ρc/f)²)² = 0.7.
    let f = far / (0.7f64.powf(-0.5) - 1.0).sqrt();
    1.0 / (1.0 + ((u - cu).powi(2) + (v - cv).powi(2)) / (f * f)).powi(2)
}

fn vignetted(g: &Geometry, q: &Pose, tex: &photoservo_core::render::Texture, noise: &mut common::Lcg) -> ImageF32 {
    let mut img = ImageF32::new(SIZE, SIZE);
    render(&g.camera, &g.camera_from_specimen(q), tex, 60.0, &mut img);
    for v in 0..SIZE {
        for u in 0..SIZE {
            // Box-Muller, σ = 2.
            let (a, b) = (noise.next().max(1e-12), noise.next());
            let n = 2.0 * (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos();
            let p = &mut img.data[v * SIZE + u];
            *p = (*p as f64 * truth(u as f64, v as f64) + n) as f32;
        }
    }
    img
}

/// Nine images on a 3 × 3 grid of stage moves, 0.4 mm apart (20 pixels), and the image motion
/// from the first to each as a bench's model would predict it: the geometry's homography, then
/// shifted by up to 3 pixels (a model's error, which the alignment takes out).
fn grid(g: &Geometry, tex: &photoservo_core::render::Texture, step_m: f64) -> (Vec<ImageF32>, Vec<Matrix3<f64>>) {
    let mut noise = common::Lcg(17);
    let (mut out, mut from_plane) = (Vec::new(), Vec::new());
    for j in -1..=1 {
        for i in -1..=1 {
            let q = Pose { x: i as f64 * step_m, y: j as f64 * step_m, ..Pose::ZERO };
            out.push(vignetted(g, &q, tex, &mut noise));
            from_plane.push(g.camera.image_from_plane(&g.camera_from_specimen(&q)));
        }
    }
    let first = from_plane[0].try_inverse().unwrap();
    let guess = from_plane
        .iter()
        .enumerate()
        .map(|(k, h)| {
            let off = if k == 0 { (0.0, 0.0) } else { (3.0 * (k as f64).sin(), 3.0 * (k as f64).cos()) };
            Matrix3::new_translation(&nalgebra::Vector2::new(off.0, off.1)) * h * first
        })
        .collect();
    (out, guess)
}

/// ∇ln F within 6 % (RMS over the field) of the truth's, and the corner falloff within 0.02.
#[test]
fn the_measured_flat_field_is_the_vignetting_the_images_were_made_with() {
    let g = common::geometry(Projection::Perspective, SIZE, PivotMode::Relative);
    let tex = common::smooth_texture(7);
    let (imgs, guess) = grid(&g, &tex, 0.4e-3);
    let refs: Vec<&ImageF32> = imgs.iter().collect();
    let roi = Roi::inset(SIZE, SIZE, 4);
    let fit = measure(&refs, &guess, 10.0, &roi, 2).expect("nine images on a grid constrain it");
    let f = fit.field;
    let (mut err, mut norm) = (0.0, 0.0);
    for v in (8..SIZE - 8).step_by(8) {
        for u in (8..SIZE - 8).step_by(8) {
            let (gx, gy) = f.grad_ln_at(u as f64, v as f64);
            let h = 0.5;
            let (u, v) = (u as f64, v as f64);
            let tx = (truth(u + h, v).ln() - truth(u - h, v).ln()) / (2.0 * h);
            let ty = (truth(u, v + h).ln() - truth(u, v - h).ln()) / (2.0 * h);
            err += (gx - tx).powi(2) + (gy - ty).powi(2);
            norm += tx * tx + ty * ty;
        }
    }
    let rel = (err / norm).sqrt();
    assert!(rel < 0.06, "∇ln F off by {:.1} % (RMS)", rel * 100.0);
    let falloff = f.corner_falloff();
    let true_falloff = 1.0
        - [(0.0, 0.0), (255.0, 0.0), (0.0, 255.0), (255.0, 255.0)]
            .iter()
            .map(|&(u, v)| truth(u, v) / truth(127.5, 127.5))
            .fold(f64::MAX, f64::min);
    assert!((falloff - true_falloff).abs() < 0.02, "corner falloff {falloff:.3}, true {true_falloff:.3}");
}

/// Shifts along one image axis leave every F(v) unseen: refused, not guessed.
#[test]
fn shifts_along_one_axis_are_refused() {
    let mut imgs = Vec::new();
    let g = common::geometry(Projection::Perspective, SIZE, PivotMode::Relative);
    let tex = common::smooth_texture(7);
    let mut noise = common::Lcg(3);
    for i in -1..=1 {
        imgs.push(vignetted(&g, &Pose { x: i as f64 * 0.4e-3, ..Pose::ZERO }, &tex, &mut noise));
    }
    let refs: Vec<&ImageF32> = imgs.iter().collect();
    let along_u: Vec<Matrix3<f64>> =
        (0..3).map(|i| Matrix3::new_translation(&nalgebra::Vector2::new(20.0 * i as f64, 0.0))).collect();
    let r = estimate(&refs, &along_u, &Roi::inset(SIZE, SIZE, 4), 2);
    assert!(matches!(r, Err(FlatFieldError::Unconstrained { .. })), "{r:?}");
    assert!(matches!(
        estimate(&refs[..2], &along_u[..2], &Roi::inset(SIZE, SIZE, 4), 2),
        Err(FlatFieldError::TooFewImages(2))
    ));
}

/// The servo on a vignetted pair (the same cos⁴ falloff on both images, no noise) from a
/// known offset: with the measured flat field its first full-resolution step is within 10 % of
/// the step on the unvignetted pair on every translation (and θz), where without it the
/// shading's gradient pulls the step off by more.
#[test]
fn the_flat_field_takes_the_shading_out_of_the_step() {
    let g = common::geometry(Projection::Perspective, SIZE, PivotMode::Relative);
    let tex = common::smooth_texture(7);
    let (imgs, guess) = grid(&g, &tex, 0.4e-3);
    let refs: Vec<&ImageF32> = imgs.iter().collect();
    let field = measure(&refs, &guess, 10.0, &Roi::inset(SIZE, SIZE, 4), 2).unwrap().field;
    let q = Pose { x: 15e-6, y: -10e-6, z: 30e-6, rz: 0.2f64.to_radians(), ..Pose::ZERO };
    let shade = |img: &mut ImageF32| {
        for v in 0..SIZE {
            for u in 0..SIZE {
                img.data[v * SIZE + u] *= truth(u as f64, v as f64) as f32;
            }
        }
    };
    let (mut des, mut cur) = (ImageF32::new(SIZE, SIZE), ImageF32::new(SIZE, SIZE));
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    render(&g.camera, &g.camera_from_specimen(&q), &tex, 60.0, &mut cur);
    let params = ServoParams::default();
    let clean = Servo::new(params, g, &des, Pose::ZERO).step(&cur, &q).step;
    shade(&mut des);
    shade(&mut cur);
    let plain = Servo::new(params, g, &des, Pose::ZERO).step(&cur, &q).step;
    let mut gf = g;
    gf.optics.flat_field = Some(field);
    let flat = Servo::new(params, gf, &des, Pose::ZERO).step(&cur, &q).step;
    let off = |s: &nalgebra::Vector6<f64>, i: usize| (s[i] - clean[i]).abs() / clean[i].abs();
    for i in [0, 1, 2, 5] {
        assert!(off(&flat, i) < 0.1, "axis {i}: {:.4e} against {:.4e} unvignetted", flat[i], clean[i]);
    }
    let worst = |s: &nalgebra::Vector6<f64>| [0, 1, 2, 5].iter().map(|&i| off(s, i)).fold(0.0, f64::max);
    assert!(worst(&plain) > 2.0 * worst(&flat), "without the field {:.3}, with it {:.3}", worst(&plain), worst(&flat));
}
