//! The control thread: the one owner of the stage and the camera.
//!
//! Handlers send [`Command`]s over a channel and get their answer on a oneshot. The thread runs
//! at most one servo run at a time, inside itself; during a run it keeps reading commands
//! between iterations and while the stage settles: `stop` ends the run after the current step,
//! anything that would touch the devices gets `Busy`.
//!
//! A halt does not queue here: the handler stops the stage itself through the
//! [`HaltLatch`](photoservo_hw::halt::HaltLatch). The thread's stage and camera are
//! [`Guarded`](photoservo_hw::halt::Guarded), and each command carries the halt epoch of its
//! request, so that whatever the thread is doing (a capture, a noise map, a settle wait, a run,
//! a command that was queued before the halt) ends at its next device call, answered
//! [`CommandError::Halted`] or recorded "halted by the operator".
//! It publishes the state on a watch channel, hands images to the encoder thread, and sends
//! every iteration to the store thread, which records it before it is streamed.
//!
//! - this file: the commands, their errors, the thread and its command loop;
//! - [`mailbox`]: the channel, where each request is either taken by the thread and answered or
//!   withdrawn by its sender and never carried out;
//! - [`devices`]: device operations on request (move, capture the desired image, noise map);
//! - [`run`]: the run state machine, from the request to the recorded end;
//! - [`publish`]: what the thread publishes while idle (the stage's pose and motion, the live
//!   view);
//! - [`targets`]: stored targets (capture, delete, load for a run);
//! - [`plan`]: plans, a series of target visits and moves run here step by step.
//!
//! Run states: idle → running → converged | max_iterations | stopped | failed | diverged
//! (and `interrupted` for a run the process did not survive). Plan states: running →
//! completed | stopped | failed (and `interrupted`).

mod devices;
pub mod mailbox;
pub mod plan;
pub mod publish;
mod run;
pub mod targets;

use super::images::ImageSlot;
use super::metrics::Metrics;
use super::protocol::{DesiredInfo, MoveResponse, StateResponse as StateSnapshot};
use super::store::StoreMsg;
use crate::config::{Lab, PoseUmDeg, ServoConfig};
use crate::servo_loop::{Processing, Processor};
use photoservo_core::{ImageF32, ImageU8, Pose};
use photoservo_hw::halt::HaltGuard;
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use serde_json::Value;
use std::cell::Cell;
use std::sync::Arc;
use std::sync::mpsc::{RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use tokio::sync::{oneshot, watch};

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

pub type Reply<T> = oneshot::Sender<Result<T, CommandError>>;

/// A request to the control thread.
/// `epoch` is the halt epoch when the request arrived: a halt since then refuses it.
pub enum Command {
    Move {
        target: PoseUmDeg,
        relative: bool,
        given: [bool; 6],
        epoch: u64,
        reply: Reply<MoveResponse>,
    },
    CaptureDesired {
        frames: u32,
        median_window: Option<usize>,
        gaussian_sigma: Option<f64>,
        epoch: u64,
        reply: Reply<DesiredInfo>,
    },
    StartRun {
        request: Box<ServoConfig>,
        /// A stored target (none: the desired image in memory).
        target: Option<String>,
        epoch: u64,
        reply: Reply<i64>,
    },
    CaptureTarget {
        request: targets::TargetCapture,
        epoch: u64,
        reply: Reply<super::protocol::TargetInfo>,
    },
    DeleteTarget {
        name: String,
        reply: Reply<()>,
    },
    StartPlan {
        plan: Box<plan::Plan>,
        epoch: u64,
        reply: Reply<i64>,
    },
    StopPlan {
        id: i64,
        reply: Reply<()>,
    },
    StopRun {
        id: i64,
        reply: Reply<()>,
    },
    NoiseMap {
        frames: u32,
        epoch: u64,
        reply: Reply<Value>,
    },
    Calibrate {
        request: crate::config::calibration::CalibrateConfig,
        apply: bool,
        epoch: u64,
        reply: Reply<Value>,
    },
    /// Back to the geometry the server started with (undoes every applied calibration).
    RevertCalibration {
        reply: Reply<Value>,
    },
    Shutdown,
}

/// Everything the control thread needs.
pub struct ControlParts {
    /// Guarded by `halt` (see the module doc).
    pub stage: Box<dyn Stage>,
    pub camera: Box<dyn Camera>,
    pub halt: HaltGuard,
    pub lab: Lab,
    pub servo_defaults: ServoConfig,
    pub image_rate_hz: f64,
    pub state: watch::Sender<StateSnapshot>,
    pub store: Sender<StoreMsg>,
    pub images: Arc<ImageSlot>,
    pub metrics: Arc<Metrics>,
    /// Where the records live, and the room a run needs there.
    pub data_dir: std::path::PathBuf,
    pub min_free_bytes: u64,
    pub record_health: super::store::RecordHealth,
}

#[derive(Clone)]
struct Desired {
    /// The mean of n* frames, before filtering (each run applies its own filters).
    mean: ImageF32,
    /// The filtered version shown as desired.png.
    shown: ImageF32,
    info: DesiredInfo,
}

struct Thread {
    p: ControlParts,
    rx: mailbox::Inbox,
    desired: Option<Desired>,
    preview: Processor,
    frame: ImageU8,
    last_preview: Instant,
    /// When the controller's status was last read (every [`publish::CONTROLLER_PERIOD`]).
    last_controller: Option<Instant>,
    measured_sigma: Option<f64>,
    shutting_down: bool,
    /// The run store read from here (stored targets), opened on first use.
    reader: Option<rusqlite::Connection>,
    /// The plan being run.
    plan: Option<ActivePlan>,
    /// The geometry the server started with (the config's, or its calibration file's): what
    /// `POST /api/calibration/revert` restores.
    configured: (photoservo_core::servo::Geometry, crate::config::CameraConfig),
}

/// The plan being run, as commands arriving meanwhile see it.
struct ActivePlan {
    id: i64,
    /// The targets it visits (not deleted while it runs).
    targets: Vec<String>,
    /// A stop was asked for: the plan ends after the current step's run stops.
    stop: Cell<bool>,
}

/// What a command arriving while the thread is busy asked of it.
enum Asked {
    Nothing,
    /// Stop the run in progress (and the plan).
    Stop,
    Shutdown,
}

/// Answers a command that arrives during a run (`run`) or a plan: a stop of either acts (a
/// run's stop ends its plan too: the operator's stop is for the whole series), a target the
/// plan does not visit may be deleted, anything else is busy.
fn answer_busy(cmd: Command, run: Option<i64>, plan: Option<&ActivePlan>, store: &Sender<StoreMsg>) -> Asked {
    let what = match (run, plan) {
        (Some(r), Some(p)) => format!("plan {} is active (run {r})", p.id),
        (Some(r), None) => format!("run {r} is active"),
        (None, Some(p)) => format!("plan {} is active", p.id),
        (None, None) => "the lab is busy".to_string(),
    };
    let busy = || CommandError::Busy(what.clone());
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
            let _ = reply.send(targets::delete(store, &name, plan.map(|p| (p.id, &p.targets[..]))));
        }
        Command::Move { reply, .. } => drop(reply.send(Err(busy()))),
        Command::CaptureDesired { reply, .. } => drop(reply.send(Err(busy()))),
        Command::StartRun { reply, .. } => drop(reply.send(Err(busy()))),
        Command::NoiseMap { reply, .. } => drop(reply.send(Err(busy()))),
        Command::Calibrate { reply, .. } => drop(reply.send(Err(busy()))),
        Command::RevertCalibration { reply } => drop(reply.send(Err(busy()))),
        Command::CaptureTarget { reply, .. } => drop(reply.send(Err(busy()))),
        Command::StartPlan { reply, .. } => drop(reply.send(Err(busy()))),
    }
    Asked::Nothing
}

impl Thread {
    /// Answers a device operation; one a halt ended is answered only after the stage's pose and
    /// motion where the halt left it are published, so that a client reading the state after
    /// the 409 sees where the stage stopped, not the last pose seen while it moved.
    fn reply_settled<T>(&mut self, reply: Reply<T>, r: Result<T, CommandError>) {
        if matches!(r, Err(CommandError::Halted(_))) {
            self.publish_stage();
        }
        let _ = reply.send(r);
    }
}

/// Starts the control thread.
pub fn spawn(parts: ControlParts, rx: mailbox::Inbox) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("photoservo-control".into())
        .spawn(move || {
            let (w, h) = parts.camera.size();
            let mut t = Thread {
                preview: Processor::new(w, h, Processing { median_window: None, gaussian_sigma: None }),
                frame: ImageU8::new(w, h),
                configured: (parts.lab.believed, parts.lab.believed_camera.clone()),
                p: parts,
                rx,
                desired: None,
                last_preview: Instant::now() - Duration::from_secs(1),
                last_controller: None,
                measured_sigma: None,
                shutting_down: false,
                reader: None,
                plan: None,
            };
            t.publish_stage();
            t.main_loop();
            let _ = t.p.stage.stop();
            t.publish_stage();
        })
        .expect("spawn the control thread")
}

fn pose_edge(q: &Pose) -> PoseUmDeg {
    PoseUmDeg::from_pose(q)
}

/// The message of a caught panic.
fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_default()
}

fn stage_error(e: StageError) -> CommandError {
    match e {
        StageError::OutOfTravel { axis, .. } => {
            let i = photoservo_core::pose::AXES.iter().position(|a| *a == axis).unwrap_or(0);
            CommandError::Invalid { field: PoseUmDeg::FIELDS[i].into(), message: e.to_string() }
        }
        StageError::Halted => CommandError::Halted("halted by the operator".into()),
        other => CommandError::Unavailable(format!("stage: {other}")),
    }
}

fn camera_error(e: CameraError) -> CommandError {
    match e {
        CameraError::Interrupted => CommandError::Halted("halted by the operator during the acquisition".into()),
        other => CommandError::Unavailable(format!("camera: {other}")),
    }
}

/// Refuses a command whose request came before a halt.
fn armed(guard: &HaltGuard, epoch: u64) -> Result<(), CommandError> {
    guard.arm_at(epoch);
    if guard.halted() {
        return Err(CommandError::Halted("the stage was halted after this request was made; send it again".into()));
    }
    Ok(())
}

impl Thread {
    fn main_loop(&mut self) {
        while !self.shutting_down {
            match self.rx.recv_timeout(Duration::from_millis(20)) {
                Ok(cmd) => {
                    // A bug in one command must not take the lab down: stop the stage, log, go on.
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.handle_idle(cmd)));
                    if let Err(p) = r {
                        let _ = self.p.stage.stop();
                        eprintln!("photoservo: internal error in a command (stage stopped): {}", panic_text(&p));
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            self.idle_tick();
        }
    }

    fn handle_idle(&mut self, cmd: Command) {
        match cmd {
            Command::Move { target, relative, given, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.do_move(target, relative, given));
                let _ = reply.send(r);
            }
            Command::CaptureDesired { frames, median_window, gaussian_sigma, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.capture(frames, median_window, gaussian_sigma));
                self.reply_settled(reply, r);
            }
            Command::StartRun { request, target, epoch, reply } => {
                if let Err(e) = armed(&self.p.halt, epoch) {
                    let _ = reply.send(Err(e));
                } else {
                    let link = super::store::RunLink { target, ..Default::default() };
                    self.start_run(run::RunOrder { request: *request, link, target_field: "target".into() }, reply);
                }
            }
            Command::StopRun { id, reply } => {
                let _ = reply.send(Err(CommandError::Busy(format!("run {id} is not active"))));
            }
            Command::CaptureTarget { request, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.capture_target(&request));
                self.reply_settled(reply, r);
            }
            Command::DeleteTarget { name, reply } => {
                let _ = reply.send(targets::delete(&self.p.store, &name, None));
            }
            Command::StartPlan { plan, epoch, reply } => {
                if let Err(e) = armed(&self.p.halt, epoch) {
                    let _ = reply.send(Err(e));
                } else {
                    self.run_plan(*plan, epoch, reply);
                }
            }
            Command::StopPlan { id, reply } => {
                let _ = reply.send(Err(CommandError::Busy(format!("plan {id} is not active"))));
            }
            Command::NoiseMap { frames, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.noise_map(frames));
                self.reply_settled(reply, r);
            }
            Command::Calibrate { request, apply, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.calibrate(&request, apply));
                self.reply_settled(reply, r);
            }
            Command::RevertCalibration { reply } => {
                let _ = reply.send(Ok(self.revert_calibration()));
            }
            Command::Shutdown => self.shutting_down = true,
        }
    }
}
