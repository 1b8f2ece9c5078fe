//! The optics' flat field measured from the specimen itself (issue 28): vignetting stays in the
//! image while the specimen moves, so images of the specimen at a few stage translations tell
//! the two apart ([`photoservo_core::flat_field`]).
//!
//! 1. **Plan**: a 3 × 3 grid of stage translations about the current pose q0, `step_px` image
//!    pixels apart (1/12 of the image width by default), the stage translation for that image
//!    motion read off the believed geometry at q0; every pose is checked against the travel
//!    before the stage moves.
//!    The centre comes first: the others are aligned to it.
//! 2. **Acquire**: the averaged image (`frames` frames, exposed after the stage settled) at each
//!    grid pose; the stage goes back to q0 whatever happens (halt, error).
//! 3. **Measure**: each image aligned to the first from where the believed geometry puts the
//!    move's image motion (a translation refined, within half a grid step), and the log
//!    differences of the pixels that see the same specimen point fitted by ln F's polynomial
//!    ([`photoservo_core::flat_field::measure`]).
//!
//! The servo then takes the gradient of what moves, ∇I − I ∇ln F, in every interaction matrix
//! (`BelievedOptics::flat_field`).

use crate::config::calibration::FlatPlan;
use photoservo_core::filters::Roi;
use photoservo_core::flat_field::{self, FlatFieldError, FlatFieldFit};
use photoservo_core::servo::Geometry;
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use serde::{Deserialize, Serialize};

/// Why no flat field was measured.
#[derive(Debug, thiserror::Error)]
pub enum FlatError {
    #[error("flat field: the grid pose {0} is outside the travel: {1}")]
    Travel(String, StageError),
    #[error("flat field: the believed geometry moves the image {0:.3} px per µm of stage {1}: no grid can be laid")]
    NoMotion(f64, &'static str),
    #[error("flat field")]
    Stage(#[from] StageError),
    #[error("flat field")]
    Camera(#[from] CameraError),
    #[error("flat field: halted")]
    Halted,
    #[error("flat field")]
    Fit(#[from] FlatFieldError),
}

/// What a measured flat field says of itself, at the edge (records, scenario JSON).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FlatFieldReport {
    /// 1 − the darkest corner's transmission over the centre's.
    pub corner_falloff: f64,
    /// Pixel pairs the fit used.
    pub equations: usize,
    /// RMS of the weighted log differences' residual (noise and mis-registration).
    pub rms_residual: f64,
    /// The grid step, image pixels.
    pub step_px: f64,
}

/// Where the image centre's specimen point at `q0` is seen at `q`, less the centre: the image
/// motion of the move through the believed geometry, pixels.
fn image_motion(believed: &Geometry, q0: &Pose, q: &Pose) -> (f64, f64) {
    let cam = &believed.camera;
    let (cu, cv) = ((cam.width as f64 - 1.0) / 2.0, (cam.height as f64 - 1.0) / 2.0);
    let Some(m) = move_homography(believed, q0, q) else { return (0.0, 0.0) };
    let (u, v) = photoservo_core::register::apply(&m, cu, cv);
    (u - cu, v - cv)
}

/// The believed geometry's image motion of the stage move from `q0` to `q`: pixels of the image
/// at `q0` to pixels of the image at `q` (the specimen plane's homographies).
fn move_homography(believed: &Geometry, q0: &Pose, q: &Pose) -> Option<nalgebra::Matrix3<f64>> {
    let from_plane = |q: &Pose| believed.camera.image_from_plane(&believed.camera_from_specimen(q));
    Some(from_plane(q) * from_plane(q0).try_inverse()?)
}

/// The image motion, pixels per metre, of a stage translation along `axis` (0: x, 1: y) at
/// `q0`, at the image centre, through the believed geometry.
fn pixels_per_metre(believed: &Geometry, q0: &Pose, axis: usize) -> f64 {
    let mut d = [0.0; 6];
    d[axis] = 1e-6;
    let (du, dv) = image_motion(believed, q0, &q0.plus(&nalgebra::Vector6::from(d)));
    du.hypot(dv) * 1e6
}

/// The grid's poses about `q0`, named by their offsets in steps ("x-1 y+1"), the centre first:
/// every image is aligned to the first, and the centre is at most a diagonal step from each.
pub fn grid(believed: &Geometry, q0: &Pose, step_px: f64) -> Result<Vec<(String, Pose)>, FlatError> {
    let mut step = [0.0; 2];
    for (axis, name) in [(0, "x"), (1, "y")] {
        let k = pixels_per_metre(believed, q0, axis);
        if !k.is_finite() || k * 1e-6 <= 1e-3 {
            return Err(FlatError::NoMotion(k * 1e-6, name));
        }
        step[axis] = step_px / k;
    }
    let mut out = Vec::with_capacity(9);
    let offsets = std::iter::once((0, 0))
        .chain((-1i32..=1).flat_map(|j| (-1i32..=1).map(move |i| (i, j))).filter(|&o| o != (0, 0)));
    for (i, j) in offsets {
        let mut a = q0.to_array();
        a[0] += i as f64 * step[0];
        a[1] += j as f64 * step[1];
        out.push((format!("x{i:+} y{j:+}"), Pose::from_array(a)));
    }
    Ok(out)
}

/// Measures the flat field at the stage's current pose (see the module doc); the stage ends
/// where it started. `step` is called before each grid move with (moves done, moves planned):
/// its `true` halts the measurement there.
pub fn measure(
    stage: &mut dyn Stage,
    camera: &mut dyn Camera,
    believed: &Geometry,
    plan: &FlatPlan,
    step: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<(FlatFieldFit, FlatFieldReport), FlatError> {
    let q0 = stage.pose()?;
    let (w, h) = camera.size();
    let step_px = plan.step_px.unwrap_or(w as f64 / 12.0);
    let planned = grid(believed, &q0, step_px)?;
    let limits = stage.limits();
    for (name, q) in &planned {
        limits.check(q).map_err(|e| FlatError::Travel(name.clone(), e))?;
    }
    let poses: Vec<Pose> = planned.iter().map(|(_, q)| *q).collect();
    let images =
        crate::servo_loop::tour::visit(stage, camera, &poses, plan.frames, plan.settle, step, || FlatError::Halted)?;
    let refs: Vec<&ImageF32> = images.iter().map(|(_, img)| img).collect();
    let roi = Roi::inset(w, h, 8);
    // Where the believed geometry puts each image's motion: the alignments start there, and
    // may move it by half a grid step at most.
    // (The grid exists, so the centre's homography is invertible.)
    let guess: Vec<nalgebra::Matrix3<f64>> = planned
        .iter()
        .map(|(_, q)| move_homography(believed, &planned[0].1, q).ok_or(FlatError::NoMotion(0.0, "x")))
        .collect::<Result<_, _>>()?;
    let fit = flat_field::measure(&refs, &guess, 0.5 * step_px, &roi, (w / 170).max(1))?;
    let report = FlatFieldReport {
        corner_falloff: fit.field.corner_falloff(),
        equations: fit.equations,
        rms_residual: fit.rms_residual,
        step_px,
    };
    Ok((fit, report))
}
