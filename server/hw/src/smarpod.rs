//! The SmarAct SmarPod driver over its ASCII command set, on any [`LineTransport`].
//!
//! The controller works on whole 6-DoF poses, in metres and degrees: `pos?` answers
//! `x y z rx ry rz`; `mov x y z rx ry rz` answers `!0` or `!N`; `mst?` answers the motion state
//! (0 stopped, 1 holding, 2 moving, 3 calibrating, 4 referencing, 5 standby); `stop`, `ref`,
//! `ref?`, `cal`, `rea? x y z rx ry rz`, `piv x y z`, `piv?`, `pvm 0|1`, `vel v`, `vel?`,
//! `acc a`, `acc?`, `%code? N` (error text), `%info version`. Error codes include 5
//! communication, 11 timeout, 514 stopped, 515 busy, 550 not referenced, 551 pose unreachable,
//! 553 end stop.
//!
//! Units: the driver converts at this edge, metres stay metres and degrees become radians
//! inside. Rotation convention: the SmarPod's, R = Rz Ry Rx about the pivot (see
//! `photoservo_core::pose`); pivot mode 0 is "relative" (the pivot follows the plate), 1 "fixed".
//!
//! Every request has a timeout; after one, pending input is discarded so that a late reply is
//! not taken for the next one.
//!
//! The transport is shared with the driver's [`Halt`] handle under a lock held for one request
//! and its reply: a halt from another thread waits at most for the exchange in flight (bounded
//! by the request timeout), then sends `stop`.

use crate::stage::{Halt, MotionState, Stage, StageError, TravelLimits};
use crate::transport::{LineTransport, TransportError};
use photoservo_core::Pose;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// A reply line, classified. Parsing never panics, whatever the bytes.
#[derive(Clone, Debug, PartialEq)]
pub enum Reply {
    /// `!N`: 0 is success.
    Status(i32),
    /// Whitespace-separated numbers.
    Values(Vec<f64>),
    /// Anything else (error texts, version strings, garbage).
    Text(String),
}

pub fn parse_reply(line: &str) -> Reply {
    let t = line.trim();
    if let Some(code) = t.strip_prefix('!') {
        return match code.trim().parse::<i32>() {
            Ok(c) => Reply::Status(c),
            Err(_) => Reply::Text(t.to_string()),
        };
    }
    let parts: Vec<&str> = t.split_whitespace().collect();
    if !parts.is_empty() {
        let vals: Result<Vec<f64>, _> = parts.iter().map(|p| p.parse::<f64>()).collect();
        if let Ok(v) = vals {
            if v.iter().all(|x| x.is_finite()) {
                return Reply::Values(v);
            }
        }
    }
    Reply::Text(t.to_string())
}

/// The controller's text for an error code.
pub fn error_text(code: i32) -> &'static str {
    match code {
        0 => "no error",
        1 => "syntax error or unknown command",
        2 => "invalid parameter",
        5 => "communication error",
        11 => "timeout",
        514 => "stopped",
        515 => "busy",
        550 => "not referenced",
        551 => "pose unreachable",
        553 => "end stop reached",
        _ => "unknown error",
    }
}

/// The typed error for a controller code.
pub fn code_error(code: i32) -> StageError {
    match code {
        550 => StageError::NotReferenced,
        551 => StageError::Unreachable,
        553 => StageError::EndStop,
        5 => StageError::Disconnected("controller reports a communication error (5)".into()),
        c => StageError::Controller { code: c, text: error_text(c).into() },
    }
}

fn transport_error(e: TransportError, timeout: Duration) -> StageError {
    match e {
        TransportError::Timeout(_) => StageError::Timeout(timeout),
        TransportError::Disconnected(m) => StageError::Disconnected(m),
        TransportError::LineTooLong(n) => {
            StageError::Controller { code: -1, text: format!("reply longer than {n} bytes") }
        }
    }
}

/// Formats a pose for `mov` / `rea?`: metres to 0.1 nm, degrees to 1e-8°.
pub fn format_pose(q: &Pose) -> String {
    format!(
        "{:.10} {:.10} {:.10} {:.8} {:.8} {:.8}",
        q.x,
        q.y,
        q.z,
        q.rx.to_degrees(),
        q.ry.to_degrees(),
        q.rz.to_degrees()
    )
}

/// The driver.
pub struct SmarPod<T: LineTransport> {
    transport: Arc<Mutex<T>>,
    timeout: Duration,
    limits: TravelLimits,
}

/// One request line and its reply line, under the transport's lock.
fn exchange<T: LineTransport>(transport: &Mutex<T>, timeout: Duration, cmd: &str) -> Result<Reply, StageError> {
    let mut t = transport.lock().unwrap_or_else(|p| p.into_inner());
    t.send_line(cmd).map_err(|e| transport_error(e, timeout))?;
    match t.read_line(timeout) {
        Ok(l) => Ok(parse_reply(&l)),
        Err(e) => {
            if matches!(e, TransportError::Timeout(_)) {
                t.discard_input();
            }
            Err(transport_error(e, timeout))
        }
    }
}

/// `stop` from another thread (see the module doc).
struct SmarPodHalt<T: LineTransport> {
    transport: Arc<Mutex<T>>,
    timeout: Duration,
}

impl<T: LineTransport> Halt for SmarPodHalt<T> {
    fn halt(&self) -> Result<(), StageError> {
        match exchange(&self.transport, self.timeout, "stop")? {
            Reply::Status(0) => Ok(()),
            Reply::Status(c) => Err(code_error(c)),
            other => Err(unexpected("stop", &other)),
        }
    }
}

impl<T: LineTransport> SmarPod<T> {
    pub fn new(transport: T, timeout: Duration, limits: TravelLimits) -> Self {
        SmarPod { transport: Arc::new(Mutex::new(transport)), timeout, limits }
    }

    fn request(&mut self, cmd: &str) -> Result<Reply, StageError> {
        exchange(&self.transport, self.timeout, cmd)
    }

    /// A command answered by `!0`.
    fn command(&mut self, cmd: &str) -> Result<(), StageError> {
        match self.request(cmd)? {
            Reply::Status(0) => Ok(()),
            Reply::Status(c) => Err(code_error(c)),
            other => Err(unexpected(cmd, &other)),
        }
    }

    /// A query answered by `n` numbers.
    fn values(&mut self, cmd: &str, n: usize) -> Result<Vec<f64>, StageError> {
        match self.request(cmd)? {
            Reply::Values(v) if v.len() == n => Ok(v),
            Reply::Status(c) if c != 0 => Err(code_error(c)),
            other => Err(unexpected(cmd, &other)),
        }
    }

    pub fn reference(&mut self) -> Result<(), StageError> {
        self.command("ref")
    }
    pub fn is_referenced(&mut self) -> Result<bool, StageError> {
        Ok(self.values("ref?", 1)?[0] != 0.0)
    }
    pub fn calibrate(&mut self) -> Result<(), StageError> {
        self.command("cal")
    }
    /// Whether the controller can reach `q` (its own kinematics, beyond the travel box).
    pub fn reachable(&mut self, q: &Pose) -> Result<bool, StageError> {
        Ok(self.values(&format!("rea? {}", format_pose(q)), 1)?[0] != 0.0)
    }
    /// The pivot point, metres.
    pub fn set_pivot(&mut self, p: [f64; 3]) -> Result<(), StageError> {
        self.command(&format!("piv {:.10} {:.10} {:.10}", p[0], p[1], p[2]))
    }
    pub fn pivot(&mut self) -> Result<[f64; 3], StageError> {
        let v = self.values("piv?", 3)?;
        Ok([v[0], v[1], v[2]])
    }
    /// 0 relative (the pivot follows the plate), 1 fixed.
    pub fn set_pivot_mode(&mut self, fixed: bool) -> Result<(), StageError> {
        self.command(if fixed { "pvm 1" } else { "pvm 0" })
    }
    /// Speed, m/s.
    pub fn set_speed(&mut self, v: f64) -> Result<(), StageError> {
        self.command(&format!("vel {v:.9}"))
    }
    pub fn speed(&mut self) -> Result<f64, StageError> {
        Ok(self.values("vel?", 1)?[0])
    }
    /// Acceleration, m/s².
    pub fn set_acceleration(&mut self, a: f64) -> Result<(), StageError> {
        self.command(&format!("acc {a:.9}"))
    }
    pub fn acceleration(&mut self) -> Result<f64, StageError> {
        Ok(self.values("acc?", 1)?[0])
    }
    /// The controller's text for an error code.
    pub fn code_text(&mut self, code: i32) -> Result<String, StageError> {
        match self.request(&format!("%code? {code}"))? {
            Reply::Text(t) => Ok(t),
            Reply::Values(v) => Ok(v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" ")),
            Reply::Status(c) => Err(code_error(c)),
        }
    }
    pub fn version(&mut self) -> Result<String, StageError> {
        match self.request("%info version")? {
            Reply::Status(c) if c != 0 => Err(code_error(c)),
            Reply::Text(t) => Ok(t),
            other => Err(unexpected("%info version", &other)),
        }
    }
}

fn unexpected(cmd: &str, r: &Reply) -> StageError {
    StageError::Controller { code: -1, text: format!("unexpected reply to {cmd:?}: {r:?}") }
}

impl<T: LineTransport + 'static> Stage for SmarPod<T> {
    fn limits(&self) -> TravelLimits {
        self.limits
    }

    fn pose(&mut self) -> Result<Pose, StageError> {
        let v = self.values("pos?", 6)?;
        Ok(Pose { x: v[0], y: v[1], z: v[2], rx: v[3].to_radians(), ry: v[4].to_radians(), rz: v[5].to_radians() })
    }

    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        self.limits.check(target)?;
        self.command(&format!("mov {}", format_pose(target)))
    }

    fn motion(&mut self) -> Result<MotionState, StageError> {
        let v = self.values("mst?", 1)?;
        Ok(match v[0] as i64 {
            0 => MotionState::Stopped,
            1 => MotionState::Holding,
            2 => MotionState::Moving,
            3 => MotionState::Calibrating,
            4 => MotionState::Referencing,
            5 => MotionState::Standby,
            other => {
                return Err(StageError::Controller { code: -1, text: format!("unknown motion state {other}") });
            }
        })
    }

    fn stop(&mut self) -> Result<(), StageError> {
        self.command("stop")
    }

    fn halt_handle(&self) -> Arc<dyn Halt> {
        Arc::new(SmarPodHalt { transport: self.transport.clone(), timeout: self.timeout })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_classified() {
        assert_eq!(parse_reply("!0\r"), Reply::Status(0));
        assert_eq!(parse_reply(" !551 "), Reply::Status(551));
        assert_eq!(parse_reply("0.001 -2e-4 0 1.5 -2 3"), Reply::Values(vec![0.001, -2e-4, 0.0, 1.5, -2.0, 3.0]));
        assert_eq!(parse_reply("!x"), Reply::Text("!x".into()));
        assert_eq!(parse_reply("1 2 NaN"), Reply::Text("1 2 NaN".into()));
        assert_eq!(parse_reply(""), Reply::Text(String::new()));
    }
}
