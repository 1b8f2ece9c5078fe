//! Named targets and plans over HTTP and the WebSocket, against the binary: targets survive a
//! restart and kill -9 (their image byte for byte, and a run to one converges); a 3-target,
//! 5-pass plan records every visit and its summary's repeatability is the spread of the runs'
//! own final poses (recomputed here from the run records); a stop or a halt mid-plan leaves the
//! stage stopped in its travel and the plan `stopped`; bad plans get 422 naming the field.

mod common;
use common::{Server, TempDir, http_bytes, json, wait_stopped};
use futures_util::StreamExt;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

fn config(name: &str) -> std::path::PathBuf {
    common::root().join("tests/configs").join(name)
}

async fn post(addr: SocketAddr, path: &str, body: Value) -> (u16, Value) {
    json(addr, "POST", path, Some(&body.to_string())).await
}

async fn move_to(addr: SocketAddr, pose: Value) {
    let (s, v) = post(addr, "/api/stage/move", pose).await;
    assert_eq!(s, 200, "{v}");
    wait_stopped(addr).await;
}

async fn store_target(addr: SocketAddr, name: &str) -> Value {
    let (s, v) = post(addr, "/api/targets", json!({"name": name, "frames": 2})).await;
    assert_eq!(s, 201, "{v}");
    v
}

/// Polls a record until its state is no longer `running` (at most `secs`).
async fn until_ended(addr: SocketAddr, path: &str, secs: u64) -> Value {
    let t = Instant::now();
    loop {
        let (s, v) = json(addr, "GET", path, None).await;
        assert_eq!(s, 200, "{path}: {v}");
        let state = if v["progress"].is_object() { &v["progress"]["state"] } else { &v["state"] };
        if state != "running" {
            return v;
        }
        assert!(t.elapsed() < Duration::from_secs(secs), "{path} still running: {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

const AXES: [&str; 6] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];

#[tokio::test]
async fn targets_survive_a_restart_and_kill_9_and_a_run_to_one_converges() {
    let d = TempDir::new("targets-persist");
    let mut srv = Server::start(&config("fast.toml"), d.path(), &[]);
    let a = store_target(srv.addr, "site-a").await;
    move_to(srv.addr, json!({"x_um": 40, "rz_deg": 0.3})).await;
    let b = store_target(srv.addr, "site-b").await;
    assert!((b["pose"]["x_um"].as_f64().unwrap() - 40.0).abs() < 0.01, "{b}");
    let (s, v) = post(srv.addr, "/api/targets", json!({"name": "site-a", "frames": 2})).await;
    assert_eq!(s, 409, "a taken name is refused without replace: {v}");
    let (_, list) = json(srv.addr, "GET", "/api/targets", None).await;
    let (_, png) = http_bytes(srv.addr, "GET", "/api/targets/site-a/image.png", None, None).await;
    assert_eq!(&png[1..4], b"PNG");
    assert_eq!(list["targets"].as_array().unwrap().len(), 2, "{list}");
    assert_eq!(list["targets"][0], a, "GET lists what POST answered");

    // A clean restart, then kill -9: the same targets, the same image bytes.
    srv.sigterm();
    let mut srv = Server::start(&config("fast.toml"), d.path(), &[]);
    assert_eq!(json(srv.addr, "GET", "/api/targets", None).await.1, list);
    // kill -9 in the middle of a plan (its dwell): the plan is `interrupted` at the next start.
    let (s, v) = post(srv.addr, "/api/plans", json!({"steps": [{"target": "site-a", "dwell_s": 600}]})).await;
    assert_eq!(s, 201, "{v}");
    let plan = format!("/api/plans/{}", v["id"]);
    let t = Instant::now();
    while json(srv.addr, "GET", &plan, None).await.1["progress"]["done"] != 1 {
        assert!(t.elapsed() < Duration::from_secs(60), "the plan's visit did not end");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    srv.kill9();
    let srv = Server::start(&config("fast.toml"), d.path(), &[]);
    assert_eq!(json(srv.addr, "GET", "/api/targets", None).await.1, list);
    let rec = json(srv.addr, "GET", &plan, None).await.1;
    assert_eq!(
        (rec["progress"]["state"].as_str(), rec["runs"].as_array().map(|r| r.len())),
        (Some("interrupted"), Some(1)),
        "{rec}"
    );
    assert_eq!(http_bytes(srv.addr, "GET", "/api/targets/site-a/image.png", None, None).await.1, png);
    assert_eq!(json(srv.addr, "GET", "/api/targets/site-b", None).await.1, b);

    // A run to a stored target with no desired image in memory: from site-b's pose to site-a.
    let (s, st) = json(srv.addr, "GET", "/api/state", None).await;
    assert!(s == 200 && st["desired"].is_null(), "{st}");
    move_to(srv.addr, json!({"x_um": 40, "rz_deg": 0.3})).await;
    let (s, v) = post(srv.addr, "/api/runs", json!({"target": "site-a"})).await;
    assert_eq!(s, 201, "{v}");
    let run = until_ended(srv.addr, &format!("/api/runs/{}", v["id"]), 120).await;
    assert_eq!((run["state"].as_str(), run["target"].as_str()), (Some("converged"), Some("site-a")), "{run}");
    assert_eq!(run["desired_pose"], a["pose"], "the run's goal is the target's pose");
    for (k, tol) in [("x_um", 0.5), ("y_um", 0.5), ("rz_deg", 0.005)] {
        assert!(run["final_error"][k].as_f64().unwrap().abs() < tol, "{k}: {run}");
        let (p, e, g) = (&run["final_pose"][k], &run["final_error"][k], &a["pose"][k]);
        assert!((p.as_f64().unwrap() - e.as_f64().unwrap() - g.as_f64().unwrap()).abs() < 1e-6, "{k}: {run}");
    }
    // Deleting: gone from the list, 404 after.
    let (s, _) = json(srv.addr, "DELETE", "/api/targets/site-b", None).await;
    assert_eq!(s, 200);
    assert_eq!(json(srv.addr, "DELETE", "/api/targets/site-b", None).await.0, 404);
    assert_eq!(json(srv.addr, "GET", "/api/targets", None).await.1["targets"].as_array().unwrap().len(), 1);
}

#[tokio::test]
async fn a_three_target_five_pass_plan_records_every_visit_and_its_repeatability() {
    let d = TempDir::new("plans-repeat");
    let srv = Server::start(&config("fast.toml"), d.path(), &[]);
    let addr = srv.addr;
    let poses = [
        json!({"x_um": 0, "y_um": 0, "z_um": 0, "rx_deg": 0, "ry_deg": 0, "rz_deg": 0}),
        json!({"x_um": 30, "y_um": 0, "z_um": 0, "rx_deg": 0, "ry_deg": 0, "rz_deg": 0.2}),
        json!({"x_um": 0, "y_um": -30, "z_um": 20, "rx_deg": 0, "ry_deg": 0, "rz_deg": 0}),
    ];
    for (name, pose) in ["a", "b", "c"].iter().zip(&poses) {
        move_to(addr, pose.clone()).await;
        store_target(addr, name).await;
    }
    let (mut w, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/ws")).await.unwrap();
    let plan = json!({"name": "repeatability", "steps": [{"target": "a"}, {"target": "b"}, {"target": "c", "dwell_s": 0.1}],
                      "repeat": 5, "on_failure": "continue"});
    let (s, v) = post(addr, "/api/plans", plan).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    // The stream: progress after every step, `done` counting up to 15, then the end.
    let (mut done_seen, mut end) = (Vec::new(), None);
    let deadline = Instant::now() + Duration::from_secs(600);
    while end.is_none() {
        let left = deadline.checked_duration_since(Instant::now()).expect("the plan ends within 10 minutes");
        let Ok(Some(Ok(m))) = tokio::time::timeout(left, w.next()).await else { panic!("the stream ended") };
        let Message::Text(t) = m else { continue };
        let m: Value = serde_json::from_str(t.as_str()).unwrap();
        if m["type"] == "plan" && m["id"] == id {
            done_seen.push(m["done"].as_u64().unwrap());
            if m["state"] != "running" {
                end = Some(m);
            }
        }
    }
    let end = end.unwrap();
    assert_eq!(
        (end["state"].as_str(), end["done"].as_u64(), end["total"].as_u64()),
        (Some("completed"), Some(15), Some(15)),
        "{end}"
    );
    assert!(done_seen.windows(2).all(|p| p[1] >= p[0]) && done_seen.contains(&15), "{done_seen:?}");
    let rec = json(addr, "GET", &format!("/api/plans/{id}"), None).await.1;
    assert_eq!(rec["progress"]["state"], "completed", "{rec}");
    let runs: Vec<i64> = rec["runs"].as_array().unwrap().iter().map(|r| r.as_i64().unwrap()).collect();
    assert_eq!(runs.len(), 15, "one run per visit: {rec}");
    // Recompute the repeatability from the run records themselves.
    let mut finals: std::collections::BTreeMap<String, Vec<[f64; 6]>> = Default::default();
    for (k, rid) in runs.iter().enumerate() {
        let r = json(addr, "GET", &format!("/api/runs/{rid}"), None).await.1;
        let target = ["a", "b", "c"][k % 3];
        assert_eq!((r["plan_id"].as_i64(), r["target"].as_str()), (Some(id), Some(target)), "{r}");
        assert_eq!(
            (r["plan_pass"].as_u64(), r["plan_step"].as_u64()),
            (Some(k as u64 / 3 + 1), Some(k as u64 % 3 + 1))
        );
        let goal = json(addr, "GET", &format!("/api/targets/{target}"), None).await.1;
        assert_eq!(r["desired_pose"], goal["pose"], "visit {k} servoed to its target's pose");
        let want = poses[k % 3][AXES[0]].as_f64().unwrap();
        assert!((goal["pose"]["x_um"].as_f64().unwrap() - want).abs() < 0.01, "{goal}");
        assert_eq!(r["state"], "converged", "{r}");
        finals.entry(target.into()).or_default().push(AXES.map(|a| r["final_pose"][a].as_f64().unwrap()));
    }
    let sum = json(addr, "GET", &format!("/api/plans/{id}/summary"), None).await.1;
    assert_eq!(sum["targets"].as_array().unwrap().len(), 3, "{sum}");
    for t in sum["targets"].as_array().unwrap() {
        let p = &finals[t["target"].as_str().unwrap()];
        assert_eq!((t["visits"].as_array().unwrap().len(), t["converged"].as_u64()), (5, Some(5)));
        for (a, axis) in AXES.iter().enumerate() {
            let mean = p.iter().map(|q| q[a]).sum::<f64>() / 5.0;
            let std = (p.iter().map(|q| (q[a] - mean).powi(2)).sum::<f64>() / 4.0).sqrt();
            let range =
                p.iter().map(|q| q[a]).fold(f64::MIN, f64::max) - p.iter().map(|q| q[a]).fold(f64::MAX, f64::min);
            let (gs, gr) =
                (t["repeatability_std"][axis].as_f64().unwrap(), t["repeatability_range"][axis].as_f64().unwrap());
            assert!((gs - std).abs() <= 1e-9 * (1.0 + std), "{axis}: {gs} vs {std}");
            assert!((gr - range).abs() <= 1e-9 * (1.0 + range), "{axis}: {gr} vs {range}");
        }
        // Repositioning in the simulated lab is sub-micrometre.
        assert!(t["repeatability_std"]["x_um"].as_f64().unwrap() < 1.0, "{t}");
        // The bound's parts are the first converged visit's, as its record has them.
        let first = t["visits"][0]["run_id"].as_i64().unwrap();
        let r = json(addr, "GET", &format!("/api/runs/{first}"), None).await.1;
        assert!(t["bound_parts"]["repeatability"]["x_um"].as_f64().is_some(), "{t}");
        assert_eq!(t["bound_parts"], r["bound_parts"], "{t}");
    }
    let (s, csv) = common::http(addr, "GET", &format!("/api/plans/{id}/summary.csv"), None, None).await;
    assert_eq!((s, csv.lines().count()), (200, 16), "a header and one row per visit:\n{csv}");
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("target,run_id,pass,step,state,iterations,duration_s,final_error_x_um"), "{header}");
    assert!(header.ends_with("bound_repeatability_rz_deg,bound_desired_x_um,bound_desired_y_um,bound_desired_z_um,bound_desired_rx_deg,bound_desired_ry_deg,bound_desired_rz_deg"), "{header}");
    assert!(csv.lines().skip(1).all(|l| l.split(',').count() == header.split(',').count()), "{csv}");
}

/// Starts a long plan between two targets on the slow lab; returns its id once a run is going.
async fn long_plan(addr: SocketAddr) -> i64 {
    let (s, v) = post(addr, "/api/plans", json!({"steps": [{"target": "a"}, {"target": "b"}], "repeat": 50})).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    let t = Instant::now();
    loop {
        let st = json(addr, "GET", "/api/state", None).await.1;
        if st["run"]["plan_id"].as_i64() == Some(id) && st["run"]["iteration"].as_u64().unwrap_or(0) >= 1 {
            return id;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "no run of plan {id} started: {st}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn assert_stopped_in_travel(addr: SocketAddr) {
    let st = wait_stopped(addr).await;
    assert!(st["run"].is_null() && st["plan"].is_null(), "{st}");
    for a in AXES {
        let (p, lo, hi) = (&st["pose"][a], &st["limits"]["min"][a], &st["limits"]["max"][a]);
        assert!(
            p.as_f64().unwrap() >= lo.as_f64().unwrap() && p.as_f64().unwrap() <= hi.as_f64().unwrap(),
            "{a}: {st}"
        );
    }
}

#[tokio::test]
async fn a_stop_or_a_halt_mid_plan_leaves_the_stage_stopped_and_the_plan_stopped() {
    let d = TempDir::new("plans-stop");
    let srv = Server::start(&config("slow.toml"), d.path(), &[]);
    let addr = srv.addr;
    store_target(addr, "a").await;
    move_to(addr, json!({"x_um": 20})).await;
    store_target(addr, "b").await;
    move_to(addr, json!({"x_um": 60})).await;
    store_target(addr, "c").await;
    let id = long_plan(addr).await;
    // While the plan runs: a target it visits is not deleted, another one is; nothing else runs.
    let (s, v) = json(addr, "DELETE", "/api/targets/a", None).await;
    assert_eq!(s, 409, "{v}");
    assert!(v["error"].as_str().unwrap().contains(&format!("plan {id} visits target")), "{v}");
    assert_eq!(json(addr, "DELETE", "/api/targets/c", None).await.0, 200);
    assert_eq!(post(addr, "/api/runs", json!({"target": "b"})).await.0, 409);
    assert_eq!(post(addr, "/api/targets", json!({"name": "d"})).await.0, 409);
    let (s, v) = post(addr, &format!("/api/plans/{id}/stop"), json!({})).await;
    assert_eq!(s, 200, "{v}");
    let rec = until_ended(addr, &format!("/api/plans/{id}"), 60).await;
    assert_eq!(
        (rec["progress"]["state"].as_str(), rec["progress"]["detail"].as_str()),
        (Some("stopped"), Some("stopped by the operator")),
        "{rec}"
    );
    let last = rec["runs"].as_array().unwrap().last().unwrap().as_i64().unwrap();
    let run = json(addr, "GET", &format!("/api/runs/{last}"), None).await.1;
    assert!(
        run["state"] != "running" && run["iterations"].as_u64().unwrap() >= 1,
        "the stopped run keeps its record: {run}"
    );
    assert!(rec["ended_at"].is_number(), "{rec}");
    assert_stopped_in_travel(addr).await;
    assert_eq!(post(addr, &format!("/api/plans/{id}/stop"), json!({})).await.0, 409, "no longer active");

    // A halt ends the next plan at once.
    let id = long_plan(addr).await;
    assert_eq!(post(addr, "/api/stage/halt", json!({})).await.0, 200);
    let rec = until_ended(addr, &format!("/api/plans/{id}"), 60).await;
    assert_eq!(
        (rec["progress"]["state"].as_str(), rec["progress"]["detail"].as_str()),
        (Some("stopped"), Some("halted by the operator")),
        "{rec}"
    );
    assert_stopped_in_travel(addr).await;
    let (_, state) = json(addr, "GET", "/api/state", None).await;
    assert_eq!(state["last_plan"]["id"].as_i64(), Some(id), "{state}");
}

fn router(data: &std::path::Path) -> (axum::Router, photoservo::server::Lab) {
    let lab = common::lab("fast.toml", "", data);
    (photoservo::server::router(lab.state.clone()), lab)
}

async fn call(app: &axum::Router, method: &str, path: &str, body: Value) -> (u16, Value) {
    common::call(app, method, path, &body.to_string()).await
}

#[tokio::test]
async fn bad_plans_and_targets_get_422_naming_the_field() {
    let d = TempDir::new("plans-bad");
    let (app, _lab) = router(d.path());
    assert_eq!(call(&app, "POST", "/api/targets", json!({"name": "a", "frames": 2})).await.0, 201);
    let a = || json!({"target": "a"});
    for (body, field) in [
        (json!({"steps": [a(), {"target": "nowhere"}]}), "steps[1].target"),
        (json!({"steps": []}), "steps"),
        (json!({}), "steps"),
        (json!({"steps": vec![a(); 101]}), "steps"),
        (json!({"steps": [a()], "repeat": 0}), "repeat"),
        (json!({"steps": [a()], "repeat": 1001}), "repeat"),
        (json!({"steps": [a()], "repeat": 1e12}), "repeat"),
        (json!({"steps": vec![a(); 11], "repeat": 1000}), "repeat"),
        (json!({"steps": [a()], "repeat": "ten"}), "repeat"),
        (json!({"steps": [a()], "on_failure": "shrug"}), "on_failure"),
        (json!({"steps": [{"target": "a", "move": {"x_um": 1}}]}), "steps[0]"),
        (json!({"steps": [{}]}), "steps[0]"),
        (json!({"steps": [{"target": "a", "dwell_s": -1}]}), "steps[0].dwell_s"),
        (json!({"steps": [{"target": "a", "dwell_s": 3601}]}), "steps[0].dwell_s"),
        (json!({"steps": [{"target": "a b"}]}), "steps[0].target"),
        (json!({"steps": [{"target": "a", "speed": 3}]}), "steps[0].speed"),
        (json!({"steps": [{"target": "a", "servo": {"lambda": -1}}]}), "steps[0].servo.lambda"),
        (json!({"steps": [a()], "servo": {"lambda": 1000}}), "servo.lambda"),
        (json!({"steps": [{"move": {"x_um": 11000}}]}), "steps[0].move.x_um"),
        (json!({"steps": [{"move": {"x_um": 20000, "relative": true}}]}), "steps[0].move.x_um"),
        (json!({"steps": [{"move": {}}]}), "steps[0].move"),
        (json!({"steps": [{"move": {"x_um": 1}, "approach": true}]}), "steps[0].approach"),
    ] {
        let (s, v) = call(&app, "POST", "/api/plans", body.clone()).await;
        assert_eq!((s, v["field"].as_str()), (422, Some(field)), "{body}: {v}");
    }
    for (body, field) in [
        (json!({}), "name"),
        (json!({"name": ""}), "name"),
        (json!({"name": "-a"}), "name"),
        (json!({"name": "a/b"}), "name"),
        (json!({"name": "x".repeat(65)}), "name"),
        (json!({"name": "b", "frames": 0}), "frames"),
        (json!({"name": "b", "shape": 1}), "shape"),
    ] {
        let (s, v) = call(&app, "POST", "/api/targets", body.clone()).await;
        assert_eq!((s, v["field"].as_str()), (422, Some(field)), "{body}: {v}");
    }
    assert_eq!(call(&app, "POST", "/api/targets", json!({"name": "a"})).await.0, 409);
    assert_eq!(call(&app, "POST", "/api/targets", json!({"name": "a", "replace": true, "frames": 2})).await.0, 201);
    for (body, field) in [
        (json!({"target": "nowhere"}), "target"),
        (json!({"target": 5}), "target"),
        (json!({"target": "a", "lambda": -1}), "lambda"),
        (json!({"target": "a", "wobble": 1}), "wobble"),
    ] {
        let (s, v) = call(&app, "POST", "/api/runs", body.clone()).await;
        assert_eq!((s, v["field"].as_str()), (422, Some(field)), "{body}: {v}");
    }
    assert_eq!(call(&app, "GET", "/api/targets/nowhere", json!({})).await.0, 404);
    assert_eq!(call(&app, "DELETE", "/api/targets/nowhere", json!({})).await.0, 404);
    assert_eq!(call(&app, "GET", "/api/plans/99", json!({})).await.0, 404);
    assert_eq!(call(&app, "GET", "/api/plans/99/summary", json!({})).await.0, 404);
    assert_eq!(call(&app, "POST", "/api/plans/99/stop", json!({})).await.0, 404);
    // Nothing was recorded by the refusals.
    let (_, plans) = call(&app, "GET", "/api/plans", json!({})).await;
    assert_eq!(plans["plans"].as_array().map(|p| p.len()), Some(0), "{plans}");
}

/// The README shows the Python examples that `tests/python-client` runs, as they are.
#[test]
fn the_readme_shows_the_python_examples_as_they_are_tested() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).unwrap();
    for example in ["repeatability.py", "bluesky_repeatability.py"] {
        let path = format!("clients/python/examples/{example}");
        let script = std::fs::read_to_string(common::root().join(&path)).unwrap();
        assert!(readme.contains(&format!("```python\n{script}```")), "README's copy of {path} differs");
    }
}

/// `on_failure`: a visit that does not converge (one iteration allowed) stops the plan there,
/// or the plan goes on and counts it; the summary's repeatability is the converged visits'.
#[tokio::test]
async fn a_failed_step_stops_the_plan_or_is_counted_as_the_plan_says() {
    let d = TempDir::new("plans-failure");
    let srv = Server::start(&config("fast.toml"), d.path(), &[]);
    let addr = srv.addr;
    store_target(addr, "a").await;
    let steps = json!([{"move": {"x_um": 30}}, {"target": "a", "servo": {"max_iterations": 1}},
                       {"move": {"x_um": 30}}, {"target": "a"}]);
    let (s, v) = post(addr, "/api/plans", json!({"steps": steps})).await;
    assert_eq!(s, 201, "{v}");
    let rec = until_ended(addr, &format!("/api/plans/{}", v["id"]), 120).await;
    let p = &rec["progress"];
    assert_eq!(
        (p["state"].as_str(), p["done"].as_u64(), p["failed"].as_u64()),
        (Some("failed"), Some(2), Some(1)),
        "{rec}"
    );
    assert!(p["detail"].as_str().unwrap().starts_with("pass 1, step 2 failed: run "), "{rec}");
    assert!(p["detail"].as_str().unwrap().contains("max_iterations"), "{rec}");
    assert_eq!(rec["runs"].as_array().unwrap().len(), 1, "the plan stopped at the failed visit: {rec}");

    let (s, v) = post(addr, "/api/plans", json!({"steps": steps, "on_failure": "continue"})).await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    let rec = until_ended(addr, &format!("/api/plans/{id}"), 120).await;
    let p = &rec["progress"];
    assert_eq!(
        (p["state"].as_str(), p["done"].as_u64(), p["failed"].as_u64()),
        (Some("completed"), Some(4), Some(1)),
        "{rec}"
    );
    assert_eq!(p["detail"], "4 steps done, 1 failed");
    let sum = json(addr, "GET", &format!("/api/plans/{id}/summary"), None).await.1;
    let t = &sum["targets"][0];
    assert_eq!((t["visits"].as_array().unwrap().len(), t["converged"].as_u64()), (2, Some(1)), "{sum}");
    assert!(t["repeatability_std"].is_null(), "one converged visit has no spread: {t}");
    assert_eq!(t["visits"][0]["state"], "max_iterations");
}

/// `approach`: a target 3 mm away, outside the servo's convergence domain, is reached by
/// moving to its recorded pose first; the run starts there and converges.
#[tokio::test]
async fn approach_moves_to_the_targets_pose_before_servoing() {
    let d = TempDir::new("plans-approach");
    let srv = Server::start(&config("fast.toml"), d.path(), &[]);
    let addr = srv.addr;
    let a = store_target(addr, "a").await;
    move_to(addr, json!({"x_um": 3000, "y_um": -2000})).await;
    let (s, v) = post(addr, "/api/plans", json!({"steps": [{"target": "a", "approach": true}]})).await;
    assert_eq!(s, 201, "{v}");
    let rec = until_ended(addr, &format!("/api/plans/{}", v["id"]), 120).await;
    assert_eq!(rec["progress"]["state"], "completed", "{rec}");
    let run = json(addr, "GET", &format!("/api/runs/{}", rec["runs"][0]), None).await.1;
    assert_eq!(run["state"], "converged", "{run}");
    for k in ["x_um", "y_um"] {
        let (start, goal) = (run["initial_pose"][k].as_f64().unwrap(), a["pose"][k].as_f64().unwrap());
        assert!((start - goal).abs() < 5.0, "the run started at the target's pose after the approach: {k} {run}");
    }
}
