//! Never a stale frame: a servo run on a free-running camera whose buffer queue keeps frames
//! exposed during the moves, and which ignores being told the settle (as a camera driver that
//! cannot flush would). Truth the loop does not share: every image the loop used is compared
//! with a clean render of the plate where it truly stood for that iteration (noise-free
//! sensor, stage without landing errors: the reported pose is the true one), by a second
//! simulated camera on the same scene.

use photoservo::config::ScenarioFile;
use photoservo::servo_loop::{self, Control, LoopConfig, Outcome, Processing, Processor};
use photoservo_core::criteria::Monitor;
use photoservo_core::servo::Servo;
use photoservo_core::{ImageF32, ImageU8};
use photoservo_hw::{Camera, CameraError, Exposure, Stage};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A camera that delivers what it has queued whatever it is told.
struct Forgetful<C>(C);

impl<C: Camera> Camera for Forgetful<C> {
    fn size(&self) -> (usize, usize) {
        self.0.size()
    }
    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        self.0.grab(out)
    }
    fn last_exposure(&self) -> Option<Exposure> {
        self.0.last_exposure()
    }
    fn discard_before(&mut self, _t: Instant) -> Result<(), CameraError> {
        Ok(())
    }
}

const LAB: &str = r#"
description = "a free-running camera's queue against the servo"
method = "default"
[initial]
x_um = 150.0
y_um = -120.0
z_um = -300.0
rz_deg = 1.0
[lab.sensor]
noise_sigma = 0.0
fps = 100
realtime = true
exposure_ms = 4
readout_ms = 3
trigger = "free_running"
buffers = 4
[lab.stage]
speed_mm_s = 5.0
angular_speed_deg_s = 20.0
settle_tau_ms = 1
[servo]
frames = 1
frames_fine = 1
desired_frames = 1
"#;

/// Mean absolute difference, grey levels.
fn mad(a: &ImageF32, b: &ImageF32) -> f64 {
    a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a.data.len() as f64
}

#[test]
fn a_run_on_a_camera_that_keeps_stale_frames_uses_none_of_them() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let sc = ScenarioFile::parse(LAB).unwrap().resolve(root).unwrap();
    let tex = Arc::new(photoservo::sim::texture(&sc.lab).unwrap());
    let (mut stage, cam) = photoservo::sim::devices(&sc.lab, tex.clone(), sc.desired, 7);
    let (_, mut truth) = photoservo::sim::devices(&sc.lab, tex, sc.desired, 8);
    let mut cam = Forgetful(cam);
    let (w, h) = cam.size();
    let mut proc = Processor::new(w, h, Processing { median_window: None, gaussian_sigma: None });
    let settle = Duration::from_secs(5);
    stage.wait_settled(settle).unwrap();
    let (desired, _) = proc.acquire_after(&mut cam, 1, Instant::now()).unwrap();
    let desired = desired.clone();

    // The hazard is real: after a move, this camera hands out a frame of where the plate was.
    stage.move_to(&sc.initial).unwrap();
    stage.wait_settled(settle).unwrap();
    std::thread::sleep(Duration::from_millis(30));
    let mut clean = ImageF32::new(w, h);
    truth.render_clean(&sc.initial, &mut clean);
    let unchecked = proc.acquire(&mut cam, 1).unwrap().clone();
    assert!(mad(&unchecked, &clean) > 2.0, "a stale frame: {:.2} grey levels off the plate", mad(&unchecked, &clean));

    let mut servo = Servo::new(sc.servo.params, sc.lab.believed, &desired, sc.desired);
    let model = servo.bound_model(0.29, 1, sc.lab.stage_spread());
    let mut monitor = Monitor::new(sc.servo.stop, sc.servo.divergence);
    let cfg = LoopConfig {
        frames: 1,
        bound: model.total(1),
        frames_fine: 1,
        bound_fine: model.total(1),
        consecutive: 3,
        settle_timeout: settle,
    };
    let (mut worst, mut stale, mut iterations) = (0.0f64, 0u32, 0usize);
    let outcome = servo_loop::run(
        &mut stage,
        &mut cam,
        &mut servo,
        &mut monitor,
        &mut proc,
        &cfg,
        &mut |it, img| {
            truth.render_clean(&it.pose, &mut clean);
            worst = worst.max(mad(img, &clean));
            stale += it.stale_frames;
            iterations += 1;
            Control::Continue
        },
        &mut || Control::Continue,
    );
    assert!(matches!(outcome, Outcome::Converged(_)), "{outcome:?} after {iterations} iterations");
    assert!(stale > 0, "the queue's stale frames were seen and refused");
    // A frame of the pose it was taken at differs from its clean render by the rounding alone.
    assert!(worst <= 0.5, "every used image is of the plate where it stood: worst {worst:.3} grey levels off");
    let end = stage.pose().unwrap().minus(&sc.desired).to_um_deg();
    assert!(end[..3].iter().all(|e| e.abs() < 0.05), "converged to {end:?}");
}
