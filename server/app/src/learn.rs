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
    Ok(learn_pca(stage, cam, proc, roi, &training, halted)?
        .map(|basis| Servo::new_mapped(params, believed, desired, q_star, Mapping::Pca(basis))))
}
