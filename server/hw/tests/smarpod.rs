//! The SmarPod driver against the emulator, over loopback TCP and over a real pseudo-terminal
//! pair: every command, every error path, a controller that stops answering, garbage and
//! partial lines, a disconnect in the middle of a move; and the reply parser and line reader
//! under arbitrary bytes (proptest).

use photoservo_core::Pose;
use photoservo_hw::emulator::{Emulator, serve_stream, serve_tcp};
use photoservo_hw::smarpod::{SmarPod, Timeouts, parse_reply};
use photoservo_hw::transport::{LineReader, SerialTransport, TcpTransport};
use photoservo_hw::{MotionState, Stage, StageError, TravelLimits};
use proptest::prelude::*;
use std::io::{Read, Write};
use std::net::TcpListener;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_millis(500);

fn emulator_tcp(speed: f64, referenced: bool) -> String {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    let emu = Arc::new(Mutex::new(Emulator::new(TravelLimits::table1(), speed, referenced)));
    std::thread::spawn(move || serve_tcp(l, emu));
    addr
}

fn driver(addr: &str) -> SmarPod<TcpTransport> {
    SmarPod::new(TcpTransport::connect(addr, T).unwrap(), Timeouts::new(T), TravelLimits::table1())
}

fn fig5() -> Pose {
    Pose::from_um_deg([500.0, 500.0, -1000.0, 2.0, -2.0, -2.0])
}

/// Every command of the set, through the driver, over TCP.
#[test]
fn every_command_over_tcp() {
    let addr = emulator_tcp(0.005, false);
    let mut d = driver(&addr);
    let info = d.start().unwrap();
    assert_eq!(info.version.len(), 3, "{info:?}");
    assert!(info.version[0].starts_with("SmarAct Embedded Controller") && info.version[0].contains("emulator"));
    assert_eq!(info.status[0].name, "Status");
    assert_eq!(info.status[0].value, "ready");
    assert_eq!(info.status.len(), 9, "{info:?}");
    assert!(!d.is_referenced().unwrap());
    assert_eq!(d.move_to(&fig5()), Err(StageError::NotReferenced), "!550 before referencing");
    // `ref` answers when done; another connection sees the controller referencing meanwhile.
    let mut other = driver(&addr);
    let t = Instant::now();
    let watcher = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        other.motion()
    });
    d.reference().unwrap();
    assert!(t.elapsed() >= Duration::from_millis(200), "answered after the referencing, {:?}", t.elapsed());
    assert_eq!(watcher.join().unwrap().unwrap(), MotionState::Referencing);
    assert!(d.is_referenced().unwrap());

    // A move takes distance / speed: moving, then at the target to the controller's precision.
    d.move_to(&fig5()).unwrap();
    assert_eq!(d.motion().unwrap(), MotionState::Moving);
    d.wait_settled(Duration::from_secs(5)).unwrap();
    let q = d.pose().unwrap();
    let e = q.minus(&fig5()).to_array();
    assert!(e[..3].iter().all(|v| v.abs() < 1e-9) && e[3..].iter().all(|v| v.abs() < 1e-9), "{e:?}");

    // Stop in the middle of a move leaves the plate between start and target.
    d.move_to(&Pose::ZERO).unwrap();
    std::thread::sleep(Duration::from_millis(60));
    d.stop().unwrap();
    assert_eq!(d.motion().unwrap(), MotionState::Stopped);
    let mid = d.pose().unwrap();
    assert!(mid.x > 0.0 && mid.x < 500e-6, "stopped at x = {}", mid.x);

    // Travel: the driver refuses what is outside Table I before sending it; the controller's
    // own check answers rea?.
    let far = Pose { rz: 25f64.to_radians(), ..Pose::ZERO };
    assert!(matches!(d.move_to(&far), Err(StageError::OutOfTravel { axis: "rz", .. })));
    assert!(!d.reachable(&far).unwrap());
    assert!(d.reachable(&Pose::ZERO).unwrap());

    // Pivot, pivot mode, speed, acceleration.
    d.set_pivot([1e-3, -2e-3, 5e-4]).unwrap();
    assert_eq!(d.pivot().unwrap(), [1e-3, -2e-3, 5e-4]);
    d.set_pivot_mode(true).unwrap();
    d.set_pivot_mode(false).unwrap();
    d.set_speed(0.002).unwrap();
    assert!((d.speed().unwrap() - 0.002).abs() < 1e-12);
    d.set_acceleration(0.05).unwrap();
    assert!((d.acceleration().unwrap() - 0.05).abs() < 1e-12);
    assert_eq!(d.code_text(551).unwrap(), "pose unreachable");
    let mut other = driver(&addr);
    let mover = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(30));
        other.move_to(&Pose::ZERO)
    });
    d.calibrate().unwrap();
    assert!(matches!(mover.join().unwrap(), Err(StageError::Controller { code: 515, .. })), "busy while calibrating");
    assert_eq!(d.motion().unwrap(), MotionState::Stopped);
}

/// The controller's refusals become typed errors.
#[test]
fn refusals_are_typed() {
    let addr = emulator_tcp(0.0, true);
    let mut d = driver(&addr);
    let mut raw = TcpTransport::connect(&addr, T).unwrap();
    use photoservo_hw::transport::LineTransport;
    for (code, expect) in [(551, StageError::Unreachable), (553, StageError::EndStop)] {
        raw.send_line(&format!("%inject {code}")).unwrap();
        assert_eq!(raw.read_line(T).unwrap(), "!0");
        assert_eq!(d.move_to(&fig5()), Err(expect));
    }
    raw.send_line("%inject 514").unwrap();
    raw.read_line(T).unwrap();
    assert!(matches!(d.move_to(&fig5()), Err(StageError::Controller { code: 514, .. })));
    d.move_to(&fig5()).unwrap();
}

/// Over a real pseudo-terminal pair, as over a serial cable.
#[test]
fn over_a_pseudo_terminal() {
    let (mut master, slave) = serialport::TTYPort::pair().expect("pty pair");
    use serialport::SerialPort;
    master.set_timeout(Duration::from_millis(20)).unwrap();
    let emu = Arc::new(Mutex::new(Emulator::new(TravelLimits::table1(), 0.0, true)));
    std::thread::spawn(move || serve_stream(&emu, &mut master));
    let mut d = SmarPod::new(SerialTransport::from_port(Box::new(slave)), Timeouts::new(T), TravelLimits::table1());
    assert!(d.start().unwrap().version[0].contains("emulator"));
    d.move_to(&fig5()).unwrap();
    d.wait_settled(Duration::from_secs(2)).unwrap();
    assert!((d.pose().unwrap().rz - fig5().rz).abs() < 1e-9);
    assert_eq!(d.motion().unwrap(), MotionState::Stopped);
}

/// A controller that stops answering: each request times out after the configured time, and the
/// driver recovers when it answers again.
#[test]
fn a_controller_that_stops_answering_times_out() {
    let addr = emulator_tcp(0.0, true);
    let mut d = driver(&addr);
    let mut raw = TcpTransport::connect(&addr, T).unwrap();
    use photoservo_hw::transport::LineTransport;
    raw.send_line("%mute 0.8").unwrap();
    raw.read_line(T).unwrap();
    let t = Instant::now();
    assert_eq!(d.pose(), Err(StageError::Timeout(T)));
    assert!(t.elapsed() >= T && t.elapsed() < T * 3, "{:?}", t.elapsed());
    std::thread::sleep(Duration::from_millis(500));
    assert!(d.pose().is_ok(), "answers again once unmuted");

    // A listener that accepts and never says anything.
    let silent = TcpListener::bind("127.0.0.1:0").unwrap();
    let a = silent.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        let _conns: Vec<_> = silent.incoming().take(1).collect();
        std::thread::sleep(Duration::from_secs(5));
    });
    let mut d2 = driver(&a);
    assert_eq!(d2.motion(), Err(StageError::Timeout(T)));
}

/// A fake controller that answers in pieces, with CRLF or LF, and with garbage.
#[test]
fn garbage_and_partial_lines() {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        let mut buf = [0u8; 256];
        // 1: pos? answered in three pieces.
        let _ = s.read(&mut buf).unwrap();
        for piece in ["0.0005 0.00", "05 -0.001 2.0 -2", ".0 -2.0\r\n"] {
            s.write_all(piece.as_bytes()).unwrap();
            s.flush().unwrap();
            std::thread::sleep(Duration::from_millis(30));
        }
        // 2: mst? answered with garbage bytes.
        let _ = s.read(&mut buf).unwrap();
        s.write_all(b"\xff\xfe\x00garbage\n").unwrap();
        // 3: mst? answered properly, LF only.
        let _ = s.read(&mut buf).unwrap();
        s.write_all(b"0\n").unwrap();
        std::thread::sleep(Duration::from_secs(1));
    });
    let mut d = driver(&addr);
    let q = d.pose().unwrap();
    assert!((q.x - 0.0005).abs() < 1e-15 && (q.rz - (-2f64).to_radians()).abs() < 1e-12);
    assert!(matches!(d.motion(), Err(StageError::Controller { code: -1, .. })), "garbage is an error, not a panic");
    assert_eq!(d.motion().unwrap(), MotionState::Stopped);
}

/// The controller goes away in the middle of a move.
#[test]
fn disconnect_in_the_middle_of_a_move() {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        let mut buf = [0u8; 256];
        let _ = s.read(&mut buf).unwrap(); // mov
        s.write_all(b"!0\r\n").unwrap();
        let _ = s.read(&mut buf).unwrap(); // mst?
        s.write_all(b"2\r\n").unwrap();
        // then hang up
    });
    let mut d = driver(&addr);
    d.move_to(&fig5()).unwrap();
    assert_eq!(d.motion().unwrap(), MotionState::Moving);
    std::thread::sleep(Duration::from_millis(50));
    assert!(matches!(d.wait_settled(Duration::from_secs(2)), Err(StageError::Disconnected(_))));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// The reply parser never panics, whatever the bytes.
    #[test]
    fn parser_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = parse_reply(&String::from_utf8_lossy(&bytes));
    }

    /// However a stream is cut, and whichever line end each line has (CR LF, LF, CR alone: a
    /// controller's line end before it is set is not on record), the line reader gives back
    /// exactly its lines; a CR LF split between two reads is one line end.
    #[test]
    fn line_reader_reassembles_any_chunking(lines in proptest::collection::vec(("[ -~]{0,40}", 0usize..3), 0..8), cuts in proptest::collection::vec(1usize..16, 0..40)) {
        let stream: String = lines.iter().map(|(l, e)| format!("{l}{}", ["\r\n", "\n", "\r"][*e])).collect();
        let bytes = stream.as_bytes();
        let mut r = LineReader::default();
        let mut got = Vec::new();
        let mut pos = 0;
        let mut ci = 0;
        while pos < bytes.len() {
            let n = cuts.get(ci).copied().unwrap_or(7).min(bytes.len() - pos);
            r.push(&bytes[pos..pos + n]);
            pos += n;
            ci += 1;
            while let Some(l) = r.take_line() {
                got.push(l);
            }
        }
        // A CR alone followed by an empty LF-ended line reads as one CR LF: the one case where
        // the stream itself is ambiguous.
        let mut want: Vec<String> = Vec::new();
        let mut i = 0;
        while i < lines.len() {
            want.push(lines[i].0.clone());
            if lines[i].1 == 2 && i + 1 < lines.len() && lines[i + 1].0.is_empty() && lines[i + 1].1 == 1 {
                i += 1;
            }
            i += 1;
        }
        prop_assert_eq!(got, want);
    }
}

/// The driver's halt handle stops the controller from another thread while the owner is busy
/// polling it: the plate stops on the way (not at the 5 mm target) and stays there; the owner's
/// requests and the halt's `stop` share the line without taking each other's replies.
#[test]
fn the_halt_handle_stops_a_move_from_another_thread() {
    let addr = emulator_tcp(0.001, true); // 1 mm/s: a 5 mm move takes 5 s
    let mut d = driver(&addr);
    let halt = d.halt_handle();
    d.move_to(&Pose { x: 5e-3, ..Pose::ZERO }).unwrap();
    let halter = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(200));
        halt.halt()
    });
    // The owner keeps polling meanwhile, as the control thread does while a move settles.
    let t = Instant::now();
    while d.motion().unwrap() == MotionState::Moving {
        assert!(t.elapsed() < Duration::from_secs(3), "the halt did not stop the move");
        let _ = d.pose().unwrap();
    }
    halter.join().unwrap().unwrap();
    let x = d.pose().unwrap().x;
    assert!(x > 0.0 && x < 2e-3, "stopped on the way: x = {x} m");
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(d.pose().unwrap().x, x, "and stays there");
}

/// The emulator answers the records' requests as the records show the controller answering
/// (`klauer/smarpod`'s `devSmarPod.proto` and the transcripts in its comments), byte for byte
/// where the records are: `!0` to the start-up settings, CR LF once set, `%info version`'s four
/// lines and `%info status`'s ten, the record's `mov 0.5m 0.5m -1m 2 -2 -2` read in
/// millimetres, `pos?` in metres, `%echo` echoed.
#[test]
fn the_emulator_answers_as_the_records_show() {
    let addr = emulator_tcp(0.0, true);
    let mut s = std::net::TcpStream::connect(&addr).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(300))).unwrap();
    let mut ask = |req: &str, lines: usize| -> String {
        s.write_all(format!("{req}\r\n").as_bytes()).unwrap();
        let mut got = Vec::new();
        let mut b = [0u8; 1];
        while got.iter().filter(|&&c| c == b'\n').count() < lines {
            match s.read(&mut b) {
                Ok(1) => got.push(b[0]),
                _ => break,
            }
        }
        String::from_utf8(got).unwrap()
    };
    assert_eq!(ask("%set lineend-format 0", 1), "!0\r\n");
    assert_eq!(ask("%set number-format 0", 1), "!0\r\n");
    let v = ask("%info version", 4);
    let v: Vec<&str> = v.split("\r\n").collect();
    assert_eq!(v[0], "Versions:");
    assert!(v[1].starts_with("  SmarAct Embedded Controller "), "{v:?}");
    assert!(v[2].starts_with("  MCS library"), "{v:?}");
    assert!(v[3].starts_with("  SmarPod library: "), "{v:?}");
    let st = ask("%info status", 10);
    let names: Vec<&str> = st.split("\r\n").take(9).map(|l| l.split(':').next().unwrap()).collect();
    assert_eq!(
        names,
        [
            "Status",
            "System Time",
            "Temperature",
            "CPU Load",
            "Network IO",
            "IP address",
            "Connected network client",
            "Serial IO",
            "Low-Level"
        ]
    );
    assert!(st.ends_with("Low-Level: 0\r\n\r\n"), "{st:?}");
    let u = ask("%info units", 2);
    assert!(u.starts_with("units:\r\n  u0: smarpod #0"), "{u:?}");
    assert_eq!(ask("%echo (Reference response)", 1), "(Reference response)\r\n");
    assert_eq!(ask("mov 0.5m 0.5m -1m 2 -2 -2", 1), "!0\r\n");
    let p: Vec<f64> = ask("pos?", 1).split_whitespace().map(|x| x.parse().unwrap()).collect();
    assert_eq!(p, [0.0005, 0.0005, -0.001, 2.0, -2.0, -2.0]);
    assert_eq!(ask("mov 0.0005 0.0005 -0.001 2 -2 -2", 1), "!0\r\n", "bare numbers are metres");
    assert_eq!(ask("mov 7m 0 0 0 0 0", 1), "!551\r\n");
    assert_eq!(ask("%unit?", 1), "0\r\n");
}

/// The driver waits for the controller's closed loop: `mst?` says moving (2) through the
/// travel and the settle after it, and the driver's wait ends only once it has said stopped,
/// never before travel + settle.
#[test]
fn the_driver_waits_through_the_controllers_settle() {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    let settle = Duration::from_millis(80);
    let emu = Emulator::new(TravelLimits::table1(), 0.01, true).with_settle(settle);
    let emu = Arc::new(Mutex::new(emu));
    std::thread::spawn(move || serve_tcp(l, emu));
    let mut d = driver(&addr);
    d.start().unwrap();
    // 100 µm at 10 mm/s: 10 ms of travel, then 80 ms of settle.
    let t = Instant::now();
    d.move_to(&Pose { x: 100e-6, ..Pose::ZERO }).unwrap();
    std::thread::sleep(Duration::from_millis(40));
    assert_eq!(d.motion().unwrap(), MotionState::Moving, "at the target, still settling: moving");
    d.wait_settled(Duration::from_secs(2)).unwrap();
    assert!(t.elapsed() >= Duration::from_millis(10) + settle, "settled after {:?}", t.elapsed());
    assert_eq!(d.motion().unwrap(), MotionState::Stopped);
}
