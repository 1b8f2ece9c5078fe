//! Stored targets: a desired image kept under a name with its pose and acquisition settings
//! (`targets` table: name, info JSON, the mean of its frames as little-endian f32, the PNG
//! shown). Written by the store's writer, read by handlers and the control thread.

use super::StoreError;
use crate::server::protocol::TargetInfo;
use photoservo_core::ImageF32;
use rusqlite::{Connection, OptionalExtension, params};

pub(super) const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS targets (
    name TEXT PRIMARY KEY,
    info TEXT NOT NULL,
    mean BLOB NOT NULL,
    png BLOB NOT NULL
 );";

/// The longest target name.
pub const NAME_MAX: usize = 64;

/// Whether `name` may name a target: 1 to [`NAME_MAX`] ASCII letters, digits, `.`, `_`, `-`,
/// the first a letter or digit (so that it sits in a URL path and a file name as it is).
pub fn valid_name(name: &str) -> bool {
    let b = name.as_bytes();
    !b.is_empty()
        && b.len() <= NAME_MAX
        && b[0].is_ascii_alphanumeric()
        && b.iter().all(|c| c.is_ascii_alphanumeric() || matches!(c, b'.' | b'_' | b'-'))
}

/// The JSON Schema pattern equal to [`valid_name`] (with `maxLength` [`NAME_MAX`]).
pub const NAME_PATTERN: &str = "^[A-Za-z0-9][A-Za-z0-9._-]*$";

pub(super) fn save(c: &Connection, info: &TargetInfo, mean: &[u8], png: &[u8]) -> Result<(), rusqlite::Error> {
    let json = serde_json::to_string(info).unwrap_or_default();
    c.execute(
        "INSERT OR REPLACE INTO targets (name, info, mean, png) VALUES (?1, ?2, ?3, ?4)",
        params![info.name, json, mean, png],
    )?;
    Ok(())
}

pub(super) fn delete(c: &Connection, name: &str) -> Result<bool, rusqlite::Error> {
    Ok(c.execute("DELETE FROM targets WHERE name = ?1", params![name])? > 0)
}

fn info(json: String) -> Option<TargetInfo> {
    serde_json::from_str(&json).ok()
}

pub fn list(c: &Connection) -> Result<Vec<TargetInfo>, StoreError> {
    let mut st = c.prepare("SELECT info FROM targets ORDER BY name")?;
    let rows = st.query_map([], |r| r.get::<_, String>(0))?;
    let mut out = Vec::new();
    for r in rows {
        out.extend(info(r?));
    }
    Ok(out)
}

pub fn get(c: &Connection, name: &str) -> Result<Option<TargetInfo>, StoreError> {
    let j: Option<String> =
        c.query_row("SELECT info FROM targets WHERE name = ?1", params![name], |r| r.get(0)).optional()?;
    Ok(j.and_then(info))
}

pub fn png(c: &Connection, name: &str) -> Result<Option<Vec<u8>>, StoreError> {
    Ok(c.query_row("SELECT png FROM targets WHERE name = ?1", params![name], |r| r.get(0)).optional()?)
}

/// The mean image as stored: little-endian f32, row after row.
pub fn mean_bytes(img: &ImageF32) -> Vec<u8> {
    img.data.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// A target with its mean image; `None` when there is no such target, an error when its image
/// does not have the size its info states (a damaged row is not servoed to).
pub fn load(c: &Connection, name: &str) -> Result<Option<(TargetInfo, ImageF32)>, StoreError> {
    let row: Option<(String, Vec<u8>)> = c
        .query_row("SELECT info, mean FROM targets WHERE name = ?1", params![name], |r| Ok((r.get(0)?, r.get(1)?)))
        .optional()?;
    let Some((json, bytes)) = row else { return Ok(None) };
    let Some(info) = info(json) else {
        return Err(StoreError::Unwritable(format!("target {name:?}: its record cannot be read")));
    };
    let (w, h) = (info.width as usize, info.height as usize);
    if bytes.len() != w * h * 4 {
        return Err(StoreError::Unwritable(format!(
            "target {name:?}: its image holds {} bytes, not the {w} × {h} × 4 its record states",
            bytes.len()
        )));
    }
    let mut img = ImageF32::new(w, h);
    for (d, b) in img.data.iter_mut().zip(bytes.chunks_exact(4)) {
        *d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    Ok(Some((info, img)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rule and its JSON Schema pattern agree (the pattern's character classes spelled out).
    #[test]
    fn names_follow_the_stated_rule() {
        for ok in ["a", "site-a", "Tool_2.v3", "0", &"x".repeat(NAME_MAX)] {
            assert!(valid_name(ok), "{ok}");
        }
        for bad in ["", "-a", ".a", "_a", "a b", "a/b", "é", "a\n", &"x".repeat(NAME_MAX + 1), "a%2Fb"] {
            assert!(!valid_name(bad), "{bad:?}");
        }
        assert_eq!(NAME_PATTERN, "^[A-Za-z0-9][A-Za-z0-9._-]*$");
    }

    /// f32 bytes round-trip exactly through the blob.
    #[test]
    fn the_mean_image_round_trips_bit_for_bit() {
        let c = Connection::open_in_memory().unwrap();
        c.execute_batch(SCHEMA).unwrap();
        let mut img = ImageF32::new(3, 2);
        img.data.copy_from_slice(&[0.1, 255.0, 1e-7, 17.25, 3.0, f32::MIN_POSITIVE]);
        let info = TargetInfo {
            name: "a".into(),
            captured_at: 1.0,
            pose: crate::config::PoseUmDeg::from_array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]),
            frames: 4,
            median_window: None,
            gaussian_sigma: None,
            width: 3,
            height: 2,
            precision_bound: None,
            bound_parts: None,
            frames_needed: None,
            image: "/api/targets/a/image.png".into(),
        };
        save(&c, &info, &mean_bytes(&img), b"png").unwrap();
        let (back, got) = load(&c, "a").unwrap().unwrap();
        assert_eq!(back, info);
        assert_eq!(
            got.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            img.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert!(load(&c, "b").unwrap().is_none());
        c.execute("UPDATE targets SET mean = x'00'", []).unwrap();
        assert!(load(&c, "a").is_err(), "a damaged image is refused");
        assert!(delete(&c, "a").unwrap() && !delete(&c, "a").unwrap());
    }
}
