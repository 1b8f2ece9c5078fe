//! An emulator of the SmarPod controller's ASCII protocol, written from the public records of
//! the real one (the EPICS drivers `klauer/smarpod` and `NSLS2/SmarPod`, the C library's
//! `SmarPod.h`), not from our driver: the seed's Table I travel, a finite speed (`mst?` reports
//! 2, moving, for distance / speed seconds and then for the closed loop's settle, until the
//! position is reached: a driver that waits for `mst?` to leave 2 waits for both), and the
//! records' replies:
//! - line ends: LF until `%set lineend-format 0` sets CR LF (what the real controller uses
//!   before that is not on record; a driver must take both); `%set number-format 0` → `!0`;
//! - `%info version` → `Versions:` and three indented lines; `%info status` → ten lines
//!   (`Status: ready`, `System Time`, `Temperature`, `CPU Load`, `Network IO`, `IP address`,
//!   `Connected network client`, `Serial IO`, `Low-Level`, then an empty line); `%info units`
//!   → two; `%echo text` → text; `%unit?` → 0;
//! - `ref` and `cal` answer `!0` only when done, after a configurable time (the requests
//!   behind them on the same line wait, as on a controller that handles one at a time);
//! - lengths with the `m` suffix are millimetres, bare numbers metres; `pos?` answers metres;
//! - the C library's codes: `!550` not referenced, `!551` unreachable, `!515` busy, `!514`
//!   stopped (a `ref` ended by `stop` from another connection), `!2`… for bad parameters.
//!
//! It is a tool for labs without the hardware (`photoservo emulate`) and what the driver's
//! tests run against, over TCP or a pseudo-terminal. For fault tests it also takes `%inject N`
//! (the next `mov` answers `!N`) and `%mute S` (answer nothing for S seconds).

use crate::smarpod::{error_text, parse_length};
use crate::stage::{LinearMove, TravelLimits};
use crate::transport::LineReader;
use photoservo_core::Pose;
use std::io::{ErrorKind, Read, Write};
use std::net::TcpListener;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The emulated controller's state.
#[derive(Debug)]
pub struct Emulator {
    limits: TravelLimits,
    /// Linear speed, m/s (0: instantaneous); a rotation of 1 rad takes as long as 1 mm.
    speed_m_s: f64,
    acc_m_s2: f64,
    referenced: bool,
    referencing_until: Option<Instant>,
    calibrating_until: Option<Instant>,
    calibrated: bool,
    pivot: [f64; 3],
    pivot_fixed: bool,
    motion: LinearMove,
    inject: Option<i32>,
    muted_until: Option<Instant>,
    referencing: Duration,
    calibrating: Duration,
    /// After a move's travel, how long `mst?` still says moving (the closed loop settling).
    settle: Duration,
    /// CR LF after `%set lineend-format 0`; LF before.
    crlf: bool,
    /// Bytes in and out, as `%info status` reports them.
    bytes_in: u64,
    bytes_out: u64,
    started: Instant,
}

/// What a request gets: its reply lines, written once `after` (a long operation) has passed.
#[derive(Debug, PartialEq)]
pub struct Answer {
    pub lines: Vec<String>,
    /// `ref`/`cal`: the reply waits for the operation; [`Emulator::finish`] then says how it ended.
    pub after: Option<Instant>,
}

impl Answer {
    fn line(l: impl Into<String>) -> Self {
        Answer { lines: vec![l.into()], after: None }
    }
    fn none() -> Self {
        Answer { lines: vec![], after: None }
    }
}

impl Emulator {
    pub fn new(limits: TravelLimits, speed_m_s: f64, referenced: bool) -> Self {
        Emulator {
            limits,
            speed_m_s,
            acc_m_s2: 0.01,
            referenced,
            referencing_until: None,
            calibrating_until: None,
            calibrated: true,
            pivot: [0.0; 3],
            pivot_fixed: false,
            motion: LinearMove::hold(Pose::ZERO),
            inject: None,
            muted_until: None,
            referencing: Duration::from_millis(200),
            calibrating: Duration::from_millis(100),
            settle: Duration::ZERO,
            crlf: false,
            bytes_in: 0,
            bytes_out: 0,
            started: Instant::now(),
        }
    }

    /// How long `ref` and `cal` take (200 ms and 100 ms unless set).
    pub fn with_durations(mut self, referencing: Duration, calibrating: Duration) -> Self {
        self.referencing = referencing;
        self.calibrating = calibrating;
        self
    }

    /// The closed loop's settle after each move's travel (none unless set).
    pub fn with_settle(mut self, settle: Duration) -> Self {
        self.settle = settle;
        self
    }

    /// Whether a move's travel or its settle is under way at `now`.
    fn moving(&self, now: Instant) -> bool {
        let m = &self.motion;
        m.at(now).1 || (!m.duration.is_zero() && now < m.start + m.duration + self.settle)
    }

    /// The line end of the replies now.
    pub fn line_end(&self) -> &'static str {
        if self.crlf { "\r\n" } else { "\n" }
    }

    /// How a long operation ended, once its time has passed: `!0`, or `!514` when a `stop`
    /// (from another connection) ended it first.
    pub fn finish(&mut self, was: &str) -> String {
        let _ = self.busy_state();
        match was {
            "ref" if self.referenced => "!0".into(),
            "cal" if self.calibrated => "!0".into(),
            _ => "!514".into(),
        }
    }

    fn now_pose(&self) -> (Pose, bool) {
        self.motion.at(Instant::now())
    }

    /// The true pose of the plate (for a simulated camera watching the emulated stage).
    pub fn true_pose(&self) -> Pose {
        self.now_pose().0
    }

    fn busy_state(&mut self) -> Option<i32> {
        let now = Instant::now();
        if let Some(t) = self.referencing_until {
            if now < t {
                return Some(4);
            }
            self.referencing_until = None;
            self.referenced = true;
        }
        if let Some(t) = self.calibrating_until {
            if now < t {
                return Some(3);
            }
            self.calibrating_until = None;
            self.calibrated = true;
        }
        None
    }

    fn in_travel(&self, q: &Pose) -> bool {
        self.limits.check(q).is_ok()
    }

    /// Six numbers: three lengths (`m` suffix: millimetres; bare: metres), three angles in degrees.
    fn six(args: &[&str]) -> Option<Pose> {
        if args.len() != 6 {
            return None;
        }
        let t: Vec<f64> = args[..3].iter().map(|a| parse_length(a)).collect::<Option<_>>()?;
        let r: Vec<f64> =
            args[3..].iter().map(|a| a.parse::<f64>().ok().filter(|x| x.is_finite())).collect::<Option<_>>()?;
        Some(Pose { x: t[0], y: t[1], z: t[2], rx: r[0].to_radians(), ry: r[1].to_radians(), rz: r[2].to_radians() })
    }

    /// `pos?`: metres and degrees, numbers in the automatic format.
    fn format_pose(q: &Pose) -> String {
        let a = q.to_array();
        format!("{} {} {} {} {} {}", a[0], a[1], a[2], a[3].to_degrees(), a[4].to_degrees(), a[5].to_degrees())
    }

    fn status_lines(&self) -> Vec<String> {
        let up = self.started.elapsed().as_secs();
        vec![
            "Status: ready".into(),
            format!("System Time: {}d:{}h:{}s", up / 86_400, (up % 86_400) / 3600, up % 3600),
            "Temperature: 41.00".into(),
            "CPU Load: 0.00".into(),
            format!("Network IO: ok ({} bytes read, {} bytes written, 1 connections)", self.bytes_in, self.bytes_out),
            "IP address: 127.0.0.1".into(),
            "Connected network client: 127.0.0.1".into(),
            "Serial IO: ok (0 bytes read, 0 bytes written)".into(),
            "Low-Level: 0".into(),
            String::new(),
        ]
    }

    fn move_duration(&self, from: &Pose, to: &Pose) -> Duration {
        if self.speed_m_s <= 0.0 {
            return Duration::ZERO;
        }
        let d = to.minus(from);
        // Rotations: 1 rad costs as much as 1 mm of travel.
        let dist = d.translation().norm().max(d.angles().abs().max() * 1e-3);
        Duration::from_secs_f64(dist / self.speed_m_s)
    }

    /// Whether the emulator is answering (not muted by `%mute`).
    pub fn answering(&mut self) -> bool {
        match self.muted_until {
            Some(t) if Instant::now() < t => false,
            _ => {
                self.muted_until = None;
                true
            }
        }
    }

    /// Handles one request line; returns its reply lines (without their line ends). An empty
    /// line gets no reply.
    pub fn handle(&mut self, line: &str) -> Answer {
        self.bytes_in += line.len() as u64 + 2;
        let a = self.reply(line);
        self.bytes_out += a.lines.iter().map(|l| l.len() as u64 + 2).sum::<u64>();
        a
    }

    fn reply(&mut self, line: &str) -> Answer {
        let mut parts = line.split_whitespace();
        let Some(cmd) = parts.next() else { return Answer::none() };
        let args: Vec<&str> = parts.collect();
        if cmd == "%echo" {
            return Answer::line(line.trim_start().strip_prefix("%echo").unwrap_or("").trim());
        }
        match (cmd, args.as_slice()) {
            ("ref", []) => {
                self.referenced = false;
                let until = Instant::now() + self.referencing;
                self.referencing_until = Some(until);
                Answer { lines: vec![], after: Some(until) }
            }
            ("cal", []) => {
                self.calibrated = false;
                let until = Instant::now() + self.calibrating;
                self.calibrating_until = Some(until);
                Answer { lines: vec![], after: Some(until) }
            }
            ("%info", ["version"]) => Answer {
                lines: vec![
                    "Versions:".into(),
                    format!("  SmarAct Embedded Controller 1.1.1 photoservo emulator {}", env!("CARGO_PKG_VERSION")),
                    "  MCS library".into(),
                    "  SmarPod library: 1.4.9".into(),
                ],
                after: None,
            },
            ("%info", ["status"]) => Answer { lines: self.status_lines(), after: None },
            ("%info", ["units"]) => Answer {
                lines: vec!["units:".into(), "  u0: smarpod #0: model 10001, mcs #0 (id 3155076337) (active)".into()],
                after: None,
            },
            _ => Answer::line(self.one_line(cmd, &args)),
        }
    }

    /// The requests answered by one line.
    fn one_line(&mut self, cmd: &str, args: &[&str]) -> String {
        let state = self.busy_state();
        let ok = "!0".to_string();
        match (cmd, args) {
            ("pos?", []) => Self::format_pose(&self.now_pose().0),
            ("mov", a) => {
                let Some(q) = Self::six(a) else { return "!2".into() };
                if let Some(c) = self.inject.take() {
                    return format!("!{c}");
                }
                if state.is_some() {
                    return "!515".into();
                }
                if !self.referenced {
                    return "!550".into();
                }
                if !self.in_travel(&q) {
                    return "!551".into();
                }
                let from = self.now_pose().0;
                self.motion =
                    LinearMove { from, to: q, start: Instant::now(), duration: self.move_duration(&from, &q) };
                ok
            }
            ("mst?", []) => match state {
                Some(s) => s.to_string(),
                None => {
                    if self.moving(Instant::now()) {
                        "2".into()
                    } else {
                        "0".into()
                    }
                }
            },
            ("stop", []) => {
                let here = self.now_pose().0;
                self.motion = LinearMove::hold(here);
                self.referencing_until = None;
                self.calibrating_until = None;
                ok
            }
            ("ref?", []) => if self.referenced { "1" } else { "0" }.into(),
            ("rea?", a) => match Self::six(a) {
                Some(q) => if self.in_travel(&q) { "1" } else { "0" }.into(),
                None => "!2".into(),
            },
            ("piv", a) if a.len() == 3 => {
                let v: Option<Vec<f64>> = a.iter().map(|x| parse_length(x)).collect();
                match v {
                    Some(_) if self.now_pose().1 => "!515".into(),
                    Some(v) => {
                        self.pivot = [v[0], v[1], v[2]];
                        ok
                    }
                    None => "!2".into(),
                }
            }
            ("piv?", []) => format!("{} {} {}", self.pivot[0], self.pivot[1], self.pivot[2]),
            ("pvm", [m]) => match *m {
                "0" => {
                    self.pivot_fixed = false;
                    ok
                }
                "1" => {
                    self.pivot_fixed = true;
                    ok
                }
                _ => "!2".into(),
            },
            ("pvm?", []) => if self.pivot_fixed { "1" } else { "0" }.into(),
            ("vel", [v]) => match v.parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => {
                    self.speed_m_s = v;
                    ok
                }
                _ => "!2".into(),
            },
            ("vel?", []) => format!("{}", self.speed_m_s),
            ("acc", [a]) => match a.parse::<f64>() {
                Ok(a) if a.is_finite() && a >= 0.0 => {
                    self.acc_m_s2 = a;
                    ok
                }
                _ => "!2".into(),
            },
            ("acc?", []) => format!("{}", self.acc_m_s2),
            ("%code?", [n]) => match n.parse::<i32>() {
                Ok(c) => error_text(c).into(),
                Err(_) => "!2".into(),
            },
            ("%set", ["lineend-format", "0"]) => {
                self.crlf = true;
                ok
            }
            ("%set", ["lineend-format", _]) => "!4".into(),
            ("%set", ["number-format", "0"]) => ok,
            ("%set", ["number-format", _]) => "!4".into(),
            ("%unit?", []) => "0".into(),
            ("%unit", ["0"]) => ok,
            ("%unit", [_]) => "!506".into(),
            ("%inject", [n]) => match n.parse::<i32>() {
                Ok(c) => {
                    self.inject = Some(c);
                    ok
                }
                Err(_) => "!2".into(),
            },
            ("%mute", [s]) => match s.parse::<f64>() {
                Ok(s) if s.is_finite() && s >= 0.0 => {
                    self.muted_until = Some(Instant::now() + Duration::from_secs_f64(s));
                    ok
                }
                _ => "!2".into(),
            },
            _ => "!1".into(),
        }
    }
}

/// Serves one byte stream (a TCP connection or a pseudo-terminal master) until it closes. A
/// long operation's reply is written when it is done; the lines behind it wait.
pub fn serve_stream<S: Read + Write>(emu: &Arc<Mutex<Emulator>>, stream: &mut S) {
    let mut reader = LineReader::default();
    let mut chunk = [0u8; 512];
    loop {
        while let Some(line) = reader.take_line() {
            let (answer, end) = {
                let mut e = emu.lock().expect("emulator lock");
                if !e.answering() {
                    continue;
                }
                (e.handle(&line), e.line_end())
            };
            let mut lines = answer.lines;
            if let Some(t) = answer.after {
                std::thread::sleep(t.saturating_duration_since(Instant::now()));
                lines.push(emu.lock().expect("emulator lock").finish(line.trim()));
            }
            let out: String = lines.iter().map(|l| format!("{l}{end}")).collect();
            if stream.write_all(out.as_bytes()).and_then(|_| stream.flush()).is_err() {
                return;
            }
        }
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => reader.push(&chunk[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
            Err(_) => return,
        }
    }
}

/// Accepts TCP connections forever, one thread each, all on the same controller.
pub fn serve_tcp(listener: TcpListener, emu: Arc<Mutex<Emulator>>) {
    for conn in listener.incoming() {
        let Ok(mut s) = conn else { continue };
        let emu = emu.clone();
        s.set_nodelay(true).ok();
        std::thread::spawn(move || serve_stream(&emu, &mut s));
    }
}

/// Serves on a new pseudo-terminal pair; returns the path of the end a driver opens.
#[cfg(unix)]
pub fn serve_pty(emu: Arc<Mutex<Emulator>>) -> std::io::Result<String> {
    use serialport::SerialPort;
    let (mut master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::other)?;
    let _ = master.set_timeout(Duration::from_millis(50));
    let path = slave.name().unwrap_or_default();
    std::thread::spawn(move || {
        // Keep the slave end open so that the master does not see a hang-up between clients.
        let _keep = slave;
        loop {
            serve_stream(&emu, &mut master);
            std::thread::sleep(Duration::from_millis(50));
        }
    });
    Ok(path)
}
