//! The servo's settings (`[servo]`, and the body of `POST /api/runs`): raw ([`ServoConfig`],
//! every field optional), overlaid on the method's preset ([`super::presets`]), and the
//! validated [`ServoSettings`] the core and the loop take.

use super::choices::{DampingName, DepthName, FeatureName, GradientName, LawName, MatrixName, Method};
use super::ranges::{self as r};
use super::units::PoseUmDeg;
use super::validate::{ConfigError, err, gaussian_sigma, int, median_window, real};
use photoservo_core::control::{AdaptiveMu, Damping, Law, MuSwitch};
use photoservo_core::criteria::{DivergenceCriteria, StopCriteria};
use photoservo_core::filters::Gradient;
use photoservo_core::servo::{DepthModel, Feature, MatrixAt, ServoParams};
use serde::{Deserialize, Serialize};

/// Servo settings; absent fields take the `method` preset's value. What the server writes of
/// them (a run record's `params`, with its `method` always) leaves the absent fields out rather
/// than writing them null, so a client that knows fewer fields, and refuses unknown ones in the
/// request it sends, still reads every record that does not use the fields it lacks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    /// The preset the other fields override (a scenario's top-level `method` when absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<Method>,
    /// The feature the law drives to zero: luminance, dct, tchebichef, krawtchouk, hahn, pca,
    /// moments or pgm.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feature: Option<FeatureName>,
    /// Coefficients of a dct, tchebichef, krawtchouk, hahn or pca feature (32).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feature_size: Option<usize>,
    /// Images a pca feature learns its basis from, taken around the desired pose (200).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pca_images: Option<usize>,
    /// The box around the desired pose those images are drawn from, uniformly (default: an
    /// eighth of the field of view in x, y and z, 2° about x and y, 10° about z: ViSP's
    /// example's spread scaled to the field of view).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pca_spread: Option<PoseUmDeg>,
    /// A krawtchouk feature's p, where its functions centre on each axis as a fraction of the
    /// region (0.5, the middle; Yap et al. 2003).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub krawtchouk_p: Option<f64>,
    /// A hahn feature's weight parameters α and β, the weight about x^α (N − x)^β on each axis
    /// (4 and 4: a window over the whole region falling to zero at its edges; 0 and 0 give the
    /// Tchebichef moments).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hahn_alpha: Option<f64>,
    /// β, the weight's exponent at the region's far edge (4; see `hahn_alpha`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hahn_beta: Option<f64>,
    /// A pgm feature's first extension λ_g, pixels (default: 3/64 of the image's width, the
    /// authors' example's 5 pixels on a 640-pixel camera reduced six times; 24 on 512).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pgm_lambda_px: Option<f64>,
    /// Its last extension, pixels (1, the authors' code's minimum).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pgm_lambda_min_px: Option<f64>,
    /// Its extensions at most: λ_g, λ_g/2, … then the minimum (all that the halving allows).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pgm_levels: Option<usize>,
    /// Iterations of a run before the authors' rule may move a pgm feature to its next
    /// extension (60 for the pgm method, 0 otherwise).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pgm_switch_after: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub law: Option<LawName>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    /// μ from iteration `mu_switch_after` + 1 on (ViSP's schedule: 0.01, then 1e-4).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mu_final: Option<f64>,
    /// Iterations run with `mu` before μ becomes `mu_final`.
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mu_switch_after: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mu_adaptive: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub matrix: Option<MatrixName>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    /// Frames averaged per current image (n, eq. 16) and for the desired image (n*).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames: Option<u32>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub desired_frames: Option<u32>,
    /// Frames averaged per current image once the predicted image motion is under a pixel at
    /// full resolution: few frames far from the goal, more near it.
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames_fine: Option<u32>,
    /// Median window w (odd, 3..9; 0 or 1 = off).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub median_window: Option<usize>,
    /// Gaussian filter σ, pixels (0 = off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gaussian_sigma: Option<f64>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pyramid_levels: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level_switch_px: Option<f64>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level_max_iterations: Option<usize>,
    /// Gaussian σ applied at the coarse pyramid levels, in their pixels (0 = none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coarse_blur_sigma: Option<f64>,
    /// Global first steps (x, y from phase correlation) before the dense law (2 / 0).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub global_steps: Option<usize>,
    /// Carry each global step on the current image before the stage moves: the servo on it
    /// warped by the specimen plane's homography, on all six axes, so that the tilts travel in
    /// the same move as the translation (true).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub global_refine: Option<bool>,
    /// Fit gain and offset of the illumination at each iteration (true / false).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub photometric: Option<bool>,
    /// Robust weights against dust and glints (true / false).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust: Option<bool>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub border_px: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthName>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping: Option<DampingName>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gradient: Option<GradientName>,
    /// Model the defocus blur in the interaction matrix, with the believed numerical aperture
    /// and focus offset: z is then observed through blur (false).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub defocus: Option<bool>,
    /// Take the image noise's own biases out (true): the desired image's noise from the
    /// photometric gain, the gradients' noise from J_sᵀJ_s in the step and the precision bound
    /// (when the images are unfiltered and σ is known). False: the raw least squares, as before
    /// issue 28 (the honesty study's "before").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_model: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_step: Option<PoseUmDeg>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step_threshold: Option<PoseUmDeg>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bound_factor: Option<f64>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub consecutive: Option<usize>,
    /// Image error RMS per pixel below which the run stops.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost_threshold: Option<f64>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rising_iterations: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub allowed_box: Option<PoseUmDeg>,
    /// Per-frame noise σ assumed by the precision bound (default: the simulated sensor's σ with
    /// 8-bit quantisation, sqrt(σ² + 1/12)).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<f64>,
    /// Nominal control period Δt, seconds: velocities are steps / Δt.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub period_s: Option<f64>,
}

/// The validated servo settings.
#[derive(Clone, Debug, PartialEq)]
pub struct ServoSettings {
    pub method: Method,
    /// A pca feature's training: its images and their spread (SI; None: the field of view's
    /// default, [`ServoConfig::pca_spread`]).
    pub pca: Option<PcaTraining>,
    pub params: ServoParams,
    pub stop: StopCriteria,
    pub divergence: DivergenceCriteria,
    pub frames: u32,
    pub frames_fine: u32,
    pub desired_frames: u32,
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    pub noise_sigma: Option<f64>,
    /// See [`ServoConfig::noise_model`].
    pub noise_model: bool,
    pub period_s: f64,
}

/// How a pca feature's basis is learned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PcaTraining {
    pub images: usize,
    pub spread: Option<[f64; 6]>,
}

impl ServoSettings {
    /// What the settings need of the believed bench: the defocus term needs a finite depth of
    /// field (`prefix` + "defocus" is named otherwise).
    pub fn check_bench(&self, believed: &photoservo_core::servo::Geometry, prefix: &str) -> Result<(), ConfigError> {
        if self.params.defocus && believed.optics.numerical_aperture <= 0.0 {
            return err(
                &format!("{prefix}defocus"),
                "the defocus term needs the believed numerical aperture: set lab.optics.numerical_aperture \
                 (or lab.believed.numerical_aperture) above 0",
            );
        }
        Ok(())
    }
}

impl ServoConfig {
    /// `over`'s fields where it has them, `self`'s elsewhere. (The destructuring names every
    /// field once: a new field that is not overlaid does not compile.)
    pub fn overlay(&self, over: &ServoConfig) -> ServoConfig {
        macro_rules! overlay {
            ($($f:ident),*) => {{
                let ServoConfig { $($f),* } = over.clone();
                let mut out = self.clone();
                $( if $f.is_some() { out.$f = $f; } )*
                out
            }};
        }
        overlay!(
            method,
            feature,
            feature_size,
            pca_images,
            pca_spread,
            krawtchouk_p,
            hahn_alpha,
            hahn_beta,
            pgm_lambda_px,
            pgm_lambda_min_px,
            pgm_levels,
            pgm_switch_after,
            law,
            mu,
            mu_final,
            mu_switch_after,
            mu_adaptive,
            matrix,
            lambda,
            frames,
            desired_frames,
            frames_fine,
            median_window,
            gaussian_sigma,
            pyramid_levels,
            level_switch_px,
            level_max_iterations,
            coarse_blur_sigma,
            global_steps,
            global_refine,
            photometric,
            robust,
            border_px,
            depth,
            damping,
            gradient,
            defocus,
            noise_model,
            max_step,
            max_iterations,
            step_threshold,
            bound_factor,
            consecutive,
            cost_threshold,
            rising_iterations,
            allowed_box,
            noise_sigma,
            period_s
        )
    }

    /// The method: this config's own, else `fallback`.
    pub fn method_or(&self, fallback: Method) -> Method {
        self.method.unwrap_or(fallback)
    }

    /// Resolves the settings: the method's preset, overridden field by field.
    pub fn resolve(&self, method: Method, prefix: &str) -> Result<ServoSettings, ConfigError> {
        let f = |name: &str| format!("{prefix}{name}");
        let p = method.preset();
        let law_name = self.law.unwrap_or(p.law);
        let mu = real(self.mu, p.mu, r::MU, &f("mu"))?;
        let adaptive = self.mu_adaptive.unwrap_or(false);
        let switch = match (self.mu_final, self.mu_switch_after, p.mu_switch) {
            (None, None, None) => None,
            (fin, after, preset) => {
                let (pa, pf) = preset.unwrap_or((1, mu));
                Some(MuSwitch {
                    after: int(after, pa, r::MU_SWITCH_AFTER, &f("mu_switch_after"))?,
                    mu: real(fin, pf, r::MU_FINAL, &f("mu_final"))?,
                })
            }
        };
        let law = match law_name {
            LawName::Gn => Law::GaussNewton,
            LawName::Lm => Law::LevenbergMarquardt {
                mu,
                adaptive: adaptive.then_some(AdaptiveMu { min: mu * 1e-3, max: mu * 1e4, factor: 10.0 }),
                switch,
            },
        };
        let matrix = match self.matrix.unwrap_or(p.matrix) {
            MatrixName::Desired => MatrixAt::Desired,
            MatrixName::Current => MatrixAt::Current,
            MatrixName::Mean => MatrixAt::Mean,
        };
        let depth = match self.depth.unwrap_or(p.depth) {
            DepthName::Plane => DepthModel::Plane,
            DepthName::Constant => DepthModel::Constant,
        };
        let damping = match self.damping.unwrap_or(p.damping) {
            DampingName::Pose => Damping::Pose,
            DampingName::Camera => Damping::Camera,
        };
        let gradient = match self.gradient.unwrap_or(p.gradient) {
            GradientName::FivePoint => Gradient::FivePoint,
            GradientName::SevenTap => Gradient::SevenTap,
        };
        let lambda = real(self.lambda, p.lambda, r::LAMBDA, &f("lambda"))?;
        let frames = r::FRAMES.check_int(self.frames.unwrap_or(1), &f("frames"))?;
        // The desired image is taken once: average it well. Near the goal the noise decides the
        // accuracy: average more there (the seed's law keeps one n throughout).
        let desired_frames = r::DESIRED_FRAMES
            .check_int(self.desired_frames.unwrap_or(frames.max(p.desired_frames_min)), &f("desired_frames"))?;
        let frames_fine =
            r::FRAMES_FINE.check_int(self.frames_fine.unwrap_or(frames.max(p.frames_fine_min)), &f("frames_fine"))?;
        let median_window = median_window(self.median_window.unwrap_or(p.median_window), &f("median_window"))?;
        let gaussian_sigma = gaussian_sigma(self.gaussian_sigma.unwrap_or(0.0), &f("gaussian_sigma"))?;
        let pyramid_levels = int(self.pyramid_levels, p.pyramid_levels, r::PYRAMID_LEVELS, &f("pyramid_levels"))?;
        let max_step = self.max_step.unwrap_or(PoseUmDeg::from_array([1000.0, 1000.0, 2000.0, 2.0, 2.0, 4.0]));
        max_step.check_magnitudes(&f("max_step"))?;
        let step_threshold =
            self.step_threshold.unwrap_or(PoseUmDeg::from_array([0.002, 0.002, 0.02, 0.00005, 0.00005, 0.00002]));
        step_threshold.check_magnitudes(&f("step_threshold"))?;
        let allowed_box = self.allowed_box.unwrap_or(PoseUmDeg::from_array([3000.0, 3000.0, 3000.0, 8.0, 8.0, 15.0]));
        allowed_box.check_magnitudes(&f("allowed_box"))?;
        let max_iterations = int(self.max_iterations, p.max_iterations, r::MAX_ITERATIONS, &f("max_iterations"))?;
        let cost_threshold = match self.cost_threshold {
            Some(c) => Some(r::COST_THRESHOLD.check(c, &f("cost_threshold"))?),
            None => None,
        };
        let feature_size = int(self.feature_size, 32, r::FEATURE_SIZE, &f("feature_size"))?;
        let pca_images = int(self.pca_images, 200, r::PCA_IMAGES, &f("pca_images"))?;
        let pgm_lambda_px = match self.pgm_lambda_px {
            Some(l) => Some(r::PGM_LAMBDA_PX.check(l, &f("pgm_lambda_px"))?),
            None => None,
        };
        let pgm_lambda_min_px = real(self.pgm_lambda_min_px, 1.0, r::PGM_LAMBDA_MIN_PX, &f("pgm_lambda_min_px"))?;
        let pgm_levels = int(self.pgm_levels, 16, r::PGM_LEVELS, &f("pgm_levels"))?;
        let pgm_switch_after =
            int(self.pgm_switch_after, p.pgm_switch_after, r::PGM_SWITCH_AFTER, &f("pgm_switch_after"))?;
        let krawtchouk_p = real(self.krawtchouk_p, 0.5, r::KRAWTCHOUK_P, &f("krawtchouk_p"))?;
        let hahn_alpha = real(self.hahn_alpha, 4.0, r::HAHN_ALPHA, &f("hahn_alpha"))?;
        let hahn_beta = real(self.hahn_beta, 4.0, r::HAHN_BETA, &f("hahn_beta"))?;
        let feature = match self.feature.unwrap_or(p.feature) {
            FeatureName::Luminance => Feature::Luminance,
            FeatureName::Dct => Feature::Dct { size: feature_size },
            FeatureName::Tchebichef => Feature::Tchebichef { size: feature_size },
            FeatureName::Krawtchouk => Feature::Krawtchouk { size: feature_size, p: krawtchouk_p },
            FeatureName::Hahn => Feature::Hahn { size: feature_size, alpha: hahn_alpha, beta: hahn_beta },
            FeatureName::Pca => {
                if feature_size >= pca_images {
                    return err(
                        &f("feature_size"),
                        format!(
                            "a pca feature of {feature_size} components needs more training images than that \
                             (pca_images is {pca_images})"
                        ),
                    );
                }
                Feature::Pca { size: feature_size }
            }
            FeatureName::Moments => Feature::Moments,
            FeatureName::Pgm => {
                if let Some(l) = pgm_lambda_px.filter(|&l| l < pgm_lambda_min_px) {
                    return err(
                        &f("pgm_lambda_min_px"),
                        format!(
                            "the last extension {pgm_lambda_min_px} px is larger than the first, pgm_lambda_px {l}"
                        ),
                    );
                }
                Feature::Pgm {
                    lambda_px: pgm_lambda_px,
                    lambda_min_px: pgm_lambda_min_px,
                    levels: pgm_levels,
                    switch_after: pgm_switch_after,
                }
            }
        };
        let pca_spread = match self.pca_spread {
            Some(s) => {
                s.check_magnitudes(&f("pca_spread"))?;
                Some(s.to_si())
            }
            None => None,
        };
        let noise_sigma = match self.noise_sigma {
            Some(s) => Some(r::NOISE_SIGMA.check(s, &f("noise_sigma"))?),
            None => None,
        };
        Ok(ServoSettings {
            method,
            pca: matches!(feature, Feature::Pca { .. })
                .then_some(PcaTraining { images: pca_images, spread: pca_spread }),
            params: ServoParams {
                feature,
                law,
                matrix,
                lambda,
                max_step: max_step.to_si(),
                pyramid_levels,
                level_switch_px: real(
                    self.level_switch_px,
                    p.level_switch_px,
                    r::LEVEL_SWITCH_PX,
                    &f("level_switch_px"),
                )?,
                level_max_iterations: int(
                    self.level_max_iterations,
                    p.level_max_iterations,
                    r::LEVEL_MAX_ITERATIONS,
                    &f("level_max_iterations"),
                )?,
                coarse_blur_sigma: real(self.coarse_blur_sigma, 2.0, r::COARSE_BLUR_SIGMA, &f("coarse_blur_sigma"))?,
                border: int(self.border_px, p.border_px, r::BORDER_PX, &f("border_px"))?,
                global_steps: int(self.global_steps, p.global_steps, r::GLOBAL_STEPS, &f("global_steps"))?,
                global_refine: self.global_refine.unwrap_or(true),
                photometric: self.photometric.unwrap_or(!p.filters_off),
                robust: self.robust.unwrap_or(!p.filters_off),
                depth,
                damping,
                gradient,
                defocus: self.defocus.unwrap_or(false),
            },
            stop: StopCriteria {
                step_threshold: step_threshold.to_si(),
                bound_factor: real(self.bound_factor, 2.0, r::BOUND_FACTOR, &f("bound_factor"))?,
                consecutive: int(self.consecutive, 3, r::CONSECUTIVE, &f("consecutive"))?,
                cost_threshold,
                max_iterations,
            },
            divergence: DivergenceCriteria {
                rising_iterations: int(
                    self.rising_iterations,
                    p.rising_iterations,
                    r::RISING_ITERATIONS,
                    &f("rising_iterations"),
                )?,
                rise_tolerance: 0.005,
                allowed_box: Some(allowed_box.to_si()),
            },
            frames,
            frames_fine,
            desired_frames,
            median_window,
            gaussian_sigma,
            noise_sigma,
            noise_model: self.noise_model.unwrap_or(true),
            period_s: real(self.period_s, 0.1, r::PERIOD_S, &f("period_s"))?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The overlay is the field-by-field merge of the two configs' JSON objects (the reference:
    /// `over`'s non-null members over `base`'s), on configs that set different, overlapping
    /// fields, nested poses included.
    #[test]
    fn overlay_is_the_merge_of_the_json_objects() {
        let base: ServoConfig = serde_json::from_str(
            r#"{"method": "seed", "mu": 0.01, "frames": 4, "matrix": "mean", "max_step": {"x_um": 50, "y_um": 50,
                "z_um": 50, "rx_deg": 1, "ry_deg": 1, "rz_deg": 1}, "robust": true}"#,
        )
        .unwrap();
        let over: ServoConfig = serde_json::from_str(
            r#"{"mu": 0.5, "law": "lm", "robust": false, "allowed_box": {"x_um": 1, "y_um": 2, "z_um": 3,
                "rx_deg": 4, "ry_deg": 5, "rz_deg": 6}, "period_s": 0.1}"#,
        )
        .unwrap();
        let mut want = serde_json::to_value(&base).unwrap();
        for (k, v) in serde_json::to_value(&over).unwrap().as_object().unwrap() {
            if !v.is_null() {
                want[k] = v.clone();
            }
        }
        assert_eq!(serde_json::to_value(base.overlay(&over)).unwrap(), want);
        assert_eq!(over.overlay(&ServoConfig::default()), over, "an empty overlay changes nothing");
    }

    /// A config is written with the fields it sets and no others (no nulls), and reads back
    /// equal: an older client, which knows neither `krawtchouk_p` nor any field added after it,
    /// reads a record of a run that set only fields it knows.
    #[test]
    fn a_config_writes_only_what_it_sets() {
        assert_eq!(serde_json::to_string(&ServoConfig::default()).unwrap(), "{}");
        let text = r#"{"method":"seed","lambda":0.5,"max_step":{"x_um":1,"y_um":2,"z_um":3,"rx_deg":4,"ry_deg":5,"rz_deg":6}}"#;
        let c: ServoConfig = serde_json::from_str(text).unwrap();
        let written = serde_json::to_value(&c).unwrap();
        let keys: Vec<&String> = written.as_object().unwrap().keys().collect();
        assert_eq!(keys, ["lambda", "max_step", "method"], "{written}");
        assert_eq!(serde_json::from_value::<ServoConfig>(written).unwrap(), c);
    }
}
