//! Bad input against the binary: static file paths that try to leave `static/` (raw, encoded,
//! doubly encoded, backslashes), oversized bodies (declared, chunked, and a lying
//! Content-Length), and garbage, binary and oversized WebSocket messages. The server answers
//! each with a 4xx (JSON on the API) or closes that one connection, and keeps serving.

mod common;
use common::{Server, TempDir, http, raw_http_bytes};
use futures_util::{SinkExt, StreamExt};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

fn server(tag: &str) -> (TempDir, Server) {
    let d = TempDir::new(tag);
    let s = Server::start(&common::root().join("tests/configs/fast.toml"), d.path(), &[]);
    (d, s)
}

/// Raw request bytes in, the whole response out (status line first).
async fn raw(addr: std::net::SocketAddr, req: &[u8]) -> String {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(req).await.unwrap();
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut buf)).await;
    String::from_utf8_lossy(&buf).into_owned()
}

#[tokio::test]
async fn static_paths_cannot_leave_the_static_directory() {
    let (_d, s) = server("bad-static");
    let (st, body) = http(s.addr, "GET", "/", None, None).await;
    assert_eq!(st, 200);
    assert!(body.contains("<html") || body.contains("<!doctype"), "the dashboard is served");
    // Files outside static/: the workspace manifest and the system's password file.
    for path in [
        "/../Cargo.toml",
        "/%2e%2e/Cargo.toml",
        "/%2E%2E%2FCargo.toml",
        "/..%2fCargo.toml",
        "/.%2e/Cargo.toml",
        "/static/../../Cargo.toml",
        "/%252e%252e/Cargo.toml",
        "/..\\Cargo.toml",
        "/..%5cCargo.toml",
        "/....//Cargo.toml",
        "//etc/passwd",
        "/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
        "/../../../../../../etc/passwd",
        "/index.html/../../Cargo.toml",
        "/%00/../Cargo.toml",
        "/app.js%00.html",
    ] {
        let (st, body) = raw_http_bytes(s.addr, "GET", path).await;
        let text = String::from_utf8_lossy(&body);
        assert!((400..500).contains(&st), "{path}: {st}");
        assert!(!text.contains("[workspace]") && !text.contains("root:x:0:0"), "{path} leaked a file: {text:.200}");
    }
    let (st, _) = http(s.addr, "GET", "/api/health", None, None).await;
    assert_eq!(st, 200);
}

#[tokio::test]
async fn oversized_bodies_get_413_and_the_server_keeps_serving() {
    let (_d, s) = server("bad-size");
    let big = format!("{{\"lambda\": 0.5, \"pad\": \"{}\"}}", "x".repeat(200 * 1024));
    let (st, body) = http(s.addr, "POST", "/api/runs", Some(&big), None).await;
    assert_eq!(st, 413, "{body}");
    assert!(serde_json::from_str::<serde_json::Value>(&body).unwrap()["error"].is_string(), "{body}");
    // Chunked, with no length announced.
    let mut req = format!(
        "POST /api/stage/move HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n",
        s.addr
    )
    .into_bytes();
    for _ in 0..40 {
        req.extend_from_slice(format!("{:x}\r\n{}\r\n", 4096, "y".repeat(4096)).as_bytes());
    }
    req.extend_from_slice(b"0\r\n\r\n");
    let resp = raw(s.addr, &req).await;
    assert!(resp.starts_with("HTTP/1.1 413"), "{:.200}", resp);
    // A Content-Length far beyond the limit, body never sent: refused without waiting for it.
    let req = format!(
        "POST /api/runs HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nContent-Length: 10000000000\r\nConnection: close\r\n\r\n{{",
        s.addr
    );
    let resp = raw(s.addr, req.as_bytes()).await;
    assert!(resp.starts_with("HTTP/1.1 413"), "{:.200}", resp);
    // Header garbage.
    let resp = raw(s.addr, b"\x00\x01\x02 GARBAGE\r\n\r\n").await;
    assert!(resp.is_empty() || resp.starts_with("HTTP/1.1 4"), "{resp:.200}");
    let (st, _) = http(s.addr, "GET", "/api/health", None, None).await;
    assert_eq!(st, 200);
}

#[tokio::test]
async fn websocket_garbage_gets_an_error_and_oversized_messages_close_only_that_client() {
    let (_d, s) = server("bad-ws");
    let url = format!("ws://{}/api/ws", s.addr);
    let (mut watcher, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    let (mut w, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    async fn error_reply(w: &mut common::Ws) -> serde_json::Value {
        loop {
            let m = tokio::time::timeout(Duration::from_secs(5), w.next()).await.unwrap().unwrap().unwrap();
            if let Message::Text(t) = m {
                let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                if v["type"] == "error" {
                    return v;
                }
            }
        }
    }
    for bad in [
        "not json",
        "{\"subscribe\": [\"nonsense\"]}",
        "{\"subscribe\": 5}",
        "[]",
        "{\"subscribe\": [\"telemetry\"], \"x\": 1}",
    ] {
        w.send(Message::Text(bad.into())).await.unwrap();
        let v = error_reply(&mut w).await;
        assert!(v["error"].as_str().is_some_and(|e| !e.is_empty()), "{bad}: {v}");
    }
    w.send(Message::Binary(vec![0u8, 1, 2, 255].into())).await.unwrap();
    assert!(error_reply(&mut w).await["error"].as_str().unwrap().contains("binary"));
    // 1 MiB: beyond the 64 KiB limit; the server closes this connection.
    let _ = w.send(Message::Text("x".repeat(1 << 20).into())).await;
    let closed = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match w.next().await {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return true,
                Some(Ok(_)) => {}
            }
        }
    })
    .await
    .unwrap_or(false);
    assert!(closed, "oversized message did not close the connection");
    // The other client and the server carry on.
    watcher.send(Message::Text("{\"subscribe\": [\"stage\"]}".into())).await.unwrap();
    let ok = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            if let Some(Ok(Message::Text(t))) = watcher.next().await {
                if t.as_str().contains("\"subscribed\"") {
                    return true;
                }
            }
        }
    })
    .await
    .unwrap_or(false);
    assert!(ok, "the other client stopped being served");
    let (st, _) = http(s.addr, "GET", "/api/health", None, None).await;
    assert_eq!(st, 200);
}

/// The body of a raw response, after its headers.
fn body_of(resp: &str) -> &str {
    resp.split_once("\r\n\r\n").map_or("", |(_, b)| b)
}

/// The edges an outside tester found, each answered as the API promises: a path that is not
/// UTF-8 once decoded is a JSON 400 (it was plain text); a body typed `text/html` or
/// `application/octet-stream` is 415, not parsed as JSON; two `Host` headers are 400 (the first
/// won); and none of them moves the stage.
#[tokio::test]
async fn requests_at_the_edges_get_json_refusals_and_move_nothing() {
    let (_d, s) = server("bad-edges");
    let addr = s.addr;
    let (st, body) = raw_http_bytes(addr, "GET", "/api/runs/%FF%FE/telemetry.json").await;
    assert_eq!(st, 400);
    common::assert_json_error(axum::http::StatusCode::BAD_REQUEST, &body, "a path that is not UTF-8");
    for ct in ["text/html", "application/octet-stream", "application/xml"] {
        let body = r#"{"x_um": 100}"#;
        let req = format!(
            "POST /api/stage/move HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: {ct}\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        );
        let resp = raw(addr, req.as_bytes()).await;
        assert!(resp.starts_with("HTTP/1.1 415"), "{ct}: {resp}");
        let v: serde_json::Value = serde_json::from_str(body_of(&resp)).unwrap();
        assert_eq!(v["field"], "Content-Type", "{v}");
    }
    let req = format!(
        "POST /api/stage/move HTTP/1.1\r\nHost: {addr}\r\nHost: evil.example\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: 13\r\n\r\n{{\"x_um\": 100}}"
    );
    let resp = raw(addr, req.as_bytes()).await;
    assert!(resp.starts_with("HTTP/1.1 400"), "two Host headers: {resp}");
    assert!(body_of(&resp).contains("Host"), "{resp}");
    let (_, st) = common::json(addr, "GET", "/api/state", None).await;
    assert_eq!(st["moves"], 0, "{st}");
}

/// A client that closes its WebSocket with a code no endpoint may send (999) gets a close
/// frame back (1002, protocol error) before the connection ends, as RFC 6455 §7.4 asks; it was
/// dropped without one.
#[tokio::test]
async fn a_websocket_closed_with_an_invalid_code_gets_a_close_frame() {
    let (_d, s) = server("bad-ws-close");
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{}/api/ws", s.addr)).await.unwrap();
    // Code 999: below the range any endpoint may send (RFC 6455 §7.4.2).
    let raw_close = Message::Close(Some(tokio_tungstenite::tungstenite::protocol::CloseFrame {
        code: 999.into(),
        reason: "".into(),
    }));
    ws.send(raw_close).await.unwrap();
    let mut close = None;
    let _ = tokio::time::timeout(Duration::from_secs(5), async {
        while let Some(m) = ws.next().await {
            match m {
                Ok(Message::Close(c)) => {
                    close = Some(c);
                    break;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
    })
    .await;
    let frame = close.expect("a close frame before the end").expect("with a code");
    assert_eq!(u16::from(frame.code), 1002, "{frame:?}");
}
