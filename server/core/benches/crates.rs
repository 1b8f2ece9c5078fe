//! Our hand-written parts against the well-kept crates that could replace them (issue 19), on
//! the same inputs, single-threaded: the 2-D FFT (rustfft, which the global step now uses) at
//! 256² and 512², and the median and Gaussian filters against `imageproc` at 512² and 2048².
//! The figures and what was decided from them are in the README's dependency section.
//! Run: `cargo bench -p photoservo-core --bench crates`.

use criterion::{Criterion, criterion_group, criterion_main};
use imageproc::image::{GrayImage, ImageBuffer, Luma};
use photoservo_core::ImageF32;
use photoservo_core::filters::{Scratch, gaussian, median};
use photoservo_core::global::{C, Fft2};
use std::hint::black_box;

/// A textured n x n image of integer grey levels (so that the u8 and f32 filters see the same
/// values).
fn grey(n: usize) -> ImageF32 {
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let data = (0..n * n)
        .map(|k| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let (u, v) = ((k % n) as f64, (k / n) as f64);
            let smooth = 128.0 + 60.0 * (u * 0.05).sin() * (v * 0.031).cos();
            (smooth + (s % 41) as f64 - 20.0).round().clamp(0.0, 255.0) as f32
        })
        .collect();
    ImageF32::from_vec(n, n, data)
}

fn fft(c: &mut Criterion) {
    for n in [256usize, 512] {
        let mut f = Fft2::new(n);
        let src: Vec<C> = grey(n).data.iter().map(|&v| C::new(v, 0.0)).collect();
        let mut buf = src.clone();
        c.bench_function(&format!("fft2 {n}x{n} forward + inverse (rustfft)"), |b| {
            b.iter(|| {
                buf.copy_from_slice(&src);
                f.run(black_box(&mut buf), false);
                f.run(&mut buf, true);
            })
        });
    }
}

fn filters(c: &mut Criterion) {
    for n in [512usize, 2048] {
        let src = grey(n);
        let src_u8: GrayImage =
            ImageBuffer::from_raw(n as u32, n as u32, src.data.iter().map(|&v| v as u8).collect()).unwrap();
        let src_f32: ImageBuffer<Luma<f32>, Vec<f32>> =
            ImageBuffer::from_raw(n as u32, n as u32, src.data.clone()).unwrap();
        let mut dst = ImageF32::new(n, n);
        let mut scratch = Scratch::default();
        for w in [3usize, 5] {
            c.bench_function(&format!("median {w}x{w} {n}x{n} f32 (ours)"), |b| {
                b.iter(|| median(black_box(&src), w, &mut dst, &mut scratch))
            });
            let r = (w / 2) as u32;
            c.bench_function(&format!("median {w}x{w} {n}x{n} u8 (imageproc)"), |b| {
                b.iter(|| imageproc::filter::median_filter(black_box(&src_u8), r, r))
            });
        }
        for sigma in [1.0f64, 3.0] {
            c.bench_function(&format!("gaussian σ={sigma} {n}x{n} f32 (ours, radius 3σ)"), |b| {
                b.iter(|| gaussian(black_box(&src), sigma, &mut dst, &mut scratch))
            });
            c.bench_function(&format!("gaussian σ={sigma} {n}x{n} f32 (imageproc, radius 2σ)"), |b| {
                b.iter(|| imageproc::filter::gaussian_blur_f32(black_box(&src_f32), sigma as f32))
            });
            // The same kernel as ours (radius 3σ), through imageproc's separable filter.
            let r = (3.0 * sigma).ceil() as i64;
            let raw: Vec<f64> = (-r..=r).map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp()).collect();
            let sum: f64 = raw.iter().sum();
            let kernel: Vec<f32> = raw.iter().map(|k| (k / sum) as f32).collect();
            c.bench_function(&format!("gaussian σ={sigma} {n}x{n} f32 (imageproc, our radius 3σ kernel)"), |b| {
                b.iter(|| imageproc::filter::separable_filter_equal(black_box(&src_f32), &kernel))
            });
        }
    }
}

criterion_group! {
    name = crates;
    config = Criterion::default().sample_size(15).warm_up_time(std::time::Duration::from_millis(300)).measurement_time(std::time::Duration::from_secs(2));
    targets = fft, filters
}
criterion_main!(crates);
