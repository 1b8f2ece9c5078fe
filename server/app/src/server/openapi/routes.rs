//! The route table: every route the server serves, what it takes and what it answers. The
//! router is built from it (`server::router`) and the OpenAPI document describes it, so a route
//! cannot be served without being documented.

/// What a route's success answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    /// A JSON body of this component schema (a protocol type, see [`super::replies`]).
    Json(&'static str),
    /// A PNG image.
    Png,
    /// A CSV file (UTF-8, as an attachment).
    Csv,
    /// `telemetry.json` (this component schema) or `telemetry.csv`, by the path.
    JsonOrCsv(&'static str),
    /// The Prometheus text format, or OpenMetrics when the scraper asks for it.
    Metrics,
    /// The OpenAPI document itself.
    Document,
    /// A WebSocket upgrade.
    Upgrade,
}

/// One route: method, path, operation id (the name a client calls it by), summary, request
/// body schema, success status and what the success answers.
#[derive(Clone, Copy, Debug)]
pub struct Route {
    pub method: &'static str,
    pub path: &'static str,
    pub operation: &'static str,
    pub summary: &'static str,
    pub body: Option<&'static str>,
    pub ok: u16,
    pub reply: Reply,
}

const fn route(
    method: &'static str,
    path: &'static str,
    operation: &'static str,
    summary: &'static str,
    body: Option<&'static str>,
    ok: u16,
    reply: Reply,
) -> Route {
    Route { method, path, operation, summary, body, ok, reply }
}

use Reply::{Csv, Document, Json, JsonOrCsv, Metrics, Png, Upgrade};

pub const ROUTES: &[Route] = &[
    route("get", "/api/health", "health", "Liveness; needs no token.", None, 200, Json("Health")),
    route(
        "get",
        "/api/state",
        "get_state",
        "Stage pose and motion, limits, desired image, active run, precision bound.",
        None,
        200,
        Json("StateResponse"),
    ),
    route(
        "post",
        "/api/desired",
        "capture_desired",
        "Capture the desired image I* at the current pose (eq. 16).",
        Some("DesiredRequest"),
        201,
        Json("DesiredInfo"),
    ),
    route(
        "get",
        "/api/images/{name}",
        "live_image",
        "Live images: desired.png, current.png, error.png, noise.png.",
        None,
        200,
        Png,
    ),
    route(
        "post",
        "/api/stage/move",
        "move_stage",
        "Move the stage (µm, degrees); 409 during a run, 422 outside the travel.",
        Some("MoveRequest"),
        200,
        Json("MoveResponse"),
    ),
    route(
        "post",
        "/api/stage/halt",
        "halt",
        "Stop the stage at once, whatever the lab is doing; allowed with the viewer's token too.",
        None,
        200,
        Json("Halted"),
    ),
    route(
        "post",
        "/api/runs",
        "start_run",
        "Start a servo run to the desired image in memory, or to a stored `target`; the other fields override the server's defaults.",
        Some("RunRequest"),
        201,
        Json("Created"),
    ),
    route(
        "get",
        "/api/runs",
        "list_runs",
        "Runs, newest first; ?limit=&before= to page; ?method=&state=&since=&until= to filter.",
        None,
        200,
        Json("RunList"),
    ),
    route(
        "get",
        "/api/runs/{id}",
        "get_run",
        "One run: parameters, state, outcome, final error, timings.",
        None,
        200,
        Json("RunRecord"),
    ),
    route(
        "post",
        "/api/runs/{id}/stop",
        "stop_run",
        "End the run after the current step; the record is kept.",
        None,
        200,
        Json("Stopping"),
    ),
    route(
        "get",
        "/api/runs/{id}/{file}",
        "run_telemetry",
        "telemetry.csv or telemetry.json.",
        None,
        200,
        JsonOrCsv("TelemetryList"),
    ),
    route(
        "get",
        "/api/runs/{id}/images/{name}",
        "run_image",
        "desired.png, initial.png or final.png of a run.",
        None,
        200,
        Png,
    ),
    route(
        "post",
        "/api/noise-map",
        "noise_map",
        "Per-pixel standard deviation over n frames at rest (the seed's Fig. 6).",
        Some("NoiseRequest"),
        200,
        Json("NoiseSummary"),
    ),
    route(
        "post",
        "/api/calibrate",
        "calibrate",
        "Calibrate the bench from the specimen: known moves, their image motion, the fitted geometry.",
        Some("CalibrateRequest"),
        200,
        Json("CalibrationInfo"),
    ),
    route(
        "post",
        "/api/calibration/revert",
        "revert_calibration",
        "Undo the applied calibrations: the runs believe the geometry the server started with again.",
        None,
        200,
        Json("CalibrationRevert"),
    ),
    route(
        "post",
        "/api/targets",
        "create_target",
        "Capture a desired image at the current pose and keep it under a name (survives restarts); 409 if the name is taken.",
        Some("TargetRequest"),
        201,
        Json("TargetInfo"),
    ),
    route(
        "get",
        "/api/targets",
        "list_targets",
        "Stored targets by name: pose, acquisition, precision bound.",
        None,
        200,
        Json("TargetList"),
    ),
    route("get", "/api/targets/{name}", "get_target", "One stored target.", None, 200, Json("TargetInfo")),
    route(
        "delete",
        "/api/targets/{name}",
        "delete_target",
        "Delete a stored target; 409 while the active plan visits it.",
        None,
        200,
        Json("Deleted"),
    ),
    route(
        "get",
        "/api/targets/{name}/image.png",
        "target_image",
        "A stored target's image, filtered as captured.",
        None,
        200,
        Png,
    ),
    route(
        "post",
        "/api/plans",
        "start_plan",
        "Run steps (target visits, moves, dwells) in order, `repeat` times; each visit a recorded run.",
        Some("PlanRequest"),
        201,
        Json("Created"),
    ),
    route(
        "get",
        "/api/plans",
        "list_plans",
        "Plans, newest first; ?limit=&before= to page.",
        None,
        200,
        Json("PlanList"),
    ),
    route(
        "get",
        "/api/plans/{id}",
        "get_plan",
        "One plan: the request, its progress, its runs.",
        None,
        200,
        Json("PlanRecord"),
    ),
    route(
        "post",
        "/api/plans/{id}/stop",
        "stop_plan",
        "End the plan after the current run's step; the records are kept.",
        None,
        200,
        Json("Stopping"),
    ),
    route(
        "get",
        "/api/plans/{id}/summary",
        "plan_summary",
        "Per target: each visit's final error, iterations and time; the spread of the final poses.",
        None,
        200,
        Json("PlanSummary"),
    ),
    route(
        "get",
        "/api/plans/{id}/summary.csv",
        "plan_summary_csv",
        "The summary as CSV, one row per visit.",
        None,
        200,
        Csv,
    ),
    route("get", "/api/openapi.json", "openapi", "This document.", None, 200, Document),
    route(
        "get",
        "/api/ws",
        "websocket",
        "WebSocket: telemetry, run and stage events as JSON text, images as binary.",
        None,
        101,
        Upgrade,
    ),
    route("get", "/metrics", "metrics", "Prometheus metrics.", None, 200, Metrics),
];
