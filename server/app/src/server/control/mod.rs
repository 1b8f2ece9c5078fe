//! The control thread: the one owner of the stage and the camera.
//!
//! An actor: handlers hold a [`Control`], a typed handle with one async method per command,
//! which sends the [`Command`] through the [`mailbox`] and awaits its answer; the thread owns
//! the devices and the lab's belief and answers each command once. It runs at most one servo
//! run at a time, inside itself; during a run it keeps reading commands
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
//! - this file: the thread, what it owns, and its command loop (one dispatch);
//! - [`command`]: the commands with their payloads and typed answers, their refusals, and the
//!   busy answers a command gets during a run or a plan;
//! - [`handle`]: [`Control`], the handlers' side;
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

mod command;
mod devices;
mod handle;
pub mod mailbox;
pub mod plan;
pub mod publish;
mod run;
pub mod targets;
#[cfg(test)]
mod tests;

use super::images::ImageSlot;
use super::metrics::Metrics;
use super::protocol::{DesiredInfo, StateResponse as StateSnapshot};
use super::store::StoreMsg;
use crate::config::{Lab, PoseUmDeg, ServoConfig};
use crate::servo_loop::{Processing, Processor};
pub use command::{Acquisition, Command, CommandError, DeviceOp, MoveOrder, Reply};
use command::{ActivePlan, Asked, answer_busy};
pub use handle::Control;
use photoservo_core::{ImageF32, ImageU8, Pose};
use photoservo_hw::halt::HaltGuard;
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use std::sync::Arc;
use std::sync::mpsc::{RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use tokio::sync::watch;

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
            Command::Device { epoch, op } => {
                if op.obeys_halt() {
                    if let Err(e) = armed(&self.p.halt, epoch) {
                        return op.refuse(e);
                    }
                }
                self.perform(op, epoch);
            }
            Command::StopRun { id, reply } => {
                let _ = reply.send(Err(CommandError::Busy(format!("run {id} is not active"))));
            }
            Command::StopPlan { id, reply } => {
                let _ = reply.send(Err(CommandError::Busy(format!("plan {id} is not active"))));
            }
            Command::DeleteTarget { name, reply } => {
                let _ = reply.send(targets::delete(&self.p.store, &name, None));
            }
            Command::Shutdown => self.shutting_down = true,
        }
    }

    /// Carries out a device operation the halt allows (requested at halt epoch `epoch`).
    fn perform(&mut self, op: DeviceOp, epoch: u64) {
        match op {
            DeviceOp::Move { order, reply } => {
                let r = self.do_move(order);
                let _ = reply.send(r);
            }
            DeviceOp::CaptureDesired { acquisition, reply } => {
                let r = self.capture(acquisition);
                self.reply_settled(reply, r);
            }
            DeviceOp::StartRun { request, target, reply } => {
                let link = super::store::RunLink { target, ..Default::default() };
                self.start_run(run::RunOrder { request: *request, link, target_field: "target".into() }, reply);
            }
            DeviceOp::CaptureTarget { request, reply } => {
                let r = self.capture_target(&request);
                self.reply_settled(reply, r);
            }
            DeviceOp::StartPlan { plan, reply } => self.run_plan(*plan, epoch, reply),
            DeviceOp::NoiseMap { frames, reply } => {
                let r = self.noise_map(frames);
                self.reply_settled(reply, r);
            }
            DeviceOp::Calibrate { request, apply, reply } => {
                let r = self.calibrate(&request, apply);
                self.reply_settled(reply, r);
            }
            DeviceOp::RevertCalibration { reply } => {
                let _ = reply.send(Ok(self.revert_calibration()));
            }
        }
    }
}
