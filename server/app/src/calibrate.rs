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

pub use crate::config::calibration::Plan;
use crate::config::lab::{CameraConfig, geometry};
use crate::servo_loop::{Processing, Processor};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use photoservo_core::register::{self, Registration};
use photoservo_core::servo::Geometry;
use photoservo_core::{PivotMode, Pose};
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use serde_json::{Value, json};

/// What is known before calibrating: the camera's size, projection and principal point (and a
/// nominal working distance and thickness to start from), and the stage's pivot.
#[derive(Clone, Debug)]
pub struct Nominal {
    pub camera: CameraConfig,
    pub pivot: Vector3<f64>,
    pub mode: PivotMode,
    pub thickness_m: f64,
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
pub const FIELDS: [&str; 7] = [
    "rotation_deg",
    "tilt_deg",
    "pixel_um",
    "working_distance_mm",
    "offset_x_um",
    "offset_y_um",
    "specimen_thickness_mm",
];

/// A residual above this (pixels) is reported as a warning: the model does not fit.
pub const RESIDUAL_WARNING_PX: f64 = 0.1;

fn camera_with(nominal: &CameraConfig, t: &[f64; 8]) -> CameraConfig {
    CameraConfig {
        rotation_deg: Some(t[0]),
        tilt_deg: Some(t[1]),
        tilt_direction_deg: Some(t[7]),
        pixel_um: Some(t[2]),
        working_distance_mm: Some(t[3]),
        offset_x_um: Some(t[4]),
        offset_y_um: Some(t[5]),
        ..nominal.clone()
    }
}

fn model_geometry(n: &Nominal, t: &[f64; 8]) -> Option<Geometry> {
    if !(t[2] > 0.0 && t[3] > 0.0 && t[6] >= 0.0) {
        return None;
    }
    geometry(&camera_with(&n.camera, t), n.pivot, n.mode, t[6] * 1e-3, "").ok()
}

/// The image motion the model predicts for the stage going from q0 to q, in pixels.
fn model_motion(g: &Geometry, q0: &Pose, q: &Pose) -> Option<Matrix3<f64>> {
    let h0 = g.camera.image_from_plane(&g.camera_from_specimen(q0));
    let h = g.camera.image_from_plane(&g.camera_from_specimen(q));
    Some(h * h0.try_inverse()?)
}

fn map(h: &Matrix3<f64>, u: f64, v: f64) -> (f64, f64) {
    let p = h * Vector3::new(u, v, 1.0);
    (p.x / p.z, p.y / p.z)
}

/// The measured motions and the grid they are compared on.
struct Data {
    q0: Pose,
    moves: Vec<(Pose, Matrix3<f64>)>,
    grid: Vec<(f64, f64)>,
}

impl Data {
    /// Residuals (pixels) of the moves kept by `keep`, or None where the model breaks down.
    fn residuals(&self, n: &Nominal, t: &[f64; 8], keep: &dyn Fn(usize) -> bool) -> Option<Vec<f64>> {
        let g = model_geometry(n, t)?;
        let mut r = Vec::with_capacity(self.moves.len() * self.grid.len() * 2);
        for (k, (q, h)) in self.moves.iter().enumerate() {
            if !keep(k) {
                continue;
            }
            let m = model_motion(&g, &self.q0, q)?;
            for &(u, v) in &self.grid {
                let (a, b) = (map(h, u, v), map(&m, u, v));
                r.push(a.0 - b.0);
                r.push(a.1 - b.1);
            }
        }
        r.iter().all(|v| v.is_finite()).then_some(r)
    }
}

/// Levenberg-Marquardt over the free parameters (`free[i]`), numeric Jacobian.
fn fit(data: &Data, n: &Nominal, start: [f64; 8], free: &[bool; 8], keep: &dyn Fn(usize) -> bool) -> Option<[f64; 8]> {
    let steps = [1e-3, 1e-3, 1e-4, 1e-2, 0.1, 0.1, 1e-3, 1e-2];
    let idx: Vec<usize> = (0..8).filter(|&i| free[i]).collect();
    let mut t = start;
    let mut r = DVector::from_vec(data.residuals(n, &t, keep)?);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..200 {
        let mut j = DMatrix::zeros(r.len(), idx.len());
        for (c, &i) in idx.iter().enumerate() {
            let (mut tp, mut tm) = (t, t);
            tp[i] += steps[i];
            tm[i] -= steps[i];
            // Central differences; one-sided at the edge of the model's domain (a valid
            // geometry: positive pitch and distance, tilt within ±30°).
            let (rp, rm) = (data.residuals(n, &tp, keep), data.residuals(n, &tm, keep));
            let (hi, lo, h) = match (rp, rm) {
                (Some(p), Some(m)) => (p, m, 2.0 * steps[i]),
                (Some(p), None) => (p, r.as_slice().to_vec(), steps[i]),
                (None, Some(m)) => (r.as_slice().to_vec(), m, steps[i]),
                (None, None) => return None,
            };
            for row in 0..r.len() {
                j[(row, c)] = (hi[row] - lo[row]) / h;
            }
        }
        let jtj = j.transpose() * &j;
        let jtr = j.transpose() * &r;
        // Marquardt's scaling, floored relative to the largest curvature so that a direction
        // the data do not see (a column near zero) is damped instead of left free.
        let floor = 1e-9 * (0..idx.len()).map(|d| jtj[(d, d)]).fold(0.0, f64::max).max(1e-300);
        let mut improved = false;
        for _ in 0..20 {
            let mut a = jtj.clone();
            for d in 0..idx.len() {
                a[(d, d)] += lambda * jtj[(d, d)].max(floor);
            }
            let Some(delta) = a.cholesky().map(|c| c.solve(&(-&jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let mut tn = t;
            for (c, &i) in idx.iter().enumerate() {
                tn[i] += delta[c];
            }
            if let Some(rn) = data.residuals(n, &tn, keep) {
                let rn = DVector::from_vec(rn);
                let cn = rn.norm_squared();
                if cn < cost {
                    let small = idx.iter().enumerate().all(|(c, &i)| delta[c].abs() < 1e-3 * steps[i]);
                    (t, r, cost) = (tn, rn, cn);
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    if small {
                        return Some(t);
                    }
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            return Some(t);
        }
    }
    Some(t)
}

/// The start of the fit, read off the x and y moves' image motions: the rotation from the
/// direction of the image of +x against the model's at rotation 0, the pitch from its length.
fn initial_guess(data: &Data, n: &Nominal, names: &[String]) -> Result<[f64; 8], CalibrationError> {
    let wd = n.camera.working_distance_mm.unwrap_or(50.0);
    let thickness = n.thickness_m * 1e3;
    let base = [0.0, 0.0, n.camera.pixel_um.unwrap_or(20.0), wd, 0.0, 0.0, thickness, 0.0];
    let g0 = model_geometry(n, &base).ok_or_else(|| CalibrationError::Fit("the nominal camera is invalid".into()))?;
    let (cu, cv) = ((n.camera_width() as f64 - 1.0) / 2.0, (n.camera_height() as f64 - 1.0) / 2.0);
    let motion = |name: &str, model: bool| -> Option<(f64, f64)> {
        let (pp, pm) = (
            names.iter().position(|s| s == &format!("+{name}"))?,
            names.iter().position(|s| s == &format!("-{name}"))?,
        );
        let f = |k: usize| {
            let (q, h) = &data.moves[k];
            let h = if model { model_motion(&g0, &data.q0, q).unwrap_or(*h) } else { *h };
            let (u, v) = map(&h, cu, cv);
            (u - cu, v - cv)
        };
        let (a, b) = (f(pp), f(pm));
        Some(((a.0 - b.0) / 2.0, (a.1 - b.1) / 2.0))
    };
    let (Some(mx), Some(my), Some(ex), Some(ey)) =
        (motion("x", false), motion("y", false), motion("x", true), motion("y", true))
    else {
        return Err(CalibrationError::Fit("the plan needs the x and y moves".into()));
    };
    // Handedness: the image of +y relative to the image of +x, measured and modelled.
    let cross = |a: (f64, f64), b: (f64, f64)| a.0 * b.1 - a.1 * b.0;
    if cross(mx, my).signum() != cross(ex, ey).signum() {
        return Err(CalibrationError::Mirrored);
    }
    let rot = (mx.1.atan2(mx.0) - ex.1.atan2(ex.0)).to_degrees();
    let rot = (rot + 540.0).rem_euclid(360.0) - 180.0;
    let (lm, le) = (mx.0.hypot(mx.1), ex.0.hypot(ex.1));
    if lm < 1e-3 {
        return Err(CalibrationError::Fit("the x move did not move the image".into()));
    }
    let mut t = base;
    t[0] = rot;
    t[2] = base[2] * le / lm;
    Ok(t)
}

impl Nominal {
    fn camera_width(&self) -> usize {
        self.camera.width.unwrap_or(512)
    }
    fn camera_height(&self) -> usize {
        self.camera.height.unwrap_or(512)
    }
}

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

/// Calibrates (see the module doc): the stage starts and ends at its current pose; `halted` is
/// polled between moves.
pub fn calibrate(
    stage: &mut dyn Stage,
    camera: &mut dyn Camera,
    nominal: &Nominal,
    plan: &Plan,
    halted: &mut dyn FnMut() -> bool,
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
    let mut images = Vec::with_capacity(planned.len());
    let result = (|| {
        for (name, q) in &planned {
            if halted() {
                return Err(CalibrationError::Halted);
            }
            stage.move_to(q)?;
            stage.wait_settled(plan.settle)?;
            let reported = stage.pose()?;
            images.push((name.clone(), reported, proc.acquire(camera, plan.frames)?.clone()));
        }
        Ok(())
    })();
    // Back to the start whatever happened, then judge.
    let back = stage.move_to(&q0).and_then(|()| stage.wait_settled(plan.settle));
    result?;
    back?;
    let last = proc.acquire(camera, plan.frames)?.clone();
    let drift = registration(&first, &last, "return")?;
    let hd = drift.pixel_h(w, h);
    let drift_px = grid(w, h)
        .iter()
        .map(|&(u, v)| {
            let (a, b) = map(&hd, u, v);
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
    let stage_one = fit(&data, nominal, start, &without_direction, &all).ok_or_else(broke)?;
    let t = fit(&data, nominal, stage_one, &free, &all).ok_or_else(broke)?;
    let t = canonical(t);
    // Jackknife over the moves.
    let m = data.moves.len();
    let mut leave: Vec<[f64; 8]> = Vec::with_capacity(m);
    for k in 0..m {
        let keep = move |j: usize| j != k;
        if let Some(tk) = fit(&data, nominal, t, &free, &keep) {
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
            let (u, v) = map(hk, cu, cv);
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
        geometry,
        start_image: first,
        end_image: last,
    })
}

/// An angle in (−180°, 180°].
fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// One spelling of a geometry: a tilt of −t towards d is a tilt of t towards d + 180°; angles
/// within (−180°, 180°].
fn canonical(mut t: [f64; 8]) -> [f64; 8] {
    if t[1] < 0.0 {
        t[1] = -t[1];
        t[7] += 180.0;
    }
    t[0] = wrap_deg(t[0]);
    t[7] = wrap_deg(t[7]);
    t
}

/// `t` spelled like `near` (angles unwrapped to within 180° of it), for the jackknife's spread.
fn canonical_near(t: [f64; 8], near: &[f64; 8]) -> [f64; 8] {
    let mut t = canonical(t);
    for i in [0, 7] {
        t[i] = near[i] + wrap_deg(t[i] - near[i]);
    }
    t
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
        let c = &self.camera;
        let unobservable = c.projection.as_deref() == Some("parallel");
        let wd = if unobservable { Value::Null } else { json!(c.working_distance_mm) };
        let mut unc = serde_json::Map::new();
        for (i, f) in FIELDS.iter().enumerate() {
            unc.insert((*f).into(), self.uncertainty[i].map_or(Value::Null, |v| json!(v)));
        }
        json!({
            "camera": {
                "rotation_deg": c.rotation_deg, "tilt_deg": c.tilt_deg, "tilt_direction_deg": c.tilt_direction_deg,
                "pixel_um": c.pixel_um,
                "working_distance_mm": wd, "offset_x_um": c.offset_x_um, "offset_y_um": c.offset_y_um,
            },
            "stage": { "specimen_thickness_mm": self.specimen_thickness_m * 1e3 },
            "uncertainty": Value::Object(unc),
            "residual_px": self.residual_px,
            "warnings": self.warnings,
            "moves": self.moves.iter().map(|m| json!({
                "move": m.name, "pose": crate::config::PoseUmDeg::from_array(m.pose.to_um_deg()),
                "motion_px": [m.motion_px.0, m.motion_px.1], "residual_px": m.residual_px,
            })).collect::<Vec<_>>(),
        })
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
