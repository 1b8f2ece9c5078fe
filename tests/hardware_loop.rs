//! The whole closed loop through the hardware path: the SmarPod driver over TCP to the
//! emulator, the simulated camera following the poses the driver reads back. A run converges as
//! it does in the pure simulation. And `photoservo emulate` over TCP and on a pseudo-terminal.

mod common;
use photoservo::config::ServeFile;
use photoservo_hw::emulator::{Emulator, serve_tcp};
use photoservo_hw::transport::{LineTransport, SerialTransport, TcpTransport};
use serde_json::Value;
use std::io::BufRead;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::call;

/// Runs seed-fig5 on a lab built from `extra` config; returns the run record, with the
/// state's `controller` (what the stage's controller said of itself) under `"controller"`.
async fn fig5_run(extra: &str) -> Value {
    let data = common::TempDir::new("hwloop");
    let text = format!("[lab.sensor]\nnoise_sigma = 0.5\nrealtime = false\n[servo]\ndesired_frames = 2\n{extra}");
    let mut sf = ServeFile::parse(&text).unwrap();
    sf.data_dir = Some(data.path().to_path_buf());
    let cfg = sf.resolve(&common::root(), None).unwrap();
    let tex = Arc::new(photoservo::sim::texture(&cfg.lab).unwrap());
    let (stage, cam) = photoservo::devices::build(&cfg, Some(tex)).unwrap();
    let lab = photoservo::server::start(&cfg, stage, cam, common::root().join("static")).unwrap();
    let app = photoservo::server::router(lab.state.clone());
    assert_eq!(call(&app, "POST", "/api/desired", "{}").await.0, 201);
    assert_eq!(call(&app, "POST", "/api/stage/move", common::FIG5).await.0, 200);
    let t = Instant::now();
    while call(&app, "GET", "/api/state", "").await.1["motion"] != "stopped" {
        assert!(t.elapsed() < Duration::from_secs(20));
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let controller = call(&app, "GET", "/api/state", "").await.1["controller"].clone();
    let (s, v) = call(&app, "POST", "/api/runs", "{}").await;
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_i64().unwrap();
    loop {
        let (_, mut r) = call(&app, "GET", &format!("/api/runs/{id}"), "").await;
        if r["state"] != "running" {
            r["controller"] = controller;
            return r;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "run did not end: {r}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn a_run_through_the_driver_and_the_emulator_converges_like_the_simulation() {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let emu = Arc::new(Mutex::new(Emulator::new(photoservo_hw::TravelLimits::table1(), 0.02, false)));
    std::thread::spawn(move || serve_tcp(l, emu));
    let hw = fig5_run(&format!("[stage]\nkind = \"smarpod\"\naddress = \"{addr}\"\n")).await;
    let sim = fig5_run("").await;
    for r in [&hw, &sim] {
        assert_eq!(r["state"], "converged", "{r}");
        for (k, lim) in
            [("x_um", 0.5), ("y_um", 0.5), ("z_um", 2.0), ("rx_deg", 0.02), ("ry_deg", 0.02), ("rz_deg", 0.002)]
        {
            assert!(r["final_error"][k].as_f64().unwrap().abs() < lim, "{k}: {r}");
        }
    }
    // Through the driver, the state shows the controller's `%info version` and `%info status`.
    assert!(hw["controller"]["version"][0].as_str().unwrap().starts_with("SmarAct Embedded Controller"), "{hw}");
    assert_eq!(hw["controller"]["status"][0], serde_json::json!({"name": "Status", "value": "ready"}), "{hw}");
    assert!(sim["controller"]["version"][0].as_str().unwrap().contains("simulated hexapod"), "{sim}");
    let (a, b) = (hw["iterations"].as_f64().unwrap(), sim["iterations"].as_f64().unwrap());
    assert!(a <= 2.0 * b + 5.0 && b <= 2.0 * a + 5.0, "through the emulator {a} iterations, simulated {b}");
}

fn spawn_emulate(args: &[&str]) -> (std::process::Child, String) {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .arg("emulate")
        .args(args)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    (child, line.trim().rsplit(' ').next().unwrap().to_string())
}

#[test]
fn photoservo_emulate_serves_tcp_and_a_pty() {
    let (mut c, where_) = spawn_emulate(&["--tcp", "127.0.0.1:0", "--unreferenced"]);
    let mut t = TcpTransport::connect(where_.trim_start_matches("tcp://"), Duration::from_secs(1)).unwrap();
    t.send_line("ref?").unwrap();
    assert_eq!(t.read_line(Duration::from_secs(1)).unwrap(), "0");
    t.send_line("mov 0 0 0 0 0 0").unwrap();
    assert_eq!(t.read_line(Duration::from_secs(1)).unwrap(), "!550");
    c.kill().unwrap();
    c.wait().unwrap();

    let (mut c, path) = spawn_emulate(&["--pty"]);
    let mut s = SerialTransport::open(&path, 115_200).unwrap();
    s.send_line("%info version").unwrap();
    assert_eq!(s.read_line(Duration::from_secs(1)).unwrap(), "Versions:");
    assert!(s.read_line(Duration::from_secs(1)).unwrap().contains("emulator"));
    c.kill().unwrap();
    c.wait().unwrap();
}
