//! photoservo-hw: the devices photoservo drives, behind traits that the simulated and the real
//! devices implement alike. All calls block; each is bounded in time; each error is typed.
//!
//! # What lives where
//! - [`stage`]: the [`Stage`] trait, travel limits and resolution (the seed's Table I), errors.
//! - [`camera`]: the [`Camera`] trait and its errors.
//! - [`sim_stage`]: the simulated hexapod: Table I travel and resolution, finite speed, refusal
//!   of poses outside the travel, a handle that tells the simulated camera where the plate is.
//! - [`sim_camera`]: the simulated microscope: the exact render of the specimen plane
//!   ([`photoservo_core::render`]), optional blur, lighting drift, Gaussian noise, 8-bit
//!   quantisation, a frame rate.
//! - [`texture`]: specimen textures, procedural (seeded, multi-scale) or from an image file.
//! - [`rng`]: a small seeded generator and Gaussian sampler for the simulated sensor.

pub mod camera;
pub mod rng;
pub mod sim_camera;
pub mod sim_stage;
pub mod stage;
pub mod texture;

pub use camera::{Camera, CameraError};
pub use sim_camera::{Drift, SensorModel, SimCamera, SimScene};
pub use sim_stage::{SimStage, SimStageHandle, StageSpeed};
pub use stage::{MotionState, Stage, StageError, TravelLimits};
