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
//! the stage reports it settled.
//!
//! Precision-aware acquisition: n = `frames` while far from the goal, n = `frames_fine` once
//! the previous step predicted less than [`FINE_MOTION_PX`] of image motion at full
//! resolution, where the noise, not the distance, limits the accuracy. The precision bound the
//! stop criterion uses is the one for the n of each iteration.

use photoservo_core::criteria::{Monitor, Observation, StopReason, Verdict};
use photoservo_core::filters::{Scratch, gaussian, median};
use photoservo_core::servo::{Servo, StepReport};
use photoservo_core::{FrameAverager, ImageF32, ImageU8, Pose};
use photoservo_hw::stage::poll_settled;
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use std::time::{Duration, Instant};

/// Image processing of section III-B.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Processing {
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
}

impl Processing {
    /// Whether the images are used as averaged, unfiltered (their noise then is v(n) per pixel,
    /// independent between pixels, as the servo's noise corrections assume).
    pub fn is_identity(&self) -> bool {
        self.median_window.is_none_or(|k| k <= 1) && self.gaussian_sigma.is_none_or(|s| s <= 0.0)
    }
}

/// Acquisition and processing buffers.
pub struct Processor {
    pub processing: Processing,
    avg: FrameAverager,
    frame: ImageU8,
    a: ImageF32,
    b: ImageF32,
    scratch: Scratch,
}

impl Processor {
    pub fn new(width: usize, height: usize, processing: Processing) -> Self {
        Processor {
            processing,
            avg: FrameAverager::new(width, height),
            frame: ImageU8::new(width, height),
            a: ImageF32::new(width, height),
            b: ImageF32::new(width, height),
            scratch: Scratch::default(),
        }
    }
    /// Grabs `n` frames, averages them and filters the mean; returns the processed image.
    pub fn acquire(&mut self, cam: &mut dyn Camera, n: u32) -> Result<&ImageF32, CameraError> {
        self.grab(cam, n)?;
        Ok(self.process_grabbed())
    }
    /// Grabs `n` frames and averages them (the acquisition alone, timed apart by the loop).
    pub fn grab(&mut self, cam: &mut dyn Camera, n: u32) -> Result<(), CameraError> {
        self.avg.clear();
        for _ in 0..n.max(1) {
            cam.grab(&mut self.frame)?;
            self.avg.add(&self.frame);
        }
        Ok(())
    }
    /// Filters the mean of the frames [`Self::grab`] took; returns the processed image.
    pub fn process_grabbed(&mut self) -> &ImageF32 {
        self.avg.mean_into(&mut self.a);
        self.process_in_place()
    }
    /// The last processed image.
    pub fn processed(&self) -> &ImageF32 {
        &self.a
    }
    /// Filters an already averaged image (a desired image captured earlier).
    pub fn process(&mut self, mean: &ImageF32) -> &ImageF32 {
        self.a.data.copy_from_slice(&mean.data);
        self.process_in_place()
    }
    fn process_in_place(&mut self) -> &ImageF32 {
        if let Some(w) = self.processing.median_window {
            median(&self.a, w, &mut self.b, &mut self.scratch);
            std::mem::swap(&mut self.a, &mut self.b);
        }
        if let Some(s) = self.processing.gaussian_sigma {
            gaussian(&self.a, s, &mut self.b, &mut self.scratch);
            std::mem::swap(&mut self.a, &mut self.b);
        }
        &self.a
    }
}

/// Predicted image motion (pixels, full resolution) under which the loop averages
/// `frames_fine` frames.
pub const FINE_MOTION_PX: f64 = 1.0;

/// Where an iteration's time went, milliseconds, measured (never modelled) on the monotonic
/// clock; the phases follow each other, so they add up to the whole but for the hook's own
/// time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// Reading the stage's pose.
    pub pose_ms: f64,
    /// Grabbing and averaging the frames: exposure, readout and transfer (a paced camera's
    /// frame periods; the simulator's rendering when unpaced).
    pub acquire_ms: f64,
    /// Filtering and the servo step.
    pub compute_ms: f64,
    /// Commanding the move (the driver's request and its reply).
    pub command_ms: f64,
    /// From the command to the stage reporting it settled: the motion and the settle (0 on
    /// the iteration that ends the run, which commands nothing).
    pub motion_ms: f64,
    /// The whole iteration.
    pub total_ms: f64,
}

impl Timing {
    /// The phases in order, named as the telemetry, the metrics and the dashboard name them.
    pub const PHASES: [&'static str; 5] = ["pose", "acquire", "compute", "command", "motion"];
    /// The phases' milliseconds in [`Self::PHASES`]'s order.
    pub fn phases(&self) -> [f64; 5] {
        [self.pose_ms, self.acquire_ms, self.compute_ms, self.command_ms, self.motion_ms]
    }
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
    let mut near = false;
    let result: Result<Outcome, LoopError> = (|| loop {
        let t0 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        let q = stage.pose()?;
        let t_pose = Instant::now();
        let (frames, bound) = if near { (cfg.frames_fine, &cfg.bound_fine) } else { (cfg.frames, &cfg.bound) };
        servo.set_current_frames(frames);
        proc.grab(cam, frames)?;
        let t_acquired = Instant::now();
        let img = proc.process_grabbed();
        let report = servo.step(img, &q);
        let t_computed = Instant::now();
        let mut timing = Timing {
            pose_ms: ms(t0, t_pose),
            acquire_ms: ms(t_pose, t_acquired),
            compute_ms: ms(t_acquired, t_computed),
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
        near = report.level == 0 && report.motion_px < FINE_MOTION_PX;
        let end = match &verdict {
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
        };
        if let Some(o) = end {
            it.timing.total_ms = ms(t0, Instant::now());
            hook(&it, proc.processed());
            return Ok(o);
        }
        let target = q.plus(&report.step);
        let t_command = Instant::now();
        stage.move_to(&target)?;
        let t_commanded = Instant::now();
        // Wait for the stage, but let a halt through at once.
        match poll_settled(stage, cfg.settle_timeout, || (poll() == Control::Stop).then_some(StageError::Halted)) {
            Ok(()) => {}
            Err(StageError::Halted) => return Ok(Outcome::Stopped),
            Err(e) => return Err(e.into()),
        }
        let t_settled = Instant::now();
        timing.command_ms = ms(t_command, t_commanded);
        timing.motion_ms = ms(t_commanded, t_settled);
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
