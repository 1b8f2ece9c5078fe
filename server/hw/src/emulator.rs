//! An emulator of the SmarPod controller's ASCII protocol (see [`crate::smarpod`]), with the
//! seed's Table I travel, a finite speed (`mst?` reports 2 for distance / speed seconds), a
//! referencing state, and the real controller's refusals (`!550` not referenced, `!551`
//! unreachable, `!515` busy). It is a tool for labs without the hardware (`photoservo emulate`)
//! and what the driver's tests run against, over TCP or a pseudo-terminal.
//!
//! For fault tests it also takes `%inject N` (the next `mov` answers `!N`) and `%mute S` (answer
//! nothing for S seconds).

use crate::smarpod::{error_text, format_pose};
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
    pivot: [f64; 3],
    pivot_fixed: bool,
    motion: LinearMove,
    inject: Option<i32>,
    muted_until: Option<Instant>,
}

/// How long referencing and calibrating take.
const REFERENCING: Duration = Duration::from_millis(200);
const CALIBRATING: Duration = Duration::from_millis(100);

impl Emulator {
    pub fn new(limits: TravelLimits, speed_m_s: f64, referenced: bool) -> Self {
        Emulator {
            limits,
            speed_m_s,
            acc_m_s2: 0.01,
            referenced,
            referencing_until: None,
            calibrating_until: None,
            pivot: [0.0; 3],
            pivot_fixed: false,
            motion: LinearMove::hold(Pose::ZERO),
            inject: None,
            muted_until: None,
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
        }
        None
    }

    fn in_travel(&self, q: &Pose) -> bool {
        self.limits.check(q).is_ok()
    }

    fn six(args: &[&str]) -> Option<Pose> {
        if args.len() != 6 {
            return None;
        }
        let v: Vec<f64> =
            args.iter().map(|a| a.parse::<f64>().ok().filter(|x| x.is_finite())).collect::<Option<_>>()?;
        Some(Pose { x: v[0], y: v[1], z: v[2], rx: v[3].to_radians(), ry: v[4].to_radians(), rz: v[5].to_radians() })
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

    /// Handles one request line; returns the reply line (without its line ending).
    pub fn handle(&mut self, line: &str) -> String {
        let mut parts = line.split_whitespace();
        let Some(cmd) = parts.next() else { return "!1".into() };
        let args: Vec<&str> = parts.collect();
        let state = self.busy_state();
        let ok = "!0".to_string();
        match (cmd, args.as_slice()) {
            ("pos?", []) => {
                let q = self.now_pose().0;
                format_pose(&q)
            }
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
                    if self.now_pose().1 {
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
            ("ref", []) => {
                self.referenced = false;
                self.referencing_until = Some(Instant::now() + REFERENCING);
                ok
            }
            ("ref?", []) => if self.referenced { "1" } else { "0" }.into(),
            ("cal", []) => {
                self.calibrating_until = Some(Instant::now() + CALIBRATING);
                ok
            }
            ("rea?", a) => match Self::six(a) {
                Some(q) => if self.in_travel(&q) { "1" } else { "0" }.into(),
                None => "!2".into(),
            },
            ("piv", a) if a.len() == 3 => {
                let v: Option<Vec<f64>> = a.iter().map(|x| x.parse::<f64>().ok().filter(|f| f.is_finite())).collect();
                match v {
                    Some(_) if self.now_pose().1 => "!515".into(),
                    Some(v) => {
                        self.pivot = [v[0], v[1], v[2]];
                        ok
                    }
                    None => "!2".into(),
                }
            }
            ("piv?", []) => format!("{:.10} {:.10} {:.10}", self.pivot[0], self.pivot[1], self.pivot[2]),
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
            ("vel?", []) => format!("{:.9}", self.speed_m_s),
            ("acc", [a]) => match a.parse::<f64>() {
                Ok(a) if a.is_finite() && a >= 0.0 => {
                    self.acc_m_s2 = a;
                    ok
                }
                _ => "!2".into(),
            },
            ("acc?", []) => format!("{:.9}", self.acc_m_s2),
            ("%code?", [n]) => match n.parse::<i32>() {
                Ok(c) => error_text(c).into(),
                Err(_) => "!2".into(),
            },
            ("%info", ["version"]) => format!("photoservo SmarPod emulator {}", env!("CARGO_PKG_VERSION")),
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

/// Serves one byte stream (a TCP connection or a pseudo-terminal master) until it closes.
pub fn serve_stream<S: Read + Write>(emu: &Arc<Mutex<Emulator>>, stream: &mut S) {
    let mut reader = LineReader::default();
    let mut chunk = [0u8; 512];
    loop {
        while let Some(line) = reader.take_line() {
            let reply = {
                let mut e = emu.lock().expect("emulator lock");
                if !e.answering() {
                    continue;
                }
                e.handle(&line)
            };
            if stream.write_all(format!("{reply}\r\n").as_bytes()).and_then(|_| stream.flush()).is_err() {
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
