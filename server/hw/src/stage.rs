//! The stage trait, its travel limits and its errors.

use photoservo_core::Pose;
use photoservo_core::pose::AXES;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What the stage is doing (the SmarPod's `mst?` states).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MotionState {
    Stopped,
    Holding,
    Moving,
    /// At the target, its control loop still ringing down (the simulated stage tells it apart;
    /// a SmarPod reports it as moving).
    Settling,
    Calibrating,
    Referencing,
    Standby,
}

impl MotionState {
    /// On the way to a target (or referencing, calibrating): a settle not counted.
    pub fn travelling(self) -> bool {
        matches!(self, MotionState::Moving | MotionState::Calibrating | MotionState::Referencing)
    }
    /// Not at rest yet: travelling, or at the target and ringing down.
    pub fn unsettled(self) -> bool {
        self.travelling() || self == MotionState::Settling
    }
}

/// A value in an error: four decimals, in exponent form when that would print more than a line
/// (1e308 µm).
fn edge(v: f64) -> String {
    if v.abs() >= 1e9 { format!("{v:.4e}") } else { format!("{v:.4}") }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StageError {
    #[error("{axis} = {} {unit} is outside the travel [{min_edge:.4}, {max_edge:.4}] {unit}", edge(*.value_edge))]
    OutOfTravel { axis: &'static str, value_edge: f64, min_edge: f64, max_edge: f64, unit: &'static str },
    #[error("pose unreachable by the stage")]
    Unreachable,
    #[error("stage is not referenced")]
    NotReferenced,
    #[error("stage did not answer within {0:?}")]
    Timeout(Duration),
    #[error("stage disconnected: {0}")]
    Disconnected(String),
    #[error("stage controller error {code}: {text}")]
    Controller { code: i32, text: String },
    #[error("stage reports an end stop")]
    EndStop,
    /// The operator halted the stage while this operation was under way (see [`crate::halt`]).
    #[error("halted by the operator")]
    Halted,
}

/// Travel and closed-loop resolution per axis, SI, in the order x, y, z, θx, θy, θz.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TravelLimits {
    pub min: [f64; 6],
    pub max: [f64; 6],
    pub resolution: [f64; 6],
}

impl TravelLimits {
    /// The seed's Table I (SmarPod 70.42-S-HV): ±6 mm x/y, ±3 mm z, ±10° θx/θy, ±20° θz;
    /// 1 nm and 1 µrad closed-loop resolution.
    pub fn table1() -> Self {
        let (mm, deg) = (1e-3, std::f64::consts::PI / 180.0);
        let max = [6.0 * mm, 6.0 * mm, 3.0 * mm, 10.0 * deg, 10.0 * deg, 20.0 * deg];
        TravelLimits { min: max.map(|v| -v), max, resolution: [1e-9, 1e-9, 1e-9, 1e-6, 1e-6, 1e-6] }
    }

    /// Err naming the first axis outside the travel (values reported in µm and degrees).
    pub fn check(&self, q: &Pose) -> Result<(), StageError> {
        let a = q.to_array();
        for i in 0..6 {
            if !(a[i] >= self.min[i] && a[i] <= self.max[i]) {
                let (k, unit) = if i < 3 { (1e6, "um") } else { (180.0 / std::f64::consts::PI, "deg") };
                return Err(StageError::OutOfTravel {
                    axis: AXES[i],
                    value_edge: a[i] * k,
                    min_edge: self.min[i] * k,
                    max_edge: self.max[i] * k,
                    unit,
                });
            }
        }
        Ok(())
    }

    /// The pose the stage can actually hold: each axis rounded to its resolution, and a pose
    /// inside the travel kept inside it. A limit need not be on the resolution's grid (20° is
    /// 349 065.85 µrad): rounding it to the nearest step would land half a step outside the
    /// travel (20.000 008 6°), and every later move that keeps that axis would be refused, so
    /// a value past the last grid step inside a limit takes that step (the limit itself when
    /// the grid point is within rounding of it).
    pub fn quantize(&self, q: &Pose) -> Pose {
        let a = q.to_array();
        let mut o = [0.0; 6];
        for i in 0..6 {
            let r = self.resolution[i];
            let mut v = (a[i] / r).round() * r;
            if a[i] <= self.max[i] && v > self.max[i] {
                v = ((self.max[i] / r).floor() * r).min(self.max[i]);
            }
            if a[i] >= self.min[i] && v < self.min[i] {
                v = ((self.min[i] / r).ceil() * r).max(self.min[i]);
            }
            o[i] = v;
        }
        Pose::from_array(o)
    }
}

/// A move in a straight line in pose space from `from` to `to`, starting at `start` and taking
/// `duration` (zero: instantaneous). Shared by the simulated stage and the controller emulator.
#[derive(Clone, Copy, Debug)]
pub struct LinearMove {
    pub from: Pose,
    pub to: Pose,
    pub start: Instant,
    pub duration: Duration,
}

impl LinearMove {
    /// Standing still at `q`.
    pub fn hold(q: Pose) -> Self {
        LinearMove { from: q, to: q, start: Instant::now(), duration: Duration::ZERO }
    }
    /// Where the plate is at `now`, and whether it is still moving.
    pub fn at(&self, now: Instant) -> (Pose, bool) {
        let el = now.saturating_duration_since(self.start);
        if el >= self.duration || self.duration.is_zero() {
            return (self.to, false);
        }
        let f = el.as_secs_f64() / self.duration.as_secs_f64();
        (self.from.plus(&(self.to.minus(&self.from).to_vector() * f)), true)
    }
}

/// One `Name: value` line of what a controller says of its state (the SmarPod's `%info status`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StatusLine {
    pub name: String,
    pub value: String,
}

/// What a stage's controller says of itself: its version lines (the SmarPod's `%info version`
/// under `Versions:`) and its status lines, in order.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ControllerInfo {
    pub version: Vec<String>,
    pub status: Vec<StatusLine>,
}

/// Stops a stage from any thread, while the stage's owner may be in the middle of a call on it
/// (waiting for a reply, a settle, a camera). Obtained once from [`Stage::halt_handle`].
pub trait Halt: Send + Sync {
    /// Stops any motion at once; bounded in time like every device call.
    fn halt(&self) -> Result<(), StageError>;
}

/// A 6-DoF positioning stage. `move_to` returns once the move is commanded; poll
/// [`Stage::motion`] or call [`Stage::wait_settled`] to know when it is done.
pub trait Stage: Send {
    fn limits(&self) -> TravelLimits;
    /// The pose read back from the stage.
    fn pose(&mut self) -> Result<Pose, StageError>;
    /// Commands a move to `target`; refuses poses outside the travel.
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError>;
    fn motion(&mut self) -> Result<MotionState, StageError>;
    /// Stops any motion at once.
    fn stop(&mut self) -> Result<(), StageError>;
    /// A handle that stops this stage from another thread (the server's halt).
    fn halt_handle(&self) -> Arc<dyn Halt>;
    /// Polls until the stage no longer moves, at most `timeout`.
    fn wait_settled(&mut self, timeout: Duration) -> Result<(), StageError> {
        poll_settled(self, timeout, || None)
    }
    /// What the controller says of itself now (version, status), if it says anything.
    fn controller(&mut self) -> Result<Option<ControllerInfo>, StageError> {
        Ok(None)
    }
}

/// Polls `stage.motion()` every millisecond until the stage no longer moves (Ok), `timeout`
/// passes (Timeout), or `interrupt` returns an error to end the wait with.
pub fn poll_settled<S: Stage + ?Sized>(
    stage: &mut S,
    timeout: Duration,
    interrupt: impl FnMut() -> Option<StageError>,
) -> Result<(), StageError> {
    poll_while(stage, timeout, interrupt, MotionState::unsettled)
}

/// Polls (every millisecond) while `busy` says the stage's motion state is busy, at most
/// `timeout`; `interrupt` is asked first on every poll and ends the wait with its error.
pub fn poll_while<S: Stage + ?Sized>(
    stage: &mut S,
    timeout: Duration,
    mut interrupt: impl FnMut() -> Option<StageError>,
    busy: impl Fn(MotionState) -> bool,
) -> Result<(), StageError> {
    let start = Instant::now();
    loop {
        if let Some(e) = interrupt() {
            return Err(e);
        }
        if !busy(stage.motion()?) {
            return Ok(());
        }
        if start.elapsed() > timeout {
            return Err(StageError::Timeout(timeout));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

impl<S: Stage + ?Sized> Stage for Box<S> {
    fn limits(&self) -> TravelLimits {
        (**self).limits()
    }
    fn pose(&mut self) -> Result<Pose, StageError> {
        (**self).pose()
    }
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        (**self).move_to(target)
    }
    fn motion(&mut self) -> Result<MotionState, StageError> {
        (**self).motion()
    }
    fn stop(&mut self) -> Result<(), StageError> {
        (**self).stop()
    }
    fn halt_handle(&self) -> Arc<dyn Halt> {
        (**self).halt_handle()
    }
    fn wait_settled(&mut self, timeout: Duration) -> Result<(), StageError> {
        (**self).wait_settled(timeout)
    }
    fn controller(&mut self) -> Result<Option<ControllerInfo>, StageError> {
        (**self).controller()
    }
}
