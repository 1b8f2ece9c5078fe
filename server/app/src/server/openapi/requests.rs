//! What the routes take, in the document: the request types' JSON Schemas (derived from the
//! types the handlers deserialise) with each value's range stated, and the rules a derive
//! cannot say (a move within the travel, a plan step of one kind, an odd median window).

use crate::config::ranges::{self, Range};
use crate::server::protocol as p;
use serde_json::{Map, Value, json};

/// The per-axis magnitudes schema (`max_step`, `step_threshold`, `allowed_box`).
pub const AXES_SCHEMA: &str = "AxisMagnitudesUmDeg";

/// A request type's JSON Schema as a component (its `PoseUmDeg`s are per-axis magnitudes), each
/// range of `ranges` stated on its property.
fn schema<T: schemars::JsonSchema>(ranges: &[Range], defs: &mut Map<String, Value>) -> Value {
    let mut v = super::component::<T>(defs, true);
    state_ranges(&mut v, ranges);
    v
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
    v["properties"]["target"] = json!({"type": ["string", "null"], "pattern": crate::server::store::targets::NAME_PATTERN,
        "minLength": 1, "maxLength": crate::server::store::targets::NAME_MAX,
        "description": "A stored target's name (GET /api/targets); absent: the desired image in memory."});
    v
}

/// A capture's `accuracy`: any of the six axes, each > 0 (µm, degrees), or null for not asked.
fn accuracy_schema() -> Value {
    let axis = json!({"type": ["number", "null"], "exclusiveMinimum": 0});
    let props: Map<String, Value> =
        crate::config::PoseUmDeg::FIELDS.iter().map(|f| ((*f).into(), axis.clone())).collect();
    json!({"type": ["object", "null"], "properties": props, "additionalProperties": false,
           "description": "The accuracy asked of the desired image's part of the precision bound, per axis (µm, degrees; \
                           each > 0, absent axes not asked): the reply's frames_needed says how many frames reach it."})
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

/// Every request body's component schema for a stage of travel `limits`; the definitions they
/// reach, in `defs`.
pub fn schemas(limits: &photoservo_hw::TravelLimits, defs: &mut Map<String, Value>) -> Map<String, Value> {
    let mut schemas = Map::new();
    let mut desired = schema::<p::DesiredRequest>(ranges::DESIRED, defs);
    desired["properties"]["accuracy"] = accuracy_schema();
    schemas.insert("DesiredRequest".into(), desired);
    let moves = schema::<p::MoveRequest>(&ranges::MOVE, defs);
    schemas.insert("MoveRequest".into(), move_request(&moves, limits));
    schemas.insert("NoiseRequest".into(), schema::<p::NoiseRequest>(ranges::NOISE, defs));
    schemas.insert("CalibrateRequest".into(), schema::<p::CalibrateRequest>(ranges::CALIBRATE, defs));
    schemas.insert("ServoConfig".into(), schema::<crate::config::ServoConfig>(ranges::SERVO, defs));
    schemas.insert("RunRequest".into(), run_request(&schemas["ServoConfig"]));
    let mut target = schema::<p::TargetRequest>(ranges::DESIRED, defs);
    target["required"] = json!(["name"]);
    target["properties"]["accuracy"] = accuracy_schema();
    target["properties"]["name"] = json!({"type": "string", "pattern": crate::server::store::targets::NAME_PATTERN,
        "minLength": 1, "maxLength": crate::server::store::targets::NAME_MAX,
        "description": "1 to 64 letters, digits, '.', '_' or '-', starting with a letter or digit"});
    schemas.insert("TargetRequest".into(), target);
    let mut plan = schema::<p::PlanRequest>(ranges::PLAN, defs);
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
        step["properties"]["target"] = json!({"type": ["string", "null"], "pattern": crate::server::store::targets::NAME_PATTERN,
            "minLength": 1, "maxLength": crate::server::store::targets::NAME_MAX});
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
    schemas
}

/// Every property named `median_window` in `schemas` given its values (see
/// [`median_window_schema`]).
pub fn median_windows(schemas: &mut Map<String, Value>) {
    for s in schemas.values_mut() {
        if let Some(p) = s.get_mut("properties").and_then(|p| p.get_mut("median_window")) {
            *p = median_window_schema();
        }
    }
}
