//! Speaking to a server over real sockets: reqwest (a client we did not write), raw bytes for
//! the requests a URL library would repair, the WebSocket type, the OpenAPI document's numbers.

use serde_json::Value;
use std::net::SocketAddr;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// One HTTP request through reqwest (a client we did not write); returns status and body.
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&str>,
    token: Option<&str>,
) -> (u16, String) {
    let (s, b) = http_bytes(addr, method, path, body.map(|b| b.as_bytes().to_vec()), token).await;
    (s, String::from_utf8_lossy(&b).into_owned())
}

/// One HTTP request through reqwest; returns status and the body's bytes. Paths must be valid
/// URL paths (reqwest normalises `..` and `\`): malformed requests go through
/// [`raw_http_bytes`].
pub async fn http_bytes(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<Vec<u8>>,
    token: Option<&str>,
) -> (u16, Vec<u8>) {
    // A client per request: each test has its own runtime, and a pooled connection must not
    // outlive it. No proxy, whatever the environment says.
    let client = reqwest::Client::builder().no_proxy().build().unwrap();
    let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
    let mut req = client.request(method, format!("http://{addr}{path}"));
    if let Some(b) = body.filter(|b| !b.is_empty()) {
        req = req.header(reqwest::header::CONTENT_TYPE, "application/json").body(b);
    }
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    let r = req.send().await.unwrap_or_else(|e| panic!("{path}: {e}"));
    let status = r.status().as_u16();
    (status, r.bytes().await.unwrap_or_else(|e| panic!("{path}: body: {e}")).to_vec())
}

/// One HTTP/1.1 request written byte for byte on a socket, the path as given (for the requests
/// a URL library would repair: `/../`, `\`, `%00`); returns status and body (de-chunked).
pub async fn raw_http_bytes(addr: SocketAddr, method: &str, path: &str) -> (u16, Vec<u8>) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: 0\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").expect("headers");
    let head = String::from_utf8_lossy(&buf[..split]).into_owned();
    let status: u16 = head.split(' ').nth(1).unwrap().parse().unwrap();
    let mut payload = buf[split + 4..].to_vec();
    if head.to_ascii_lowercase().contains("transfer-encoding: chunked") {
        payload = dechunk(&payload);
    }
    (status, payload)
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(nl) = b.windows(2).position(|w| w == b"\r\n") {
        let n = usize::from_str_radix(std::str::from_utf8(&b[..nl]).unwrap().trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.extend_from_slice(&b[nl + 2..nl + 2 + n]);
        b = &b[nl + 2 + n + 2..];
    }
    out
}

pub async fn json(addr: SocketAddr, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
    let (s, b) = http(addr, method, path, body, None).await;
    (s, serde_json::from_str(&b).unwrap_or(Value::Null))
}

/// Polls `GET /api/state` until the stage reports `stopped` (at most 30 s); the last state.
pub async fn wait_stopped(addr: SocketAddr) -> Value {
    let t = std::time::Instant::now();
    loop {
        let (s, v) = json(addr, "GET", "/api/state", None).await;
        assert_eq!(s, 200, "the server keeps serving: {v}");
        if v["motion"] == "stopped" {
            return v;
        }
        assert!(t.elapsed() < std::time::Duration::from_secs(30), "stage never stopped: {v}");
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
}

pub type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The request bodies' numeric properties, from the served OpenAPI document: (route, schema
/// name, property, its schema).
pub fn numeric_properties(doc: &Value) -> Vec<(&'static str, &'static str, String, Value)> {
    let mut out = Vec::new();
    for (route, name) in [
        ("/api/runs", "RunRequest"),
        ("/api/targets", "TargetRequest"),
        ("/api/plans", "PlanRequest"),
        ("/api/desired", "DesiredRequest"),
        ("/api/noise-map", "NoiseRequest"),
        ("/api/calibrate", "CalibrateRequest"),
        ("/api/stage/move", "MoveRequest"),
    ] {
        let props = doc["components"]["schemas"][name]["properties"].as_object().unwrap();
        for (k, p) in props {
            let t = p["type"].to_string();
            if t.contains("integer") || t.contains("number") {
                out.push((route, name, k.clone(), p.clone()));
            }
        }
    }
    out
}
