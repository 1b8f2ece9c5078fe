//! Poses and per-axis quantities at the edge, in µm and degrees with the unit in each field
//! name: one generic [`Axes`] ([`PoseUmDeg`], [`BoundUmDeg`]), and its conversions to and from
//! the SI [`Pose`] inside.

use super::ranges as r;
use super::validate::{ConfigError, err};
use photoservo_core::Pose;
use serde::{Deserialize, Serialize};

/// Six per-axis values at the edge, the unit in each field's name: translations in µm,
/// rotations in degrees, in the order x, y, z, θx, θy, θz. One type for every such quantity:
/// [`PoseUmDeg`] (`Axes<f64>`: a pose, an error, a step or a threshold) and [`BoundUmDeg`]
/// (`Axes<Option<f64>>`: a precision bound, null where the image cannot observe the axis).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Axes<T> {
    pub x_um: T,
    pub y_um: T,
    pub z_um: T,
    pub rx_deg: T,
    pub ry_deg: T,
    pub rz_deg: T,
}

/// A pose (or per-axis quantity) at the edge: µm and degrees.
pub type PoseUmDeg = Axes<f64>;
/// Per-axis values that may be unknown (null): a precision bound.
pub type BoundUmDeg = Axes<Option<f64>>;

impl<T: Copy> Axes<T> {
    pub const FIELDS: [&'static str; 6] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];
    pub fn to_array(&self) -> [T; 6] {
        [self.x_um, self.y_um, self.z_um, self.rx_deg, self.ry_deg, self.rz_deg]
    }
    pub fn from_array(a: [T; 6]) -> Self {
        Axes { x_um: a[0], y_um: a[1], z_um: a[2], rx_deg: a[3], ry_deg: a[4], rz_deg: a[5] }
    }
}

/// What names an [`Axes`] in JSON Schema (and so in the OpenAPI document and the dashboard's
/// generated types).
pub trait AxisValue: schemars::JsonSchema {
    const SCHEMA_NAME: &'static str;
    const DESCRIPTION: &'static str;
}
impl AxisValue for f64 {
    const SCHEMA_NAME: &'static str = "PoseUmDeg";
    const DESCRIPTION: &'static str = "A pose (or per-axis quantity) at the edge: µm and degrees.";
}
impl AxisValue for Option<f64> {
    const SCHEMA_NAME: &'static str = "BoundUmDeg";
    const DESCRIPTION: &'static str =
        "Per-axis precision bound, µm and degrees; null where the image cannot observe the axis.";
}

impl<T: AxisValue + Copy> schemars::JsonSchema for Axes<T> {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        T::SCHEMA_NAME.into()
    }
    fn json_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let value = serde_json::to_value(generator.subschema_for::<T>()).unwrap_or_default();
        let properties: serde_json::Map<String, serde_json::Value> =
            Self::FIELDS.iter().map(|f| (f.to_string(), value.clone())).collect();
        schemars::json_schema!({
            "description": T::DESCRIPTION,
            "type": "object",
            "properties": properties,
            "additionalProperties": false,
        })
    }
}

impl BoundUmDeg {
    /// From SI values (m, rad); non-finite entries become null.
    pub fn from_si(b: &[f64; 6]) -> Self {
        let e = Pose::from_array(*b).to_um_deg();
        Axes::from_array(e.map(|v| v.is_finite().then_some(v)))
    }
}

impl PoseUmDeg {
    pub fn to_pose(&self) -> Pose {
        Pose::from_um_deg(self.to_array())
    }
    pub fn from_pose(p: &Pose) -> Self {
        Self::from_array(p.to_um_deg())
    }
    /// One line for a log: `x_um 500 y_um 500 z_um -1000 rx_deg 2 ry_deg -2 rz_deg -2`.
    pub fn describe(&self) -> String {
        Self::FIELDS.iter().zip(self.to_array()).map(|(f, v)| format!("{f} {v}")).collect::<Vec<_>>().join(" ")
    }
    /// SI values, as a per-axis array (for thresholds and limits).
    pub fn to_si(&self) -> [f64; 6] {
        self.to_pose().to_array()
    }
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
