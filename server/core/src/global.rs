//! A global first estimate of the image translation by phase correlation, to bring a far-off
//! start inside the dense law's basin.
//!
//! Both images are taken at one pyramid level, cropped to the central n x n (n a power of two),
//! mean-removed and Hann-windowed; with F, G their 2-D Fourier transforms, the normalised
//! cross-power spectrum F·conj(G) / |F·conj(G)| transforms back to a peak at the shift s such
//! that current(u) ≈ desired(u − s). The peak is refined to sub-pixel by a parabola through its
//! neighbours along each axis. All buffers are allocated once.

use crate::image::ImageF32;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct C {
    pub(crate) re: f32,
    pub(crate) im: f32,
}

impl C {
    fn mul(self, o: C) -> C {
        C { re: self.re * o.re - self.im * o.im, im: self.re * o.im + self.im * o.re }
    }
    fn conj(self) -> C {
        C { re: self.re, im: -self.im }
    }
    pub(crate) fn norm(self) -> f32 {
        (self.re * self.re + self.im * self.im).sqrt()
    }
}

/// A 2-D FFT of n x n (n a power of two) with its twiddles, a column buffer and a Hann window.
pub(crate) struct Fft2 {
    pub(crate) n: usize,
    window: Vec<f32>,
    tw: Vec<C>,
    col: Vec<C>,
}

impl Fft2 {
    /// For the largest power of two n ≤ min(width, height, 256).
    pub(crate) fn fitting(width: usize, height: usize) -> Self {
        let side = width.min(height).min(256);
        let n = if side.is_power_of_two() { side } else { side.next_power_of_two() / 2 };
        let hann = |i: usize| 0.5 - 0.5 * (2.0 * std::f32::consts::PI * i as f32 / n as f32).cos();
        let mut window = vec![0f32; n * n];
        for j in 0..n {
            for i in 0..n {
                window[j * n + i] = hann(i) * hann(j);
            }
        }
        let tw: Vec<C> = (0..n / 2)
            .map(|k| {
                let a = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
                C { re: a.cos() as f32, im: a.sin() as f32 }
            })
            .collect();
        Fft2 { n, window, tw, col: vec![C::default(); n] }
    }

    /// The central n x n crop of `img`, mean removed and Hann-windowed, into `buf`.
    pub(crate) fn load(&self, img: &ImageF32, buf: &mut [C]) {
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
                buf[j * n + i] = C { re: (img.get(x0 + i, y0 + j) - mean) * self.window[j * n + i], im: 0.0 };
            }
        }
    }

    /// Rows then columns, in place.
    pub(crate) fn run(&mut self, buf: &mut [C], inverse: bool) {
        let n = self.n;
        for row in buf.chunks_exact_mut(n) {
            fft(row, &self.tw, inverse);
        }
        for i in 0..n {
            for j in 0..n {
                self.col[j] = buf[j * n + i];
            }
            fft(&mut self.col, &self.tw, inverse);
            for j in 0..n {
                buf[j * n + i] = self.col[j];
            }
        }
    }
}

/// In-place radix-2 FFT of `a` (length a power of two), with precomputed twiddles.
pub(crate) fn fft(a: &mut [C], tw: &[C], inverse: bool) {
    let n = a.len();
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            a.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let step = n / len;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let w = tw[k * step];
                let w = if inverse { w.conj() } else { w };
                let u = a[start + k];
                let v = a[start + k + len / 2].mul(w);
                a[start + k] = C { re: u.re + v.re, im: u.im + v.im };
                a[start + k + len / 2] = C { re: u.re - v.re, im: u.im - v.im };
            }
        }
        len <<= 1;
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
            let x = b.mul(r.conj());
            let m = (x.re * x.re + x.im * x.im).sqrt().max(1e-20);
            *b = C { re: x.re / m, im: x.im / m };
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

    /// The FFT matches a direct DFT.
    #[test]
    fn fft_matches_direct_dft() {
        let n = 16;
        let x: Vec<C> = (0..n).map(|k| C { re: ((k * 7) % 5) as f32 - 2.0, im: ((k * 3) % 4) as f32 }).collect();
        let tw: Vec<C> = (0..n / 2)
            .map(|k| {
                let a = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
                C { re: a.cos() as f32, im: a.sin() as f32 }
            })
            .collect();
        let mut y = x.clone();
        fft(&mut y, &tw, false);
        for (k, yk) in y.iter().enumerate() {
            let (mut re, mut im) = (0f64, 0f64);
            for (t, xt) in x.iter().enumerate() {
                let a = -2.0 * std::f64::consts::PI * (k * t) as f64 / n as f64;
                re += xt.re as f64 * a.cos() - xt.im as f64 * a.sin();
                im += xt.re as f64 * a.sin() + xt.im as f64 * a.cos();
            }
            assert!((yk.re as f64 - re).abs() < 1e-4 && (yk.im as f64 - im).abs() < 1e-4);
        }
    }
}
