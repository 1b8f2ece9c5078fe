//! The renderer: the exact image of a textured plane.
//!
//! A plane seen by a perspective camera is a homography, by a parallel camera an affine map
//! ([`CameraModel::image_from_plane`]). The renderer inverts it once per frame into
//! `texel_from_pixel`, walks every pixel centre through it, and samples the texture bilinearly.
//! Pixels that fall outside the specimen see the plate, a uniform grey `background`.
//!
//! Texture convention: texel (i, j) (column i, row j from the top, as image files store them)
//! is the specimen point (s, t) = ((i - (W-1)/2) · texel_x, ((H-1)/2 - j) · texel_y) in the
//! specimen frame o, whose plane z = 0 is the specimen's top surface and whose origin is the
//! specimen's centre: a face-up print, its top edge towards +y. The camera looks down with its
//! image rows along −y, so an unrotated camera shows the file's top-left corner at the image's
//! top-left, as a real one shows a print.

use crate::camera::CameraModel;
use crate::image::ImageF32;
use nalgebra::{Isometry3, Matrix3};

/// A grey texture covering the specimen.
#[derive(Clone, Debug)]
pub struct Texture {
    pub image: ImageF32,
    /// Texel pitch along s and t, metres.
    pub texel_x: f64,
    pub texel_y: f64,
}

impl Texture {
    /// The specimen's size (width, height) in metres.
    pub fn size_m(&self) -> (f64, f64) {
        (self.image.width as f64 * self.texel_x, self.image.height as f64 * self.texel_y)
    }
    /// The affine map from specimen-plane metres to texel coordinates.
    pub fn texel_from_plane(&self) -> Matrix3<f64> {
        let cx = (self.image.width as f64 - 1.0) / 2.0;
        let cy = (self.image.height as f64 - 1.0) / 2.0;
        Matrix3::new(1.0 / self.texel_x, 0.0, cx, 0.0, -1.0 / self.texel_y, cy, 0.0, 0.0, 1.0)
    }
}

/// texel_from_pixel for the specimen at `camera_from_specimen`, or None if the plane is seen
/// edge-on.
pub fn texel_from_pixel(
    cam: &CameraModel,
    camera_from_specimen: &Isometry3<f64>,
    texture: &Texture,
) -> Option<Matrix3<f64>> {
    let h = cam.image_from_plane(camera_from_specimen);
    let inv = h.try_inverse()?;
    Some(texture.texel_from_plane() * inv)
}

/// Renders the specimen at `camera_from_specimen` into `out` (grey levels, unquantised).
pub fn render(
    cam: &CameraModel,
    camera_from_specimen: &Isometry3<f64>,
    texture: &Texture,
    background: f32,
    out: &mut ImageF32,
) {
    assert!(out.width == cam.width && out.height == cam.height, "render target size");
    let Some(m) = texel_from_pixel(cam, camera_from_specimen, texture) else {
        out.data.iter_mut().for_each(|p| *p = background);
        return;
    };
    let tw = texture.image.width;
    let th = texture.image.height;
    let tex = &texture.image.data;
    // Strictly inside the last texel line, so that the 2x2 neighbourhood always exists.
    let (maxx, maxy) = ((tw - 1) as f64, (th - 1) as f64);
    const CHUNK: usize = 64;
    const MAGIC: f32 = 8_388_608.0; // 2^23
    let offsets: [f32; CHUNK] = std::array::from_fn(|k| k as f32);
    // Texel coordinates of a chunk of pixels; -1 marks a pixel that sees the plate.
    let mut cis = [0i32; CHUNK];
    let mut cjs = [0i32; CHUNK];
    let mut fxs = [0f32; CHUNK];
    let mut fys = [0f32; CHUNK];
    let (maxx, maxy) = (maxx as f32, maxy as f32);
    for v in 0..cam.height {
        let vf = v as f64;
        let row = &mut out.data[v * cam.width..(v + 1) * cam.width];
        for (chunk_index, chunk) in row.chunks_mut(CHUNK).enumerate() {
            // Homogeneous texel coordinates at the chunk's first pixel, in f64, then f32 steps
            // from there (rounding ≤ 1e-4 texel, far below the stage's 1 nm).
            let uf = (chunk_index * CHUNK) as f64;
            let a = (m[(0, 0)] * uf + m[(0, 1)] * vf + m[(0, 2)]) as f32;
            let b = (m[(1, 0)] * uf + m[(1, 1)] * vf + m[(1, 2)]) as f32;
            let c = (m[(2, 0)] * uf + m[(2, 1)] * vf + m[(2, 2)]) as f32;
            let (da, db, dc) = (m[(0, 0)] as f32, m[(1, 0)] as f32, m[(2, 0)] as f32);
            // Pass 1 (vectorised): perspective division, the inside test, cells and weights.
            for k in 0..CHUNK {
                let kf = offsets[k];
                let cc = c + kf * dc;
                let iw = 1.0 / cc;
                let (tx, ty) = ((a + kf * da) * iw, (b + kf * db) * iw);
                let inside = cc > 0.0 && tx >= 0.0 && ty >= 0.0 && tx < maxx && ty < maxy;
                // floor() by float arithmetic (exact for 0 <= t < 2^23), so that the loop stays
                // vectorised: round to nearest through 2^23, then step down where it rounded up.
                let (txc, tyc) = if inside { (tx, ty) } else { (0.0, 0.0) };
                let (rx, ry) = ((txc + MAGIC) - MAGIC, (tyc + MAGIC) - MAGIC);
                let fxl = if rx > txc { rx - 1.0 } else { rx };
                let fyl = if ry > tyc { ry - 1.0 } else { ry };
                fxs[k] = txc - fxl;
                fys[k] = tyc - fyl;
                // The integer value of fxl, fyl from their bits (exact below 2^23): a float to
                // integer cast here would not vectorise.
                let (ib, jb) = ((fxl + MAGIC).to_bits(), (fyl + MAGIC).to_bits());
                cis[k] = if inside { (ib - MAGIC.to_bits()) as i32 } else { -1 };
                cjs[k] = (jb - MAGIC.to_bits()) as i32;
            }
            // Pass 2: the four texels and the bilinear blend.
            for (k, px) in chunk.iter_mut().enumerate() {
                *px = if cis[k] >= 0 {
                    let (fx, fy) = (fxs[k], fys[k]);
                    let idx = cjs[k] as usize * tw + cis[k] as usize;
                    let top = &tex[idx..idx + 2];
                    let bot = &tex[idx + tw..idx + tw + 2];
                    let t = top[0] + fx * (top[1] - top[0]);
                    let b = bot[0] + fx * (bot[1] - bot[0]);
                    t + fy * (b - t)
                } else {
                    background
                };
            }
        }
    }
}
