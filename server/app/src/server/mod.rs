//! The lab server: `photoservo serve`.
//!
//! - [`control`]: the control thread, sole owner of the stage and the camera; runs, moves,
//!   captures, the run state machine.
//! - [`store`]: SQLite run records, written by one thread; events are streamed after commit.
//! - [`images`]: the encoder thread and the shared PNG frames.
//! - [`api`]: REST handlers, the JSON body extractor and `ApiError`.
//! - [`ws`]: the WebSocket stream.
//! - [`listener`]: the HTTP/1.1 listener (header read timeout, connection limit, graceful end).
//! - [`openapi`]: the OpenAPI description, from the route table.
//! - [`protocol`]: the wire types, the single source of the dashboard's TypeScript types.
//! - [`metrics`], [`state`]: counters and the published state.
//!
//! Threads: the tokio runtime (HTTP, WebSocket; no device I/O, no image math, no lock held
//! across an await), the control thread, the store writer, the image encoder.

pub mod api;
pub mod control;
pub mod images;
pub mod listener;
pub mod metrics;
pub mod openapi;
pub mod protocol;
pub mod state;
pub mod store;
pub mod ws;

use crate::config::Serve;
use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use control::{Command, ControlParts};
use images::ImageSlot;
use metrics::Metrics;
use photoservo_hw::halt::{Guarded, HaltGuard, HaltLatch};
use photoservo_hw::{Camera, Stage, TravelLimits};
use state::StateSnapshot;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::Sender;
use tokio::sync::{broadcast, watch};

/// Largest request body accepted.
pub const BODY_LIMIT: usize = 64 * 1024;

/// What every handler shares. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    pub control: Sender<Command>,
    pub state: watch::Receiver<StateSnapshot>,
    pub events: broadcast::Sender<Arc<str>>,
    pub images: Arc<ImageSlot>,
    pub metrics: Arc<Metrics>,
    pub data_dir: PathBuf,
    pub token: Option<Arc<str>>,
    pub viewer_token: Option<Arc<str>>,
    /// Browser origins allowed besides the server's own.
    pub allowed_origins: Arc<[String]>,
    /// Which Host headers are answered (see [`host_allowed`]).
    pub hosts: Arc<HostRule>,
    /// Stops the stage from any handler, whatever the control thread is doing.
    pub halt: Arc<HaltLatch>,
    pub limits: TravelLimits,
    pub image_rate_hz: f64,
    pub default_desired_frames: u32,
    pub shutdown: watch::Receiver<bool>,
    pub static_dir: PathBuf,
}

/// Lowers the calling thread's scheduling priority (nice +10, which needs no privilege; on
/// Linux nice is per thread): HTTP, WebSocket streaming, PNG encoding and the store yield the
/// CPU to the control thread, which keeps the default, so that watchers cannot slow the loop.
pub fn yield_to_the_loop() {
    #[cfg(target_os = "linux")]
    // SAFETY: plain system calls on the calling thread's own id.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 10);
    }
}

/// Compares in time independent of where the strings differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = (a.len() ^ b.len()) as u8;
    for i in 0..a.len().max(b.len()) {
        let x = a.get(i).copied().unwrap_or(0);
        let y = b.get(i).copied().unwrap_or(0);
        diff |= x ^ y;
    }
    diff == 0
}

/// The token of an `Authorization: Bearer <token>` header; the scheme is case-insensitive
/// (RFC 7235 §2.1).
fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim_start().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

fn presented_token(req: &Request) -> Option<String> {
    if let Some(v) = req.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()) {
        if let Some(t) = bearer_token(v) {
            return Some(t.to_string());
        }
    }
    if req.uri().path() != "/api/ws" {
        return None;
    }
    // The WebSocket: a `token` query parameter or a `bearer.<token>` subprotocol.
    if let Some(q) = req.uri().query() {
        for pair in q.split('&') {
            if let Some(t) = pair.strip_prefix("token=") {
                return Some(t.to_string());
            }
        }
    }
    if let Some(p) = req.headers().get(header::SEC_WEBSOCKET_PROTOCOL).and_then(|v| v.to_str().ok()) {
        for proto in p.split(',') {
            if let Some(t) = proto.trim().strip_prefix("bearer.") {
                return Some(t.to_string());
            }
        }
    }
    None
}

/// Who presented which token (a request extension on guarded routes when tokens are set).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Operator,
    Viewer,
}

impl Role {
    pub fn name(&self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Viewer => "viewer",
        }
    }
}

/// The role of the presented token, compared in constant time against both tokens.
fn role(st: &AppState, req: &Request) -> Option<Role> {
    let t = presented_token(req)?;
    let is = |k: &Option<Arc<str>>| k.as_ref().is_some_and(|k| constant_time_eq(t.as_bytes(), k.as_bytes()));
    // Both comparisons always run: the time does not tell which token was close.
    let (op, viewer) = (is(&st.token), is(&st.viewer_token));
    if op {
        Some(Role::Operator)
    } else if viewer {
        Some(Role::Viewer)
    } else {
        None
    }
}

/// Which `Host` headers the server answers. A page on any domain that re-points its name at
/// 127.0.0.1 (DNS rebinding) would otherwise reach a loopback server as its own origin: its
/// requests carry that domain in Host. So a loopback listener answers only Host values naming
/// the loopback (127.0.0.1, localhost, [::1], any port) or listed in `auth.allowed_hosts`; a
/// listener beyond the loopback (which needs a token anyway) checks Host only when
/// `auth.allowed_hosts` is set. Requests without a Host (not from a browser) pass.
#[derive(Clone, Debug, Default)]
pub struct HostRule {
    pub loopback_only: bool,
    /// Names (`lab-pc.local`) or names with a port (`lab-pc.local:8080`), lower case.
    pub allowed: Vec<String>,
}

impl HostRule {
    pub fn new(listen: std::net::SocketAddr, allowed: &[String]) -> Self {
        HostRule {
            loopback_only: listen.ip().is_loopback(),
            allowed: allowed.iter().map(|h| h.to_ascii_lowercase()).collect(),
        }
    }

    /// Whether a Host header value is answered.
    pub fn allows(&self, host: &str) -> bool {
        let host = host.trim().to_ascii_lowercase();
        // The name without the port: `[::1]:8080` → `[::1]`, `localhost:8080` → `localhost`.
        let name = if host.starts_with('[') {
            host.split_inclusive(']').next().unwrap_or("")
        } else {
            host.split(':').next().unwrap_or("")
        };
        let port_ok = {
            let rest = &host[name.len()..];
            rest.is_empty()
                || rest.strip_prefix(':').is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
        };
        if !port_ok {
            return false;
        }
        if self.allowed.iter().any(|a| *a == host || *a == name) {
            return true;
        }
        if self.loopback_only {
            return matches!(name, "localhost" | "[::1]")
                || name.parse::<std::net::Ipv4Addr>().is_ok_and(|ip| ip.is_loopback());
        }
        self.allowed.is_empty()
    }
}

fn host_allowed(st: &AppState, req: &Request) -> Result<(), String> {
    let Some(host) = req.headers().get(header::HOST) else {
        return Ok(());
    };
    let host = host.to_str().unwrap_or("");
    if st.hosts.allows(host) {
        Ok(())
    } else {
        Err(format!(
            "host {host:?} is not served here: this server answers to the loopback names (127.0.0.1, localhost, [::1]) \
             and to auth.allowed_hosts"
        ))
    }
}

/// A browser's Origin is allowed when it is this server's own (same host and port as the Host
/// header) or listed in `http.allowed_origins`; requests without an Origin (scripts, curl) pass.
fn origin_allowed(st: &AppState, req: &Request) -> Result<(), String> {
    let Some(origin) = req.headers().get(header::ORIGIN) else {
        return Ok(());
    };
    let origin = origin.to_str().unwrap_or("");
    let host = req.headers().get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
    let own = origin.split_once("://").is_some_and(|(_, rest)| !host.is_empty() && rest.eq_ignore_ascii_case(host));
    if own || st.allowed_origins.iter().any(|o| o.eq_ignore_ascii_case(origin)) {
        Ok(())
    } else {
        Err(format!("origin {origin:?} is not allowed (add it to http.allowed_origins)"))
    }
}

/// Content types a browser may send cross-site without asking first (a "simple" request): a
/// JSON API refuses them, so that a web page cannot post to the lab behind its operator's back.
fn browser_form_type(req: &Request) -> bool {
    let ct = req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("");
    let ct = ct.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    matches!(ct.as_str(), "text/plain" | "application/x-www-form-urlencoded" | "multipart/form-data")
}

/// Counts the request, refuses a body declared too large and a Host the server does not answer
/// to (every route, the dashboard's files included), then on the guarded routes: the Origin
/// check (the WebSocket included), the refusal of form bodies, and the tokens: the operator's
/// for everything, the viewer's for GET and HEAD and for the halt (anyone who may watch the
/// stage may stop it, like a lab's emergency stop).
async fn auth(State(st): State<AppState>, req: Request, next: Next) -> Response {
    st.metrics.http_requests.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    // A body announced beyond the limit is refused at once, not waited for.
    let declared = req.headers().get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    if declared.is_some_and(|n| n > BODY_LIMIT as u64) {
        let mut r = api::ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "request body too large").into_response();
        r.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
        return r;
    }
    if let Err(e) = host_allowed(&st, &req) {
        return api::ApiError::field(StatusCode::FORBIDDEN, "Host", e).into_response();
    }
    let path = req.uri().path();
    let guarded = (path.starts_with("/api/") && path != "/api/health") || path == "/metrics";
    if !guarded {
        return next.run(req).await;
    }
    if let Err(e) = origin_allowed(&st, &req) {
        return api::ApiError::field(StatusCode::FORBIDDEN, "Origin", e).into_response();
    }
    let read_only = matches!(*req.method(), axum::http::Method::GET | axum::http::Method::HEAD);
    if !read_only && browser_form_type(&req) {
        return api::ApiError::field(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "Content-Type",
            "send JSON with Content-Type: application/json",
        )
        .into_response();
    }
    if st.token.is_some() {
        match role(&st, &req) {
            None => {
                let mut r =
                    api::ApiError::new(StatusCode::UNAUTHORIZED, "missing or wrong bearer token").into_response();
                r.headers_mut().insert(header::WWW_AUTHENTICATE, header::HeaderValue::from_static("Bearer"));
                return r;
            }
            Some(Role::Viewer) if !read_only && path != "/api/stage/halt" => {
                return api::ApiError::new(
                    StatusCode::FORBIDDEN,
                    "this token is read-only: moving, capturing and runs need the operator's token",
                )
                .into_response();
            }
            Some(role) => {
                let mut req = req;
                req.extensions_mut().insert(role);
                return next.run(req).await;
            }
        }
    }
    next.run(req).await
}

async fn openapi_json() -> Response {
    axum::Json(openapi::document()).into_response()
}

/// The whole HTTP surface.
pub fn router(st: AppState) -> Router {
    let api = Router::new()
        .route("/api/health", get(api::health))
        .route("/api/state", get(api::state))
        .route("/api/desired", post(api::capture_desired))
        .route("/api/images/{name}", get(api::live_image))
        .route("/api/stage/move", post(api::stage_move))
        .route("/api/stage/halt", post(api::stage_halt))
        .route("/api/runs", post(api::start_run).get(api::list_runs))
        .route("/api/runs/{id}", get(api::get_run))
        .route("/api/runs/{id}/stop", post(api::stop_run))
        .route("/api/runs/{id}/{file}", get(api::run_file))
        .route("/api/runs/{id}/images/{name}", get(api::run_image))
        .route("/api/noise-map", post(api::noise_map))
        .route("/api/openapi.json", get(openapi_json))
        .route("/api/ws", get(ws::upgrade))
        .route("/api/{*rest}", axum::routing::any(api::api_not_found))
        .route("/metrics", get(api::metrics))
        .method_not_allowed_fallback(api::method_not_allowed);
    let static_files = tower_http::services::ServeDir::new(&st.static_dir).append_index_html_on_directories(true);
    let app = api
        .fallback_service(static_files)
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .layer(middleware::from_fn_with_state(st.clone(), auth));
    // CORS only for the configured origins, outermost so that it answers preflights itself.
    let app = if st.allowed_origins.is_empty() {
        app
    } else {
        let origins: Vec<header::HeaderValue> =
            st.allowed_origins.iter().filter_map(|o| header::HeaderValue::from_str(o).ok()).collect();
        app.layer(
            tower_http::cors::CorsLayer::new()
                .allow_origin(tower_http::cors::AllowOrigin::list(origins))
                .allow_methods([axum::http::Method::GET, axum::http::Method::POST])
                .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE]),
        )
    };
    app.with_state(st)
}

/// The running server's parts (for `serve` and the tests).
pub struct Lab {
    pub state: AppState,
    pub control_thread: std::thread::JoinHandle<()>,
    pub store_thread: std::thread::JoinHandle<()>,
    pub shutdown_tx: watch::Sender<bool>,
}

/// Builds the devices, the threads and the shared state.
pub fn start(cfg: &Serve, stage: Box<dyn Stage>, camera: Box<dyn Camera>, static_dir: PathBuf) -> anyhow::Result<Lab> {
    let conn = store::open_writer(&cfg.data_dir)?;
    let (events, _) = broadcast::channel(1024);
    let (store_tx, store_rx) = std::sync::mpsc::channel();
    let record_health = store::RecordHealth::default();
    let store_thread = {
        let (events, health) = (events.clone(), record_health.clone());
        std::thread::Builder::new().name("photoservo-store".into()).spawn(move || {
            yield_to_the_loop();
            store::writer(conn, store_rx, events, health)
        })?
    };
    let (w, h) = camera.size();
    let images = ImageSlot::new(w, h);
    {
        let images = images.clone();
        std::thread::Builder::new().name("photoservo-images".into()).spawn(move || {
            yield_to_the_loop();
            images.run_encoder()
        })?;
    }
    let metrics = Arc::new(Metrics::default());
    let (state_tx, state_rx) = watch::channel(StateSnapshot::default());
    let (control_tx, control_rx) = std::sync::mpsc::channel();
    let limits = stage.limits();
    // The halt reaches the stage from the handlers; the control thread's devices obey it.
    let halt = HaltLatch::new(stage.halt_handle());
    let guard = HaltGuard::new(halt.clone());
    let stage: Box<dyn Stage> = Box::new(Guarded::new(stage, guard.clone()));
    let camera: Box<dyn Camera> = Box::new(Guarded::new(camera, guard.clone()));
    // The default run's n*: validated when the config was read.
    let default_desired_frames = cfg
        .servo
        .method(crate::config::Method::Default, "servo.")
        .and_then(|m| cfg.servo.resolve(m, "servo."))
        .map(|s| s.desired_frames)
        .unwrap_or(1);
    let parts = ControlParts {
        stage,
        camera,
        halt: guard,
        lab: cfg.lab.clone(),
        servo_defaults: cfg.servo.clone(),
        image_rate_hz: cfg.image_rate_hz,
        state: state_tx,
        store: store_tx,
        images: images.clone(),
        metrics: metrics.clone(),
        data_dir: cfg.data_dir.clone(),
        min_free_bytes: cfg.min_free_bytes,
        record_health,
    };
    let control_thread = control::spawn(parts, control_rx);
    let (shutdown_tx, shutdown_rx) = watch::channel(false);
    let state = AppState {
        control: control_tx,
        state: state_rx,
        events,
        images,
        metrics,
        data_dir: cfg.data_dir.clone(),
        token: cfg.token.clone().map(Arc::from),
        viewer_token: cfg.viewer_token.clone().map(Arc::from),
        allowed_origins: cfg.allowed_origins.clone().into(),
        hosts: Arc::new(HostRule::new(cfg.listen, &cfg.allowed_hosts)),
        halt,
        limits,
        image_rate_hz: cfg.image_rate_hz,
        default_desired_frames,
        shutdown: shutdown_rx,
        static_dir,
    };
    Ok(Lab { state, control_thread, store_thread, shutdown_tx })
}

/// Serves until SIGINT or SIGTERM: then the stage stops, a run in flight is recorded as
/// stopped, WebSocket clients are closed.
pub async fn serve(
    cfg: Serve,
    stage: Box<dyn Stage>,
    camera: Box<dyn Camera>,
    static_dir: PathBuf,
) -> anyhow::Result<()> {
    let lab = start(&cfg, stage, camera, static_dir)?;
    let listener = tokio::net::TcpListener::bind(cfg.listen)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", cfg.listen))?;
    let addr = listener.local_addr()?;
    // The line tests and scripts wait for.
    println!("photoservo listening on http://{addr}");
    let app = router(lab.state.clone());
    let control = lab.state.control.clone();
    let shutdown_tx = lab.shutdown_tx;
    let images = lab.state.images.clone();
    let signal = async move {
        wait_for_signal().await;
        eprintln!("photoservo: shutting down");
        let _ = control.send(Command::Shutdown);
        let _ = shutdown_tx.send(true);
    };
    listener::serve(listener, app, signal).await;
    let (control_thread, store_thread) = (lab.control_thread, lab.store_thread);
    // The control thread ends the run and stops the stage; the store then drains (its last
    // sender was the control thread's) and records it.
    tokio::task::spawn_blocking(move || {
        let _ = control_thread.join();
        let _ = store_thread.join();
    })
    .await
    .ok();
    images.close();
    Ok(())
}

async fn wait_for_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}
