//! `[calibrate]` of a scenario file and the body of `POST /api/calibrate`: the calibration box
//! and the frames averaged per image, raw ([`CalibrateConfig`]) and validated ([`Plan`]); and
//! `[flat_field]`, the moves that measure the optics' vignetting from the specimen
//! ([`FlatFieldConfig`], [`FlatPlan`]).

use super::ranges as r;
use super::validate::{ConfigError, real};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The calibration's moves (every field optional).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrateConfig {
    /// Half-width of the translation moves about the current pose, µm (50).
    pub box_um: Option<f64>,
    /// Half-width of the rotation moves, degrees (0.3).
    pub box_deg: Option<f64>,
    /// Frames averaged per image (8).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub frames: Option<u32>,
    /// Then measure the optics' flat field (vignetting) over a 3 × 3 grid of moves, with the
    /// fitted geometry ([`crate::flat`]; false).
    pub flat_field: Option<bool>,
    /// The flat field's grid step, image pixels (1/12 of the image width).
    pub flat_step_px: Option<f64>,
}

/// What the calibration does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Half-width of the translation moves, metres.
    pub box_m: f64,
    /// Half-width of the rotation moves, radians.
    pub box_rad: f64,
    /// Frames averaged per image.
    pub frames: u32,
    /// Longest wait for a move to settle.
    pub settle: Duration,
    /// Then the flat field, when asked (the same frames and settle).
    pub flat_field: Option<FlatPlan>,
}

impl Default for Plan {
    fn default() -> Self {
        Plan {
            box_m: 50e-6,
            box_rad: 0.3f64.to_radians(),
            frames: 8,
            settle: Duration::from_secs(10),
            flat_field: None,
        }
    }
}

impl CalibrateConfig {
    /// Validated, field names prefixed with `prefix`; `settle` from the lab.
    pub fn resolve(&self, prefix: &str, settle: Duration) -> Result<Plan, ConfigError> {
        let f = |n: &str| format!("{prefix}{n}");
        let frames = r::CAL_FRAMES.check_int(self.frames.unwrap_or(8), &f("frames"))?;
        let step_px = self.flat_step_px.map(|s| r::FLAT_STEP_PX.check(s, &f("flat_step_px"))).transpose()?;
        Ok(Plan {
            box_m: real(self.box_um, 50.0, r::CAL_BOX_UM, &f("box_um"))? * 1e-6,
            box_rad: real(self.box_deg, 0.3, r::CAL_BOX_DEG, &f("box_deg"))?.to_radians(),
            frames,
            settle,
            flat_field: self.flat_field.unwrap_or(false).then_some(FlatPlan { step_px, frames, settle }),
        })
    }
}

/// `[flat_field]` of a scenario file, the flat field alone (with the configured geometry; a
/// `[calibrate]` with `flat_field = true` measures it with the fitted one): a 3 × 3 grid of
/// stage translations about the current pose, `step_px` image pixels apart ([`crate::flat`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FlatFieldConfig {
    /// Image motion between grid neighbours, full-resolution pixels (1/12 of the image width).
    pub step_px: Option<f64>,
    /// Frames averaged per image (8).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub frames: Option<u32>,
}

/// What the flat field's measurement does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatPlan {
    /// Image motion between grid neighbours, pixels (None: 1/12 of the image width).
    pub step_px: Option<f64>,
    /// Frames averaged per image.
    pub frames: u32,
    /// Longest wait for a move to settle.
    pub settle: Duration,
}

impl FlatFieldConfig {
    /// Validated, field names prefixed with `prefix`; `settle` from the lab.
    pub fn resolve(&self, prefix: &str, settle: Duration) -> Result<FlatPlan, ConfigError> {
        let f = |n: &str| format!("{prefix}{n}");
        Ok(FlatPlan {
            step_px: self.step_px.map(|s| r::FLAT_STEP_PX.check(s, &f("step_px"))).transpose()?,
            frames: r::CAL_FRAMES.check_int(self.frames.unwrap_or(8), &f("frames"))?,
            settle,
        })
    }
}
