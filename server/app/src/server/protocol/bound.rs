//! The precision bound's parts on the wire (`photoservo_core::precision::BoundParts`, µm and
//! degrees): in a run's record, a desired image's and a target's info, the plan summary's
//! targets; and how many desired frames an accuracy needs.

use super::BoundUmDeg;
use photoservo_core::precision::{self, FramesFor};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The precision bound by where its noise comes from, one σ each; the bound is their sum in
/// quadrature. The desired part repeats: every visit to the same desired image or target is
/// off by the same offset of about that size (an accuracy no number of visits shows). The
/// current and stage parts differ visit to visit: `repeatability` is how far the visits' true
/// poses scatter (one σ). The poses a stage reports scatter by less, √(current² + stage²/2),
/// where it reports where it was sent rather than where it landed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BoundPartsUmDeg {
    /// The desired image's own noise (its n* frames): the same on every visit to it.
    pub desired: BoundUmDeg,
    /// The current images' noise at the run's final frames (`frames_fine`): new every visit.
    pub current: BoundUmDeg,
    /// Where the stage lands against where it is sent (repeatability, resolution, backlash):
    /// √2 σ, the last move's landing and the one before it, which the last correction took out.
    pub stage: BoundUmDeg,
    /// √(current² + stage²): the spread of repeated visits' true poses.
    pub repeatability: BoundUmDeg,
}

impl BoundPartsUmDeg {
    pub fn from_parts(p: &precision::BoundParts) -> Self {
        BoundPartsUmDeg {
            desired: BoundUmDeg::from_si(&p.desired),
            current: BoundUmDeg::from_si(&p.current),
            stage: BoundUmDeg::from_si(&p.stage),
            repeatability: BoundUmDeg::from_si(&p.varying()),
        }
    }
}

/// How many desired frames (n*) bring the desired image's part of the bound within an
/// accuracy: the one asked for (`accuracy` of the capture), or by default the run's
/// repeatability (the offset every visit shares no larger than the visits' own spread).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FramesNeeded {
    /// The accuracy, per axis (null: not asked).
    pub accuracy: BoundUmDeg,
    /// Whether the capture asked for it (false: the repeatability, by default).
    pub asked: bool,
    /// The fewest frames that reach it; null when none up to 1000 does (the 8-bit floor of
    /// nearly noiseless frames, or an axis the image cannot observe).
    pub frames: Option<u32>,
}

impl FramesNeeded {
    /// For `accuracy` (SI, None: not asked) under `model`.
    pub fn new(model: &precision::BoundModel, accuracy: &[Option<f64>; 6], asked: bool) -> Self {
        let frames = match model.desired_frames_for(accuracy, crate::config::ranges::MAX_FRAMES) {
            FramesFor::Frames(n) => Some(n),
            FramesFor::Unreachable => None,
        };
        let si: [f64; 6] = accuracy.map(|a| a.unwrap_or(f64::INFINITY));
        FramesNeeded { accuracy: BoundUmDeg::from_si(&si), asked, frames }
    }
}
