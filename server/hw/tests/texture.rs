//! The procedural specimen is a function of the physical position, not of the texel count: one
//! ulp of `texel_m` (10e-6 written, or 10 µm converted) resamples the same specimen, and so
//! does half the pitch (its every other texel is the coarse texture's texel at the same point,
//! up to the rasterised edges of the pads and pits).

use photoservo_hw::texture::procedural;

fn differing(a: &[f32], b: &[f32]) -> usize {
    a.iter().zip(b).filter(|(x, y)| (**x - **y).abs() > 0.5).count()
}

#[test]
fn one_ulp_of_the_pitch_is_the_same_specimen() {
    let t: f64 = 10e-6;
    let (up, down) = (f64::from_bits(t.to_bits() + 1), f64::from_bits(t.to_bits() - 1));
    for (w, h) in [(15e-3, 11e-3), (12e-3, 12e-3), (10e-3, 10e-3)] {
        let a = procedural(1, w, h, t);
        for other in [up, down, 10.0 * 1e-6] {
            let b = procedural(1, w, h, other);
            assert_eq!((a.image.width, a.image.height), (b.image.width, b.image.height));
            let n = differing(&a.image.data, &b.image.data);
            assert!(n * 1000 < a.image.data.len(), "{w} x {h} m at {other:e}: {n} texels differ");
        }
    }
}

#[test]
fn half_the_pitch_samples_the_same_specimen() {
    let coarse = procedural(4, 6e-3, 4e-3, 10e-6);
    let fine = procedural(4, 6e-3, 4e-3, 5e-6);
    let (w, h) = (coarse.image.width, coarse.image.height);
    let (mut sab, mut saa, mut sbb, mut sa, mut sb) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut n = 0.0;
    for j in 0..h {
        for i in 0..w {
            let a = coarse.image.get(i, j) as f64;
            let b = fine.image.get(2 * i, 2 * j) as f64;
            sab += a * b;
            saa += a * a;
            sbb += b * b;
            sa += a;
            sb += b;
            n += 1.0;
        }
    }
    let cov = sab / n - sa / n * sb / n;
    let r = cov / ((saa / n - (sa / n).powi(2)).sqrt() * (sbb / n - (sb / n).powi(2)).sqrt());
    assert!(r > 0.97, "correlation {r}");
}
