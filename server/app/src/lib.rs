//! The photoservo application: configuration, the servo loop over devices, the scenario
//! runner and the lab server.
//!
//! - [`config`]: TOML configuration and scenario files, raw → validated, errors naming fields.
//! - [`sim`]: the simulated lab's devices built from a validated config.
//! - [`devices`]: the stage and camera a server config names (simulated, SmarPod, replay, V4L2).
//! - [`servo_loop`]: acquire → process → step → check → move → settle, over any devices.
//! - [`scenario`]: `photoservo scenario`, trials, the result table, JSON and CSV.
//! - [`server`]: `photoservo serve`: control thread, REST, WebSocket, run records.

pub mod config;
pub mod devices;
pub mod scenario;
pub mod server;
pub mod servo_loop;
pub mod sim;
