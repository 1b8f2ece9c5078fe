//! A tour of stage poses for the measurements that move the stage themselves (the calibration,
//! the flat field): at each pose the averaged image of fresh frames, and the stage back where it
//! started whatever happens.

use super::{Processing, Processor};
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::{Camera, CameraError, Stage, StageError};
use std::time::{Duration, Instant};

/// Visits `poses` in order: moves, waits for the stage to settle, reads its reported pose and
/// averages `frames` frames exposed after that (unfiltered). `step(k, n)` is called before each
/// move with (moves done, moves planned), and once more with both equal before the return: its
/// `true` ends the tour there with `halted()`. Whatever happens (halt, device error), the stage
/// is then sent back to where it started and waited for; the tour's error comes first, then the
/// return's.
pub fn visit<E: From<StageError> + From<CameraError>>(
    stage: &mut dyn Stage,
    camera: &mut dyn Camera,
    poses: &[Pose],
    frames: u32,
    settle: Duration,
    step: &mut dyn FnMut(usize, usize) -> bool,
    halted: fn() -> E,
) -> Result<Vec<(Pose, ImageF32)>, E> {
    let start = stage.pose()?;
    let (w, h) = camera.size();
    let mut proc = Processor::new(w, h, Processing { median_window: None, gaussian_sigma: None });
    let mut images = Vec::with_capacity(poses.len());
    let result = (|| {
        for (k, q) in poses.iter().enumerate() {
            if step(k, poses.len()) {
                return Err(halted());
            }
            stage.move_to(q)?;
            stage.wait_settled(settle)?;
            let reported = stage.pose()?;
            let (img, _) = proc.acquire_after(camera, frames, Instant::now())?;
            images.push((reported, img.clone()));
        }
        if step(poses.len(), poses.len()) {
            return Err(halted());
        }
        Ok(())
    })();
    let back = stage.move_to(&start).and_then(|()| stage.wait_settled(settle));
    result?;
    back?;
    Ok(images)
}
