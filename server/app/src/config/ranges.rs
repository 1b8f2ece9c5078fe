//! The range of every number a client or a config file can set, in one place.
//!
//! No number from outside may size an allocation, a loop or a wait beyond what the lab can
//! afford: each has a [`Range`] here, the validation refuses a value outside it naming the field
//! (never clamping it), the OpenAPI document states it (`minimum`, `maximum`,
//! `exclusiveMinimum`) from the same constants, and the README lists it. Integer fields also
//! accept a JSON number with no fractional part (`284.0` is an integer by JSON Schema):
//! [`opt_int`].

use super::error::ConfigError;
use serde::Deserializer;
use serde_json::{Value, json};

/// A closed (or left-open) interval of allowed values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// The field's name in requests and config files (the last part of its dotted name).
    pub name: &'static str,
    pub min: f64,
    pub max: f64,
    /// `min` itself is excluded: (min, max].
    pub min_exclusive: bool,
    pub integer: bool,
    /// A rule beyond the interval, said in words (e.g. "odd, or 0 for none").
    pub rule: &'static str,
}

/// A value in a message: as written for the ordinary ones, in exponent form past 10^15 or
/// below 10^-6 (1e308 was printed with its 309 digits).
pub fn compact(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e15 || v.abs() < 1e-6) { format!("{v:e}") } else { format!("{v}") }
}

impl Range {
    pub const fn int(name: &'static str, min: u64, max: u64) -> Range {
        Range { name, min: min as f64, max: max as f64, min_exclusive: false, integer: true, rule: "" }
    }
    pub const fn real(name: &'static str, min: f64, max: f64) -> Range {
        Range { name, min, max, min_exclusive: false, integer: false, rule: "" }
    }
    /// (min, max]: e.g. a gain that must be positive.
    pub const fn above(name: &'static str, min: f64, max: f64) -> Range {
        Range { name, min, max, min_exclusive: true, integer: false, rule: "" }
    }
    pub const fn with_rule(mut self, rule: &'static str) -> Range {
        self.rule = rule;
        self
    }

    /// "1 to 1000", "(0, 100]", "0 to 10".
    pub fn describe(&self) -> String {
        let n = |v: f64| if v.fract() == 0.0 && v.abs() < 1e15 { format!("{}", v as i64) } else { format!("{v}") };
        let base = if self.min_exclusive {
            format!("greater than {} and at most {}", n(self.min), n(self.max))
        } else {
            format!("{} to {}", n(self.min), n(self.max))
        };
        if self.rule.is_empty() { base } else { format!("{base}, {}", self.rule) }
    }

    pub fn contains(&self, v: f64) -> bool {
        let low = if self.min_exclusive { v > self.min } else { v >= self.min };
        v.is_finite() && low && v <= self.max
    }

    /// `v`, or an error naming `field` and the range.
    pub fn check(&self, v: f64, field: &str) -> Result<f64, ConfigError> {
        if self.contains(v) {
            Ok(v)
        } else {
            Err(ConfigError {
                field: field.into(),
                message: format!("must be {} (got {})", self.describe(), compact(v)),
            })
        }
    }

    /// An integer `v`, or an error naming `field` and the range.
    pub fn check_int<T: Copy + Into<u64>>(&self, v: T, field: &str) -> Result<T, ConfigError> {
        let x: u64 = v.into();
        if self.contains(x as f64) {
            Ok(v)
        } else {
            Err(ConfigError { field: field.into(), message: format!("must be {} (got {x})", self.describe()) })
        }
    }

    /// As [`Range::check_int`] for `usize` fields.
    pub fn check_usize(&self, v: usize, field: &str) -> Result<usize, ConfigError> {
        self.check_int(v as u64, field).map(|x| x as usize)
    }

    /// The JSON Schema keywords for this range.
    pub fn schema(&self) -> Value {
        let mut s = json!({"maximum": self.max, "description": format!("{} ({})", self.name, self.describe())});
        if self.integer {
            s["maximum"] = json!(self.max as u64);
            s["minimum"] = json!(self.min as u64);
        } else if self.min_exclusive {
            s["exclusiveMinimum"] = json!(self.min);
        } else {
            s["minimum"] = json!(self.min);
        }
        s
    }
}

/// The most frames averaged for one image (n, n*): 1000 frames are 33 s at 30 fps.
pub const MAX_FRAMES: u32 = 1000;

pub const FRAMES: Range = Range::int("frames", 1, MAX_FRAMES as u64);
pub const DESIRED_FRAMES: Range = Range::int("desired_frames", 1, MAX_FRAMES as u64);
pub const FRAMES_FINE: Range = Range::int("frames_fine", 1, MAX_FRAMES as u64);
/// A noise map needs two frames for a standard deviation.
pub const NOISE_FRAMES: Range = Range::int("frames", 2, MAX_FRAMES as u64);
pub const MEDIAN_WINDOW: Range = Range::int("median_window", 0, 9).with_rule("odd (3, 5, 7, 9), or 0 or 1 for none");
pub const GAUSSIAN_SIGMA: Range = Range::real("gaussian_sigma", 0.0, 10.0).with_rule("pixels, 0 for none");
pub const COARSE_BLUR_SIGMA: Range = Range::real("coarse_blur_sigma", 0.0, 10.0).with_rule("pixels, 0 for none");
pub const PYRAMID_LEVELS: Range = Range::int("pyramid_levels", 1, 6);
pub const LEVEL_SWITCH_PX: Range = Range::above("level_switch_px", 0.0, 1000.0);
pub const LEVEL_MAX_ITERATIONS: Range = Range::int("level_max_iterations", 1, 1000);
pub const GLOBAL_STEPS: Range = Range::int("global_steps", 0, 10);
pub const BORDER_PX: Range = Range::int("border_px", 0, 64);
/// 100 000 iterations: hours of a run, 100 000 telemetry rows.
pub const FEATURE_SIZE: Range =
    Range::int("feature_size", 1, 1024).with_rule("coefficients; for pca fewer than pca_images");
pub const PCA_IMAGES: Range = Range::int("pca_images", 2, 2000);
pub const KRAWTCHOUK_P: Range = Range::real("krawtchouk_p", 0.01, 0.99).with_rule("a fraction of the region");
pub const HAHN_ALPHA: Range = Range::above("hahn_alpha", -1.0, 200.0);
pub const HAHN_BETA: Range = Range::above("hahn_beta", -1.0, 200.0);
pub const PGM_LAMBDA_PX: Range = Range::real("pgm_lambda_px", 0.3, 256.0).with_rule("pixels");
pub const PGM_LAMBDA_MIN_PX: Range =
    Range::real("pgm_lambda_min_px", 0.3, 256.0).with_rule("pixels, at most pgm_lambda_px");
pub const PGM_LEVELS: Range = Range::int("pgm_levels", 1, 16);
pub const PGM_SWITCH_AFTER: Range = Range::int("pgm_switch_after", 0, 100_000);
pub const MAX_ITERATIONS: Range = Range::int("max_iterations", 1, 100_000);
pub const CONSECUTIVE: Range = Range::int("consecutive", 1, 100);
pub const RISING_ITERATIONS: Range = Range::int("rising_iterations", 0, 10_000).with_rule("0 for no such test");
pub const LAMBDA: Range = Range::above("lambda", 0.0, 100.0);
pub const TEXTURE_CONTRAST: Range =
    Range::real("texture_contrast", 0.05, 1.0).with_rule("a gain about the mean grey level");
pub const MU: Range = Range::real("mu", 0.0, 1e6);
pub const MU_FINAL: Range = Range::real("mu_final", 0.0, 1e6);
pub const MU_SWITCH_AFTER: Range = Range::int("mu_switch_after", 1, 100_000);
pub const BOUND_FACTOR: Range = Range::real("bound_factor", 0.0, 1000.0);
pub const COST_THRESHOLD: Range = Range::above("cost_threshold", 0.0, 255.0).with_rule("grey levels");
pub const NOISE_SIGMA: Range = Range::real("noise_sigma", 0.0, 255.0).with_rule("grey levels");
pub const PERIOD_S: Range = Range::above("period_s", 0.0, 60.0);

/// Per-axis magnitudes (`max_step`, `step_threshold`, `allowed_box`): positive, at most
/// 100 mm or 360°.
pub const AXIS_UM: Range = Range::above("µm", 0.0, 100_000.0);
pub const AXIS_DEG: Range = Range::above("degrees", 0.0, 360.0);

/// Move targets and offsets, µm and degrees: twice the seed's Table I travel, the largest a
/// relative move can be; absolute targets must also lie in the stage's travel (422 otherwise).
pub const MOVE: [Range; 6] = [
    Range::real("x_um", -12_000.0, 12_000.0),
    Range::real("y_um", -12_000.0, 12_000.0),
    Range::real("z_um", -6_000.0, 6_000.0),
    Range::real("rx_deg", -20.0, 20.0),
    Range::real("ry_deg", -20.0, 20.0),
    Range::real("rz_deg", -40.0, 40.0),
];

/// `GET /api/runs?since=&until=`: Unix seconds.
pub const LIST_TIME: Range = Range::real("since", 0.0, 1e11).with_rule("Unix seconds");
/// `GET /api/runs?limit=`.
pub const LIST_LIMIT: Range = Range::int("limit", 1, 500);

/// Every range of the run request ([`crate::config::ServoConfig`]), by field name.
pub const SERVO: &[Range] = &[
    FRAMES,
    DESIRED_FRAMES,
    FRAMES_FINE,
    MEDIAN_WINDOW,
    GAUSSIAN_SIGMA,
    COARSE_BLUR_SIGMA,
    PYRAMID_LEVELS,
    LEVEL_SWITCH_PX,
    LEVEL_MAX_ITERATIONS,
    GLOBAL_STEPS,
    BORDER_PX,
    FEATURE_SIZE,
    PCA_IMAGES,
    KRAWTCHOUK_P,
    HAHN_ALPHA,
    HAHN_BETA,
    PGM_LAMBDA_PX,
    PGM_LAMBDA_MIN_PX,
    PGM_LEVELS,
    PGM_SWITCH_AFTER,
    MAX_ITERATIONS,
    CONSECUTIVE,
    RISING_ITERATIONS,
    LAMBDA,
    MU,
    MU_FINAL,
    MU_SWITCH_AFTER,
    BOUND_FACTOR,
    COST_THRESHOLD,
    NOISE_SIGMA,
    PERIOD_S,
];

/// The desired-image request's ranges.
pub const DESIRED: &[Range] = &[FRAMES, MEDIAN_WINDOW, GAUSSIAN_SIGMA];
/// The noise-map request's ranges.
pub const NOISE: &[Range] = &[NOISE_FRAMES];
/// The calibration request's ranges.
pub const CALIBRATE: &[Range] = &[CAL_BOX_UM, CAL_BOX_DEG, CAL_FRAMES, FLAT_STEP_PX];

/// Plans (`POST /api/plans`): passes, steps per pass, the visits in all (a night of one-second
/// runs), and a step's dwell.
pub const PLAN_REPEAT: Range = Range::int("repeat", 1, 1000);
pub const PLAN_STEPS: Range = Range::int("steps", 1, 100);
pub const PLAN_TOTAL_STEPS: u32 = 10_000;
pub const DWELL_S: Range = Range::real("dwell_s", 0.0, 3600.0);
/// The plan request's top-level ranges.
pub const PLAN: &[Range] = &[PLAN_REPEAT];

/// Server and lab config (files the operator writes; ranges bound waits and sizes).
pub const SETTLE_TIMEOUT_S: Range = Range::above("settle_timeout_s", 0.0, 600.0);
pub const DEVICE_TIMEOUT_MS: Range = Range::int("timeout_ms", 1, 60_000);
pub const LONG_TIMEOUT_S: Range = Range::int("long_timeout_s", 1, 3600);
pub const EXPOSURE_US: Range = Range::above("exposure_us", 0.0, 1e8);
pub const GAIN_DB: Range = Range::real("gain_db", -100.0, 100.0);
pub const BINNING: Range = Range::int("binning", 1, 16);
/// A region of interest's width and height, sensor pixels.
pub const ROI_SIZE: Range = Range::int("roi", 32, 16384);
pub const FPS: Range = Range::real("fps", 0.1, 1000.0);
pub const EXPOSURE_MS: Range = Range::above("exposure_ms", 0.0, 10_000.0);
pub const READOUT_MS: Range = Range::real("readout_ms", 0.0, 10_000.0);
pub const BUFFERS: Range = Range::int("buffers", 1, 64);
pub const SETTLE_TAU_MS: Range = Range::real("settle_tau_ms", 0.0, 1000.0);
pub const DRIFT_PERIOD_S: Range = Range::above("drift_period_s", 0.0, 1e6);
pub const IMAGE_RATE_HZ: Range = Range::above("image_rate_hz", 0.0, 60.0);
pub const MIN_FREE_MB: Range = Range::int("min_free_mb", 0, 1_000_000);
/// The simulated optics (`[lab.optics]`).
pub const NUMERICAL_APERTURE: Range =
    Range::real("numerical_aperture", 0.0, 0.95).with_rule("0 for an infinite depth of field");
pub const FOCUS_OFFSET_UM: Range = Range::real("focus_offset_um", -10_000.0, 10_000.0);
/// Calibration: the half-widths of its moves (the travel is checked as well).
/// The calibration box: a move must shift the image by pixels for its motion to be measured
/// (below 1 µm and 0.01° the moves are within the noise of the registration, and the fit saw
/// noise: 5e-324 µm was answered "the view is mirrored").
pub const CAL_BOX_UM: Range = Range::real("box_um", 1.0, 1000.0);
pub const CAL_BOX_DEG: Range = Range::real("box_deg", 0.01, 5.0);
/// Frames per calibration image: 13 images are taken, so fewer than a capture may.
pub const CAL_FRAMES: Range = Range::int("frames", 1, 64);
/// The flat field's grid step, image pixels: under 2 the log differences are within the
/// noise; above 200 the grid's images hardly overlap.
/// (`flat_step_px` of a calibration request; `step_px` of a scenario's `[flat_field]`.)
pub const FLAT_STEP_PX: Range = Range::real("flat_step_px", 2.0, 200.0);
/// Radial distortion coefficients (normalised coordinates; at a microscope's narrow field,
/// r ≈ 0.1 at the corners, k1 = 1 is 2 % there).
pub const DISTORTION_K: Range = Range::real("distortion_k", -10.0, 10.0);
pub const VIGNETTING: Range = Range::real("vignetting", 0.0, 0.9);
/// The specimen's relief (`[lab.specimen]`).
pub const RELIEF_UM: Range = Range::real("relief_um", 0.0, 1000.0);
pub const RELIEF_SCALE_MM: Range = Range::above("relief_scale_mm", 0.0, 100.0);
/// The simulated stage's landing errors (`[lab.stage]`).
pub const REPEATABILITY_NM: Range = Range::real("repeatability_nm", 0.0, 100_000.0);
pub const REPEATABILITY_URAD: Range = Range::real("repeatability_urad", 0.0, 10_000.0);
pub const BACKLASH_NM: Range = Range::real("backlash_nm", 0.0, 100_000.0);
pub const TRIALS: Range = Range::int("trials", 1, 100_000);

/// Deserialises an optional unsigned integer that may be written as a whole float (`284.0`,
/// `1e3`): JSON Schema's `integer`, which serde's integers are stricter than. Anything else
/// (a fraction, a negative number, a string) is a type error naming the field.
pub fn opt_int<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: Deserializer<'de>,
    T: TryFrom<u64>,
{
    struct V<T>(std::marker::PhantomData<T>);
    impl<'de, T: TryFrom<u64>> serde::de::Visitor<'de> for V<T> {
        type Value = Option<T>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a non-negative integer")
        }
        fn visit_none<E: serde::de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E: serde::de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D2: Deserializer<'de>>(self, d: D2) -> Result<Self::Value, D2::Error> {
            d.deserialize_any(self)
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Self::Value, E> {
            T::try_from(v).map(Some).map_err(|_| E::custom(format!("{v} is too large")))
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Self::Value, E> {
            if v < 0 {
                return Err(E::custom(format!("must not be negative (got {v})")));
            }
            self.visit_u64(v as u64)
        }
        fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Self::Value, E> {
            if v.fract() == 0.0 && (0.0..1.8e19).contains(&v) {
                self.visit_u64(v as u64)
            } else {
                Err(E::custom(format!("must be a non-negative integer (got {v})")))
            }
        }
    }
    d.deserialize_option(V(std::marker::PhantomData))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct T {
        #[serde(default, deserialize_with = "opt_int")]
        n: Option<u32>,
    }

    fn n(json: &str) -> Result<Option<u32>, String> {
        serde_json::from_str::<T>(json).map(|t| t.n).map_err(|e| e.to_string())
    }

    /// JSON Schema's integer: 284 and 284.0 and 2.84e2 are one value; 2.5, -1 and "3" are not
    /// integers; u32 overflow is refused rather than wrapped.
    #[test]
    fn whole_floats_are_integers_and_nothing_else_is() {
        assert_eq!(n(r#"{"n": 284}"#), Ok(Some(284)));
        assert_eq!(n(r#"{"n": 284.0}"#), Ok(Some(284)));
        assert_eq!(n(r#"{"n": 2.84e2}"#), Ok(Some(284)));
        assert_eq!(n(r#"{"n": null}"#), Ok(None));
        assert_eq!(n(r#"{}"#), Ok(None));
        for bad in [r#"{"n": 2.5}"#, r#"{"n": -1}"#, r#"{"n": "3"}"#, r#"{"n": 4294967296}"#, r#"{"n": 1e300}"#] {
            assert!(n(bad).is_err(), "{bad} accepted");
        }
    }

    /// Both ends of a range are in it, the next values out are not; an exclusive minimum is out.
    #[test]
    fn ranges_include_their_ends() {
        assert!(FRAMES.contains(1.0) && FRAMES.contains(1000.0));
        assert!(!FRAMES.contains(0.0) && !FRAMES.contains(1001.0));
        assert!(!LAMBDA.contains(0.0) && LAMBDA.contains(1e-9) && LAMBDA.contains(100.0));
        assert!(!MU.contains(f64::NAN) && !MU.contains(f64::INFINITY));
        assert_eq!(FRAMES.check_int(1001u32, "frames").unwrap_err().field, "frames");
    }
}
