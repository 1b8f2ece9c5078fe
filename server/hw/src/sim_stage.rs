//! The simulated hexapod: the seed's Table I travel and resolution, a finite speed, and the
//! same refusals as the real controller.
//!
//! A move goes in a straight line in pose space from where the plate is to the target, taking
//! max(|Δtranslation| / linear speed, |Δangle| / angular speed); a speed of 0 makes moves
//! instantaneous (headless scenarios). Poses are held at the stage's resolution.

use crate::stage::{Halt, LinearMove, MotionState, Stage, StageError, TravelLimits};
use photoservo_core::Pose;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Speeds of the simulated stage; 0 means instantaneous.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageSpeed {
    pub linear_m_s: f64,
    pub angular_rad_s: f64,
}

impl StageSpeed {
    pub const INSTANT: StageSpeed = StageSpeed { linear_m_s: 0.0, angular_rad_s: 0.0 };
}

/// A handle on the simulated plate's true pose, for the simulated camera.
#[derive(Clone, Debug)]
pub struct SimStageHandle {
    motion: Arc<Mutex<LinearMove>>,
}

impl SimStageHandle {
    pub fn true_pose(&self) -> Pose {
        self.motion.lock().expect("sim stage lock").at(Instant::now()).0
    }
}

/// Stops the simulated plate where it is, from any thread.
struct SimHalt {
    motion: Arc<Mutex<LinearMove>>,
    limits: TravelLimits,
}

impl Halt for SimHalt {
    fn halt(&self) -> Result<(), StageError> {
        let mut m = self.motion.lock().unwrap_or_else(|p| p.into_inner());
        let here = self.limits.quantize(&m.at(Instant::now()).0);
        *m = LinearMove::hold(here);
        Ok(())
    }
}

/// The simulated stage.
#[derive(Debug)]
pub struct SimStage {
    motion: Arc<Mutex<LinearMove>>,
    limits: TravelLimits,
    speed: StageSpeed,
}

impl SimStage {
    pub fn new(limits: TravelLimits, speed: StageSpeed, initial: Pose) -> Self {
        let q = limits.quantize(&initial);
        let motion = LinearMove::hold(q);
        SimStage { motion: Arc::new(Mutex::new(motion)), limits, speed }
    }
    pub fn handle(&self) -> SimStageHandle {
        SimStageHandle { motion: self.motion.clone() }
    }
    fn duration(&self, from: &Pose, to: &Pose) -> Duration {
        let d = to.minus(from);
        let lin = d.translation().norm();
        let ang = d.angles().abs().max();
        let mut s = 0.0f64;
        if self.speed.linear_m_s > 0.0 {
            s = s.max(lin / self.speed.linear_m_s);
        }
        if self.speed.angular_rad_s > 0.0 {
            s = s.max(ang / self.speed.angular_rad_s);
        }
        Duration::from_secs_f64(s)
    }
}

impl Stage for SimStage {
    fn limits(&self) -> TravelLimits {
        self.limits
    }
    fn pose(&mut self) -> Result<Pose, StageError> {
        let p = self.motion.lock().expect("sim stage lock").at(Instant::now()).0;
        Ok(self.limits.quantize(&p))
    }
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        self.limits.check(target)?;
        let to = self.limits.quantize(target);
        let now = Instant::now();
        let mut m = self.motion.lock().expect("sim stage lock");
        let from = m.at(now).0;
        let duration = self.duration(&from, &to);
        *m = LinearMove { from, to, start: now, duration };
        Ok(())
    }
    fn motion(&mut self) -> Result<MotionState, StageError> {
        let moving = self.motion.lock().expect("sim stage lock").at(Instant::now()).1;
        Ok(if moving { MotionState::Moving } else { MotionState::Stopped })
    }
    fn stop(&mut self) -> Result<(), StageError> {
        SimHalt { motion: self.motion.clone(), limits: self.limits }.halt()
    }
    fn halt_handle(&self) -> Arc<dyn Halt> {
        Arc::new(SimHalt { motion: self.motion.clone(), limits: self.limits })
    }
    /// The simulated hexapod says what it is, as a controller says its version and status.
    fn controller(&mut self) -> Result<Option<crate::stage::ControllerInfo>, StageError> {
        use crate::stage::{ControllerInfo, StatusLine};
        let line = |name: &str, value: String| StatusLine { name: name.into(), value };
        let moving = self.motion.lock().expect("sim stage lock").at(Instant::now()).1;
        Ok(Some(ControllerInfo {
            version: vec![format!("photoservo simulated hexapod {}", env!("CARGO_PKG_VERSION"))],
            status: vec![
                line("Status", "ready".into()),
                line("Model", "the seed's Table I: SmarPod 70.42-S-HV travel, 1 nm and 1 µrad resolution".into()),
                line("Motion", if moving { "moving" } else { "stopped" }.into()),
            ],
        }))
    }
    fn wait_settled(&mut self, timeout: Duration) -> Result<(), StageError> {
        let start = Instant::now();
        loop {
            let (left, moving) = {
                let m = self.motion.lock().expect("sim stage lock");
                let now = Instant::now();
                (m.duration.saturating_sub(now.saturating_duration_since(m.start)), m.at(now).1)
            };
            if !moving {
                return Ok(());
            }
            if start.elapsed() >= timeout {
                return Err(StageError::Timeout(timeout));
            }
            std::thread::sleep(left.min(timeout.saturating_sub(start.elapsed())).max(Duration::from_micros(200)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_poses_outside_table1_naming_the_axis() {
        let mut s = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO);
        let mut q = Pose::ZERO;
        q.rz = 21f64.to_radians();
        match s.move_to(&q) {
            Err(StageError::OutOfTravel { axis, .. }) => assert_eq!(axis, "rz"),
            other => panic!("expected OutOfTravel, got {other:?}"),
        }
        assert_eq!(s.pose().unwrap(), Pose::ZERO, "a refused move does not move");
    }

    #[test]
    fn holds_poses_at_its_resolution() {
        let mut s = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO);
        let q = Pose { x: 1.23456789e-4, rz: 1.0000004e-3, ..Pose::ZERO };
        s.move_to(&q).unwrap();
        let p = s.pose().unwrap();
        assert!((p.x - 1.23457e-4).abs() < 1e-15);
        assert!((p.rz - 1.000e-3).abs() < 1e-15);
    }

    #[test]
    fn a_move_takes_distance_over_speed() {
        let speed = StageSpeed { linear_m_s: 0.01, angular_rad_s: 1.0 };
        let mut s = SimStage::new(TravelLimits::table1(), speed, Pose::ZERO);
        s.move_to(&Pose { x: 2e-4, ..Pose::ZERO }).unwrap(); // 20 ms
        assert_eq!(s.motion().unwrap(), MotionState::Moving);
        s.wait_settled(Duration::from_secs(1)).unwrap();
        assert_eq!(s.motion().unwrap(), MotionState::Stopped);
        assert!((s.pose().unwrap().x - 2e-4).abs() < 1e-12);
    }
}
