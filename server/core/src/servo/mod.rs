//! The servo engine: from a processed current image and the believed stage pose to the next
//! pose step, coarse-to-fine, with no allocation per iteration.
//!
//! [`Servo::new`] allocates everything once: an image pyramid of `pyramid_levels` levels (2x2
//! box averages, intrinsics halved per level, see [`CameraModel::downsampled`]) holding the
//! desired image, its gradient and the normal equations at the desired image, and the work
//! buffers for the current image. Each [`Servo::step`]:
//! 1. builds the current pyramid down to the active level; while `global_steps` remain, a
//!    global step replaces the dense law: the best of three hypotheses (no motion, a shift by
//!    phase correlation, a similarity by Fourier-Mellin, [`crate::fourier_mellin`]) at the
//!    coarsest level of at most 256 pixels, turned into stage x, y, z, θz;
//! 2. fits the photometric gain and offset and the robust weights when on; forms the
//!    photometric normal equations there ([`crate::feature`]) with the interaction matrix at
//!    the desired image (constant: L* is stored), at the current image, or at their
//!    mean (ESM-like: gradient of (I + I*)/2, depth of the desired pose);
//! 3. maps them to pose space through M(q) = V(camera_from_stage) FJ_n(q) (eq. 4) and solves
//!    for Δq with the configured law ([`crate::control`]), saturated per axis;
//! 4. predicts the RMS image motion of that step in the active level's pixels,
//!    sqrt(2 ΔqᵀHΔq / Σ|∇I|²), and moves one level finer when it falls below
//!    `level_switch_px` or the level has had `level_max_iterations` iterations.
//!
//! The pyramid's levels and how they are built live in [`levels`]; the global step in
//! [`global_step`] (a child module: it reads the servo's levels), and its refinement on the
//! current image alone in [`virtual_step`]; the noise's own biases, taken out of the bound, the
//! step and the photometric gain, in [`noise`]; what the desired image promises (its J_sᵀJ_s and
//! the precision bound's model) in [`bound`]; the parameters and the believed geometry in
//! [`settings`].

mod bound;
mod global_step;
mod levels;
mod noise;
mod settings;
mod virtual_step;

pub use settings::{DepthModel, Feature, Geometry, MatrixAt, ServoParams};

use levels::Level;

use crate::camera::DepthField;
use crate::control::{self, Law};
use crate::defocus::{Defocus, didz_into};
use crate::feature::{NormalEquations, accumulate_defocused, fill_planes};
use crate::filters::{Gradient, Roi, Scratch, downsample2, gaussian, gradient_with};
use crate::fourier_mellin::FourierMellin;
use crate::image::ImageF32;
use crate::mapping::{Dct, Mapped, Mapping, Moments, Pgm, ScheduleRule, pgm};
use crate::pose::Pose;
use nalgebra::Vector6;

/// The result of one iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    /// The step to command, after saturation, SI.
    pub step: Vector6<f64>,
    /// The full correction the image predicts, −H⁺ J_sᵀe (Gauss-Newton, before the gain λ, the
    /// damping μ and saturation), SI: what the stop criteria judge, so that neither a small
    /// gain nor heavy damping stops a run that is still far from the goal.
    pub correction: Vector6<f64>,
    /// Image error RMS per pixel at full resolution over the ROI, grey levels.
    pub rms: f64,
    /// Predicted RMS image motion of the step, in pixels of the active level.
    pub motion_px: f64,
    /// The pyramid level used (0 = full resolution).
    pub level: usize,
    pub mu: f64,
    /// Whether saturation shortened the step.
    pub saturated: bool,
}

/// The servo engine (see the module doc).
pub struct Servo {
    params: ServoParams,
    geometry: Geometry,
    desired_pose: Pose,
    desired_depth: DepthField,
    /// The defocus model, when on and the believed optics have a finite depth of field.
    defocus: Option<Defocus>,
    levels: Vec<Level>,
    scratch: Scratch,
    /// The Fourier-Mellin registration and its pyramid level, while global steps remain.
    global: Option<(Box<FourierMellin>, usize)>,
    global_left: usize,
    active: usize,
    level_iterations: usize,
    /// Iterations so far, global steps included (the μ schedule counts them).
    iterations: usize,
    mu: f64,
    last_cost: Option<f64>,
    /// The image noise at full resolution: see [`Servo::set_desired_noise`].
    noise: noise::NoiseModel,
    /// The mapped feature's work, when the feature is not the luminance ([`crate::mapping`]).
    mapped: Option<Box<Mapped>>,
    /// The refinement's images, coarsest first: the level under the global step's and the
    /// global step's own, when the global steps are refined ([`virtual_step`]); empty else.
    virtual_work: Vec<virtual_step::VirtualWork>,
}

impl Servo {
    /// Prepares a servo towards `desired` (already processed: averaged and filtered as the
    /// current images will be), captured at `desired_pose` (believed). A DCT feature is built
    /// here; a PCA one needs its learned basis: [`Self::new_mapped`].
    pub fn new(params: ServoParams, geometry: Geometry, desired: &ImageF32, desired_pose: Pose) -> Self {
        let roi = Self::roi_for(&params, desired.width, desired.height);
        let mapping = match params.feature {
            Feature::Luminance => None,
            Feature::Dct { size } => Some(Mapping::Dct(Dct::new(roi.y1 - roi.y0, roi.x1 - roi.x0, size))),
            Feature::Tchebichef { size } => Some(Mapping::Dct(Dct::tchebichef(roi.y1 - roi.y0, roi.x1 - roi.x0, size))),
            Feature::Krawtchouk { size, p } => {
                Some(Mapping::Dct(Dct::krawtchouk(roi.y1 - roi.y0, roi.x1 - roi.x0, size, p)))
            }
            Feature::Hahn { size, alpha, beta } => {
                Some(Mapping::Dct(Dct::hahn(roi.y1 - roi.y0, roi.x1 - roi.x0, size, alpha, beta)))
            }
            Feature::Pca { .. } => panic!("a PCA feature needs its learned basis: Servo::new_mapped"),
            Feature::Moments => {
                let z_star = match geometry.camera.projection {
                    crate::camera::Projection::Perspective => geometry.surface_depth_on_axis(&desired_pose),
                    crate::camera::Projection::Parallel => 1.0,
                };
                Some(Mapping::Moments(Moments::new(&geometry.camera, &roi, z_star)))
            }
            Feature::Pgm { lambda_px, lambda_min_px, levels, .. } => {
                let lambda = lambda_px.unwrap_or_else(|| pgm::default_lambda(desired.width));
                let schedule = pgm::schedule(lambda, lambda_min_px.min(lambda), levels);
                Some(Mapping::Pgm(Pgm::new(roi.y1 - roi.y0, roi.x1 - roi.x0, schedule)))
            }
        };
        Self::build(params, geometry, desired, desired_pose, mapping)
    }

    /// [`Self::new`] with the mapping given (a PCA basis learned over [`Self::roi`]'s pixels).
    pub fn new_mapped(
        params: ServoParams,
        geometry: Geometry,
        desired: &ImageF32,
        desired_pose: Pose,
        mapping: Mapping,
    ) -> Self {
        Self::build(params, geometry, desired, desired_pose, Some(mapping))
    }

    /// The region of an image of `width` × `height` the servo with `params` uses (a PCA
    /// basis is learned over it).
    pub fn roi_for(params: &ServoParams, width: usize, height: usize) -> Roi {
        Roi::inset(width, height, params.border.max(params.gradient.reach() + 1))
    }

    fn build(
        params: ServoParams,
        geometry: Geometry,
        desired: &ImageF32,
        desired_pose: Pose,
        mapping: Option<Mapping>,
    ) -> Self {
        assert!(
            desired.width == geometry.camera.width && desired.height == geometry.camera.height,
            "desired image size differs from the camera's"
        );
        let desired_depth = depth_field(&geometry, &params, &desired_pose);
        let defocus = if params.defocus {
            Defocus::new(&geometry.optics, geometry.surface_depth_on_axis(&desired_pose))
        } else {
            None
        };
        let mut scratch = Scratch::default();
        let (levels, mapped) =
            levels::build(&params, &geometry, desired, &desired_depth, defocus.as_ref(), mapping, &mut scratch);
        let mu = match params.law {
            Law::GaussNewton => 0.0,
            Law::LevenbergMarquardt { mu, .. } => mu,
        };
        let active = levels.len() - 1;
        let noise = noise::NoiseModel::new(&levels[0].cam, &desired_depth, &levels[0].roi);
        let global = (params.global_steps > 0).then(|| {
            let g = levels.iter().position(|l| l.cam.width <= 256).unwrap_or(levels.len() - 1);
            (Box::new(FourierMellin::new(&levels[g].des_raw)), g)
        });
        let virtual_work = match &global {
            Some((_, g)) if params.global_refine && mapped.is_none() => {
                let coarser = (*g + 1 < levels.len()).then_some(*g + 1);
                coarser
                    .into_iter()
                    .chain([*g])
                    .map(|l| virtual_step::VirtualWork::new(levels[l].cam.width, levels[l].cam.height, l))
                    .collect()
            }
            _ => Vec::new(),
        };
        Servo {
            params,
            geometry,
            desired_pose,
            desired_depth,
            defocus,
            levels,
            scratch,
            global,
            global_left: params.global_steps,
            active,
            level_iterations: 0,
            iterations: 0,
            mu,
            last_cost: None,
            noise,
            mapped,
            virtual_work,
        }
    }

    /// The desired image's noise: per-frame σ and the frames it averages (unfiltered: a filter
    /// changes the noise's variance and correlation, and the servo then corrects for neither).
    /// With it the photometric fit is not attenuated by that noise
    /// ([`crate::photometric::affine_fit`]) and the precision bound is taken from the
    /// gradient's signal, not its noise ([`Self::desired_hessian_denoised`]).
    pub fn set_desired_noise(&mut self, sigma: f64, desired_frames: u32) {
        self.noise.set_desired(sigma, desired_frames);
    }

    /// The frames the next current images average (the loop's n, or its fine n near the goal),
    /// for the noise the step takes out of its normal matrix (see [`Self::step`]).
    pub fn set_current_frames(&mut self, frames: u32) {
        self.noise.set_current_frames(frames);
    }

    pub fn params(&self) -> &ServoParams {
        &self.params
    }
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }
    pub fn desired_pose(&self) -> &Pose {
        &self.desired_pose
    }
    pub fn levels(&self) -> usize {
        self.levels.len()
    }
    pub fn active_level(&self) -> usize {
        self.active
    }
    /// The processed desired image at full resolution.
    pub fn desired(&self) -> &ImageF32 {
        &self.levels[0].des_raw
    }
    /// The region of the full-resolution image the servo uses.
    pub fn roi(&self) -> Roi {
        self.levels[0].roi
    }
    /// The defocus model in use, if any.
    pub fn defocus(&self) -> Option<&Defocus> {
        self.defocus.as_ref()
    }

    /// One iteration: `current` is the processed current image, `q` the believed stage pose.
    pub fn step(&mut self, current: &ImageF32, q: &Pose) -> StepReport {
        assert!(current.same_size(&self.levels[0].des), "current image size");
        self.iterations += 1;
        if let Law::LevenbergMarquardt { switch: Some(sw), .. } = self.params.law {
            if self.iterations == sw.after + 1 {
                self.mu = sw.mu;
            }
        }
        // The global step's level (and the level under it, where its refinement starts) only
        // while global steps remain.
        let global_level = if self.global_left > 0 {
            let g = self.global.as_ref().map_or(0, |g| g.1);
            self.virtual_work.first().map_or(g, |w| w.level.max(g))
        } else {
            0
        };
        let deepest = self.active.max(global_level);
        for l in 1..=deepest {
            let (fine, coarse) = self.levels.split_at_mut(l);
            let lev = &mut coarse[0];
            let src = if l == 1 { current } else { &fine[l - 1].cur_raw };
            downsample2(src, &mut lev.cur_raw);
            match lev.blur {
                Some(sigma) => gaussian(&lev.cur_raw, sigma, &mut lev.cur, &mut self.scratch),
                None => lev.cur.data.copy_from_slice(&lev.cur_raw.data),
            }
        }
        if let Some(r) = self.global_step(current, q) {
            return r;
        }
        // The full-resolution image error; at level 0 the normal equations give it for free.
        let rms_full = (self.active > 0).then(|| {
            let l0 = &self.levels[0];
            roi_rms(current, &l0.des, &l0.roi)
        });

        let depth_now = depth_field(&self.geometry, &self.params, q);
        let active = self.active;
        // Moments are compared as they are: the affine fit's per-image errors in the offset and
        // gain shift the weighted centroid and area directly (measured: RMS 3.2 bounds in y
        // with the fit, 0.5 without).
        let photometric = self.params.photometric && self.params.feature != Feature::Moments;
        let lev = &mut self.levels[active];
        let cur: &ImageF32 = if active == 0 { current } else { &lev.cur };
        // The photometric model: fit I ≈ a I* + b, then compare with that.
        // Far from the goal the images decorrelate and the fitted gain falls towards zero; light
        // does not change by more than a factor of two, so the gain is kept within [0.5, 2].
        let robust = self.params.robust;
        // The desired image's own noise (at full resolution; a coarse level averages it away).
        let des_noise = if active == 0 { self.noise.desired_independent() } else { 0.0 };
        let (mut gain, mut offset) =
            if photometric { affine_fit_bounded(cur, &lev.des, &lev.roi, None, des_noise) } else { (1.0, 0.0) };
        // With robust weights, refit the light on the pixels they keep (dust would bias it).
        if photometric && robust {
            let w = lev.weights.compute(cur, &lev.des, gain, offset, &lev.roi, active == 0);
            (gain, offset) = affine_fit_bounded(cur, &lev.des, &lev.roi, Some(w), des_noise);
        }
        // The mean matrix writes nothing (crate::mean_matrix); the others take a I* + b written.
        let defocus = self.defocus.filter(|_| active == 0);
        // (A mapped feature needs the gradient written, for L_I's planes.)
        let fused = self.params.matrix == MatrixAt::Mean
            && self.mapped.is_none()
            && defocus.is_none()
            && self.params.gradient == Gradient::FivePoint
            && lev.flat.is_none()
            && crate::mean_matrix::fits(&lev.roi, cur.width, cur.height);
        if photometric && !fused {
            affine_into(&lev.des, gain, offset, &mut lev.des_adj);
        }
        // The weights of the normal equations, on the residual after the (refitted) light; the
        // desired-image matrix takes none.
        let w = if robust && self.params.matrix != MatrixAt::Desired {
            Some(lev.weights.compute(cur, &lev.des, gain, offset, &lev.roi, active == 0))
        } else {
            None
        };
        let des: &ImageF32 = if photometric { &lev.des_adj } else { &lev.des };
        let mut ne = NormalEquations::default();
        match self.params.matrix {
            MatrixAt::Desired => {
                let rows = lev.rows.as_ref().expect("desired rows exist in desired mode");
                let (g, cost) = rows.accumulate_error(cur, des);
                // The image's Jacobian is the desired one scaled by the gain.
                ne = NormalEquations { g: g * gain, cost, h: rows.normal.h * (gain * gain), ..rows.normal };
            }
            MatrixAt::Current => {
                gradient_with(self.params.gradient, cur, &mut lev.gx, &mut lev.gy);
                Level::unshade(&lev.flat, cur, &lev.roi, &mut lev.gx, &mut lev.gy);
                if let Some(def) = &defocus {
                    didz_into(def, &lev.cam, &depth_now, &lev.roi, cur, &mut lev.didz);
                }
                let didz = defocus.is_some().then_some(&lev.didz);
                accumulate_defocused(&lev.cam, &depth_now, &lev.roi, &lev.gx, &lev.gy, didz, cur, des, w, &mut ne);
            }
            MatrixAt::Mean if fused => {
                let depth = self.desired_depth;
                crate::mean_matrix::accumulate_mean(
                    &lev.cam, &depth, &lev.roi, cur, &lev.des, gain, offset, w, &mut ne,
                );
            }
            MatrixAt::Mean => {
                crate::photometric::mean_into(cur, des, &mut lev.work);
                gradient_with(self.params.gradient, &lev.work, &mut lev.gx, &mut lev.gy);
                Level::unshade(&lev.flat, &lev.work, &lev.roi, &mut lev.gx, &mut lev.gy);
                let depth = self.desired_depth;
                if let Some(def) = &defocus {
                    didz_into(def, &lev.cam, &depth, &lev.roi, &lev.work, &mut lev.didz);
                }
                let didz = defocus.is_some().then_some(&lev.didz);
                accumulate_defocused(&lev.cam, &depth, &lev.roi, &lev.gx, &lev.gy, didz, cur, des, w, &mut ne);
            }
        }
        // A mapped feature: L_I's planes where the matrix was taken (the gradient just written,
        // or L* stored), projected; the pixels' H_L and Σ|∇I|² above give the image motion.
        if let Some(mapped) = self.mapped.as_deref_mut() {
            let at_desired = (self.params.matrix == MatrixAt::Desired).then_some(gain);
            if at_desired.is_none() {
                let depth = if self.params.matrix == MatrixAt::Mean { self.desired_depth } else { depth_now };
                let didz = defocus.is_some().then_some(&lev.didz);
                fill_planes(&lev.cam, &depth, &lev.roi, &lev.gx, &lev.gy, didz, mapped.planes_mut());
            }
            let feature = mapped.normal_equations(cur, des, at_desired);
            let rms = if photometric {
                roi_rms_affine(current, &lev.des, &lev.roi, gain, offset)
            } else {
                roi_rms(current, &lev.des, &lev.roi)
            };
            let cost = feature.cost;
            let mut report = self.solve(feature, Some(ne), rms, q);
            self.advance_mixture(&mut report, cost);
            return report;
        }
        // At coarse levels the full-resolution error, compensated the same way.
        let rms_full = rms_full.map(|r| {
            if photometric {
                let l0 = &self.levels[0];
                roi_rms_affine(current, &l0.des, &l0.roi, gain, offset)
            } else {
                r
            }
        });
        let rms = rms_full.unwrap_or_else(|| (ne.cost / ne.n.max(1) as f64).sqrt());

        // The noise of the gradients inflates H_L (most on a noisy low-contrast specimen), which
        // shrinks every step: the law then stopped short of the goal, from the side it came,
        // as the step fell under the stop rule's threshold. Taken out at full resolution, as
        // far as H_L keeps a tenth of itself in every direction ([`noise::STEP_KEEP`]; robust
        // weights make the noise's share smaller).
        if active == 0 {
            let v = self.noise.step_variance(self.params.matrix, gain);
            if v > 0.0 {
                let fractions = [1.0, 0.5, 0.25];
                if let Some(h) = self.noise.denoised(&ne.h, self.params.gradient, v, &fractions, noise::STEP_KEEP) {
                    ne.h = h;
                }
            }
        }
        self.solve(ne, None, rms, q)
    }

    /// The correction one image alone predicts at full resolution (averaging `frames`
    /// frames), the servo left exactly as it was: its iteration count, level schedule, damping
    /// and noise model (the work buffers it overwrites are rewritten by every step). The
    /// loop's evidence from the fine frames one by one, at rest ([`crate::precision::EndCheck`]).
    /// None away from full resolution, while global steps remain, or for a mapped feature
    /// (whose schedule a step advances).
    pub fn correction_of(&mut self, current: &ImageF32, q: &Pose, frames: u32) -> Option<Vector6<f64>> {
        if self.active != 0 || self.global_left > 0 || self.mapped.is_some() {
            return None;
        }
        let kept = (self.iterations, self.level_iterations, self.mu, self.last_cost, self.noise.clone());
        self.noise.set_current_frames(frames);
        let correction = self.step(current, q).correction;
        (self.iterations, self.level_iterations, self.mu, self.last_cost, self.noise) = kept;
        Some(correction)
    }

    /// The law on normal equations `ne` (camera-twist space): the step, its correction and
    /// predicted image motion, the level schedule. `pixel`: the pixels' own H_L and Σ|∇I|²
    /// for the motion when `ne` is a mapped feature's.
    fn solve(&mut self, ne: NormalEquations, pixel: Option<NormalEquations>, rms: f64, q: &Pose) -> StepReport {
        let m = self.geometry.eye.camera_twist_from_pose_rate(q);
        let mt = m.transpose();
        let (h, jte) = (mt * ne.h * m, -(mt * ne.g));
        let cost = ne.cost / ne.n.max(1) as f64;

        if let Law::LevenbergMarquardt { adaptive: Some(a), .. } = self.params.law {
            if let Some(last) = self.last_cost {
                self.mu = a.update(self.mu, cost > last);
            }
        }
        self.last_cost = Some(cost);
        let mu = match self.params.law {
            Law::GaussNewton => 0.0,
            Law::LevenbergMarquardt { .. } => self.mu,
        };
        let mut step = match self.params.damping {
            control::Damping::Camera => control::step_camera_damped(&ne.h, &m, &jte, mu, self.params.lambda),
            control::Damping::Pose => control::step(&h, &jte, mu, self.params.lambda),
        };
        let correction = control::step(&h, &jte, 0.0, 1.0);
        let scale = control::saturate(&mut step, &self.params.max_step);
        let (h_px, grad2) = pixel.map_or((h, ne.grad2), |p| (mt * p.h * m, p.grad2));
        let motion2 = (step.transpose() * h_px * step)[(0, 0)];
        let motion_px = (2.0 * motion2.max(0.0) / grad2.max(1e-30)).sqrt();

        let level = self.active;
        self.level_iterations += 1;
        if self.active > 0
            && (motion_px < self.params.level_switch_px || self.level_iterations >= self.params.level_max_iterations)
        {
            self.active -= 1;
            self.level_iterations = 0;
            self.last_cost = None;
        }
        StepReport { step, correction, rms, motion_px, level, mu, saturated: scale < 1.0 }
    }
}

impl Servo {
    /// A mixture's schedule after an iteration of cost |e|² `cost`: the report names the
    /// extensions left as its level (0 at the last, where the loop may end a run), then the
    /// schedule moves on when its rule says so ([`Mapped::advance_schedule`]).
    fn advance_mixture(&mut self, report: &mut StepReport, cost: f64) {
        let Feature::Pgm { switch_after, .. } = self.params.feature else { return };
        let Some(mapped) = self.mapped.as_deref_mut() else { return };
        report.level = mapped.coarser_levels().unwrap_or(0);
        let rule = ScheduleRule {
            switch_after,
            lambda: self.params.lambda,
            level_switch_px: self.params.level_switch_px,
            level_max_iterations: self.params.level_max_iterations,
        };
        let planes = self.levels[0].rows.as_ref().expect("a mapped feature keeps L_I*'s planes").planes();
        if mapped.advance_schedule(cost, report.motion_px, self.iterations, &rule, planes) {
            self.last_cost = None;
        }
    }
}

pub(crate) fn depth_field(geometry: &Geometry, params: &ServoParams, q: &Pose) -> DepthField {
    let plane = geometry.camera.depth_field(&geometry.camera_from_specimen(q));
    match params.depth {
        DepthModel::Plane => plane,
        DepthModel::Constant => {
            let z = plane.c; // at the principal point x = y = 0
            DepthField { a: 0.0, b: 0.0, c: z }
        }
    }
}

// The photometric model lives in its own module; its functions stay reachable from here.
pub use crate::photometric::{affine_fit, affine_fit_bounded, affine_into, roi_rms, roi_rms_affine};
