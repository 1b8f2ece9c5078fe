//! The precision bound is honest: over 60 noisy image pairs at a known pose (σ = 2, one frame
//! each, no filtering), the spread of the one-step Gauss-Newton estimate per axis agrees with
//! sqrt(diag(σ_eff² (J_sᵀJ_s)⁻¹)).
//!
//! Tolerance: with 60 samples the sample standard deviation has a relative standard error of
//! 1/sqrt(2·59) ≈ 9%; we accept ratios in [0.7, 1.35], about 3.5 standard errors, plus a little
//! for the noise in the desired image's gradient, which makes J itself slightly noisy.

use photoservo::config::ScenarioFile;
use photoservo::servo_loop::{Processing, Processor};
use photoservo::sim;
use photoservo_core::Pose;
use photoservo_core::servo::Servo;
use photoservo_hw::Stage;
use std::sync::Arc;

#[test]
fn one_step_spread_matches_the_bound() {
    let text = r#"
        [lab.sensor]
        noise_sigma = 2.0
        [servo]
        law = "gn"
        matrix = "desired"
        pyramid_levels = 1
        median_window = 0
        lambda = 1.0
    "#;
    let sc = ScenarioFile::parse(text).unwrap().resolve(std::path::Path::new(".")).unwrap();
    let lab = &sc.lab;
    let texture = Arc::new(sim::texture(lab).unwrap());
    let q0 = Pose::ZERO;
    let n = 60;
    let mut est: Vec<[f64; 6]> = Vec::new();
    let mut bound = [0.0; 6];
    let processing = Processing { median_window: None, gaussian_sigma: None };
    let mut proc = Processor::new(lab.truth.camera.width, lab.truth.camera.height, processing);
    for k in 0..n {
        let (mut stage, mut cam) = sim::devices(lab, texture.clone(), q0, 1000 + k);
        let desired = proc.acquire(&mut cam, 1).unwrap().clone();
        let q = stage.pose().unwrap();
        let mut servo = Servo::new(sc.servo.params, lab.believed, &desired, q);
        if k == 0 {
            let sigma = (lab.sensor.noise_sigma.powi(2) + 1.0 / 12.0).sqrt();
            bound = servo.precision_bound(sigma, 1, 1);
        }
        let cur = proc.acquire(&mut cam, 1).unwrap();
        let r = servo.step(cur, &q);
        // The estimate of the pose error is -step (the step would correct it).
        est.push((-r.step).into());
    }
    for axis in 0..6 {
        let m = est.iter().map(|e| e[axis]).sum::<f64>() / n as f64;
        let sd = (est.iter().map(|e| (e[axis] - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        let ratio = sd / bound[axis];
        eprintln!("axis {axis}: spread {sd:.3e}, bound {:.3e}, ratio {ratio:.3}", bound[axis]);
        assert!((0.7..=1.35).contains(&ratio), "axis {axis}: spread/bound = {ratio:.3}");
    }
}

/// A stage that lands off where it is sent (40 nm, 4 µrad repeatability, far above what these
/// quiet images resolve) is in the bound: over 24 random starts every run converges and the
/// final error, which the simulator draws from its own stage model, spreads as the bound says
/// (RMS(error / bound) within [0.5, 1.5] on every axis; with one landing's σ instead of two,
/// x and y read 1.2 and 1.45). Against the images' parts alone the
/// same errors read several bounds, as the bound before the stage's part did: runs dithered to
/// the iteration limit there.
#[test]
fn the_stage_landing_off_is_in_the_bound() {
    let dir = std::env::temp_dir().join(format!("photoservo-stage-bound-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("stage.toml");
    std::fs::write(
        &file,
        r#"
        method = "default"
        trials = 24
        seed = 5
        [initial]
        x_um = 100.0
        y_um = 100.0
        z_um = -200.0
        rx_deg = 0.5
        ry_deg = -0.5
        rz_deg = 0.5
        [lab.sensor]
        noise_sigma = 0.5
        [lab.stage]
        repeatability_nm = 40.0
        repeatability_urad = 4.0
    "#,
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .args(["scenario", file.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["converged_count"], 24, "{}", v["per_trial"]);
    let axes = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];
    for a in axes {
        let rms = v["honesty"]["rms_error_over_bound"][a].as_f64().unwrap();
        assert!((0.5..=1.5).contains(&rms), "{a}: RMS(error / bound) {rms}");
    }
    // The stage's part is two landings of its repeatability with the 1 nm / 1 µrad rounding:
    // √2 √(40² + 1/12) nm.
    let t0 = &v["per_trial"][0]["bound_parts"];
    let two_landings = (2.0 * (1600.0f64 + 1.0 / 12.0)).sqrt() * 1e-3;
    assert!((t0["stage"]["x_um"].as_f64().unwrap() - two_landings).abs() < 1e-9, "{t0}");
    // The images' parts alone would call these ends several bounds off on x and y.
    for a in ["x_um", "y_um"] {
        let ratios: Vec<f64> = v["per_trial"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| {
                let p = &t["bound_parts"];
                let images =
                    (p["current"][a].as_f64().unwrap().powi(2) + p["desired"][a].as_f64().unwrap().powi(2)).sqrt();
                t["final_error"][a].as_f64().unwrap() / images
            })
            .collect();
        let rms = (ratios.iter().map(|r| r * r).sum::<f64>() / ratios.len() as f64).sqrt();
        assert!(rms > 2.5, "{a}: against the images' parts alone RMS {rms}");
    }
}
