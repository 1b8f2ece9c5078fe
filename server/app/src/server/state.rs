//! The state the server publishes (watch channel) and returns from `GET /api/state`: the
//! protocol's [`StateResponse`], with `limits` and `precision_bound` filled in by the handler.

pub use super::protocol::{DesiredInfo, RunInfo, StateResponse as StateSnapshot};
