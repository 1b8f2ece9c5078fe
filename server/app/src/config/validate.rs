//! What every part of the configuration shares: the
//! checks of a value against its [`Range`](super::ranges::Range), the filters' own rules
//! (median window, Gaussian σ), and TOML errors turned into named fields.

pub(crate) use super::error::{ConfigError, err};
use super::ranges::{self as r, Range};

/// A median window: odd, 3 to 9, or 0 (or 1) for none ([`r::MEDIAN_WINDOW`]).
pub fn median_window(w: usize, field: &str) -> Result<Option<usize>, ConfigError> {
    match w {
        0 | 1 => Ok(None),
        w if w % 2 == 1 && (3..=9).contains(&w) => Ok(Some(w)),
        w => err(field, format!("must be {} (got {w})", r::MEDIAN_WINDOW.describe())),
    }
}

/// A Gaussian filter σ in pixels: (0, 10], or 0 for none ([`r::GAUSSIAN_SIGMA`]).
pub fn gaussian_sigma(s: f64, field: &str) -> Result<Option<f64>, ConfigError> {
    let s = r::GAUSSIAN_SIGMA.check(s, field)?;
    Ok((s > 0.0).then_some(s))
}

/// An optional real field: the default when absent, else checked against its range.
pub(crate) fn real(v: Option<f64>, default: f64, range: Range, field: &str) -> Result<f64, ConfigError> {
    match v {
        Some(x) => range.check(x, field),
        None => Ok(default),
    }
}

/// An optional integer field: the default when absent, else checked against its range.
pub(crate) fn int(v: Option<usize>, default: usize, range: Range, field: &str) -> Result<usize, ConfigError> {
    match v {
        Some(x) => range.check_usize(x, field),
        None => Ok(default),
    }
}

pub(crate) fn positive(v: f64, field: &str) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 { Ok(v) } else { err(field, format!("must be a finite number > 0 (got {v})")) }
}
pub(crate) fn nonneg(v: f64, field: &str) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= 0.0 { Ok(v) } else { err(field, format!("must be a finite number >= 0 (got {v})")) }
}

/// A TOML error as a [`ConfigError`] naming the dotted field at the error's location.
pub fn toml_error(text: &str, e: &toml::de::Error) -> ConfigError {
    let msg = e.message().to_string();
    let Some(span) = e.span() else {
        return ConfigError { field: "file".into(), message: msg };
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count();
    let lines: Vec<&str> = text.lines().collect();
    let key = lines.get(line_no).and_then(|l| l.split_once('=')).map(|(k, _)| k.trim().to_string());
    let section = lines[..line_no.min(lines.len())].iter().rev().find_map(|l| {
        let t = l.trim();
        (t.starts_with('[') && t.ends_with(']')).then(|| t.trim_matches(|c| c == '[' || c == ']').to_string())
    });
    let field = match (section, key) {
        (Some(s), Some(k)) => format!("{s}.{k}"),
        (None, Some(k)) => k,
        (Some(s), None) => s,
        (None, None) => "file".into(),
    };
    ConfigError { field, message: format!("{msg} (line {})", line_no + 1) }
}
