//! Cost of one servo iteration at 512 x 512, by stage, single-threaded:
//! render, 3x3 median, gradient, normal equations (interaction matrix + accumulation),
//! the 6x6 pose-space products, the solve, and whole steps with the matrix at the desired image
//! and at the mean; one iteration on each feature (luminance, DCT, PCA, moments). Run:
//! `cargo bench -p photoservo-core --bench iteration` (`-- feature` for the features alone).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix6, Vector6};
use photoservo_core::control::{self, Law};
use photoservo_core::feature::{NormalEquations, accumulate_weighted};
use photoservo_core::filters::{Roi, Scratch, gradient, median};
use photoservo_core::render::{Texture, render};
use photoservo_core::servo::{Geometry, MatrixAt, Servo, ServoParams};
use photoservo_core::{ImageF32, Pose};
use std::hint::black_box;

fn texture() -> Texture {
    // 15 mm x 11 mm at 10 µm: sums of smooth bumps, enough structure for realistic gathers.
    let (w, h) = (1500usize, 1100usize);
    let mut img = ImageF32::new(w, h);
    for j in 0..h {
        for i in 0..w {
            let (x, y) = (i as f32 * 0.05, j as f32 * 0.043);
            img.data[j * w + i] = 128.0 + 40.0 * (x.sin() * y.cos()) + 20.0 * (0.37 * x + 0.21 * y).sin();
        }
    }
    Texture { image: img, texel_x: 10e-6, texel_y: 10e-6 }
}

fn geometry() -> Geometry {
    photoservo_core::testing::bench_geometry(512, 3.0, 1.0)
}

fn params(matrix: MatrixAt) -> ServoParams {
    ServoParams {
        law: Law::LevenbergMarquardt { mu: 1e-3, adaptive: None, switch: None },
        matrix,
        lambda: 0.1,
        max_step: [1e-3, 1e-3, 2e-3, 0.03, 0.03, 0.06],
        ..ServoParams::default()
    }
}

fn bench(c: &mut Criterion) {
    let g = geometry();
    let tex = texture();
    let cam = g.camera;
    let q0 = Pose::ZERO;
    let q = Pose { x: 20e-6, y: -10e-6, rz: 0.002, ..Pose::ZERO };
    let mut des = ImageF32::new(512, 512);
    render(&cam, &g.camera_from_specimen(&q0), &tex, 60.0, &mut des);
    let mut cur = ImageF32::new(512, 512);
    let mut filt = ImageF32::new(512, 512);
    let (mut gx, mut gy) = (ImageF32::new(512, 512), ImageF32::new(512, 512));
    let mut scratch = Scratch::default();
    let roi = Roi::inset(512, 512, 8);
    let depth = cam.depth_field(&g.camera_from_specimen(&q0));

    c.bench_function("render 512x512", |b| {
        b.iter(|| render(&cam, &g.camera_from_specimen(black_box(&q)), &tex, 60.0, &mut cur))
    });
    let small = Texture {
        image: ImageF32::from_vec(375, 275, (0..375 * 275).map(|i| (i % 251) as f32).collect()),
        texel_x: 40e-6,
        texel_y: 40e-6,
    };
    c.bench_function("render 512x512, 400 kB texture (cache-resident)", |b| {
        b.iter(|| render(&cam, &g.camera_from_specimen(black_box(&q)), &small, 60.0, &mut cur))
    });
    c.bench_function("median 3x3", |b| b.iter(|| median(black_box(&cur), 3, &mut filt, &mut scratch)));
    c.bench_function("gradient (5-point)", |b| b.iter(|| gradient(black_box(&filt), &mut gx, &mut gy)));
    let mut ne = NormalEquations::default();
    c.bench_function("interaction matrix + normal equations", |b| {
        b.iter(|| accumulate_weighted(&cam, &depth, &roi, &gx, &gy, black_box(&filt), &des, None, &mut ne))
    });
    let m = g.eye.camera_twist_from_pose_rate(&q);
    let hl = ne.h;
    c.bench_function("J^T J = M^T H_L M", |b| {
        b.iter(|| {
            let m = g.eye.camera_twist_from_pose_rate(black_box(&q));
            m.transpose() * black_box(hl) * m
        })
    });
    let h: Matrix6<f64> = m.transpose() * hl * m;
    let jte: Vector6<f64> = -(m.transpose() * ne.g);
    c.bench_function("solve (eq. 15)", |b| b.iter(|| control::step(black_box(&h), black_box(&jte), 1e-3, 0.1)));

    for (name, matrix) in [("desired", MatrixAt::Desired), ("mean", MatrixAt::Mean), ("current", MatrixAt::Current)] {
        let mut servo = Servo::new(params(matrix), g, &des, q0);
        c.bench_function(&format!("step, matrix at {name}"), |b| b.iter(|| servo.step(black_box(&filt), &q)));
        c.bench_function(&format!("render + median 3x3 + step, matrix at {name}"), |b| {
            b.iter(|| {
                render(&cam, &g.camera_from_specimen(black_box(&q)), &tex, 60.0, &mut cur);
                median(&cur, 3, &mut filt, &mut scratch);
                servo.step(&filt, &q)
            })
        });
    }
}

/// The default method at full resolution near the goal: mean matrix, Gauss-Newton, photometric
/// model and robust weights on (what each fine iteration of a default run costs).
fn bench_default(c: &mut Criterion) {
    let g = geometry();
    let tex = texture();
    let cam = g.camera;
    let q = Pose { x: 2e-6, y: -1e-6, rz: 0.0002, ..Pose::ZERO };
    let mut des = ImageF32::new(512, 512);
    render(&cam, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    let mut cur = ImageF32::new(512, 512);
    let params =
        ServoParams { law: Law::GaussNewton, lambda: 1.0, photometric: true, robust: true, ..params(MatrixAt::Mean) };
    let mut servo = Servo::new(params, g, &des, Pose::ZERO);
    c.bench_function("render + step, default method (mean, photometric, robust)", |b| {
        b.iter(|| {
            render(&cam, &g.camera_from_specimen(black_box(&q)), &tex, 60.0, &mut cur);
            servo.step(&cur, &q)
        })
    });
}

/// The default method's fine iteration (no render: the camera gives the image) at the sizes
/// real cameras give, and the Fourier-Mellin global step at 512².
fn bench_sizes(c: &mut Criterion) {
    let tex = texture();
    for size in [512usize, 1024, 2048] {
        // The same field of view at every size: the pixel pitch scales with the size.
        let mut g = photoservo_core::testing::bench_geometry(size, 3.0, 1.0);
        let k = size as f64 / 512.0;
        g.camera.intrinsics.px *= k;
        g.camera.intrinsics.py *= k;
        let cam = g.camera;
        let q = Pose { x: 2e-6, y: -1e-6, rz: 0.0002, ..Pose::ZERO };
        let mut des = ImageF32::new(size, size);
        render(&cam, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
        let mut cur = ImageF32::new(size, size);
        render(&cam, &g.camera_from_specimen(&q), &tex, 60.0, &mut cur);
        let params = ServoParams {
            law: Law::GaussNewton,
            lambda: 1.0,
            photometric: true,
            robust: true,
            ..params(MatrixAt::Mean)
        };
        let mut servo = Servo::new(params, g, &des, Pose::ZERO);
        c.bench_function(&format!("default fine iteration {size}x{size}"), |b| {
            b.iter(|| servo.step(black_box(&cur), &q))
        });
    }
    let g = geometry();
    let mut des = ImageF32::new(512, 512);
    render(&g.camera, &g.camera_from_specimen(&Pose::ZERO), &tex, 60.0, &mut des);
    let q = Pose { x: 150e-6, y: -80e-6, rz: 0.05, ..Pose::ZERO };
    let mut cur = ImageF32::new(512, 512);
    render(&g.camera, &g.camera_from_specimen(&q), &tex, 60.0, &mut cur);
    let params = ServoParams { global_steps: 1_000_000, pyramid_levels: 4, ..params(MatrixAt::Mean) };
    let mut servo = Servo::new(params, g, &des, Pose::ZERO);
    c.bench_function("Fourier-Mellin global step 512x512", |b| b.iter(|| servo.step(black_box(&cur), &q)));
}

/// One iteration on each feature at 512², no render (the camera gives the image), the matrix at
/// the current image (ViSP's choice for its mappings): luminance, DCT (32), PCA (32 components
/// learned from 100 renders around the desired pose), photometric moments.
fn bench_features(c: &mut Criterion) {
    use photoservo_core::mapping::{Mapping, Pca};
    use photoservo_core::servo::Feature;
    let g = geometry();
    let tex = texture();
    let cam = g.camera;
    let render_at = |q: &Pose| {
        let mut im = ImageF32::new(512, 512);
        render(&cam, &g.camera_from_specimen(q), &tex, 60.0, &mut im);
        im
    };
    let des = render_at(&Pose::ZERO);
    let q = Pose { x: 2e-6, y: -1e-6, rz: 0.0002, ..Pose::ZERO };
    let cur = render_at(&q);
    let base = ServoParams { law: Law::GaussNewton, lambda: 1.0, ..params(MatrixAt::Current) };
    let roi = Servo::roi_for(&base, 512, 512);
    let training: Vec<Vec<f32>> = (0..100)
        .map(|i| {
            let t = i as f64 / 100.0 * std::f64::consts::TAU;
            let im =
                render_at(&Pose { x: 30e-6 * t.cos(), y: 30e-6 * t.sin(), rz: 0.01 * (3.0 * t).sin(), ..Pose::ZERO });
            (roi.y0..roi.y1).flat_map(|v| im.data[v * 512 + roi.x0..v * 512 + roi.x1].to_vec()).collect()
        })
        .collect();
    let pca = Mapping::Pca(Pca::learn(&training, 32).expect("a basis"));
    // A mixture at one extension (a schedule of one level): its first, 24 px, and its last, 1 px.
    let pgm = |lambda: f64| Feature::Pgm { lambda_px: Some(lambda), lambda_min_px: lambda, levels: 1, switch_after: 0 };
    let cases: [(&str, Feature, Option<Mapping>); 9] = [
        ("luminance", Feature::Luminance, None),
        ("dct 32", Feature::Dct { size: 32 }, None),
        ("tchebichef 32", Feature::Tchebichef { size: 32 }, None),
        ("krawtchouk 32", Feature::Krawtchouk { size: 32, p: 0.5 }, None),
        ("hahn 32", Feature::Hahn { size: 32, alpha: 4.0, beta: 4.0 }, None),
        ("pca 32", Feature::Pca { size: 32 }, Some(pca)),
        ("moments", Feature::Moments, None),
        ("pgm 24 px", pgm(24.0), None),
        ("pgm 1 px", pgm(1.0), None),
    ];
    for (name, feature, mapping) in cases {
        let params = ServoParams { feature, ..base };
        let mut servo = match mapping {
            Some(m) => Servo::new_mapped(params, g, &des, Pose::ZERO, m),
            None => Servo::new(params, g, &des, Pose::ZERO),
        };
        c.bench_function(&format!("feature {name}, current matrix, 512x512"), |b| {
            b.iter(|| servo.step(black_box(&cur), &q))
        });
    }
}

criterion_group! {
    name = features;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(3));
    targets = bench_features
}

criterion_group! {
    name = sizes;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(3));
    targets = bench_sizes
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench, bench_default
}
criterion_main!(benches, sizes, features);
