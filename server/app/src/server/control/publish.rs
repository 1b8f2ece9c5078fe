//! What the control thread publishes: the stage's pose and motion on the watch channel (when
//! they change, and with each move's number), and, while idle, the live view at the configured
//! image rate.
//!
//! Every motion is seen, whoever commands it (a move, a run, a plan, a calibration): the
//! thread's stage is [`Watched`], which counts each commanded move and publishes the motion
//! and pose while the stage is polled, so `GET /api/state`, the stream's `stage` messages
//! and `/metrics` follow a calibration's twelve moves as they follow an operator's one.

use super::thread::{Thread, pose_edge};
use crate::server::metrics::Metrics;
use crate::server::protocol::{Controller, Motion, StateResponse};
use photoservo_core::Pose;
use photoservo_hw::stage::{ControllerInfo, Halt, MotionState, Stage, StageError, TravelLimits};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// While the stage is polled, its pose is read and published at most this often.
pub const POSE_PERIOD: Duration = Duration::from_millis(50);

/// A stage that publishes what it is told and what it says: each accepted `move_to` counts
/// one move (the state's `moves`, `/metrics`' `photoservo_stage_moves_total`) and publishes
/// `moving`; each `motion` read publishes a change of motion at once, with the pose read then,
/// and the pose every [`POSE_PERIOD`] while moving.
pub struct Watched<S> {
    inner: S,
    state: watch::Sender<StateResponse>,
    metrics: Arc<Metrics>,
    last_pose: Option<Instant>,
}

impl<S: Stage> Watched<S> {
    pub fn new(inner: S, state: watch::Sender<StateResponse>, metrics: Arc<Metrics>) -> Self {
        Watched { inner, state, metrics, last_pose: None }
    }

    fn publish(&mut self, motion: MotionState) {
        let name = Motion::from(motion);
        let changed = self.state.borrow().motion != Some(name);
        if !changed && self.last_pose.is_some_and(|t| t.elapsed() < POSE_PERIOD) {
            return;
        }
        let pose = self.inner.pose().ok().map(|q| pose_edge(&q));
        self.last_pose = Some(Instant::now());
        self.metrics.stage_moving(matches!(motion, MotionState::Moving | MotionState::Settling));
        self.state.send_if_modified(|s| {
            let changed = s.motion != Some(name) || (pose.is_some() && s.pose != pose);
            s.motion = Some(name);
            if pose.is_some() {
                s.pose = pose;
            }
            changed
        });
    }
}

impl<S: Stage> Stage for Watched<S> {
    fn limits(&self) -> TravelLimits {
        self.inner.limits()
    }
    fn pose(&mut self) -> Result<Pose, StageError> {
        self.inner.pose()
    }
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        self.inner.move_to(target)?;
        self.metrics.stage_moved();
        self.metrics.stage_moving(true);
        self.last_pose = None;
        self.state.send_modify(|s| {
            s.moves += 1;
            s.motion = Some(Motion::Moving);
        });
        Ok(())
    }
    fn motion(&mut self) -> Result<MotionState, StageError> {
        let m = self.inner.motion()?;
        self.publish(m);
        Ok(m)
    }
    fn stop(&mut self) -> Result<(), StageError> {
        let r = self.inner.stop();
        if let Ok(m) = self.inner.motion() {
            self.last_pose = None;
            self.publish(m);
        }
        r
    }
    fn halt_handle(&self) -> Arc<dyn Halt> {
        self.inner.halt_handle()
    }
    fn controller(&mut self) -> Result<Option<ControllerInfo>, StageError> {
        self.inner.controller()
    }
    // wait_settled: the trait's polling, through `motion` above (the guard wraps this stage, so
    // its halt-aware wait polls here too).
}

/// How often the idle thread reads what the stage's controller says of itself (the EPICS
/// driver reads `%info status` every 10 s).
pub const CONTROLLER_PERIOD: Duration = Duration::from_secs(10);

impl Thread {
    /// While idle: follow the stage's motion and keep the live view fresh.
    pub(super) fn idle_tick(&mut self) {
        // The live view is no operation a halt ends.
        self.p.halt.arm();
        self.publish_stage();
        if self.last_controller.is_none_or(|t| t.elapsed() >= CONTROLLER_PERIOD) {
            self.last_controller = Some(Instant::now());
            self.publish_controller();
        }
        let period = Duration::from_secs_f64(1.0 / self.p.image_rate_hz);
        if self.last_preview.elapsed() >= period {
            self.last_preview = Instant::now();
            if let Ok(img) = self.preview.acquire(self.p.camera.as_mut(), 1) {
                self.p.images.offer(img, self.desired.as_ref().map(|d| &d.shown), 0, 0);
            }
        }
    }

    /// What the stage's controller says of itself, with the time it was read; a failed read
    /// keeps the last one (the stage's own errors surface on the next move or run).
    fn publish_controller(&mut self) {
        if let Ok(Some(info)) = self.p.stage.controller() {
            let c = Controller::new(info, crate::server::telemetry::unix_now());
            self.p.state.send_if_modified(|s| {
                let changed = s.controller.as_ref().map(|o| (&o.version, &o.status)) != Some((&c.version, &c.status));
                s.controller = Some(c);
                changed
            });
        }
    }

    /// The stage's pose and motion, sent when either changed.
    pub(super) fn publish_stage(&mut self) {
        self.publish(false);
    }

    /// A move was commanded: its number, published with the pose and motion read after the
    /// command, in one change (no reader sees the new number beside the motion from before).
    pub(super) fn publish_move(&mut self) -> u64 {
        self.publish(true)
    }

    /// The pose and motion read now; the moves were counted by the [`Watched`] stage as they
    /// were commanded, so `moved` only marks the change for the stream.
    fn publish(&mut self, moved: bool) -> u64 {
        let pose = self.p.stage.pose().ok();
        let motion = self.p.stage.motion().ok();
        let mut moves = 0;
        self.p.state.send_if_modified(|s| {
            let (np, nm) = (pose.map(|q| pose_edge(&q)), motion.map(Motion::from));
            let changed = moved || s.pose != np || s.motion != nm;
            s.pose = np;
            s.motion = nm;
            moves = s.moves;
            changed
        });
        moves
    }
}
