//! Calibration of the bench from the specimen itself, without a pattern or a hand-eye procedure:
//! known stage moves around the current pose, the image motion of each measured by dense
//! registration ([`photoservo_core::register`], which knows nothing of the bench), and the
//! projection model fitted to those motions.
//!
//! 1. **Plan**: each axis both ways by the calibration box (±50 µm, ±0.3° by default) around
//!    the start pose q0; every pose is checked against the travel before the stage moves.
//! 2. **Acquire**: the averaged image at q0, at each move, and at q0 again at the end; the
//!    stage goes back to q0 whatever happens (halt, error). A view without texture ends before
//!    any move; a specimen that moved (the two q0 images more than 0.2 px apart) ends with an
//!    error naming it.
//! 3. **Measure**: the homography H_k from the q0 image to each move's image.
//! 4. **Fit**: θ = (rotation, tilt and its direction, pixel pitch, working distance, where the
//!    optical axis meets the specimen x, y, specimen thickness above the pivot) minimising
//!    Σ_k Σ_p |H_k(p) − Ĥ_k(θ)(p)|² over a 7 x 7 grid of image points, with
//!    Ĥ_k(θ) = image_from_plane(q_k) · image_from_plane(q0)⁻¹ the model's image motion (eq. 5-7
//!    through the eye-to-hand geometry of eq. 4; exact for a planar specimen), by
//!    Levenberg-Marquardt from a start read off the data: the rotation and the pitch from the
//!    x move's image motion. Under parallel projection the working distance moves nothing in
//!    the image and is not fitted (reported null).
//! 5. **Uncertainty**: jackknife over the moves (a refit without each move in turn), which keeps
//!    the correlation of one move's grid points and any misfit of the model, as a formal
//!    covariance of the grid residuals would not.
//!
//! Here: the plan, the acquisition and the errors; the model and its fit in [`fit`]; the
//! result in the config's words (JSON, TOML) in `report`.

mod fit;
mod report;
pub use report::{CalibrationReport, CameraGeometry, GeometryReport, MoveReport, StageGeometry, Uncertainty};

use fit::{Data, camera_with, canonical, canonical_near, initial_guess, model_geometry};

pub use crate::config::calibration::Plan;
use crate::config::lab::CameraConfig;
use crate::servo_loop::{Processing, Processor};
use nalgebra::Vector3;
use photoservo_core::register::{self, Registration};
use photoservo_core::servo::Geometry;
use photoservo_core::{PivotMode, Pose};
use photoservo_hw::{Camera, CameraError, Stage, StageError};

/// What is known before calibrating: the camera's size, projection and principal point (and a
/// nominal working distance and thickness to start from), and the stage's pivot.
#[derive(Clone, Debug)]
pub struct Nominal {
    pub camera: CameraConfig,
    pub pivot: Vector3<f64>,
    pub mode: PivotMode,
    pub thickness_m: f64,
    /// Kept as they are in the calibrated geometry (calibration does not see them).
    pub optics: photoservo_core::defocus::BelievedOptics,
}

impl Nominal {
    /// What a lab believes before calibrating: its believed camera as written, pivot and
    /// thickness.
    pub fn believed(lab: &crate::config::Lab) -> Self {
        let b = &lab.believed;
        Nominal {
            camera: lab.believed_camera.clone(),
            pivot: b.eye.pivot,
            mode: b.eye.pivot_mode,
            thickness_m: b.plate_from_specimen.translation.vector.z,
            optics: b.optics,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("featureless view: {0}; put a textured part of the specimen in view")]
    Featureless(String),
    #[error(
        "the specimen moved during calibration: the images at the start pose before and after the moves are {0:.2} px apart"
    )]
    Moved(f64),
    #[error(
        "the calibration move {0} leaves the travel ({1}): make the calibration box smaller or start further inside"
    )]
    Travel(String, StageError),
    #[error("halted")]
    Halted,
    #[error("stage: {0}")]
    Stage(#[from] StageError),
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
    #[error("the image of the {0} move could not be registered to the start image")]
    Registration(String),
    #[error(
        "the view is mirrored relative to the stage (the image of +y is on the wrong side of the image of +x): a mirror in the optical path is not modelled"
    )]
    Mirrored,
    #[error("the fit failed: {0}")]
    Fit(String),
    /// The flat field measured after the fit ([`crate::flat`]), when asked.
    #[error("{0}")]
    Flat(crate::flat::FlatError),
}

/// The flat field's errors as the calibration's: its halts and device errors as the
/// calibration's own (handled alike), the rest as `Flat`.
impl From<crate::flat::FlatError> for CalibrationError {
    fn from(e: crate::flat::FlatError) -> Self {
        use crate::flat::FlatError as F;
        match e {
            F::Halted => CalibrationError::Halted,
            F::Stage(e) => CalibrationError::Stage(e),
            F::Camera(e) => CalibrationError::Camera(e),
            e => CalibrationError::Flat(e),
        }
    }
}

/// The result, in the config's fields and units.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The believed camera: the fitted fields and the nominal size, projection, principal point.
    pub camera: CameraConfig,
    pub specimen_thickness_m: f64,
    /// Standard uncertainties of θ (config units; the working distance None when unobservable).
    pub uncertainty: [Option<f64>; 8],
    /// RMS over moves and grid points of |H_k(p) − Ĥ_k(θ)(p)|, pixels.
    pub residual_px: f64,
    pub moves: Vec<MoveRecord>,
    pub warnings: Vec<String>,
    /// The believed geometry built from the result.
    pub geometry: Geometry,
    /// The averaged images at the start pose before and after the moves.
    pub start_image: photoservo_core::ImageF32,
    pub end_image: photoservo_core::ImageF32,
}

/// One calibration move.
#[derive(Clone, Debug)]
pub struct MoveRecord {
    pub name: String,
    /// Where the stage reported it was, and the image motion of the image centre, pixels.
    pub pose: Pose,
    pub motion_px: (f64, f64),
    /// RMS misfit of this move's grid points, pixels.
    pub residual_px: f64,
}

/// θ's names in the config and their order.
pub const FIELDS: [&str; 8] = [
    "rotation_deg",
    "tilt_deg",
    "pixel_um",
    "working_distance_mm",
    "offset_x_um",
    "offset_y_um",
    "specimen_thickness_mm",
    "tilt_direction_deg",
];

/// A residual above this (pixels) is reported as a warning: the model does not fit.
pub const RESIDUAL_WARNING_PX: f64 = 0.1;

/// The moves of `plan` around `q0`: each axis plus and minus.
pub fn moves(plan: &Plan, q0: &Pose) -> Vec<(String, Pose)> {
    let names = ["x", "y", "z", "rx", "ry", "rz"];
    let mut out = Vec::new();
    for (i, name) in names.iter().enumerate() {
        for sign in [1.0, -1.0] {
            let mut a = q0.to_array();
            a[i] += sign * if i < 3 { plan.box_m } else { plan.box_rad };
            out.push((format!("{}{name}", if sign > 0.0 { "+" } else { "-" }), Pose::from_array(a)));
        }
    }
    out
}

/// Registers and checks one pair.
fn registration(
    a: &photoservo_core::ImageF32,
    b: &photoservo_core::ImageF32,
    name: &str,
) -> Result<Registration, CalibrationError> {
    let r = register::register(a, b, 16, 4).ok_or_else(|| CalibrationError::Registration(name.into()))?;
    if r.conditioning < 1e-9 {
        return Err(CalibrationError::Registration(name.into()));
    }
    Ok(r)
}

/// RMS of the image gradient, grey levels per pixel: a featureless view has almost none.
fn gradient_rms(img: &photoservo_core::ImageF32) -> f64 {
    let (w, h) = (img.width, img.height);
    let mut s = 0.0;
    let mut n = 0usize;
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let gx = (img.get(u + 1, v) - img.get(u - 1, v)) as f64 / 2.0;
            let gy = (img.get(u, v + 1) - img.get(u, v - 1)) as f64 / 2.0;
            s += gx * gx + gy * gy;
            n += 1;
        }
    }
    (s / n.max(1) as f64).sqrt()
}

/// Calibrates (see the module doc): the stage starts and ends at its current pose. `step` is
/// called before each planned move with (moves done, moves planned), and once more with both
/// equal before the return to the start: its `true` halts the calibration there.
pub fn calibrate(
    stage: &mut dyn Stage,
    camera: &mut dyn Camera,
    nominal: &Nominal,
    plan: &Plan,
    step: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<Calibration, CalibrationError> {
    let q0 = stage.pose()?;
    let planned = moves(plan, &q0);
    let limits = stage.limits();
    for (name, q) in &planned {
        limits.check(q).map_err(|e| CalibrationError::Travel(name.clone(), e))?;
    }
    let (w, h) = camera.size();
    let mut proc = Processor::new(w, h, Processing { median_window: None, gaussian_sigma: None });
    let first = proc.acquire(camera, plan.frames)?.clone();
    // Texture: the noise of the averaged image alone gives about σ/√n per pixel of gradient.
    let g = gradient_rms(&first);
    if g < 1.0 {
        return Err(CalibrationError::Featureless(format!("the image gradient is {g:.2} grey levels per pixel (RMS)")));
    }
    let poses: Vec<Pose> = planned.iter().map(|(_, q)| *q).collect();
    let visited = crate::servo_loop::tour::visit(stage, camera, &poses, plan.frames, plan.settle, step, || {
        CalibrationError::Halted
    })?;
    let images: Vec<(String, Pose, photoservo_core::ImageF32)> =
        planned.iter().zip(visited).map(|((name, _), (q, img))| (name.clone(), q, img)).collect();
    let last = proc.acquire_after(camera, plan.frames, std::time::Instant::now())?.0.clone();
    let drift = registration(&first, &last, "return")?;
    let hd = drift.pixel_h(w, h);
    let drift_px = grid(w, h)
        .iter()
        .map(|&(u, v)| {
            let (a, b) = register::apply(&hd, u, v);
            (a - u).hypot(b - v)
        })
        .fold(0.0f64, f64::max);
    if drift_px > 0.2 {
        return Err(CalibrationError::Moved(drift_px));
    }
    let mut measured = Vec::with_capacity(images.len());
    for (name, q, img) in &images {
        let r = registration(&first, img, name)?;
        measured.push((*q, r.pixel_h(w, h)));
    }
    let names: Vec<String> = images.iter().map(|(n, _, _)| n.clone()).collect();
    let data = Data { q0, moves: measured, grid: grid(w, h) };
    let parallel = nominal.camera.projection.as_deref() == Some("parallel");
    let mut free = [true; 8];
    free[3] = !parallel;
    let start = initial_guess(&data, nominal, &names)?;
    let all = |_: usize| true;
    // The tilt's direction means nothing until there is a tilt: fit without it first, then
    // with it from there.
    let mut without_direction = free;
    without_direction[7] = false;
    let broke = || CalibrationError::Fit("the model broke down".into());
    let stage_one = fit::solve(&data, nominal, start, &without_direction, &all).ok_or_else(broke)?;
    let t = fit::solve(&data, nominal, stage_one, &free, &all).ok_or_else(broke)?;
    let t = canonical(t);
    // Jackknife over the moves.
    let m = data.moves.len();
    let mut leave: Vec<[f64; 8]> = Vec::with_capacity(m);
    for k in 0..m {
        let keep = move |j: usize| j != k;
        if let Some(tk) = fit::solve(&data, nominal, t, &free, &keep) {
            leave.push(canonical_near(tk, &t));
        }
    }
    let mut uncertainty = [None; 8];
    if leave.len() == m {
        for i in 0..8 {
            if !free[i] {
                continue;
            }
            let mean = leave.iter().map(|v| v[i]).sum::<f64>() / m as f64;
            let var = leave.iter().map(|v| (v[i] - mean).powi(2)).sum::<f64>() * (m as f64 - 1.0) / m as f64;
            uncertainty[i] = Some(var.sqrt());
        }
    }
    let r = data.residuals(nominal, &t, &all).ok_or_else(|| CalibrationError::Fit("the model broke down".into()))?;
    let residual_px = (r.iter().map(|v| v * v).sum::<f64>() / (r.len() / 2).max(1) as f64).sqrt();
    let per = data.grid.len() * 2;
    let geometry = model_geometry(nominal, &t).ok_or_else(|| CalibrationError::Fit("the result is invalid".into()))?;
    let moves = names
        .iter()
        .zip(&data.moves)
        .enumerate()
        .map(|(k, (name, (q, hk)))| {
            let (cu, cv) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
            let (u, v) = register::apply(hk, cu, cv);
            let rk = &r[k * per..(k + 1) * per];
            MoveRecord {
                name: name.clone(),
                pose: *q,
                motion_px: (u - cu, v - cv),
                residual_px: (rk.iter().map(|v| v * v).sum::<f64>() / (per / 2) as f64).sqrt(),
            }
        })
        .collect();
    let mut warnings = Vec::new();
    if residual_px > RESIDUAL_WARNING_PX {
        warnings.push(format!(
            "the residual is {residual_px:.3} px (above {RESIDUAL_WARNING_PX} px): the model does not fit the motions \
             (lens distortion, a specimen that is not flat, a camera that is not rigid?)"
        ));
    }
    let mut camera = camera_with(&nominal.camera, &t);
    if parallel {
        camera.working_distance_mm = nominal.camera.working_distance_mm;
    }
    Ok(Calibration {
        camera,
        specimen_thickness_m: t[6] * 1e-3,
        uncertainty,
        residual_px,
        moves,
        warnings,
        geometry: Geometry { optics: nominal.optics, ..geometry },
        start_image: first,
        end_image: last,
    })
}

/// The 7 x 7 grid of image points the motions are compared on (inside a 1/8 margin).
fn grid(w: usize, h: usize) -> Vec<(f64, f64)> {
    let mut g = Vec::with_capacity(49);
    for j in 0..7 {
        for i in 0..7 {
            g.push((w as f64 * (0.125 + 0.75 * i as f64 / 6.0), h as f64 * (0.125 + 0.75 * j as f64 / 6.0)));
        }
    }
    g
}
