//! The range of every number a client or a config file can set, checked against what we did not
//! write: the served OpenAPI document's own minimum and maximum (every numeric request field is
//! refused just outside them with 422 naming the field, never clamped), JSON Schema's meaning of
//! `integer`, Rust's correctly rounded `str::parse` for the next double past a bound, and the
//! README's range table (split from `hardening.rs`).

mod common;
use common::{TempDir, call_raw, numeric_properties};
use serde_json::{Value, json};

/// Every numeric field of every request states a range in the OpenAPI document; the values
/// just outside it (and absurd ones: 1e15, 4e9, -1) are refused with 422 naming the field, never
/// clamped; both ends are accepted by validation (a run then asks for its desired image: 412).
#[tokio::test]
async fn every_numeric_field_has_a_stated_range_and_is_refused_outside_it() {
    let d = TempDir::new("hard-ranges");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (_, _, doc) = call_raw(&app, "GET", "/api/openapi.json", vec![], &[]).await;
    let doc: Value = serde_json::from_slice(&doc).unwrap();
    let props = numeric_properties(&doc);
    assert!(props.len() >= 25, "{} numeric fields found", props.len());
    for (route, schema, field, p) in &props {
        let max = p["maximum"].as_f64().unwrap_or_else(|| panic!("{schema}.{field} has no maximum: {p}"));
        let (min, exclusive) = match (p["minimum"].as_f64(), p["exclusiveMinimum"].as_f64()) {
            (Some(m), _) => (m, false),
            (None, Some(m)) => (m, true),
            _ => panic!("{schema}.{field} has no minimum: {p}"),
        };
        let integer = p["type"].to_string().contains("integer");
        let step = if integer { 1.0 } else { (max - min).abs() * 1e-3 + 1e-9 };
        let below = if exclusive { min } else { min - step };
        let mut outside = vec![below, max + step, 1e15, -1.0];
        if integer {
            outside.push(4e9);
        }
        for v in outside {
            if v >= min && v <= max && !(exclusive && v == min) {
                continue;
            }
            let body = json!({ field.as_str(): v }).to_string();
            let (s, r) = common::post(&app, route, &body).await;
            assert_eq!(s, 422, "{route} {body}: {r}");
            assert_eq!(r["field"], field.as_str(), "{route} {body}: {r}");
        }
        if *route == "/api/runs" {
            let lo = if exclusive { min + step.min(max - min) * 0.5 } else { min };
            for v in [lo, max] {
                let v = if integer { v.round() } else { v };
                let body = json!({ field.as_str(): v }).to_string();
                let (s, r) = common::post(&app, route, &body).await;
                assert_eq!(s, 412, "{body} should pass validation: {r}");
            }
        }
    }
}

/// schemathesis found `max_step.z_um = 100000.00000000001` accepted although the document's
/// maximum is 100000: serde_json's default float parser may round a long literal to the
/// neighbouring double, and this literal became 100000.0. Numbers are now read correctly
/// rounded (`float_roundtrip`), checked against Rust's own `str::parse` (correctly rounded by
/// its documentation): for every numeric field, top-level and per-axis, the literal of the next
/// double past each bound is refused with 422 naming the field.
#[tokio::test]
async fn a_number_one_double_past_a_bound_is_outside_it() {
    let d = TempDir::new("hard-ulp");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (_, _, doc) = call_raw(&app, "GET", "/api/openapi.json", vec![], &[]).await;
    let doc: Value = serde_json::from_slice(&doc).unwrap();
    // The probe's own literal first, then the shortest literal of the next double past a bound.
    let literal = "100000.00000000001";
    assert!(literal.parse::<f64>().unwrap() > 100000.0, "the literal lies past the bound");
    let axes = doc["components"]["schemas"]["AxisMagnitudesUmDeg"]["properties"].as_object().unwrap();
    let axis_body = |axis: &str, v: &str| {
        let fields: Vec<String> =
            axes.keys().map(|k| format!("\"{k}\": {}", if k == axis { v } else { "1" })).collect();
        format!("{{\"max_step\": {{{}}}}}", fields.join(", "))
    };
    let (s, r) = common::post(&app, "/api/runs", &axis_body("z_um", literal)).await;
    assert_eq!((s, r["field"].as_str()), (422, Some("max_step.z_um")), "{r}");
    let mut checked = 0;
    for (k, p) in axes {
        let past = p["maximum"].as_f64().unwrap().next_up().to_string();
        let (s, r) = common::post(&app, "/api/runs", &axis_body(k, &past)).await;
        assert_eq!((s, r["field"].as_str()), (422, Some(format!("max_step.{k}").as_str())), "{k} = {past}: {r}");
        checked += 1;
    }
    for (route, _, field, p) in numeric_properties(&doc) {
        if p["type"].to_string().contains("integer") {
            continue;
        }
        let mut past = vec![p["maximum"].as_f64().unwrap().next_up()];
        if let Some(m) = p["minimum"].as_f64() {
            past.push(m.next_down());
        }
        for v in past {
            let lit = v.to_string();
            assert_eq!(lit.parse::<f64>().unwrap(), v, "Rust's shortest literal reads back exactly");
            let (s, r) = common::post(&app, route, &format!("{{\"{field}\": {lit}}}")).await;
            assert_eq!((s, r["field"].as_str()), (422, Some(field.as_str())), "{route} {field} = {lit}: {r}");
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked} bounds checked");
}

/// Out-of-range values were clamped silently (`global_steps = 11` became 10, `consecutive = 0`
/// became 1); a whole float is an integer by JSON Schema (`median_window: 284.0` was a type
/// error, now the range error of the field).
#[tokio::test]
async fn no_value_is_clamped_and_whole_floats_are_integers() {
    let d = TempDir::new("hard-clamp");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    for (body, field) in [
        (r#"{"global_steps": 11}"#, "global_steps"),
        (r#"{"consecutive": 0}"#, "consecutive"),
        (r#"{"level_max_iterations": 0}"#, "level_max_iterations"),
        (r#"{"median_window": 284.0}"#, "median_window"),
    ] {
        let (s, r) = common::post(&app, "/api/runs", body).await;
        assert_eq!((s, r["field"].as_str()), (422, Some(field)), "{body}: {r}");
        assert!(r["error"].as_str().unwrap().starts_with("must be"), "a range, not a type error: {r}");
    }
    // 3.0 is the integer 3: accepted (412: no desired image yet), as 3 is.
    for body in [r#"{"median_window": 3.0}"#, r#"{"median_window": 3}"#, r#"{"frames": 2e0}"#] {
        assert_eq!(common::post(&app, "/api/runs", body).await.0, 412, "{body}");
    }
    let (s, r) = common::post(&app, "/api/runs", r#"{"frames": 2.5}"#).await;
    assert_eq!((s, r["field"].as_str()), (422, Some("frames")), "{r}");
}

/// The README's table states every range as the validation applies it (the same words, from
/// `Range::describe`), so the document cannot drift from the code.
#[test]
fn the_readme_states_every_range() {
    use photoservo::config::ranges as r;
    let readme = std::fs::read_to_string(common::root().join("README.md")).unwrap();
    let mut named: Vec<r::Range> = r::SERVO.to_vec();
    named.extend([
        r::SETTLE_TIMEOUT_S,
        r::DEVICE_TIMEOUT_MS,
        r::LONG_TIMEOUT_S,
        r::EXPOSURE_US,
        r::GAIN_DB,
        r::BINNING,
        r::ROI_SIZE,
        r::FPS,
        r::DRIFT_PERIOD_S,
        r::IMAGE_RATE_HZ,
        r::MIN_FREE_MB,
        r::TRIALS,
        r::NUMERICAL_APERTURE,
        r::FOCUS_OFFSET_UM,
        r::DISTORTION_K,
        r::VIGNETTING,
        r::REPEATABILITY_NM,
        r::REPEATABILITY_URAD,
        r::BACKLASH_NM,
        r::RELIEF_UM,
        r::RELIEF_SCALE_MM,
        r::CAL_BOX_UM,
        r::CAL_BOX_DEG,
        r::CAL_FRAMES,
        r::FLAT_STEP_PX,
        r::PLAN_REPEAT,
        r::PLAN_STEPS,
        r::DWELL_S,
    ]);
    for range in named {
        let row = format!("{}` | {} |", range.name, range.describe());
        assert!(readme.contains(&row), "README lacks the row ending {row:?}");
    }
    assert!(readme.contains(&format!("?limit=` | {} |", r::LIST_LIMIT.describe())), "README lacks the list limit");
    for range in [r::NOISE_FRAMES, r::AXIS_UM, r::AXIS_DEG].iter().chain(r::MOVE.iter()) {
        let cell = format!("| {} ", range.describe());
        assert!(readme.contains(&cell), "README lacks the range {cell:?} of {}", range.name);
    }
}
