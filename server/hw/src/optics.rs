//! The simulated microscope's optics, which the servo does not model: defocus that follows the
//! depth of every pixel, radial lens distortion and vignetting. All off by default
//! ([`Optics::IDEAL`]); each acts on the exact render of [`photoservo_core::render`], in the
//! order light meets them:
//!
//! 1. **Defocus** (thin lens, geometric optics). A surface point at depth Z along the optical
//!    axis, the focal plane at Z_f, is imaged as a disc of radius r = |Z − Z_f| · tan(asin NA)
//!    in object space (the cone of half-angle asin NA cut at distance |Z − Z_f| from its apex),
//!    i.e. r_px = r / (Z / f_px) pixels under perspective and r · px_per_m under parallel
//!    projection. The disc is rendered as a Gaussian of the same second moment, σ = r_px / 2
//!    (a uniform disc of radius r has variance r²/4 per axis), σ ≤ [`MAX_BLUR_SIGMA_PX`]; the
//!    blur varies per pixel (a tilted specimen is sharp along one line and blurred away from
//!    it): the image is blurred at a ladder of σ and each pixel blends the two rungs around
//!    its own σ, linearly in σ² (a Gaussian blur changes the image as ∂I/∂σ² = ½∇²I, so this
//!    blend is exact to first order in the variance and keeps a small blur's quadratic onset).
//! 2. **Distortion** (Brown-Conrady, radial): a point at ideal normalised coordinates (x, y)
//!    appears at (x, y)(1 + k1 r² + k2 r⁴), r² = x² + y². Normalised coordinates are
//!    (u − u0)/f_px under perspective; under parallel projection, which has no focal length,
//!    (u − u0)/h with h half the longer image side, so that r = 1 at the middle of that edge.
//!    The ideal image is rendered with a margin wide enough for the points distortion brings in
//!    from outside the field, and sampled bilinearly at each pixel's undistorted position.
//! 3. **Vignetting**: the brightness falls off as the cos⁴ law, 1 / (1 + (ρ/F)²)², ρ the
//!    distance from the principal point in pixels, F chosen so that the farthest corner keeps
//!    1 − `vignetting` of the centre's brightness.
//!
//! Everything per pixel that does not depend on the pose (the distortion map, the vignetting
//! factors) is computed once; a frame allocates nothing.

use nalgebra::Isometry3;
use photoservo_core::ImageF32;
use photoservo_core::camera::{CameraModel, Intrinsics, Projection};
use photoservo_core::filters::{Scratch, gaussian};

/// The largest defocus blur drawn, σ in pixels (a disc of 20 pixels radius): beyond it the
/// image carries no texture the servo could use anyway.
pub const MAX_BLUR_SIGMA_PX: f64 = 10.0;

/// The rungs of the blur ladder, σ in pixels.
const LADDER: [f64; 11] = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0];

/// The optics of the simulated microscope.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Optics {
    /// 0 for an infinite depth of field.
    pub numerical_aperture: f64,
    /// The focal plane's depth along the optical axis, camera frame, metres (fixed: the
    /// focus is not refocused during a run).
    pub focal_plane_z_m: f64,
    pub distortion_k1: f64,
    pub distortion_k2: f64,
    /// Fraction of the brightness lost at the farthest image corner, 0 ≤ v < 1.
    pub vignetting: f64,
}

impl Optics {
    pub const IDEAL: Optics = Optics {
        numerical_aperture: 0.0,
        focal_plane_z_m: 0.0,
        distortion_k1: 0.0,
        distortion_k2: 0.0,
        vignetting: 0.0,
    };

    pub fn is_ideal(&self) -> bool {
        self.numerical_aperture == 0.0
            && self.distortion_k1 == 0.0
            && self.distortion_k2 == 0.0
            && self.vignetting == 0.0
    }

    /// The defocus blur radius in object space, metres, of a point at depth `z_m`.
    pub fn blur_radius_m(&self, z_m: f64) -> f64 {
        (z_m - self.focal_plane_z_m).abs() * self.numerical_aperture.asin().tan()
    }
}

/// The normalising length of distortion, pixels (see the module doc).
fn distortion_unit_px(cam: &CameraModel) -> f64 {
    match cam.projection {
        Projection::Perspective => cam.intrinsics.px,
        Projection::Parallel => cam.width.max(cam.height) as f64 / 2.0,
    }
}

/// Whether the distortion maps the field one to one: the distorted radius
/// r_d = r (1 + k1 r² + k2 r⁴) must grow with r from the centre until it reaches the field's
/// farthest corner (else the lens folds the image there and no ideal point is seen at the
/// corner). Err says where it fails.
pub fn check_distortion(k1: f64, k2: f64, cam: &CameraModel) -> Result<(), String> {
    let unit = distortion_unit_px(cam);
    let k = cam.intrinsics;
    let corner = [
        (0.0, 0.0),
        (cam.width as f64 - 1.0, 0.0),
        (0.0, cam.height as f64 - 1.0),
        (cam.width as f64 - 1.0, cam.height as f64 - 1.0),
    ]
    .iter()
    .map(|(u, v)| (u - k.u0).hypot(v - k.v0) / unit)
    .fold(0.0, f64::max);
    let f = |r: f64| r * (1.0 + k1 * r * r + k2 * r.powi(4));
    let (steps, mut r, mut last) = (10_000, 0.0, 0.0);
    let dr = 4.0 * corner.max(1e-9) / steps as f64;
    for _ in 0..steps {
        r += dr;
        let fr = f(r);
        if fr <= last {
            return Err(format!(
                "the distortion folds the field at {:.0} % of the corner's radius (1 + 3 k1 r² + 5 k2 r⁴ ≤ 0 there): \
                 too strong for this camera (normalised radius of the corner {corner:.3})",
                100.0 * last / corner.max(1e-12)
            ));
        }
        if fr >= corner {
            return Ok(());
        }
        last = fr;
    }
    Err(format!("the distortion shrinks the field too much to reach the corner (normalised radius {corner:.3})"))
}

/// Ideal normalised coordinates of a distorted point, by fixed-point iteration of
/// x = x_d / (1 + k1 r² + k2 r⁴) (converges for the mild distortion of a microscope lens).
pub fn undistort(k1: f64, k2: f64, xd: f64, yd: f64) -> (f64, f64) {
    let (mut x, mut y) = (xd, yd);
    for _ in 0..100 {
        let r2 = x * x + y * y;
        let f = 1.0 + k1 * r2 + k2 * r2 * r2;
        let (nx, ny) = (xd / f, yd / f);
        let done = (nx - x).abs() + (ny - y).abs() < 1e-15;
        (x, y) = (nx, ny);
        if done {
            break;
        }
    }
    (x, y)
}

/// The optics applied to a camera's frames (see the module doc).
pub struct OpticsPipeline {
    optics: Optics,
    cam: CameraModel,
    /// The camera the ideal image is rendered with: `cam` with a margin on every side.
    render_cam: CameraModel,
    margin: usize,
    /// Per output pixel, where it samples the (blurred) ideal render; None without distortion.
    source: Option<Vec<(f32, f32)>>,
    vignette: Option<Vec<f32>>,
    /// The blur ladder's rungs and the per-pixel σ of the ideal render.
    rungs: Vec<ImageF32>,
    sigma: ImageF32,
    blurred: ImageF32,
    scratch: Scratch,
}

impl OpticsPipeline {
    /// Panics if the distortion folds the field ([`check_distortion`]; configurations are
    /// checked before).
    pub fn new(optics: Optics, cam: CameraModel) -> Self {
        if let Err(e) = check_distortion(optics.distortion_k1, optics.distortion_k2, &cam) {
            panic!("{e}");
        }
        let unit = distortion_unit_px(&cam);
        let k = cam.intrinsics;
        let distorted = optics.distortion_k1 != 0.0 || optics.distortion_k2 != 0.0;
        // The undistorted position of every output pixel; the margin covers the farthest.
        let mut reach = 0.0f64;
        let source: Option<Vec<(f64, f64)>> = distorted.then(|| {
            let mut v = Vec::with_capacity(cam.width * cam.height);
            for j in 0..cam.height {
                for i in 0..cam.width {
                    let (xd, yd) = ((i as f64 - k.u0) / unit, (j as f64 - k.v0) / unit);
                    let (x, y) = undistort(optics.distortion_k1, optics.distortion_k2, xd, yd);
                    let (u, w) = (k.u0 + x * unit, k.v0 + y * unit);
                    reach = reach.max(-u).max(-w).max(u - (cam.width - 1) as f64).max(w - (cam.height - 1) as f64);
                    v.push((u, w));
                }
            }
            v
        });
        let blur_margin = if optics.numerical_aperture > 0.0 { 3.0 * MAX_BLUR_SIGMA_PX } else { 0.0 };
        let margin = (reach.max(0.0) + blur_margin).ceil() as usize + 2;
        let render_cam = CameraModel {
            projection: cam.projection,
            intrinsics: Intrinsics { px: k.px, py: k.py, u0: k.u0 + margin as f64, v0: k.v0 + margin as f64 },
            width: cam.width + 2 * margin,
            height: cam.height + 2 * margin,
        };
        let m = margin as f64;
        let source = source.map(|v| v.into_iter().map(|(u, w)| ((u + m) as f32, (w + m) as f32)).collect());
        let vignette = (optics.vignetting > 0.0).then(|| {
            let corners = [
                (0.0, 0.0),
                ((cam.width - 1) as f64, 0.0),
                (0.0, (cam.height - 1) as f64),
                ((cam.width - 1) as f64, (cam.height - 1) as f64),
            ];
            let rho_c = corners.iter().map(|(u, v)| (u - k.u0).hypot(v - k.v0)).fold(0.0, f64::max).max(1.0);
            // 1 / (1 + (ρc/F)²)² = 1 − V.
            let a2 = (1.0 - optics.vignetting.clamp(0.0, 0.999)).powf(-0.5) - 1.0;
            let f = rho_c / a2.sqrt().max(1e-12);
            let mut v = Vec::with_capacity(cam.width * cam.height);
            for j in 0..cam.height {
                for i in 0..cam.width {
                    let rho = (i as f64 - k.u0).hypot(j as f64 - k.v0);
                    v.push((1.0 / (1.0 + (rho / f).powi(2)).powi(2)) as f32);
                }
            }
            v
        });
        let (rw, rh) = (render_cam.width, render_cam.height);
        let rungs = if optics.numerical_aperture > 0.0 {
            (0..LADDER.len()).map(|_| ImageF32::new(rw, rh)).collect()
        } else {
            Vec::new()
        };
        OpticsPipeline {
            optics,
            cam,
            render_cam,
            margin,
            source,
            vignette,
            rungs,
            sigma: ImageF32::new(
                if optics.numerical_aperture > 0.0 { rw } else { 0 },
                if optics.numerical_aperture > 0.0 { rh } else { 0 },
            ),
            blurred: ImageF32::new(rw, rh),
            scratch: Scratch::default(),
        }
    }

    /// The camera to render the ideal image with (the output camera with a margin).
    pub fn render_camera(&self) -> &CameraModel {
        &self.render_cam
    }

    pub fn margin(&self) -> usize {
        self.margin
    }

    /// The defocus σ, pixels, of every render pixel: its depth from `depth` (a non-planar
    /// specimen's, see [`crate::relief`]) or from the specimen plane at `camera_from_specimen`.
    fn sigma_field(&mut self, camera_from_specimen: &Isometry3<f64>, depth_image: Option<&ImageF32>) -> f64 {
        let rc = &self.render_cam;
        let plane = rc.depth_field(camera_from_specimen);
        let tan = self.optics.numerical_aperture.asin().tan();
        let mut max = 0.0f64;
        for v in 0..rc.height {
            for u in 0..rc.width {
                let z = match depth_image {
                    Some(d) => d.data[v * rc.width + u] as f64,
                    None => {
                        let (x, y) = rc.normalized(u as f64, v as f64);
                        let d = plane.at(x, y);
                        if rc.projection == Projection::Perspective { 1.0 / d } else { d }
                    }
                };
                let (z, m_per_px) = match rc.projection {
                    Projection::Perspective => (z, z / rc.intrinsics.px),
                    Projection::Parallel => (z, 1.0 / rc.intrinsics.px),
                };
                let s = if z.is_finite() && m_per_px.is_finite() && m_per_px > 0.0 {
                    (0.5 * (z - self.optics.focal_plane_z_m).abs() * tan / m_per_px).min(MAX_BLUR_SIGMA_PX)
                } else {
                    MAX_BLUR_SIGMA_PX
                };
                self.sigma.data[v * rc.width + u] = s as f32;
                max = max.max(s);
            }
        }
        max
    }

    /// `ideal` (rendered with [`Self::render_camera`] at `camera_from_specimen`; `depth` its
    /// per-pixel depth when the specimen is not a plane) through the optics into `out` (the
    /// output camera's size).
    pub fn apply(
        &mut self,
        camera_from_specimen: &Isometry3<f64>,
        ideal: &ImageF32,
        depth: Option<&ImageF32>,
        out: &mut ImageF32,
    ) {
        assert!(ideal.width == self.render_cam.width && ideal.height == self.render_cam.height);
        assert!(out.width == self.cam.width && out.height == self.cam.height);
        if self.optics.numerical_aperture > 0.0 {
            let max = self.sigma_field(camera_from_specimen, depth);
            // The rungs up to the one above the largest σ in view.
            let top = LADDER.iter().position(|&s| s >= max).unwrap_or(LADDER.len() - 1);
            self.rungs[0].data.copy_from_slice(&ideal.data);
            for (sigma, rung) in LADDER.iter().zip(self.rungs.iter_mut()).take(top + 1).skip(1) {
                gaussian(ideal, *sigma, rung, &mut self.scratch);
            }
            for (i, px) in self.blurred.data.iter_mut().enumerate() {
                let s = self.sigma.data[i] as f64;
                let k = LADDER.iter().rposition(|&l| l <= s).unwrap_or(0).min(top);
                *px = if k >= top {
                    self.rungs[top].data[i]
                } else {
                    // Linear in the variance σ², as the heat equation makes the image
                    // (∂I/∂σ² = ½∇²I): the blend keeps a small blur's quadratic onset.
                    let (a2, b2) = (LADDER[k] * LADDER[k], LADDER[k + 1] * LADDER[k + 1]);
                    let t = ((s * s - a2) / (b2 - a2)) as f32;
                    self.rungs[k].data[i] + t * (self.rungs[k + 1].data[i] - self.rungs[k].data[i])
                };
            }
        } else {
            self.blurred.data.copy_from_slice(&ideal.data);
        }
        let (w, m) = (self.cam.width, self.margin);
        let src = &self.blurred;
        match &self.source {
            Some(map) => {
                for (o, &(u, v)) in out.data.iter_mut().zip(map) {
                    *o = bilinear(src, u, v);
                }
            }
            None => {
                for (j, row) in out.data.chunks_exact_mut(w).enumerate() {
                    row.copy_from_slice(&src.row(j + m)[m..m + w]);
                }
            }
        }
        if let Some(f) = &self.vignette {
            out.data.iter_mut().zip(f).for_each(|(p, f)| *p *= f);
        }
    }
}

/// Bilinear sample at (u, v), clamped to the image.
fn bilinear(img: &ImageF32, u: f32, v: f32) -> f32 {
    let (w, h) = (img.width, img.height);
    let u = u.clamp(0.0, (w - 1) as f32);
    let v = v.clamp(0.0, (h - 1) as f32);
    let (i, j) = ((u as usize).min(w - 2), (v as usize).min(h - 2));
    let (fx, fy) = (u - i as f32, v - j as f32);
    let (a, b) = (img.data[j * w + i], img.data[j * w + i + 1]);
    let (c, d) = (img.data[(j + 1) * w + i], img.data[(j + 1) * w + i + 1]);
    let top = a + fx * (b - a);
    let bot = c + fx * (d - c);
    top + fy * (bot - top)
}
