//! Robust per-pixel weights against dust, glints and clipped pixels (iteratively reweighted
//! least squares: the servo recomputes them from each iteration's residual).
//!
//! - Tukey's biweight beyond the rounding, stored as sqrt(w) = 1 − (r/c)² for r < c (0 beyond),
//!   r = max(|e| − q, 0), where q is how far two 8-bit images of one scene differ by rounding
//!   alone ([`rounding_reach`]), and c = 4.685 · max(1.4826 · median|e|, 0.5 grey level): the
//!   residual's scale from its median absolute deviation (on every 7th pixel of evenly spaced
//!   rows: about 12 000 samples at 512², at most about 16 000 at any size), floored at the
//!   quantisation level.
//! - A pixel clipped by the 8-bit sensor (0 or 255, in the current or the desired image) gets
//!   weight 0: it says nothing about the pose or the light.
//! - At full resolution, every pixel within [`REJECT_REACH`] of a rejected one is rejected too:
//!   the 5-point gradient there describes the blob's edge, not the specimen, and such rows
//!   would only add noise to the normal equations.

use crate::filters::Roi;
use crate::image::ImageF32;

/// Grey levels inside which a pixel is not clipped by the 8-bit sensor.
const SATURATION: (f32, f32) = (0.5, 254.5);

/// Every how many pixels the robust scale samples |e|.
const MAD_STRIDE: usize = 7;

/// About how many samples the robust scale takes at most (a 512² image gives 12 000).
const MAD_SAMPLES: usize = 16_000;

/// How far (pixels) a rejected pixel also rejects its neighbours: the reach of the 5-point
/// gradient.
pub const REJECT_REACH: usize = 2;

/// How far (grey levels) two 8-bit images of one scene can differ by their rounding alone, for
/// the residual `cur − (gain · reference + offset)`: half a level from each image, the
/// reference's scaled by the gain, q = (1 + |gain|) / 2. Residuals within q are weighted 1.
///
/// Without it the weights shortened every step near the goal: a sub-pixel motion changes the
/// pixels that carry it by −1, 0 or +1 level, and Tukey's c ≈ 2.3 at the scale's floor gave the
/// ±1 ones √w ≈ 0.85 against 1 for the 0 ones, so the weighted step fell a fifth short
/// (`tests/robust_step.rs`). A weight may depend on the residual only where the residual says
/// something beyond the rounding.
pub fn rounding_reach(gain: f32) -> f32 {
    0.5 * (1.0 + gain.abs())
}

/// The weights' buffers, allocated once per pyramid level.
pub struct RobustWeights {
    sqrt_w: ImageF32,
    mad: Vec<f32>,
    /// Row-dilated rejections and rows holding one, for [`dilate_rejections`].
    near: Vec<u8>,
    has: Vec<bool>,
}

impl RobustWeights {
    pub fn new(width: usize, height: usize, roi: &Roi) -> Self {
        RobustWeights {
            sqrt_w: ImageF32::new(width, height),
            mad: Vec::with_capacity((roi.count() / MAD_STRIDE + 1).min(2 * MAD_SAMPLES)),
            near: vec![0; width * (height + 1)],
            has: vec![false; height],
        }
    }

    /// No buffers, for a servo without robust weights.
    pub fn none() -> Self {
        RobustWeights { sqrt_w: ImageF32::new(0, 0), mad: Vec::new(), near: Vec::new(), has: Vec::new() }
    }

    /// sqrt(w) per pixel for the residual `cur − (gain · reference + offset)` (see the module
    /// doc): `reference` is the desired image before the photometric model (gain 1, offset 0
    /// without it), checked for clipping; `dilate` spreads rejections by [`REJECT_REACH`].
    pub fn compute(
        &mut self,
        cur: &ImageF32,
        reference: &ImageF32,
        gain: f64,
        offset: f64,
        roi: &Roi,
        dilate: bool,
    ) -> &ImageF32 {
        let (g, o) = (gain as f32, offset as f32);
        let w = cur.width;
        let mad = &mut self.mad;
        mad.clear();
        // Every MAD_STRIDE-th pixel of the ROI in raster order (k ≡ 0 mod MAD_STRIDE), in every
        // n-th row so that about MAD_SAMPLES are taken (a scale needs no more, and the rows
        // left out are not read).
        let rw = roi.x1 - roi.x0;
        let row_step = roi.count().div_ceil(MAD_STRIDE * MAD_SAMPLES).max(1);
        for v in (roi.y0..roi.y1).step_by(row_step) {
            let k0 = (v - roi.y0) * rw;
            let first = (MAD_STRIDE - k0 % MAD_STRIDE) % MAD_STRIDE;
            for i in (first..rw).step_by(MAD_STRIDE) {
                if mad.len() == mad.capacity() {
                    break;
                }
                let at = v * w + roi.x0 + i;
                mad.push((cur.data[at] - (g * reference.data[at] + o)).abs());
            }
        }
        let med = if mad.is_empty() {
            0.0
        } else {
            let m = mad.len() / 2;
            *mad.select_nth_unstable_by(m, |a, b| a.total_cmp(b)).1
        };
        let c = 4.685 * (1.4826 * med).max(0.5);
        let inv = 1.0 / c;
        let quantum = rounding_reach(g);
        let ok = |x: f32| (SATURATION.0..=SATURATION.1).contains(&x);
        let h = self.sqrt_w.height;
        crate::par::for_each_band_mut(&mut self.sqrt_w.data, w, h, &|_, rows, out| {
            let px = rows.start * w..rows.end * w;
            let (c, refd) = (&cur.data[px.clone()], &reference.data[px]);
            for ((out, &a), &d) in out.iter_mut().zip(c).zip(refd) {
                let r = ((a - (g * d + o)).abs() - quantum).max(0.0) * inv;
                *out = if r.abs() < 1.0 && ok(a) && ok(d) { 1.0 - r * r } else { 0.0 };
            }
        });
        if dilate {
            dilate_rejections(&mut self.sqrt_w, &mut self.near, &mut self.has);
        }
        &self.sqrt_w
    }
}

/// Sets to zero every weight within [`REJECT_REACH`] pixels (a square) of a zero weight, with
/// the caller's buffers: `near`, one byte per pixel and one more row, and `has`, one flag per row.
/// Rows with a zero are marked first, pixel by pixel within reach of a zero along the row (a
/// forward and a backward scan); a pixel is then rejected when any marked row within reach above
/// or below marks it (those rows OR-ed into the spare row). Rows far from every zero are not
/// touched, so a clean image costs one pass. No allocation.
pub fn dilate_rejections(w: &mut ImageF32, near: &mut [u8], has: &mut [bool]) {
    let (width, height) = (w.width, w.height);
    assert_eq!(near.len(), width * (height + 1), "mask size: the image's rows and one more");
    assert_eq!(has.len(), height, "one flag per row");
    let r = REJECT_REACH;
    let (rows, acc) = near.split_at_mut(width * height);
    for ((row, m), h) in w.data.chunks_exact(width).zip(rows.chunks_exact_mut(width)).zip(has.iter_mut()) {
        *h = row.contains(&0.0);
        if !*h {
            continue;
        }
        let mut since = usize::MAX / 2;
        for (x, o) in row.iter().zip(m.iter_mut()) {
            since = if *x == 0.0 { 0 } else { since + 1 };
            *o = (since <= r) as u8;
        }
        let mut since = usize::MAX / 2;
        for (x, o) in row.iter().zip(m.iter_mut()).rev() {
            since = if *x == 0.0 { 0 } else { since + 1 };
            *o |= (since <= r) as u8;
        }
    }
    for v in 0..height {
        let (lo, hi) = (v.saturating_sub(r), (v + r).min(height - 1));
        if !has[lo..=hi].contains(&true) {
            continue;
        }
        acc.fill(0);
        for j in (lo..=hi).filter(|&j| has[j]) {
            for (a, &m) in acc.iter_mut().zip(&rows[j * width..(j + 1) * width]) {
                *a |= m;
            }
        }
        for (x, &a) in w.data[v * width..(v + 1) * width].iter_mut().zip(acc.iter()) {
            *x = if a != 0 { 0.0 } else { *x };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilation_matches_a_direct_square_search() {
        let (w, h) = (23, 17);
        let mut img = ImageF32::from_vec(w, h, (0..w * h).map(|k| 0.25 + (k % 7) as f32 * 0.1).collect());
        for &(u, v) in &[(3usize, 4usize), (12, 0), (22, 16), (13, 9)] {
            img.data[v * w + u] = 0.0;
        }
        let orig = img.clone();
        dilate_rejections(&mut img, &mut vec![0; w * (h + 1)], &mut vec![false; h]);
        let r = REJECT_REACH as i64;
        for v in 0..h as i64 {
            for u in 0..w as i64 {
                let near = (-r..=r).any(|dv| {
                    (-r..=r).any(|du| {
                        let (x, y) = (u + du, v + dv);
                        x >= 0
                            && y >= 0
                            && x < w as i64
                            && y < h as i64
                            && orig.data[(y * w as i64 + x) as usize] == 0.0
                    })
                });
                let k = (v * w as i64 + u) as usize;
                let want = if near { 0.0 } else { orig.data[k] };
                assert_eq!(img.data[k], want, "pixel ({u}, {v})");
            }
        }
    }

    /// A blob far off the residual's scale and a clipped pixel get weight 0; clean pixels keep
    /// weights near 1.
    #[test]
    fn outliers_and_clipped_pixels_are_rejected() {
        let (w, h) = (40, 40);
        let des = ImageF32::from_vec(w, h, (0..w * h).map(|k| 100.0 + (k % 13) as f32).collect());
        let mut cur = des.clone();
        for k in 0..w * h {
            cur.data[k] += if k % 2 == 0 { 0.3 } else { -0.3 };
        }
        cur.data[20 * w + 20] = 10.0; // a dark speck
        cur.data[5 * w + 30] = 255.0; // a glint
        let roi = Roi::inset(w, h, 0);
        let mut rw = RobustWeights::new(w, h, &roi);
        let sw = rw.compute(&cur, &des, 1.0, 0.0, &roi, false);
        assert_eq!(sw.data[20 * w + 20], 0.0);
        assert_eq!(sw.data[5 * w + 30], 0.0);
        assert!(sw.data[10 * w + 10] > 0.9);
    }
}
