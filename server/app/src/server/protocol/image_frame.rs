//! The binary image frame on `/api/ws`, defined once: the server writes it with
//! [`ImageFrame::write`], the hello message describes it with [`LAYOUT`], and the dashboard's
//! decoder reads it with the offsets [`typescript`] generates into `web/src/protocol.gen.ts`.
//!
//! A 24-byte little-endian header, then the PNG: `"PSIM"` | kind u8 ([`ImageKind`]) | format u8
//! (1: PNG) | 2 reserved bytes | sequence u32 | run id u32 (0: none) | iteration u32 | scale f32
//! (the error image's ± full scale in grey levels; 0 otherwise).

/// The frame's first four bytes.
pub const MAGIC: &[u8; 4] = b"PSIM";
/// The header's length; the PNG starts here.
pub const HEADER_BYTES: usize = 24;
/// The only format: PNG.
pub const FORMAT_PNG: u8 = 1;
/// Each field's byte offset in the header.
pub const OFFSETS: [(&str, usize); 6] =
    [("kind", 4), ("format", 5), ("seq", 8), ("run", 12), ("iteration", 16), ("scale", 20)];
/// The header in words, as the hello message gives it.
pub const LAYOUT: &str = "PSIM kind:u8 format:u8 reserved:u16 seq:u32 run:u32 iteration:u32 scale:f32, little-endian";

/// What an image frame shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    Current = 1,
    Error = 2,
    Desired = 3,
}

impl ImageKind {
    pub const ALL: [ImageKind; 3] = [ImageKind::Current, ImageKind::Error, ImageKind::Desired];
    pub fn name(self) -> &'static str {
        match self {
            ImageKind::Current => "current",
            ImageKind::Error => "error",
            ImageKind::Desired => "desired",
        }
    }
}

/// One frame's header.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageFrame {
    pub kind: ImageKind,
    pub seq: u32,
    pub run_id: u32,
    pub iteration: u32,
    pub scale: f32,
}

impl ImageFrame {
    /// The whole frame: the header, then `png`.
    pub fn write(&self, png: &[u8]) -> Vec<u8> {
        let mut v = Vec::with_capacity(HEADER_BYTES + png.len());
        v.extend_from_slice(MAGIC);
        v.extend_from_slice(&[self.kind as u8, FORMAT_PNG, 0, 0]);
        v.extend_from_slice(&self.seq.to_le_bytes());
        v.extend_from_slice(&self.run_id.to_le_bytes());
        v.extend_from_slice(&self.iteration.to_le_bytes());
        v.extend_from_slice(&self.scale.to_le_bytes());
        debug_assert_eq!(v.len(), HEADER_BYTES);
        v.extend_from_slice(png);
        v
    }

    /// A frame's header read back (the tests' decoder; the dashboard has its own from the
    /// generated offsets).
    #[cfg(test)]
    pub fn read(frame: &[u8]) -> Option<(ImageFrame, &[u8])> {
        if frame.len() < HEADER_BYTES || &frame[..4] != MAGIC || frame[5] != FORMAT_PNG {
            return None;
        }
        let u32_at = |i: usize| u32::from_le_bytes(frame[i..i + 4].try_into().unwrap());
        let kind = ImageKind::ALL.into_iter().find(|k| *k as u8 == frame[4])?;
        let header = ImageFrame {
            kind,
            seq: u32_at(8),
            run_id: u32_at(12),
            iteration: u32_at(16),
            scale: f32::from_le_bytes(frame[20..24].try_into().unwrap()),
        };
        Some((header, &frame[HEADER_BYTES..]))
    }
}

/// The frame's constants for the dashboard (appended to `protocol.gen.ts`).
pub fn typescript() -> String {
    let kinds: Vec<String> = ImageKind::ALL.iter().map(|k| format!("{}: \"{}\"", *k as u8, k.name())).collect();
    let offsets: Vec<String> = OFFSETS.iter().map(|(n, o)| format!("{n}: {o}")).collect();
    format!(
        "export const IMAGE_MAGIC = \"{}\";\nexport const IMAGE_HEADER_BYTES = {HEADER_BYTES};\nexport const IMAGE_FORMAT_PNG = {FORMAT_PNG};\n\
         export const IMAGE_KINDS = {{ {} }} as const;\nexport const IMAGE_OFFSETS = {{ {} }} as const;\n",
        std::str::from_utf8(MAGIC).unwrap_or("PSIM"),
        kinds.join(", "),
        offsets.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame read back is the one written, with every field at the offset the layout names
    /// (each field set to a distinct value, read at its own offset).
    #[test]
    fn a_frame_round_trips_and_its_fields_sit_at_their_offsets() {
        let h = ImageFrame { kind: ImageKind::Error, seq: 0x0102_0304, run_id: 77, iteration: 123_456, scale: 12.5 };
        let bytes = h.write(b"png!");
        assert_eq!(ImageFrame::read(&bytes), Some((h, &b"png!"[..])));
        let at = |name: &str| OFFSETS.iter().find(|(n, _)| *n == name).unwrap().1;
        assert_eq!(bytes[at("kind")], 2);
        assert_eq!(bytes[at("format")], FORMAT_PNG);
        assert_eq!(u32::from_le_bytes(bytes[at("seq")..at("seq") + 4].try_into().unwrap()), 0x0102_0304);
        assert_eq!(u32::from_le_bytes(bytes[at("run")..at("run") + 4].try_into().unwrap()), 77);
        assert_eq!(u32::from_le_bytes(bytes[at("iteration")..at("iteration") + 4].try_into().unwrap()), 123_456);
        assert_eq!(f32::from_le_bytes(bytes[at("scale")..at("scale") + 4].try_into().unwrap()), 12.5);
        assert!(LAYOUT.starts_with("PSIM kind:u8 format:u8 reserved:u16 seq:u32 run:u32 iteration:u32 scale:f32"));
        assert_eq!(ImageFrame::read(&bytes[..20]), None, "a short frame is not one");
    }
}
