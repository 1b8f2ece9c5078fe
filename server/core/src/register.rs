//! Dense registration of two images of a plane: the homography H from the pixels of `a` to the
//! pixels of `b`, and the light's gain g and offset o, that minimise
//!
//!   Σ_p (b(H p) − g a(p) − o)²
//!
//! over a region of `a`, by Gauss-Newton on the ten parameters (Lucas-Kanade, forward additive),
//! coarse to fine over a 2x2 box pyramid. H acts on normalised coordinates x = (u − c_u) / s,
//! y = (v − c_v) / s (c the image centre, s half the longer side), where it is
//! (h0 x + h1 y + h2, h3 x + h4 y + h5) / (h6 x + h7 y + 1); a box-downsampled level keeps the
//! same normalised coordinates for the same point (its centre and scale halve as its pixels do,
//! [`crate::CameraModel::downsampled`]), so H carries from level to level unchanged.
//! [`Registration::pixel_h`] gives it in pixels.
//!
//! Used by calibration: the image motion of a known stage move, measured without any model of
//! the bench, is what the bench's geometry is fitted to.

use crate::filters::{downsample2, gradient};
use crate::image::ImageF32;
use nalgebra::{Matrix3, SMatrix, SVector};

type M10 = SMatrix<f64, 10, 10>;
type V10 = SVector<f64, 10>;

/// The result of [`register`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Registration {
    /// H in normalised coordinates (see the module doc), h33 = 1.
    pub h: Matrix3<f64>,
    pub gain: f64,
    pub offset: f64,
    /// RMS of the residual b(H p) − g a(p) − o at full resolution, grey levels.
    pub rms: f64,
    /// Pixels used at full resolution.
    pub pixels: usize,
    /// The smallest eigenvalue of the normalised Gauss-Newton matrix at full resolution over its
    /// largest: near 0 for a view without the texture to register.
    pub conditioning: f64,
}

/// The normalising centre and scale of a `width` x `height` image.
pub fn normaliser(width: usize, height: usize) -> (f64, f64, f64) {
    ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0, width.max(height) as f64 / 2.0)
}

impl Registration {
    /// H in pixels of a `width` x `height` image: N⁻¹ H N with N the normalisation.
    pub fn pixel_h(&self, width: usize, height: usize) -> Matrix3<f64> {
        let (cu, cv, s) = normaliser(width, height);
        let n = Matrix3::new(1.0 / s, 0.0, -cu / s, 0.0, 1.0 / s, -cv / s, 0.0, 0.0, 1.0);
        let n_inv = Matrix3::new(s, 0.0, cu, 0.0, s, cv, 0.0, 0.0, 1.0);
        n_inv * self.h * n
    }
}

/// Where H takes the normalised point (x, y).
pub fn apply(h: &Matrix3<f64>, x: f64, y: f64) -> (f64, f64) {
    let d = h[(2, 0)] * x + h[(2, 1)] * y + h[(2, 2)];
    ((h[(0, 0)] * x + h[(0, 1)] * y + h[(0, 2)]) / d, (h[(1, 0)] * x + h[(1, 1)] * y + h[(1, 2)]) / d)
}

fn bilinear(img: &ImageF32, u: f64, v: f64) -> f64 {
    let (i, j) = (u.floor() as usize, v.floor() as usize);
    let (fx, fy) = (u - i as f64, v - j as f64);
    let w = img.width;
    let p = j * w + i;
    let (a, b, c, d) = (img.data[p] as f64, img.data[p + 1] as f64, img.data[p + w] as f64, img.data[p + w + 1] as f64);
    let top = a + fx * (b - a);
    top + fy * (c + fx * (d - c) - top)
}

struct Level {
    a: ImageF32,
    b: ImageF32,
    bx: ImageF32,
    by: ImageF32,
    border: usize,
}

/// The normal equations and cost of one level at parameters `p` (h0..h7, gain, offset).
fn normal_equations(l: &Level, p: &V10) -> (M10, V10, f64, usize) {
    let (w, hgt) = (l.a.width, l.a.height);
    let (cu, cv, s) = normaliser(w, hgt);
    let mut jtj = M10::zeros();
    let mut jte = V10::zeros();
    let (mut cost, mut n) = (0.0, 0usize);
    let (umax, vmax) = ((w - 2) as f64, (hgt - 2) as f64);
    for v in l.border..hgt - l.border {
        let y = (v as f64 - cv) / s;
        for u in l.border..w - l.border {
            let x = (u as f64 - cu) / s;
            let d = p[6] * x + p[7] * y + 1.0;
            let wx = (p[0] * x + p[1] * y + p[2]) / d;
            let wy = (p[3] * x + p[4] * y + p[5]) / d;
            let (bu, bv) = (cu + s * wx, cv + s * wy);
            if !(bu >= 1.0 && bv >= 1.0 && bu < umax && bv < vmax) {
                continue;
            }
            let av = l.a.data[v * w + u] as f64;
            let e = bilinear(&l.b, bu, bv) - p[8] * av - p[9];
            // ∇b in normalised units.
            let (gx, gy) = (s * bilinear(&l.bx, bu, bv), s * bilinear(&l.by, bu, bv));
            let inv = 1.0 / d;
            let row = V10::from([
                gx * x * inv,
                gx * y * inv,
                gx * inv,
                gy * x * inv,
                gy * y * inv,
                gy * inv,
                -(gx * wx + gy * wy) * x * inv,
                -(gx * wx + gy * wy) * y * inv,
                -av,
                -1.0,
            ]);
            jtj += row * row.transpose();
            jte += row * e;
            cost += e * e;
            n += 1;
        }
    }
    (jtj, jte, cost, n)
}

/// Registers `b` to `a` (same size) over `a` less `border` pixels (see the module doc), with
/// `levels` pyramid levels (coarse levels handle motions of several pixels). None when no
/// pixel overlaps or the normal equations are singular.
pub fn register(a: &ImageF32, b: &ImageF32, border: usize, levels: usize) -> Option<Registration> {
    assert!(a.same_size(b), "registration: image sizes differ");
    let mut pyr: Vec<Level> = Vec::new();
    for l in 0..levels.max(1) {
        let (la, lb) = if l == 0 {
            (a.clone(), b.clone())
        } else {
            let prev = &pyr[l - 1];
            if prev.a.width / 2 < 32 || prev.a.height / 2 < 32 {
                break;
            }
            let mut da = ImageF32::new(prev.a.width / 2, prev.a.height / 2);
            let mut db = ImageF32::new(prev.a.width / 2, prev.a.height / 2);
            downsample2(&prev.a, &mut da);
            downsample2(&prev.b, &mut db);
            (da, db)
        };
        let mut bx = ImageF32::new(lb.width, lb.height);
        let mut by = ImageF32::new(lb.width, lb.height);
        gradient(&lb, &mut bx, &mut by);
        pyr.push(Level { a: la, b: lb, bx, by, border: (border >> l).max(3) });
    }
    let mut p = V10::from([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    let mut last = (M10::zeros(), 0.0, 0usize);
    for (l, level) in pyr.iter().enumerate().rev() {
        for _ in 0..30 {
            let (jtj, jte, cost, n) = normal_equations(level, &p);
            if n < 100 {
                return None;
            }
            if l == 0 {
                last = (jtj, cost, n);
            }
            // Jacobi scaling, then solve.
            let d = V10::from_fn(|i, _| 1.0 / jtj[(i, i)].max(1e-300).sqrt());
            let s = M10::from_fn(|i, j| jtj[(i, j)] * d[i] * d[j]);
            let delta = s.cholesky()?.solve(&d.component_mul(&jte));
            let delta = -d.component_mul(&delta);
            p += delta;
            // Converged when the step moves no image point by more than 1e-4 of a pixel.
            let motion = delta.rows(0, 8).abs().max() * (level.a.width.max(level.a.height) as f64 / 2.0);
            if motion < 1e-4 {
                break;
            }
        }
    }
    let (jtj, cost, n) = last;
    let (jtj, cost, n) = if n == 0 {
        let (jtj, _, cost, n) = normal_equations(&pyr[0], &p);
        (jtj, cost, n)
    } else {
        let (jtj2, _, cost2, n2) = normal_equations(&pyr[0], &p);
        if n2 > 0 { (jtj2, cost2, n2) } else { (jtj, cost, n) }
    };
    let d = V10::from_fn(|i, _| 1.0 / jtj[(i, i)].max(1e-300).sqrt());
    let s = M10::from_fn(|i, j| jtj[(i, j)] * d[i] * d[j]);
    let eig = s.symmetric_eigenvalues();
    let conditioning = eig.min() / eig.max().max(1e-300);
    let h = Matrix3::new(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], 1.0);
    Some(Registration { h, gain: p[8], offset: p[9], rms: (cost / n.max(1) as f64).sqrt(), pixels: n, conditioning })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth random-looking texture, sampled at any real position.
    fn scene(u: f64, v: f64) -> f64 {
        128.0
            + 30.0 * (0.21 * u + 0.05 * v).sin()
            + 25.0 * (0.13 * v - 0.07 * u).cos()
            + 15.0 * (0.33 * u + 0.27 * v).sin()
    }

    /// b(H p) = a(p) for a known pixel homography, the light changed: H, gain and offset come
    /// back; a pure translation of 3.7 px through the pyramid.
    #[test]
    fn a_known_homography_and_light_are_recovered() {
        let (w, h) = (160, 128);
        let a = ImageF32::from_vec(w, h, (0..w * h).map(|k| scene((k % w) as f64, (k / w) as f64) as f32).collect());
        for truth in [
            Matrix3::new(1.0, 0.0, 3.7, 0.0, 1.0, -1.2, 0.0, 0.0, 1.0),
            Matrix3::new(0.999, -0.012, 1.1, 0.013, 1.002, 0.4, 2e-5, -1e-5, 1.0),
        ] {
            // b(q) = 1.05 a(H⁻¹ q) + 3: then b(H p) = 1.05 a(p) + 3.
            let inv = truth.try_inverse().unwrap();
            let b = ImageF32::from_vec(
                w,
                h,
                (0..w * h)
                    .map(|k| {
                        let q = inv * nalgebra::Vector3::new((k % w) as f64, (k / w) as f64, 1.0);
                        (1.05 * scene(q.x / q.z, q.y / q.z) + 3.0) as f32
                    })
                    .collect(),
            );
            let r = register(&a, &b, 8, 3).expect("registers");
            let got = r.pixel_h(w, h);
            let got = got / got[(2, 2)];
            for (u, v) in [(10.0, 10.0), (150.0, 20.0), (80.0, 64.0), (20.0, 120.0)] {
                let p = got * nalgebra::Vector3::new(u, v, 1.0);
                let t = truth * nalgebra::Vector3::new(u, v, 1.0);
                let err = ((p.x / p.z - t.x / t.z).powi(2) + (p.y / p.z - t.y / t.z).powi(2)).sqrt();
                assert!(err < 0.01, "point ({u}, {v}) off by {err} px");
            }
            // Bilinear sampling of b between pixels lowers its contrast a little: the gain to 1 %.
            assert!((r.gain - 1.05).abs() < 0.01 && (r.offset - 3.0).abs() < 1.0, "light {} {}", r.gain, r.offset);
            assert!(r.conditioning > 1e-6);
        }
    }

    /// A blank view cannot be registered: the conditioning says so.
    #[test]
    fn a_featureless_view_is_ill_conditioned() {
        let a = ImageF32::from_vec(96, 96, vec![100.0; 96 * 96]);
        let r = register(&a, &a, 4, 2);
        assert!(r.is_none_or(|r| r.conditioning < 1e-9), "{r:?}");
    }
}
