//! One servo iteration as the server records and streams it: [`Telemetry`], plain data made
//! by the control thread and serialised by the store thread, and its wire message.

use super::protocol::{BoundUmDeg, PointMm, ServerMessage, TelemetryMsg, VelocityUmDeg};
use crate::config::PoseUmDeg;
use crate::servo_loop;
use photoservo_core::Pose;

/// One iteration as streamed and recorded: plain data, serialised by the store thread.
#[derive(Clone, Copy, Debug)]
pub struct Telemetry {
    pub run_id: i64,
    pub iteration: usize,
    pub t_s: f64,
    /// Step / iteration period, edge units per second.
    pub velocity: [f64; 6],
    pub pose_error: [f64; 6],
    pub pose: [f64; 6],
    pub image_error_rms: f64,
    pub mu: f64,
    pub level: usize,
    pub motion_px: f64,
    pub bound: [f64; 6],
    /// Where the iteration's time went.
    pub timing: servo_loop::Timing,
    /// Frames refused as stale for this iteration's image.
    pub stale_frames: u32,
    /// Unix time at the end of the iteration (for latency measurements downstream).
    pub t_unix: f64,
    /// The specimen's origin in the camera frame, mm (believed geometry).
    pub object_camera: [f64; 3],
    /// When the iteration ended, on this process's monotonic clock (the stream's latency
    /// histogram starts here; not streamed).
    pub ended: std::time::Instant,
}

impl Telemetry {
    pub fn new(
        run_id: i64,
        it: &servo_loop::Iteration,
        dt: f64,
        bound: &[f64; 6],
        geometry: &photoservo_core::servo::Geometry,
    ) -> Self {
        let o = geometry.camera_from_specimen(&it.pose).translation.vector * 1e3;
        Telemetry {
            run_id,
            iteration: it.iteration,
            t_s: it.t_s,
            velocity: Pose::from_vector(&(it.report.step / dt)).to_um_deg(),
            pose_error: it.pose_error.to_um_deg(),
            pose: it.pose.to_um_deg(),
            image_error_rms: it.report.rms,
            mu: it.report.mu,
            level: it.report.level,
            motion_px: it.report.motion_px,
            bound: *bound,
            timing: it.timing,
            stale_frames: it.stale_frames,
            t_unix: unix_now(),
            object_camera: [o.x, o.y, o.z],
            ended: std::time::Instant::now(),
        }
    }

    pub fn message(&self) -> ServerMessage {
        let (v, o) = (&self.velocity, &self.object_camera);
        ServerMessage::Telemetry(TelemetryMsg {
            run_id: self.run_id,
            iteration: self.iteration as u64,
            t_s: self.t_s,
            t_unix: self.t_unix,
            velocity: VelocityUmDeg {
                x_um_s: v[0],
                y_um_s: v[1],
                z_um_s: v[2],
                rx_deg_s: v[3],
                ry_deg_s: v[4],
                rz_deg_s: v[5],
            },
            pose_error: PoseUmDeg::from_array(self.pose_error),
            pose: PoseUmDeg::from_array(self.pose),
            object_camera: PointMm { x_mm: o[0], y_mm: o[1], z_mm: o[2] },
            image_error_rms: self.image_error_rms,
            cost: self.image_error_rms * self.image_error_rms,
            mu: self.mu,
            level: self.level as u32,
            motion_px: self.motion_px,
            precision_bound: BoundUmDeg::from_si(&self.bound),
            pose_ms: self.timing.pose_ms,
            acquire_ms: self.timing.acquire_ms,
            compute_ms: self.timing.compute_ms,
            command_ms: self.timing.command_ms,
            motion_ms: self.timing.motion_ms,
            total_ms: self.timing.total_ms,
            wait_ms: self.timing.wait_ms,
            exposure_ms: self.timing.exposure_ms,
            readout_ms: self.timing.readout_ms,
            settle_ms: self.timing.settle_ms,
            stale_frames: self.stale_frames,
        })
    }
}

/// Seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}
