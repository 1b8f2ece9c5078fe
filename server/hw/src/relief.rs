//! A specimen that is not a plane: a height field z = h(s, t) above the specimen plane, and the
//! ray-traced render of the textured surface with the depth of every pixel.
//!
//! - [`Relief::Random`]: smooth random relief, value noise on a grid of `scale_m` with a quintic
//!   fade, hashed nodes (a function of position), scaled to the stated RMS height.
//! - [`Relief::Wedge`]: a linear height h = a s + b t (a tilted surface).
//!
//! [`render`]: for every pixel the camera ray is intersected with the surface by fixed-point
//! iteration from the plane z = 0 (λ ← (h(p(λ)) − o_z)/d_z; the contraction factor is the
//! surface slope times the ray's obliquity, far below 1 under a microscope), the texture is
//! sampled bilinearly at the hit point's (s, t) — the texture is laid on the surface as seen from
//! above — and the hit point's depth along the optical axis is written for the optics
//! ([`crate::optics`]).

use nalgebra::{Isometry3, Point3, Vector3};
use photoservo_core::ImageF32;
use photoservo_core::camera::{CameraModel, Projection};
use photoservo_core::render::Texture;

/// The specimen's height above its plane, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Relief {
    Random { rms_m: f64, scale_m: f64, seed: u64 },
    Wedge { slope_s: f64, slope_t: f64 },
}

/// RMS of the unit value noise below: nodes independent and uniform in [-1, 1) (variance 1/3),
/// weights (1 − f, f) along each axis with the quintic fade f, so E[v²] = (1/3) m², m =
/// ∫₀¹ (1 − f)² + f² dt = 0.78355 (numerically): RMS = m / √3. The tests measure it.
const UNIT_NOISE_RMS: f64 = 0.452_383;

impl Relief {
    pub fn height(&self, s: f64, t: f64) -> f64 {
        match *self {
            Relief::Wedge { slope_s, slope_t } => slope_s * s + slope_t * t,
            Relief::Random { rms_m, scale_m, seed } => {
                let (fx, fy) = (s / scale_m, t / scale_m);
                let (ix, iy) = (fx.floor(), fy.floor());
                let (tx, ty) = (fade(fx - ix), fade(fy - iy));
                let n = |a: f64, b: f64| node(seed, a as i64, b as i64);
                let top = n(ix, iy) + tx * (n(ix + 1.0, iy) - n(ix, iy));
                let bot = n(ix, iy + 1.0) + tx * (n(ix + 1.0, iy + 1.0) - n(ix, iy + 1.0));
                rms_m / UNIT_NOISE_RMS * (top + ty * (bot - top))
            }
        }
    }
}

fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// A node value in [-1, 1) from (seed, a, b): SplitMix64 chained.
fn node(seed: u64, a: i64, b: i64) -> f64 {
    use crate::rng::mix64 as mix;
    let h = mix(mix(mix(seed ^ 0x4E11_EF00) ^ a as u64) ^ b as u64);
    (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Renders the textured surface at `camera_from_specimen` into `out`, and each pixel's depth
/// along the optical axis (metres; camera frame) into `depth`. Rays that miss the specimen see
/// the plate's `background` (its depth is the plane's).
pub fn render(
    cam: &CameraModel,
    camera_from_specimen: &Isometry3<f64>,
    texture: &Texture,
    background: f32,
    relief: &Relief,
    out: &mut ImageF32,
    depth: &mut ImageF32,
) {
    assert!(out.width == cam.width && out.height == cam.height && out.same_size(depth));
    let specimen_from_camera = camera_from_specimen.inverse();
    let tex = &texture.image;
    let (cx, cy) = ((tex.width as f64 - 1.0) / 2.0, (tex.height as f64 - 1.0) / 2.0);
    for v in 0..cam.height {
        for u in 0..cam.width {
            let (x, y) = cam.normalized(u as f64, v as f64);
            let (o_c, d_c) = match cam.projection {
                Projection::Perspective => (Point3::origin(), Vector3::new(x, y, 1.0)),
                Projection::Parallel => (Point3::new(x, y, 0.0), Vector3::new(0.0, 0.0, 1.0)),
            };
            let o = specimen_from_camera * o_c;
            let d = specimen_from_camera.rotation * d_c;
            let k = v * cam.width + u;
            if d.z.abs() < 1e-12 {
                out.data[k] = background;
                depth.data[k] = f32::INFINITY;
                continue;
            }
            let mut lambda = -o.z / d.z;
            for _ in 0..4 {
                let p = o + d * lambda;
                lambda = (relief.height(p.x, p.y) - o.z) / d.z;
            }
            let p = o + d * lambda;
            // The hit point's depth: λ along a ray whose camera-frame z component is 1.
            depth.data[k] = lambda as f32;
            let (ti, tj) = (p.x / texture.texel_x + cx, cy - p.y / texture.texel_y);
            out.data[k] = if lambda > 0.0
                && ti >= 0.0
                && tj >= 0.0
                && ti < (tex.width - 1) as f64
                && tj < (tex.height - 1) as f64
            {
                let (i, j) = (ti as usize, tj as usize);
                let (fx, fy) = ((ti - i as f64) as f32, (tj - j as f64) as f32);
                let w = tex.width;
                let (a, b) = (tex.data[j * w + i], tex.data[j * w + i + 1]);
                let (c, e) = (tex.data[(j + 1) * w + i], tex.data[(j + 1) * w + i + 1]);
                let top = a + fx * (b - a);
                let bot = c + fx * (e - c);
                top + fy * (bot - top)
            } else {
                background
            };
        }
    }
}
