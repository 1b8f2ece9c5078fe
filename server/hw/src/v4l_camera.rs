//! A V4L2 camera (a USB/UVC microscope such as the seed's Veho VMS-004D), behind the cargo
//! feature `v4l` (the `v4l` crate's bindings need libclang to build). Frames are grabbed in
//! YUYV or GREY, and the luminance is kept: Y is every other byte of YUYV.
//!
//! When a frame was exposed: from the buffer's timestamp, when the driver stamps it on
//! CLOCK_MONOTONIC (this host's clock), at the start of the exposure (`TSTAMP_SRC_SOE`) or at
//! the end of the frame (otherwise: the exposure then began no sooner than the exposure time,
//! when set, and a frame period earlier). After [`Camera::discard_before`] t, the frames the
//! driver queued meanwhile that may have been exposed before t are taken off the queue and
//! waited past, within the timeout. A driver without monotonic timestamps says nothing.

use crate::camera::{Camera, CameraError, Exposure};
use photoservo_core::ImageU8;
use std::time::{Duration, Instant};
use v4l::buffer::{Flags, Type};
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

pub struct V4lCamera {
    _device: Device,
    stream: Stream<'static>,
    timeout: std::time::Duration,
    width: usize,
    height: usize,
    yuyv: bool,
    /// The exposure set (none: automatic) and a frame period (none: unknown).
    exposure: Duration,
    period: Duration,
    last: Option<Exposure>,
    not_before: Option<Instant>,
}

/// A CLOCK_MONOTONIC instant (seconds, microseconds) as an [`Instant`] of this host.
fn monotonic(sec: i64, usec: i64) -> Option<Instant> {
    let mut now = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec it is given and nothing else.
    if unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) } != 0 {
        return None;
    }
    let here = Instant::now();
    let now_ns = i128::from(now.tv_sec) * 1_000_000_000 + i128::from(now.tv_nsec);
    let then_ns = i128::from(sec) * 1_000_000_000 + i128::from(usec) * 1000;
    let ago = now_ns - then_ns;
    if ago >= 0 {
        here.checked_sub(Duration::from_nanos(u64::try_from(ago).ok()?))
    } else {
        Some(here + Duration::from_nanos(u64::try_from(-ago).ok()?))
    }
}

fn err(what: &str, e: std::io::Error) -> CameraError {
    CameraError::Disconnected(format!("{what}: {e}"))
}

impl V4lCamera {
    /// Opens `path`, asks for `width` x `height` in `format` ("yuyv" or "grey"), at `fps` if
    /// given, with a manual `exposure` if given (the driver's absolute units, usually 100 µs).
    /// A grab that gets no frame within `timeout` fails with [`CameraError::Timeout`].
    #[allow(clippy::too_many_arguments)]
    pub fn open(
        path: &str,
        width: u32,
        height: u32,
        format: &str,
        fps: Option<f64>,
        exposure: Option<i64>,
        timeout: std::time::Duration,
    ) -> Result<Self, CameraError> {
        let dev = Device::with_path(path).map_err(|e| err(path, e))?;
        let fourcc = match format {
            "grey" => FourCC::new(b"GREY"),
            _ => FourCC::new(b"YUYV"),
        };
        let mut fmt = dev.format().map_err(|e| err("format", e))?;
        fmt.width = width;
        fmt.height = height;
        fmt.fourcc = fourcc;
        let fmt = dev.set_format(&fmt).map_err(|e| err("set format", e))?;
        let yuyv = fmt.fourcc == FourCC::new(b"YUYV");
        if !yuyv && fmt.fourcc != FourCC::new(b"GREY") {
            return Err(CameraError::Other(format!("{path} offers {} instead of YUYV or GREY", fmt.fourcc)));
        }
        if let Some(f) = fps {
            let params = v4l::video::capture::Parameters::with_fps(f.round().max(1.0) as u32);
            dev.set_params(&params).map_err(|e| err("frame rate", e))?;
        }
        if let Some(x) = exposure {
            // V4L2_CID_EXPOSURE_AUTO = manual (1), then V4L2_CID_EXPOSURE_ABSOLUTE.
            use v4l::control::{Control, Value};
            dev.set_control(Control { id: 0x009a_0901, value: Value::Integer(1) })
                .map_err(|e| err("exposure mode", e))?;
            dev.set_control(Control { id: 0x009a_0902, value: Value::Integer(x) }).map_err(|e| err("exposure", e))?;
        }
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, 4).map_err(|e| err("stream", e))?;
        stream.set_timeout(timeout);
        // The driver's absolute exposure unit is 100 µs.
        let exposure = Duration::from_micros(exposure.map_or(0, |x| x.max(0) as u64 * 100));
        let period = fps.filter(|f| *f > 0.0).map_or(Duration::ZERO, |f| Duration::from_secs_f64(1.0 / f));
        Ok(V4lCamera {
            _device: dev,
            stream,
            timeout,
            width: fmt.width as usize,
            height: fmt.height as usize,
            yuyv,
            exposure,
            period,
            last: None,
            not_before: None,
        })
    }
}

impl Camera for V4lCamera {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        crate::camera::check_size(self.width, self.height, out)?;
        let timeout = self.timeout;
        let deadline = Instant::now() + timeout;
        let (exposure, period, not_before) = (self.exposure, self.period, self.not_before);
        let (buf, seen) = loop {
            let (buf, meta) = self.stream.next().map_err(|e| {
                if e.kind() == std::io::ErrorKind::TimedOut { CameraError::Timeout(timeout) } else { err("frame", e) }
            })?;
            let seen = if meta.flags.contains(Flags::TIMESTAMP_MONOTONIC) {
                monotonic(meta.timestamp.sec, meta.timestamp.usec).and_then(|t| {
                    if meta.flags.contains(Flags::TSTAMP_SRC_SOE) {
                        Some(Exposure { start: t, end: t + exposure })
                    } else {
                        Some(Exposure { start: t.checked_sub(exposure + period)?, end: t })
                    }
                })
            } else {
                None
            };
            match (not_before, seen) {
                (Some(n), Some(e)) if e.start < n => {
                    if Instant::now() >= deadline {
                        return Err(CameraError::Timeout(timeout));
                    }
                }
                _ => break (buf, seen),
            }
        };
        self.last = seen;
        let n = self.width * self.height;
        if self.yuyv {
            if buf.len() < 2 * n {
                return Err(CameraError::Other(format!("short YUYV frame: {} bytes", buf.len())));
            }
            for (o, px) in out.data.iter_mut().zip(buf.chunks_exact(2)) {
                *o = px[0];
            }
        } else {
            if buf.len() < n {
                return Err(CameraError::Other(format!("short GREY frame: {} bytes", buf.len())));
            }
            out.data.copy_from_slice(&buf[..n]);
        }
        Ok(())
    }

    fn last_exposure(&self) -> Option<Exposure> {
        self.last
    }

    fn discard_before(&mut self, t: Instant) -> Result<(), CameraError> {
        self.not_before = Some(t);
        Ok(())
    }
}
