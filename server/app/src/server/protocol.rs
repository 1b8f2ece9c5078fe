//! The wire protocol: every message the WebSocket carries and every REST body, as Rust
//! types; the bottom layer of the server. They are the single source of truth: the server serialises exactly these, and
//! [`typescript`] turns their JSON Schemas into `web/src/protocol.gen.ts`, which the dashboard
//! compiles against (a test fails when the committed file is not what the types generate, so a
//! change on one side without the other breaks the build).

use crate::config::PoseUmDeg;
pub use crate::config::units::{Axes, BoundUmDeg};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

mod bound;
mod calibration;
mod end_check;
pub mod image_frame;
mod plans;
mod replies;
mod states;
mod typescript;
pub use bound::*;
pub use calibration::*;
pub use end_check::*;
pub use plans::*;
pub use replies::*;
pub use states::*;
pub use typescript::typescript;

/// `POST /api/desired`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DesiredRequest {
    /// Frames averaged (n*, eq. 16).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub frames: Option<u32>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    /// The accuracy asked of the desired image's part of the bound, per axis (µm, degrees; each
    /// > 0, absent axes not asked): the reply's `frames_needed` says how many frames reach it.
    pub accuracy: Option<BoundUmDeg>,
}

/// `POST /api/stage/move`: the axes to move (absent or null: not named) and whether the values
/// are offsets. One flat JSON object; any other field is refused by name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, JsonSchema)]
#[schemars(deny_unknown_fields)]
pub struct MoveRequest {
    #[serde(flatten)]
    pub target: Axes<Option<f64>>,
    /// Relative to the current pose (absent axes: no motion); absolute otherwise (absent axes:
    /// where they are).
    pub relative: Option<bool>,
}

/// By hand, because serde's `flatten` cannot refuse unknown fields: each key is an axis or
/// `relative`, its value read where the error path names it.
impl<'de> Deserialize<'de> for MoveRequest {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = MoveRequest;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object of axes (x_um ... rz_deg) and relative")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<MoveRequest, A::Error> {
                const KNOWN: [&str; 7] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg", "relative"];
                let mut axes = [None; 6];
                let mut relative = None;
                while let Some(key) = m.next_key::<String>()? {
                    match KNOWN.iter().position(|k| *k == key) {
                        Some(6) => relative = m.next_value()?,
                        Some(i) => axes[i] = m.next_value()?,
                        None => return Err(serde::de::Error::unknown_field(&key, &KNOWN)),
                    }
                }
                Ok(MoveRequest { target: Axes::from_array(axes), relative })
            }
        }
        d.deserialize_map(Visit)
    }
}

/// `POST /api/noise-map`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseRequest {
    /// Frames at rest (at least 2 for a standard deviation).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub frames: Option<u32>,
}

/// `POST /api/calibrate`: the calibration's moves ([`crate::calibrate`]), and whether the fit
/// becomes the servo's belief for the next runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrateRequest {
    /// Half-width of the translation moves about the current pose, µm (50).
    pub box_um: Option<f64>,
    /// Half-width of the rotation moves, degrees (0.3).
    pub box_deg: Option<f64>,
    /// Frames averaged per image (8).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub frames: Option<u32>,
    /// Then measure the optics' flat field (vignetting) over a 3 × 3 grid of moves, applied
    /// with the geometry: the servo then takes the shading's gradient out of its interaction
    /// matrix (false).
    pub flat_field: Option<bool>,
    /// The flat field's grid step, image pixels (1/12 of the image width).
    pub flat_step_px: Option<f64>,
    /// Use the fit as the servo's belief for the next runs (true).
    pub apply: Option<bool>,
}

/// Per-axis velocity, µm/s and degrees/s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VelocityUmDeg {
    pub x_um_s: f64,
    pub y_um_s: f64,
    pub z_um_s: f64,
    pub rx_deg_s: f64,
    pub ry_deg_s: f64,
    pub rz_deg_s: f64,
}

/// A point in millimetres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PointMm {
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
}

/// One servo iteration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TelemetryMsg {
    pub run_id: i64,
    pub iteration: u64,
    /// Seconds since the run started.
    pub t_s: f64,
    /// Unix time at the end of the iteration.
    pub t_unix: f64,
    /// The commanded step over the iteration's duration (joint velocities, as in the seed's Fig. 4a).
    pub velocity: VelocityUmDeg,
    /// Believed stage pose minus desired pose.
    pub pose_error: PoseUmDeg,
    /// Believed stage pose.
    pub pose: PoseUmDeg,
    /// The specimen's origin in the camera frame (believed geometry): the object trajectory of Fig. 5d.
    pub object_camera: PointMm,
    /// Image error RMS per pixel, grey levels.
    pub image_error_rms: f64,
    /// Squared image error per pixel.
    pub cost: f64,
    pub mu: f64,
    /// Pyramid level used (0 = full resolution).
    pub level: u32,
    /// Predicted RMS image motion of the step, in that level's pixels.
    pub motion_px: f64,
    pub precision_bound: BoundUmDeg,
    /// Where the iteration's time went, milliseconds, measured: reading the stage's pose,
    /// acquiring the frames (exposure, readout, transfer), filtering and the servo step,
    /// commanding the move, and the motion until the stage reported it settled (0 on the
    /// iteration that ends the run). Records from before these were measured read 0 for the
    /// first and last two, and their `compute_ms` includes the acquisition.
    #[serde(default)]
    pub pose_ms: f64,
    #[serde(default)]
    pub acquire_ms: f64,
    pub compute_ms: f64,
    #[serde(default)]
    pub command_ms: f64,
    #[serde(default)]
    pub motion_ms: f64,
    /// The whole iteration.
    pub total_ms: f64,
    /// Of `acquire_ms`, for a camera that says when it exposed (else 0, and `readout_ms` holds
    /// the whole acquisition): the wait for the first used frame's exposure to begin, the
    /// exposures (first start to last end), and the readout and transfer after.
    #[serde(default)]
    pub wait_ms: f64,
    #[serde(default)]
    pub exposure_ms: f64,
    #[serde(default)]
    pub readout_ms: f64,
    /// Of `motion_ms`: the stage's settle after it reached the target (0 for a stage that does
    /// not tell the two apart).
    #[serde(default)]
    pub settle_ms: f64,
    /// Frames refused because their exposure began before the stage settled.
    #[serde(default)]
    pub stale_frames: u32,
}

/// The active or last run, as the state reports it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunInfo {
    pub id: i64,
    pub state: RunState,
    pub iteration: u64,
    pub method: crate::config::Method,
    /// The stored target it servos to (none: the desired image in memory).
    #[serde(default)]
    pub target: Option<String>,
    /// The plan it belongs to.
    #[serde(default)]
    pub plan_id: Option<i64>,
}

/// A device operation under way that is not a run (it holds the control thread for seconds).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BusyKind {
    /// `POST /api/calibrate`: `done` of `total` moves.
    Calibration,
    /// `POST /api/noise-map`: `done` of `total` frames.
    NoiseMap,
}

/// How far the operation under way is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Busy {
    pub kind: BusyKind,
    /// The calibration's record (its run id in the history).
    #[serde(default)]
    pub id: Option<i64>,
    pub done: u32,
    pub total: u32,
}

/// Every text frame the server sends on `/api/ws`, tagged by `type`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
#[allow(clippy::large_enum_variant)] // built and serialised at once, never stored in bulk
pub enum ServerMessage {
    #[schemars(title = "HelloMessage")]
    Hello { version: String, image_rate_hz: f64, image_header: String },
    #[schemars(title = "TelemetryMessage")]
    Telemetry(TelemetryMsg),
    #[schemars(title = "RunMessage")]
    /// Run lifecycle: running, then converged, max_iterations, stopped, failed or diverged.
    Run { run_id: i64, state: RunState, detail: String },
    #[schemars(title = "StageMessage")]
    Stage {
        pose: Option<PoseUmDeg>,
        motion: Option<Motion>,
        run: Option<RunInfo>,
        /// See [`StateResponse::moves`].
        moves: u64,
        /// See [`StateResponse::busy`].
        #[serde(default)]
        busy: Option<Busy>,
    },
    #[schemars(title = "LaggedMessage")]
    /// This client fell behind; `skipped` messages were dropped for it.
    Lagged { skipped: u64 },
    #[schemars(title = "PlanMessage")]
    /// A plan's progress: after each step, and its end.
    Plan(PlanInfo),
    #[schemars(title = "TargetMessage")]
    /// A target stored (or replaced) or deleted.
    Target { name: String, deleted: bool },
    #[schemars(title = "ErrorMessage")]
    Error { error: String },
    #[schemars(title = "SubscribedMessage")]
    Subscribed { topics: Vec<Topic> },
}

impl ServerMessage {
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("protocol messages serialise")
    }

    /// The stream a broadcast message belongs to (none: a message to one client, always sent):
    /// telemetry; the records' lifecycle (runs, plans, targets); the stage.
    pub fn topic(&self) -> Option<Topic> {
        match self {
            ServerMessage::Telemetry(_) => Some(Topic::Telemetry),
            ServerMessage::Run { .. } | ServerMessage::Plan(_) | ServerMessage::Target { .. } => Some(Topic::Runs),
            ServerMessage::Stage { .. } => Some(Topic::Stage),
            ServerMessage::Hello { .. }
            | ServerMessage::Lagged { .. }
            | ServerMessage::Error { .. }
            | ServerMessage::Subscribed { .. } => None,
        }
    }
}

/// A stream a client can subscribe to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Topic {
    Telemetry,
    Runs,
    Stage,
    Images,
}

/// What a client may send: `{"subscribe": [topics]}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ClientMessage {
    pub subscribe: Vec<Topic>,
}

/// `GET /api/runs/{id}` and the entries of `GET /api/runs`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunRecord {
    pub id: i64,
    pub created_at: f64,
    pub ended_at: Option<f64>,
    pub state: RunState,
    pub detail: Option<String>,
    /// A run's method, or `calibration` for a calibration's record.
    pub method: RecordMethod,
    /// The run's settings, or the calibration's moves.
    pub params: Option<RunParams>,
    pub desired_pose: Option<PoseUmDeg>,
    pub initial_pose: Option<PoseUmDeg>,
    pub precision_bound: Option<BoundUmDeg>,
    /// That bound's parts: the desired image's (the offset every visit to it shares), the
    /// current images' and the stage's (what differs visit to visit).
    #[serde(default)]
    pub bound_parts: Option<BoundPartsUmDeg>,
    pub final_error: Option<PoseUmDeg>,
    pub iterations: u64,
    pub ms_per_iteration_median: Option<f64>,
    /// A calibration's result (method "calibration"; runs have none).
    #[serde(default)]
    pub result: Option<CalibrationResult>,
    /// The stage's pose at the end.
    #[serde(default)]
    pub final_pose: Option<PoseUmDeg>,
    /// The stored target it servoed to.
    #[serde(default)]
    pub target: Option<String>,
    /// The plan it belongs to, and its place there (1-based pass and step).
    #[serde(default)]
    pub plan_id: Option<i64>,
    #[serde(default)]
    pub plan_pass: Option<u32>,
    #[serde(default)]
    pub plan_step: Option<u32>,
    /// Whether the run's end agrees with its precision bound (none: too few fine iterations).
    #[serde(default)]
    pub end_check: Option<EndCheckInfo>,
}

/// A record's settings: a run's servo settings as merged over the server's defaults (the fields
/// set, always with its `method`; an absent field took the method's preset), or a calibration's
/// moves (method "calibration": every field present, null where the default applies). Read by
/// the record's method; a client tells them apart by their fields (`method` against `box_um`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum RunParams {
    Servo(Box<crate::config::ServoConfig>),
    Calibration(crate::config::calibration::CalibrateConfig),
}

/// `GET /api/runs`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunList {
    pub runs: Vec<RunRecord>,
    pub next_before: Option<i64>,
}

/// `GET /api/runs/{id}/telemetry.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TelemetryList {
    pub run_id: i64,
    /// The run's record: its settings (`params`), desired and initial pose, outcome.
    pub run: Option<RunRecord>,
    pub telemetry: Vec<ServerMessage>,
}

/// Travel limits and resolution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Limits {
    pub min: PoseUmDeg,
    pub max: PoseUmDeg,
    pub resolution: PoseUmDeg,
}

/// The desired image: when, where, how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DesiredInfo {
    /// Unix time, seconds.
    pub captured_at: f64,
    pub pose: PoseUmDeg,
    pub frames: u32,
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    /// For the server's default run settings.
    pub precision_bound: Option<BoundUmDeg>,
    /// That bound's parts: the desired image's (repeating on every visit), the current images'
    /// and the stage's.
    #[serde(default)]
    pub bound_parts: Option<BoundPartsUmDeg>,
    /// How many desired frames reach the accuracy asked (or the repeatability).
    #[serde(default)]
    pub frames_needed: Option<FramesNeeded>,
    /// The stored target this is, when the run in progress servos to one (absent: the desired
    /// image in memory, `POST /api/desired`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
}

/// The last noise map (`POST /api/noise-map`, the state's `noise`): per-pixel σ over `frames`
/// frames at rest, grey levels (the seed's Fig. 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct NoiseSummary {
    pub frames: u32,
    /// √(mean σ²) over the pixels.
    pub mean_sigma: f64,
    pub median_sigma: f64,
    pub max_sigma: f64,
    /// The σ the precision bound assumes from now on.
    pub sigma_for_bound: f64,
    /// The map itself (darker: noisier).
    pub image: String,
}

/// What the stage's controller says of itself (the SmarPod's `%info version` and `%info
/// status`; the simulated hexapod says what it is), read at start-up and every 10 s while idle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Controller {
    /// The version lines (under `Versions:`).
    pub version: Vec<String>,
    /// The status lines, in the controller's order.
    pub status: Vec<ControllerStatus>,
    /// When the status was read, Unix time in seconds.
    pub read_at: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControllerStatus {
    pub name: String,
    pub value: String,
}

impl Controller {
    pub fn new(info: photoservo_hw::ControllerInfo, read_at: f64) -> Self {
        Controller {
            version: info.version,
            status: info.status.into_iter().map(|l| ControllerStatus { name: l.name, value: l.value }).collect(),
            read_at,
        }
    }
}

/// The reply to `POST /api/stage/move`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MoveResponse {
    /// The absolute target (a relative move's offsets added to the pose it started from).
    pub target: PoseUmDeg,
    /// This move's number: it has ended once the state's `moves` has reached it and `motion`
    /// is not `moving`.
    #[serde(rename = "move")]
    pub number: u64,
}

/// `GET /api/state`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StateResponse {
    pub pose: Option<PoseUmDeg>,
    pub motion: Option<Motion>,
    /// How many moves the stage has been commanded since the server started, by anyone (a
    /// move, a run's steps, a plan, a calibration); a move's reply carries its number. A client knows its move has ended when `moves` has reached
    /// that number and `motion` is no longer `moving` (the stream may skip the `moving` state of
    /// a short move: it sends the latest state, not every one).
    #[serde(default)]
    pub moves: u64,
    /// What the stage's controller says of itself.
    pub controller: Option<Controller>,
    pub desired: Option<DesiredInfo>,
    pub run: Option<RunInfo>,
    pub last_run: Option<RunInfo>,
    /// The active plan's progress, and the last plan's.
    #[serde(default)]
    pub plan: Option<PlanInfo>,
    #[serde(default)]
    pub last_plan: Option<PlanInfo>,
    /// A calibration or noise map under way, and how far it is.
    #[serde(default)]
    pub busy: Option<Busy>,
    /// The last noise map's summary.
    pub noise: Option<NoiseSummary>,
    /// The last calibration's result (`POST /api/calibrate`), and whether runs use it.
    pub calibration: Option<CalibrationInfo>,
    pub limits: Option<Limits>,
    pub precision_bound: Option<BoundUmDeg>,
    /// What the caller's token allows.
    pub access: Option<Access>,
}
