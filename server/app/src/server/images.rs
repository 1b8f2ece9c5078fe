//! Images for the API and the stream, encoded off the servo loop.
//!
//! The control thread [`ImageSlot::offer`]s its latest processed image (and the desired one) at
//! most `image_rate_hz` times a second; the copy goes into buffers allocated once, and only when
//! the encoder has taken the previous one, so the loop never waits. The encoder thread turns them
//! into PNGs once per frame and publishes an [`EncodedFrames`] that every WebSocket client and
//! `GET /api/images/{current,error}.png` share.
//!
//! The error image is signed: grey 128 is zero, 0 and 255 are ∓`error_scale` grey levels; the
//! scale is held per run and desired image ([`ErrorScale`]), so that frames compare.
//!
//! Binary WebSocket frames carry one image each, after the header defined in
//! [`super::protocol::image_frame`].

use super::protocol::image_frame::{ImageFrame, ImageKind};
use photoservo_core::ImageF32;
use std::sync::{Arc, Condvar, Mutex};
use tokio::sync::watch;

/// One published frame: the current image and, when a desired image exists, the error.
#[derive(Debug)]
pub struct EncodedFrames {
    pub seq: u32,
    pub run_id: u32,
    pub iteration: u32,
    pub current: Arc<Vec<u8>>,
    pub error: Option<Arc<Vec<u8>>>,
    pub error_scale: f32,
    /// The WebSocket frames of both, built once and shared by every client (a clone is a
    /// reference count).
    pub current_ws: axum::body::Bytes,
    pub error_ws: Option<axum::body::Bytes>,
}

/// The binary WebSocket frame for one image ([`ImageFrame`] before its PNG).
pub fn ws_frame(kind: ImageKind, seq: u32, run_id: u32, iteration: u32, scale: f32, png: &[u8]) -> Vec<u8> {
    ImageFrame { kind, seq, run_id, iteration, scale }.write(png)
}

struct Inner {
    cur: ImageF32,
    des: ImageF32,
    has_des: bool,
    fresh: bool,
    run_id: u32,
    iteration: u32,
    closed: bool,
}

pub struct ImageSlot {
    inner: Mutex<Inner>,
    cv: Condvar,
    latest: watch::Sender<Option<Arc<EncodedFrames>>>,
    desired_png: Mutex<Option<Arc<Vec<u8>>>>,
    /// Counts the desired images set: a new one restarts the error image's held scale.
    desired_generation: std::sync::atomic::AtomicU64,
    noise_png: Mutex<Option<Arc<Vec<u8>>>>,
}

impl ImageSlot {
    pub fn new(width: usize, height: usize) -> Arc<Self> {
        let (latest, _) = watch::channel(None);
        Arc::new(ImageSlot {
            inner: Mutex::new(Inner {
                cur: ImageF32::new(width, height),
                des: ImageF32::new(width, height),
                has_des: false,
                fresh: false,
                run_id: 0,
                iteration: 0,
                closed: false,
            }),
            cv: Condvar::new(),
            latest,
            desired_png: Mutex::new(None),
            desired_generation: Default::default(),
            noise_png: Mutex::new(None),
        })
    }

    /// Hands the latest image to the encoder if it is idle; never blocks the caller.
    pub fn offer(&self, cur: &ImageF32, des: Option<&ImageF32>, run_id: i64, iteration: usize) {
        let Ok(mut g) = self.inner.try_lock() else {
            return;
        };
        if g.fresh || !g.cur.same_size(cur) {
            return;
        }
        g.cur.data.copy_from_slice(&cur.data);
        match des {
            Some(d) if d.same_size(&g.des) => {
                g.des.data.copy_from_slice(&d.data);
                g.has_des = true;
            }
            _ => g.has_des = false,
        }
        g.run_id = run_id.max(0) as u32;
        g.iteration = iteration as u32;
        g.fresh = true;
        drop(g);
        self.cv.notify_one();
    }

    pub fn set_desired(&self, des: &ImageF32) {
        *lock(&self.desired_png) = Some(Arc::new(encode_f32(des)));
        self.desired_generation.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    pub fn set_noise_map(&self, png: Vec<u8>) {
        *lock(&self.noise_png) = Some(Arc::new(png));
    }
    pub fn desired_png(&self) -> Option<Arc<Vec<u8>>> {
        lock(&self.desired_png).clone()
    }
    pub fn noise_png(&self) -> Option<Arc<Vec<u8>>> {
        lock(&self.noise_png).clone()
    }
    pub fn subscribe(&self) -> watch::Receiver<Option<Arc<EncodedFrames>>> {
        self.latest.subscribe()
    }
    pub fn latest(&self) -> Option<Arc<EncodedFrames>> {
        self.latest.borrow().clone()
    }
    pub fn close(&self) {
        lock(&self.inner).closed = true;
        self.cv.notify_all();
    }

    /// The encoder thread's loop.
    pub fn run_encoder(self: Arc<Self>) {
        let (w, h) = {
            let g = lock(&self.inner);
            (g.cur.width, g.cur.height)
        };
        let mut cur = ImageF32::new(w, h);
        let mut des = ImageF32::new(w, h);
        let mut seq = 0u32;
        let mut held = ErrorScale::default();
        loop {
            let (has_des, run_id, iteration) = {
                let mut g = lock(&self.inner);
                while !g.fresh && !g.closed {
                    g = self.cv.wait(g).unwrap_or_else(|p| p.into_inner());
                }
                if g.closed {
                    return;
                }
                std::mem::swap(&mut g.cur, &mut cur);
                std::mem::swap(&mut g.des, &mut des);
                g.fresh = false;
                (g.has_des, g.run_id, g.iteration)
            };
            seq = seq.wrapping_add(1);
            // A frame the encoder cannot draw is skipped (and said), never the end of the live
            // view: the next frame is encoded as usual.
            let generation = self.desired_generation.load(std::sync::atomic::Ordering::Relaxed);
            let encoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let current = Arc::new(encode_f32(&cur));
                if has_des {
                    let scale = held.update((run_id, generation), &cur, &des);
                    (current, Some(Arc::new(encode_error(&cur, &des, scale))), scale)
                } else {
                    (current, None, 0.0)
                }
            }));
            let Ok((current, error, error_scale)) = encoded else {
                eprintln!(
                    "photoservo: the live image of run {run_id}, iteration {iteration} could not be encoded; skipped"
                );
                continue;
            };
            let current_ws = ws_frame(ImageKind::Current, seq, run_id, iteration, 0.0, &current).into();
            let error_ws =
                error.as_ref().map(|e| ws_frame(ImageKind::Error, seq, run_id, iteration, error_scale, e).into());
            self.latest.send_replace(Some(Arc::new(EncodedFrames {
                seq,
                run_id,
                iteration,
                current,
                error,
                error_scale,
                current_ws,
                error_ws,
            })));
        }
    }
}

/// The lock, whatever panicked while it was held: every field it guards is whole at every
/// point a panic can happen (buffers copied or swapped, flags set), so a later image request is
/// served instead of panicking too.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// PNG of an 8-bit grey buffer (fast compression: this runs up to 20 times a second).
pub fn encode_gray(width: usize, height: usize, data: &[u8]) -> Vec<u8> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    // Into memory, it fails only on a buffer that is not width × height: none (said, so that a
    // bug shows), never a panic in a server path.
    if let Err(e) = enc.write_image(data, width as u32, height as u32, image::ExtendedColorType::L8) {
        eprintln!("photoservo: a {width}x{height} PNG could not be encoded: {e}");
        return Vec::new();
    }
    out
}

pub fn encode_f32(img: &ImageF32) -> Vec<u8> {
    let data: Vec<u8> = img.data.iter().map(|&v| photoservo_core::image::quantize(v)).collect();
    encode_gray(img.width, img.height, &data)
}

/// The signed error I - I* as grey 128 ± 127 · e / scale, scale = the 99th percentile of |e|
/// (at least 1 grey level). Returns the PNG and the scale.
pub fn encode_error(cur: &ImageF32, des: &ImageF32, scale: f32) -> Vec<u8> {
    let data: Vec<u8> = cur
        .data
        .iter()
        .zip(&des.data)
        .map(|(a, b)| photoservo_core::image::quantize(128.0 + 127.0 * (a - b) / scale))
        .collect();
    encode_gray(cur.width, cur.height, &data)
}

/// The error image's ± full scale, held so that frames compare: within one reference (a run,
/// or the desired image between runs) it only grows, to the 99th percentile of |I − I*| rounded
/// up to 1, 2 or 5 × 10^k grey levels (at least 1). A converged image then looks as quiet as it
/// is beside the start, instead of re-normalised to look as loud (±120 → ±2 → ±3).
#[derive(Debug, Default)]
pub struct ErrorScale {
    key: Option<(u32, u64)>,
    held: f32,
    mags: Vec<f32>,
}

impl ErrorScale {
    /// The scale for this frame; `key` is (run id, desired image generation): a new run or a
    /// new desired image starts the hold again.
    pub fn update(&mut self, key: (u32, u64), cur: &ImageF32, des: &ImageF32) -> f32 {
        if self.key != Some(key) {
            self.key = Some(key);
            self.held = 0.0;
        }
        self.mags.clear();
        self.mags.extend(cur.data.iter().zip(&des.data).map(|(a, b)| (a - b).abs()));
        let p99 = match self.mags.len() {
            0 => 0.0,
            n => *self.mags.select_nth_unstable_by(((n as f64 * 0.99) as usize).min(n - 1), |a, b| a.total_cmp(b)).1,
        };
        self.held = self.held.max(nice_ceil(p99.max(1.0)));
        self.held
    }
}

/// The least of 1, 2, 5 × 10^k at or above `v` (> 0).
fn nice_ceil(v: f32) -> f32 {
    let mag = 10f32.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * mag).find(|&s| s >= v * (1.0 - 1e-6)).unwrap_or(10.0 * mag)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(err: f32) -> (ImageF32, ImageF32) {
        let des = ImageF32::new(10, 10);
        let mut cur = ImageF32::new(10, 10);
        cur.data.iter_mut().for_each(|v| *v = err);
        (cur, des)
    }

    /// The scale is a 1-2-5 step at or above the 99th percentile, only grows within a run and
    /// desired image (a converged image is drawn on the start's scale), and starts again with a
    /// new run or a new desired image.
    #[test]
    fn the_error_scale_is_held_per_run_and_reference() {
        let mut s = ErrorScale::default();
        let (far, des) = pair(83.0);
        let (near, _) = pair(1.5);
        assert_eq!(s.update((1, 0), &far, &des), 100.0);
        assert_eq!(s.update((1, 0), &near, &des), 100.0, "held while converging");
        assert_eq!(s.update((2, 0), &near, &des), 2.0, "a new run starts again");
        assert_eq!(s.update((2, 1), &pair(0.2).0, &des), 1.0, "at least one grey level");
        assert_eq!(s.update((2, 1), &pair(5.0).0, &des), 5.0, "exactly a step stays on it");
        let [lo, hi] = [super::nice_ceil(0.011), super::nice_ceil(2.01)];
        assert!((lo - 0.02).abs() < 1e-7 && hi == 5.0, "{lo} {hi}");
    }

    /// The encoded grey reads back as the error through the documented map (128 + 127 e / s).
    #[test]
    fn the_error_image_encodes_the_documented_map() {
        let (cur, des) = pair(-20.0);
        let png = encode_error(&cur, &des, 50.0);
        let img = image::load_from_memory(&png).unwrap().to_luma8();
        assert_eq!(img.get_pixel(3, 3).0[0], (128.0f32 - 127.0 * 0.4).round() as u8);
    }
}
