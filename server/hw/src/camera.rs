//! The camera trait and its errors.

use photoservo_core::ImageU8;
use std::time::{Duration, Instant};

/// When a frame's sensor integrated light, on this host's monotonic clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Exposure {
    pub start: Instant,
    pub end: Instant,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("no frame within {0:?}")]
    Timeout(Duration),
    #[error("camera disconnected: {0}")]
    Disconnected(String),
    #[error("frame is {got_width}x{got_height}, expected {width}x{height}")]
    Size { width: usize, height: usize, got_width: usize, got_height: usize },
    #[error("camera: {0}")]
    Other(String),
    /// The acquisition was abandoned because the operator halted the lab.
    #[error("acquisition interrupted by a halt")]
    Interrupted,
}

/// A grey-level camera delivering 8-bit frames of a fixed size.
pub trait Camera: Send {
    /// (width, height) in pixels.
    fn size(&self) -> (usize, usize);
    /// Grabs the next frame into `out`, which has the camera's size.
    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError>;
    /// The last frame's timestamp on the camera's own clock, ns, for cameras that stamp frames.
    fn timestamp_ns(&self) -> Option<u64> {
        None
    }
    /// When the last frame was exposed, for cameras that know it on this host's clock (a
    /// triggered or simulated camera); None otherwise.
    fn last_exposure(&self) -> Option<Exposure> {
        None
    }
    /// From now on, deliver no frame whose exposure began before `t` (the moment the stage
    /// settled): drop the frames queued since, and any exposed in part before it. A camera that
    /// exposes only when a grab asks (a software trigger, a simulated one unpaced) has nothing
    /// to drop.
    fn discard_before(&mut self, t: Instant) -> Result<(), CameraError> {
        let _ = t;
        Ok(())
    }
}

impl<C: Camera + ?Sized> Camera for Box<C> {
    fn size(&self) -> (usize, usize) {
        (**self).size()
    }
    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        (**self).grab(out)
    }
    fn timestamp_ns(&self) -> Option<u64> {
        (**self).timestamp_ns()
    }
    fn last_exposure(&self) -> Option<Exposure> {
        (**self).last_exposure()
    }
    fn discard_before(&mut self, t: Instant) -> Result<(), CameraError> {
        (**self).discard_before(t)
    }
}

/// Err unless `out` is `width` x `height`: the check every camera makes before a grab.
pub fn check_size(width: usize, height: usize, out: &ImageU8) -> Result<(), CameraError> {
    if out.width == width && out.height == height {
        Ok(())
    } else {
        Err(CameraError::Size { width, height, got_width: out.width, got_height: out.height })
    }
}
