//! Server benchmarks (issues 3, 7): servo iterations per second with 0, 20 and 50 WebSocket
//! clients, telemetry latency from the end of an iteration to receipt by a client on loopback
//! (p50, p99), and resident memory over 10,000 iterations.
//!
//! Run: `cargo bench --bench server`. The lab is the simulated one without frame pacing and
//! with an instantaneous stage, so that the loop runs as fast as the machine allows; the
//! clients run in this process, on the same two cores, as a worst case.

use futures_util::StreamExt;
use photoservo::config::ServeFile;
use serde_json::Value;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).map(|l| l.to_string()))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

async fn request(addr: std::net::SocketAddr, method: &str, path: &str, body: &str) -> Value {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    serde_json::from_slice(&buf[split + 4..]).unwrap_or(Value::Null)
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * p).round() as usize]
}

async fn measure(clients: usize, iterations: usize) -> (f64, f64, f64, u64, u64) {
    let dir = std::env::temp_dir().join(format!("photoservo-bench-{}-{clients}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // One frame per iteration throughout, so that the loop's own cost is what is measured.
    let text = "[lab.sensor]\nnoise_sigma = 1.0\nrealtime = false\n[servo]\ndesired_frames = 2\nframes_fine = 1\n";
    let mut sf = ServeFile::parse(text).unwrap();
    sf.data_dir = Some(dir.clone());
    let cfg = sf.resolve(std::path::Path::new("."), None).unwrap();
    let tex = Arc::new(photoservo::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = photoservo::sim::devices(&cfg.lab, tex, cfg.initial, 1);
    let lab = photoservo::server::start(&cfg, Box::new(stage), Box::new(cam), "static".into()).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = photoservo::server::router(lab.state.clone());
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });

    let latencies = Arc::new(Mutex::new(Vec::<f64>::new()));
    for _ in 0..clients {
        let (mut w, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.unwrap();
        let lat = latencies.clone();
        tokio::spawn(async move {
            while let Some(Ok(m)) = w.next().await {
                if let tokio_tungstenite::tungstenite::Message::Text(t) = m {
                    let now = photoservo::server::store::now();
                    if let Ok(v) = serde_json::from_str::<Value>(t.as_str()) {
                        if let Some(t0) = v["t_unix"].as_f64() {
                            lat.lock().unwrap().push((now - t0) * 1e3);
                        }
                    }
                }
            }
        });
    }
    request(addr, "POST", "/api/desired", "{}").await;
    request(
        addr,
        "POST",
        "/api/stage/move",
        r#"{"x_um": 500, "y_um": 500, "z_um": -1000, "rx_deg": 2, "ry_deg": -2, "rz_deg": -2}"#,
    )
    .await;
    // A run that never meets its stop criteria: it runs to max_iterations.
    let body = format!(
        r#"{{"max_iterations": {iterations}, "step_threshold": {{"x_um": 1e-9, "y_um": 1e-9, "z_um": 1e-9, "rx_deg": 1e-12, "ry_deg": 1e-12, "rz_deg": 1e-12}}, "bound_factor": 0, "rising_iterations": 0}}"#
    );
    let id = request(addr, "POST", "/api/runs", &body).await["id"].as_i64().expect("run id");
    let t0 = Instant::now();
    let mut rss_early = 0;
    loop {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let st = request(addr, "GET", "/api/state", "").await;
        let it = st["run"]["iteration"].as_u64().unwrap_or(0);
        if rss_early == 0 && it >= (iterations / 10) as u64 {
            rss_early = rss_kib();
        }
        if st["run"].is_null() && t0.elapsed() > Duration::from_secs(1) {
            break;
        }
    }
    let run = request(addr, "GET", &format!("/api/runs/{id}"), "").await;
    let its = run["iterations"].as_f64().unwrap();
    let secs = run["ended_at"].as_f64().unwrap() - run["created_at"].as_f64().unwrap();
    let rss_end = rss_kib();
    let mut lat = latencies.lock().unwrap().clone();
    let _ = std::fs::remove_dir_all(&dir);
    (its / secs, percentile(&mut lat, 0.5), percentile(&mut lat, 0.99), rss_early, rss_end)
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let n: usize = std::env::var("PHOTOSERVO_BENCH_ITERATIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000);
    for clients in [0usize, 20, 50] {
        let (rate, p50, p99, rss1, rss2) = rt.block_on(measure(clients, n));
        println!(
            "clients {clients:2}: {rate:7.1} iterations/s over {n} iterations; telemetry latency p50 {p50:.3} ms, p99 {p99:.3} ms; RSS {rss1} KiB at 10%, {rss2} KiB at the end"
        );
    }
}
