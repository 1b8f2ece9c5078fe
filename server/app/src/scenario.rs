//! `photoservo scenario`: a whole servo task, headless, in the simulated lab.
//!
//! Capture I* at the desired pose (n* frames), move to the initial pose, run the loop to its
//! end, report the final pose error (stage pose minus desired pose), the precision bound, the
//! image error and the timings. With several trials, the initial poses are drawn uniformly
//! within ±|initial| of the desired pose per axis (seeded), and the report adds the success rate.
//!
//! A study's trials are independent: all initial poses are drawn first, in trial order, and
//! each trial's noise is seeded by its index, so that the trials may run on several threads
//! ([`RunOptions::jobs`]) or in slices on several machines ([`Shard`]) and give the same results
//! in the same order. The report's summary is computed from the per-trial results alone
//! ([`summary_json`]), so that merged shards summarise as one run does.

use crate::config::{Method, Scenario};
use crate::servo_loop::{self, Control, Iteration, LoopConfig, Outcome, Processing, Processor};
use crate::sim;
use photoservo_core::criteria::Monitor;
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::rng::Rng;
use photoservo_hw::{Camera, Stage};
use serde_json::Value;

mod report;
pub use report::summary_json;
use std::io::IsTerminal;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The result of one trial.
#[derive(Clone, Debug)]
pub struct TrialResult {
    /// The trial's index in the study (0-based): its seed and its place in the report.
    pub index: usize,
    pub initial: Pose,
    pub outcome: Outcome,
    pub iterations: usize,
    /// Stage pose minus desired pose at the end, SI.
    pub final_error: Pose,
    /// The bound the trial is held to (its final images'), and its parts.
    pub bound: [f64; 6],
    pub bound_parts: photoservo_core::precision::BoundParts,
    pub image_error_rms: f64,
    /// Per phase the median over the trial's iterations ([`crate::servo_loop::Timing`]): the
    /// report's `ms_per_iteration_median` is its total, `compute_ms_median` its compute.
    pub timing_median: crate::servo_loop::Timing,
    /// Time to position: from the loop's start to its end, seconds (the frames, the
    /// computations and the moves, on the paced lab's clock).
    pub seconds: f64,
    /// Frames refused as stale over the trial.
    pub stale_frames: u32,
    /// What the lab's stage and camera allow for this trial, seconds, when both are paced: the
    /// stage's travel from the start to the goal at its speed (one straight move), and two
    /// frames (one to see, one to confirm). None headless.
    pub limit_seconds: Option<f64>,
    pub success: bool,
    pub telemetry: Vec<Iteration>,
    /// The error images I − I* of the iterations asked for (`--at`), by iteration.
    pub error_images: Vec<(usize, ImageF32)>,
    /// The calibration run before the servo, when asked for (its JSON).
    pub calibration: Option<Value>,
    /// The flat field measured before the servo, when asked for.
    pub flat_field: Option<crate::flat::FlatFieldReport>,
    /// The trial's end against its bound, as the server checks a run's.
    pub end_check: Option<photoservo_core::precision::EndCheck>,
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
        let c = crate::calibrate::calibrate(&mut stage, &mut cam, &nominal, plan, &mut |_, _| false)
            .map_err(|e| anyhow::anyhow!("calibration: {e}"))?;
        believed = c.geometry;
        calibration = Some(c.json());
    }
    // Then the optics' flat field there, when asked: the servo then takes the shading out.
    let mut flat_field = None;
    if let Some(plan) = sc.flat_field.as_ref().or(sc.calibrate.as_ref().and_then(|c| c.flat_field.as_ref())) {
        let (fit, report) = crate::flat::measure(&mut stage, &mut cam, &believed, plan, &mut |_, _| false)?;
        believed.optics.flat_field = Some(fit.field);
        flat_field = Some(report);
    }
    let desired_img: ImageF32 = proc.acquire(&mut cam, sc.servo.desired_frames)?.clone();
    let q_star = stage.pose()?;
    if lab.dust_fraction > 0.0 {
        cam.set_effect(Some(Box::new(photoservo_hw::sim_camera::Dust::new(w, h, lab.dust_fraction, seed))));
    }
    let settle = Duration::from_secs_f64(lab.settle_timeout_s);
    let mut servo = crate::learn::build_servo(
        &sc.servo,
        believed,
        &desired_img,
        q_star,
        &mut stage,
        &mut cam,
        &mut proc,
        seed,
        settle,
        &mut || false,
    )?
    .expect("a trial is never halted");
    if processing.is_identity() && sc.servo.noise_model {
        servo.set_desired_noise(bound_sigma(sc), sc.servo.desired_frames);
    }
    let model = servo.bound_model(bound_sigma(sc), sc.servo.desired_frames, lab.stage_spread());
    let bound_far = model.total(sc.servo.frames);
    // The final images average frames_fine frames: their bound is the one the result is held to.
    let parts = model.parts(sc.servo.frames_fine);
    let bound = parts.total();
    stage.move_to(&initial)?;
    stage.wait_settled(Duration::from_secs_f64(lab.settle_timeout_s))?;
    let mut monitor = Monitor::new(sc.servo.stop, sc.servo.divergence);
    let cfg = LoopConfig {
        frames: sc.servo.frames,
        bound: bound_far,
        frames_fine: sc.servo.frames_fine,
        bound_fine: bound,
        consecutive: sc.servo.stop.consecutive,
        settle_timeout: Duration::from_secs_f64(lab.settle_timeout_s),
    };
    let mut telemetry = Vec::with_capacity(sc.servo.stop.max_iterations);
    let mut error_images = Vec::new();
    let started = std::time::Instant::now();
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
    let seconds = started.elapsed().as_secs_f64();
    let final_pose = stage.pose()?;
    let final_error = final_pose.minus(&sc.desired);
    // Image error of the final pose, as the loop would see it.
    let final_img = proc.acquire(&mut cam, sc.servo.frames_fine)?;
    // As the servo measures it: after the photometric fit when the model is on.
    let image_error_rms = if sc.servo.params.photometric {
        let (a, b) = photoservo_core::servo::affine_fit_bounded(final_img, servo.desired(), &servo.roi(), None, 0.0);
        photoservo_core::servo::roi_rms_affine(final_img, servo.desired(), &servo.roi(), a, b)
    } else {
        photoservo_core::servo::roi_rms(final_img, servo.desired(), &servo.roi())
    };
    let phase = |f: fn(&crate::servo_loop::Timing) -> f64| {
        median(&mut telemetry.iter().map(|i| f(&i.timing)).collect::<Vec<_>>())
    };
    let timing_median = crate::servo_loop::Timing {
        pose_ms: phase(|t| t.pose_ms),
        acquire_ms: phase(|t| t.acquire_ms),
        compute_ms: phase(|t| t.compute_ms),
        command_ms: phase(|t| t.command_ms),
        motion_ms: phase(|t| t.motion_ms),
        total_ms: phase(|t| t.total_ms),
        wait_ms: phase(|t| t.wait_ms),
        exposure_ms: phase(|t| t.exposure_ms),
        readout_ms: phase(|t| t.readout_ms),
        settle_ms: phase(|t| t.settle_ms),
    };
    let err = final_error.to_um_deg();
    let bound_edge = Pose::from_array(bound).to_um_deg();
    let success = matches!(outcome, Outcome::Converged(_))
        && (0..6).all(|i| err[i].abs() <= sc.target[i].max(sc.success_bound_factor * bound_edge[i]));
    // The last fine, full-resolution iterations' corrections (as control/run.rs keeps them).
    // The trial's end against its bound, from the telemetry as the server's loop pushes it.
    let mut window = photoservo_core::precision::EndWindow::default();
    let frame_spread = model.frame_spread();
    for i in &telemetry {
        let current = model.parts(i.frames).current;
        window.push(i.report.level, i.report.correction.as_slice(), i.report.step.as_slice(), &current, &bound);
        if let Some(f) = &i.frame_spread {
            window.push_frames(f, &frame_spread);
        }
    }
    let end_check = window.check(&parts.stage);
    Ok(TrialResult {
        index: trial,
        initial,
        iterations: telemetry.len(),
        outcome,
        final_error,
        bound,
        bound_parts: parts,
        image_error_rms,
        timing_median,
        seconds,
        stale_frames: telemetry.iter().map(|i| i.stale_frames).sum(),
        limit_seconds: limit_seconds(lab, &initial, &sc.desired),
        success,
        telemetry,
        error_images,
        calibration,
        flat_field,
        end_check,
    })
}

/// The time the paced lab's stage and camera allow from `from` to `to` (see
/// [`TrialResult::limit_seconds`]): max(|Δtranslation| / v, max |Δangle| / ω) + 2 / fps.
pub fn limit_seconds(lab: &crate::config::Lab, from: &Pose, to: &Pose) -> Option<f64> {
    if !lab.sensor.realtime || lab.speed.linear_m_s <= 0.0 || lab.speed.angular_rad_s <= 0.0 {
        return None;
    }
    Some(lab.speed.travel_s(from, to) + 2.0 / lab.sensor.fps)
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
    /// The slice of the study this report holds, and the study's number of trials.
    pub shard: Option<(Shard, usize)>,
}

/// The I-th of N disjoint slices of a study's trials (1-based: `--shard 2/4`): trials
/// [(I − 1)·T/N, I·T/N), contiguous, so that N shards cover every trial once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub fn parse(s: &str) -> anyhow::Result<Shard> {
        let bad = || anyhow::anyhow!("--shard: {s:?} is not I/N with 1 <= I <= N <= 100000 (e.g. 2/4)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) =
            (i.trim().parse::<usize>().map_err(|_| bad())?, n.trim().parse::<usize>().map_err(|_| bad())?);
        if index == 0 || index > count || count > 100_000 {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    pub fn range(&self, trials: usize) -> std::ops::Range<usize> {
        (self.index - 1) * trials / self.count..self.index * trials / self.count
    }
}

/// How a study's trials run.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    /// Threads running trials at once (1 or more).
    pub jobs: usize,
    /// Only this slice of the trials.
    pub shard: Option<Shard>,
    /// A progress line on stderr when it is a terminal.
    pub progress: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { jobs: 1, shard: None, progress: false }
    }
}

/// The machine's cores: the default `--jobs`.
pub fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// Every trial's initial pose, drawn in trial order from the scenario's seed.
pub fn initial_poses(sc: &Scenario) -> Vec<Pose> {
    let mut rng = Rng::new(sc.seed ^ 0x0712_1A15);
    (0..sc.trials).map(|_| initial_pose(sc, &mut rng)).collect()
}

/// Runs every trial; `capture` names the iterations whose error images each trial keeps.
pub fn run(sc: &Scenario, name: &str, capture: &[usize]) -> anyhow::Result<Report> {
    run_with(sc, name, capture, initial_poses(sc), RunOptions::default())
}

/// Runs the trials of `initials` (one per trial, in order) that `opts.shard` selects, on
/// `opts.jobs` threads; the report holds them in trial order whatever the threads did.
pub fn run_with(
    sc: &Scenario,
    name: &str,
    capture: &[usize],
    initials: Vec<Pose>,
    opts: RunOptions,
) -> anyhow::Result<Report> {
    let texture = Arc::new(sim::texture(&sc.lab)?);
    let total = initials.len();
    let range = opts.shard.map_or(0..total, |s| s.range(total));
    let todo: Vec<usize> = range.collect();
    let tty = opts.progress && std::io::stderr().is_terminal() && todo.len() > 1;
    let progress = Progress::new(todo.len(), tty);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: std::sync::Mutex<Vec<Option<anyhow::Result<TrialResult>>>> =
        std::sync::Mutex::new((0..todo.len()).map(|_| None).collect());
    let jobs = opts.jobs.clamp(1, todo.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    let slot = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&k) = todo.get(slot) else { break };
                    let r = run_trial(sc, texture.clone(), initials[k], k, capture);
                    let failed = r.is_err();
                    progress.done(r.as_ref().is_ok_and(|t| t.success));
                    results.lock().unwrap_or_else(|p| p.into_inner())[slot] = Some(r);
                    if failed {
                        // The first error ends the study: the other threads take no new trial.
                        next.store(usize::MAX / 2, std::sync::atomic::Ordering::Relaxed);
                    }
                }
            });
        }
    });
    progress.finish();
    let mut trials = Vec::with_capacity(todo.len());
    for r in results.into_inner().unwrap_or_else(|p| p.into_inner()).into_iter().flatten() {
        trials.push(r?);
    }
    Ok(Report { trials, method: sc.servo.method, name: name.to_string(), shard: opts.shard.map(|s| (s, total)) })
}

/// The progress line: trials done, success so far, elapsed and remaining time.
struct Progress {
    total: usize,
    on: bool,
    start: Instant,
    counts: std::sync::Mutex<(usize, usize)>,
}

impl Progress {
    fn new(total: usize, on: bool) -> Self {
        Progress { total, on, start: Instant::now(), counts: std::sync::Mutex::new((0, 0)) }
    }

    fn done(&self, success: bool) {
        let mut c = self.counts.lock().unwrap_or_else(|p| p.into_inner());
        c.0 += 1;
        c.1 += usize::from(success);
        if self.on {
            eprint!("\r{}", progress_line(c.0, self.total, c.1, self.start.elapsed().as_secs_f64()));
        }
    }

    fn finish(&self) {
        if self.on {
            eprintln!();
        }
    }
}

/// `[#####.....] 37/200 trials, 35 succeeded (94.6 %), 12 s elapsed, ~53 s left`.
pub fn progress_line(done: usize, total: usize, ok: usize, elapsed_s: f64) -> String {
    let width = 24;
    let filled = (done * width).checked_div(total).unwrap_or(width);
    let bar: String = (0..width).map(|i| if i < filled { '#' } else { '.' }).collect();
    let rate = if done > 0 { 100.0 * ok as f64 / done as f64 } else { 0.0 };
    let left = if done > 0 { elapsed_s / done as f64 * (total - done) as f64 } else { f64::NAN };
    format!(
        "[{bar}] {done}/{total} trials, {ok} succeeded ({rate:.1} %), {elapsed_s:.0} s elapsed, ~{left:.0} s left   "
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Shards cover the trials once, in order, whatever the counts (more shards than trials too).
    #[test]
    fn shards_partition_the_trials() {
        for (trials, count) in [(8, 4), (7, 3), (3, 10), (200, 7), (1, 1)] {
            let mut all = Vec::new();
            for index in 1..=count {
                all.extend(Shard { index, count }.range(trials));
            }
            assert_eq!(all, (0..trials).collect::<Vec<_>>(), "{trials} trials in {count}");
        }
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        for bad in ["0/4", "5/4", "4", "a/4", "1/0", "1/100001"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    /// The progress line: the bar, counts, rate and the time left at the pace so far.
    #[test]
    fn the_progress_line_says_done_success_and_time_left() {
        let l = progress_line(50, 200, 45, 20.0);
        assert!(
            l.starts_with("[######..................] 50/200 trials, 45 succeeded (90.0 %), 20 s elapsed, ~60 s left"),
            "{l}"
        );
        assert!(progress_line(200, 200, 200, 80.0).contains("[########################] 200/200"));
    }

    /// The limit from the seed's Fig. 5 start in the paced lab is the 0.31 s: the
    /// translation's 1224.7 µm at 5 mm/s (0.2449 s; the 2° at 20°/s take less) and two frames
    /// at 30 fps; headless there is none.
    #[test]
    fn the_paced_limit_is_the_travel_at_speed_and_two_frames() {
        let lab = |text: &str| {
            let file = crate::config::ScenarioFile::parse(text).unwrap();
            file.resolve(std::path::Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap().lab
        };
        let paced = "[lab.sensor]\nfps = 30\nrealtime = true\n[lab.stage]\nspeed_mm_s = 5\nangular_speed_deg_s = 20\n";
        let start = Pose::from_um_deg([500.0, 500.0, -1000.0, 2.0, -2.0, -2.0]);
        let want = (500f64.powi(2) * 2.0 + 1000f64.powi(2)).sqrt() * 1e-6 / 5e-3 + 2.0 / 30.0;
        let got = limit_seconds(&lab(paced), &start, &Pose::ZERO).unwrap();
        assert!((got - want).abs() < 1e-12 && (got - 0.3116).abs() < 1e-3, "{got} vs {want}");
        assert_eq!(limit_seconds(&lab(""), &start, &Pose::ZERO), None);
    }
}
