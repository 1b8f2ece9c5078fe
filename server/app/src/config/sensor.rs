//! The simulated camera's sensor, `[lab.sensor]`: noise, blur, lighting drift, dust, frame
//! rate, and how a paced camera exposes and delivers its frames (exposure, readout, trigger).

use super::ranges as r;
use super::validate::{ConfigError, err, int, nonneg, real};
use photoservo_hw::frame_clock::{FrameTiming, Trigger};
use photoservo_hw::{Drift, SensorModel};
use serde::{Deserialize, Serialize};
use std::time::Duration;

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Gaussian noise per pixel and frame, grey levels (seed: 2).
    pub noise_sigma: Option<f64>,
    pub blur_sigma_px: Option<f64>,
    /// Lighting drift: relative gain amplitude (0.3 = ±30%), offset amplitude in grey levels,
    /// period in seconds of camera time.
    pub drift_gain: Option<f64>,
    pub drift_offset: Option<f64>,
    pub drift_period_s: Option<f64>,
    pub fps: Option<f64>,
    /// Scenarios: the fraction of pixels covered by dust and glints in the current images (not
    /// the desired one), 0 to 0.5 (0).
    pub dust_fraction: Option<f64>,
    /// Pace frames at `fps` like a real camera (the server), or not (headless scenarios).
    pub realtime: Option<bool>,
    /// When paced: each frame's exposure, ms (10; at most a frame period).
    pub exposure_ms: Option<f64>,
    /// When paced: readout and transfer after the exposure, ms (15).
    pub readout_ms: Option<f64>,
    /// When paced: "software" (default: a grab triggers the exposure) or "free_running" (the
    /// sensor exposes every period into a queue of `buffers` frames, oldest delivered first).
    pub trigger: Option<String>,
    /// The free-running camera's buffer queue (4).
    pub buffers: Option<usize>,
    pub seed: Option<u64>,
}

impl SensorConfig {
    /// The validated sensor model; every error names its field.
    pub fn model(&self) -> Result<SensorModel, ConfigError> {
        let noise_sigma = nonneg(self.noise_sigma.unwrap_or(0.0), "lab.sensor.noise_sigma")?;
        let blur = nonneg(self.blur_sigma_px.unwrap_or(0.0), "lab.sensor.blur_sigma_px")?;
        if blur > 10.0 {
            return err("lab.sensor.blur_sigma_px", "must be at most 10 pixels");
        }
        let gain = nonneg(self.drift_gain.unwrap_or(0.0), "lab.sensor.drift_gain")?;
        let offset = nonneg(self.drift_offset.unwrap_or(0.0), "lab.sensor.drift_offset")?;
        let drift = if gain > 0.0 || offset > 0.0 {
            Some(Drift {
                gain_amplitude: gain,
                offset_amplitude: offset,
                period_s: real(self.drift_period_s, 10.0, r::DRIFT_PERIOD_S, "lab.sensor.drift_period_s")?,
            })
        } else {
            None
        };
        let fps = real(self.fps, 30.0, r::FPS, "lab.sensor.fps")?;
        Ok(SensorModel {
            noise_sigma,
            blur_sigma_px: blur,
            drift,
            fps,
            realtime: self.realtime.unwrap_or(false),
            timing: self.timing(fps)?,
        })
    }

    fn timing(&self, fps: f64) -> Result<FrameTiming, ConfigError> {
        let d = FrameTiming::DEFAULT;
        let ms = |v: f64| Duration::from_secs_f64(v * 1e-3);
        let exposure =
            real(self.exposure_ms, d.exposure.as_secs_f64() * 1e3, r::EXPOSURE_MS, "lab.sensor.exposure_ms")?;
        let period_ms = 1e3 / fps;
        if exposure > period_ms + 1e-9 {
            return err(
                "lab.sensor.exposure_ms",
                format!("{exposure} ms is longer than a frame period at {fps} fps ({period_ms:.3} ms)"),
            );
        }
        let readout = real(self.readout_ms, d.readout.as_secs_f64() * 1e3, r::READOUT_MS, "lab.sensor.readout_ms")?;
        let buffers = int(self.buffers, 4, r::BUFFERS, "lab.sensor.buffers")?;
        let trigger = match self.trigger.as_deref().unwrap_or("software") {
            "software" => Trigger::Software,
            "free_running" => Trigger::FreeRunning { buffers },
            other => {
                return err("lab.sensor.trigger", format!("unknown trigger {other:?} (software or free_running)"));
            }
        };
        if self.buffers.is_some() && trigger == Trigger::Software {
            return err("lab.sensor.buffers", "a buffer queue is a free-running camera's (trigger = \"free_running\")");
        }
        Ok(FrameTiming { exposure: ms(exposure), readout: ms(readout), trigger })
    }

    /// The dust fraction, 0 to 0.5.
    pub fn dust_fraction(&self) -> Result<f64, ConfigError> {
        let d = nonneg(self.dust_fraction.unwrap_or(0.0), "lab.sensor.dust_fraction")?;
        if d > 0.5 {
            return err("lab.sensor.dust_fraction", "must be at most 0.5");
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> SensorConfig {
        toml::from_str(text).unwrap()
    }

    /// Each timing field is checked, and its error names it.
    #[test]
    fn a_bad_timing_names_its_field() {
        let field = |t: &str| parse(t).model().unwrap_err().field;
        assert_eq!(field("trigger = \"hardware\""), "lab.sensor.trigger");
        assert_eq!(field("fps = 100\nexposure_ms = 11"), "lab.sensor.exposure_ms", "longer than a period");
        assert_eq!(field("exposure_ms = 0"), "lab.sensor.exposure_ms");
        assert_eq!(field("readout_ms = -1"), "lab.sensor.readout_ms");
        assert_eq!(field("buffers = 4"), "lab.sensor.buffers", "a queue without free-running");
        assert_eq!(field("trigger = \"free_running\"\nbuffers = 0"), "lab.sensor.buffers");
    }

    /// The fields reach the model in SI, and the defaults are the documented ones.
    #[test]
    fn the_timing_reaches_the_model() {
        let m = parse("exposure_ms = 4\nreadout_ms = 2.5\ntrigger = \"free_running\"\nbuffers = 8").model().unwrap();
        assert_eq!(m.timing.exposure, Duration::from_millis(4));
        assert_eq!(m.timing.readout, Duration::from_micros(2500));
        assert_eq!(m.timing.trigger, Trigger::FreeRunning { buffers: 8 });
        assert_eq!(parse("").model().unwrap().timing, FrameTiming::DEFAULT);
    }
}
