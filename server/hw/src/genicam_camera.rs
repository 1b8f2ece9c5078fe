//! A GenICam camera (GigE Vision or USB3 Vision: Basler, FLIR, IDS, Allied Vision, …) through
//! Aravis, behind the cargo feature `genicam` (bindings to Debian's libaravis 0.8).
//!
//! - Open: the device by its Aravis id (the first camera found when none is given); an id
//!   starting with `Fake` enables Aravis's own fake camera interface first (a GenICam camera
//!   implemented by Aravis from its own XML, with a test pattern). Then, when configured:
//!   binning, region of interest (sensor pixels), exposure (µs, automatic exposure off) and gain
//!   (dB, automatic gain off); continuous acquisition into four buffers of the payload's size.
//! - Grab: the next complete buffer within the timeout, converted to grey levels by
//!   [`crate::pixel`] (Mono8, Mono10/12/16, Bayer 8-bit, RGB8/BGR8) into the caller's image; the
//!   buffer goes back to the stream. Its camera timestamp is kept ([`Camera::timestamp_ns`]).
//!   Incomplete buffers (missing packets, …) are given back and waited past, within the same
//!   timeout; none complete in time is [`CameraError::Timeout`].
//! - When it was exposed ([`Camera::last_exposure`]) and no stale frame
//!   ([`Camera::discard_before`]):
//!   - `trigger = Software` (GenICam's `TriggerMode On`, `TriggerSource Software`): a grab
//!     first gives back any buffer already queued, then sends `TriggerSoftware` and takes the
//!     frame it starts. The exposure begins after the trigger, so no frame predates its grab;
//!     it is reported as from the trigger to the trigger plus the exposure time.
//!   - free-running (the camera's own acquisition): a buffer's host arrival time (Aravis's
//!     system timestamp, the wall clock) less the exposure time and a frame period bounds its
//!     exposure's start from below; after `discard_before(t)`, buffers whose bound is before t
//!     are given back and waited past (within the timeout). A buffer without a system
//!     timestamp says nothing, and is used.
//! - A device that is gone (unplugged, powered off): its grab fails with
//!   [`CameraError::Disconnected`], the device is dropped, and the next grab opens it again; a
//!   camera back on the bus is back without a restart, as long as its frame size is the same.

use crate::camera::{Camera, CameraError, Exposure};
use crate::pixel::{PixelFormat, to_grey};
use aravis::prelude::*;
use aravis::{AcquisitionMode, Auto, Buffer, BufferStatus, Stream};
use photoservo_core::ImageU8;
use std::time::{Duration, Instant, SystemTime};

/// How the camera's exposures start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GenicamTrigger {
    /// The camera's own continuous acquisition.
    #[default]
    FreeRunning,
    /// Each grab triggers its exposure (`TriggerSoftware`).
    Software,
}

/// What the configuration sets (absent: the camera's own).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GenicamSettings {
    /// An Aravis device id; the first camera found when absent.
    pub device: Option<String>,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f64>,
    /// x, y, width, height in sensor pixels.
    pub roi: Option<[u32; 4]>,
    pub binning: Option<u32>,
    pub trigger: GenicamTrigger,
    /// A grab with no complete frame in this time fails.
    pub timeout: Duration,
}

struct Live {
    camera: aravis::Camera,
    stream: Stream,
    /// The exposure time and the frame period the camera reports (zero when it does not).
    exposure: Duration,
    period: Duration,
}

pub struct GenicamCamera {
    settings: GenicamSettings,
    live: Option<Live>,
    width: usize,
    height: usize,
    format: PixelFormat,
    timestamp_ns: Option<u64>,
    last: Option<Exposure>,
    not_before: Option<Instant>,
    /// Vendor and model, as the camera says.
    pub name: String,
}

fn gone(what: &str, e: glib::Error) -> CameraError {
    CameraError::Disconnected(format!("{what}: {e}"))
}

use aravis::glib;

/// Enables Aravis's fake camera interface (idempotent).
fn enable_fake() {
    // SAFETY: a C string literal; Aravis copies what it needs.
    unsafe { aravis_sys::arv_enable_interface(c"Fake".as_ptr()) };
}

/// Opens and configures the device; returns it streaming, with its frame size and format.
fn open(s: &GenicamSettings) -> Result<(Live, usize, usize, PixelFormat, String), CameraError> {
    if s.device.as_deref().is_some_and(|d| d.starts_with("Fake")) {
        enable_fake();
    }
    let id = s.device.as_deref().unwrap_or("the first camera");
    let camera = aravis::Camera::new(s.device.as_deref()).map_err(|e| gone(id, e))?;
    let cfg = |what: &str, e: glib::Error| CameraError::Other(format!("{id}: {what}: {e}"));
    if let Some(b) = s.binning {
        camera.set_binning(b as i32, b as i32).map_err(|e| cfg("binning", e))?;
    }
    if let Some([x, y, w, h]) = s.roi {
        camera.set_region(x as i32, y as i32, w as i32, h as i32).map_err(|e| cfg("region of interest", e))?;
    }
    if let Some(t) = s.exposure_us {
        if camera.is_exposure_auto_available().unwrap_or(false) {
            camera.set_exposure_time_auto(Auto::Off).map_err(|e| cfg("automatic exposure off", e))?;
        }
        camera.set_exposure_time(t).map_err(|e| cfg("exposure", e))?;
    }
    if let Some(g) = s.gain_db {
        if camera.is_gain_auto_available().unwrap_or(false) {
            camera.set_gain_auto(Auto::Off).map_err(|e| cfg("automatic gain off", e))?;
        }
        camera.set_gain(g).map_err(|e| cfg("gain", e))?;
    }
    let raw = camera.pixel_format().map_err(|e| cfg("pixel format", e))?.raw();
    let format = PixelFormat::from_pfnc(raw).ok_or_else(|| {
        let name = camera.pixel_format_as_string().map(|s| s.to_string()).unwrap_or_default();
        CameraError::Other(format!(
            "{id}: pixel format {name} ({raw:#010x}) is not handled: set Mono8, Mono10, Mono12, Mono16, a Bayer 8-bit format, RGB8 or BGR8 on the camera"
        ))
    })?;
    let (_, _, w, h) = camera.region().map_err(|e| cfg("region", e))?;
    camera.set_acquisition_mode(AcquisitionMode::Continuous).map_err(|e| cfg("acquisition mode", e))?;
    if s.trigger == GenicamTrigger::Software {
        camera.set_trigger("Software").map_err(|e| cfg("software trigger", e))?;
    }
    let seconds = |v: f64| if v.is_finite() && v > 0.0 { Duration::from_secs_f64(v) } else { Duration::ZERO };
    let exposure = seconds(camera.exposure_time().unwrap_or(0.0) * 1e-6);
    let period = seconds(1.0 / camera.frame_rate().unwrap_or(0.0));
    let payload = camera.payload().map_err(|e| cfg("payload", e))? as usize;
    let stream = camera.create_stream().map_err(|e| gone("stream", e))?;
    for _ in 0..4 {
        stream.push_buffer(Buffer::new_allocate(payload));
    }
    camera.start_acquisition().map_err(|e| gone("start acquisition", e))?;
    let name = format!(
        "{} {}",
        camera.vendor_name().map(|s| s.to_string()).unwrap_or_default(),
        camera.model_name().map(|s| s.to_string()).unwrap_or_default()
    );
    Ok((Live { camera, stream, exposure, period }, w.max(0) as usize, h.max(0) as usize, format, name))
}

impl GenicamCamera {
    pub fn open(settings: GenicamSettings) -> Result<Self, CameraError> {
        let (live, width, height, format, name) = open(&settings)?;
        Ok(GenicamCamera {
            settings,
            live: Some(live),
            width,
            height,
            format,
            timestamp_ns: None,
            last: None,
            not_before: None,
            name,
        })
    }

    /// What the camera reports now: exposure (µs), gain (dB) and region (x, y, width, height).
    pub fn readback(&mut self) -> Result<(f64, f64, [i32; 4]), CameraError> {
        let live = self.live()?;
        let e = |what: &str, e: glib::Error| CameraError::Other(format!("{what}: {e}"));
        let x = live.camera.exposure_time().map_err(|er| e("exposure", er))?;
        let g = live.camera.gain().map_err(|er| e("gain", er))?;
        let (rx, ry, rw, rh) = live.camera.region().map_err(|er| e("region", er))?;
        Ok((x, g, [rx, ry, rw, rh]))
    }

    /// The pixel format the camera streams.
    pub fn format(&self) -> PixelFormat {
        self.format
    }

    /// Drops the device and its stream, as a cable pull does to the driver: the next grab
    /// opens the device again.
    pub fn drop_device(&mut self) {
        if let Some(l) = self.live.take() {
            let _ = l.camera.stop_acquisition();
        }
    }

    /// The device, opened again when it was dropped; the frame size must not have changed.
    fn live(&mut self) -> Result<&Live, CameraError> {
        if self.live.is_none() {
            let (live, w, h, format, _) = open(&self.settings)?;
            if (w, h) != (self.width, self.height) {
                let _ = live.camera.stop_acquisition();
                return Err(CameraError::Size { width: self.width, height: self.height, got_width: w, got_height: h });
            }
            self.format = format;
            self.live = Some(live);
        }
        Ok(self.live.as_ref().expect("opened above"))
    }
}

impl Camera for GenicamCamera {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        crate::camera::check_size(self.width, self.height, out)?;
        let timeout = self.settings.timeout;
        let deadline = Instant::now() + timeout;
        let (w, h, format) = (self.width, self.height, self.format);
        let (trigger, not_before) = (self.settings.trigger, self.not_before);
        let r = (|| {
            let live = self.live()?;
            let mut triggered = None;
            if trigger == GenicamTrigger::Software {
                // Whatever is queued was exposed before this grab.
                while let Some(b) = live.stream.try_pop_buffer() {
                    live.stream.push_buffer(b);
                }
                let t = Instant::now();
                live.camera.software_trigger().map_err(|e| gone("software trigger", e))?;
                triggered = Some(Exposure { start: t, end: t + live.exposure });
            }
            loop {
                let left = deadline.saturating_duration_since(Instant::now());
                let Some(buf) = live.stream.timeout_pop_buffer(left.as_micros().max(1) as u64) else {
                    // No frame in time: a camera still there answers a feature read.
                    live.camera.payload().map_err(|e| gone("no frame, and the camera does not answer", e))?;
                    return Err(CameraError::Timeout(timeout));
                };
                if buf.status() != BufferStatus::Success {
                    live.stream.push_buffer(buf);
                    if Instant::now() >= deadline {
                        return Err(CameraError::Timeout(timeout));
                    }
                    continue;
                }
                let exposure = triggered.or_else(|| arrival(buf.system_timestamp(), live.exposure + live.period));
                if let (Some(n), Some(e), None) = (not_before, exposure, triggered)
                    && e.start < n
                {
                    // Exposed (perhaps in part) before the stage settled.
                    live.stream.push_buffer(buf);
                    if Instant::now() >= deadline {
                        return Err(CameraError::Timeout(timeout));
                    }
                    continue;
                }
                let (bw, bh) = (buf.image_width().max(0) as usize, buf.image_height().max(0) as usize);
                if (bw, bh) != (w, h) {
                    live.stream.push_buffer(buf);
                    return Err(CameraError::Size { width: w, height: h, got_width: bw, got_height: bh });
                }
                let (ptr, len) = buf.data();
                let converted = if ptr.is_null() {
                    Err(CameraError::Other("a buffer without data".into()))
                } else {
                    // SAFETY: Aravis owns `len` bytes at `ptr` for as long as `buf` is alive, and
                    // nothing writes them until the buffer is pushed back below.
                    let data = unsafe { std::slice::from_raw_parts(ptr as *const u8, len) };
                    to_grey(format, data, out).map_err(|e| CameraError::Other(e.to_string()))
                };
                let ts = buf.timestamp();
                live.stream.push_buffer(buf);
                return converted.map(|_| (ts, exposure));
            }
        })();
        match r {
            Ok((ts, exposure)) => {
                self.timestamp_ns = Some(ts);
                self.last = exposure;
                Ok(())
            }
            Err(e @ CameraError::Disconnected(_)) => {
                self.drop_device();
                Err(e)
            }
            Err(e) => Err(e),
        }
    }

    fn timestamp_ns(&self) -> Option<u64> {
        self.timestamp_ns
    }

    fn last_exposure(&self) -> Option<Exposure> {
        self.last
    }

    fn discard_before(&mut self, t: Instant) -> Result<(), CameraError> {
        self.not_before = Some(t);
        Ok(())
    }
}

/// A free-running buffer's exposure on this host's clock, from its arrival (Aravis's system
/// timestamp, ns of the wall clock): it ended by the arrival and began no sooner than `before`
/// earlier (the exposure and a frame period). None without a system timestamp.
fn arrival(system_ns: u64, before: Duration) -> Option<Exposure> {
    if system_ns == 0 {
        return None;
    }
    let (wall, now) = (SystemTime::now(), Instant::now());
    let at = SystemTime::UNIX_EPOCH + Duration::from_nanos(system_ns);
    let end = match wall.duration_since(at) {
        Ok(ago) => now.checked_sub(ago)?,
        Err(ahead) => now + ahead.duration(),
    };
    Some(Exposure { start: end.checked_sub(before)?, end })
}

impl Drop for GenicamCamera {
    fn drop(&mut self) {
        self.drop_device();
    }
}
