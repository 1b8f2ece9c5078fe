//! `photoservo noise-map`, the seed's Fig. 6 headless, against what the simulated camera is
//! known to do: a sensor with σ = 3 per frame and 8-bit quantisation gives a mean per-pixel σ of
//! sqrt(3² + 1/12) within the estimate's spread, the map is a PNG of the camera's size, each
//! frame's error per pixel against the mean of n frames is σ·sqrt((n − 1)/n), and the median
//! filter of eq. 17 lowers it (the seed: "about 1 instead of 3"). Bad arguments exit non-zero
//! with a message naming them.

mod common;
use std::process::Command;

#[test]
fn the_noise_map_of_a_known_sensor() {
    let d = common::TempDir::new("noise-map");
    let out = d.path().join("noise.png");
    let run = Command::new(env!("CARGO_BIN_EXE_photoservo"))
        .args(["noise-map", "--frames", "12", "--json", "--config"])
        .arg(common::root().join("tests/configs/noisy.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let want = (9.0f64 + 1.0 / 12.0).sqrt();
    let mean = v["summary"]["mean_sigma"].as_f64().unwrap();
    assert!((mean - want).abs() < 0.05 * want, "mean σ {mean}, sensor {want}: {v}");
    // The σ the bound takes is the sensor's with the rounding counted once, as for the
    // simulated sensor's own σ (the frames' variance already holds it).
    let bound = v["summary"]["sigma_for_bound"].as_f64().unwrap();
    assert!((bound - want).abs() < 0.05 * want, "σ for the bound {bound}, sensor {want}: {v}");
    let raw = v["error_per_pixel"]["raw_median"].as_f64().unwrap();
    let expect = want * (11.0f64 / 12.0).sqrt();
    assert!((raw - expect).abs() < 0.05 * expect, "raw error {raw}, expected {expect}");
    let filtered = v["error_per_pixel"]["filtered_median"].as_f64().unwrap();
    assert!(filtered < 0.7 * raw, "the median filter lowers the error: {filtered} vs {raw}");
    assert_eq!(v["error_per_pixel"]["raw"].as_array().unwrap().len(), 12);
    let img = image::open(&out).unwrap();
    assert_eq!(
        (img.width(), img.height()),
        (v["width"].as_u64().unwrap() as u32, v["height"].as_u64().unwrap() as u32)
    );

    for (args, needle) in [(&["--frames", "1"][..], "--frames"), (&["--median", "4"][..], "--median")] {
        let r = Command::new(env!("CARGO_BIN_EXE_photoservo"))
            .arg("noise-map")
            .args(args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!r.status.success());
        assert!(String::from_utf8_lossy(&r.stderr).contains(needle), "{}", String::from_utf8_lossy(&r.stderr));
    }
}
