//! The calibration's result in the config's words: values, JSON, the TOML fragment.

use super::{Calibration, FIELDS, Nominal};
use crate::config::CameraConfig;
use serde_json::{Value, json};

/// `{"camera": {...}, "stage": {...}}` of a camera (defaults filled in) and a specimen
/// thickness: the shape of [`Calibration::json`]'s values, so that a fit and what it replaces
/// compare field by field.
fn geometry_json(camera: &CameraConfig, thickness_m: f64) -> Value {
    let c = camera.with_defaults();
    let wd = if c.projection.as_deref() == Some("parallel") { Value::Null } else { json!(c.working_distance_mm) };
    json!({
        "camera": {
            "rotation_deg": c.rotation_deg, "tilt_deg": c.tilt_deg, "tilt_direction_deg": c.tilt_direction_deg,
            "pixel_um": c.pixel_um,
            "working_distance_mm": wd, "offset_x_um": c.offset_x_um, "offset_y_um": c.offset_y_um,
        },
        "stage": { "specimen_thickness_mm": thickness_m * 1e3 },
    })
}

impl Nominal {
    /// What the servo believed before a calibration, in [`Calibration::json`]'s shape.
    pub fn json(&self) -> Value {
        geometry_json(&self.camera, self.thickness_m)
    }
}

impl Calibration {
    /// θ in the config's units, in [`FIELDS`]' order.
    pub fn values(&self) -> [f64; 8] {
        let c = &self.camera;
        [
            c.rotation_deg.unwrap_or(0.0),
            c.tilt_deg.unwrap_or(0.0),
            c.pixel_um.unwrap_or(0.0),
            c.working_distance_mm.unwrap_or(0.0),
            c.offset_x_um.unwrap_or(0.0),
            c.offset_y_um.unwrap_or(0.0),
            self.specimen_thickness_m * 1e3,
            c.tilt_direction_deg.unwrap_or(0.0),
        ]
    }

    /// `{"camera": {...}, "stage": {...}, "uncertainty": {...}, "residual_px": ...}`.
    pub fn json(&self) -> Value {
        let mut unc = serde_json::Map::new();
        for (i, f) in FIELDS.iter().enumerate() {
            unc.insert((*f).into(), self.uncertainty[i].map_or(Value::Null, |v| json!(v)));
        }
        let mut v = geometry_json(&self.camera, self.specimen_thickness_m);
        let more = json!({
            "uncertainty": Value::Object(unc),
            "residual_px": self.residual_px,
            "warnings": self.warnings,
            "moves": self.moves.iter().map(|m| json!({
                "move": m.name, "pose": crate::config::PoseUmDeg::from_array(m.pose.to_um_deg()),
                "motion_px": [m.motion_px.0, m.motion_px.1], "residual_px": m.residual_px,
            })).collect::<Vec<_>>(),
        });
        if let (Value::Object(v), Value::Object(more)) = (&mut v, more) {
            v.extend(more);
        }
        v
    }

    /// The believed geometry as a TOML fragment (`[lab.believed]`), for a config's or a
    /// scenario's `[lab] calibration = "FILE"`.
    pub fn toml(&self, source: &str) -> String {
        let c = &self.camera;
        let mut s = format!(
            "# The believed geometry, from `photoservo calibrate` ({source}); residual {:.4} px.\n\
             # Use it with `calibration = \"THIS FILE\"` in the [lab] of a config or scenario file.\n",
            self.residual_px
        );
        for w in &self.warnings {
            s += &format!("# warning: {w}\n");
        }
        s += &format!(
            "[lab.believed]\nspecimen_thickness_mm = {}\n\n[lab.believed.camera]\n",
            self.specimen_thickness_m * 1e3
        );
        if let Some(v) = c.width {
            s += &format!("width = {v}\n");
        }
        if let Some(v) = c.height {
            s += &format!("height = {v}\n");
        }
        if let Some(v) = &c.projection {
            s += &format!("projection = \"{v}\"\n");
        }
        let f = |name: &str, v: Option<f64>, unc: Option<f64>| match (v, unc) {
            (Some(v), Some(u)) => format!("{name} = {v}  # ± {u:.3e}\n"),
            (Some(v), None) => format!("{name} = {v}\n"),
            _ => String::new(),
        };
        s += &f("pixel_um", c.pixel_um, self.uncertainty[2]);
        s += &f("working_distance_mm", c.working_distance_mm, self.uncertainty[3]);
        s += &f("rotation_deg", c.rotation_deg, self.uncertainty[0]);
        s += &f("tilt_deg", c.tilt_deg, self.uncertainty[1]);
        s += &f("tilt_direction_deg", c.tilt_direction_deg, self.uncertainty[7]);
        s += &f("offset_x_um", c.offset_x_um, self.uncertainty[4]);
        s += &f("offset_y_um", c.offset_y_um, self.uncertainty[5]);
        s += &f("u0", c.u0, None);
        s += &f("v0", c.v0, None);
        s
    }
}
