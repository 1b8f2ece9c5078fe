//! The precision bound: with independent per-pixel noise of variance σ² in each frame, n frames
//! averaged for the current image and n* for the desired one, the error e = I - I* has variance
//! σ_eff² = v(n) + v(n*) per pixel, and any unbiased estimate of the pose from that pair has
//! covariance at least σ_eff² (J_sᵀ J_s)⁻¹ (the Cramér-Rao bound of the linearised model). Its
//! square-rooted diagonal is the best accuracy per axis that one image pair supports.
//!
//! σ includes the 8-bit quantisation (q² = 1/12 grey level²): σ² = σ_s² + q² with σ_s the
//! sensor's own noise. The sensor part averages as 1/n; the quantisation part only as far as
//! the sensor noise dithers it — n identical noiseless frames round identically:
//! v(n) = σ_s²/n + q²/n_q, n_q = min(n, 1 + 4σ_s²).

use nalgebra::Matrix6;

/// The quantisation variance of 8-bit grey levels, q² = 1/12.
pub const QUANTISATION_VARIANCE: f64 = 1.0 / 12.0;

/// v(n): the per-pixel variance of the mean of n frames with per-frame σ (quantisation
/// included), see the module doc.
pub fn mean_variance(sigma: f64, frames: u32) -> f64 {
    let n = frames.max(1) as f64;
    let q2 = QUANTISATION_VARIANCE.min(sigma * sigma);
    let s2 = sigma * sigma - q2;
    s2 / n + q2 / n.min(1.0 + 4.0 * s2)
}

/// σ_eff² = v(n) + v(n*).
pub fn effective_variance(sigma: f64, frames: u32, desired_frames: u32) -> f64 {
    mean_variance(sigma, frames) + mean_variance(sigma, desired_frames)
}

/// sqrt(diag(σ_eff² H⁻¹)) in SI units (metres, radians), H = J_sᵀ J_s. An axis that H cannot
/// observe gets +∞.
pub fn bound(h: &Matrix6<f64>, sigma_eff2: f64) -> [f64; 6] {
    // Jacobi-scale for conditioning, then invert: (D S D)⁻¹ = D⁻¹ S⁻¹ D⁻¹.
    let mut d = [0f64; 6];
    for (i, di) in d.iter_mut().enumerate() {
        let hii = h[(i, i)];
        *di = if hii > 0.0 { 1.0 / hii.sqrt() } else { 0.0 };
    }
    let mut out = [f64::INFINITY; 6];
    if d.contains(&0.0) {
        return out;
    }
    let s = Matrix6::from_fn(|i, j| h[(i, j)] * d[i] * d[j]);
    let Some(inv) = s.try_inverse() else {
        return out;
    };
    for i in 0..6 {
        let v = inv[(i, i)] * d[i] * d[i] * sigma_eff2;
        out[i] = if v.is_finite() && v >= 0.0 && inv[(i, i)] < 1e12 { v.sqrt() } else { f64::INFINITY };
    }
    out
}

/// A run's own evidence on its bound. Near the goal each iteration's predicted correction c_k is
/// the remaining error seen through that iteration's image noise; after the commanded step s_k
/// the next one should read c_k − s_k, so the innovation d_k = c_{k+1} − c_k + s_k is the
/// difference of two iterations' noise. The desired image's noise is the same every iteration
/// and cancels: the innovations show the current images' part of the bound alone, for an
/// iteration of n frames `share` = √(v(n) / (v(n_fine) + v(n*))) of the fine bound, so that
/// d_k has variance (share_k² + share_{k+1}²) bound². A spread well above that says the bound
/// promises more than the images hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndCheck {
    /// The iterations it was made over.
    pub iterations: usize,
    /// Per axis, the RMS of the innovations each over its expected standard deviation (NaN
    /// where the bound is infinite): about 1 when the bound is honest.
    pub spread_over_expected: [f64; 6],
}

/// The ratio above which an axis's spread calls its bound optimistic: the RMS of k honest
/// innovations exceeds twice its expectation with probability P(χ²_k > 4k), under 5 % for k = 2
/// and under 0.3 % from k = 4.
pub const OPTIMISTIC_SPREAD: f64 = 2.0;

/// See [`EndCheck::near`].
pub const NEAR_BOUNDS: f64 = 10.0;

impl EndCheck {
    /// From the last iterations' (correction, commanded step, share) in order (SI, at least
    /// three) and the fine bound.
    pub fn new(last: &[([f64; 6], [f64; 6], f64)], bound: &[f64; 6]) -> Option<EndCheck> {
        let n = last.len();
        if n < 3 {
            return None;
        }
        let mut out = [f64::NAN; 6];
        for (i, o) in out.iter_mut().enumerate() {
            if !(bound[i].is_finite() && bound[i] > 0.0) {
                continue;
            }
            let ss: f64 = last
                .windows(2)
                .map(|w| {
                    let d = w[1].0[i] - w[0].0[i] + w[0].1[i];
                    d * d / ((w[0].2 * w[0].2 + w[1].2 * w[1].2) * bound[i] * bound[i])
                })
                .sum();
            *o = (ss / (n - 1) as f64).sqrt();
        }
        Some(EndCheck { iterations: n, spread_over_expected: out })
    }

    /// Whether an iteration's correction is near enough the goal for the check (within
    /// [`NEAR_BOUNDS`] fine bounds on every observable axis), where the linear model holds and
    /// the innovations are noise.
    pub fn near(correction: &[f64], bound: &[f64; 6]) -> bool {
        (0..6).all(|i| !bound[i].is_finite() || correction[i].abs() <= NEAR_BOUNDS * bound[i])
    }

    /// The axes whose spread exceeds [`OPTIMISTIC_SPREAD`], largest first.
    pub fn optimistic(&self) -> Vec<usize> {
        let mut v: Vec<usize> = (0..6).filter(|&i| self.spread_over_expected[i] > OPTIMISTIC_SPREAD).collect();
        v.sort_by(|&a, &b| self.spread_over_expected[b].total_cmp(&self.spread_over_expected[a]));
        v
    }
}

/// How many of the last iterations near the goal an [`EndWindow`] keeps.
pub const END_WINDOW: usize = 8;

/// The last iterations near the goal at full resolution, in a ring allocated with it (the servo
/// loop pushes every iteration; nothing allocates): what [`EndCheck::new`] is made from, for
/// the server's runs and the scenarios' trials alike.
#[derive(Clone, Debug)]
pub struct EndWindow {
    ring: [([f64; 6], [f64; 6], f64); END_WINDOW],
    /// Iterations near the goal in a row, the latest last.
    run: usize,
}

impl Default for EndWindow {
    fn default() -> Self {
        EndWindow { ring: [([0.0; 6], [0.0; 6], 0.0); END_WINDOW], run: 0 }
    }
}

impl EndWindow {
    /// One iteration: its level, predicted correction and commanded step (SI) and its images'
    /// `share` of the fine `bound`. Anything but a full-resolution iteration [`EndCheck::near`]
    /// the goal starts the window again.
    pub fn push(&mut self, level: usize, correction: &[f64], step: &[f64], share: f64, bound: &[f64; 6]) {
        if level != 0 || !EndCheck::near(correction, bound) {
            self.run = 0;
            return;
        }
        self.ring[self.run % END_WINDOW] =
            (std::array::from_fn(|k| correction[k]), std::array::from_fn(|k| step[k]), share);
        self.run += 1;
    }

    /// The check over the window, oldest first; None with fewer than three iterations.
    pub fn check(&self, bound: &[f64; 6]) -> Option<EndCheck> {
        let n = self.run.min(END_WINDOW);
        let mut ordered = [([0.0; 6], [0.0; 6], 0.0); END_WINDOW];
        for (o, k) in ordered.iter_mut().zip(self.run - n..self.run) {
            *o = self.ring[k % END_WINDOW];
        }
        EndCheck::new(&ordered[..n], bound)
    }
}

/// √(v(n) / (v(n_fine) + v(n*))): an n-frame current image's share of the fine bound.
pub fn current_share(sigma: f64, frames: u32, frames_fine: u32, desired_frames: u32) -> f64 {
    let total = mean_variance(sigma, frames_fine) + mean_variance(sigma, desired_frames);
    if total > 0.0 { (mean_variance(sigma, frames) / total).sqrt() } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Averaging reduces sensor noise as 1/n; noiseless 8-bit frames gain nothing from it;
    /// strongly dithered quantisation averages like noise.
    #[test]
    fn averaging_follows_the_noise_model() {
        let q2 = QUANTISATION_VARIANCE;
        let s = (4.0 + q2).sqrt();
        assert!((mean_variance(s, 1) - (4.0 + q2)).abs() < 1e-12);
        assert!((mean_variance(s, 8) - (4.0 + q2) / 8.0).abs() < 1e-12);
        assert!((mean_variance(q2.sqrt(), 8) - q2).abs() < 1e-12);
        assert!((effective_variance(s, 4, 8) - (4.0 + q2) * (0.25 + 0.125)).abs() < 1e-12);
    }

    /// A servo converging exactly (each correction the last minus its step) reads 0 whatever
    /// the error left; noise on each correction of the size its share predicts reads 1, three
    /// times that 3 and optimistic; an infinite bound is not judged.
    #[test]
    fn the_end_check_compares_the_innovations_with_the_bound() {
        let bound = [1.0, 1.0, 1.0, 1.0, 1.0, f64::INFINITY];
        let f = 0.5;
        // Converging: c halves each step, the step taken is half of it, no noise.
        let mut clean = Vec::new();
        let mut c = 8.0;
        for _ in 0..6 {
            clean.push(([c; 6], [c / 2.0; 6], f));
            c /= 2.0;
        }
        let k = EndCheck::new(&clean, &bound).unwrap();
        assert!(k.spread_over_expected[..5].iter().all(|&r| r.abs() < 1e-12), "{k:?}");
        // Noise ±s alternating, no motion: innovations ±2s against √(2 f²): s = f/√2 reads 1.
        let s = f / 2f64.sqrt();
        let noisy: Vec<([f64; 6], [f64; 6], f64)> =
            [-s, s, -s, s].iter().map(|&d| ([d, d, d, d, 3.0 * d, d], [0.0; 6], f)).collect();
        let k = EndCheck::new(&noisy, &bound).unwrap();
        assert!((k.spread_over_expected[0] - 1.0).abs() < 1e-9, "{k:?}");
        assert!((k.spread_over_expected[4] - 3.0).abs() < 1e-9, "{k:?}");
        assert!(k.spread_over_expected[5].is_nan());
        assert_eq!(k.optimistic(), vec![4]);
        assert!(EndCheck::new(&noisy[..2], &bound).is_none());
        // An n-frame image's share: with n = n_fine = n*, √½.
        assert!((current_share(2.0, 4, 4, 4) - 0.5f64.sqrt()).abs() < 1e-12);
    }

    /// The window keeps the last eight iterations near the goal, oldest first, and starts again
    /// after one that is not: its check is the check of exactly those.
    #[test]
    fn the_window_checks_the_last_iterations_near_the_goal() {
        let bound = [1.0; 6];
        let it = |k: usize| ([0.1 * k as f64; 6], [0.05 * (k % 3) as f64; 6], 0.5);
        let mut w = EndWindow::default();
        w.push(0, &[50.0; 6], &[0.0; 6], 0.5, &bound);
        assert!(w.check(&bound).is_none(), "a correction of 50 bounds is not near");
        for k in 0..3 {
            let (c, s, f) = it(k);
            w.push(1, &c, &s, f, &bound);
        }
        assert!(w.check(&bound).is_none(), "a coarse level is not the end");
        for k in 0..12 {
            let (c, s, f) = it(k);
            w.push(0, &c, &s, f, &bound);
        }
        let last: Vec<_> = (4..12).map(it).collect();
        assert_eq!(w.check(&bound), EndCheck::new(&last, &bound));
    }
}
