//! Faults, each ending with the stage stopped, the run recorded with its cause and the server
//! serving: the stage controller killed mid-run and back (the real driver against
//! `photoservo emulate`, both processes), the controller refusing a move (`!551`) or hitting an
//! end stop (`!553`), the camera's frames stopping (a timeout), the data directory full (runs
//! refuse to start; a run in flight stops and keeps its record once there is room) or read-only
//! (the server refuses to start). `kill -9` mid-run is in `server_e2e.rs`.

mod common;
use common::{FIG5, Server, TempDir, json, wait_stopped};
use futures_util::StreamExt;
use serde_json::Value;
use std::io::{BufRead, Write};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn emulator(port: u16) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .args(["emulate", "--tcp", &format!("127.0.0.1:{port}"), "--speed-mm-s", "5"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    assert!(line.contains(&format!(":{port}")), "{line}");
    child
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A server config driving the emulator at `port` with the simulated camera following it.
fn emulated_config(dir: &std::path::Path, port: u16) -> std::path::PathBuf {
    let p = dir.join("serve.toml");
    std::fs::write(
        &p,
        format!(
            "[stage]\nkind = \"smarpod\"\naddress = \"127.0.0.1:{port}\"\ntimeout_ms = 500\n\
             [lab.sensor]\nnoise_sigma = 0.5\nfps = 30\nrealtime = true\n\
             [servo]\ndesired_frames = 2\nlambda = 0.2\n"
        ),
    )
    .unwrap();
    p
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Waits until run `id` has streamed `n` iterations.
async fn iterations(w: &mut Ws, id: i64, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut seen = 0;
    while seen < n {
        let left = deadline.checked_duration_since(Instant::now()).expect("iterations in time");
        if let Ok(Some(Ok(m))) = tokio::time::timeout(left, w.next()).await {
            if let Ok(v) = serde_json::from_str::<Value>(m.to_text().unwrap_or("")) {
                if v["type"] == "telemetry" && v["run_id"] == id {
                    seen += 1;
                }
            }
        }
    }
}

/// Polls the record of run `id` until it has ended.
async fn ended(addr: SocketAddr, id: i64) -> Value {
    let t = Instant::now();
    loop {
        let (_, r) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
        if r["state"].is_string() && r["state"] != "running" {
            return r;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "run {id} never ended: {r}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Desired image at the current pose, the stage to the Fig. 5 pose, a run started.
async fn start_run(addr: SocketAddr) -> i64 {
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await;
    assert_eq!(s, 201, "{v}");
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(FIG5)).await;
    assert_eq!(s, 200, "{v}");
    wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 201, "{v}");
    v["id"].as_i64().unwrap()
}

#[tokio::test]
async fn stage_controller_killed_mid_run_then_back() {
    let d = TempDir::new("fault-emu");
    let port = free_port();
    let mut emu = emulator(port);
    let server = Server::start(&emulated_config(d.path(), port), d.path(), &[]);
    let addr = server.addr;
    let (mut w, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.unwrap();
    let id = start_run(addr).await;
    iterations(&mut w, id, 3).await;
    emu.kill().unwrap();
    emu.wait().unwrap();
    let r = ended(addr, id).await;
    assert_eq!(r["state"], "failed", "{r}");
    assert!(r["detail"].as_str().unwrap().contains("stage"), "cause recorded: {r}");
    assert!(r["iterations"].as_u64().unwrap() >= 3, "{r}");
    let (s, _) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(s, 200, "serving without the controller");
    // The controller comes back on the same address: the driver reconnects on the next request.
    let mut emu = emulator(port);
    let t = Instant::now();
    loop {
        let (s, v) = json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 10}")).await;
        if s == 200 {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(15), "no reconnection: {s} {v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let v = wait_stopped(addr).await;
    assert!((v["pose"]["x_um"].as_f64().unwrap() - 10.0).abs() < 0.01, "{v}");
    let _ = emu.kill();
    let _ = emu.wait();
}

#[tokio::test]
async fn controller_refusals_fail_the_run_and_leave_the_stage_stopped() {
    let d = TempDir::new("fault-inject");
    let port = free_port();
    let mut emu = emulator(port);
    let server = Server::start(&emulated_config(d.path(), port), d.path(), &[]);
    let addr = server.addr;
    let (mut w, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.unwrap();
    for (code, cause) in [(551, "unreachable"), (553, "end stop")] {
        let (s, _) = json(
            addr,
            "POST",
            "/api/stage/move",
            Some("{\"x_um\": 0, \"y_um\": 0, \"z_um\": 0, \"rx_deg\": 0, \"ry_deg\": 0, \"rz_deg\": 0}"),
        )
        .await;
        assert_eq!(s, 200);
        wait_stopped(addr).await;
        let id = start_run(addr).await;
        iterations(&mut w, id, 2).await;
        // A second client on the controller arms the fault for the driver's next move.
        let mut c = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        c.write_all(format!("%inject {code}\n").as_bytes()).unwrap();
        let mut line = String::new();
        std::io::BufReader::new(c.try_clone().unwrap()).read_line(&mut line).unwrap();
        let r = ended(addr, id).await;
        assert_eq!(r["state"], "failed", "!{code}: {r}");
        assert!(r["detail"].as_str().unwrap().contains(cause), "!{code} recorded as {cause:?}: {r}");
        wait_stopped(addr).await;
    }
    let _ = emu.kill();
    let _ = emu.wait();
}

#[tokio::test]
async fn camera_that_stops_delivering_fails_the_run_with_a_timeout() {
    let d = TempDir::new("fault-cam");
    let (lab, stalled) = common::lab_with_stalling_camera("slow.toml", "", d.path());
    let app = photoservo::server::router(lab.state.clone());
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    let (mut w, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.unwrap();
    let id = start_run(addr).await;
    iterations(&mut w, id, 2).await;
    stalled.store(true, std::sync::atomic::Ordering::Relaxed);
    let r = ended(addr, id).await;
    assert_eq!(r["state"], "failed", "{r}");
    let detail = r["detail"].as_str().unwrap();
    assert!(detail.contains("camera") && detail.contains("no frame within"), "{r}");
    wait_stopped(addr).await;
    // Frames again: the lab works on.
    stalled.store(false, std::sync::atomic::Ordering::Relaxed);
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await;
    assert_eq!(s, 201, "{v}");
}

#[tokio::test]
async fn full_data_directory_refuses_runs_and_a_run_in_flight_keeps_its_record() {
    let d = TempDir::new("fault-full");
    let Some(fs) = common::Tmpfs::mount(&d.path().join("data"), 16) else { return };
    let data = fs.0.clone();
    let cfg = d.path().join("serve.toml");
    let slow = std::fs::read_to_string(common::root().join("tests/configs/slow.toml")).unwrap();
    std::fs::write(&cfg, format!("min_free_mb = 4\n{slow}")).unwrap();
    let mut server = Server::start(&cfg, &data, &[]);
    let addr = server.addr;
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await;
    assert_eq!(s, 201, "{v}");
    // Less room than min_free_mb: refused, nothing started.
    common::fill_disk(&data, 2_000_000);
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 507, "{v}");
    assert!(v["error"].as_str().unwrap().contains("min_free_mb"), "{v}");
    let (_, runs) = json(addr, "GET", "/api/runs", None).await;
    assert_eq!(runs["runs"].as_array().map_or(0, |a| a.len()), 0, "no run recorded: {runs}");
    // Room again: a run starts; then the disk fills up under it.
    std::fs::remove_file(data.join("fill")).unwrap();
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(FIG5)).await;
    assert_eq!(s, 200, "{v}");
    wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some("{\"frames_fine\": 1}")).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    common::fill_disk(&data, 0);
    // The run stops on its own (it cannot be recorded) and the stage with it.
    let t = Instant::now();
    loop {
        let (_, st) = json(addr, "GET", "/api/state", None).await;
        if st["run"].is_null() {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "the run went on unrecorded: {st}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    wait_stopped(addr).await;
    // Room again: the end of the run is recorded, with its cause.
    std::fs::remove_file(data.join("fill")).unwrap();
    let r = ended(addr, id).await;
    assert_eq!(r["state"], "failed", "{r}");
    assert!(r["detail"].as_str().unwrap().contains("cannot record"), "{r}");
    // The record's count is the rows it holds (it said 27 where 25 rows existed).
    let (_, tel) = json(addr, "GET", &format!("/api/runs/{id}/telemetry.json"), None).await;
    assert_eq!(tel["telemetry"].as_array().unwrap().len() as u64, r["iterations"].as_u64().unwrap(), "{r}");
    server.sigterm();
}

#[tokio::test]
async fn read_only_data_directory_refuses_to_start() {
    let d = TempDir::new("fault-ro");
    let Some(fs) = common::Tmpfs::mount(&d.path().join("data"), 4) else { return };
    fs.remount_read_only();
    let out = Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(&fs.0)
        .arg("--config")
        .arg(common::root().join("tests/configs/fast.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success(), "started on a read-only data directory");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&fs.0.display().to_string()) || err.contains("photoservo.sqlite"), "{err}");
    assert!(err.to_lowercase().contains("read-only") || err.contains("readonly"), "{err}");
}

/// Records written before calibrations were kept (no `result` column) open as they are: the
/// column is added, the old runs stay readable, and SQLite's own check passes.
#[test]
fn records_from_before_calibrations_open_and_keep_their_runs() {
    let d = TempDir::new("old-records");
    let path = photoservo::server::store::db_path(d.path());
    {
        let c = rusqlite::Connection::open(&path).unwrap();
        c.execute_batch(
            "CREATE TABLE runs (id INTEGER PRIMARY KEY, created_at REAL NOT NULL, ended_at REAL, state TEXT NOT NULL,
               detail TEXT, method TEXT NOT NULL, params TEXT NOT NULL, desired_pose TEXT, initial_pose TEXT,
               precision_bound TEXT, final_error TEXT, iterations INTEGER NOT NULL DEFAULT 0, ms_per_iteration_median REAL);
             INSERT INTO runs (created_at, ended_at, state, method, params) VALUES (1.0, 2.0, 'converged', 'default', '{}');",
        )
        .unwrap();
    }
    let c = photoservo::server::store::open_writer(d.path()).expect("opens");
    let runs = photoservo::server::store::list_runs(&c, 10, None, &Default::default()).unwrap();
    assert_eq!(runs.len(), 1);
    assert_eq!((runs[0].state.as_str(), runs[0].result.as_ref()), ("converged", None));
    let ok: String = c.query_row("PRAGMA quick_check", [], |r| r.get(0)).unwrap();
    assert_eq!(ok, "ok");
}
