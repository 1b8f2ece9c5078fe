//! The simulated hexapod: the seed's Table I travel and resolution, a finite speed, and the
//! same refusals as the real controller.
//!
//! A move goes in a straight line in pose space from where the plate is to the target, taking
//! max(|Δtranslation| / linear speed, |Δangle| / angular speed); a speed of 0 makes moves
//! instantaneous (headless scenarios). Poses are held at the stage's resolution.
//!
//! Settle ([`SimStage::with_settle`], none by default): a closed-loop controller does not stop
//! dead at its target; its loop rings down. After the motion the plate is off the target by
//! Δ · 0.02 e^(−t/τ) sin(t/τ), t the time since the motion ended, Δ the move and τ the loop's
//! time constant, until the envelope 0.02 |Δᵢ| e^(−t/τ) is under the stage's resolution on
//! every axis: a settle of τ ln(max 0.02 |Δᵢ| / rᵢ), about 10 τ for a millimetre, under τ for
//! 100 nm. Meanwhile [`Stage::motion`] says [`MotionState::Settling`] and the reported pose is the
//! target. A frame exposed then sees the ring-down, as a real one would.
//!
//! The plate's true path is kept for the last [`HISTORY`] moves, so that a camera can render
//! the plate where it was during an exposure that began before the latest move
//! ([`SimStageHandle::true_pose_at`]).
//!
//! Where a move really lands ([`StageErrors`], off by default) is not where the controller says:
//! the reported pose is the commanded target (a closed-loop controller reports its own sensors,
//! which read the target once it has settled), the plate's true pose, which the simulated camera
//! sees, differs per move by Gaussian repeatability noise on every axis, and on each
//! translation axis trails the commanded position by half the backlash in the direction of the
//! last motion: a reversal loses `backlash_m` of motion.

use crate::stage::{Halt, LinearMove, MotionState, Stage, StageError, TravelLimits};
use photoservo_core::Pose;
use std::collections::VecDeque;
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

    /// How long a straight move from `from` to `to` takes, seconds: max(|Δtranslation| / linear
    /// speed, max |Δangle| / angular speed), a speed of 0 counting nothing.
    pub fn travel_s(&self, from: &Pose, to: &Pose) -> f64 {
        let d = to.minus(from);
        let mut s = 0.0f64;
        if self.linear_m_s > 0.0 {
            s = s.max(d.translation().norm() / self.linear_m_s);
        }
        if self.angular_rad_s > 0.0 {
            s = s.max(d.angles().abs().max() / self.angular_rad_s);
        }
        s
    }
}

/// What the simulated stage gets wrong (see the module doc); zero by default.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageErrors {
    /// σ of where a translation lands, per axis and move, metres.
    pub repeatability_m: f64,
    /// σ of where a rotation lands, per axis and move, radians.
    pub repeatability_rad: f64,
    /// Motion lost on a reversal, per translation axis, metres.
    pub backlash_m: f64,
}

impl StageErrors {
    pub fn is_zero(&self) -> bool {
        *self == StageErrors::default()
    }
}

/// A handle on the simulated plate's true pose, for the simulated camera.
#[derive(Clone, Debug)]
pub struct SimStageHandle {
    motion: Arc<Mutex<Motions>>,
}

impl SimStageHandle {
    pub fn true_pose(&self) -> Pose {
        self.true_pose_at(Instant::now())
    }
    /// Where the plate truly was (or is) at `t`, along its kept path; before the oldest kept
    /// move, where that move began.
    pub fn true_pose_at(&self, t: Instant) -> Pose {
        self.motion.lock().expect("sim stage lock").truth_at(t)
    }
}

/// How many of the plate's last true moves are kept.
pub const HISTORY: usize = 64;

/// The ring-down's overshoot, a fraction of the move.
const OVERSHOOT: f64 = 0.02;

/// One true move and its ring-down (time constant `tau`, over after `settle`).
#[derive(Clone, Copy, Debug)]
struct TrueMove {
    path: LinearMove,
    tau: f64,
    settle: Duration,
}

impl TrueMove {
    fn hold(q: Pose) -> Self {
        TrueMove { path: LinearMove::hold(q), tau: 0.0, settle: Duration::ZERO }
    }
    /// The plate at `t` (at or after the move's start): along the path, then ringing down.
    fn at(&self, t: Instant) -> Pose {
        let (q, moving) = self.path.at(t);
        let since_end = t.saturating_duration_since(self.path.start + self.path.duration);
        if moving || self.settle.is_zero() || since_end >= self.settle {
            return q;
        }
        let u = since_end.as_secs_f64() / self.tau;
        let a = OVERSHOOT * (-u).exp() * u.sin();
        q.plus(&(self.path.to.minus(&self.path.from).to_vector() * a))
    }
}

/// How long a move of `delta` rings down with time constant `tau` s before the envelope
/// 0.02 |Δᵢ| e^(−t/τ) is under `resolution` on every axis.
pub fn settle_time(delta: &Pose, tau: f64, resolution: &[f64; 6]) -> Duration {
    let worst = delta
        .to_array()
        .iter()
        .zip(resolution)
        .map(|(d, r)| if *r > 0.0 { OVERSHOOT * d.abs() / r } else { 0.0 })
        .fold(0.0f64, f64::max);
    if tau <= 0.0 || worst <= 1.0 { Duration::ZERO } else { Duration::from_secs_f64(tau * worst.ln()) }
}

/// The reported motion and the true one (equal without [`StageErrors`] and settle), with the
/// true path's last moves.
#[derive(Clone, Debug)]
struct Motions {
    reported: LinearMove,
    settle: Duration,
    truth: VecDeque<TrueMove>,
}

impl Motions {
    fn hold(q: Pose) -> Self {
        Motions { reported: LinearMove::hold(q), settle: Duration::ZERO, truth: VecDeque::from([TrueMove::hold(q)]) }
    }
    fn truth_at(&self, t: Instant) -> Pose {
        match self.truth.iter().rev().find(|m| m.path.start <= t) {
            Some(m) => m.at(t),
            None => self.truth.front().expect("the path is never empty").path.from,
        }
    }
    fn push(&mut self, m: TrueMove) {
        if self.truth.len() == HISTORY {
            self.truth.pop_front();
        }
        self.truth.push_back(m);
    }
    /// Moving, settling or stopped at `now`.
    fn state(&self, now: Instant) -> MotionState {
        let r = &self.reported;
        if r.at(now).1 {
            MotionState::Moving
        } else if now < r.start + r.duration + self.settle {
            MotionState::Settling
        } else {
            MotionState::Stopped
        }
    }
}

/// Stops the simulated plate where it is, from any thread.
struct SimHalt {
    motion: Arc<Mutex<Motions>>,
    limits: TravelLimits,
}

impl Halt for SimHalt {
    fn halt(&self) -> Result<(), StageError> {
        let mut m = self.motion.lock().unwrap_or_else(|p| p.into_inner());
        let now = Instant::now();
        let here = self.limits.quantize(&m.reported.at(now).0);
        let truth = m.truth_at(now);
        m.reported = LinearMove::hold(here);
        m.settle = Duration::ZERO;
        m.push(TrueMove::hold(truth));
        Ok(())
    }
}

/// The simulated stage.
#[derive(Debug)]
pub struct SimStage {
    motion: Arc<Mutex<Motions>>,
    limits: TravelLimits,
    speed: StageSpeed,
    errors: StageErrors,
    rng: crate::rng::Rng,
    /// The true pose's trail behind the commanded one, per translation axis (backlash).
    lag: [f64; 3],
    /// The closed loop's ring-down time constant, s (0: none).
    tau: f64,
}

impl SimStage {
    pub fn new(limits: TravelLimits, speed: StageSpeed, initial: Pose) -> Self {
        let q = limits.quantize(&initial);
        SimStage {
            motion: Arc::new(Mutex::new(Motions::hold(q))),
            limits,
            speed,
            errors: StageErrors::default(),
            rng: crate::rng::Rng::new(0),
            lag: [0.0; 3],
            tau: 0.0,
        }
    }
    /// The same stage ringing down with time constant `tau` after every move (see the module
    /// doc).
    pub fn with_settle(mut self, tau: Duration) -> Self {
        self.tau = tau.as_secs_f64();
        self
    }
    /// The same stage landing with `errors` (seeded).
    pub fn with_errors(mut self, errors: StageErrors, seed: u64) -> Self {
        self.errors = errors;
        self.rng = crate::rng::Rng::new(seed ^ 0x57A6_E000);
        self
    }
    /// Where a move to `to` from `from` (reported poses) truly lands.
    fn landing(&mut self, from: &Pose, to: &Pose) -> Pose {
        if self.errors.is_zero() {
            return *to;
        }
        let (f, t) = (from.to_array(), to.to_array());
        let mut out = t;
        for i in 0..6 {
            let sigma = if i < 3 { self.errors.repeatability_m } else { self.errors.repeatability_rad };
            if i < 3 && t[i] != f[i] {
                self.lag[i] = -(t[i] - f[i]).signum() * self.errors.backlash_m / 2.0;
            }
            let lag = if i < 3 { self.lag[i] } else { 0.0 };
            out[i] = t[i] + lag + if sigma > 0.0 { self.rng.gaussian() * sigma } else { 0.0 };
        }
        Pose::from_array(out)
    }
    pub fn handle(&self) -> SimStageHandle {
        SimStageHandle { motion: self.motion.clone() }
    }
}

impl Stage for SimStage {
    fn limits(&self) -> TravelLimits {
        self.limits
    }
    fn pose(&mut self) -> Result<Pose, StageError> {
        let p = self.motion.lock().expect("sim stage lock").reported.at(Instant::now()).0;
        Ok(self.limits.quantize(&p))
    }
    fn move_to(&mut self, target: &Pose) -> Result<(), StageError> {
        self.limits.check(target)?;
        let to = self.limits.quantize(target);
        let now = Instant::now();
        let (from, true_from) = {
            let m = self.motion.lock().expect("sim stage lock");
            (m.reported.at(now).0, m.truth_at(now))
        };
        let true_to = self.landing(&from, &to);
        let duration = Duration::from_secs_f64(self.speed.travel_s(&from, &to));
        // An instantaneous move (headless) does not ring either.
        let settle = if duration.is_zero() {
            Duration::ZERO
        } else {
            settle_time(&true_to.minus(&true_from), self.tau, &self.limits.resolution)
        };
        let mut m = self.motion.lock().expect("sim stage lock");
        m.reported = LinearMove { from, to, start: now, duration };
        m.settle = settle;
        let path = LinearMove { from: true_from, to: true_to, start: now, duration };
        m.push(TrueMove { path, tau: self.tau, settle });
        Ok(())
    }
    fn motion(&mut self) -> Result<MotionState, StageError> {
        Ok(self.motion.lock().expect("sim stage lock").state(Instant::now()))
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
        let state = self.motion.lock().expect("sim stage lock").state(Instant::now());
        Ok(Some(ControllerInfo {
            version: vec![format!("photoservo simulated hexapod {}", env!("CARGO_PKG_VERSION"))],
            status: vec![
                line("Status", "ready".into()),
                line("Model", "the seed's Table I: SmarPod 70.42-S-HV travel, 1 nm and 1 µrad resolution".into()),
                line(
                    "Motion",
                    match state {
                        MotionState::Moving => "moving",
                        MotionState::Settling => "settling",
                        _ => "stopped",
                    }
                    .into(),
                ),
            ],
        }))
    }
    fn wait_settled(&mut self, timeout: Duration) -> Result<(), StageError> {
        let start = Instant::now();
        loop {
            let (left, busy) = {
                let m = self.motion.lock().expect("sim stage lock");
                let now = Instant::now();
                let r = &m.reported;
                ((r.duration + m.settle).saturating_sub(now.saturating_duration_since(r.start)), m.state(now))
            };
            if busy == MotionState::Stopped {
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

    /// Each travel limit, given in degrees as an operator types it, is held inside the travel
    /// (20° is not on the µrad grid: rounding it to the nearest step read back 20.0000086°),
    /// within one resolution step of it, and a later move that keeps that axis is accepted.
    #[test]
    fn the_travel_limits_are_held_inside_the_travel() {
        let limits = TravelLimits::table1();
        let mut s = SimStage::new(limits, StageSpeed::INSTANT, Pose::ZERO);
        for (axis, deg) in [(3, 10.0f64), (3, -10.0), (4, 10.0), (4, -10.0), (5, 20.0), (5, -20.0)] {
            let mut a = [0.0; 6];
            a[axis] = deg.to_radians();
            s.move_to(&Pose::from_array(a)).unwrap();
            let held = s.pose().unwrap();
            limits.check(&held).unwrap_or_else(|e| panic!("{deg}° on axis {axis} read back outside: {e}"));
            assert!((held.to_array()[axis] - a[axis]).abs() <= limits.resolution[axis]);
            let mut next = held.to_array();
            next[0] = 1e-6;
            s.move_to(&Pose::from_array(next)).unwrap_or_else(|e| panic!("the next move after {deg}°: {e}"));
        }
        // Every value inside the travel quantises inside it, within one step.
        for k in 0..=20_000 {
            for i in 0..6 {
                let v = limits.min[i] + (limits.max[i] - limits.min[i]) * f64::from(k) / 20_000.0;
                let mut a = [0.0; 6];
                a[i] = v;
                let q = limits.quantize(&Pose::from_array(a)).to_array()[i];
                assert!(q >= limits.min[i] && q <= limits.max[i] && (q - v).abs() <= limits.resolution[i]);
            }
        }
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

    /// Repeatability: over many moves to the same targets, the true landing's spread about
    /// the commanded pose has the stated σ per axis (χ² bounds on 4000 samples: ±5 %), while
    /// the reported pose is the target. Backlash: after a reversal the true displacement is
    /// the commanded one less the backlash, and moves in one direction lose nothing.
    #[test]
    fn lands_with_the_stated_repeatability_and_backlash() {
        let errors = StageErrors { repeatability_m: 50e-9, repeatability_rad: 2e-6, backlash_m: 0.0 };
        let mut s = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO).with_errors(errors, 7);
        let h = s.handle();
        let n = 4000;
        let mut ss = [0.0f64; 6];
        for k in 0..n {
            let target = Pose { x: if k % 2 == 0 { 10e-6 } else { -10e-6 }, rz: 1e-3, ..Pose::ZERO };
            s.move_to(&target).unwrap();
            assert_eq!(s.pose().unwrap(), s.limits.quantize(&target));
            let d = h.true_pose().minus(&target).to_array();
            for (s, d) in ss.iter_mut().zip(d) {
                *s += d * d;
            }
        }
        for (i, s) in ss.iter().enumerate() {
            let want = if i < 3 { 50e-9 } else { 2e-6 };
            let got = (s / n as f64).sqrt();
            assert!((got / want - 1.0).abs() < 0.05, "axis {i}: σ {got:e} vs {want:e}");
        }
        let errors = StageErrors { repeatability_m: 0.0, repeatability_rad: 0.0, backlash_m: 200e-9 };
        let mut s = SimStage::new(TravelLimits::table1(), StageSpeed::INSTANT, Pose::ZERO).with_errors(errors, 7);
        let h = s.handle();
        let step = |s: &mut SimStage, x: f64| {
            let before = h.true_pose().x;
            s.move_to(&Pose { x, ..Pose::ZERO }).unwrap();
            h.true_pose().x - before
        };
        step(&mut s, 10e-6);
        assert!((step(&mut s, 20e-6) - 10e-6).abs() < 1e-15, "the same direction loses nothing");
        assert!((step(&mut s, 10e-6) - (-10e-6 + 200e-9)).abs() < 1e-15, "a reversal loses the backlash");
        assert!((step(&mut s, 20e-6) - (10e-6 - 200e-9)).abs() < 1e-15, "and so does the next one");
    }

    /// The ring-down follows its closed form: at t after the travel the plate is off the
    /// target by Δ · 0.02 e^(−t/τ) sin(t/τ); the stage says settling until τ ln(0.02 |Δ| / r)
    /// (here 1 mm over 1 nm: 19.8 ms for τ = 2 ms), then stopped, at the target; a move under
    /// 50 resolution steps does not ring long enough to be told.
    #[test]
    fn a_move_rings_down_then_settles() {
        let tau = Duration::from_millis(2);
        let speed = StageSpeed { linear_m_s: 0.02, angular_rad_s: 1.0 };
        let mut s = SimStage::new(TravelLimits::table1(), speed, Pose::ZERO).with_settle(tau);
        let h = s.handle();
        let target = Pose { x: 1e-3, ..Pose::ZERO };
        let t0 = Instant::now();
        s.move_to(&target).unwrap();
        let start = s.motion.lock().unwrap().reported.start;
        let end = start + Duration::from_millis(50);
        for ms in [1.0f64, 2.0, 5.0, 12.0] {
            let t = end + Duration::from_secs_f64(ms * 1e-3);
            let u = ms / 2.0;
            let want = 1e-3 * (1.0 + 0.02 * (-u).exp() * u.sin());
            assert!((h.true_pose_at(t).x - want).abs() < 1e-12, "{ms} ms: {} vs {want}", h.true_pose_at(t).x);
        }
        let settle = settle_time(&target, 2e-3, &TravelLimits::table1().resolution);
        assert!((settle.as_secs_f64() - 2e-3 * (0.02f64 * 1e-3 / 1e-9).ln()).abs() < 1e-9, "{settle:?}");
        assert_eq!(h.true_pose_at(end + settle + Duration::from_micros(1)), target);
        std::thread::sleep((end + Duration::from_millis(2)).saturating_duration_since(Instant::now()));
        assert_eq!(s.motion().unwrap(), MotionState::Settling);
        s.wait_settled(Duration::from_secs(1)).unwrap();
        assert!(t0.elapsed() >= Duration::from_millis(50) + settle, "settled after {:?}", t0.elapsed());
        assert_eq!(s.motion().unwrap(), MotionState::Stopped);
        assert_eq!(h.true_pose(), target);
        assert_eq!(settle_time(&Pose { x: 49e-9, ..Pose::ZERO }, 2e-3, &[1e-9; 6]), Duration::ZERO);
    }

    /// The true path is kept: where the plate was before a later move is still known.
    #[test]
    fn the_true_path_is_kept_across_moves() {
        let speed = StageSpeed { linear_m_s: 0.01, angular_rad_s: 1.0 };
        let mut s = SimStage::new(TravelLimits::table1(), speed, Pose::ZERO);
        let h = s.handle();
        s.move_to(&Pose { x: 100e-6, ..Pose::ZERO }).unwrap(); // 10 ms
        let first = s.motion.lock().unwrap().reported.start;
        s.wait_settled(Duration::from_secs(1)).unwrap();
        s.move_to(&Pose { x: -100e-6, ..Pose::ZERO }).unwrap();
        let mid = h.true_pose_at(first + Duration::from_millis(5)).x;
        assert!((mid - 50e-6).abs() < 1e-9, "half way along the first move: {mid}");
        assert_eq!(h.true_pose_at(first - Duration::from_millis(1)), Pose::ZERO, "before it: where it began");
    }
}
