//! What the routes answer, in the document: the JSON Schema of every reply body (derived from
//! the protocol types the handlers serialise), the media types of the files, and the links
//! from a created record to the operations on it (a client generator's and schemathesis'
//! stateful phase's way from `POST /api/runs` to `GET /api/runs/{id}`).

use super::routes::{Reply, Route};
use crate::server::protocol as p;
use serde_json::{Map, Value, json};

/// A reply type's schema as a component (its `$defs` hoisted into `defs`, unchanged: a reply's
/// poses are poses, not the requests' per-axis magnitudes).
fn schema<T: schemars::JsonSchema>(defs: &mut Map<String, Value>) -> Value {
    let mut v = serde_json::to_value(schemars::schema_for!(T)).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
        if let Some(Value::Object(d)) = o.remove("$defs") {
            for (k, mut s) in d {
                super::rewrite_refs(&mut s, false);
                defs.entry(k).or_insert(s);
            }
        }
    }
    super::rewrite_refs(&mut v, false);
    v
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
            Value::Object(m)
        }
        _ => return None,
    };
    Some(v)
}
