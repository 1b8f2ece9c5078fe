//! The devices a configuration names: the simulated hexapod or a SmarPod (TCP or serial), and
//! the simulated camera, a replay folder, a V4L2 camera (feature `v4l`) or a GenICam camera
//! through Aravis (feature `genicam`). The simulated camera
//! renders where the stage has put the plate: the simulated stage tells it directly; with a real
//! driver it follows the poses the driver reads back (`TrackingStage`), so the whole closed loop
//! can run through the driver and the emulator.

use crate::config::Serve;
use anyhow::Context;
use photoservo_core::render::Texture;
use photoservo_hw::sim_camera::{PoseSource, SimScene};
use photoservo_hw::smarpod::{SmarPod, Timeouts};
use photoservo_hw::tracking::TrackingStage;
use photoservo_hw::transport::{SerialTransport, TcpTransport};
use photoservo_hw::{Camera, SimCamera, SimStage, Stage};
use std::sync::Arc;
use std::time::Duration;

fn smarpod(cfg: &Serve) -> anyhow::Result<Box<dyn Stage>> {
    let s = &cfg.stage;
    let timeout = Duration::from_millis(s.timeout_ms.unwrap_or(1000));
    let timeouts = Timeouts { request: timeout, long: Duration::from_secs(s.long_timeout_s.unwrap_or(60)) };
    let limits = cfg.lab.limits;
    let mut stage: Box<dyn Stage> = match s.transport.as_deref().unwrap_or("tcp") {
        "serial" => {
            let port = s.port.as_deref().context("stage.port")?;
            let t =
                SerialTransport::open(port, s.baud.unwrap_or(115_200)).map_err(|e| anyhow::anyhow!("stage: {e}"))?;
            Box::new(configure(SmarPod::new(t, timeouts, limits), cfg)?)
        }
        _ => {
            let addr = s.address.as_deref().unwrap_or("127.0.0.1:2000");
            let t = TcpTransport::connect(addr, timeout).map_err(|e| anyhow::anyhow!("stage: {e}"))?;
            Box::new(configure(SmarPod::new(t, timeouts, limits), cfg)?)
        }
    };
    stage.stop().map_err(|e| anyhow::anyhow!("stage: {e}"))?;
    Ok(stage)
}

/// The records' start-up sequence (line end, number format, version), then pivot, pivot mode
/// and speed from the config; referencing if asked and needed.
fn configure<T: photoservo_hw::transport::LineTransport + 'static>(
    mut d: SmarPod<T>,
    cfg: &Serve,
) -> anyhow::Result<SmarPod<T>> {
    let e = |e: photoservo_hw::StageError| anyhow::anyhow!("stage: {e}");
    let info = d.start().map_err(e)?;
    eprintln!("photoservo: stage: {}", info.version.join("; "));
    let p = cfg.lab.truth.eye.pivot;
    d.set_pivot_mode(cfg.lab.truth.eye.pivot_mode == photoservo_core::PivotMode::Fixed).map_err(e)?;
    d.set_pivot([p.x, p.y, p.z]).map_err(e)?;
    if cfg.lab.speed.linear_m_s > 0.0 {
        d.set_speed(cfg.lab.speed.linear_m_s).map_err(e)?;
    }
    if cfg.stage.reference.unwrap_or(true) && !d.is_referenced().map_err(e)? {
        eprintln!("photoservo: stage: referencing");
        d.reference().map_err(e)?;
    }
    Ok(d)
}

fn sim_camera(cfg: &Serve, texture: Arc<Texture>, source: Box<dyn PoseSource>) -> Box<dyn Camera> {
    let scene = Arc::new(SimScene {
        truth: cfg.lab.truth,
        texture: (*texture).clone(),
        background: cfg.lab.background,
        optics: cfg.lab.optics,
        relief: cfg.lab.relief,
    });
    Box::new(SimCamera::new(scene, cfg.lab.sensor, source, cfg.lab.sensor_seed))
}

/// The stage and the camera the configuration names.
pub fn build(cfg: &Serve, texture: Option<Arc<Texture>>) -> anyhow::Result<(Box<dyn Stage>, Box<dyn Camera>)> {
    let camera_kind = cfg.camera.kind.as_deref().unwrap_or("sim");
    let texture = || texture.clone().context("the simulated camera needs a texture");
    let (stage, source): (Box<dyn Stage>, Option<Box<dyn PoseSource>>) =
        match cfg.stage.kind.as_deref().unwrap_or("sim") {
            "smarpod" => {
                let (tracking, pose) = TrackingStage::new(smarpod(cfg)?);
                (Box::new(tracking), Some(Box::new(pose)))
            }
            _ => {
                let s = SimStage::new(cfg.lab.limits, cfg.lab.speed, cfg.initial)
                    .with_errors(cfg.lab.stage_errors, cfg.lab.sensor_seed)
                    .with_settle(std::time::Duration::from_secs_f64(cfg.lab.settle_tau_s));
                let h = s.handle();
                (Box::new(s), Some(Box::new(h)))
            }
        };
    let camera: Box<dyn Camera> = match camera_kind {
        "replay" => {
            let dir = cfg.camera.folder.as_deref().context("camera.folder")?;
            Box::new(
                photoservo_hw::replay::ReplayCamera::open(dir, cfg.camera.looped.unwrap_or(true), cfg.camera.fps)
                    .map_err(|e| anyhow::anyhow!("camera: {e}"))?,
            )
        }
        "v4l" => v4l_camera(cfg)?,
        "genicam" => genicam_camera(cfg)?,
        _ => sim_camera(cfg, texture()?, source.context("pose source")?),
    };
    Ok((stage, camera))
}

#[cfg(feature = "v4l")]
fn v4l_camera(cfg: &Serve) -> anyhow::Result<Box<dyn Camera>> {
    let c = &cfg.camera;
    let cam = photoservo_hw::v4l_camera::V4lCamera::open(
        c.device.as_deref().unwrap_or("/dev/video0"),
        c.width.unwrap_or(640),
        c.height.unwrap_or(480),
        c.format.as_deref().unwrap_or("yuyv"),
        c.fps,
        c.exposure,
        std::time::Duration::from_millis(c.timeout_ms.unwrap_or(2000)),
    )
    .map_err(|e| anyhow::anyhow!("camera: {e}"))?;
    Ok(Box::new(cam))
}

#[cfg(not(feature = "v4l"))]
fn v4l_camera(_cfg: &Serve) -> anyhow::Result<Box<dyn Camera>> {
    anyhow::bail!("camera.kind = \"v4l\" needs a build with `--features v4l` (and Debian's libclang1-14 to build it)")
}

#[cfg(feature = "genicam")]
fn genicam_camera(cfg: &Serve) -> anyhow::Result<Box<dyn Camera>> {
    use photoservo_hw::genicam_camera::{GenicamCamera, GenicamSettings, GenicamTrigger};
    let c = &cfg.camera;
    let cam = GenicamCamera::open(GenicamSettings {
        device: c.device.clone(),
        exposure_us: c.exposure_us,
        gain_db: c.gain_db,
        roi: c.roi,
        binning: c.binning,
        trigger: match c.trigger.as_deref() {
            Some("software") => GenicamTrigger::Software,
            _ => GenicamTrigger::FreeRunning,
        },
        timeout: std::time::Duration::from_millis(c.timeout_ms.unwrap_or(2000)),
    })
    .map_err(|e| anyhow::anyhow!("camera: {e}"))?;
    let (w, h) = cam.size();
    eprintln!("photoservo: camera: {} ({w}x{h}, {})", cam.name.trim(), cam.format().name());
    Ok(Box::new(cam))
}

#[cfg(not(feature = "genicam"))]
fn genicam_camera(_cfg: &Serve) -> anyhow::Result<Box<dyn Camera>> {
    anyhow::bail!(
        "camera.kind = \"genicam\" needs a build with `--features genicam` (and Debian's libaravis-dev, libusb-1.0-0-dev and pkg-config to build it)"
    )
}
