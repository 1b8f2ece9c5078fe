//! The servo loop over devices: acquire, process, step, check, move, settle. Used by the
//! scenario runner (and the server's control thread).
//!
//! Per iteration: read the stage pose q; grab n frames and average them (eq. 16); median
//! (eq. 17) and Gaussian filters; one [`Servo::step`]; the [`Monitor`] decides whether to go
//! on; the step is added to q, checked against the travel, commanded, and waited for. Every
//! buffer is allocated before the loop.
//!
//! Each iteration's time is measured phase by phase on the monotonic clock ([`Timing`]): the
//! pose read, the frames' acquisition, the computation, the move's command and the motion until
//! the stage reports it settled; within them, for devices that tell, the wait for a fresh
//! exposure, the exposure, the readout, and the stage's settle.
//!
//! No stale frame: once the stage has settled (and at the start, once it is at rest), the camera
//! is told to drop what was exposed before ([`Camera::discard_before`]), and any frame it still
//! delivers whose exposure began before that instant ([`Camera::last_exposure`]) is refused and
//! grabbed again; a camera that keeps delivering stale frames fails the run.
//!
//! Frames by need: n = `frames` while far from the goal; n = `frames_fine` once the previous
//! step predicted less than [`FINE_MOTION_PX`] of image motion in full-resolution pixels (at
//! full resolution, or at a coarse level when the servo goes on at full resolution) or the
//! monitor found its correction small, where the noise, not the distance, limits the accuracy.
//! The precision bound the stop criterion uses is the one for the n of each iteration. The fine
//! frames are also corrected one by one as they arrive ([`Servo::correction_of`]; a triggered
//! camera's frame period hides the time): their spread at rest is the end check's evidence
//! beside the last iterations' innovations ([`photoservo_core::precision::EndCheck`]).
//!
//! The end, when `frames_fine` > `frames`: a fine correction within [`FINAL_OVER_SMALL`] ×
//! `bound_factor` bounds (4 at the default) is the last. It is commanded (computed from the
//! averaged frames, it leaves the pose off by its own noise, the bound), and images of `frames`
//! frames then confirm it while the stage holds: as many as the stop rule's `consecutive` less
//! the streak of small corrections before it and the fine one counted as `frames_fine` /
//! `frames` of them (the evidence of that many frames), one at least: one at the defaults; each
//! correction within [`CONFIRM_OVER_SMALL`] × `bound_factor` σ (3 at the default) of what the
//! fine one left and their own noise. A confirmation outside is an ordinary iteration again;
//! after [`CONFIRM_REFUSALS`] of them in a run, one frame is not trusted and the confirming
//! images average `frames_fine` frames (σ √2 × the fine bound).
//! The monitor still judges divergence, the iteration limit, the image cost and the stage's
//! resolution.
//!
//! The acquisition (frames grabbed, stale ones refused, averaged and filtered) lives in
//! [`acquire`]; the iteration's timeline in [`timing`]; a tour of poses for the measurements
//! that move the stage themselves (calibration, flat field) in [`tour`].

mod acquire;
mod timing;
pub mod tour;

pub use acquire::{Grabbed, MAX_STALE, Processing, Processor, grab_fresh};
pub use timing::Timing;

use photoservo_core::criteria::{Monitor, Observation, StopReason, Verdict};
use photoservo_core::precision::FrameSpread;
use photoservo_core::servo::{Servo, StepReport};
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::stage::{MotionState, poll_while};
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use std::time::{Duration, Instant};

/// Predicted image motion (pixels, full resolution) under which the loop averages
/// `frames_fine` frames.
pub const FINE_MOTION_PX: f64 = 1.0;

/// Bounds of `frames_fine` frames within which a fine correction is the last (commanded, then
/// confirmed), as a multiple of the stop rule's `bound_factor`: 4 bounds at its default 2.
/// Within them the linear model holds, and the pose after it is off by the correction's own
/// noise, the bound.
pub const FINAL_OVER_SMALL: f64 = 2.0;

/// σ within which a confirming image's correction must be on every axis, σ² = bound_fine² +
/// bound² (what the fine correction left, and the confirming frames' noise), as a multiple of
/// `bound_factor`: 3 σ at its default 2. With `bound_factor` 0 both rules keep the step
/// thresholds alone, as the small-step rule does.
pub const CONFIRM_OVER_SMALL: f64 = 1.5;

/// The allowance for one image's noise, in σ of `frames` frames per `bound_factor` (1 σ at its
/// default 2), beyond which the first frames of a fine image end its acquisition: their
/// correction says the pose is too far for a last fine correction, and the other frames would
/// be spent on an ordinary iteration. Measured in the paced lab (release, this machine): with no
/// allowance the seed's Fig. 5 fine image stopped at its first frame (5 iterations, 1.83 × the
/// limit); with 3 σ the domain-3x starts let through fine images that were not the last (2.33 ×
/// where 2.28 ×); 1 σ gives 1.73 × and 2.28 ×.
pub const BY_NEED_NOISE: f64 = 0.5;

/// Confirmations refused in a run after which the confirming images average `frames_fine` frames.
pub const CONFIRM_REFUSALS: usize = 2;

/// How the next image is taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Next {
    /// `frames` frames, far from the goal.
    Coarse,
    /// `frames_fine` frames, where the noise limits the accuracy.
    Fine,
    /// `frames` frames confirming the pose a small fine correction reached.
    Confirm,
}

/// One iteration as recorded and reported.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iteration {
    pub iteration: usize,
    /// Frames averaged for this iteration's image.
    pub frames: u32,
    /// The precision bound for those frames, SI.
    pub bound: [f64; 6],
    /// Seconds since the run started (wall clock).
    pub t_s: f64,
    /// The believed pose when the image was taken.
    pub pose: Pose,
    /// Believed pose minus desired pose.
    pub pose_error: Pose,
    pub report: StepReport,
    /// Where its time went.
    pub timing: Timing,
    /// Frames refused because their exposure began before the stage settled.
    pub stale_frames: u32,
    /// A fine image's frames corrected one by one at rest, when the servo could
    /// ([`Servo::correction_of`]): the end check's evidence from one image.
    pub frame_spread: Option<FrameSpread>,
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    Converged(String),
    MaxIterations,
    Diverged(String),
    Stopped,
    Failed(String),
    /// The steps fell below the stage's resolution short of the goal (see `criteria`).
    Stalled(String),
}

impl Outcome {
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Converged(_) => "converged",
            Outcome::MaxIterations => "max_iterations",
            Outcome::Diverged(_) => "diverged",
            Outcome::Stopped => "stopped",
            Outcome::Failed(_) => "failed",
            Outcome::Stalled(_) => "stalled",
        }
    }
    pub fn detail(&self) -> String {
        match self {
            Outcome::Converged(s) | Outcome::Diverged(s) | Outcome::Failed(s) | Outcome::Stalled(s) => s.clone(),
            Outcome::MaxIterations => "reached the iteration limit".into(),
            Outcome::Stopped => "stopped on request".into(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
enum LoopError {
    #[error("stage: {0}")]
    Stage(#[from] StageError),
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
}

/// What the caller's per-iteration hook tells the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Continue,
    Stop,
}

pub struct LoopConfig {
    pub frames: u32,
    /// The precision bound with `frames` per image, SI.
    pub bound: [f64; 6],
    /// Frames near the goal, and the bound with them.
    pub frames_fine: u32,
    pub bound_fine: [f64; 6],
    /// The stop rule's `consecutive`: when `frames_fine` > `frames`, the confirming images after
    /// the last fine correction make up what the monitor's streak of small corrections and the
    /// fine one (worth `frames_fine` / `frames`) lack, one at least.
    pub consecutive: usize,
    pub settle_timeout: Duration,
}

/// Runs the servo until the monitor ends it, the hook asks to stop, or a device fails. `hook`
/// sees every iteration and its processed image; `poll` is asked while the stage settles, so that a halt acts at once.
/// On any end but convergence the stage is told to stop; it is never commanded outside its
/// travel (the stage refuses, and the run fails naming the axis).
#[allow(clippy::too_many_arguments)]
pub fn run(
    stage: &mut dyn Stage,
    cam: &mut dyn Camera,
    servo: &mut Servo,
    monitor: &mut Monitor,
    proc: &mut Processor,
    cfg: &LoopConfig,
    hook: &mut dyn FnMut(&Iteration, &ImageF32) -> Control,
    poll: &mut dyn FnMut() -> Control,
) -> Outcome {
    let start = Instant::now();
    let desired = *servo.desired_pose();
    let mut iteration = 0usize;
    let mut next = Next::Coarse;
    let confirming = cfg.frames_fine > cfg.frames;
    let (mut confirmed, mut needed) = (0usize, 1usize);
    // A confirming image's correction: the fine correction's noise left in the pose and the
    // confirming frames' own, independent.
    let confirm_sigma: [f64; 6] = std::array::from_fn(|i| cfg.bound_fine[i].hypot(cfg.bound[i]));
    // After two confirmations refused, one frame's image is not to be trusted here (its noise is
    // more than its bound says): confirm with the fine frames from then on.
    let fine_sigma: [f64; 6] = std::array::from_fn(|i| cfg.bound_fine[i] * std::f64::consts::SQRT_2);
    let mut refused = 0usize;
    // Frames from before this instant are stale: the stage at rest at the start, then each
    // settle.
    let mut fresh_after = None;
    let result: Result<Outcome, LoopError> = (|| loop {
        if fresh_after.is_none() {
            match wait(stage, cfg.settle_timeout, poll, MotionState::unsettled) {
                Ok(()) => {}
                Err(StageError::Halted) => return Ok(Outcome::Stopped),
                Err(e) => return Err(e.into()),
            }
            let t = Instant::now();
            cam.discard_before(t)?;
            fresh_after = Some(t);
        }
        let t0 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        let q = stage.pose()?;
        let t_pose = Instant::now();
        let mut this = next;
        let slow_confirm = refused >= CONFIRM_REFUSALS;
        let (mut frames, mut bound) = match this {
            Next::Confirm if slow_confirm => (cfg.frames_fine, &cfg.bound_fine),
            Next::Fine => (cfg.frames_fine, &cfg.bound_fine),
            Next::Coarse | Next::Confirm => (cfg.frames, &cfg.bound),
        };
        servo.set_current_frames(frames);
        // A fine image's frames, each corrected alone while the next one is exposed; once
        // `frames` of them say the pose is further than a last fine correction may start from
        // (beyond FINAL_OVER_SMALL × `bound_factor` fine bounds and BY_NEED_NOISE ×
        // `bound_factor` σ of their own noise on some axis), the rest are not taken: the image
        // is an ordinary one of `frames` frames.
        let mut spread = FrameSpread::default();
        let factor = monitor.stop.bound_factor;
        let floor = monitor.stop.step_threshold;
        let far = |c: &[f64; 6]| {
            (0..6).any(|i| {
                let reach = FINAL_OVER_SMALL * factor * cfg.bound_fine[i] + BY_NEED_NOISE * factor * cfg.bound[i];
                cfg.bound_fine[i].is_finite() && c[i].abs() > floor[i].max(reach)
            })
        };
        let by_need = this == Next::Fine && confirming && factor > 0.0;
        let grabbed = if frames > 1 && frames == cfg.frames_fine && servo.active_level() == 0 {
            proc.grab_each(cam, frames, fresh_after, &mut |f| {
                if let Some(c) = servo.correction_of(f, &q, 1) {
                    spread.add(c.as_slice());
                }
                !(by_need && spread.frames == cfg.frames.max(1) as usize && far(&spread.mean()))
            })?
        } else {
            proc.grab(cam, frames, fresh_after)?
        };
        if proc.frames_grabbed() < frames {
            (this, frames, bound) = (Next::Coarse, proc.frames_grabbed(), &cfg.bound);
            servo.set_current_frames(frames);
        }
        let frame_spread = (spread.frames > 1).then_some(spread);
        let t_acquired = Instant::now();
        let (wait_ms, exposure_ms, readout_ms) = grabbed.split(t_pose, t_acquired);
        let img = proc.process_grabbed();
        let report = servo.step(img, &q);
        let t_computed = Instant::now();
        let mut timing = Timing {
            pose_ms: ms(t0, t_pose),
            acquire_ms: ms(t_pose, t_acquired),
            compute_ms: ms(t_acquired, t_computed),
            wait_ms,
            exposure_ms,
            readout_ms,
            ..Timing::default()
        };
        iteration += 1;
        let pose_error = q.minus(&desired);
        // The stop criteria judge the full correction the image predicts (undamped, before λ
        // and saturation), so that neither a small gain nor heavy damping stops a run that is
        // still far from the goal.
        let correction = report.correction;
        let resolution = stage.limits().resolution;
        let verdict = monitor.observe(&Observation {
            step: &correction,
            rms: report.rms,
            pose_error: &pose_error,
            bound,
            fine: report.level == 0,
            commanded: &report.step,
            resolution: Some(&resolution),
        });
        // Within k bounds on every axis, or the step threshold where that is larger (an axis the
        // image does not observe, its bound infinite, has the threshold alone), as the monitor
        // judges a small step.
        let within = |k: f64, b: &[f64; 6]| {
            (0..6).all(|i| correction[i].abs() <= floor[i].max(if b[i].is_finite() { k * b[i] } else { 0.0 }))
        };
        // Near: the step barely moved the image, or the monitor already finds it small; or a
        // coarse level's step moved it less than a full-resolution pixel and the servo goes on
        // at full resolution (where the noise, not the distance, is then what is left).
        let small = monitor.small_streak() > 0;
        let full_px = report.motion_px * f64::from(1u32 << report.level.min(16));
        let near = (report.level == 0 && (report.motion_px < FINE_MOTION_PX || small))
            || (report.level > 0 && servo.active_level() == 0 && full_px < FINE_MOTION_PX);
        // What this iteration does next: command its step or hold, and how the next image is
        // taken (see the module doc).
        let ordinary = (true, if near { Next::Fine } else { Next::Coarse });
        let (command, then) = match this {
            Next::Fine if confirming && report.level == 0 && within(FINAL_OVER_SMALL * factor, &cfg.bound_fine) => {
                confirmed = 0;
                needed = confirmations_needed(cfg, monitor.small_streak());
                (true, Next::Confirm)
            }
            Next::Confirm
                if within(CONFIRM_OVER_SMALL * factor, if slow_confirm { &fine_sigma } else { &confirm_sigma }) =>
            {
                confirmed += 1;
                (false, Next::Confirm)
            }
            Next::Confirm => {
                refused += 1;
                ordinary
            }
            _ => ordinary,
        };
        next = then;
        let confirmed_end = this == Next::Confirm && !command && confirmed >= needed;
        let end = match &verdict {
            // Confirmed: the fine correction commanded, then the confirming frames within it.
            _ if confirmed_end => Some(Outcome::Converged(format!(
                "the last fine correction ({} frames) was commanded, and {confirmed} confirming image(s) of {} frame(s) \
                 found the pose within {} σ of it",
                cfg.frames_fine,
                frames,
                CONFIRM_OVER_SMALL * monitor.stop.bound_factor
            ))),
            // Confirming, the small-step rule gives way to the confirmation.
            Verdict::Converged(StopReason::SmallStep) | Verdict::Continue if confirming => None,
            Verdict::Continue => None,
            Verdict::Converged(StopReason::SmallStep) => Some(Outcome::Converged(
                "the predicted correction stayed below the step thresholds (or the precision bound)".into(),
            )),
            Verdict::Converged(StopReason::LowCost) => {
                Some(Outcome::Converged("the image error fell below cost_threshold".into()))
            }
            Verdict::Converged(StopReason::BelowResolution) => Some(Outcome::Converged(format!(
                "the commanded steps stayed below the stage's resolution (the velocity converged); \
                 remaining predicted correction {}",
                correction_text(&correction)
            ))),
            Verdict::MaxIterations => Some(Outcome::MaxIterations),
            Verdict::Diverged(d) => Some(Outcome::Diverged(d.to_string())),
            Verdict::Stalled(s) => Some(Outcome::Stalled(s.to_string())),
        };
        let mut it = Iteration {
            iteration,
            frames,
            bound: *bound,
            t_s: start.elapsed().as_secs_f64(),
            pose: q,
            pose_error,
            report,
            timing,
            stale_frames: grabbed.stale,
            frame_spread,
        };
        if let Some(o) = end {
            it.timing.total_ms = ms(t0, Instant::now());
            hook(&it, proc.processed());
            return Ok(o);
        }
        if !command {
            // Confirming: the stage holds; frames from now on are as fresh as the last settle.
            it.timing.total_ms = ms(t0, Instant::now());
            if hook(&it, proc.processed()) == Control::Stop {
                return Ok(Outcome::Stopped);
            }
            continue;
        }
        let target = q.plus(&report.step);
        let t_command = Instant::now();
        stage.move_to(&target)?;
        let t_commanded = Instant::now();
        // Wait for the stage to arrive, then to settle, but let a halt through at once.
        let waited = wait(stage, cfg.settle_timeout, poll, MotionState::travelling)
            .map(|()| Instant::now())
            .and_then(|t| wait(stage, cfg.settle_timeout, poll, MotionState::unsettled).map(|()| t));
        let t_arrived = match waited {
            Ok(t) => t,
            Err(StageError::Halted) => return Ok(Outcome::Stopped),
            Err(e) => return Err(e.into()),
        };
        let t_settled = Instant::now();
        cam.discard_before(t_settled)?;
        fresh_after = Some(t_settled);
        timing.command_ms = ms(t_command, t_commanded);
        timing.motion_ms = ms(t_commanded, t_settled);
        timing.settle_ms = ms(t_arrived, t_settled);
        timing.total_ms = ms(t0, t_settled);
        it.timing = timing;
        if hook(&it, proc.processed()) == Control::Stop {
            return Ok(Outcome::Stopped);
        }
    })();
    match result {
        Ok(Outcome::Converged(s)) => Outcome::Converged(s),
        Ok(o) => {
            let _ = stage.stop();
            o
        }
        Err(e) => {
            let _ = stage.stop();
            Outcome::Failed(e.to_string())
        }
    }
}

/// Polls the stage while `busy` says so, at most `timeout`; the caller's `poll` asking to stop
/// ends the wait at once with [`StageError::Halted`].
fn wait(
    stage: &mut dyn Stage,
    timeout: Duration,
    poll: &mut dyn FnMut() -> Control,
    busy: fn(MotionState) -> bool,
) -> Result<(), StageError> {
    poll_while(stage, timeout, || (poll() == Control::Stop).then_some(StageError::Halted), busy)
}

/// The confirming images a commanded fine correction needs: the stop rule's `consecutive`
/// small corrections, less those in the monitor's `streak` before the fine one, less the fine
/// one counted as `frames_fine / frames` of them (its image is the evidence of that many
/// frames, its noise that many times smaller in variance); one at least. At the defaults
/// (3 in a row, 4 frames against 1) a single one-frame image confirms the end.
fn confirmations_needed(cfg: &LoopConfig, streak: usize) -> usize {
    let before = streak.saturating_sub(1);
    let fine = (cfg.frames_fine / cfg.frames.max(1)).max(1) as usize;
    cfg.consecutive.saturating_sub(before + fine).max(1)
}

/// A correction at the edge: x, y, z in µm and the rotations in degrees.
fn correction_text(c: &nalgebra::Vector6<f64>) -> String {
    format!(
        "{:.4}, {:.4}, {:.4} µm, {:.6}, {:.6}, {:.6}°",
        c[0] * 1e6,
        c[1] * 1e6,
        c[2] * 1e6,
        c[3].to_degrees(),
        c[4].to_degrees(),
        c[5].to_degrees()
    )
}
