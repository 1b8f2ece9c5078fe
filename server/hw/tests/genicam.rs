//! The GenICam camera against Aravis's own fake camera (a GenICam device implemented by Aravis
//! from its own XML description, with its own test pattern): our one camera test against an
//! implementation we did not write. Open, set exposure, gain and region of interest and read
//! them back from the device, stream 100 frames with the camera's timestamps, time out, drop
//! the device mid-stream and recover, and a camera that is not there failing cleanly.
//!
//! Run with `cargo test -p photoservo-hw --features genicam --test genicam` (Debian's
//! libaravis-dev); `tests/run` does.
#![cfg(feature = "genicam")]

use photoservo_core::ImageU8;
use photoservo_hw::genicam_camera::{GenicamCamera, GenicamSettings, GenicamTrigger};
use photoservo_hw::pixel::PixelFormat;
use photoservo_hw::{Camera, CameraError};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The fake interface is process-wide: one test at a time uses it.
static FAKE: Mutex<()> = Mutex::new(());

fn settings() -> GenicamSettings {
    GenicamSettings {
        device: Some("Fake_1".into()),
        exposure_us: Some(5000.0),
        gain_db: Some(2.0),
        roi: Some([64, 32, 256, 192]),
        binning: None,
        trigger: GenicamTrigger::FreeRunning,
        timeout: Duration::from_secs(2),
    }
}

/// Free-running, the fake camera's buffers queue while nobody grabs: after a pause the next
/// buffer arrived before the grab (by Aravis's own system timestamp, on the wall clock), a
/// stale frame. Told an instant, the camera waits past every buffer that may have been exposed
/// before it.
#[test]
fn the_fake_cameras_queued_frames_are_stale_until_discarded() {
    let _one = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    let mut cam = GenicamCamera::open(settings()).unwrap();
    let mut img = ImageU8::new(256, 192);
    cam.grab(&mut img).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let before = Instant::now();
    cam.grab(&mut img).unwrap();
    let e = cam.last_exposure().expect("Aravis stamps each buffer's arrival");
    assert!(e.end < before, "a queued buffer arrived before the grab: stale");
    assert!(before.duration_since(e.end) < Duration::from_secs(2), "on this host's clock: {:?}", before - e.end);
    std::thread::sleep(Duration::from_millis(300));
    let settled = Instant::now();
    cam.discard_before(settled).unwrap();
    cam.grab(&mut img).unwrap();
    let e = cam.last_exposure().unwrap();
    assert!(
        e.start >= settled,
        "exposed after the instant: {:?} before it",
        settled.saturating_duration_since(e.start)
    );
}

/// With a software trigger, each grab starts its own exposure: the frame's exposure begins at
/// the grab, however long the camera sat idle, and frame after frame comes in turn.
#[test]
fn the_fake_camera_exposes_on_a_software_trigger() {
    let _one = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    let s = GenicamSettings { trigger: GenicamTrigger::Software, ..settings() };
    let mut cam = GenicamCamera::open(s).unwrap();
    let mut img = ImageU8::new(256, 192);
    let mut stamps = Vec::new();
    for k in 0..10 {
        if k == 5 {
            std::thread::sleep(Duration::from_millis(300));
        }
        let before = Instant::now();
        cam.grab(&mut img).unwrap();
        let e = cam.last_exposure().unwrap();
        assert!(e.start >= before, "frame {k}: exposed after its grab");
        assert_eq!(e.end - e.start, Duration::from_millis(5), "the exposure time read back");
        stamps.push(cam.timestamp_ns().unwrap());
    }
    assert!(stamps.windows(2).all(|w| w[1] > w[0]), "one new frame per trigger: {stamps:?}");
}

#[test]
fn the_fake_camera_streams_with_its_settings_and_timestamps() {
    let _one = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    let mut cam = GenicamCamera::open(settings()).unwrap();
    assert_eq!(cam.size(), (256, 192), "the region of interest is the frame");
    assert_eq!(cam.format(), PixelFormat::Mono8);
    let (exposure, gain, roi) = cam.readback().unwrap();
    assert!((exposure - 5000.0).abs() < 1.0, "exposure read back from the device: {exposure}");
    assert!((gain - 2.0).abs() < 0.01, "gain read back: {gain}");
    assert_eq!(roi, [64, 32, 256, 192]);
    assert!(cam.name.contains("Aravis"), "{}", cam.name);

    let mut img = ImageU8::new(256, 192);
    let mut stamps = Vec::new();
    let mut first = None;
    let mut changed = false;
    for _ in 0..100 {
        cam.grab(&mut img).unwrap();
        stamps.push(cam.timestamp_ns().expect("the camera stamps its frames"));
        let (lo, hi) = img.data.iter().fold((255u8, 0u8), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi > lo, "the test pattern is not flat");
        match &first {
            None => first = Some(img.data.clone()),
            Some(f) => changed |= *f != img.data,
        }
    }
    assert!(stamps.windows(2).all(|w| w[1] > w[0]), "timestamps increase: {stamps:?}");
    assert!(changed, "the fake's pattern moves from frame to frame");

    // A frame of the wrong size is refused before any grab.
    let mut wrong = ImageU8::new(10, 10);
    assert!(matches!(cam.grab(&mut wrong), Err(CameraError::Size { .. })));
}

#[test]
fn a_device_dropped_mid_stream_is_opened_again_and_a_missing_one_is_a_typed_error() {
    let _one = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    let mut cam = GenicamCamera::open(settings()).unwrap();
    let mut img = ImageU8::new(256, 192);
    for _ in 0..5 {
        cam.grab(&mut img).unwrap();
    }
    // Mid-stream, the device goes (a cable pull): the next grab opens it again.
    cam.drop_device();
    cam.grab(&mut img).unwrap();
    let (_, _, roi) = cam.readback().unwrap();
    assert_eq!(roi, [64, 32, 256, 192], "reopened with the same settings");

    for _ in 0..5 {
        cam.grab(&mut img).unwrap();
    }
    // A camera that is not on the bus: a typed error naming it, not a hang or a panic.
    let missing = GenicamSettings { device: Some("photoservo-no-such-camera".into()), ..settings() };
    match GenicamCamera::open(missing) {
        Err(CameraError::Disconnected(m)) => assert!(m.contains("photoservo-no-such-camera"), "{m}"),
        Err(e) => panic!("{e:?}"),
        Ok(_) => panic!("opened a camera that does not exist"),
    }
}

#[test]
fn no_frame_in_time_is_a_timeout() {
    let _one = FAKE.lock().unwrap_or_else(|p| p.into_inner());
    let s = GenicamSettings { timeout: Duration::from_micros(1), ..settings() };
    let mut cam = GenicamCamera::open(s).unwrap();
    let mut img = ImageU8::new(256, 192);
    // The fake streams at its frame rate; a grab right after the start cannot have a frame.
    let r = cam.grab(&mut img);
    assert_eq!(r, Err(CameraError::Timeout(Duration::from_micros(1))));
}
