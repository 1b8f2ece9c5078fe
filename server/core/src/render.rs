//! The renderer: the exact image of a textured plane.
//!
//! A plane seen by a perspective camera is a homography, by a parallel camera an affine map
//! ([`CameraModel::image_from_plane`]). The renderer inverts it once per frame into
//! `texel_from_pixel`, walks every pixel centre through it, and samples the texture bilinearly.
//! Pixels that fall outside the specimen see the plate, a uniform grey `background`.
//!
//! Texture convention: texel (i, j) is the specimen point
//! (s, t) = ((i - (W-1)/2) · texel_x, (j - (H-1)/2) · texel_y) in the specimen frame o, whose
//! plane z = 0 is the specimen's top surface and whose origin is the specimen's centre.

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
        (
            self.image.width as f64 * self.texel_x,
            self.image.height as f64 * self.texel_y,
        )
    }
    /// The affine map from specimen-plane metres to texel coordinates.
    pub fn texel_from_plane(&self) -> Matrix3<f64> {
        let cx = (self.image.width as f64 - 1.0) / 2.0;
        let cy = (self.image.height as f64 - 1.0) / 2.0;
        Matrix3::new(
            1.0 / self.texel_x,
            0.0,
            cx,
            0.0,
            1.0 / self.texel_y,
            cy,
            0.0,
            0.0,
            1.0,
        )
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
    assert!(
        out.width == cam.width && out.height == cam.height,
        "render target size"
    );
    let Some(m) = texel_from_pixel(cam, camera_from_specimen, texture) else {
        out.data.iter_mut().for_each(|p| *p = background);
        return;
    };
    let tw = texture.image.width;
    let th = texture.image.height;
    let tex = &texture.image.data;
    let (maxx, maxy) = ((tw - 1) as f64, (th - 1) as f64);
    for v in 0..cam.height {
        let vf = v as f64;
        // Row start and per-pixel increment of the homogeneous texel coordinates.
        let (mut a, mut b, mut c) = (
            m[(0, 1)] * vf + m[(0, 2)],
            m[(1, 1)] * vf + m[(1, 2)],
            m[(2, 1)] * vf + m[(2, 2)],
        );
        let (da, db, dc) = (m[(0, 0)], m[(1, 0)], m[(2, 0)]);
        let row = &mut out.data[v * cam.width..(v + 1) * cam.width];
        for px in row.iter_mut() {
            let iw = 1.0 / c;
            let (tx, ty) = (a * iw, b * iw);
            *px = if c > 0.0 && tx >= 0.0 && ty >= 0.0 && tx <= maxx && ty <= maxy {
                let (x0, y0) = (tx.floor(), ty.floor());
                let (fx, fy) = ((tx - x0) as f32, (ty - y0) as f32);
                let (i, j) = (x0 as usize, y0 as usize);
                let i1 = (i + 1).min(tw - 1);
                let j1 = (j + 1).min(th - 1);
                let (p00, p10) = (tex[j * tw + i], tex[j * tw + i1]);
                let (p01, p11) = (tex[j1 * tw + i], tex[j1 * tw + i1]);
                let top = p00 + fx * (p10 - p00);
                let bot = p01 + fx * (p11 - p01);
                top + fy * (bot - top)
            } else {
                background
            };
            a += da;
            b += db;
            c += dc;
        }
    }
}
