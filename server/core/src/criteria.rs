//! Stop criteria and divergence detection, evaluated once per iteration by a [`Monitor`].
//!
//! A run ends
//! - converged, when every axis of the step stays below its threshold for `consecutive`
//!   iterations (the threshold of an axis is max(step_threshold, bound_factor × precision
//!   bound): no step can be resolved below the noise), or when the image error RMS per pixel
//!   falls below `cost_threshold`, or when the commanded steps stay below the stage's
//!   resolution on every axis for `consecutive` iterations (the stage cannot execute them: the
//!   velocity has converged, in the seed's words — the correction the image still predicts,
//!   undamped, is reported with the outcome) and that correction is within [`STALL_BOUNDS`]
//!   precision bounds on every observable axis;
//! - stalled, when the commanded steps stay below the resolution but the correction the image
//!   predicts is still more than [`STALL_BOUNDS`] bounds on some axis: the law cannot reach the
//!   goal its own bound says it has not reached (the seed's law from 50 µm stopped 5 bounds
//!   short and called it converged);
//! - at `max_iterations`;
//! - diverged, when the RMS image error rises by more than `rise_tolerance` (relative) for
//!   `rising_iterations` iterations in a row, or when the pose leaves the allowed box around the
//!   desired pose.

use crate::pose::{AXES, Pose};
use nalgebra::Vector6;

/// How many precision bounds of predicted correction a run may leave when its steps fall below
/// the stage's resolution and still say it converged.
pub const STALL_BOUNDS: f64 = 2.5;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopCriteria {
    /// Per-axis step thresholds, SI (m, rad).
    pub step_threshold: [f64; 6],
    /// Multiple of the precision bound below which a step counts as small.
    pub bound_factor: f64,
    pub consecutive: usize,
    /// Image error RMS per pixel (grey levels) below which the run has converged.
    pub cost_threshold: Option<f64>,
    pub max_iterations: usize,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DivergenceCriteria {
    pub rising_iterations: usize,
    pub rise_tolerance: f64,
    /// Half-widths of the allowed box around the desired pose, SI.
    pub allowed_box: Option<[f64; 6]>,
}

/// Why a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    Continue,
    Converged(StopReason),
    MaxIterations,
    Diverged(DivergeReason),
    /// The steps fell below the resolution this far from the goal (the largest axis in bounds).
    Stalled(StallReason),
}

/// An axis as the operator reads it (θx, not rx), the factor from SI to its display unit, and
/// that unit with its spacing ("°", " µm").
fn operator_axis(axis: &str) -> (String, f64, &'static str) {
    match axis.strip_prefix('r') {
        Some(a) => (format!("θ{a}"), 180.0 / std::f64::consts::PI, "°"),
        None => (axis.to_string(), 1e6, " µm"),
    }
}

/// Where a stalled run stopped short: the axis with the largest predicted correction in
/// bounds, SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StallReason {
    pub axis: &'static str,
    pub correction: f64,
    pub bound: f64,
}

impl std::fmt::Display for StallReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (name, scale, unit) = operator_axis(self.axis);
        write!(
            f,
            "the commanded steps fell below the stage's resolution {:.1} precision bounds from the goal on {name} \
             (predicted correction {:.5}{unit}, bound {:.5}{unit}): the law cannot make the remaining steps",
            self.correction.abs() / self.bound,
            self.correction * scale,
            self.bound * scale
        )
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    SmallStep,
    LowCost,
    /// The commanded steps stayed below the stage's resolution.
    BelowResolution,
}

#[derive(Clone, Debug, PartialEq)]
pub enum DivergeReason {
    CostRising { iterations: usize },
    LeftBox { axis: &'static str, error: f64, limit: f64 },
}

impl std::fmt::Display for DivergeReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DivergeReason::CostRising { iterations } => {
                write!(f, "image error rose for {iterations} iterations in a row")
            }
            DivergeReason::LeftBox { axis, error, limit } => {
                // The operator's symbols (the dashboard's θx and °), not the field names.
                let (name, scale, unit) = operator_axis(axis);
                let (e, l) = (error * scale, limit * scale);
                write!(f, "pose error on {name} is {e:.3}{unit}, outside the allowed ±{l:.3}{unit}")
            }
        }
    }
}

/// What the monitor sees of one iteration.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// The correction the image predicts this iteration (Gauss-Newton: before the gain λ, the
    /// damping and saturation), SI.
    pub step: &'a Vector6<f64>,
    /// Image error RMS per pixel after processing, grey levels.
    pub rms: f64,
    /// Believed pose minus desired pose.
    pub pose_error: &'a Pose,
    /// Current precision bound per axis, SI (∞ when unknown).
    pub bound: &'a [f64; 6],
    /// Whether the servo works at full resolution (stop criteria only apply there).
    pub fine: bool,
    /// The step commanded to the stage (after the gain and saturation), SI.
    pub commanded: &'a Vector6<f64>,
    /// The stage's resolution per axis, SI, when known.
    pub resolution: Option<&'a [f64; 6]>,
}

#[derive(Clone, Debug)]
pub struct Monitor {
    pub stop: StopCriteria,
    pub divergence: DivergenceCriteria,
    iterations: usize,
    small: usize,
    /// Iterations in a row whose commanded step is below the stage's resolution.
    stuck: usize,
    rising: usize,
    last_rms: Option<f64>,
}

impl Monitor {
    pub fn new(stop: StopCriteria, divergence: DivergenceCriteria) -> Self {
        Monitor { stop, divergence, iterations: 0, small: 0, stuck: 0, rising: 0, last_rms: None }
    }

    pub fn iterations(&self) -> usize {
        self.iterations
    }

    /// How many observations in a row, up to the last, were small (see the module doc).
    pub fn small_streak(&self) -> usize {
        self.small
    }

    pub fn observe(&mut self, o: &Observation) -> Verdict {
        self.iterations += 1;
        let err = o.pose_error.to_array();
        if let Some(b) = &self.divergence.allowed_box {
            for i in 0..6 {
                if err[i].abs() > b[i] || !err[i].is_finite() {
                    return Verdict::Diverged(DivergeReason::LeftBox { axis: AXES[i], error: err[i], limit: b[i] });
                }
            }
        }
        if let Some(last) = self.last_rms {
            if o.rms > last * (1.0 + self.divergence.rise_tolerance) {
                self.rising += 1;
            } else {
                self.rising = 0;
            }
        }
        self.last_rms = Some(o.rms);
        if self.divergence.rising_iterations > 0 && self.rising >= self.divergence.rising_iterations {
            return Verdict::Diverged(DivergeReason::CostRising { iterations: self.rising });
        }
        if o.fine {
            if let Some(c) = self.stop.cost_threshold {
                if o.rms < c {
                    return Verdict::Converged(StopReason::LowCost);
                }
            }
            let small = (0..6).all(|i| {
                let b = if o.bound[i].is_finite() { o.bound[i] } else { 0.0 };
                let t = self.stop.step_threshold[i].max(self.stop.bound_factor * b);
                o.step[i].abs() < t
            });
            self.small = if small { self.small + 1 } else { 0 };
            if self.small >= self.stop.consecutive.max(1) {
                return Verdict::Converged(StopReason::SmallStep);
            }
            let stuck = o.resolution.is_some_and(|r| (0..6).all(|i| o.commanded[i].abs() < r[i]));
            self.stuck = if stuck { self.stuck + 1 } else { 0 };
            if self.stuck >= self.stop.consecutive.max(1) {
                // Converged only where the image agrees: the correction it still predicts is
                // within STALL_BOUNDS bounds on every axis it observes.
                let worst = (0..6)
                    .filter(|&i| o.bound[i].is_finite() && o.bound[i] > 0.0)
                    .map(|i| (i, o.step[i].abs() / o.bound[i]))
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                return match worst {
                    Some((i, r)) if r > STALL_BOUNDS => {
                        Verdict::Stalled(StallReason { axis: AXES[i], correction: o.step[i], bound: o.bound[i] })
                    }
                    _ => Verdict::Converged(StopReason::BelowResolution),
                };
            }
        } else {
            self.small = 0;
            self.stuck = 0;
        }
        if self.iterations >= self.stop.max_iterations {
            return Verdict::MaxIterations;
        }
        Verdict::Continue
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn monitor() -> Monitor {
        Monitor::new(
            StopCriteria {
                step_threshold: [1e-12; 6],
                bound_factor: 0.0,
                consecutive: 3,
                cost_threshold: None,
                max_iterations: 100,
            },
            DivergenceCriteria { rising_iterations: 0, rise_tolerance: 0.005, allowed_box: None },
        )
    }

    /// Steps the stage cannot execute (below its resolution on every axis) for `consecutive`
    /// iterations end the run as converged, however large the predicted correction still is;
    /// one axis at or above its resolution keeps it going, and so does an unknown resolution.
    #[test]
    fn steps_below_the_resolution_end_the_run() {
        let res = [1e-9, 1e-9, 1e-9, 1e-6, 1e-6, 1e-6];
        let correction = Vector6::new(6e-9, 0.0, 0.0, 0.0, 0.0, 0.0);
        let small = Vector6::new(0.6e-9, 0.2e-9, 0.0, 0.5e-6, 0.0, 0.0);
        let mut big = small;
        big[3] = 1e-6;
        let e = Pose::ZERO;
        let obs = |commanded, resolution| Observation {
            step: &correction,
            rms: 1.0,
            pose_error: &e,
            bound: &[f64::INFINITY; 6],
            fine: true,
            commanded,
            resolution,
        };
        let mut m = monitor();
        assert_eq!(m.observe(&obs(&small, Some(&res))), Verdict::Continue);
        assert_eq!(m.observe(&obs(&small, Some(&res))), Verdict::Continue);
        assert_eq!(m.observe(&obs(&small, Some(&res))), Verdict::Converged(StopReason::BelowResolution));
        let mut m = monitor();
        for _ in 0..10 {
            assert_eq!(m.observe(&obs(&big, Some(&res))), Verdict::Continue);
            assert_eq!(m.observe(&obs(&small, None)), Verdict::Continue);
        }
    }

    /// Below the resolution with the image still predicting more than STALL_BOUNDS bounds of
    /// correction on an axis it observes: stalled, naming that axis and how far; within them,
    /// converged; an unobservable axis (infinite bound) does not count.
    #[test]
    fn a_stop_short_of_the_bound_is_a_stall_not_a_convergence() {
        let res = [1e-9, 1e-9, 1e-9, 1e-6, 1e-6, 1e-6];
        let small = Vector6::new(0.6e-9, 0.2e-9, 0.0, 0.5e-6, 0.0, 0.0);
        let e = Pose::ZERO;
        let mut bound = [10e-9, 10e-9, 40e-9, 15e-6, 15e-6, 1e-6];
        let run = |correction: &Vector6<f64>, bound: &[f64; 6]| {
            let mut m = monitor();
            let mut v = Verdict::Continue;
            for _ in 0..3 {
                v = m.observe(&Observation {
                    step: correction,
                    rms: 1.0,
                    pose_error: &e,
                    bound,
                    fine: true,
                    commanded: &small,
                    resolution: Some(&res),
                });
            }
            v
        };
        // The seed's law from 50 µm: 48 nm left on x, 4.8 bounds.
        let far = Vector6::new(48e-9, 3.7e-9, -12.8e-9, 8.4e-6, -75e-6, 1.9e-6);
        match run(&far, &bound) {
            Verdict::Stalled(s) => {
                assert_eq!((s.axis, s.correction), ("ry", -75e-6));
                assert!(s.to_string().contains("5.0 precision bounds from the goal on θy"), "{s}");
            }
            v => panic!("{v:?}"),
        }
        let near = far * 0.4;
        bound[4] = f64::INFINITY;
        assert_eq!(run(&near, &bound), Verdict::Converged(StopReason::BelowResolution));
    }
}
