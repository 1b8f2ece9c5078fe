//! Camera pixel formats to 8-bit grey levels, for cameras that deliver more than grey bytes
//! (GenICam's Mono10/12/16, Bayer mosaics, packed RGB). Codes are the GenICam Pixel Format
//! Naming Convention's (PFNC), which Aravis and every GigE Vision / USB3 Vision camera use.
//!
//! - MonoN (N = 10, 12, 16; one little-endian u16 per pixel): grey = v >> (N − 8), the top 8
//!   bits, so that the camera's full scale stays full scale.
//! - Bayer 8-bit (any of the four phases): grey(x, y) = the mean of the 2×2 window at
//!   (x, y)…(x+1, y+1) (mirrored at the last row and column). Any 2×2 window of a Bayer mosaic
//!   holds one red, two green and one blue site, so this is (R + 2G + B) / 4 whatever the phase:
//!   a luminance with no demosaicing and no colour shift at edges of phase.
//! - RGB8 / BGR8 packed: Rec. 601 luma, (299 R + 587 G + 114 B) / 1000, rounded.

use photoservo_core::ImageU8;

/// The formats handled, by their PFNC code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelFormat {
    Mono8,
    Mono10,
    Mono12,
    Mono16,
    BayerGR8,
    BayerRG8,
    BayerGB8,
    BayerBG8,
    Rgb8,
    Bgr8,
}

impl PixelFormat {
    /// The format of a PFNC code, if it is one of those handled.
    pub fn from_pfnc(code: u32) -> Option<Self> {
        Some(match code {
            0x0108_0001 => PixelFormat::Mono8,
            0x0110_0003 => PixelFormat::Mono10,
            0x0110_0005 => PixelFormat::Mono12,
            0x0110_0007 => PixelFormat::Mono16,
            0x0108_0008 => PixelFormat::BayerGR8,
            0x0108_0009 => PixelFormat::BayerRG8,
            0x0108_000A => PixelFormat::BayerGB8,
            0x0108_000B => PixelFormat::BayerBG8,
            0x0218_0014 => PixelFormat::Rgb8,
            0x0218_0015 => PixelFormat::Bgr8,
            _ => return None,
        })
    }

    /// The GenICam name (`PixelFormat` feature's entry).
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Mono8 => "Mono8",
            PixelFormat::Mono10 => "Mono10",
            PixelFormat::Mono12 => "Mono12",
            PixelFormat::Mono16 => "Mono16",
            PixelFormat::BayerGR8 => "BayerGR8",
            PixelFormat::BayerRG8 => "BayerRG8",
            PixelFormat::BayerGB8 => "BayerGB8",
            PixelFormat::BayerBG8 => "BayerBG8",
            PixelFormat::Rgb8 => "RGB8",
            PixelFormat::Bgr8 => "BGR8",
        }
    }

    /// Bytes per pixel.
    pub fn bytes(self) -> usize {
        match self {
            PixelFormat::Mono10 | PixelFormat::Mono12 | PixelFormat::Mono16 => 2,
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
            _ => 1,
        }
    }
}

/// Why a frame could not be converted.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PixelError {
    #[error("{format:?} frame of {got} bytes, expected {want} for {width}x{height}")]
    Short { format: PixelFormat, got: usize, want: usize, width: usize, height: usize },
}

/// Writes `src` (`out.width` × `out.height` pixels of `format`, rows packed) into `out` as grey
/// levels (see the module doc).
pub fn to_grey(format: PixelFormat, src: &[u8], out: &mut ImageU8) -> Result<(), PixelError> {
    let (w, h) = (out.width, out.height);
    let want = w * h * format.bytes();
    if src.len() < want {
        return Err(PixelError::Short { format, got: src.len(), want, width: w, height: h });
    }
    let src = &src[..want];
    match format {
        PixelFormat::Mono8 => out.data.copy_from_slice(src),
        PixelFormat::Mono10 | PixelFormat::Mono12 | PixelFormat::Mono16 => {
            let shift = match format {
                PixelFormat::Mono10 => 2,
                PixelFormat::Mono12 => 4,
                _ => 8,
            };
            for (o, px) in out.data.iter_mut().zip(src.chunks_exact(2)) {
                let v = u16::from_le_bytes([px[0], px[1]]) >> shift;
                *o = v.min(255) as u8;
            }
        }
        PixelFormat::BayerGR8 | PixelFormat::BayerRG8 | PixelFormat::BayerGB8 | PixelFormat::BayerBG8 => {
            for y in 0..h {
                let y1 = if y + 1 < h { y + 1 } else { y.saturating_sub(1) };
                let (r0, r1) = (&src[y * w..(y + 1) * w], &src[y1 * w..(y1 + 1) * w]);
                let row = &mut out.data[y * w..(y + 1) * w];
                for x in 0..w {
                    let x1 = if x + 1 < w { x + 1 } else { x.saturating_sub(1) };
                    let s = r0[x] as u32 + r0[x1] as u32 + r1[x] as u32 + r1[x1] as u32;
                    row[x] = ((s + 2) / 4) as u8;
                }
            }
        }
        PixelFormat::Rgb8 | PixelFormat::Bgr8 => {
            let (ri, bi) = if format == PixelFormat::Rgb8 { (0, 2) } else { (2, 0) };
            for (o, px) in out.data.iter_mut().zip(src.chunks_exact(3)) {
                let l = 299 * px[ri] as u32 + 587 * px[1] as u32 + 114 * px[bi] as u32;
                *o = ((l + 500) / 1000) as u8;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grey(format: PixelFormat, w: usize, h: usize, src: &[u8]) -> Vec<u8> {
        let mut out = ImageU8::new(w, h);
        to_grey(format, src, &mut out).unwrap();
        out.data
    }

    /// Full scale stays full scale and the top bits are kept, for each bit depth.
    #[test]
    fn mono_depths_keep_their_top_eight_bits() {
        for (f, full) in [(PixelFormat::Mono10, 1023u16), (PixelFormat::Mono12, 4095), (PixelFormat::Mono16, 65535)] {
            let px: Vec<u8> = [0u16, full, full / 2].iter().flat_map(|v| v.to_le_bytes()).collect();
            assert_eq!(grey(f, 3, 1, &px), [0, 255, 127], "{f:?}");
        }
    }

    /// A uniform colour scene seen through each of the four Bayer phases reads the same grey,
    /// (R + 2G + B) / 4, everywhere (edges included): no phase shifts the luminance.
    #[test]
    fn every_bayer_phase_reads_a_uniform_scene_alike() {
        let (r, g, b) = (200u8, 100u8, 40u8);
        let want = ((r as u32 + 2 * g as u32 + b as u32 + 2) / 4) as u8;
        // Which colour sits at (0,0), (1,0), (0,1), (1,1) for each phase.
        for (f, sites) in [
            (PixelFormat::BayerRG8, [r, g, g, b]),
            (PixelFormat::BayerGR8, [g, r, b, g]),
            (PixelFormat::BayerGB8, [g, b, r, g]),
            (PixelFormat::BayerBG8, [b, g, g, r]),
        ] {
            let (w, h) = (7, 5);
            let src: Vec<u8> = (0..w * h).map(|i| sites[(i / w % 2) * 2 + (i % w) % 2]).collect();
            assert!(grey(f, w, h, &src).iter().all(|&v| v == want), "{f:?}");
        }
    }

    #[test]
    fn rgb_and_bgr_give_the_rec601_luma() {
        assert_eq!(grey(PixelFormat::Rgb8, 2, 1, &[255, 0, 0, 0, 0, 255]), [76, 29]);
        assert_eq!(grey(PixelFormat::Bgr8, 2, 1, &[0, 0, 255, 255, 0, 0]), [76, 29]);
        assert_eq!(grey(PixelFormat::Rgb8, 1, 1, &[255, 255, 255]), [255]);
    }

    #[test]
    fn a_short_frame_is_an_error_not_a_panic() {
        let mut out = ImageU8::new(4, 4);
        assert!(matches!(to_grey(PixelFormat::Mono16, &[0; 31], &mut out), Err(PixelError::Short { want: 32, .. })));
        assert_eq!(PixelFormat::from_pfnc(0x0108_0001), Some(PixelFormat::Mono8));
        assert_eq!(PixelFormat::from_pfnc(0x0110_0007).map(PixelFormat::name), Some("Mono16"));
        assert_eq!(PixelFormat::from_pfnc(0xdead), None);
    }
}
