//! [`AppState`]: what every handler shares (the control thread's channel, the published state,
//! the event stream, the images, the gate), cheap to clone.

use super::auth::Gate;
use super::control::Control;
use super::images::ImageSlot;
use super::metrics::Metrics;
use super::protocol::StateResponse as StateSnapshot;
use super::store::Event;
use photoservo_hw::TravelLimits;
use photoservo_hw::halt::HaltLatch;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::sync::{broadcast, watch};

/// What every handler shares. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    /// The control thread's typed handle.
    pub control: Control,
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
    /// The sockets the server holds at most (cut from the descriptor limit).
    pub budget: super::listener::Budget,
    /// One permit per WebSocket client ([`super::listener::Budget::websocket`]).
    pub websocket_slots: Arc<tokio::sync::Semaphore>,
    pub static_dir: PathBuf,
}
