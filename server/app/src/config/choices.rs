//! The named choices of `[servo]` and of a run request, each an enum whose JSON and TOML is
//! its name (a wrong name is refused by serde, naming the field and the names it accepts):
//! the method, the law, where the interaction matrix is taken, the depth model, where eq. 15
//! damps, and the gradient's kernel. [`super::servo`] turns them into the core's types.

use super::error::{ConfigError, err};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A servo method: the preset its other settings override.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum Method {
    /// photoservo's best: coarse-to-fine Gauss-Newton with the mean (ESM-like) matrix.
    #[serde(rename = "default")]
    Default,
    /// The seed's law as the paper would have run it: eq. 15 with μ diag(·) over the camera
    /// twist (the reading the README's measurements support), μ = 1e-4, λ = 0.15, matrix at
    /// the desired image, 3x3 median, full resolution.
    #[serde(rename = "seed")]
    Seed,
    /// The seed's law read literally: μ = 1e-3 damping over stage-pose coordinates, λ = 0.1
    /// (diverges from the seed-fig5 start; the README says why).
    #[serde(rename = "seed-literal")]
    SeedLiteral,
    /// ViSP's photometric servo (its example `photometricVisualServoing.cpp`, Collewet and
    /// Marchand 2011): LM with μ = 0.01 then 1e-4 from its 90th iteration, damped over the
    /// camera twist, desired-image matrix at constant depth, λ·Δt = 1.2, a seven-tap gradient,
    /// a 10-pixel border, no filtering.
    #[serde(rename = "visp")]
    Visp,
    /// ViSP's compressed photometric servo on DCT coefficients (its example
    /// `photometricMappingVisualServoing.cpp -m dct`, lagadic/visp PR #1359): the first 32
    /// coefficients in zigzag order, the matrix at the current image at constant depth, LM
    /// with μ = 0.01 then 1e-4 from its 50th iteration damped over the camera twist,
    /// λ·Δt = 5 × 0.04 = 0.2, at most 400 iterations, a 10-pixel border, no filtering.
    #[serde(rename = "visp-dct")]
    VispDct,
    /// The same law on 32 principal components learned from images around the desired pose
    /// (`-m pca`): `pca_images` of them within `pca_spread`.
    #[serde(rename = "visp-pca")]
    VispPca,
    /// Photometric Gaussian mixtures with the authors' law (Crombez et al., T-RO 2019;
    /// `PGMPerspVS_levels.cpp`): Gauss-Newton at the current image at constant depth, gain
    /// 0.1, the extension halved from `pgm_lambda_px` to 1 px, moved on once 60 iterations have
    /// run and the residual changes by at most 0.1 × 5·10⁻⁴ of itself; at most 1000
    /// iterations, a 10-pixel border, no filtering.
    #[serde(rename = "pgm")]
    Pgm,
}

/// The names of the methods, as configs and requests spell them.
pub const METHODS: [&str; 7] = ["default", "seed", "seed-literal", "visp", "visp-dct", "visp-pca", "pgm"];

impl Method {
    /// A method from its name (the command line's `--method`), or an error naming `field`.
    pub fn parse(s: &str, field: &str) -> Result<Self, ConfigError> {
        match s {
            "default" => Ok(Method::Default),
            "seed" => Ok(Method::Seed),
            "seed-literal" => Ok(Method::SeedLiteral),
            "visp" => Ok(Method::Visp),
            "visp-dct" => Ok(Method::VispDct),
            "visp-pca" => Ok(Method::VispPca),
            "pgm" => Ok(Method::Pgm),
            _ => err(field, format!("unknown method {s:?} (expected one of {})", METHODS.join(", "))),
        }
    }
    pub fn name(&self) -> &'static str {
        match self {
            Method::Default => "default",
            Method::Seed => "seed",
            Method::SeedLiteral => "seed-literal",
            Method::Visp => "visp",
            Method::VispDct => "visp-dct",
            Method::VispPca => "visp-pca",
            Method::Pgm => "pgm",
        }
    }
}

/// What the law drives to zero ([`photoservo_core::mapping`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum FeatureName {
    /// The pixels' intensities (eq. 8).
    Luminance,
    /// The lowest `feature_size` DCT coefficients in zigzag order.
    Dct,
    /// The lowest `feature_size` Tchebichef moments (discrete orthogonal polynomials) in zigzag order.
    Tchebichef,
    /// The lowest `feature_size` weighted Krawtchouk moments in zigzag order, centred at `krawtchouk_p` of the region (local).
    Krawtchouk,
    /// The lowest `feature_size` weighted Hahn moments in zigzag order, weight parameters `hahn_alpha`, `hahn_beta`.
    Hahn,
    /// `feature_size` principal components of `pca_images` images around the desired pose.
    Pca,
    /// Photometric moments' decoupled set: x, y, z and θz from the centroid, area and orientation, θx and θy from the third-order tilt invariants.
    Moments,
    /// Photometric Gaussian mixtures at a schedule of extensions, `pgm_lambda_px` down.
    Pgm,
}

/// The control law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum LawName {
    /// Gauss-Newton (eq. 3).
    Gn,
    /// Levenberg-Marquardt-like (eq. 15).
    Lm,
}

/// Where the interaction matrix is taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum MatrixName {
    Desired,
    Current,
    /// The mean of the desired and current images' (ESM-like).
    Mean,
}

/// The depth model of the interaction matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DepthName {
    /// The specimen's plane, per pixel.
    Plane,
    /// One depth for the whole image (ViSP's).
    Constant,
}

/// Where eq. 15's μ diag(·) damps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DampingName {
    /// Stage-pose space (the default).
    Pose,
    /// Camera-twist space (as ViSP's photometric servo does).
    Camera,
}

/// The image gradient's kernel (eq. 10's ∇I).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum GradientName {
    FivePoint,
    /// ViSP's.
    SevenTap,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names on the wire are the names the README and the configs use.
    #[test]
    fn the_choices_are_spelled_as_the_configs_spell_them() {
        let names = |v: &[serde_json::Value]| v.iter().map(|x| x.as_str().unwrap().to_string()).collect::<Vec<_>>();
        let j = |x: serde_json::Value| names(&[x]);
        assert_eq!(j(serde_json::to_value(LawName::Lm).unwrap()), ["lm"]);
        assert_eq!(j(serde_json::to_value(GradientName::SevenTap).unwrap()), ["seven-tap"]);
        assert_eq!(j(serde_json::to_value(GradientName::FivePoint).unwrap()), ["five-point"]);
        assert_eq!(j(serde_json::to_value(DampingName::Camera).unwrap()), ["camera"]);
        for m in METHODS {
            let parsed = Method::parse(m, "method").unwrap();
            assert_eq!(serde_json::to_value(parsed).unwrap(), serde_json::json!(m));
            assert_eq!(parsed.name(), m);
        }
    }
}
