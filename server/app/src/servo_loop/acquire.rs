//! The acquisition: frames grabbed and averaged (eq. 16), stale ones refused, the mean filtered
//! (eq. 17's median, a Gaussian) into the buffers the loop owns.

use photoservo_core::filters::{Scratch, gaussian, median};
use photoservo_core::{FrameAverager, ImageF32, ImageU8};
use photoservo_hw::{Camera, CameraError};
use std::time::Instant;

/// Image processing of section III-B.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Processing {
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
}

impl Processing {
    /// Whether the images are used as averaged, unfiltered (their noise then is v(n) per pixel,
    /// independent between pixels, as the servo's noise corrections assume).
    pub fn is_identity(&self) -> bool {
        self.median_window.is_none_or(|k| k <= 1) && self.gaussian_sigma.is_none_or(|s| s <= 0.0)
    }
}

/// Acquisition and processing buffers.
pub struct Processor {
    pub processing: Processing,
    avg: FrameAverager,
    frame: ImageU8,
    a: ImageF32,
    b: ImageF32,
    scratch: Scratch,
}

impl Processor {
    pub fn new(width: usize, height: usize, processing: Processing) -> Self {
        Processor {
            processing,
            avg: FrameAverager::new(width, height),
            frame: ImageU8::new(width, height),
            a: ImageF32::new(width, height),
            b: ImageF32::new(width, height),
            scratch: Scratch::default(),
        }
    }
    /// Grabs `n` frames, averages them and filters the mean; returns the processed image.
    pub fn acquire(&mut self, cam: &mut dyn Camera, n: u32) -> Result<&ImageF32, CameraError> {
        self.grab(cam, n, None)?;
        Ok(self.process_grabbed())
    }
    /// Grabs `n` frames and averages them (the acquisition alone, timed apart by the loop).
    /// With `fresh_after`, frames exposed (in part) before it are refused ([`grab_fresh`]).
    pub fn grab(&mut self, cam: &mut dyn Camera, n: u32, fresh_after: Option<Instant>) -> Result<Grabbed, CameraError> {
        self.grab_frames(cam, n, fresh_after, None)
    }
    /// As [`Self::grab`], and each used frame, filtered as the mean will be, handed to `each`
    /// as it arrives, before the next is grabbed: a triggered camera cannot start the next
    /// exposure before its frame period is out, so the time `each` takes hides in it (the
    /// fine frames' corrections one by one, [`photoservo_core::precision::FrameSpread`]).
    /// `each` returning false ends the acquisition there: the mean is of the frames so far
    /// ([`Self::frames_grabbed`] of them).
    pub fn grab_each(
        &mut self,
        cam: &mut dyn Camera,
        n: u32,
        fresh_after: Option<Instant>,
        each: &mut dyn FnMut(&ImageF32) -> bool,
    ) -> Result<Grabbed, CameraError> {
        self.grab_frames(cam, n, fresh_after, Some(each))
    }
    fn grab_frames(
        &mut self,
        cam: &mut dyn Camera,
        n: u32,
        fresh_after: Option<Instant>,
        mut each: Option<&mut dyn FnMut(&ImageF32) -> bool>,
    ) -> Result<Grabbed, CameraError> {
        self.avg.clear();
        let mut g = Grabbed::default();
        for _ in 0..n.max(1) {
            let exposure = grab_fresh(cam, &mut self.frame, fresh_after, &mut g.stale)?;
            if let Some(e) = exposure {
                g.first.get_or_insert(e.start);
                g.last = Some(e.end);
            }
            self.avg.add(&self.frame);
            if let Some(each) = each.as_mut() {
                // `a` and `b` are free until the mean is taken into them.
                for (d, s) in self.a.data.iter_mut().zip(&self.frame.data) {
                    *d = *s as f32;
                }
                if !each(self.process_in_place()) {
                    break;
                }
            }
        }
        Ok(g)
    }
    /// The frames the last grab averaged.
    pub fn frames_grabbed(&self) -> u32 {
        self.avg.count()
    }
    /// Once the stage is at rest (`settled`: the instant it was seen settled), drops what the
    /// camera exposed before, then grabs and filters `n` fresh frames (captures, calibration).
    pub fn acquire_after(
        &mut self,
        cam: &mut dyn Camera,
        n: u32,
        settled: Instant,
    ) -> Result<(&ImageF32, Grabbed), CameraError> {
        cam.discard_before(settled)?;
        let g = self.grab(cam, n, Some(settled))?;
        Ok((self.process_grabbed(), g))
    }
    /// Filters the mean of the frames [`Self::grab`] took; returns the processed image.
    pub fn process_grabbed(&mut self) -> &ImageF32 {
        self.avg.mean_into(&mut self.a);
        self.process_in_place()
    }
    /// The last processed image.
    pub fn processed(&self) -> &ImageF32 {
        &self.a
    }
    /// Filters an already averaged image (a desired image captured earlier).
    pub fn process(&mut self, mean: &ImageF32) -> &ImageF32 {
        self.a.data.copy_from_slice(&mean.data);
        self.process_in_place()
    }
    fn process_in_place(&mut self) -> &ImageF32 {
        if let Some(w) = self.processing.median_window {
            median(&self.a, w, &mut self.b, &mut self.scratch);
            std::mem::swap(&mut self.a, &mut self.b);
        }
        if let Some(s) = self.processing.gaussian_sigma {
            gaussian(&self.a, s, &mut self.b, &mut self.scratch);
            std::mem::swap(&mut self.a, &mut self.b);
        }
        &self.a
    }
}

/// Stale frames refused in a row before the run fails.
pub const MAX_STALE: u32 = 64;

/// Grabs one frame into `frame`, refusing (and counting in `stale`) any the camera says was
/// exposed before `fresh_after`, up to [`MAX_STALE`] in a row; returns the used frame's
/// exposure when the camera says it.
pub fn grab_fresh(
    cam: &mut dyn Camera,
    frame: &mut ImageU8,
    fresh_after: Option<Instant>,
    stale: &mut u32,
) -> Result<Option<photoservo_hw::Exposure>, CameraError> {
    let mut in_a_row = 0u32;
    loop {
        cam.grab(frame)?;
        let exposure = cam.last_exposure();
        match (fresh_after, exposure) {
            (Some(t), Some(e)) if e.start < t => {
                *stale += 1;
                in_a_row += 1;
                if in_a_row >= MAX_STALE {
                    return Err(CameraError::Other(format!(
                        "{in_a_row} frames in a row were exposed before the stage settled: the camera delivers stale frames"
                    )));
                }
            }
            _ => return Ok(exposure),
        }
    }
}

/// What an acquisition saw: stale frames refused, and when the used frames' exposures began
/// and ended (for cameras that say).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Grabbed {
    pub stale: u32,
    pub first: Option<Instant>,
    pub last: Option<Instant>,
}

impl Grabbed {
    /// The acquisition from `called` to `done` split into the wait for the first used
    /// exposure, the exposures (first start to last end) and the readout after, ms; all
    /// readout when the camera does not say.
    pub(super) fn split(&self, called: Instant, done: Instant) -> (f64, f64, f64) {
        let clamp = |t: Instant| t.clamp(called, done);
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        match (self.first, self.last) {
            (Some(f), Some(l)) => {
                let (f, l) = (clamp(f), clamp(l).max(clamp(f)));
                (ms(called, f), ms(f, l), ms(l, done))
            }
            _ => (0.0, 0.0, ms(called, done)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use photoservo_hw::Exposure;
    use std::time::Duration;

    /// A camera whose frames were all exposed at `at`.
    struct Stamped {
        at: Instant,
        grabs: u32,
    }
    impl Camera for Stamped {
        fn size(&self) -> (usize, usize) {
            (4, 4)
        }
        fn grab(&mut self, _out: &mut ImageU8) -> Result<(), CameraError> {
            self.grabs += 1;
            Ok(())
        }
        fn last_exposure(&self) -> Option<Exposure> {
            Some(Exposure { start: self.at, end: self.at })
        }
    }

    /// A camera that only ever delivers frames from before the settle fails the grab after
    /// MAX_STALE refusals (a run on it fails, naming why), instead of waiting for ever or using
    /// one; a frame from after the settle is used at once.
    #[test]
    fn stale_frames_are_refused_and_a_camera_of_nothing_else_fails() {
        let settled = Instant::now();
        let mut frame = ImageU8::new(4, 4);
        let mut old = Stamped { at: settled - Duration::from_millis(1), grabs: 0 };
        let mut stale = 0;
        let e = grab_fresh(&mut old, &mut frame, Some(settled), &mut stale).unwrap_err();
        assert!(e.to_string().contains("stale frames"), "{e}");
        assert_eq!((old.grabs, stale), (MAX_STALE, MAX_STALE));
        let mut fresh = Stamped { at: settled, grabs: 0 };
        assert!(grab_fresh(&mut fresh, &mut frame, Some(settled), &mut stale).unwrap().is_some());
        assert_eq!(fresh.grabs, 1);
    }

    /// A camera whose k-th frame is grey level 10 k everywhere.
    struct Counting(u8);
    impl Camera for Counting {
        fn size(&self) -> (usize, usize) {
            (4, 4)
        }
        fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
            self.0 += 1;
            out.data.iter_mut().for_each(|v| *v = 10 * self.0);
            Ok(())
        }
    }

    /// `grab_each` hands each frame to its callee as it arrives, before the next is grabbed, and
    /// ends where the callee says: told to stop at the second of four, the camera gave two
    /// frames and the mean is theirs (15); told nothing, all four (25), as `grab` gives.
    #[test]
    fn frames_one_by_one_end_where_the_callee_says() {
        let mut p = Processor::new(4, 4, Processing { median_window: None, gaussian_sigma: None });
        let mut cam = Counting(0);
        let mut seen = Vec::new();
        p.grab_each(&mut cam, 4, None, &mut |f| {
            seen.push(f.data[0]);
            seen.len() < 2
        })
        .unwrap();
        assert_eq!((seen, cam.0, p.frames_grabbed()), (vec![10.0, 20.0], 2, 2));
        assert_eq!(p.process_grabbed().data[0], 15.0);
        let mut cam = Counting(0);
        p.grab_each(&mut cam, 4, None, &mut |_| true).unwrap();
        assert_eq!((cam.0, p.frames_grabbed(), p.process_grabbed().data[0]), (4, 4, 25.0));
        let mut cam = Counting(0);
        p.grab(&mut cam, 4, None).unwrap();
        assert_eq!(p.process_grabbed().data[0], 25.0);
    }

    /// An acquisition's parts add up to it, and a camera that does not say when it exposed has
    /// all of it as readout.
    #[test]
    fn an_acquisition_splits_into_wait_exposure_and_readout() {
        let t0 = Instant::now();
        let ms = |m: u64| t0 + Duration::from_millis(m);
        let g = Grabbed { stale: 0, first: Some(ms(3)), last: Some(ms(13)) };
        let (w, e, r) = g.split(t0, ms(30));
        assert!((w - 3.0).abs() < 1e-9 && (e - 10.0).abs() < 1e-9 && (r - 17.0).abs() < 1e-9, "{w} {e} {r}");
        let (w, e, r) = Grabbed::default().split(t0, ms(30));
        assert_eq!((w, e), (0.0, 0.0));
        assert!((r - 30.0).abs() < 1e-9);
    }
}
