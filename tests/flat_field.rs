//! The optics' flat field measured from the specimen (`photoservo::flat`) against the simulated
//! lab's vignetting, which the measurement never sees (its cos⁴ law is not the fit's polynomial):
//! the corner falloff within 0.02 of the configured one, none found where there is none, the
//! stage back where it started; a grid past the travel refused before any move; and over REST,
//! `POST /api/calibrate` with `flat_field` answers it, a bad step named.

mod common;
use axum::http::StatusCode;
use common::call_as as call;
use photoservo::config::calibration::FlatPlan;
use photoservo::config::{Lab, LabConfig};
use photoservo::flat::{FlatError, measure};
use photoservo_core::Pose;
use photoservo_hw::Stage;
use std::sync::Arc;
use std::time::Duration;

fn lab(extra: &str) -> Lab {
    let cfg: LabConfig = toml::from_str(&format!("[sensor]\nnoise_sigma = 2.0\n{extra}")).expect("lab TOML");
    cfg.resolve(std::path::Path::new(".")).expect("valid lab")
}

fn plan() -> FlatPlan {
    FlatPlan { step_px: None, frames: 2, settle: Duration::from_secs(5) }
}

#[test]
fn the_flat_field_is_the_simulated_vignetting_and_the_stage_returns() {
    for vignetting in [0.0, 0.25] {
        let lab = lab(&format!("[optics]\nvignetting = {vignetting}\n"));
        let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
        let start = Pose::from_um_deg([40.0, -30.0, 0.0, 0.0, 0.0, 0.0]);
        let (mut stage, mut cam) = photoservo::sim::devices(&lab, texture, start, 5);
        let (fit, report) = measure(&mut stage, &mut cam, &lab.believed, &plan(), &mut |_, _| false).unwrap();
        assert!(
            (report.corner_falloff - vignetting).abs() < 0.02,
            "vignetting {vignetting}: measured {:.4}",
            report.corner_falloff
        );
        assert_eq!(fit.field.corner_falloff(), report.corner_falloff);
        assert!(report.equations > 100_000, "{report:?}");
        let back = stage.pose().unwrap().minus(&start).to_array();
        assert!(back.iter().all(|d| d.abs() < 1e-8), "the stage ended {back:?} from its start");
    }
}

#[test]
fn a_grid_past_the_travel_is_refused_before_any_move() {
    let lab = lab("[optics]\nvignetting = 0.25\n");
    let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
    // 1 µm inside the travel's x end (±6 mm): the grid's +x column is outside.
    let start = Pose::from_um_deg([5999.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (mut stage, mut cam) = photoservo::sim::devices(&lab, texture, start, 5);
    let mut moves = 0;
    let r = measure(&mut stage, &mut cam, &lab.believed, &plan(), &mut |_, _| {
        moves += 1;
        false
    });
    assert!(matches!(r, Err(FlatError::Travel(..))), "{r:?}");
    assert_eq!(moves, 0, "no move was begun");
    assert_eq!(stage.pose().unwrap(), start);
}

#[test]
fn a_halt_ends_it_with_the_stage_back_at_its_start() {
    let lab = lab("[optics]\nvignetting = 0.25\n");
    let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
    let (mut stage, mut cam) = photoservo::sim::devices(&lab, texture, Pose::ZERO, 5);
    let r = measure(&mut stage, &mut cam, &lab.believed, &plan(), &mut |done, _| done == 3);
    assert!(matches!(r, Err(FlatError::Halted)), "{r:?}");
    let back = stage.pose().unwrap().to_array();
    assert!(back.iter().all(|d| d.abs() < 1e-8), "{back:?}");
}

/// Over REST: the calibration with `flat_field` answers the measured falloff and keeps it in
/// the state; a step outside its range is 422 naming `flat_step_px`.
#[tokio::test]
async fn calibrate_with_the_flat_field_answers_it() {
    let d = common::TempDir::new("router-flat");
    let (app, _lab) = common::app("fast.toml", "[lab.optics]\nvignetting = 0.25\n", d.path());
    let (s, v) = call(&app, "POST", "/api/calibrate", Some("{\"frames\": 2, \"flat_field\": true}"), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let falloff = v["flat_field"]["corner_falloff"].as_f64().expect("a flat field in the reply");
    assert!((falloff - 0.25).abs() < 0.02, "{v}");
    let (_, st) = call(&app, "GET", "/api/state", None, None).await;
    assert_eq!(st["calibration"]["flat_field"], v["flat_field"], "{st}");
    for body in ["{\"flat_field\": true, \"flat_step_px\": 1}", "{\"flat_step_px\": 500}"] {
        let (s, e) = call(&app, "POST", "/api/calibrate", Some(body), None).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {e}");
        assert_eq!(e["field"], "flat_step_px", "{e}");
    }
}
