//! The records when they cannot be written, made so for real: a full tmpfs at start, the
//! record file replaced by a directory under the running server, and telemetry downloads of a
//! long run measured in the server's peak resident memory. Reads and the halt go on; writes are
//! refused 507 naming why; nothing is lost that was recorded.

mod common;
use common::{Server, TempDir, json, root};
use serde_json::Value;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Polls until `POST path` is answered `want`; the last answer.
async fn until_status(addr: SocketAddr, path: &str, body: &str, want: u16, within: Duration) -> (u16, Value) {
    let t = Instant::now();
    loop {
        let (s, v) = json(addr, "POST", path, Some(body)).await;
        if s == want || t.elapsed() > within {
            return (s, v);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn one_converged_run(addr: SocketAddr) -> i64 {
    let (s, v) = json(addr, "POST", "/api/desired", Some(r#"{"frames": 2}"#)).await;
    assert_eq!(s, 201, "{v}");
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(r#"{"x_um": 40, "rz_deg": 0.2}"#)).await;
    assert_eq!(s, 200, "{v}");
    common::wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    let t = Instant::now();
    loop {
        let (_, r) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
        if r["state"] != "running" {
            return id;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "{r}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A data directory that is full when the server starts: it starts read-only (before: it
/// refused to start, and the halt was gone with it). The runs recorded before are read, the
/// halt answers, a target or a run is refused 507 saying the file system is full; once there is
/// room again, writes go through without a restart.
#[tokio::test]
async fn a_full_disk_at_start_serves_reads_and_the_halt_and_refuses_writes_507() {
    let d = TempDir::new("storage-full-start");
    let Some(fs) = common::Tmpfs::mount(&d.path().join("data"), 16) else { return };
    let config = d.path().join("serve.toml");
    let fast = std::fs::read_to_string(root().join("tests/configs/fast.toml")).unwrap();
    std::fs::write(&config, format!("min_free_mb = 1\n{fast}")).unwrap();
    let mut server = Server::start(&config, &fs.0, &[]);
    let id = one_converged_run(server.addr).await;
    server.sigterm();
    common::fill_disk(&fs.0, 0);
    let server = Server::start(&config, &fs.0, &[]);
    let addr = server.addr;
    let (s, r) = json(addr, "GET", &format!("/api/runs/{id}"), None).await;
    assert_eq!(s, 200, "the records are read: {r}");
    assert_eq!(r["state"], "converged", "{r}");
    let (s, v) = json(addr, "POST", "/api/stage/halt", None).await;
    assert_eq!(s, 200, "{v}");
    let (s, v) = json(addr, "POST", "/api/targets", Some(r#"{"name": "site-a", "frames": 1}"#)).await;
    assert_eq!(s, 507, "{v}");
    assert!(v["error"].as_str().unwrap().contains("full"), "{v}");
    let (s, v) = json(addr, "POST", "/api/desired", Some(r#"{"frames": 1}"#)).await;
    assert_eq!(s, 201, "a desired image needs no record: {v}");
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 507, "{v}");
    let (_, runs) = json(addr, "GET", "/api/runs", None).await;
    assert_eq!(runs["runs"].as_array().unwrap().len(), 1, "nothing new recorded: {runs}");
    std::fs::remove_file(fs.0.join("fill")).unwrap();
    let (s, v) =
        until_status(addr, "/api/targets", r#"{"name": "site-a", "frames": 1}"#, 201, Duration::from_secs(10)).await;
    assert_eq!(s, 201, "room again, the target is kept: {v}");
}

/// The record file replaced by a directory under the running server, during a run: the run
/// stops (its iterations would have gone to a file no reader sees), new runs are refused 507
/// naming the file, and the halt still answers (before: runs "converged" into the old file's
/// WAL while every read was 503).
#[tokio::test]
async fn the_record_file_replaced_mid_run_stops_the_run_and_refuses_new_ones() {
    let d = TempDir::new("storage-replaced");
    let server = Server::start(&root().join("tests/configs/slow.toml"), d.path(), &[]);
    let addr = server.addr;
    let (s, v) = json(addr, "POST", "/api/desired", Some(r#"{"frames": 2}"#)).await;
    assert_eq!(s, 201, "{v}");
    let (s, v) = json(addr, "POST", "/api/stage/move", Some(r#"{"x_um": 150, "y_um": -100, "rz_deg": 0.5}"#)).await;
    assert_eq!(s, 200, "{v}");
    common::wait_stopped(addr).await;
    let (s, v) = json(addr, "POST", "/api/runs", Some(r#"{"max_iterations": 3000}"#)).await;
    assert_eq!(s, 201, "{v}");
    tokio::time::sleep(Duration::from_millis(600)).await;
    let db = d.path().join("photoservo.sqlite");
    std::fs::rename(&db, d.path().join("moved.sqlite")).unwrap();
    std::fs::create_dir(&db).unwrap();
    let t = Instant::now();
    loop {
        let (_, st) = json(addr, "GET", "/api/state", None).await;
        if st["run"].is_null() {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(10), "the run went on into a file no one reads: {st}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (s, v) = json(addr, "POST", "/api/runs", Some("{}")).await;
    assert_eq!(s, 507, "{v}");
    assert!(v["error"].as_str().unwrap().contains("photoservo.sqlite"), "{v}");
    let (s, v) = json(addr, "POST", "/api/stage/halt", None).await;
    assert_eq!(s, 200, "{v}");
}

/// Peak resident memory (VmHWM) of a process, kB.
fn peak_rss_kb(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse().ok()).unwrap()
}

/// A 30 000-iteration run's telemetry downloaded by 10 clients at once, JSON and CSV: the
/// server's peak resident memory grows by less than 60 MB (before: 85 → 465 MB, each download
/// built whole in memory), and each download is whole: the JSON parses to all 30 000 messages in
/// order, the CSV has a row each.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn telemetry_downloads_are_streamed() {
    let d = TempDir::new("storage-stream");
    let config = root().join("tests/configs/fast.toml");
    let mut server = Server::start(&config, d.path(), &[]);
    let id = one_converged_run(server.addr).await;
    server.sigterm();
    // The run's rows repeated to 30 000 iterations (the server stopped: the file is ours).
    {
        let c = rusqlite::Connection::open(d.path().join("photoservo.sqlite")).unwrap();
        let text: String = c
            .query_row("SELECT telemetry FROM iterations WHERE run_id = ?1 ORDER BY iteration LIMIT 1", [id], |r| {
                r.get(0)
            })
            .unwrap();
        let mut v: Value = serde_json::from_str(&text).unwrap();
        let tx = c.unchecked_transaction().unwrap();
        tx.execute("DELETE FROM iterations WHERE run_id = ?1", [id]).unwrap();
        for k in 0..30_000i64 {
            v["iteration"] = k.into();
            tx.execute(
                "INSERT INTO iterations (run_id, iteration, telemetry) VALUES (?1, ?2, ?3)",
                rusqlite::params![id, k, v.to_string()],
            )
            .unwrap();
        }
        tx.execute("UPDATE runs SET iterations = 30000 WHERE id = ?1", [id]).unwrap();
        tx.commit().unwrap();
    }
    let server = Server::start(&config, d.path(), &[]);
    let addr = server.addr;
    let before = peak_rss_kb(server.child.id());
    let mut downloads = Vec::new();
    for k in 0..10 {
        let file = if k % 2 == 0 { "telemetry.json" } else { "telemetry.csv" };
        downloads.push(tokio::spawn(async move {
            common::http_bytes(addr, "GET", &format!("/api/runs/{id}/{file}"), None, None).await
        }));
    }
    for (k, dl) in downloads.into_iter().enumerate() {
        let (s, body) = dl.await.unwrap();
        assert_eq!(s, 200);
        if k % 2 == 0 {
            let list: photoservo::server::protocol::TelemetryList = serde_json::from_slice(&body).unwrap();
            assert_eq!(list.run_id, id);
            assert_eq!(list.telemetry.len(), 30_000);
            assert!(list.run.is_some());
        } else {
            assert_eq!(body.iter().filter(|b| **b == b'\n').count(), 30_001, "a header and a row per iteration");
        }
    }
    let after = peak_rss_kb(server.child.id());
    eprintln!("10 concurrent downloads of 30 000 iterations: peak RSS {} -> {} MB", before / 1024, after / 1024);
    assert!(after - before < 60 * 1024, "peak RSS {before} -> {after} kB");
}

/// A server that cannot open its records refuses to start with one sentence that names the
/// file once and says why (it said the path three times, SQLite's message inside its own).
#[test]
fn start_up_refusals_name_the_file_once_and_say_why() {
    let d = TempDir::new("storage-start-refusal");
    let db = d.path().join("photoservo.sqlite");
    std::fs::create_dir(&db).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(d.path())
        .arg("--config")
        .arg(root().join("tests/configs/fast.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let line = err.lines().find(|l| l.contains("photoservo.sqlite")).unwrap_or_else(|| panic!("{err}"));
    assert_eq!(line.matches(&db.display().to_string()).count(), 1, "{line}");
    assert!(line.contains("is a directory"), "{line}");
}
