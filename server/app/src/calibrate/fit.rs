//! The calibration's model and its fit: θ (in [`super::FIELDS`]' order, the config's units) to a
//! believed geometry, the image motion it predicts for a move, the misfit to the measured
//! motions, Levenberg-Marquardt over it, and the start read off the data.

use super::{CalibrationError, Nominal};
use crate::config::lab::{CameraConfig, geometry};
use nalgebra::{DMatrix, DVector, Matrix3};
use photoservo_core::Pose;
use photoservo_core::register::apply;
use photoservo_core::servo::Geometry;

pub(super) fn camera_with(nominal: &CameraConfig, t: &[f64; 8]) -> CameraConfig {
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

pub(super) fn model_geometry(n: &Nominal, t: &[f64; 8]) -> Option<Geometry> {
    if !(t[2] > 0.0 && t[3] > 0.0 && t[6] >= 0.0) {
        return None;
    }
    geometry(&camera_with(&n.camera, t), n.pivot, n.mode, t[6] * 1e-3, "").ok()
}

/// The image motion the model predicts for the stage going from q0 to q, in pixels.
pub(super) fn model_motion(g: &Geometry, q0: &Pose, q: &Pose) -> Option<Matrix3<f64>> {
    let h0 = g.camera.image_from_plane(&g.camera_from_specimen(q0));
    let h = g.camera.image_from_plane(&g.camera_from_specimen(q));
    Some(h * h0.try_inverse()?)
}

/// Σ a_i b_i.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The measured motions and the grid they are compared on.
pub(super) struct Data {
    pub(super) q0: Pose,
    pub(super) moves: Vec<(Pose, Matrix3<f64>)>,
    pub(super) grid: Vec<(f64, f64)>,
}

impl Data {
    /// Residuals (pixels) of the moves kept by `keep`, or None where the model breaks down.
    pub(super) fn residuals(&self, n: &Nominal, t: &[f64; 8], keep: &dyn Fn(usize) -> bool) -> Option<Vec<f64>> {
        let g = model_geometry(n, t)?;
        let mut r = Vec::with_capacity(self.moves.len() * self.grid.len() * 2);
        for (k, (q, h)) in self.moves.iter().enumerate() {
            if !keep(k) {
                continue;
            }
            let m = model_motion(&g, &self.q0, q)?;
            for &(u, v) in &self.grid {
                let (a, b) = (apply(h, u, v), apply(&m, u, v));
                r.push(a.0 - b.0);
                r.push(a.1 - b.1);
            }
        }
        r.iter().all(|v| v.is_finite()).then_some(r)
    }
}

/// Levenberg-Marquardt over the free parameters (`free[i]`), numeric Jacobian.
pub(super) fn solve(
    data: &Data,
    n: &Nominal,
    start: [f64; 8],
    free: &[bool; 8],
    keep: &dyn Fn(usize) -> bool,
) -> Option<[f64; 8]> {
    let steps = [1e-3, 1e-3, 1e-4, 1e-2, 0.1, 0.1, 1e-3, 1e-2];
    let idx: Vec<usize> = (0..8).filter(|&i| free[i]).collect();
    let mut t = start;
    let mut r = data.residuals(n, &t, keep)?;
    let mut cost = dot(&r, &r);
    let mut lambda = 1e-3;
    for _ in 0..200 {
        // The Jacobian's columns, one per free parameter.
        let mut j: Vec<Vec<f64>> = Vec::with_capacity(idx.len());
        for &i in &idx {
            let (mut tp, mut tm) = (t, t);
            tp[i] += steps[i];
            tm[i] -= steps[i];
            // Central differences; one-sided at the edge of the model's domain (a valid
            // geometry: positive pitch and distance, tilt within ±30°).
            let (rp, rm) = (data.residuals(n, &tp, keep), data.residuals(n, &tm, keep));
            let (hi, lo, h) = match (rp, rm) {
                (Some(p), Some(m)) => (p, m, 2.0 * steps[i]),
                (Some(p), None) => (p, r.clone(), steps[i]),
                (None, Some(m)) => (r.clone(), m, steps[i]),
                (None, None) => return None,
            };
            j.push(hi.iter().zip(&lo).map(|(a, b)| (a - b) / h).collect());
        }
        let jtj = DMatrix::from_fn(idx.len(), idx.len(), |a, b| dot(&j[a], &j[b]));
        let jtr = DVector::from_fn(idx.len(), |a, _| dot(&j[a], &r));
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
                let cn = dot(&rn, &rn);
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
pub(super) fn initial_guess(data: &Data, n: &Nominal, names: &[String]) -> Result<[f64; 8], CalibrationError> {
    use crate::config::lab::camera_defaults as d;
    let wd = n.camera.working_distance_mm.unwrap_or(d::WORKING_DISTANCE_MM);
    let thickness = n.thickness_m * 1e3;
    let base = [0.0, 0.0, n.camera.pixel_um.unwrap_or(d::PIXEL_UM), wd, 0.0, 0.0, thickness, 0.0];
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
            let (u, v) = apply(&h, cu, cv);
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

/// An angle in (−180°, 180°].
pub(super) fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// One spelling of a geometry: a tilt of −t towards d is a tilt of t towards d + 180°; angles
/// within (−180°, 180°].
pub(super) fn canonical(mut t: [f64; 8]) -> [f64; 8] {
    if t[1] < 0.0 {
        t[1] = -t[1];
        t[7] += 180.0;
    }
    t[0] = wrap_deg(t[0]);
    t[7] = wrap_deg(t[7]);
    t
}

/// `t` spelled like `near` (angles unwrapped to within 180° of it), for the jackknife's spread.
pub(super) fn canonical_near(t: [f64; 8], near: &[f64; 8]) -> [f64; 8] {
    let mut t = canonical(t);
    for i in [0, 7] {
        t[i] = near[i] + wrap_deg(t[i] - near[i]);
    }
    t
}
