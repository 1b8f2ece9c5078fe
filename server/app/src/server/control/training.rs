//! A run's servo, built when the run is prepared: a pca feature's basis is learned first, the
//! stage visiting its training poses around the desired pose ([`crate::learn`]), then back to
//! where the run starts. An `impl Thread` block of [`super::run`]'s preparation.

use super::command::{Asked, CommandError, answer_busy};
use super::targets;
use super::thread::{Thread, camera_error, stage_error};
use crate::config::ServoSettings;
use crate::servo_loop::Processor;
use photoservo_core::servo::Servo;
use photoservo_core::{ImageF32, Pose};
use std::cell::Cell;
use std::time::Duration;

/// The longest a server run may spend learning a pca basis before it starts, seconds: the
/// request waits for it.
pub const MAX_TRAINING_S: f64 = 20.0;

impl Thread {
    /// The run's servo: a pca feature first learns its basis around the desired pose (the stage
    /// visits its training poses, then returns where the run starts). Meanwhile other commands
    /// are answered busy, a shutdown or a halt ends the training, and a training this lab
    /// would take longer than [`MAX_TRAINING_S`] over is refused naming `pca_images`.
    pub(super) fn build_servo(
        &mut self,
        settings: &ServoSettings,
        des: &ImageF32,
        q_star: Pose,
        proc: &mut Processor,
    ) -> Result<Servo, CommandError> {
        let settle = Duration::from_secs_f64(self.p.lab.settle_timeout_s);
        let mut start = None;
        if let Some(pca) = settings.pca {
            let spread = pca.spread.unwrap_or_else(|| crate::learn::default_spread(&self.p.lab.believed, &q_star));
            let pixels = Servo::roi_for(&settings.params, des.width, des.height).count();
            let seconds = crate::learn::training_seconds(&self.p.lab, pca.images, pixels, &spread);
            if seconds > MAX_TRAINING_S {
                return Err(CommandError::Invalid {
                    field: "pca_images".into(),
                    message: format!(
                        "learning {} images within pca_spread would take about {seconds:.0} s on this lab (a move, \
                         its settle and a frame each); a run learns for at most {MAX_TRAINING_S:.0} s: fewer \
                         pca_images or a smaller pca_spread",
                        pca.images
                    ),
                });
            }
            start = Some(self.p.stage.pose().map_err(stage_error)?);
        }
        let shutdown = Cell::new(false);
        let built = {
            let (rx, plan, store, halt) = (&self.rx, self.plan.as_ref(), &self.p.store, &self.p.halt);
            let mut stopped = || {
                while let Ok(cmd) = rx.try_recv() {
                    if let Asked::Shutdown =
                        answer_busy(cmd, None, plan, &mut |name, in_use| targets::delete(store, name, in_use))
                    {
                        shutdown.set(true);
                    }
                }
                shutdown.get() || halt.halted()
            };
            crate::learn::build_servo(
                settings,
                self.p.lab.believed,
                des,
                q_star,
                self.p.stage.as_mut(),
                self.p.camera.as_mut(),
                proc,
                self.p.lab.sensor_seed,
                settle,
                &mut stopped,
            )
        }
        .map_err(|e| match e {
            crate::learn::LearnError::Stage(e) => stage_error(e),
            crate::learn::LearnError::Camera(e) => camera_error(e),
            // Images too alike to span the components: the spread is too narrow for them.
            crate::learn::LearnError::Pca(e) => {
                CommandError::Invalid { field: "pca_spread".into(), message: e.to_string() }
            }
            e @ crate::learn::LearnError::TooLarge { .. } => {
                CommandError::Invalid { field: "pca_images".into(), message: e.to_string() }
            }
            crate::learn::LearnError::Region { field, message } => {
                CommandError::Invalid { field: field.into(), message }
            }
        })?;
        if shutdown.get() {
            self.shutting_down = true;
        }
        let Some(servo) = built else {
            let why = if shutdown.get() { "the server is shutting down" } else { "halted by the operator" };
            return Err(CommandError::Halted(format!("{why} while the pca basis was learned")));
        };
        if let Some(start) = start {
            self.p.stage.move_to(&start).map_err(stage_error)?;
            self.p.stage.wait_settled(settle).map_err(stage_error)?;
        }
        Ok(servo)
    }
}
