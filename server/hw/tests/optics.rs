//! The simulated optics against closed forms we did not derive from the code: the defocus
//! blur of an edge against the thin-lens (geometric) blur circle r = |Z − Z_f| tan(asin NA)
//! at each edge's own depth on a tilted specimen; the image of a dot grid against the
//! Brown-Conrady formula applied to the ideal positions; the brightness of a flat specimen
//! against the cos⁴ law with the stated corner loss.

use nalgebra::Vector3;
use photoservo_core::render::Texture;
use photoservo_core::servo::Geometry;
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::optics::Optics;
use photoservo_hw::sim_camera::SimScene;
use photoservo_hw::{SensorModel, SimCamera, SimStage, StageSpeed, TravelLimits};
use std::sync::Arc;

const CLEAN: SensorModel = SensorModel::CLEAN;

fn texture(w: usize, h: usize, texel: f64, f: impl Fn(usize, usize) -> f32) -> Texture {
    let data = (0..w * h).map(|k| f(k % w, k / w)).collect();
    Texture { image: ImageF32::from_vec(w, h, data), texel_x: texel, texel_y: texel }
}

fn image(truth: Geometry, tex: Texture, optics: Optics) -> ImageF32 {
    let scene = Arc::new(SimScene { truth, texture: tex, background: 60.0, optics, relief: None });
    let stage = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO);
    let mut cam = SimCamera::new(scene, CLEAN, Box::new(stage.handle()), 1);
    let mut out = ImageF32::new(truth.camera.width, truth.camera.height);
    cam.render_clean(&Pose::ZERO, &mut out);
    out
}

/// Depth along the optical axis of the specimen point seen at pixel (u, v), at q = 0.
fn depth_at(g: &Geometry, u: f64, v: f64) -> f64 {
    let d = g.camera.depth_field(&g.camera_from_specimen(&Pose::ZERO));
    let (x, y) = g.camera.normalized(u, v);
    1.0 / d.at(x, y)
}

/// σ of an edge's blur along column u around row v0: the second moment of the profile's
/// derivative, less the 1/12 px² a one-pixel difference adds.
fn edge_sigma(img: &ImageF32, u: usize, v0: usize, half: usize) -> (f64, f64) {
    let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for v in v0 - half..v0 + half {
        let d = (img.get(u, v + 1) - img.get(u, v)).abs() as f64;
        let c = v as f64 + 0.5;
        s0 += d;
        s1 += d * c;
        s2 += d * c * c;
    }
    let mean = s1 / s0;
    ((s2 / s0 - mean * mean - 1.0 / 12.0).max(0.0).sqrt(), mean)
}

#[test]
fn defocus_follows_the_thin_lens_blur_circle_at_every_depth() {
    // Tilted 20° about the camera's x axis, still aimed at the specimen's centre: the depth
    // changes along the image rows.
    let mut g = photoservo_core::testing::bench_geometry(256, 0.0, 20.0);
    let r = g.eye.camera_from_stage.rotation;
    let centre = Vector3::new(0.0, 0.0, 0.8e-3) - (r.inverse() * Vector3::z()) * 50e-3;
    g.eye.camera_from_stage.translation.vector = -(r * centre);
    let na = 0.2;
    let z_axis = depth_at(&g, g.camera.intrinsics.u0, g.camera.intrinsics.v0);
    let optics = Optics { numerical_aperture: na, focal_plane_z_m: z_axis - 0.4e-3, ..Optics::IDEAL };
    // Horizontal stripes 1.2 mm wide (about 60 pixels), sharp: 2 µm texels.
    let tex = texture(4000, 4000, 2e-6, |_, j| if (j / 600) % 2 == 0 { 50.0 } else { 200.0 });
    let img = image(g, tex, optics);
    let u = 128;
    let mut checked = 0;
    let mut sigmas = Vec::new();
    // Every edge along the column (a sign change of the profile's slope region).
    let mut v = 20;
    while v < 236 {
        let (a, b) = (img.get(u, v - 12) as f64, img.get(u, v + 12) as f64);
        let (lo, hi) = (img.get(u, v - 1) as f64, img.get(u, v + 1) as f64);
        if (a - b).abs() > 100.0 && (hi - lo).abs() > 2.0 {
            let (s, at) = edge_sigma(&img, u, v, 26.min(v - 1).min(253 - v));
            let z = depth_at(&g, u as f64, at);
            // The blur circle's radius in object space, in pixels of that depth, and its σ.
            let r_px = (z - optics.focal_plane_z_m).abs() * na.asin().tan() / (z / g.camera.intrinsics.px);
            let want = r_px / 2.0;
            assert!((s - want).abs() < 0.1 * want + 0.15, "edge at v = {at:.1}: σ {s:.3} px, thin lens {want:.3} px");
            sigmas.push(s);
            checked += 1;
            v += 30;
        } else {
            v += 1;
        }
    }
    assert!(checked >= 3, "{checked} edges found");
    let (lo, hi) = sigmas.iter().fold((f64::MAX, 0.0f64), |(a, b), &s| (a.min(s), b.max(s)));
    assert!(hi > 1.5 * lo, "the blur varies with depth across the tilted specimen: {sigmas:?}");
}

/// Bright 3 × 3 texel dots on a grid, their centroids found in the image.
fn centroid(img: &ImageF32, u: f64, v: f64, half: i64) -> (f64, f64) {
    let (mut s0, mut su, mut sv) = (0.0, 0.0, 0.0);
    for j in (v as i64 - half)..=(v as i64 + half) {
        for i in (u as i64 - half)..=(u as i64 + half) {
            let p = (img.get(i as usize, j as usize) as f64 - 50.0).max(0.0);
            s0 += p;
            su += p * i as f64;
            sv += p * j as f64;
        }
    }
    (su / s0, sv / s0)
}

#[test]
fn distortion_moves_points_as_brown_conrady_says() {
    let g = photoservo_core::testing::bench_geometry(256, 0.0, 0.0);
    let (k1, k2) = (4.0, 30.0);
    // Dots every 0.8 mm (40 pixels), 60 µm wide, on a dark specimen.
    let texel = 20e-6;
    let tex = texture(600, 600, texel, |i, j| if i % 40 < 3 && j % 40 < 3 { 250.0 } else { 50.0 });
    let ideal = image(g, tex.clone(), Optics::IDEAL);
    let warped = image(g, tex, Optics { distortion_k1: k1, distortion_k2: k2, ..Optics::IDEAL });
    let k = g.camera.intrinsics;
    let mut checked = 0;
    for j in (14..242).step_by(2) {
        for i in (14..242).step_by(2) {
            // A dot's centre in the ideal image: a local maximum above the background.
            let p = ideal.get(i, j);
            if p < 150.0
                || [(-2i64, 0i64), (2, 0), (0, -2), (0, 2)]
                    .iter()
                    .any(|(a, b)| ideal.get((i as i64 + a) as usize, (j as i64 + b) as usize) > p)
            {
                continue;
            }
            let (ui, vi) = centroid(&ideal, i as f64, j as f64, 3);
            let (x, y) = ((ui - k.u0) / k.px, (vi - k.v0) / k.py);
            let r2 = x * x + y * y;
            let f = 1.0 + k1 * r2 + k2 * r2 * r2;
            let (ud, vd) = (k.u0 + x * f * k.px, k.v0 + y * f * k.py);
            if !(8.0..248.0).contains(&ud) || !(8.0..248.0).contains(&vd) {
                continue;
            }
            let (uw, vw) = centroid(&warped, ud.round(), vd.round(), 4);
            assert!(
                (uw - ud).hypot(vw - vd) < 0.15,
                "dot at ({ui:.1}, {vi:.1}): seen at ({uw:.2}, {vw:.2}), formula ({ud:.2}, {vd:.2})"
            );
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked} dots checked");
}

#[test]
fn vignetting_is_the_cos4_law_with_the_stated_corner_loss() {
    let mut g = photoservo_core::testing::bench_geometry(200, 0.0, 0.0);
    g.camera.intrinsics.u0 = 90.0; // off-centre: the farthest corner is (199, 199)
    let v = 0.3;
    let tex = texture(800, 800, 20e-6, |_, _| 200.0);
    let img = image(g, tex, Optics { vignetting: v, ..Optics::IDEAL });
    let k = g.camera.intrinsics;
    let rho_c = (199.0 - k.u0).hypot(199.0 - k.v0);
    assert!((img.get(199, 199) as f64 / 200.0 - (1.0 - v)).abs() < 1e-3, "corner {}", img.get(199, 199));
    assert!((img.get(90, 100) as f64 - 200.0).abs() < 0.05, "centre {}", img.get(90, 100));
    // cos⁴ law: 1 / (1 + (ρ/F)²)², F from the corner.
    let f = rho_c / ((1.0 - v).powf(-0.5) - 1.0).sqrt();
    for (u, w) in [(0usize, 0usize), (150, 20), (10, 180)] {
        let rho = (u as f64 - k.u0).hypot(w as f64 - k.v0);
        let want = 200.0 / (1.0 + (rho / f).powi(2)).powi(2);
        assert!((img.get(u, w) as f64 - want).abs() < 0.05, "({u}, {w}): {} vs {want}", img.get(u, w));
    }
}

/// A distortion that folds the field is refused by name before any image is drawn (it used to
/// size the render margin from an infinite undistorted position); the same k1 is a mild 1 %
/// barrel under the perspective normalisation.
#[test]
fn a_distortion_that_folds_the_field_is_refused() {
    use photoservo_hw::optics::check_distortion;
    let mut g = photoservo_core::testing::bench_geometry(512, 0.0, 0.0);
    assert!(check_distortion(-0.5, 0.0, &g.camera).is_ok());
    assert!(check_distortion(0.8, 0.3, &g.camera).is_ok());
    g.camera.projection = photoservo_core::Projection::Parallel;
    let e = check_distortion(-0.5, 0.0, &g.camera).unwrap_err();
    assert!(e.contains("folds"), "{e}");
    assert!(check_distortion(-0.005, 0.0, &g.camera).is_ok());
}
