//! Security, in-process and against the binary: the operator's and the viewer's tokens, the
//! Origin check (REST and WebSocket), no form bodies, CORS only for configured origins, tokens
//! never printed, loopback by default.

mod common;
use common::{OPERATOR, Server, TempDir, VIEWER, assert_json_error, call_raw};
use futures_util::StreamExt;
use photoservo::config::ServeFile;
use std::io::Read;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const TOKENS: &str = "[auth]\ntoken = \"operator-token-0123456789\"\nviewer_token = \"viewer-token-0123456789ab\"\n";

fn bearer(t: &str) -> String {
    format!("Bearer {t}")
}

/// The viewer reads everything and moves nothing (the halt, which only stops, is allowed: see
/// `hardening.rs`); the operator does both; no token gets 401, /metrics included.
#[tokio::test]
async fn viewer_token_is_read_only_and_operator_token_moves_the_stage() {
    let d = TempDir::new("sec-roles");
    let (app, _lab) = common::app("fast.toml", TOKENS, d.path());
    let (op, viewer, wrong) = (bearer(OPERATOR), bearer(VIEWER), bearer("not-the-token-at-all-000"));
    let mv = br#"{"x_um": 10}"#.to_vec();
    for path in ["/api/state", "/api/runs", "/api/openapi.json", "/metrics"] {
        for (who, h) in [("viewer", &viewer), ("operator", &op)] {
            let (s, _, b) = call_raw(&app, "GET", path, vec![], &[("authorization", h)]).await;
            assert_eq!(s, 200, "{who} GET {path}: {}", String::from_utf8_lossy(&b));
        }
        for h in [None, Some(&wrong)] {
            let headers: Vec<(&str, &str)> = h.map(|h| ("authorization", h.as_str())).into_iter().collect();
            let (s, hd, b) = call_raw(&app, "GET", path, vec![], &headers).await;
            assert_eq!(s, 401, "GET {path} with {h:?}");
            assert_eq!(hd["www-authenticate"], "Bearer");
            assert_json_error(s, &b, path);
        }
    }
    for (path, body) in [
        ("/api/stage/move", mv.clone()),
        ("/api/desired", b"{}".to_vec()),
        ("/api/runs", b"{}".to_vec()),
        ("/api/noise-map", br#"{"frames": 2}"#.to_vec()),
        ("/api/runs/1/stop", vec![]),
    ] {
        let (s, _, b) = call_raw(&app, "POST", path, body, &[("authorization", &viewer)]).await;
        assert_eq!(s, 403, "viewer POST {path}");
        assert_json_error(s, &b, path);
        assert!(String::from_utf8_lossy(&b).contains("read-only"), "{}", String::from_utf8_lossy(&b));
    }
    let (s, _, b) = call_raw(&app, "POST", "/api/stage/move", mv, &[("authorization", &op)]).await;
    assert_eq!(s, 200, "operator move: {}", String::from_utf8_lossy(&b));
    // Health stays open for probes.
    let (s, _, _) = call_raw(&app, "GET", "/api/health", vec![], &[]).await;
    assert_eq!(s, 200);
}

/// A page on another site cannot drive the lab through its operator's browser: a foreign
/// Origin is refused on every API route, and the "simple" content types a browser may post
/// cross-site without a preflight are refused even with no token configured.
#[tokio::test]
async fn foreign_origins_and_form_bodies_are_refused() {
    let d = TempDir::new("sec-origin");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let mv = br#"{"x_um": 10}"#.to_vec();
    let host = ("host", "127.0.0.1:8080");
    for (method, path, body) in
        [("POST", "/api/stage/move", mv.clone()), ("POST", "/api/stage/halt", vec![]), ("GET", "/api/state", vec![])]
    {
        let (s, _, b) = call_raw(&app, method, path, body, &[host, ("origin", "https://evil.example")]).await;
        assert_eq!(s, 403, "{method} {path} from a foreign origin");
        assert_json_error(s, &b, path);
        assert_eq!(serde_json::from_slice::<serde_json::Value>(&b).unwrap()["field"], "Origin");
    }
    for ct in [
        "text/plain",
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=x",
        "TEXT/PLAIN;charset=utf-8",
    ] {
        let (s, _, b) = call_raw(&app, "POST", "/api/stage/move", mv.clone(), &[host, ("content-type", ct)]).await;
        assert_eq!(s, 415, "content type {ct}");
        assert_json_error(s, &b, ct);
    }
    // The dashboard itself: same origin, JSON.
    let same = [host, ("origin", "http://127.0.0.1:8080"), ("content-type", "application/json")];
    let (s, _, b) = call_raw(&app, "POST", "/api/stage/move", mv.clone(), &same).await;
    assert_eq!(s, 200, "{}", String::from_utf8_lossy(&b));
    // Scripts send no Origin.
    let (s, _, _) = call_raw(&app, "POST", "/api/stage/move", mv, &[host]).await;
    assert_eq!(s, 200);
}

/// No CORS headers unless configured; configured origins get them (preflight included), others
/// do not.
#[tokio::test]
async fn cors_only_for_configured_origins() {
    let d = TempDir::new("sec-cors");
    let (plain, _lab) = common::app("fast.toml", "", d.path());
    let pre = [
        ("host", "127.0.0.1:8080"),
        ("origin", "https://portal.example"),
        ("access-control-request-method", "POST"),
        ("access-control-request-headers", "authorization, content-type"),
    ];
    let (_, h, _) = call_raw(&plain, "OPTIONS", "/api/stage/move", vec![], &pre).await;
    assert!(h.get("access-control-allow-origin").is_none(), "CORS without configuration: {h:?}");
    let (_, h, _) = call_raw(&plain, "GET", "/api/health", vec![], &pre[..2]).await;
    assert!(h.get("access-control-allow-origin").is_none());

    let d2 = TempDir::new("sec-cors2");
    let (app2, _lab2) = common::app("fast.toml", "[http]\nallowed_origins = [\"https://portal.example\"]\n", d2.path());
    let (_, h, _) = call_raw(&app2, "OPTIONS", "/api/stage/move", vec![], &pre).await;
    assert_eq!(h["access-control-allow-origin"], "https://portal.example");
    let (s, h, _) = call_raw(&app2, "GET", "/api/state", vec![], &pre[..2]).await;
    assert_eq!(s, 200);
    assert_eq!(h["access-control-allow-origin"], "https://portal.example");
    let other = [("host", "127.0.0.1:8080"), ("origin", "https://other.example")];
    let (s, h, _) = call_raw(&app2, "GET", "/api/state", vec![], &other).await;
    assert_eq!(s, 403);
    assert!(h.get("access-control-allow-origin").is_none());
}

/// Bad auth and HTTP settings fail at start-up naming the field; the default listens on
/// loopback only.
#[test]
fn auth_settings_are_validated_and_loopback_is_the_default() {
    let cfg = ServeFile::default().resolve(&common::root(), None).unwrap();
    assert!(cfg.listen.ip().is_loopback(), "default listen {}", cfg.listen);
    assert!(cfg.token.is_none() && cfg.viewer_token.is_none() && cfg.allowed_origins.is_empty());
    for (text, field) in [
        ("[auth]\nviewer_token = \"viewer-token-0123456789ab\"\n", "auth.viewer_token"),
        ("[auth]\ntoken = \"operator-token-0123456789\"\nviewer_token = \"short\"\n", "auth.viewer_token"),
        (
            "[auth]\ntoken = \"same-token-0123456789xx\"\nviewer_token = \"same-token-0123456789xx\"\n",
            "auth.viewer_token",
        ),
        ("[http]\nallowed_origins = [\"https://ok.example\", \"portal.example/path\"]\n", "http.allowed_origins[1]"),
        ("[http]\nallowed_origins = [\"https://a.example/x\"]\n", "http.allowed_origins[0]"),
    ] {
        let e = ServeFile::parse(text).unwrap().resolve(&common::root(), None).unwrap_err();
        assert_eq!(e.field, field, "{text}: {e}");
    }
}

/// Against the binary: the WebSocket refuses a foreign Origin and a viewer-less connection,
/// accepts the viewer's token; neither token ever appears in the server's output, even after
/// refused attempts.
#[tokio::test]
async fn websocket_checks_origin_and_tokens_are_never_printed() {
    let d = TempDir::new("sec-ws");
    let cfg = d.path().join("serve.toml");
    let text = std::fs::read_to_string(common::root().join("tests/configs/fast.toml")).unwrap() + "\n" + TOKENS;
    std::fs::write(&cfg, text).unwrap();
    let log = d.path().join("stderr.log");
    let mut server = Server::start_logged(&cfg, d.path(), &log);
    let addr = server.addr;
    let url = format!("ws://{addr}/api/ws?token={VIEWER}");
    // A foreign origin: refused before the upgrade.
    let mut req = url.clone().into_client_request().unwrap();
    req.headers_mut().insert("origin", "https://evil.example".parse().unwrap());
    let Err(e) = tokio_tungstenite::connect_async(req).await else { panic!("foreign origin accepted") };
    assert!(e.to_string().contains("403"), "{e}");
    // No token, a wrong one: 401.
    for u in [format!("ws://{addr}/api/ws"), format!("ws://{addr}/api/ws?token=wrong-token-000000000")] {
        let Err(e) = tokio_tungstenite::connect_async(u).await else { panic!("accepted without the token") };
        assert!(e.to_string().contains("401"), "{e}");
    }
    // The viewer, from the dashboard's own origin.
    let mut req = url.into_client_request().unwrap();
    req.headers_mut().insert("origin", format!("http://{addr}").parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(req).await.expect("viewer connects");
    let hello = tokio::time::timeout(std::time::Duration::from_secs(5), ws.next()).await.unwrap().unwrap().unwrap();
    assert!(hello.to_text().unwrap().contains("\"hello\""));
    // Refused and accepted REST calls with both tokens.
    for t in [Some(OPERATOR), Some(VIEWER), Some("wrong-token-000000000"), None] {
        let _ = common::http(addr, "GET", "/api/state", None, t).await;
        let _ = common::http(addr, "POST", "/api/stage/move", Some("{\"x_um\": 1}"), t).await;
    }
    drop(ws);
    server.sigterm();
    let mut out = String::new();
    std::fs::File::open(&log).unwrap().read_to_string(&mut out).unwrap();
    assert!(!out.contains(OPERATOR) && !out.contains(VIEWER), "a token was printed:\n{out}");
}
