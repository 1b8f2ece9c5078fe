//! Image filters of the seed's section III-B, all writing into caller-owned buffers.
//!
//! Every filter treats pixels beyond the border as copies of the nearest border pixel
//! (clamp-to-edge); the servo then excludes a border where results are not trustworthy
//! ([`Roi::inset`]).
//! - [`median`]: w x w median, eq. 17, w odd in 3..=9. The 3x3 case uses the exact
//!   column-sort identity med = med3(max of column minima, med of column medians, min of column
//!   maxima); larger windows by forgetful selection across a block of pixels at once.
//! - [`gaussian`]: separable Gaussian with radius ceil(3σ), σ ≤ 10 pixels.
//! - [`gradient`]: the five-point central difference
//!   I'(u) ≈ (I(u-2) - 8 I(u-1) + 8 I(u+1) - I(u+2)) / 12, exact for polynomials up to degree 4,
//!   in grey levels per pixel, along u and along v; [`gradient_with`] also ViSP's seven-tap
//!   kernel ([`Gradient::SevenTap`]).
//! - [`downsample2`]: 2x2 box average (one pyramid level).

use crate::image::ImageF32;

/// A rectangle of pixels, `x0..x1` by `y0..y1` (end exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl Roi {
    /// The whole image less a border of `b` pixels on each side.
    pub fn inset(width: usize, height: usize, b: usize) -> Roi {
        let b = b.min(width / 2).min(height / 2);
        Roi { x0: b, y0: b, x1: width - b, y1: height - b }
    }
    pub fn count(&self) -> usize {
        (self.x1 - self.x0) * (self.y1 - self.y0)
    }
}

/// Reusable scratch memory for the filters; it grows once and is then reused.
#[derive(Default, Debug, Clone)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

fn ensure(v: &mut Vec<f32>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

#[inline]
fn clampi(i: isize, n: usize) -> usize {
    i.clamp(0, n as isize - 1) as usize
}

// Plain comparisons compile to single min/max instructions and vectorise (f32::min's NaN
// handling does not); images hold no NaN.
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}
#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}
#[inline(always)]
fn med3(a: f32, b: f32, c: f32) -> f32 {
    fmax(fmin(a, b), fmin(fmax(a, b), c))
}

/// w x w median filter (eq. 17), w odd in 3..=9. Panics on another w: validate configs first.
pub fn median(src: &ImageF32, w: usize, dst: &mut ImageF32, scratch: &mut Scratch) {
    assert!(w % 2 == 1 && (3..=9).contains(&w), "median window must be odd, 3..=9");
    assert!(src.same_size(dst));
    if w == 3 { median3(src, dst, scratch) } else { median_general(src, w, dst, scratch) }
}

fn median3(src: &ImageF32, dst: &mut ImageF32, s: &mut Scratch) {
    let (w, h) = (src.width, src.height);
    let n = w + 2;
    ensure(&mut s.a, n);
    ensure(&mut s.b, n);
    ensure(&mut s.c, n);
    for v in 0..h {
        let ra = src.row(clampi(v as isize - 1, h));
        let rb = src.row(v);
        let rc = src.row(clampi(v as isize + 1, h));
        let (lo, mid, hi) = (&mut s.a[..n], &mut s.b[..n], &mut s.c[..n]);
        // Sorted column triples, padded with the replicated edge columns at 0 and w+1.
        for ((((l, m), h), (&a, &b)), &c) in
            lo[1..=w].iter_mut().zip(mid[1..=w].iter_mut()).zip(hi[1..=w].iter_mut()).zip(ra.iter().zip(rb)).zip(rc)
        {
            let (x, y) = (fmin(a, b), fmax(a, b));
            *l = fmin(x, c);
            *h = fmax(y, c);
            *m = fmax(x, fmin(y, c));
        }
        lo[0] = lo[1];
        mid[0] = mid[1];
        hi[0] = hi[1];
        lo[w + 1] = lo[w];
        mid[w + 1] = mid[w];
        hi[w + 1] = hi[w];
        let out = &mut dst.data[v * w..(v + 1) * w];
        let (l0, l1, l2) = (&lo[0..w], &lo[1..w + 1], &lo[2..w + 2]);
        let (m0, m1, m2) = (&mid[0..w], &mid[1..w + 1], &mid[2..w + 2]);
        let (h0, h1, h2) = (&hi[0..w], &hi[1..w + 1], &hi[2..w + 2]);
        for i in 0..w {
            let maxlo = fmax(fmax(l0[i], l1[i]), l2[i]);
            let minhi = fmin(fmin(h0[i], h1[i]), h2[i]);
            let medmid = med3(m0[i], m1[i], m2[i]);
            out[i] = med3(maxlo, medmid, minhi);
        }
    }
}

/// The w x w median (w = 5, 7, 9) by forgetful selection (Paeth), branch-free and across
/// pixels: the window's n = w² values of each pixel are gathered into n lanes (lane k holds
/// value k of the window for every pixel of a block of the row); a set of n/2 + 2 lanes starts,
/// and each round moves the set's minimum and maximum to its ends (compare-exchanges, min and
/// max over the block's pixels at once), drops both (neither can be the median of the whole
/// window: each has at least as many values beyond it outside the set as inside), and takes the
/// next lane in, until all are in and one lane is left: the median. Exact (a selection, not an
/// estimate): 5x5 at 512² in about a fifth of the time of a per-pixel `select_nth` (the
/// README's dependency section has the figures against imageproc).
fn median_general(src: &ImageF32, w: usize, dst: &mut ImageF32, s: &mut Scratch) {
    const BLOCK: usize = 64;
    let (wd, ht) = (src.width, src.height);
    let r = w / 2;
    let n = w * w;
    let padded = wd + 2 * r;
    ensure(&mut s.a, w * padded);
    ensure(&mut s.b, n * BLOCK);
    let mut ids = [0usize; 81];
    for v in 0..ht {
        // The window's rows, each padded by r replicated pixels on both sides.
        for dv in 0..w {
            let row = src.row(clampi(v as isize + dv as isize - r as isize, ht));
            let p = &mut s.a[dv * padded..(dv + 1) * padded];
            p[r..r + wd].copy_from_slice(row);
            let (first, last) = (row[0], row[wd - 1]);
            p[..r].fill(first);
            p[r + wd..].fill(last);
        }
        for u0 in (0..wd).step_by(BLOCK) {
            let len = BLOCK.min(wd - u0);
            // Gather: lane (dv·w + du) holds src(u0 + i + du − r, v + dv − r), clamped.
            for dv in 0..w {
                for du in 0..w {
                    let (lane, at) = ((dv * w + du) * BLOCK, dv * padded + u0 + du);
                    s.b[lane..lane + len].copy_from_slice(&s.a[at..at + len]);
                }
            }
            let lanes = &mut s.b[..n * BLOCK];
            let m = n / 2 + 2;
            for (k, id) in ids.iter_mut().enumerate().take(m) {
                *id = k;
            }
            let mut next = m;
            let (mut lo, mut hi) = (0usize, m);
            loop {
                // The set is ids[lo..hi]: its minimum to ids[lo], its maximum to ids[hi − 1].
                for j in lo + 1..hi {
                    compare_exchange(lanes, ids[lo], ids[j], len, BLOCK);
                }
                for j in lo + 1..hi - 1 {
                    compare_exchange(lanes, ids[j], ids[hi - 1], len, BLOCK);
                }
                lo += 1;
                hi -= 1;
                if next < n {
                    ids[hi] = next;
                    hi += 1;
                    next += 1;
                } else if hi - lo == 1 {
                    break;
                }
            }
            let median = ids[lo] * BLOCK;
            dst.data[v * wd + u0..v * wd + u0 + len].copy_from_slice(&lanes[median..median + len]);
        }
    }
}

/// Lanes a and b (each `len` values at a · stride, b · stride) ← their pixelwise min and max.
#[inline(always)]
fn compare_exchange(lanes: &mut [f32], a: usize, b: usize, len: usize, stride: usize) {
    let (a, b) = (a * stride, b * stride);
    let (la, lb) = if a < b {
        let (x, y) = lanes.split_at_mut(b);
        (&mut x[a..a + len], &mut y[..len])
    } else {
        let (x, y) = lanes.split_at_mut(a);
        (&mut y[..len], &mut x[b..b + len])
    };
    for (x, y) in la.iter_mut().zip(lb.iter_mut()) {
        let (p, q) = (*x, *y);
        *x = fmin(p, q);
        *y = fmax(p, q);
    }
}

/// Separable Gaussian filter of standard deviation `sigma` pixels (0 < σ ≤ 10), radius ⌈3σ⌉.
pub fn gaussian(src: &ImageF32, sigma: f64, dst: &mut ImageF32, s: &mut Scratch) {
    assert!(sigma > 0.0 && sigma <= 10.0, "gaussian sigma must be in (0, 10]");
    assert!(src.same_size(dst));
    let (w, h) = (src.width, src.height);
    let r = (3.0 * sigma).ceil() as usize;
    let mut kernel = [0f32; 31];
    let mut total = 0.0f64;
    for (i, k) in kernel.iter_mut().enumerate().take(r + 1) {
        let x = i as f64;
        let g = (-x * x / (2.0 * sigma * sigma)).exp();
        *k = g as f32;
        total += if i == 0 { g } else { 2.0 * g };
    }
    for k in kernel.iter_mut().take(r + 1) {
        *k = (*k as f64 / total) as f32;
    }
    ensure(&mut s.a, w * h);
    let tmp = &mut s.a[..w * h];
    // Horizontal pass into tmp.
    for v in 0..h {
        let row = src.row(v);
        let out = &mut tmp[v * w..(v + 1) * w];
        for u in 0..w {
            let mut acc = kernel[0] * row[u];
            for (i, &k) in kernel.iter().enumerate().take(r + 1).skip(1) {
                let a = row[clampi(u as isize - i as isize, w)];
                let b = row[clampi(u as isize + i as isize, w)];
                acc += k * (a + b);
            }
            out[u] = acc;
        }
    }
    // Vertical pass into dst, a row at a time so that the inner loop runs along memory.
    for v in 0..h {
        let out = &mut dst.data[v * w..(v + 1) * w];
        let c = &tmp[v * w..(v + 1) * w];
        for u in 0..w {
            out[u] = kernel[0] * c[u];
        }
        for (i, &k) in kernel.iter().enumerate().take(r + 1).skip(1) {
            let a = clampi(v as isize - i as isize, h);
            let b = clampi(v as isize + i as isize, h);
            let (ra, rb) = (&tmp[a * w..(a + 1) * w], &tmp[b * w..(b + 1) * w]);
            for u in 0..w {
                out[u] += k * (ra[u] + rb[u]);
            }
        }
    }
}

/// Which derivative kernel computes the image gradient (both antisymmetric, so
/// I'(u) = Σ_k c_k (I(u+k) − I(u−k)), and exact on a linear ramp: Σ_k 2 k c_k = 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Gradient {
    /// c = (8, −1) / 12: exact for polynomials up to degree 4.
    #[default]
    FivePoint,
    /// c = (2047, 913, 112) / 8418: ViSP's `vpImageFilter::derivativeFilterX/Y`, the kernel of
    /// its photometric feature (`vpFeatureLuminance`); smoother, 3 pixels each side.
    SevenTap,
}

impl Gradient {
    /// Pixels each side the kernel reaches.
    pub fn reach(self) -> usize {
        match self {
            Gradient::FivePoint => 2,
            Gradient::SevenTap => 3,
        }
    }

    /// The variance of one gradient component per unit of independent per-pixel noise
    /// variance: 2 Σ c_k² (the kernel is antisymmetric, so each c_k weighs two pixels).
    pub fn noise_gain(self) -> f64 {
        let c: &[f64] = match self {
            Gradient::FivePoint => &[8.0 / 12.0, -1.0 / 12.0],
            Gradient::SevenTap => &[2047.0 / 8418.0, 913.0 / 8418.0, 112.0 / 8418.0],
        };
        2.0 * c.iter().map(|c| c * c).sum::<f64>()
    }
}

/// The five-point central-difference gradient in grey levels per pixel: `gx` along u, `gy` along v.
pub fn gradient(src: &ImageF32, gx: &mut ImageF32, gy: &mut ImageF32) {
    gradient_with(Gradient::FivePoint, src, gx, gy)
}

/// The gradient by `kind`'s kernel, grey levels per pixel: `gx` along u, `gy` along v.
pub fn gradient_with(kind: Gradient, src: &ImageF32, gx: &mut ImageF32, gy: &mut ImageF32) {
    match kind {
        Gradient::FivePoint => antisymmetric(src, gx, gy, [8.0 / 12.0, -1.0 / 12.0]),
        Gradient::SevenTap => antisymmetric(src, gx, gy, [2047.0 / 8418.0, 913.0 / 8418.0, 112.0 / 8418.0]),
    }
}

/// I'(u) = Σ_k c[k−1] (I(u+k) − I(u−k)), k = 1..=N, clamp-to-edge; N is a constant so that
/// the inner loops unroll and vectorise.
fn antisymmetric<const N: usize>(src: &ImageF32, gx: &mut ImageF32, gy: &mut ImageF32, c: [f32; N]) {
    assert!(src.same_size(gx) && src.same_size(gy));
    let (w, h) = (src.width, src.height);
    // Row bands in parallel (crate::par); each output row depends only on source rows.
    crate::par::for_each_band_mut(&mut gx.data, w, h, &|_, rows, out| {
        for (v, out) in rows.zip(out.chunks_exact_mut(w.max(1))) {
            let row = src.row(v);
            if w > 2 * N {
                for u in N..w - N {
                    let mut d = 0.0;
                    for k in 1..=N {
                        d += c[k - 1] * (row[u + k] - row[u - k]);
                    }
                    out[u] = d;
                }
            }
            for u in (0..w.min(N)).chain(w.saturating_sub(N).max(N)..w) {
                let at = |d: isize| row[clampi(u as isize + d, w)];
                let mut d = 0.0;
                for k in 1..=N {
                    d += c[k - 1] * (at(k as isize) - at(-(k as isize)));
                }
                out[u] = d;
            }
        }
    });
    crate::par::for_each_band_mut(&mut gy.data, w, h, &|_, rows, out| {
        for (v, out) in rows.zip(out.chunks_exact_mut(w.max(1))) {
            let r = |d: isize| clampi(v as isize + d, h);
            out.fill(0.0);
            for k in 1..=N {
                let (m, p) = (src.row(r(-(k as isize))), src.row(r(k as isize)));
                let ck = c[k - 1];
                for u in 0..w {
                    out[u] += ck * (p[u] - m[u]);
                }
            }
        }
    });
}

/// 2x2 box average: `dst` must be (src.width / 2) x (src.height / 2).
pub fn downsample2(src: &ImageF32, dst: &mut ImageF32) {
    assert!(dst.width == src.width / 2 && dst.height == src.height / 2);
    let w = src.width;
    for j in 0..dst.height {
        let (r0, r1) = (src.row(2 * j), src.row(2 * j + 1));
        let out = &mut dst.data[j * dst.width..(j + 1) * dst.width];
        for (i, o) in out.iter_mut().enumerate() {
            let k = 2 * i;
            debug_assert!(k + 1 < w);
            *o = 0.25 * (r0[k] + r0[k + 1] + r1[k] + r1[k + 1]);
        }
    }
}
