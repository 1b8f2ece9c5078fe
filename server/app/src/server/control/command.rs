//! What a handler can ask of the control thread: every command with its payload and its typed
//! answer, their refusals, and the one decision a command gets when it arrives during a run or
//! a plan ([`answer_busy`]).
//!
//! Commands come in two kinds. A [`DeviceOp`] touches the devices or the lab's belief (a move,
//! an acquisition, a run, a plan, a calibration): it carries the halt epoch of its request, so
//! that a halt since then refuses it, and while a run or a plan is active it is refused as
//! busy. The others act on what is active (stop a run or a plan, delete a target the plan does
//! not visit, shut down) and are answered in every state.

use crate::config::PoseUmDeg;
use crate::config::ServoConfig;
use crate::config::calibration::CalibrateConfig;
use crate::server::protocol::{
    CalibrationInfo, CalibrationRevert, DesiredInfo, MoveResponse, NoiseSummary, TargetInfo,
};
use std::cell::Cell;
use tokio::sync::oneshot;

/// Why a command was refused; the API maps each kind to its status.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandError {
    /// 409: a run is active (or the command conflicts with the state).
    Busy(String),
    /// 412: a precondition is missing (no desired image).
    Precondition(String),
    /// 422: a parameter is out of range; names the field.
    Invalid { field: String, message: String },
    /// 404: no such run.
    NotFound(String),
    /// 503: a device or the store failed.
    Unavailable(String),
    /// 507: the data directory has no room for the run's records.
    Storage(String),
    /// 409: the operator halted the stage before the operation finished (or before it began).
    Halted(String),
}

/// A value out of its range: refused naming the field.
impl From<crate::config::ConfigError> for CommandError {
    fn from(e: crate::config::ConfigError) -> Self {
        CommandError::Invalid { field: e.field, message: e.message }
    }
}

/// Where a command's answer goes.
pub type Reply<T> = oneshot::Sender<Result<T, CommandError>>;

/// A checked `POST /api/stage/move`: the pose asked for (µm, degrees), which axes were named,
/// and whether the values are offsets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoveOrder {
    pub target: PoseUmDeg,
    pub relative: bool,
    pub given: [bool; 6],
}

/// A checked acquisition of a desired image: frames averaged (n*, eq. 16) and the filters
/// shown on it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Acquisition {
    pub frames: u32,
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    /// The accuracy asked of its part of the bound, per axis, SI (all None: not asked).
    pub accuracy: [Option<f64>; 6],
}

impl Acquisition {
    /// n* frames, unfiltered, no accuracy asked.
    pub fn frames(frames: u32) -> Self {
        Acquisition { frames, median_window: None, gaussian_sigma: None, accuracy: [None; 6] }
    }
}

/// A checked `POST /api/targets`.
#[derive(Clone, Debug)]
pub struct TargetCapture {
    pub name: String,
    pub acquisition: Acquisition,
    pub replace: bool,
}

/// What a step does.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Servo to a stored target, after an open-loop move to its pose when `approach`.
    Visit { target: String, approach: bool, servo: Box<ServoConfig> },
    /// Move as `POST /api/stage/move` does; `given` says which axes were named.
    Move { to: PoseUmDeg, relative: bool, given: [bool; 6] },
    /// Only the dwell.
    Wait,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub action: Action,
    pub dwell_s: f64,
}

/// A plan whose shape is checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub name: Option<String>,
    pub steps: Vec<Step>,
    pub repeat: u32,
    pub continue_on_failure: bool,
    pub servo: ServoConfig,
    /// The request as posted, for the record.
    pub request: crate::server::protocol::PlanRequest,
}

impl Plan {
    /// The targets the plan visits, each once.
    pub fn targets(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for s in &self.steps {
            if let Action::Visit { target, .. } = &s.action {
                if !names.contains(target) {
                    names.push(target.clone());
                }
            }
        }
        names
    }
}

/// An operation on the devices or the lab's belief; see the module doc.
pub enum DeviceOp {
    Move {
        order: MoveOrder,
        reply: Reply<MoveResponse>,
    },
    CaptureDesired {
        acquisition: Acquisition,
        reply: Reply<DesiredInfo>,
    },
    StartRun {
        request: Box<ServoConfig>,
        /// A stored target (none: the desired image in memory).
        target: Option<String>,
        reply: Reply<i64>,
    },
    CaptureTarget {
        request: TargetCapture,
        reply: Reply<TargetInfo>,
    },
    StartPlan {
        plan: Box<Plan>,
        reply: Reply<i64>,
    },
    NoiseMap {
        frames: u32,
        reply: Reply<NoiseSummary>,
    },
    Calibrate {
        request: CalibrateConfig,
        apply: bool,
        reply: Reply<CalibrationInfo>,
    },
    /// Back to the geometry the server started with (undoes every applied calibration).
    RevertCalibration {
        reply: Reply<CalibrationRevert>,
    },
}

impl DeviceOp {
    /// Whether a halt since the request refuses it: everything that moves the stage or reads
    /// the camera. Reverting the belief does neither.
    pub fn obeys_halt(&self) -> bool {
        !matches!(self, DeviceOp::RevertCalibration { .. })
    }

    /// Answers it with `e`, unperformed.
    pub fn refuse(self, e: CommandError) {
        let _ = match self {
            DeviceOp::Move { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::CaptureDesired { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::StartRun { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::CaptureTarget { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::StartPlan { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::NoiseMap { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::Calibrate { reply, .. } => reply.send(Err(e)).map(drop).map_err(drop),
            DeviceOp::RevertCalibration { reply } => reply.send(Err(e)).map(drop).map_err(drop),
        };
    }
}

/// A request to the control thread.
pub enum Command {
    /// `epoch` is the halt epoch when the request arrived: a halt since then refuses it (when
    /// the operation [obeys the halt](DeviceOp::obeys_halt)).
    Device {
        epoch: u64,
        op: DeviceOp,
    },
    StopRun {
        id: i64,
        reply: Reply<()>,
    },
    StopPlan {
        id: i64,
        reply: Reply<()>,
    },
    DeleteTarget {
        name: String,
        reply: Reply<()>,
    },
    /// The server is shutting down: end what is active, then the thread.
    Shutdown,
}

/// The plan being run, as commands arriving meanwhile see it.
pub struct ActivePlan {
    pub id: i64,
    /// The targets it visits (not deleted while it runs).
    pub targets: Vec<String>,
    /// A stop was asked for: the plan ends after the current step's run stops.
    pub stop: Cell<bool>,
}

/// What a command arriving while the thread is busy asked of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Asked {
    Nothing,
    /// Stop the run in progress (and the plan).
    Stop,
    Shutdown,
}

/// The active plan's id and the targets it visits, if a plan is active.
pub type InUse<'a> = Option<(i64, &'a [String])>;

/// A target's deletion, given what the active plan visits.
pub type Deleter<'a> = dyn FnMut(&str, InUse<'_>) -> Result<(), CommandError> + 'a;

/// Answers a command that arrives during a run (`run`) or a plan: a stop of either acts (a
/// run's stop ends its plan too: the operator's stop is for the whole series), a target the
/// plan does not visit may be deleted (by `delete`), any device operation is busy.
pub fn answer_busy(cmd: Command, run: Option<i64>, plan: Option<&ActivePlan>, delete: &mut Deleter) -> Asked {
    let what = match (run, plan) {
        (Some(r), Some(p)) => format!("plan {} is active (run {r})", p.id),
        (Some(r), None) => format!("run {r} is active"),
        (None, Some(p)) => format!("plan {} is active", p.id),
        (None, None) => "the lab is busy".to_string(),
    };
    let stop_plan = || {
        if let Some(p) = plan {
            p.stop.set(true)
        }
    };
    match cmd {
        Command::StopRun { id, reply } => {
            if Some(id) == run {
                stop_plan();
                let _ = reply.send(Ok(()));
                return Asked::Stop;
            }
            let _ = reply.send(Err(CommandError::Busy(format!("run {id} is not active; {what}"))));
        }
        Command::StopPlan { id, reply } => {
            if plan.is_some_and(|p| p.id == id) {
                stop_plan();
                let _ = reply.send(Ok(()));
                return Asked::Stop;
            }
            let _ = reply.send(Err(CommandError::Busy(format!("plan {id} is not active; {what}"))));
        }
        Command::Shutdown => {
            stop_plan();
            return Asked::Shutdown;
        }
        Command::DeleteTarget { name, reply } => {
            let _ = reply.send(delete(&name, plan.map(|p| (p.id, &p.targets[..]))));
        }
        Command::Device { op, .. } => op.refuse(CommandError::Busy(what)),
    }
    Asked::Nothing
}

#[cfg(test)]
mod tests {
    //! The busy answers, decided without a thread, a device or HTTP: each command built as a
    //! handler builds it, its answer read from its oneshot.
    use super::*;
    use tokio::sync::oneshot::error::TryRecvError;

    fn plan(id: i64, targets: &[&str]) -> ActivePlan {
        ActivePlan { id, targets: targets.iter().map(|t| t.to_string()).collect(), stop: Cell::new(false) }
    }

    /// A deleter that records what it was asked and refuses a target the plan visits, as the
    /// store's does.
    fn deleter(log: &mut Vec<String>) -> impl FnMut(&str, InUse<'_>) -> Result<(), CommandError> + '_ {
        move |name, in_use| {
            log.push(name.to_string());
            match in_use {
                Some((p, names)) if names.iter().any(|n| n == name) => {
                    Err(CommandError::Busy(format!("plan {p} visits target {name:?}")))
                }
                _ => Ok(()),
            }
        }
    }

    fn answer<T>(rx: &mut oneshot::Receiver<Result<T, CommandError>>) -> Result<T, CommandError> {
        match rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Empty) => panic!("no answer"),
            Err(TryRecvError::Closed) => panic!("the reply was dropped unanswered"),
        }
    }

    /// Every device operation is refused as busy during a run, each with its own typed reply
    /// answered (none dropped, which the API would report as an internal error), and the
    /// refusal names what is active.
    #[test]
    fn every_device_operation_is_busy_during_a_run_and_answered() {
        let mut log = Vec::new();
        macro_rules! busy_case {
            ($make:expr) => {{
                let (tx, mut rx) = oneshot::channel();
                let op = $make(tx);
                let asked = answer_busy(Command::Device { epoch: 0, op }, Some(7), None, &mut deleter(&mut log));
                assert_eq!(asked, Asked::Nothing);
                match answer(&mut rx) {
                    Err(CommandError::Busy(m)) => assert_eq!(m, "run 7 is active"),
                    other => panic!("not busy: {:?}", other.map(|_| ())),
                }
            }};
        }
        let order = MoveOrder { target: PoseUmDeg::from_array([0.0; 6]), relative: true, given: [true; 6] };
        let acquisition = Acquisition::frames(1);
        busy_case!(|reply| DeviceOp::Move { order, reply });
        busy_case!(|reply| DeviceOp::CaptureDesired { acquisition, reply });
        busy_case!(|reply| DeviceOp::StartRun { request: Box::default(), target: None, reply });
        busy_case!(|reply| DeviceOp::NoiseMap { frames: 2, reply });
        busy_case!(|reply| DeviceOp::Calibrate { request: CalibrateConfig::default(), apply: true, reply });
        busy_case!(|reply| DeviceOp::RevertCalibration { reply });
        let capture = TargetCapture { name: "a".into(), acquisition: Acquisition::frames(1), replace: false };
        busy_case!(|reply| DeviceOp::CaptureTarget { request: capture, reply });
        assert!(log.is_empty(), "nothing was deleted");
    }

    /// A stop of the active run stops it and its plan; a stop of another run or plan is
    /// refused and changes nothing.
    #[test]
    fn only_the_active_run_or_plan_is_stopped() {
        let mut log = Vec::new();
        let p = plan(3, &["a"]);
        let (tx, mut rx) = oneshot::channel();
        let asked = answer_busy(Command::StopRun { id: 8, reply: tx }, Some(7), Some(&p), &mut deleter(&mut log));
        assert_eq!(asked, Asked::Nothing);
        assert_eq!(answer(&mut rx), Err(CommandError::Busy("run 8 is not active; plan 3 is active (run 7)".into())));
        let (tx, mut rx) = oneshot::channel();
        let asked = answer_busy(Command::StopPlan { id: 4, reply: tx }, Some(7), Some(&p), &mut deleter(&mut log));
        assert_eq!(asked, Asked::Nothing);
        assert!(matches!(answer(&mut rx), Err(CommandError::Busy(_))));
        assert!(!p.stop.get(), "a refused stop leaves the plan going");

        let (tx, mut rx) = oneshot::channel();
        let asked = answer_busy(Command::StopRun { id: 7, reply: tx }, Some(7), Some(&p), &mut deleter(&mut log));
        assert_eq!((asked, answer(&mut rx)), (Asked::Stop, Ok(())));
        assert!(p.stop.get(), "the run's stop is the plan's too");

        let q = plan(5, &[]);
        let (tx, mut rx) = oneshot::channel();
        let asked = answer_busy(Command::StopPlan { id: 5, reply: tx }, None, Some(&q), &mut deleter(&mut log));
        assert_eq!((asked, answer(&mut rx)), (Asked::Stop, Ok(())));
        assert!(q.stop.get());
    }

    /// During a plan a target it does not visit is deleted; one it visits is refused.
    #[test]
    fn a_plan_keeps_the_targets_it_visits() {
        let mut log = Vec::new();
        let p = plan(3, &["kept"]);
        let (tx, mut rx) = oneshot::channel();
        answer_busy(Command::DeleteTarget { name: "other".into(), reply: tx }, None, Some(&p), &mut deleter(&mut log));
        assert_eq!(answer(&mut rx), Ok(()));
        let (tx, mut rx) = oneshot::channel();
        answer_busy(
            Command::DeleteTarget { name: "kept".into(), reply: tx },
            Some(1),
            Some(&p),
            &mut deleter(&mut log),
        );
        assert!(matches!(answer(&mut rx), Err(CommandError::Busy(m)) if m.contains("kept")));
        assert_eq!(log, ["other", "kept"]);
    }

    /// A shutdown during a plan ends it and the run.
    #[test]
    fn a_shutdown_stops_the_plan() {
        let p = plan(3, &[]);
        let asked = answer_busy(Command::Shutdown, Some(1), Some(&p), &mut deleter(&mut Vec::new()));
        assert_eq!(asked, Asked::Shutdown);
        assert!(p.stop.get());
    }

    /// Reverting the belief is not refused by a halt; everything that moves or reads is.
    #[test]
    fn only_device_motion_and_acquisition_obey_the_halt() {
        let (tx, _rx) = oneshot::channel();
        assert!(!DeviceOp::RevertCalibration { reply: tx }.obeys_halt());
        let (tx, _rx) = oneshot::channel();
        assert!(DeviceOp::NoiseMap { frames: 2, reply: tx }.obeys_halt());
    }
}
