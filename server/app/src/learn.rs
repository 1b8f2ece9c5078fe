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
}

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
