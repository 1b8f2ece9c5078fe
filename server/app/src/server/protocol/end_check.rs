//! A run's own evidence on its bound, on the wire (`GET /api/runs/{id}`'s `end_check`): the
//! verdict of `photoservo_core::precision::EndCheck`, its ratios per axis and its words.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A run's own evidence on its bound: the spread of its last fine corrections against what the
/// bound predicts for it (see `photoservo_core::precision::EndCheck`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EndCheckInfo {
    pub verdict: EndVerdict,
    /// The fine iterations it was made over.
    pub iterations: u32,
    /// The fine frames it counts one by one, their spread at rest beside the iterations' (0:
    /// none; absent in records made before they were counted).
    #[serde(default)]
    pub frames: u32,
    /// Per axis, that spread over the bound's prediction: about 1 when the bound is honest,
    /// null where the axis is unobservable.
    pub spread_over_expected: AxisRatios,
    /// In an operator's words.
    pub detail: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EndVerdict {
    /// Every observable axis within twice what the bound predicts.
    Consistent,
    /// Some axis spreads more than twice: the bound promises more than the images hold.
    Optimistic,
}

/// Dimensionless numbers per axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AxisRatios {
    pub x: Option<f64>,
    pub y: Option<f64>,
    pub z: Option<f64>,
    pub rx: Option<f64>,
    pub ry: Option<f64>,
    pub rz: Option<f64>,
}

impl EndCheckInfo {
    pub fn from_check(c: &photoservo_core::precision::EndCheck) -> Self {
        let r = c.spread_over_expected.map(|v| v.is_finite().then_some(v));
        let names = ["x", "y", "z", "θx", "θy", "θz"];
        let bad = c.optimistic();
        let over = if c.frames > 0 {
            format!("the last {} corrections and {} fine frames one by one", c.iterations, c.frames)
        } else {
            format!("the last {} corrections", c.iterations)
        };
        let detail = if bad.is_empty() {
            format!("consistent: {over} spread as the bound predicts")
        } else {
            let axes: Vec<String> =
                bad.iter().map(|&i| format!("{} ({:.1}×)", names[i], c.spread_over_expected[i])).collect();
            format!("the bound looks optimistic on {}: {over} spread more than it predicts", axes.join(", "))
        };
        EndCheckInfo {
            verdict: if bad.is_empty() { EndVerdict::Consistent } else { EndVerdict::Optimistic },
            iterations: c.iterations as u32,
            frames: c.frames as u32,
            spread_over_expected: AxisRatios { x: r[0], y: r[1], z: r[2], rx: r[3], ry: r[4], rz: r[5] },
            detail,
        }
    }
}
