//! The router against an in-process simulated lab, request by request
//! (`tower::ServiceExt::oneshot`): statuses, JSON error bodies naming the field, auth, the
//! OpenAPI table matching the routes, one run at a time.

mod common;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use photoservo::server::openapi::{ROUTES, Reply};
use serde_json::Value;
use tower::ServiceExt;

use common::call_as as call;

/// Every 4xx has a JSON body with `error`, and `field` where one field is at fault.
fn assert_error(v: &Value, field: Option<&str>) {
    assert!(v["error"].as_str().is_some_and(|s| !s.is_empty()), "no error text in {v}");
    if let Some(f) = field {
        assert_eq!(v["field"], f, "{v}");
    }
}

#[tokio::test]
async fn health_state_and_preconditions() {
    let d = common::TempDir::new("router");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (s, v) = call(&app, "GET", "/api/health", None, None).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ok")));
    let (s, v) = call(&app, "GET", "/api/state", None, None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["limits"]["max"]["rz_deg"], 20.0);
    assert!(v["desired"].is_null());
    let (s, v) = call(&app, "POST", "/api/runs", None, None).await;
    assert_eq!(s, StatusCode::PRECONDITION_FAILED);
    assert_error(&v, None);
}

#[tokio::test]
async fn bad_input_gets_the_documented_4xx_and_the_server_keeps_serving() {
    let d = common::TempDir::new("router-bad");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let cases: &[(&str, &str, &str, StatusCode, Option<&str>)] = &[
        ("POST", "/api/stage/move", "{\"x_um\": ", StatusCode::BAD_REQUEST, None),
        ("POST", "/api/stage/move", "{\"x_um\": \"far\"}", StatusCode::UNPROCESSABLE_ENTITY, Some("x_um")),
        ("POST", "/api/stage/move", "{\"x_um\": NaN}", StatusCode::BAD_REQUEST, None),
        ("POST", "/api/stage/move", "{\"x_um\": Infinity}", StatusCode::BAD_REQUEST, None),
        ("POST", "/api/stage/move", "{\"x_um\": 1e999}", StatusCode::BAD_REQUEST, None),
        ("POST", "/api/stage/move", "{\"warp\": 9}", StatusCode::UNPROCESSABLE_ENTITY, Some("warp")),
        ("POST", "/api/stage/move", "{\"rz_deg\": 25}", StatusCode::UNPROCESSABLE_ENTITY, Some("rz_deg")),
        ("POST", "/api/stage/move", "{\"x_um\": 7000}", StatusCode::UNPROCESSABLE_ENTITY, Some("x_um")),
        ("POST", "/api/stage/move", "[1, 2]", StatusCode::UNPROCESSABLE_ENTITY, None),
        ("POST", "/api/desired", "{\"frames\": 0}", StatusCode::UNPROCESSABLE_ENTITY, Some("frames")),
        ("POST", "/api/desired", "{\"median_window\": 4}", StatusCode::UNPROCESSABLE_ENTITY, Some("median_window")),
        ("POST", "/api/desired", "{\"frames\": -1}", StatusCode::UNPROCESSABLE_ENTITY, Some("frames")),
        ("POST", "/api/noise-map", "{\"frames\": 1}", StatusCode::UNPROCESSABLE_ENTITY, Some("frames")),
        // The simulated lab has an infinite depth of field: nothing for the defocus term to see.
        ("POST", "/api/runs", "{\"defocus\": true}", StatusCode::UNPROCESSABLE_ENTITY, Some("defocus")),
        ("GET", "/api/runs/12345", "", StatusCode::NOT_FOUND, None),
        ("GET", "/api/runs/abc", "", StatusCode::NOT_FOUND, None),
        ("POST", "/api/runs/777/stop", "", StatusCode::NOT_FOUND, None),
        ("GET", "/api/runs/1/telemetry.xml", "", StatusCode::NOT_FOUND, None),
        ("GET", "/api/runs?limit=0", "", StatusCode::UNPROCESSABLE_ENTITY, Some("limit")),
        ("GET", "/api/runs?limit=x", "", StatusCode::BAD_REQUEST, None),
        ("GET", "/api/images/secret.png", "", StatusCode::NOT_FOUND, None),
        ("GET", "/api/nowhere", "", StatusCode::NOT_FOUND, None),
        ("DELETE", "/api/state", "", StatusCode::METHOD_NOT_ALLOWED, None),
    ];
    for (m, uri, body, status, field) in cases {
        let (s, v) = call(&app, m, uri, Some(body), None).await;
        assert_eq!(s, *status, "{m} {uri} {body}: {v}");
        assert_error(&v, *field);
    }
    // A body over the limit.
    let huge = format!("{{\"frames\": 1, \"pad\": \"{}\"}}", "x".repeat(200_000));
    let (s, v) = call(&app, "POST", "/api/desired", Some(&huge), None).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE);
    assert_error(&v, None);
    // Still serving.
    assert_eq!(call(&app, "GET", "/api/health", None, None).await.0, StatusCode::OK);
}

/// Every route of the OpenAPI table is routed, and the document is OpenAPI 3 with schemas.
#[tokio::test]
async fn openapi_describes_every_route() {
    let d = common::TempDir::new("router-openapi");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (s, doc) = call(&app, "GET", "/api/openapi.json", None, None).await;
    assert_eq!(s, StatusCode::OK);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    for r in ROUTES {
        let (method, path, body) = (&r.method, &r.path, &r.body);
        let uri = path.replace("{id}", "1").replace("{name}", "desired.png").replace("{file}", "telemetry.json");
        assert!(doc["paths"][path][method].is_object(), "{method} {path} missing from the document");
        if let Some(b) = body {
            assert!(doc["components"]["schemas"][b].is_object(), "schema {b}");
        }
        let success = &doc["paths"][path][method]["responses"][r.ok.to_string()];
        if let Reply::Json(name) = r.reply {
            assert!(doc["components"]["schemas"][name].is_object(), "reply schema {name}");
            assert_eq!(
                success["content"]["application/json"]["schema"]["$ref"],
                format!("#/components/schemas/{name}")
            );
        }
        // A link names an operation of the document, and a parameter that operation takes.
        for (link, l) in success["links"].as_object().into_iter().flatten() {
            let target = ROUTES.iter().find(|t| t.operation == l["operationId"]).unwrap_or_else(|| panic!("{link}"));
            for p in l["parameters"].as_object().into_iter().flat_map(|ps| ps.keys()) {
                assert!(target.path.contains(&format!("{{{p}}}")), "link {link}: {} has no {p}", target.path);
            }
        }
        if *path == "/api/ws" {
            continue; // an upgrade, checked end to end
        }
        let (s, v) = call(&app, &method.to_uppercase(), &uri, Some("{}"), None).await;
        assert_ne!(s, StatusCode::METHOD_NOT_ALLOWED, "{method} {path}");
        let unrouted = v["error"].as_str().is_some_and(|e| e.starts_with("no such route"));
        assert!(!unrouted, "{method} {path} is in the table but not routed");
    }
    assert_eq!(doc["components"]["schemas"]["MoveRequest"]["additionalProperties"], false);
    let mut ops: Vec<&str> = ROUTES.iter().map(|r| r.operation).collect();
    ops.sort_unstable();
    ops.dedup();
    assert_eq!(ops.len(), ROUTES.len(), "operation ids are unique");
}

#[tokio::test]
async fn auth_on_guards_every_api_route_but_health() {
    let d = common::TempDir::new("router-auth");
    let token = "correct-horse-battery-staple";
    let (app, _lab) = common::app("fast.toml", &format!("[auth]\ntoken = \"{token}\"\n"), d.path());
    assert_eq!(call(&app, "GET", "/api/health", None, None).await.0, StatusCode::OK);
    let (s, v) = call(&app, "GET", "/api/state", None, None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert_error(&v, None);
    assert_eq!(
        call(&app, "GET", "/api/state", None, Some("wrong-token-of-some-length")).await.0,
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(call(&app, "POST", "/api/stage/halt", None, None).await.0, StatusCode::UNAUTHORIZED);
    assert_eq!(call(&app, "GET", "/api/state", None, Some(token)).await.0, StatusCode::OK);
    // The WebSocket takes the token as a query parameter (the upgrade itself fails here: no
    // upgradable connection in a oneshot, but not for want of a token).
    assert_eq!(call(&app, "GET", "/api/ws?token=nope", None, None).await.0, StatusCode::UNAUTHORIZED);
    assert_ne!(call(&app, "GET", &format!("/api/ws?token={token}"), None, None).await.0, StatusCode::UNAUTHORIZED);
    // Elsewhere only the header counts.
    assert_eq!(call(&app, "GET", &format!("/api/runs?token={token}"), None, None).await.0, StatusCode::UNAUTHORIZED);
}

#[test]
fn listening_beyond_loopback_without_a_token_refuses_to_start() {
    let sf = photoservo::config::ServeFile::parse("listen = \"0.0.0.0:8080\"\n").unwrap();
    let e = sf.resolve(std::path::Path::new("."), None).unwrap_err();
    assert_eq!(e.field, "listen");
    assert!(e.message.contains("token"), "{e}");
    let sf = photoservo::config::ServeFile::parse("listen = \"0.0.0.0:8080\"\n").unwrap();
    assert!(sf.resolve(std::path::Path::new("."), Some("a-token-long-enough-1234".into())).is_ok());
    assert_eq!(photoservo::config::ServeFile::parse("[auth]\ntoken = 5\n").unwrap_err().field, "auth.token");
}

/// Two runs requested at once: exactly one is created; the other is told a run is active.
#[tokio::test]
async fn two_runs_at_once_exactly_one_201() {
    let d = common::TempDir::new("router-race");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    assert_eq!(call(&app, "POST", "/api/desired", None, None).await.0, StatusCode::CREATED);
    assert_eq!(call(&app, "POST", "/api/stage/move", Some(common::FIG5), None).await.0, StatusCode::OK);
    let a = call(&app, "POST", "/api/runs", Some("{\"max_iterations\": 200}"), None);
    let b = call(&app, "POST", "/api/runs", Some("{\"max_iterations\": 200}"), None);
    let ((sa, va), (sb, vb)) = tokio::join!(a, b);
    let created = [sa, sb].iter().filter(|s| **s == StatusCode::CREATED).count();
    assert_eq!(created, 1, "{sa} {va} / {sb} {vb}");
    let other = if sa == StatusCode::CREATED { (sb, vb) } else { (sa, va) };
    assert_eq!(other.0, StatusCode::CONFLICT, "{}", other.1);
    assert_error(&other.1, None);
}

/// `POST /api/calibrate` on the simulated lab, whose truth is the default bench (3°, 1°, 20 µm,
/// 50 mm): the fit finds it, becomes the state's calibration, and runs still start; a box past
/// the travel is 422 naming `box_um`, a bad field 422 naming it; both the calibration and the
/// failure are kept in the run records.
#[tokio::test]
async fn calibrate_answers_the_fit_and_the_state_shows_it() {
    let d = common::TempDir::new("router-cal");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (s, v) = call(&app, "POST", "/api/calibrate", Some("{\"frames\": 2}"), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert!((v["camera"]["rotation_deg"].as_f64().unwrap() - 3.0).abs() < 0.2, "{v}");
    assert!((v["camera"]["pixel_um"].as_f64().unwrap() / 20.0 - 1.0).abs() < 0.01, "{v}");
    assert!(v["toml"].as_str().unwrap().contains("[lab.believed.camera]"), "{v}");
    assert_eq!(v["applied"], true);
    let (_, st) = call(&app, "GET", "/api/state", None, None).await;
    assert_eq!(st["calibration"]["camera"], v["camera"], "{st}");
    for (body, field) in
        [("{\"box_um\": 0}", "box_um"), ("{\"frames\": 65}", "frames"), ("{\"box_deg\": 6}", "box_deg")]
    {
        let (s, e) = call(&app, "POST", "/api/calibrate", Some(body), None).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {e}");
        assert_error(&e, Some(field));
    }
    let (s, _) = call(&app, "POST", "/api/stage/move", Some("{\"x_um\": 5990}"), None).await;
    assert_eq!(s, StatusCode::OK);
    let (s, e) = call(&app, "POST", "/api/calibrate", Some("{\"frames\": 1}"), None).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert_error(&e, Some("box_um"));
    // Both are kept like runs: the calibration with its result and start images, the failure
    // with its reason.
    let (_, list) = call(&app, "GET", "/api/runs", None, None).await;
    let runs = list["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2, "{list}");
    assert_eq!(
        (runs[0]["method"].as_str(), runs[0]["state"].as_str()),
        (Some("calibration"), Some("failed")),
        "{list}"
    );
    assert!(runs[0]["detail"].as_str().unwrap().contains("+x"), "{list}");
    let id = v["record"].as_i64().expect("the response names its record");
    assert_eq!(runs[1]["id"].as_i64(), Some(id));
    let (_, rec) = call(&app, "GET", &format!("/api/runs/{id}"), None, None).await;
    assert_eq!(rec["state"], "calibrated", "{rec}");
    assert_eq!(rec["result"]["camera"], v["camera"], "{rec}");
    // Its settings read back as the calibration's moves, not as servo settings.
    assert_eq!(
        rec["params"],
        serde_json::json!({"box_um": null, "box_deg": null, "frames": 2, "flat_field": null, "flat_step_px": null}),
        "{rec}"
    );
    for img in ["initial.png", "final.png"] {
        let req = Request::builder().uri(format!("/api/runs/{id}/images/{img}")).body(Body::empty()).unwrap();
        let resp = app.clone().oneshot(req).await.unwrap();
        assert_eq!(resp.status(), StatusCode::OK, "{img}");
    }
    let (s, _) = call(&app, "POST", "/api/desired", Some("{}"), None).await;
    assert_eq!(s, StatusCode::CREATED);
}

/// A calibration says how far it is while it moves (the state's `busy`: its record, moves done
/// of planned, never going back; tests/calibration.rs counts the steps themselves), says what it replaced (`before`: the configured camera), and
/// `POST /api/calibration/revert` puts exactly that belief back: its `configured` is the fit's
/// `before`, and the state's calibration is no longer applied.
#[tokio::test]
async fn a_calibration_shows_its_progress_and_can_be_reverted() {
    let d = common::TempDir::new("router-cal-progress");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let cal = {
        let app = app.clone();
        tokio::spawn(async move { call(&app, "POST", "/api/calibrate", Some("{\"frames\": 2}"), None).await })
    };
    let mut seen: Vec<(i64, u64, u64)> = Vec::new();
    while !cal.is_finished() {
        let (_, st) = call(&app, "GET", "/api/state", None, None).await;
        if let Some(b) = st.get("busy").filter(|b| !b.is_null()) {
            assert_eq!(b["kind"], "calibration", "{st}");
            let entry = (b["id"].as_i64().unwrap(), b["done"].as_u64().unwrap(), b["total"].as_u64().unwrap());
            if seen.last() != Some(&entry) {
                seen.push(entry);
            }
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    let (s, v) = cal.await.unwrap();
    assert_eq!(s, StatusCode::OK, "{v}");
    let record = v["record"].as_i64().unwrap();
    assert!(!seen.is_empty(), "the progress was published");
    assert!(seen.iter().all(|&(id, done, total)| id == record && done <= total && total >= 6), "{seen:?}");
    assert!(seen.windows(2).all(|w| w[0].1 <= w[1].1), "never backwards: {seen:?}");
    let (_, st) = call(&app, "GET", "/api/state", None, None).await;
    assert!(st.get("busy").is_none_or(|b| b.is_null()), "cleared at the end: {st}");
    // What it replaced: the configured camera, with its defaults (3°, 1°, 20 µm, 50 mm).
    assert_eq!(v["before"]["camera"]["pixel_um"], 20.0, "{v}");
    assert_eq!(v["before"]["camera"]["working_distance_mm"], 50.0, "{v}");
    let (s, r) = call(&app, "POST", "/api/calibration/revert", None, None).await;
    assert_eq!(s, StatusCode::OK, "{r}");
    assert_eq!(r["configured"], v["before"], "the belief put back is the one replaced");
    let (_, st) = call(&app, "GET", "/api/state", None, None).await;
    assert_eq!(st["calibration"]["applied"], false, "{st}");
    assert_eq!(st["calibration"]["reverted"], true, "{st}");
}

/// A converged run's record says whether its end agrees with its bound (`end_check`): made over
/// its last fine iterations and its fine frames one by one (two squared ratios at least: two
/// innovations, or one and a fine image's frames), a verdict, a ratio per observable axis, in
/// words; the verdict is what the ratios say (optimistic exactly when one exceeds 2), and none is
/// far off (an honest axis passes 2 by chance in about 0.3 % of runs at 4 degrees of freedom, so
/// one run's verdict is no test of the calibration: `scenario_cli.rs` checks that over 30 trials).
#[tokio::test]
async fn a_run_checks_its_end_against_its_bound() {
    let d = common::TempDir::new("router-end-check");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    assert_eq!(call(&app, "POST", "/api/desired", Some(r#"{"frames": 2}"#), None).await.0, StatusCode::CREATED);
    call(&app, "POST", "/api/stage/move", Some(r#"{"x_um": 30, "rz_deg": 0.2}"#), None).await;
    let (s, v) = call(&app, "POST", "/api/runs", Some("{}"), None).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let id = v["id"].as_i64().unwrap();
    let t = std::time::Instant::now();
    let run = loop {
        let (_, r) = call(&app, "GET", &format!("/api/runs/{id}"), None, None).await;
        if r["state"] != "running" {
            break r;
        }
        assert!(t.elapsed().as_secs() < 120, "{r}");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    };
    assert_eq!(run["state"], "converged", "{run}");
    let c = &run["end_check"];
    let (n, frames) = (c["iterations"].as_u64().unwrap(), c["frames"].as_u64().unwrap());
    assert!(n >= 3 || (n >= 1 && frames >= 3), "{run}");
    if frames > 0 {
        assert!(c["detail"].as_str().unwrap().contains(&format!("{frames} fine frames one by one")), "{run}");
    }
    let ratios: Vec<f64> =
        ["x", "y", "z", "rx", "ry", "rz"].iter().map(|a| c["spread_over_expected"][a].as_f64().unwrap()).collect();
    let optimistic = ratios.iter().any(|r| *r > 2.0);
    assert_eq!(c["verdict"], if optimistic { "optimistic" } else { "consistent" }, "{run}");
    assert!(
        c["detail"].as_str().unwrap().starts_with(if optimistic { "the bound looks optimistic" } else { "consistent" }),
        "{run}"
    );
    assert!(ratios.iter().all(|r| (0.0..4.0).contains(r)), "{run}");
}

/// Quadrature of the parts, per axis of a `BoundUmDeg`.
fn quadrature(parts: &[&Value], axis: &str) -> f64 {
    parts.iter().map(|p| p[axis].as_f64().unwrap().powi(2)).sum::<f64>().sqrt()
}

/// A capture says its bound's parts and how many desired frames reach an accuracy: the number it
/// names, captured, brings the desired image's part within the accuracy and one frame fewer does
/// not (a round trip through the server's own bound, not a second formula); an accuracy below
/// the 8-bit floor of the noise's dithering is out of reach (a closed form); without an accuracy
/// it names the frames that bring that part within the repeatability; an accuracy of 0 is
/// refused naming the axis. A run's record carries the parts of the bound it was held to, which
/// add up to that bound in quadrature.
#[tokio::test]
async fn a_capture_says_the_frames_an_accuracy_needs_and_a_run_records_its_bound_parts() {
    let d = common::TempDir::new("router-parts");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    let (s, v) = call(&app, "POST", "/api/desired", Some(r#"{"accuracy": {"x_um": 0}}"#), None).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_error(&v, Some("accuracy.x_um"));
    let (s, v) = call(&app, "POST", "/api/desired", Some(r#"{"frames": 1}"#), None).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let one = v["bound_parts"]["desired"]["x_um"].as_f64().unwrap();
    let need = &v["frames_needed"];
    assert_eq!(need["asked"], false, "{v}");
    assert_eq!(need["accuracy"], v["bound_parts"]["repeatability"], "{v}");
    // σ = 0.5 grey levels dithers the 8-bit rounding over at most 1 + 4σ² = 2 frames, so the
    // part cannot fall below √((1/12)/2 / (0.25 + 1/12)) = 0.354 of one frame's: a third is
    // out of reach, 1/2.1 is not (8 frames; 7 fall 1 % short: margins above the few 10⁻⁴ by
    // which each new capture's own noise moves the part).
    let ask = |a: f64| format!(r#"{{"frames": 1, "accuracy": {{"x_um": {a}}}}}"#);
    let (_, v) = call(&app, "POST", "/api/desired", Some(&ask(one / 3.0)), None).await;
    assert!(v["frames_needed"]["frames"].is_null(), "{v}");
    let accuracy = one / 2.1;
    let (_, v) = call(&app, "POST", "/api/desired", Some(&ask(accuracy)), None).await;
    assert_eq!(v["frames_needed"]["asked"], true, "{v}");
    let n = v["frames_needed"]["frames"].as_u64().expect("reachable");
    assert!(n > 1, "{v}");
    for (frames, within) in [(n, true), (n - 1, false)] {
        let (s, v) = call(&app, "POST", "/api/desired", Some(&format!(r#"{{"frames": {frames}}}"#)), None).await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
        let part = v["bound_parts"]["desired"]["x_um"].as_f64().unwrap();
        assert_eq!(part <= accuracy, within, "{frames} frames: part {part} against {accuracy}");
    }
    call(&app, "POST", "/api/stage/move", Some(r#"{"x_um": 20}"#), None).await;
    let (s, v) = call(&app, "POST", "/api/runs", Some("{}"), None).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let (_, run) = call(&app, "GET", &format!("/api/runs/{}", v["id"]), None, None).await;
    let p = &run["bound_parts"];
    for axis in ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"] {
        let total = quadrature(&[&p["desired"], &p["current"], &p["stage"]], axis);
        let bound = run["precision_bound"][axis].as_f64().unwrap();
        assert!((total - bound).abs() <= 1e-9 * bound, "{axis}: parts {total} against bound {bound}");
        let rep = quadrature(&[&p["current"], &p["stage"]], axis);
        assert!((rep - p["repeatability"][axis].as_f64().unwrap()).abs() <= 1e-9 * rep, "{axis}");
    }
    call(&app, "POST", "/api/halt", None, None).await;
}

/// `GET /api/runs?method=&state=&since=&until=`: each filter keeps exactly the runs it names
/// (checked against the unfiltered list), and a bad time or state is refused naming it.
#[tokio::test]
async fn the_history_filters_by_method_outcome_and_time() {
    let d = common::TempDir::new("router-filter");
    let (app, _lab) = common::app("fast.toml", "", d.path());
    assert_eq!(call(&app, "POST", "/api/desired", Some(r#"{"frames": 2}"#), None).await.0, StatusCode::CREATED);
    let mut ids = Vec::new();
    for body in [r#"{}"#, r#"{"method": "seed", "max_iterations": 1}"#, r#"{"max_iterations": 1}"#] {
        call(&app, "POST", "/api/stage/move", Some(r#"{"x_um": 20, "relative": true}"#), None).await;
        let (s, v) = call(&app, "POST", "/api/runs", Some(body), None).await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
        let id = v["id"].as_i64().unwrap();
        let t = std::time::Instant::now();
        while call(&app, "GET", &format!("/api/runs/{id}"), None, None).await.1["state"] == "running" {
            assert!(t.elapsed().as_secs() < 60);
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        ids.push(id);
    }
    let all = call(&app, "GET", "/api/runs", None, None).await.1["runs"].as_array().unwrap().clone();
    assert_eq!(all.len(), 3);
    let want = |f: &dyn Fn(&Value) -> bool| -> Vec<i64> {
        all.iter().filter(|r| f(r)).map(|r| r["id"].as_i64().unwrap()).collect()
    };
    let got = |q: String| {
        let app = app.clone();
        async move {
            let (s, v) = call(&app, "GET", &format!("/api/runs?{q}"), None, None).await;
            assert_eq!(s, StatusCode::OK, "{q}: {v}");
            v["runs"].as_array().unwrap().iter().map(|r| r["id"].as_i64().unwrap()).collect::<Vec<_>>()
        }
    };
    assert_eq!(got("method=seed".into()).await, want(&|r| r["method"] == "seed"));
    assert_eq!(got("method=seed".into()).await, vec![ids[1]]);
    assert_eq!(got("state=max_iterations".into()).await, want(&|r| r["state"] == "max_iterations"));
    assert_eq!(got("state=max_iterations&method=default".into()).await, vec![ids[2]]);
    let t1 = all.iter().find(|r| r["id"] == ids[1]).unwrap()["created_at"].as_f64().unwrap();
    assert_eq!(got(format!("since={t1}")).await, want(&|r| r["created_at"].as_f64().unwrap() >= t1));
    assert_eq!(got(format!("until={t1}")).await, vec![ids[0]]);
    assert_eq!(got("method=visp".into()).await, Vec::<i64>::new());
    let (s, v) = call(&app, "GET", "/api/runs?since=-1", None, None).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_error(&v, Some("since"));
    assert_eq!(call(&app, "GET", "/api/runs?until=soon", None, None).await.0, StatusCode::BAD_REQUEST);
    // A word that is no run state is refused by name (a typo does not read as "no such runs").
    let (s, v) = call(&app, "GET", "/api/runs?state=convergd", None, None).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_error(&v, Some("state"));
    assert!(v["error"].as_str().unwrap().contains("max_iterations"), "the message lists the states: {v}");
    // So is a word that is no record's method; the empty word filters nothing.
    let (s, v) = call(&app, "GET", "/api/runs?method=vsip", None, None).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_error(&v, Some("method"));
    assert!(v["error"].as_str().unwrap().contains("calibration"), "the message lists the methods: {v}");
    assert_eq!(got("method=&state=".into()).await, want(&|_| true));
}
