//! Images for the API and the stream, encoded off the servo loop.
//!
//! The control thread [`ImageSlot::offer`]s its latest processed image (and the desired one) at
//! most `image_rate_hz` times a second; the copy goes into buffers allocated once, and only when
//! the encoder has taken the previous one, so the loop never waits. The encoder thread turns them
//! into PNGs once per frame and publishes an [`EncodedFrames`] that every WebSocket client and
//! `GET /api/images/{current,error}.png` share.
//!
//! The error image is signed: grey 128 is zero, 0 and 255 are ∓`error_scale` grey levels.
//!
//! Binary WebSocket frames carry one image each, after a 24-byte little-endian header:
//! `"PSIM"` | kind u8 (1 current, 2 error, 3 desired) | format u8 (1 PNG) | 2 reserved bytes |
//! sequence u32 | run id u32 (0: none) | iteration u32 | scale f32 (the error's ± full scale in
//! grey levels; 0 otherwise) | PNG bytes.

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

pub const KIND_CURRENT: u8 = 1;
pub const KIND_ERROR: u8 = 2;
pub const KIND_DESIRED: u8 = 3;

/// The binary WebSocket frame for one image (see the module doc).
pub fn ws_frame(kind: u8, seq: u32, run_id: u32, iteration: u32, scale: f32, png: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(24 + png.len());
    v.extend_from_slice(b"PSIM");
    v.extend_from_slice(&[kind, 1, 0, 0]);
    v.extend_from_slice(&seq.to_le_bytes());
    v.extend_from_slice(&run_id.to_le_bytes());
    v.extend_from_slice(&iteration.to_le_bytes());
    v.extend_from_slice(&scale.to_le_bytes());
    v.extend_from_slice(png);
    v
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
        *self.desired_png.lock().expect("image lock") = Some(Arc::new(encode_f32(des)));
    }
    pub fn set_noise_map(&self, png: Vec<u8>) {
        *self.noise_png.lock().expect("image lock") = Some(Arc::new(png));
    }
    pub fn desired_png(&self) -> Option<Arc<Vec<u8>>> {
        self.desired_png.lock().expect("image lock").clone()
    }
    pub fn noise_png(&self) -> Option<Arc<Vec<u8>>> {
        self.noise_png.lock().expect("image lock").clone()
    }
    pub fn subscribe(&self) -> watch::Receiver<Option<Arc<EncodedFrames>>> {
        self.latest.subscribe()
    }
    pub fn latest(&self) -> Option<Arc<EncodedFrames>> {
        self.latest.borrow().clone()
    }
    pub fn close(&self) {
        self.inner.lock().expect("image lock").closed = true;
        self.cv.notify_all();
    }

    /// The encoder thread's loop.
    pub fn run_encoder(self: Arc<Self>) {
        let (w, h) = {
            let g = self.inner.lock().expect("image lock");
            (g.cur.width, g.cur.height)
        };
        let mut cur = ImageF32::new(w, h);
        let mut des = ImageF32::new(w, h);
        let mut seq = 0u32;
        loop {
            let (has_des, run_id, iteration) = {
                let mut g = self.inner.lock().expect("image lock");
                while !g.fresh && !g.closed {
                    g = self.cv.wait(g).expect("image lock");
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
            let current = Arc::new(encode_f32(&cur));
            let (error, error_scale) = if has_des {
                let (png, scale) = encode_error(&cur, &des);
                (Some(Arc::new(png)), scale)
            } else {
                (None, 0.0)
            };
            let current_ws = ws_frame(KIND_CURRENT, seq, run_id, iteration, 0.0, &current).into();
            let error_ws = error.as_ref().map(|e| ws_frame(KIND_ERROR, seq, run_id, iteration, error_scale, e).into());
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

/// PNG of an 8-bit grey buffer (fast compression: this runs up to 20 times a second).
pub fn encode_gray(width: usize, height: usize, data: &[u8]) -> Vec<u8> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    enc.write_image(data, width as u32, height as u32, image::ExtendedColorType::L8).expect("PNG into memory");
    out
}

pub fn encode_f32(img: &ImageF32) -> Vec<u8> {
    let data: Vec<u8> = img.data.iter().map(|&v| photoservo_core::image::quantize(v)).collect();
    encode_gray(img.width, img.height, &data)
}

/// The signed error I - I* as grey 128 ± 127 · e / scale, scale = the 99th percentile of |e|
/// (at least 1 grey level). Returns the PNG and the scale.
pub fn encode_error(cur: &ImageF32, des: &ImageF32) -> (Vec<u8>, f32) {
    let mut mags: Vec<f32> = cur.data.iter().zip(&des.data).map(|(a, b)| (a - b).abs()).collect();
    let k = (mags.len() as f64 * 0.99) as usize;
    let scale = if mags.is_empty() {
        1.0
    } else {
        let k = k.min(mags.len() - 1);
        *mags.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
    }
    .max(1.0);
    let data: Vec<u8> = cur
        .data
        .iter()
        .zip(&des.data)
        .map(|(a, b)| photoservo_core::image::quantize(128.0 + 127.0 * (a - b) / scale))
        .collect();
    (encode_gray(cur.width, cur.height, &data), scale)
}
