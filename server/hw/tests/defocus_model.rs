//! The servo's defocus term (photoservo_core::defocus: ∂I/∂Z = k(Z) ∇²I from the heat equation)
//! against the simulated microscope, which it does not share: the truth draws the blur as a
//! ladder of Gaussian images blended per pixel. Under parallel projection, where stage z moves
//! nothing in the image, the change of the truth's image with stage z must be what the model
//! predicts; and the precision bound must see z through blur off focus and not at exact focus
//! (where the blur's first derivative vanishes).

use photoservo_core::defocus::{BelievedOptics, Defocus, didz_into};
use photoservo_core::filters::Roi;
use photoservo_core::render::Texture;
use photoservo_core::servo::{Geometry, Servo, ServoParams};
use photoservo_core::{ImageF32, Pose, Projection};
use photoservo_hw::optics::Optics;
use photoservo_hw::sim_camera::SimScene;
use photoservo_hw::{SensorModel, SimCamera, SimStage, StageSpeed, TravelLimits};
use std::sync::Arc;

const CLEAN: SensorModel = SensorModel::CLEAN;
const NA: f64 = 0.05;

/// A parallel camera of 2 µm object pixels looking straight down (the seed's bench otherwise).
fn parallel_geometry(focus_offset_m: f64) -> Geometry {
    let mut g = photoservo_core::testing::bench_geometry(128, 0.0, 0.0);
    g.camera.projection = Projection::Parallel;
    g.camera.intrinsics.px = 5e5;
    g.camera.intrinsics.py = 5e5;
    g.optics = BelievedOptics { numerical_aperture: NA, focus_offset_m, flat_field: None };
    g
}

/// Smooth random-looking texture (sum of incommensurate waves), 1 µm texels.
fn texture() -> Texture {
    let n = 1024;
    let data = (0..n * n)
        .map(|k| {
            let (x, y) = ((k % n) as f32, (k / n) as f32);
            128.0
                + 35.0 * (0.21 * x + 0.05 * y).sin()
                + 30.0 * (0.13 * y - 0.07 * x).cos()
                + 20.0 * (0.37 * x + 0.29 * y).sin()
        })
        .collect();
    Texture { image: ImageF32::from_vec(n, n, data), texel_x: 1e-6, texel_y: 1e-6 }
}

/// The truth's optics focused `focus_offset_m` above the surface at q = 0.
fn camera(g: &Geometry) -> SimCamera {
    let optics = Optics {
        numerical_aperture: NA,
        focal_plane_z_m: g.surface_depth_on_axis(&Pose::ZERO) - g.optics.focus_offset_m,
        ..Optics::IDEAL
    };
    let scene = Arc::new(SimScene { truth: *g, texture: texture(), background: 60.0, optics, relief: None });
    let stage = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO);
    SimCamera::new(scene, CLEAN, Box::new(stage.handle()), 1)
}

fn render(cam: &mut SimCamera, g: &Geometry, z: f64) -> ImageF32 {
    let mut out = ImageF32::new(g.camera.width, g.camera.height);
    cam.render_clean(&Pose { z, ..Pose::ZERO }, &mut out);
    out
}

/// Stage z up is the surface nearer the camera (the convention the sign rests on).
#[test]
fn raising_the_stage_brings_the_surface_nearer() {
    let g = parallel_geometry(50e-6);
    let dz = 10e-6;
    let change = g.surface_depth_on_axis(&Pose { z: dz, ..Pose::ZERO }) - g.surface_depth_on_axis(&Pose::ZERO);
    assert!((change + dz).abs() < 1e-12, "depth change {change}");
}

#[test]
fn the_truths_change_with_depth_is_the_models() {
    for focus in [-50e-6, 50e-6] {
        let g = parallel_geometry(focus);
        let mut cam = camera(&g);
        // Around a pose 30 µm off the desired one, on the focus' side: σ from 1.25 px to ~0.5.
        let (z0, h) = (focus.signum() * 20e-6, 2e-6);
        let (lo, mid, hi) = (render(&mut cam, &g, z0 - h), render(&mut cam, &g, z0), render(&mut cam, &g, z0 + h));
        let def = Defocus::new(&g.optics, g.surface_depth_on_axis(&Pose::ZERO)).unwrap();
        let depth = g.camera.depth_field(&g.camera_from_specimen(&Pose { z: z0, ..Pose::ZERO }));
        let roi = Roi::inset(128, 128, 8);
        let mut didz = ImageF32::new(128, 128);
        didz_into(&def, &g.camera, &depth, &roi, &mid, &mut didz);
        // dI/d(stage z) = −∂I/∂Z.
        let (mut num, mut den, mut dot) = (0.0f64, 0.0f64, 0.0f64);
        for v in roi.y0..roi.y1 {
            for u in roi.x0..roi.x1 {
                let p = v * 128 + u;
                let fd = (hi.data[p] - lo.data[p]) as f64 / (2.0 * h);
                let model = -(didz.data[p] as f64);
                num += (fd - model).powi(2);
                den += fd * fd;
                dot += fd * model;
            }
        }
        let rel = (num / den).sqrt();
        assert!(dot > 0.0, "focus {focus}: the model's sign");
        assert!(rel < 0.3, "focus {focus}: relative RMS mismatch {rel:.3}");
    }
}

fn servo(g: Geometry, des: &ImageF32) -> Servo {
    let params =
        ServoParams { max_step: [1e-3, 1e-3, 1e-3, 0.03, 0.03, 0.06], defocus: true, ..ServoParams::default() };
    Servo::new(params, g, des, Pose::ZERO)
}

#[test]
fn z_is_bounded_through_blur_off_focus_and_not_in_focus() {
    let off = parallel_geometry(50e-6);
    let des = render(&mut camera(&off), &off, 0.0);
    let bound = servo(off, &des).precision_bound(2.0, 1, 1);
    assert!(bound[2].is_finite() && bound[2] < 5e-6, "z bound off focus {:?}", bound[2]);
    let mut without = servo(off, &des);
    without = {
        let mut p = *without.params();
        p.defocus = false;
        Servo::new(p, off, &des, Pose::ZERO)
    };
    assert!(without.precision_bound(2.0, 1, 1)[2].is_infinite(), "geometry alone cannot see z here");
    let focused = parallel_geometry(0.0);
    let des = render(&mut camera(&focused), &focused, 0.0);
    assert!(servo(focused, &des).precision_bound(2.0, 1, 1)[2].is_infinite(), "in exact focus z is unseen");
}
