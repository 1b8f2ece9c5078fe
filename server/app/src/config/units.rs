//! Poses and per-axis quantities at the edge, in µm and degrees with the unit in each field
//! name: [`PoseUmDeg`], and its conversions to and from the SI [`Pose`] inside.

use super::ranges as r;
use super::validate::{ConfigError, err};
use photoservo_core::Pose;
use serde::{Deserialize, Serialize};

/// A pose (or per-axis quantity) at the edge: µm and degrees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PoseUmDeg {
    pub x_um: f64,
    pub y_um: f64,
    pub z_um: f64,
    pub rx_deg: f64,
    pub ry_deg: f64,
    pub rz_deg: f64,
}

impl PoseUmDeg {
    pub fn to_array(&self) -> [f64; 6] {
        [self.x_um, self.y_um, self.z_um, self.rx_deg, self.ry_deg, self.rz_deg]
    }
    pub fn from_array(a: [f64; 6]) -> Self {
        PoseUmDeg { x_um: a[0], y_um: a[1], z_um: a[2], rx_deg: a[3], ry_deg: a[4], rz_deg: a[5] }
    }
    pub fn to_pose(&self) -> Pose {
        Pose::from_um_deg(self.to_array())
    }
    pub fn from_pose(p: &Pose) -> Self {
        Self::from_array(p.to_um_deg())
    }
    /// SI values, as a per-axis array (for thresholds and limits).
    pub fn to_si(&self) -> [f64; 6] {
        self.to_pose().to_array()
    }
    pub const FIELDS: [&'static str; 6] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];
    pub(crate) fn check_finite(&self, field: &str) -> Result<(), ConfigError> {
        for (i, v) in self.to_array().iter().enumerate() {
            if !v.is_finite() {
                return err(&format!("{field}.{}", Self::FIELDS[i]), "must be a finite number");
            }
        }
        Ok(())
    }
    pub(crate) fn check_positive(&self, field: &str) -> Result<(), ConfigError> {
        self.check_finite(field)?;
        for (i, v) in self.to_array().iter().enumerate() {
            if *v <= 0.0 {
                return err(&format!("{field}.{}", Self::FIELDS[i]), format!("must be > 0 (got {v})"));
            }
        }
        Ok(())
    }
    /// Per-axis magnitudes: each in [`r::AXIS_UM`] or [`r::AXIS_DEG`].
    pub(crate) fn check_magnitudes(&self, field: &str) -> Result<(), ConfigError> {
        for (i, v) in self.to_array().iter().enumerate() {
            let range = if i < 3 { r::AXIS_UM } else { r::AXIS_DEG };
            range.check(*v, &format!("{field}.{}", Self::FIELDS[i]))?;
        }
        Ok(())
    }
}
