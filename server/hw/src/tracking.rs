//! A stage wrapper that shares every pose it reads back (and every target it commands), so that
//! the simulated camera can render where *any* stage has put the plate: the simulated hexapod,
//! or the SmarPod driver talking to a controller or to the emulator.

use crate::camera::CameraError;
use crate::sim_camera::PoseSource;
use crate::stage::{Halt, MotionState, Stage, StageError, TravelLimits};
use photoservo_core::Pose;
use std::sync::{Arc, Mutex};

pub struct TrackingStage<S: Stage> {
    inner: S,
    shared: Arc<Mutex<Pose>>,
}

/// The camera's side: the last pose the stage reported.
#[derive(Clone)]
pub struct TrackedPose(Arc<Mutex<Pose>>);

impl<S: Stage> TrackingStage<S> {
    pub fn new(mut inner: S) -> (Self, TrackedPose) {
        let q = inner.pose().unwrap_or(Pose::ZERO);
        let shared = Arc::new(Mutex::new(q));
        (TrackingStage { inner, shared: shared.clone() }, TrackedPose(shared))
    }
}

impl PoseSource for TrackedPose {
    fn true_pose(&mut self) -> Result<Pose, CameraError> {
        Ok(*self.0.lock().expect("pose lock"))
    }
}

impl<S: Stage> Stage for TrackingStage<S> {
    fn limits(&self) -> TravelLimits {
        self.inner.limits()
    }
    fn pose(&mut self) -> Result<Pose, StageError> {
        let q = self.inner.pose()?;
        *self.shared.lock().expect("pose lock") = q;
        Ok(q)
    }
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        self.inner.move_to(target)
    }
    fn motion(&mut self) -> Result<MotionState, StageError> {
        let m = self.inner.motion()?;
        // While the plate moves the camera sees it move: follow the readback.
        if let Ok(q) = self.inner.pose() {
            *self.shared.lock().expect("pose lock") = q;
        }
        Ok(m)
    }
    fn stop(&mut self) -> Result<(), StageError> {
        self.inner.stop()
    }
    fn halt_handle(&self) -> Arc<dyn Halt> {
        self.inner.halt_handle()
    }
    fn controller(&mut self) -> Result<Option<crate::stage::ControllerInfo>, StageError> {
        self.inner.controller()
    }
}
