//! A pca feature's basis learned in the lab (ViSP's `vpLuminancePCA::learn` over its example's
//! database of images around the desired pose; [`photoservo_core::mapping::pca`]).
//!
//! The stage visits `images` poses drawn uniformly in a box around the desired pose (seeded:
//! the same lab and seed visit the same poses), waits for each to settle, and takes one fresh
//! frame there through the run's filters (frames exposed before the settle are refused, as the
//! servo loop refuses them). The basis is learned over the servo's region of those images.
//! The default box is ViSP's example's spread scaled to the field of view: an eighth of the
//! field's width in x, y and z (ViSP: 1/16 of the scene each way for camera and target, the
//! scene about the field's width), 2° about x and y, 10° about z. The stage is left at rest
//! at the last of those poses: the caller moves it where it needs it.

use crate::servo_loop::Processor;
use photoservo_core::filters::Roi;
use photoservo_core::mapping::Mapping;
use photoservo_core::mapping::{Pca, PcaError};
use photoservo_core::servo::{Feature, Geometry, Servo};
use photoservo_core::{Pose, Projection};
use photoservo_hw::rng::Rng;
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("stage: {0}")]
    Stage(#[from] StageError),
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
    #[error("pca: {0}")]
    Pca(#[from] PcaError),
    /// The training images would not fit the memory budget ([`MAX_TRAINING_BYTES`]).
    #[error(
        "pca_images: {images} images of {pixels} pixels need {mib} MiB to learn from (the images and their centred \
         copy); at most {max_mib} MiB: fewer pca_images, or a smaller border-to-border region"
    )]
    TooLarge { images: usize, pixels: usize, mib: usize, max_mib: usize },
    /// The feature does not fit the image's region ([`check_feature`]).
    #[error("{field}: {message}")]
    Region { field: &'static str, message: String },
}

/// Whether a mapped feature fits the servo's region of a `width` × `height` image: the DCT
/// needs as many pixels as coefficients, every mapped feature some pixels (a border of half
/// the image leaves none). The luminance is not judged here.
pub fn check_feature(
    params: &photoservo_core::servo::ServoParams,
    width: usize,
    height: usize,
) -> Result<(), LearnError> {
    let roi = Servo::roi_for(params, width, height);
    let pixels = roi.count();
    if let Feature::Pgm { lambda_px, .. } = params.feature {
        // A mixture's first window fits the region (a wider one sums the region's edge alone).
        let lambda = lambda_px.unwrap_or_else(|| photoservo_core::mapping::pgm::default_lambda(width));
        let window = 2 * photoservo_core::mapping::pgm::window_half(lambda) + 1;
        let side = (roi.x1 - roi.x0).min(roi.y1 - roi.y0);
        if side < window {
            return Err(LearnError::Region {
                field: "pgm_lambda_px",
                message: format!(
                    "a first extension of {lambda} px sums a window of {window} pixels; the servo's region of this \
                     {width} x {height} image is {side} pixels across (border_px {} each side)",
                    params.border
                ),
            });
        }
        return Ok(());
    }
    let (field, need) = match params.feature {
        Feature::Luminance => return Ok(()),
        Feature::Dct { size }
        | Feature::Tchebichef { size }
        | Feature::Krawtchouk { size, .. }
        | Feature::Hahn { size, .. }
            if pixels > 0 =>
        {
            ("feature_size", size)
        }
        Feature::Moments if pixels > 0 => ("border_px", ORDERS_NEEDED),
        _ => ("border_px", 1),
    };
    if pixels < need {
        return Err(LearnError::Region {
            field,
            message: format!(
                "the servo's region of this {width} x {height} image holds {pixels} pixels (border_px {} each side): \
                 the {:?} feature needs at least {need}",
                params.border, params.feature
            ),
        });
    }
    Ok(())
}

/// Pixels the moments need at least (their eleven linear measurements).
const ORDERS_NEEDED: usize = photoservo_core::mapping::moments::LINEAR;

/// The memory a training may take: its images and their centred copy, f32.
pub const MAX_TRAINING_BYTES: usize = 1 << 30;

/// Refuses a training whose images would not fit [`MAX_TRAINING_BYTES`].
pub fn check_training(images: usize, pixels: usize) -> Result<(), LearnError> {
    let bytes = images.saturating_mul(pixels).saturating_mul(2 * std::mem::size_of::<f32>());
    if bytes > MAX_TRAINING_BYTES {
        return Err(LearnError::TooLarge { images, pixels, mib: bytes >> 20, max_mib: MAX_TRAINING_BYTES >> 20 });
    }
    Ok(())
}

/// What to learn from.
#[derive(Clone, Copy, Debug)]
pub struct Training {
    pub around: Pose,
    /// Half-widths of the box, SI, per axis.
    pub spread: [f64; 6],
    pub images: usize,
    pub components: usize,
    pub seed: u64,
    pub settle_timeout: Duration,
}

/// The default half-widths ([module doc](self)) for the believed bench at `pose`.
pub fn default_spread(geometry: &Geometry, pose: &Pose) -> [f64; 6] {
    let cam = &geometry.camera;
    let field = match cam.projection {
        Projection::Parallel => cam.width as f64 / cam.intrinsics.px,
        Projection::Perspective => cam.width as f64 * geometry.surface_depth_on_axis(pose) / cam.intrinsics.px,
    };
    let t = field / 8.0;
    [t, t, t, 2f64.to_radians(), 2f64.to_radians(), 10f64.to_radians()]
}

/// Learns the basis ([module doc](self)); `roi` the servo's region
/// ([`photoservo_core::servo::Servo::roi_for`]). `halted` is asked between poses.
pub fn learn_pca(
    stage: &mut dyn Stage,
    cam: &mut dyn Camera,
    proc: &mut Processor,
    roi: Roi,
    t: &Training,
    halted: &mut dyn FnMut() -> bool,
) -> Result<Option<Pca>, LearnError> {
    let mut rng = Rng::new(t.seed);
    let mut images = Vec::with_capacity(t.images);
    let around = t.around.to_array();
    for _ in 0..t.images {
        if halted() {
            return Ok(None);
        }
        let q = Pose::from_array(std::array::from_fn(|i| around[i] + rng.range(-t.spread[i], t.spread[i])));
        stage.move_to(&q)?;
        stage.wait_settled(t.settle_timeout)?;
        let (img, _) = proc.acquire_after(cam, 1, Instant::now())?;
        let w = img.width;
        images.push((roi.y0..roi.y1).flat_map(|v| img.data[v * w + roi.x0..v * w + roi.x1].iter().copied()).collect());
    }
    Ok(Some(Pca::learn(&images, t.components)?))
}

/// The servo for `settings` towards `desired` at `q_star`: a pca feature's basis learned first
/// through the lab's devices ([`learn_pca`], the stage left at its last training pose); any
/// other feature built at once. None when `halted` said so during the training.
#[allow(clippy::too_many_arguments)]
pub fn build_servo(
    settings: &crate::config::ServoSettings,
    believed: Geometry,
    desired: &photoservo_core::ImageF32,
    q_star: Pose,
    stage: &mut dyn Stage,
    cam: &mut dyn Camera,
    proc: &mut Processor,
    seed: u64,
    settle_timeout: Duration,
    halted: &mut dyn FnMut() -> bool,
) -> Result<Option<Servo>, LearnError> {
    let params = settings.params;
    check_feature(&params, desired.width, desired.height)?;
    let (Some(pca), Feature::Pca { size }) = (settings.pca, params.feature) else {
        return Ok(Some(Servo::new(params, believed, desired, q_star)));
    };
    let training = Training {
        around: q_star,
        spread: pca.spread.unwrap_or_else(|| default_spread(&believed, &q_star)),
        images: pca.images,
        components: size,
        seed,
        settle_timeout,
    };
    let roi = Servo::roi_for(&params, desired.width, desired.height);
    check_training(training.images, roi.count())?;
    Ok(learn_pca(stage, cam, proc, roi, &training, halted)?
        .map(|basis| Servo::new_mapped(params, believed, desired, q_star, Mapping::Pca(basis))))
}

/// What training of `images` poses within `spread` of `around` costs on `lab`, seconds: per
/// image the travel of a typical step between two uniform draws (2/3 of the spread on each
/// axis, [`StageSpeed::travel_s`](photoservo_hw::StageSpeed::travel_s)), its settle (τ ln of
/// the move over the resolution, at most the settle timeout) and a frame period; 0 where the
/// lab takes no time (not paced); and the learning's arithmetic, the M × M Gram matrix over N
/// pixels (M² N / 2 multiply-adds) and its eigenvectors (about 4 M³), at 10⁹ a second.
pub fn training_seconds(lab: &crate::config::Lab, images: usize, pixels: usize, spread: &[f64; 6]) -> f64 {
    let step = Pose::from_array(spread.map(|s| 2.0 * s / 3.0));
    let travel = lab.speed.travel_s(&Pose::ZERO, &step);
    let settle = (lab.settle_tau_s * (1e3f64).ln()).min(lab.settle_timeout_s);
    let frame = if lab.sensor.realtime && lab.sensor.fps > 0.0 { 1.0 / lab.sensor.fps } else { 0.0 };
    let m = images as f64;
    let arithmetic = (m * m * pixels as f64 / 2.0 + 4.0 * m * m * m) / 1e9;
    m * (travel + settle + frame) + arithmetic
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab(text: &str) -> crate::config::Lab {
        let file = crate::config::ScenarioFile::parse(text).unwrap();
        file.resolve(std::path::Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap().lab
    }

    /// The default spread is an eighth of the field in x, y, z (512 pixels at 20 µm and 50 mm
    /// over 2500 px of focal length at 50 mm: a field of 10.24 mm, by hand) and 2°, 2°, 10°.
    #[test]
    fn the_default_spread_is_an_eighth_of_the_field() {
        let l = lab("");
        let s = default_spread(&l.believed, &Pose::ZERO);
        let field = 512.0 * l.believed.surface_depth_on_axis(&Pose::ZERO) / l.believed.camera.intrinsics.px;
        assert!((field - 10.24e-3).abs() < 0.2e-3, "field {field}");
        for (got, want) in s.iter().zip([
            field / 8.0,
            field / 8.0,
            field / 8.0,
            2f64.to_radians(),
            2f64.to_radians(),
            10f64.to_radians(),
        ]) {
            assert!((got - want).abs() < 1e-12, "{s:?}");
        }
    }

    /// The training's cost by hand on a paced lab: per image the larger of 2/3 of the spread's
    /// translation at 5 mm/s and of its largest angle at 20°/s, a settle of τ ln 1000 and a
    /// frame at 30 fps; plus the Gram matrix and its eigenvectors; headless only arithmetic.
    #[test]
    fn the_training_time_is_moves_settles_frames_and_arithmetic() {
        let paced = lab(
            "[lab.sensor]\nfps = 30\nrealtime = true\n[lab.stage]\nspeed_mm_s = 5\nangular_speed_deg_s = 20\nsettle_tau_ms = 2\n",
        );
        let spread = [300e-6, 300e-6, 300e-6, 1f64.to_radians(), 1f64.to_radians(), 6f64.to_radians()];
        let travel = f64::max((3.0f64).sqrt() * 200e-6 / 5e-3, 4.0 / 20.0);
        let per_image = travel + 2e-3 * 1000f64.ln() + 1.0 / 30.0;
        let arithmetic = (100.0 * 100.0 * 1000.0 / 2.0 + 4.0 * 1e6) / 1e9;
        let got = training_seconds(&paced, 100, 1000, &spread);
        assert!((got - (100.0 * per_image + arithmetic)).abs() < 1e-9, "{got}");
        let headless = lab("[lab.stage]\nspeed_mm_s = 0\nangular_speed_deg_s = 0\nsettle_tau_ms = 0\n");
        assert!((training_seconds(&headless, 100, 1000, &spread) - arithmetic).abs() < 1e-12);
    }

    #[test]
    fn a_training_past_the_memory_budget_is_refused() {
        assert!(check_training(200, 246_016).is_ok());
        let e = check_training(2000, 246_016).unwrap_err();
        assert!(e.to_string().starts_with("pca_images: 2000 images"), "{e}");
    }
}
