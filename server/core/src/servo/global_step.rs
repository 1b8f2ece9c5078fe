//! The servo's global step (step 1 of [`super`]): Fourier-Mellin registration at a coarse
//! level turned into a stage x, y, z, θz step, then carried on all six axes on the current
//! image alone ([`super::virtual_step`]).

use super::{Servo, StepReport, depth_field};
use crate::control;
use crate::feature::interaction_row;
use crate::fourier_mellin::{Similarity, centre};
use crate::image::ImageF32;
use crate::photometric::roi_rms;
use crate::pose::Pose;
use nalgebra::{Matrix6, Vector6};

/// Peak-to-mean ratio below which a global correlation is not trusted (noise gives about 1).
const GLOBAL_MIN_CONFIDENCE: f64 = 4.0;

impl Servo {
    /// A global step: the similarity (rotation about the optical axis, scale, translation) from
    /// the desired to the current image by Fourier-Mellin registration at a coarse level, turned
    /// into the stage x, y, z, θz step whose first-order image motion best undoes it. At 5 x 5
    /// points p of the level's region the wanted motion is S⁻¹(p) − p; a stage step Δq moves the
    /// image of p by K L_x(p) (−M(q) Δq) (eq. 10 with the plane's depth at p, eq. 4); Δq is
    /// the least-squares fit over the four axes (θx, θy stay: they barely show globally; z
    /// stays too under parallel projection, where it does not zoom).
    /// None when no global step remains or the best hypothesis moves the image by less than a
    /// pixel there (no motion included, when neither correlation is confident or better).
    pub(super) fn global_step(&mut self, current: &ImageF32, q: &Pose) -> Option<StepReport> {
        if self.global_left == 0 {
            return None;
        }
        let (fm, g) = self.global.as_mut()?;
        let g = *g;
        let img = if g == 0 { current } else { &self.levels[g].cur_raw };
        // Three hypotheses, the best explanation of the image wins: nothing to do, a shift, or
        // the full similarity (which dust or strong tilts can mislead).
        let full = fm.estimate(img, GLOBAL_MIN_CONFIDENCE);
        let shift = fm.translation_only(img);
        let mut sim = Similarity::IDENTITY;
        let mut best = fm.score(img, &sim);
        for h in [shift, full] {
            let score = if h.translation_confidence >= GLOBAL_MIN_CONFIDENCE { fm.score(img, &h) } else { -1.0 };
            if score > best {
                (sim, best) = (h, score);
            }
        }
        let lev = &self.levels[g];
        let c = centre(lev.cam.width, lev.cam.height);
        let roi = lev.roi;
        let grid = |k: usize, lo: usize, hi: usize| lo as f64 + (hi - 1 - lo) as f64 * k as f64 / 4.0;
        // The 5 x 5 points p and where their content belongs, S⁻¹(p).
        let mut points = [((0.0, 0.0), (0.0, 0.0)); 25];
        for (n, pt) in points.iter_mut().enumerate() {
            let p = (grid(n % 5, roi.x0, roi.x1), grid(n / 5, roi.y0, roi.y1));
            *pt = (p, sim.inverse_apply(c, p));
        }
        let motion_px =
            points.iter().map(|(p, t)| ((t.0 - p.0).powi(2) + (t.1 - p.1).powi(2)).sqrt()).fold(0.0, f64::max);
        if motion_px < 1.0 {
            self.global_left = 0;
            return None;
        }
        self.global_left -= 1;
        let cam = &lev.cam;
        let k = cam.intrinsics;
        let m = self.geometry.eye.camera_twist_from_pose_rate(q);
        let depth = depth_field(&self.geometry, &self.params, q);
        // Under parallel projection stage z does not zoom: leave it to the dense law.
        let zoom = cam.projection == crate::camera::Projection::Perspective;
        let mut h = Matrix6::zeros();
        let mut b = Vector6::zeros();
        for (p, t) in &points {
            let (x, y) = cam.normalized(p.0, p.1);
            // L_x and L_y of eq. 10 are −L_I for a unit gradient along x and along y (eq. 13).
            let (dz, proj) = (depth.at(x, y), cam.projection);
            let lx = interaction_row(proj, 1.0, 0.0, x, y, dz).map(|v| -v);
            let ly = interaction_row(proj, 0.0, 1.0, x, y, dz).map(|v| -v);
            // Image motion (pixels of level g) per unit of each stage axis: K L_x (−M e_k).
            let mut a = [[0f64; 6]; 2];
            for (ax, col) in m.column_iter().enumerate() {
                if ax == 3 || ax == 4 || (ax == 2 && !zoom) {
                    continue;
                }
                let (mut ux, mut uy) = (0.0, 0.0);
                for r in 0..6 {
                    ux -= lx[r] * col[r];
                    uy -= ly[r] * col[r];
                }
                a[0][ax] = k.px * ux;
                a[1][ax] = k.py * uy;
            }
            let want = [t.0 - p.0, t.1 - p.1];
            for r in 0..2 {
                for u in 0..6 {
                    b[u] += a[r][u] * want[r];
                    for v in 0..6 {
                        h[(u, v)] += a[r][u] * a[r][v];
                    }
                }
            }
        }
        let similarity = control::solve_psd(&h, &b);
        let refined = self.refine_global(current, q, &similarity);
        let correction = refined.unwrap_or(similarity);
        let mut step = correction;
        let scale = control::saturate(&mut step, &self.params.max_step);
        // Refined on all six axes and made (nearly) whole, the step leaves a fraction of the
        // global level's pixel: no further global step, and the dense law starts at that level,
        // not the coarsest. A step cut by more than 5 % leaves the rest to the next global step
        // (measured: from 1.76 mm in x, a dense law started 764 µm short diverged).
        if refined.is_some() && scale > 0.95 {
            self.global_left = 0;
            self.active = self.active.min(g);
            self.level_iterations = 0;
        }
        let rms = roi_rms(current, &self.levels[0].des, &self.levels[0].roi);
        Some(StepReport { step, correction, rms, motion_px, level: self.active, mu: self.mu, saturated: scale < 1.0 })
    }
}
