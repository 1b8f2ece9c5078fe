//! Scenario files (`photoservo scenario FILE`): the initial and desired poses, trials, success
//! targets, and the lab and servo sections; raw ([`ScenarioFile`]) and validated ([`Scenario`]).

use super::calibration::{CalibrateConfig, FlatFieldConfig, FlatPlan, Plan};
use super::choices::Method;
use super::lab::{Lab, LabConfig};
use super::ranges as r;
use super::servo::{ServoConfig, ServoSettings};
use super::units::PoseUmDeg;
use super::validate::{ConfigError, err, int, nonneg, toml_error};
use photoservo_core::Pose;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Success targets of a scenario, per axis (µm, degrees); a trial succeeds when it converged
/// and |final error| ≤ max(target, bound_factor × precision bound) on every axis.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessConfig {
    pub target: Option<PoseUmDeg>,
    pub bound_factor: Option<f64>,
}

/// A scenario file.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioFile {
    pub description: Option<String>,
    pub method: Option<String>,
    /// The initial stage pose (absolute); with trials, the half-widths of the uniform draw.
    pub initial: Option<PoseUmDeg>,
    /// The desired stage pose (absolute), where I* is captured (default zero).
    pub desired: Option<PoseUmDeg>,
    pub trials: Option<usize>,
    pub seed: Option<u64>,
    /// A bench file ([`BenchFile`], relative to this file) whose `[lab]` this file's `[lab]` is
    /// laid over.
    pub bench: Option<PathBuf>,
    pub success: SuccessConfig,
    /// Calibrate the bench ([`crate::calibrate`]) at the desired pose before the run, and
    /// servo with the calibrated belief instead of `[lab.believed]`.
    pub calibrate: Option<CalibrateConfig>,
    /// Measure the optics' flat field ([`crate::flat`]) at the desired pose before the run (after
    /// the calibration, when there is one), and servo with it.
    pub flat_field: Option<FlatFieldConfig>,
    pub lab: LabConfig,
    pub servo: ServoConfig,
}

/// A bench file: the simulated bench alone, a `[lab]` that scenarios lay their own over
/// (`configs/benches/real.toml`: the seed's real bench).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BenchFile {
    pub description: Option<String>,
    pub lab: LabConfig,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub description: String,
    pub initial: Pose,
    pub desired: Pose,
    pub trials: usize,
    pub seed: u64,
    pub target: [f64; 6],
    pub success_bound_factor: f64,
    pub lab: Lab,
    pub servo: ServoSettings,
    /// Calibrate first, when set.
    pub calibrate: Option<Plan>,
    /// Then measure the flat field, when set.
    pub flat_field: Option<FlatPlan>,
}

/// The seed-fig5 accuracy targets of issue 2: a tenth of the seed's simulated accuracy,
/// floored at the stage's resolution (µm, degrees).
pub const SEED_FIG5_TARGET: [f64; 6] = [0.046, 0.024, 0.52, 0.0012, 0.003, 0.0001];

impl ScenarioFile {
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| toml_error(text, &e))
    }

    /// Reads the scenario file at `path` and lays its `[lab]` over its bench's: `bench` when
    /// given (a command line's), else the file's own `bench` (relative to the file). Errors
    /// name the field, prefixed `bench: ` for one in the bench file.
    pub fn load(path: &Path, bench: Option<&Path>) -> Result<Self, ConfigError> {
        Self::load_with(path, bench, &[])
    }

    /// As [`ScenarioFile::load`], with fields set by their dotted names first (`photoservo
    /// sweep --set servo.lambda=0.3`): each value replaces the file's, and the result is read and
    /// judged as the file itself is (an unknown name or a bad value is named).
    pub fn load_with(path: &Path, bench: Option<&Path>, sets: &[(String, toml::Value)]) -> Result<Self, ConfigError> {
        let read = |p: &Path, field: &str| {
            std::fs::read_to_string(p)
                .map_err(|e| ConfigError { field: field.into(), message: format!("cannot read {}: {e}", p.display()) })
        };
        let mut text = read(path, "file")?;
        if !sets.is_empty() {
            let mut table: toml::Table = toml::from_str(&text).map_err(|e| toml_error(&text, &e))?;
            for (name, value) in sets {
                set_dotted(&mut table, name, value.clone())?;
            }
            text = toml::to_string(&table).map_err(|e| ConfigError {
                field: "file".into(),
                message: format!("cannot write the scenario back: {e}"),
            })?;
        }
        let mut sf = Self::parse(&text)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let bench = match (bench, &sf.bench) {
            (Some(b), _) => Some(b.to_path_buf()),
            (None, Some(b)) => Some(base.join(b)),
            (None, None) => None,
        };
        if let Some(b) = bench {
            let text = read(&b, "bench")?;
            let bf: BenchFile = toml::from_str(&text).map_err(|e| {
                let e = toml_error(&text, &e);
                ConfigError {
                    field: format!("bench: {}", e.field),
                    message: format!("{} ({})", e.message, b.display()),
                }
            })?;
            sf.lab = sf.lab.over(&bf.lab)?;
            sf.bench = Some(b);
        }
        Ok(sf)
    }

    pub fn resolve(&self, base: &Path) -> Result<Scenario, ConfigError> {
        let method = Method::parse(self.method.as_deref().unwrap_or("default"), "method")?;
        let method = self.servo.method_or(method);
        let initial = self.initial.unwrap_or_default();
        initial.check_finite("initial")?;
        let desired = self.desired.unwrap_or_default();
        desired.check_finite("desired")?;
        let mut lab = self.lab.resolve(base)?;
        lab.focus_at(&desired.to_pose());
        for (name, p) in [("initial", initial.to_pose()), ("desired", desired.to_pose())] {
            if let Err(e) = lab.limits.check(&p) {
                let axis = match &e {
                    photoservo_hw::StageError::OutOfTravel { axis, .. } => *axis,
                    _ => "x",
                };
                let i = photoservo_core::pose::AXES.iter().position(|a| *a == axis).unwrap_or(0);
                return err(&format!("{name}.{}", PoseUmDeg::FIELDS[i]), e.to_string());
            }
        }
        let trials = int(self.trials, 1, r::TRIALS, "trials")?;
        let target = self.success.target.unwrap_or(PoseUmDeg::from_array(SEED_FIG5_TARGET));
        target.check_positive("success.target")?;
        Ok(Scenario {
            description: self.description.clone().unwrap_or_default(),
            initial: initial.to_pose(),
            desired: desired.to_pose(),
            trials,
            seed: self.seed.unwrap_or(1),
            target: target.to_array(),
            success_bound_factor: nonneg(self.success.bound_factor.unwrap_or(0.0), "success.bound_factor")?,
            calibrate: match &self.calibrate {
                Some(c) => Some(c.resolve("calibrate.", std::time::Duration::from_secs_f64(lab.settle_timeout_s))?),
                None => None,
            },
            flat_field: match &self.flat_field {
                Some(c) => Some(c.resolve("flat_field.", std::time::Duration::from_secs_f64(lab.settle_timeout_s))?),
                None => None,
            },
            servo: {
                let servo = self.servo.resolve(method, "servo.")?;
                servo.check_bench(&lab.believed, "servo.")?;
                servo
            },
            lab,
        })
    }
}

/// Sets `name` (dotted: `lab.sensor.noise_sigma`) in `table`, creating the tables on the way;
/// a name through a value that is not a table is refused naming it.
pub fn set_dotted(table: &mut toml::Table, name: &str, value: toml::Value) -> Result<(), ConfigError> {
    let parts: Vec<&str> = name.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(ConfigError {
            field: name.into(),
            message: "not a field's dotted name (e.g. servo.lambda)".into(),
        });
    }
    let mut t = table;
    for (i, p) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(inner) => inner,
            _ => {
                return Err(ConfigError {
                    field: parts[..=i].join("."),
                    message: format!("is a value, not a table: {name} cannot be set"),
                });
            }
        };
    }
    t.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}
