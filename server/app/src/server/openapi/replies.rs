//! What the routes answer, in the document: the JSON Schema of every reply body (derived from
//! the protocol types the handlers serialise), the media types of the files, and the links
//! from a created record to the operations on it (a client generator's and schemathesis'
//! stateful phase's way from `POST /api/runs` to `GET /api/runs/{id}`).

use super::routes::{Reply, Route};
use crate::server::protocol as p;
use serde_json::{Map, Value, json};

/// A reply type's schema as a component: a reply's poses are poses, not the requests' per-axis
/// magnitudes.
fn schema<T: schemars::JsonSchema>(defs: &mut Map<String, Value>) -> Value {
    super::component::<T>(defs, false)
}

/// Every reply body's component schema, by the name the route table gives it; and the
/// definitions they reach, in `defs`.
pub fn schemas(defs: &mut Map<String, Value>) -> Vec<(&'static str, Value)> {
    vec![
        ("Health", schema::<p::Health>(defs)),
        ("StateResponse", schema::<p::StateResponse>(defs)),
        ("DesiredInfo", schema::<p::DesiredInfo>(defs)),
        ("MoveResponse", schema::<p::MoveResponse>(defs)),
        ("Halted", schema::<p::Halted>(defs)),
        ("Created", schema::<p::Created>(defs)),
        ("Stopping", schema::<p::Stopping>(defs)),
        ("Deleted", schema::<p::Deleted>(defs)),
        ("RunList", schema::<p::RunList>(defs)),
        ("RunRecord", schema::<p::RunRecord>(defs)),
        ("TelemetryList", schema::<p::TelemetryList>(defs)),
        ("NoiseSummary", schema::<p::NoiseSummary>(defs)),
        ("CalibrationInfo", schema::<p::CalibrationInfo>(defs)),
        ("CalibrationRevert", schema::<p::CalibrationRevert>(defs)),
        ("TargetInfo", schema::<p::TargetInfo>(defs)),
        ("TargetList", schema::<p::TargetList>(defs)),
        ("PlanList", schema::<p::PlanList>(defs)),
        ("PlanRecord", schema::<p::PlanRecord>(defs)),
        ("PlanSummary", schema::<p::PlanSummary>(defs)),
        ("Error", schema::<p::ErrorBody>(defs)),
        // The WebSocket's messages: not a route's body, documented for clients of the stream.
        ("ServerMessage", schema::<p::ServerMessage>(defs)),
        ("ClientMessage", schema::<p::ClientMessage>(defs)),
    ]
}

/// The replies' per-axis values name all six axes (the server writes every field of
/// `PoseUmDeg` and `BoundUmDeg`, a bound's unobservable axis as null), though a request or a
/// configuration may give some: required here, so that a client's pose has six numbers.
pub fn every_axis_given(schemas: &mut Map<String, Value>) {
    for name in ["PoseUmDeg", "BoundUmDeg"] {
        if let Some(s) = schemas.get_mut(name) {
            s["required"] = json!(crate::config::PoseUmDeg::FIELDS);
        }
    }
}

fn json_of(name: &str) -> Value {
    json!({"schema": {"$ref": format!("#/components/schemas/{name}")}})
}

/// The `content` of a route's success.
pub fn content(reply: Reply) -> Option<Value> {
    let text = json!({"schema": {"type": "string"}});
    Some(match reply {
        Reply::Json(name) => json!({"application/json": json_of(name)}),
        Reply::Png => json!({"image/png": {"schema": {"type": "string", "contentMediaType": "image/png"}}}),
        Reply::Csv => json!({"text/csv": text}),
        Reply::JsonOrCsv(name) => json!({"application/json": json_of(name), "text/csv": text}),
        Reply::Metrics => json!({"text/plain": text, "application/openmetrics-text": text}),
        Reply::Document => json!({"application/json": {"schema": {"type": "object"}}}),
        Reply::Upgrade => return None,
    })
}

/// The errors a route answers besides the ones every route may (`4XX` with the `Error` body,
/// 503), each with what it means there; all with the `Error` body.
pub fn errors(route: &Route) -> Vec<(u16, &'static str)> {
    let mut e: Vec<(u16, &'static str)> = Vec::new();
    if route.path != "/api/health" {
        e.push((401, "no token, or a wrong one (with auth.token set)"));
    }
    if route.method != "get" && route.operation != "halt" {
        e.push((403, "the viewer's token, which may only watch and halt; or a foreign Origin"));
    }
    if route.body.is_some() {
        e.extend([
            (400, "malformed JSON"),
            (408, "the body did not arrive within 5 s of its headers (nothing was done)"),
            (413, "a body over 64 KiB"),
            (415, "a body that is not JSON"),
            (422, "a value out of its range or of the wrong type; `field` names it"),
        ]);
    }
    let more: &[(u16, &'static str)] = match route.operation {
        "capture_desired" | "noise_map" => &[(409, "a run, plan or calibration is active, or a halt ended it")],
        "move_stage" => &[(409, "a run or plan is active, or a halt came before the move")],
        "start_run" => &[
            (409, "a run or plan is active"),
            (412, "no desired image (POST /api/desired)"),
            (507, "the records cannot be written (min_free_mb, a full disk)"),
        ],
        "calibrate" => &[
            (409, "a run or plan is active, or a halt ended it"),
            (412, "the view does not allow it (featureless, the specimen moved, a move not registered)"),
            (507, "the records cannot be written"),
        ],
        "create_target" => &[
            (409, "the name is taken (send replace), or a run or plan is active"),
            (507, "the records cannot be written"),
        ],
        "start_plan" => &[(409, "a run or plan is active"), (507, "the records cannot be written")],
        "revert_calibration" => &[(409, "a run or plan is active")],
        "get_run" | "run_telemetry" | "run_image" | "get_plan" | "plan_summary" | "plan_summary_csv" | "get_target"
        | "target_image" => &[(404, "no such record, target or file")],
        "live_image" => &[(404, "no such image, or not available yet")],
        "stop_run" | "stop_plan" => &[(404, "no such record"), (409, "it is not the active one")],
        "delete_target" => &[(404, "no such target"), (409, "the active plan visits it")],
        "list_runs" | "list_plans" => &[
            (400, "a malformed query"),
            (422, "a value out of its range, or a word that is no state or method; `field` names it"),
        ],
        "halt" => &[(503, "the stage did not acknowledge the halt within 10 s")],
        _ => &[],
    };
    for (code, what) in more {
        if let Some(i) = e.iter().position(|(c, _)| c == code) {
            e[i].1 = what;
        } else {
            e.push((*code, what));
        }
    }
    e.sort_by_key(|(c, _)| *c);
    e
}

/// The links from a route's success: the operations on what it created, with the parameter
/// taken from the body.
pub fn links(route: &Route) -> Option<Value> {
    let from_id = |ops: &[(&str, &str)]| -> Value {
        let mut m = Map::new();
        for (name, op) in ops {
            m.insert((*name).into(), json!({"operationId": op, "parameters": {"id": "$response.body#/id"}}));
        }
        Value::Object(m)
    };
    let v = match route.operation {
        "start_run" => {
            let mut l = from_id(&[("GetRun", "get_run"), ("StopRun", "stop_run")]);
            for (name, file) in [("RunTelemetryJson", "telemetry.json"), ("RunTelemetryCsv", "telemetry.csv")] {
                l[name] =
                    json!({"operationId": "run_telemetry", "parameters": {"id": "$response.body#/id", "file": file}});
            }
            for (name, image) in [("RunInitialImage", "initial.png"), ("RunFinalImage", "final.png")] {
                l[name] =
                    json!({"operationId": "run_image", "parameters": {"id": "$response.body#/id", "name": image}});
            }
            l
        }
        "start_plan" => from_id(&[
            ("GetPlan", "get_plan"),
            ("StopPlan", "stop_plan"),
            ("PlanSummary", "plan_summary"),
            ("PlanSummaryCsv", "plan_summary_csv"),
        ]),
        "create_target" => {
            let mut m = Map::new();
            for (name, op) in
                [("GetTarget", "get_target"), ("TargetImage", "target_image"), ("DeleteTarget", "delete_target")]
            {
                m.insert(name.into(), json!({"operationId": op, "parameters": {"name": "$response.body#/name"}}));
            }
            // A run, or a plan, to the target just stored.
            m.insert(
                "RunToTarget".into(),
                json!({"operationId": "start_run", "requestBody": {"target": "$response.body#/name"}}),
            );
            m.insert(
                "PlanVisitingTarget".into(),
                json!({"operationId": "start_plan", "requestBody": {"steps": [{"target": "$response.body#/name"}]}}),
            );
            Value::Object(m)
        }
        // A run needs a desired image: the one just captured.
        "capture_desired" => json!({"RunToDesired": {"operationId": "start_run"}}),
        _ => return None,
    };
    Some(v)
}
