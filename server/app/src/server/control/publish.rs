//! What the control thread publishes while idle: the stage's pose and motion on the watch
//! channel (when they change), and the live view at the configured image rate.

use super::{Thread, pose_edge};
use std::time::{Duration, Instant};

impl Thread {
    /// While idle: follow the stage's motion and keep the live view fresh.
    pub(super) fn idle_tick(&mut self) {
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

    pub(super) fn publish_stage(&mut self) {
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
}
