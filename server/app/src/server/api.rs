//! REST handlers: each translates HTTP into a control-thread command or a record-store query
//! and back. Every body is JSON with unknown fields rejected; every 4xx carries
//! `{error, field?}` ([`ApiError`]); the unit is in every field name.
//!
//! Status codes: 400 malformed JSON or path, 401 missing or wrong token, 404 unknown route or
//! id or name, 409 a run or plan is active (or not, for stop; or a target's name is taken),
//! 412 no desired image, 413 body too large,
//! 422 a value out of range or of the wrong type (the body names the field), 503 a device or
//! the record store failed.

use super::control::{Acquisition, MoveOrder};
use super::http::{ApiError, Body};
use super::protocol::{
    BoundUmDeg, CalibrateRequest, Created, DesiredRequest, Halted, Health, Limits, MoveRequest, NoiseRequest, RunList,
    RunRequest, Stopping,
};
use super::state::AppState;
use super::store;
use crate::config::PoseUmDeg;
use crate::config::ranges;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::time::Duration;

mod plans;
pub use plans::{
    create_target, delete_target, get_plan, get_target, list_plans, list_targets, plan_summary, plan_summary_csv,
    start_plan, stop_plan, target_image,
};

/// Read-only database work off the async runtime.
async fn db<T: Send + 'static>(
    st: &AppState,
    f: impl FnOnce(&rusqlite::Connection) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let dir = st.data_dir.clone();
    tokio::task::spawn_blocking(move || {
        let c = store::open_reader(&dir)?;
        f(&c)
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("database task: {e}")))?
}

pub async fn health() -> Response {
    axum::Json(Health { status: "ok".into(), version: env!("CARGO_PKG_VERSION").into() }).into_response()
}

pub async fn state(State(st): State<AppState>, role: Option<axum::Extension<super::auth::Role>>) -> Response {
    let mut snap = st.state.borrow().clone();
    snap.access = Some(role.map_or(super::protocol::Access::Open, |r| r.0.access()));
    let lim = st.limits;
    let edge = |a: [f64; 6]| PoseUmDeg::from_pose(&photoservo_core::Pose::from_array(a));
    snap.limits = Some(Limits { min: edge(lim.min), max: edge(lim.max), resolution: edge(lim.resolution) });
    snap.precision_bound = snap.desired.as_ref().and_then(|d| d.precision_bound);
    axum::Json(snap).into_response()
}

/// A desired image's acquisition as a request gives it (desired image or target): frames (the
/// server's n* when absent), median window, Gaussian σ, each checked against its range, and
/// the accuracy asked (each axis given > 0).
fn acquisition(
    st: &AppState,
    frames: Option<u32>,
    median_window: Option<usize>,
    gaussian_sigma: Option<f64>,
    accuracy: Option<BoundUmDeg>,
) -> Result<Acquisition, ApiError> {
    let frames = ranges::FRAMES.check_int(frames.unwrap_or(st.default_desired_frames), "frames")?;
    let median_window = crate::config::median_window(median_window.unwrap_or(0), "median_window")?;
    let gaussian_sigma = crate::config::gaussian_sigma(gaussian_sigma.unwrap_or(0.0), "gaussian_sigma")?;
    let asked = accuracy.unwrap_or_default().to_array();
    for (i, a) in asked.iter().enumerate() {
        if let Some(v) = *a {
            if !(v.is_finite() && v > 0.0) {
                let field = format!("accuracy.{}", BoundUmDeg::FIELDS[i]);
                return Err(ApiError::field(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    &field,
                    format!("must be > 0 (got {v})"),
                ));
            }
        }
    }
    // The edge's units to SI by the one conversion (axes not asked stay None).
    let si = photoservo_core::Pose::from_um_deg(asked.map(|a| a.unwrap_or(0.0))).to_array();
    let accuracy = std::array::from_fn(|i| asked[i].map(|_| si[i]));
    Ok(Acquisition { frames, median_window, gaussian_sigma, accuracy })
}

pub async fn capture_desired(
    State(st): State<AppState>,
    Body(req): Body<DesiredRequest>,
) -> Result<Response, ApiError> {
    let a = acquisition(&st, req.frames, req.median_window, req.gaussian_sigma, req.accuracy)?;
    let info = st.control.capture_desired(a).await?;
    Ok((StatusCode::CREATED, axum::Json(info)).into_response())
}

pub async fn stage_move(State(st): State<AppState>, Body(req): Body<MoveRequest>) -> Result<Response, ApiError> {
    let vals = req.target.to_array();
    let relative = req.relative.unwrap_or(false);
    let mut a = [0.0; 6];
    let mut given = [false; 6];
    for i in 0..6 {
        if let Some(v) = vals[i] {
            let field = PoseUmDeg::FIELDS[i];
            // An absolute value is held against the configured travel by the stage's own check
            // (in SI, as the stage compares; its message names the travel the page shows); a
            // relative one against the travel's span below.
            if !relative {
                let mut one = [0.0; 6];
                one[i] = v;
                st.limits
                    .check(&photoservo_core::Pose::from_um_deg(one))
                    .map_err(|e| ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, field, e.to_string()))?;
            }
            ranges::MOVE[i].check(v, field)?;
            a[i] = v;
            given[i] = true;
        }
    }
    let m = st.control.move_stage(MoveOrder { target: PoseUmDeg::from_array(a), relative, given }).await?;
    Ok(axum::Json(m).into_response())
}

/// Stops the stage from here, not through the control thread's queue: the halt reaches the
/// stage while the thread is busy (a capture, a settle, a run), and whatever it was doing ends
/// at its next device call (see `photoservo_hw::halt`).
pub async fn stage_halt(State(st): State<AppState>) -> Result<Response, ApiError> {
    let latch = st.halt.clone();
    let r = tokio::time::timeout(Duration::from_secs(10), tokio::task::spawn_blocking(move || latch.halt())).await;
    match r {
        Ok(Ok(Ok(()))) => {
            eprintln!("photoservo: halted on request (POST /api/stage/halt)");
            Ok(axum::Json(Halted { halted: true }).into_response())
        }
        Ok(Ok(Err(e))) => Err(ApiError::new(StatusCode::SERVICE_UNAVAILABLE, format!("stage: {e}"))),
        Ok(Err(e)) => Err(ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, format!("halt task: {e}"))),
        Err(_) => {
            Err(ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "the stage did not acknowledge the halt within 10 s"))
        }
    }
}

/// `POST /api/runs`: the servo settings, and `target` (a stored target's name) beside them.
pub async fn start_run(State(st): State<AppState>, Body(req): Body<RunRequest>) -> Result<Response, ApiError> {
    let RunRequest { target, servo } = req;
    if let Some(t) = &target {
        if !store::targets::valid_name(t) {
            return Err(ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, "target", format!("no target named {t:?}")));
        }
    }
    let id = st.control.start_run(servo, target).await?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/api/runs/{id}"))], axum::Json(Created { id }))
        .into_response())
}

fn parse_id(s: &str) -> Result<i64, ApiError> {
    parse_id_of(s, "run")
}

fn parse_id_of(s: &str, what: &str) -> Result<i64, ApiError> {
    s.parse::<i64>().ok().filter(|v| *v > 0).ok_or_else(|| ApiError::not_found(format!("no {what} {s:?}")))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    pub limit: Option<u32>,
    pub before: Option<i64>,
}

fn list_query(
    q: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<(u32, Option<i64>), ApiError> {
    let Query(q) = q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("bad query: {e}")))?;
    let limit = ranges::LIST_LIMIT.check_int(q.limit.unwrap_or(20), "limit")?;
    if let Some(b) = q.before {
        if b < 1 {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "before",
                format!("must be an id, 1 or more (got {b})"),
            ));
        }
    }
    Ok((limit, q.before))
}

/// `GET /api/runs`: the page and the filter.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunQuery {
    pub limit: Option<u32>,
    pub before: Option<i64>,
    /// Only runs of this method ("default", "seed", ..., "calibration"; empty: any).
    pub method: Option<String>,
    /// Only runs that ended so ("converged", "stopped", ...; "running").
    pub state: Option<String>,
    /// Only runs started at or after / before this Unix time, seconds.
    pub since: Option<f64>,
    pub until: Option<f64>,
}

pub async fn list_runs(
    State(st): State<AppState>,
    q: Result<Query<RunQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("bad query: {e}")))?;
    let (limit, before) = list_query(Ok(Query(ListQuery { limit: q.limit, before: q.before })))?;
    let time = |v: Option<f64>, name: &str| -> Result<Option<f64>, ApiError> {
        v.map(|t| ranges::LIST_TIME.check(t, name)).transpose().map_err(ApiError::from)
    };
    let filter = store::RunFilter {
        method: q
            .method
            .filter(|m| !m.is_empty())
            .map(|m| m.parse::<super::protocol::RecordMethod>())
            .transpose()
            .map_err(|e| ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, "method", e))?,
        state: q
            .state
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<super::protocol::RunState>())
            .transpose()
            .map_err(|e| ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, "state", e))?,
        since: time(q.since, "since")?,
        until: time(q.until, "until")?,
    };
    let runs = db(&st, move |c| Ok(store::list_runs(c, limit, before, &filter)?)).await?;
    let next_before = if runs.len() == limit as usize { runs.last().map(|r| r.id) } else { None };
    Ok(axum::Json(RunList { runs, next_before }).into_response())
}

pub async fn get_run(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let run =
        db(&st, move |c| store::get_run(c, id)?.ok_or_else(|| ApiError::not_found(format!("no run {id}")))).await?;
    Ok(axum::Json(run).into_response())
}

pub async fn stop_run(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let exists = db(&st, move |c| Ok(store::get_run(c, id)?.is_some())).await?;
    if !exists {
        return Err(ApiError::not_found(format!("no run {id}")));
    }
    st.control.stop_run(id).await?;
    Ok(axum::Json(Stopping { id, stopping: true }).into_response())
}

pub async fn run_file(
    State(st): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let (format, headers) = match file.as_str() {
        "telemetry.json" => (
            store::TelemetryFormat::Json,
            [(header::CONTENT_TYPE, "application/json"), (header::CACHE_CONTROL, "no-store")],
        ),
        "telemetry.csv" => (
            store::TelemetryFormat::Csv,
            [
                (header::CONTENT_TYPE, "text/csv; charset=utf-8"),
                (header::CONTENT_DISPOSITION, "attachment; filename=\"telemetry.csv\""),
            ],
        ),
        _ => return Err(ApiError::not_found(format!("no file {file:?} for run {id}"))),
    };
    let Some(run) = db(&st, move |c| Ok(store::get_run(c, id)?)).await? else {
        return Err(ApiError::not_found(format!("no run {id}")));
    };
    Ok((headers, telemetry_stream(&st, run, format)).into_response())
}

/// A run's telemetry download, streamed: a blocking task reads the rows in order and hands
/// over chunks of about 32 KiB through a channel of four, so a download holds a few chunks,
/// never the whole run (ten concurrent downloads of a 30 000-iteration run took 380 MB when
/// each was built in memory). A read error mid-way ends the body with an error, so the client
/// sees a broken transfer, not a short file.
fn telemetry_stream(
    st: &AppState,
    run: super::protocol::RunRecord,
    format: store::TelemetryFormat,
) -> axum::body::Body {
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<axum::body::Bytes, std::io::Error>>(4);
    let dir = st.data_dir.clone();
    tokio::task::spawn_blocking(move || {
        let r = store::open_reader(&dir)
            .and_then(|c| store::write_telemetry(&c, &run, format, |chunk| tx.blocking_send(Ok(chunk.into())).is_ok()));
        if let Err(e) = r {
            let _ = tx.blocking_send(Err(std::io::Error::other(e.to_string())));
        }
    });
    axum::body::Body::from_stream(futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|chunk| (chunk, rx))
    }))
}

fn png(bytes: Vec<u8>) -> Response {
    ([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "no-store")], bytes).into_response()
}

pub async fn run_image(
    State(st): State<AppState>,
    Path((id, name)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let kind = match name.as_str() {
        "desired.png" => "desired",
        "initial.png" => "initial",
        "final.png" => "final",
        _ => {
            return Err(ApiError::not_found(format!("no image {name:?} (desired.png, initial.png, final.png)")));
        }
    };
    let img = db(&st, move |c| Ok(store::image(c, id, kind)?)).await?;
    img.filter(|b| !b.is_empty()).map(png).ok_or_else(|| ApiError::not_found(format!("run {id} has no {kind} image")))
}

pub async fn live_image(State(st): State<AppState>, Path(name): Path<String>) -> Result<Response, ApiError> {
    let bytes = match name.as_str() {
        "desired.png" => st.images.desired_png().map(|b| (*b).clone()),
        "current.png" => st.images.latest().map(|f| (*f.current).clone()),
        "error.png" => st.images.latest().and_then(|f| f.error.as_ref().map(|e| (**e).clone())),
        "noise.png" => st.images.noise_png().map(|b| (*b).clone()),
        _ => {
            return Err(ApiError::not_found(format!("no image {name:?} (desired, current, error, noise .png)")));
        }
    };
    bytes.map(png).ok_or_else(|| ApiError::not_found(format!("{name} is not available yet")))
}

pub async fn noise_map(State(st): State<AppState>, Body(req): Body<NoiseRequest>) -> Result<Response, ApiError> {
    let frames = ranges::NOISE_FRAMES.check_int(req.frames.unwrap_or(50), "frames")?;
    let v = st.control.noise_map(frames).await?;
    Ok(axum::Json(v).into_response())
}

pub async fn calibrate(State(st): State<AppState>, Body(req): Body<CalibrateRequest>) -> Result<Response, ApiError> {
    let request = crate::config::calibration::CalibrateConfig {
        box_um: req.box_um,
        box_deg: req.box_deg,
        frames: req.frames,
        flat_field: req.flat_field,
        flat_step_px: req.flat_step_px,
    };
    // Judged here too, so that a bad field is named whatever the lab is doing.
    request.resolve("", std::time::Duration::ZERO)?;
    let v = st.control.calibrate(request, req.apply.unwrap_or(true)).await?;
    Ok(axum::Json(v).into_response())
}

/// `POST /api/calibration/revert`: the configured geometry again (409 during a run or plan).
pub async fn revert_calibration(State(st): State<AppState>) -> Result<Response, ApiError> {
    let v = st.control.revert_calibration().await?;
    Ok(axum::Json(v).into_response())
}

/// The exposition in the format the scraper accepts (see [`super::metrics`]).
pub async fn metrics(State(st): State<AppState>, headers: HeaderMap) -> Response {
    let accept = headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()).unwrap_or("");
    let (content_type, body) = st.metrics.render(accept);
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

pub async fn api_not_found() -> ApiError {
    ApiError::not_found("no such route (see /api/openapi.json)")
}

pub async fn method_not_allowed() -> ApiError {
    ApiError::new(StatusCode::METHOD_NOT_ALLOWED, "method not allowed on this route (see /api/openapi.json)")
}
