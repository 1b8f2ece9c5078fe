//! The global step carried as far as the current image can take it (issue 32): before the
//! stage moves, the servo runs on the current image alone.
//!
//! The specimen is a plane, so the image the camera would see at a pose q_c is the current
//! image (taken at q) seen through the plane's homography: I_c(p) = I(H_q H_{q_c}⁻¹ p), with
//! H_q = K [r₁ r₂ t] of camera_from_specimen(q) ([`crate::camera::CameraModel::image_from_plane`]).
//! Gauss-Newton on e(q_c) = I_c − I*, with the interaction matrix of the mean image
//! (I_c + I*)/2 at the desired depth (the dense law's own ESM-like choice: the tilts barely
//! move the image, and the desired image's matrix alone converged on them slowly), then moves q_c from where the global similarity put it to where the warped image best
//! matches the desired one, on all six axes: the tilts, which the similarity cannot see, travel
//! in the same move as the translation. Pixels the warp takes out of the current view are
//! given the desired image's value (no error) and no weight. It runs coarse to fine: first at
//! the level under the global step's, then at the global step's own from there. The
//! refinement is kept only when it lowers the first level's warped error well below the
//! similarity's, and the real iterations after it correct
//! what the model misses (defocus, relief, vignetting fixed in the image, lens distortion).
//! Perspective projection only.

use super::Servo;
use crate::control;
use crate::feature::{NormalEquations, accumulate_defocused};
use crate::filters::{Roi, gradient_with};
use crate::image::{ImageF32, bilinear};
use crate::photometric::{affine_fit_bounded, affine_into, mean_into};
use crate::pose::Pose;
use nalgebra::{Matrix3, Vector6};

/// Virtual iterations at most.
const MAX_ITERATIONS: usize = 20;
/// A virtual step moving the level's image less than this, pixels, ends the refinement.
const DONE_PX: f64 = 0.005;
/// The refinement is kept when its error's square is below this share of the similarity's.
const KEEP_BELOW: f64 = 0.8;
/// Nor when it would tilt the stage by more than this, radians (2.5°): a tilt and a translation
/// move the image almost alike, and far from the goal the warped image's best fit can lie far
/// along that valley (measured: from 3-6° of tilt the refined steps sent 12 of 40 domain-3x
/// runs beyond 8°).
const MAX_TILT: f64 = 2.5 * std::f64::consts::PI / 180.0;

/// How far inside the current image's border a warped pixel counts as seen, pixels: the reach
/// of the 5-point gradient, and half a pixel for the interpolation.
const SEEN_MARGIN: f64 = 2.5;

/// The refinement's images at one level, allocated once, and that level.
pub(super) struct VirtualWork {
    pub level: usize,
    warped: ImageF32,
    /// 1 where the warp found the pixel in the current image, [`SEEN_MARGIN`] pixels inside its
    /// border; 0 where it gave the desired image's value or near that: those pixels carry no
    /// error but would add their gradient to the normal matrix, shortening every virtual step
    /// (measured from the Fig. 5 start: an error ratio of 0.8 per virtual iteration, 0.65
    /// without them).
    seen: ImageF32,
    mean: ImageF32,
}

impl VirtualWork {
    pub fn new(width: usize, height: usize, level: usize) -> Self {
        VirtualWork {
            level,
            warped: ImageF32::new(width, height),
            seen: ImageF32::new(width, height),
            mean: ImageF32::new(width, height),
        }
    }
}

impl Servo {
    /// The global step `start` (pose space, from the believed pose `q`) refined on the current
    /// image ([module doc](self)); None when the refinement does not lower the error enough.
    /// `current` is the full-resolution image (the level's own when the level is 0).
    pub(super) fn refine_global(&mut self, current: &ImageF32, q: &Pose, start: &Vector6<f64>) -> Option<Vector6<f64>> {
        // Under parallel projection a tilt's first-order image is a translation, which the
        // similarity has undone: the first image cannot tell the tilts (measured: the
        // refinement moved them 0.16° and the run then dithered to its iteration limit).
        if self.geometry.camera.projection != crate::camera::Projection::Perspective {
            return None;
        }
        // Coarse to fine: the level under the global step's takes the step most of the way at a
        // quarter of the cost per virtual iteration, the global step's own level finishes it
        // from there in a few (measured from the Fig. 5 start: 9 virtual iterations at 256²
        // alone; the 128² level alone left 3.3 µm in x, the dense law's first step then too
        // little to reach the fine correction's range).
        // A level refused (the real bench's noise and optics at 128²: 8 of 20 real-fig8 runs
        // then took a second global step) leaves the next level to start from the similarity.
        let mut works = std::mem::take(&mut self.virtual_work);
        let mut refined: Option<Vector6<f64>> = None;
        for vw in works.iter_mut() {
            // From the similarity a level must beat it well; from a coarser level's step it
            // need only not lose what that found.
            let (from, keep_below) = match refined {
                Some(r) => (r, 1.0),
                None => (*start, KEEP_BELOW),
            };
            if let Some(step) = self.refine_with(vw, current, q, (start, &from), keep_below) {
                refined = Some(step);
            }
        }
        self.virtual_work = works;
        refined
    }

    /// One level's virtual iterations from `start`; the step when its best error is within
    /// `keep_below` of its first and it tilts at most [`MAX_TILT`] beyond `similarity`.
    fn refine_with(
        &mut self,
        vw: &mut VirtualWork,
        current: &ImageF32,
        q: &Pose,
        (similarity, start): (&Vector6<f64>, &Vector6<f64>),
        keep_below: f64,
    ) -> Option<Vector6<f64>> {
        let g = vw.level;
        let photometric = self.params.photometric;
        let depth = self.desired_depth;
        let lev = &mut self.levels[g];
        let img: &ImageF32 = if g == 0 { current } else { &lev.cur };
        let cam = lev.cam;
        let h_cur = cam.image_from_plane(&self.geometry.camera_from_specimen(q));
        let mut qc = q.plus(start);
        let (mut first, mut best) = (None, (f64::INFINITY, qc));
        for _ in 0..MAX_ITERATIONS {
            let h_c = cam.image_from_plane(&self.geometry.camera_from_specimen(&qc));
            let Some(inv) = h_c.try_inverse() else { break };
            warp(img, &lev.des, &(h_cur * inv), &lev.roi, &mut vw.warped, &mut vw.seen);
            let seen = Some(&vw.seen);
            let (gain, offset) =
                if photometric { affine_fit_bounded(&vw.warped, &lev.des, &lev.roi, seen, 0.0) } else { (1.0, 0.0) };
            let des = if photometric {
                affine_into(&lev.des, gain, offset, &mut lev.des_adj);
                &lev.des_adj
            } else {
                &lev.des
            };
            mean_into(&vw.warped, des, &mut vw.mean);
            gradient_with(self.params.gradient, &vw.mean, &mut lev.gx, &mut lev.gy);
            super::levels::Level::unshade(&lev.flat, &vw.mean, &lev.roi, &mut lev.gx, &mut lev.gy);
            let mut ne = NormalEquations::default();
            accumulate_defocused(&cam, &depth, &lev.roi, &lev.gx, &lev.gy, None, &vw.warped, des, seen, &mut ne);
            first.get_or_insert(ne.cost);
            if ne.cost < best.0 {
                best = (ne.cost, qc);
            }
            let m = self.geometry.eye.camera_twist_from_pose_rate(&qc);
            let h = m.transpose() * ne.h * m;
            let delta = control::step(&h, &(-(m.transpose() * ne.g)), 0.0, 1.0);
            if !delta.iter().all(|v| v.is_finite()) {
                break;
            }
            qc = qc.plus(&delta);
            let motion2 = (delta.transpose() * h * delta)[(0, 0)];
            if (2.0 * motion2.max(0.0) / ne.grad2.max(1e-30)).sqrt() < DONE_PX {
                break;
            }
        }
        let first = first?;
        let step = best.1.minus(q).to_vector();
        // The tilt the refinement adds to the similarity's step, over every level.
        let tilt = (step[3] - similarity[3]).abs().max((step[4] - similarity[4]).abs());
        (best.0 <= keep_below * first && tilt <= MAX_TILT).then_some(step)
    }
}

/// `out` over `roi`: the image `img` at H p (bilinear), or `fill`'s pixel where H p falls
/// outside `img`; `seen` 1 where H p falls [`SEEN_MARGIN`] pixels or more inside `img`'s
/// border (its gradient then has no filled neighbour), else 0.
fn warp(img: &ImageF32, fill: &ImageF32, h: &Matrix3<f64>, roi: &Roi, out: &mut ImageF32, seen: &mut ImageF32) {
    let (w, hgt) = (img.width, img.height);
    let (maxu, maxv) = ((w - 1) as f64, (hgt - 1) as f64);
    let m = SEEN_MARGIN;
    let inner = |x: f64, y: f64| x >= m && y >= m && x <= maxu - m && y <= maxv - m;
    for v in roi.y0..roi.y1 {
        let vf = v as f64;
        for u in roi.x0..roi.x1 {
            let uf = u as f64;
            let d = h[(2, 0)] * uf + h[(2, 1)] * vf + h[(2, 2)];
            let x = (h[(0, 0)] * uf + h[(0, 1)] * vf + h[(0, 2)]) / d;
            let y = (h[(1, 0)] * uf + h[(1, 1)] * vf + h[(1, 2)]) / d;
            seen.data[v * w + u] = if d > 0.0 && inner(x, y) { 1.0 } else { 0.0 };
            out.data[v * w + u] = if d > 0.0 && x >= 0.0 && y >= 0.0 && x <= maxu && y <= maxv {
                bilinear(&img.data, w, hgt, x, y)
            } else {
                fill.data[v * w + u]
            };
        }
    }
}
