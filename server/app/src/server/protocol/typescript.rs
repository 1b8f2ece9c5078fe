//! The dashboard's TypeScript declarations (`web/src/protocol.gen.ts`), generated from the
//! protocol types' JSON Schemas: the roots the dashboard imports, every definition they reach,
//! and the image frame's constants.

use super::{
    CalibrationRevert, ClientMessage, Created, DesiredRequest, ErrorBody, MoveRequest, MoveResponse, PlanList,
    PlanRequest, PlanSummary, RunList, RunRequest, ServerMessage, StateResponse, TargetList, TargetRequest,
    TelemetryList,
};
use schemars::JsonSchema;
use serde_json::Value;

/// The types the dashboard imports, in the order they are written.
fn roots() -> Vec<(&'static str, Value)> {
    fn s<T: JsonSchema>() -> Value {
        serde_json::to_value(schemars::schema_for!(T)).expect("schema serialises")
    }
    vec![
        ("ServerMessage", s::<ServerMessage>()),
        ("ClientMessage", s::<ClientMessage>()),
        ("StateResponse", s::<StateResponse>()),
        ("RunList", s::<RunList>()),
        ("TelemetryList", s::<TelemetryList>()),
        ("MoveRequest", s::<MoveRequest>()),
        ("MoveResponse", s::<MoveResponse>()),
        ("DesiredRequest", s::<DesiredRequest>()),
        ("RunRequest", s::<RunRequest>()),
        ("TargetRequest", s::<TargetRequest>()),
        ("TargetList", s::<TargetList>()),
        ("PlanRequest", s::<PlanRequest>()),
        ("PlanList", s::<PlanList>()),
        ("PlanSummary", s::<PlanSummary>()),
        ("CalibrationRevert", s::<CalibrationRevert>()),
        ("Created", s::<Created>()),
        ("ErrorBody", s::<ErrorBody>()),
    ]
}

fn ts_type(v: &Value, defs: &mut std::collections::BTreeMap<String, Value>) -> String {
    if let Some(r) = v.get("$ref").and_then(|r| r.as_str()) {
        let name = r.rsplit('/').next().unwrap_or("unknown").to_string();
        // A reference with sibling properties (a tagged newtype variant): the intersection.
        return if v.get("properties").is_some() { format!("{name} & {}", ts_object(v, defs)) } else { name };
    }
    if let Some(all) = v.get("allOf").and_then(|a| a.as_array()) {
        let mut parts: Vec<String> = all.iter().map(|a| ts_type(a, defs)).collect();
        if v.get("properties").is_some() {
            parts.push(ts_object(v, defs));
        }
        return parts.join(" & ");
    }
    if v == &Value::Bool(true) || v.as_object().is_some_and(|o| o.is_empty()) {
        return "unknown".into();
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(alts) = v.get(key).and_then(|a| a.as_array()) {
            let parts: Vec<String> = alts.iter().map(|a| ts_type(a, defs)).collect();
            return parts.join(" | ");
        }
    }
    if let Some(c) = v.get("const") {
        return c.to_string();
    }
    if let Some(e) = v.get("enum").and_then(|e| e.as_array()) {
        return e.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" | ");
    }
    let types: Vec<String> = match v.get("type") {
        Some(Value::String(t)) => vec![t.clone()],
        Some(Value::Array(ts)) => ts.iter().filter_map(|t| t.as_str().map(String::from)).collect(),
        _ => vec![],
    };
    let mut out = Vec::new();
    for t in &types {
        out.push(match t.as_str() {
            "number" | "integer" => "number".to_string(),
            "string" => "string".into(),
            "boolean" => "boolean".into(),
            "null" => "null".into(),
            "array" => {
                let item = v.get("items").map(|i| ts_type(i, defs)).unwrap_or("unknown".into());
                format!("Array<{item}>")
            }
            "object" => ts_object(v, defs),
            _ => "unknown".into(),
        });
    }
    if out.is_empty() { "unknown".into() } else { out.join(" | ") }
}

fn ts_object(v: &Value, defs: &mut std::collections::BTreeMap<String, Value>) -> String {
    let Some(props) = v.get("properties").and_then(|p| p.as_object()) else {
        return "Record<string, unknown>".into();
    };
    let required: Vec<&str> = v
        .get("required")
        .and_then(|r| r.as_array())
        .map(|r| r.iter().filter_map(|x| x.as_str()).collect())
        .unwrap_or_default();
    let mut s = String::from("{ ");
    for (k, p) in props {
        let opt = if required.contains(&k.as_str()) { "" } else { "?" };
        s.push_str(&format!("{k}{opt}: {}; ", ts_type(p, defs)));
    }
    s.push('}');
    s
}

/// The TypeScript declarations of the protocol (`web/src/protocol.gen.ts`).
pub fn typescript() -> String {
    let mut defs = std::collections::BTreeMap::new();
    let mut out = String::from(
        "// Generated from the Rust protocol types (server/app/src/server/protocol.rs) by\n\
         // `photoservo protocol-ts`. Do not edit: a test fails when this file is stale.\n\n",
    );
    let mut roots_ts = Vec::new();
    for (name, schema) in roots() {
        if let Some(d) = schema.get("$defs").and_then(|d| d.as_object()) {
            for (k, v) in d {
                defs.insert(k.clone(), v.clone());
            }
        }
        let ty = ts_type(&schema, &mut defs);
        roots_ts.push((name, ty));
    }
    let snapshot: Vec<(String, Value)> = defs.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    for (name, v) in snapshot {
        if roots_ts.iter().any(|(n, _)| *n == name) {
            continue;
        }
        out.push_str(&format!("export type {name} = {};\n", ts_type(&v, &mut defs)));
    }
    for (name, ty) in roots_ts {
        out.push_str(&format!("export type {name} = {ty};\n"));
    }
    out.push_str(&super::image_frame::typescript());
    out
}
