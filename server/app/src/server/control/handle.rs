//! [`Control`]: the handlers' side of the control thread, one async method per command.
//!
//! Each method takes the halt epoch at the call (a halt after it refuses the operation), sends
//! the command through the [`mailbox`](super::mailbox) and awaits the typed answer. A handler
//! never builds a command or a oneshot itself.

use super::command::{Acquisition, Command, DeviceOp, MoveOrder, Plan, Reply, TargetCapture};
use super::mailbox::{self, AskError, TAKE_WITHIN};
use crate::config::ServoConfig;
use crate::config::calibration::CalibrateConfig;
use crate::server::protocol::{
    CalibrationInfo, CalibrationRevert, DesiredInfo, MoveResponse, NoiseSummary, TargetInfo,
};
use photoservo_hw::halt::HaltLatch;
use std::sync::Arc;

/// The control thread's handle: cheap to clone, one per handler.
#[derive(Clone)]
pub struct Control {
    mailbox: mailbox::Handle,
    halt: Arc<HaltLatch>,
}

impl Control {
    pub fn new(mailbox: mailbox::Handle, halt: Arc<HaltLatch>) -> Self {
        Control { mailbox, halt }
    }

    /// A device operation at the halt epoch of now.
    async fn device<T>(&self, op: impl FnOnce(Reply<T>) -> DeviceOp) -> Result<T, AskError> {
        let epoch = self.halt.epoch();
        self.mailbox.ask(TAKE_WITHIN, |reply| Command::Device { epoch, op: op(reply) }).await
    }

    /// Moves the stage (`POST /api/stage/move`); answered once the move is commanded.
    pub async fn move_stage(&self, order: MoveOrder) -> Result<MoveResponse, AskError> {
        self.device(|reply| DeviceOp::Move { order, reply }).await
    }

    /// Captures the desired image the runs servo to by default.
    pub async fn capture_desired(&self, acquisition: Acquisition) -> Result<DesiredInfo, AskError> {
        self.device(|reply| DeviceOp::CaptureDesired { acquisition, reply }).await
    }

    /// Starts a run (to a stored target, or to the desired image); answered with its id once it
    /// is recorded and published.
    pub async fn start_run(&self, servo: ServoConfig, target: Option<String>) -> Result<i64, AskError> {
        self.device(|reply| DeviceOp::StartRun { request: Box::new(servo), target, reply }).await
    }

    /// Stops run `id` after its current step (and its plan).
    pub async fn stop_run(&self, id: i64) -> Result<(), AskError> {
        self.mailbox.ask(TAKE_WITHIN, |reply| Command::StopRun { id, reply }).await
    }

    pub async fn capture_target(&self, request: TargetCapture) -> Result<TargetInfo, AskError> {
        self.device(|reply| DeviceOp::CaptureTarget { request, reply }).await
    }

    /// Deletes a stored target (refused while the active plan visits it).
    pub async fn delete_target(&self, name: String) -> Result<(), AskError> {
        self.mailbox.ask(TAKE_WITHIN, |reply| Command::DeleteTarget { name, reply }).await
    }

    /// Starts a plan; answered with its id once it is recorded.
    pub async fn start_plan(&self, plan: Plan) -> Result<i64, AskError> {
        self.device(|reply| DeviceOp::StartPlan { plan: Box::new(plan), reply }).await
    }

    /// Stops plan `id` after its current step.
    pub async fn stop_plan(&self, id: i64) -> Result<(), AskError> {
        self.mailbox.ask(TAKE_WITHIN, |reply| Command::StopPlan { id, reply }).await
    }

    /// Measures the per-pixel noise over `frames` frames at rest.
    pub async fn noise_map(&self, frames: u32) -> Result<NoiseSummary, AskError> {
        self.device(|reply| DeviceOp::NoiseMap { frames, reply }).await
    }

    /// Calibrates the bench about the current pose; `apply` makes the fit the runs' belief.
    pub async fn calibrate(&self, request: CalibrateConfig, apply: bool) -> Result<CalibrationInfo, AskError> {
        self.device(|reply| DeviceOp::Calibrate { request, apply, reply }).await
    }

    /// Back to the configured geometry.
    pub async fn revert_calibration(&self) -> Result<CalibrationRevert, AskError> {
        self.device(|reply| DeviceOp::RevertCalibration { reply }).await
    }

    /// Tells the thread the server is shutting down. False if it has ended.
    pub fn shutdown(&self) -> bool {
        self.mailbox.tell(Command::Shutdown)
    }
}
