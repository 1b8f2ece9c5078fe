//! The normal equations accumulated over a ROI, eight lanes at a time: the interaction rows of
//! eight pixels of a row ([`RowAcc`]), f32 along a row and f64 across rows ([`Partial`]), row
//! bands in parallel added in band order ([`combine`]), from materialised gradient images
//! ([`accumulate_defocused`]); [`crate::mean_matrix`] feeds the same accumulators from the raw
//! images.

// Lane loops index several arrays in step: that form is what the compiler vectorises.
#![allow(clippy::needless_range_loop)]

use super::NormalEquations;
use crate::camera::{CameraModel, DepthField, Projection};
use crate::filters::Roi;
use crate::image::ImageF32;
use nalgebra::{Matrix6, Vector6};

pub(crate) const LANES: usize = 8;

/// Interaction rows of eight pixels of one row, lane by lane.
#[inline(always)]
fn rows8(
    perspective: bool,
    ix: &[f32; LANES],
    iy: &[f32; LANES],
    x: &[f32; LANES],
    y: f32,
    dz: &[f32; LANES],
) -> [[f32; LANES]; 6] {
    let mut l = [[0f32; LANES]; 6];
    if perspective {
        for k in 0..LANES {
            let (gx, gy, xx, iz) = (ix[k], iy[k], x[k], dz[k]);
            l[0][k] = gx * iz;
            l[1][k] = gy * iz;
            l[2][k] = -(xx * gx + y * gy) * iz;
            l[3][k] = -xx * y * gx - (1.0 + y * y) * gy;
            l[4][k] = (1.0 + xx * xx) * gx + xx * y * gy;
            l[5][k] = xx * gy - y * gx;
        }
    } else {
        for k in 0..LANES {
            let (gx, gy, xx, z) = (ix[k], iy[k], x[k], dz[k]);
            l[0][k] = gx;
            l[1][k] = gy;
            l[2][k] = 0.0;
            l[3][k] = -z * gy;
            l[4][k] = z * gx;
            l[5][k] = xx * gy - y * gx;
        }
    }
    l
}

/// Adds the defocus term to eight rows ([`crate::defocus`]): ∂I/∂Z · (0, 0, −1, −Y, X, 0) with
/// (X, Y) = (x, y) / (1/Z) under perspective (`dz` holds 1/Z) and (x, y) under parallel projection.
#[inline(always)]
fn add_defocus8(
    rows: &mut [[f32; LANES]; 6],
    perspective: bool,
    xs: &[f32; LANES],
    y: f32,
    dz: &[f32; LANES],
    didz: &[f32; LANES],
) {
    for k in 0..LANES {
        let z = if perspective { 1.0 / dz[k] } else { 1.0 };
        let (xx, yy) = (xs[k] * z, y * z);
        rows[2][k] -= didz[k];
        rows[3][k] -= didz[k] * yy;
        rows[4][k] += didz[k] * xx;
    }
}

/// Lane accumulators of one row: the 21 upper-triangle entries of H_L, g_L, Σe², Σ|∇I|².
pub(crate) struct RowAcc {
    h: [[f32; LANES]; 21],
    g: [[f32; LANES]; 6],
    cost: [f32; LANES],
    grad2: [f32; LANES],
}

impl RowAcc {
    pub(crate) fn new() -> Self {
        RowAcc { h: [[0.0; LANES]; 21], g: [[0.0; LANES]; 6], cost: [0.0; LANES], grad2: [0.0; LANES] }
    }

    /// Adds eight pixels: gradients in grey levels per pixel, x normalised, depth term, error.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn add(
        &mut self,
        perspective: bool,
        (px, py): (f32, f32),
        gx: &[f32; LANES],
        gy: &[f32; LANES],
        xs: &[f32; LANES],
        y: f32,
        dz: &[f32; LANES],
        e: &[f32; LANES],
        defocus: Option<&[f32; LANES]>,
    ) {
        let mut ix = [0f32; LANES];
        let mut iy = [0f32; LANES];
        for l in 0..LANES {
            ix[l] = px * gx[l];
            iy[l] = py * gy[l];
            self.grad2[l] += gx[l] * gx[l] + gy[l] * gy[l];
            self.cost[l] += e[l] * e[l];
        }
        let mut rows = rows8(perspective, &ix, &iy, xs, y, dz);
        if let Some(d) = defocus {
            add_defocus8(&mut rows, perspective, xs, y, dz, d);
        }
        let mut m = 0;
        for r in 0..6 {
            for c in r..6 {
                for l in 0..LANES {
                    self.h[m][l] += rows[r][l] * rows[c][l];
                }
                m += 1;
            }
            for l in 0..LANES {
                self.g[r][l] += rows[r][l] * e[l];
            }
        }
    }
}

/// Eight lanes from `v[i..]`, zero-padded past the end (a plain load for full chunks).
#[inline(always)]
pub(crate) fn lanes(v: &[f32], i: usize) -> [f32; LANES] {
    match v.get(i..i + LANES) {
        Some(s) => s.try_into().expect("eight lanes"),
        None => {
            let mut a = [0f32; LANES];
            let rest = &v[i..];
            a[..rest.len()].copy_from_slice(rest);
            a
        }
    }
}

/// Accumulates the normal equations over `roi` from the gradient images `gx`, `gy` (grey levels
/// per pixel, see [`crate::filters::gradient`]) and the error `cur - des`, with the depth of
/// the specimen plane `depth`. Overwrites `out`.
/// Per-pixel weights w, when given, come as sqrt(w) (an M-estimator's): each pixel then adds
/// w L_IᵀL_I to H_L, w L_Iᵀe to g_L and w e² to the cost.
#[allow(clippy::too_many_arguments)]
pub fn accumulate_weighted(
    cam: &CameraModel,
    depth: &DepthField,
    roi: &Roi,
    gx: &ImageF32,
    gy: &ImageF32,
    cur: &ImageF32,
    des: &ImageF32,
    sqrt_w: Option<&ImageF32>,
    out: &mut NormalEquations,
) {
    // Row bands in parallel (crate::par), each summing its rows in order; the bands' sums
    // are then added in band order, so the result does not depend on the core count.
    accumulate_defocused(cam, depth, roi, gx, gy, None, cur, des, sqrt_w, out);
}

/// [`accumulate_weighted`] with the defocus term: `didz` holds ∂I/∂Z per pixel (grey levels per
/// metre, [`crate::defocus::didz_into`]), added to every interaction row as
/// ∂I/∂Z · (0, 0, −1, −Y, X, 0).
#[allow(clippy::too_many_arguments)]
pub fn accumulate_defocused(
    cam: &CameraModel,
    depth: &DepthField,
    roi: &Roi,
    gx: &ImageF32,
    gy: &ImageF32,
    didz: Option<&ImageF32>,
    cur: &ImageF32,
    des: &ImageF32,
    sqrt_w: Option<&ImageF32>,
    out: &mut NormalEquations,
) {
    let parts = crate::par::map_bands(roi.y0..roi.y1, &|rows| {
        accumulate_rows(cam, depth, roi, rows, gx, gy, didz, cur, des, sqrt_w)
    });
    *out = combine(&parts, roi.count());
}

/// What every row of an accumulation shares: the projection, the focal lengths (pixels) as
/// f32, the step of x per pixel, x at the ROI's first column, and the depth's slope along x.
pub(crate) struct RowGeometry {
    pub(crate) perspective: bool,
    pub(crate) p: (f32, f32),
    pub(crate) dx: f32,
    pub(crate) x0: f32,
    pub(crate) da: f32,
}

impl RowGeometry {
    pub(crate) fn new(cam: &CameraModel, depth: &DepthField, roi: &Roi) -> Self {
        let k = &cam.intrinsics;
        RowGeometry {
            perspective: cam.projection == Projection::Perspective,
            p: (k.px as f32, k.py as f32),
            dx: (1.0 / k.px) as f32,
            x0: ((roi.x0 as f64 - k.u0) / k.px) as f32,
            da: depth.a as f32,
        }
    }
}

/// One band's sums of the normal equations.
#[derive(Clone, Copy, Default)]
pub(crate) struct Partial {
    pub(crate) h: [f64; 21],
    pub(crate) g: [f64; 6],
    pub(crate) cost: f64,
    pub(crate) grad2: f64,
}

impl Partial {
    /// Adds one row's lane sums.
    pub(crate) fn add_row(&mut self, acc: &RowAcc) {
        for m in 0..21 {
            self.h[m] += acc.h[m].iter().map(|&v| v as f64).sum::<f64>();
        }
        for r in 0..6 {
            self.g[r] += acc.g[r].iter().map(|&v| v as f64).sum::<f64>();
        }
        self.cost += acc.cost.iter().map(|&v| v as f64).sum::<f64>();
        self.grad2 += acc.grad2.iter().map(|&v| v as f64).sum::<f64>();
    }
}

/// The normal equations from the bands' partial sums, added in band order.
pub(crate) fn combine(parts: &[Partial], n: usize) -> NormalEquations {
    let mut t = Partial::default();
    for p in parts {
        for m in 0..21 {
            t.h[m] += p.h[m];
        }
        for r in 0..6 {
            t.g[r] += p.g[r];
        }
        t.cost += p.cost;
        t.grad2 += p.grad2;
    }
    let mut hm = Matrix6::zeros();
    let mut m = 0;
    for r in 0..6 {
        for c in r..6 {
            hm[(r, c)] = t.h[m];
            hm[(c, r)] = t.h[m];
            m += 1;
        }
    }
    NormalEquations { h: hm, g: Vector6::from(t.g), cost: t.cost, grad2: t.grad2, n }
}

/// The sums of [`accumulate_weighted`] over `rows` of the ROI.
#[allow(clippy::too_many_arguments)]
fn accumulate_rows(
    cam: &CameraModel,
    depth: &DepthField,
    roi: &Roi,
    rows: std::ops::Range<usize>,
    gx: &ImageF32,
    gy: &ImageF32,
    didz: Option<&ImageF32>,
    cur: &ImageF32,
    des: &ImageF32,
    sqrt_w: Option<&ImageF32>,
) -> Partial {
    let RowGeometry { perspective, p, dx, x0, da } = RowGeometry::new(cam, depth, roi);
    let k = &cam.intrinsics;
    let w = gx.width;
    let mut out = Partial::default();
    let n = roi.x1 - roi.x0;
    let mut offs = [0f32; LANES];
    for (l, o) in offs.iter_mut().enumerate() {
        *o = l as f32;
    }
    for v in rows {
        let y = (v as f64 - k.v0) / k.py;
        let dc = (depth.b * y + depth.c) as f32;
        let r = v * w + roi.x0..v * w + roi.x1;
        let rw = sqrt_w.map(|w| &w.data[r.clone()]);
        let rdz = didz.map(|d| &d.data[r.clone()]);
        let (rgx, rgy, rc, rd) = (&gx.data[r.clone()], &gy.data[r.clone()], &cur.data[r.clone()], &des.data[r]);
        let mut acc = RowAcc::new();
        let mut i = 0;
        while i < n {
            let (mut cgx, mut cgy) = (lanes(rgx, i), lanes(rgy, i));
            let (cc, cd) = (lanes(rc, i), lanes(rd, i));
            let cw = match rw {
                Some(rw) => lanes(rw, i),
                None => [1.0; LANES],
            };
            let mut xs = [0f32; LANES];
            let mut dz = [0f32; LANES];
            let mut e = [0f32; LANES];
            for l in 0..LANES {
                xs[l] = x0 + (i as f32 + offs[l]) * dx;
                dz[l] = da * xs[l] + dc;
                e[l] = (cc[l] - cd[l]) * cw[l];
                cgx[l] *= cw[l];
                cgy[l] *= cw[l];
            }
            // Lanes past the row's end have zero gradient and error: they add nothing.
            let cdz = rdz.map(|d| {
                let mut c = lanes(d, i);
                for l in 0..LANES {
                    c[l] *= cw[l];
                }
                c
            });
            acc.add(perspective, p, &cgx, &cgy, &xs, y as f32, &dz, &e, cdz.as_ref());
            i += LANES;
        }
        out.add_row(&acc);
    }
    out
}
