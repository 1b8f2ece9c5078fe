//! A global first estimate of the image translation by phase correlation, to bring a far-off
//! start inside the dense law's basin.
//!
//! Both images are taken at one pyramid level, cropped to the central n x n (n a power of two),
//! mean-removed and Hann-windowed; with F, G their 2-D Fourier transforms, the normalised
//! cross-power spectrum F·conj(G) / |F·conj(G)| transforms back to a peak at the shift s such
//! that current(u) ≈ desired(u − s). The peak is refined to sub-pixel by a parabola through its
//! neighbours along each axis. All buffers are allocated once.

use crate::image::ImageF32;
use rustfft::{Fft, FftPlanner};
use std::sync::Arc;

/// A complex sample of a spectrum (rustfft's `Complex<f32>`).
pub type C = rustfft::num_complex::Complex32;

/// A 2-D FFT of n x n (n a power of two) with rustfft's plans, a transpose buffer, the plans'
/// scratch and a Hann window.
///
/// Why rustfft and not our own radix-2 (which this replaced): its SIMD kernels (AVX, SSE, NEON,
/// chosen at run time) do a 256² forward + inverse in 0.88 ms against our 4.43 ms (5.0x), 512²
/// in 6.1 ms against 24.4 ms (4.0x), and the servo's whole Fourier-Mellin global step at 512²
/// in 1.66 ms against 3.67 ms (`cargo bench -p photoservo-core --bench crates -- fft2`,
/// `--bench iteration -- Fourier`; medians, this 2-core machine), for no system dependency.
/// Both transforms are unnormalised (the inverse of the forward is n² times the input), as ours
/// were: phase correlation only needs the peak's place and its ratio to the mean.
pub struct Fft2 {
    pub n: usize,
    window: Vec<f32>,
    forward: Arc<dyn Fft<f32>>,
    inverse: Arc<dyn Fft<f32>>,
    scratch: Vec<C>,
    transposed: Vec<C>,
}

impl Fft2 {
    /// For the largest power of two n ≤ min(width, height, 256).
    pub fn fitting(width: usize, height: usize) -> Self {
        let side = width.min(height).min(256);
        let n = if side.is_power_of_two() { side } else { side.next_power_of_two() / 2 };
        Self::new(n)
    }

    /// For n x n.
    pub fn new(n: usize) -> Self {
        let hann = |i: usize| 0.5 - 0.5 * (2.0 * std::f32::consts::PI * i as f32 / n as f32).cos();
        let mut window = vec![0f32; n * n];
        for j in 0..n {
            for i in 0..n {
                window[j * n + i] = hann(i) * hann(j);
            }
        }
        let mut planner = FftPlanner::new();
        let forward = planner.plan_fft_forward(n);
        let inverse = planner.plan_fft_inverse(n);
        let len = forward.get_inplace_scratch_len().max(inverse.get_inplace_scratch_len());
        Fft2 { n, window, forward, inverse, scratch: vec![C::default(); len], transposed: vec![C::default(); n * n] }
    }

    /// The central n x n crop of `img`, mean removed and Hann-windowed, into `buf`.
    pub fn load(&self, img: &ImageF32, buf: &mut [C]) {
        let n = self.n;
        let (x0, y0) = ((img.width - n) / 2, (img.height - n) / 2);
        let mut mean = 0f64;
        for j in 0..n {
            for i in 0..n {
                mean += img.get(x0 + i, y0 + j) as f64;
            }
        }
        let mean = (mean / (n * n) as f64) as f32;
        for j in 0..n {
            for i in 0..n {
                buf[j * n + i] = C::new((img.get(x0 + i, y0 + j) - mean) * self.window[j * n + i], 0.0);
            }
        }
    }

    /// F[k, l] = Σ_j Σ_i buf[j, i] e^(∓2πi (k j + l i) / n) in place (− forward, + inverse,
    /// unnormalised): rows, then the columns as rows of the transpose.
    pub fn run(&mut self, buf: &mut [C], inverse: bool) {
        let n = self.n;
        let plan = if inverse { &self.inverse } else { &self.forward };
        plan.process_with_scratch(buf, &mut self.scratch);
        transpose(buf, &mut self.transposed, n);
        plan.process_with_scratch(&mut self.transposed, &mut self.scratch);
        transpose(&self.transposed, buf, n);
    }
}

/// `dst` = the transpose of the n x n `src`, in 32 x 32 tiles (both stay in cache).
fn transpose(src: &[C], dst: &mut [C], n: usize) {
    const T: usize = 32;
    for jb in (0..n).step_by(T) {
        for ib in (0..n).step_by(T) {
            for j in jb..(jb + T).min(n) {
                for i in ib..(ib + T).min(n) {
                    dst[i * n + j] = src[j * n + i];
                }
            }
        }
    }
}

/// Phase correlation against a fixed reference image.
pub struct PhaseCorrelator {
    fft: Fft2,
    reference: Vec<C>,
    buf: Vec<C>,
}

impl PhaseCorrelator {
    /// The correlator for `reference`, on its central n x n with n the largest power of two
    /// that fits (at most 256).
    pub fn new(reference: &ImageF32) -> Self {
        let mut fft = Fft2::fitting(reference.width, reference.height);
        let n = fft.n;
        let mut r = vec![C::default(); n * n];
        fft.load(reference, &mut r);
        fft.run(&mut r, false);
        PhaseCorrelator { fft, reference: r, buf: vec![C::default(); n * n] }
    }

    pub fn size(&self) -> usize {
        self.fft.n
    }

    /// The shift (du, dv) in pixels with current(u) ≈ reference(u − s), and the peak's height
    /// over the surface's mean magnitude (a confidence: noise gives about 1, a clean match
    /// tens to hundreds).
    pub fn shift(&mut self, current: &ImageF32) -> (f64, f64, f64) {
        let n = self.fft.n;
        self.fft.load(current, &mut self.buf);
        self.fft.run(&mut self.buf, false);
        for (b, r) in self.buf.iter_mut().zip(&self.reference) {
            let x = *b * r.conj();
            *b = x / x.norm().max(1e-20);
        }
        self.fft.run(&mut self.buf, true);
        let (mut best, mut at, mut sum) = (f32::MIN, 0usize, 0f64);
        for (k, c) in self.buf.iter().enumerate() {
            sum += c.re.abs() as f64;
            if c.re > best {
                best = c.re;
                at = k;
            }
        }
        let (pi, pj) = (at % n, at / n);
        let v = |i: usize, j: usize| self.buf[(j % n) * n + (i % n)].re as f64;
        let refine = |m: f64, c: f64, p: f64| {
            let d = m - 2.0 * c + p;
            if d.abs() > 1e-12 { (0.5 * (m - p) / d).clamp(-0.5, 0.5) } else { 0.0 }
        };
        let fx = refine(v(pi + n - 1, pj), v(pi, pj), v(pi + 1, pj));
        let fy = refine(v(pi, pj + n - 1), v(pi, pj), v(pi, pj + 1));
        let wrap = |p: usize| if p > n / 2 { p as f64 - n as f64 } else { p as f64 };
        let conf = best as f64 / (sum / (n * n) as f64).max(1e-12);
        (wrap(pi) + fx, wrap(pj) + fy, conf)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A broadband pattern (many random Gaussian bumps), as a function of continuous (u, v).
    pub(crate) fn bumps() -> impl Fn(f64, f64) -> f64 {
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let bumps: Vec<(f64, f64, f64, f64)> = (0..600)
            .map(|_| (rnd() * 220.0 - 30.0, rnd() * 200.0 - 30.0, 1.5 + rnd() * 4.0, rnd() * 80.0 - 40.0))
            .collect();
        move |x: f64, y: f64| {
            128.0
                + bumps
                    .iter()
                    .map(|&(cx, cy, s, a)| a * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp())
                    .sum::<f64>()
        }
    }

    /// The pattern at (u - dx, v - dy).
    fn texture(w: usize, h: usize, dx: f64, dy: f64) -> ImageF32 {
        let f = bumps();
        ImageF32::from_vec(w, h, (0..w * h).map(|k| f((k % w) as f64 - dx, (k / w) as f64 - dy) as f32).collect())
    }

    /// A known shift, integer and fractional, both signs, is recovered.
    #[test]
    fn recovers_known_shifts() {
        let reference = texture(160, 140, 0.0, 0.0);
        let mut pc = PhaseCorrelator::new(&reference);
        assert_eq!(pc.size(), 128);
        for (dx, dy) in [(5.0, -3.0), (-12.0, 7.0), (2.3, 0.6), (0.0, 0.0), (-20.4, -15.7)] {
            let (u, v, conf) = pc.shift(&texture(160, 140, dx, dy));
            assert!((u - dx).abs() < 0.3 && (v - dy).abs() < 0.3, "({dx}, {dy}) → ({u:.2}, {v:.2})");
            assert!(conf > 5.0, "confidence {conf}");
        }
    }

    /// The 2-D transform, forward and inverse, matches a direct 2-D DFT (the row, column and
    /// transpose wiring and the sign of each direction).
    #[test]
    fn fft2_matches_direct_dft() {
        let n = 8;
        let x: Vec<C> = (0..n * n).map(|k| C::new(((k * 7) % 5) as f32 - 2.0, ((k * 3) % 4) as f32)).collect();
        for inverse in [false, true] {
            let mut y = x.clone();
            Fft2::new(n).run(&mut y, inverse);
            let sign = if inverse { 1.0 } else { -1.0 };
            for (kl, ykl) in y.iter().enumerate() {
                let (k, l) = (kl / n, kl % n);
                let (mut re, mut im) = (0f64, 0f64);
                for (ji, xji) in x.iter().enumerate() {
                    let (j, i) = (ji / n, ji % n);
                    let a = sign * 2.0 * std::f64::consts::PI * ((k * j + l * i) % n) as f64 / n as f64;
                    re += xji.re as f64 * a.cos() - xji.im as f64 * a.sin();
                    im += xji.re as f64 * a.sin() + xji.im as f64 * a.cos();
                }
                assert!((ykl.re as f64 - re).abs() < 1e-3 && (ykl.im as f64 - im).abs() < 1e-3, "({k}, {l})");
            }
        }
    }
}
