//! The photometric model of the default method: the current image as an affine function of the
//! desired one, cur ≈ a · des + b (gain a for the light's intensity, offset b for its
//! background), fitted by weighted least squares over the region of interest, and the RMS
//! image error with or without that model; the elementwise images the servo makes of them
//! (a · des + b, the mean ½(cur + des)), in parallel row bands.

use crate::ImageF32;
use crate::filters::Roi;
use crate::par;

/// At most about this many pixels enter the photometric fit (a 512² image: all of them).
pub const FIT_PIXELS: usize = 512 * 512;

/// Least-squares gain and offset with cur ≈ a · des + b over `roi`, each pixel weighted by
/// w = sqrt_w² when weights are given; a ROI of more than [`FIT_PIXELS`] pixels is fitted on
/// evenly spaced rows (every n-th, n = ⌈pixels / FIT_PIXELS⌉).
///
/// `des_noise` is the desired image's own noise variance per pixel (grey levels², 0 when
/// unknown): noise in the regressor attenuates the least-squares gain to
/// a var(I*) / (var(I*) + v*) (errors in variables), so the gain is taken as
/// cov(I, I*) / (var(I*) − v*). On a noisy low-contrast specimen the attenuated gain made the
/// model see the current image as too contrasted and the servo settle defocused, 3.4 bounds off
/// in z on a micrograph at σ = 2.5. The correction is kept to at most halving the variance.
pub fn affine_fit(cur: &ImageF32, des: &ImageF32, roi: &Roi, sqrt_w: Option<&ImageF32>, des_noise: f64) -> (f64, f64) {
    // Row bands in parallel, summed in band order (crate::par): the same sums on any machine.
    // Two numbers need no more than FIT_PIXELS pixels: past that, evenly spaced rows.
    let step = roi.count().div_ceil(FIT_PIXELS).max(1);
    let parts = par::map_bands(roi.y0..roi.y1, &|rows| affine_sums(cur, des, roi, rows, step, sqrt_w));
    let mut t = [0f64; 5];
    for p in &parts {
        for k in 0..5 {
            t[k] += p[k];
        }
    }
    let [sw, sd, sdd, sc, scd] = t;
    let n = sw.max(1e-9);
    let var = sdd / n - (sd / n).powi(2);
    if var <= 1e-9 {
        return (1.0, sc / n - sd / n);
    }
    let var = (var - des_noise.max(0.0)).max(0.5 * var);
    let a = (scd / n - sc / n * sd / n) / var;
    (a, sc / n - a * sd / n)
}

/// Σw, Σw·des, Σw·des², Σw·cur, Σw·cur·des over `rows` of the ROI; each row in four f32 lanes
/// (one SSE register per sum: the loop vectorises without spilling), rows added in f64.
fn affine_sums(
    cur: &ImageF32,
    des: &ImageF32,
    roi: &Roi,
    rows: std::ops::Range<usize>,
    step: usize,
    sqrt_w: Option<&ImageF32>,
) -> [f64; 5] {
    const L: usize = 4;
    let w = cur.width;
    let mut t = [0f64; 5];
    for v in rows.filter(|v| (v - roi.y0) % step == 0) {
        let r = v * w + roi.x0..v * w + roi.x1;
        let (rc, rd) = (&cur.data[r.clone()], &des.data[r.clone()]);
        let (mut s0, mut s1, mut s2, mut s3, mut s4) = ([0f32; L], [0f32; L], [0f32; L], [0f32; L], [0f32; L]);
        let mut tail = [0f32; 5];
        match sqrt_w {
            None => {
                let (c8, d8) = (rc.chunks_exact(L), rd.chunks_exact(L));
                let (cr, dr) = (c8.remainder(), d8.remainder());
                for (x, y) in c8.zip(d8) {
                    for l in 0..L {
                        s0[l] += 1.0;
                        s1[l] += y[l];
                        s2[l] += y[l] * y[l];
                        s3[l] += x[l];
                        s4[l] += x[l] * y[l];
                    }
                }
                for (&x, &y) in cr.iter().zip(dr) {
                    tail = [tail[0] + 1.0, tail[1] + y, tail[2] + y * y, tail[3] + x, tail[4] + x * y];
                }
            }
            Some(q) => {
                let rq = &q.data[r];
                let (c8, d8, q8) = (rc.chunks_exact(L), rd.chunks_exact(L), rq.chunks_exact(L));
                let (cr, dr, qr) = (c8.remainder(), d8.remainder(), q8.remainder());
                for ((x, y), q) in c8.zip(d8).zip(q8) {
                    for l in 0..L {
                        let k = q[l] * q[l];
                        s0[l] += k;
                        s1[l] += k * y[l];
                        s2[l] += k * y[l] * y[l];
                        s3[l] += k * x[l];
                        s4[l] += k * x[l] * y[l];
                    }
                }
                for ((&x, &y), &q) in cr.iter().zip(dr).zip(qr) {
                    let k = q * q;
                    tail = [tail[0] + k, tail[1] + k * y, tail[2] + k * y * y, tail[3] + k * x, tail[4] + k * x * y];
                }
            }
        }
        for (k, s) in [s0, s1, s2, s3, s4].iter().enumerate() {
            t[k] += s.iter().map(|&x| x as f64).sum::<f64>() + tail[k] as f64;
        }
    }
    t
}

/// [`affine_fit`] with the gain kept within [0.5, 2] (and the offset refitted for it).
pub fn affine_fit_bounded(
    cur: &ImageF32,
    des: &ImageF32,
    roi: &Roi,
    sqrt_w: Option<&ImageF32>,
    des_noise: f64,
) -> (f64, f64) {
    let (a, b) = affine_fit(cur, des, roi, sqrt_w, des_noise);
    if (0.5..=2.0).contains(&a) {
        return (a, b);
    }
    let clamped = a.clamp(0.5, 2.0);
    // The best offset for that gain: b + (a − clamped) · mean(des).
    (clamped, b + (a - clamped) * mean(des, roi))
}

fn mean(img: &ImageF32, roi: &Roi) -> f64 {
    let w = img.width;
    let mut s = 0f64;
    for v in roi.y0..roi.y1 {
        s += img.data[v * w + roi.x0..v * w + roi.x1].iter().map(|&x| x as f64).sum::<f64>();
    }
    s / roi.count().max(1) as f64
}

/// `out = gain · src + offset`, in row bands on the pool (crate::par).
pub fn affine_into(src: &ImageF32, gain: f64, offset: f64, out: &mut ImageF32) {
    let (w, h, g, o) = (out.width, out.height, gain as f32, offset as f32);
    crate::par::for_each_band_mut(&mut out.data, w, h, &|_, rows, chunk| {
        for (x, &d) in chunk.iter_mut().zip(&src.data[rows.start * w..rows.end * w]) {
            *x = g * d + o;
        }
    });
}

/// `out = ½(a + b)`, in row bands on the pool (crate::par).
pub fn mean_into(a: &ImageF32, b: &ImageF32, out: &mut ImageF32) {
    let (w, h) = (out.width, out.height);
    par::for_each_band_mut(&mut out.data, w, h, &|_, rows, chunk| {
        let px = rows.start * w..rows.end * w;
        for ((o, &x), &y) in chunk.iter_mut().zip(&a.data[px.clone()]).zip(&b.data[px]) {
            *o = 0.5 * (x + y);
        }
    });
}

/// RMS of `cur - (gain · des + offset)` over `roi`.
pub fn roi_rms_affine(cur: &ImageF32, des: &ImageF32, roi: &Roi, gain: f64, offset: f64) -> f64 {
    let w = cur.width;
    let (g, o) = (gain as f32, offset as f32);
    let mut s = 0f64;
    for v in roi.y0..roi.y1 {
        let (rc, rd) = (&cur.data[v * w + roi.x0..v * w + roi.x1], &des.data[v * w + roi.x0..v * w + roi.x1]);
        let mut acc = 0f32;
        for (&x, &y) in rc.iter().zip(rd) {
            let e = x - (g * y + o);
            acc += e * e;
        }
        s += acc as f64;
    }
    (s / roi.count().max(1) as f64).sqrt()
}

/// RMS of `a - b` over `roi`.
pub fn roi_rms(a: &ImageF32, b: &ImageF32, roi: &Roi) -> f64 {
    let w = a.width;
    let mut s = 0f64;
    for v in roi.y0..roi.y1 {
        let (ra, rb) = (&a.data[v * w + roi.x0..v * w + roi.x1], &b.data[v * w + roi.x0..v * w + roi.x1]);
        let mut acc = [0f32; 8];
        for (ca, cb) in ra.chunks(8).zip(rb.chunks(8)) {
            for k in 0..ca.len() {
                let d = ca[k] - cb[k];
                acc[k] += d * d;
            }
        }
        s += acc.iter().map(|&x| x as f64).sum::<f64>();
    }
    (s / roi.count().max(1) as f64).sqrt()
}
