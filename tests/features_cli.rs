//! `photoservo scenario` on the photometric features other than the luminance (issue 33):
//! ViSP's DCT and PCA mappings, photometric moments and photometric Gaussian mixtures, each
//! within its own precision bound, and their settings' bad values refused naming the field.

mod common;
use common::cli::{AXES, fails_naming, scenario, write};

/// The compressed features (DCT, PCA: ViSP's mappings) under Gauss-Newton from the seed's
/// Fig. 4 start: each converges, ends within twice its own precision bound on every axis, and
/// that bound is wider than the luminance's (k coefficients keep part of the image's
/// information) by the ratio its own matrix gives, never narrower. The PCA run learns its
/// basis from 60 images the simulated lab takes around the desired pose.
#[test]
fn the_mapped_features_converge_within_their_own_bound() {
    let dir = std::env::temp_dir().join(format!("photoservo-mapped-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let luminance = scenario("configs/scenarios/seed-fig4.toml", &[]);
    for (method, extra) in [("visp-dct", ""), ("visp-pca", "pca_images = 60\n")] {
        let file = write(
            &dir,
            &format!("{method}.toml"),
            &format!("method = \"{method}\"\n[initial]\nrx_deg = 2.0\n[servo]\nlaw = \"gn\"\nlambda = 1.0\n{extra}"),
        );
        let v = scenario(file.to_str().unwrap(), &[]);
        assert_eq!(v["converged"], true, "{method}: {v}");
        for k in AXES {
            let e = v["final_error"][k].as_f64().unwrap().abs();
            let b = v["precision_bound"][k].as_f64().unwrap();
            assert!(e <= 2.0 * b, "{method} {k}: |error| {e} above twice its bound {b}");
            let lb = luminance["precision_bound"][k].as_f64().unwrap();
            assert!(b > lb, "{method} {k}: bound {b} not wider than the luminance's {lb}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Photometric moments (`servo.feature = "moments"`, the default law) from an offset on all
/// six axes: the run converges, every axis is bounded (the tilts too, from the third-order
/// invariants) and each ends within twice its bound.
#[test]
fn the_moments_feature_servos_all_six_axes_within_its_bound() {
    let dir = std::env::temp_dir().join(format!("photoservo-moments-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = write(
        &dir,
        "moments.toml",
        "[initial]\nx_um = 100.0\ny_um = -50.0\nz_um = 200.0\nrx_deg = 0.5\nry_deg = -0.3\nrz_deg = 2.0\n\
         [servo]\nfeature = \"moments\"\n",
    );
    let v = scenario(file.to_str().unwrap(), &[]);
    assert_eq!(v["converged"], true, "{v}");
    for k in ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"] {
        let e = v["final_error"][k].as_f64().unwrap().abs();
        let b = v["precision_bound"][k].as_f64().unwrap_or_else(|| panic!("{k} unbounded: {v}"));
        assert!(e <= 2.0 * b, "{k}: |error| {e} above twice its bound {b}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Photometric Gaussian mixtures under the default law (`servo.feature = "pgm"`: the global
/// steps, then the extension from 24 px down to 1 px) from the seed's Fig. 5 start: the run
/// converges and ends within twice its own bound on every axis; that bound, the sandwich of
/// the mixture's correlated samples, is no narrower than the luminance's (a linear map of the
/// pixels cannot hold more than they do) and within 1.5 times it (at 1 px little is lost).
#[test]
fn the_mixtures_converge_within_their_own_bound() {
    let dir = std::env::temp_dir().join(format!("photoservo-pgm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let luminance = scenario("configs/scenarios/seed-fig5.toml", &[]);
    let file = write(&dir, "pgm.toml", "[servo]\nfeature = \"pgm\"\n");
    let v = scenario(file.to_str().unwrap(), &["--initial", "500,500,-1000,2,-2,-2"]);
    assert_eq!(v["converged"], true, "{v}");
    for k in AXES {
        let e = v["final_error"][k].as_f64().unwrap().abs();
        let b = v["precision_bound"][k].as_f64().unwrap();
        let lb = luminance["precision_bound"][k].as_f64().unwrap();
        assert!(e <= 2.0 * b, "{k}: |error| {e} above twice its bound {b}");
        assert!(b >= lb && b <= 1.5 * lb, "{k}: bound {b} against the luminance's {lb}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The mixtures' authors' law (`method = "pgm"`: Gauss-Newton, gain 0.1, the matrix at the
/// current image at constant depth, the extension moved on by their residual rule after 60
/// iterations) from 100 µm off in x converges, after more than 60 iterations (their rule
/// holds the first extension that long), within twice its bound.
#[test]
fn the_authors_mixture_law_converges_from_a_shift() {
    let dir = std::env::temp_dir().join(format!("photoservo-pgm-law-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = write(&dir, "pgm.toml", "method = \"pgm\"\n[initial]\nx_um = 100.0\n");
    let v = scenario(file.to_str().unwrap(), &[]);
    assert_eq!(v["converged"], true, "{v}");
    assert!(v["iterations"].as_u64().unwrap() > 60, "{v}");
    for k in AXES {
        let e = v["final_error"][k].as_f64().unwrap().abs();
        let b = v["precision_bound"][k].as_f64().unwrap();
        assert!(e <= 2.0 * b, "{k}: |error| {e} above twice its bound {b}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_mixture_settings_fail_naming_the_field() {
    let dir = std::env::temp_dir().join(format!("photoservo-pgm-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let pgm = |name: &str, extra: &str| write(&dir, name, &format!("[servo]\nfeature = \"pgm\"\n{extra}"));
    fails_naming(&pgm("lambda.toml", "pgm_lambda_px = 0\n"), "servo.pgm_lambda_px");
    fails_naming(&pgm("levels.toml", "pgm_levels = 0\n"), "servo.pgm_levels");
    fails_naming(&pgm("order.toml", "pgm_lambda_px = 2\npgm_lambda_min_px = 3\n"), "servo.pgm_lambda_min_px");
    // A 200-px extension sums a 1201-pixel window: wider than a 512-pixel camera's region.
    fails_naming(&pgm("wide.toml", "pgm_lambda_px = 200\n"), "pgm_lambda_px");
    std::fs::remove_dir_all(&dir).ok();
}

/// A Krawtchouk p outside (0, 1) or a Hahn parameter at or below −1 (where the weight is not
/// summable) stops the scenario before it starts, naming the field, whichever feature is chosen.
#[test]
fn bad_discrete_moment_settings_fail_naming_the_field() {
    let dir = std::env::temp_dir().join(format!("photoservo-moments-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let with = |name: &str, body: &str| write(&dir, name, &format!("[servo]\n{body}"));
    fails_naming(&with("p0.toml", "feature = \"krawtchouk\"\nkrawtchouk_p = 0\n"), "servo.krawtchouk_p");
    fails_naming(&with("p1.toml", "feature = \"krawtchouk\"\nkrawtchouk_p = 1\n"), "servo.krawtchouk_p");
    fails_naming(&with("alpha.toml", "feature = \"hahn\"\nhahn_alpha = -1\n"), "servo.hahn_alpha");
    fails_naming(&with("beta.toml", "feature = \"hahn\"\nhahn_beta = 1e9\n"), "servo.hahn_beta");
    fails_naming(&with("unused.toml", "feature = \"luminance\"\nkrawtchouk_p = 2\n"), "servo.krawtchouk_p");
    std::fs::remove_dir_all(&dir).ok();
}
