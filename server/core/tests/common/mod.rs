//! A small synthetic bench shared by the core tests: a smooth procedural texture (Gaussian
//! blobs and long-period sinusoids, so that image derivatives are well defined at the pixel
//! scale), a camera looking down at the plate, and a tilted `camera_from_stage`.
#![allow(dead_code)]

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use photoservo_core::render::Texture;
use photoservo_core::servo::Geometry;
use photoservo_core::{CameraModel, EyeToHand, ImageF32, Intrinsics, PivotMode, Pose, Projection};

pub struct Lcg(pub u64);
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
    /// A pose drawn uniformly within ±t (m) in x, y, z, ±rxy (rad) about x and y, ±rz about z.
    pub fn pose(&mut self, t: f64, rxy: f64, rz: f64) -> Pose {
        Pose::from_array([
            self.range(-t, t),
            self.range(-t, t),
            self.range(-t, t),
            self.range(-rxy, rxy),
            self.range(-rxy, rxy),
            self.range(-rz, rz),
        ])
    }
}

/// A 12 mm x 10 mm texture at `texel_um` µm per texel (features of 80-400 µm).
pub fn smooth_texture(seed: u64) -> Texture {
    smooth_texture_at(seed, 10.0)
}

pub fn smooth_texture_at(seed: u64, texel_um: f64) -> Texture {
    let sc = 10.0 / texel_um;
    let (w, h) = ((1200.0 * sc) as usize, (1000.0 * sc) as usize);
    let mut r = Lcg(seed);
    let blobs: Vec<(f64, f64, f64, f64)> = (0..400)
        .map(|_| (r.range(0.0, w as f64), r.range(0.0, h as f64), r.range(8.0, 40.0) * sc, r.range(-60.0, 60.0)))
        .collect();
    let waves: Vec<(f64, f64, f64, f64)> = (0..6)
        .map(|_| {
            let a = r.range(0.0, std::f64::consts::PI);
            let k = 2.0 * std::f64::consts::PI / (r.range(30.0, 120.0) * sc);
            (k * a.cos(), k * a.sin(), r.range(0.0, 6.3), r.range(5.0, 15.0))
        })
        .collect();
    let mut img = ImageF32::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let (x, y) = (i as f64, j as f64);
            let mut v = 128.0;
            for &(kx, ky, ph, a) in &waves {
                v += a * (kx * x + ky * y + ph).sin();
            }
            for &(cx, cy, s, a) in &blobs {
                let d2 = (x - cx).powi(2) + (y - cy).powi(2);
                if d2 < 16.0 * s * s {
                    v += a * (-d2 / (2.0 * s * s)).exp();
                }
            }
            img.data[j * w + i] = v as f32;
        }
    }
    Texture { image: img, texel_x: texel_um * 1e-6, texel_y: texel_um * 1e-6 }
}

pub fn camera(projection: Projection, size: usize) -> CameraModel {
    let c = (size as f64 - 1.0) / 2.0;
    let p = match projection {
        Projection::Perspective => 2500.0, // 50 mm / 20 µm
        Projection::Parallel => 1.0 / 20e-6,
    };
    CameraModel {
        projection,
        intrinsics: Intrinsics { px: p, py: p * 1.01, u0: c + 3.0, v0: c - 2.0 },
        width: size,
        height: size,
    }
}

/// Camera 50 mm above the specimen surface, looking down, turned 3° about its axis and
/// tilted 1°.
pub fn geometry(projection: Projection, size: usize, pivot_mode: PivotMode) -> Geometry {
    let specimen_top = 0.8e-3;
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 1f64.to_radians());
    let r_cf = turn * down.inverse();
    let centre_f = Vector3::new(0.2e-3, -0.1e-3, specimen_top + 50e-3);
    let t = -(r_cf * centre_f);
    Geometry {
        camera: camera(projection, size),
        eye: EyeToHand {
            camera_from_stage: Isometry3::from_parts(Translation3::from(t), r_cf),
            pivot: Vector3::new(0.1e-3, 0.3e-3, 0.5e-3),
            pivot_mode,
        },
        plate_from_specimen: Isometry3::translation(0.0, 0.0, specimen_top),
        optics: Default::default(),
    }
}
