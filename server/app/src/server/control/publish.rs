//! What the control thread publishes: the stage's pose and motion on the watch channel (when
//! they change, and with each move's number), and, while idle, the live view at the configured
//! image rate.

use super::{Thread, pose_edge};
use crate::server::protocol::Controller;
use std::time::{Duration, Instant};

/// How often the idle thread reads what the stage's controller says of itself (the EPICS
/// driver reads `%info status` every 10 s).
pub const CONTROLLER_PERIOD: Duration = Duration::from_secs(10);

impl Thread {
    /// While idle: follow the stage's motion and keep the live view fresh.
    pub(super) fn idle_tick(&mut self) {
        // The live view is no operation a halt ends.
        self.p.halt.arm();
        self.publish_stage();
        if self.last_controller.is_none_or(|t| t.elapsed() >= CONTROLLER_PERIOD) {
            self.last_controller = Some(Instant::now());
            self.publish_controller();
        }
        let period = Duration::from_secs_f64(1.0 / self.p.image_rate_hz);
        if self.last_preview.elapsed() >= period {
            self.last_preview = Instant::now();
            if let Ok(img) = self.preview.acquire(self.p.camera.as_mut(), 1) {
                self.p.images.offer(img, self.desired.as_ref().map(|d| &d.shown), 0, 0);
            }
        }
    }

    /// What the stage's controller says of itself, with the time it was read; a failed read
    /// keeps the last one (the stage's own errors surface on the next move or run).
    fn publish_controller(&mut self) {
        if let Ok(Some(info)) = self.p.stage.controller() {
            let c = Controller::new(info, crate::server::telemetry::unix_now());
            self.p.state.send_if_modified(|s| {
                let changed = s.controller.as_ref().map(|o| (&o.version, &o.status)) != Some((&c.version, &c.status));
                s.controller = Some(c);
                changed
            });
        }
    }

    /// The stage's pose and motion, sent when either changed.
    pub(super) fn publish_stage(&mut self) {
        self.publish(false);
    }

    /// A move was commanded: its number, published with the pose and motion read after the
    /// command, in one change (no reader sees the new number beside the motion from before).
    pub(super) fn publish_move(&mut self) -> u64 {
        self.publish(true)
    }

    fn publish(&mut self, moved: bool) -> u64 {
        let pose = self.p.stage.pose().ok();
        let motion = self.p.stage.motion().ok();
        let mut moves = 0;
        self.p.state.send_if_modified(|s| {
            let (np, nm) = (pose.map(|q| pose_edge(&q)), motion.map(|m| format!("{m:?}").to_lowercase()));
            let changed = moved || s.pose != np || s.motion != nm;
            s.pose = np;
            s.motion = nm;
            s.moves += u64::from(moved);
            moves = s.moves;
            changed
        });
        moves
    }
}
