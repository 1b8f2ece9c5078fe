//! The report of a study: one trial's JSON, the summary computed from the per-trial results
//! alone ([`summary_json`], shared with `photoservo merge`), the table, the telemetry CSV.

use super::{Report, TrialResult, median};
use crate::config::PoseUmDeg;
use crate::servo_loop::Outcome;
use photoservo_core::Pose;
use serde_json::{Value, json};

fn pose_json(a: [f64; 6]) -> Value {
    let p = PoseUmDeg::from_array(a);
    let f = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    json!({"x_um": f(p.x_um), "y_um": f(p.y_um), "z_um": f(p.z_um), "rx_deg": f(p.rx_deg), "ry_deg": f(p.ry_deg), "rz_deg": f(p.rz_deg)})
}

/// One trial as the report states it.
fn trial_json(t: &TrialResult) -> Value {
    let mut v = json!({
        "trial": t.index,
        "converged": matches!(t.outcome, Outcome::Converged(_)),
        "outcome": t.outcome.name(),
        "outcome_detail": t.outcome.detail(),
        "success": t.success,
        "iterations": t.iterations,
        "initial": pose_json(t.initial.to_um_deg()),
        "final_error": pose_json(t.final_error.to_um_deg()),
        "precision_bound": pose_json(Pose::from_array(t.bound).to_um_deg()),
        "bound_parts": {
            "current": pose_json(Pose::from_array(t.bound_parts.current).to_um_deg()),
            "desired": pose_json(Pose::from_array(t.bound_parts.desired).to_um_deg()),
            "stage": pose_json(Pose::from_array(t.bound_parts.stage).to_um_deg()),
        },
        "image_error_rms": t.image_error_rms,
        "ms_per_iteration_median": t.timing_median.total_ms,
        "compute_ms_median": t.timing_median.compute_ms,
        "timing_ms_median": timing_json(&t.timing_median),
        "time_to_position_s": t.seconds,
        "limit_s": t.limit_seconds,
        "time_over_limit": t.limit_seconds.map(|l| t.seconds / l),
        "stale_frames": t.stale_frames,
    });
    if let Some(c) = &t.calibration {
        v["calibration"] = c.clone();
    }
    if let Some(f) = &t.flat_field {
        v["flat_field"] = serde_json::json!(f);
    }
    if let Some(c) = &t.end_check {
        let spread: serde_json::Map<String, Value> = ["x", "y", "z", "rx", "ry", "rz"]
            .iter()
            .zip(c.spread_over_expected)
            .map(|(k, r)| (k.to_string(), if r.is_finite() { json!(r) } else { Value::Null }))
            .collect();
        v["end_check"] = json!({
            "optimistic": !c.optimistic().is_empty(),
            "iterations": c.iterations,
            "frames": c.frames,
            "spread_over_expected": spread,
        });
    }
    v
}

/// The report of a study from its per-trial results alone (so that shards merged by
/// `photoservo merge` summarise exactly as one run does): one trial is reported as itself;
/// several as the success rate, the medians and maxima of |final error| per axis, the median
/// iterations and image error, the first trial's precision bound, and the median over trials
/// of each trial's median time per iteration.
pub fn summary_json(name: &str, method: &str, per_trial: &[Value]) -> Value {
    if per_trial.len() == 1 {
        let mut v = per_trial[0].clone();
        if let Some(o) = v.as_object_mut() {
            o.remove("trial");
        }
        v["method"] = json!(method);
        v["scenario"] = json!(name);
        return v;
    }
    study_json(name, method, per_trial)
}

/// The summary of any number of trials, with their list (see [`summary_json`]).
fn study_json(name: &str, method: &str, per_trial: &[Value]) -> Value {
    let n = per_trial.len();
    let num = |t: &Value, k: &str| t[k].as_f64().unwrap_or(f64::NAN);
    let mut abs_err = [f64::NAN; 6];
    let mut max_err = [f64::NAN; 6];
    for (i, axis) in PoseUmDeg::FIELDS.iter().enumerate() {
        let mut col: Vec<f64> =
            per_trial.iter().map(|t| t["final_error"][axis].as_f64().unwrap_or(f64::NAN).abs()).collect();
        if n > 0 {
            max_err[i] = col.iter().cloned().fold(0.0, f64::max);
            abs_err[i] = median(&mut col);
        }
    }
    let honesty = honesty(per_trial);
    let col = |k: &str| per_trial.iter().map(|t| num(t, k)).collect::<Vec<f64>>();
    let count = |f: &dyn Fn(&Value) -> bool| per_trial.iter().filter(|t| f(t)).count();
    let converged = count(&|t| t["converged"] == true);
    let mut its = col("iterations");
    json!({
        "scenario": name,
        "method": method,
        "trials": n,
        "converged": n > 0 && converged == n,
        "converged_count": converged,
        "success_rate": if n > 0 { json!(count(&|t| t["success"] == true) as f64 / n as f64) } else { Value::Null },
        "iterations": finite(median(&mut its.clone())),
        "iterations_median": finite(median(&mut its)),
        "final_error": pose_json(abs_err),
        "final_error_max": pose_json(max_err),
        "precision_bound": per_trial.first().map(|t| t["precision_bound"].clone()).unwrap_or(Value::Null),
        "honesty": honesty,
        "image_error_rms": finite(median(&mut col("image_error_rms"))),
        "ms_per_iteration_median": finite(median(&mut col("ms_per_iteration_median"))),
        "compute_ms_median": finite(median(&mut col("compute_ms_median"))),
        "time_to_position_s_median": finite(median(&mut col("time_to_position_s"))),
        "time_over_limit_median": finite(median(&mut col("time_over_limit").into_iter().filter(|v| v.is_finite()).collect::<Vec<_>>())),
        // Per phase, the median over the trials of each trial's median.
        "timing_ms_median": timing_summary(per_trial),
        "per_trial": per_trial,
    })
}

/// A trial's median timing per phase, ms, by the phase names of [`crate::servo_loop::Timing`].
fn timing_json(t: &crate::servo_loop::Timing) -> Value {
    let mut m = serde_json::Map::new();
    use crate::servo_loop::Timing;
    for (p, v) in Timing::PHASES.iter().zip(t.phases()).chain(Timing::PARTS.iter().zip(t.parts())) {
        m.insert((*p).into(), finite(v));
    }
    m.insert("total".into(), finite(t.total_ms));
    Value::Object(m)
}

/// Per phase, the median over the trials of their medians.
fn timing_summary(per_trial: &[Value]) -> Value {
    let mut m = serde_json::Map::new();
    use crate::servo_loop::Timing;
    for p in Timing::PHASES.iter().chain(&Timing::PARTS).chain(&["total"]) {
        let mut v: Vec<f64> = per_trial.iter().filter_map(|t| t["timing_ms_median"][*p].as_f64()).collect();
        m.insert((*p).into(), finite(median(&mut v)));
    }
    Value::Object(m)
}

/// Whether the trials' precision bounds tell the truth: per axis, over the converged trials, the
/// RMS and the mean of final error / bound (an honest bound: RMS about 1, mean about 0, the same
/// sign over every start meaning a bias the bound does not count), and the fraction of trials
/// within 3 bounds on all six axes. Null without a converged trial.
fn honesty(per_trial: &[Value]) -> Value {
    let ratios: Vec<[f64; 6]> = per_trial
        .iter()
        .filter(|t| t["converged"] == true)
        .map(|t| {
            let mut r = [f64::NAN; 6];
            for (i, a) in PoseUmDeg::FIELDS.iter().enumerate() {
                let (e, b) = (t["final_error"][a].as_f64(), t["precision_bound"][a].as_f64());
                if let (Some(e), Some(b)) = (e, b) {
                    r[i] = if b > 0.0 && b.is_finite() { e / b } else { f64::NAN };
                }
            }
            r
        })
        .collect();
    if ratios.is_empty() {
        return Value::Null;
    }
    let per_axis = |f: &dyn Fn(&[f64]) -> f64| {
        let mut out = [f64::NAN; 6];
        for (i, o) in out.iter_mut().enumerate() {
            let col: Vec<f64> = ratios.iter().map(|r| r[i]).filter(|v| v.is_finite()).collect();
            if !col.is_empty() {
                *o = f(&col);
            }
        }
        pose_json(out)
    };
    let within = ratios.iter().filter(|r| r.iter().all(|v| !v.is_finite() || v.abs() <= 3.0)).count();
    let checked: Vec<&Value> = per_trial.iter().filter_map(|t| t.get("end_check")).collect();
    let flagged = checked.iter().filter(|c| c["optimistic"] == true).count();
    json!({
        "trials": ratios.len(),
        "rms_error_over_bound": per_axis(&|c| (c.iter().map(|v| v * v).sum::<f64>() / c.len() as f64).sqrt()),
        "mean_error_over_bound": per_axis(&|c| c.iter().sum::<f64>() / c.len() as f64),
        "within_3_bounds": within as f64 / ratios.len() as f64,
        // The trials whose own end check called the bound optimistic (of those checked).
        "end_check_optimistic": if checked.is_empty() { Value::Null } else { json!(flagged as f64 / checked.len() as f64) },
    })
}

fn finite(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

impl Report {
    /// The report; a shard's also says which slice it holds (`shard`: index, count, the
    /// study's trials), which `photoservo merge` reads.
    pub fn json(&self) -> Value {
        let per_trial: Vec<Value> = self.trials.iter().map(trial_json).collect();
        match self.shard {
            None => summary_json(&self.name, self.method.name(), &per_trial),
            Some((s, total)) => {
                // A shard summarises its own slice, always as a list (one trial too, or none).
                let mut v = study_json(&self.name, self.method.name(), &per_trial);
                v["shard"] = json!({"index": s.index, "count": s.count, "trials": total});
                v
            }
        }
    }

    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let n = self.trials.len();
        let _ = writeln!(s, "scenario {}  (method {})", self.name, self.method.name());
        if n > 1 {
            let j = self.json();
            let _ = writeln!(
                s,
                "trials {n}: success rate {:.1}%, converged {}/{n}, median iterations {}",
                j["success_rate"].as_f64().unwrap_or(0.0) * 100.0,
                j["converged_count"],
                j["iterations_median"]
            );
            let _ =
                writeln!(s, "{:<4} {:>16} {:>16} {:>16}", "axis", "median |error|", "max |error|", "precision bound");
            let names = ["x", "y", "z", "rx", "ry", "rz"];
            for (i, name) in names.iter().enumerate() {
                let k = PoseUmDeg::FIELDS[i];
                let unit = if i < 3 { "um" } else { "deg" };
                let _ = writeln!(
                    s,
                    "{:<4} {:>12.5} {unit:<3} {:>12.5} {unit:<3} {:>12.5} {unit:<3}",
                    name,
                    j["final_error"][k].as_f64().unwrap_or(f64::NAN),
                    j["final_error_max"][k].as_f64().unwrap_or(f64::NAN),
                    j["precision_bound"][k].as_f64().unwrap_or(f64::NAN)
                );
            }
            let _ = writeln!(
                s,
                "image error RMS per pixel (median) {:.3}; ms per iteration (median) {:.2}, of which compute {:.2}",
                j["image_error_rms"].as_f64().unwrap_or(f64::NAN),
                j["ms_per_iteration_median"].as_f64().unwrap_or(f64::NAN),
                j["compute_ms_median"].as_f64().unwrap_or(f64::NAN)
            );
            return s;
        }
        let t = &self.trials[0];
        let _ = writeln!(
            s,
            "outcome {} ({}) after {} iterations; success: {}",
            t.outcome.name(),
            t.outcome.detail(),
            t.iterations,
            t.success
        );
        let _ = writeln!(s, "{:<4} {:>16} {:>16}", "axis", "final error", "precision bound");
        let e = t.final_error.to_um_deg();
        let b = Pose::from_array(t.bound).to_um_deg();
        for (i, name) in ["x", "y", "z", "rx", "ry", "rz"].iter().enumerate() {
            let unit = if i < 3 { "um" } else { "deg" };
            let _ = writeln!(s, "{:<4} {:>12.5} {unit:<3} {:>12.5} {unit:<3}", name, e[i], b[i]);
        }
        let _ = writeln!(
            s,
            "image error RMS per pixel {:.3}; ms per iteration (median) {:.2}, of which compute {:.2}",
            t.image_error_rms, t.timing_median.total_ms, t.timing_median.compute_ms
        );
        s
    }

    /// Per-iteration telemetry as CSV (one row per iteration, all trials).
    pub fn csv(&self, period_s: f64) -> String {
        use std::fmt::Write;
        let mut s = String::from(
            "trial,iteration,t_s,level,x_um,y_um,z_um,rx_deg,ry_deg,rz_deg,err_x_um,err_y_um,err_z_um,err_rx_deg,err_ry_deg,err_rz_deg,\
             vx_um_s,vy_um_s,vz_um_s,vrx_deg_s,vry_deg_s,vrz_deg_s,image_error_rms,mu,motion_px,compute_ms,total_ms,\
             pose_ms,acquire_ms,command_ms,motion_ms,wait_ms,exposure_ms,readout_ms,settle_ms,stale_frames\n",
        );
        for (k, t) in self.trials.iter().enumerate() {
            for it in &t.telemetry {
                let p = it.pose.to_um_deg();
                let e = it.pose_error.to_um_deg();
                let v = Pose::from_vector(&(it.report.step / period_s)).to_um_deg();
                let _ = write!(s, "{k},{},{:.6},{}", it.iteration, it.t_s, it.report.level);
                for x in p.iter().chain(e.iter()).chain(v.iter()) {
                    let _ = write!(s, ",{x:.9}");
                }
                let m = &it.timing;
                let _ = writeln!(
                    s,
                    ",{:.6},{:e},{:.6},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
                    it.report.rms,
                    it.report.mu,
                    it.report.motion_px,
                    m.compute_ms,
                    m.total_ms,
                    m.pose_ms,
                    m.acquire_ms,
                    m.command_ms,
                    m.motion_ms,
                    m.wait_ms,
                    m.exposure_ms,
                    m.readout_ms,
                    m.settle_ms,
                    it.stale_frames
                );
            }
        }
        s
    }
}
