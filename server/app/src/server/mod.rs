//! The lab server: `photoservo serve`. Its modules stand in layers, each using only those
//! below it (no module imports one that imports it):
//!
//! 1. [`protocol`]: the wire types, every request and message, the single source of the
//!    dashboard's TypeScript types.
//! 2. [`telemetry`] (one iteration as recorded and streamed), [`images`] (the encoder thread and
//!    the shared PNG frames), [`metrics`] (counters), [`priority`] (thread priorities),
//!    [`listener`] (the HTTP/1.1 listener: header read timeout, connection limit, graceful end),
//!    [`openapi`] (the OpenAPI description, from the route table and the protocol's types).
//! 3. [`store`]: SQLite run records, written by one thread; events are streamed after commit.
//! 4. [`control`]: the control thread, sole owner of the stage and the camera: commands, device
//!    operations, the run state machine, what it publishes.
//! 5. [`http`]: `ApiError` and the strict JSON body extractor; [`auth`]: the [`Gate`] (Host,
//!    Origin, form bodies, tokens).
//! 6. [`state`]: [`AppState`], what every handler shares.
//! 7. [`api`] (REST handlers that only translate HTTP), [`ws`] (the WebSocket stream).
//! 8. This file: the router, the guard middleware, start-up and shutdown.
//!
//! Threads: the tokio runtime (HTTP, WebSocket; no device I/O, no image math, no lock held
//! across an await), the control thread, the store writer, the image encoder.

pub mod api;
pub mod auth;
pub mod control;
pub mod http;
pub mod images;
pub mod listener;
pub mod metrics;
pub mod openapi;
pub mod priority;
pub mod protocol;
pub mod state;
pub mod store;
pub mod telemetry;
pub mod ws;

pub use auth::{Gate, HostRule, Role};
pub use priority::yield_to_the_loop;
pub use state::AppState;

use crate::config::Serve;
use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodRouter, delete, get, post};
use control::ControlParts;
use http::ApiError;
use images::ImageSlot;
use metrics::Metrics;
use photoservo_hw::halt::{Guarded, HaltGuard, HaltLatch};
use photoservo_hw::{Camera, Stage};
use protocol::StateResponse as StateSnapshot;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::sync::{broadcast, watch};

/// Largest request body accepted.
pub const BODY_LIMIT: usize = 64 * 1024;
/// From the end of a request's headers to the end of its body: 64 KiB arrive in milliseconds,
/// and a body trickled a byte at a time must not hold its connection (or move the stage late).
pub const BODY_READ_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// Counts the request, refuses a body announced beyond the limit at once (not waited for),
/// holds it against the [`Gate`], then reads its body within [`BODY_READ_TIMEOUT`] (408
/// after); the caller's role goes on as a request extension.
async fn guard(State(st): State<AppState>, req: Request, next: Next) -> Response {
    st.metrics.record_request();
    let declared = req.headers().get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    if declared.is_some_and(|n| n > BODY_LIMIT as u64) {
        let mut r = ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "request body too large").into_response();
        r.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
        return r;
    }
    let role = match st.gate.check(&req) {
        Ok(role) => role,
        Err(refusal) => return refusal,
    };
    let (mut parts, body) = req.into_parts();
    if let Some(role) = role {
        parts.extensions.insert(role);
    }
    let close = |mut r: Response| {
        r.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
        r
    };
    let bytes = match tokio::time::timeout(BODY_READ_TIMEOUT, axum::body::to_bytes(body, BODY_LIMIT)).await {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => {
            let too_large = std::error::Error::source(&e).is_some_and(|s| s.is::<http_body_util::LengthLimitError>());
            return close(if too_large {
                ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "request body too large").into_response()
            } else {
                ApiError::new(StatusCode::BAD_REQUEST, format!("cannot read the body: {e}")).into_response()
            });
        }
        Err(_) => {
            return close(
                ApiError::new(
                    StatusCode::REQUEST_TIMEOUT,
                    format!(
                        "the request body did not arrive within {} s of its headers: nothing was done",
                        BODY_READ_TIMEOUT.as_secs()
                    ),
                )
                .into_response(),
            );
        }
    };
    let api = parts.uri.path().starts_with("/api/") || parts.uri.path() == "/metrics";
    let resp = next.run(Request::from_parts(parts, axum::body::Body::from(bytes))).await;
    if api { json_errors(resp).await } else { resp }
}

/// Every error of the API is JSON `{error}`: a rejection answered in plain text by an extractor
/// (a path that is not UTF-8 once decoded, a query that does not parse) is carried over with its
/// text as the error.
async fn json_errors(resp: Response) -> Response {
    let status = resp.status();
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|ct| ct.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    let text = axum::body::to_bytes(body, BODY_LIMIT).await.unwrap_or_default();
    let text = String::from_utf8_lossy(&text).trim().to_string();
    let text = if text.is_empty() { status.canonical_reason().unwrap_or("error").to_string() } else { text };
    let mut r = ApiError::new(status, text).into_response();
    for (k, v) in parts.headers.iter() {
        if k != header::CONTENT_TYPE && k != header::CONTENT_LENGTH {
            r.headers_mut().insert(k.clone(), v.clone());
        }
    }
    r
}

async fn openapi_json(State(st): State<AppState>) -> Response {
    axum::Json(openapi::document_for(&st.limits)).into_response()
}

/// The handler of one row of [`openapi::ROUTES`]. The router is built from that table, so a
/// route cannot be served without being documented; a row without a handler here fails at
/// start-up (and every router test).
fn handler(method: &str, path: &str) -> MethodRouter<AppState> {
    match (method, path) {
        ("get", "/api/health") => get(api::health),
        ("get", "/api/state") => get(api::state),
        ("post", "/api/desired") => post(api::capture_desired),
        ("get", "/api/images/{name}") => get(api::live_image),
        ("post", "/api/stage/move") => post(api::stage_move),
        ("post", "/api/stage/halt") => post(api::stage_halt),
        ("post", "/api/runs") => post(api::start_run),
        ("get", "/api/runs") => get(api::list_runs),
        ("get", "/api/runs/{id}") => get(api::get_run),
        ("post", "/api/runs/{id}/stop") => post(api::stop_run),
        ("get", "/api/runs/{id}/{file}") => get(api::run_file),
        ("get", "/api/runs/{id}/images/{name}") => get(api::run_image),
        ("post", "/api/noise-map") => post(api::noise_map),
        ("post", "/api/calibrate") => post(api::calibrate),
        ("post", "/api/calibration/revert") => post(api::revert_calibration),
        ("post", "/api/targets") => post(api::create_target),
        ("get", "/api/targets") => get(api::list_targets),
        ("get", "/api/targets/{name}") => get(api::get_target),
        ("delete", "/api/targets/{name}") => delete(api::delete_target),
        ("get", "/api/targets/{name}/image.png") => get(api::target_image),
        ("post", "/api/plans") => post(api::start_plan),
        ("get", "/api/plans") => get(api::list_plans),
        ("get", "/api/plans/{id}") => get(api::get_plan),
        ("post", "/api/plans/{id}/stop") => post(api::stop_plan),
        ("get", "/api/plans/{id}/summary") => get(api::plan_summary),
        ("get", "/api/plans/{id}/summary.csv") => get(api::plan_summary_csv),
        ("get", "/api/openapi.json") => get(openapi_json),
        ("get", "/api/ws") => get(ws::upgrade),
        ("get", "/metrics") => get(api::metrics),
        _ => panic!("{method} {path} is in the OpenAPI route table but has no handler"),
    }
}

/// The whole HTTP surface: every row of [`openapi::ROUTES`] (one path's methods merged), a
/// JSON 404 for other /api paths, the dashboard's files for the rest.
pub fn router(st: AppState) -> Router {
    let api = openapi::ROUTES
        .iter()
        .fold(Router::new(), |r, route| r.route(route.path, handler(route.method, route.path)))
        .route("/api/{*rest}", axum::routing::any(api::api_not_found))
        .method_not_allowed_fallback(api::method_not_allowed);
    let static_files = tower_http::services::ServeDir::new(&st.static_dir).append_index_html_on_directories(true);
    let app = api
        .fallback_service(static_files)
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .layer(middleware::from_fn_with_state(st.clone(), guard));
    // CORS only for the configured origins, outermost so that it answers preflights itself.
    let app = if st.gate.allowed_origins.is_empty() {
        app
    } else {
        let origins: Vec<header::HeaderValue> =
            st.gate.allowed_origins.iter().filter_map(|o| header::HeaderValue::from_str(o).ok()).collect();
        app.layer(
            tower_http::cors::CorsLayer::new()
                .allow_origin(tower_http::cors::AllowOrigin::list(origins))
                .allow_methods([axum::http::Method::GET, axum::http::Method::POST, axum::http::Method::DELETE])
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
    let records = store::Records::open(&cfg.data_dir)?;
    if let Some(why) = records.read_only() {
        eprintln!(
            "photoservo: starting read-only: {why}; runs, targets, plans and calibrations are refused until there is room (reads and the halt are served)"
        );
    }
    let (events, _) = broadcast::channel(1024);
    let (store_tx, store_rx) = std::sync::mpsc::channel();
    let record_health = store::RecordHealth::default();
    let store_thread = {
        let (events, health) = (events.clone(), record_health.clone());
        std::thread::Builder::new().name("photoservo-store".into()).spawn(move || {
            yield_to_the_loop();
            store::writer(records, store_rx, events, health)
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

    let (control_tx, control_rx) = control::mailbox::channel();
    let limits = stage.limits();
    // The halt reaches the stage from the handlers; the control thread's devices obey it.
    let halt = HaltLatch::new(stage.halt_handle());
    let guard = HaltGuard::new(halt.clone());
    // Watched inside the guard: every accepted move is counted and published, and the guard's
    // halt-aware settle wait polls through it (so a calibration's motion is seen too).
    let stage = control::publish::Watched::new(stage, state_tx.clone(), metrics.clone());
    let stage: Box<dyn Stage> = Box::new(Guarded::new(stage, guard.clone()));
    let camera: Box<dyn Camera> = Box::new(Guarded::new(camera, guard.clone()));
    // The default run's n*: validated when the config was read.
    let default_desired_frames = cfg
        .servo
        .resolve(cfg.servo.method_or(crate::config::Method::Default), "servo.")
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
    let budget = listener::Budget::from_process();
    let state = AppState {
        control: control::Control::new(control_tx, halt.clone()),
        state: state_rx,
        events,
        images,
        metrics,
        data_dir: cfg.data_dir.clone(),
        gate: Arc::new(Gate {
            token: cfg.token.clone().map(Arc::from),
            viewer_token: cfg.viewer_token.clone().map(Arc::from),
            allowed_origins: cfg.allowed_origins.clone().into(),
            hosts: HostRule::new(cfg.listen, &cfg.allowed_hosts),
        }),
        halt,
        limits,
        image_rate_hz: cfg.image_rate_hz,
        default_desired_frames,
        shutdown: shutdown_rx,
        budget,
        websocket_slots: Arc::new(tokio::sync::Semaphore::new(budget.websocket)),
        static_dir,
    };
    Ok(Lab { state, control_thread, store_thread, shutdown_tx })
}

/// Serves `lab` on `listener` until `shutdown` completes (for the binary, SIGINT or SIGTERM:
/// [`wait_for_signal`]); then the stage stops at once, a run in flight is recorded as stopped,
/// WebSocket clients are closed, and the control and store threads are joined. The caller binds
/// the listener (a test binds port 0 and knows the address before the first request).
pub async fn serve(
    lab: Lab,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    let app = router(lab.state.clone());
    let control = lab.state.control.clone();
    let shutdown_tx = lab.shutdown_tx;
    let images = lab.state.images.clone();
    let halt = lab.state.halt.clone();
    let signal = async move {
        shutdown.await;
        eprintln!("photoservo: shutting down");
        control.shutdown();
        // The stage stops now, whatever the control thread is doing: a run, a calibration or a
        // long noise map ends at its next device call instead of moving on for seconds.
        let _ = tokio::task::spawn_blocking(move || halt.halt_for_shutdown()).await;
        let _ = shutdown_tx.send(true);
    };
    listener::serve(listener, app, lab.state.budget, signal).await;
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

/// SIGINT or SIGTERM.
pub async fn wait_for_signal() {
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
