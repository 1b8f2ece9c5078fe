//! The halt against clients that hold connections: trickled bodies, idle sockets, WebSocket
//! floods, a process short of descriptors. Each test acts as the attacker does, on real
//! sockets to the real binary, and times the halt from a new connection; the figures are
//! printed (the README's reliability section quotes them).

mod common;
use common::{FIG5, Server, TempDir, json, root};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// The headers of a move whose body (FIG5) is still to come.
fn move_headers(addr: SocketAddr) -> String {
    format!(
        "POST /api/stage/move HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        FIG5.len()
    )
}

/// The status of the response on `s`, read within `within`; None if none came.
async fn status_of(s: &mut TcpStream, within: Duration) -> Option<u16> {
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(within, async {
        let mut chunk = [0u8; 1024];
        while let Ok(n) = s.read(&mut chunk).await {
            if n == 0 {
                break;
            }
            buf.extend_from_slice(&chunk[..n]);
            if buf.windows(4).any(|w| w == b"\r\n\r\n") {
                break;
            }
        }
    })
    .await;
    std::str::from_utf8(&buf).ok()?.split(' ').nth(1)?.parse().ok()
}

/// The halt from a new connection: its status and how long it took.
async fn timed_halt(addr: SocketAddr) -> (u16, Duration) {
    let t = Instant::now();
    let r = tokio::time::timeout(Duration::from_secs(10), json(addr, "POST", "/api/stage/halt", None)).await;
    (r.map_or(0, |(s, _)| s), t.elapsed())
}

/// Five halts from new connections, `gap` apart: each answered 200 within a second; the times,
/// printed with `what` (the README quotes them).
async fn five_halts(addr: SocketAddr, what: &str, gap: Duration) {
    let mut halts = Vec::new();
    for _ in 0..5 {
        let (s, t) = timed_halt(addr).await;
        assert_eq!(s, 200, "the halt {what} was not answered (after {t:?})");
        halts.push(t);
        tokio::time::sleep(gap).await;
    }
    halts.sort();
    eprintln!("halt {what}: median {:?}, max {:?}", halts[2], halts[4]);
    assert!(halts[4] < Duration::from_secs(1), "{what}: {halts:?}");
}

async fn assert_never_moved(addr: SocketAddr) {
    let (s, st) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(s, 200, "{st}");
    assert_eq!(st["moves"], 0, "a trickled move was carried out: {st}");
    for k in ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"] {
        assert_eq!(st["pose"][k].as_f64(), Some(0.0), "{st}");
    }
}

/// 600 connections send a move's headers and trickle its body a byte a second (more than the
/// 512 served in full): a halt from a new connection is answered within a second, every
/// trickled request ends (408 once its 5 s are up, or 503 or dropped on the halt lane) and none
/// moves the stage. Before: the halt waited 10-20 s and a body trickled for 36 s was carried out.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trickled_bodies_neither_keep_the_halt_out_nor_move_the_stage() {
    let d = TempDir::new("stress-trickle");
    let server = Server::start(&root().join("tests/configs/slow.toml"), d.path(), &[]);
    let addr = server.addr;
    let head = move_headers(addr);
    let mut socks = Vec::new();
    for _ in 0..600 {
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(head.as_bytes()).await.unwrap();
        s.write_all(&FIG5.as_bytes()[..1]).await.unwrap();
        socks.push(s);
    }
    // Trickle: one more byte to each every second, for 8 s (never the whole body).
    let trickle = tokio::spawn(async move {
        for k in 1..=8 {
            tokio::time::sleep(Duration::from_secs(1)).await;
            for s in socks.iter_mut() {
                let _ = s.write_all(&FIG5.as_bytes()[k..k + 1]).await;
            }
        }
        socks
    });
    tokio::time::sleep(Duration::from_millis(500)).await;
    five_halts(addr, "among 600 trickled bodies", Duration::from_millis(300)).await;
    let mut socks = trickle.await.unwrap();
    let mut statuses = std::collections::BTreeMap::new();
    for s in socks.iter_mut() {
        *statuses.entry(status_of(s, Duration::from_secs(5)).await).or_insert(0) += 1;
    }
    eprintln!("trickled requests ended: {statuses:?}");
    // Those served in full timed out (408); those past the budget went to the halt lane, answered
    // 503 at once or, when the lane was full, dropped for a newer connection (no answer).
    assert!(statuses.keys().all(|k| matches!(k, Some(408) | Some(503) | None)), "{statuses:?}");
    assert!(statuses.get(&Some(408)).is_some_and(|n| *n >= 500), "{statuses:?}");
    assert_never_moved(addr).await;
}

/// One move whose body takes 7 s to arrive, a byte every 100 ms: refused 408 at 5 s, and the
/// stage never moves (before: served once complete, and the stage moved).
#[tokio::test]
async fn a_body_trickled_past_its_deadline_is_refused_and_never_moves() {
    let d = TempDir::new("stress-late-body");
    let server = Server::start(&root().join("tests/configs/fast.toml"), d.path(), &[]);
    let addr = server.addr;
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(move_headers(addr).as_bytes()).await.unwrap();
    let t = Instant::now();
    for b in FIG5.as_bytes() {
        if s.write_all(&[*b]).await.is_err() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let status = status_of(&mut s, Duration::from_secs(5)).await;
    assert_eq!(status, Some(408), "after {:?}", t.elapsed());
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_never_moved(addr).await;
}

/// Under `ulimit -n 400` (soft and hard), 500 WebSocket upgrades: the server streams to its
/// budget of clients, refuses the rest with a JSON 503, and keeps descriptors for the halt and
/// the state, answered at once. Before: every descriptor went to WebSockets and the halt waited
/// until they closed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_floods_are_bounded_and_the_halt_answers() {
    let d = TempDir::new("stress-ws");
    let server = Server::start_with_descriptors(&root().join("tests/configs/fast.toml"), d.path(), 400);
    let addr = server.addr;
    let budget = photoservo::server::listener::Budget::for_descriptors(400);
    let (mut open, mut refused, mut other) = (Vec::new(), 0, 0);
    for _ in 0..500 {
        match tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await {
            Ok((ws, _)) => open.push(ws),
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) if r.status() == 503 => {
                let body = r.body().as_deref().unwrap_or_default();
                let v: serde_json::Value = serde_json::from_slice(body).unwrap_or_default();
                assert!(v["error"].as_str().is_some_and(|e| e.contains("WebSocket")), "{v}");
                refused += 1;
            }
            Err(_) => other += 1,
        }
    }
    eprintln!("500 WebSocket upgrades under ulimit -n 400: {} streamed, {refused} refused, {other} failed", open.len());
    assert_eq!(open.len(), budget.websocket, "{refused} refused, {other} failed");
    assert_eq!(other, 0);
    five_halts(addr, &format!("with {} WebSocket clients", open.len()), Duration::ZERO).await;
    let (s, _) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(s, 200);
}

/// Under `ulimit -n 400`, 600 connections that never send a byte: past the budget they go to
/// the halt lane, whose oldest is dropped for each newcomer, so a halt on a new connection is
/// served at once (and anything else on the lane is a JSON 503), instead of waiting in the
/// backlog for the header timeout to free a slot.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_past_the_budget_leave_the_halt_a_lane() {
    let d = TempDir::new("stress-idle");
    let server = Server::start_with_descriptors(&root().join("tests/configs/fast.toml"), d.path(), 400);
    let addr = server.addr;
    let mut idle = Vec::new();
    for _ in 0..600 {
        if let Ok(s) = TcpStream::connect(addr).await {
            idle.push(s);
        }
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    five_halts(addr, "among 600 idle connections (ulimit -n 400)", Duration::ZERO).await;
    // Anything but the halt on the lane: refused, naming the limit, in JSON.
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(3), s.read_to_end(&mut buf)).await;
    let text = String::from_utf8_lossy(&buf);
    assert!(text.starts_with("HTTP/1.1 503"), "{text}");
    assert!(text.contains("only POST /api/stage/halt"), "{text}");
    drop(idle);
}
