//! The control thread itself: what it owns ([`ControlParts`], the desired image, the plan under
//! way), its command loop and the one dispatch of a command to what carries it out (the
//! `impl Thread` blocks of the sibling modules: devices, run, plan, publish, targets), and the
//! small conversions of device errors into refusals they share.

use super::command::{ActivePlan, Command, CommandError, DeviceOp, Reply};
use super::mailbox;
use crate::config::{Lab, PoseUmDeg, ServoConfig};
use crate::server::images::ImageSlot;
use crate::server::metrics::Metrics;
use crate::server::protocol::{DesiredInfo, StateResponse as StateSnapshot};
use crate::server::store::{self, StoreMsg};
use crate::servo_loop::{Processing, Processor};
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
    pub record_health: store::RecordHealth,
}

#[derive(Clone)]
pub(super) struct Desired {
    /// The mean of n* frames, before filtering (each run applies its own filters).
    pub(super) mean: ImageF32,
    /// The filtered version shown as desired.png.
    pub(super) shown: ImageF32,
    pub(super) info: DesiredInfo,
}

pub(super) struct Thread {
    pub(super) p: ControlParts,
    pub(super) rx: mailbox::Inbox,
    pub(super) desired: Option<Desired>,
    pub(super) preview: Processor,
    pub(super) frame: ImageU8,
    pub(super) last_preview: Instant,
    /// When the controller's status was last read (every [`publish::CONTROLLER_PERIOD`]).
    pub(super) last_controller: Option<Instant>,
    pub(super) measured_sigma: Option<f64>,
    pub(super) shutting_down: bool,
    /// The run store read from here (stored targets), opened on first use.
    pub(super) reader: Option<rusqlite::Connection>,
    /// The plan being run.
    pub(super) plan: Option<ActivePlan>,
    /// The geometry the server started with (the config's, or its calibration file's): what
    /// `POST /api/calibration/revert` restores.
    pub(super) configured: (photoservo_core::servo::Geometry, crate::config::CameraConfig),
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

pub(super) fn pose_edge(q: &Pose) -> PoseUmDeg {
    PoseUmDeg::from_pose(q)
}

/// The message of a caught panic.
pub(super) fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_default()
}

pub(super) fn stage_error(e: StageError) -> CommandError {
    match e {
        StageError::OutOfTravel { axis, .. } => {
            let i = photoservo_core::pose::AXES.iter().position(|a| *a == axis).unwrap_or(0);
            CommandError::Invalid { field: PoseUmDeg::FIELDS[i].into(), message: e.to_string() }
        }
        StageError::Halted => CommandError::Halted("halted by the operator".into()),
        other => CommandError::Unavailable(format!("stage: {other}")),
    }
}

pub(super) fn camera_error(e: CameraError) -> CommandError {
    match e {
        CameraError::Interrupted => CommandError::Halted("halted by the operator during the acquisition".into()),
        other => CommandError::Unavailable(format!("camera: {other}")),
    }
}

/// Refuses a command whose request came before a halt.
pub(super) fn armed(guard: &HaltGuard, epoch: u64) -> Result<(), CommandError> {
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
                let _ = reply.send(self.delete_target(&name));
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
            DeviceOp::StartRun { request, target, reply } => self.start_requested_run(*request, target, reply),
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
