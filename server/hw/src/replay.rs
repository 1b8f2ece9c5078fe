//! A camera that replays a folder of frames (PNG or PGM, any 8- or 16-bit grey or colour image,
//! converted to 8-bit grey), in file-name order, once or looped. Frames are paced at `fps` when
//! given. The end of a non-looping replay is a typed error, as a camera that stopped would be.

use crate::camera::{Camera, CameraError};
use photoservo_core::ImageU8;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub struct ReplayCamera {
    frames: Vec<PathBuf>,
    next: usize,
    looped: bool,
    width: usize,
    height: usize,
    period: Option<Duration>,
    due: Option<Instant>,
}

fn load(path: &Path) -> Result<image::GrayImage, CameraError> {
    image::open(path).map(|i| i.to_luma8()).map_err(|e| CameraError::Other(format!("{}: {e}", path.display())))
}

impl ReplayCamera {
    pub fn open(dir: &Path, looped: bool, fps: Option<f64>) -> Result<Self, CameraError> {
        let rd = std::fs::read_dir(dir).map_err(|e| CameraError::Disconnected(format!("{}: {e}", dir.display())))?;
        let mut frames: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension()
                    .and_then(|x| x.to_str())
                    .is_some_and(|x| matches!(x.to_ascii_lowercase().as_str(), "png" | "pgm"))
            })
            .collect();
        frames.sort();
        let first =
            frames.first().ok_or_else(|| CameraError::Other(format!("{}: no PNG or PGM frames", dir.display())))?;
        let img = load(first)?;
        Ok(ReplayCamera {
            width: img.width() as usize,
            height: img.height() as usize,
            frames,
            next: 0,
            looped,
            period: fps.filter(|f| *f > 0.0).map(|f| Duration::from_secs_f64(1.0 / f)),
            due: None,
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

impl Camera for ReplayCamera {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        crate::camera::check_size(self.width, self.height, out)?;
        if self.next >= self.frames.len() {
            if !self.looped {
                return Err(CameraError::Disconnected(format!("replay ended after {} frames", self.frames.len())));
            }
            self.next = 0;
        }
        if let Some(p) = self.period {
            let now = Instant::now();
            let due = self.due.unwrap_or(now);
            if due > now {
                std::thread::sleep(due - now);
            }
            self.due = Some(due.max(now) + p);
        }
        let path = &self.frames[self.next];
        let img = load(path)?;
        if img.width() as usize != self.width || img.height() as usize != self.height {
            return Err(CameraError::Size {
                width: self.width,
                height: self.height,
                got_width: img.width() as usize,
                got_height: img.height() as usize,
            });
        }
        out.data.copy_from_slice(img.as_raw());
        self.next += 1;
        Ok(())
    }
}
