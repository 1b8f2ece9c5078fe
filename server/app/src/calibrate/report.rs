//! The calibration's result in the config's words: values, the typed report (its JSON on the
//! wire and from the command line), the TOML fragment.

use super::{Calibration, FIELDS, Nominal};
use crate::config::{CameraConfig, PoseUmDeg};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The believed camera in the config's words (defaults filled in).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraGeometry {
    pub rotation_deg: f64,
    pub tilt_deg: f64,
    pub tilt_direction_deg: f64,
    /// Object-side pixel pitch.
    pub pixel_um: f64,
    /// None under parallel projection, where it is not observable.
    pub working_distance_mm: Option<f64>,
    pub offset_x_um: f64,
    pub offset_y_um: f64,
}

/// The stage's part of the belief.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StageGeometry {
    /// The specimen's surface above the pivot.
    pub specimen_thickness_mm: f64,
}

/// A believed geometry: what a calibration fits and what it replaces, in the same shape so that
/// they compare field by field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GeometryReport {
    pub camera: CameraGeometry,
    pub stage: StageGeometry,
}

impl GeometryReport {
    fn of(camera: &CameraConfig, thickness_m: f64) -> GeometryReport {
        let c = camera.with_defaults();
        let v = |x: Option<f64>| x.unwrap_or(f64::NAN);
        GeometryReport {
            camera: CameraGeometry {
                rotation_deg: v(c.rotation_deg),
                tilt_deg: v(c.tilt_deg),
                tilt_direction_deg: v(c.tilt_direction_deg),
                pixel_um: v(c.pixel_um),
                working_distance_mm: if c.projection.as_deref() == Some("parallel") {
                    None
                } else {
                    c.working_distance_mm
                },
                offset_x_um: v(c.offset_x_um),
                offset_y_um: v(c.offset_y_um),
            },
            stage: StageGeometry { specimen_thickness_mm: thickness_m * 1e3 },
        }
    }
}

/// The standard uncertainty of each fitted quantity, in its unit (none: not observable).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Uncertainty {
    pub rotation_deg: Option<f64>,
    pub tilt_deg: Option<f64>,
    pub pixel_um: Option<f64>,
    pub working_distance_mm: Option<f64>,
    pub offset_x_um: Option<f64>,
    pub offset_y_um: Option<f64>,
    pub specimen_thickness_mm: Option<f64>,
    pub tilt_direction_deg: Option<f64>,
}

/// One of the calibration's moves: where the stage was, the image motion it made, the misfit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MoveReport {
    #[serde(rename = "move")]
    pub name: String,
    pub pose: PoseUmDeg,
    /// The image centre's motion, pixels.
    pub motion_px: [f64; 2],
    /// RMS misfit of the move's grid points, pixels.
    pub residual_px: f64,
}

/// A calibration's result: the fitted geometry, its uncertainties, the fit's residual, its
/// warnings and its moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CalibrationReport {
    #[serde(flatten)]
    pub geometry: GeometryReport,
    pub uncertainty: Uncertainty,
    /// RMS misfit over every move, pixels.
    pub residual_px: f64,
    pub warnings: Vec<String>,
    pub moves: Vec<MoveReport>,
}

impl Nominal {
    /// What the servo believed before a calibration, in [`Calibration::report`]'s shape.
    pub fn geometry(&self) -> GeometryReport {
        GeometryReport::of(&self.camera, self.thickness_m)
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

    /// The result, typed ([`CalibrationReport`]).
    pub fn report(&self) -> CalibrationReport {
        let u = |name: &str| FIELDS.iter().position(|f| *f == name).and_then(|i| self.uncertainty[i]);
        CalibrationReport {
            geometry: GeometryReport::of(&self.camera, self.specimen_thickness_m),
            uncertainty: Uncertainty {
                rotation_deg: u("rotation_deg"),
                tilt_deg: u("tilt_deg"),
                pixel_um: u("pixel_um"),
                working_distance_mm: u("working_distance_mm"),
                offset_x_um: u("offset_x_um"),
                offset_y_um: u("offset_y_um"),
                specimen_thickness_mm: u("specimen_thickness_mm"),
                tilt_direction_deg: u("tilt_direction_deg"),
            },
            residual_px: self.residual_px,
            warnings: self.warnings.clone(),
            moves: self
                .moves
                .iter()
                .map(|m| MoveReport {
                    name: m.name.clone(),
                    pose: PoseUmDeg::from_array(m.pose.to_um_deg()),
                    motion_px: [m.motion_px.0, m.motion_px.1],
                    residual_px: m.residual_px,
                })
                .collect(),
        }
    }

    /// The report as JSON (`photoservo calibrate` prints it).
    pub fn json(&self) -> serde_json::Value {
        serde_json::to_value(self.report()).unwrap_or(serde_json::Value::Null)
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
