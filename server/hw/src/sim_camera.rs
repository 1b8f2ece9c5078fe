//! The simulated microscope: it renders the specimen where the simulated (or any) stage has
//! put it, then applies the sensor model, in this order:
//! 1. exact render of the specimen plane at the plate's true pose (core's renderer);
//! 2. the optics the servo does not model ([`crate::optics`]: defocus per pixel depth,
//!    distortion, vignetting), when the scene has any;
//!    then an optional uniform optical blur (Gaussian, `blur_sigma_px`);
//! 3. optional lighting drift: I ← g(t) I + o(t), g(t) = 1 + a_g sin(2π t / T),
//!    o(t) = a_o sin(2π t / T), t = frame index / frame rate;
//! 4. additive Gaussian noise of standard deviation `noise_sigma` per pixel and frame;
//! 5. 8-bit quantisation (round, clamp to 0..=255).
//!
//! With `realtime`, frames are exposed and delivered on a real camera's schedule
//! ([`crate::frame_clock`]: exposure, readout, a software trigger or a free-running sensor
//! with its buffer queue): a grab returns when its frame would be in hand, and the frame shows
//! the plate where it truly was during its exposure, from the stage's kept path. A frame exposed
//! while the plate moves is the mean of [`SMEAR_SAMPLES`] renders across the exposure: smeared,
//! or a mix of the poses, as a real one is. Otherwise (headless scenarios) a grab renders the
//! plate where it is and returns as soon as the frame is computed.

use crate::camera::{Camera, CameraError, Exposure};
use crate::frame_clock::{FrameClock, FrameTiming, Planned};
use crate::optics::{Optics, OpticsPipeline};
use crate::relief::Relief;
use crate::rng::Rng;
use photoservo_core::filters::{Scratch, gaussian};
use photoservo_core::render::{Texture, render};
use photoservo_core::servo::Geometry;
use photoservo_core::{ImageF32, ImageU8, Pose};
use std::sync::Arc;
use std::time::Instant;

/// Global lighting drift (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drift {
    pub gain_amplitude: f64,
    pub offset_amplitude: f64,
    pub period_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    pub noise_sigma: f64,
    pub blur_sigma_px: f64,
    pub drift: Option<Drift>,
    pub fps: f64,
    pub realtime: bool,
    /// Exposure, readout and trigger, when `realtime`.
    pub timing: FrameTiming,
}

impl SensorModel {
    /// A noiseless, unblurred sensor without drift, at 30 fps and unpaced: the exact render
    /// quantised (what the truth-model tests compare against).
    pub const CLEAN: SensorModel = SensorModel {
        noise_sigma: 0.0,
        blur_sigma_px: 0.0,
        drift: None,
        fps: 30.0,
        realtime: false,
        timing: FrameTiming::DEFAULT,
    };
}

/// Renders averaged across an exposure during which the plate moves.
pub const SMEAR_SAMPLES: usize = 8;

/// What the simulated microscope looks at: the true geometry and the specimen.
#[derive(Clone, Debug)]
pub struct SimScene {
    pub truth: Geometry,
    pub texture: Texture,
    /// Grey level of the plate around the specimen.
    pub background: f32,
    pub optics: Optics,
    /// The specimen's relief; None for a plane.
    pub relief: Option<Relief>,
}

/// Where the plate truly is: a simulated stage's handle, or a pose read back from a real
/// controller (for closed loops through a driver and an emulator).
pub trait PoseSource: Send {
    fn true_pose(&mut self) -> Result<Pose, CameraError>;
    /// Where the plate was at `t`; a source that keeps no path says where it is now.
    fn true_pose_at(&mut self, t: Instant) -> Result<Pose, CameraError> {
        let _ = t;
        self.true_pose()
    }
}

impl PoseSource for crate::sim_stage::SimStageHandle {
    fn true_pose(&mut self) -> Result<Pose, CameraError> {
        Ok(crate::sim_stage::SimStageHandle::true_pose(self))
    }
    fn true_pose_at(&mut self, t: Instant) -> Result<Pose, CameraError> {
        Ok(crate::sim_stage::SimStageHandle::true_pose_at(self, t))
    }
}

/// An extra per-frame disturbance applied after the drift and before the noise (used by
/// scenarios for dust and glints).
pub trait FrameEffect: Send {
    fn apply(&mut self, frame_index: u64, image: &mut ImageF32);
}

pub struct SimCamera {
    scene: Arc<SimScene>,
    sensor: SensorModel,
    source: Box<dyn PoseSource>,
    effect: Option<Box<dyn FrameEffect>>,
    rng: Rng,
    img: ImageF32,
    tmp: ImageF32,
    noise: Vec<f32>,
    scratch: Scratch,
    /// The optics and the ideal render they take (with its margin), when not ideal.
    optics: Option<(OpticsPipeline, ImageF32)>,
    /// The per-pixel depth of a relief render (the render target's size).
    depth: ImageF32,
    /// The smeared frame's sum of renders.
    sum: ImageF32,
    frame: u64,
    clock: FrameClock,
    last: Option<Exposure>,
}

impl SimCamera {
    pub fn new(scene: Arc<SimScene>, sensor: SensorModel, source: Box<dyn PoseSource>, seed: u64) -> Self {
        let (w, h) = (scene.truth.camera.width, scene.truth.camera.height);
        let optics = (!scene.optics.is_ideal()).then(|| {
            let p = OpticsPipeline::new(scene.optics, scene.truth.camera);
            let (rw, rh) = (p.render_camera().width, p.render_camera().height);
            (p, ImageF32::new(rw, rh))
        });
        let (dw, dh) = match (&optics, scene.relief) {
            (_, None) => (0, 0),
            (Some((p, _)), Some(_)) => (p.render_camera().width, p.render_camera().height),
            (None, Some(_)) => (w, h),
        };
        SimCamera {
            optics,
            depth: ImageF32::new(dw, dh),
            scene,
            sensor,
            source,
            effect: None,
            rng: Rng::new(seed),
            img: ImageF32::new(w, h),
            tmp: ImageF32::new(w, h),
            noise: vec![0.0; w * h],
            scratch: Scratch::default(),
            sum: ImageF32::new(w, h),
            frame: 0,
            clock: FrameClock::new(sensor.timing, sensor.fps),
            last: None,
        }
    }
    pub fn with_effect(mut self, effect: Box<dyn FrameEffect>) -> Self {
        self.effect = Some(effect);
        self
    }
    /// Sets (or clears) the per-frame disturbance from now on.
    pub fn set_effect(&mut self, effect: Option<Box<dyn FrameEffect>>) {
        self.effect = effect;
    }
    pub fn sensor(&self) -> &SensorModel {
        &self.sensor
    }
    pub fn scene(&self) -> &SimScene {
        &self.scene
    }
    /// Frames grabbed so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    /// Renders the noise-free, unquantised image at pose `q`, through the optics (for tests
    /// and ground truth).
    pub fn render_clean(&mut self, q: &Pose, out: &mut ImageF32) {
        let s = &self.scene;
        let c_from_o = s.truth.camera_from_specimen(q);
        let depth = &mut self.depth;
        let draw = |cam: &photoservo_core::CameraModel, target: &mut ImageF32, depth: &mut ImageF32| match &s.relief {
            Some(r) => crate::relief::render(cam, &c_from_o, &s.texture, s.background, r, target, depth),
            None => render(cam, &c_from_o, &s.texture, s.background, target),
        };
        match self.optics.as_mut() {
            Some((p, big)) => {
                draw(p.render_camera(), big, depth);
                let d = s.relief.is_some().then_some(&*depth);
                p.apply(&c_from_o, big, d, out);
            }
            None => draw(&s.truth.camera, out, depth),
        }
    }
}

impl SimCamera {
    /// Renders into `self.img` the plate as it was during `planned`'s exposure: one render
    /// when it stood still, else the mean of [`SMEAR_SAMPLES`] renders at evenly spaced
    /// instants across it.
    fn expose(&mut self, planned: &Planned) -> Result<(), CameraError> {
        let Exposure { start, end } = planned.exposure;
        let span = end.saturating_duration_since(start);
        // An instant's exposure (unpaced) takes one sample.
        let n = if span.is_zero() { 1 } else { SMEAR_SAMPLES };
        let mut poses = [Pose::ZERO; SMEAR_SAMPLES];
        for (j, q) in poses[..n].iter_mut().enumerate() {
            *q = self.source.true_pose_at(start + span.mul_f64((j as f64 + 0.5) / n as f64))?;
        }
        let poses = &poses[..n];
        let mut img = std::mem::replace(&mut self.img, ImageF32::new(0, 0));
        if poses.iter().all(|q| *q == poses[0]) {
            self.render_clean(&poses[0], &mut img);
        } else {
            let mut sum = std::mem::replace(&mut self.sum, ImageF32::new(0, 0));
            sum.data.fill(0.0);
            for q in poses {
                self.render_clean(q, &mut img);
                sum.data.iter_mut().zip(&img.data).for_each(|(s, &p)| *s += p);
            }
            let k = 1.0 / n as f32;
            img.data.iter_mut().zip(&sum.data).for_each(|(p, &s)| *p = s * k);
            self.sum = sum;
        }
        self.img = img;
        Ok(())
    }
}

impl Camera for SimCamera {
    fn size(&self) -> (usize, usize) {
        (self.img.width, self.img.height)
    }

    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        crate::camera::check_size(self.img.width, self.img.height, out)?;
        if self.sensor.realtime && self.sensor.fps > 0.0 {
            let planned = self.clock.next(Instant::now());
            let now = Instant::now();
            if planned.delivered > now {
                std::thread::sleep(planned.delivered - now);
            }
            self.expose(&planned)?;
            self.last = Some(planned.exposure);
        } else {
            // Unpaced: an instant's exposure, now.
            let now = Instant::now();
            let exposure = Exposure { start: now, end: now };
            self.expose(&Planned { exposure, delivered: now })?;
            self.last = Some(exposure);
        }
        if self.sensor.blur_sigma_px > 0.0 {
            gaussian(&self.img, self.sensor.blur_sigma_px, &mut self.tmp, &mut self.scratch);
            std::mem::swap(&mut self.img, &mut self.tmp);
        }
        if let Some(d) = self.sensor.drift {
            let t = self.frame as f64 / self.sensor.fps.max(1e-9);
            let ph = (2.0 * std::f64::consts::PI * t / d.period_s).sin();
            let (g, o) = ((1.0 + d.gain_amplitude * ph) as f32, (d.offset_amplitude * ph) as f32);
            self.img.data.iter_mut().for_each(|p| *p = g * *p + o);
        }
        if let Some(e) = self.effect.as_mut() {
            e.apply(self.frame, &mut self.img);
        }
        if self.sensor.noise_sigma > 0.0 {
            self.rng.fill_gaussian(self.sensor.noise_sigma as f32, &mut self.noise);
            for ((o, &p), &n) in out.data.iter_mut().zip(&self.img.data).zip(&self.noise) {
                *o = photoservo_core::image::quantize(p + n);
            }
        } else {
            self.img.to_u8_into(out);
        }
        self.frame += 1;
        Ok(())
    }

    fn last_exposure(&self) -> Option<Exposure> {
        self.last
    }

    fn discard_before(&mut self, t: Instant) -> Result<(), CameraError> {
        self.clock.discard_before(t);
        Ok(())
    }
}

/// Dust and glints: random blobs (discs of 2 to 12 pixels radius, dark specks or saturated
/// glints) fixed in the image, covering `fraction` of the pixels.
pub struct Dust {
    /// Grey level per pixel, or a negative value where the image is clean.
    overlay: Vec<f32>,
    width: usize,
}

impl Dust {
    pub fn new(width: usize, height: usize, fraction: f64, seed: u64) -> Self {
        let mut rng = Rng::new(seed ^ 0xD057);
        let mut overlay = vec![-1f32; width * height];
        let target = (fraction.clamp(0.0, 0.9) * (width * height) as f64) as usize;
        let mut covered = 0usize;
        while covered < target {
            let (cx, cy) = (rng.range(0.0, width as f64), rng.range(0.0, height as f64));
            let r = rng.range(2.0, 12.0);
            let level = if rng.uniform() < 0.7 { rng.range(5.0, 50.0) } else { rng.range(235.0, 255.0) } as f32;
            crate::raster::disc(cx, cy, r, width, height, |i| {
                if overlay[i] < 0.0 {
                    covered += 1;
                }
                overlay[i] = level;
            });
        }
        Dust { overlay, width }
    }

    /// The fraction of pixels covered.
    pub fn coverage(&self) -> f64 {
        self.overlay.iter().filter(|&&v| v >= 0.0).count() as f64 / self.overlay.len().max(1) as f64
    }
}

impl FrameEffect for Dust {
    fn apply(&mut self, _frame_index: u64, image: &mut ImageF32) {
        debug_assert_eq!(image.width, self.width);
        for (p, &o) in image.data.iter_mut().zip(&self.overlay) {
            if o >= 0.0 {
                *p = o;
            }
        }
    }
}
