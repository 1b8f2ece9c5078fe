//! The binary end to end on port 0: a run driven over REST and watched on the WebSocket until
//! it converges; stop and halt in the middle of a run; kill -9 and SIGTERM during a run.

mod common;
use common::{FIG5, Server, TempDir, http, json, wait_stopped};
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn ws(addr: SocketAddr) -> Ws {
    tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.expect("websocket").0
}

/// The next message, text parsed as JSON, binary as `{"binary": len, "magic": ...}`.
async fn next(w: &mut Ws, deadline: Instant) -> Option<Value> {
    loop {
        let left = deadline.checked_duration_since(Instant::now())?;
        match tokio::time::timeout(left, w.next()).await.ok()?? {
            Ok(Message::Text(t)) => return serde_json::from_str(t.as_str()).ok(),
            Ok(Message::Binary(b)) => {
                return Some(
                    serde_json::json!({"binary": b.len(), "magic": String::from_utf8_lossy(&b[..4]), "kind": b[4]}),
                );
            }
            Ok(_) => continue,
            Err(_) => return None,
        }
    }
}

fn config(name: &str) -> PathBuf {
    common::root().join(name)
}

/// Desired image at zero, stage to the seed-fig5 pose, a run started; returns its id.
async fn start_fig5_run(addr: SocketAddr, body: &str) -> i64 {
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await;
    assert_eq!(s, 201, "{v}");
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(FIG5)).await;
    assert_eq!(s, 200, "{v}");
    wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some(body)).await;
    assert_eq!(s, 201, "{v}");
    v["id"].as_i64().unwrap()
}

/// Reads the stream until run `id` ends; returns (iterations seen, final state, images seen).
async fn follow(w: &mut Ws, id: i64, stop_after: Option<usize>) -> (Vec<u64>, String, usize) {
    let deadline = Instant::now() + Duration::from_secs(120);
    let (mut its, mut images) = (Vec::new(), 0);
    while let Some(m) = next(w, deadline).await {
        if m["binary"].is_number() {
            assert_eq!(m["magic"], "PSIM");
            images += 1;
        } else if m["type"] == "telemetry" && m["run_id"] == id {
            for k in ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"] {
                assert!(m["pose_error"][k].is_number() && m["precision_bound"][k].is_number(), "{m}");
            }
            assert!(m["velocity"]["rz_deg_s"].is_number() && m["image_error_rms"].is_number(), "{m}");
            its.push(m["iteration"].as_u64().unwrap());
            if stop_after == Some(its.len()) {
                return (its, "running".into(), images);
            }
        } else if m["type"] == "run" && m["run_id"] == id && m["state"] != "running" {
            return (its, m["state"].as_str().unwrap().to_string(), images);
        }
    }
    panic!("the stream ended before run {id} did ({} iterations seen)", its.len());
}

#[tokio::test]
async fn a_run_converges_watched_on_the_websocket_and_is_recorded() {
    let d = TempDir::new("e2e");
    let srv = Server::start(&config("configs/sim.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut w = ws(addr).await;
    let hello = next(&mut w, Instant::now() + Duration::from_secs(5)).await.unwrap();
    assert_eq!(hello["type"], "hello");
    let id = start_fig5_run(addr, "{}").await;
    let (its, state, images) = follow(&mut w, id, None).await;
    assert_eq!(state, "converged");
    assert!(!its.is_empty() && its.windows(2).all(|p| p[1] == p[0] + 1), "iterations in order: {its:?}");
    assert!(images > 0, "no image frames");
    let (s, run) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(s, 200);
    assert_eq!(run["state"], "converged", "{run}");
    assert_eq!(run["iterations"].as_u64().unwrap() as usize, its.len(), "{run}");
    for (k, b) in [("x_um", 1.0), ("y_um", 1.0), ("z_um", 5.0), ("rx_deg", 0.05), ("ry_deg", 0.05), ("rz_deg", 0.005)] {
        assert!(run["final_error"][k].as_f64().unwrap().abs() < b, "{k}: {run}");
    }
    let (s, csv) = http(addr, "GET", &format!("/api/runs/{id}/telemetry.csv"), None, None).await;
    assert_eq!(s, 200);
    assert_eq!(csv.lines().count(), its.len() + 1, "one CSV row per streamed iteration");
    let (s, png) = common::http_bytes(addr, "GET", &format!("/api/runs/{id}/images/final.png"), None, None).await;
    assert_eq!((s, &png[1..4]), (200, &b"PNG"[..]));
    let (s, list) = json(addr, "GET", "/api/runs", None).await;
    assert_eq!((s, list["runs"][0]["id"].as_i64()), (200, Some(id)));

    // Garbage on the WebSocket gets an error message; the server keeps serving.
    w.send(Message::Text("{not json".into())).await.unwrap();
    w.send(Message::Binary(vec![0u8; 100].into())).await.unwrap();
    w.send(Message::Text("{\"subscribe\": [\"gossip\"]}".into())).await.unwrap();
    let mut errors = 0;
    let deadline = Instant::now() + Duration::from_secs(10);
    while errors < 3 {
        let m = next(&mut w, deadline).await.expect("error replies");
        if m["type"] == "error" {
            errors += 1;
        }
    }
    w.send(Message::Text("{\"subscribe\": [\"runs\"]}".into())).await.unwrap();
    assert_eq!(json(addr, "GET", "/api/health", None).await.0, 200);
    let (s, metrics) = http(addr, "GET", "/metrics", None, None).await;
    assert!(s == 200 && metrics.contains("photoservo_runs_total{outcome=\"converged\"} 1"), "{metrics}");
}

#[tokio::test]
async fn stop_and_halt_during_a_run_keep_the_record() {
    let d = TempDir::new("e2e-stop");
    let srv = Server::start(&config("tests/configs/slow.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut w = ws(addr).await;
    let id = start_fig5_run(addr, "{}").await;
    let (its, _, _) = follow(&mut w, id, Some(2)).await;
    assert_eq!(json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 1}")).await.0, 409, "moves refused during a run");
    let (s, v) = json(addr, "POST", &format!("/api/runs/{id}/stop"), None).await;
    assert_eq!(s, 200, "{v}");
    let (_, state, _) = follow(&mut w, id, None).await;
    assert_eq!(state, "stopped");
    let (_, run) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(run["state"], "stopped");
    assert!(run["iterations"].as_u64().unwrap() as usize >= its.len());
    assert_eq!(json(addr, "POST", &format!("/api/runs/{id}/stop"), None).await.0, 409, "not active any more");

    // Halt: the stage stops at once, the run ends stopped, the record says so.
    let (s, v) = json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 600, \"rz_deg\": -2}")).await;
    assert_eq!(s, 200, "{v}");
    wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 201, "{v}");
    let id2 = v["id"].as_i64().unwrap();
    follow(&mut w, id2, Some(1)).await;
    let (s, _) = json(addr, "POST", "/api/stage/halt", None).await;
    assert_eq!(s, 200);
    let (_, state, _) = follow(&mut w, id2, None).await;
    assert_eq!(state, "stopped");
    let (_, run) = json(addr, "GET", &format!("/api/runs/{id2}"), None).await;
    assert!(run["detail"].as_str().unwrap().contains("halted"), "{run}");
    let (_, st) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(st["motion"], "stopped", "{st}");
}

/// After kill -9 and a restart, every iteration streamed is in the database and the run is
/// marked interrupted.
#[tokio::test]
async fn kill_9_mid_run_loses_no_streamed_iteration() {
    let d = TempDir::new("e2e-kill");
    let mut srv = Server::start(&config("tests/configs/slow.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut w = ws(addr).await;
    let id = start_fig5_run(addr, "{}").await;
    let (seen, _, _) = follow(&mut w, id, Some(5)).await;
    srv.kill9();
    drop(w);
    let srv2 = Server::start(&config("tests/configs/slow.toml"), d.path(), &[]);
    let (s, run) = json(srv2.addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(s, 200);
    assert_eq!(run["state"], "interrupted", "{run}");
    let (_, t) = json(srv2.addr, "GET", &format!("/api/runs/{id}/telemetry.json"), None).await;
    let stored: Vec<u64> =
        t["telemetry"].as_array().unwrap().iter().map(|m| m["iteration"].as_u64().unwrap()).collect();
    for i in &seen {
        assert!(stored.contains(i), "iteration {i} was streamed but is not recorded ({stored:?})");
    }
}

/// SIGTERM during a run: the stage stops, the run is recorded as stopped, the process exits 0.
#[tokio::test]
async fn sigterm_stops_the_run_and_records_it() {
    let d = TempDir::new("e2e-term");
    let mut srv = Server::start(&config("tests/configs/slow.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut w = ws(addr).await;
    let id = start_fig5_run(addr, "{}").await;
    follow(&mut w, id, Some(2)).await;
    let status = tokio::task::spawn_blocking(move || {
        let s = srv.sigterm();
        (s, srv)
    })
    .await
    .unwrap();
    assert!(status.0.success(), "exit status {:?}", status.0);
    let srv2 = Server::start(&config("tests/configs/slow.toml"), d.path(), &[]);
    let (_, run) = json(srv2.addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(run["state"], "stopped", "{run}");
}

/// Each move's reply carries its number, and the stream's stage messages carry the count: a
/// client that never sees `moving` (a short move, a slow stream) still knows its move ended.
/// A refused move (outside the travel) takes no number.
#[tokio::test]
async fn moves_are_numbered_in_the_reply_the_state_and_the_stream() {
    let d = TempDir::new("e2e-moves");
    let srv = Server::start(&config("configs/sim.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut w = ws(addr).await;
    let (_, st) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(st["moves"], 0, "{st}");
    for (n, body) in [(1, "{\"x_um\": 0.002, \"relative\": true}"), (2, "{\"y_um\": -3}")] {
        let (s, v) = json(addr, "POST", "/api/stage/move", Some(body)).await;
        assert_eq!(s, 200, "{v}");
        assert_eq!(v["move"], n, "{v}");
        // The stream reaches this move's number with the stage not moving, at the target.
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let m = next(&mut w, deadline).await.expect("a stage message for the move's end");
            if m["type"] == "stage" && m["moves"].as_u64().unwrap() >= n && m["motion"] != "moving" {
                assert_eq!(m["pose"], v["target"], "{m}");
                break;
            }
        }
    }
    let (s, _) = json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 1e6}")).await;
    assert_eq!(s, 422);
    let (_, st) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(st["moves"], 2, "{st}");
}

/// A pca run over REST: one whose training would take too long is refused naming
/// `pca_images`; the stage visits its training poses around the desired one, comes back to
/// where the run was started from, and the run then converges there; its record names its
/// method. (The first iteration's pose error is the start's: the training moves
/// are not the run's.)
#[tokio::test]
async fn a_pca_run_learns_its_basis_then_starts_where_the_stage_was() {
    let d = TempDir::new("e2e-pca");
    let srv = Server::start(&config("configs/sim.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut w = ws(addr).await;
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await;
    assert_eq!(s, 201, "{v}");
    let start = r#"{"x_um": 20, "y_um": 0, "z_um": 0, "rx_deg": 0.5, "ry_deg": 0, "rz_deg": 0}"#;
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(start)).await;
    assert_eq!(s, 200, "{v}");
    wait_stopped(addr).await;
    // The default training (200 images within an eighth of the field, 10° about z) would take
    // over a minute on this paced lab: refused naming the field, before the stage moves.
    let (s, v) = json(addr, "POST", "/api/runs", Some(r#"{"method": "visp-pca"}"#)).await;
    assert_eq!((s, v["field"].as_str()), (422, Some("pca_images")), "{v}");
    let body = r#"{"method": "visp-pca", "law": "gn", "lambda": 1.0, "pca_images": 40,
        "pca_spread": {"x_um": 40, "y_um": 40, "z_um": 40, "rx_deg": 1, "ry_deg": 1, "rz_deg": 1}}"#;
    let (s, v) = json(addr, "POST", "/api/runs", Some(body)).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut first = None;
    let state = loop {
        let m = next(&mut w, deadline).await.expect("the run's messages");
        if m["type"] == "telemetry" && m["run_id"] == id && first.is_none() {
            first = Some(m.clone());
        } else if m["type"] == "run" && m["run_id"] == id && m["state"] != "running" {
            break m["state"].as_str().unwrap().to_string();
        }
    };
    assert_eq!(state, "converged");
    let first = first.expect("telemetry");
    // The first iteration reports the pose the image was taken at: the start, within a landing.
    let rx = first["pose_error"]["rx_deg"].as_f64().unwrap();
    let x = first["pose_error"]["x_um"].as_f64().unwrap();
    assert!((rx - 0.5).abs() < 1e-3 && (x - 20.0).abs() < 0.1, "first iteration from {first}");
    let (_, run) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(run["method"], "visp-pca", "{run}");
    for (k, b) in [("x_um", 1.0), ("rx_deg", 0.05)] {
        assert!(run["final_error"][k].as_f64().unwrap().abs() < b, "{k}: {run}");
    }
}
