//! Specimen textures.
//!
//! - [`procedural`]: a seeded texture with structure at every scale from millimetres down to
//!   about 50 µm: five octaves of smooth value noise (cells 2.4 mm to 0.15 mm), plus scattered
//!   micro-structures (rectangular pads and round pits, 60-400 µm), band-limited by a Gaussian of
//!   σ = 20 µm so that the image gradient is meaningful at the microscope's ~20 µm pixels. It is
//!   not white noise: neighbouring pixels are correlated, as on a real specimen.
//! - [`from_file`]: a PNG or JPEG image, converted to grey, stretched over the specimen.

use crate::raster;
use crate::rng::Rng;
use photoservo_core::ImageF32;
use photoservo_core::filters::{Scratch, gaussian};
use photoservo_core::render::Texture;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum TextureError {
    #[error("cannot read texture {path}: {source}")]
    Read { path: String, source: image::ImageError },
    #[error("texture {path} is empty")]
    Empty { path: String },
}

/// A procedural specimen of `width_m` x `height_m` at `texel_m` pitch.
///
/// Every feature is placed in metres and every noise node's value is a hash of (seed, octave,
/// node), so that the specimen is a function of the physical position: a change of `texel_m`
/// by one ulp (10e-6 written, or 10 µm converted) resamples the same specimen rather than
/// drawing another (which a sequential draw sized by the texel count did).
pub fn procedural(seed: u64, width_m: f64, height_m: f64, texel_m: f64) -> Texture {
    let w = (width_m / texel_m).round().max(2.0) as usize;
    let h = (height_m / texel_m).round().max(2.0) as usize;
    let mut img = ImageF32::new(w, h);
    let octaves = [(2.4e-3, 1.0), (1.2e-3, 0.8), (0.6e-3, 0.65), (0.3e-3, 0.5), (0.15e-3, 0.4)];
    for (k, &(cell_m, amp)) in octaves.iter().enumerate() {
        let node = |a: usize, b: usize| node_value(seed, k as u64, a as u64, b as u64);
        for j in 0..h {
            let fy = j as f64 * texel_m / cell_m;
            let (gy, ty) = (fy.floor() as usize, smooth((fy - fy.floor()) as f32));
            for i in 0..w {
                let fx = i as f64 * texel_m / cell_m;
                let (gx, tx) = (fx.floor() as usize, smooth((fx - fx.floor()) as f32));
                let top = node(gx, gy) + tx * (node(gx + 1, gy) - node(gx, gy));
                let bot = node(gx, gy + 1) + tx * (node(gx + 1, gy + 1) - node(gx, gy + 1));
                img.data[j * w + i] += amp as f32 * (top + ty * (bot - top));
            }
        }
    }
    // Micro-structures: pads (rectangles) and pits (discs), about one per 0.25 mm², placed and
    // sized in metres from their own stream.
    let mut rng = Rng::new(seed ^ 0x5EED_7E87);
    let count = (width_m * height_m / 0.25e-6) as usize;
    for k in 0..count {
        let cx = rng.range(0.0, width_m) / texel_m;
        let cy = rng.range(0.0, height_m) / texel_m;
        let level = rng.range(0.6, 1.4) as f32 * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        if k % 2 == 0 {
            let hw = rng.range(30e-6, 200e-6) / texel_m;
            let hh = rng.range(30e-6, 200e-6) / texel_m;
            raster::rect(cx, cy, hw, hh, w, h, |i| img.data[i] += level);
        } else {
            let r = rng.range(30e-6, 120e-6) / texel_m;
            raster::disc(cx, cy, r, w, h, |i| img.data[i] += level);
        }
    }
    let mut out = ImageF32::new(w, h);
    let sigma_texels = (20e-6 / texel_m).clamp(0.5, 10.0);
    gaussian(&img, sigma_texels, &mut out, &mut Scratch::default());
    normalise(&mut out, 128.0, 40.0);
    Texture { image: out, texel_x: texel_m, texel_y: texel_m }
}

/// A noise node's value in [-1, 1): SplitMix64 (Steele, Lea and Flood 2014) chained over the
/// seed, the octave and the node's two indices.
fn node_value(seed: u64, octave: u64, a: u64, b: u64) -> f32 {
    use crate::rng::mix64 as mix;
    let h = mix(mix(mix(mix(seed ^ 0x7E87_5EED) ^ octave) ^ a) ^ b);
    ((h >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
}

fn smooth(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Affine rescale to the given mean and standard deviation, clamped to 8 bits.
fn normalise(img: &mut ImageF32, mean: f64, std: f64) {
    let n = img.data.len() as f64;
    let m = img.data.iter().map(|&v| v as f64).sum::<f64>() / n;
    let s = (img.data.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n).sqrt().max(1e-12);
    for v in img.data.iter_mut() {
        *v = ((*v as f64 - m) / s * std + mean).clamp(2.0, 253.0) as f32;
    }
}

/// A texture from an image file, stretched over `width_m` x `height_m`.
pub fn from_file(path: &Path, width_m: f64, height_m: f64) -> Result<Texture, TextureError> {
    let p = path.display().to_string();
    let img = image::open(path).map_err(|source| TextureError::Read { path: p.clone(), source })?;
    let g = img.to_luma32f();
    let (w, h) = (g.width() as usize, g.height() as usize);
    if w < 2 || h < 2 {
        return Err(TextureError::Empty { path: p });
    }
    let data: Vec<f32> = g.into_raw().into_iter().map(|v| v * 255.0).collect();
    Ok(Texture { image: ImageF32::from_vec(w, h, data), texel_x: width_m / w as f64, texel_y: height_m / h as f64 })
}
