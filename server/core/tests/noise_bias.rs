//! The image noise's own biases, each checked against the noise-free truth by Monte Carlo:
//! - the desired image's noise attenuates the photometric gain fitted on it (errors in
//!   variables) unless its variance is given, and then the gain is the true one;
//! - the rounding to 8 bits that two frames of one scene share does not attenuate it, and
//!   counting it as noise biased the gain (the honesty study's retina at low contrast ended
//!   2.7 bounds off in z for it);
//! - the noise of the desired image's gradient adds v_g Σ (p_x² L_xᵀL_x + p_y² L_yᵀL_y) to
//!   J_sᵀJ_s in expectation, and `desired_hessian_denoised` takes exactly that out: its mean
//!   over noisy desired images is the noise-free image's H, where the raw H is inflated;
//! - the noisy interaction matrix spreads the end by v(n) v(n*) H⁻¹ v_g G H⁻¹ more than the
//!   images' noise alone, and the bound counts it.

mod common;
use photoservo_core::filters::Roi;
use photoservo_core::precision::{independent_variance, mean_variance};
use photoservo_core::render::render;
use photoservo_core::servo::{Servo, ServoParams, affine_fit};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};

fn params() -> ServoParams {
    ServoParams { border: 10, photometric: true, ..ServoParams::default() }
}

/// Gaussian noise of σ per pixel (Box-Muller on the tests' generator).
fn add_noise(img: &ImageF32, sigma: f64, rng: &mut common::Lcg) -> ImageF32 {
    let mut out = img.clone();
    for v in out.data.iter_mut() {
        let (u1, u2) = (rng.next().max(1e-12), rng.next());
        *v += (sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32;
    }
    out
}

/// A low-contrast view: the texture's grey levels squeezed about 128 by `contrast`.
fn view(contrast: f32) -> (photoservo_core::servo::Geometry, ImageF32) {
    let g = common::geometry(Projection::Perspective, 128, PivotMode::Relative);
    let mut des = ImageF32::new(128, 128);
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &common::smooth_texture(5), 60.0, &mut des);
    des.data.iter_mut().for_each(|v| *v = 128.0 + contrast * (*v - 128.0));
    (g, des)
}

#[test]
fn the_photometric_gain_is_not_attenuated_by_the_desired_images_noise() {
    let (_, clean) = view(0.3);
    let roi = Roi::inset(128, 128, 4);
    let mut rng = common::Lcg(11);
    let sigma = 3.0;
    // The current image: the true gain 1.2 and offset 5 on the noise-free view.
    let mut cur = clean.clone();
    cur.data.iter_mut().for_each(|v| *v = 1.2 * *v + 5.0);
    let (mut raw, mut fixed) = (0.0, 0.0);
    let n = 20;
    for _ in 0..n {
        let des = add_noise(&clean, sigma, &mut rng);
        raw += affine_fit(&cur, &des, &roi, None, 0.0).0 / n as f64;
        fixed += affine_fit(&cur, &des, &roi, None, sigma * sigma).0 / n as f64;
    }
    // The closed form of the attenuation, from the noise-free view's variance.
    let (mut m, mut m2, mut k) = (0.0, 0.0, 0.0);
    for v in roi.y0..roi.y1 {
        for u in roi.x0..roi.x1 {
            let x = clean.data[v * 128 + u] as f64;
            m += x;
            m2 += x * x;
            k += 1.0;
        }
    }
    let var = m2 / k - (m / k).powi(2);
    let attenuated = 1.2 * var / (var + sigma * sigma);
    assert!((raw - attenuated).abs() < 0.02, "raw gain {raw} against the closed form {attenuated}");
    assert!(raw < 1.1, "the noise attenuates it: {raw}");
    assert!((fixed - 1.2).abs() < 0.02, "corrected gain {fixed}");
}

#[test]
fn the_denoised_hessian_is_the_noise_free_images_on_average() {
    let (g, clean) = view(0.5);
    let sigma = 1.5;
    let h_clean = Servo::new(params(), g, &clean, Pose::ZERO).desired_hessian();
    let mut rng = common::Lcg(3);
    let n = 24;
    let (mut raw, mut denoised) = (nalgebra::Matrix6::<f64>::zeros(), nalgebra::Matrix6::<f64>::zeros());
    for _ in 0..n {
        let des = add_noise(&clean, sigma, &mut rng);
        let s = Servo::new(params(), g, &des, Pose::ZERO);
        raw += s.desired_hessian() / n as f64;
        denoised += s.desired_hessian_denoised(mean_variance(sigma, 1)).expect("positive definite") / n as f64;
    }
    // Axis by axis (the diagonal: the information per axis), relative to the noise-free H.
    for i in 0..6 {
        let (c, r, d) = (h_clean[(i, i)], raw[(i, i)], denoised[(i, i)]);
        eprintln!("axis {i}: raw {:.3}, denoised {:.3} of the noise-free H", r / c, d / c);
        assert!(r > 1.1 * c, "axis {i}: the raw H is inflated by the noise ({r} vs {c})");
        assert!((d / c - 1.0).abs() < 0.03, "axis {i}: denoised {d} against noise-free {c}");
    }
}

/// `frames` camera frames of `clean` with noise σ, each rounded to 8 bits as the sensor does,
/// averaged.
fn frames(clean: &ImageF32, sigma: f64, frames: u32, rng: &mut common::Lcg) -> ImageF32 {
    let mut mean = ImageF32::new(clean.width, clean.height);
    for _ in 0..frames {
        let f = add_noise(clean, sigma, rng);
        for (m, v) in mean.data.iter_mut().zip(&f.data) {
            *m += v.round().clamp(0.0, 255.0) / frames as f32;
        }
    }
    mean
}

/// The gain of one camera frame fitted on an 8-frame desired image of the same low-contrast
/// scene (true gain 1), both rounded to 8 bits, mean of 16 pairs: corrected by the desired
/// image's independent variance it is 1 within four standard errors at every sensor noise,
/// from 0.1 (the rounding barely dithered: both frames round alike) to 2 (dithered: the desired
/// image's noise attenuates the raw gain by var/(var + v), which the correction takes out).
/// Corrected by its whole variance v(8), rounding included, the gain at 0.1 is biased by
/// about v/var: what the photometric model then read as a change of contrast and the servo
/// as a change of depth.
#[test]
fn the_rounding_two_frames_share_does_not_attenuate_the_gain() {
    let (_, clean) = view(0.15);
    let roi = Roi::inset(128, 128, 4);
    let mut rng = common::Lcg(7);
    let pairs = 16;
    for sensor in [0.1, 0.5, 2.0] {
        // σ as the model takes it: the sensor's noise and the rounding's q² = 1/12.
        let sigma = (sensor * sensor + 1.0 / 12.0f64).sqrt();
        let (mut sum, mut sum2, mut whole) = (0.0, 0.0, 0.0);
        for _ in 0..pairs {
            let des = frames(&clean, sensor, 8, &mut rng);
            let cur = frames(&clean, sensor, 1, &mut rng);
            let a = affine_fit(&cur, &des, &roi, None, independent_variance(sigma, 8)).0;
            sum += a;
            sum2 += a * a;
            whole += affine_fit(&cur, &des, &roi, None, mean_variance(sigma, 8)).0 / pairs as f64;
        }
        let mean = sum / pairs as f64;
        let se = ((sum2 / pairs as f64 - mean * mean).max(0.0) / (pairs - 1) as f64).sqrt();
        eprintln!("sensor σ {sensor}: gain {mean:.5} ± {se:.5}; with the whole variance {whole:.5}");
        assert!((mean - 1.0).abs() < 4.0 * se + 1e-4, "sensor σ {sensor}: gain {mean} ± {se}");
        if sensor == 0.1 {
            assert!(whole - 1.0 > 10.0 * (se + 1e-4), "the whole variance's bias: {whole}");
        }
    }
}

/// The end's spread against the bound, by Monte Carlo: at the goal, each noisy desired image
/// with its own noisy current image, the step's correction from the goal is where the servo
/// ends, to first order (the mean matrix, the photometric model, the gradient's noise taken out
/// of H, as the product does). Its variance per axis over 256 pairs (standard error about 9 %),
/// against the bound model's σ² at a perfect stage (each pair's own desired image's model,
/// averaged):
/// - on a noisier, lower-contrast view (σ 2, contrast 0.7) the gradients' noise is a good part
///   of H: the bound with the noisy matrix's term is met on every axis (0.75-1.3, 3 standard
///   errors), where without it the ends spread 1.2-1.4 bound² (the term is 15 % of the
///   variance at least on every axis);
/// - on a quiet textured view (σ 0.5, contrast 1) the term is negligible and both agree.
///
/// (Lower contrast at this 128-pixel view puts the tilts' bound beyond the linear model's reach:
/// the honesty study measures that corner on the full camera, `tests/studies/honesty`.)
#[test]
fn the_bound_counts_the_noisy_interaction_matrix() {
    let params = ServoParams { border: 10, photometric: true, ..ServoParams::default() };
    for (contrast, sigma, seed, noisy) in [(0.7f32, 2.0f64, 5u64, true), (1.0, 0.5, 9, false)] {
        let (g, clean) = view(contrast);
        let mut rng = common::Lcg(seed);
        let pairs = 256;
        let (mut ends, mut with, mut without) = ([0.0f64; 6], [0.0; 6], [0.0; 6]);
        for _ in 0..pairs {
            let des = add_noise(&clean, sigma, &mut rng);
            let cur = add_noise(&clean, sigma, &mut rng);
            let mut s = Servo::new(params, g, &des, Pose::ZERO);
            s.set_desired_noise(sigma, 1);
            s.set_current_frames(1);
            let c = s.step(&cur, &Pose::ZERO).correction;
            let model = s.bound_model(sigma, 1, [0.0; 6]).total(1);
            let plain = photoservo_core::precision::BoundModel::new(
                &s.desired_hessian_denoised(mean_variance(sigma, 1)).unwrap(),
                sigma,
                1,
                [0.0; 6],
            )
            .total(1);
            for i in 0..6 {
                ends[i] += c[i] * c[i] / pairs as f64;
                with[i] += model[i].powi(2) / pairs as f64;
                without[i] += plain[i].powi(2) / pairs as f64;
            }
        }
        for i in 0..6 {
            let (rw, ro) = (ends[i] / with[i], ends[i] / without[i]);
            eprintln!(
                "contrast {contrast}, σ {sigma}, axis {i}: the end's variance over the bound² {rw:.2}, without the term {ro:.2}"
            );
        }
        for i in 0..6 {
            let (rw, ro) = (ends[i] / with[i], ends[i] / without[i]);
            assert!((0.75..1.3).contains(&rw), "axis {i}: the end's variance is {rw:.2} bound²");
            if noisy {
                assert!(ro > 1.15 * rw, "axis {i}: the term is material here ({rw:.2} against {ro:.2} without)");
                assert!(ro > 1.2, "axis {i}: without the term the bound is optimistic ({ro:.2})");
            } else {
                assert!((rw / ro - 1.0).abs() < 0.05, "axis {i}: the term is negligible here");
            }
        }
    }
}
