//! The binary's command line: `photoservo scenario` run on a file, its JSON read, a file that
//! must fail naming a field.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

pub const AXES: [&str; 6] = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"];

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_photoservo"))
}

/// `photoservo scenario PATH --json EXTRA…` (PATH from the repository's root): its one JSON
/// object; the test fails when the command does.
pub fn scenario(path: &str, extra: &[&str]) -> Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = bin().arg("scenario").arg(root.join(path)).arg("--json").args(extra).output().expect("run photoservo");
    assert!(out.status.success(), "scenario {path} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The scenario file fails with a message naming `needle`.
pub fn fails_naming(file: &Path, needle: &str) {
    let out = bin().arg("scenario").arg(file).output().unwrap();
    assert!(!out.status.success(), "{} should fail", file.display());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "message {err:?} does not name {needle:?}");
}
