//! `photoservo scenario`: a whole servo task, headless, in the simulated lab.
//!
//! Capture I* at the desired pose (n* frames), move to the initial pose, run the loop to its
//! end, report the final pose error (stage pose minus desired pose), the precision bound, the
//! image error and the timings. With several trials, the initial poses are drawn uniformly
//! within ±|initial| of the desired pose per axis (seeded), and the report adds the success rate.

use crate::config::{Method, PoseUmDeg, Scenario};
use crate::servo_loop::{self, Control, Iteration, LoopConfig, Outcome, Processing, Processor};
use crate::sim;
use photoservo_core::criteria::Monitor;
use photoservo_core::servo::Servo;
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::rng::Rng;
use photoservo_hw::{Camera, Stage};
use serde_json::{Value, json};
use std::io::IsTerminal;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The result of one trial.
#[derive(Clone, Debug)]
pub struct TrialResult {
    pub initial: Pose,
    pub outcome: Outcome,
    pub iterations: usize,
    /// Stage pose minus desired pose at the end, SI.
    pub final_error: Pose,
    pub bound: [f64; 6],
    pub image_error_rms: f64,
    pub ms_per_iteration_median: f64,
    pub compute_ms_median: f64,
    pub success: bool,
    pub telemetry: Vec<Iteration>,
    /// The error images I − I* of the iterations asked for (`--at`), by iteration.
    pub error_images: Vec<(usize, ImageF32)>,
    /// The calibration run before the servo, when asked for (its JSON).
    pub calibration: Option<Value>,
}

/// Per-frame noise σ the precision bound assumes: configured, or the simulated sensor's σ
/// with 8-bit quantisation counted as noise of variance 1/12.
pub fn bound_sigma(sc: &Scenario) -> f64 {
    sc.servo.noise_sigma.unwrap_or_else(|| (sc.lab.sensor.noise_sigma.powi(2) + 1.0 / 12.0).sqrt())
}

pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Runs one trial from `initial`.
pub fn run_trial(
    sc: &Scenario,
    texture: Arc<photoservo_core::render::Texture>,
    initial: Pose,
    trial: usize,
    capture: &[usize],
) -> anyhow::Result<TrialResult> {
    let lab = &sc.lab;
    let seed = lab.sensor_seed.wrapping_add(sc.seed.wrapping_mul(1000)).wrapping_add(trial as u64);
    let (mut stage, mut cam) = sim::devices(lab, texture, sc.desired, seed);
    let (w, h) = cam.size();
    let processing = Processing { median_window: sc.servo.median_window, gaussian_sigma: sc.servo.gaussian_sigma };
    let mut proc = Processor::new(w, h, processing);
    stage.move_to(&sc.desired)?;
    stage.wait_settled(Duration::from_secs_f64(lab.settle_timeout_s))?;
    // Calibrate at the desired pose first when asked: the servo then believes the fit.
    let mut believed = lab.believed;
    let mut calibration = None;
    if let Some(plan) = &sc.calibrate {
        let nominal = crate::calibrate::Nominal::believed(lab);
        let c = crate::calibrate::calibrate(&mut stage, &mut cam, &nominal, plan, &mut || false)
            .map_err(|e| anyhow::anyhow!("calibration: {e}"))?;
        believed = c.geometry;
        calibration = Some(c.json());
    }
    let desired_img: ImageF32 = proc.acquire(&mut cam, sc.servo.desired_frames)?.clone();
    let q_star = stage.pose()?;
    if lab.dust_fraction > 0.0 {
        cam.set_effect(Some(Box::new(photoservo_hw::sim_camera::Dust::new(w, h, lab.dust_fraction, seed))));
    }
    let mut servo = Servo::new(sc.servo.params, believed, &desired_img, q_star);
    let bound_far = servo.precision_bound(bound_sigma(sc), sc.servo.frames, sc.servo.desired_frames);
    // The final images average frames_fine frames: their bound is the one the result is held to.
    let bound = servo.precision_bound(bound_sigma(sc), sc.servo.frames_fine, sc.servo.desired_frames);
    stage.move_to(&initial)?;
    stage.wait_settled(Duration::from_secs_f64(lab.settle_timeout_s))?;
    let mut monitor = Monitor::new(sc.servo.stop, sc.servo.divergence);
    let cfg = LoopConfig {
        frames: sc.servo.frames,
        bound: bound_far,
        frames_fine: sc.servo.frames_fine,
        bound_fine: bound,
        settle_timeout: Duration::from_secs_f64(lab.settle_timeout_s),
    };
    let mut telemetry = Vec::with_capacity(sc.servo.stop.max_iterations);
    let mut error_images = Vec::new();
    let outcome = servo_loop::run(
        &mut stage,
        &mut cam,
        &mut servo,
        &mut monitor,
        &mut proc,
        &cfg,
        &mut |it, img| {
            telemetry.push(*it);
            if capture.contains(&it.iteration) {
                let mut e = img.clone();
                e.data.iter_mut().zip(&desired_img.data).for_each(|(c, d)| *c -= d);
                error_images.push((it.iteration, e));
            }
            Control::Continue
        },
        &mut || Control::Continue,
    );
    let final_pose = stage.pose()?;
    let final_error = final_pose.minus(&sc.desired);
    // Image error of the final pose, as the loop would see it.
    let final_img = proc.acquire(&mut cam, sc.servo.frames_fine)?;
    // As the servo measures it: after the photometric fit when the model is on.
    let image_error_rms = if sc.servo.params.photometric {
        let (a, b) = photoservo_core::servo::affine_fit_bounded(final_img, servo.desired(), &servo.roi(), None);
        photoservo_core::servo::roi_rms_affine(final_img, servo.desired(), &servo.roi(), a, b)
    } else {
        photoservo_core::servo::roi_rms(final_img, servo.desired(), &servo.roi())
    };
    let mut total: Vec<f64> = telemetry.iter().map(|i| i.total_ms).collect();
    let mut compute: Vec<f64> = telemetry.iter().map(|i| i.compute_ms).collect();
    let err = final_error.to_um_deg();
    let bound_edge = Pose::from_array(bound).to_um_deg();
    let success = matches!(outcome, Outcome::Converged(_))
        && (0..6).all(|i| err[i].abs() <= sc.target[i].max(sc.success_bound_factor * bound_edge[i]));
    Ok(TrialResult {
        initial,
        iterations: telemetry.len(),
        outcome,
        final_error,
        bound,
        image_error_rms,
        ms_per_iteration_median: median(&mut total),
        compute_ms_median: median(&mut compute),
        success,
        telemetry,
        error_images,
        calibration,
    })
}

/// The initial pose of trial k: the file's pose for a single trial, else a uniform draw within
/// ±|initial - desired| around the desired pose, kept inside the travel.
pub fn initial_pose(sc: &Scenario, rng: &mut Rng) -> Pose {
    if sc.trials == 1 {
        return sc.initial;
    }
    let half = sc.initial.minus(&sc.desired).to_array();
    let d = sc.desired.to_array();
    let mut q = [0.0; 6];
    for i in 0..6 {
        let v = d[i] + rng.range(-half[i].abs(), half[i].abs());
        q[i] = v.clamp(sc.lab.limits.min[i], sc.lab.limits.max[i]);
    }
    Pose::from_array(q)
}

pub struct Report {
    pub trials: Vec<TrialResult>,
    pub method: Method,
    pub name: String,
}

/// Runs every trial; `capture` names the iterations whose error images each trial keeps.
pub fn run(sc: &Scenario, name: &str, capture: &[usize]) -> anyhow::Result<Report> {
    let texture = Arc::new(sim::texture(&sc.lab)?);
    let mut rng = Rng::new(sc.seed ^ 0x0712_1A15);
    let tty = std::io::stderr().is_terminal() && sc.trials > 1;
    let start = Instant::now();
    let mut trials = Vec::with_capacity(sc.trials);
    for k in 0..sc.trials {
        let initial = initial_pose(sc, &mut rng);
        trials.push(run_trial(sc, texture.clone(), initial, k, capture)?);
        if tty {
            let done = k + 1;
            let ok = trials.iter().filter(|t| t.success).count();
            let left = start.elapsed().as_secs_f64() / done as f64 * (sc.trials - done) as f64;
            eprint!("\rtrials {done}/{}  success {ok}/{done}  ~{left:.0} s left   ", sc.trials);
        }
    }
    if tty {
        eprintln!();
    }
    Ok(Report { trials, method: sc.servo.method, name: name.to_string() })
}

fn pose_json(a: [f64; 6]) -> Value {
    let p = PoseUmDeg::from_array(a);
    let f = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    json!({"x_um": f(p.x_um), "y_um": f(p.y_um), "z_um": f(p.z_um), "rx_deg": f(p.rx_deg), "ry_deg": f(p.ry_deg), "rz_deg": f(p.rz_deg)})
}

impl Report {
    pub fn json(&self) -> Value {
        let first = &self.trials[0];
        let trial_json = |t: &TrialResult| {
            let mut v = json!({
                "converged": matches!(t.outcome, Outcome::Converged(_)),
                "outcome": t.outcome.name(),
                "outcome_detail": t.outcome.detail(),
                "success": t.success,
                "iterations": t.iterations,
                "initial": pose_json(t.initial.to_um_deg()),
                "final_error": pose_json(t.final_error.to_um_deg()),
                "precision_bound": pose_json(Pose::from_array(t.bound).to_um_deg()),
                "image_error_rms": t.image_error_rms,
                "ms_per_iteration_median": t.ms_per_iteration_median,
                "compute_ms_median": t.compute_ms_median,
            });
            if let Some(c) = &t.calibration {
                v["calibration"] = c.clone();
            }
            v
        };
        if self.trials.len() == 1 {
            let mut v = trial_json(first);
            v["method"] = json!(self.method.name());
            v["scenario"] = json!(self.name);
            return v;
        }
        let n = self.trials.len();
        let mut abs_err = [0.0; 6];
        let mut max_err = [0.0f64; 6];
        for i in 0..6 {
            let mut col: Vec<f64> = self.trials.iter().map(|t| t.final_error.to_um_deg()[i].abs()).collect();
            max_err[i] = col.iter().cloned().fold(0.0, f64::max);
            abs_err[i] = median(&mut col);
        }
        let mut its: Vec<f64> = self.trials.iter().map(|t| t.iterations as f64).collect();
        let mut rms: Vec<f64> = self.trials.iter().map(|t| t.image_error_rms).collect();
        let mut ms: Vec<f64> = self.trials.iter().flat_map(|t| t.telemetry.iter().map(|i| i.total_ms)).collect();
        let mut cms: Vec<f64> = self.trials.iter().flat_map(|t| t.telemetry.iter().map(|i| i.compute_ms)).collect();
        json!({
            "scenario": self.name,
            "method": self.method.name(),
            "trials": n,
            "converged": self.trials.iter().all(|t| matches!(t.outcome, Outcome::Converged(_))),
            "converged_count": self.trials.iter().filter(|t| matches!(t.outcome, Outcome::Converged(_))).count(),
            "success_rate": self.trials.iter().filter(|t| t.success).count() as f64 / n as f64,
            "iterations": median(&mut its.clone()),
            "iterations_median": median(&mut its),
            "final_error": pose_json(abs_err),
            "final_error_max": pose_json(max_err),
            "precision_bound": pose_json(Pose::from_array(first.bound).to_um_deg()),
            "image_error_rms": median(&mut rms),
            "ms_per_iteration_median": median(&mut ms),
            "compute_ms_median": median(&mut cms),
            "per_trial": self.trials.iter().map(trial_json).collect::<Vec<_>>(),
        })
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
            t.image_error_rms, t.ms_per_iteration_median, t.compute_ms_median
        );
        s
    }

    /// Per-iteration telemetry as CSV (one row per iteration, all trials).
    pub fn csv(&self, period_s: f64) -> String {
        use std::fmt::Write;
        let mut s = String::from(
            "trial,iteration,t_s,level,x_um,y_um,z_um,rx_deg,ry_deg,rz_deg,err_x_um,err_y_um,err_z_um,err_rx_deg,err_ry_deg,err_rz_deg,\
             vx_um_s,vy_um_s,vz_um_s,vrx_deg_s,vry_deg_s,vrz_deg_s,image_error_rms,mu,motion_px,compute_ms,total_ms\n",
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
                let _ = writeln!(
                    s,
                    ",{:.6},{:e},{:.6},{:.4},{:.4}",
                    it.report.rms, it.report.mu, it.report.motion_px, it.compute_ms, it.total_ms
                );
            }
        }
        s
    }
}
