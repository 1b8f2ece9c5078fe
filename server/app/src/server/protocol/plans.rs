//! Targets and plans on the wire: `POST /api/targets` and `/api/plans`, their records, the
//! plan's progress (in the state and on the stream) and its summary (the repeatability of the
//! final poses per target).

use super::{MoveRequest, PlanState, RunState};
use crate::config::{PoseUmDeg, ServoConfig};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `POST /api/targets`: capture a desired image at the current pose and keep it under a name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TargetRequest {
    /// 1 to 64 characters: letters, digits, `.`, `_` and `-`, starting with a letter or digit.
    pub name: Option<String>,
    /// Frames averaged (n*, eq. 16).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub frames: Option<u32>,
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    /// The accuracy asked of the target's part of the bound, per axis (µm, degrees; each > 0):
    /// the reply's `frames_needed` says how many frames reach it.
    pub accuracy: Option<super::BoundUmDeg>,
    /// Replace a target of the same name (false: 409 when it exists).
    pub replace: Option<bool>,
}

/// A stored target: where it was captured, how, and its precision bound.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TargetInfo {
    pub name: String,
    /// Unix time, seconds.
    pub captured_at: f64,
    pub pose: PoseUmDeg,
    pub frames: u32,
    pub median_window: Option<usize>,
    pub gaussian_sigma: Option<f64>,
    pub width: u32,
    pub height: u32,
    /// For the server's default run settings, with the noise known when it was captured.
    pub precision_bound: Option<super::BoundUmDeg>,
    /// That bound's parts: the target's own (repeating on every visit), the current images'
    /// and the stage's.
    #[serde(default)]
    pub bound_parts: Option<super::BoundPartsUmDeg>,
    /// How many frames reach the accuracy asked at capture (or the repeatability).
    #[serde(default)]
    pub frames_needed: Option<super::FramesNeeded>,
    /// `/api/targets/{name}/image.png`.
    pub image: String,
}

/// `GET /api/targets`, by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TargetList {
    pub targets: Vec<TargetInfo>,
}

/// `POST /api/runs`: a stored target to servo to (absent: the desired image in memory), and
/// the servo settings that override the server's defaults, in one flat object; any other field
/// is refused by name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, JsonSchema)]
pub struct RunRequest {
    pub target: Option<String>,
    #[serde(flatten)]
    pub servo: ServoConfig,
}

/// By hand, because serde's `flatten` cannot refuse unknown fields: `target` is taken out as
/// the keys go by, and every other key goes on to [`ServoConfig`]'s own strict reading through
/// the same map (so that an error's path still names the field).
impl<'de> Deserialize<'de> for RunRequest {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = RunRequest;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object of servo settings and target")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<RunRequest, A::Error> {
                let mut rest = WithoutTarget { map, target: None };
                let servo = ServoConfig::deserialize(serde::de::value::MapAccessDeserializer::new(&mut rest))?;
                Ok(RunRequest { target: rest.target, servo })
            }
        }
        d.deserialize_map(Visit)
    }
}

/// A map with its `target` entry taken out as it is read.
struct WithoutTarget<A> {
    map: A,
    target: Option<String>,
}

impl<'de, A: serde::de::MapAccess<'de>> serde::de::MapAccess<'de> for &mut WithoutTarget<A> {
    type Error = A::Error;
    fn next_key_seed<K: serde::de::DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        use serde::de::IntoDeserializer;
        loop {
            match self.map.next_key::<String>()? {
                Some(k) if k == "target" => {
                    self.target = self.map.next_value::<Option<TargetName>>()?.map(|t| t.0);
                }
                Some(k) => return seed.deserialize(k.into_deserializer()).map(Some),
                None => return Ok(None),
            }
        }
    }
    fn next_value_seed<V: serde::de::DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

/// A target's name: a string, or an error that says so.
struct TargetName(String);

impl<'de> Deserialize<'de> for TargetName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl serde::de::Visitor<'_> for Visit {
            type Value = TargetName;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a target's name, a string")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<TargetName, E> {
                Ok(TargetName(v.to_string()))
            }
        }
        d.deserialize_str(Visit)
    }
}

/// One step of a plan: a visit to a stored target, or a move; then an optional dwell.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlanStep {
    /// Servo to this stored target (a run, recorded as any other and linked to the plan).
    pub target: Option<String>,
    /// Before the run, move the stage to the pose the target was captured at (open loop), for
    /// targets outside each other's convergence domain (false: servo from where the stage is).
    pub approach: Option<bool>,
    /// This visit's servo settings over the plan's (`servo`) and the server's.
    pub servo: Option<ServoConfig>,
    /// Or move the stage, as `POST /api/stage/move` does (absolute, or `relative`).
    #[serde(rename = "move")]
    pub move_to: Option<MoveRequest>,
    /// Seconds to wait after the step, the stage at rest.
    pub dwell_s: Option<f64>,
}

/// `POST /api/plans`: steps run in order on the control thread, `repeat` times.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlanRequest {
    /// A label for the operator (up to 200 characters).
    pub name: Option<String>,
    pub steps: Vec<PlanStep>,
    /// Passes over the steps (1).
    #[serde(default, deserialize_with = "crate::config::ranges::opt_int")]
    pub repeat: Option<u32>,
    /// When a step fails (a run that does not converge, a move refused): "stop" the plan
    /// (default) or "continue" with the next step.
    pub on_failure: Option<String>,
    /// Servo settings for every visit, over the server's defaults.
    pub servo: Option<ServoConfig>,
}

/// A plan's progress: in `GET /api/state` (`plan`, `last_plan`), on the stream (`type: plan`),
/// and in its record.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanInfo {
    pub id: i64,
    pub name: Option<String>,
    pub state: PlanState,
    pub detail: String,
    /// Steps per pass and passes.
    pub steps: u32,
    pub repeat: u32,
    /// The step being run (or the last one), 1-based: pass `pass`, step `step` of it.
    pub pass: u32,
    pub step: u32,
    /// Steps finished (of `total` = steps × repeat), and how many of them failed.
    pub done: u32,
    pub total: u32,
    pub failed: u32,
    /// The run in progress, or the last one the plan started.
    pub run_id: Option<i64>,
}

/// `GET /api/plans/{id}` and the entries of `GET /api/plans`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanRecord {
    pub id: i64,
    pub created_at: f64,
    pub ended_at: Option<f64>,
    /// The plan as posted (as the server read it: every field, null where not given).
    pub request: Option<PlanRequest>,
    pub progress: PlanInfo,
    /// Its runs in order.
    pub runs: Vec<i64>,
}

/// `GET /api/plans`, newest first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanList {
    pub plans: Vec<PlanRecord>,
    pub next_before: Option<i64>,
}

/// One visit of a target in a plan: its run and how it ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Visit {
    pub run_id: i64,
    pub pass: u32,
    pub step: u32,
    pub state: RunState,
    pub iterations: u64,
    /// From the run's start to its recorded end, seconds.
    pub duration_s: Option<f64>,
    /// Final stage pose minus the target's pose.
    pub final_error: Option<PoseUmDeg>,
    /// The stage's pose at the end.
    pub final_pose: Option<PoseUmDeg>,
}

/// One target's visits and the spread of their final poses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TargetSummary {
    pub target: String,
    pub visits: Vec<Visit>,
    /// Visits that converged: the repeatability is theirs.
    pub converged: u32,
    /// Sample standard deviation (n − 1) of the converged visits' final poses, per axis
    /// (null with fewer than two).
    pub repeatability_std: Option<PoseUmDeg>,
    /// Largest minus smallest final pose of the converged visits, per axis.
    pub repeatability_range: Option<PoseUmDeg>,
    /// Mean final error of the converged visits (the bias against the target's pose).
    pub mean_final_error: Option<PoseUmDeg>,
    pub median_iterations: Option<f64>,
    pub median_duration_s: Option<f64>,
    /// The visits' precision bound by its parts (the first converged visit's): `desired` is the
    /// target's own offset, shared by every visit and so not in `repeatability_std`;
    /// `repeatability` is how far the visits' true poses scatter; the poses a stage reports
    /// scatter by less (√(current² + stage²/2)) where it reports where it was sent rather than
    /// where it landed.
    #[serde(default)]
    pub bound_parts: Option<super::BoundPartsUmDeg>,
}

/// `GET /api/plans/{id}/summary`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PlanSummary {
    pub plan: PlanInfo,
    pub targets: Vec<TargetSummary>,
}
