//! The control thread: the one owner of the stage and the camera.
//!
//! Handlers send [`Command`]s over a channel and get their answer on a oneshot. The thread runs
//! at most one servo run at a time, inside itself; during a run it keeps reading commands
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
//! Run states: idle → running → converged | max_iterations | stopped | failed | diverged
//! (and `interrupted` for a run the process did not survive).

use super::images::ImageSlot;
use super::metrics::Metrics;
use super::protocol::BoundUmDeg;
use super::protocol::{DesiredInfo, RunInfo, StateResponse as StateSnapshot};
use super::store::StoreMsg;
use super::telemetry::Telemetry;
use crate::config::{Lab, Method, PoseUmDeg, ServoConfig};
use crate::scenario::median;
use crate::servo_loop::{self, Control, LoopConfig, Outcome, Processing, Processor};
use photoservo_core::criteria::Monitor;
use photoservo_core::servo::Servo;
use photoservo_core::{ImageF32, ImageU8, Pose};
use photoservo_hw::halt::HaltGuard;
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use serde_json::{Value, json};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use tokio::sync::{oneshot, watch};

/// Why a command was refused; the API maps each kind to its status.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandError {
    /// 409: a run is active (or the command conflicts with the state).
    Busy(String),
    /// 412: a precondition is missing (no desired image).
    Precondition(String),
    /// 422: a parameter is out of range; names the field.
    Invalid { field: String, message: String },
    /// 404: no such run.
    NotFound(String),
    /// 503: a device or the store failed.
    Unavailable(String),
    /// 507: the data directory has no room for the run's records.
    Storage(String),
    /// 409: the operator halted the stage before the operation finished (or before it began).
    Halted(String),
}

pub type Reply<T> = oneshot::Sender<Result<T, CommandError>>;

/// A request to the control thread.
/// `epoch` is the halt epoch when the request arrived: a halt since then refuses it.
pub enum Command {
    Move {
        target: PoseUmDeg,
        relative: bool,
        given: [bool; 6],
        epoch: u64,
        reply: Reply<PoseUmDeg>,
    },
    CaptureDesired {
        frames: u32,
        median_window: Option<usize>,
        gaussian_sigma: Option<f64>,
        epoch: u64,
        reply: Reply<DesiredInfo>,
    },
    StartRun {
        request: Box<ServoConfig>,
        epoch: u64,
        reply: Reply<i64>,
    },
    StopRun {
        id: i64,
        reply: Reply<()>,
    },
    NoiseMap {
        frames: u32,
        epoch: u64,
        reply: Reply<Value>,
    },
    Shutdown,
}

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

struct Desired {
    /// The mean of n* frames, before filtering (each run applies its own filters).
    mean: ImageF32,
    /// The filtered version shown as desired.png.
    shown: ImageF32,
    info: DesiredInfo,
}

struct Thread {
    p: ControlParts,
    rx: Receiver<Command>,
    desired: Option<Desired>,
    preview: Processor,
    frame: ImageU8,
    last_preview: Instant,
    measured_sigma: Option<f64>,
    shutting_down: bool,
}

/// Starts the control thread.
pub fn spawn(parts: ControlParts, rx: Receiver<Command>) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("photoservo-control".into())
        .spawn(move || {
            let (w, h) = parts.camera.size();
            let mut t = Thread {
                preview: Processor::new(w, h, Processing { median_window: None, gaussian_sigma: None }),
                frame: ImageU8::new(w, h),
                p: parts,
                rx,
                desired: None,
                last_preview: Instant::now() - Duration::from_secs(1),
                measured_sigma: None,
                shutting_down: false,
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

    /// While idle: follow the stage's motion and keep the live view fresh.
    fn idle_tick(&mut self) {
        // The live view is no operation a halt ends.
        self.p.halt.arm();
        self.publish_stage();
        let period = Duration::from_secs_f64(1.0 / self.p.image_rate_hz);
        if self.last_preview.elapsed() >= period {
            self.last_preview = Instant::now();
            if let Ok(img) = self.preview.acquire(self.p.camera.as_mut(), 1) {
                self.p.images.offer(img, self.desired.as_ref().map(|d| &d.shown), 0, 0);
            }
        }
    }

    fn publish_stage(&mut self) {
        let pose = self.p.stage.pose().ok();
        let motion = self.p.stage.motion().ok();
        self.p.state.send_if_modified(|s| {
            let (np, nm) = (pose.map(|q| pose_edge(&q)), motion.map(|m| format!("{m:?}").to_lowercase()));
            let changed = s.pose != np || s.motion != nm;
            s.pose = np;
            s.motion = nm;
            changed
        });
    }

    fn handle_idle(&mut self, cmd: Command) {
        match cmd {
            Command::Move { target, relative, given, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.do_move(target, relative, given));
                let _ = reply.send(r);
            }
            Command::CaptureDesired { frames, median_window, gaussian_sigma, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.capture(frames, median_window, gaussian_sigma));
                let _ = reply.send(r);
            }
            Command::StartRun { request, epoch, reply } => {
                if let Err(e) = armed(&self.p.halt, epoch) {
                    let _ = reply.send(Err(e));
                } else {
                    self.start_run(request, reply);
                }
            }
            Command::StopRun { id, reply } => {
                let _ = reply.send(Err(CommandError::Busy(format!("run {id} is not active"))));
            }
            Command::NoiseMap { frames, epoch, reply } => {
                let r = armed(&self.p.halt, epoch).and_then(|_| self.noise_map(frames));
                let _ = reply.send(r);
            }
            Command::Shutdown => self.shutting_down = true,
        }
    }

    fn do_move(&mut self, target: PoseUmDeg, relative: bool, given: [bool; 6]) -> Result<PoseUmDeg, CommandError> {
        let now = self.p.stage.pose().map_err(stage_error)?;
        let cur = pose_edge(&now).to_array();
        let t = target.to_array();
        let mut goal = [0.0; 6];
        for i in 0..6 {
            goal[i] = if relative {
                cur[i] + if given[i] { t[i] } else { 0.0 }
            } else if given[i] {
                t[i]
            } else {
                cur[i]
            };
        }
        let goal = PoseUmDeg::from_array(goal);
        self.p.stage.move_to(&goal.to_pose()).map_err(stage_error)?;
        self.publish_stage();
        Ok(goal)
    }

    fn grab_mean(&mut self, frames: u32) -> Result<ImageF32, CommandError> {
        let (w, h) = self.p.camera.size();
        let mut avg = photoservo_core::FrameAverager::new(w, h);
        for _ in 0..frames {
            self.p.camera.grab(&mut self.frame).map_err(camera_error)?;
            avg.add(&self.frame);
        }
        let mut mean = ImageF32::new(w, h);
        avg.mean_into(&mut mean);
        Ok(mean)
    }

    fn capture(
        &mut self,
        frames: u32,
        median_window: Option<usize>,
        gaussian_sigma: Option<f64>,
    ) -> Result<DesiredInfo, CommandError> {
        self.p.stage.wait_settled(Duration::from_secs_f64(self.p.lab.settle_timeout_s)).map_err(stage_error)?;
        let pose = self.p.stage.pose().map_err(stage_error)?;
        let mean = self.grab_mean(frames)?;
        let mut proc = Processor::new(mean.width, mean.height, Processing { median_window, gaussian_sigma });
        let shown = proc.process(&mean).clone();
        // The bound for the server's default run settings, with these filters and frames.
        let defaults = self.p.servo_defaults.clone();
        let bound =
            match defaults.resolve(defaults.method(Method::Default, "servo.").unwrap_or(Method::Default), "servo.") {
                Ok(settings) => {
                    let servo = Servo::new(settings.params, self.p.lab.believed, &shown, pose);
                    self.sigma().map(|s| BoundUmDeg::from_si(&servo.precision_bound(s, settings.frames_fine, frames)))
                }
                Err(_) => None,
            };
        let info = DesiredInfo {
            captured_at: super::store::now(),
            pose: pose_edge(&pose),
            frames,
            median_window,
            gaussian_sigma,
            precision_bound: bound,
        };
        self.desired = Some(Desired { mean, shown, info: info.clone() });
        self.p.state.send_modify(|s| s.desired = Some(info.clone()));
        if let Some(d) = &self.desired {
            self.p.images.set_desired(&d.shown);
        }
        Ok(info)
    }

    /// Per-frame noise σ for the precision bound: measured by a noise map, else the simulated
    /// sensor's σ with quantisation.
    fn sigma(&self) -> Option<f64> {
        self.measured_sigma.or_else(|| Some((self.p.lab.sensor.noise_sigma.powi(2) + 1.0 / 12.0).sqrt()))
    }

    fn noise_map(&mut self, frames: u32) -> Result<Value, CommandError> {
        // The API checked the range; the buffers below are sized by the camera, not by `frames`.
        if let Err(e) = crate::config::ranges::NOISE_FRAMES.check_int(frames, "frames") {
            return Err(CommandError::Invalid { field: e.field, message: e.message });
        }
        self.p.stage.wait_settled(Duration::from_secs_f64(self.p.lab.settle_timeout_s)).map_err(stage_error)?;
        let (w, h) = self.p.camera.size();
        let mut sum = vec![0f64; w * h];
        let mut sum2 = vec![0f64; w * h];
        for _ in 0..frames {
            self.p.camera.grab(&mut self.frame).map_err(camera_error)?;
            for ((s, s2), &v) in sum.iter_mut().zip(sum2.iter_mut()).zip(&self.frame.data) {
                let v = v as f64;
                *s += v;
                *s2 += v * v;
            }
        }
        let n = frames as f64;
        let sd: Vec<f64> =
            sum.iter().zip(&sum2).map(|(&s, &s2)| ((s2 - s * s / n) / (n - 1.0)).max(0.0).sqrt()).collect();
        let mean_var = sd.iter().map(|v| v * v).sum::<f64>() / sd.len() as f64;
        let mut sorted = sd.clone();
        let med = median(&mut sorted);
        let max = sorted.last().copied().unwrap_or(0.0);
        // The seed's Fig. 6 convention: darker where the intensity varies more.
        let scale = if max > 0.0 { 255.0 / max } else { 0.0 };
        let png = super::images::encode_gray(
            w,
            h,
            &sd.iter().map(|v| (255.0 - v * scale).round().clamp(0.0, 255.0) as u8).collect::<Vec<_>>(),
        );
        // The bound wants the rms σ (quantisation included: frames at rest are 8-bit too).
        let sigma = (mean_var + 1.0 / 12.0).sqrt();
        self.measured_sigma = Some(sigma);
        self.p.images.set_noise_map(png);
        let summary = json!({"frames": frames, "mean_sigma": mean_var.sqrt(), "median_sigma": med, "max_sigma": max,
                             "sigma_for_bound": sigma, "image": "/api/images/noise.png"});
        self.p.state.send_modify(|s| s.noise = Some(summary.clone()));
        Ok(summary)
    }

    fn start_run(&mut self, request: Box<ServoConfig>, reply: Reply<i64>) {
        // The request is judged first: a bad field is named whatever the lab's state.
        let merged = self.p.servo_defaults.overlay(&request);
        let settings = match merged.method(Method::Default, "").and_then(|m| merged.resolve(m, "")) {
            Ok(s) => s,
            Err(e) => {
                let _ = reply.send(Err(CommandError::Invalid { field: e.field, message: e.message }));
                return;
            }
        };
        let Some(desired) = self.desired.as_ref() else {
            let _ =
                reply.send(Err(CommandError::Precondition("capture a desired image first (POST /api/desired)".into())));
            return;
        };
        if let Err(e) = super::store::check_free_space(&self.p.data_dir, self.p.min_free_bytes) {
            let _ = reply.send(Err(CommandError::Storage(e)));
            return;
        }
        // The desired image through this run's filters.
        let (w, h) = (desired.mean.width, desired.mean.height);
        let processing = Processing { median_window: settings.median_window, gaussian_sigma: settings.gaussian_sigma };
        let mut proc = Processor::new(w, h, processing);
        let des = proc.process(&desired.mean).clone();
        let q_star = desired.info.pose.to_pose();
        let mut servo = Servo::new(settings.params, self.p.lab.believed, &des, q_star);
        let desired_frames = desired.info.frames;
        let bound_for =
            |n: u32| self.sigma().map(|s| servo.precision_bound(s, n, desired_frames)).unwrap_or([f64::INFINITY; 6]);
        // The run is held to the bound of its final, finely averaged images.
        let (bound_far, bound) = (bound_for(settings.frames), bound_for(settings.frames_fine));
        let initial_pose = match self.p.stage.pose() {
            Ok(q) => q,
            Err(e) => {
                let _ = reply.send(Err(stage_error(e)));
                return;
            }
        };
        let initial_img = match proc.acquire(self.p.camera.as_mut(), settings.frames) {
            Ok(i) => i.clone(),
            Err(e) => {
                let _ = reply.send(Err(camera_error(e)));
                return;
            }
        };
        let bound_edge = serde_json::to_value(BoundUmDeg::from_si(&bound)).unwrap_or(Value::Null);
        let (tx, rx) = std::sync::mpsc::channel();
        let params = serde_json::to_value(&merged).unwrap_or(Value::Null);
        let msg = StoreMsg::CreateRun {
            method: settings.method.name().into(),
            params,
            desired_pose: serde_json::to_value(desired.info.pose).unwrap_or(Value::Null),
            initial_pose: serde_json::to_value(pose_edge(&initial_pose)).unwrap_or(Value::Null),
            precision_bound: bound_edge.clone(),
            desired_png: super::images::encode_f32(&des),
            initial_png: super::images::encode_f32(&initial_img),
            reply: tx,
        };
        let id = match self.p.store.send(msg).ok().and_then(|_| rx.recv().ok()) {
            Some(Ok(id)) => id,
            Some(Err(e)) => {
                let _ = reply.send(Err(CommandError::Unavailable(e)));
                return;
            }
            None => {
                let _ = reply.send(Err(CommandError::Unavailable("the run store is gone".into())));
                return;
            }
        };
        let _ = reply.send(Ok(id));
        self.p.state.send_modify(|s| {
            s.run = Some(RunInfo { id, state: "running".into(), iteration: 0, method: settings.method.name().into() })
        });
        self.p.metrics.runs_started.fetch_add(1, std::sync::atomic::Ordering::Relaxed);

        let mut monitor = Monitor::new(settings.stop, settings.divergence);
        let cfg = LoopConfig {
            frames: settings.frames,
            bound: bound_far,
            frames_fine: settings.frames_fine,
            bound_fine: bound,
            settle_timeout: Duration::from_secs_f64(self.p.lab.settle_timeout_s),
        };
        // Bounded: max_iterations is validated against its range (at most 100 000, 800 kB here).
        let mut totals: Vec<f64> = Vec::with_capacity(settings.stop.max_iterations);
        let frame_period = Duration::from_secs_f64(1.0 / self.p.image_rate_hz);
        let mut last_image = Instant::now() - frame_period;
        let flags = RunFlags::default();
        let believed = self.p.lab.believed;
        let (rx, store, images, state, metrics, health, guard) = (
            &self.rx,
            &self.p.store,
            &self.p.images,
            &self.p.state,
            &self.p.metrics,
            &self.p.record_health,
            &self.p.halt,
        );
        let mut hook = |it: &servo_loop::Iteration, img: &ImageF32| {
            // The step took this iteration's wall time (image, computation, motion).
            let dt = (it.total_ms * 1e-3).max(1e-6);
            totals.push(it.total_ms);
            metrics.record_iteration(it.total_ms);
            let _ = store.send(StoreMsg::Iteration(Telemetry::new(id, it, dt, &it.bound, &believed)));
            state.send_modify(|s| {
                if let Some(r) = s.run.as_mut() {
                    r.iteration = it.iteration as u64;
                }
                s.pose = Some(pose_edge(&it.pose));
            });
            if last_image.elapsed() >= frame_period {
                last_image = Instant::now();
                images.offer(img, Some(&des), id, it.iteration);
            }
            flags.check(rx, id);
            if guard.halted() {
                flags.stop.set(true);
            }
            // A run that can no longer be recorded stops: nothing runs unrecorded.
            if let Some(e) = health.lock().unwrap_or_else(|p| p.into_inner()).clone() {
                flags.stop.set(true);
                flags.unrecorded.replace(Some(e));
            }
            if flags.stop.get() { Control::Stop } else { Control::Continue }
        };
        // While the stage settles only a halt interrupts; stop finishes the step.
        let mut poll = || {
            flags.check(rx, id);
            if guard.halted() { Control::Stop } else { Control::Continue }
        };
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            servo_loop::run(
                self.p.stage.as_mut(),
                self.p.camera.as_mut(),
                &mut servo,
                &mut monitor,
                &mut proc,
                &cfg,
                &mut hook,
                &mut poll,
            )
        }))
        .unwrap_or_else(|p| {
            let _ = self.p.stage.stop();
            Outcome::Failed(format!("internal error (stage stopped): {}", panic_text(&p)))
        });
        let halted = self.p.halt.halted();
        if halted {
            let _ = self.p.stage.stop();
        }
        if flags.shutdown.get() {
            self.shutting_down = true;
        }
        let final_pose = self.p.stage.pose().unwrap_or(initial_pose);
        let final_error = pose_edge(&final_pose.minus(&q_star));
        // The final image is taken even after a halt: the guard is re-armed for it (no motion).
        self.p.halt.arm();
        let final_png = match proc.acquire(self.p.camera.as_mut(), 1) {
            Ok(img) => super::images::encode_f32(img),
            Err(_) => Vec::new(),
        };
        let unrecorded = flags.unrecorded.take();
        let state_name = if unrecorded.is_some() {
            "failed".to_string()
        } else if halted {
            "stopped".to_string()
        } else {
            outcome.name().to_string()
        };
        let detail = if let Some(e) = unrecorded {
            format!("stopped: {e}")
        } else if halted {
            "halted by the operator".to_string()
        } else if flags.shutdown.get() {
            "stopped: the server shut down".to_string()
        } else {
            outcome.detail()
        };
        self.p.metrics.record_outcome(&state_name);
        let iterations = totals.len();
        let _ = self.p.store.send(StoreMsg::EndRun(super::store::RunEnd {
            run_id: id,
            state: state_name.clone(),
            detail,
            iterations,
            final_error: serde_json::to_value(final_error).unwrap_or(Value::Null),
            ms_per_iteration_median: median(&mut totals),
            final_png,
        }));
        let method = settings.method.name().to_string();
        self.p.state.send_modify(|s| {
            s.run = None;
            s.last_run =
                Some(RunInfo { id, state: state_name.clone(), iteration: iterations as u64, method: method.clone() });
        });
        self.publish_stage();
    }
}

/// What commands arriving during a run asked for.
#[derive(Default)]
struct RunFlags {
    stop: Cell<bool>,
    /// Why the records stopped being written, when they did.
    unrecorded: std::cell::RefCell<Option<String>>,
    shutdown: Cell<bool>,
}

impl RunFlags {
    /// Reads pending commands: stop acts on the run; the rest are refused as busy.
    fn check(&self, rx: &Receiver<Command>, id: i64) {
        while let Ok(cmd) = rx.try_recv() {
            let busy = || CommandError::Busy(format!("run {id} is active"));
            match cmd {
                Command::StopRun { id: rid, reply } => {
                    if rid == id {
                        self.stop.set(true);
                        let _ = reply.send(Ok(()));
                    } else {
                        let _ = reply.send(Err(CommandError::Busy(format!("run {rid} is not active; run {id} is"))));
                    }
                }
                Command::Shutdown => {
                    self.stop.set(true);
                    self.shutdown.set(true);
                }
                Command::Move { reply, .. } => {
                    let _ = reply.send(Err(busy()));
                }
                Command::CaptureDesired { reply, .. } => {
                    let _ = reply.send(Err(busy()));
                }
                Command::StartRun { reply, .. } => {
                    let _ = reply.send(Err(busy()));
                }
                Command::NoiseMap { reply, .. } => {
                    let _ = reply.send(Err(busy()));
                }
            }
        }
    }
}
