//! A halt that reaches the stage whatever its owner is doing.
//!
//! One thread owns the stage and the camera (the server's control thread) and may be busy with
//! them for a long time: averaging 1000 frames, waiting for a 10 mm move to settle, a run. A halt
//! must not queue behind that. So:
//!
//! - [`HaltLatch::halt`], callable from any thread, counts a new *halt epoch* and stops the stage
//!   through its [`Halt`] handle at once.
//! - The owner works through a [`Guarded`] stage and camera. Each operation starts by
//!   [`HaltGuard::arm`]ing at the current epoch; from then on, once the epoch moves, every
//!   `move_to` is refused with [`StageError::Halted`], every settle wait ends with it, and every
//!   frame grab with [`CameraError::Interrupted`], so the operation ends at its next device call
//!   with a clear outcome instead of carrying on.
//!
//! The race between "the owner checked, saw no halt, and is about to command a move" and "the
//! halt stopped the stage" is closed by a gate: a guarded `move_to` checks the epoch and sends
//! the move under the gate; the halt, after its first immediate stop, takes the gate and stops
//! once more. A move that slipped in before the epoch moved is stopped by that second stop; any
//! later one is refused.

use crate::camera::{Camera, CameraError};
use crate::stage::{Halt, MotionState, Stage, StageError, TravelLimits};
use photoservo_core::{ImageU8, Pose};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The shared halt: an epoch counter, the gate, and the stage's halt handle.
pub struct HaltLatch {
    epoch: AtomicU64,
    /// The process is ending (SIGTERM, SIGINT): the halt that ends its operation says so.
    shutdown: AtomicBool,
    gate: Mutex<()>,
    stage: Arc<dyn Halt>,
}

impl HaltLatch {
    pub fn new(stage: Arc<dyn Halt>) -> Arc<Self> {
        Arc::new(HaltLatch { epoch: AtomicU64::new(0), shutdown: AtomicBool::new(false), gate: Mutex::new(()), stage })
    }

    /// Halts: every armed guard sees it from now on, and the stage is told to stop, at once and
    /// again once no guarded move is in flight (see the module doc).
    pub fn halt(&self) -> Result<(), StageError> {
        self.epoch.fetch_add(1, Ordering::SeqCst);
        let first = self.stage.halt();
        let _gate = self.gate.lock().unwrap_or_else(|p| p.into_inner());
        let second = self.stage.halt();
        first.and(second)
    }

    /// The halt of a process that is ending: the stage stops at once, whatever its owner is
    /// doing (a calibration, a 1000-frame noise map), and the owner's operation, ended by it,
    /// can tell the shutdown from an operator's halt ([`HaltGuard::shutting_down`]).
    pub fn halt_for_shutdown(&self) -> Result<(), StageError> {
        self.shutdown.store(true, Ordering::SeqCst);
        self.halt()
    }

    /// How many halts there have been.
    pub fn epoch(&self) -> u64 {
        self.epoch.load(Ordering::SeqCst)
    }
}

/// The owner's view of the latch: the epoch its current operation started at.
#[derive(Clone)]
pub struct HaltGuard {
    latch: Arc<HaltLatch>,
    armed_at: Arc<AtomicU64>,
}

impl HaltGuard {
    pub fn new(latch: Arc<HaltLatch>) -> Self {
        let armed_at = Arc::new(AtomicU64::new(latch.epoch()));
        HaltGuard { latch, armed_at }
    }
    /// Starts an operation at `epoch` (the epoch when it was requested): a halt since then
    /// already counts against it.
    pub fn arm_at(&self, epoch: u64) {
        self.armed_at.store(epoch, Ordering::SeqCst);
    }
    /// Starts an operation now.
    pub fn arm(&self) {
        self.arm_at(self.latch.epoch());
    }
    /// Whether the halt was the process ending ([`HaltLatch::halt_for_shutdown`]).
    pub fn shutting_down(&self) -> bool {
        self.latch.shutdown.load(Ordering::SeqCst)
    }
    /// Whether a halt came since the operation started.
    pub fn halted(&self) -> bool {
        self.latch.epoch() != self.armed_at.load(Ordering::SeqCst)
    }
}

/// A device whose calls stop counting once a halt has come.
pub struct Guarded<D> {
    inner: D,
    guard: HaltGuard,
}

impl<D> Guarded<D> {
    pub fn new(inner: D, guard: HaltGuard) -> Self {
        Guarded { inner, guard }
    }
}

impl<S: Stage> Stage for Guarded<S> {
    fn limits(&self) -> TravelLimits {
        self.inner.limits()
    }
    fn pose(&mut self) -> Result<Pose, StageError> {
        self.inner.pose()
    }
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        let _gate = self.guard.latch.gate.lock().unwrap_or_else(|p| p.into_inner());
        if self.guard.halted() {
            return Err(StageError::Halted);
        }
        self.inner.move_to(target)
    }
    fn motion(&mut self) -> Result<MotionState, StageError> {
        self.inner.motion()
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
    /// A halt ends the wait at once.
    fn wait_settled(&mut self, timeout: Duration) -> Result<(), StageError> {
        let guard = self.guard.clone();
        crate::stage::poll_settled(&mut self.inner, timeout, || guard.halted().then_some(StageError::Halted))
    }
}

impl<C: Camera> Camera for Guarded<C> {
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        if self.guard.halted() {
            return Err(CameraError::Interrupted);
        }
        self.inner.grab(out)
    }
    fn timestamp_ns(&self) -> Option<u64> {
        self.inner.timestamp_ns()
    }
    fn last_exposure(&self) -> Option<crate::camera::Exposure> {
        self.inner.last_exposure()
    }
    fn discard_before(&mut self, t: std::time::Instant) -> Result<(), CameraError> {
        self.inner.discard_before(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim_stage::{SimStage, StageSpeed};
    use std::time::Instant;

    fn slow_stage() -> SimStage {
        SimStage::new(TravelLimits::table1(), StageSpeed { linear_m_s: 1e-3, angular_rad_s: 1.0 }, Pose::ZERO)
    }

    /// A halt from another thread ends a settle wait of a long move within milliseconds, and
    /// the plate stays where it was stopped (the move is not completed).
    #[test]
    fn a_halt_from_another_thread_ends_the_settle_wait_and_the_move() {
        let stage = slow_stage();
        let latch = HaltLatch::new(stage.halt_handle());
        let guard = HaltGuard::new(latch.clone());
        let mut s = Guarded::new(stage, guard.clone());
        guard.arm();
        s.move_to(&Pose { x: 5e-3, ..Pose::ZERO }).unwrap(); // 5 s at 1 mm/s
        let halter = {
            let latch = latch.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(100));
                latch.halt()
            })
        };
        let t = Instant::now();
        assert_eq!(s.wait_settled(Duration::from_secs(10)), Err(StageError::Halted));
        assert!(t.elapsed() < Duration::from_secs(2), "the wait ended with the halt, not the move");
        halter.join().unwrap().unwrap();
        let x = s.pose().unwrap().x;
        assert!(x < 1e-3, "stopped near where the halt came, not at the 5 mm target: x = {x}");
        assert_eq!(s.motion().unwrap(), MotionState::Stopped);
    }

    /// After a halt no guarded move goes out until the owner arms a new operation.
    #[test]
    fn moves_are_refused_after_a_halt_until_rearmed() {
        let stage = slow_stage();
        let latch = HaltLatch::new(stage.halt_handle());
        let guard = HaltGuard::new(latch.clone());
        let mut s = Guarded::new(stage, guard.clone());
        guard.arm();
        latch.halt().unwrap();
        assert_eq!(s.move_to(&Pose { x: 1e-6, ..Pose::ZERO }), Err(StageError::Halted));
        assert_eq!(s.pose().unwrap(), Pose::ZERO);
        // An operation requested after the halt goes ahead.
        guard.arm();
        s.move_to(&Pose { x: 1e-6, ..Pose::ZERO }).unwrap();
        // One requested before it (armed at the old epoch) does not.
        guard.arm_at(latch.epoch() - 1);
        assert_eq!(s.move_to(&Pose { x: 2e-6, ..Pose::ZERO }), Err(StageError::Halted));
    }
}
