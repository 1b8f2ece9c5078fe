//! Configuration, one concern a file. Raw serde structs (every field optional, unknown fields
//! rejected) are validated into the core and hw types; every validation error names its field.
//! Units at this edge: µm, mm and degrees, with the unit in the field name.
//!
//! - [`error`]: [`ConfigError`], which names the field.
//! - [`ranges`]: the range of every number a request or a file can set (validation, OpenAPI,
//!   README), and integers that may be written as whole floats.
//! - [`validate`]: value checks, the filters' rules, TOML errors by field.
//! - [`units`]: [`PoseUmDeg`], a pose at the edge.
//! - [`choices`]: the named choices of `[servo]` (method, law, matrix, depth, damping,
//!   gradient) as enums.
//! - [`calibration`]: the calibration's moves (`[calibrate]`, `POST /api/calibrate`).
//! - [`sensor`]: the simulated camera's sensor `[lab.sensor]`: noise, drift, frame rate,
//!   exposure, readout and trigger.
//! - [`lab`]: the simulated lab `[lab]` and its geometry.
//! - [`presets`]: each method's values for the servo fields a config leaves out.
//! - [`servo`]: `[servo]` and the run request overlaid on its method's preset, the validated
//!   settings.
//! - [`scenario`]: scenario files.
//! - [`server`]: the server's file.
//!
//! The order is the layering: each file uses only those listed before it.

pub mod calibration;
pub mod choices;
pub mod error;
pub mod lab;
mod presets;
pub mod ranges;
pub mod scenario;
pub mod sensor;
pub mod server;
pub mod servo;
pub mod units;
pub mod validate;

pub use choices::{DampingName, DepthName, GradientName, LawName, MatrixName, Method};
pub use error::ConfigError;
pub use lab::{BelievedConfig, CameraConfig, Lab, LabConfig, SensorConfig, StageConfig};
pub use ranges::MAX_FRAMES;
pub use scenario::{SEED_FIG5_TARGET, Scenario, ScenarioFile, SuccessConfig};
pub use server::{AuthConfig, CameraDevice, HttpConfig, Serve, ServeFile, StageDevice, StreamConfig};
pub use servo::{ServoConfig, ServoSettings};
pub use units::{Axes, BoundUmDeg, PoseUmDeg};
pub use validate::{gaussian_sigma, median_window, toml_error};
