//! The relief render against closed forms: a wedge relief h = a s is a plane tilted by atan a,
//! which the exact plane renderer draws (with the texture stretched by 1/cos, since the relief
//! lays the texture as seen from above): the two images agree, and so do the depths with the
//! plane's depth field; the random relief has the stated RMS height and is smooth at its scale.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use photoservo_core::render::{Texture, render};
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::relief::{self, Relief};
use photoservo_hw::texture::procedural;

#[test]
fn a_wedge_is_the_tilted_plane() {
    let g = photoservo_core::testing::bench_geometry(192, 3.0, 1.0);
    let tex = procedural(2, 8e-3, 8e-3, 10e-6);
    let c_from_o = g.camera_from_specimen(&Pose::ZERO);
    for a in [0.02f64, -0.05] {
        let theta = a.atan();
        let (mut img, mut depth) = (ImageF32::new(192, 192), ImageF32::new(192, 192));
        relief::render(
            &g.camera,
            &c_from_o,
            &tex,
            60.0,
            &Relief::Wedge { slope_s: a, slope_t: 0.0 },
            &mut img,
            &mut depth,
        );
        // The plane through the origin rotated about t so that s ↦ (s cos θ, t, s sin θ), its
        // texture stretched so that plane coordinate s' samples the texel of s = s' cos θ.
        let tilt =
            Isometry3::from_parts(Default::default(), UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -theta));
        let stretched = Texture { image: tex.image.clone(), texel_x: tex.texel_x / theta.cos(), texel_y: tex.texel_y };
        let mut exact = ImageF32::new(192, 192);
        render(&g.camera, &(c_from_o * tilt), &stretched, 60.0, &mut exact);
        let worst = img.data.iter().zip(&exact.data).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
        assert!(worst < 0.02, "slope {a}: largest difference {worst} grey levels");
        // And the tilt shows: the flat specimen's image differs from it by far more.
        let mut flat = ImageF32::new(192, 192);
        render(&g.camera, &c_from_o, &tex, 60.0, &mut flat);
        let flat_worst = flat.data.iter().zip(&exact.data).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
        assert!(flat_worst > 0.5, "slope {a}: the flat image differs by only {flat_worst}");
        let plane = g.camera.depth_field(&(c_from_o * tilt));
        for (u, v) in [(0usize, 0usize), (191, 40), (96, 96), (20, 170)] {
            let (x, y) = g.camera.normalized(u as f64, v as f64);
            let want = 1.0 / plane.at(x, y);
            let got = depth.get(u, v) as f64;
            assert!((got - want).abs() < 1e-9 + 1e-7 * want, "slope {a} at ({u}, {v}): depth {got} vs {want}");
        }
    }
}

#[test]
fn the_random_relief_has_the_stated_rms_and_scale() {
    let r = Relief::Random { rms_m: 5e-6, scale_m: 1e-3, seed: 4 };
    let n = 400;
    let (mut s2, mut lag_small, mut lag_big) = (0.0, 0.0, 0.0);
    for j in 0..n {
        for i in 0..n {
            let (s, t) = (i as f64 * 0.1e-3 + 0.013e-3, j as f64 * 0.1e-3 + 0.027e-3);
            let h = r.height(s, t);
            s2 += h * h;
            lag_small += (r.height(s + 0.05e-3, t) - h).powi(2);
            lag_big += (r.height(s + 3e-3, t) - h).powi(2);
        }
    }
    let m = (n * n) as f64;
    let rms = (s2 / m).sqrt();
    assert!((rms / 5e-6 - 1.0).abs() < 0.05, "RMS {rms:e}");
    // Smooth: a twentieth of the scale apart the heights barely differ; three scales apart they
    // are independent (the mean square difference of independent values is twice the variance).
    assert!(lag_small / m < 0.02 * s2 / m, "not smooth at its scale");
    assert!((lag_big / m / (2.0 * s2 / m) - 1.0).abs() < 0.1, "not decorrelated beyond its scale");
}
