//! The SmarAct SmarPod driver over its ASCII command set, on any [`LineTransport`], as the
//! public records show the controller (the EPICS drivers `klauer/smarpod`, file
//! `SmarPodSup/devSmarPod.proto`, and `NSLS2/SmarPod`, with the C library's `SmarPod.h`).
//!
//! - [`reply`]: reply lines classified, error codes, poses written, `%info` read.
//! - [`link`]: requests and replies kept together (multi-line replies, long operations,
//!   resynchronisation after a timeout).
//!
//! The protocol: lines end in CR LF; at start-up a client sends `%set lineend-format 0` (CR LF)
//! and `%set number-format 0` (automatic fixed or scientific numbers) and expects `!0` to each
//! ([`SmarPod::start`]). `pos?` answers `x y z rx ry rz` in metres and degrees; `mov` takes the
//! same six numbers, a translation with the `m` suffix being millimetres (`mov 0.5m 0.5m -1m 2
//! -2 -2`), and answers `!0` or `!N`; `mst?` answers the motion state (0 stopped, 1 holding,
//! 2 moving, 3 calibrating, 4 referencing, 5 standby); `ref` and `cal` answer only when done;
//! `stop`, `ref?`, `rea? x y z rx ry rz`, `piv x y z`, `piv?`, `pvm 0|1`, `vel v`, `vel?`,
//! `acc a`, `acc?`, `%code? N` (error text), `%echo text`, `%info version|status|units`.
//!
//! Units: the driver converts at this edge; metres stay metres and degrees become radians
//! inside. Rotation convention: the SmarPod's, R = Rz Ry Rx about the pivot (see
//! `photoservo_core::pose`); pivot mode 0 is "relative" (the pivot follows the plate), 1 "fixed".
//!
//! The link is shared with the driver's [`Halt`] handle under a lock held for one request and
//! its reply: a halt from another thread waits at most for the exchange in flight (bounded by
//! the request timeout; a long operation only runs at start-up, before any halt can come),
//! then sends `stop`.

mod link;
pub mod reply;

pub use reply::{Reply, code_error, error_text, format_pose, parse_length, parse_reply};

use crate::stage::{ControllerInfo, Halt, MotionState, Stage, StageError, TravelLimits};
use crate::transport::LineTransport;
use link::Link;
use photoservo_core::Pose;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long the driver waits for a request's reply, and for `ref` or `cal` (which answer only
/// when done; the EPICS driver waits 15 s, a SmarPod's referencing can take longer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timeouts {
    pub request: Duration,
    pub long: Duration,
}

impl Timeouts {
    pub fn new(request: Duration) -> Self {
        Timeouts { request, long: Duration::from_secs(60) }
    }
}

/// The driver.
pub struct SmarPod<T: LineTransport> {
    link: Arc<Mutex<Link<T>>>,
    timeouts: Timeouts,
    limits: TravelLimits,
    version: Vec<String>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn expect_ok(cmd: &str, r: Reply) -> Result<(), StageError> {
    match r {
        Reply::Status(0) => Ok(()),
        Reply::Status(c) => Err(code_error(c)),
        other => Err(unexpected(cmd, &other)),
    }
}

/// `stop` from another thread (see the module doc).
struct SmarPodHalt<T: LineTransport> {
    link: Arc<Mutex<Link<T>>>,
}

impl<T: LineTransport> Halt for SmarPodHalt<T> {
    fn halt(&self) -> Result<(), StageError> {
        let r = lock(&self.link).request("stop")?;
        expect_ok("stop", r)
    }
}

impl<T: LineTransport> SmarPod<T> {
    /// A driver on `transport`; call [`SmarPod::start`] before anything else on a real
    /// controller.
    pub fn new(transport: T, timeouts: Timeouts, limits: TravelLimits) -> Self {
        SmarPod {
            link: Arc::new(Mutex::new(Link::new(transport, timeouts.request))),
            timeouts,
            limits,
            version: vec![],
        }
    }

    /// The start-up sequence of the records: input left from before dropped, CR LF line ends
    /// and automatic number format set (each answered `!0`), then `%info version` read and
    /// kept. Returns what the controller says of itself.
    pub fn start(&mut self) -> Result<ControllerInfo, StageError> {
        lock(&self.link).discard_input();
        self.command("%set lineend-format 0")?;
        self.command("%set number-format 0")?;
        self.version = reply::parse_version(&self.lines("%info version")?);
        self.info()
    }

    /// `%info version` as read at start-up, and `%info status` read now.
    pub fn info(&mut self) -> Result<ControllerInfo, StageError> {
        let status = reply::parse_status(&self.lines("%info status")?);
        Ok(ControllerInfo { version: self.version.clone(), status })
    }

    /// Replies owed by requests that timed out (paid before the next request).
    pub fn owed(&self) -> u32 {
        lock(&self.link).owed()
    }

    fn request(&mut self, cmd: &str) -> Result<Reply, StageError> {
        lock(&self.link).request(cmd)
    }

    fn lines(&mut self, cmd: &str) -> Result<Vec<String>, StageError> {
        lock(&self.link).request_lines(cmd)
    }

    /// A command answered by `!0`.
    fn command(&mut self, cmd: &str) -> Result<(), StageError> {
        let r = self.request(cmd)?;
        expect_ok(cmd, r)
    }

    /// A query answered by `n` numbers.
    fn values(&mut self, cmd: &str, n: usize) -> Result<Vec<f64>, StageError> {
        match self.request(cmd)? {
            Reply::Values(v) if v.len() == n => Ok(v),
            Reply::Status(c) if c != 0 => Err(code_error(c)),
            other => Err(unexpected(cmd, &other)),
        }
    }

    /// References the stage (it moves); returns when the controller says it is done.
    pub fn reference(&mut self) -> Result<(), StageError> {
        let long = self.timeouts.long;
        lock(&self.link).long_command("ref", long)
    }
    pub fn is_referenced(&mut self) -> Result<bool, StageError> {
        Ok(self.values("ref?", 1)?[0] != 0.0)
    }
    /// Calibrates the sensors; returns when the controller says it is done.
    pub fn calibrate(&mut self) -> Result<(), StageError> {
        let long = self.timeouts.long;
        lock(&self.link).long_command("cal", long)
    }
    /// Whether the controller can reach `q` (its own kinematics, beyond the travel box).
    pub fn reachable(&mut self, q: &Pose) -> Result<bool, StageError> {
        Ok(self.values(&format!("rea? {}", format_pose(q)), 1)?[0] != 0.0)
    }
    /// The pivot point, metres (sent in millimetres).
    pub fn set_pivot(&mut self, p: [f64; 3]) -> Result<(), StageError> {
        self.command(&format!("piv {:.7}m {:.7}m {:.7}m", p[0] * 1e3, p[1] * 1e3, p[2] * 1e3))
    }
    /// The pivot point, metres (`piv?` answers metres).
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
    /// The version lines read at start-up.
    pub fn version(&self) -> &[String] {
        &self.version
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
        Arc::new(SmarPodHalt { link: self.link.clone() })
    }

    fn controller(&mut self) -> Result<Option<ControllerInfo>, StageError> {
        self.info().map(Some)
    }
}
