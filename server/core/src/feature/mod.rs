//! The photometric feature and its interaction matrix (eq. 8, 10-14).
//!
//! For a pixel at normalised coordinates (x, y) with image gradient (I_x, I_y) in grey levels
//! per normalised unit (I_x = p_x ∂I/∂u, I_y = p_y ∂I/∂v), the interaction row is
//! L_I = -(I_x L_x + I_y L_y) (eq. 13) with L_x, L_y the rows of eq. 10:
//!
//! perspective, with 1/Z from the [`DepthField`]:
//! L_I = ( I_x/Z, I_y/Z, -(x I_x + y I_y)/Z, -x y I_x - (1 + y²) I_y, (1 + x²) I_x + x y I_y,
//!         x I_y - y I_x )
//!
//! parallel (x, y in metres, Z from the depth field):
//! L_I = ( I_x, I_y, 0, -Z I_y, Z I_x, x I_y - y I_x )
//!
//! The servo never forms the N x 6 stack of eq. 14: it accumulates the 6 x 6 normal equations
//! H_L = Σ L_Iᵀ L_I and g_L = Σ L_Iᵀ e, e = I - I* (eq. 8), pixel by pixel, eight lanes at a time,
//! in f32 along a row and in f64 across rows. With J_s = -L_I M (eq. 4, see
//! [`crate::jacobian`]) the pose-space terms follow exactly: J_sᵀJ_s = Mᵀ H_L M,
//! J_sᵀ e = -Mᵀ g_L.
//!
//! What lives where: the interaction rows (eq. 13) and their defocus term, the normal equations
//! ([`NormalEquations`]), L_I as six planes ([`fill_planes`]) and the desired image's stored
//! rows ([`DesiredRows`]) here; the lane-wise accumulation over a ROI in [`accumulate`].

// Lane loops index several arrays in step: that form is what the compiler vectorises.
#![allow(clippy::needless_range_loop)]

use crate::camera::{CameraModel, DepthField, Projection};
use crate::filters::Roi;
use crate::image::ImageF32;
use nalgebra::{Matrix6, Vector6};

pub mod accumulate;

pub(crate) use accumulate::{LANES, Partial, RowAcc, RowGeometry, combine, lanes};
pub use accumulate::{accumulate_defocused, accumulate_weighted};

/// One interaction row (eq. 13), in f64.
#[inline]
pub fn interaction_row(projection: Projection, ix: f64, iy: f64, x: f64, y: f64, depth: f64) -> [f64; 6] {
    match projection {
        Projection::Perspective => {
            let iz = depth;
            [
                ix * iz,
                iy * iz,
                -(x * ix + y * iy) * iz,
                -x * y * ix - (1.0 + y * y) * iy,
                (1.0 + x * x) * ix + x * y * iy,
                x * iy - y * ix,
            ]
        }
        Projection::Parallel => {
            let z = depth;
            [ix, iy, 0.0, -z * iy, z * ix, x * iy - y * ix]
        }
    }
}

/// The defocus term of one row ([`crate::defocus`]), to add to [`interaction_row`]:
/// ∂I/∂Z · (0, 0, −1, −Y, X, 0), (X, Y) the point's camera coordinates.
pub fn defocus_row(projection: Projection, x: f64, y: f64, depth: f64, didz: f64) -> [f64; 6] {
    let z = match projection {
        Projection::Perspective => 1.0 / depth,
        Projection::Parallel => 1.0,
    };
    [0.0, 0.0, -didz, -didz * y * z, didz * x * z, 0.0]
}

/// The photometric normal equations in camera-twist space, plus what the servo reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalEquations {
    /// H_L = Σ L_Iᵀ L_I.
    pub h: Matrix6<f64>,
    /// g_L = Σ L_Iᵀ e.
    pub g: Vector6<f64>,
    /// Σ e².
    pub cost: f64,
    /// Σ (∂I/∂u)² + (∂I/∂v)², in grey levels² per pixel²: turns H into image motion in pixels.
    pub grad2: f64,
    /// Number of pixels accumulated.
    pub n: usize,
}

impl Default for NormalEquations {
    fn default() -> Self {
        NormalEquations { h: Matrix6::zeros(), g: Vector6::zeros(), cost: 0.0, grad2: 0.0, n: 0 }
    }
}

/// The interaction matrix over `roi` as six planes, column `c` of L_I (eq. 13, plus the defocus
/// term when `didz` is given) at `planes[c n..(c + 1) n]`, n = `roi.count()`, pixels in row
/// order: what a linear map of the image ([`crate::mapping`]) projects, and the desired-image
/// law stores. Writes into the caller's buffer, 6 n long.
pub fn fill_planes(
    cam: &CameraModel,
    depth: &DepthField,
    roi: &Roi,
    gx: &ImageF32,
    gy: &ImageF32,
    didz: Option<&ImageF32>,
    planes: &mut [f32],
) {
    let k = &cam.intrinsics;
    let n = roi.count();
    assert_eq!(planes.len(), 6 * n, "six planes over the ROI");
    let cols = roi.x1 - roi.x0;
    let (p0, rest) = planes.split_at_mut(n);
    let (p1, rest) = rest.split_at_mut(n);
    let (p2, rest) = rest.split_at_mut(n);
    let (p3, rest) = rest.split_at_mut(n);
    let (p4, p5) = rest.split_at_mut(n);
    // Row by row, each pixel's row by `interaction_row` and `defocus_row` (inlined: the
    // projection's match is the same for every pixel).
    for (row, v) in (roi.y0..roi.y1).enumerate() {
        let y = (v as f64 - k.v0) / k.py;
        let off = v * gx.width + roi.x0;
        let (g_x, g_y) = (&gx.data[off..off + cols], &gy.data[off..off + cols]);
        let dz = didz.map(|d| &d.data[off..off + cols]);
        let at = row * cols;
        for i in 0..cols {
            let x = ((roi.x0 + i) as f64 - k.u0) / k.px;
            let d = depth.at(x, y);
            let (ix, iy) = (k.px * g_x[i] as f64, k.py * g_y[i] as f64);
            let mut l = interaction_row(cam.projection, ix, iy, x, y, d);
            if let Some(dz) = dz {
                let extra = defocus_row(cam.projection, x, y, d, dz[i] as f64);
                for (a, e) in l.iter_mut().zip(extra) {
                    *a += e;
                }
            }
            p0[at + i] = l[0] as f32;
            p1[at + i] = l[1] as f32;
            p2[at + i] = l[2] as f32;
            p3[at + i] = l[3] as f32;
            p4[at + i] = l[4] as f32;
            p5[at + i] = l[5] as f32;
        }
    }
}

/// The interaction rows of the desired image, stored once (six planes over the ROI) so that
/// the desired-image law needs only g_L = Σ L*ᵀ e per iteration.
#[derive(Clone, Debug)]
pub struct DesiredRows {
    roi: Roi,
    planes: Vec<f32>,
    /// The normal equations at the desired image (H_L*, with e = 0).
    pub normal: NormalEquations,
}

impl DesiredRows {
    /// Precomputes L* over `roi` from the desired image's gradient (and its ∂I/∂Z when the
    /// defocus term is on).
    pub fn new(
        cam: &CameraModel,
        depth: &DepthField,
        roi: &Roi,
        gx: &ImageF32,
        gy: &ImageF32,
        didz: Option<&ImageF32>,
    ) -> Self {
        let mut planes = vec![0f32; 6 * roi.count()];
        fill_planes(cam, depth, roi, gx, gy, didz, &mut planes);
        let mut normal = NormalEquations::default();
        accumulate_defocused(cam, depth, roi, gx, gy, didz, gx, gx, None, &mut normal);
        DesiredRows { roi: *roi, planes, normal }
    }

    /// The six planes of L* ([`fill_planes`]'s layout).
    pub fn planes(&self) -> &[f32] {
        &self.planes
    }

    /// g_L = Σ L*ᵀ (cur - des) and Σ (cur - des)² over the stored ROI.
    pub fn accumulate_error(&self, cur: &ImageF32, des: &ImageF32) -> (Vector6<f64>, f64) {
        let roi = &self.roi;
        let n = roi.count();
        let w = cur.width;
        let cols = roi.x1 - roi.x0;
        let mut g = [0f64; 6];
        let mut cost = 0f64;
        for (row, v) in (roi.y0..roi.y1).enumerate() {
            let c = &cur.data[v * w + roi.x0..v * w + roi.x1];
            let d = &des.data[v * w + roi.x0..v * w + roi.x1];
            let planes: [&[f32]; 6] =
                std::array::from_fn(|r| &self.planes[r * n + row * cols..r * n + (row + 1) * cols]);
            let mut ag = [[0f32; LANES]; 6];
            let mut ac = [0f32; LANES];
            let mut i = 0;
            while i < cols {
                let (cc, cd) = (lanes(c, i), lanes(d, i));
                let mut e = [0f32; LANES];
                for l in 0..LANES {
                    e[l] = cc[l] - cd[l];
                    ac[l] += e[l] * e[l];
                }
                for r in 0..6 {
                    let pl = lanes(planes[r], i);
                    for l in 0..LANES {
                        ag[r][l] += pl[l] * e[l];
                    }
                }
                i += LANES;
            }
            for r in 0..6 {
                g[r] += ag[r].iter().map(|&v| v as f64).sum::<f64>();
            }
            cost += ac.iter().map(|&v| v as f64).sum::<f64>();
        }
        (Vector6::from(g), cost)
    }
}
