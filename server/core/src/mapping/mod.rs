//! Compressed photometric features: a linear map of the image over the ROI to k coefficients,
//! s = Φ (I − μ), with Φ a k × N matrix of orthonormal rows (ViSP's `vpLuminanceMapping`,
//! lagadic/visp PR #1359). Its interaction matrix is L_s = Φ L_I, L_I the N × 6 stack of
//! eq. 14 (`vpLuminanceDCT::interaction`, `vpLuminancePCA::interaction`), and the law is the
//! seed's eq. 3 / 15 on e = s − s* in place of e = I − I*.
//!
//! What lives where: the DCT's lowest frequencies in zigzag order ([`dct`]), and in the same
//! form the lowest discrete orthogonal moments, whose 1-D bases are in [`tchebichef`],
//! [`krawtchouk`] and [`hahn`] (the last two weighted, normalised by [`weighted`]); a basis learned
//! from images around the desired pose ([`pca`]); photometric moments, whose features are a
//! nonlinear function of eleven linear ones ([`moments`]); photometric
//! Gaussian mixtures, the image smoothed at a schedule of extensions ([`pgm`]); here the choice
//! between them ([`Mapping`])
//! and the per-iteration work ([`Mapped`]): L_I as six planes ([`crate::feature::fill_planes`]),
//! each projected by Φ, the normal equations L_sᵀL_s, L_sᵀe written into buffers allocated once.
//!
//! Since Φ's rows are orthonormal, white pixel noise of variance σ² is white in s with the
//! same σ², so the precision bound is σ √diag((J_sᵀJ_s)⁻¹) with J_s = −L_s M: the pixel
//! formula with L_s for L_I ([`crate::precision`]). It is larger than the luminance bound:
//! the k coefficients keep only part of the image's information.

pub mod dct;
pub mod hahn;
pub mod krawtchouk;
pub mod moments;
pub mod pca;
pub mod pgm;
pub mod tchebichef;
pub mod weighted;

use crate::feature::NormalEquations;
use crate::filters::Roi;
use crate::image::ImageF32;
use nalgebra::{Matrix6, SMatrix, Vector6};

pub use dct::Dct;
pub use moments::Moments;
pub use pca::{Pca, PcaError};
pub use pgm::Pgm;

/// A linear map of the ROI's pixels.
#[derive(Clone, Debug)]
pub enum Mapping {
    Dct(Dct),
    Pca(Pca),
    /// The ten raw weighted moments and the region's brightness; the features are a function of
    /// them ([`moments`]).
    Moments(Moments),
    /// Photometric Gaussian mixtures at a schedule of extensions ([`pgm`]).
    Pgm(Pgm),
}

impl Mapping {
    /// k, the feature's length.
    pub fn size(&self) -> usize {
        match self {
            Mapping::Dct(d) => d.size(),
            Mapping::Pca(p) => p.size(),
            Mapping::Moments(_) => moments::LINEAR,
            Mapping::Pgm(g) => g.size(),
        }
    }

    /// The largest k of any level (a mixture's finest extension; k for the others).
    pub fn max_size(&self) -> usize {
        match self {
            Mapping::Pgm(g) => g.max_size(),
            _ => self.size(),
        }
    }

    /// s = Φ (I − μ) of a full image over `roi`.
    pub fn project_image(&mut self, img: &ImageF32, roi: &Roi, out: &mut [f64]) {
        let w = img.width;
        let row = |i: usize| &img.data[(roi.y0 + i) * w + roi.x0..(roi.y0 + i) * w + roi.x1];
        self.project(roi, row, true, out);
    }

    /// Φ p of a plane over the ROI (its pixels in row order, as [`crate::feature::fill_planes`]
    /// writes them): linear, no mean taken off.
    pub fn project_plane(&mut self, plane: &[f32], roi: &Roi, out: &mut [f64]) {
        let cols = roi.x1 - roi.x0;
        self.project(roi, |i| &plane[i * cols..(i + 1) * cols], false, out);
    }

    fn project<'a>(&mut self, roi: &Roi, row: impl Fn(usize) -> &'a [f32], centred: bool, out: &mut [f64]) {
        match self {
            Mapping::Dct(d) => d.project(row, out),
            Mapping::Pca(p) => p.project(roi.y1 - roi.y0, roi.x1 - roi.x0, row, centred, out),
            Mapping::Moments(m) => m.project(roi.y1 - roi.y0, roi.x1 - roi.x0, row, out),
            Mapping::Pgm(g) => g.project(row, out),
        }
    }
}

/// The mapped feature's work: its buffers, allocated once, and L_s* at the desired image.
#[derive(Clone, Debug)]
pub struct Mapped {
    mapping: Mapping,
    roi: Roi,
    /// L_I's six planes at the image the matrix is taken at.
    planes: Vec<f32>,
    s_cur: Vec<f64>,
    s_des: Vec<f64>,
    /// One column of L_s.
    column: Vec<f64>,
    /// L_s, k rows of 6.
    ls: Vec<[f64; 6]>,
    /// L_s* (the matrix at the desired image), k rows of 6 (the linear measurements' for moments).
    ls_desired: Vec<[f64; 6]>,
    /// H_s* = L_s*ᵀ L_s* of the features the law uses (whitened, for moments).
    desired_h: Matrix6<f64>,
    /// For moments: the whitening of the features at the desired moments.
    whitening: Option<Matrix6<f64>>,
    /// A PCA feature's eight projections of one pass (sized once, on first use).
    fused: Vec<f64>,
    /// A mixture's iterations at its extension, and its last cost there.
    level_iterations: usize,
    last_cost: Option<f64>,
}

/// When a mixture moves to its next extension ([`Mapped::advance_schedule`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScheduleRule {
    pub switch_after: usize,
    /// The law's gain λ, which scales the authors' threshold.
    pub lambda: f64,
    pub level_switch_px: f64,
    pub level_max_iterations: usize,
}

/// The information A (L_sᵀ ΦΦᵀ L_s)⁻¹ A, A = L_sᵀL_s, whose inverse is the sandwich covariance
/// per unit pixel variance of the least-squares estimate on s = Φ I ([`pgm`]).
fn sandwich_information(g: &Pgm, ls: &[[f64; 6]]) -> Matrix6<f64> {
    let a = normal_of(ls);
    let back: Vec<Vec<f64>> = (0..6)
        .map(|c| {
            let col: Vec<f64> = ls.iter().map(|r| r[c]).collect();
            g.adjoint(&col)
        })
        .collect();
    let b = Matrix6::from_fn(|r, c| back[r].iter().zip(&back[c]).map(|(x, y)| x * y).sum());
    match b.try_inverse() {
        Some(bi) => a * bi * a,
        None => Matrix6::zeros(),
    }
}

impl Mapped {
    /// The work for `mapping` over `roi`, with L_s* from the desired image `desired` and its
    /// planes (`desired_planes`, [`crate::feature::fill_planes`]'s layout).
    pub fn new(mut mapping: Mapping, roi: Roi, desired: &ImageF32, desired_planes: &[f32]) -> Self {
        let k = mapping.size();
        let n = roi.count();
        // Sized for the largest level (a mixture's finest), resized within that capacity.
        let cap = mapping.max_size();
        let sized = |len: usize| {
            let mut v = Vec::with_capacity(cap);
            v.resize(len, 0.0);
            v
        };
        let mut ls_desired = Vec::with_capacity(cap);
        ls_desired.resize(k, [0.0; 6]);
        let mut column = sized(k);
        let mut s_des = sized(k);
        let mut pgm_h = None;
        if let Mapping::Pgm(g) = &mut mapping {
            // The bound is the finest extension's, where the run ends.
            let start = g.level();
            g.set_level(g.schedule().len() - 1);
            let kf = g.size();
            column.resize(kf, 0.0);
            ls_desired.resize(kf, [0.0; 6]);
            project_planes(&mut mapping, &roi, desired_planes, &mut column, &mut ls_desired);
            let Mapping::Pgm(g) = &mut mapping else { unreachable!("a mixture") };
            pgm_h = Some(sandwich_information(g, &ls_desired));
            g.set_level(start);
            column.resize(k, 0.0);
            ls_desired.resize(k, [0.0; 6]);
        }
        project_planes(&mut mapping, &roi, desired_planes, &mut column, &mut ls_desired);
        mapping.project_image(desired, &roi, &mut s_des);
        let (desired_h, whitening) = match &mapping {
            Mapping::Moments(mo) => {
                let w = mo.whitening(&s_des);
                let (_, d) = mo.features(&s_des, Moments::area(&s_des));
                let l = w * d * raw_matrix(&ls_desired);
                (l.transpose() * l, Some(w))
            }
            Mapping::Pgm(_) => (pgm_h.expect("computed above"), None),
            _ => (normal_of(&ls_desired), None),
        };
        let mut ls = Vec::with_capacity(cap);
        ls.resize(k, [0.0; 6]);
        Mapped {
            roi,
            planes: vec![0.0; 6 * n],
            s_cur: sized(k),
            s_des,
            column,
            ls,
            ls_desired,
            desired_h,
            whitening,
            fused: Vec::with_capacity(if matches!(mapping, Mapping::Pca(_)) { 8 * k } else { 0 }),
            level_iterations: 0,
            last_cost: None,
            mapping,
        }
    }

    /// A mixture's levels still coarser than its last (0 at the finest extension, where the
    /// bound holds; None for the other features): the loop treats it as a pyramid level.
    pub fn coarser_levels(&self) -> Option<usize> {
        match &self.mapping {
            Mapping::Pgm(g) => Some(g.schedule().len() - 1 - g.level()),
            _ => None,
        }
    }

    /// A mixture's schedule after an iteration whose cost (|e|²) was `cost` and predicted image
    /// motion `motion_px` (full-resolution pixels), `iterations` into the run: the next
    /// extension when (the authors' rule, `PGMPerspVS_levels.cpp`) the run has had
    /// `switch_after` iterations and the cost changed by at most λ·5·10⁻⁴ of the last one;
    /// or (as the pyramid's) the step moves the image less than `level_switch_px` × λ_g or the
    /// level has had `level_max_iterations`. `desired_planes` give the new L_s*. True when it
    /// moved on.
    pub fn advance_schedule(
        &mut self,
        cost: f64,
        motion_px: f64,
        iterations: usize,
        rule: &ScheduleRule,
        desired_planes: &[f32],
    ) -> bool {
        let Mapping::Pgm(g) = &self.mapping else { return false };
        if g.level() + 1 >= g.schedule().len() {
            return false;
        }
        self.level_iterations += 1;
        let settled = self
            .last_cost
            .is_some_and(|last| iterations >= rule.switch_after && (cost - last).abs() <= rule.lambda * 5e-4 * last);
        self.last_cost = Some(cost);
        let smooth = motion_px < rule.level_switch_px * g.lambda();
        if !(settled || smooth || self.level_iterations >= rule.level_max_iterations) {
            return false;
        }
        let Mapping::Pgm(g) = &mut self.mapping else { unreachable!("a mixture") };
        g.set_level(g.level() + 1);
        let k = g.size();
        self.level_iterations = 0;
        // The cost at one extension is not comparable with another's.
        self.last_cost = None;
        self.s_cur.resize(k, 0.0);
        self.s_des.resize(k, 0.0);
        self.column.resize(k, 0.0);
        self.ls.resize(k, [0.0; 6]);
        self.ls_desired.resize(k, [0.0; 6]);
        project_planes(&mut self.mapping, &self.roi, desired_planes, &mut self.column, &mut self.ls_desired);
        true
    }

    pub fn mapping(&self) -> &Mapping {
        &self.mapping
    }

    /// The planes buffer to fill with L_I where the matrix is taken (current or mean image).
    pub fn planes_mut(&mut self) -> &mut [f32] {
        &mut self.planes
    }

    /// L_s* = Φ L_I*, k rows of 6 (camera-twist space).
    pub fn desired_interaction(&self) -> &[[f64; 6]] {
        &self.ls_desired
    }

    /// H_s* = L_s*ᵀ L_s* (camera-twist space) of the features the law uses: the precision
    /// bound's matrix.
    pub fn desired_h(&self) -> Matrix6<f64> {
        self.desired_h
    }

    /// The normal equations on e = s(cur) − s(des): H = L_sᵀL_s, g = L_sᵀe, cost |e|², n = k;
    /// L_s from the planes filled through [`Self::planes_mut`], or L_s* times `gain` when
    /// `at_desired` (the desired image's matrix, scaled as the photometric model scales it).
    pub fn normal_equations(&mut self, cur: &ImageF32, des: &ImageF32, at_desired: Option<f64>) -> NormalEquations {
        if matches!(self.mapping, Mapping::Pca(_)) && at_desired.is_none() {
            self.project_pca_fused(cur, des);
        } else {
            self.project_each(cur, des, at_desired);
        }
        self.solve_features(at_desired)
    }

    /// A PCA feature's eight projections (current, desired, L_I's six planes) in one pass.
    fn project_pca_fused(&mut self, cur: &ImageF32, des: &ImageF32) {
        let Mapping::Pca(p) = &self.mapping else { unreachable!("a pca mapping") };
        let roi = self.roi;
        let (rows, cols, n, k) = (roi.y1 - roi.y0, roi.x1 - roi.x0, roi.count(), p.size());
        fn image<'a>(im: &'a ImageF32, roi: &Roi) -> pca::Source<'a> {
            pca::Source { data: &im.data, stride: im.width, x0: roi.x0, y0: roi.y0, centred: true }
        }
        let planes = &self.planes;
        let plane =
            |c: usize| pca::Source { data: &planes[c * n..(c + 1) * n], stride: cols, x0: 0, y0: 0, centred: false };
        let sources = [image(cur, &roi), image(des, &roi), plane(0), plane(1), plane(2), plane(3), plane(4), plane(5)];
        self.fused.resize(8 * k, 0.0);
        p.project_all(rows, cols, &sources, &mut self.fused);
        self.s_cur.copy_from_slice(&self.fused[..k]);
        self.s_des.copy_from_slice(&self.fused[k..2 * k]);
        for (r, row) in self.ls.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = self.fused[(2 + c) * k + r];
            }
        }
    }

    fn project_each(&mut self, cur: &ImageF32, des: &ImageF32, at_desired: Option<f64>) {
        let roi = self.roi;
        self.mapping.project_image(cur, &roi, &mut self.s_cur);
        self.mapping.project_image(des, &roi, &mut self.s_des);
        match at_desired {
            Some(gain) => {
                for (dst, src) in self.ls.iter_mut().zip(&self.ls_desired) {
                    *dst = src.map(|v| v * gain);
                }
            }
            None => project_planes(&mut self.mapping, &roi, &self.planes, &mut self.column, &mut self.ls),
        }
    }

    /// The normal equations from the projections [`Self::normal_equations`] made.
    fn solve_features(&self, at_desired: Option<f64>) -> NormalEquations {
        if let (Mapping::Moments(mo), Some(w)) = (&self.mapping, self.whitening) {
            // s = f(m): e = W (f(m) − f(m*)), L = W ∂f/∂m L_m, ∂f/∂m where the matrix is taken.
            let a_star = Moments::area(&self.s_des);
            let (f_cur, d_cur) = mo.features(&self.s_cur, a_star);
            let (f_des, d_des) = mo.features(&self.s_des, a_star);
            let d = if at_desired.is_some() { d_des } else { d_cur };
            let mut e = Vector6::from_fn(|i, _| f_cur[i] - f_des[i]);
            // α is defined modulo π.
            e[3] = (e[3] + std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::PI) - std::f64::consts::FRAC_PI_2;
            let e = w * e;
            let l = w * d * raw_matrix(&self.ls);
            return NormalEquations {
                h: l.transpose() * l,
                g: l.transpose() * e,
                cost: e.norm_squared(),
                grad2: 0.0,
                n: 6,
            };
        }
        let mut g = Vector6::zeros();
        let mut cost = 0.0;
        for ((row, &c), &d) in self.ls.iter().zip(&self.s_cur).zip(&self.s_des) {
            let e = c - d;
            cost += e * e;
            for (gi, &l) in g.iter_mut().zip(row) {
                *gi += l * e;
            }
        }
        NormalEquations { h: normal_of(&self.ls), g, cost, grad2: 0.0, n: self.ls.len() }
    }
}

/// L_s's six columns, Φ times each plane.
fn project_planes(mapping: &mut Mapping, roi: &Roi, planes: &[f32], column: &mut [f64], ls: &mut [[f64; 6]]) {
    let n = roi.count();
    for c in 0..6 {
        mapping.project_plane(&planes[c * n..(c + 1) * n], roi, column);
        for (row, &v) in ls.iter_mut().zip(column.iter()) {
            row[c] = v;
        }
    }
}

/// Σ a_i b_i in eight f32 lanes (the form the compiler vectorises), added up in f64.
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f64 {
    const L: usize = 8;
    let n = a.len().min(b.len());
    let mut acc = [0f32; L];
    let (ca, cb) = (a[..n].chunks_exact(L), b[..n].chunks_exact(L));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..L {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(&x, &y)| x as f64 * y as f64).sum();
    acc.iter().map(|&v| v as f64).sum::<f64>() + tail
}

/// The moments' linear measurements' L_m as a matrix.
fn raw_matrix(ls: &[[f64; 6]]) -> SMatrix<f64, { moments::LINEAR }, 6> {
    SMatrix::from_fn(|r, c| ls[r][c])
}

fn normal_of(ls: &[[f64; 6]]) -> Matrix6<f64> {
    let mut h = Matrix6::zeros();
    for row in ls {
        for r in 0..6 {
            for c in 0..6 {
                h[(r, c)] += row[r] * row[c];
            }
        }
    }
    h
}
