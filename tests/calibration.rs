//! Calibration from the specimen (`photoservo::calibrate`) against the simulated lab's truth,
//! which the fit never sees: it knows only the stage's reported poses and the images. Each truth
//! is recovered within the tolerances with noise σ = 2; a blank view, a specimen that
//! moves, a box outside the travel and a halt end with errors naming the cause, the stage back
//! where it started (or never moved).

use photoservo::calibrate::{CalibrationError, Nominal, Plan, calibrate};
use photoservo::config::{Lab, LabConfig};
use photoservo_core::{ImageF32, Pose};
use photoservo_hw::Stage;
use photoservo_hw::sim_camera::FrameEffect;
use std::sync::Arc;

fn lab(toml_text: &str) -> Lab {
    let cfg: LabConfig = toml::from_str(toml_text).expect("lab TOML");
    cfg.resolve(std::path::Path::new(".")).expect("valid lab")
}

fn nominal(lab: &Lab) -> Nominal {
    Nominal::believed(lab)
}

/// The believed camera is the default bench's whatever the truth.
const BELIEVED: &str = "[believed]\nspecimen_thickness_mm = 0.8\n[believed.camera]\nrotation_deg = 3.0\ntilt_deg = 1.0\npixel_um = 20.0\nworking_distance_mm = 50.0\n";

struct Truth {
    rotation: f64,
    tilt: f64,
    pixel_um: f64,
    wd_mm: f64,
    offset: (f64, f64),
    thickness_mm: f64,
    /// The tilt's direction (the axis it turns about, from the camera's x axis), degrees.
    tilt_dir: f64,
}

fn truth_lab(t: &Truth, extra: &str) -> Lab {
    lab(&format!(
        "specimen_thickness_mm = {}\n[camera]\nrotation_deg = {}\ntilt_deg = {}\ntilt_direction_deg = {}\npixel_um = {}\n\
         working_distance_mm = {}\noffset_x_um = {}\noffset_y_um = {}\n[sensor]\nnoise_sigma = 2.0\n{extra}{BELIEVED}",
        t.thickness_mm, t.rotation, t.tilt, t.tilt_dir, t.pixel_um, t.wd_mm, t.offset.0, t.offset.1
    ))
}

fn run(lab: &Lab, plan: &Plan) -> (Result<photoservo::calibrate::Calibration, CalibrationError>, Pose, Pose) {
    let texture = Arc::new(photoservo::sim::texture(lab).unwrap());
    let (mut stage, mut cam) = photoservo::sim::devices(lab, texture, Pose::ZERO, 7);
    let q0 = stage.pose().unwrap();
    let r = calibrate(&mut stage, &mut cam, &nominal(lab), plan, &mut |_, _| false);
    (r, q0, stage.pose().unwrap())
}

fn check(t: &Truth, c: &photoservo::calibrate::Calibration, tol_scale: f64) {
    let v = c.values();
    let rot_err = ((v[0] - t.rotation + 540.0).rem_euclid(360.0) - 180.0).abs();
    assert!(rot_err < 0.2 * tol_scale, "rotation {} vs {}", v[0], t.rotation);
    assert!((v[1] - t.tilt).abs() < 0.5 * tol_scale, "tilt {} vs {}", v[1], t.tilt);
    assert!((v[2] / t.pixel_um - 1.0).abs() < 0.01 * tol_scale, "pixel {} vs {}", v[2], t.pixel_um);
    assert!((v[3] / t.wd_mm - 1.0).abs() < 0.1 * tol_scale, "working distance {} vs {}", v[3], t.wd_mm);
    assert!((v[4] - t.offset.0).abs() < 100.0 * tol_scale, "offset x {} vs {}", v[4], t.offset.0);
    assert!((v[5] - t.offset.1).abs() < 100.0 * tol_scale, "offset y {} vs {}", v[5], t.offset.1);
    assert!((v[6] - t.thickness_mm).abs() < 0.3 * tol_scale, "thickness {} vs {}", v[6], t.thickness_mm);
    // The tilt with its direction, as the vector tilt (cos d, sin d): within the tilt's 0.5° (the
    // direction of a small tilt is loosely determined, and matters as little).
    let vec = |tilt: f64, d: f64| (tilt * d.to_radians().cos(), tilt * d.to_radians().sin());
    let (a, b) = (vec(v[1], v[7]), vec(t.tilt, t.tilt_dir));
    let off = (a.0 - b.0).hypot(a.1 - b.1);
    assert!(
        off < 0.5 * tol_scale,
        "tilt {}° towards {}° vs {}° towards {}°: {off}° apart",
        v[1],
        v[7],
        t.tilt,
        t.tilt_dir
    );
    assert!(c.uncertainty.iter().all(|u| u.is_some_and(|u| u.is_finite() && u >= 0.0)), "{:?}", c.uncertainty);
}

const TRUTHS: [Truth; 3] = [
    Truth {
        rotation: 37.0,
        tilt: 4.0,
        pixel_um: 13.0,
        wd_mm: 65.0,
        offset: (400.0, -250.0),
        thickness_mm: 1.3,
        tilt_dir: 0.0,
    },
    Truth {
        rotation: -120.0,
        tilt: 8.0,
        pixel_um: 8.0,
        wd_mm: 40.0,
        offset: (-600.0, 300.0),
        thickness_mm: 0.5,
        tilt_dir: 60.0,
    },
    Truth {
        rotation: 170.0,
        tilt: 2.0,
        pixel_um: 25.0,
        wd_mm: 90.0,
        offset: (0.0, 800.0),
        thickness_mm: 2.0,
        tilt_dir: -135.0,
    },
];

#[test]
fn recovers_truths_the_servo_does_not_know() {
    for t in &TRUTHS {
        let lab = truth_lab(t, "");
        let (r, q0, end) = run(&lab, &Plan::default());
        let c = r.expect("calibrates");
        check(t, &c, 1.0);
        assert!(c.residual_px < 0.05 && c.warnings.is_empty(), "residual {} {:?}", c.residual_px, c.warnings);
        assert_eq!(q0, end, "the stage is back where it started");
    }
}

/// The real-microscope truth (1 % barrel distortion, NA 0.05 focused 20 µm high, 20 %
/// vignetting, the stage's repeatability) is not in the model: the fit still holds the issue's
/// tolerances, and the residual says the model no longer fits exactly.
#[test]
fn holds_through_the_real_microscope_truth_model() {
    let t = &TRUTHS[0];
    let optics = "[optics]\nnumerical_aperture = 0.05\nfocus_offset_um = 20.0\ndistortion_k1 = -0.5\nvignetting = 0.2\n\
                  [stage]\nrepeatability_nm = 20.0\nrepeatability_urad = 2.0\nbacklash_nm = 5.0\n";
    let lab = truth_lab(t, optics);
    let (r, _, _) = run(&lab, &Plan::default());
    let c = r.expect("calibrates");
    check(t, &c, 1.0);
}

/// Under parallel projection the working distance moves nothing in the image: it is not fitted
/// and reported unobservable (null); the rest is recovered.
#[test]
fn parallel_projection_reports_the_working_distance_unobservable() {
    let t = &TRUTHS[0];
    let lab = lab(
        "specimen_thickness_mm = 1.3\n[camera]\nprojection = \"parallel\"\nrotation_deg = 37.0\ntilt_deg = 4.0\npixel_um = 13.0\n\
         offset_x_um = 400.0\noffset_y_um = -250.0\n[sensor]\nnoise_sigma = 2.0\n\
         [believed]\nspecimen_thickness_mm = 0.8\n[believed.camera]\nprojection = \"parallel\"\n",
    );
    let (r, _, _) = run(&lab, &Plan::default());
    let c = r.expect("calibrates");
    let v = c.values();
    assert!((v[0] - t.rotation).abs() < 0.2, "rotation {}", v[0]);
    assert!((v[2] / t.pixel_um - 1.0).abs() < 0.01, "pixel {}", v[2]);
    assert!(c.json()["camera"]["working_distance_mm"].is_null());
    assert!(c.json()["uncertainty"]["working_distance_mm"].is_null());
}

#[test]
fn a_featureless_view_fails_before_any_move() {
    let dir = std::env::temp_dir().join(format!("photoservo-blank-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("blank.png");
    image::GrayImage::from_pixel(64, 64, image::Luma([120u8])).save(&png).unwrap();
    let lab = lab(&format!("texture = {:?}\n[sensor]\nnoise_sigma = 2.0\n", png.to_str().unwrap()));
    let (r, q0, end) = run(&lab, &Plan::default());
    assert!(matches!(r, Err(CalibrationError::Featureless(_))), "{r:?}");
    assert!(r.unwrap_err().to_string().contains("featureless"));
    assert_eq!(q0, end);
    std::fs::remove_dir_all(&dir).ok();
}

/// From its 40th frame on, the specimen has slid by 1.5 pixels (bumped mid-calibration).
struct Bumped;
impl FrameEffect for Bumped {
    fn apply(&mut self, frame: u64, img: &mut ImageF32) {
        if frame >= 40 {
            let (w, h) = (img.width, img.height);
            let src = img.clone();
            for v in 0..h {
                for u in 0..w {
                    let s = u as f64 - 1.5;
                    let (i, f) = (s.floor().clamp(0.0, (w - 2) as f64) as usize, (s - s.floor()) as f32);
                    img.data[v * w + u] = src.data[v * w + i] * (1.0 - f) + src.data[v * w + i + 1] * f;
                }
            }
        }
    }
}

#[test]
fn a_specimen_that_moves_fails_naming_it_and_the_stage_returns() {
    let lab = truth_lab(&TRUTHS[0], "");
    let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
    let (mut stage, cam) = photoservo::sim::devices(&lab, texture, Pose::ZERO, 7);
    let mut cam = cam.with_effect(Box::new(Bumped));
    let q0 = stage.pose().unwrap();
    let r = calibrate(&mut stage, &mut cam, &nominal(&lab), &Plan::default(), &mut |_, _| false);
    assert!(matches!(r, Err(CalibrationError::Moved(px)) if px > 1.0), "{r:?}");
    assert!(r.unwrap_err().to_string().contains("specimen moved"));
    assert_eq!(stage.pose().unwrap(), q0);
}

#[test]
fn a_box_outside_the_travel_fails_before_moving() {
    let lab = truth_lab(&TRUTHS[0], "");
    let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
    let start = Pose { x: 5.99e-3, ..Pose::ZERO };
    let (mut stage, mut cam) = photoservo::sim::devices(&lab, texture, start, 7);
    let start = stage.pose().unwrap();
    let r = calibrate(&mut stage, &mut cam, &nominal(&lab), &Plan::default(), &mut |_, _| false);
    let e = r.unwrap_err();
    assert!(matches!(e, CalibrationError::Travel(ref m, _) if m == "+x"), "{e:?}");
    assert!(e.to_string().contains("+x"));
    assert_eq!(stage.pose().unwrap(), start);
}

#[test]
fn a_halt_ends_it_with_the_stage_back_at_the_start() {
    let lab = truth_lab(&TRUTHS[0], "");
    let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
    let (mut stage, mut cam) = photoservo::sim::devices(&lab, texture, Pose::ZERO, 7);
    let mut steps = Vec::new();
    let r = calibrate(&mut stage, &mut cam, &nominal(&lab), &Plan::default(), &mut |done, total| {
        steps.push((done, total));
        done == 3
    });
    assert!(matches!(r, Err(CalibrationError::Halted)), "{r:?}");
    assert_eq!(stage.pose().unwrap(), Pose::ZERO);
    assert_eq!(steps.iter().map(|s| s.0).collect::<Vec<_>>(), [0, 1, 2, 3], "it stopped where told");
}

/// The progress it reports counts the moves it makes: every planned move once, in order, then
/// all done before the return; the total is the number of moves in the result.
#[test]
fn the_progress_counts_each_planned_move_once() {
    let lab = truth_lab(&TRUTHS[0], "");
    let texture = Arc::new(photoservo::sim::texture(&lab).unwrap());
    let (mut stage, mut cam) = photoservo::sim::devices(&lab, texture, Pose::ZERO, 7);
    let mut steps = Vec::new();
    let c = calibrate(&mut stage, &mut cam, &nominal(&lab), &Plan::default(), &mut |done, total| {
        steps.push((done, total));
        false
    })
    .expect("calibrates");
    let n = c.moves.len();
    assert!(n >= 6, "{n}");
    assert_eq!(steps, (0..=n).map(|k| (k, n)).collect::<Vec<_>>());
}

fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_photoservo"))
}

fn json_of(out: std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// The whole use: `photoservo calibrate --config` on a bench whose camera the servo does not
/// know, `--write` a fragment, `[lab] calibration = ...` in a scenario: the seed-fig5 start then
/// converges as with the truth itself (iterations ± 2), where the uncalibrated belief fails.
#[test]
fn the_calibrated_belief_servos_as_the_truth_does() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("photoservo-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = std::fs::read_to_string(root.join("configs/scenarios/uncalibrated.toml")).unwrap();
    let (lab_start, believed_start) = (scenario.find("[lab]").unwrap(), scenario.find("[lab.believed]").unwrap());
    let success = scenario.find("[success]").unwrap();
    let lab = &scenario[lab_start..believed_start];
    std::fs::write(
        dir.join("server.toml"),
        format!("data_dir = {:?}\n{lab}\n[lab.believed.camera]\n", dir.join("data")),
    )
    .unwrap();
    let v = json_of(
        bin()
            .args(["calibrate", "--json", "--config"])
            .arg(dir.join("server.toml"))
            .arg("--write")
            .arg(dir.join("cal.toml"))
            .output()
            .unwrap(),
    );
    assert!((v["camera"]["rotation_deg"].as_f64().unwrap() - 37.0).abs() < 0.2, "{v}");
    assert!(v["stage"]["specimen_thickness_mm"].is_number() && v["residual_px"].is_number(), "{v}");
    assert!(v["uncertainty"]["pixel_um"].is_number(), "{v}");
    let head = &scenario[..believed_start];
    let with_cal = head.replace("[lab]\n", "[lab]\ncalibration = \"cal.toml\"\n") + &scenario[success..];
    std::fs::write(dir.join("with-cal.toml"), with_cal).unwrap();
    std::fs::write(dir.join("truth.toml"), head.to_string() + &scenario[success..]).unwrap();
    let run = |f: &str| json_of(bin().arg("scenario").arg(dir.join(f)).arg("--json").output().unwrap());
    let (cal, truth) = (run("with-cal.toml"), run("truth.toml"));
    let uncal = json_of(
        bin().arg("scenario").arg(root.join("configs/scenarios/uncalibrated.toml")).arg("--json").output().unwrap(),
    );
    assert_eq!(cal["success"], true, "{cal}");
    assert_eq!(truth["success"], true, "{truth}");
    let its = |v: &serde_json::Value| v["iterations"].as_i64().unwrap();
    assert!((its(&cal) - its(&truth)).abs() <= 2, "{} vs {}", its(&cal), its(&truth));
    assert_eq!(uncal["success"], false, "the uncalibrated belief fails: {uncal}");
    // A bad calibration file is named.
    std::fs::write(dir.join("bad.toml"), "[lab.believed.camera]\nzoom = 3\n").unwrap();
    std::fs::write(dir.join("uses-bad.toml"), head.replace("[lab]\n", "[lab]\ncalibration = \"bad.toml\"\n")).unwrap();
    let out = bin().arg("scenario").arg(dir.join("uses-bad.toml")).output().unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("lab.calibration"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).ok();
}
