//! `GET /api/openapi.json`: OpenAPI 3.1 for every route, from [`ROUTES`] (the table the router
//! tests check against) and the request types' JSON Schemas (derived from the same Rust types
//! the handlers deserialise).

use serde_json::{Value, json};

/// (method, path, summary, request body schema, success status).
pub type Route = (&'static str, &'static str, &'static str, Option<&'static str>, u16);

pub const ROUTES: &[Route] = &[
    ("get", "/api/health", "Liveness; needs no token.", None, 200),
    ("get", "/api/state", "Stage pose and motion, limits, desired image, active run, precision bound.", None, 200),
    ("post", "/api/desired", "Capture the desired image I* at the current pose (eq. 16).", Some("DesiredRequest"), 201),
    ("get", "/api/images/{name}", "Live images: desired.png, current.png, error.png, noise.png.", None, 200),
    (
        "post",
        "/api/stage/move",
        "Move the stage (µm, degrees); 409 during a run, 422 outside the travel.",
        Some("MoveRequest"),
        200,
    ),
    ("post", "/api/stage/halt", "Stop the stage at once; always allowed.", None, 200),
    ("post", "/api/runs", "Start a servo run; fields override the server's defaults.", Some("ServoConfig"), 201),
    ("get", "/api/runs", "Runs, newest first; ?limit=&before= to page.", None, 200),
    ("get", "/api/runs/{id}", "One run: parameters, state, outcome, final error, timings.", None, 200),
    ("post", "/api/runs/{id}/stop", "End the run after the current step; the record is kept.", None, 200),
    ("get", "/api/runs/{id}/{file}", "telemetry.csv or telemetry.json.", None, 200),
    ("get", "/api/runs/{id}/images/{name}", "desired.png, initial.png or final.png of a run.", None, 200),
    (
        "post",
        "/api/noise-map",
        "Per-pixel standard deviation over n frames at rest (the seed's Fig. 6).",
        Some("NoiseRequest"),
        200,
    ),
    ("get", "/api/openapi.json", "This document.", None, 200),
    ("get", "/api/ws", "WebSocket: telemetry, run and stage events as JSON text, images as binary.", None, 101),
    ("get", "/metrics", "Prometheus metrics.", None, 200),
];

fn schema<T: schemars::JsonSchema>() -> Value {
    serde_json::to_value(schemars::schema_for!(T)).unwrap_or(Value::Null)
}

pub fn document() -> Value {
    let mut paths = serde_json::Map::new();
    let error = json!({"description": "error", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}});
    for (method, path, summary, body, ok) in ROUTES {
        let mut op = json!({
            "summary": summary,
            "responses": {
                ok.to_string(): {"description": "success"},
                "4XX": error.clone(),
                "503": error.clone(),
            },
        });
        let params: Vec<Value> = path
            .split('/')
            .filter(|seg| seg.starts_with('{'))
            .map(|seg| json!({"name": seg.trim_matches(|c| c == '{' || c == '}'), "in": "path", "required": true, "schema": {"type": "string"}}))
            .collect();
        if !params.is_empty() {
            op["parameters"] = json!(params);
        }
        if *path == "/api/runs" && *method == "get" {
            op["parameters"] = json!([
                {"name": "limit", "in": "query", "schema": {"type": "integer", "minimum": 1, "maximum": 500}},
                {"name": "before", "in": "query", "schema": {"type": "integer"}},
            ]);
        }
        if let Some(b) = body {
            op["requestBody"] = json!({"required": false, "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{b}")}}}});
        }
        if *path == "/api/runs" && *method == "post" {
            op["responses"]["507"] = error.clone();
        }
        if *path != "/api/health" {
            // With auth.token set; without one (loopback) nothing is asked.
            op["security"] = json!([{"bearer": []}, {}]);
        }
        paths.entry(path.to_string()).or_insert_with(|| json!({}))[*method] = op;
    }
    json!({
        "openapi": "3.1.0",
        "info": {"title": "photoservo", "version": env!("CARGO_PKG_VERSION"),
                 "description": "6-DoF photometric visual servoing lab server. Units are in field names."},
        "paths": paths,
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer",
                "description": "The operator's token (auth.token): every route. The viewer's (auth.viewer_token): GET routes, /metrics and the WebSocket; other methods get 403."}},
            "schemas": {
                "Error": {"type": "object", "required": ["error"], "properties": {"error": {"type": "string"}, "field": {"type": "string"}}},
                "DesiredRequest": schema::<super::api::DesiredRequest>(),
                "MoveRequest": schema::<super::api::MoveRequest>(),
                "NoiseRequest": schema::<super::api::NoiseRequest>(),
                "ServoConfig": schema::<crate::config::ServoConfig>(),
            },
        },
    })
}
