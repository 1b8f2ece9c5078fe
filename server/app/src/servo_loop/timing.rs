//! Where an iteration's time went, phase by phase and the parts within them.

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
    /// Of `acquire_ms`: waiting for the first used frame's exposure to begin (a trigger's
    /// period, a free-running sensor's next frame, refused stale frames).
    pub wait_ms: f64,
    /// Of `acquire_ms`: from the first used frame's exposure start to the last one's end.
    pub exposure_ms: f64,
    /// Of `acquire_ms`: from the last exposure's end to the frame in hand (readout, transfer);
    /// the whole acquisition for a camera that does not say when it exposed.
    pub readout_ms: f64,
    /// Of `motion_ms`: from the stage reaching its target to it reporting settled (for stages
    /// that tell the two apart; else 0 and the settle is in the motion).
    pub settle_ms: f64,
}

impl Timing {
    /// The phases in order, named as the telemetry, the metrics and the dashboard name them.
    pub const PHASES: [&'static str; 5] = ["pose", "acquire", "compute", "command", "motion"];
    /// The phases' milliseconds in [`Self::PHASES`]'s order.
    pub fn phases(&self) -> [f64; 5] {
        [self.pose_ms, self.acquire_ms, self.compute_ms, self.command_ms, self.motion_ms]
    }
    /// The parts within phases, named as the telemetry and the metrics name them.
    pub const PARTS: [&'static str; 4] = ["wait", "exposure", "readout", "settle"];
    /// The parts' milliseconds in [`Self::PARTS`]'s order.
    pub fn parts(&self) -> [f64; 4] {
        [self.wait_ms, self.exposure_ms, self.readout_ms, self.settle_ms]
    }
}
