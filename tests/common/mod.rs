//! Helpers for the server tests: an in-process lab for router tests, the real binary on
//! port 0 for end-to-end tests, an HTTP client (reqwest; raw bytes for malformed requests), and
//! temporary data directories.
#![allow(dead_code)]

use photoservo::config::ServeFile;
use photoservo::server::{self, Lab};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh directory under the system temp dir, removed on drop.
pub struct TempDir(pub PathBuf);
impl TempDir {
    pub fn new(tag: &str) -> Self {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("photoservo-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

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

/// The binary, serving `config` on a free port.
pub struct Server {
    pub child: Child,
    pub addr: SocketAddr,
}

impl Server {
    pub fn start(config: &Path, data: &Path, env: &[(&str, &str)]) -> Server {
        Self::spawn(config, data, env, None, None)
    }
    /// As [`Server::start`], under `ulimit -n descriptors` (soft and hard: the server cannot
    /// raise it).
    pub fn start_with_descriptors(config: &Path, data: &Path, descriptors: u32) -> Server {
        Self::spawn(config, data, &[], None, Some(descriptors))
    }
    /// As [`Server::start`], with the server's stdout (after the address line) and stderr
    /// written to `log`.
    pub fn start_logged(config: &Path, data: &Path, log: &Path) -> Server {
        Self::spawn(config, data, &[], Some(log), None)
    }
    /// The test binds the port (0: a free one) and hands the socket to the server as its
    /// descriptor 3 (`--listen-fd 3`): the address is known before the server starts, and
    /// nothing is read from its output. Returns once the server answers its health check.
    fn spawn(config: &Path, data: &Path, env: &[(&str, &str)], log: Option<&Path>, fds: Option<u32>) -> Server {
        use std::os::fd::AsRawFd;
        use std::os::unix::process::CommandExt;
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let mut cmd = match fds {
            None => Command::new(env!("CARGO_BIN_EXE_photoservo")),
            Some(n) => {
                let mut c = Command::new("sh");
                c.arg("-c").arg(format!("ulimit -n {n} && exec \"$0\" \"$@\"")).arg(env!("CARGO_BIN_EXE_photoservo"));
                c
            }
        };
        cmd.arg("serve")
            .arg("--config")
            .arg(config)
            .arg("--listen-fd")
            .arg("3")
            .arg("--data-dir")
            .arg(data)
            .current_dir(root());
        match log {
            Some(l) => {
                let f = std::fs::File::create(l).unwrap();
                cmd.stdout(Stdio::from(f.try_clone().unwrap())).stderr(Stdio::from(f))
            }
            None => cmd.stdout(Stdio::null()).stderr(Stdio::inherit()),
        };
        for (k, v) in env {
            cmd.env(k, v);
        }
        let fd = listener.as_raw_fd();
        // SAFETY: dup2 and fcntl are async-signal-safe; in the child only, they put the
        // listener at descriptor 3 without close-on-exec (the parent's copy keeps it, so that no other
        // child started meanwhile inherits the socket).
        unsafe {
            cmd.pre_exec(move || {
                // dup2 onto itself would leave close-on-exec set: clear it instead.
                let ok = if fd == 3 { libc::fcntl(3, libc::F_SETFD, 0) == 0 } else { libc::dup2(fd, 3) == 3 };
                if ok { Ok(()) } else { Err(std::io::Error::last_os_error()) }
            });
        }
        let mut child = cmd.spawn().expect("start photoservo serve");
        drop(listener);
        wait_ready(addr, &mut child);
        Server { child, addr }
    }
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
    pub fn sigterm(&mut self) -> std::process::ExitStatus {
        unsafe_kill(self.child.id(), "TERM");
        self.child.wait().unwrap()
    }
}

/// Waits (at most 60 s) until the server at `addr` answers `GET /api/health`; panics if it
/// exits first.
fn wait_ready(addr: SocketAddr, child: &mut Child) {
    use std::io::{Read, Write};
    let t0 = std::time::Instant::now();
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            panic!("photoservo serve exited before it was ready: {status}");
        }
        assert!(t0.elapsed() < std::time::Duration::from_secs(60), "photoservo serve not ready within 60 s");
        let probe = (|| -> std::io::Result<bool> {
            let mut s = std::net::TcpStream::connect(addr)?;
            s.set_read_timeout(Some(std::time::Duration::from_secs(5)))?;
            s.write_all(format!("GET /api/health HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes())?;
            let mut head = [0u8; 12];
            s.read_exact(&mut head)?;
            Ok(head.starts_with(b"HTTP/1.1 200"))
        })();
        if probe.unwrap_or(false) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn unsafe_kill(pid: u32, sig: &str) {
    let _ = Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).status();
}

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

pub const FIG5: &str = r#"{"x_um": 500, "y_um": 500, "z_um": -1000, "rx_deg": 2, "ry_deg": -2, "rz_deg": -2}"#;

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

pub const OPERATOR: &str = "operator-token-0123456789";
pub const VIEWER: &str = "viewer-token-0123456789ab";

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

/// A tmpfs of `size_mb` mounted on `dir`, unmounted on drop. None when this process may not
/// mount (not root): the caller says so and skips; as root a failure to mount panics.
pub struct Tmpfs(pub PathBuf);
impl Tmpfs {
    pub fn mount(dir: &Path, size_mb: u32) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size_mb}m"), "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            let root_user = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0"));
            assert!(!root_user, "running as root but cannot mount a tmpfs on {}", dir.display());
            eprintln!("skipped: mounting a tmpfs needs root");
            return None;
        }
        Some(Tmpfs(dir.to_path_buf()))
    }
    pub fn remount_read_only(&self) {
        let s = Command::new("mount").args(["-o", "remount,ro"]).arg(&self.0).status().unwrap();
        assert!(s.success(), "remount read-only");
    }
}
impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// Fills the file system holding `dir` until fewer than `leave_bytes` remain (a file `fill`).
pub fn fill_disk(dir: &Path, leave_bytes: u64) {
    use std::io::Write;
    let mut f = std::fs::File::create(dir.join("fill")).unwrap();
    let chunk = vec![0x5au8; 64 * 1024];
    loop {
        let free = fs_free(dir);
        if free <= leave_bytes {
            break;
        }
        let n = ((free - leave_bytes) as usize).min(chunk.len());
        if f.write_all(&chunk[..n]).is_err() {
            break;
        }
        let _ = f.flush();
    }
    let _ = f.sync_all();
}

/// Bytes available on the file system holding `dir` (df).
pub fn fs_free(dir: &Path) -> u64 {
    let out = Command::new("df").args(["-B1", "--output=avail"]).arg(dir).output().unwrap();
    String::from_utf8_lossy(&out.stdout).lines().nth(1).and_then(|l| l.trim().parse().ok()).unwrap_or(0)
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
