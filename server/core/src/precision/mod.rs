//! The precision bound: with independent per-pixel noise of variance σ² in each frame, n frames
//! averaged for the current image and n* for the desired one, the error e = I - I* has variance
//! σ_eff² = v(n) + v(n*) per pixel, and any unbiased estimate of the pose from that pair has
//! covariance at least σ_eff² (J_sᵀ J_s)⁻¹ (the Cramér-Rao bound of the linearised model). Its
//! square-rooted diagonal is the best accuracy per axis that one image pair supports. The servo's
//! interaction matrix is taken from noisy gradients, which spreads the end further by
//! v(n) v(n*) H⁻¹ v_g G H⁻¹ ([`sandwich_diagonal`], [`BoundModel::with_crossed`]; the servo's
//! `bound_model` derives it).
//!
//! σ includes the 8-bit quantisation (q² = 1/12 grey level²): σ² = σ_s² + q² with σ_s the
//! sensor's own noise. The sensor part averages as 1/n; the quantisation part only as far as
//! the sensor noise dithers it — n identical noiseless frames round identically:
//! v(n) = σ_s²/n + q²/n_q, n_q = min(n, 1 + 4σ_s²).
//!
//! Where the run ends is further off by where the stage lands against where it was sent: its
//! repeatability, its resolution's rounding and half its backlash, per axis ([`stage_spread`],
//! σ_st). Twice: a move to q lands at q + ε with ε new at every move, so the last correction,
//! computed from an image of q_k + ε_k, takes out an ε_k that the next move does not repeat, and
//! the end is off by ε_{k+1} − ε_k, of variance 2σ_st² (in the stage's reported frame too, where
//! the desired image's own landing ε_0 takes the place of ε_{k+1}).
//! The bound a run is held to is the three in quadrature, told apart by how they repeat
//! ([`BoundParts`]): the desired image's part is the same on every visit to that image (an
//! offset, the accuracy), the current images' and the stage's parts differ visit to visit (the
//! repeatability). [`BoundModel`] holds √diag(H⁻¹) once and scales it per part.
//!
//! The run's own evidence on its bound is [`EndCheck`], over the [`EndWindow`] of its last
//! iterations near the goal and their fine frames ([`end_check`]).

mod end_check;

pub use end_check::{
    END_WINDOW, EndCheck, EndSample, EndWindow, FrameSpread, FrameTerms, NEAR_BOUNDS, OPTIMISTIC_SPREAD,
};

use nalgebra::Matrix6;

/// The quantisation variance of 8-bit grey levels, q² = 1/12.
pub const QUANTISATION_VARIANCE: f64 = 1.0 / 12.0;

/// v(n): the per-pixel variance of the mean of n frames with per-frame σ (quantisation
/// included), see the module doc.
pub fn mean_variance(sigma: f64, frames: u32) -> f64 {
    let n = frames.max(1) as f64;
    let (q2, s2) = quantisation_and_sensor(sigma);
    s2 / n + q2 / n.min(1.0 + 4.0 * s2)
}

/// σ² split into its quantisation q² (at most 1/12) and the sensor's s² = σ² − q².
fn quantisation_and_sensor(sigma: f64) -> (f64, f64) {
    let q2 = QUANTISATION_VARIANCE.min(sigma * sigma);
    (q2, sigma * sigma - q2)
}

/// The part of v(n) that another frame of the same scene does not share: v(n) less the
/// quantisation floor q²/(1 + 4 s²) that no averaging removes (s² = σ² − q²). Two images of the
/// plate at the same pose carry that floor alike (too little noise to dither the rounding, they
/// round alike), so it is no error of one against the other.
pub fn independent_variance(sigma: f64, frames: u32) -> f64 {
    let (q2, s2) = quantisation_and_sensor(sigma);
    (mean_variance(sigma, frames) - q2 / (1.0 + 4.0 * s2)).max(0.0)
}

/// H = D S D with D = diag(H)^(-1/2) (Jacobi scaling, for conditioning): D's diagonal and S⁻¹,
/// so that H⁻¹ = D S⁻¹ D; None when an axis has no information or S is singular.
fn jacobi_inverse(h: &Matrix6<f64>) -> Option<([f64; 6], Matrix6<f64>)> {
    let d: [f64; 6] = std::array::from_fn(|i| if h[(i, i)] > 0.0 { 1.0 / h[(i, i)].sqrt() } else { 0.0 });
    if d.contains(&0.0) {
        return None;
    }
    Matrix6::from_fn(|i, j| h[(i, j)] * d[i] * d[j]).try_inverse().map(|inv| (d, inv))
}

/// Whether axis i of a Jacobi-scaled inverse is observed: its variance v finite and
/// non-negative, and S⁻¹'s diagonal not beyond 1e12 (a direction the image cannot resolve).
fn observed(v: f64, inv: &Matrix6<f64>, i: usize) -> bool {
    v.is_finite() && v >= 0.0 && inv[(i, i)] < 1e12
}

/// diag(H⁻¹ G H⁻¹), the variance a noise of covariance G in the normal equations' right-hand
/// side adds to their solution (SI², +∞ where H cannot observe the axis), with the same Jacobi
/// scaling as [`bound`].
pub fn sandwich_diagonal(h: &Matrix6<f64>, g: &Matrix6<f64>) -> [f64; 6] {
    let Some((d, inv)) = jacobi_inverse(h) else {
        return [f64::INFINITY; 6];
    };
    // H⁻¹ G H⁻¹ = D S⁻¹ (D G D) S⁻¹ D.
    let k = inv * Matrix6::from_fn(|i, j| g[(i, j)] * d[i] * d[j]) * inv;
    std::array::from_fn(|i| {
        let v = k[(i, i)] * d[i] * d[i];
        if observed(v, &inv, i) { v } else { f64::INFINITY }
    })
}

/// sqrt(diag(σ_eff² H⁻¹)) in SI units (metres, radians), H = J_sᵀ J_s. An axis that H cannot
/// observe gets +∞.
pub fn bound(h: &Matrix6<f64>, sigma_eff2: f64) -> [f64; 6] {
    let Some((d, inv)) = jacobi_inverse(h) else {
        return [f64::INFINITY; 6];
    };
    std::array::from_fn(|i| {
        let v = inv[(i, i)] * d[i] * d[i] * sigma_eff2;
        if observed(v, &inv, i) { v.sqrt() } else { f64::INFINITY }
    })
}

/// σ per axis of where a stage lands against where it was sent (SI: metres for x, y, z, radians
/// for the rotations): repeatability σ_r, the resolution r's rounding (uniform, r²/12) and,
/// on the translations, half the backlash b lost on a reversal (±b/2, (b/2)²):
/// σ_stage² = σ_r² + r²/12 (+ b²/4).
pub fn stage_spread(repeatability_m: f64, repeatability_rad: f64, backlash_m: f64, resolution: &[f64; 6]) -> [f64; 6] {
    std::array::from_fn(|i| {
        let (rep, lost) = if i < 3 { (repeatability_m, backlash_m / 2.0) } else { (repeatability_rad, 0.0) };
        (rep * rep + resolution[i] * resolution[i] / 12.0 + lost * lost).sqrt()
    })
}

/// The precision bound per axis (SI) by where its noise comes from; the bound is their sum in
/// quadrature, [`BoundParts::total`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundParts {
    /// The current images' noise, √(v(n) diag(H⁻¹) + v(n) v(n*) diag(H⁻¹ v_g G H⁻¹)): new at
    /// every iteration and every visit. The second term is the noisy interaction matrix's
    /// ([`BoundModel::with_crossed`]).
    pub current: [f64; 6],
    /// The desired image's noise, √v(n*) √diag(H⁻¹): the same at every iteration and on every
    /// visit to that desired image or stored target, so the visits' spread cannot show it.
    pub desired: [f64; 6],
    /// Where the stage lands against where it was sent, √2 [`stage_spread`]: the last move's
    /// landing and the one before it, which the last correction took out (module doc).
    pub stage: [f64; 6],
}

impl BoundParts {
    /// √(current² + desired² + stage²): how far from the goal a run ends, one σ.
    pub fn total(&self) -> [f64; 6] {
        std::array::from_fn(|i| (self.current[i].powi(2) + self.desired[i].powi(2) + self.stage[i].powi(2)).sqrt())
    }
    /// √(current² + stage²): what differs visit to visit (the repeatability, one σ).
    pub fn varying(&self) -> [f64; 6] {
        std::array::from_fn(|i| (self.current[i].powi(2) + self.stage[i].powi(2)).sqrt())
    }
}

/// The bound of one desired image: √diag(H⁻¹) of its H, the per-frame σ, the frames n* it
/// averages and the stage's [`stage_spread`]; every image part is a scale of the one inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundModel {
    /// √diag(H⁻¹), SI per unit grey level (∞ where H cannot observe the axis).
    unit: [f64; 6],
    /// diag(H⁻¹ v_g G H⁻¹), SI² per unit grey level⁴: the noisy interaction matrix's term (0
    /// until [`BoundModel::with_crossed`]).
    crossed: [f64; 6],
    sigma: f64,
    desired_frames: u32,
    stage: [f64; 6],
}

/// Whether, and with how many desired frames, a desired image's part of the bound reaches an
/// accuracy ([`BoundModel::desired_frames_for`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FramesFor {
    /// This many frames (n*) at least.
    Frames(u32),
    /// No number up to the limit reaches it: the quantisation's floor (identical frames round
    /// identically), or an axis the image cannot observe.
    Unreachable,
}

impl BoundModel {
    /// From H = J_sᵀJ_s (pose units, as [`bound`] takes it).
    pub fn new(h: &Matrix6<f64>, sigma: f64, desired_frames: u32, stage: [f64; 6]) -> Self {
        BoundModel { unit: bound(h, 1.0), crossed: [0.0; 6], sigma, desired_frames, stage }
    }
    /// A desired image nothing can be estimated from (every axis ∞).
    pub fn unobservable(sigma: f64, desired_frames: u32, stage: [f64; 6]) -> Self {
        BoundModel { unit: [f64::INFINITY; 6], crossed: [0.0; 6], sigma, desired_frames, stage }
    }
    /// With the noisy interaction matrix's term: `crossed` = diag(H⁻¹ v_g G H⁻¹), G the
    /// gradients' geometry (the servo's `bound_model` says where it comes from). Each current
    /// image's noise then spreads the end by v(n) v(n*) times it more, per axis.
    pub fn with_crossed(mut self, crossed: [f64; 6]) -> Self {
        self.crossed = crossed;
        self
    }
    /// The parts with n-frame current images.
    pub fn parts(&self, frames: u32) -> BoundParts {
        let (vc, vd) = (mean_variance(self.sigma, frames), mean_variance(self.sigma, self.desired_frames));
        BoundParts {
            current: self.current_for(vc, vd),
            desired: self.unit.map(|u| u * vd.sqrt()),
            stage: self.stage.map(|s| std::f64::consts::SQRT_2 * s),
        }
    }
    /// How far one frame's correction strays from the mean of several taken at one pose, SI
    /// per axis: one frame's current part with the noise a frame does not share
    /// ([`independent_variance`]: frames of one scene round alike), √(v₁ diag(H⁻¹) +
    /// v₁ v(n*) diag(H⁻¹ v_g G H⁻¹)). The desired image's noise and the stage's landing are
    /// common to the frames and do not spread them.
    pub fn frame_spread(&self) -> [f64; 6] {
        self.current_for(independent_variance(self.sigma, 1), mean_variance(self.sigma, self.desired_frames))
    }
    /// √(v diag(H⁻¹) + v v* diag(H⁻¹ v_g G H⁻¹)) per axis for a current image's noise variance v
    /// and the desired image's v* (∞ where the axis is unobservable).
    fn current_for(&self, v: f64, v_desired: f64) -> [f64; 6] {
        std::array::from_fn(|i| {
            let u = self.unit[i];
            if u.is_finite() { (u * u * v + self.crossed[i] * v * v_desired).sqrt() } else { u }
        })
    }
    /// [`BoundParts::total`] with n-frame current images.
    pub fn total(&self, frames: u32) -> [f64; 6] {
        self.parts(frames).total()
    }
    /// The fewest desired frames n* ≤ `max` whose part of the bound, √v(n*) √diag(H⁻¹)_i, is
    /// within `accuracy[i]` on every axis given (SI; None: not asked). v(n) decreases with n,
    /// so the least n is found by bisection.
    pub fn desired_frames_for(&self, accuracy: &[Option<f64>; 6], max: u32) -> FramesFor {
        // The largest v(n*) every asked axis allows.
        let mut allowed = f64::INFINITY;
        for (a, u) in accuracy.iter().zip(self.unit) {
            if let Some(a) = a {
                if !u.is_finite() || u <= 0.0 {
                    return FramesFor::Unreachable;
                }
                allowed = allowed.min((a / u).powi(2));
            }
        }
        let fits = |n: u32| mean_variance(self.sigma, n) <= allowed;
        if !fits(max.max(1)) {
            return FramesFor::Unreachable;
        }
        let (mut lo, mut hi) = (1u32, max.max(1));
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if fits(mid) { hi = mid } else { lo = mid + 1 }
        }
        FramesFor::Frames(lo)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// σ_eff² = v(n) + v(n*), the module doc's closed form: the reference [`BoundModel`]'s
    /// parts are checked against.
    fn effective_variance(sigma: f64, frames: u32, desired_frames: u32) -> f64 {
        mean_variance(sigma, frames) + mean_variance(sigma, desired_frames)
    }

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

    /// The independent part: none for noiseless frames (they round alike), all of v(n) once
    /// the sensor noise dithers the rounding, and the sensor's σ_s²/n alone for many frames.
    #[test]
    fn the_independent_variance_leaves_out_the_rounding_two_frames_share() {
        let q2 = QUANTISATION_VARIANCE;
        assert_eq!(independent_variance(q2.sqrt(), 1), 0.0);
        assert_eq!(independent_variance(0.1, 8), 0.0);
        let s = (9.0 + q2).sqrt();
        assert!((independent_variance(s, 1) - mean_variance(s, 1)).abs() < 2e-3 * mean_variance(s, 1));
        let s = (0.25 + q2).sqrt();
        assert!((independent_variance(s, 10_000) - 0.25 / 10_000.0).abs() < 1e-12);
    }

    /// With no stage spread the model's total is the bound of σ_eff² = v(n) + v(n*) (one
    /// inverse, scaled); the parts add in quadrature and the varying part leaves the desired
    /// image's out.
    #[test]
    fn the_parts_add_up_to_the_bound() {
        let h = Matrix6::from_fn(|i, j| if i == j { 4.0 + i as f64 } else { 0.5 });
        let sigma = 2.0;
        let m = BoundModel::new(&h, sigma, 4, [0.0; 6]);
        let direct = bound(&h, effective_variance(sigma, 2, 4));
        for (a, b) in m.total(2).iter().zip(direct) {
            assert!((a - b).abs() < 1e-12 * b, "{a} {b}");
        }
        let stage = [3.0, 0.0, 1.0, 0.0, 0.0, 2.0];
        let p = BoundModel::new(&h, sigma, 4, stage).parts(2);
        for (i, st) in stage.iter().enumerate() {
            // Two landings: 2σ_st².
            let s2 = 2.0 * st * st;
            let t = (p.current[i].powi(2) + p.desired[i].powi(2) + s2).sqrt();
            assert!((p.total()[i] - t).abs() < 1e-12);
            assert!((p.varying()[i] - (p.current[i].powi(2) + s2).sqrt()).abs() < 1e-12);
        }
        // The stage's spread: repeatability, rounding, half the backlash on translations only.
        let s = stage_spread(3.0, 4.0, 8.0, &[12f64.sqrt(); 6]);
        assert!((s[0] - (9.0f64 + 1.0 + 16.0).sqrt()).abs() < 1e-12);
        assert!((s[3] - (16.0f64 + 1.0).sqrt()).abs() < 1e-12);
    }

    /// diag(H⁻¹ G H⁻¹) against the explicit inverse, and on a diagonal H the closed form
    /// g_ii / h_ii²; the noisy matrix's term adds v(n) v(n*) of it to the current part's
    /// square and leaves the desired part alone.
    #[test]
    fn the_noisy_matrix_term_is_the_sandwich_scaled_by_both_variances() {
        let h = Matrix6::from_fn(|i, j| if i == j { 4.0 + i as f64 } else { 0.5 });
        let g = Matrix6::from_fn(|i, j| if i == j { 1.0 + 0.3 * i as f64 } else { 0.1 });
        let inv = h.try_inverse().unwrap();
        let k = inv * g * inv;
        let s = sandwich_diagonal(&h, &g);
        for i in 0..6 {
            assert!((s[i] - k[(i, i)]).abs() < 1e-12 * k[(i, i)], "{i}: {} against {}", s[i], k[(i, i)]);
        }
        let d = Matrix6::from_diagonal(&nalgebra::Vector6::new(2.0, 3.0, 4.0, 5.0, 6.0, 7.0));
        let s = sandwich_diagonal(&d, &g);
        for i in 0..6 {
            assert!((s[i] - g[(i, i)] / d[(i, i)].powi(2)).abs() < 1e-12);
        }
        let mut singular = h;
        singular[(2, 2)] = 0.0;
        assert!(sandwich_diagonal(&singular, &g).iter().all(|v| v.is_infinite()));
        let sigma = 2.0;
        let plain = BoundModel::new(&h, sigma, 4, [0.0; 6]).parts(2);
        let crossed = BoundModel::new(&h, sigma, 4, [0.0; 6]).with_crossed(s).parts(2);
        let (vc, vd) = (mean_variance(sigma, 2), mean_variance(sigma, 4));
        for (i, si) in s.iter().enumerate() {
            let want = (plain.current[i].powi(2) + si * vc * vd).sqrt();
            assert!((crossed.current[i] - want).abs() < 1e-12 * want);
            assert_eq!(crossed.desired[i], plain.desired[i]);
        }
    }

    /// The frames a desired image needs for an accuracy are the least n* whose part is within
    /// it (checked against a plain scan); the quantisation floor and an unseen axis are out of
    /// reach.
    #[test]
    fn desired_frames_for_an_accuracy_is_the_least_that_reaches_it() {
        let h = Matrix6::from_diagonal(&nalgebra::Vector6::repeat(1.0));
        for (sigma, acc) in [(2.0, 0.5), (2.0, 0.31), (0.6, 0.2), (4.0, 1.0)] {
            let m = BoundModel::new(&h, sigma, 1, [0.0; 6]);
            let scan = (1..=1000).find(|&n| mean_variance(sigma, n).sqrt() <= acc).unwrap();
            let mut asked = [None; 6];
            asked[2] = Some(acc);
            assert_eq!(m.desired_frames_for(&asked, 1000), FramesFor::Frames(scan), "σ {sigma}, accuracy {acc}");
            let with = BoundModel::new(&h, sigma, scan, [0.0; 6]).parts(1).desired[2];
            assert!(with <= acc, "{with} > {acc}");
        }
        // Below the quantisation floor of nearly noiseless frames: unreachable.
        let quiet = BoundModel::new(&h, (0.01f64 + QUANTISATION_VARIANCE).sqrt(), 1, [0.0; 6]);
        assert_eq!(quiet.desired_frames_for(&[Some(0.1); 6], 1000), FramesFor::Unreachable);
        let unseen = BoundModel::unobservable(2.0, 1, [0.0; 6]);
        assert_eq!(unseen.desired_frames_for(&[None, Some(1.0), None, None, None, None], 1000), FramesFor::Unreachable);
        let any = BoundModel::new(&h, 2.0, 1, [0.0; 6]);
        assert_eq!(any.desired_frames_for(&[None; 6], 1000), FramesFor::Frames(1), "nothing asked: one frame does");
    }
}
