//! The short replies: acknowledgements of a command (created, stopping, deleted, halted), the
//! health check, and the body of every error.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `GET /api/health`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Health {
    /// Always "ok": the server answers.
    pub status: String,
    pub version: String,
}

/// `POST /api/runs` and `POST /api/plans`: the new record's id (also in `Location`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Created {
    pub id: i64,
}

/// `POST /api/runs/{id}/stop` and `POST /api/plans/{id}/stop`: the stop is asked; the record
/// ends after the current step (watch its `state`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Stopping {
    pub id: i64,
    pub stopping: bool,
}

/// `DELETE /api/targets/{name}`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Deleted {
    pub deleted: String,
}

/// `POST /api/stage/halt`: the stage has acknowledged the stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Halted {
    pub halted: bool,
}

/// Every 4xx and 5xx body: what is wrong, and the request field it is about when there is one
/// (a path into the body, such as `steps[2].dwell_s`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct ErrorBody {
    pub error: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}
