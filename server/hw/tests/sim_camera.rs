//! The simulated sensor does what its model says: noise of the configured σ (measured
//! frame-to-frame at rest), lighting drift as a gain, 8-bit quantisation, frame pacing, and
//! the exposure against the stage's motion (smeared frames, a free-running queue's stale ones).

use photoservo_core::{ImageU8, Pose};
use photoservo_hw::frame_clock::{FrameTiming, Trigger};
use photoservo_hw::sim_camera::SimScene;
use photoservo_hw::texture::procedural;
use photoservo_hw::{Camera, Drift, SensorModel, SimCamera, SimStage, Stage, StageSpeed, TravelLimits};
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

const CLEAN: SensorModel = SensorModel::CLEAN;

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

/// Mean absolute difference of a frame from a clean render, grey levels.
fn off(frame: &ImageU8, clean: &photoservo_core::ImageF32) -> f64 {
    frame.data.iter().zip(&clean.data).map(|(&q, &c)| (q as f64 - c as f64).abs()).sum::<f64>()
        / clean.data.len() as f64
}

fn paced(trigger: Trigger, fps: f64, exposure_ms: u64, readout_ms: u64, speed: StageSpeed) -> (SimStage, SimCamera) {
    let stage = SimStage::new(TravelLimits::table1(), speed, Pose::ZERO);
    let timing = FrameTiming {
        exposure: Duration::from_millis(exposure_ms),
        readout: Duration::from_millis(readout_ms),
        trigger,
    };
    let sensor = SensorModel { fps, realtime: true, timing, ..CLEAN };
    let cam = SimCamera::new(scene(), sensor, Box::new(stage.handle()), 9);
    (stage, cam)
}

/// A frame exposed while the plate moves is the mean of the plate along its path, not a still
/// of either end: against the mean of 64 clean renders along the straight line the stage
/// travels (its documented motion), it is within 1.5 grey levels; from either end's still it
/// is several times further. The next frame, once the stage has settled, is the target's still.
#[test]
fn a_frame_exposed_during_a_move_is_smeared_along_the_path() {
    let speed = StageSpeed { linear_m_s: 0.01, angular_rad_s: 1.0 };
    // 100 µm at 10 mm/s: 10 ms, the exposure's length.
    let (mut stage, mut cam) = paced(Trigger::Software, 50.0, 10, 1, speed);
    let (a, b) = (Pose::ZERO, Pose { x: 100e-6, ..Pose::ZERO });
    let mut f = ImageU8::new(128, 128);
    stage.move_to(&b).unwrap();
    cam.grab(&mut f).unwrap();
    let mut clean = photoservo_core::ImageF32::new(128, 128);
    let mut path = photoservo_core::ImageF32::new(128, 128);
    for j in 0..64 {
        let q = Pose { x: b.x * (j as f64 + 0.5) / 64.0, ..Pose::ZERO };
        cam.render_clean(&q, &mut clean);
        path.data.iter_mut().zip(&clean.data).for_each(|(p, &c)| *p += c / 64.0);
    }
    let along = off(&f, &path);
    cam.render_clean(&a, &mut clean);
    let from_a = off(&f, &clean);
    cam.render_clean(&b, &mut clean);
    let from_b = off(&f, &clean);
    assert!(along < 1.5, "the smeared frame is {along:.2} grey levels off the path's mean");
    assert!(from_a > 3.0 * along && from_b > 3.0 * along, "path {along:.2}, start {from_a:.2}, target {from_b:.2}");
    stage.wait_settled(Duration::from_secs(1)).unwrap();
    cam.discard_before(Instant::now()).unwrap();
    cam.grab(&mut f).unwrap();
    assert!(off(&f, &clean) < 0.3, "after the settle: the target's still");
}

/// A free-running camera's queue, read after a move, hands out a frame exposed before the move
/// ended (stale: the start's still, nowhere near the target's); told the settle's instant, it
/// hands out one exposed after it, the target's still.
#[test]
fn a_free_running_camera_delivers_stale_frames_unless_told_the_settle() {
    let speed = StageSpeed { linear_m_s: 0.01, angular_rad_s: 1.0 };
    let b = Pose { x: 200e-6, ..Pose::ZERO };
    for told in [false, true] {
        let (mut stage, mut cam) = paced(Trigger::FreeRunning { buffers: 4 }, 100.0, 5, 2, speed);
        let mut f = ImageU8::new(128, 128);
        cam.grab(&mut f).unwrap();
        stage.move_to(&b).unwrap();
        stage.wait_settled(Duration::from_secs(1)).unwrap();
        let settled = Instant::now();
        std::thread::sleep(Duration::from_millis(40));
        if told {
            cam.discard_before(settled).unwrap();
        }
        cam.grab(&mut f).unwrap();
        let e = cam.last_exposure().unwrap();
        let mut clean = photoservo_core::ImageF32::new(128, 128);
        cam.render_clean(&b, &mut clean);
        let from_b = off(&f, &clean);
        if told {
            assert!(e.start >= settled, "exposed after the settle");
            assert!(from_b < 0.3, "the target's still ({from_b:.2} off)");
        } else {
            assert!(e.start < settled, "the queue's oldest frame predates the settle");
            assert!(from_b > 3.0, "a stale frame is not the target's still ({from_b:.2} off)");
        }
    }
}
