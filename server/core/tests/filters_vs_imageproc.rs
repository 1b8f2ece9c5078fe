//! Our filters against `imageproc`'s, an implementation we did not write: the median (eq. 17)
//! must agree exactly on 8-bit images (both replicate the border pixels), the Gaussian with
//! imageproc's separable filter given our kernel to float rounding.

mod common;

use imageproc::image::{GrayImage, ImageBuffer, Luma};
use photoservo_core::ImageF32;
use photoservo_core::filters::{Scratch, gaussian, median};

/// A w x h image of integer grey levels: a smooth pattern and strong pixel noise, with
/// saturated specks (the outliers a median is for).
fn grey(w: usize, h: usize, seed: u64) -> ImageF32 {
    let mut r = common::Lcg(seed);
    let data = (0..w * h)
        .map(|k| {
            let (u, v) = ((k % w) as f64, (k / w) as f64);
            let x = r.next();
            let value = 128.0 + 60.0 * (u * 0.21).sin() * (v * 0.13).cos() + 60.0 * x - 30.0;
            let value = if x < 0.01 {
                255.0
            } else if x > 0.99 {
                0.0
            } else {
                value
            };
            value.round().clamp(0.0, 255.0) as f32
        })
        .collect();
    ImageF32::from_vec(w, h, data)
}

fn as_u8(img: &ImageF32) -> GrayImage {
    ImageBuffer::from_raw(img.width as u32, img.height as u32, img.data.iter().map(|&v| v as u8).collect()).unwrap()
}

/// Every window size we accept, on odd and even, square and oblong images, equals imageproc's
/// median pixel for pixel, borders included.
#[test]
fn median_equals_imageproc_on_8_bit_images() {
    for (w, h, seed) in [(37usize, 23usize, 1u64), (64, 64, 2), (17, 40, 3), (9, 9, 4)] {
        let src = grey(w, h, seed);
        let reference = as_u8(&src);
        let mut dst = ImageF32::new(w, h);
        let mut scratch = Scratch::default();
        for window in [3usize, 5, 7, 9] {
            median(&src, window, &mut dst, &mut scratch);
            let r = (window / 2) as u32;
            let theirs = imageproc::filter::median_filter(&reference, r, r);
            for (k, (ours, theirs)) in dst.data.iter().zip(theirs.as_raw()).enumerate() {
                assert_eq!(*ours, *theirs as f32, "{window}x{window} on {w}x{h}: pixel ({}, {})", k % w, k / w);
            }
        }
    }
}

/// Our Gaussian equals imageproc's separable filter with the kernel of our doc (the sampled
/// Gaussian exp(−i²/2σ²), i = −⌈3σ⌉..⌈3σ⌉, normalised to sum 1) everywhere, borders included
/// (both replicate the edge pixels): our convolution, kernel and border are checked at once.
/// (imageproc's own `gaussian_blur_f32` truncates at 2σ, so it differs by design.)
#[test]
fn gaussian_equals_imageproc_separable_filter_with_our_kernel() {
    let (w, h) = (96usize, 80usize);
    let src = grey(w, h, 9);
    let theirs_in: ImageBuffer<Luma<f32>, Vec<f32>> =
        ImageBuffer::from_raw(w as u32, h as u32, src.data.clone()).unwrap();
    let mut dst = ImageF32::new(w, h);
    let mut scratch = Scratch::default();
    for sigma in [0.5f64, 0.8, 1.5, 3.0, 10.0] {
        gaussian(&src, sigma, &mut dst, &mut scratch);
        let r = (3.0 * sigma).ceil() as i64;
        let raw: Vec<f64> = (-r..=r).map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp()).collect();
        let sum: f64 = raw.iter().sum();
        let kernel: Vec<f32> = raw.iter().map(|k| (k / sum) as f32).collect();
        let theirs = imageproc::filter::separable_filter_equal(&theirs_in, &kernel);
        for (k, (ours, theirs)) in dst.data.iter().zip(theirs.as_raw()).enumerate() {
            assert!((ours - theirs).abs() < 2e-3, "σ = {sigma}: pixel ({}, {}): {ours} vs {theirs}", k % w, k / w);
        }
    }
}
