//! The lab in-process: a config from tests/configs, the server's parts without a socket, the
//! router called directly, and a camera that stalls on demand.

use super::root;
use photoservo::config::ServeFile;
use photoservo::server::{self, Lab};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;

/// A config file under tests/configs with `extra` TOML appended, its records in `data`.
pub fn serve_config(config: &str, extra: &str, data: &Path) -> photoservo::config::Serve {
    let text = std::fs::read_to_string(root().join("tests/configs").join(config)).unwrap() + "\n" + extra;
    let mut sf = ServeFile::parse(&text).unwrap();
    sf.data_dir = Some(data.to_path_buf());
    sf.resolve(&root(), None).unwrap()
}

/// An in-process lab from a config file under tests/configs, with `extra` TOML appended.
pub fn lab(config: &str, extra: &str, data: &Path) -> Lab {
    let cfg = serve_config(config, extra, data);
    let tex = Arc::new(photoservo::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = photoservo::sim::devices(&cfg.lab, tex, cfg.initial, 7);
    server::start(&cfg, Box::new(stage), Box::new(cam), root().join("static")).unwrap()
}

/// The router of an in-process lab from a config under tests/configs (with `extra` TOML), and
/// the lab (kept alive beside it).
pub fn app(config: &str, extra: &str, data: &Path) -> (axum::Router, Lab) {
    let lab = lab(config, extra, data);
    (server::router(lab.state.clone()), lab)
}

/// One request through the router in-process, with extra headers; returns status, headers and
/// the body's bytes.
pub async fn call_raw(
    app: &axum::Router,
    method: &str,
    uri: &str,
    body: Vec<u8>,
    headers: &[(&str, &str)],
) -> (axum::http::StatusCode, axum::http::HeaderMap, Vec<u8>) {
    use tower::ServiceExt;
    let mut b = axum::http::Request::builder().method(method).uri(uri);
    for (k, v) in headers {
        b = b.header(*k, *v);
    }
    let req = b.body(axum::body::Body::from(body)).unwrap();
    let resp = app.clone().oneshot(req).await.unwrap();
    let (status, headers) = (resp.status(), resp.headers().clone());
    let bytes = axum::body::to_bytes(resp.into_body(), 1 << 26).await.unwrap();
    (status, headers, bytes.to_vec())
}

/// Every 4xx and 5xx of the API carries a JSON object with a non-empty `error` string.
pub fn assert_json_error(status: axum::http::StatusCode, body: &[u8], context: &str) {
    let v: Value = serde_json::from_slice(body)
        .unwrap_or_else(|_| panic!("{context}: {status} without a JSON body: {:?}", String::from_utf8_lossy(body)));
    assert!(v["error"].as_str().is_some_and(|s| !s.is_empty()), "{context}: {status} body {v} has no error text");
}

/// A JSON request through the router, with the operator's (or any) bearer `token`; returns the
/// status and the body (null if it is not JSON).
pub async fn call_as(
    app: &axum::Router,
    method: &str,
    uri: &str,
    body: Option<&str>,
    token: Option<&str>,
) -> (axum::http::StatusCode, Value) {
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut headers = vec![("content-type", "application/json")];
    if let Some(a) = &auth {
        headers.push(("authorization", a.as_str()));
    }
    let (s, _, b) = call_raw(app, method, uri, body.unwrap_or("").as_bytes().to_vec(), &headers).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

/// A JSON request through the router without a token; the status as a number.
pub async fn call(app: &axum::Router, method: &str, uri: &str, body: &str) -> (u16, Value) {
    let (s, v) = call_as(app, method, uri, Some(body), None).await;
    (s.as_u16(), v)
}

/// A JSON POST through the router (see [`call`]).
pub async fn post(app: &axum::Router, path: &str, body: &str) -> (u16, Value) {
    call(app, "POST", path, body).await
}

/// A camera whose frames stop when told, like an unplugged USB camera: the simulated camera
/// inside; while `stalled`, each grab waits `timeout` and fails with a timeout, as the V4L2
/// camera's poll does.
pub struct StallingCamera {
    pub inner: photoservo_hw::sim_camera::SimCamera,
    pub stalled: Arc<std::sync::atomic::AtomicBool>,
    pub timeout: std::time::Duration,
}

impl photoservo_hw::Camera for StallingCamera {
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn grab(&mut self, out: &mut photoservo_core::ImageU8) -> Result<(), photoservo_hw::CameraError> {
        if self.stalled.load(std::sync::atomic::Ordering::Relaxed) {
            std::thread::sleep(self.timeout);
            return Err(photoservo_hw::CameraError::Timeout(self.timeout));
        }
        self.inner.grab(out)
    }
}

/// An in-process lab whose camera can be stalled.
pub fn lab_with_stalling_camera(config: &str, extra: &str, data: &Path) -> (Lab, Arc<std::sync::atomic::AtomicBool>) {
    let cfg = serve_config(config, extra, data);
    let tex = Arc::new(photoservo::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = photoservo::sim::devices(&cfg.lab, tex, cfg.initial, 7);
    let stalled = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let cam = StallingCamera { inner: cam, stalled: stalled.clone(), timeout: std::time::Duration::from_millis(300) };
    (server::start(&cfg, Box::new(stage), Box::new(cam), root().join("static")).unwrap(), stalled)
}
