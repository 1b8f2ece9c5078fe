//! The photometric model of the default method: the current image as an affine function of the
//! desired one, cur ≈ a · des + b (gain a for the light's intensity, offset b for its
//! background), fitted by weighted least squares over the region of interest, and the RMS
//! image error with or without that model.

use crate::ImageF32;
use crate::filters::Roi;

/// Least-squares gain and offset with cur ≈ a · des + b over `roi`, each pixel weighted by
/// w = sqrt_w² when weights are given.
pub fn affine_fit(cur: &ImageF32, des: &ImageF32, roi: &Roi, sqrt_w: Option<&ImageF32>) -> (f64, f64) {
    let w = cur.width;
    let (mut sw, mut sd, mut sdd, mut sc, mut scd) = (0f64, 0f64, 0f64, 0f64, 0f64);
    for v in roi.y0..roi.y1 {
        let r = v * w + roi.x0..v * w + roi.x1;
        let (rc, rd) = (&cur.data[r.clone()], &des.data[r.clone()]);
        let (mut a0, mut a, mut b, mut c, mut d) = (0f32, 0f32, 0f32, 0f32, 0f32);
        match sqrt_w {
            None => {
                for (&x, &y) in rc.iter().zip(rd) {
                    a0 += 1.0;
                    a += y;
                    b += y * y;
                    c += x;
                    d += x * y;
                }
            }
            Some(sq) => {
                for ((&x, &y), &q) in rc.iter().zip(rd).zip(&sq.data[r]) {
                    let k = q * q;
                    a0 += k;
                    a += k * y;
                    b += k * y * y;
                    c += k * x;
                    d += k * x * y;
                }
            }
        }
        sw += a0 as f64;
        sd += a as f64;
        sdd += b as f64;
        sc += c as f64;
        scd += d as f64;
    }
    let n = sw.max(1e-9);
    let var = sdd / n - (sd / n).powi(2);
    if var <= 1e-9 {
        return (1.0, sc / n - sd / n);
    }
    let a = (scd / n - sc / n * sd / n) / var;
    (a, sc / n - a * sd / n)
}

/// [`affine_fit`] with the gain kept within [0.5, 2] (and the offset refitted for it).
pub fn affine_fit_bounded(cur: &ImageF32, des: &ImageF32, roi: &Roi, sqrt_w: Option<&ImageF32>) -> (f64, f64) {
    let (a, b) = affine_fit(cur, des, roi, sqrt_w);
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
