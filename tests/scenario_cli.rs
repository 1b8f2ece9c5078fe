//! `photoservo scenario` end to end: the seed's experiments converge in simulation, the noisy
//! one ends within 3x the precision bound, and bad scenario files fail naming their field.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_photoservo"))
}

fn scenario(path: &str, extra: &[&str]) -> Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = bin()
        .arg("scenario")
        .arg(root.join(path))
        .arg("--json")
        .args(extra)
        .output()
        .expect("run photoservo");
    assert!(
        out.status.success(),
        "scenario {path} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

const AXES: [&str; 6] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];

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

/// Under σ = 2 noise, each of three trials ends within 3x the precision bound on every axis.
#[test]
fn seed_fig5_noise_ends_within_three_bounds() {
    let v = scenario(
        "configs/scenarios/seed-fig5-noise.toml",
        &["--trials", "3", "--seed", "5"],
    );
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

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn fails_naming(file: &Path, needle: &str) {
    let out = bin().arg("scenario").arg(file).output().unwrap();
    assert!(!out.status.success(), "{} should fail", file.display());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(needle),
        "message {err:?} does not name {needle:?}"
    );
}

#[test]
fn bad_scenario_files_fail_naming_the_field() {
    let dir = std::env::temp_dir().join(format!("photoservo-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    fails_naming(
        &write(&dir, "unknown.toml", "[initial]\nx_um = 1\nfoo = 2\n"),
        "foo",
    );
    fails_naming(
        &write(&dir, "range.toml", "[initial]\nrz_deg = 25\n"),
        "initial.rz_deg",
    );
    fails_naming(
        &write(&dir, "frames.toml", "[servo]\nframes = 0\n"),
        "servo.frames",
    );
    fails_naming(
        &write(&dir, "median.toml", "[servo]\nmedian_window = 4\n"),
        "servo.median_window",
    );
    fails_naming(
        &write(&dir, "texture.toml", "[lab]\ntexture = \"no-such.png\"\n"),
        "lab.texture",
    );
    fails_naming(
        &write(&dir, "type.toml", "[initial]\nx_um = \"far\"\n"),
        "x_um",
    );
    fails_naming(
        &write(&dir, "method.toml", "method = \"magic\"\n"),
        "method",
    );
    let out = bin()
        .arg("scenario")
        .arg(dir.join("absent.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    std::fs::remove_dir_all(&dir).ok();
}
