//! Property-based testing of the API from its own OpenAPI description (what schemathesis does,
//! in Rust): for every operation of `/api/openapi.json`, requests generated from the document —
//! bodies from the request schemas (valid ones, and ones broken in type, range and shape), path
//! and query parameters from edge values — sent to the in-process router of a simulated lab.
//! Properties: no 5xx, every 4xx carries a JSON body with an `error` text, and the lab still
//! answers afterwards. Seeded, so a failure replays.

mod common;
use common::{TempDir, assert_json_error, call_raw};
use serde_json::{Map, Value, json};

/// A small deterministic generator (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

const NUMBERS: &[f64] =
    &[0.0, 1.0, -1.0, 0.5, 2.0, 3.0, 10.0, 100.0, -1000.0, 1e6, -1e9, 1e308, -1e308, 1e-300, 4.0, 9.0];
const INTEGERS: &[i64] = &[0, 1, 2, 3, 5, 7, 9, 50, 1000, 1001, -1, -100, i32::MAX as i64, i64::MAX, i64::MIN];
const STRINGS: &[&str] = &[
    "",
    "a",
    "default",
    "seed",
    "gn",
    "lm",
    "desired",
    "current",
    "mean",
    "plane",
    "constant",
    "😀",
    "../../etc/passwd",
    "\u{0}",
    "NaN",
    "1e309",
];

/// Resolves `$ref` against the document's components or the component's own `$defs`.
fn resolve<'a>(doc: &'a Value, root: &'a Value, s: &'a Value) -> (&'a Value, &'a Value) {
    if let Some(r) = s["$ref"].as_str() {
        if let Some(name) = r.strip_prefix("#/components/schemas/") {
            let c = &doc["components"]["schemas"][name];
            return (c, c);
        }
        if let Some(name) = r.strip_prefix("#/$defs/") {
            return (&root["$defs"][name], root);
        }
    }
    (s, root)
}

/// A value for `schema`; with `broken`, now and then one of the wrong type or out of shape.
fn generate(doc: &Value, root: &Value, schema: &Value, rng: &mut Rng, broken: bool, depth: usize) -> Value {
    let (s, root) = resolve(doc, root, schema);
    if broken && rng.chance(0.15) {
        return match rng.below(6) {
            0 => json!(STRINGS[rng.below(STRINGS.len())]),
            1 => json!(NUMBERS[rng.below(NUMBERS.len())]),
            2 => Value::Null,
            3 => json!([1, "x", null]),
            4 => json!({"unknown_field": true}),
            _ => json!(true),
        };
    }
    if let Some(alts) = s["anyOf"].as_array().or(s["oneOf"].as_array()) {
        let a = rng.pick(alts);
        return generate(doc, root, a, rng, broken, depth);
    }
    if let Some(e) = s["enum"].as_array() {
        return rng.pick(e).clone();
    }
    let types: Vec<&str> = match &s["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(a) => a.iter().filter_map(|t| t.as_str()).collect(),
        _ => vec!["object"],
    };
    match *rng.pick(&types) {
        "null" => Value::Null,
        "boolean" => json!(rng.chance(0.5)),
        "integer" => json!(*rng.pick(INTEGERS)),
        "number" => json!(*rng.pick(NUMBERS)),
        "string" => {
            if rng.chance(0.05) {
                json!("x".repeat(10_000))
            } else {
                json!(*rng.pick(STRINGS))
            }
        }
        "array" => {
            let n = rng.below(4);
            Value::Array((0..n).map(|_| generate(doc, root, &s["items"], rng, broken, depth + 1)).collect())
        }
        _ => {
            let mut m = Map::new();
            if depth < 4 {
                if let Some(props) = s["properties"].as_object() {
                    for (k, p) in props {
                        if rng.chance(0.3) {
                            m.insert(k.clone(), generate(doc, root, p, rng, broken, depth + 1));
                        }
                    }
                }
            }
            if broken && rng.chance(0.1) {
                m.insert("no_such_field".into(), json!(1));
            }
            Value::Object(m)
        }
    }
}

/// Raw bodies no schema describes: not JSON, truncated, deeply nested, too large.
fn garbage(rng: &mut Rng) -> Vec<u8> {
    match rng.below(7) {
        0 => b"{".to_vec(),
        1 => b"\xff\xfe\x00garbage".to_vec(),
        2 => "[".repeat(5000).into_bytes(),
        3 => format!("{{\"frames\": {}}}", "9".repeat(400)).into_bytes(),
        4 => vec![b' '; 70 * 1024],
        5 => b"null".to_vec(),
        _ => b"{\"x_um\": 1, \"x_um\": 2}".to_vec(),
    }
}

const PATH_VALUES: &[&str] = &[
    "1",
    "0",
    "-1",
    "2",
    "999999999999999999999999",
    "abc",
    "1.5",
    "%00",
    "%2e%2e",
    "%F0%9F%98%80",
    "desired.png",
    "current.png",
    "error.png",
    "noise.png",
    "initial.png",
    "final.png",
    "telemetry.csv",
    "telemetry.json",
    "images",
];

#[tokio::test]
async fn every_operation_answers_without_5xx_and_every_4xx_is_json() {
    let d = TempDir::new("api-props");
    // The probe's lab (a 128 × 128 camera): the largest valid requests generated (1000-frame
    // captures and noise maps, calibrations) finish in a fraction of the time.
    let lab = common::lab("probe.toml", "", d.path());
    let app = photoservo::server::router(lab.state.clone());
    let (s, _, b) = call_raw(&app, "GET", "/api/openapi.json", vec![], &[]).await;
    assert_eq!(s, 200);
    let doc: Value = serde_json::from_slice(&b).unwrap();
    // PHOTOSERVO_API_SEED explores other cases; the default replays the recorded one.
    let seed = std::env::var("PHOTOSERVO_API_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x5eed_0001);
    let mut rng = Rng(seed);
    let mut counts = std::collections::BTreeMap::<u16, usize>::new();
    let mut sent = 0usize;
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            let cases = if op["requestBody"].is_object() { 120 } else { 40 };
            for case in 0..cases {
                let mut uri = path.clone();
                for p in op["parameters"].as_array().into_iter().flatten() {
                    let name = p["name"].as_str().unwrap();
                    if p["in"] == "path" {
                        uri = uri.replace(&format!("{{{name}}}"), PATH_VALUES[rng.below(PATH_VALUES.len())]);
                    }
                }
                if path == "/api/runs" && method == "get" && rng.chance(0.7) {
                    let v =
                        |r: &mut Rng| r.pick(&["1", "0", "501", "-5", "abc", "99999999999999999999", ""]).to_string();
                    uri = format!("{uri}?limit={}&before={}", v(&mut rng), v(&mut rng));
                }
                let body = match op["requestBody"]["content"]["application/json"]["schema"].as_object() {
                    Some(_) if case % 10 == 9 => garbage(&mut rng),
                    Some(_) => {
                        let schema = &op["requestBody"]["content"]["application/json"]["schema"];
                        let broken = case % 2 == 1;
                        serde_json::to_vec(&generate(&doc, schema, schema, &mut rng, broken, 0)).unwrap()
                    }
                    None if rng.chance(0.2) => garbage(&mut rng),
                    None => vec![],
                };
                // Sometimes the wrong method.
                let m = if rng.chance(0.05) {
                    rng.pick(&["PUT", "DELETE", "PATCH"]).to_string()
                } else {
                    method.to_uppercase()
                };
                let (status, headers, resp) =
                    call_raw(&app, &m, &uri, body.clone(), &[("content-type", "application/json")]).await;
                sent += 1;
                *counts.entry(status.as_u16()).or_default() += 1;
                let context = format!("{m} {uri} body {:?}", String::from_utf8_lossy(&body[..body.len().min(300)]));
                assert!(!status.is_server_error(), "{context}: {status} {:?}", String::from_utf8_lossy(&resp));
                if status.is_client_error() {
                    assert!(
                        headers
                            .get("content-type")
                            .is_some_and(|c| c.to_str().unwrap().starts_with("application/json")),
                        "{context}: {status} content type {:?}",
                        headers.get("content-type")
                    );
                    assert_json_error(status, &resp, &context);
                }
                // A run may have started: end it, so that the next requests see an idle lab too.
                if m == "POST" && path == "/api/runs" && status.as_u16() == 201 {
                    let _ = call_raw(&app, "POST", "/api/stage/halt", vec![], &[]).await;
                }
            }
        }
    }
    eprintln!("{sent} requests, statuses {counts:?}");
    let (s, _, _) = call_raw(&app, "GET", "/api/health", vec![], &[]).await;
    assert_eq!(s, 200);
    let (s, _, b) = call_raw(&app, "GET", "/api/state", vec![], &[]).await;
    assert_eq!(s, 200, "{}", String::from_utf8_lossy(&b));
}
