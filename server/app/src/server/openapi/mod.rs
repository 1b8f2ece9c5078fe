//! `GET /api/openapi.json`: OpenAPI 3.1 for every route of [`ROUTES`] (the table the router is
//! built from), with the JSON Schemas of what each takes and answers, derived from the same Rust
//! types the handlers deserialise and serialise.
//!
//! - [`routes`]: the table (method, path, operation id, body, success status, reply);
//! - [`requests`]: the request bodies' schemas, with their ranges and rules;
//! - [`replies`]: the reply bodies' schemas, media types and links;
//! - here: the document assembled, and the paths' parameters.

use crate::config::ranges;
use serde_json::{Map, Value, json};

mod replies;
mod requests;
mod routes;
pub use routes::{ROUTES, Reply, Route};

/// Rewrites every `#/$defs/X` reference to resolve from the document's root; with `magnitudes`,
/// `PoseUmDeg` names the requests' per-axis magnitudes ([`requests::AXES_SCHEMA`]).
fn rewrite_refs(v: &mut Value, magnitudes: bool) {
    match v {
        Value::Object(o) => {
            if let Some(Value::String(r)) = o.get_mut("$ref") {
                if let Some(name) = r.strip_prefix("#/$defs/") {
                    let name = if magnitudes && name == "PoseUmDeg" { requests::AXES_SCHEMA } else { name };
                    *r = format!("#/components/schemas/{name}");
                }
            }
            o.values_mut().for_each(|v| rewrite_refs(v, magnitudes));
        }
        Value::Array(a) => a.iter_mut().for_each(|v| rewrite_refs(v, magnitudes)),
        _ => {}
    }
}

/// A protocol type's JSON Schema as a component: its `$defs` hoisted into `defs` and every
/// reference rewritten to resolve from the document's root (see [`rewrite_refs`] for
/// `magnitudes`).
fn component<T: schemars::JsonSchema>(defs: &mut Map<String, Value>, magnitudes: bool) -> Value {
    let mut v = serde_json::to_value(schemars::schema_for!(T)).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
        if let Some(Value::Object(d)) = o.remove("$defs") {
            for (k, mut s) in d {
                rewrite_refs(&mut s, magnitudes);
                let name = if magnitudes && k == "PoseUmDeg" { requests::AXES_SCHEMA.into() } else { k };
                defs.insert(name, s);
            }
        }
    }
    rewrite_refs(&mut v, magnitudes);
    v
}

/// A `oneOf` of string constants (schemars' form of an enum whose variants carry doc comments)
/// as one `enum`, the variants' descriptions joined into its own: the form client generators
/// turn into one enum type.
fn flatten_string_enums(v: &mut Value) {
    if let Some(Value::Array(branches)) = v.get("oneOf") {
        let mut words = Vec::new();
        let mut notes = Vec::new();
        for b in branches {
            let values: Vec<Value> = match (b.get("const"), b.get("enum")) {
                (Some(c), _) => vec![c.clone()],
                (None, Some(Value::Array(e))) => e.clone(),
                _ => return recurse(v),
            };
            if b.get("type").and_then(Value::as_str) != Some("string") {
                return recurse(v);
            }
            if let (Some(d), [w]) = (b.get("description").and_then(Value::as_str), values.as_slice()) {
                notes.push(format!("`{}`: {d}", w.as_str().unwrap_or_default()));
            }
            words.extend(values);
        }
        let o = v.as_object_mut().expect("has oneOf");
        o.remove("oneOf");
        o.insert("type".into(), json!("string"));
        o.insert("enum".into(), Value::Array(words));
        if !notes.is_empty() {
            let d = o.get("description").and_then(Value::as_str).unwrap_or_default().to_string();
            o.insert("description".into(), json!(format!("{d} {}", notes.join(" ")).trim().to_string()));
        }
        return;
    }
    recurse(v);

    fn recurse(v: &mut Value) {
        match v {
            Value::Object(o) => o.values_mut().for_each(flatten_string_enums),
            Value::Array(a) => a.iter_mut().for_each(flatten_string_enums),
            _ => {}
        }
    }
}

/// The values a path parameter takes.
fn path_schema(path: &str, name: &str) -> Value {
    match (path, name) {
        (_, "id") => json!({"type": "integer", "minimum": 1, "maximum": i64::MAX}),
        (p, "name") if p.starts_with("/api/targets/") => {
            json!({"type": "string", "pattern": crate::server::store::targets::NAME_PATTERN,
            "minLength": 1, "maxLength": crate::server::store::targets::NAME_MAX})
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

/// The document for a stage of travel `limits` (the served one names the configured travel).
pub fn document_for(limits: &photoservo_hw::TravelLimits) -> Value {
    let mut paths = serde_json::Map::new();
    let error = json!({"description": "error", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}});
    for r in ROUTES {
        let (method, path, body) = (&r.method, &r.path, &r.body);
        let mut success = json!({"description": "success"});
        if let Some(c) = replies::content(r.reply) {
            success["content"] = c;
        }
        if let Some(l) = replies::links(r) {
            success["links"] = l;
        }
        let mut op = json!({
            "operationId": r.operation,
            "summary": r.summary,
            "responses": {
                r.ok.to_string(): success,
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
            // The empty word is no filter (a form's unset field).
            let methods: Vec<&str> = std::iter::once("")
                .chain(crate::server::protocol::RecordMethod::ALL.iter().map(|s| s.as_str()))
                .collect();
            let states: Vec<&str> =
                std::iter::once("").chain(crate::server::protocol::RunState::ALL.iter().map(|s| s.as_str())).collect();
            let time = json!({"type": "number", "minimum": ranges::LIST_TIME.min, "maximum": ranges::LIST_TIME.max});
            for p in [
                json!({"name": "method", "in": "query", "schema": {"type": "string", "enum": methods}, "description": "only runs of this method (empty: any; 422 naming `method` for another word)"}),
                json!({"name": "state", "in": "query", "schema": {"type": "string", "enum": states}, "description": "only runs in this state (empty: any; 422 naming `state` for another word)"}),
                json!({"name": "since", "in": "query", "schema": time, "description": "started at or after, Unix seconds"}),
                json!({"name": "until", "in": "query", "schema": time, "description": "started before, Unix seconds"}),
            ] {
                op["parameters"].as_array_mut().expect("set above").push(p);
            }
        }
        if let Some(b) = body {
            op["requestBody"] = json!({"required": false, "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{b}")}}}});
        }
        for (code, what) in replies::errors(r) {
            let mut e = error.clone();
            e["description"] = json!(what);
            op["responses"][code.to_string()] = e;
        }
        if *path != "/api/health" {
            // With auth.token set; without one (loopback) nothing is asked.
            op["security"] = json!([{"bearer": []}, {}]);
        }
        paths.entry(path.to_string()).or_insert_with(|| json!({}))[*method] = op;
    }
    let mut defs = Map::new();
    let mut schemas = requests::schemas(limits, &mut defs);
    // The requests' definitions first: where a reply reaches the same type (a record's settings,
    // a plan's request), it was accepted by the request's rules.
    let mut reply_defs = Map::new();
    for (name, s) in replies::schemas(&mut reply_defs) {
        schemas.entry(name).or_insert(s);
    }
    for (k, v) in defs.into_iter().chain(reply_defs) {
        schemas.entry(k).or_insert(v);
    }
    requests::median_windows(&mut schemas);
    replies::every_axis_given(&mut schemas);
    schemas.values_mut().for_each(flatten_string_enums);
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
