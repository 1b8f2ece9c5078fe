//! Compressed photometric features: a linear map of the image over the ROI to k coefficients,
//! s = Φ (I − μ), with Φ a k × N matrix of orthonormal rows (ViSP's `vpLuminanceMapping`,
//! lagadic/visp PR #1359). Its interaction matrix is L_s = Φ L_I, L_I the N × 6 stack of
//! eq. 14 (`vpLuminanceDCT::interaction`, `vpLuminancePCA::interaction`), and the law is the
//! seed's eq. 3 / 15 on e = s − s* in place of e = I − I*.
//!
//! What lives where: the DCT's lowest frequencies in zigzag order ([`dct`]); a basis learned
//! from images around the desired pose ([`pca`]); photometric moments, whose features are a
//! nonlinear function of six linear ones and whose set holds θx and θy ([`moments`]); here the choice between them ([`Mapping`])
//! and the per-iteration work ([`Mapped`]): L_I as six planes ([`crate::feature::fill_planes`]),
//! each projected by Φ, the normal equations L_sᵀL_s, L_sᵀe written into buffers allocated once.
//!
//! Since Φ's rows are orthonormal, white pixel noise of variance σ² is white in s with the
//! same σ², so the precision bound is σ √diag((J_sᵀJ_s)⁻¹) with J_s = −L_s M: the pixel
//! formula with L_s for L_I ([`crate::precision`]). It is larger than the luminance bound:
//! the k coefficients keep only part of the image's information.

pub mod dct;
pub mod moments;
pub mod pca;

use crate::feature::NormalEquations;
use crate::filters::Roi;
use crate::image::ImageF32;
use nalgebra::{Matrix4, Matrix6, Vector6};

pub use dct::Dct;
pub use moments::Moments;
pub use pca::{Pca, PcaError};

/// A linear map of the ROI's pixels.
#[derive(Clone, Debug)]
pub enum Mapping {
    Dct(Dct),
    Pca(Pca),
    /// The six raw weighted moments; the features are a function of them ([`moments`]).
    Moments(Moments),
}

impl Mapping {
    /// k, the feature's length.
    pub fn size(&self) -> usize {
        match self {
            Mapping::Dct(d) => d.size(),
            Mapping::Pca(p) => p.size(),
            Mapping::Moments(_) => moments::ORDERS.len(),
        }
    }

    /// The pose axes the feature does not observe and the servo holds (θx, θy for moments).
    pub fn held(&self) -> [bool; 6] {
        match self {
            Mapping::Moments(_) => [false, false, false, true, true, false],
            _ => [false; 6],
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
    /// L_s* (the matrix at the desired image), k rows of 6 (the raw moments' for moments).
    ls_desired: Vec<[f64; 6]>,
    /// H_s* = L_s*ᵀ L_s* of the features the law uses (whitened, for moments).
    desired_h: Matrix6<f64>,
    /// For moments: the whitening of the features at the desired moments.
    whitening: Option<Matrix4<f64>>,
    /// A PCA feature's eight projections of one pass (sized once, on first use).
    fused: Vec<f64>,
}

impl Mapped {
    /// The work for `mapping` over `roi`, with L_s* from the desired image `desired` and its
    /// planes (`desired_planes`, [`crate::feature::fill_planes`]'s layout).
    pub fn new(mut mapping: Mapping, roi: Roi, desired: &ImageF32, desired_planes: &[f32]) -> Self {
        let k = mapping.size();
        let n = roi.count();
        let mut ls_desired = vec![[0.0; 6]; k];
        let mut column = vec![0.0; k];
        project_planes(&mut mapping, &roi, desired_planes, &mut column, &mut ls_desired);
        let mut s_des = vec![0.0; k];
        mapping.project_image(desired, &roi, &mut s_des);
        let (desired_h, whitening) = match &mapping {
            Mapping::Moments(mo) => {
                let w = mo.whitening(&s_des);
                let (_, d) = mo.features(&s_des, s_des[0]);
                let l = w * d * raw_matrix(&ls_desired);
                (l.transpose() * l, Some(w))
            }
            _ => (normal_of(&ls_desired), None),
        };
        Mapped {
            mapping,
            roi,
            planes: vec![0.0; 6 * n],
            s_cur: vec![0.0; k],
            s_des,
            column,
            ls: vec![[0.0; 6]; k],
            ls_desired,
            desired_h,
            whitening,
            fused: Vec::with_capacity(8 * k),
        }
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
            let a_star = self.s_des[0];
            let (f_cur, d_cur) = mo.features(&self.s_cur, a_star);
            let (f_des, d_des) = mo.features(&self.s_des, a_star);
            let d = if at_desired.is_some() { d_des } else { d_cur };
            let mut e = nalgebra::Vector4::from_fn(|i, _| f_cur[i] - f_des[i]);
            // α is defined modulo π.
            e[3] = (e[3] + std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::PI) - std::f64::consts::FRAC_PI_2;
            let e = w * e;
            let l = w * d * raw_matrix(&self.ls);
            return NormalEquations {
                h: l.transpose() * l,
                g: l.transpose() * e,
                cost: e.norm_squared(),
                grad2: 0.0,
                n: 4,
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

/// The six raw moments' L_m as a matrix.
fn raw_matrix(ls: &[[f64; 6]]) -> Matrix6<f64> {
    Matrix6::from_fn(|r, c| ls[r][c])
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
