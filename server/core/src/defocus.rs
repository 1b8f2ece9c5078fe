//! Defocus as a signal: with a finite depth of field the image changes with depth through its
//! blur, so depth is observable even where geometry cannot see it (parallel projection).
//!
//! # The model
//! Thin lens, geometric optics, the blur disc drawn as a Gaussian of the same second moment (as
//! the simulated microscope draws it, `photoservo_hw::optics`): a surface point at depth Z with
//! the focal plane at Z_f is blurred by
//!
//!   σ(Z) = t |Z − Z_f| / (2 m(Z)) pixels,  t = tan(asin NA),
//!
//! m(Z) the object-side metres per pixel: Z / p_x under perspective, 1 / p_x under parallel
//! projection. A Gaussian blur of variance σ² obeys the heat equation, ∂I/∂(σ²) = ½ ∇²I, so
//!
//!   ∂I/∂Z = ½ ∂σ²/∂Z · ∇²I = k(Z) ∇²I,
//!   k(Z) = ¼ t² p_x² (Z − Z_f)              (parallel),
//!   k(Z) = ¼ t² p_x² (Z − Z_f) Z_f / Z³      (perspective).
//!
//! Any other Gaussian blur of the image (the coarse pyramid levels') adds variance and leaves
//! this unchanged, so k is taken with the level's own p_x and ∇² in the level's pixels.
//! A static point seen by a camera moving with twist (v, ω) has Ż = −v_z − ω_x Y + ω_y X
//! (Ṗ = −v − ω × P), so each pixel's interaction row (eq. 13) gains
//!
//!   k(Z) ∇²I · (0, 0, −1, −Y, X, 0),  (X, Y) = (x, y) parallel, (x Z, y Z) perspective.
//!
//! # The sign, and why the focus is set off the surface
//! k changes sign at the focal plane and vanishes on it: a desired image taken in exact focus says
//! nothing of depth to first order, and the blur of a surface Δ in front of the focal plane equals
//! the blur Δ behind it, so an image cannot tell a depth from its mirror about the focal plane.
//! The sign comes from the belief instead: the operator focuses `focus_offset` off the surface on
//! purpose (positive: the focal plane above it, towards the camera) when capturing the desired
//! image, so the sign of Z* − Z_f is known, and the servo converges to the desired blur on that
//! side of focus. For a surface parallel to the focal plane a start on the other side, at the
//! mirror depth, is a false goal for any image-based law: start on the side the desired image
//! was taken. (A tilted view breaks the mirror: the depth, and the blur, vary across the field.)

use crate::camera::{CameraModel, DepthField, Projection};
use crate::filters::Roi;
use crate::image::ImageF32;

/// What the servo believes of the optics: the numerical aperture (0: infinite depth of field,
/// no defocus) and where the focal plane was when the desired image was taken, `focus_offset_m`
/// above the specimen surface on the optical axis (towards the camera; negative below it);
/// and the vignetting measured as a flat field, when it was ([`crate::flat_field`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BelievedOptics {
    pub numerical_aperture: f64,
    pub focus_offset_m: f64,
    pub flat_field: Option<crate::flat_field::FlatField>,
}

impl BelievedOptics {
    /// A pinhole: infinite depth of field.
    pub const PINHOLE: BelievedOptics =
        BelievedOptics { numerical_aperture: 0.0, focus_offset_m: 0.0, flat_field: None };
}

impl Default for BelievedOptics {
    fn default() -> Self {
        Self::PINHOLE
    }
}

/// The defocus model of one run: t² and the focal plane's depth (camera frame, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Defocus {
    /// t² = tan²(asin NA).
    pub t2: f64,
    /// Z_f, metres along the optical axis.
    pub focal_z: f64,
}

impl Defocus {
    /// The model for `optics` with the specimen surface at depth `surface_z` on the optical axis
    /// at the desired pose; None for an infinite depth of field.
    pub fn new(optics: &BelievedOptics, surface_z: f64) -> Option<Defocus> {
        let na = optics.numerical_aperture;
        (na > 0.0 && na < 1.0).then(|| {
            let t = na.asin().tan();
            Defocus { t2: t * t, focal_z: surface_z - optics.focus_offset_m }
        })
    }

    /// σ(Z) in the pixels of `cam` (see the module doc).
    pub fn sigma_px(&self, cam: &CameraModel, z: f64) -> f64 {
        let px = cam.intrinsics.px;
        let per_m = match cam.projection {
            Projection::Perspective => px / z,
            Projection::Parallel => px,
        };
        0.5 * self.t2.sqrt() * (z - self.focal_z).abs() * per_m
    }

    /// k(Z) = ½ ∂σ²/∂Z in the pixels of `cam`: ∂I/∂Z = k ∇²I (grey levels per metre).
    pub fn k(&self, cam: &CameraModel, z: f64) -> f64 {
        let px = cam.intrinsics.px;
        let base = 0.25 * self.t2 * px * px * (z - self.focal_z);
        match cam.projection {
            Projection::Parallel => base,
            Projection::Perspective => base * self.focal_z / (z * z * z),
        }
    }
}

/// ∂I/∂Z = k(Z) ∇²I of `img` over `roi` into `out` (zero outside), the depth of each pixel
/// from `depth`. `roi` must keep three pixels from the edges.
///
/// The Laplacian leaves the pixel itself out. With S_k = I(u+k) + I(u−k) = 2I + k² I_uu +
/// k⁴ I_uuuu / 12 + … along each axis, the weights (−13/24, 2/3, −1/8) of S_1, S_2, S_3 cancel
/// I and I_uuuu and keep I_uu: a centre-free Laplacian with the five-point one's order of
/// accuracy bettered (error O(h⁴) against O(h²)). The five-point Laplacian's centre
/// tap (−4) would correlate with the pixel's own noise in the error e = I − I*: with n frames
/// averaged for I and n* for I*, E[∇²I · e] would gain −4 (σ²/n − σ²/n*)/2 per pixel, a bias
/// that the weak blur signal turns into tens of µm of z (the image gradient is centre-free for
/// the same reason).
pub fn didz_into(def: &Defocus, cam: &CameraModel, depth: &DepthField, roi: &Roi, img: &ImageF32, out: &mut ImageF32) {
    assert!(img.same_size(out), "∂I/∂Z buffer size");
    assert!(
        roi.x0 >= 3 && roi.y0 >= 3 && roi.x1 + 3 <= img.width && roi.y1 + 3 <= img.height,
        "ROI too close to the edge"
    );
    out.data.fill(0.0);
    let w = img.width;
    let k = &cam.intrinsics;
    let perspective = cam.projection == Projection::Perspective;
    for v in roi.y0..roi.y1 {
        let y = (v as f64 - k.v0) / k.py;
        let row = &img.data[v * w..(v + 1) * w];
        let up = &img.data[(v - 1) * w..v * w];
        let down = &img.data[(v + 1) * w..(v + 2) * w];
        let up2 = &img.data[(v - 2) * w..(v - 1) * w];
        let down2 = &img.data[(v + 2) * w..(v + 3) * w];
        let up3 = &img.data[(v - 3) * w..(v - 2) * w];
        let down3 = &img.data[(v + 3) * w..(v + 4) * w];
        let o = &mut out.data[v * w..(v + 1) * w];
        for u in roi.x0..roi.x1 {
            let x = (u as f64 - k.u0) / k.px;
            let d = depth.at(x, y);
            let z = if perspective { 1.0 / d } else { d };
            let s1 = row[u - 1] + row[u + 1] + up[u] + down[u];
            let s2 = row[u - 2] + row[u + 2] + up2[u] + down2[u];
            let s3 = row[u - 3] + row[u + 3] + up3[u] + down3[u];
            let lap = -13.0 / 24.0 * s1 + 2.0 / 3.0 * s2 - 0.125 * s3;
            o[u] = (def.k(cam, z) * lap as f64) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    fn cam(projection: Projection, px: f64) -> CameraModel {
        CameraModel { projection, intrinsics: Intrinsics { px, py: px, u0: 31.5, v0: 31.5 }, width: 64, height: 64 }
    }

    /// k is ½ dσ²/dZ: central differences of σ² on both sides of focus, both projections.
    #[test]
    fn k_is_half_the_derivative_of_the_blur_variance() {
        let optics = BelievedOptics { numerical_aperture: 0.05, focus_offset_m: 50e-6, flat_field: None };
        for (c, z0) in [(cam(Projection::Parallel, 5e5), 0.01), (cam(Projection::Perspective, 2500.0), 0.05)] {
            let d = Defocus::new(&optics, z0).unwrap();
            assert!((d.focal_z - (z0 - 50e-6)).abs() < 1e-15, "the focal plane is above the surface");
            for dz in [-120e-6, -30e-6, 20e-6, 200e-6] {
                let z = d.focal_z + dz;
                let h = 1e-9;
                let s2 = |z: f64| d.sigma_px(&c, z).powi(2);
                let fd = 0.5 * (s2(z + h) - s2(z - h)) / (2.0 * h);
                let k = d.k(&c, z);
                assert!((k - fd).abs() <= 1e-6 * fd.abs().max(1e-30), "{:?} dz {dz}: k {k} vs {fd}", c.projection);
                assert_eq!(k.signum(), dz.signum(), "k has the sign of Z − Z_f");
            }
        }
        assert!(Defocus::new(&BelievedOptics::PINHOLE, 0.05).is_none());
    }

    /// The heat equation the model rests on, against the library's own Gaussian filter: blurring a
    /// texture to σ ± h changes it by ½ ∇²I · Δ(σ²) (finite difference in the variance).
    #[test]
    fn a_gaussian_blur_follows_the_heat_equation() {
        use crate::filters::{Scratch, gaussian};
        let n = 64;
        let mut sharp = ImageF32::new(n, n);
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as f32, j as f32);
                sharp.data[j * n + i] =
                    128.0 + 40.0 * (0.31 * x).sin() * (0.23 * y).cos() + 25.0 * (0.17 * x + 0.11 * y).sin();
            }
        }
        let (s0, h) = (2.0, 0.05);
        let mut scratch = Scratch::default();
        let blur = |s: f64, scratch: &mut Scratch| {
            let mut out = ImageF32::new(n, n);
            gaussian(&sharp, s, &mut out, scratch);
            out
        };
        let (lo, mid, hi) = (blur(s0 - h, &mut scratch), blur(s0, &mut scratch), blur(s0 + h, &mut scratch));
        let roi = Roi::inset(n, n, 16);
        // A parallel camera with k = 1 at one pixel depth: the output is ∇²I itself.
        let c = cam(Projection::Parallel, 2.0);
        let def = Defocus { t2: 1.0, focal_z: 0.0 };
        let mut lap = ImageF32::new(n, n);
        didz_into(&def, &c, &DepthField { a: 0.0, b: 0.0, c: 1.0 }, &roi, &mid, &mut lap);
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for v in roi.y0..roi.y1 {
            for u in roi.x0..roi.x1 {
                let p = v * n + u;
                let fd = (hi.data[p] - lo.data[p]) as f64 / ((s0 + h).powi(2) - (s0 - h).powi(2));
                let model = 0.5 * lap.data[p] as f64;
                num += (fd - model).powi(2);
                den += fd * fd;
            }
        }
        let rel = (num / den).sqrt();
        assert!(rel < 0.05, "relative RMS mismatch {rel}");
    }

    /// The Laplacian is centre-free: against white noise of unequal variance in the current
    /// and desired images, the mean image's ∂I/∂Z does not correlate with the error (the
    /// five-point Laplacian would give −4 (σ_c² − σ_d²)/2 per pixel).
    #[test]
    fn the_defocus_derivative_takes_no_bias_from_the_noise() {
        let n = 256;
        let mut state = 12345u64;
        let mut gauss = || {
            // Box-Muller from a 64-bit LCG.
            let mut u = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let (sc, sd) = (2.0, 0.5);
        let cur: Vec<f32> = (0..n * n).map(|_| (100.0 + sc * gauss()) as f32).collect();
        let des: Vec<f32> = (0..n * n).map(|_| (100.0 + sd * gauss()) as f32).collect();
        let mean = ImageF32::from_vec(n, n, cur.iter().zip(&des).map(|(c, d)| 0.5 * (c + d)).collect());
        let roi = Roi::inset(n, n, 4);
        let c = cam(Projection::Parallel, 2.0);
        let def = Defocus { t2: 1.0, focal_z: 0.0 };
        let mut lap = ImageF32::new(n, n);
        didz_into(&def, &c, &DepthField { a: 0.0, b: 0.0, c: 1.0 }, &roi, &mean, &mut lap);
        let (mut dot, mut count) = (0.0f64, 0.0f64);
        for v in roi.y0..roi.y1 {
            for u in roi.x0..roi.x1 {
                let p = v * n + u;
                dot += lap.data[p] as f64 * (cur[p] - des[p]) as f64;
                count += 1.0;
            }
        }
        let per_pixel = dot / count;
        let five_point_bias = -4.0 * (sc * sc - sd * sd) / 2.0;
        assert!(per_pixel.abs() < 0.05 * five_point_bias.abs(), "bias {per_pixel} per pixel vs {five_point_bias}");
    }
}
