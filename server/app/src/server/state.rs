//! [`AppState`]: what every handler shares (the control thread's channel, the published state,
//! the event stream, the images, the gate), cheap to clone.

use super::auth::Gate;
use super::control::Command;
use super::images::ImageSlot;
use super::metrics::Metrics;
use super::protocol::StateResponse as StateSnapshot;
use super::store::Event;
use photoservo_hw::TravelLimits;
use photoservo_hw::halt::HaltLatch;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::Sender;
use tokio::sync::{broadcast, watch};

/// What every handler shares. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    pub control: Sender<Command>,
    pub state: watch::Receiver<StateSnapshot>,
    pub events: broadcast::Sender<Event>,
    pub images: Arc<ImageSlot>,
    pub metrics: Arc<Metrics>,
    pub data_dir: PathBuf,
    /// Tokens, origins and hosts every request is held against.
    pub gate: Arc<Gate>,
    /// Stops the stage from any handler, whatever the control thread is doing.
    pub halt: Arc<HaltLatch>,
    pub limits: TravelLimits,
    pub image_rate_hz: f64,
    pub default_desired_frames: u32,
    pub shutdown: watch::Receiver<bool>,
    pub static_dir: PathBuf,
}
