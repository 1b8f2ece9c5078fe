//! The method presets ([`Method`]): every servo field a config may leave out, per method:
//! photoservo's default, the seed's law as measured to work and as read literally, ViSP's
//! photometric servo and its DCT and PCA mappings, and the photometric Gaussian mixtures'
//! authors' law. [`super::servo::ServoConfig`] overlays a config on its method's preset.

use super::choices::{DampingName, DepthName, FeatureName, GradientName, LawName, MatrixName, Method};

impl Method {
    /// The preset's values for every field a config may leave out.
    pub(super) fn preset(self) -> Preset {
        let default = Preset {
            law: LawName::Gn,
            mu: 1e-4,
            mu_switch: None,
            matrix: MatrixName::Mean,
            depth: DepthName::Plane,
            damping: DampingName::Pose,
            gradient: GradientName::FivePoint,
            lambda: 1.0,
            desired_frames_min: 8,
            frames_fine_min: 4,
            median_window: 0,
            pyramid_levels: 4,
            global_steps: 2,
            filters_off: false,
            border_px: 8,
            max_iterations: 200,
            rising_iterations: 5,
            feature: FeatureName::Luminance,
            level_switch_px: 0.3,
            level_max_iterations: 6,
            pgm_switch_after: 0,
        };
        let seed_literal = Preset {
            law: LawName::Lm,
            mu: 1e-3,
            matrix: MatrixName::Desired,
            lambda: 0.1,
            desired_frames_min: 1,
            frames_fine_min: 1,
            median_window: 3,
            pyramid_levels: 1,
            global_steps: 0,
            filters_off: true,
            max_iterations: 2000,
            rising_iterations: 20,
            ..default
        };
        match self {
            Method::Default => default,
            Method::SeedLiteral => seed_literal,
            Method::Seed => Preset { mu: 1e-4, damping: DampingName::Camera, lambda: 0.15, ..seed_literal },
            Method::Visp => Preset {
                mu: 0.01,
                // ViSP's loop increments its counter before testing `iter > iterGN` (90): μ
                // changes on the 90th iteration, after 89.
                mu_switch: Some((89, 1e-4)),
                depth: DepthName::Constant,
                damping: DampingName::Camera,
                gradient: GradientName::SevenTap,
                lambda: 1.2,
                median_window: 0,
                border_px: 10,
                ..seed_literal
            },
            Method::VispDct | Method::VispPca => Preset {
                feature: if self == Method::VispDct { FeatureName::Dct } else { FeatureName::Pca },
                mu: 0.01,
                // `iter > iterGN` with iterGN = 400 / 8 and the counter one ahead (see visp).
                mu_switch: Some((49, 1e-4)),
                matrix: MatrixName::Current,
                depth: DepthName::Constant,
                damping: DampingName::Camera,
                gradient: GradientName::SevenTap,
                lambda: 0.2,
                median_window: 0,
                border_px: 10,
                max_iterations: 400,
                ..seed_literal
            },
            Method::Pgm => Preset {
                feature: FeatureName::Pgm,
                law: LawName::Gn,
                matrix: MatrixName::Current,
                depth: DepthName::Constant,
                lambda: 0.1,
                median_window: 0,
                border_px: 10,
                max_iterations: 1000,
                // The authors' rule alone moves the extension on; 100 iterations at one is ours,
                // for noisy images whose residual never settles within their threshold (measured:
                // on the real bench file it never fired, and with 300 a run of six extensions
                // ended at the 1000-iteration limit still coarse).
                level_switch_px: 0.0,
                level_max_iterations: 100,
                pgm_switch_after: 60,
                ..seed_literal
            },
        }
    }
}

/// A method's values for the fields a config leaves out.
#[derive(Clone, Copy)]
pub(super) struct Preset {
    pub(super) law: LawName,
    pub(super) mu: f64,
    /// (iterations with `mu`, μ after them).
    pub(super) mu_switch: Option<(usize, f64)>,
    pub(super) matrix: MatrixName,
    pub(super) depth: DepthName,
    pub(super) damping: DampingName,
    pub(super) gradient: GradientName,
    pub(super) lambda: f64,
    /// n* and the frames near the goal are at least these (and at least n).
    pub(super) desired_frames_min: u32,
    pub(super) frames_fine_min: u32,
    pub(super) median_window: usize,
    pub(super) pyramid_levels: usize,
    pub(super) global_steps: usize,
    /// No photometric model and no robust weights.
    pub(super) filters_off: bool,
    pub(super) border_px: usize,
    pub(super) max_iterations: usize,
    pub(super) rising_iterations: usize,
    pub(super) feature: FeatureName,
    pub(super) level_switch_px: f64,
    pub(super) level_max_iterations: usize,
    pub(super) pgm_switch_after: usize,
}
