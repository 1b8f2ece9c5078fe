//! The flat field: the optics' vignetting, fixed in the image, measured from the specimen
//! itself (issue 28).
//!
//! A vignetted image is I(p) = F(p) T(p): the specimen's radiance T, which moves with the
//! stage, times the optics' transmission F, which stays in the image. Only T moves, so the
//! image's change under a motion ṗ is İ = F ∇T·ṗ = (∇I − I ∇ln F)·ṗ: the gradient in the
//! interaction matrix (eq. 10-11) is ∇I − I ∇ln F ([`FlatField::correct_gradient`]). Without
//! it the shading's own gradient T ∇F is read as texture that moves.
//!
//! **The model.** ln F(u, v) = Σ_k c_k x^a y^b over the monomials of degree 1 to [`DEGREE`]
//! (14 terms), with x = (u − u_c)/s, y = (v − v_c)/s, (u_c, v_c) the image's centre and s half
//! its diagonal. The constant term (F's scale) is not observable and not needed: only ∇ln F
//! enters the servo. A smooth low-order surface is what vignetting is (cos⁴ falloff, the
//! aperture's shadow, an off-centre lamp); the specimen's texture is not.
//!
//! **The measurement** ([`estimate`]), after Kuhn, Lin and Loranz (1991, "Gain calibrating
//! nonuniform image-array data using only the image data"): K images of the specimen shifted
//! by s_i in the image (I_i(p) = F(p) T(p − s_i)); for every pair (i, j) and sampled pixel p
//! whose specimen point is also in view in image j, at q = p + s_j − s_i,
//!
//!   ln I_i(p) − ln I_j(q) = ln F(p) − ln F(q),
//!
//! which is linear in c and free of T. Each equation is weighted by the inverse of its noise
//! variance, 1 / (1/I_i(p)² + 1/I_j(q)²) (the log of a value with noise σ has noise σ / I; σ
//! itself drops out); dark and clipped pixels are skipped. The motions must span both image
//! axes (a shift along x alone leaves any F(y) unseen). The correspondence of image i to the
//! first may be any homography (the stage's moves seen through perspective); [`measure`]
//! aligns the images near where a model of the bench puts them.

use crate::filters::Roi;
use crate::image::{ImageF32, bilinear};
use nalgebra::{Matrix3, SMatrix, SVector};

/// The polynomial's highest degree.
pub const DEGREE: usize = 4;
/// Its terms, degree 1 to [`DEGREE`].
pub const TERMS: usize = 14;

/// Pixels darker than this (grey levels) say little of F (their log is noise).
const DARK: f32 = 8.0;
/// Nor do clipped ones.
const BRIGHT: f32 = 254.5;

/// ln F as a polynomial over the image ([module doc](self)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatField {
    /// The full-resolution image size it was measured at.
    pub width: usize,
    pub height: usize,
    /// c_k of the monomials x^a y^b in the order of [`exponents`].
    pub coefficients: [f64; TERMS],
}

/// The monomials' exponents (a, b), degree 1 to [`DEGREE`], by degree then by a descending.
pub fn exponents() -> [(i32, i32); TERMS] {
    let mut e = [(0, 0); TERMS];
    let mut k = 0;
    for d in 1..=DEGREE as i32 {
        for a in (0..=d).rev() {
            e[k] = (a, d - a);
            k += 1;
        }
    }
    e
}

/// Why no flat field could be measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlatFieldError {
    #[error("a flat field needs at least 3 images, got {0}")]
    TooFewImages(usize),
    #[error("the images and their correspondences differ in number or size, or one is singular")]
    Mismatch,
    #[error(
        "image {image} could not be aligned to the first near where the stage's move should have put it (too little texture in common, or a believed geometry far off: calibrate first)"
    )]
    Unregistered { image: usize },
    #[error(
        "the images do not constrain the flat field ({equations} usable pixel pairs): the shifts must span both image axes and overlap"
    )]
    Unconstrained { equations: usize },
}

/// A measured flat field and how well the equations fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatFieldFit {
    pub field: FlatField,
    /// Pixel pairs used.
    pub equations: usize,
    /// RMS of the weighted residuals of the log differences, over the equations (noise and
    /// mis-registration).
    pub rms_residual: f64,
}

impl FlatField {
    /// No vignetting: F constant.
    pub fn flat(width: usize, height: usize) -> Self {
        FlatField { width, height, coefficients: [0.0; TERMS] }
    }

    fn normalised(&self, u: f64, v: f64) -> (f64, f64, f64) {
        let (uc, vc) = ((self.width as f64 - 1.0) / 2.0, (self.height as f64 - 1.0) / 2.0);
        let s = (self.width as f64).hypot(self.height as f64) / 2.0;
        ((u - uc) / s, (v - vc) / s, s)
    }

    /// ln F at full-resolution pixel (u, v), F's scale set by F = 1 at the centre.
    pub fn ln_at(&self, u: f64, v: f64) -> f64 {
        let (x, y, _) = self.normalised(u, v);
        exponents().iter().zip(&self.coefficients).map(|(&(a, b), c)| c * x.powi(a) * y.powi(b)).sum()
    }

    /// ∇ln F at full-resolution pixel (u, v), per full-resolution pixel.
    pub fn grad_ln_at(&self, u: f64, v: f64) -> (f64, f64) {
        let (x, y, s) = self.normalised(u, v);
        let (mut gx, mut gy) = (0.0, 0.0);
        for (&(a, b), c) in exponents().iter().zip(&self.coefficients) {
            if a > 0 {
                gx += c * a as f64 * x.powi(a - 1) * y.powi(b);
            }
            if b > 0 {
                gy += c * b as f64 * x.powi(a) * y.powi(b - 1);
            }
        }
        (gx / s, gy / s)
    }

    /// `img` with F divided out, F = 1 at the centre.
    pub fn divide(&self, img: &ImageF32) -> ImageF32 {
        let mut out = img.clone();
        for v in 0..img.height {
            for u in 0..img.width {
                out.data[v * img.width + u] /= self.ln_at(u as f64, v as f64).exp() as f32;
            }
        }
        out
    }

    /// The transmission's falloff: 1 − min over the four corners of F / F(centre).
    pub fn corner_falloff(&self) -> f64 {
        let (w, h) = ((self.width - 1) as f64, (self.height - 1) as f64);
        let min =
            [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)].iter().map(|&(u, v)| self.ln_at(u, v)).fold(f64::MAX, f64::min);
        1.0 - min.exp()
    }

    /// ∇ln F per pixel of pyramid level `level` (an image of `fx`'s size, 2^level times
    /// smaller): level pixel i sits at full-resolution u = (i + ½) 2^level − ½, and a level
    /// pixel spans 2^level full-resolution ones.
    pub fn planes_into(&self, level: usize, fx: &mut ImageF32, fy: &mut ImageF32) {
        assert!(fx.same_size(fy), "the two planes differ in size");
        let k = (1u64 << level.min(62)) as f64;
        for j in 0..fx.height {
            let v = (j as f64 + 0.5) * k - 0.5;
            for i in 0..fx.width {
                let u = (i as f64 + 0.5) * k - 0.5;
                let (gx, gy) = self.grad_ln_at(u, v);
                fx.data[j * fx.width + i] = (gx * k) as f32;
                fy.data[j * fx.width + i] = (gy * k) as f32;
            }
        }
    }

    /// The gradient `gx`, `gy` of the vignetted image `img` made the gradient of what moves,
    /// ∇I − I ∇ln F, over `roi`, with ∇ln F's planes `fx`, `fy` at `img`'s level
    /// ([`Self::planes_into`]).
    pub fn correct_gradient(
        img: &ImageF32,
        fx: &ImageF32,
        fy: &ImageF32,
        roi: &Roi,
        gx: &mut ImageF32,
        gy: &mut ImageF32,
    ) {
        let w = img.width;
        for v in roi.y0..roi.y1 {
            let r = v * w + roi.x0..v * w + roi.x1;
            let (i, a, b) = (&img.data[r.clone()], &fx.data[r.clone()], &fy.data[r.clone()]);
            for (((x, y), &p), (&ax, &by)) in
                gx.data[r.clone()].iter_mut().zip(&mut gy.data[r.clone()]).zip(i).zip(a.iter().zip(b))
            {
                *x -= p * ax;
                *y -= p * by;
            }
        }
    }
}

/// Rounds of [`measure`]: the first fits F on the guesses, each next one aligns the images with
/// the last estimate of F divided out (a shading the images share pulls an alignment towards no
/// motion), then fits F again.
pub const ROUNDS: usize = 3;

/// The flat field from `images` of the specimen seen from stage poses whose image motion from
/// the first is `guess[i]` (a homography in pixels: the bench's model of a known stage move).
/// F is fitted on the guesses first ([`estimate`]); then, [`ROUNDS`] − 1 times, each image with
/// that F divided out is aligned to the first from its guess by a translation and the light's
/// gain and offset ([`align`]: what a model's error leaves is mostly a shift, and so few
/// parameters hold on a noisy, low-contrast view where a full homography wanders), and F fitted
/// again. An alignment that moves a guess by more than `max_shift_px`, or does not settle, is
/// refused.
pub fn measure(
    images: &[&ImageF32],
    guess: &[Matrix3<f64>],
    max_shift_px: f64,
    roi: &Roi,
    stride: usize,
) -> Result<FlatFieldFit, FlatFieldError> {
    if guess.len() != images.len() {
        return Err(FlatFieldError::Mismatch);
    }
    let Some(first) = images.first() else { return Err(FlatFieldError::TooFewImages(0)) };
    let (w, h) = (first.width, first.height);
    let mut field = FlatField::flat(w, h);
    let mut fit = None;
    let border = roi.x0.min(roi.y0).max(4);
    for round in 0..ROUNDS {
        // The first fit takes the guesses as they are: aligned before the shading is known, the
        // images align their shared shading as much as their texture (measured on a
        // low-contrast retina: pulled 35 of a guess's 60 pixels towards no motion).
        if round == 0 {
            let f = estimate(images, guess, roi, stride)?;
            field = f.field;
            fit = Some(f);
            continue;
        }
        let unshaded: Vec<ImageF32> = images.iter().map(|img| field.divide(img)).collect();
        let mut from_first = vec![Matrix3::identity(); images.len()];
        for (k, img) in unshaded.iter().enumerate().skip(1) {
            let t = align(&unshaded[0], img, &guess[k], border);
            let t = t.ok_or(FlatFieldError::Unregistered { image: k })?;
            if t.0.hypot(t.1) > max_shift_px {
                return Err(FlatFieldError::Unregistered { image: k });
            }
            from_first[k] = Matrix3::new_translation(&nalgebra::Vector2::new(t.0, t.1)) * guess[k];
        }
        let f = estimate(images, &from_first, roi, stride)?;
        field = f.field;
        fit = Some(f);
    }
    fit.ok_or(FlatFieldError::TooFewImages(images.len()))
}

/// The translation t (pixels) with b(T(t) H p) ≈ g a(p) + o over `a` less `border`, from t = 0,
/// by Gauss-Newton on (t, g, o), coarse to fine over 2 × 2 box levels down to 64 pixels, at most
/// [`ALIGN_ITERATIONS`] a level, each level until a step moves under [`ALIGN_DONE_PX`] of its
/// pixels. None when the last full-resolution step still moved more than [`ALIGN_SETTLED_PX`]
/// or too few pixels overlap.
pub fn align(a: &ImageF32, b: &ImageF32, h: &Matrix3<f64>, border: usize) -> Option<(f64, f64)> {
    let mut pyr: Vec<(ImageF32, ImageF32, ImageF32, ImageF32)> = Vec::new();
    let (mut la, mut lb) = (a.clone(), b.clone());
    loop {
        let (mut bx, mut by) = (ImageF32::new(lb.width, lb.height), ImageF32::new(lb.width, lb.height));
        crate::filters::gradient(&lb, &mut bx, &mut by);
        let (w2, h2) = (la.width / 2, la.height / 2);
        let next = (w2 >= 64 && h2 >= 64).then(|| {
            let (mut da, mut db) = (ImageF32::new(w2, h2), ImageF32::new(w2, h2));
            crate::filters::downsample2(&la, &mut da);
            crate::filters::downsample2(&lb, &mut db);
            (da, db)
        });
        pyr.push((la, lb, bx, by));
        match next {
            Some((da, db)) => (la, lb) = (da, db),
            None => break,
        }
    }
    let mut t = (0.0f64, 0.0f64);
    let mut moved = f64::INFINITY;
    for (l, (la, lb, bx, by)) in pyr.iter().enumerate().rev() {
        let k = (1u64 << l) as f64;
        // Level pixel u_l = (u + ½)/k − ½.
        let s = Matrix3::new(1.0 / k, 0.0, 0.5 / k - 0.5, 0.0, 1.0 / k, 0.5 / k - 0.5, 0.0, 0.0, 1.0);
        let s_inv = s.try_inverse()?;
        let (g_w, g_h) = (la.width, la.height);
        let bd = (border >> l).max(3);
        let (mut g, mut o) = (1.0, 0.0);
        for _ in 0..ALIGN_ITERATIONS {
            let hl = s * Matrix3::new_translation(&nalgebra::Vector2::new(t.0, t.1)) * h * s_inv;
            let mut jtj = nalgebra::Matrix4::<f64>::zeros();
            let mut jte = nalgebra::Vector4::<f64>::zeros();
            let mut n = 0usize;
            for v in bd..g_h - bd {
                for u in bd..g_w - bd {
                    let (x, y) = (u as f64, v as f64);
                    let d = hl[(2, 0)] * x + hl[(2, 1)] * y + hl[(2, 2)];
                    let qx = (hl[(0, 0)] * x + hl[(0, 1)] * y + hl[(0, 2)]) / d;
                    let qy = (hl[(1, 0)] * x + hl[(1, 1)] * y + hl[(1, 2)]) / d;
                    if d <= 0.0 || qx < 2.0 || qy < 2.0 || qx > (lb.width - 3) as f64 || qy > (lb.height - 3) as f64 {
                        continue;
                    }
                    let av = la.data[v * g_w + u] as f64;
                    let r = bilinear(&lb.data, lb.width, lb.height, qx, qy) as f64 - g * av - o;
                    let jac = nalgebra::Vector4::new(
                        bilinear(&bx.data, lb.width, lb.height, qx, qy) as f64,
                        bilinear(&by.data, lb.width, lb.height, qx, qy) as f64,
                        -av,
                        -1.0,
                    );
                    jtj += jac * jac.transpose();
                    jte += jac * r;
                    n += 1;
                }
            }
            if n < 200 {
                return None;
            }
            let delta = -jtj.cholesky()?.solve(&jte);
            if !delta.iter().all(|x| x.is_finite()) {
                return None;
            }
            // The step in level pixels, t in full-resolution ones.
            t = (t.0 + delta[0] * k, t.1 + delta[1] * k);
            g += delta[2];
            o += delta[3];
            moved = delta[0].hypot(delta[1]);
            if moved < ALIGN_DONE_PX {
                break;
            }
        }
    }
    (moved < ALIGN_SETTLED_PX).then_some(t)
}

/// Gauss-Newton iterations of [`align`] a level at most.
const ALIGN_ITERATIONS: usize = 30;
/// A level's alignment is done when a step moves less than this, its pixels (interpolation and
/// noise make the last steps wander by about that much).
const ALIGN_DONE_PX: f64 = 0.01;
/// Settled enough when the last full-resolution step moved less than this, pixels (on a noisy,
/// low-contrast view the last steps shrink slowly: measured 0.018 px after 20 at a level).
const ALIGN_SETTLED_PX: f64 = 0.05;

/// The flat field from `images` of the specimen whose pixel p in the first is pixel
/// `from_first[i]` p (a homography, pixels) in image i ([module doc](self)), over pixels of
/// `roi` every `stride` pixels in both directions.
pub fn estimate(
    images: &[&ImageF32],
    from_first: &[Matrix3<f64>],
    roi: &Roi,
    stride: usize,
) -> Result<FlatFieldFit, FlatFieldError> {
    if images.len() < 3 {
        return Err(FlatFieldError::TooFewImages(images.len()));
    }
    let (w, h) = (images[0].width, images[0].height);
    if from_first.len() != images.len() || images.iter().any(|i| i.width != w || i.height != h) {
        return Err(FlatFieldError::Mismatch);
    }
    let field0 = FlatField::flat(w, h);
    let e = exponents();
    let basis = |u: f64, v: f64| -> SVector<f64, TERMS> {
        let (x, y, _) = field0.normalised(u, v);
        SVector::from_fn(|k, _| x.powi(e[k].0) * y.powi(e[k].1))
    };
    let mut a = SMatrix::<f64, TERMS, TERMS>::zeros();
    let mut b = SVector::<f64, TERMS>::zeros();
    let mut n = 0usize;
    let inside = |x: f64, y: f64| {
        x >= roi.x0 as f64 && y >= roi.y0 as f64 && x <= (roi.x1 - 1) as f64 && y <= (roi.y1 - 1) as f64
    };
    let ok = |x: f32| (DARK..=BRIGHT).contains(&x);
    // Σ w r² and Σ w, for the residual: Σ w (r − dᵀc)² = Σ w r² − 2 cᵀb + cᵀ A c.
    let (mut wrr, mut ws) = (0.0, 0.0);
    for i in 0..images.len() {
        let Some(to_first) = from_first[i].try_inverse() else { return Err(FlatFieldError::Mismatch) };
        for j in i + 1..images.len() {
            let m = from_first[j] * to_first;
            for v in (roi.y0..roi.y1).step_by(stride.max(1)) {
                for u in (roi.x0..roi.x1).step_by(stride.max(1)) {
                    let (x, y) = (u as f64, v as f64);
                    let d = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)];
                    let qu = (m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)]) / d;
                    let qv = (m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)]) / d;
                    if d <= 0.0 || !inside(qu, qv) {
                        continue;
                    }
                    let ii = images[i].data[v * w + u];
                    let ij = bilinear(&images[j].data, w, h, qu, qv);
                    if !ok(ii) || !ok(ij) {
                        continue;
                    }
                    let (ii, ij) = (ii as f64, ij as f64);
                    let weight = 1.0 / (1.0 / (ii * ii) + 1.0 / (ij * ij));
                    let d = basis(u as f64, v as f64) - basis(qu, qv);
                    let r = ii.ln() - ij.ln();
                    a += weight * d * d.transpose();
                    b += weight * r * d;
                    n += 1;
                    wrr += weight * r * r;
                    ws += weight;
                }
            }
        }
    }
    // Unconstrained when the normal matrix is singular at the scale of its own largest term.
    let eig = a.symmetric_eigenvalues();
    let unconstrained = FlatFieldError::Unconstrained { equations: n };
    let top = eig.max();
    if !top.is_finite() || top <= 0.0 || eig.min() <= 1e-12 * top {
        return Err(unconstrained);
    }
    let c = a.cholesky().ok_or(unconstrained)?.solve(&b);
    let ss = (wrr - 2.0 * c.dot(&b) + (c.transpose() * a * c)[(0, 0)]).max(0.0);
    let mut coefficients = [0.0; TERMS];
    coefficients.copy_from_slice(c.as_slice());
    Ok(FlatFieldFit {
        field: FlatField { width: w, height: h, coefficients },
        equations: n,
        rms_residual: (ss / ws.max(1e-300)).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exponents are the 14 monomials of degree 1 to 4, each once.
    #[test]
    fn the_monomials_are_those_of_degree_one_to_four() {
        let e = exponents();
        let mut seen = std::collections::HashSet::new();
        for &(a, b) in &e {
            assert!((1..=4).contains(&(a + b)), "{a} {b}");
            assert!(seen.insert((a, b)));
        }
        assert_eq!(seen.len(), 14);
    }

    /// ∇ln F is the derivative of ln F: central differences at three points.
    #[test]
    fn the_gradient_is_the_derivative_of_the_log() {
        let mut f = FlatField::flat(640, 480);
        for (k, c) in f.coefficients.iter_mut().enumerate() {
            *c = 0.1 * ((k as f64) * 0.7).sin();
        }
        for &(u, v) in &[(10.0, 20.0), (320.0, 240.0), (600.0, 470.0)] {
            let (gx, gy) = f.grad_ln_at(u, v);
            let h = 1e-3;
            let fx = (f.ln_at(u + h, v) - f.ln_at(u - h, v)) / (2.0 * h);
            let fy = (f.ln_at(u, v + h) - f.ln_at(u, v - h)) / (2.0 * h);
            assert!((gx - fx).abs() < 1e-9 && (gy - fy).abs() < 1e-9, "{gx} {fx} {gy} {fy}");
        }
    }
}
