//! Hardening: no request can crash, stall or steer the lab. Each test is the regression test of
//! one finding of the outside probe (issue 11), checked against something we did not write
//! where there is one: RFC 7235's case-insensitive scheme, tungstenite's client-side subprotocol check, SQLite's
//! own quick_check, the kernel's view of the process (VmRSS) and of the socket (EOF). The halt
//! has its own file, `halt.rs`; the ranges of every number theirs, `ranges.rs`.

mod common;
use common::{Server, TempDir, call_raw, json, numeric_properties};
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// `max_iterations: 10^15` crashed the server (a vector sized by it); 4e9 too. Now: 422, and a
/// burst of such requests on every numeric field changes the server's memory by a few MB at
/// most, and the server answers the next request.
#[tokio::test]
async fn huge_numbers_neither_crash_nor_grow_the_server() {
    let d = TempDir::new("hard-rss");
    let srv = Server::start(&common::root().join("tests/configs/fast.toml"), d.path(), &[]);
    let addr = srv.addr;
    let (s, v) = json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await;
    assert_eq!(s, 201, "{v}");
    let (_, doc) = json(addr, "GET", "/api/openapi.json", None).await;
    let props = numeric_properties(&doc);
    // Warm up the allocator and the paths, then measure.
    for _ in 0..3 {
        json(addr, "POST", "/api/runs", Some("{\"max_iterations\": 1000000000000000}")).await;
    }
    let before = common::rss_kb(srv.child.id());
    for round in 0..3 {
        for (route, _, field, _) in &props {
            for v in ["1000000000000000", "4000000000", "1e308", "18446744073709551615"] {
                let body = format!("{{\"{field}\": {v}}}");
                let (s, r) = json(addr, "POST", route, Some(&body)).await;
                assert!(s == 422 || s == 400, "round {round}: {route} {body}: {s} {r}");
            }
        }
    }
    let after = common::rss_kb(srv.child.id());
    let (s, _) = json(addr, "GET", "/api/health", None).await;
    assert_eq!(s, 200, "the server still answers");
    assert!(after < before + 8 * 1024, "memory grew from {before} kB to {after} kB");
    // And the same request that crashed it is refused naming the field.
    let (s, r) = json(addr, "POST", "/api/runs", Some("{\"max_iterations\": 1000000000000000}")).await;
    assert_eq!((s, r["field"].as_str()), (422, Some("max_iterations")), "{r}");
}

/// `{"x_um":50}garbage` and two objects moved the stage: the parser never checked the end of
/// its input. Now 400, and the stage has not moved.
#[tokio::test]
async fn trailing_data_after_the_body_is_refused_and_nothing_moves() {
    let d = TempDir::new("hard-trailing");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    for body in [r#"{"x_um":50}garbage"#, r#"{"x_um":100} {"y_um":200}"#, "{\"x_um\":1}}", "{\"x_um\":1},"] {
        let (s, r) = common::post(&app, "/api/stage/move", body).await;
        assert_eq!(s, 400, "{body}: {r}");
        assert!(r["error"].as_str().is_some(), "{r}");
    }
    // A body of whitespace alone is not JSON either (it started a run); no body at all is `{}`.
    for body in ["\r", " ", "\n\t"] {
        let (s, r) = common::post(&app, "/api/runs", body).await;
        assert_eq!(s, 400, "{body:?}: {r}");
    }
    assert_eq!(common::post(&app, "/api/runs", "").await.0, 412, "an empty body is {{}} (no desired image yet)");
    // Whitespace after the object is not data.
    assert_eq!(common::post(&app, "/api/stage/move", "{\"x_um\": 0}\r\n \n").await.0, 200);
    let (_, _, st) = call_raw(&app, "GET", "/api/state", vec![], &[]).await;
    let st: Value = serde_json::from_slice(&st).unwrap();
    assert_eq!(st["pose"]["x_um"], 0.0, "{st}");
    assert_eq!(st["pose"]["y_um"], 0.0, "{st}");
}

/// DNS rebinding: `Host: evil.example` with a matching Origin moved the stage, read the state
/// and opened the WebSocket. A loopback listener now answers only loopback names (any port)
/// and `auth.allowed_hosts`, on every route; requests without a Host (not from a browser) pass.
#[tokio::test]
async fn a_loopback_server_answers_only_to_loopback_host_names() {
    let d = TempDir::new("hard-host");
    let (app, _lab) = common::app("fast.toml", "[auth]\nallowed_hosts = [\"lab-pc.local\"]\n", d.path());
    let ws_headers = [
        ("connection", "upgrade"),
        ("upgrade", "websocket"),
        ("sec-websocket-version", "13"),
        ("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ=="),
    ];
    for host in ["evil.example:8080", "evil.example", "127.0.0.1.evil.example", "localhost.evil:80", "127.0.0.1:80x"] {
        let origin = format!("http://{host}");
        let h = [("host", host), ("origin", origin.as_str()), ("content-type", "application/json")];
        let (s, _, b) = call_raw(&app, "POST", "/api/stage/move", br#"{"x_um": 5}"#.to_vec(), &h).await;
        assert_eq!(s, 403, "move with Host {host}");
        let v: Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(v["field"], "Host", "{v}");
        for path in ["/api/state", "/", "/index.html"] {
            assert_eq!(call_raw(&app, "GET", path, vec![], &h[..2]).await.0, 403, "GET {path} with Host {host}");
        }
        let mut wh = ws_headers.to_vec();
        wh.push(("host", host));
        wh.push(("origin", origin.as_str()));
        assert_eq!(call_raw(&app, "GET", "/api/ws", vec![], &wh).await.0, 403, "WebSocket with Host {host}");
    }
    for host in ["127.0.0.1:8080", "localhost:8080", "LOCALHOST", "[::1]:8080", "127.0.0.2", "lab-pc.local:8080"] {
        let h = [("host", host)];
        assert_eq!(call_raw(&app, "GET", "/api/state", vec![], &h).await.0, 200, "Host {host}");
    }
    assert_eq!(call_raw(&app, "GET", "/api/state", vec![], &[]).await.0, 200, "no Host");
    assert_eq!(common::post(&app, "/api/stage/move", r#"{"x_um": 0}"#).await.0, 200);
}

/// The rule itself, for a listener beyond the loopback: unrestricted without allowed_hosts (the
/// token guards it), restricted to them with.
#[test]
fn the_host_rule_of_a_lan_listener() {
    use photoservo::server::HostRule;
    let lan: std::net::SocketAddr = "0.0.0.0:8080".parse().unwrap();
    assert!(HostRule::new(lan, &[]).allows("192.168.1.5:8080"));
    let r = HostRule::new(lan, &["Lab-PC.local".into(), "10.1.2.3:8080".into()]);
    assert!(r.allows("lab-pc.local:8080") && r.allows("10.1.2.3:8080"));
    assert!(!r.allows("10.1.2.3:9000") && !r.allows("evil.example") && !r.allows("localhost:8080"));
    let lo = HostRule::new("127.0.0.1:8080".parse().unwrap(), &[]);
    assert!(lo.allows("127.0.0.1") && lo.allows("[::1]") && !lo.allows("[::1]x") && !lo.allows(""));
}

/// A config's allowed_hosts entry that is not a host name is refused at start-up, naming it.
#[test]
fn a_bad_allowed_host_is_refused_naming_the_entry() {
    let sf = photoservo::config::ServeFile::parse("[auth]\nallowed_hosts = [\"lab.local\", \"http://x/\"]\n").unwrap();
    let e = sf.resolve(&common::root(), None).unwrap_err();
    assert_eq!(e.field, "auth.allowed_hosts[1]", "{e}");
}

/// `Authorization: bearer <token>` (lower case) was refused: the scheme is case-insensitive
/// (RFC 7235 §2.1). Halting is allowed with the viewer's token (an emergency stop for anyone
/// who may watch the stage); moving is not.
#[tokio::test]
async fn the_bearer_scheme_is_case_insensitive_and_a_viewer_may_halt() {
    let d = TempDir::new("hard-bearer");
    let tokens = "[auth]\ntoken = \"operator-token-0123456789\"\nviewer_token = \"viewer-token-0123456789ab\"\n";
    let (app, _lab) = common::app("fast.toml", tokens, d.path());
    for scheme in ["Bearer", "bearer", "BEARER", "bEaReR"] {
        let h = format!("{scheme} {}", common::OPERATOR);
        assert_eq!(call_raw(&app, "GET", "/api/state", vec![], &[("authorization", &h)]).await.0, 200, "{scheme}");
    }
    let viewer = format!("Bearer {}", common::VIEWER);
    let h = [("authorization", viewer.as_str()), ("content-type", "application/json")];
    assert_eq!(call_raw(&app, "POST", "/api/stage/halt", vec![], &h).await.0, 200, "a viewer halts");
    assert_eq!(call_raw(&app, "POST", "/api/stage/move", br#"{"x_um":1}"#.to_vec(), &h).await.0, 403);
    assert_eq!(call_raw(&app, "POST", "/api/desired", b"{}".to_vec(), &h).await.0, 403);
    assert_eq!(call_raw(&app, "POST", "/api/stage/halt", vec![], &[]).await.0, 401, "no token, no halt");
}

/// Every `$ref` of the OpenAPI document resolves from the document's root (three pointed at
/// `#/$defs/PoseUmDeg`, which exists only inside the embedded schema).
#[tokio::test]
async fn every_openapi_reference_resolves_from_the_root() {
    let d = TempDir::new("hard-refs");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (_, _, doc) = call_raw(&app, "GET", "/api/openapi.json", vec![], &[]).await;
    let doc: Value = serde_json::from_slice(&doc).unwrap();
    fn walk(v: &Value, doc: &Value, n: &mut usize) {
        match v {
            Value::Object(o) => {
                if let Some(r) = o.get("$ref").and_then(|r| r.as_str()) {
                    let ptr = r.strip_prefix('#').unwrap_or_else(|| panic!("external $ref {r}"));
                    assert!(doc.pointer(ptr).is_some(), "{r} does not resolve");
                    *n += 1;
                }
                o.values().for_each(|x| walk(x, doc, n));
            }
            Value::Array(a) => a.iter().for_each(|x| walk(x, doc, n)),
            _ => {}
        }
    }
    let mut n = 0;
    walk(&doc, &doc, &mut n);
    assert!(n >= 10, "{n} references");
    assert!(!doc.to_string().contains("$defs"), "no nested definitions left");
}

/// Slow-header connections stayed open forever. Now a connection whose request headers are not
/// complete within the header timeout is closed by the server (the client reads EOF), and while
/// 200 such connections are open, a normal request is answered.
#[tokio::test]
async fn slow_header_connections_are_closed_and_do_not_block_others() {
    let d = TempDir::new("hard-slow");
    let srv = Server::start(&common::root().join("tests/configs/fast.toml"), d.path(), &[]);
    let addr = srv.addr;
    let mut conns = Vec::new();
    for _ in 0..200 {
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        s.write_all(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ").await.unwrap();
        conns.push(s);
    }
    let (s, _) = json(addr, "GET", "/api/health", None).await;
    assert_eq!(s, 200, "answered while 200 slow clients hold connections");
    let limit = photoservo::server::listener::HEADER_READ_TIMEOUT + Duration::from_secs(10);
    for (i, c) in conns.iter_mut().enumerate() {
        let mut buf = [0u8; 256];
        let r = tokio::time::timeout(limit, c.read(&mut buf)).await;
        match r {
            Ok(Ok(0)) | Ok(Err(_)) => {}
            Ok(Ok(n)) => {
                // A 408 before the close is fine too; then the close.
                let text = String::from_utf8_lossy(&buf[..n]).to_string();
                assert!(text.starts_with("HTTP/1.1 4"), "connection {i}: {text}");
            }
            Err(_) => panic!("connection {i} still open after {limit:?}"),
        }
    }
}

/// The `bearer.<token>` subprotocol was accepted but not echoed, so browsers (and tungstenite,
/// which checks it the same way) dropped the connection. Now the server names it back.
#[tokio::test]
async fn the_websocket_echoes_the_bearer_subprotocol_and_closes_1009_on_oversized_messages() {
    let d = TempDir::new("hard-ws");
    let cfg = d.path().join("serve.toml");
    let fast = std::fs::read_to_string(common::root().join("tests/configs/fast.toml")).unwrap();
    std::fs::write(&cfg, format!("{fast}\n[auth]\ntoken = \"{}\"\n", common::OPERATOR)).unwrap();
    let data = d.path().join("data");
    let srv = Server::start(&cfg, &data, &[]);
    let mut req = format!("ws://{}/api/ws", srv.addr).into_client_request().unwrap();
    let proto = format!("bearer.{}", common::OPERATOR);
    req.headers_mut().insert("sec-websocket-protocol", proto.parse().unwrap());
    let (mut ws, resp) = tokio_tungstenite::connect_async(req).await.expect("the handshake succeeds");
    assert_eq!(resp.headers()["sec-websocket-protocol"], proto.as_str());
    let first = ws.next().await.unwrap().unwrap();
    assert!(first.to_text().unwrap().contains("\"hello\""), "{first:?}");
    // A 200 kB message: the server says why it closes (1009, message too big).
    ws.send(tokio_tungstenite::tungstenite::Message::text("x".repeat(200_000))).await.unwrap();
    let t = Instant::now();
    let code = loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await.expect("a close frame") {
            Some(Ok(tokio_tungstenite::tungstenite::Message::Close(Some(f)))) => break u16::from(f.code),
            Some(Ok(_)) => {}
            other => panic!("no close frame: {other:?}"),
        }
        assert!(t.elapsed() < Duration::from_secs(10));
    };
    assert_eq!(code, 1009);
}

/// A damaged database was used silently. Now start-up runs SQLite's quick_check and refuses a
/// damaged file with a message naming it and the way out (--data-dir), without writing a byte
/// to it; a zero-length file starts an empty history with a warning.
#[tokio::test]
async fn a_damaged_database_is_refused_and_left_untouched() {
    let d = TempDir::new("hard-db");
    let data = d.path().join("data");
    let fast = common::root().join("tests/configs/fast.toml");
    {
        let mut srv = Server::start(&fast, &data, &[]);
        let addr = srv.addr;
        assert_eq!(json(addr, "POST", "/api/desired", Some("{\"frames\": 2}")).await.0, 201);
        assert_eq!(json(addr, "POST", "/api/stage/move", Some("{\"x_um\": 30}")).await.0, 200);
        assert_eq!(json(addr, "POST", "/api/runs", Some("{}")).await.0, 201);
        let t = Instant::now();
        while !json(addr, "GET", "/api/state", None).await.1["run"].is_null() {
            assert!(t.elapsed() < Duration::from_secs(60));
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        srv.sigterm();
    }
    let db = data.join("photoservo.sqlite");
    // Fold the WAL in with SQLite itself, then damage the b-tree pages' headers.
    {
        let c = rusqlite::Connection::open(&db).unwrap();
        c.execute_batch("PRAGMA wal_checkpoint(TRUNCATE); PRAGMA journal_mode = DELETE;").unwrap();
    }
    let mut bytes = std::fs::read(&db).unwrap();
    let page = u16::from_be_bytes([bytes[16], bytes[17]]) as usize;
    let page = if page == 1 { 65536 } else { page };
    assert!(bytes.len() / page >= 3, "a few pages to damage");
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    for p in 1..bytes.len() / page {
        for b in &mut bytes[p * page..p * page + 64] {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            *b = seed as u8;
        }
    }
    std::fs::write(&db, &bytes).unwrap();
    let verdict: String = rusqlite::Connection::open(&db)
        .and_then(|c| c.query_row("PRAGMA quick_check", [], |r| r.get(0)))
        .unwrap_or_else(|e| e.to_string());
    assert_ne!(verdict, "ok", "SQLite itself sees the damage");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .args(["serve", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(&data)
        .arg("--config")
        .arg(&fast)
        .output()
        .unwrap();
    assert!(!out.status.success(), "started on a damaged database");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&db.display().to_string()) && err.contains("damaged") && err.contains("--data-dir"), "{err}");
    assert_eq!(std::fs::read(&db).unwrap(), bytes, "not a byte written into the damaged file");
    assert!(
        !data.join("photoservo.sqlite-wal").exists()
            || std::fs::metadata(data.join("photoservo.sqlite-wal")).unwrap().len() == 0
    );

    // A zero-length file: an empty history, said out loud.
    std::fs::write(&db, b"").unwrap();
    let log = d.path().join("log.txt");
    let mut srv = Server::start_logged(&fast, &data, &log);
    let (s, runs) = json(srv.addr, "GET", "/api/runs", None).await;
    assert_eq!(s, 200, "{runs}");
    srv.sigterm();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("warning") && text.contains("empty"), "{text}");
}
