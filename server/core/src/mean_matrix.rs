//! The default method's normal equations in one pass over memory: the interaction matrix at
//! the mean image ½(I + I*_adj) (eq. 10-14 at the mean, the seed's "mean" choice), with the
//! photometric model I*_adj = a I* + b and robust weights, without writing the adjusted desired
//! image, the mean image or its gradient anywhere.
//!
//! The 5-point gradient is linear and the offset b is constant, so
//! ∇½(I + a I* + b) = ½(∇I + a ∇I*), and the error is e = I − (a I* + b): each pixel reads I and
//! I* in the five rows around it (cached: the rows are visited in order) and its weight, and
//! nothing else. [`crate::feature::accumulate_weighted`] on the materialised images gives the
//! same equations (tests/render_filters.rs compares them); for a 2048² image that is 3 image
//! reads instead of about 14 image passes.
//!
//! The stencil needs two pixels on each side of the ROI inside the image; a servo with a
//! narrower border takes the materialised path.

use crate::camera::{CameraModel, DepthField};
use crate::feature::{LANES, NormalEquations, Partial, RowAcc, RowGeometry, combine, lanes};
use crate::filters::Roi;
use crate::image::ImageF32;
use crate::par;

/// Whether the fused pass can run on `roi` of a `width` × `height` image.
pub fn fits(roi: &Roi, width: usize, height: usize) -> bool {
    roi.x0 >= 2 && roi.y0 >= 2 && roi.x1 + 2 <= width && roi.y1 + 2 <= height && roi.x1 > roi.x0
}

/// The normal equations at the mean of `cur` and `gain · des + offset` (see the module doc),
/// each pixel weighted by `sqrt_w`² when given. Row bands in parallel, added in band order.
#[allow(clippy::too_many_arguments)]
pub fn accumulate_mean(
    cam: &CameraModel,
    depth: &DepthField,
    roi: &Roi,
    cur: &ImageF32,
    des: &ImageF32,
    gain: f64,
    offset: f64,
    sqrt_w: Option<&ImageF32>,
    out: &mut NormalEquations,
) {
    assert!(fits(roi, cur.width, cur.height) && cur.same_size(des), "the stencil fits the image");
    let (g, o) = (gain as f32, offset as f32);
    let parts = par::map_bands(roi.y0..roi.y1, &|rows| rows_mean(cam, depth, roi, rows, cur, des, g, o, sqrt_w));
    *out = combine(&parts, roi.count());
}

#[allow(clippy::too_many_arguments)]
fn rows_mean(
    cam: &CameraModel,
    depth: &DepthField,
    roi: &Roi,
    rows: std::ops::Range<usize>,
    cur: &ImageF32,
    des: &ImageF32,
    g: f32,
    o: f32,
    sqrt_w: Option<&ImageF32>,
) -> Partial {
    const K: f32 = 1.0 / 12.0;
    let RowGeometry { perspective, p, dx, x0, da } = RowGeometry::new(cam, depth, roi);
    let k = &cam.intrinsics;
    let w = cur.width;
    let mut out = Partial::default();
    let n = roi.x1 - roi.x0;
    let (a, z) = (roi.x0 - 2, roi.x1 + 2);
    for v in rows {
        let y = (v as f64 - k.v0) / k.py;
        let dc = (depth.b * y + depth.c) as f32;
        // Rows v-2 … v+2 of both images, from two columns left of the ROI to two right of it.
        let c: [&[f32]; 5] = std::array::from_fn(|d| &cur.data[(v + d - 2) * w + a..(v + d - 2) * w + z]);
        let e: [&[f32]; 5] = std::array::from_fn(|d| &des.data[(v + d - 2) * w + a..(v + d - 2) * w + z]);
        let rw = sqrt_w.map(|s| &s.data[v * w + roi.x0..v * w + roi.x1]);
        let mut acc = RowAcc::new();
        let mut i = 0;
        while i < n {
            // Offsets into the rows: pixel i of the ROI is at i + 2.
            let (cm2, cm1, cp1, cp2) = (lanes(c[2], i), lanes(c[2], i + 1), lanes(c[2], i + 3), lanes(c[2], i + 4));
            let (dm2, dm1, dp1, dp2) = (lanes(e[2], i), lanes(e[2], i + 1), lanes(e[2], i + 3), lanes(e[2], i + 4));
            let (c0, d0) = (lanes(c[2], i + 2), lanes(e[2], i + 2));
            let (cu2, cu1, cd1, cd2) = (lanes(c[0], i + 2), lanes(c[1], i + 2), lanes(c[3], i + 2), lanes(c[4], i + 2));
            let (du2, du1, dd1, dd2) = (lanes(e[0], i + 2), lanes(e[1], i + 2), lanes(e[3], i + 2), lanes(e[4], i + 2));
            let cw = match rw {
                Some(rw) => lanes(rw, i),
                None => [1.0; LANES],
            };
            let mut gx = [0f32; LANES];
            let mut gy = [0f32; LANES];
            let mut xs = [0f32; LANES];
            let mut dz = [0f32; LANES];
            let mut err = [0f32; LANES];
            for l in 0..LANES {
                // Lanes past the ROI's end weigh nothing (zero gradient and error).
                let m = if i + l < n { cw[l] } else { 0.0 };
                let gxc = K * ((cm2[l] - cp2[l]) + 8.0 * (cp1[l] - cm1[l]));
                let gxd = K * ((dm2[l] - dp2[l]) + 8.0 * (dp1[l] - dm1[l]));
                let gyc = K * ((cu2[l] - cd2[l]) + 8.0 * (cd1[l] - cu1[l]));
                let gyd = K * ((du2[l] - dd2[l]) + 8.0 * (dd1[l] - du1[l]));
                gx[l] = 0.5 * (gxc + g * gxd) * m;
                gy[l] = 0.5 * (gyc + g * gyd) * m;
                err[l] = (c0[l] - (g * d0[l] + o)) * m;
                xs[l] = x0 + (i + l) as f32 * dx;
                dz[l] = da * xs[l] + dc;
            }
            acc.add(perspective, p, &gx, &gy, &xs, y as f32, &dz, &err, None);
            i += LANES;
        }
        out.add_row(&acc);
    }
    out
}
