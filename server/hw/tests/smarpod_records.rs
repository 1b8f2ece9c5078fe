//! The SmarPod driver against the controller as the public records show it, not as our emulator
//! answers: a scripted fake controller replays, byte for byte, the replies recorded in the EPICS
//! StreamDevice protocol `klauer/smarpod` (`SmarPodSup/devSmarPod.proto`: its formats and the
//! `%info` transcripts in its comments), and checks each request the driver sends against the
//! same records (CR LF line ends, the start-up sequence, lengths with the `m` suffix in
//! millimetres). Where the records leave the order of a long operation's replies open (`ref`
//! then `%echo`: the EPICS driver reads the echo first, a controller that answers in order
//! would send `!0` first), both orders are played.
//!
//! The fake is written here from the records; it shares no code with the driver.

use photoservo_core::Pose;
use photoservo_hw::smarpod::{SmarPod, Timeouts};
use photoservo_hw::transport::TcpTransport;
use photoservo_hw::{MotionState, Stage, StageError, TravelLimits};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::Duration;

const T: Duration = Duration::from_millis(400);

/// What the fake expects of a request line.
#[derive(Clone, Debug)]
enum Req {
    /// This exact line.
    Line(&'static str),
    /// A command and its numbers; the first `lengths` are lengths (`m` suffix: millimetres,
    /// bare: metres, as the records say), the rest plain numbers. Values compared in SI.
    Numbers(&'static str, Vec<f64>, usize),
}

/// When the fake writes a step's reply.
#[derive(Clone, Copy, Debug)]
enum When {
    Now,
    /// After a while, answering `%echo` meanwhile (the order the EPICS driver reads for `ref`).
    LaterMeanwhileEcho(Duration),
    /// After a while, with every line behind it waiting (a controller that answers in order).
    LaterInOrder(Duration),
}

struct Step {
    req: Req,
    reply: &'static str,
    when: When,
}

fn step(req: Req, reply: &'static str) -> Step {
    Step { req, reply, when: When::Now }
}

/// A length as the records define it.
fn length(s: &str) -> Option<f64> {
    match s.strip_suffix('m') {
        Some(mm) => mm.parse::<f64>().ok().map(|v| v / 1000.0),
        None => s.parse().ok(),
    }
}

fn matches(req: &Req, line: &str) -> bool {
    match req {
        Req::Line(l) => line == *l,
        Req::Numbers(cmd, want, lengths) => {
            let mut w = line.split(' ');
            if w.next() != Some(cmd) {
                return false;
            }
            let args: Vec<&str> = w.collect();
            args.len() == want.len()
                && args.iter().zip(want).enumerate().all(|(i, (a, v))| {
                    let got = if i < *lengths { length(a) } else { a.parse::<f64>().ok() };
                    got.is_some_and(|g| (g - v).abs() <= 1e-12 + 1e-9 * v.abs())
                })
        }
    }
}

/// Serves one connection from the script; returns what went against it.
fn fake_controller(script: Vec<Step>) -> (String, std::thread::JoinHandle<Vec<String>>) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    let h = std::thread::spawn(move || {
        let (s, _) = l.accept().unwrap();
        let out = Arc::new(Mutex::new(s.try_clone().unwrap()));
        let write = |o: &Arc<Mutex<TcpStream>>, text: &str| {
            let mut w = o.lock().unwrap();
            w.write_all(text.as_bytes()).unwrap();
            w.flush().unwrap();
        };
        let mut input = s;
        input.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut problems = Vec::new();
        let mut steps = script.into_iter();
        let mut buf = Vec::new();
        let mut chunk = [0u8; 1024];
        let mut pending = Vec::new();
        loop {
            // Requests end in CR LF (the records' Separator).
            while let Some(end) = buf.windows(2).position(|w| w == b"\r\n") {
                let line = String::from_utf8_lossy(&buf[..end]).into_owned();
                buf.drain(..end + 2);
                if line.contains('\r') || line.contains('\n') {
                    problems.push(format!("a request not ended by CR LF: {line:?}"));
                }
                if let Some(text) = line.strip_prefix("%echo ") {
                    write(&out, &format!("{text}\r\n"));
                    continue;
                }
                let Some(st) = steps.next() else {
                    problems.push(format!("a request past the end of the script: {line:?}"));
                    continue;
                };
                if !matches(&st.req, &line) {
                    problems.push(format!("expected {:?}, got {line:?}", st.req));
                }
                match st.when {
                    When::Now => write(&out, st.reply),
                    When::LaterInOrder(d) => {
                        std::thread::sleep(d);
                        write(&out, st.reply);
                    }
                    When::LaterMeanwhileEcho(d) => {
                        let o = out.clone();
                        pending.push(std::thread::spawn(move || {
                            std::thread::sleep(d);
                            let mut w = o.lock().unwrap();
                            w.write_all(st.reply.as_bytes()).unwrap();
                        }));
                    }
                }
            }
            match input.read(&mut chunk) {
                Ok(0) | Err(_) => break,
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
            }
        }
        for p in pending {
            let _ = p.join();
        }
        let left: Vec<String> = steps.map(|s| format!("{:?}", s.req)).collect();
        if !left.is_empty() {
            problems.push(format!("never sent: {left:?}"));
        }
        problems
    });
    (addr, h)
}

fn driver(addr: &str) -> SmarPod<TcpTransport> {
    SmarPod::new(
        TcpTransport::connect(addr, T).unwrap(),
        Timeouts { request: T, long: Duration::from_secs(3) },
        TravelLimits::table1(),
    )
}

// The records, byte for byte.
const VERSION: &str =
    "Versions:\r\n  SmarAct Embedded Controller 1.1.1\r\n  MCS library\r\n  SmarPod library: 1.4.9\r\n";
const STATUS: &str = "Status: ready\r\nSystem Time: 1d:21h:3233s\r\nTemperature: 50.00\r\nCPU Load: 0.00\r\n\
Network IO: ok (910158 bytes read, 5764892 bytes written, 41 connections)\r\nIP address: 10.0.3.1\r\n\
Connected network client: 10.0.0.1\r\nSerial IO: ok (0 bytes read, 0 bytes written)\r\nLow-Level: 0\r\n\r\n";

fn startup() -> Vec<Step> {
    vec![
        step(Req::Line("%set lineend-format 0"), "!0\r\n"),
        step(Req::Line("%set number-format 0"), "!0\r\n"),
        step(Req::Line("%info version"), VERSION),
        step(Req::Line("%info status"), STATUS),
    ]
}

/// The start-up that used to exit (`unexpected reply to "pvm 0": Text("SmarAct Embedded
/// Controller 1.1.1")`), a configuration, a move to the seed's Fig. 5 pose in the records'
/// format, its motion, a refusal, and `%info status` again.
#[test]
fn the_recorded_startup_configuration_and_a_move() {
    let fig5 = Pose::from_um_deg([500.0, 500.0, -1000.0, 2.0, -2.0, -2.0]);
    let mut script = startup();
    script.extend([
        step(Req::Line("pvm 0"), "!0\r\n"),
        step(Req::Numbers("piv", vec![0.0, 0.0, 1e-3], 3), "!0\r\n"),
        step(Req::Numbers("vel", vec![0.001], 0), "!0\r\n"),
        step(Req::Line("ref?"), "1\r\n"),
        // The record's `mov 0.5m 0.5m -1m 2 -2 -2`.
        step(Req::Numbers("mov", vec![0.5e-3, 0.5e-3, -1e-3, 2.0, -2.0, -2.0], 3), "!0\r\n"),
        step(Req::Line("mst?"), "2\r\n"),
        step(Req::Line("mst?"), "0\r\n"),
        step(Req::Line("pos?"), "0.000500 0.000500 -0.001000 2.000000 -2.000000 -2.000000\r\n"),
        step(Req::Numbers("mov", vec![6e-3, 0.0, 0.0, 0.0, 0.0, 10.0], 3), "!551\r\n"),
        step(Req::Line("%info status"), STATUS),
    ]);
    let (addr, fake) = fake_controller(script);
    let mut d = driver(&addr);
    let info = d.start().unwrap();
    assert_eq!(info.version, ["SmarAct Embedded Controller 1.1.1", "MCS library", "SmarPod library: 1.4.9"]);
    assert_eq!(info.status.len(), 9, "{info:?}");
    let get = |n: &str| info.status.iter().find(|l| l.name == n).map(|l| l.value.clone());
    assert_eq!(get("Temperature").as_deref(), Some("50.00"));
    assert_eq!(get("Network IO").as_deref(), Some("ok (910158 bytes read, 5764892 bytes written, 41 connections)"));
    assert_eq!(get("Low-Level").as_deref(), Some("0"));
    d.set_pivot_mode(false).unwrap();
    d.set_pivot([0.0, 0.0, 1e-3]).unwrap();
    d.set_speed(0.001).unwrap();
    assert!(d.is_referenced().unwrap());
    d.move_to(&fig5).unwrap();
    assert_eq!(d.motion().unwrap(), MotionState::Moving);
    assert_eq!(d.motion().unwrap(), MotionState::Stopped);
    let q = d.pose().unwrap().to_array();
    let want = fig5.to_array();
    assert!(q.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{q:?}");
    let far = Pose { x: 6e-3, rz: 10f64.to_radians(), ..Pose::ZERO };
    assert_eq!(d.move_to(&far), Err(StageError::Unreachable), "!551");
    assert_eq!(d.info().unwrap(), info);
    drop(d);
    assert_eq!(fake.join().unwrap(), Vec::<String>::new());
}

/// `ref` answers only when done. The EPICS driver sends `%echo` behind it and reads the echo
/// first; a controller that answers in order sends `!0` first. Both are taken.
#[test]
fn referencing_answered_in_either_order() {
    for when in [When::LaterMeanwhileEcho(Duration::from_millis(900)), When::LaterInOrder(Duration::from_millis(900))] {
        let mut script = startup();
        script.extend([
            step(Req::Line("ref?"), "0\r\n"),
            Step { req: Req::Line("ref"), reply: "!0\r\n", when },
            step(Req::Line("ref?"), "1\r\n"),
            step(Req::Line("mst?"), "0\r\n"),
        ]);
        let (addr, fake) = fake_controller(script);
        let mut d = driver(&addr);
        d.start().unwrap();
        assert!(!d.is_referenced().unwrap());
        // Longer than a request's timeout: the long operation has its own.
        d.reference().unwrap();
        assert!(d.is_referenced().unwrap(), "{when:?}");
        assert_eq!(d.motion().unwrap(), MotionState::Stopped);
        assert_eq!(d.owed(), 0);
        drop(d);
        assert_eq!(fake.join().unwrap(), Vec::<String>::new(), "{when:?}");
    }
}

/// A reply that arrives after its request timed out is not taken for the next request's: the
/// driver resynchronises on a `%echo` marker first.
#[test]
fn a_late_reply_is_not_taken_for_the_next() {
    let mut script = startup();
    script.extend([
        Step {
            req: Req::Line("pos?"),
            reply: "0.001000 0.000000 0.000000 0.000000 0.000000 0.000000\r\n",
            when: When::LaterInOrder(T * 2),
        },
        step(Req::Line("mst?"), "0\r\n"),
        step(Req::Line("pos?"), "0.000000 0.002000 0.000000 0.000000 0.000000 0.000000\r\n"),
    ]);
    let (addr, fake) = fake_controller(script);
    let mut d = driver(&addr);
    d.start().unwrap();
    assert_eq!(d.pose(), Err(StageError::Timeout(T)));
    assert_eq!(d.owed(), 1);
    std::thread::sleep(T * 2);
    assert_eq!(d.motion().unwrap(), MotionState::Stopped, "the late pose is not read as the motion state");
    assert_eq!(d.owed(), 0);
    assert_eq!(d.pose().unwrap().y, 0.002, "and the next pose is the next one");
    drop(d);
    assert_eq!(fake.join().unwrap(), Vec::<String>::new());
}

/// A long operation that outlasts its own timeout: its late `!0` is paid before anything else
/// is asked, whichever order the controller answers in.
#[test]
fn a_referencing_that_outlasts_its_timeout() {
    let mut script = startup();
    script.extend([
        Step { req: Req::Line("ref"), reply: "!0\r\n", when: When::LaterMeanwhileEcho(Duration::from_millis(3600)) },
        // The marker came back at once, the status is still owed: the driver asks the motion state.
        step(Req::Line("mst?"), "4\r\n"),
        // Later the `!0` comes in ahead of the next marker: paid, no need to ask again.
        step(Req::Line("ref?"), "1\r\n"),
    ]);
    let (addr, fake) = fake_controller(script);
    let mut d = driver(&addr);
    d.start().unwrap();
    assert_eq!(d.reference(), Err(StageError::Timeout(Duration::from_secs(3))));
    // Still referencing: refused as busy, nothing sent in the stage's name.
    assert!(matches!(d.is_referenced(), Err(StageError::Controller { code: 515, .. })));
    std::thread::sleep(Duration::from_millis(800));
    assert!(d.is_referenced().unwrap(), "the late !0 paid, then ref? answered");
    assert_eq!(d.owed(), 0);
    drop(d);
    assert_eq!(fake.join().unwrap(), Vec::<String>::new());
}
