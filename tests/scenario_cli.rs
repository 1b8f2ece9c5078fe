//! `photoservo scenario` end to end: the seed's experiments converge in simulation, the noisy
//! one ends within 3x the precision bound, and bad scenario files fail naming their field.

mod common;
use common::cli::{AXES, bin, fails_naming, scenario, write};
use serde_json::Value;
use std::path::Path;

#[test]
fn seed_fig4_converges_within_the_seed_fig5_targets() {
    let v = scenario("configs/scenarios/seed-fig4.toml", &[]);
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!(v["success"], true, "{v}");
}

#[test]
fn seed_fig5_converges_within_targets_in_at_most_40_iterations() {
    let v = scenario("configs/scenarios/seed-fig5.toml", &[]);
    assert_eq!(v["converged"], true, "{v}");
    let targets = [0.046, 0.024, 0.52, 0.0012, 0.003, 0.0001];
    for (k, t) in AXES.iter().zip(targets) {
        let e = v["final_error"][k].as_f64().unwrap().abs();
        assert!(e <= t, "{k}: |error| {e} above target {t}");
    }
    assert!(v["iterations"].as_u64().unwrap() <= 40, "{v}");
    for k in ["image_error_rms", "ms_per_iteration_median"] {
        assert!(v[k].as_f64().is_some(), "missing {k}");
    }
}

/// The seed's literal law near the goal takes steps (λ = 0.1 of its correction) that fall below the
/// stage's 1 nm / 1 µrad before the correction falls below the precision bound: the run ends
/// instead of running to the iteration limit, and says how: converged only if the correction
/// left is within 2.5 bounds on every axis, else stalled, naming the axis and how many bounds
/// short (θz here: a few µrad, under the bound of 0.8 µrad but above the law's reach). What it
/// says is checked against the simulator's truth, which the servo does not see.
#[test]
fn the_seed_law_ends_when_its_steps_fall_below_the_stage_resolution() {
    let v = scenario("configs/scenarios/seed-fig5.toml", &["--method", "seed-literal", "--initial", "50,0,0,0,0,0"]);
    assert_eq!(v["outcome"], "stalled", "{v}");
    let detail = v["outcome_detail"].as_str().unwrap();
    assert!(
        detail.contains("below the stage's resolution") && detail.contains("precision bounds from the goal on θz"),
        "{v}"
    );
    // True: the final error on θz is itself more than 2.5 of its bound.
    let (e, b) = (v["final_error"]["rz_deg"].as_f64().unwrap(), v["precision_bound"]["rz_deg"].as_f64().unwrap());
    assert!(e.abs() > 2.5 * b, "{e} against {b}");
    assert!(v["iterations"].as_u64().unwrap() < 500, "{v}");
    for (k, t) in AXES.iter().zip([0.05, 0.05, 0.05, 0.002, 0.002, 0.002]) {
        let e = v["final_error"][k].as_f64().unwrap().abs();
        assert!(e <= t, "{k}: |error| {e} above {t}");
    }
}

/// The seed's simulated accuracy on Fig. 5 (its section IV-A): 0.46, 0.24, 5.19 µm; 0.012°,
/// 0.030°, 0.0003°.
const SEED_ACCURACY: [f64; 6] = [0.46, 0.24, 5.19, 0.012, 0.030, 0.0003];

/// `method = "seed"` (eq. 15 damped over the camera twist, μ = 1e-4, λ = 0.15) reproduces the
/// seed: from both of its starts it ends in the order of its 380 iterations (≤ 1000) at least at
/// its simulated accuracy on every axis (the error is the simulator's truth, which the servo
/// does not see). Where its steps fall below the stage's resolution more than 2.5 bounds short
/// (the seed called that converged), it says stalled, and the axis it names is that far off.
#[test]
fn the_seed_method_reproduces_the_seeds_convergence_and_accuracy() {
    for file in ["configs/scenarios/seed-fig5.toml", "configs/scenarios/seed-fig4.toml"] {
        let v = scenario(file, &["--method", "seed"]);
        match v["outcome"].as_str() {
            Some("converged") => {}
            Some("stalled") => {
                let d = v["outcome_detail"].as_str().unwrap();
                let (axis, field) =
                    [("θx", "rx_deg"), ("θy", "ry_deg"), ("θz", "rz_deg"), ("x", "x_um"), ("y", "y_um"), ("z", "z_um")]
                        .into_iter()
                        .find(|(a, _)| d.contains(&format!("from the goal on {a} ")))
                        .expect("names its axis");
                let (e, b) = (v["final_error"][field].as_f64().unwrap(), v["precision_bound"][field].as_f64().unwrap());
                assert!(e.abs() > 2.0 * b, "{file}: stalled on {axis} but {e} is within 2 bounds of {b}");
            }
            _ => panic!("{file}: {v}"),
        }
        let n = v["iterations"].as_u64().unwrap();
        assert!(n <= 1000, "{file}: {n} iterations");
        for (k, t) in AXES.iter().zip(SEED_ACCURACY) {
            let e = v["final_error"][k].as_f64().unwrap().abs();
            assert!(e <= t, "{file} {k}: |error| {e} above the seed's {t}");
        }
    }
}

/// The seed's law read literally (μ = 1e-3 over stage-pose coordinates, λ = 0.1) leaves the
/// allowed box in a tilt from the Fig. 5 start: the README's table of why.
#[test]
fn the_literal_seed_law_diverges_on_fig5() {
    let v = scenario("configs/scenarios/seed-fig5.toml", &["--method", "seed-literal"]);
    assert_eq!(v["outcome"], "diverged", "{v}");
    let detail = v["outcome_detail"].as_str().unwrap();
    assert!(detail.contains("outside the allowed") && (detail.contains("θx") || detail.contains("θy")), "{v}");
}

/// `method = "visp"`, ViSP's photometric servo written from its example, converges from the
/// seed's Fig. 5 and Fig. 4 starts; an outside run of ViSP 3.5 on the same scene converged from
/// the Fig. 5 start in 170 iterations (issue 14): ours within a factor of two of that, and to
/// the seed's accuracy.
#[test]
fn the_visp_method_converges_from_the_seed_starts() {
    for file in ["configs/scenarios/seed-fig5.toml", "configs/scenarios/seed-fig4.toml"] {
        let v = scenario(file, &["--method", "visp"]);
        assert_eq!(v["outcome"], "converged", "{file}: {v}");
        let n = v["iterations"].as_u64().unwrap();
        assert!((85..=340).contains(&n), "{file}: {n} iterations");
        for (k, t) in AXES.iter().zip(SEED_ACCURACY) {
            let e = v["final_error"][k].as_f64().unwrap().abs();
            assert!(e <= t, "{file} {k}: |error| {e} above the seed's {t}");
        }
    }
}

/// `--plot` draws one SVG document with the four panels' captions and the axis legends, and a
/// PNG of the stated size (decoded by `image`);
/// `--frames DIR --at` writes one colour-mapped error image per iteration asked for, of the
/// camera's size, and says which iterations the run never reached; bad values fail naming
/// the option.
#[test]
fn plots_and_error_images_are_drawn() {
    let dir = std::env::temp_dir().join(format!("photoservo-figures-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (svg, png, frames) = (dir.join("f.svg"), dir.join("f.png"), dir.join("frames"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = bin()
        .arg("scenario")
        .arg(root.join("configs/scenarios/seed-fig4.toml"))
        .args(["--plot", svg.to_str().unwrap(), "--frames", frames.to_str().unwrap(), "--at", "1,3,9999"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no error image for iteration 9999"));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"), "{:.200}", text);
    assert_eq!(text.matches("<svg").count(), 1);
    for caption in
        ["(a) joint velocities", "(b) |pose error|", "(c) image error", "(d) object trajectory", "\nrx\n", "\nrz\n"]
    {
        assert!(text.contains(caption), "the SVG lacks {caption:?}");
    }
    for i in [1, 3] {
        let img = image::open(frames.join(format!("error-{i}.png"))).unwrap();
        assert_eq!((img.width(), img.height()), (512, 512));
    }
    assert!(!frames.join("error-9999.png").exists());
    let out = bin()
        .arg("scenario")
        .arg(root.join("configs/scenarios/seed-fig4.toml"))
        .args(["--plot"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success());
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1500, 900));
    for (args, needle) in [
        (vec!["--plot", "x.pdf"], "--plot"),
        (vec!["--frames", "d", "--at", "0"], "--at"),
        (vec!["--frames", "d", "--at", "two"], "--at"),
    ] {
        let out =
            bin().arg("scenario").arg(root.join("configs/scenarios/seed-fig4.toml")).args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Under σ = 2 noise, each of three trials ends within 3x the precision bound on every axis.
#[test]
fn seed_fig5_noise_ends_within_three_bounds() {
    let v = scenario("configs/scenarios/seed-fig5-noise.toml", &["--trials", "3", "--seed", "5"]);
    assert_eq!(v["trials"], 3);
    for t in v["per_trial"].as_array().unwrap() {
        assert_eq!(t["converged"], true, "{t}");
        for k in AXES {
            let e = t["final_error"][k].as_f64().unwrap().abs();
            let b = t["precision_bound"][k].as_f64().unwrap();
            assert!(e <= 3.0 * b, "{k}: |error| {e} above 3 x bound {b}");
        }
    }
    assert!(v["success_rate"].as_f64().is_some() && v["iterations_median"].as_f64().is_some());
}

/// The end check is calibrated against the simulated sensor's noise: over 30 noisy trials from
/// the seed's Fig. 5 start (σ 0.5, drawn by the simulator, not by the bound), every trial is
/// checked (its last fine iterations and its fine frames one by one), and per axis the mean of
/// its squared spread ratio is 1 within the sampling (each trial 3-8 degrees of freedom, so
/// about 120 an axis: a standard error near 0.13; 0.55-1.6 allows four of them on the low side
/// and the rounding a frame shares on the high one).
#[test]
fn the_end_check_spreads_as_its_bound_predicts_over_noisy_trials() {
    let v = scenario("configs/scenarios/seed-fig5.toml", &["--noise-sigma", "0.5", "--trials", "30", "--seed", "3"]);
    let trials = v["per_trial"].as_array().unwrap();
    let checks: Vec<&serde_json::Value> = trials.iter().filter_map(|t| t.get("end_check")).collect();
    assert_eq!(checks.len(), trials.len(), "every trial checked");
    assert!(checks.iter().all(|c| c["frames"].as_u64().unwrap() >= 4), "the fine frames count");
    for a in ["x", "y", "z", "rx", "ry", "rz"] {
        let r2: Vec<f64> = checks.iter().map(|c| c["spread_over_expected"][a].as_f64().unwrap().powi(2)).collect();
        let mean = r2.iter().sum::<f64>() / r2.len() as f64;
        eprintln!("{a}: mean squared spread ratio {mean:.2}");
        assert!((0.55..1.6).contains(&mean), "{a}: {mean}");
    }
}

/// Calibration error changes the path, not the end: the fixed point is I = I*.
#[test]
fn calibration_error_still_reaches_the_desired_pose() {
    let v = scenario("configs/scenarios/calibration-error.toml", &[]);
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!(v["success"], true, "{v}");
}

/// Under parallel projection the observable axes converge; the unobservable ones are reported
/// as such (a null bound) instead of being driven away.
#[test]
fn parallel_projection_converges_on_what_it_observes() {
    let v = scenario("configs/scenarios/parallel-xy-rz.toml", &[]);
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!(v["success"], true, "{v}");
    assert!(v["precision_bound"]["z_um"].is_null(), "{v}");
    // What it observes keeps its bound (a zero row of J_sᵀJ_s once left no bound on any axis).
    for k in ["x_um", "rz_deg"] {
        assert!(v["precision_bound"][k].as_f64().is_some_and(|b| b > 0.0), "{k} is observed: {v}");
    }
    assert!(v["final_error"]["z_um"].as_f64().unwrap().abs() < 50.0, "{v}");
}

/// With a finite depth of field and the defocus term, z becomes observable under parallel
/// projection and converges (the target: within 5 µm); without the term it stays where
/// it started. Against the simulated microscope's own blur, which the servo does not share.
#[test]
fn defocus_makes_z_observable_under_parallel_projection() {
    let v = scenario("configs/scenarios/parallel-defocus.toml", &[]);
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!(v["success"], true, "{v}");
    assert!(v["final_error"]["z_um"].as_f64().unwrap().abs() < 5.0, "{v}");
    assert!(v["precision_bound"]["z_um"].as_f64().is_some_and(|b| b < 5.0), "a finite z bound: {v}");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("configs/scenarios/parallel-defocus.toml")).unwrap();
    let dir = std::env::temp_dir().join(format!("photoservo-defocus-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let off = write(&dir, "off.toml", &text.replace("defocus = true", "defocus = false"));
    let v = scenario(off.to_str().unwrap(), &[]);
    assert!(v["precision_bound"]["z_um"].is_null(), "{v}");
    assert!(v["final_error"]["z_um"].as_f64().unwrap() > 90.0, "z unseen without the term: {v}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A bench file is the same bench as writing its [lab] into the scenario: real-fig8 through
/// `bench = ...` gives the trials of the same file with the bench's sections inline; a scenario's
/// own [lab] wins over the bench's (noise 2 over the bench's 3 shrinks the bound by 2/3); and
/// `--bench` puts any task on the bench.
#[test]
fn a_bench_file_is_its_lab_laid_under_the_scenarios() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("photoservo-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario_text = std::fs::read_to_string(root.join("configs/scenarios/real-fig8.toml")).unwrap();
    let bench_text = std::fs::read_to_string(root.join("configs/benches/real.toml")).unwrap();
    let bench_lab = &bench_text[bench_text.find("[lab.").unwrap()..];
    let inline = scenario_text.replace("bench = \"../benches/real.toml\"\n", "") + "\n" + bench_lab;
    let inline = write(&dir, "inline.toml", &inline);
    let a = scenario("configs/scenarios/real-fig8.toml", &["--trials", "2"]);
    let b = scenario(inline.to_str().unwrap(), &["--trials", "2"]);
    for k in 0..2 {
        assert_eq!(a["per_trial"][k]["final_error"], b["per_trial"][k]["final_error"], "trial {k}");
        assert_eq!(a["per_trial"][k]["iterations"], b["per_trial"][k]["iterations"], "trial {k}");
    }
    let bench = root.join("configs/benches/real.toml");
    let on_bench = scenario("configs/scenarios/seed-fig4.toml", &["--bench", bench.to_str().unwrap()]);
    let quieter = write(&dir, "quieter.toml", "[lab.sensor]\nnoise_sigma = 2.0\n");
    let quieter = scenario(quieter.to_str().unwrap(), &["--bench", bench.to_str().unwrap()]);
    // The images' parts of the bound scale with σ (3 on the bench, 2 laid over it); the stage's
    // part is the bench's stage either way.
    let images = |v: &Value| {
        let p = &v["bound_parts"];
        (p["current"]["x_um"].as_f64().unwrap().powi(2) + p["desired"]["x_um"].as_f64().unwrap().powi(2)).sqrt()
    };
    let (b3, b2) = (images(&on_bench), images(&quieter));
    assert!((b2 / b3 - 2.0 / 3.0).abs() < 0.02, "bound ratio {}", b2 / b3);
    assert_eq!(on_bench["bound_parts"]["stage"], quieter["bound_parts"]["stage"]);
    let bad = write(&dir, "bad-bench.toml", "[lab.optix]\nnumerical_aperture = 0.1\n");
    let with_bad = write(&dir, "uses-bad.toml", "bench = \"bad-bench.toml\"\n");
    fails_naming(&with_bad, "bench: ");
    fails_naming(&with_bad, "optix");
    let missing = write(&dir, "uses-missing.toml", "bench = \"no-such-bench.toml\"\n");
    fails_naming(&missing, "bench: cannot read");
    drop(bad);
    std::fs::remove_dir_all(&dir).ok();
}

/// A texture from an image file (PNG, colour converted to grey) drives the same loop.
#[test]
fn texture_from_a_png_file() {
    let dir = std::env::temp_dir().join(format!("photoservo-tex-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (w, h) = (600u32, 440u32);
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        let (fx, fy) = (x as f64, y as f64);
        let v = 128.0 + 50.0 * ((fx / 23.0).sin() * (fy / 17.0).cos()) + 30.0 * ((fx + 2.0 * fy) / 41.0).sin();
        image::Rgb([v as u8, (v * 0.9) as u8, (255.0 - v) as u8])
    });
    let png = dir.join("specimen.png");
    img.save(&png).unwrap();
    let v = scenario(
        "configs/scenarios/seed-fig4.toml",
        &["--texture", png.to_str().unwrap(), "--initial", "100,-80,-200,0.5,0.3,-0.5"],
    );
    assert_eq!(v["converged"], true, "{v}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_scenario_files_fail_naming_the_field() {
    let dir = std::env::temp_dir().join(format!("photoservo-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    fails_naming(&write(&dir, "unknown.toml", "[initial]\nx_um = 1\nfoo = 2\n"), "foo");
    fails_naming(&write(&dir, "range.toml", "[initial]\nrz_deg = 25\n"), "initial.rz_deg");
    fails_naming(&write(&dir, "frames.toml", "[servo]\nframes = 0\n"), "servo.frames");
    fails_naming(&write(&dir, "median.toml", "[servo]\nmedian_window = 4\n"), "servo.median_window");
    fails_naming(&write(&dir, "texture.toml", "[lab]\ntexture = \"no-such.png\"\n"), "lab.texture");
    fails_naming(&write(&dir, "type.toml", "[initial]\nx_um = \"far\"\n"), "x_um");
    fails_naming(&write(&dir, "method.toml", "method = \"magic\"\n"), "method");
    fails_naming(&write(&dir, "feature.toml", "[servo]\nfeature = \"wavelet\"\n"), "feature");
    fails_naming(&write(&dir, "fsize.toml", "[servo]\nfeature = \"dct\"\nfeature_size = 0\n"), "servo.feature_size");
    fails_naming(
        &write(&dir, "pca.toml", "method = \"visp-pca\"\n[servo]\nfeature_size = 32\npca_images = 20\n"),
        "servo.feature_size",
    );
    // 1024 DCT coefficients of a 16 x 16 region (a 32-pixel camera less 8 each side).
    fails_naming(
        &write(
            &dir,
            "dctsize.toml",
            "[lab.camera]\nwidth = 32\nheight = 32\n[servo]\nfeature = \"dct\"\nfeature_size = 1024\nborder_px = 8\n",
        ),
        "feature_size",
    );
    // 2000 training images of the default camera's region would need about 3.7 GiB.
    fails_naming(&write(&dir, "pcamem.toml", "method = \"visp-pca\"\n[servo]\npca_images = 2000\n"), "pca_images");
    fails_naming(&write(&dir, "na.toml", "[lab.optics]\nnumerical_aperture = 1.2\n"), "lab.optics.numerical_aperture");
    fails_naming(&write(&dir, "k1.toml", "[lab.optics]\ndistortion_k1 = -40\n"), "lab.optics.distortion_k1");
    fails_naming(&write(&dir, "rep.toml", "[lab.stage]\nrepeatability_nm = -1\n"), "lab.stage.repeatability_nm");
    fails_naming(
        &write(&dir, "relief.toml", "[lab.specimen]\nrelief_um = 5\nrelief_scale_mm = 0\n"),
        "lab.specimen.relief_scale_mm",
    );
    fails_naming(&write(&dir, "gradient.toml", "[servo]\ngradient = \"sobel\"\n"), "servo.gradient");
    fails_naming(&write(&dir, "defocus.toml", "[servo]\ndefocus = true\n"), "servo.defocus");
    // The real bench's barrel distortion folds a parallel camera's field (its radius is
    // normalised by half the image side there): refused, not an out-of-memory crash.
    fails_naming(
        &write(&dir, "fold.toml", "[lab.camera]\nprojection = \"parallel\"\n[lab.optics]\ndistortion_k1 = -0.5\n"),
        "lab.optics.distortion_k1",
    );
    fails_naming(
        &write(&dir, "bna.toml", "[lab.believed]\nnumerical_aperture = -0.1\n"),
        "lab.believed.numerical_aperture",
    );
    let out = bin().arg("scenario").arg(dir.join("absent.toml")).output().unwrap();
    assert!(!out.status.success());
    std::fs::remove_dir_all(&dir).ok();
}

/// Each iteration's time is measured phase by phase, and the phases agree with the physics of
/// a paced lab (a 30 fps camera, a stage at 5 mm/s and 20°/s): every move's command and motion
/// phases together last at least the commanded step's length over the stage's speed (the
/// stage starts moving when it takes the command; the step read from the
/// reported poses of consecutive iterations), every acquisition at least its frames' periods
/// after the first (the camera paces frame to frame), and the phases add up to no more than the
/// iteration. Within them: every acquisition lasts at least an exposure and a readout (10 and
/// 15 ms), its parts (the wait, the exposures, the readout) add up to it, and the settle is
/// part of the motion. Lower bounds only: a loaded machine may take longer, never shorter.
/// Frames by need: one one-frame image confirms the end.
#[test]
fn a_paced_runs_timeline_follows_its_camera_and_its_stage() {
    let dir = std::env::temp_dir().join(format!("photoservo-timeline-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let base = std::fs::read_to_string(root.join("configs/scenarios/seed-fig5.toml")).unwrap();
    let file = write(
        &dir,
        "paced.toml",
        &(base
            + "\n[lab.sensor]\nnoise_sigma = 1.0\nfps = 30\nrealtime = true\n[lab.stage]\nspeed_mm_s = 5.0\nangular_speed_deg_s = 20.0\nsettle_tau_ms = 2\n"),
    );
    let csv = dir.join("paced.csv");
    let out = bin().arg("scenario").arg(&file).arg("--csv").arg(&csv).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|c| c.parse().unwrap()).collect()).collect();
    assert!(rows.len() >= 3, "{text}");
    let frame_ms = 1000.0 / 30.0;
    for (k, r) in rows.iter().enumerate() {
        let phases: f64 =
            ["pose_ms", "acquire_ms", "compute_ms", "command_ms", "motion_ms"].iter().map(|p| r[col(p)]).sum();
        assert!(phases <= r[col("total_ms")] + 1e-3, "iteration {}: phases {phases} ms over the total", k + 1);
        let parts: f64 = ["wait_ms", "exposure_ms", "readout_ms"].iter().map(|p| r[col(p)]).sum();
        assert!(
            (parts - r[col("acquire_ms")]).abs() < 0.01,
            "iteration {}: parts {parts} ms of the acquisition",
            k + 1
        );
        assert!(r[col("exposure_ms")] >= 10.0 * 0.99 && r[col("readout_ms")] >= 15.0 * 0.99, "iteration {}", k + 1);
        assert!(r[col("settle_ms")] <= r[col("motion_ms")], "iteration {}: the settle within the motion", k + 1);
        assert_eq!(r[col("stale_frames")], 0.0, "a triggered camera exposes after each settle");
        if let Some(next) = rows.get(k + 1) {
            let d = |a: &str| next[col(a)] - r[col(a)];
            let lin_mm = (d("x_um").powi(2) + d("y_um").powi(2) + d("z_um").powi(2)).sqrt() * 1e-3;
            let ang = d("rx_deg").abs().max(d("ry_deg").abs()).max(d("rz_deg").abs());
            let travel_ms = (lin_mm / 5.0).max(ang / 20.0) * 1e3;
            // The stage starts the move when it takes the command, inside the command phase: a
            // move of a few tens of µs can be done by the time the command returns (seen on a
            // clean clone: 0.008 ms of motion after a 0.09 ms move's command).
            let moving = r[col("command_ms")] + r[col("motion_ms")];
            assert!(
                moving >= 0.95 * travel_ms,
                "iteration {}: command and motion {moving} ms for a {travel_ms} ms move",
                k + 1
            );
        }
    }
    // The first iteration moves the stage about 1.4 mm: a quarter of a second at 5 mm/s.
    assert!(rows[0][col("motion_ms")] > 200.0, "{text}");
    // Its settle: 2 ms × ln(0.02 × 1 mm / 1 nm) ≈ 20 ms (its largest axis, z), less a poll.
    assert!(rows[0][col("settle_ms")] >= 17.0, "{text}");
    // A fine iteration averages frames_fine = 4 frames: three frame periods at least after the first.
    let fine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[col("level")] == 0.0).collect();
    assert!(fine.iter().any(|r| r[col("acquire_ms")] >= 3.0 * frame_ms * 0.95), "{text}");
    // The end: the last fine correction commanded (it moved), then the confirming images of
    // one frame each (under two frame periods), the stage holding (no motion).
    let last_fine = rows.iter().rposition(|r| r[col("acquire_ms")] >= 3.0 * frame_ms * 0.95).unwrap();
    assert!(rows[last_fine][col("motion_ms")] > 0.0, "the last fine correction is commanded: {text}");
    let confirming = &rows[last_fine + 1..];
    // The stop rule's 3 in a row: the fine correction is the evidence of its 4 frames, so one
    // one-frame image confirms it (the "confirm the end with one frame").
    assert_eq!(confirming.len(), 1, "one confirming image: {text}");
    for r in confirming {
        assert_eq!(r[col("motion_ms")], 0.0, "a confirmation moves nothing: {text}");
        assert!(r[col("acquire_ms")] < 2.0 * frame_ms, "a confirmation takes one frame: {text}");
    }
}
