//! A V4L2 camera (a USB/UVC microscope such as the seed's Veho VMS-004D), behind the cargo
//! feature `v4l` (the `v4l` crate's bindings need libclang to build). Frames are grabbed in
//! YUYV or GREY, and the luminance is kept: Y is every other byte of YUYV.

use crate::camera::{Camera, CameraError};
use photoservo_core::ImageU8;
use v4l::buffer::Type;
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
        Ok(V4lCamera { _device: dev, stream, timeout, width: fmt.width as usize, height: fmt.height as usize, yuyv })
    }
}

impl Camera for V4lCamera {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn grab(&mut self, out: &mut ImageU8) -> Result<(), CameraError> {
        crate::camera::check_size(self.width, self.height, out)?;
        let timeout = self.timeout;
        let (buf, _meta) = self.stream.next().map_err(|e| {
            if e.kind() == std::io::ErrorKind::TimedOut { CameraError::Timeout(timeout) } else { err("frame", e) }
        })?;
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
}
