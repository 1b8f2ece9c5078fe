//! The halt, the regression tests of issue 11's finding 3: a halt that waited behind a 100-frame
//! noise map while the stage completed a 10 mm move. Now it reaches the stage at once whatever
//! the control thread is doing (a noise map, a capture, a run, a slow device), and each
//! operation it interrupts ends with a clear outcome and leaves its record.

mod common;
use common::{FIG5, Server, TempDir, call_raw, json, wait_stopped};
use serde_json::Value;
use std::time::{Duration, Instant};

/// Halt waited for a 100-frame noise map and the stage finished its 10 mm move. Now the halt
/// reaches the stage at once whatever the control thread is doing: the noise map (or the
/// capture) in progress ends with 409 "halted", the stage stops where it was, far from the
/// target, and stays stopped.
#[tokio::test]
async fn halt_stops_the_stage_during_a_noise_map_and_a_capture() {
    let d = TempDir::new("hard-halt");
    let srv = Server::start(&common::root().join("tests/configs/slow.toml"), d.path(), &[]);
    let addr = srv.addr;
    for busy in [("/api/noise-map", "{\"frames\": 100}"), ("/api/desired", "{\"frames\": 100}")] {
        let (s, v) = json(addr, "POST", "/api/stage/move", Some("{\"x_um\": -500}")).await;
        assert_eq!(s, 200, "{v}");
        wait_stopped(addr).await;
        // 1 mm at 0.2 mm/s: five seconds of motion.
        let (s, v) = json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 500}")).await;
        assert_eq!(s, 200, "{v}");
        let long = tokio::spawn(async move { json(addr, "POST", busy.0, Some(busy.1)).await });
        tokio::time::sleep(Duration::from_millis(300)).await;
        let (s, v) = json(addr, "POST", "/api/stage/halt", None).await;
        assert_eq!(s, 200, "{v}");
        let (s, v) = long.await.unwrap();
        assert_eq!(s, 409, "{} ends with the halt: {v}", busy.0);
        assert!(v["error"].as_str().unwrap().contains("halted"), "{v}");
        let (_, a) = json(addr, "GET", "/api/state", None).await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (_, b) = json(addr, "GET", "/api/state", None).await;
        let (xa, xb) = (a["pose"]["x_um"].as_f64().unwrap(), b["pose"]["x_um"].as_f64().unwrap());
        assert_eq!(b["motion"], "stopped", "{b}");
        assert_eq!(xa, xb, "the stage stays where the halt stopped it");
        assert!(xb < 300.0, "stopped on the way (x = {xb} µm), not at the 500 µm target");
        // A request made after the halt goes ahead.
        let (s, v) = json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 0}")).await;
        assert_eq!(s, 200, "{v}");
        wait_stopped(addr).await;
    }
}

/// A run halted in the middle: the stage stops, the run ends "stopped" with "halted" in its
/// record, and `last_run.iteration` in the state is the run's recorded iteration count (it
/// was always 0).
#[tokio::test]
async fn a_halted_run_keeps_its_record_and_the_state_its_iteration_count() {
    let d = TempDir::new("hard-last");
    let srv = Server::start(&common::root().join("tests/configs/slow.toml"), d.path(), &[]);
    let addr = srv.addr;
    assert_eq!(json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await.0, 201);
    assert_eq!(json(addr, "POST", "/api/stage/move", Some(FIG5)).await.0, 200);
    wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    let t = Instant::now();
    loop {
        let (_, st) = json(addr, "GET", "/api/state", None).await;
        if st["run"]["iteration"].as_u64().unwrap_or(0) >= 3 {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "{st}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(json(addr, "POST", "/api/stage/halt", None).await.0, 200);
    let t = Instant::now();
    let st = loop {
        let (_, st) = json(addr, "GET", "/api/state", None).await;
        if st["run"].is_null() && st["last_run"]["id"] == id {
            break st;
        }
        assert!(t.elapsed() < Duration::from_secs(30), "{st}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let (_, run) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(run["state"], "stopped", "{run}");
    assert!(run["detail"].as_str().unwrap().contains("halted"), "{run}");
    let n = run["iterations"].as_u64().unwrap();
    assert!(n >= 3, "{run}");
    assert_eq!(st["last_run"]["iteration"].as_u64(), Some(n), "{st}");
    assert_eq!(st["last_run"]["state"], "stopped");
    let (_, tel) = json(addr, "GET", &format!("/api/runs/{id}/telemetry.json"), None).await;
    assert_eq!(tel["telemetry"].as_array().unwrap().len() as u64, n, "the count is the rows recorded");
}

/// A camera that takes 1.5 s per frame (a long exposure, a slow device).
struct SlowCamera(photoservo_hw::sim_camera::SimCamera);
impl photoservo_hw::Camera for SlowCamera {
    fn size(&self) -> (usize, usize) {
        self.0.size()
    }
    fn grab(&mut self, out: &mut photoservo_core::ImageU8) -> Result<(), photoservo_hw::CameraError> {
        std::thread::sleep(Duration::from_millis(1500));
        self.0.grab(out)
    }
}

/// The halt is answered while the control thread is still blocked in a slow device call (a
/// 1.5 s frame of a capture): it does not wait for that thread. The capture then ends "halted"
/// after the frame in flight, and the stage, stopped at the halt, has not moved since.
#[tokio::test]
async fn halt_does_not_wait_for_a_control_thread_blocked_in_a_slow_device() {
    let d = TempDir::new("hard-slowdev");
    let cfg = common::serve_config("slow.toml", "", d.path());
    let tex = std::sync::Arc::new(photoservo::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = photoservo::sim::devices(&cfg.lab, tex, cfg.initial, 7);
    let lab =
        photoservo::server::start(&cfg, Box::new(stage), Box::new(SlowCamera(cam)), common::root().join("static"))
            .unwrap();
    let app = photoservo::server::router(lab.state.clone());
    let (s, r) = common::post(&app, "/api/stage/move", r#"{"x_um": 1000}"#).await;
    assert_eq!(s, 200, "{r}");
    let capture = {
        let app = app.clone();
        tokio::spawn(async move { common::post(&app, "/api/desired", r#"{"frames": 3}"#).await })
    };
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (s, r) = common::post(&app, "/api/stage/halt", "").await;
    assert_eq!(s, 200, "{r}");
    assert!(!capture.is_finished(), "the halt was answered before the control thread's frame ended");
    let pose = |st: Vec<u8>| serde_json::from_slice::<Value>(&st).unwrap()["pose"]["x_um"].as_f64().unwrap();
    let (s, r) = capture.await.unwrap();
    assert_eq!(s, 409, "{r}");
    // The control thread publishes the pose again once it is back in its idle loop.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let x1 = pose(call_raw(&app, "GET", "/api/state", vec![], &[]).await.2);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let x2 = pose(call_raw(&app, "GET", "/api/state", vec![], &[]).await.2);
    assert_eq!(x1, x2, "stopped");
    assert!(x2 < 500.0, "stopped on the way to 1000 µm, at {x2}");
}
