//! Device operations on request: a move (absolute or relative, absent axes kept), the desired
//! image (the mean of n* frames, eq. 16, then the filters), and the noise map (per-pixel σ over
//! n frames at rest, the seed's Fig. 6), whose σ feeds the precision bound.

use super::command::{Acquisition, CommandError, MoveOrder};
use super::thread::{Desired, Thread, camera_error, pose_edge, stage_error};
use crate::calibrate::Nominal;
use crate::config::{Method, PoseUmDeg};
use crate::server::protocol::{
    BoundPartsUmDeg, BoundUmDeg, Busy, BusyKind, CalibrationInfo, CalibrationResult, CalibrationRevert, DesiredInfo,
    FramesNeeded, MoveResponse, NoiseSummary, RunState,
};
use crate::servo_loop::{Processing, Processor};
use photoservo_core::ImageF32;
use photoservo_core::servo::Servo;
use std::time::Duration;

impl Thread {
    pub(super) fn do_move(&mut self, order: MoveOrder) -> Result<MoveResponse, CommandError> {
        let MoveOrder { target, relative, given } = order;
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
        let number = self.publish_move();
        // The operator's log: every move asked for (a run's steps are in its record).
        eprintln!("photoservo: move {number} to {}", goal.describe());
        Ok(MoveResponse { target: goal, number })
    }

    /// The mean of `frames` frames exposed after `settled`, when the caller saw the stage at
    /// rest (what the camera exposed before is dropped, and any it still delivers refused).
    pub(super) fn grab_mean(&mut self, frames: u32, settled: std::time::Instant) -> Result<ImageF32, CommandError> {
        let (w, h) = self.p.camera.size();
        let mut avg = photoservo_core::FrameAverager::new(w, h);
        self.p.camera.discard_before(settled).map_err(camera_error)?;
        let mut stale = 0;
        for _ in 0..frames {
            crate::servo_loop::grab_fresh(self.p.camera.as_mut(), &mut self.frame, Some(settled), &mut stale)
                .map_err(camera_error)?;
            avg.add(&self.frame);
        }
        let mut mean = ImageF32::new(w, h);
        avg.mean_into(&mut mean);
        Ok(mean)
    }

    /// Captures the desired image and makes it the runs' default.
    pub(super) fn capture(&mut self, a: Acquisition) -> Result<DesiredInfo, CommandError> {
        let d = self.acquire_desired(&a)?;
        let info = d.info.clone();
        self.p.images.set_desired(&d.shown);
        self.desired = Some(d);
        self.p.state.send_modify(|s| s.desired = Some(info.clone()));
        Ok(info)
    }

    /// A desired image at the current pose, the stage at rest: the mean of n* frames (eq. 16),
    /// filtered, with its precision bound and the bound's parts for the server's default run
    /// settings, and the frames that reach the accuracy asked (or, by default, the runs'
    /// repeatability).
    pub(super) fn acquire_desired(&mut self, a: &Acquisition) -> Result<Desired, CommandError> {
        let (frames, median_window, gaussian_sigma) = (a.frames, a.median_window, a.gaussian_sigma);
        self.p.stage.wait_settled(Duration::from_secs_f64(self.p.lab.settle_timeout_s)).map_err(stage_error)?;
        let settled = std::time::Instant::now();
        let pose = self.p.stage.pose().map_err(stage_error)?;
        let mean = self.grab_mean(frames, settled)?;
        let mut proc = Processor::new(mean.width, mean.height, Processing { median_window, gaussian_sigma });
        let shown = proc.process(&mean).clone();
        // The bound for the server's default run settings, with these filters and frames.
        let defaults = self.p.servo_defaults.clone();
        let mut bound = None;
        // A pca default's bound needs its basis, learned at the run: none said here.
        if let (Ok(settings), Some(s)) = (defaults.resolve(defaults.method_or(Method::Default), "servo."), self.sigma())
            && settings.pca.is_none()
            && crate::learn::check_feature(&settings.params, shown.width, shown.height).is_ok()
        {
            let mut servo = Servo::new(settings.params, self.p.lab.believed, &shown, pose);
            // As a run will hold it (control/run.rs): its noise known when unfiltered.
            if proc.processing.is_identity() && settings.noise_model {
                servo.set_desired_noise(s, frames);
            }
            let model = servo.bound_model(s, frames, self.p.lab.stage_spread());
            let parts = model.parts(settings.frames_fine);
            let asked = a.accuracy.iter().any(Option::is_some);
            let accuracy = if asked { a.accuracy } else { parts.varying().map(Some) };
            bound = Some((parts, FramesNeeded::new(&model, &accuracy, asked)));
        }
        let info = DesiredInfo {
            captured_at: crate::server::store::now(),
            pose: pose_edge(&pose),
            frames,
            median_window,
            gaussian_sigma,
            precision_bound: bound.map(|(p, _)| BoundUmDeg::from_si(&p.total())),
            bound_parts: bound.map(|(p, _)| BoundPartsUmDeg::from_parts(&p)),
            frames_needed: bound.map(|(_, f)| f),
            target: None,
        };
        Ok(Desired { mean, shown, info })
    }

    /// Per-frame noise σ for the precision bound: measured by a noise map, else the simulated
    /// sensor's σ with quantisation.
    pub(super) fn sigma(&self) -> Option<f64> {
        self.measured_sigma.or_else(|| Some((self.p.lab.sensor.noise_sigma.powi(2) + 1.0 / 12.0).sqrt()))
    }

    pub(super) fn noise_map(&mut self, frames: u32) -> Result<NoiseSummary, CommandError> {
        // The API checked the range; the buffers below are sized by the camera, not by `frames`.
        if let Err(e) = crate::config::ranges::NOISE_FRAMES.check_int(frames, "frames") {
            return Err(e.into());
        }
        self.p.stage.wait_settled(Duration::from_secs_f64(self.p.lab.settle_timeout_s)).map_err(stage_error)?;
        // Frames exposed while the stage still moved are no measure of its noise at rest.
        self.p.camera.discard_before(std::time::Instant::now()).map_err(camera_error)?;
        let (w, h) = self.p.camera.size();
        let state = &self.p.state;
        let progress = |done| busy(state, Some(Busy { kind: BusyKind::NoiseMap, id: None, done, total: frames }));
        progress(0);
        let acquired = crate::noise::acquire(self.p.camera.as_mut(), frames, false, &mut |k| progress(k));
        busy(state, None);
        let (acc, _) = acquired.map_err(camera_error)?;
        let sigma = acc.sigma();
        let s = crate::noise::summarise(&sigma, frames);
        let png = crate::server::images::encode_gray(w, h, &crate::noise::map_levels(&sigma));
        self.measured_sigma = Some(s.sigma_for_bound);
        self.p.images.set_noise_map(png);
        let summary = NoiseSummary {
            frames,
            mean_sigma: s.mean_sigma,
            median_sigma: s.median_sigma,
            max_sigma: s.max_sigma,
            sigma_for_bound: s.sigma_for_bound,
            image: "/api/images/noise.png".into(),
        };
        self.p.state.send_modify(|s| s.noise = Some(summary.clone()));
        Ok(summary)
    }

    /// Calibrates the bench around the current pose ([`crate::calibrate`]); with `apply` the
    /// fit becomes the servo's belief for the next runs. On a halt the stage stays stopped
    /// where it is; on any other failure it is back where it started.
    pub(super) fn calibrate(
        &mut self,
        request: &crate::config::calibration::CalibrateConfig,
        apply: bool,
    ) -> Result<CalibrationInfo, CommandError> {
        use crate::calibrate::CalibrationError as E;
        let settle = Duration::from_secs_f64(self.p.lab.settle_timeout_s);
        let plan = request.resolve("", settle).map_err(CommandError::from)?;
        self.p.stage.wait_settled(settle).map_err(stage_error)?;
        let nominal = Nominal::believed(&self.p.lab);
        crate::server::store::check_free_space(&self.p.data_dir, self.p.min_free_bytes)
            .map_err(CommandError::Storage)?;
        let start = self.p.stage.pose().map_err(stage_error)?;
        // Recorded before the first move (a process killed during it leaves it `interrupted`);
        // not begun at all when it cannot be recorded.
        let (tx, rx) = std::sync::mpsc::channel();
        let begin = crate::server::store::StoreMsg::BeginCalibration {
            params: request.clone(),
            start_pose: PoseUmDeg::from_array(start.to_um_deg()),
            reply: tx,
        };
        let id = match self.p.store.send(begin).ok().and_then(|_| rx.recv().ok()) {
            Some(Ok(id)) => id,
            Some(Err(e)) => return Err(CommandError::Storage(e)),
            None => return Err(CommandError::Unavailable("the run store has stopped".into())),
        };
        eprintln!("photoservo: calibration {id} started at {}", PoseUmDeg::from_array(start.to_um_deg()).describe());
        let guard = self.p.halt.clone();
        let state = &self.p.state;
        let mut step = |done: usize, total: usize| {
            let (done, total) = (done as u32, total as u32);
            busy(state, Some(Busy { kind: BusyKind::Calibration, id: Some(id), done, total }));
            guard.halted()
        };
        let result =
            crate::calibrate::calibrate(self.p.stage.as_mut(), self.p.camera.as_mut(), &nominal, &plan, &mut step);
        // Then the optics' flat field, with the fitted geometry, when asked: applied with it.
        let mut flat_field = None;
        let result = match (result, &plan.flat_field) {
            (Ok(mut c), Some(fp)) => {
                crate::flat::measure(self.p.stage.as_mut(), self.p.camera.as_mut(), &c.geometry, fp, &mut step)
                    .map(|(fit, report)| {
                        c.geometry.optics.flat_field = Some(fit.field);
                        flat_field = Some(report);
                        c
                    })
                    .map_err(E::from)
            }
            (r, _) => r,
        };
        busy(state, None);
        // A halt ends the calibration at its next device call, which may be a move or a settle
        // (the stage's error) or a grab (the camera's) as well as its own check.
        let result = result.map_err(|e| match e {
            E::Stage(photoservo_hw::StageError::Halted) | E::Camera(photoservo_hw::CameraError::Interrupted) => {
                E::Halted
            }
            e => e,
        });
        // Kept like a run, whatever the outcome.
        let (state, detail, value, images) = match &result {
            Ok(c) => {
                let v = CalibrationResult {
                    report: c.report(),
                    applied: apply,
                    // What the fit replaces (or would have), field by field.
                    before: Some(nominal.geometry()),
                    toml: Some(c.toml("POST /api/calibrate")),
                    flat_field,
                };
                let images = vec![
                    ("initial", crate::server::images::encode_f32(&c.start_image)),
                    ("final", crate::server::images::encode_f32(&c.end_image)),
                ];
                (RunState::Calibrated, format!("residual {:.4} px", c.residual_px), Some(v), images)
            }
            Err(E::Halted) if self.p.halt.shutting_down() => {
                (RunState::Stopped, "stopped: the server shut down".to_string(), None, Vec::new())
            }
            Err(E::Halted) => (RunState::Halted, "halted by the operator".to_string(), None, Vec::new()),
            Err(e) => (RunState::Failed, e.to_string(), None, Vec::new()),
        };
        let (tx, rx) = std::sync::mpsc::channel();
        let msg = crate::server::store::StoreMsg::RecordCalibration {
            id,
            state,
            detail,
            result: value.clone(),
            images,
            reply: tx,
        };
        let record = self.p.store.send(msg).ok().and_then(|_| rx.recv().ok()).and_then(|r| r.ok());
        eprintln!("photoservo: calibration {id} {state}");
        let c = match result {
            Ok(c) => c,
            Err(E::Halted) => return Err(CommandError::Halted("halted by the operator during the calibration".into())),
            Err(E::Stage(e)) => return Err(stage_error(e)),
            Err(E::Camera(e)) => return Err(camera_error(e)),
            Err(e @ E::Travel(..)) => {
                return Err(CommandError::Invalid { field: "box_um".into(), message: e.to_string() });
            }
            Err(e @ E::Flat(crate::flat::FlatError::Travel(..))) => {
                return Err(CommandError::Invalid { field: "flat_step_px".into(), message: e.to_string() });
            }
            Err(e) => return Err(CommandError::Precondition(e.to_string())),
        };
        if apply {
            self.p.lab.believed = c.geometry;
            self.p.lab.believed_camera = c.camera;
        }
        let Some(result) = value else {
            return Err(CommandError::Unavailable("the calibration fitted but left no result".into()));
        };
        let info = CalibrationInfo { result, record, reverted: None };
        self.p.state.send_modify(|s| s.calibration = Some(info.clone()));
        Ok(info)
    }

    /// Back to the geometry the server started with: the runs believe it again, and the state's
    /// calibration says it is no longer applied.
    pub(super) fn revert_calibration(&mut self) -> CalibrationRevert {
        let (geometry, camera) = self.configured.clone();
        self.p.lab.believed = geometry;
        self.p.lab.believed_camera = camera;
        let mut reverted = None;
        self.p.state.send_modify(|s| {
            if let Some(c) = s.calibration.as_mut() {
                c.result.applied = false;
                c.reverted = Some(true);
            }
            reverted = s.calibration.clone();
        });
        eprintln!("photoservo: calibration reverted to the configured geometry");
        CalibrationRevert { configured: Nominal::believed(&self.p.lab).geometry(), calibration: reverted }
    }
}

/// Publishes the operation under way (a stage message on the stream), or its end.
fn busy(state: &tokio::sync::watch::Sender<crate::server::protocol::StateResponse>, b: Option<Busy>) {
    state.send_if_modified(|s| {
        let changed = s.busy != b;
        s.busy = b;
        changed
    });
}
