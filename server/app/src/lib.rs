//! The photoservo application: configuration, the servo loop over devices, the scenario
//! runner and the lab server.
//!
//! - [`config`]: TOML configuration and scenario files, raw → validated, errors naming fields.
//! - [`sim`]: the simulated lab's devices built from a validated config.
//! - [`devices`]: the stage and camera a server config names (simulated, SmarPod, replay, V4L2).
//! - [`servo_loop`]: acquire → process → step → check → move → settle, over any devices.
//! - [`calibrate`]: the bench's geometry from known moves and the specimen's own image motion.
//! - [`flat`]: the optics' flat field (vignetting) from a grid of stage moves over the specimen.
//! - [`learn`]: a pca feature's basis from images the lab takes around the desired pose.
//! - [`noise`]: the noise map of the seed's Fig. 6 (server and command line alike).
//! - [`scenario`]: `photoservo scenario`, trials, the result table, JSON and CSV.
//! - [`figures`]: the seed's figures from a scenario's telemetry (plots, error images).
//! - [`study`]: sweeps over scenario fields, domain maps, and merging a study's shards.
//! - [`server`]: `photoservo serve`: control thread, REST, WebSocket, run records.
//!
//! Layering, bottom to top: `config` (which knows only the core and hw crates), `noise` →
//! `servo_loop` → `calibrate`, `flat`, `learn` → `sim`, `devices`, `scenario` → `study`, `figures`, `server` (itself layered, see its doc) → the binary. No
//! module imports one above it, and none imports, directly or through others, a module that
//! imports it.

pub mod calibrate;
pub mod config;
pub mod devices;
pub mod figures;
pub mod flat;
pub mod learn;
pub mod noise;
pub mod scenario;
pub mod server;
pub mod servo_loop;
pub mod sim;
pub mod study;
