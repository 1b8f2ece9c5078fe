//! The simulated lab (`[lab]` of a config or scenario file): the camera, the sensor, the stage
//! and the servo's believed calibration, raw ([`LabConfig`]) and validated ([`Lab`]), with the
//! geometry built from them (eq. 4's camera_from_stage, the pivot, the specimen plane).

use super::ranges as r;
use super::validate::{ConfigError, err, nonneg, positive, real};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use photoservo_core::defocus::BelievedOptics;
use photoservo_core::servo::Geometry;
use photoservo_core::{CameraModel, EyeToHand, Intrinsics, PivotMode, Pose, Projection};
use photoservo_hw::optics::Optics;
use photoservo_hw::relief::Relief;
use photoservo_hw::{SensorModel, StageErrors, StageSpeed, TravelLimits};

pub use super::sensor::SensorConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub width: Option<usize>,
    pub height: Option<usize>,
    /// "perspective" (default) or "parallel".
    pub projection: Option<String>,
    /// Object-side pixel pitch, µm (default 20): p_x = working distance / pitch under
    /// perspective, 1 / pitch under parallel projection.
    pub pixel_um: Option<f64>,
    pub u0: Option<f64>,
    pub v0: Option<f64>,
    /// Distance from the camera centre to the specimen surface, mm (default 50).
    pub working_distance_mm: Option<f64>,
    /// Rotation of the camera about its optical axis relative to the stage axes, degrees (3).
    pub rotation_deg: Option<f64>,
    /// Tilt of the optical axis from the stage's z axis, degrees (1).
    pub tilt_deg: Option<f64>,
    /// The direction of that tilt: the axis it turns about, at this angle from the camera's x
    /// axis in its image plane, degrees (0: about the camera's x axis).
    pub tilt_direction_deg: Option<f64>,
    /// Where the optical axis meets the specimen surface, in stage coordinates, µm.
    pub offset_x_um: Option<f64>,
    pub offset_y_um: Option<f64>,
}

/// The camera's defaults, said once: where a field is absent the geometry uses these.
pub mod camera_defaults {
    pub const PIXEL_UM: f64 = 20.0;
    pub const WORKING_DISTANCE_MM: f64 = 50.0;
    pub const ROTATION_DEG: f64 = 3.0;
    pub const TILT_DEG: f64 = 1.0;
    pub const TILT_DIRECTION_DEG: f64 = 0.0;
    pub const OFFSET_UM: f64 = 0.0;
}

impl CameraConfig {
    /// The geometric fields with their defaults filled in (what the geometry is built from).
    pub fn with_defaults(&self) -> CameraConfig {
        use camera_defaults as d;
        CameraConfig {
            projection: Some(self.projection.clone().unwrap_or_else(|| "perspective".into())),
            pixel_um: Some(self.pixel_um.unwrap_or(d::PIXEL_UM)),
            working_distance_mm: Some(self.working_distance_mm.unwrap_or(d::WORKING_DISTANCE_MM)),
            rotation_deg: Some(self.rotation_deg.unwrap_or(d::ROTATION_DEG)),
            tilt_deg: Some(self.tilt_deg.unwrap_or(d::TILT_DEG)),
            tilt_direction_deg: Some(self.tilt_direction_deg.unwrap_or(d::TILT_DIRECTION_DEG)),
            offset_x_um: Some(self.offset_x_um.unwrap_or(d::OFFSET_UM)),
            offset_y_um: Some(self.offset_y_um.unwrap_or(d::OFFSET_UM)),
            ..self.clone()
        }
    }
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageConfig {
    /// Linear speed, mm/s (0: instantaneous moves).
    pub speed_mm_s: Option<f64>,
    /// Angular speed, degrees/s (0: instantaneous).
    pub angular_speed_deg_s: Option<f64>,
    pub pivot_x_um: Option<f64>,
    pub pivot_y_um: Option<f64>,
    pub pivot_z_um: Option<f64>,
    /// "relative" (default, the SmarPod's) or "fixed".
    pub pivot_mode: Option<String>,
    pub settle_timeout_s: Option<f64>,
    /// The simulated stage's closed-loop time constant, ms (0: none): after each move it rings
    /// down, 2 % of the move decaying as e^(−t/τ), and reports settled once that is under its
    /// resolution: about 10 τ after a millimetre, under τ after 100 nm.
    pub settle_tau_ms: Option<f64>,
    /// σ of where a translation really lands, per axis and move (0).
    pub repeatability_nm: Option<f64>,
    /// σ of where a rotation really lands (0).
    pub repeatability_urad: Option<f64>,
    /// Lost motion on a reversal, per translation axis (0).
    pub backlash_nm: Option<f64>,
}

/// The servo's *believed* calibration, where it differs from the truth (calibration error).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BelievedConfig {
    pub camera: Option<CameraConfig>,
    pub pivot_x_um: Option<f64>,
    pub pivot_y_um: Option<f64>,
    pub pivot_z_um: Option<f64>,
    pub specimen_thickness_mm: Option<f64>,
    /// The believed numerical aperture and focus offset, for the servo's defocus term
    /// (`servo.defocus`); `[lab.optics]`'s values when absent.
    pub numerical_aperture: Option<f64>,
    pub focus_offset_um: Option<f64>,
}

/// The simulated lab.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabConfig {
    /// Texture image (PNG or JPEG); a seeded procedural texture when absent.
    pub texture: Option<PathBuf>,
    pub texture_seed: Option<u64>,
    /// A gain on the specimen's grey levels about their mean, 0.05 to 1 (1): a low-contrast
    /// specimen from any texture (`--set lab.texture_contrast=0.3`).
    pub texture_contrast: Option<f64>,
    pub texel_um: Option<f64>,
    pub specimen_width_mm: Option<f64>,
    pub specimen_height_mm: Option<f64>,
    pub specimen_thickness_mm: Option<f64>,
    /// Grey level of the plate around the specimen.
    pub background: Option<f64>,
    pub camera: CameraConfig,
    pub sensor: SensorConfig,
    pub stage: StageConfig,
    /// The optics the servo does not model (all off by default).
    pub optics: OpticsConfig,
    /// The specimen's relief (a plane by default).
    pub specimen: SpecimenConfig,
    pub believed: BelievedConfig,
    /// A calibration file (`photoservo calibrate --write`, relative to this file) whose
    /// `[lab.believed]` is the servo's belief; this file's own `[lab.believed]` fields win.
    pub calibration: Option<PathBuf>,
}

/// `[lab.specimen]`: the specimen is not a plane ([`photoservo_hw::relief`]).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpecimenConfig {
    /// RMS height of a smooth random relief, µm (0: a plane).
    pub relief_um: Option<f64>,
    /// Its correlation length (the grid of its value noise), mm.
    pub relief_scale_mm: Option<f64>,
}

/// `[lab.optics]`: defocus, distortion, vignetting of the simulated microscope
/// ([`photoservo_hw::optics`]); the servo's belief stays the ideal pinhole.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OpticsConfig {
    /// 0 = infinite depth of field.
    pub numerical_aperture: Option<f64>,
    /// The focal plane's height above the specimen surface on the optical axis at the desired
    /// pose (the scenario's, or q = 0 for a server), µm.
    pub focus_offset_um: Option<f64>,
    pub distortion_k1: Option<f64>,
    pub distortion_k2: Option<f64>,
    /// Fraction of the brightness lost at the farthest image corner.
    pub vignetting: Option<f64>,
}

/// The validated simulated lab.
#[derive(Clone, Debug)]
pub struct Lab {
    pub texture: Option<PathBuf>,
    pub texture_seed: u64,
    /// See [`LabConfig::texture_contrast`].
    pub texture_contrast: f64,
    pub texel_m: f64,
    pub specimen_m: (f64, f64),
    pub background: f32,
    pub truth: Geometry,
    pub believed: Geometry,
    pub sensor: SensorModel,
    pub sensor_seed: u64,
    pub dust_fraction: f64,
    pub limits: TravelLimits,
    pub speed: StageSpeed,
    /// The simulated stage's ring-down time constant, seconds.
    pub settle_tau_s: f64,
    pub settle_timeout_s: f64,
    /// The optics, focused for the pose given to [`Lab::focus_at`] (q = 0 until then).
    pub optics: Optics,
    /// `focus_offset_um` in metres, kept to refocus for another desired pose.
    pub focus_offset_m: f64,
    /// Where the simulated stage really lands (repeatability, backlash).
    pub stage_errors: StageErrors,
    pub relief: Option<Relief>,
    /// The believed camera as written (what calibration starts from and replaces).
    pub believed_camera: CameraConfig,
}

impl Lab {
    /// σ per axis of where the stage lands against where it is sent, SI
    /// ([`photoservo_core::precision::stage_spread`]): `[lab.stage]`'s repeatability and
    /// backlash (the simulated stage's truth, or a real stage's stated figures) and the travel's
    /// resolution. The precision bound counts it.
    pub fn stage_spread(&self) -> [f64; 6] {
        let e = &self.stage_errors;
        photoservo_core::precision::stage_spread(
            e.repeatability_m,
            e.repeatability_rad,
            e.backlash_m,
            &self.limits.resolution,
        )
    }

    /// The optics with the focal plane `focus_offset_m` above the specimen surface on the
    /// optical axis when the stage is at `desired` (true geometry).
    pub fn focus_at(&mut self, desired: &Pose) {
        let depth = self.truth.camera.depth_field(&self.truth.camera_from_specimen(desired));
        let z_axis = match self.truth.camera.projection {
            Projection::Perspective => 1.0 / depth.at(0.0, 0.0),
            Projection::Parallel => depth.at(0.0, 0.0),
        };
        // Above the surface is towards the camera: a smaller depth.
        self.optics.focal_plane_z_m = z_axis - self.focus_offset_m;
    }
}

/// The geometry a `[lab.camera]`-like table describes (see [`LabConfig::resolve`]), field names
/// prefixed with `prefix` in errors.
pub fn geometry(
    cam: &CameraConfig,
    pivot: Vector3<f64>,
    mode: PivotMode,
    thickness_m: f64,
    prefix: &str,
) -> Result<Geometry, ConfigError> {
    let f = |name: &str| format!("{prefix}{name}");
    let width = cam.width.unwrap_or(512);
    let height = cam.height.unwrap_or(512);
    if !(32..=4096).contains(&width) {
        return err(&f("width"), format!("must be 32 to 4096 pixels (got {width})"));
    }
    if !(32..=4096).contains(&height) {
        return err(&f("height"), format!("must be 32 to 4096 pixels (got {height})"));
    }
    let projection = match cam.projection.as_deref().unwrap_or("perspective") {
        "perspective" => Projection::Perspective,
        "parallel" => Projection::Parallel,
        other => {
            return err(&f("projection"), format!("unknown projection {other:?} (perspective or parallel)"));
        }
    };
    use camera_defaults as d;
    let pitch = positive(cam.pixel_um.unwrap_or(d::PIXEL_UM), &f("pixel_um"))? * 1e-6;
    let wd = positive(cam.working_distance_mm.unwrap_or(d::WORKING_DISTANCE_MM), &f("working_distance_mm"))? * 1e-3;
    let p = match projection {
        Projection::Perspective => wd / pitch,
        Projection::Parallel => 1.0 / pitch,
    };
    let u0 = cam.u0.unwrap_or((width as f64 - 1.0) / 2.0);
    let v0 = cam.v0.unwrap_or((height as f64 - 1.0) / 2.0);
    if !u0.is_finite() || !v0.is_finite() {
        return err(&f("u0"), "principal point must be finite");
    }
    let rot = cam.rotation_deg.unwrap_or(d::ROTATION_DEG);
    let tilt = cam.tilt_deg.unwrap_or(d::TILT_DEG);
    if !rot.is_finite() || rot.abs() > 180.0 {
        return err(&f("rotation_deg"), "must be within ±180");
    }
    if !tilt.is_finite() || tilt.abs() > 30.0 {
        return err(&f("tilt_deg"), "must be within ±30");
    }
    let tilt_dir = cam.tilt_direction_deg.unwrap_or(d::TILT_DIRECTION_DEG);
    if !tilt_dir.is_finite() || tilt_dir.abs() > 360.0 {
        return err(&f("tilt_direction_deg"), "must be within ±360");
    }
    let ox = cam.offset_x_um.unwrap_or(d::OFFSET_UM) * 1e-6;
    let oy = cam.offset_y_um.unwrap_or(d::OFFSET_UM) * 1e-6;
    // The camera looks down (z_c = -z_F), turned about its axis and tilted about the axis at
    // `tilt_direction_deg` from its x axis: Rz(rot) Rz(dir) Rx(tilt) Rz(-dir).
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let dir = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tilt_dir.to_radians());
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rot.to_radians())
        * dir
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt.to_radians())
        * dir.inverse();
    let camera_from_stage_rot = turn * down.inverse();
    // The optical axis passes through the specimen surface point (ox, oy, thickness).
    let target = Vector3::new(ox, oy, thickness_m);
    let axis_in_stage = camera_from_stage_rot.inverse() * Vector3::z();
    let centre = target - axis_in_stage * wd;
    let t = -(camera_from_stage_rot * centre);
    Ok(Geometry {
        camera: CameraModel { projection, intrinsics: Intrinsics { px: p, py: p, u0, v0 }, width, height },
        eye: EyeToHand {
            camera_from_stage: Isometry3::from_parts(Translation3::from(t), camera_from_stage_rot),
            pivot,
            pivot_mode: mode,
        },
        plate_from_specimen: Isometry3::translation(0.0, 0.0, thickness_m),
        optics: Default::default(),
    })
}

/// `top` laid over `base` field by field (tables merge, a value set in `top` wins), through
/// their TOML form; `field` names the table in errors.
pub fn lay_over<T: Serialize + serde::de::DeserializeOwned>(top: &T, base: &T, field: &str) -> Result<T, ConfigError> {
    fn merge(top: toml::Value, base: toml::Value) -> toml::Value {
        match (top, base) {
            (toml::Value::Table(t), toml::Value::Table(mut b)) => {
                for (k, v) in t {
                    let merged = match b.remove(&k) {
                        Some(bv) => merge(v, bv),
                        None => v,
                    };
                    b.insert(k, merged);
                }
                toml::Value::Table(b)
            }
            (top, _) => top,
        }
    }
    let e = |m: String| ConfigError { field: field.into(), message: m };
    let value = |c: &T| toml::Value::try_from(c).map_err(|x| e(x.to_string()));
    merge(value(top)?, value(base)?).try_into().map_err(|x: toml::de::Error| e(x.message().to_string()))
}

/// A calibration file (`photoservo calibrate --write`): the believed geometry alone.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationFile {
    pub lab: CalibrationLab,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationLab {
    pub believed: BelievedConfig,
}

impl LabConfig {
    /// `self` laid over `base`: every field set here wins, tables merge field by field (a bench
    /// file's `[lab]` under a scenario's, [`super::scenario::BenchFile`]).
    pub fn over(&self, base: &LabConfig) -> Result<LabConfig, ConfigError> {
        lay_over(self, base, "lab")
    }

    /// `base` resolves relative texture paths (the config file's folder).
    pub fn resolve(&self, base: &Path) -> Result<Lab, ConfigError> {
        let texture = self.texture.as_ref().map(|p| if p.is_absolute() { p.clone() } else { base.join(p) });
        if let Some(p) = &texture {
            if !p.is_file() {
                return err("lab.texture", format!("no such file: {}", p.display()));
            }
        }
        let thickness = nonneg(self.specimen_thickness_mm.unwrap_or(0.8), "lab.specimen_thickness_mm")? * 1e-3;
        let sw = positive(self.specimen_width_mm.unwrap_or(15.0), "lab.specimen_width_mm")? * 1e-3;
        let sh = positive(self.specimen_height_mm.unwrap_or(11.0), "lab.specimen_height_mm")? * 1e-3;
        let texel = positive(self.texel_um.unwrap_or(10.0), "lab.texel_um")? * 1e-6;
        if sw / texel * sh / texel > 1e8 {
            return err("lab.texel_um", "texture would exceed 10^8 texels");
        }
        let st = &self.stage;
        let pivot =
            Vector3::new(st.pivot_x_um.unwrap_or(0.0), st.pivot_y_um.unwrap_or(0.0), st.pivot_z_um.unwrap_or(0.0))
                * 1e-6;
        if !pivot.iter().all(|v| v.is_finite()) {
            return err("lab.stage.pivot_x_um", "pivot must be finite");
        }
        let mode = match st.pivot_mode.as_deref().unwrap_or("relative") {
            "relative" => PivotMode::Relative,
            "fixed" => PivotMode::Fixed,
            other => {
                return err("lab.stage.pivot_mode", format!("unknown pivot mode {other:?} (relative or fixed)"));
            }
        };
        let truth = geometry(&self.camera, pivot, mode, thickness, "lab.camera.")?;
        let from_calibration;
        let b = match &self.calibration {
            Some(p) => {
                let path = if p.is_absolute() { p.clone() } else { base.join(p) };
                let text = std::fs::read_to_string(&path).map_err(|e| ConfigError {
                    field: "lab.calibration".into(),
                    message: format!("cannot read {}: {e}", path.display()),
                })?;
                let file: CalibrationFile = toml::from_str(&text).map_err(|e| {
                    let e = super::validate::toml_error(&text, &e);
                    ConfigError {
                        field: "lab.calibration".into(),
                        message: format!("{}: {} ({})", e.field, e.message, path.display()),
                    }
                })?;
                from_calibration = lay_over(&self.believed, &file.lab.believed, "lab.believed")?;
                &from_calibration
            }
            None => &self.believed,
        };
        let bcam = b.camera.clone().unwrap_or_else(|| self.camera.clone());
        let bpivot = Vector3::new(
            b.pivot_x_um.unwrap_or(pivot.x * 1e6),
            b.pivot_y_um.unwrap_or(pivot.y * 1e6),
            b.pivot_z_um.unwrap_or(pivot.z * 1e6),
        ) * 1e-6;
        let bthick =
            nonneg(b.specimen_thickness_mm.unwrap_or(thickness * 1e3), "lab.believed.specimen_thickness_mm")? * 1e-3;
        let mut believed = geometry(&bcam, bpivot, mode, bthick, "lab.believed.camera.")?;
        let na = real(self.optics.numerical_aperture, 0.0, r::NUMERICAL_APERTURE, "lab.optics.numerical_aperture")?;
        let focus = real(self.optics.focus_offset_um, 0.0, r::FOCUS_OFFSET_UM, "lab.optics.focus_offset_um")?;
        believed.optics = BelievedOptics {
            numerical_aperture: real(
                b.numerical_aperture,
                na,
                r::NUMERICAL_APERTURE,
                "lab.believed.numerical_aperture",
            )?,
            focus_offset_m: real(b.focus_offset_um, focus, r::FOCUS_OFFSET_UM, "lab.believed.focus_offset_um")? * 1e-6,
            // Measured, never configured (the scenario's and the server's flat-field step).
            flat_field: None,
        };
        if believed.camera.width != truth.camera.width || believed.camera.height != truth.camera.height {
            return err("lab.believed.camera.width", "the believed image size must equal the camera's");
        }
        let speed = StageSpeed {
            linear_m_s: nonneg(st.speed_mm_s.unwrap_or(0.0), "lab.stage.speed_mm_s")? * 1e-3,
            angular_rad_s: nonneg(st.angular_speed_deg_s.unwrap_or(0.0), "lab.stage.angular_speed_deg_s")?.to_radians(),
        };
        Ok(Lab {
            texture,
            texture_seed: self.texture_seed.unwrap_or(1),
            texture_contrast: real(self.texture_contrast, 1.0, r::TEXTURE_CONTRAST, "lab.texture_contrast")?,
            texel_m: texel,
            specimen_m: (sw, sh),
            background: nonneg(self.background.unwrap_or(60.0), "lab.background")? as f32,
            truth,
            believed,
            believed_camera: bcam,
            sensor: self.sensor.model()?,
            sensor_seed: self.sensor.seed.unwrap_or(1),
            dust_fraction: self.sensor.dust_fraction()?,
            limits: TravelLimits::table1(),
            speed,
            settle_tau_s: real(st.settle_tau_ms, 0.0, r::SETTLE_TAU_MS, "lab.stage.settle_tau_ms")? * 1e-3,
            settle_timeout_s: real(st.settle_timeout_s, 10.0, r::SETTLE_TIMEOUT_S, "lab.stage.settle_timeout_s")?,
            optics: Optics {
                numerical_aperture: real(
                    self.optics.numerical_aperture,
                    0.0,
                    r::NUMERICAL_APERTURE,
                    "lab.optics.numerical_aperture",
                )?,
                focal_plane_z_m: 0.0,
                distortion_k1: real(self.optics.distortion_k1, 0.0, r::DISTORTION_K, "lab.optics.distortion_k1")?,
                distortion_k2: real(self.optics.distortion_k2, 0.0, r::DISTORTION_K, "lab.optics.distortion_k2")?,
                vignetting: real(self.optics.vignetting, 0.0, r::VIGNETTING, "lab.optics.vignetting")?,
            },
            focus_offset_m: real(self.optics.focus_offset_um, 0.0, r::FOCUS_OFFSET_UM, "lab.optics.focus_offset_um")?
                * 1e-6,
            relief: {
                let rms = real(self.specimen.relief_um, 0.0, r::RELIEF_UM, "lab.specimen.relief_um")? * 1e-6;
                let scale =
                    real(self.specimen.relief_scale_mm, 1.0, r::RELIEF_SCALE_MM, "lab.specimen.relief_scale_mm")?
                        * 1e-3;
                (rms > 0.0).then_some(Relief::Random {
                    rms_m: rms,
                    scale_m: scale,
                    seed: self.texture_seed.unwrap_or(1),
                })
            },
            stage_errors: StageErrors {
                repeatability_m: real(st.repeatability_nm, 0.0, r::REPEATABILITY_NM, "lab.stage.repeatability_nm")?
                    * 1e-9,
                repeatability_rad: real(
                    st.repeatability_urad,
                    0.0,
                    r::REPEATABILITY_URAD,
                    "lab.stage.repeatability_urad",
                )? * 1e-6,
                backlash_m: real(st.backlash_nm, 0.0, r::BACKLASH_NM, "lab.stage.backlash_nm")? * 1e-9,
            },
        })
        .and_then(|mut lab| {
            let (o, cam) = (&lab.optics, &lab.truth.camera);
            photoservo_hw::optics::check_distortion(o.distortion_k1, o.distortion_k2, cam).map_err(|m| {
                let note = if cam.projection == Projection::Parallel {
                    "; under parallel projection the radius is normalised by half the image side, not the focal length"
                } else {
                    ""
                };
                ConfigError { field: "lab.optics.distortion_k1".into(), message: format!("{m}{note}") }
            })?;
            lab.focus_at(&Pose::ZERO);
            Ok(lab)
        })
    }
}
