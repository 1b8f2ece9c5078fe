//! The stage's safety promises, tested against the simulated stage's own truth (its true pose,
//! sampled every millisecond from outside the server) and on real sockets and signals:
//!
//! - a refused request never moves the stage, now or later (a request the control thread did
//!   not take in time is withdrawn, never carried out);
//! - a halt stops the stage within one control period of its answer;
//! - every motion is seen (the state and the stream count each move, whoever commands it: a
//!   calibration's twelve included; `/metrics` too) and recorded (a calibration killed with -9
//!   is left `interrupted`);
//! - SIGTERM stops the stage at once whatever the thread is doing;
//! - the travel's limits, given in degrees, are held inside the travel.

mod common;
use common::{FIG5, Server, TempDir, json, root, wait_stopped};
use futures_util::StreamExt;
use photoservo::server;
use photoservo_core::Pose;
use photoservo_hw::sim_stage::SimStageHandle;
use serde_json::Value;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The slow lab's control period: its camera's frame (30 fps).
const CONTROL_PERIOD: Duration = Duration::from_millis(34);

/// An in-process lab on a real socket, and the handle to its stage's true pose.
async fn lab_on_socket(config: &str, data: &std::path::Path) -> (server::Lab, SimStageHandle, SocketAddr) {
    let cfg = common::serve_config(config, "", data);
    let tex = Arc::new(photoservo::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = photoservo::sim::devices(&cfg.lab, tex, cfg.initial, 7);
    let truth = stage.handle();
    let lab = server::start(&cfg, Box::new(stage), Box::new(cam), root().join("static")).unwrap();
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    let app = server::router(lab.state.clone());
    tokio::spawn(server::listener::serve(l, app, lab.state.budget, std::future::pending()));
    (lab, truth, addr)
}

/// The true pose every millisecond, from a thread of its own.
struct Sampler {
    samples: Arc<Mutex<Vec<(Instant, Pose)>>>,
    stop: Arc<AtomicBool>,
}

impl Sampler {
    fn start(truth: SimStageHandle) -> Sampler {
        let (samples, stop) = (Arc::new(Mutex::new(Vec::new())), Arc::new(AtomicBool::new(false)));
        let (s, st) = (samples.clone(), stop.clone());
        std::thread::spawn(move || {
            while !st.load(Ordering::Relaxed) {
                let p = truth.true_pose();
                s.lock().unwrap().push((Instant::now(), p));
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        Sampler { samples, stop }
    }
    /// Whether the true pose changed anywhere in [from, to].
    fn moved_between(&self, from: Instant, to: Instant) -> Option<(Duration, Pose, Pose)> {
        let s = self.samples.lock().unwrap();
        let window: Vec<_> = s.iter().filter(|(t, _)| *t >= from && *t <= to).collect();
        let first = window.first()?;
        window.iter().find(|(_, p)| *p != first.1).map(|(t, p)| (t.duration_since(from), first.1, *p))
    }
    /// The longest time between two samples in [from, to].
    fn longest_gap(&self, from: Instant, to: Instant) -> Duration {
        let s = self.samples.lock().unwrap();
        let window: Vec<_> = s.iter().filter(|(t, _)| *t >= from && *t <= to).map(|(t, _)| *t).collect();
        window.windows(2).map(|w| w[1].duration_since(w[0])).max().unwrap_or_default()
    }
    /// The start times of the true motion's episodes: a change after a rest of 20 ms or more,
    /// a rest being samples that saw the same pose over that long. A gap in the sampling (the
    /// sampler's thread not scheduled for 20 ms on a loaded machine) is no rest: a pose that
    /// changed across it was moving through it, and counting it as a new episode would ask the
    /// stream to announce a move nobody commanded.
    fn motion_starts(&self) -> Vec<Instant> {
        let s = self.samples.lock().unwrap();
        let mut out = Vec::new();
        // The first sample of the current run of equal poses.
        let mut rest_since = s.first().map(|(t, _)| *t);
        for w in s.windows(2) {
            if w[0].1 != w[1].1 {
                if rest_since.is_some_and(|t| w[0].0.duration_since(t) >= Duration::from_millis(20)) {
                    out.push(w[0].0);
                }
                rest_since = Some(w[1].0);
            }
        }
        out
    }
}

impl Drop for Sampler {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// A small deterministic generator for the sequence.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * (self.next() as f64 / (1u64 << 31) as f64)
    }
}

/// Whatever sequence of requests (moves in and out of the travel, malformed bodies, halts in
/// the middle of moves, noise maps, desired images, runs stopped or halted), checked against
/// the stage's true pose: a refused request leaves the plate where it was for 300 ms after its
/// answer; after a halt's answer the plate is still within one control period; and every
/// episode of true motion was announced on the stream (a `stage` message whose `moves` grew)
/// within 200 ms of its start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn whatever_the_requests_a_refusal_never_moves_and_a_halt_always_stops() {
    let start = Instant::now();
    let d = TempDir::new("safety-invariant");
    let (lab, truth, addr) = lab_on_socket("slow.toml", d.path()).await;
    let sampler = Sampler::start(truth);
    // The stream's stage messages: when each arrived and its move count.
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.unwrap();
    let announced: Arc<Mutex<Vec<(Instant, u64)>>> = Arc::default();
    {
        let announced = announced.clone();
        tokio::spawn(async move {
            while let Some(Ok(m)) = ws.next().await {
                if let Ok(t) = m.to_text() {
                    let v: Value = serde_json::from_str(t).unwrap_or_default();
                    if v["type"] == "stage" {
                        announced.lock().unwrap().push((Instant::now(), v["moves"].as_u64().unwrap_or(0)));
                    }
                }
            }
        });
    }
    let (s, v) = json(addr, "POST", "/api/desired", Some(r#"{"frames": 2}"#)).await;
    assert_eq!(s, 201, "{v}");
    let mut rng = Lcg(27);
    let (mut refusals, mut halts, mut accepted) = (0, 0, 0);
    for step in 0..36 {
        wait_stopped(addr).await;
        let small_move = |rng: &mut Lcg| {
            format!(
                r#"{{"x_um": {:.3}, "y_um": {:.3}, "rz_deg": {:.4}}}"#,
                rng.uniform(-60.0, 60.0),
                rng.uniform(-60.0, 60.0),
                rng.uniform(-0.2, 0.2)
            )
        };
        let sent = Instant::now();
        match rng.next() % 7 {
            // Refusals of every kind: outside the travel, malformed, trailing data, wrong type.
            0 | 1 => {
                let body = match rng.next() % 4 {
                    0 => r#"{"z_um": 5000}"#.to_string(),
                    1 => format!("{}garbage", small_move(&mut rng)),
                    2 => r#"{"x_um": "50"}"#.to_string(),
                    _ => r#"{"rz_deg": 1e300}"#.to_string(),
                };
                let (s, v) = json(addr, "POST", "/api/stage/move", Some(&body)).await;
                assert!((400..500).contains(&s), "step {step}: {body} answered {s} {v}");
                let answered = Instant::now();
                tokio::time::sleep(Duration::from_millis(300)).await;
                if let Some((after, a, b)) = sampler.moved_between(sent, answered + Duration::from_millis(300)) {
                    panic!("step {step}: refused {body} ({s}) but the plate moved {after:?} after it: {a:?} -> {b:?}");
                }
                refusals += 1;
            }
            // A move, halted part-way.
            2 | 3 => {
                let body = small_move(&mut rng);
                let (s, v) = json(addr, "POST", "/api/stage/move", Some(&body)).await;
                assert_eq!(s, 200, "{v}");
                accepted += 1;
                tokio::time::sleep(Duration::from_millis(rng.next() % 200)).await;
                let (s, v) = json(addr, "POST", "/api/stage/halt", None).await;
                assert_eq!(s, 200, "{v}");
                let answered = Instant::now();
                tokio::time::sleep(Duration::from_millis(300)).await;
                let after = answered + CONTROL_PERIOD;
                if let Some((t, a, b)) = sampler.moved_between(after, Instant::now()) {
                    panic!("step {step}: the plate moved {t:?} after a control period past the halt: {a:?} -> {b:?}");
                }
                halts += 1;
            }
            // A whole move.
            4 => {
                let (s, v) = json(addr, "POST", "/api/stage/move", Some(&small_move(&mut rng))).await;
                assert_eq!(s, 200, "{v}");
                accepted += 1;
            }
            // A run, then stopped or halted.
            5 => {
                let (s, v) = json(addr, "POST", "/api/runs", Some(r#"{"max_iterations": 40}"#)).await;
                assert_eq!(s, 201, "{v}");
                let id = v["id"].as_i64().unwrap();
                tokio::time::sleep(Duration::from_millis(100 + rng.next() % 300)).await;
                if rng.next() % 2 == 0 {
                    let _ = json(addr, "POST", &format!("/api/runs/{id}/stop"), None).await;
                } else {
                    let (s, _) = json(addr, "POST", "/api/stage/halt", None).await;
                    assert_eq!(s, 200);
                    let answered = Instant::now();
                    tokio::time::sleep(Duration::from_millis(300)).await;
                    if let Some((t, a, b)) = sampler.moved_between(answered + CONTROL_PERIOD, Instant::now()) {
                        panic!("step {step}: a run moved the plate {t:?} after its halt: {a:?} -> {b:?}");
                    }
                    halts += 1;
                }
                let t = Instant::now();
                while json(addr, "GET", "/api/state", None).await.1["run"].is_object() {
                    assert!(t.elapsed() < Duration::from_secs(20), "the run did not end");
                    tokio::time::sleep(Duration::from_millis(30)).await;
                }
            }
            // Device operations that do not move: a short noise map, a desired image.
            _ => {
                let (path, body) = if rng.next() % 2 == 0 {
                    ("/api/noise-map", r#"{"frames": 3}"#)
                } else {
                    ("/api/desired", r#"{"frames": 1}"#)
                };
                let (s, v) = json(addr, "POST", path, Some(body)).await;
                assert!(s == 200 || s == 201, "{path}: {s} {v}");
            }
        }
    }
    wait_stopped(addr).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let announced = announced.lock().unwrap().clone();
    let starts = sampler.motion_starts();
    assert!(starts.len() >= accepted, "{} motion episodes for {accepted} accepted moves", starts.len());
    for t0 in &starts {
        // The count before the motion began, and a message with a larger one soon after. The
        // motion's own announcement is sent when the move is commanded, so it can come before
        // the sampler sees the plate move (3.5 µs before it once): the count before is the one
        // announced before the window a motion's announcement may take, 50 ms.
        let before =
            announced.iter().filter(|(t, _)| *t + Duration::from_millis(50) < *t0).map(|(_, m)| *m).max().unwrap_or(0);
        let seen = announced.iter().any(|(t, m)| {
            *m > before && *t >= *t0 - Duration::from_millis(50) && *t <= *t0 + Duration::from_millis(200)
        });
        if !seen {
            let near: Vec<_> = announced
                .iter()
                .filter(|(t, _)| *t + Duration::from_secs(1) >= *t0 && *t <= *t0 + Duration::from_secs(1))
                .map(|(t, m)| (t.duration_since(start).as_secs_f64(), *m))
                .collect();
            panic!(
                "a motion at {:.3} s was never announced on the stream (moves {before} before it; \
                 the sampler's longest gap in the 100 ms before it {:?}; stage messages within 1 s, \
                 at s and with moves: {near:?})",
                t0.duration_since(start).as_secs_f64(),
                sampler.longest_gap(*t0 - Duration::from_millis(100), *t0 + Duration::from_millis(5)),
            );
        }
    }
    let (_, st) = json(addr, "GET", "/api/state", None).await;
    let (_, metrics) = common::http(addr, "GET", "/metrics", None, None).await;
    let counted = metrics
        .lines()
        .find(|l| l.starts_with("photoservo_stage_moves_total "))
        .and_then(|l| l.split(' ').nth(1)?.parse::<u64>().ok());
    assert_eq!(counted, st["moves"].as_u64(), "/metrics and the state count the same moves");
    eprintln!(
        "{refusals} refusals, {halts} halts, {accepted} moves; {} motion episodes, {} moves counted",
        starts.len(),
        st["moves"]
    );
    drop(lab);
}

/// A move the control thread does not take within its 10 s (it is averaging a 450-frame noise
/// map at 30 fps, 15 s) is answered 503 saying it was withdrawn, and the stage never makes it
/// (before: answered 503 and carried out about 20 s later).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_move_not_taken_in_time_is_withdrawn_and_never_made() {
    let d = TempDir::new("safety-withdrawn");
    let (_lab, truth, addr) = lab_on_socket("slow.toml", d.path()).await;
    let sampler = Sampler::start(truth);
    let start = Instant::now();
    let noise = tokio::spawn(async move { json(addr, "POST", "/api/noise-map", Some(r#"{"frames": 450}"#)).await });
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(FIG5)).await;
    assert_eq!(s, 503, "{v}");
    assert!(v["error"].as_str().unwrap().contains("will not be carried out"), "{v}");
    let (s, v) = noise.await.unwrap();
    assert_eq!(s, 200, "{v}");
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(sampler.moved_between(start, Instant::now()).is_none(), "the withdrawn move was made");
    let (_, st) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(st["moves"], 0, "{st}");
}

/// Each travel limit, typed in degrees, reads back inside the travel, and a move of another
/// axis afterwards is accepted (before: rz 20° read back 20.0000086° and every later move was
/// refused "rz = 20.0000 deg is outside the travel").
#[tokio::test]
async fn the_travel_limits_in_degrees_are_reachable_and_leave_the_stage_usable() {
    let d = TempDir::new("safety-limits");
    let server = Server::start(&root().join("tests/configs/fast.toml"), d.path(), &[]);
    let addr = server.addr;
    for (axis, limit) in [("rx_deg", 10.0), ("ry_deg", -10.0), ("rz_deg", 20.0), ("rz_deg", -20.0), ("z_um", 3000.0)] {
        let (s, v) = json(addr, "POST", "/api/stage/move", Some(&format!(r#"{{"{axis}": {limit}}}"#))).await;
        assert_eq!(s, 200, "{axis} {limit}: {v}");
        let st = wait_stopped(addr).await;
        let held = st["pose"][axis].as_f64().unwrap();
        assert!(held.abs() <= f64::abs(limit), "{axis} {limit} read back {held}");
        let (s, v) = json(addr, "POST", "/api/stage/move", Some(r#"{"x_um": 10}"#)).await;
        assert_eq!(s, 200, "a move after {axis} = {limit}: {v}");
        wait_stopped(addr).await;
        let (s, v) = json(
            addr,
            "POST",
            "/api/stage/move",
            Some(r#"{"x_um": 0, "y_um": 0, "z_um": 0, "rx_deg": 0, "ry_deg": 0, "rz_deg": 0}"#),
        )
        .await;
        assert_eq!(s, 200, "{v}");
        wait_stopped(addr).await;
    }
}

/// A calibration's moves are seen as they happen: the state's `moves` grows through all
/// twelve and more, its motion reads `moving` and its pose leaves the start, and `/metrics`
/// counts them (before: 160 polls over 8 s saw pose 0, `stopped`, 0 moves).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibrations_motion_is_in_the_state_and_the_metrics() {
    let d = TempDir::new("safety-calibration-seen");
    let server = Server::start(&root().join("tests/configs/slow.toml"), d.path(), &[]);
    let addr = server.addr;
    let cal = tokio::spawn(async move { json(addr, "POST", "/api/calibrate", Some("{}")).await });
    let (mut max_moves, mut saw_moving, mut left_start) = (0, false, false);
    while !cal.is_finished() {
        let (_, st) = json(addr, "GET", "/api/state", None).await;
        max_moves = max_moves.max(st["moves"].as_u64().unwrap_or(0));
        saw_moving |= st["motion"] == "moving";
        left_start |= st["pose"]["x_um"].as_f64().is_some_and(|x| x.abs() > 1.0)
            || st["pose"]["rz_deg"].as_f64().is_some_and(|x| x.abs() > 0.01);
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let (s, v) = cal.await.unwrap();
    assert_eq!(s, 200, "{v}");
    assert!(max_moves >= 12 && saw_moving && left_start, "moves {max_moves}, moving {saw_moving}, left {left_start}");
    let (_, metrics) = common::http(addr, "GET", "/metrics", None, None).await;
    let counted = metrics
        .lines()
        .find(|l| l.starts_with("photoservo_stage_moves_total "))
        .and_then(|l| l.split(' ').nth(1)?.parse::<u64>().ok())
        .unwrap();
    assert!(counted >= 12, "{counted}");
}

/// The slow lab's binary on `data`, in the middle of a calibration (two moves made, moving).
async fn calibrating(data: &std::path::Path) -> Server {
    let server = Server::start(&root().join("tests/configs/slow.toml"), data, &[]);
    let addr = server.addr;
    // The request's answer is lost with the process; the record is what the test reads.
    tokio::spawn(async move {
        let client = reqwest::Client::builder().no_proxy().build().unwrap();
        let _ = client.post(format!("http://{addr}/api/calibrate")).body("{}").send().await;
    });
    let t = Instant::now();
    loop {
        let (_, st) = json(addr, "GET", "/api/state", None).await;
        if st["moves"].as_u64().unwrap_or(0) >= 2 && st["motion"] == "moving" {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "the calibration never moved: {st}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server
}

async fn calibration_record(addr: SocketAddr) -> Value {
    let (s, v) = json(addr, "GET", "/api/runs?method=calibration", None).await;
    assert_eq!(s, 200, "{v}");
    v["runs"][0].clone()
}

/// SIGTERM while a calibration moves the stage: the process ends within 3 s (before: it went on
/// moving for 15-33 s), and the record says the calibration was stopped by the shutdown, not
/// `calibrated`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_during_a_calibration_stops_it_at_once() {
    let d = TempDir::new("safety-sigterm-cal");
    let mut server = calibrating(d.path()).await;
    let t = Instant::now();
    let status = server.sigterm();
    let took = t.elapsed();
    eprintln!("SIGTERM during a calibration: exited {status} in {took:?}");
    assert!(took < Duration::from_secs(3), "{took:?}");
    let server = Server::start(&root().join("tests/configs/slow.toml"), d.path(), &[]);
    let r = calibration_record(server.addr).await;
    assert_eq!(r["state"], "stopped", "{r}");
    assert!(r["detail"].as_str().unwrap().contains("shut down"), "{r}");
}

/// kill -9 while a calibration moves the stage: after a restart its record is there,
/// `interrupted` (before: no record at all).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_during_a_calibration_leaves_it_interrupted() {
    let d = TempDir::new("safety-kill-cal");
    let mut server = calibrating(d.path()).await;
    server.kill9();
    let server = Server::start(&root().join("tests/configs/slow.toml"), d.path(), &[]);
    let r = calibration_record(server.addr).await;
    assert_eq!(r["state"], "interrupted", "{r}");
    assert_eq!(r["method"], "calibration", "{r}");
}
