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
