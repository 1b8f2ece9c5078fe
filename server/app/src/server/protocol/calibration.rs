//! A calibration on the wire: the reply to `POST /api/calibrate` and the state's
//! `calibration` ([`CalibrationInfo`]), what the records keep of it ([`CalibrationResult`], a
//! calibration record's `result`), and the reply to `POST /api/calibration/revert`.

use crate::calibrate::{CalibrationReport, GeometryReport};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A calibration's result as its record keeps it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CalibrationResult {
    #[serde(flatten)]
    pub report: CalibrationReport,
    /// Whether the next runs believe the fit.
    pub applied: bool,
    /// The geometry it replaced (or would have), field by field (absent in records from before
    /// it was kept).
    #[serde(default)]
    pub before: Option<GeometryReport>,
    /// The fit as a `[lab.believed]` TOML fragment, for a config's `calibration = "FILE"`.
    #[serde(default)]
    pub toml: Option<String>,
    /// The optics' flat field measured after the fit, when asked (`flat_field`); applied with
    /// the geometry.
    #[serde(default)]
    pub flat_field: Option<crate::flat::FlatFieldReport>,
}

/// The reply to `POST /api/calibrate`, and the state's `calibration`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CalibrationInfo {
    #[serde(flatten)]
    pub result: CalibrationResult,
    /// The calibration's record in the history (none: it could not be written).
    pub record: Option<i64>,
    /// Set once `POST /api/calibration/revert` has put the configured geometry back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reverted: Option<bool>,
}

/// The reply to `POST /api/calibration/revert`: the geometry the runs believe again, and the
/// last calibration, now marked not applied.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CalibrationRevert {
    pub configured: GeometryReport,
    pub calibration: Option<CalibrationInfo>,
}
