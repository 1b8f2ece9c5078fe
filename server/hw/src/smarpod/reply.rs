//! The SmarPod's words: reply lines classified, the C library's error codes and their texts,
//! poses written as the controller reads them, and the multi-line `%info` replies read.

use crate::stage::{StageError, StatusLine};
use photoservo_core::Pose;

/// A reply line, classified. Parsing never panics, whatever the bytes.
#[derive(Clone, Debug, PartialEq)]
pub enum Reply {
    /// `!N`: 0 is success.
    Status(i32),
    /// Whitespace-separated numbers.
    Values(Vec<f64>),
    /// Anything else (error texts, version strings, garbage).
    Text(String),
}

pub fn parse_reply(line: &str) -> Reply {
    let t = line.trim();
    if let Some(code) = t.strip_prefix('!') {
        return match code.trim().parse::<i32>() {
            Ok(c) => Reply::Status(c),
            Err(_) => Reply::Text(t.to_string()),
        };
    }
    let parts: Vec<&str> = t.split_whitespace().collect();
    if !parts.is_empty() {
        let vals: Result<Vec<f64>, _> = parts.iter().map(|p| p.parse::<f64>()).collect();
        if let Ok(v) = vals {
            if v.iter().all(|x| x.is_finite()) {
                return Reply::Values(v);
            }
        }
    }
    Reply::Text(t.to_string())
}

/// The text for an error code of the SmarPod C library (`SmarPod.h`: 0-12 general, 500-515
/// system, 550-556 motion), as the library names them.
pub fn error_text(code: i32) -> &'static str {
    match code {
        0 => "no error",
        1 => "other error",
        2 => "system not initialized",
        3 => "no systems found",
        4 => "invalid parameter",
        5 => "communication error",
        6 => "unknown property",
        7 => "resource too old",
        8 => "feature unavailable",
        9 => "invalid system locator",
        10 => "query buffer size",
        11 => "communication timeout",
        12 => "driver error",
        500 => "status code unknown",
        501 => "invalid id",
        502 => "initialized",
        503 => "hardware model unknown",
        504 => "wrong communication mode",
        505 => "not initialized",
        506 => "invalid system id",
        507 => "not enough channels",
        508 => "invalid channel",
        509 => "channel used",
        510 => "sensors disabled",
        511 => "wrong sensor type",
        512 => "system configuration error",
        513 => "sensor not found",
        514 => "stopped",
        515 => "busy",
        550 => "not referenced",
        551 => "pose unreachable",
        552 => "command overridden",
        553 => "end stop reached",
        554 => "not stopped",
        555 => "could not reference",
        556 => "could not calibrate",
        _ => "unknown error",
    }
}

/// The typed error for a controller code.
pub fn code_error(code: i32) -> StageError {
    match code {
        550 => StageError::NotReferenced,
        551 => StageError::Unreachable,
        553 => StageError::EndStop,
        5 | 11 => StageError::Disconnected(format!("controller reports {} ({code})", error_text(code))),
        c => StageError::Controller { code: c, text: error_text(c).into() },
    }
}

/// A pose for `mov` and `rea?`: translations in millimetres with the `m` suffix (the form the
/// EPICS driver sends; a bare number is metres), to 0.1 nm; rotations in degrees, to 1e-8°.
pub fn format_pose(q: &Pose) -> String {
    format!(
        "{:.7}m {:.7}m {:.7}m {:.8} {:.8} {:.8}",
        q.x * 1e3,
        q.y * 1e3,
        q.z * 1e3,
        q.rx.to_degrees(),
        q.ry.to_degrees(),
        q.rz.to_degrees()
    )
}

/// A length as the controller reads it: `0.5m` is 0.5 mm, a bare number metres. Metres.
pub fn parse_length(s: &str) -> Option<f64> {
    let v = match s.strip_suffix('m') {
        Some(mm) => mm.parse::<f64>().ok()? * 1e-3,
        None => s.parse::<f64>().ok()?,
    };
    v.is_finite().then_some(v)
}

/// The lines of `%info version` without the `Versions:` heading, trimmed.
pub fn parse_version(lines: &[String]) -> Vec<String> {
    lines
        .iter()
        .map(|l| l.trim())
        .filter(|l| !l.is_empty() && !l.eq_ignore_ascii_case("versions:"))
        .map(str::to_string)
        .collect()
}

/// The `Name: value` lines of `%info status` (a line without a colon is kept whole as a name).
pub fn parse_status(lines: &[String]) -> Vec<StatusLine> {
    lines
        .iter()
        .map(|l| l.trim())
        .filter(|l| !l.is_empty())
        .map(|l| match l.split_once(':') {
            Some((k, v)) => StatusLine { name: k.trim().to_string(), value: v.trim().to_string() },
            None => StatusLine { name: l.to_string(), value: String::new() },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_are_classified() {
        assert_eq!(parse_reply("!0\r"), Reply::Status(0));
        assert_eq!(parse_reply(" !551 "), Reply::Status(551));
        assert_eq!(parse_reply("0.001 -2e-4 0 1.5 -2 3"), Reply::Values(vec![0.001, -2e-4, 0.0, 1.5, -2.0, 3.0]));
        assert_eq!(parse_reply("!x"), Reply::Text("!x".into()));
        assert_eq!(parse_reply("1 2 NaN"), Reply::Text("1 2 NaN".into()));
        assert_eq!(parse_reply(""), Reply::Text(String::new()));
    }

    /// The record's `mov 0.5m 0.5m -1m 2 -2 -2` is the seed's Fig. 5 pose; what the driver
    /// writes reads back as the same pose through the controller's reading of lengths.
    #[test]
    fn lengths_read_as_the_controller_reads_them() {
        assert_eq!(parse_length("0.5m"), Some(0.5e-3));
        assert_eq!(parse_length("-1m"), Some(-1e-3));
        assert_eq!(parse_length("0.0005"), Some(0.0005));
        assert_eq!(parse_length("m"), None);
        assert_eq!(parse_length("infm"), None);
        let q = Pose::from_um_deg([500.0, 500.0, -1000.0, 2.0, -2.0, -2.0]);
        let w: Vec<String> = format_pose(&q).split(' ').map(str::to_string).collect();
        assert_eq!(w[0], "0.5000000m");
        let back: Vec<f64> = w[..3].iter().map(|s| parse_length(s).unwrap()).collect();
        assert!((back[0] - q.x).abs() < 1e-13 && (back[2] - q.z).abs() < 1e-13);
        assert_eq!(w[3..], ["2.00000000", "-2.00000000", "-2.00000000"]);
    }
}
