//! The laws' bookkeeping, each against an independent computation: ViSP's μ schedule changes μ
//! exactly once, after the stated number of iterations; the correction the stop criteria judge
//! is the undamped Gauss-Newton step, whatever the law's gain and damping (checked against a
//! separate Gauss-Newton servo with λ = 1 on the same images).

mod common;
use photoservo_core::control::{Damping, Law, MuSwitch};
use photoservo_core::filters::Gradient;
use photoservo_core::render::render;
use photoservo_core::servo::{DepthModel, MatrixAt, Servo, ServoParams};
use photoservo_core::{ImageF32, PivotMode, Pose, Projection};

fn params(law: Law, lambda: f64, damping: Damping) -> ServoParams {
    ServoParams {
        law,
        matrix: MatrixAt::Desired,
        lambda,
        border: 10,
        depth: DepthModel::Constant,
        damping,
        gradient: Gradient::SevenTap,
        ..ServoParams::default()
    }
}

fn images(q: &Pose) -> (photoservo_core::servo::Geometry, ImageF32, ImageF32) {
    let g = common::geometry(Projection::Perspective, 256, PivotMode::Relative);
    let tex = common::smooth_texture(3);
    let (mut des, mut cur) = (ImageF32::new(256, 256), ImageF32::new(256, 256));
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    render(&g.camera, &g.camera_from_specimen(q), &tex, 60.0, &mut cur);
    (g, des, cur)
}

#[test]
fn the_mu_schedule_switches_once_after_the_stated_iterations() {
    let q = Pose { x: 20e-6, rx: 0.2f64.to_radians(), ..Pose::ZERO };
    let (g, des, cur) = images(&q);
    let law = Law::LevenbergMarquardt { mu: 0.01, adaptive: None, switch: Some(MuSwitch { after: 3, mu: 1e-4 }) };
    let mut servo = Servo::new(params(law, 1.2, Damping::Camera), g, &des, Pose::ZERO);
    let mus: Vec<f64> = (0..6).map(|_| servo.step(&cur, &q).mu).collect();
    assert_eq!(mus, [0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4]);
}

#[test]
fn the_judged_correction_is_the_undamped_gauss_newton_step() {
    let q = Pose { x: 15e-6, y: -10e-6, ry: 0.1f64.to_radians(), ..Pose::ZERO };
    let (g, des, cur) = images(&q);
    let gn = Servo::new(params(Law::GaussNewton, 1.0, Damping::Pose), g, &des, Pose::ZERO).step(&cur, &q).step;
    for damping in [Damping::Pose, Damping::Camera] {
        let law = Law::LevenbergMarquardt { mu: 10.0, adaptive: None, switch: None };
        let r = Servo::new(params(law, 0.1, damping), g, &des, Pose::ZERO).step(&cur, &q);
        let diff = (r.correction - gn).norm() / gn.norm();
        assert!(diff < 1e-9, "{damping:?}: correction differs from Gauss-Newton by {diff:e}");
        // The step itself is damped: step / λ (what the stop criteria judged before) is not the
        // correction the image predicts.
        let off = (r.step / 0.1 - r.correction).norm() / r.correction.norm();
        assert!(off > 0.1, "{damping:?}: step / λ within {off} of the correction");
    }
}

/// A correction probed on one image (`Servo::correction_of`, the fine frames one by one) leaves
/// the servo as it was: under an adaptive μ (which the cost of every step moves) and the μ
/// schedule (which counts iterations), the steps after probes are those of a servo that never
/// probed, bit for bit; and the probe's correction is what a fresh servo's first step on that
/// image predicts.
#[test]
fn a_probed_correction_changes_nothing_the_next_steps_see() {
    use photoservo_core::control::AdaptiveMu;
    let q = Pose::from_array([2e-6, -1.5e-6, 3e-6, 1e-4, -1e-4, 3e-4]);
    let (g, des, cur) = images(&q);
    let law = Law::LevenbergMarquardt {
        mu: 0.01,
        adaptive: Some(AdaptiveMu { min: 1e-6, max: 1.0, factor: 3.0 }),
        switch: Some(MuSwitch { after: 2, mu: 1e-3 }),
    };
    let p = params(law, 0.5, Damping::Pose);
    let (mut plain, mut probed) = (Servo::new(p, g, &des, Pose::ZERO), Servo::new(p, g, &des, Pose::ZERO));
    let (mut qa, mut qb) = (q, q);
    for k in 0..4 {
        let c = probed.correction_of(&cur, &qb, 1).expect("full resolution, pixels");
        let first = Servo::new(p, g, &des, Pose::ZERO).step(&cur, &qb).correction;
        assert_eq!(c, first, "iteration {k}: the probe is a first step's correction");
        probed.correction_of(&des, &qb, 4);
        let (a, b) = (plain.step(&cur, &qa), probed.step(&cur, &qb));
        assert_eq!(a, b, "iteration {k}");
        qa = qa.plus(&a.step);
        qb = qb.plus(&b.step);
    }
}
