//! A global estimate of the image rotation and scale (Fourier-Mellin), then of the translation,
//! so that the servo can start from rotations about the optical axis and zooms that the dense law
//! alone would not recover.
//!
//! The magnitude of a Fourier transform ignores translation; an image rotated by α and scaled by
//! s has its magnitude spectrum rotated by α and scaled by 1/s. Resampled on log-polar axes
//! (θ ∈ [0, π) along u, log ρ along v) those become shifts: the current's log-polar spectrum is
//! the reference's shifted by (α / Δθ, −ln s / Δlnρ), which phase correlation
//! ([`PhaseCorrelator`]) measures. The spectrum is log-compressed, ln(1 + |F|), and high-pass
//! weighted by (1 − X)(2 − X), X = cos(πξ)cos(πη) (ξ, η in cycles per pixel), so that the
//! low frequencies common to all images do not dominate (Reddy & Chatterji 1996).
//!
//! With c the image centre, the estimate is the similarity S(p) = c + s R(α)(p − c) + t that
//! takes a point of the reference to where it appears in the current image, in the pixel
//! coordinates of the images given (u right, v down; α from u towards v). The translation t
//! comes from phase correlation of the reference with the current warped back by s and α.
//! All buffers are allocated at construction.

use crate::global::{C, Fft2, PhaseCorrelator};
use crate::image::{ImageF32, bilinear};

/// The similarity from the reference to the current image, and how sure each part is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Rotation α, radians, from +u towards +v.
    pub angle: f64,
    /// Scale s (> 1: the current image is magnified).
    pub scale: f64,
    /// Translation t, pixels.
    pub tu: f64,
    pub tv: f64,
    /// Peak-to-mean ratio of the log-polar correlation (about 1 for noise).
    pub rotation_confidence: f64,
    /// Peak-to-mean ratio of the translation correlation.
    pub translation_confidence: f64,
}

impl Similarity {
    pub const IDENTITY: Similarity = Similarity {
        angle: 0.0,
        scale: 1.0,
        tu: 0.0,
        tv: 0.0,
        rotation_confidence: 0.0,
        translation_confidence: f64::INFINITY,
    };

    /// S⁻¹(p): where the content seen at `p` in the current image sits in the reference.
    pub fn inverse_apply(&self, c: (f64, f64), p: (f64, f64)) -> (f64, f64) {
        let a = self.inverse_affine(c);
        (a[0][0] * p.0 + a[0][1] * p.1 + a[0][2], a[1][0] * p.0 + a[1][1] * p.1 + a[1][2])
    }

    /// S⁻¹ as the affine map of pixel coordinates it is, rows (x, y) of [a b t]:
    /// S⁻¹(p) = R(α)ᵀ (p − c − t) / s + c. Formed once, so that a loop over pixels takes no
    /// trigonometry.
    pub fn inverse_affine(&self, c: (f64, f64)) -> [[f64; 3]; 2] {
        let (sn, cs) = self.angle.sin_cos();
        let (a, b) = (cs / self.scale, sn / self.scale);
        let (ou, ov) = (c.0 + self.tu, c.1 + self.tv);
        [[a, b, c.0 - a * ou - b * ov], [-b, a, c.1 + b * ou - a * ov]]
    }
}

/// Fourier-Mellin registration against a fixed reference image.
pub struct FourierMellin {
    fft: Fft2,
    buf: Vec<C>,
    /// The centred, compressed, high-passed magnitude spectrum, n x n.
    mag: Vec<f32>,
    /// The high-pass weight (1 − X)(2 − X) at each frequency, in the FFT's own order.
    high_pass: Vec<f32>,
    /// Where each log-polar sample (u: θ, v: ln ρ) reads the centred spectrum, n x n.
    lp_at: Vec<(f64, f64)>,
    /// Its log-polar resampling (u: θ, v: ln ρ), n x n.
    lp: ImageF32,
    log_polar: PhaseCorrelator,
    translation: PhaseCorrelator,
    /// The current image warped back by the estimated rotation and scale.
    warped: ImageF32,
    reference: ImageF32,
    d_ln_r: f64,
}

impl FourierMellin {
    pub fn new(reference: &ImageF32) -> Self {
        let fft = Fft2::fitting(reference.width, reference.height);
        let n = fft.n;
        let r_min = 2.0f64;
        let r_max = n as f64 / 2.0 - 1.0;
        let (ln_r_min, d_ln_r) = (r_min.ln(), (r_max / r_min).ln() / n as f64);
        let h = n / 2;
        let pi = std::f64::consts::PI;
        let mut high_pass = vec![0f32; n * n];
        for j in 0..n {
            let eta = ((j + h) % n) as f64 / n as f64 - 0.5;
            for i in 0..n {
                let xi = ((i + h) % n) as f64 / n as f64 - 0.5;
                let x = (pi * xi).cos() * (pi * eta).cos();
                high_pass[j * n + i] = ((1.0 - x) * (2.0 - x)) as f32;
            }
        }
        let c = h as f64;
        let mut lp_at = vec![(0.0, 0.0); n * n];
        for j in 0..n {
            let r = (ln_r_min + j as f64 * d_ln_r).exp();
            for i in 0..n {
                let (s, co) = (pi * i as f64 / n as f64).sin_cos();
                lp_at[j * n + i] = (c + r * co, c + r * s);
            }
        }
        let mut fm = FourierMellin {
            fft,
            buf: vec![C::default(); n * n],
            mag: vec![0.0; n * n],
            high_pass,
            lp_at,
            lp: ImageF32::new(n, n),
            log_polar: PhaseCorrelator::new(&ImageF32::new(n, n)),
            translation: PhaseCorrelator::new(reference),
            warped: ImageF32::new(reference.width, reference.height),
            reference: reference.clone(),
            d_ln_r,
        };
        fm.log_polar_spectrum(reference);
        fm.log_polar = PhaseCorrelator::new(&fm.lp);
        fm
    }

    /// The log-polar magnitude spectrum of `img` into `self.lp`.
    fn log_polar_spectrum(&mut self, img: &ImageF32) {
        let n = self.fft.n;
        self.fft.load(img, &mut self.buf);
        self.fft.run(&mut self.buf, false);
        let h = n / 2;
        for j in 0..n {
            for i in 0..n {
                // Frequency (i, j) goes to the centred position (i + n/2, j + n/2) mod n.
                let k = j * n + i;
                self.mag[((j + h) % n) * n + (i + h) % n] = (1.0 + self.buf[k].norm()).ln() * self.high_pass[k];
            }
        }
        for (out, &(x, y)) in self.lp.data.iter_mut().zip(&self.lp_at) {
            *out = bilinear(&self.mag, n, n, x, y);
        }
    }

    /// The similarity taking the reference to `current` (same size as the reference). When the
    /// log-polar peak is below `min_rotation_confidence`, rotation and scale are taken as 0 and 1
    /// and only the translation is estimated.
    pub fn estimate(&mut self, current: &ImageF32, min_rotation_confidence: f64) -> Similarity {
        let n = self.fft.n;
        self.log_polar_spectrum(current);
        let (du, dv, rotation_confidence) = self.log_polar.shift(&self.lp);
        // θ is periodic with π in a magnitude spectrum: the correlation's wrap keeps α in
        // (−π/2, π/2].
        let sure = rotation_confidence >= min_rotation_confidence;
        let angle = if sure { du * std::f64::consts::PI / n as f64 } else { 0.0 };
        let scale = if sure { (-dv * self.d_ln_r).exp() } else { 1.0 };
        // Warp back: W(p) = current(c + s R(α)(p − c)), then W(p) ≈ reference(p − t') with
        // t' = R(α)⁻¹ t / s.
        let (w, h) = (current.width, current.height);
        let c = centre(w, h);
        let (sn, cs) = angle.sin_cos();
        for v in 0..h {
            for u in 0..w {
                let (pu, pv) = (u as f64 - c.0, v as f64 - c.1);
                let x = c.0 + scale * (cs * pu - sn * pv);
                let y = c.1 + scale * (sn * pu + cs * pv);
                self.warped.data[v * w + u] = bilinear(&current.data, w, h, x, y);
            }
        }
        let (tu1, tv1, translation_confidence) = self.translation.shift(&self.warped);
        let tu = scale * (cs * tu1 - sn * tv1);
        let tv = scale * (sn * tu1 + cs * tv1);
        Similarity { angle, scale, tu, tv, rotation_confidence, translation_confidence }
    }
}

impl FourierMellin {
    /// The translation alone (rotation 0, scale 1), by phase correlation of the images as given.
    pub fn translation_only(&mut self, current: &ImageF32) -> Similarity {
        let (tu, tv, translation_confidence) = self.translation.shift(current);
        Similarity { tu, tv, translation_confidence, ..Similarity::IDENTITY }
    }

    /// How well `s` explains `current`: the normalised cross-correlation of current(p) with
    /// reference(S⁻¹(p)) over the pixels whose S⁻¹(p) falls inside the reference, 1 for a
    /// perfect match. Used to choose among hypotheses (identity, translation, similarity).
    pub fn score(&self, current: &ImageF32, s: &Similarity) -> f64 {
        let (w, h) = (current.width, current.height);
        let m = s.inverse_affine(centre(w, h));
        let (maxx, maxy) = ((w - 1) as f64, (h - 1) as f64);
        // Sums n, Σa, Σb, Σa², Σb², Σab per band of rows, added in band order (crate::par).
        let parts = crate::par::map_bands(0..h, &|rows| {
            let mut acc = [0f64; 6];
            for v in rows {
                let vf = v as f64;
                let row = &current.data[v * w..(v + 1) * w];
                for (u, &a) in row.iter().enumerate() {
                    let uf = u as f64;
                    let x = m[0][0] * uf + m[0][1] * vf + m[0][2];
                    let y = m[1][0] * uf + m[1][1] * vf + m[1][2];
                    if x < 0.0 || y < 0.0 || x > maxx || y > maxy {
                        continue;
                    }
                    let (a, b) = (a as f64, bilinear(&self.reference.data, w, h, x, y) as f64);
                    acc[0] += 1.0;
                    acc[1] += a;
                    acc[2] += b;
                    acc[3] += a * a;
                    acc[4] += b * b;
                    acc[5] += a * b;
                }
            }
            acc
        });
        let mut t = [0f64; 6];
        for p in &parts {
            for (t, p) in t.iter_mut().zip(p) {
                *t += p;
            }
        }
        let [n, sa, sb, saa, sbb, sab] = t;
        if n < 16.0 {
            return -1.0;
        }
        let cov = sab - sa * sb / n;
        let va = saa - sa * sa / n;
        let vb = sbb - sb * sb / n;
        if va <= 0.0 || vb <= 0.0 { -1.0 } else { cov / (va * vb).sqrt() }
    }
}

/// The centre (u, v) of a w x h image, pixel centres at integers.
pub fn centre(w: usize, h: usize) -> (f64, f64) {
    ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::global::tests::bumps;

    /// The reference's pattern seen through S: current(p) = pattern(S⁻¹(p)), rendered exactly.
    fn through(s: &Similarity, w: usize, h: usize) -> ImageF32 {
        let f = bumps();
        let c = centre(w, h);
        ImageF32::from_vec(
            w,
            h,
            (0..w * h)
                .map(|k| {
                    let (x, y) = s.inverse_apply(c, ((k % w) as f64, (k / w) as f64));
                    f(x, y) as f32
                })
                .collect(),
        )
    }

    fn sim(angle_deg: f64, scale: f64, tu: f64, tv: f64) -> Similarity {
        Similarity {
            angle: angle_deg.to_radians(),
            scale,
            tu,
            tv,
            rotation_confidence: 0.0,
            translation_confidence: 0.0,
        }
    }

    /// Known rotations (both signs), scales and translations are recovered from exactly
    /// rendered images: the sign conventions of the module doc hold.
    #[test]
    fn recovers_known_similarities() {
        let (w, h) = (160, 160);
        let reference = through(&sim(0.0, 1.0, 0.0, 0.0), w, h);
        let mut fm = FourierMellin::new(&reference);
        for (a, s, tu, tv) in [
            (0.0, 1.0, 0.0, 0.0),
            (5.0, 1.0, 0.0, 0.0),
            (-6.0, 1.0, 4.0, -3.0),
            (3.0, 1.06, -6.0, 2.0),
            (-2.0, 0.95, 0.0, 5.0),
        ] {
            let e = fm.estimate(&through(&sim(a, s, tu, tv), w, h), 0.0);
            let da = e.angle.to_degrees() - a;
            assert!(da.abs() < 0.5, "angle {a}° → {:.2}°", e.angle.to_degrees());
            assert!((e.scale / s - 1.0).abs() < 0.015, "scale {s} → {:.4}", e.scale);
            assert!((e.tu - tu).abs() < 1.0 && (e.tv - tv).abs() < 1.0, "t ({tu}, {tv}) → ({:.2}, {:.2})", e.tu, e.tv);
            assert!(e.rotation_confidence > 4.0, "rotation confidence {}", e.rotation_confidence);
        }
    }

    /// The score prefers the true similarity to the identity and to a wrong rotation.
    #[test]
    fn score_ranks_the_true_similarity_first() {
        let (w, h) = (128, 128);
        let reference = through(&sim(0.0, 1.0, 0.0, 0.0), w, h);
        let fm = FourierMellin::new(&reference);
        let truth = sim(4.0, 1.03, 3.0, -2.0);
        let current = through(&truth, w, h);
        let best = fm.score(&current, &truth);
        assert!(best > 0.999, "true similarity scores {best}");
        assert!(fm.score(&current, &Similarity::IDENTITY) < best - 0.05);
        assert!(fm.score(&current, &sim(-4.0, 1.03, 3.0, -2.0)) < best - 0.05);
    }

    /// S⁻¹ undoes S.
    #[test]
    fn inverse_apply_undoes_the_similarity() {
        let s = sim(7.0, 1.1, 3.0, -2.0);
        let c = (10.0, 20.0);
        let p = (13.0, 4.0);
        let (sn, cs) = s.angle.sin_cos();
        let fwd = (
            c.0 + s.scale * (cs * (p.0 - c.0) - sn * (p.1 - c.1)) + s.tu,
            c.1 + s.scale * (sn * (p.0 - c.0) + cs * (p.1 - c.1)) + s.tv,
        );
        let back = s.inverse_apply(c, fwd);
        assert!((back.0 - p.0).abs() < 1e-12 && (back.1 - p.1).abs() < 1e-12);
    }
}
