//! photoservo-hw: the devices photoservo drives, behind traits that the simulated and the real
//! devices implement alike. All calls block; each is bounded in time; each error is typed.
//!
//! # What lives where
//! - [`stage`]: the [`Stage`] trait, travel limits and resolution (the seed's Table I), errors.
//! - [`camera`]: the [`Camera`] trait and its errors.
//! - [`sim_stage`]: the simulated hexapod: Table I travel and resolution, finite speed, refusal
//!   of poses outside the travel, a handle that tells the simulated camera where the plate is.
//! - [`frame_clock`]: when a paced camera exposes and delivers frames (exposure, readout, a
//!   software trigger or a free-running sensor's buffer queue).
//! - [`sim_camera`]: the simulated microscope: the exact render of the specimen plane
//!   ([`photoservo_core::render`]), optional blur, lighting drift, Gaussian noise, 8-bit
//!   quantisation, frames exposed on [`frame_clock`]'s schedule against the plate's true path
//!   (smeared when it moves).
//! - [`optics`]: the simulated microscope's optics beyond the servo's model: defocus per pixel
//!   depth (thin lens), radial distortion, vignetting.
//! - [`relief`]: a specimen that is not a plane (random relief, a wedge) and its ray-traced
//!   render with per-pixel depth.
//! - [`raster`]: filled discs and rectangles on a pixel grid (specimen pads, dust).
//! - [`texture`]: specimen textures, procedural (seeded, multi-scale) or from an image file.
//! - [`rng`]: a small seeded generator and Gaussian sampler for the simulated sensor.
//! - [`transport`]: line transports (TCP, serial) for controllers that speak ASCII.
//! - [`smarpod`]: the SmarAct SmarPod driver (ASCII command set, as the public records show it)
//!   implementing [`Stage`].
//! - [`emulator`]: an emulator of that controller from the same records (TCP or a
//!   pseudo-terminal).
//! - [`halt`]: the halt latch, and stage and camera wrappers that end any operation once the
//!   operator halts, from any thread.
//! - [`tracking`]: a stage wrapper that shares the pose it reads back, so that the simulated
//!   camera can watch any stage (a real driver and an emulator included).
//! - [`replay`]: a camera that plays a folder of PNG/PGM frames, once or looped.
//! - `v4l_camera` (feature `v4l`): a V4L2 camera, luminance of YUYV or GREY.
//! - `genicam_camera` (feature `genicam`): a GigE Vision / USB3 Vision camera through Aravis.
//! - [`pixel`]: camera pixel formats (Mono10/12/16, Bayer, RGB) to grey levels.

pub mod camera;
pub mod emulator;
pub mod frame_clock;
#[cfg(feature = "genicam")]
pub mod genicam_camera;
pub mod halt;
pub mod optics;
pub mod pixel;
pub mod raster;
pub mod relief;
pub mod replay;
pub mod rng;
pub mod sim_camera;
pub mod sim_stage;
pub mod smarpod;
pub mod stage;
pub mod texture;
pub mod tracking;
pub mod transport;
#[cfg(feature = "v4l")]
pub mod v4l_camera;

pub use camera::{Camera, CameraError, Exposure};
pub use sim_camera::{Drift, SensorModel, SimCamera, SimScene};
pub use sim_stage::{SimStage, SimStageHandle, StageErrors, StageSpeed};
pub use stage::{ControllerInfo, MotionState, Stage, StageError, StatusLine, TravelLimits};
