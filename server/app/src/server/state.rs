//! The state the server publishes (watch channel) and returns from `GET /api/state`.

use crate::config::PoseUmDeg;
use serde::Serialize;
use serde_json::Value;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DesiredInfo {
    /// Unix time, seconds.
    pub captured_at: f64,
    pub pose: PoseUmDeg,
    pub frames: u32,
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    /// For the server's default run settings; null where unobservable or σ unknown.
    pub precision_bound: Option<PoseUmDeg>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunInfo {
    pub id: i64,
    pub state: String,
    pub iteration: usize,
    pub method: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StateSnapshot {
    /// Stage pose read back, µm and degrees.
    pub pose: Option<PoseUmDeg>,
    /// stopped, holding, moving, calibrating, referencing, standby.
    pub motion: Option<String>,
    pub desired: Option<DesiredInfo>,
    /// The active run, if any.
    pub run: Option<RunInfo>,
    pub last_run: Option<RunInfo>,
    /// The last noise map's summary.
    pub noise: Option<Value>,
}
