//! A run's own evidence on its bound ([`EndCheck`]): the innovations of its last fine
//! iterations ([`EndWindow`]) and its fine frames corrected one by one at rest
//! ([`FrameSpread`], [`FrameTerms`]), each against what the bound's parts predict for it.

/// One iteration as the end check sees it: the predicted correction, the commanded step and
/// the current images' part of the bound ([`super::BoundParts::current`]), SI per axis.
pub type EndSample = ([f64; 6], [f64; 6], [f64; 6]);

/// A run's own evidence on its bound. Near the goal each iteration's predicted correction c_k is
/// the remaining error seen through that iteration's image noise n_k; every move lands off where
/// it was sent by the stage's spread ε (drawn anew each move), so after the commanded step s_k
/// the next one reads c_k − s_k − (ε_{k+1} − ε_k) and the innovation
/// d_k = c_{k+1} − c_k + s_k = n_{k+1} − n_k − (ε_{k+1} − ε_k). The desired image's noise is the
/// same every iteration and cancels: the innovations show the varying parts of the bound alone,
/// with variance current_k² + current_{k+1}² + stage² per axis ([`super::BoundParts::stage`] is
/// already the 2σ_st² of two landings). A spread well above that says
/// the bound promises more than the images and the stage hold.
///
/// The fine frames add their own evidence, at rest: a fine image's frames, each corrected alone
/// ([`FrameSpread`]), scatter about their mean by one frame's part of the bound
/// ([`super::BoundModel::frame_spread`]) with the desired image's noise and the stage's landing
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
    /// [`super::BoundModel::frame_spread`]); an unobservable axis (infinite) is left NaN. Frames that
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
    /// From the last iterations in order, the bound's stage part ([`super::BoundParts::stage`], SI)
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
    /// ([`super::BoundModel::frame_spread`]); counted only when that iteration was near the goal.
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
