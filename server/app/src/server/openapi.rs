//! `GET /api/openapi.json`: OpenAPI 3.1 for every route, from [`ROUTES`] (the table the router
//! tests check against) and the request types' JSON Schemas (derived from the same Rust types
//! the handlers deserialise).

use crate::config::ranges::{self, Range};
use serde_json::{Map, Value, json};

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
    (
        "post",
        "/api/stage/halt",
        "Stop the stage at once, whatever the lab is doing; allowed with the viewer's token too.",
        None,
        200,
    ),
    (
        "post",
        "/api/runs",
        "Start a servo run to the desired image in memory, or to a stored `target`; the other fields override the server's defaults.",
        Some("RunRequest"),
        201,
    ),
    (
        "get",
        "/api/runs",
        "Runs, newest first; ?limit=&before= to page; ?method=&state=&since=&until= to filter.",
        None,
        200,
    ),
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
    (
        "post",
        "/api/calibrate",
        "Calibrate the bench from the specimen: known moves, their image motion, the fitted geometry.",
        Some("CalibrateRequest"),
        200,
    ),
    (
        "post",
        "/api/calibration/revert",
        "Undo the applied calibrations: the runs believe the geometry the server started with again.",
        None,
        200,
    ),
    (
        "post",
        "/api/targets",
        "Capture a desired image at the current pose and keep it under a name (survives restarts); 409 if the name is taken.",
        Some("TargetRequest"),
        201,
    ),
    ("get", "/api/targets", "Stored targets by name: pose, acquisition, precision bound.", None, 200),
    ("get", "/api/targets/{name}", "One stored target.", None, 200),
    ("delete", "/api/targets/{name}", "Delete a stored target; 409 while the active plan visits it.", None, 200),
    ("get", "/api/targets/{name}/image.png", "A stored target's image, filtered as captured.", None, 200),
    (
        "post",
        "/api/plans",
        "Run steps (target visits, moves, dwells) in order, `repeat` times; each visit a recorded run.",
        Some("PlanRequest"),
        201,
    ),
    ("get", "/api/plans", "Plans, newest first; ?limit=&before= to page.", None, 200),
    ("get", "/api/plans/{id}", "One plan: the request, its progress, its runs.", None, 200),
    ("post", "/api/plans/{id}/stop", "End the plan after the current run's step; the records are kept.", None, 200),
    (
        "get",
        "/api/plans/{id}/summary",
        "Per target: each visit's final error, iterations and time; the spread of the final poses.",
        None,
        200,
    ),
    ("get", "/api/plans/{id}/summary.csv", "The summary as CSV, one row per visit.", None, 200),
    ("get", "/api/openapi.json", "This document.", None, 200),
    ("get", "/api/ws", "WebSocket: telemetry, run and stage events as JSON text, images as binary.", None, 101),
    ("get", "/metrics", "Prometheus metrics.", None, 200),
];

/// The per-axis magnitudes schema (`max_step`, `step_threshold`, `allowed_box`).
const AXES_SCHEMA: &str = "AxisMagnitudesUmDeg";

/// A request type's JSON Schema as a component: its `$defs` hoisted into `defs` and every
/// `#/$defs/X` reference rewritten to resolve from the document's root; each range of
/// `ranges` stated on its property.
fn schema<T: schemars::JsonSchema>(ranges: &[Range], defs: &mut Map<String, Value>) -> Value {
    let mut v = serde_json::to_value(schemars::schema_for!(T)).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
        if let Some(Value::Object(d)) = o.remove("$defs") {
            for (k, mut s) in d {
                rewrite_refs(&mut s);
                defs.insert(if k == "PoseUmDeg" { AXES_SCHEMA.into() } else { k }, s);
            }
        }
    }
    rewrite_refs(&mut v);
    state_ranges(&mut v, ranges);
    v
}

fn rewrite_refs(v: &mut Value) {
    match v {
        Value::Object(o) => {
            if let Some(Value::String(r)) = o.get_mut("$ref") {
                if let Some(name) = r.strip_prefix("#/$defs/") {
                    let name = if name == "PoseUmDeg" { AXES_SCHEMA } else { name };
                    *r = format!("#/components/schemas/{name}");
                }
            }
            o.values_mut().for_each(rewrite_refs);
        }
        Value::Array(a) => a.iter_mut().for_each(rewrite_refs),
        _ => {}
    }
}

/// Adds `minimum`/`exclusiveMinimum`/`maximum` (and the range in words) to each property named
/// by a range.
fn state_ranges(schema: &mut Value, ranges: &[Range]) {
    for r in ranges {
        if let Some(Value::Object(p)) = schema.get_mut("properties").and_then(|ps| ps.get_mut(r.name)) {
            p.remove("minimum");
            if let Value::Object(extra) = r.schema() {
                let described = p.get("description").and_then(|d| d.as_str()).map(str::to_string);
                p.extend(extra);
                if let Some(d) = described {
                    p.insert("description".into(), json!(format!("{d} ({})", r.describe())));
                }
            }
        }
    }
}

/// `POST /api/runs`: the servo settings and the stored `target` beside them.
fn run_request(servo: &Value) -> Value {
    let mut v = servo.clone();
    v["properties"]["target"] = json!({"type": ["string", "null"], "pattern": super::store::targets::NAME_PATTERN,
        "minLength": 1, "maxLength": super::store::targets::NAME_MAX,
        "description": "A stored target's name (GET /api/targets); absent: the desired image in memory."});
    v
}

/// The values a path parameter takes.
fn path_schema(path: &str, name: &str) -> Value {
    match (path, name) {
        (_, "id") => json!({"type": "integer", "minimum": 1, "maximum": i64::MAX}),
        (p, "name") if p.starts_with("/api/targets/") => {
            json!({"type": "string", "pattern": super::store::targets::NAME_PATTERN,
            "minLength": 1, "maxLength": super::store::targets::NAME_MAX})
        }
        ("/api/images/{name}", _) => json!({"enum": ["desired.png", "current.png", "error.png", "noise.png"]}),
        (_, "name") => json!({"enum": ["desired.png", "initial.png", "final.png"]}),
        (_, "file") => json!({"enum": ["telemetry.csv", "telemetry.json"]}),
        _ => json!({"type": "string"}),
    }
}

/// The document for the seed's Table I travel (see [`document_for`]).
pub fn document() -> Value {
    document_for(&photoservo_hw::TravelLimits::table1())
}

/// The median window's values: odd from 3 to 9, or 0 and 1 for none (a range cannot say odd).
fn median_window_schema() -> Value {
    let r = ranges::MEDIAN_WINDOW;
    json!({"type": ["integer", "null"], "minimum": r.min as u64, "maximum": r.max as u64, "enum": [0, 1, 3, 5, 7, 9, null],
           "description": format!("Median filter window ({})", ranges::MEDIAN_WINDOW.describe())})
}

/// A move's axes within what the stage accepts: an absolute move (relative absent or false)
/// within the configured travel, a relative one within its span (from one end to the other).
/// The request's own properties keep the span; the travel is a branch of `anyOf`.
fn move_request(base: &Value, limits: &photoservo_hw::TravelLimits) -> Value {
    let mut v = base.clone();
    let edge = |i: usize, x: f64| if i < 3 { x * 1e6 } else { x.to_degrees() };
    let mut absolute = Map::new();
    for (i, name) in crate::config::PoseUmDeg::FIELDS.iter().enumerate() {
        let (lo, hi) = (edge(i, limits.min[i]), edge(i, limits.max[i]));
        v["properties"][*name]["minimum"] = json!(lo - hi);
        v["properties"][*name]["maximum"] = json!(hi - lo);
        absolute.insert((*name).into(), json!({"type": ["number", "null"], "minimum": lo, "maximum": hi}));
    }
    let mut abs = json!({"properties": absolute});
    abs["properties"]["relative"] = json!({"enum": [false, null]});
    v["anyOf"] = json!([{"required": ["relative"], "properties": {"relative": {"const": true}}}, abs]);
    v["description"] = json!(format!(
        "Absolute within the travel ({}), or relative within its span; absent axes stay.",
        crate::config::PoseUmDeg::FIELDS
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{n} {}..{}", edge(i, limits.min[i]), edge(i, limits.max[i])))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    v
}

/// A plan step is one of: a target visit (with its approach and servo settings), a move naming
/// at least one axis, a dwell alone; each may be followed by a dwell.
fn plan_step_rules() -> Value {
    let none = json!({"type": "null"});
    let axes: Vec<Value> = crate::config::PoseUmDeg::FIELDS
        .iter()
        .map(|a| json!({"required": [a], "properties": {*a: {"type": "number"}}}))
        .collect();
    json!([
        {"required": ["target"], "properties": {"target": {"type": "string"}, "move": none}},
        {"required": ["move"], "properties": {"move": {"type": "object", "anyOf": axes},
            "target": none, "approach": none, "servo": none}},
        {"required": ["dwell_s"], "properties": {"dwell_s": {"type": "number", "exclusiveMinimum": 0},
            "target": none, "move": none, "approach": none, "servo": none}},
    ])
}

/// The document for a stage of travel `limits` (the served one names the configured travel).
pub fn document_for(limits: &photoservo_hw::TravelLimits) -> Value {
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
            .map(|seg| {
                let name = seg.trim_matches(|c| c == '{' || c == '}');
                json!({"name": name, "in": "path", "required": true, "schema": path_schema(path, name)})
            })
            .collect();
        if !params.is_empty() {
            op["parameters"] = json!(params);
        }
        if (*path == "/api/runs" || *path == "/api/plans") && *method == "get" {
            op["parameters"] = json!([
                {"name": "limit", "in": "query", "schema": {"type": "integer", "minimum": ranges::LIST_LIMIT.min as u64, "maximum": ranges::LIST_LIMIT.max as u64}},
                {"name": "before", "in": "query", "schema": {"type": "integer", "minimum": 1, "maximum": i64::MAX}},
            ]);
        }
        if *path == "/api/runs" && *method == "get" {
            let time = json!({"type": "number", "minimum": ranges::LIST_TIME.min, "maximum": ranges::LIST_TIME.max});
            for p in [
                json!({"name": "method", "in": "query", "schema": {"type": "string"}, "description": "only runs of this method"}),
                json!({"name": "state", "in": "query", "schema": {"type": "string", "enum": crate::server::protocol::RunState::ALL.iter().map(|s| s.as_str()).collect::<Vec<_>>()}, "description": "only runs in this state (422 naming `state` for another word)"}),
                json!({"name": "since", "in": "query", "schema": time, "description": "started at or after, Unix seconds"}),
                json!({"name": "until", "in": "query", "schema": time, "description": "started before, Unix seconds"}),
            ] {
                op["parameters"].as_array_mut().expect("set above").push(p);
            }
        }
        if let Some(b) = body {
            op["requestBody"] = json!({"required": false, "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{b}")}}}});
        }
        if matches!(*path, "/api/runs" | "/api/plans" | "/api/targets" | "/api/calibrate") && *method == "post" {
            op["responses"]["507"] = error.clone();
        }
        if *path != "/api/health" {
            // With auth.token set; without one (loopback) nothing is asked.
            op["security"] = json!([{"bearer": []}, {}]);
        }
        paths.entry(path.to_string()).or_insert_with(|| json!({}))[*method] = op;
    }
    let mut defs = Map::new();
    let mut schemas = Map::new();
    schemas.insert(
        "Error".into(),
        json!({"type": "object", "required": ["error"], "properties": {"error": {"type": "string"}, "field": {"type": "string"}}}),
    );
    schemas.insert("DesiredRequest".into(), schema::<super::protocol::DesiredRequest>(ranges::DESIRED, &mut defs));
    let moves = schema::<super::protocol::MoveRequest>(&ranges::MOVE, &mut defs);
    schemas.insert("MoveRequest".into(), move_request(&moves, limits));
    schemas.insert("NoiseRequest".into(), schema::<super::protocol::NoiseRequest>(ranges::NOISE, &mut defs));
    schemas
        .insert("CalibrateRequest".into(), schema::<super::protocol::CalibrateRequest>(ranges::CALIBRATE, &mut defs));
    schemas.insert("ServoConfig".into(), schema::<crate::config::ServoConfig>(ranges::SERVO, &mut defs));
    schemas.insert("RunRequest".into(), run_request(&schemas["ServoConfig"]));
    let mut target = schema::<super::protocol::TargetRequest>(ranges::DESIRED, &mut defs);
    target["required"] = json!(["name"]);
    target["properties"]["name"] = json!({"type": "string", "pattern": super::store::targets::NAME_PATTERN,
        "minLength": 1, "maxLength": super::store::targets::NAME_MAX,
        "description": "1 to 64 letters, digits, '.', '_' or '-', starting with a letter or digit"});
    schemas.insert("TargetRequest".into(), target);
    let mut plan = schema::<super::protocol::PlanRequest>(ranges::PLAN, &mut defs);
    plan["required"] = json!(["steps"]);
    plan["properties"]["steps"]["minItems"] = json!(ranges::PLAN_STEPS.min as u64);
    plan["properties"]["steps"]["maxItems"] = json!(ranges::PLAN_STEPS.max as u64);
    // Required, so no default (the struct's serde default, [], would break minItems: external
    // validators refuse a default outside its own schema).
    if let Some(steps) = plan["properties"]["steps"].as_object_mut() {
        steps.remove("default");
    }
    plan["properties"]["on_failure"] =
        json!({"enum": ["stop", "continue", null], "description": "stop (default) or continue"});
    schemas.insert("PlanRequest".into(), plan);
    if let Some(step) = defs.get_mut("PlanStep") {
        state_ranges(step, &[ranges::DWELL_S]);
        step["properties"]["target"] = json!({"type": ["string", "null"], "pattern": super::store::targets::NAME_PATTERN,
            "minLength": 1, "maxLength": super::store::targets::NAME_MAX});
    }
    if let Some(axes) = defs.get_mut(AXES_SCHEMA) {
        let per_axis: Vec<Range> = crate::config::PoseUmDeg::FIELDS
            .iter()
            .enumerate()
            .map(|(i, name)| Range { name, ..if i < 3 { ranges::AXIS_UM } else { ranges::AXIS_DEG } })
            .collect();
        state_ranges(axes, &per_axis);
        axes["description"] = json!("Per-axis magnitudes, µm and degrees: all six, each positive.");
        axes["required"] = json!(crate::config::PoseUmDeg::FIELDS);
    }
    if let Some(step) = defs.get_mut("PlanStep") {
        step["anyOf"] = plan_step_rules();
    }
    for (k, v) in defs {
        schemas.entry(k).or_insert(v);
    }
    for s in schemas.values_mut() {
        if let Some(p) = s.get_mut("properties").and_then(|p| p.get_mut("median_window")) {
            *p = median_window_schema();
        }
    }
    json!({
        "openapi": "3.1.0",
        "info": {"title": "photoservo", "version": env!("CARGO_PKG_VERSION"),
                 "description": "6-DoF photometric visual servoing lab server. Units are in field names."},
        "paths": paths,
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer",
                "description": "The operator's token (auth.token): every route. The viewer's (auth.viewer_token): GET routes, /metrics, the WebSocket and the halt; other methods get 403."}},
            "schemas": schemas,
        },
    })
}
