//! The run state machine: idle → running → converged | max_iterations | stopped | failed |
//! diverged. [`Thread::start_run`] judges the request, prepares the run (the desired image
//! through the run's filters, the precision bounds, the initial image, the record), answers
//! with the run's id, drives the servo loop, and records how it ended. During the loop it reads
//! commands: `stop` ends the run after the current step, a halt (through the guard) at once,
//! anything else is refused as busy; a run that can no longer be recorded stops.

use super::command::{ActivePlan, Asked, CommandError, Reply, answer_busy};
use super::targets;
use super::thread::{Desired, Thread, camera_error, panic_text, pose_edge, stage_error};
use crate::config::{Method, ServoConfig, ServoSettings};
use crate::scenario::median;
use crate::server::protocol::{BoundPartsUmDeg, BoundUmDeg, RunInfo, RunState};
use crate::server::store::{RunEnd, RunLink, StoreMsg};
use crate::server::telemetry::Telemetry;
use crate::servo_loop::{self, Control, LoopConfig, Outcome, Processing, Processor};
use photoservo_core::criteria::Monitor;
use photoservo_core::precision::BoundParts;
use photoservo_core::servo::Servo;
use photoservo_core::{ImageF32, Pose};
use std::cell::{Cell, RefCell};
use std::sync::mpsc::Sender;
use std::time::{Duration, Instant};

/// What to run: the settings over the server's defaults, and what the run belongs to (its
/// target: none for the desired image in memory; its plan). `target_field` is named when the
/// target cannot be used.
pub(super) struct RunOrder {
    pub request: ServoConfig,
    pub link: RunLink,
    pub target_field: String,
}

/// How a run ended, for the plan that ran it.
pub(super) struct RunEnded {
    pub id: i64,
    pub state: RunState,
    pub detail: String,
}

/// A run ready to go: recorded, with everything the loop needs.
pub(super) struct Prepared {
    id: i64,
    link: RunLink,
    settings: ServoSettings,
    proc: Processor,
    servo: Servo,
    /// The desired image through the run's filters (shown beside the current one).
    desired: ImageF32,
    /// What the reference is: its pose, acquisition, bound, and the target it is, if one.
    reference: crate::server::protocol::DesiredInfo,
    q_star: Pose,
    initial_pose: Pose,
    /// The bound's parts with `frames` and with `frames_fine` per image (their current part is
    /// what `precision::EndCheck` expects of each iteration), when σ is known.
    parts: Option<(BoundParts, BoundParts)>,
    /// One frame's expected deviation among a fine image's frames
    /// (`precision::BoundModel::frame_spread`), when σ is known.
    frame_spread: Option<[f64; 6]>,
}

/// What the loop left behind.
struct Driven {
    outcome: Outcome,
    /// Milliseconds of each iteration.
    totals: Vec<f64>,
    unrecorded: Option<String>,
    shutdown: bool,
    /// The last iterations near the goal, for the end check.
    end: photoservo_core::precision::EndWindow,
}

impl Prepared {
    pub(super) fn id(&self) -> i64 {
        self.id
    }
}

/// The precision bounds with `frames` and with `frames_fine` per image (SI): the parts' totals,
/// infinite on every axis when σ is unknown.
fn bounds(parts: &Option<(BoundParts, BoundParts)>) -> ([f64; 6], [f64; 6]) {
    match parts {
        Some((far, fine)) => (far.total(), fine.total()),
        None => ([f64::INFINITY; 6], [f64::INFINITY; 6]),
    }
}

impl Thread {
    /// `POST /api/runs`: a run to a stored target, or to the desired image in memory.
    pub(super) fn start_requested_run(&mut self, request: ServoConfig, target: Option<String>, reply: Reply<i64>) {
        let link = RunLink { target, ..Default::default() };
        self.start_run(RunOrder { request, link, target_field: "target".into() }, reply);
    }

    pub(super) fn start_run(&mut self, order: RunOrder, reply: Reply<i64>) {
        match self.prepare_run(&order) {
            Ok(prepared) => {
                // Published before the answer: a client that reads the state once it has its id
                // sees the run and its reference.
                self.begin(&prepared);
                let _ = reply.send(Ok(prepared.id));
                self.drive_to_end(prepared);
            }
            Err(e) => {
                let _ = reply.send(Err(e));
            }
        }
    }

    /// Drives a prepared run to its recorded end.
    pub(super) fn go(&mut self, prepared: Prepared) -> RunEnded {
        self.begin(&prepared);
        self.drive_to_end(prepared)
    }

    fn drive_to_end(&mut self, mut prepared: Prepared) -> RunEnded {
        let driven = self.drive(&mut prepared);
        self.finish(prepared, driven)
    }

    /// The run published as active, with its reference; logged and counted.
    fn begin(&mut self, prepared: &Prepared) {
        let method = prepared.settings.method.name();
        let info = RunInfo {
            id: prepared.id,
            state: RunState::Running,
            iteration: 0,
            method: prepared.settings.method,
            target: prepared.link.target.clone(),
            plan_id: prepared.link.plan_id,
        };
        eprintln!(
            "photoservo: run {} started ({method}{})",
            prepared.id,
            prepared.link.target.as_deref().map_or(String::new(), |t| format!(", to target {t}"))
        );
        self.p.state.send_modify(|s| s.run = Some(info));
        if prepared.link.target.is_some() {
            // The reference shown (the state's `desired`, desired.png, the stream's desired
            // frame) is the one this run servos to: the stored target's, until the run ends.
            self.p.images.set_desired(&prepared.desired);
            let info = prepared.reference.clone();
            self.p.state.send_modify(|s| s.desired = Some(info));
        }
        self.p.metrics.record_run_started();
    }

    /// The request judged first (a bad field is named whatever the lab's state), then the
    /// preconditions, the run's images and bounds, and its record.
    pub(super) fn prepare_run(&mut self, order: &RunOrder) -> Result<Prepared, CommandError> {
        let mut merged = self.p.servo_defaults.overlay(&order.request);
        // The record names the preset the run took, set or not (and so tells a run's settings
        // from a calibration's moves by their fields).
        let method = merged.method_or(Method::Default);
        merged.method = Some(method);
        let settings = merged
            .resolve(method, "")
            .and_then(|s| s.check_bench(&self.p.lab.believed, "").map(|()| s))
            .map_err(CommandError::from)?;
        let desired: Desired = match &order.link.target {
            Some(name) => self.load_target(name, &order.target_field)?,
            None => match self.desired.as_ref() {
                Some(d) => d.clone(),
                None => {
                    return Err(CommandError::Precondition(
                        "capture a desired image first (POST /api/desired), or name a stored target".into(),
                    ));
                }
            },
        };
        let desired = &desired;
        crate::server::store::check_free_space(&self.p.data_dir, self.p.min_free_bytes)
            .map_err(CommandError::Storage)?;
        // The desired image through this run's filters.
        let (w, h) = (desired.mean.width, desired.mean.height);
        let processing = Processing { median_window: settings.median_window, gaussian_sigma: settings.gaussian_sigma };
        let mut proc = Processor::new(w, h, processing);
        let des = proc.process(&desired.mean).clone();
        let q_star = desired.info.pose.to_pose();
        let mut servo = self.build_servo(&settings, &des, q_star, &mut proc)?;
        let (desired_frames, desired_pose) = (desired.info.frames, desired.info.pose);
        let sigma = self.sigma();
        if let Some(s) = sigma.filter(|_| processing.is_identity() && settings.noise_model) {
            servo.set_desired_noise(s, desired_frames);
        }
        let model = sigma.map(|s| servo.bound_model(s, desired_frames, self.p.lab.stage_spread()));
        let parts = model.map(|m| (m.parts(settings.frames), m.parts(settings.frames_fine)));
        let frame_spread = model.map(|m| m.frame_spread());
        // The run is held to the bound of its final, finely averaged images.
        let initial_pose = self.p.stage.pose().map_err(stage_error)?;
        let initial_img = proc.acquire(self.p.camera.as_mut(), settings.frames).map_err(camera_error)?.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        let msg = StoreMsg::CreateRun {
            method: settings.method.into(),
            params: Box::new(merged.clone()),
            desired_pose,
            initial_pose: pose_edge(&initial_pose),
            precision_bound: BoundUmDeg::from_si(&bounds(&parts).1),
            bound_parts: parts.map(|(_, fine)| BoundPartsUmDeg::from_parts(&fine)),
            desired_png: crate::server::images::encode_f32(&des),
            initial_png: crate::server::images::encode_f32(&initial_img),
            link: order.link.clone(),
            reply: tx,
        };
        let id = match self.p.store.send(msg).ok().and_then(|_| rx.recv().ok()) {
            Some(Ok(id)) => id,
            Some(Err(e)) => return Err(CommandError::Storage(e)),
            None => return Err(CommandError::Unavailable("the run store is gone".into())),
        };
        let link = order.link.clone();
        let reference = desired.info.clone();
        Ok(Prepared {
            id,
            link,
            settings,
            proc,
            servo,
            desired: des,
            reference,
            q_star,
            initial_pose,
            parts,
            frame_spread,
        })
    }

    /// The servo loop, with every iteration recorded, published and offered to the encoder.
    fn drive(&mut self, r: &mut Prepared) -> Driven {
        let id = r.id;
        let mut monitor = Monitor::new(r.settings.stop, r.settings.divergence);
        let (bound_far, bound_fine) = bounds(&r.parts);
        let cfg = LoopConfig {
            frames: r.settings.frames,
            bound: bound_far,
            frames_fine: r.settings.frames_fine,
            bound_fine,
            consecutive: r.settings.stop.consecutive,
            settle_timeout: Duration::from_secs_f64(self.p.lab.settle_timeout_s),
        };
        // Bounded: max_iterations is validated against its range (at most 100 000, 800 kB here).
        let mut totals: Vec<f64> = Vec::with_capacity(r.settings.stop.max_iterations);
        let frame_period = Duration::from_secs_f64(1.0 / self.p.image_rate_hz);
        let mut last_image = Instant::now() - frame_period;
        let flags = RunFlags::default();
        let believed = self.p.lab.believed;
        let (rx, store, images, state, metrics, health, guard, plan) = (
            &self.rx,
            &self.p.store,
            &self.p.images,
            &self.p.state,
            &self.p.metrics,
            &self.p.record_health,
            &self.p.halt,
            self.plan.as_ref(),
        );
        let desired = &r.desired;
        let mut end = photoservo_core::precision::EndWindow::default();
        let frames_fine = r.settings.frames_fine;
        let frame_spread = r.frame_spread;
        let (far, fine) = r.parts.map(|(f, n)| (f.current, n.current)).unwrap_or(([0.0; 6], [0.0; 6]));
        let mut hook = |it: &servo_loop::Iteration, img: &ImageF32| {
            let current = if it.frames == frames_fine { &fine } else { &far };
            let (c, s) = (&it.report.correction, &it.report.step);
            end.push(it.report.level, c.as_slice(), s.as_slice(), current, &bound_fine);
            if let (Some(f), Some(e)) = (&it.frame_spread, &frame_spread) {
                end.push_frames(f, e);
            }
            // The step took this iteration's wall time (image, computation, motion).
            let dt = (it.timing.total_ms * 1e-3).max(1e-6);
            totals.push(it.timing.total_ms);
            metrics.record_iteration(&it.timing, it.stale_frames);
            let _ = store.send(StoreMsg::Iteration(Telemetry::new(id, it, dt, &it.bound, &believed)));
            state.send_modify(|s| {
                if let Some(r) = s.run.as_mut() {
                    r.iteration = it.iteration as u64;
                }
                s.pose = Some(pose_edge(&it.pose));
            });
            if last_image.elapsed() >= frame_period {
                last_image = Instant::now();
                images.offer(img, Some(desired), id, it.iteration);
            }
            flags.check(rx, id, plan, store);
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
            flags.check(rx, id, plan, store);
            if guard.halted() { Control::Stop } else { Control::Continue }
        };
        let (stage, camera) = (&mut self.p.stage, &mut self.p.camera);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            servo_loop::run(
                stage.as_mut(),
                camera.as_mut(),
                &mut r.servo,
                &mut monitor,
                &mut r.proc,
                &cfg,
                &mut hook,
                &mut poll,
            )
        }))
        .unwrap_or_else(|p| {
            let _ = self.p.stage.stop();
            Outcome::Failed(format!("internal error (stage stopped): {}", panic_text(&p)))
        });
        Driven { outcome, totals, unrecorded: flags.unrecorded.take(), shutdown: flags.shutdown.get(), end }
    }

    /// The stage left stopped, the final image, the record's end, the published last run.
    fn finish(&mut self, mut r: Prepared, d: Driven) -> RunEnded {
        let halted = self.p.halt.halted();
        if halted {
            let _ = self.p.stage.stop();
        }
        if d.shutdown {
            self.shutting_down = true;
        }
        let final_pose = self.p.stage.pose().unwrap_or(r.initial_pose);
        let final_error = pose_edge(&final_pose.minus(&r.q_star));
        let final_pose = pose_edge(&final_pose);
        // The final image is taken even after a halt: the guard is re-armed for it (no motion).
        self.p.halt.arm();
        let final_png = match r.proc.acquire(self.p.camera.as_mut(), 1) {
            Ok(img) => crate::server::images::encode_f32(img),
            Err(_) => Vec::new(),
        };
        let ending =
            Ending { unrecorded: d.unrecorded.as_deref(), halted, shutdown: d.shutdown || self.p.halt.shutting_down() };
        let (state_name, detail) = ending.of(&d.outcome);
        self.p.metrics.record_outcome(state_name.as_str());
        let end_check = r
            .parts
            .and_then(|(_, fine)| d.end.check(&fine.stage))
            .map(|c| crate::server::protocol::EndCheckInfo::from_check(&c));
        let mut totals = d.totals;
        let iterations = totals.len();
        let _ = self.p.store.send(StoreMsg::EndRun(RunEnd {
            run_id: r.id,
            state: state_name,
            detail: detail.clone(),
            iterations,
            final_error,
            final_pose,
            ms_per_iteration_median: median(&mut totals),
            final_png,
            end_check: end_check.clone(),
        }));
        // The state says the run ended once its record does: a client reading the record on
        // that word finds it ended, not still running (measured: a clean clone's halt test read
        // "running" there). A full disk does not hold this up: the store then keeps the end to
        // retry and answers the flush at once; a stopped store is waited for 2 s at most.
        let (tx, rx) = std::sync::mpsc::channel();
        if self.p.store.send(StoreMsg::Flush(tx)).is_ok() {
            let _ = rx.recv_timeout(std::time::Duration::from_secs(2));
        }
        let last = RunInfo {
            id: r.id,
            state: state_name,
            iteration: iterations as u64,
            method: r.settings.method,
            target: r.link.target.clone(),
            plan_id: r.link.plan_id,
        };
        self.p.state.send_modify(|s| {
            s.run = None;
            s.last_run = Some(last);
        });
        if r.link.target.is_some() {
            // Back to the desired image in memory (or none).
            if let Some(d) = &self.desired {
                self.p.images.set_desired(&d.shown);
            }
            let info = self.desired.as_ref().map(|d| d.info.clone());
            self.p.state.send_modify(|s| s.desired = info);
        }
        self.publish_stage();
        eprintln!("photoservo: run {} {state_name} after {iterations} iterations: {detail}", r.id);
        RunEnded { id: r.id, state: state_name, detail }
    }
}

/// What commands arriving during a run asked for.
#[derive(Default)]
struct RunFlags {
    stop: Cell<bool>,
    /// Why the records stopped being written, when they did.
    unrecorded: RefCell<Option<String>>,
    shutdown: Cell<bool>,
}

impl RunFlags {
    /// Reads pending commands: stop acts on the run (and its plan); the rest are answered as
    /// [`answer_busy`] says.
    fn check(&self, rx: &super::mailbox::Inbox, id: i64, plan: Option<&ActivePlan>, store: &Sender<StoreMsg>) {
        while let Ok(cmd) = rx.try_recv() {
            match answer_busy(cmd, Some(id), plan, &mut |name, in_use| targets::delete(store, name, in_use)) {
                Asked::Nothing => {}
                Asked::Stop => self.stop.set(true),
                Asked::Shutdown => {
                    self.stop.set(true);
                    self.shutdown.set(true);
                }
            }
        }
    }
}

/// What besides the servo loop's outcome decides how a run ended.
struct Ending<'a> {
    /// The records stopped being written (why).
    unrecorded: Option<&'a str>,
    /// The operator halted the stage (or the shutdown did).
    halted: bool,
    /// The server is shutting down.
    shutdown: bool,
}

impl Ending<'_> {
    /// The recorded state and detail. Precedence: a run that could no longer be recorded
    /// failed, whatever else happened; a halt stopped it (said as the shutdown's when the
    /// server is going down, else the operator's), whatever the loop concluded on its last
    /// step; a shutdown's stop is said so; otherwise the loop's outcome.
    fn of(&self, outcome: &Outcome) -> (RunState, String) {
        if let Some(e) = self.unrecorded {
            return (RunState::Failed, format!("stopped: {e}"));
        }
        let state = if self.halted { RunState::Stopped } else { run_state(outcome) };
        let detail = if self.shutdown && (self.halted || matches!(outcome, Outcome::Stopped)) {
            "stopped: the server shut down".to_string()
        } else if self.halted {
            "halted by the operator".to_string()
        } else {
            outcome.detail()
        };
        (state, detail)
    }
}

/// The servo loop's outcome as a run state.
fn run_state(o: &Outcome) -> RunState {
    match o {
        Outcome::Converged(_) => RunState::Converged,
        Outcome::MaxIterations => RunState::MaxIterations,
        Outcome::Diverged(_) => RunState::Diverged,
        Outcome::Stopped => RunState::Stopped,
        Outcome::Failed(_) => RunState::Failed,
        Outcome::Stalled(_) => RunState::Stalled,
    }
}

#[cfg(test)]
mod tests {
    //! How a run ended, decided without a device or HTTP.
    use super::*;

    fn end(unrecorded: Option<&str>, halted: bool, shutdown: bool, o: &Outcome) -> (RunState, String) {
        Ending { unrecorded, halted, shutdown }.of(o)
    }

    /// The loop's own outcome stands when nothing else happened, each as its state, and its
    /// name is the state's (the scenario reports and the server say the same word).
    #[test]
    fn the_loop_outcome_stands_alone() {
        let all = [
            Outcome::Converged("c".into()),
            Outcome::MaxIterations,
            Outcome::Diverged("d".into()),
            Outcome::Stopped,
            Outcome::Failed("f".into()),
            Outcome::Stalled("s".into()),
        ];
        for o in &all {
            let (s, detail) = end(None, false, false, o);
            assert_eq!(s.as_str(), o.name());
            assert_eq!(detail, o.detail());
        }
    }

    /// A halt stops the run even when its last step converged or diverged: the stage did not
    /// get there on its own.
    #[test]
    fn a_halt_overrides_the_loop() {
        for o in [Outcome::Converged("c".into()), Outcome::Diverged("d".into()), Outcome::Stopped] {
            assert_eq!(end(None, true, false, &o), (RunState::Stopped, "halted by the operator".into()));
        }
    }

    /// A shutdown's halt or stop is said as the shutdown's, not the operator's.
    #[test]
    fn a_shutdown_is_named() {
        let said = (RunState::Stopped, "stopped: the server shut down".to_string());
        assert_eq!(end(None, true, true, &Outcome::Converged("c".into())), said);
        assert_eq!(end(None, false, true, &Outcome::Stopped), said);
        // A run that converged on its own just before the shutdown keeps its outcome.
        assert_eq!(end(None, false, true, &Outcome::Converged("c".into())).0, RunState::Converged);
    }

    /// Nothing runs unrecorded: a run whose records failed is failed, before a halt or a
    /// shutdown, with the store's reason.
    #[test]
    fn an_unrecorded_run_failed_whatever_else() {
        for (halted, shutdown) in [(false, false), (true, false), (true, true)] {
            let (s, detail) = end(Some("disk full"), halted, shutdown, &Outcome::Converged("c".into()));
            assert_eq!((s, detail.as_str()), (RunState::Failed, "stopped: disk full"));
        }
    }
}
