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
//! iterations near the goal.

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
            current: std::array::from_fn(|i| {
                let u = self.unit[i];
                if u.is_finite() { (u * u * vc + self.crossed[i] * vc * vd).sqrt() } else { u }
            }),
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
        let (v1, vd) = (independent_variance(self.sigma, 1), mean_variance(self.sigma, self.desired_frames));
        std::array::from_fn(|i| {
            let u = self.unit[i];
            if u.is_finite() { (u * u * v1 + self.crossed[i] * v1 * vd).sqrt() } else { u }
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

/// One iteration as the end check sees it: the predicted correction, the commanded step and
/// the current images' part of the bound ([`BoundParts::current`]), SI per axis.
pub type EndSample = ([f64; 6], [f64; 6], [f64; 6]);

/// A run's own evidence on its bound. Near the goal each iteration's predicted correction c_k is
/// the remaining error seen through that iteration's image noise n_k; every move lands off where
/// it was sent by the stage's spread ε (drawn anew each move), so after the commanded step s_k
/// the next one reads c_k − s_k − (ε_{k+1} − ε_k) and the innovation
/// d_k = c_{k+1} − c_k + s_k = n_{k+1} − n_k − (ε_{k+1} − ε_k). The desired image's noise is the
/// same every iteration and cancels: the innovations show the varying parts of the bound alone,
/// with variance current_k² + current_{k+1}² + stage² per axis ([`BoundParts::stage`] is
/// already the 2σ_st² of two landings). A spread well above that says
/// the bound promises more than the images and the stage hold.
///
/// The fine frames add their own evidence, at rest: a fine image's frames, each corrected alone
/// ([`FrameSpread`]), scatter about their mean by one frame's part of the bound
/// ([`BoundModel::frame_spread`]) with the desired image's noise and the stage's landing
/// common to all of them, so n frames give n − 1 more squared ratios. A run that reaches its
/// end in two iterations (the fine correction and its confirmation) is checked on one
/// innovation and its fine frames' three.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndCheck {
    /// The iterations it was made over.
    pub iterations: usize,
    /// The fine frames corrected one by one that it counts (0 without).
    pub frames: usize,
    /// Per axis, the RMS of the innovations and the frames' deviations, each over its expected
    /// standard deviation (NaN where the bound is infinite): about 1 when the bound is honest.
    pub spread_over_expected: [f64; 6],
}

/// One fine image's frames, each corrected alone at the same pose ([`crate::servo::Servo::correction_of`]):
/// their count, mean and Σ (c_j − c̄)² per axis, SI (Welford's running sums: nothing
/// allocates).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameSpread {
    pub frames: usize,
    mean: [f64; 6],
    sum_sq: [f64; 6],
}

impl FrameSpread {
    /// One more frame's correction.
    pub fn add(&mut self, c: &[f64]) {
        self.frames += 1;
        let n = self.frames as f64;
        for ((m, ss), &ci) in self.mean.iter_mut().zip(self.sum_sq.iter_mut()).zip(c) {
            let d = ci - *m;
            *m += d / n;
            *ss += d * (ci - *m);
        }
    }
    /// c̄ per axis, the frames' mean correction.
    pub fn mean(&self) -> [f64; 6] {
        self.mean
    }
    /// Σ (c_j − c̄)² per axis.
    pub fn sum_sq(&self) -> [f64; 6] {
        self.sum_sq
    }
}

/// The fine frames' squared deviations over their expectation, summed over a window's fine
/// images, with their degrees of freedom (frames less one per image).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameTerms {
    dof: usize,
    frames: usize,
    ratio_sq: [f64; 6],
}

impl FrameTerms {
    /// A fine image's spread against one frame's expected deviation `expected` (SI per axis,
    /// [`BoundModel::frame_spread`]); an unobservable axis (infinite) is left NaN. Frames that
    /// cannot differ (an expectation of zero: noiseless frames round alike) are no evidence, and
    /// the image is not counted.
    pub fn add(&mut self, spread: &FrameSpread, expected: &[f64; 6]) {
        if spread.frames < 2 || expected.iter().any(|e| *e <= 0.0) {
            return;
        }
        self.dof += spread.frames - 1;
        self.frames += spread.frames;
        for ((r, &e), ss) in self.ratio_sq.iter_mut().zip(expected).zip(spread.sum_sq) {
            *r += if e.is_finite() && e > 0.0 { ss / (e * e) } else { f64::NAN };
        }
    }
}

/// The ratio above which an axis's spread calls its bound optimistic: the RMS of k honest
/// innovations exceeds twice its expectation with probability P(χ²_k > 4k), under 5 % for k = 2
/// and under 0.3 % from k = 4.
pub const OPTIMISTIC_SPREAD: f64 = 2.0;

/// See [`EndCheck::near`].
pub const NEAR_BOUNDS: f64 = 10.0;

impl EndCheck {
    /// From the last iterations in order, the bound's stage part ([`BoundParts::stage`], SI)
    /// and their fine frames' terms: None with fewer than two squared ratios in all (two
    /// iterations without frames give one innovation only).
    pub fn new(last: &[EndSample], stage: &[f64; 6], frames: &FrameTerms) -> Option<EndCheck> {
        let n = last.len();
        let innovations = n.saturating_sub(1);
        let dof = innovations + frames.dof;
        if n == 0 || dof < 2 {
            return None;
        }
        let mut out = [f64::NAN; 6];
        for (i, o) in out.iter_mut().enumerate() {
            if !last.iter().all(|k| k.2[i].is_finite() && k.2[i] > 0.0) {
                continue;
            }
            let ss: f64 = last
                .windows(2)
                .map(|w| {
                    let d = w[1].0[i] - w[0].0[i] + w[0].1[i];
                    d * d / (w[0].2[i].powi(2) + w[1].2[i].powi(2) + stage[i].powi(2))
                })
                .sum();
            let fs = if frames.dof > 0 { frames.ratio_sq[i] } else { 0.0 };
            *o = ((ss + fs) / dof as f64).sqrt();
        }
        Some(EndCheck { iterations: n, frames: frames.frames, spread_over_expected: out })
    }

    /// Whether an iteration's correction is near enough the goal for the check (within
    /// [`NEAR_BOUNDS`] bounds on every observable axis), where the linear model holds and the
    /// innovations are noise.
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
    ring: [EndSample; END_WINDOW],
    /// Iterations near the goal in a row, the latest last.
    run: usize,
    /// The fine frames of those iterations ([`Self::push_frames`]).
    frames: FrameTerms,
}

impl Default for EndWindow {
    fn default() -> Self {
        EndWindow { ring: [([0.0; 6], [0.0; 6], [0.0; 6]); END_WINDOW], run: 0, frames: FrameTerms::default() }
    }
}

impl EndWindow {
    /// One iteration: its level, predicted correction and commanded step, its images' part of
    /// the bound and the bound it was held to (SI). Anything but a full-resolution iteration
    /// [`EndCheck::near`] the goal starts the window again.
    pub fn push(&mut self, level: usize, correction: &[f64], step: &[f64], current: &[f64; 6], bound: &[f64; 6]) {
        if level != 0 || !EndCheck::near(correction, bound) {
            self.run = 0;
            self.frames = FrameTerms::default();
            return;
        }
        self.ring[self.run % END_WINDOW] =
            (std::array::from_fn(|k| correction[k]), std::array::from_fn(|k| step[k]), *current);
        self.run += 1;
    }

    /// The fine frames of the iteration just pushed, against one frame's expected deviation
    /// ([`BoundModel::frame_spread`]); counted only when that iteration was near the goal.
    pub fn push_frames(&mut self, spread: &FrameSpread, expected: &[f64; 6]) {
        if self.run > 0 {
            self.frames.add(spread, expected);
        }
    }

    /// The check over the window, oldest first, with the bound's stage part and the window's
    /// fine frames; None with fewer than two squared ratios ([`EndCheck::new`]).
    pub fn check(&self, stage: &[f64; 6]) -> Option<EndCheck> {
        let n = self.run.min(END_WINDOW);
        let mut ordered = [([0.0; 6], [0.0; 6], [0.0; 6]); END_WINDOW];
        for (o, k) in ordered.iter_mut().zip(self.run - n..self.run) {
            *o = self.ring[k % END_WINDOW];
        }
        EndCheck::new(&ordered[..n], stage, &self.frames)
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

    /// A servo converging exactly (each correction the last minus its step) reads 0 whatever
    /// the error left; noise on each correction of the size its part predicts reads 1, three
    /// times that 3 and optimistic; a stage spread of the size of the corrections' own keeps
    /// an axis honest that would read optimistic without it; an infinite bound is not judged.
    #[test]
    fn the_end_check_compares_the_innovations_with_the_bound() {
        let f = 0.5;
        let mut current = [f; 6];
        current[5] = f64::INFINITY;
        let none = [0.0; 6];
        // Converging: c halves each step, the step taken is half of it, no noise.
        let mut clean = Vec::new();
        let mut c = 8.0;
        for _ in 0..6 {
            clean.push(([c; 6], [c / 2.0; 6], current));
            c /= 2.0;
        }
        let no = FrameTerms::default();
        let k = EndCheck::new(&clean, &none, &no).unwrap();
        assert!(k.spread_over_expected[..5].iter().all(|&r| r.abs() < 1e-12), "{k:?}");
        // Noise ±s alternating, no motion: innovations ±2s against √(2 f²): s = f/√2 reads 1.
        let s = f / 2f64.sqrt();
        let noisy: Vec<EndSample> =
            [-s, s, -s, s].iter().map(|&d| ([d, d, d, d, 3.0 * d, d], [0.0; 6], current)).collect();
        let k = EndCheck::new(&noisy, &none, &no).unwrap();
        assert!((k.spread_over_expected[0] - 1.0).abs() < 1e-9, "{k:?}");
        assert!((k.spread_over_expected[4] - 3.0).abs() < 1e-9, "{k:?}");
        assert!(k.spread_over_expected[5].is_nan());
        assert_eq!(k.optimistic(), vec![4]);
        // θy's innovations of 6s = √(2f² + stage²) with stage² = 16 f²: 1 again.
        let mut stage = none;
        stage[4] = 4.0 * f;
        let k = EndCheck::new(&noisy, &stage, &no).unwrap();
        assert!((k.spread_over_expected[4] - 1.0).abs() < 1e-9, "{k:?}");
        assert!(k.optimistic().is_empty());
        assert!(EndCheck::new(&noisy[..2], &none, &no).is_none(), "one innovation alone is not judged");
    }

    /// The fine frames' deviations count as n − 1 more squared ratios: four frames at ±s about
    /// their mean, against an expected deviation e, add 4 s² / e² over 3 degrees of freedom;
    /// with them two iterations (one innovation) are judged, and the pooled ratio is the RMS
    /// of all four terms. Welford's sums are the two-pass ones.
    #[test]
    fn the_fine_frames_add_their_spread_at_rest() {
        let mut fs = FrameSpread::default();
        let cs = [
            [1.0, 2.0, 0.0, 0.0, 0.0, 0.0],
            [3.0, 2.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 6.0, 0.0, 0.0, 0.0, 0.0],
            [3.0, 2.0, 0.0, 0.0, 0.0, 0.0],
        ];
        for c in &cs {
            fs.add(c);
        }
        for i in 0..2 {
            let m: f64 = cs.iter().map(|c| c[i]).sum::<f64>() / 4.0;
            let two_pass: f64 = cs.iter().map(|c| (c[i] - m).powi(2)).sum();
            assert!((fs.sum_sq()[i] - two_pass).abs() < 1e-12, "axis {i}");
        }
        // x: ±1 about 2, Σ = 4; expected 1: ratio² 4 over 3 dof.
        let mut terms = FrameTerms::default();
        terms.add(&fs, &[1.0, 2.0, 1.0, 1.0, 1.0, f64::INFINITY]);
        let two = [([0.0; 6], [0.0; 6], [1.0; 6]), ([2f64.sqrt(); 6], [0.0; 6], [1.0; 6])];
        let k = EndCheck::new(&two, &[0.0; 6], &terms).unwrap();
        assert_eq!((k.iterations, k.frames), (2, 4));
        // The innovation √2 against √2: ratio² 1; with the frames' 4: (1 + 4) / 4.
        assert!((k.spread_over_expected[0] - (5.0f64 / 4.0).sqrt()).abs() < 1e-12, "{k:?}");
        assert!(k.spread_over_expected[5].is_nan(), "an unobservable axis is not judged");
        assert!(EndCheck::new(&two, &[0.0; 6], &FrameTerms::default()).is_none());
        assert!(EndCheck::new(&two[..1], &[0.0; 6], &terms).is_some(), "three frame terms suffice");
        let mut noiseless = FrameTerms::default();
        noiseless.add(&fs, &[0.0; 6]);
        assert!(EndCheck::new(&two[..1], &[0.0; 6], &noiseless).is_none(), "frames that cannot differ are no evidence");
        // The window counts frames only for an iteration near the goal, and forgets them when
        // the run leaves it.
        let mut w = EndWindow::default();
        w.push_frames(&fs, &[1.0; 6]);
        w.push(0, &[0.0; 6], &[0.0; 6], &[1.0; 6], &[1.0; 6]);
        assert!(w.check(&[0.0; 6]).is_none(), "frames pushed before any near iteration do not count");
        w.push_frames(&fs, &[1.0; 6]);
        assert_eq!(w.check(&[0.0; 6]).map(|k| k.frames), Some(4));
        w.push(0, &[50.0; 6], &[0.0; 6], &[1.0; 6], &[1.0; 6]);
        w.push(0, &[0.0; 6], &[0.0; 6], &[1.0; 6], &[1.0; 6]);
        assert!(w.check(&[0.0; 6]).is_none(), "a far iteration starts the window and its frames again");
    }

    /// The window keeps the last eight iterations near the goal, oldest first, and starts again
    /// after one that is not: its check is the check of exactly those.
    #[test]
    fn the_window_checks_the_last_iterations_near_the_goal() {
        let bound = [1.0; 6];
        let it = |k: usize| ([0.1 * k as f64; 6], [0.05 * (k % 3) as f64; 6], [0.5; 6]);
        let stage = [0.1; 6];
        let mut w = EndWindow::default();
        w.push(0, &[50.0; 6], &[0.0; 6], &[0.5; 6], &bound);
        assert!(w.check(&stage).is_none(), "a correction of 50 bounds is not near");
        for k in 0..3 {
            let (c, s, f) = it(k);
            w.push(1, &c, &s, &f, &bound);
        }
        assert!(w.check(&stage).is_none(), "a coarse level is not the end");
        for k in 0..12 {
            let (c, s, f) = it(k);
            w.push(0, &c, &s, &f, &bound);
        }
        let last: Vec<_> = (4..12).map(it).collect();
        assert_eq!(w.check(&stage), EndCheck::new(&last, &stage, &FrameTerms::default()));
    }
}
