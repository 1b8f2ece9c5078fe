//! The renderer against exact expectations, and the filters against plain reference
//! implementations (clamp-to-edge borders included).

mod common;
use nalgebra::{Isometry3, Vector3};
use photoservo_core::filters::{Gradient, Scratch, downsample2, gaussian, gradient, gradient_with, median};
use photoservo_core::render::{render, texel_from_pixel};
use photoservo_core::{ImageF32, PivotMode, Projection};

fn random_image(w: usize, h: usize, seed: u64) -> ImageF32 {
    let mut r = common::Lcg(seed);
    ImageF32::from_vec(w, h, (0..w * h).map(|_| (r.next() * 255.0).round() as f32).collect())
}

fn at(img: &ImageF32, u: isize, v: isize) -> f32 {
    let uu = u.clamp(0, img.width as isize - 1) as usize;
    let vv = v.clamp(0, img.height as isize - 1) as usize;
    img.get(uu, vv)
}

/// Moving the specimen parallel to the image plane by k pixels' worth shifts the image by
/// exactly k pixels (perspective at constant depth, and parallel projection).
#[test]
fn translation_of_k_pixels_is_a_shift() {
    let tex = common::smooth_texture(4);
    for proj in [Projection::Perspective, Projection::Parallel] {
        let cam = common::camera(proj, 96);
        let base = Isometry3::translation(0.1e-3, -0.2e-3, 50e-3);
        let k = 3.0;
        let per_px = match proj {
            Projection::Perspective => 50e-3 / cam.intrinsics.px,
            Projection::Parallel => 1.0 / cam.intrinsics.px,
        };
        let moved = Isometry3::translation(0.1e-3 + k * per_px, -0.2e-3, 50e-3);
        let (mut a, mut b) = (ImageF32::new(96, 96), ImageF32::new(96, 96));
        render(&cam, &base, &tex, 0.0, &mut a);
        render(&cam, &moved, &tex, 0.0, &mut b);
        for v in 0..96 {
            for u in 3..96 {
                let (x, y) = (b.get(u, v), a.get(u - 3, v));
                assert!((x - y).abs() < 2e-3, "{proj:?} at ({u},{v}): {x} vs {y}");
            }
        }
    }
}

/// texel_from_pixel inverts the projection: a pixel taken to the texture and back through the
/// camera model lands where it started.
#[test]
fn homography_round_trip() {
    let tex = common::smooth_texture(5);
    let mut r = common::Lcg(9);
    for proj in [Projection::Perspective, Projection::Parallel] {
        let g = common::geometry(proj, 512, PivotMode::Relative);
        for _ in 0..20 {
            let q = r.pose(1e-3, 0.1, 0.3);
            let c_from_o = g.camera_from_specimen(&q);
            let m = texel_from_pixel(&g.camera, &c_from_o, &tex).unwrap();
            let (u, v) = (r.range(0.0, 511.0), r.range(0.0, 511.0));
            let t = m * Vector3::new(u, v, 1.0);
            let (ti, tj) = (t.x / t.z, t.y / t.z);
            let cx = (tex.image.width as f64 - 1.0) / 2.0;
            let cy = (tex.image.height as f64 - 1.0) / 2.0;
            let s = (ti - cx) * tex.texel_x;
            let tt = (cy - tj) * tex.texel_y;
            let x_c = c_from_o * nalgebra::Point3::new(s, tt, 0.0);
            let (u2, v2) = g.camera.project(&x_c.coords).unwrap();
            assert!((u - u2).abs() < 1e-7 && (v - v2).abs() < 1e-7, "{proj:?}");
        }
    }
}

/// Outside the specimen the plate's background level shows.
#[test]
fn background_outside_the_specimen() {
    let tex = common::smooth_texture(6);
    let cam = common::camera(Projection::Perspective, 64);
    // 20 mm off to the side: the 12 mm specimen is out of view.
    let far = Isometry3::translation(20e-3, 0.0, 50e-3);
    let mut img = ImageF32::new(64, 64);
    render(&cam, &far, &tex, 42.0, &mut img);
    assert!(img.data.iter().all(|&p| p == 42.0));
}

fn median_reference(src: &ImageF32, w: usize) -> ImageF32 {
    let r = (w / 2) as isize;
    let mut out = ImageF32::new(src.width, src.height);
    for v in 0..src.height as isize {
        for u in 0..src.width as isize {
            let mut win = Vec::new();
            for dv in -r..=r {
                for du in -r..=r {
                    win.push(at(src, u + du, v + dv));
                }
            }
            win.sort_by(|a, b| a.partial_cmp(b).unwrap());
            out.data[v as usize * src.width + u as usize] = win[win.len() / 2];
        }
    }
    out
}

#[test]
fn median_matches_reference_for_every_window() {
    let mut s = Scratch::default();
    for (seed, (w, h)) in [(37usize, 23usize), (16, 16), (5, 41)].iter().enumerate() {
        let img = random_image(*w, *h, seed as u64 + 10);
        for win in [3, 5, 7, 9] {
            let mut out = ImageF32::new(*w, *h);
            median(&img, win, &mut out, &mut s);
            assert_eq!(out, median_reference(&img, win), "window {win}, {w}x{h}");
        }
    }
}

#[test]
fn gaussian_matches_direct_convolution() {
    let mut s = Scratch::default();
    let img = random_image(41, 29, 3);
    for sigma in [0.6, 1.0, 2.5] {
        let mut out = ImageF32::new(41, 29);
        gaussian(&img, sigma, &mut out, &mut s);
        let r = (3.0f64 * sigma).ceil() as isize;
        let norm: f64 = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).sum();
        for v in 0..29isize {
            for u in 0..41isize {
                let mut acc = 0.0;
                for dv in -r..=r {
                    for du in -r..=r {
                        let g = (-((du * du + dv * dv) as f64) / (2.0 * sigma * sigma)).exp() / (norm * norm);
                        acc += g * at(&img, u + du, v + dv) as f64;
                    }
                }
                let got = out.data[v as usize * 41 + u as usize] as f64;
                assert!((got - acc).abs() < 1e-3, "sigma {sigma} at ({u},{v}): {got} vs {acc}");
            }
        }
    }
}

/// The five-point gradient matches its formula everywhere, and is exact on a quartic.
#[test]
fn gradient_matches_reference_and_is_exact_on_polynomials() {
    let img = random_image(23, 19, 4);
    let (mut gx, mut gy) = (ImageF32::new(23, 19), ImageF32::new(23, 19));
    gradient(&img, &mut gx, &mut gy);
    for v in 0..19isize {
        for u in 0..23isize {
            let f = |du: isize, dv: isize| at(&img, u + du, v + dv) as f64;
            let ex = (f(-2, 0) - 8.0 * f(-1, 0) + 8.0 * f(1, 0) - f(2, 0)) / 12.0;
            let ey = (f(0, -2) - 8.0 * f(0, -1) + 8.0 * f(0, 1) - f(0, 2)) / 12.0;
            assert!((gx.get(u as usize, v as usize) as f64 - ex).abs() < 1e-3);
            assert!((gy.get(u as usize, v as usize) as f64 - ey).abs() < 1e-3);
        }
    }
    let poly = |x: f64| 1e-4 * x.powi(4) - 0.01 * x.powi(3) + 0.3 * x * x + 2.0 * x;
    let dpoly = |x: f64| 4e-4 * x.powi(3) - 0.03 * x * x + 0.6 * x + 2.0;
    let img = ImageF32::from_vec(40, 8, (0..320).map(|i| poly((i % 40) as f64) as f32).collect());
    let (mut gx, mut gy) = (ImageF32::new(40, 8), ImageF32::new(40, 8));
    gradient(&img, &mut gx, &mut gy);
    for u in 2..38 {
        assert!((gx.get(u, 4) as f64 - dpoly(u as f64)).abs() < 2e-3, "u = {u}");
        assert!(gy.get(u, 4).abs() < 1e-6);
    }
}

/// The seven-tap gradient is ViSP's published `derivativeFilterX/Y` (2047 (I(u+1) − I(u−1)) +
/// 913 (I(u+2) − I(u−2)) + 112 (I(u+3) − I(u−3))) / 8418, written here from that formula, at
/// every pixel (clamp-to-edge at the borders, where ViSP computes nothing); it is exact on a
/// ramp and smoother than the five-point kernel: its response to the Nyquist-adjacent
/// frequency π·5/6 is smaller.
#[test]
fn seven_tap_gradient_is_visps_kernel() {
    let img = random_image(29, 17, 6);
    let (mut gx, mut gy) = (ImageF32::new(29, 17), ImageF32::new(29, 17));
    gradient_with(Gradient::SevenTap, &img, &mut gx, &mut gy);
    for v in 0..17isize {
        for u in 0..29isize {
            let f = |du: isize, dv: isize| at(&img, u + du, v + dv) as f64;
            let ex =
                (2047.0 * (f(1, 0) - f(-1, 0)) + 913.0 * (f(2, 0) - f(-2, 0)) + 112.0 * (f(3, 0) - f(-3, 0))) / 8418.0;
            let ey =
                (2047.0 * (f(0, 1) - f(0, -1)) + 913.0 * (f(0, 2) - f(0, -2)) + 112.0 * (f(0, 3) - f(0, -3))) / 8418.0;
            assert!((gx.get(u as usize, v as usize) as f64 - ex).abs() < 1e-3, "({u},{v})");
            assert!((gy.get(u as usize, v as usize) as f64 - ey).abs() < 1e-3, "({u},{v})");
        }
    }
    let ramp =
        ImageF32::from_vec(40, 9, (0..360).map(|i| (3.5 * (i % 40) as f64 - 7.0 * (i / 40) as f64) as f32).collect());
    let (mut gx, mut gy) = (ImageF32::new(40, 9), ImageF32::new(40, 9));
    gradient_with(Gradient::SevenTap, &ramp, &mut gx, &mut gy);
    for u in 3..37 {
        assert!((gx.get(u, 4) - 3.5).abs() < 1e-4 && (gy.get(u, 4) + 7.0).abs() < 1e-4, "u = {u}");
    }
    // Amplitude response at ω: |Σ 2 c_k sin(kω)|; the derivative's own is ω.
    let response =
        |c: &[f64], w: f64| c.iter().enumerate().map(|(k, c)| 2.0 * c * ((k + 1) as f64 * w).sin()).sum::<f64>();
    let w = std::f64::consts::PI * 5.0 / 6.0;
    let r7 = response(&[2047.0 / 8418.0, 913.0 / 8418.0, 112.0 / 8418.0], w);
    let r5 = response(&[8.0 / 12.0, -1.0 / 12.0], w);
    let wave = ImageF32::from_vec(48, 8, (0..384).map(|i| (100.0 * ((i % 48) as f64 * w).sin()) as f32).collect());
    let (mut g7, mut g5, mut gy) = (ImageF32::new(48, 8), ImageF32::new(48, 8), ImageF32::new(48, 8));
    gradient_with(Gradient::SevenTap, &wave, &mut g7, &mut gy);
    gradient(&wave, &mut g5, &mut gy);
    let peak = |g: &ImageF32| (3..45).map(|u| g.get(u, 4).abs() as f64).fold(0.0, f64::max);
    assert!((peak(&g7) - 100.0 * r7.abs()).abs() < 3.0, "{} vs {}", peak(&g7), 100.0 * r7.abs());
    assert!((peak(&g5) - 100.0 * r5.abs()).abs() < 3.0, "{} vs {}", peak(&g5), 100.0 * r5.abs());
    assert!(peak(&g7) < peak(&g5), "seven-tap {} vs five-point {}", peak(&g7), peak(&g5));
}

#[test]
fn downsample_is_the_2x2_mean() {
    let img = random_image(10, 6, 8);
    let mut out = ImageF32::new(5, 3);
    downsample2(&img, &mut out);
    for j in 0..3 {
        for i in 0..5 {
            let e = (img.get(2 * i, 2 * j)
                + img.get(2 * i + 1, 2 * j)
                + img.get(2 * i, 2 * j + 1)
                + img.get(2 * i + 1, 2 * j + 1))
                / 4.0;
            assert!((out.get(i, j) - e).abs() < 1e-4);
        }
    }
}
