//! The simulated sensor does what its model says: noise of the configured σ (measured
//! frame-to-frame at rest), lighting drift as a gain, 8-bit quantisation, frame pacing.

use photoservo_core::{ImageU8, Pose};
use photoservo_hw::sim_camera::SimScene;
use photoservo_hw::texture::procedural;
use photoservo_hw::{Camera, Drift, SensorModel, SimCamera, SimStage, StageSpeed, TravelLimits};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn scene() -> Arc<SimScene> {
    Arc::new(SimScene {
        truth: photoservo_core::testing::bench_geometry(128, 0.0, 0.0),
        texture: procedural(3, 6e-3, 6e-3, 10e-6),
        background: 60.0,
        optics: photoservo_hw::optics::Optics::IDEAL,
        relief: None,
    })
}

fn camera(sensor: SensorModel) -> SimCamera {
    let stage = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO);
    SimCamera::new(scene(), sensor, Box::new(stage.handle()), 9)
}

const CLEAN: SensorModel =
    SensorModel { noise_sigma: 0.0, blur_sigma_px: 0.0, drift: None, fps: 30.0, realtime: false };

#[test]
fn noise_has_the_configured_sigma() {
    let mut cam = camera(SensorModel { noise_sigma: 2.0, ..CLEAN });
    let (mut a, mut b) = (ImageU8::new(128, 128), ImageU8::new(128, 128));
    cam.grab(&mut a).unwrap();
    cam.grab(&mut b).unwrap();
    // The difference of two frames at rest has variance 2σ² (+ quantisation, ≈ 2/12).
    let n = a.data.len() as f64;
    let var = a.data.iter().zip(&b.data).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum::<f64>() / n;
    let sigma = (var / 2.0 - 1.0 / 12.0).sqrt();
    assert!((sigma - 2.0).abs() < 0.1, "measured σ {sigma}");
}

#[test]
fn clean_frames_are_deterministic_and_quantised_render() {
    let mut cam = camera(CLEAN);
    let (mut a, mut b) = (ImageU8::new(128, 128), ImageU8::new(128, 128));
    cam.grab(&mut a).unwrap();
    cam.grab(&mut b).unwrap();
    assert_eq!(a, b);
    let mut clean = photoservo_core::ImageF32::new(128, 128);
    cam.render_clean(&Pose::ZERO, &mut clean);
    for (&q, &c) in a.data.iter().zip(&clean.data) {
        assert!((q as f32 - c).abs() <= 0.5 + 1e-4);
    }
}

#[test]
fn drift_scales_the_image() {
    // A quarter period at 30 fps over a 0.4 s period: frame 3 is at the gain's peak.
    let drift = Drift { gain_amplitude: 0.3, offset_amplitude: 0.0, period_s: 0.4 };
    let mut cam = camera(SensorModel { drift: Some(drift), ..CLEAN });
    let mut frames = vec![ImageU8::new(128, 128); 4];
    for f in frames.iter_mut() {
        cam.grab(f).unwrap();
    }
    // Pixels that the peak gain does not push past 255.
    let keep: Vec<usize> = (0..frames[0].data.len()).filter(|&i| frames[0].data[i] < 180).collect();
    let mean = |i: &ImageU8| keep.iter().map(|&k| i.data[k] as f64).sum::<f64>() / keep.len() as f64;
    let g = 1.0 + 0.3 * (2.0 * std::f64::consts::PI * 3.0 / 30.0 / 0.4).sin();
    let ratio = mean(&frames[3]) / mean(&frames[0]);
    assert!((ratio - g).abs() < 0.01, "ratio {ratio}, expected {g}");
}

#[test]
fn realtime_grabs_are_paced_at_the_frame_rate() {
    let mut cam = camera(SensorModel { fps: 100.0, realtime: true, ..CLEAN });
    let mut f = ImageU8::new(128, 128);
    cam.grab(&mut f).unwrap();
    let t = Instant::now();
    for _ in 0..5 {
        cam.grab(&mut f).unwrap();
    }
    assert!(t.elapsed() >= Duration::from_millis(48), "5 frames at 100 fps took {:?}", t.elapsed());
}

#[test]
fn wrong_buffer_size_is_a_typed_error() {
    let mut cam = camera(CLEAN);
    let mut f = ImageU8::new(64, 64);
    assert!(matches!(cam.grab(&mut f), Err(photoservo_hw::CameraError::Size { .. })));
}
