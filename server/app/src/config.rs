//! Configuration: the simulated lab (`[lab]`), the servo (`[servo]`, with `method` presets) and
//! scenarios. Raw serde structs (every field optional, unknown fields rejected) are validated
//! into the core and hw types; every validation error names its field.
//!
//! Units at this edge: µm, mm and degrees, with the unit in the field name.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use photoservo_core::control::{AdaptiveMu, Law};
use photoservo_core::criteria::{DivergenceCriteria, StopCriteria};
use photoservo_core::servo::{DepthModel, Geometry, MatrixAt, ServoParams};
use photoservo_core::{CameraModel, EyeToHand, Intrinsics, PivotMode, Pose, Projection};
use photoservo_hw::{Drift, SensorModel, StageSpeed, TravelLimits};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A configuration error that names the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ConfigError {
    pub field: String,
    pub message: String,
}

fn err<T>(field: &str, message: impl Into<String>) -> Result<T, ConfigError> {
    Err(ConfigError { field: field.to_string(), message: message.into() })
}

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
    fn check_finite(&self, field: &str) -> Result<(), ConfigError> {
        for (i, v) in self.to_array().iter().enumerate() {
            if !v.is_finite() {
                return err(&format!("{field}.{}", Self::FIELDS[i]), "must be a finite number");
            }
        }
        Ok(())
    }
    fn check_positive(&self, field: &str) -> Result<(), ConfigError> {
        self.check_finite(field)?;
        for (i, v) in self.to_array().iter().enumerate() {
            if *v <= 0.0 {
                return err(&format!("{field}.{}", Self::FIELDS[i]), format!("must be > 0 (got {v})"));
            }
        }
        Ok(())
    }
    /// Per-axis magnitudes: each in [`r::AXIS_UM`] or [`r::AXIS_DEG`].
    fn check_magnitudes(&self, field: &str) -> Result<(), ConfigError> {
        for (i, v) in self.to_array().iter().enumerate() {
            let range = if i < 3 { r::AXIS_UM } else { r::AXIS_DEG };
            range.check(*v, &format!("{field}.{}", Self::FIELDS[i]))?;
        }
        Ok(())
    }
}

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
    /// Where the optical axis meets the specimen surface, in stage coordinates, µm.
    pub offset_x_um: Option<f64>,
    pub offset_y_um: Option<f64>,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Gaussian noise per pixel and frame, grey levels (seed: 2).
    pub noise_sigma: Option<f64>,
    pub blur_sigma_px: Option<f64>,
    /// Lighting drift: relative gain amplitude (0.3 = ±30%), offset amplitude in grey levels,
    /// period in seconds of camera time.
    pub drift_gain: Option<f64>,
    pub drift_offset: Option<f64>,
    pub drift_period_s: Option<f64>,
    pub fps: Option<f64>,
    /// Scenarios: the fraction of pixels covered by dust and glints in the current images (not
    /// the desired one), 0 to 0.5 (0).
    pub dust_fraction: Option<f64>,
    /// Pace frames at `fps` like a real camera (the server), or not (headless scenarios).
    pub realtime: Option<bool>,
    pub seed: Option<u64>,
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
}

/// The simulated lab.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabConfig {
    /// Texture image (PNG or JPEG); a seeded procedural texture when absent.
    pub texture: Option<PathBuf>,
    pub texture_seed: Option<u64>,
    pub texel_um: Option<f64>,
    pub specimen_width_mm: Option<f64>,
    pub specimen_height_mm: Option<f64>,
    pub specimen_thickness_mm: Option<f64>,
    /// Grey level of the plate around the specimen.
    pub background: Option<f64>,
    pub camera: CameraConfig,
    pub sensor: SensorConfig,
    pub stage: StageConfig,
    pub believed: BelievedConfig,
}

/// Servo settings; absent fields take the `method` preset's value.
#[derive(Clone, Debug, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    /// "default" or "seed": the preset the other fields override (a scenario's top-level
    /// `method` when absent).
    pub method: Option<String>,
    /// "gn" (Gauss-Newton, eq. 3) or "lm" (eq. 15).
    pub law: Option<String>,
    pub mu: Option<f64>,
    pub mu_adaptive: Option<bool>,
    /// "desired", "current" or "mean".
    pub matrix: Option<String>,
    pub lambda: Option<f64>,
    /// Frames averaged per current image (n, eq. 16) and for the desired image (n*).
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub frames: Option<u32>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub desired_frames: Option<u32>,
    /// Frames averaged per current image once the predicted image motion is under a pixel at
    /// full resolution: few frames far from the goal, more near it.
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub frames_fine: Option<u32>,
    /// Median window w (odd, 3..9; 0 or 1 = off).
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub median_window: Option<usize>,
    /// Gaussian filter σ, pixels (0 = off).
    pub gaussian_sigma: Option<f64>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub pyramid_levels: Option<usize>,
    pub level_switch_px: Option<f64>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub level_max_iterations: Option<usize>,
    /// Gaussian σ applied at the coarse pyramid levels, in their pixels (0 = none).
    pub coarse_blur_sigma: Option<f64>,
    /// Global first steps (x, y from phase correlation) before the dense law (2 / 0).
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub global_steps: Option<usize>,
    /// Fit gain and offset of the illumination at each iteration (true / false).
    pub photometric: Option<bool>,
    /// Robust weights against dust and glints (true / false).
    pub robust: Option<bool>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub border_px: Option<usize>,
    /// "plane" or "constant".
    pub depth: Option<String>,
    pub max_step: Option<PoseUmDeg>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub max_iterations: Option<usize>,
    pub step_threshold: Option<PoseUmDeg>,
    pub bound_factor: Option<f64>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub consecutive: Option<usize>,
    /// Image error RMS per pixel below which the run stops.
    pub cost_threshold: Option<f64>,
    #[serde(default, deserialize_with = "crate::ranges::opt_int")]
    pub rising_iterations: Option<usize>,
    pub allowed_box: Option<PoseUmDeg>,
    /// Per-frame noise σ assumed by the precision bound (default: the simulated sensor's σ with
    /// 8-bit quantisation, sqrt(σ² + 1/12)).
    pub noise_sigma: Option<f64>,
    /// Nominal control period Δt, seconds: velocities are steps / Δt.
    pub period_s: Option<f64>,
}

pub use crate::ranges::MAX_FRAMES;
use crate::ranges::{self as r, Range};

/// The validated servo settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ServoSettings {
    pub method: Method,
    pub params: ServoParams,
    pub stop: StopCriteria,
    pub divergence: DivergenceCriteria,
    pub frames: u32,
    pub frames_fine: u32,
    pub desired_frames: u32,
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    pub noise_sigma: Option<f64>,
    pub period_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// photoservo's best: coarse-to-fine Gauss-Newton with the mean (ESM-like) matrix.
    Default,
    /// The seed's law exactly: eq. 15, matrix at the desired image, 3x3 median, full resolution.
    Seed,
}

impl Method {
    pub fn parse(s: &str, field: &str) -> Result<Self, ConfigError> {
        match s {
            "default" => Ok(Method::Default),
            "seed" => Ok(Method::Seed),
            _ => err(field, format!("unknown method {s:?} (expected \"default\" or \"seed\")")),
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            Method::Default => "default",
            Method::Seed => "seed",
        }
    }
}

/// A median window: odd, 3 to 9, or 0 (or 1) for none ([`r::MEDIAN_WINDOW`]).
pub fn median_window(w: usize, field: &str) -> Result<Option<usize>, ConfigError> {
    match w {
        0 | 1 => Ok(None),
        w if w % 2 == 1 && (3..=9).contains(&w) => Ok(Some(w)),
        w => err(field, format!("must be {} (got {w})", r::MEDIAN_WINDOW.describe())),
    }
}

/// A Gaussian filter σ in pixels: (0, 10], or 0 for none ([`r::GAUSSIAN_SIGMA`]).
pub fn gaussian_sigma(s: f64, field: &str) -> Result<Option<f64>, ConfigError> {
    let s = r::GAUSSIAN_SIGMA.check(s, field)?;
    Ok((s > 0.0).then_some(s))
}

/// An optional real field: the default when absent, else checked against its range.
fn real(v: Option<f64>, default: f64, range: Range, field: &str) -> Result<f64, ConfigError> {
    match v {
        Some(x) => range.check(x, field),
        None => Ok(default),
    }
}

/// An optional integer field: the default when absent, else checked against its range.
fn int(v: Option<usize>, default: usize, range: Range, field: &str) -> Result<usize, ConfigError> {
    match v {
        Some(x) => range.check_usize(x, field),
        None => Ok(default),
    }
}

fn positive(v: f64, field: &str) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 { Ok(v) } else { err(field, format!("must be a finite number > 0 (got {v})")) }
}
fn nonneg(v: f64, field: &str) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= 0.0 { Ok(v) } else { err(field, format!("must be a finite number >= 0 (got {v})")) }
}

impl ServoConfig {
    /// `over`'s fields where it has them, `self`'s elsewhere.
    pub fn overlay(&self, over: &ServoConfig) -> ServoConfig {
        let mut base = serde_json::to_value(self).expect("servo config serialises");
        let top = serde_json::to_value(over).expect("servo config serialises");
        if let (Some(b), Some(t)) = (base.as_object_mut(), top.as_object()) {
            for (k, v) in t {
                if !v.is_null() {
                    b.insert(k.clone(), v.clone());
                }
            }
        }
        serde_json::from_value(base).expect("merged servo config deserialises")
    }

    /// The method: this config's own, else `fallback`.
    pub fn method(&self, fallback: Method, prefix: &str) -> Result<Method, ConfigError> {
        match &self.method {
            Some(m) => Method::parse(m, &format!("{prefix}method")),
            None => Ok(fallback),
        }
    }

    /// Resolves the settings: the method's preset, overridden field by field.
    pub fn resolve(&self, method: Method, prefix: &str) -> Result<ServoSettings, ConfigError> {
        let f = |name: &str| format!("{prefix}{name}");
        let seed = method == Method::Seed;
        let law_name = self.law.clone().unwrap_or(if seed { "lm" } else { "gn" }.into());
        let mu = real(self.mu, if seed { 1e-3 } else { 1e-4 }, r::MU, &f("mu"))?;
        let adaptive = self.mu_adaptive.unwrap_or(false);
        let law = match law_name.as_str() {
            "gn" => Law::GaussNewton,
            "lm" => Law::LevenbergMarquardt {
                mu,
                adaptive: adaptive.then_some(AdaptiveMu { min: mu * 1e-3, max: mu * 1e4, factor: 10.0 }),
            },
            other => {
                return err(&f("law"), format!("unknown law {other:?} (expected \"gn\" or \"lm\")"));
            }
        };
        let matrix = match self.matrix.as_deref().unwrap_or(if seed { "desired" } else { "mean" }) {
            "desired" => MatrixAt::Desired,
            "current" => MatrixAt::Current,
            "mean" => MatrixAt::Mean,
            other => {
                return err(&f("matrix"), format!("unknown matrix {other:?} (expected desired, current or mean)"));
            }
        };
        let depth = match self.depth.as_deref().unwrap_or("plane") {
            "plane" => DepthModel::Plane,
            "constant" => DepthModel::Constant,
            other => {
                return err(&f("depth"), format!("unknown depth {other:?} (expected plane or constant)"));
            }
        };
        let lambda = real(self.lambda, if seed { 0.1 } else { 1.0 }, r::LAMBDA, &f("lambda"))?;
        let frames = r::FRAMES.check_int(self.frames.unwrap_or(1), &f("frames"))?;
        // The desired image is taken once: average it well. Near the goal the noise decides the
        // accuracy: average more there (the seed's law keeps one n throughout).
        let desired_frames = r::DESIRED_FRAMES.check_int(
            self.desired_frames.unwrap_or(if seed { frames } else { frames.max(8) }),
            &f("desired_frames"),
        )?;
        let frames_fine = r::FRAMES_FINE
            .check_int(self.frames_fine.unwrap_or(if seed { frames } else { frames.max(4) }), &f("frames_fine"))?;
        let median_window = median_window(self.median_window.unwrap_or(if seed { 3 } else { 0 }), &f("median_window"))?;
        let gaussian_sigma = gaussian_sigma(self.gaussian_sigma.unwrap_or(0.0), &f("gaussian_sigma"))?;
        let pyramid_levels =
            int(self.pyramid_levels, if seed { 1 } else { 4 }, r::PYRAMID_LEVELS, &f("pyramid_levels"))?;
        let max_step = self.max_step.unwrap_or(PoseUmDeg::from_array([1000.0, 1000.0, 2000.0, 2.0, 2.0, 4.0]));
        max_step.check_magnitudes(&f("max_step"))?;
        let step_threshold =
            self.step_threshold.unwrap_or(PoseUmDeg::from_array([0.002, 0.002, 0.02, 0.00005, 0.00005, 0.00002]));
        step_threshold.check_magnitudes(&f("step_threshold"))?;
        let allowed_box = self.allowed_box.unwrap_or(PoseUmDeg::from_array([3000.0, 3000.0, 3000.0, 8.0, 8.0, 15.0]));
        allowed_box.check_magnitudes(&f("allowed_box"))?;
        let max_iterations =
            int(self.max_iterations, if seed { 2000 } else { 200 }, r::MAX_ITERATIONS, &f("max_iterations"))?;
        let cost_threshold = match self.cost_threshold {
            Some(c) => Some(r::COST_THRESHOLD.check(c, &f("cost_threshold"))?),
            None => None,
        };
        let noise_sigma = match self.noise_sigma {
            Some(s) => Some(r::NOISE_SIGMA.check(s, &f("noise_sigma"))?),
            None => None,
        };
        Ok(ServoSettings {
            method,
            params: ServoParams {
                law,
                matrix,
                lambda,
                max_step: max_step.to_si(),
                pyramid_levels,
                level_switch_px: real(self.level_switch_px, 0.3, r::LEVEL_SWITCH_PX, &f("level_switch_px"))?,
                level_max_iterations: int(
                    self.level_max_iterations,
                    6,
                    r::LEVEL_MAX_ITERATIONS,
                    &f("level_max_iterations"),
                )?,
                coarse_blur_sigma: real(self.coarse_blur_sigma, 2.0, r::COARSE_BLUR_SIGMA, &f("coarse_blur_sigma"))?,
                border: int(self.border_px, 8, r::BORDER_PX, &f("border_px"))?,
                global_steps: int(self.global_steps, if seed { 0 } else { 2 }, r::GLOBAL_STEPS, &f("global_steps"))?,
                photometric: self.photometric.unwrap_or(!seed),
                robust: self.robust.unwrap_or(!seed),
                depth,
            },
            stop: StopCriteria {
                step_threshold: step_threshold.to_si(),
                bound_factor: real(self.bound_factor, 2.0, r::BOUND_FACTOR, &f("bound_factor"))?,
                consecutive: int(self.consecutive, 3, r::CONSECUTIVE, &f("consecutive"))?,
                cost_threshold,
                max_iterations,
            },
            divergence: DivergenceCriteria {
                rising_iterations: int(
                    self.rising_iterations,
                    if seed { 20 } else { 5 },
                    r::RISING_ITERATIONS,
                    &f("rising_iterations"),
                )?,
                rise_tolerance: 0.005,
                allowed_box: Some(allowed_box.to_si()),
            },
            frames,
            frames_fine,
            desired_frames,
            median_window,
            gaussian_sigma,
            noise_sigma,
            period_s: real(self.period_s, 0.1, r::PERIOD_S, &f("period_s"))?,
        })
    }
}

/// The validated simulated lab.
#[derive(Clone, Debug)]
pub struct Lab {
    pub texture: Option<PathBuf>,
    pub texture_seed: u64,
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
    pub settle_timeout_s: f64,
}

fn geometry(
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
    let pitch = positive(cam.pixel_um.unwrap_or(20.0), &f("pixel_um"))? * 1e-6;
    let wd = positive(cam.working_distance_mm.unwrap_or(50.0), &f("working_distance_mm"))? * 1e-3;
    let p = match projection {
        Projection::Perspective => wd / pitch,
        Projection::Parallel => 1.0 / pitch,
    };
    let u0 = cam.u0.unwrap_or((width as f64 - 1.0) / 2.0);
    let v0 = cam.v0.unwrap_or((height as f64 - 1.0) / 2.0);
    if !u0.is_finite() || !v0.is_finite() {
        return err(&f("u0"), "principal point must be finite");
    }
    let rot = cam.rotation_deg.unwrap_or(3.0);
    let tilt = cam.tilt_deg.unwrap_or(1.0);
    if !rot.is_finite() || rot.abs() > 180.0 {
        return err(&f("rotation_deg"), "must be within ±180");
    }
    if !tilt.is_finite() || tilt.abs() > 30.0 {
        return err(&f("tilt_deg"), "must be within ±30");
    }
    let ox = cam.offset_x_um.unwrap_or(0.0) * 1e-6;
    let oy = cam.offset_y_um.unwrap_or(0.0) * 1e-6;
    // The camera looks down (z_c = -z_F), turned about its axis and tilted about its x axis.
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rot.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt.to_radians());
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
    })
}

impl LabConfig {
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
        let b = &self.believed;
        let bcam = b.camera.clone().unwrap_or_else(|| self.camera.clone());
        let bpivot = Vector3::new(
            b.pivot_x_um.unwrap_or(pivot.x * 1e6),
            b.pivot_y_um.unwrap_or(pivot.y * 1e6),
            b.pivot_z_um.unwrap_or(pivot.z * 1e6),
        ) * 1e-6;
        let bthick =
            nonneg(b.specimen_thickness_mm.unwrap_or(thickness * 1e3), "lab.believed.specimen_thickness_mm")? * 1e-3;
        let believed = geometry(&bcam, bpivot, mode, bthick, "lab.believed.camera.")?;
        if believed.camera.width != truth.camera.width || believed.camera.height != truth.camera.height {
            return err("lab.believed.camera.width", "the believed image size must equal the camera's");
        }
        let s = &self.sensor;
        let noise_sigma = nonneg(s.noise_sigma.unwrap_or(0.0), "lab.sensor.noise_sigma")?;
        let blur = nonneg(s.blur_sigma_px.unwrap_or(0.0), "lab.sensor.blur_sigma_px")?;
        if blur > 10.0 {
            return err("lab.sensor.blur_sigma_px", "must be at most 10 pixels");
        }
        let gain = nonneg(s.drift_gain.unwrap_or(0.0), "lab.sensor.drift_gain")?;
        let offset = nonneg(s.drift_offset.unwrap_or(0.0), "lab.sensor.drift_offset")?;
        let drift = if gain > 0.0 || offset > 0.0 {
            Some(Drift {
                gain_amplitude: gain,
                offset_amplitude: offset,
                period_s: real(s.drift_period_s, 10.0, r::DRIFT_PERIOD_S, "lab.sensor.drift_period_s")?,
            })
        } else {
            None
        };
        let fps = real(s.fps, 30.0, r::FPS, "lab.sensor.fps")?;
        let speed = StageSpeed {
            linear_m_s: nonneg(st.speed_mm_s.unwrap_or(0.0), "lab.stage.speed_mm_s")? * 1e-3,
            angular_rad_s: nonneg(st.angular_speed_deg_s.unwrap_or(0.0), "lab.stage.angular_speed_deg_s")?.to_radians(),
        };
        Ok(Lab {
            texture,
            texture_seed: self.texture_seed.unwrap_or(1),
            texel_m: texel,
            specimen_m: (sw, sh),
            background: nonneg(self.background.unwrap_or(60.0), "lab.background")? as f32,
            truth,
            believed,
            sensor: SensorModel { noise_sigma, blur_sigma_px: blur, drift, fps, realtime: s.realtime.unwrap_or(false) },
            sensor_seed: s.seed.unwrap_or(1),
            dust_fraction: {
                let d = nonneg(s.dust_fraction.unwrap_or(0.0), "lab.sensor.dust_fraction")?;
                if d > 0.5 {
                    return err("lab.sensor.dust_fraction", "must be at most 0.5");
                }
                d
            },
            limits: TravelLimits::table1(),
            speed,
            settle_timeout_s: real(st.settle_timeout_s, 10.0, r::SETTLE_TIMEOUT_S, "lab.stage.settle_timeout_s")?,
        })
    }
}

/// Success targets of a scenario, per axis (µm, degrees); a trial succeeds when it converged
/// and |final error| ≤ max(target, bound_factor × precision bound) on every axis.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessConfig {
    pub target: Option<PoseUmDeg>,
    pub bound_factor: Option<f64>,
}

/// A scenario file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioFile {
    pub description: Option<String>,
    pub method: Option<String>,
    /// The initial stage pose (absolute); with trials, the half-widths of the uniform draw.
    pub initial: Option<PoseUmDeg>,
    /// The desired stage pose (absolute), where I* is captured (default zero).
    pub desired: Option<PoseUmDeg>,
    pub trials: Option<usize>,
    pub seed: Option<u64>,
    pub success: SuccessConfig,
    pub lab: LabConfig,
    pub servo: ServoConfig,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub description: String,
    pub initial: Pose,
    pub desired: Pose,
    pub trials: usize,
    pub seed: u64,
    pub target: [f64; 6],
    pub success_bound_factor: f64,
    pub lab: Lab,
    pub servo: ServoSettings,
}

/// The seed-fig5 accuracy targets of issue 2: a tenth of the seed's simulated accuracy,
/// floored at the stage's resolution (µm, degrees).
pub const SEED_FIG5_TARGET: [f64; 6] = [0.046, 0.024, 0.52, 0.0012, 0.003, 0.0001];

impl ScenarioFile {
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| toml_error(text, &e))
    }

    pub fn resolve(&self, base: &Path) -> Result<Scenario, ConfigError> {
        let method = Method::parse(self.method.as_deref().unwrap_or("default"), "method")?;
        let method = self.servo.method(method, "servo.")?;
        let initial = self.initial.unwrap_or_default();
        initial.check_finite("initial")?;
        let desired = self.desired.unwrap_or_default();
        desired.check_finite("desired")?;
        let lab = self.lab.resolve(base)?;
        for (name, p) in [("initial", initial.to_pose()), ("desired", desired.to_pose())] {
            if let Err(e) = lab.limits.check(&p) {
                let axis = match &e {
                    photoservo_hw::StageError::OutOfTravel { axis, .. } => *axis,
                    _ => "x",
                };
                let i = photoservo_core::pose::AXES.iter().position(|a| *a == axis).unwrap_or(0);
                return err(&format!("{name}.{}", PoseUmDeg::FIELDS[i]), e.to_string());
            }
        }
        let trials = int(self.trials, 1, r::TRIALS, "trials")?;
        let target = self.success.target.unwrap_or(PoseUmDeg::from_array(SEED_FIG5_TARGET));
        target.check_positive("success.target")?;
        Ok(Scenario {
            description: self.description.clone().unwrap_or_default(),
            initial: initial.to_pose(),
            desired: desired.to_pose(),
            trials,
            seed: self.seed.unwrap_or(1),
            target: target.to_array(),
            success_bound_factor: nonneg(self.success.bound_factor.unwrap_or(0.0), "success.bound_factor")?,
            lab,
            servo: self.servo.resolve(method, "servo.")?,
        })
    }
}

/// A TOML error as a [`ConfigError`] naming the dotted field at the error's location.
pub fn toml_error(text: &str, e: &toml::de::Error) -> ConfigError {
    let msg = e.message().to_string();
    let Some(span) = e.span() else {
        return ConfigError { field: "file".into(), message: msg };
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count();
    let lines: Vec<&str> = text.lines().collect();
    let key = lines.get(line_no).and_then(|l| l.split_once('=')).map(|(k, _)| k.trim().to_string());
    let section = lines[..line_no.min(lines.len())].iter().rev().find_map(|l| {
        let t = l.trim();
        (t.starts_with('[') && t.ends_with(']')).then(|| t.trim_matches(|c| c == '[' || c == ']').to_string())
    });
    let field = match (section, key) {
        (Some(s), Some(k)) => format!("{s}.{k}"),
        (None, Some(k)) => k,
        (Some(s), None) => s,
        (None, None) => "file".into(),
    };
    ConfigError { field, message: format!("{msg} (line {})", line_no + 1) }
}

/// Authentication settings of the server.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthConfig {
    /// The operator's bearer token, required on every /api route but health and on /metrics
    /// (or PHOTOSERVO_TOKEN): everything, moving the hardware included.
    pub token: Option<String>,
    /// A viewer's token (or PHOTOSERVO_VIEWER_TOKEN): read-only routes, /metrics, the
    /// WebSocket stream and the halt; never a move, a capture or a run.
    pub viewer_token: Option<String>,
    /// Host names the server answers to besides the loopback's (`lab-pc.local`, or with a port,
    /// `lab-pc.local:8080`). A loopback listener answers only to 127.0.0.1, localhost and [::1]
    /// and these (against DNS rebinding); another listener, when this is set, only to these.
    pub allowed_hosts: Vec<String>,
}

/// HTTP settings of the server.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Browser origins ("https://host[:port]"), besides the server's own, allowed to call the API
    /// and open the WebSocket; only these get CORS headers (none by default).
    pub allowed_origins: Vec<String>,
}

/// Streaming settings of the server.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamConfig {
    /// Most current and error images per second on the WebSocket, each (10).
    pub image_rate_hz: Option<f64>,
}

/// Which stage the server drives.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageDevice {
    /// "sim" (the simulated hexapod, default) or "smarpod" (the SmarAct controller).
    pub kind: Option<String>,
    /// "tcp" (default) or "serial".
    pub transport: Option<String>,
    /// host:port of the controller over TCP (127.0.0.1:2000).
    pub address: Option<String>,
    /// Serial device (e.g. /dev/ttyUSB0).
    pub port: Option<String>,
    /// Serial baud rate (115200).
    pub baud: Option<u32>,
    /// Per-request timeout, ms (1000).
    pub timeout_ms: Option<u64>,
    /// Reference the stage at start-up when it is not (true). Referencing moves the stage.
    pub reference: Option<bool>,
}

/// Which camera the server reads.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraDevice {
    /// "sim" (default; renders where the stage has put the plate), "replay" or "v4l".
    pub kind: Option<String>,
    /// replay: the folder of PNG/PGM frames.
    pub folder: Option<PathBuf>,
    /// replay: start again after the last frame (true).
    #[serde(rename = "loop")]
    pub looped: Option<bool>,
    /// replay and v4l: frames per second.
    pub fps: Option<f64>,
    /// v4l: the device (/dev/video0).
    pub device: Option<String>,
    /// v4l: requested size (640 x 480) and pixel format, "yuyv" or "grey" (yuyv).
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub format: Option<String>,
    /// v4l: exposure (absolute, the driver's units: usually 100 µs); automatic when absent.
    pub exposure: Option<i64>,
    /// v4l: a grab with no frame within this many ms fails (2000); a run fails with it.
    pub timeout_ms: Option<u64>,
}

/// The server's configuration file (`photoservo serve --config FILE`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServeFile {
    /// Address to listen on (127.0.0.1:8080).
    pub listen: Option<String>,
    /// Where run records live (./data, relative to the working directory).
    pub data_dir: Option<PathBuf>,
    /// Free space the data directory must have for a run to start, MB (64).
    pub min_free_mb: Option<u64>,
    /// The stage pose at start-up (zero).
    pub initial: Option<PoseUmDeg>,
    pub auth: AuthConfig,
    pub http: HttpConfig,
    pub stream: StreamConfig,
    /// The stage to drive (the simulated one by default).
    pub stage: StageDevice,
    /// The camera to read (the simulated one by default).
    pub camera: CameraDevice,
    pub lab: LabConfig,
    /// Defaults for runs; a run's request overrides them field by field.
    pub servo: ServoConfig,
}

/// The validated server configuration.
#[derive(Clone, Debug)]
pub struct Serve {
    pub listen: std::net::SocketAddr,
    pub data_dir: PathBuf,
    pub min_free_bytes: u64,
    pub initial: Pose,
    pub token: Option<String>,
    pub viewer_token: Option<String>,
    pub allowed_origins: Vec<String>,
    pub allowed_hosts: Vec<String>,
    pub image_rate_hz: f64,
    pub stage: StageDevice,
    pub camera: CameraDevice,
    pub lab: Lab,
    pub servo: ServoConfig,
}

impl ServeFile {
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| toml_error(text, &e))
    }

    /// `base` resolves relative paths inside the file; `env_token` is PHOTOSERVO_TOKEN.
    pub fn resolve(&self, base: &Path, env_token: Option<String>) -> Result<Serve, ConfigError> {
        let listen_s = self.listen.clone().unwrap_or_else(|| "127.0.0.1:8080".into());
        let listen: std::net::SocketAddr = match listen_s.parse() {
            Ok(a) => a,
            Err(_) => {
                return err("listen", format!("{listen_s:?} is not an address like 127.0.0.1:8080"));
            }
        };
        let token = env_token.filter(|t| !t.is_empty()).or_else(|| self.auth.token.clone().filter(|t| !t.is_empty()));
        if let Some(t) = &token {
            if t.len() < 16 {
                return err("auth.token", "must be at least 16 characters");
            }
        }
        let viewer_token = self.auth.viewer_token.clone().filter(|t| !t.is_empty());
        if let Some(v) = &viewer_token {
            if v.len() < 16 {
                return err("auth.viewer_token", "must be at least 16 characters");
            }
            match &token {
                None => {
                    return err("auth.viewer_token", "a viewer token needs an operator token (auth.token) too");
                }
                Some(t) if t == v => return err("auth.viewer_token", "must differ from the operator's token"),
                Some(_) => {}
            }
        }
        for (i, o) in self.http.allowed_origins.iter().enumerate() {
            let rest = o.strip_prefix("https://").or_else(|| o.strip_prefix("http://"));
            if !rest.is_some_and(|r| !r.is_empty() && !r.contains('/')) {
                return err(
                    &format!("http.allowed_origins[{i}]"),
                    format!("{o:?} is not an origin like https://lab.example or http://10.0.0.5:8080"),
                );
            }
        }
        for (i, h) in self.auth.allowed_hosts.iter().enumerate() {
            let ok = !h.is_empty()
                && !h.contains("://")
                && !h.contains('/')
                && h.bytes().all(|b| b.is_ascii_alphanumeric() || b"-.:[]_".contains(&b));
            if !ok {
                return err(
                    &format!("auth.allowed_hosts[{i}]"),
                    format!("{h:?} is not a host name like lab-pc.local or lab-pc.local:8080"),
                );
            }
        }
        if !listen.ip().is_loopback() && token.is_none() {
            return err(
                "listen",
                format!(
                    "{listen} is reachable beyond this machine and no auth.token (or PHOTOSERVO_TOKEN) is set: \
                     anyone could move the stage. Set a token, or listen on 127.0.0.1."
                ),
            );
        }
        let rate = real(self.stream.image_rate_hz, 10.0, r::IMAGE_RATE_HZ, "stream.image_rate_hz")?;
        for (v, field) in [(self.stage.timeout_ms, "stage.timeout_ms"), (self.camera.timeout_ms, "camera.timeout_ms")] {
            if let Some(ms) = v {
                r::DEVICE_TIMEOUT_MS.check_int(ms, field)?;
            }
        }
        if let Some(fps) = self.camera.fps {
            r::FPS.check(fps, "camera.fps")?;
        }
        if let Some(mb) = self.min_free_mb {
            r::MIN_FREE_MB.check_int(mb, "min_free_mb")?;
        }
        let initial = self.initial.unwrap_or_default();
        initial.check_finite("initial")?;
        let lab = self.lab.resolve(base)?;
        if let Err(e) = lab.limits.check(&initial.to_pose()) {
            return err("initial", e.to_string());
        }
        match self.stage.kind.as_deref().unwrap_or("sim") {
            "sim" | "smarpod" => {}
            k => return err("stage.kind", format!("unknown stage {k:?} (sim or smarpod)")),
        }
        match self.stage.transport.as_deref().unwrap_or("tcp") {
            "tcp" | "serial" => {}
            t => return err("stage.transport", format!("unknown transport {t:?} (tcp or serial)")),
        }
        if self.stage.kind.as_deref() == Some("smarpod")
            && self.stage.transport.as_deref() == Some("serial")
            && self.stage.port.is_none()
        {
            return err("stage.port", "a serial SmarPod needs its port (e.g. /dev/ttyUSB0)");
        }
        match self.camera.kind.as_deref().unwrap_or("sim") {
            "sim" | "v4l" => {}
            "replay" if self.camera.folder.is_some() => {}
            "replay" => return err("camera.folder", "a replay camera needs the folder of its frames"),
            k => return err("camera.kind", format!("unknown camera {k:?} (sim, replay or v4l)")),
        }
        // Validate the run defaults now, so that a bad file fails at start-up.
        self.servo.resolve(self.servo.method(Method::Default, "servo.")?, "servo.")?;
        Ok(Serve {
            listen,
            data_dir: self.data_dir.clone().unwrap_or_else(|| PathBuf::from("data")),
            min_free_bytes: self.min_free_mb.unwrap_or(64).saturating_mul(1_000_000),
            initial: initial.to_pose(),
            token,
            viewer_token,
            allowed_origins: self.http.allowed_origins.clone(),
            allowed_hosts: self.auth.allowed_hosts.clone(),
            image_rate_hz: rate,
            stage: self.stage.clone(),
            camera: self.camera.clone().resolve_paths(base),
            lab,
            servo: self.servo.clone(),
        })
    }
}

impl CameraDevice {
    fn resolve_paths(mut self, base: &Path) -> Self {
        if let Some(f) = &self.folder {
            if f.is_relative() {
                self.folder = Some(base.join(f));
            }
        }
        self
    }
}
