//! Photometric Gaussian mixtures (Crombez, Mouaddib, Caron and Chaumette, "Visual servoing
//! with photometric Gaussian mixtures as dense features", T-RO 2019; the authors' code is
//! libPeR's `prPhotometricnnGMS` and `PGMPerspVS_levels.cpp`, PerceptionRobotique).
//!
//! Each pixel x_k of the region is a Gaussian of amplitude I(x_k) and extension λ_g, and the
//! feature is their (non-normalised) mixture sampled at points u of the region:
//!
//!   G(u) = Σ_k I(x_k) exp(−|u − x_k|² / (2 λ_g²)),
//!
//! the sum over the pixels within 3 λ_g of u (the authors' window, half side ⌊3 λ_g + ½⌋),
//! truncated at the region's edge. G is linear in the image, s = Φ I, so its interaction matrix
//! is L_s = Φ L_I (the authors write it as ∇G(u)ᵀ L_u, the same to first order: ∇G is the
//! mixture of the image's gradient when L_x varies slowly over the window). A large λ_g
//! smooths the cost and widens the basin; the law then runs a schedule of extensions
//! ([`schedule`]), from λ_g to a minimum where G is close to the image itself.
//!
//! The authors sample G at every pixel of an image reduced six times. Here the samples are
//! every ⌊λ_g / 2⌋ pixels (at least one) of the full image: a Gaussian of extension λ_g passes
//! exp(−2π²) ≈ 3·10⁻⁹ of its amplitude at that grid's Nyquist frequency, so the samples carry
//! what the dense mixture carries, and the Gauss-Newton step, whose sums over samples are
//! Riemann sums of the dense ones, is the same; the cost per level is then nearly constant.
//!
//! Φ is separable: Φ = K_y ⊗ K_x, with K an axis's samples × pixels matrix of Gaussian weights,
//! so s = K_y P K_xᵀ is taken in two passes (the rows first). Its rows are not orthonormal:
//! pixel noise of variance σ² gives s the covariance σ² ΦΦᵀ, and the estimate's covariance is
//! the sandwich σ² A⁻¹ (L_sᵀ ΦΦᵀ L_s) A⁻¹ with A = L_sᵀL_s ([`Pgm::adjoint`] gives Φᵀ).

/// The first extension for an image `width` pixels wide: 3/64 of it, the authors' example's
/// 5 pixels on their 640-pixel camera's image reduced six times (`PGMPerspVS_levels calib 6 5.0`).
pub fn default_lambda(width: usize) -> f64 {
    width as f64 * 3.0 / 64.0
}

/// The half side of a sample's window at extension λ, pixels: ⌊3λ + ½⌋ (the authors').
pub fn window_half(lambda: f64) -> usize {
    (3.0 * lambda + 0.5).floor() as usize
}

/// The extensions of the authors' schedule from `lambda` down to `lambda_min` (pixels):
/// λ_g, λ_g / 2, λ_g / 4, … while the next halving stays above 2 λ_min, then λ_min
/// (`PGMPerspVS_levels.cpp`: "1 PGM-VS with lambda_g + 1 PGM-VS with lambda_g/2 + 1 PGM-VS
/// with the minimal lambda_g"), at most `levels` of them (the first ones and λ_min; 1: λ_g
/// alone).
pub fn schedule(lambda: f64, lambda_min: f64, levels: usize) -> Vec<f64> {
    let mut most = 2;
    let mut test = lambda;
    while test > 2.0 * lambda_min {
        most += 1;
        test *= 0.5;
    }
    let levels = levels.clamp(1, most);
    let mut out = vec![lambda];
    for i in 1..levels.saturating_sub(1) {
        out.push(lambda * 0.5f64.powi(i as i32));
    }
    if levels > 1 {
        out.push(lambda_min);
    }
    out
}

/// One axis's Gaussian weights: for each sample, the pixels it sums and their weights.
#[derive(Clone, Debug)]
struct Axis {
    samples: usize,
    /// The first sample's pixel and the samples' spacing.
    start: usize,
    stride: usize,
    /// The first pixel each sample sums.
    first: Vec<usize>,
    /// Where each sample's weights begin in `weights` (samples + 1 entries).
    offsets: Vec<usize>,
    weights: Vec<f64>,
}

impl Axis {
    /// `pixels` pixels, samples every ⌊λ/2⌋ (at least 1), centred in the axis.
    fn new(pixels: usize, lambda: f64) -> Self {
        let stride = ((lambda / 2.0).floor() as usize).max(1);
        let samples = (pixels - 1) / stride + 1;
        let start = (pixels - 1 - (samples - 1) * stride) / 2;
        let half = window_half(lambda) as isize;
        let k = -0.5 / (lambda * lambda);
        let (mut first, mut offsets, mut weights) = (Vec::new(), vec![0], Vec::new());
        for j in 0..samples {
            let u = (start + j * stride) as isize;
            let lo = (u - half).max(0) as usize;
            let hi = ((u + half) as usize).min(pixels - 1);
            first.push(lo);
            weights.extend((lo..=hi).map(|i| {
                let d = i as f64 - u as f64;
                (k * d * d).exp()
            }));
            offsets.push(weights.len());
        }
        Axis { samples, start, stride, first, offsets, weights }
    }

    fn sample(&self, j: usize) -> (usize, &[f64]) {
        (self.first[j], &self.weights[self.offsets[j]..self.offsets[j + 1]])
    }
}

/// The mixture over an h × w region at one extension of a schedule ([module doc](self)).
#[derive(Clone, Debug)]
pub struct Pgm {
    h: usize,
    w: usize,
    schedule: Vec<f64>,
    level: usize,
    /// (K_y, K_x) per level.
    axes: Vec<(Axis, Axis)>,
    /// The first pass, h × (samples along x), sized for the finest level.
    t: Vec<f64>,
}

impl Pgm {
    /// The mixture of an `h` × `w` region, starting at `schedule[0]` (pixels; see [`schedule`]).
    pub fn new(h: usize, w: usize, schedule: Vec<f64>) -> Self {
        assert!(!schedule.is_empty() && schedule.iter().all(|&l| l > 0.0), "a schedule of positive extensions");
        let axes: Vec<_> = schedule.iter().map(|&l| (Axis::new(h, l), Axis::new(w, l))).collect();
        let t_len = axes.iter().map(|(_, x)| h * x.samples).max().unwrap_or(0);
        Pgm { h, w, schedule, level: 0, axes, t: vec![0.0; t_len] }
    }

    /// The extensions, coarse to fine.
    pub fn schedule(&self) -> &[f64] {
        &self.schedule
    }
    pub fn level(&self) -> usize {
        self.level
    }
    /// λ_g now, pixels.
    pub fn lambda(&self) -> f64 {
        self.schedule[self.level]
    }
    pub fn set_level(&mut self, level: usize) {
        assert!(level < self.schedule.len(), "a level of the schedule");
        self.level = level;
    }
    /// The samples at the current extension.
    pub fn size(&self) -> usize {
        let (y, x) = &self.axes[self.level];
        y.samples * x.samples
    }
    /// The samples at the finest extension (the most of any level).
    pub fn max_size(&self) -> usize {
        self.axes.iter().map(|(y, x)| y.samples * x.samples).max().unwrap_or(0)
    }

    /// G at the current extension's samples (row-major) of the region whose row i is `row(i)`.
    pub fn project<'a>(&mut self, row: impl Fn(usize) -> &'a [f32], out: &mut [f64]) {
        let (ky, kx) = &self.axes[self.level];
        let sx = kx.samples;
        let t = &mut self.t[..self.h * sx];
        for i in 0..self.h {
            let r = row(i);
            for j in 0..sx {
                let (lo, wts) = kx.sample(j);
                t[i * sx + j] = r[lo..lo + wts.len()].iter().zip(wts).map(|(&p, &g)| p as f64 * g).sum();
            }
        }
        for jy in 0..ky.samples {
            let (lo, wts) = ky.sample(jy);
            let o = &mut out[jy * sx..(jy + 1) * sx];
            o.iter_mut().for_each(|v| *v = 0.0);
            for (i, &g) in (lo..).zip(wts) {
                for (v, &tv) in o.iter_mut().zip(&t[i * sx..(i + 1) * sx]) {
                    *v += g * tv;
                }
            }
        }
    }

    /// Φᵀ s: the region's pixels (row-major) from values at the current extension's samples.
    /// For the precision bound's ΦΦᵀ; it allocates.
    pub fn adjoint(&self, s: &[f64]) -> Vec<f64> {
        let (ky, kx) = &self.axes[self.level];
        let sx = kx.samples;
        // U = K_yᵀ S (h × sx), then P = U K_x (h × w).
        let mut u = vec![0.0; self.h * sx];
        for jy in 0..ky.samples {
            let (lo, wts) = ky.sample(jy);
            for (i, &g) in (lo..).zip(wts) {
                for (uv, &sv) in u[i * sx..(i + 1) * sx].iter_mut().zip(&s[jy * sx..(jy + 1) * sx]) {
                    *uv += g * sv;
                }
            }
        }
        let mut p = vec![0.0; self.h * self.w];
        for i in 0..self.h {
            for jx in 0..sx {
                let (lo, wts) = kx.sample(jx);
                let uv = u[i * sx + jx];
                for (pv, &g) in p[i * self.w + lo..].iter_mut().zip(wts) {
                    *pv += g * uv;
                }
            }
        }
        p
    }

    /// The sample points of the current extension, (row, column) in the region.
    pub fn sample_points(&self) -> Vec<(f64, f64)> {
        let (ky, kx) = &self.axes[self.level];
        let at = |a: &Axis, j: usize| (a.start + j * a.stride) as f64;
        (0..ky.samples).flat_map(|jy| (0..kx.samples).map(move |jx| (at(ky, jy), at(kx, jx)))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The authors' schedule, counted by hand from `PGMPerspVS_levels.cpp`'s loop: from 5 with
    /// a minimum of 1 the most levels are 4 (5 > 2, 2.5 > 2, 1.25 stops), 5, 2.5, 1.25, 1.
    #[test]
    fn the_schedule_is_the_authors() {
        assert_eq!(schedule(5.0, 1.0, 99), vec![5.0, 2.5, 1.25, 1.0]);
        assert_eq!(schedule(5.0, 1.0, 2), vec![5.0, 1.0]);
        assert_eq!(schedule(5.0, 1.0, 1), vec![5.0]);
        assert_eq!(schedule(5.0, 0.34, 3), vec![5.0, 2.5, 0.34]);
        assert_eq!(schedule(24.0, 1.0, 99), vec![24.0, 12.0, 6.0, 3.0, 1.5, 1.0]);
    }

    fn image(h: usize, w: usize) -> Vec<f32> {
        (0..h * w).map(|i| ((i * 7919 % 251) as f32) + ((i / w) as f32 * 0.3).sin() * 20.0).collect()
    }

    /// The two-pass projection against the mixture's definition summed directly:
    /// G(u) = Σ_k I(x_k) exp(−|u − x_k|² / 2λ²) over the pixels within the window.
    #[test]
    fn the_projection_is_the_mixture_summed_directly() {
        let (h, w) = (23, 31);
        let im = image(h, w);
        for lambda in [1.0, 2.7, 6.0] {
            let mut g = Pgm::new(h, w, vec![lambda]);
            let mut out = vec![0.0; g.size()];
            g.project(|i| &im[i * w..(i + 1) * w], &mut out);
            let half = (3.0 * lambda + 0.5).floor();
            for (s, &(uy, ux)) in g.sample_points().iter().enumerate() {
                let mut direct = 0.0;
                for y in 0..h {
                    for x in 0..w {
                        let (dy, dx) = (y as f64 - uy, x as f64 - ux);
                        if dy.abs() <= half && dx.abs() <= half {
                            direct += im[y * w + x] as f64 * (-(dx * dx + dy * dy) / (2.0 * lambda * lambda)).exp();
                        }
                    }
                }
                assert!((out[s] - direct).abs() < 1e-6 * direct.abs().max(1.0), "λ {lambda} sample {s}");
            }
        }
    }

    /// ⟨Φp, s⟩ = ⟨p, Φᵀs⟩ for random p and s: the adjoint the bound uses is Φ's transpose.
    #[test]
    fn the_adjoint_is_the_transpose() {
        let (h, w) = (19, 26);
        let p = image(h, w);
        let mut g = Pgm::new(h, w, vec![3.3]);
        let s: Vec<f64> = (0..g.size()).map(|i| ((i * 31 % 17) as f64) - 8.0).collect();
        let mut phi_p = vec![0.0; g.size()];
        g.project(|i| &p[i * w..(i + 1) * w], &mut phi_p);
        let lhs: f64 = phi_p.iter().zip(&s).map(|(a, b)| a * b).sum();
        let rhs: f64 = g.adjoint(&s).iter().zip(&p).map(|(a, &b)| a * b as f64).sum();
        assert!((lhs - rhs).abs() < 1e-9 * lhs.abs(), "{lhs} against {rhs}");
    }

    /// Samples every ⌊λ/2⌋ pixels: a level's samples cover the region, the finest is dense.
    #[test]
    fn the_samples_thin_with_the_extension() {
        let g = Pgm::new(100, 80, schedule(24.0, 1.0, 99));
        assert_eq!(g.max_size(), 100 * 80);
        assert_eq!(g.size(), ((99 / 12) + 1) * ((79 / 12) + 1));
    }
}
