//! The server's file (`photoservo serve --config FILE`): listening, records, tokens and hosts,
//! streaming, which stage and camera to drive, the lab and the run defaults; raw
//! ([`ServeFile`]) and validated ([`Serve`]).

use super::choices::Method;
use super::lab::{Lab, LabConfig};
use super::ranges as r;
use super::servo::ServoConfig;
use super::units::PoseUmDeg;
use super::validate::{ConfigError, err, real, toml_error};
use photoservo_core::Pose;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Authentication settings of the server.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthConfig {
    /// The operator's bearer token, required on every /api route but health and on /metrics
    /// (or PHOTOSERVO_TOKEN): everything, moving the hardware included.
    pub token: Option<String>,
    /// A viewer's token (or PHOTOSERVO_VIEWER_TOKEN): read-only routes, /metrics, the
    /// WebSocket stream and the halt; never a move, a capture or a run.
    pub viewer_token: Option<String>,
    /// Host names the server answers to besides the loopback's (`lab-pc.local`, or with a port,
    /// `lab-pc.local:8080`). A loopback listener answers only to 127.0.0.1, localhost and [::1]
    /// and these (against DNS rebinding); another listener, when this is set, only to these.
    pub allowed_hosts: Vec<String>,
}

/// HTTP settings of the server.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Browser origins ("https://host[:port]"), besides the server's own, allowed to call the API
    /// and open the WebSocket; only these get CORS headers (none by default).
    pub allowed_origins: Vec<String>,
}

/// Streaming settings of the server.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamConfig {
    /// Most current and error images per second on the WebSocket, each (10).
    pub image_rate_hz: Option<f64>,
}

/// Which stage the server drives.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageDevice {
    /// "sim" (the simulated hexapod, default) or "smarpod" (the SmarAct controller).
    pub kind: Option<String>,
    /// "tcp" (default) or "serial".
    pub transport: Option<String>,
    /// host:port of the controller over TCP (127.0.0.1:2000).
    pub address: Option<String>,
    /// Serial device (e.g. /dev/ttyUSB0).
    pub port: Option<String>,
    /// Serial baud rate (115200).
    pub baud: Option<u32>,
    /// Per-request timeout, ms (1000).
    pub timeout_ms: Option<u64>,
    /// How long `ref` and `cal` may take, s (60): the SmarPod answers them only when done.
    pub long_timeout_s: Option<u64>,
    /// Reference the stage at start-up when it is not (true). Referencing moves the stage.
    pub reference: Option<bool>,
}

/// Which camera the server reads.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraDevice {
    /// "sim" (default; renders where the stage has put the plate), "replay", "v4l" or
    /// "genicam" (GigE Vision and USB3 Vision cameras through Aravis; feature `genicam`).
    pub kind: Option<String>,
    /// replay: the folder of PNG/PGM frames.
    pub folder: Option<PathBuf>,
    /// replay: start again after the last frame (true).
    #[serde(rename = "loop")]
    pub looped: Option<bool>,
    /// replay and v4l: frames per second.
    pub fps: Option<f64>,
    /// v4l: the device (/dev/video0). genicam: the Aravis device id (the first camera found
    /// when absent; `Fake_1` is Aravis's own fake camera).
    pub device: Option<String>,
    /// v4l: requested size (640 x 480) and pixel format, "yuyv" or "grey" (yuyv).
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub format: Option<String>,
    /// v4l: exposure (absolute, the driver's units: usually 100 µs); automatic when absent.
    pub exposure: Option<i64>,
    /// v4l and genicam: a grab with no frame within this many ms fails (2000); a run fails
    /// with it.
    pub timeout_ms: Option<u64>,
    /// genicam: exposure time, µs (the camera's own when absent).
    pub exposure_us: Option<f64>,
    /// genicam: gain, dB (the camera's own when absent).
    pub gain_db: Option<f64>,
    /// genicam: region of interest in sensor pixels, [x, y, width, height] (the camera's own
    /// when absent).
    pub roi: Option<[u32; 4]>,
    /// genicam: the camera's binning, horizontal and vertical alike (none when absent).
    pub binning: Option<u32>,
    /// genicam: "software" (each grab triggers its exposure: no frame predates it) or
    /// "free_running" (default: the camera's own acquisition; frames judged by their arrival).
    pub trigger: Option<String>,
}

/// The server's configuration file (`photoservo serve --config FILE`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServeFile {
    /// Address to listen on (127.0.0.1:8080).
    pub listen: Option<String>,
    /// Where run records live (./data, relative to the working directory).
    pub data_dir: Option<PathBuf>,
    /// Free space the data directory must have for a run to start, MB (64).
    pub min_free_mb: Option<u64>,
    /// The stage pose at start-up (zero).
    pub initial: Option<PoseUmDeg>,
    pub auth: AuthConfig,
    pub http: HttpConfig,
    pub stream: StreamConfig,
    /// The stage to drive (the simulated one by default).
    pub stage: StageDevice,
    /// The camera to read (the simulated one by default).
    pub camera: CameraDevice,
    pub lab: LabConfig,
    /// Defaults for runs; a run's request overrides them field by field.
    pub servo: ServoConfig,
}

/// The validated server configuration.
#[derive(Clone, Debug)]
pub struct Serve {
    pub listen: std::net::SocketAddr,
    pub data_dir: PathBuf,
    pub min_free_bytes: u64,
    pub initial: Pose,
    pub token: Option<String>,
    pub viewer_token: Option<String>,
    pub allowed_origins: Vec<String>,
    pub allowed_hosts: Vec<String>,
    pub image_rate_hz: f64,
    pub stage: StageDevice,
    pub camera: CameraDevice,
    pub lab: Lab,
    pub servo: ServoConfig,
}

impl ServeFile {
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| toml_error(text, &e))
    }

    /// `base` resolves relative paths inside the file; `env_token` is PHOTOSERVO_TOKEN.
    pub fn resolve(&self, base: &Path, env_token: Option<String>) -> Result<Serve, ConfigError> {
        let listen_s = self.listen.clone().unwrap_or_else(|| "127.0.0.1:8080".into());
        let listen: std::net::SocketAddr = match listen_s.parse() {
            Ok(a) => a,
            Err(_) => {
                return err("listen", format!("{listen_s:?} is not an address like 127.0.0.1:8080"));
            }
        };
        let token = env_token.filter(|t| !t.is_empty()).or_else(|| self.auth.token.clone().filter(|t| !t.is_empty()));
        if let Some(t) = &token {
            if t.len() < 16 {
                return err("auth.token", "must be at least 16 characters");
            }
        }
        let viewer_token = self.auth.viewer_token.clone().filter(|t| !t.is_empty());
        if let Some(v) = &viewer_token {
            if v.len() < 16 {
                return err("auth.viewer_token", "must be at least 16 characters");
            }
            match &token {
                None => {
                    return err("auth.viewer_token", "a viewer token needs an operator token (auth.token) too");
                }
                Some(t) if t == v => return err("auth.viewer_token", "must differ from the operator's token"),
                Some(_) => {}
            }
        }
        for (i, o) in self.http.allowed_origins.iter().enumerate() {
            let rest = o.strip_prefix("https://").or_else(|| o.strip_prefix("http://"));
            if !rest.is_some_and(|r| !r.is_empty() && !r.contains('/')) {
                return err(
                    &format!("http.allowed_origins[{i}]"),
                    format!("{o:?} is not an origin like https://lab.example or http://10.0.0.5:8080"),
                );
            }
        }
        for (i, h) in self.auth.allowed_hosts.iter().enumerate() {
            let ok = !h.is_empty()
                && !h.contains("://")
                && !h.contains('/')
                && h.bytes().all(|b| b.is_ascii_alphanumeric() || b"-.:[]_".contains(&b));
            if !ok {
                return err(
                    &format!("auth.allowed_hosts[{i}]"),
                    format!("{h:?} is not a host name like lab-pc.local or lab-pc.local:8080"),
                );
            }
        }
        if !listen.ip().is_loopback() && token.is_none() {
            return err(
                "listen",
                format!(
                    "{listen} is reachable beyond this machine and no auth.token (or PHOTOSERVO_TOKEN) is set: \
                     anyone could move the stage. Set a token, or listen on 127.0.0.1."
                ),
            );
        }
        let rate = real(self.stream.image_rate_hz, 10.0, r::IMAGE_RATE_HZ, "stream.image_rate_hz")?;
        for (v, field) in [(self.stage.timeout_ms, "stage.timeout_ms"), (self.camera.timeout_ms, "camera.timeout_ms")] {
            if let Some(ms) = v {
                r::DEVICE_TIMEOUT_MS.check_int(ms, field)?;
            }
        }
        if let Some(s) = self.stage.long_timeout_s {
            r::LONG_TIMEOUT_S.check_int(s, "stage.long_timeout_s")?;
        }
        if let Some(x) = self.camera.exposure_us {
            r::EXPOSURE_US.check(x, "camera.exposure_us")?;
        }
        if let Some(g) = self.camera.gain_db {
            r::GAIN_DB.check(g, "camera.gain_db")?;
        }
        if let Some(b) = self.camera.binning {
            r::BINNING.check_int(u64::from(b), "camera.binning")?;
        }
        if let Some(t) = self.camera.trigger.as_deref()
            && !matches!(t, "software" | "free_running")
        {
            return err("camera.trigger", format!("unknown trigger {t:?} (software or free_running)"));
        }
        if let Some([_, _, w, h]) = self.camera.roi {
            r::ROI_SIZE.check_int(u64::from(w), "camera.roi")?;
            r::ROI_SIZE.check_int(u64::from(h), "camera.roi")?;
        }
        if let Some(fps) = self.camera.fps {
            r::FPS.check(fps, "camera.fps")?;
        }
        if let Some(mb) = self.min_free_mb {
            r::MIN_FREE_MB.check_int(mb, "min_free_mb")?;
        }
        let initial = self.initial.unwrap_or_default();
        initial.check_finite("initial")?;
        let lab = self.lab.resolve(base)?;
        if let Err(e) = lab.limits.check(&initial.to_pose()) {
            return err("initial", e.to_string());
        }
        match self.stage.kind.as_deref().unwrap_or("sim") {
            "sim" | "smarpod" => {}
            k => return err("stage.kind", format!("unknown stage {k:?} (sim or smarpod)")),
        }
        match self.stage.transport.as_deref().unwrap_or("tcp") {
            "tcp" | "serial" => {}
            t => return err("stage.transport", format!("unknown transport {t:?} (tcp or serial)")),
        }
        if self.stage.kind.as_deref() == Some("smarpod")
            && self.stage.transport.as_deref() == Some("serial")
            && self.stage.port.is_none()
        {
            return err("stage.port", "a serial SmarPod needs its port (e.g. /dev/ttyUSB0)");
        }
        match self.camera.kind.as_deref().unwrap_or("sim") {
            "sim" | "v4l" | "genicam" => {}
            "replay" if self.camera.folder.is_some() => {}
            "replay" => return err("camera.folder", "a replay camera needs the folder of its frames"),
            k => return err("camera.kind", format!("unknown camera {k:?} (sim, replay, v4l or genicam)")),
        }
        // Validate the run defaults now, so that a bad file fails at start-up.
        self.servo.resolve(self.servo.method_or(Method::Default), "servo.")?.check_bench(&lab.believed, "servo.")?;
        Ok(Serve {
            listen,
            data_dir: self.data_dir.clone().unwrap_or_else(|| PathBuf::from("data")),
            min_free_bytes: self.min_free_mb.unwrap_or(64).saturating_mul(1_000_000),
            initial: initial.to_pose(),
            token,
            viewer_token,
            allowed_origins: self.http.allowed_origins.clone(),
            allowed_hosts: self.auth.allowed_hosts.clone(),
            image_rate_hz: rate,
            stage: self.stage.clone(),
            camera: self.camera.clone().resolve_paths(base),
            lab,
            servo: self.servo.clone(),
        })
    }
}

impl CameraDevice {
    fn resolve_paths(mut self, base: &Path) -> Self {
        if let Some(f) = &self.folder {
            if f.is_relative() {
                self.folder = Some(base.join(f));
            }
        }
        self
    }
}
