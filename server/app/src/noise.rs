//! The noise map of the seed's Fig. 6, shared by the server (`POST /api/noise-map`) and the
//! command line (`photoservo noise-map`): n frames at rest, the per-pixel standard deviation
//! σ(u, v) = sqrt(Σ(I − Ī)² / (n − 1)) drawn darker where it is larger (the seed's convention),
//! its summary, and the σ the precision bound assumes (the rms σ with the 8-bit quantisation's
//! 1/12, since frames at rest are quantised too). The command line adds the seed's Fig. 6(c):
//! each frame's image error per pixel against the mean image Ī, RMS over the pixels, without
//! processing and after the median filter of eq. 17 (the seed: "about 1 instead of 3").

use photoservo_core::filters::{Scratch, median};
use photoservo_core::{ImageF32, ImageU8};
use photoservo_hw::{Camera, CameraError};

/// Sums of the frames and of their squares, per pixel.
pub struct Accumulator {
    sum: Vec<f64>,
    sum2: Vec<f64>,
    n: u32,
}

/// The noise map's summary, grey levels.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub frames: u32,
    pub mean_sigma: f64,
    pub median_sigma: f64,
    pub max_sigma: f64,
    pub sigma_for_bound: f64,
}

impl Accumulator {
    pub fn new(width: usize, height: usize) -> Self {
        Accumulator { sum: vec![0.0; width * height], sum2: vec![0.0; width * height], n: 0 }
    }

    pub fn add(&mut self, frame: &ImageU8) {
        for ((s, s2), &v) in self.sum.iter_mut().zip(self.sum2.iter_mut()).zip(&frame.data) {
            let v = v as f64;
            *s += v;
            *s2 += v * v;
        }
        self.n += 1;
    }

    /// σ per pixel (n − 1 in the denominator).
    pub fn sigma(&self) -> Vec<f64> {
        let n = self.n as f64;
        self.sum
            .iter()
            .zip(&self.sum2)
            .map(|(&s, &s2)| ((s2 - s * s / n) / (n - 1.0).max(1.0)).max(0.0).sqrt())
            .collect()
    }

    /// The mean image Ī.
    pub fn mean(&self, width: usize, height: usize) -> ImageF32 {
        let n = self.n.max(1) as f64;
        ImageF32::from_vec(width, height, self.sum.iter().map(|&s| (s / n) as f32).collect())
    }
}

/// The summary of a σ map.
pub fn summarise(sigma: &[f64], frames: u32) -> Summary {
    let mean_var = sigma.iter().map(|v| v * v).sum::<f64>() / sigma.len().max(1) as f64;
    let mut sorted = sigma.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median_sigma = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    Summary {
        frames,
        mean_sigma: mean_var.sqrt(),
        median_sigma,
        max_sigma: sorted.last().copied().unwrap_or(0.0),
        sigma_for_bound: bound_sigma(mean_var),
    }
}

/// The per-frame σ the precision bound takes (`photoservo_core::precision`: σ² = σ_s² + q², the
/// sensor's noise and the 8-bit rounding's q² = 1/12) from the measured mean variance m of
/// 8-bit frames at rest. Once the noise dithers the rounding (σ_s ≳ 0.3) m already holds q²
/// (Sheppard: the variance of rounded noise is σ_s² + 1/12), and identical noiseless frames
/// hold none of it: σ² = m + q² e^(−m/0.05), which follows a Monte Carlo of rounded Gaussian
/// noise within 0.01 grey level² (the test below). Adding q² whatever m counted the rounding
/// twice: 12 % too large a σ at σ_s = 0.5.
pub fn bound_sigma(mean_var: f64) -> f64 {
    let q2 = photoservo_core::precision::QUANTISATION_VARIANCE;
    (mean_var + q2 * (-mean_var / 0.05).exp()).sqrt()
}

/// The map as grey levels: 255 where σ = 0, 0 at the largest σ (darker = noisier).
pub fn map_levels(sigma: &[f64]) -> Vec<u8> {
    let max = sigma.iter().copied().fold(0.0, f64::max);
    let scale = if max > 0.0 { 255.0 / max } else { 0.0 };
    sigma.iter().map(|v| (255.0 - v * scale).round().clamp(0.0, 255.0) as u8).collect()
}

/// Grabs `frames` frames into an accumulator, keeping them when `keep` (for [`errors_at_rest`]);
/// `grabbed` hears the count after each frame.
pub fn acquire(
    cam: &mut dyn Camera,
    frames: u32,
    keep: bool,
    grabbed: &mut dyn FnMut(u32),
) -> Result<(Accumulator, Vec<ImageU8>), CameraError> {
    let (w, h) = cam.size();
    let mut acc = Accumulator::new(w, h);
    let mut kept = Vec::new();
    let mut frame = ImageU8::new(w, h);
    for k in 0..frames {
        cam.grab(&mut frame)?;
        acc.add(&frame);
        grabbed(k + 1);
        if keep {
            kept.push(frame.clone());
        }
    }
    Ok((acc, kept))
}

/// The seed's Fig. 6(c): per frame, the RMS over the pixels of (I − Ī), without processing and
/// after a `window` × `window` median (eq. 17) of both I and Ī.
pub fn errors_at_rest(frames: &[ImageU8], mean: &ImageF32, window: usize) -> (Vec<f64>, Vec<f64>) {
    let (w, h) = (mean.width, mean.height);
    let mut scratch = Scratch::default();
    let mut mean_f = ImageF32::new(w, h);
    median(mean, window, &mut mean_f, &mut scratch);
    let (mut cur, mut cur_f) = (ImageF32::new(w, h), ImageF32::new(w, h));
    let (mut raw, mut filtered) = (Vec::new(), Vec::new());
    for f in frames {
        for (o, &v) in cur.data.iter_mut().zip(&f.data) {
            *o = v as f32;
        }
        median(&cur, window, &mut cur_f, &mut scratch);
        raw.push(cur.rms_difference(mean));
        filtered.push(cur_f.rms_difference(&mean_f));
    }
    (raw, filtered)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the closed form: frames alternating between two levels a and b have
    /// σ = |a − b| / 2 · sqrt(n / (n − 1)) at every pixel, and each frame's error against the
    /// mean is |a − b| / 2.
    #[test]
    fn two_level_frames_give_the_closed_form_sigma() {
        let (w, h, n) = (8, 6, 10u32);
        let frames: Vec<ImageU8> = (0..n)
            .map(|i| ImageU8 { width: w, height: h, data: vec![if i % 2 == 0 { 100 } else { 110 }; w * h] })
            .collect();
        let mut acc = Accumulator::new(w, h);
        for f in &frames {
            acc.add(f);
        }
        let sigma = acc.sigma();
        let want = 5.0 * (n as f64 / (n as f64 - 1.0)).sqrt();
        assert!(sigma.iter().all(|s| (s - want).abs() < 1e-9), "{sigma:?}");
        let s = summarise(&sigma, n);
        assert!((s.mean_sigma - want).abs() < 1e-9 && (s.max_sigma - want).abs() < 1e-9);
        assert!((s.sigma_for_bound - bound_sigma(want * want)).abs() < 1e-9);
        let (raw, filtered) = errors_at_rest(&frames, &acc.mean(w, h), 3);
        assert!(raw.iter().chain(&filtered).all(|e| (e - 5.0).abs() < 1e-4), "{raw:?} {filtered:?}");
        assert!(map_levels(&sigma).iter().all(|&v| v == 0), "the largest σ is black");
    }

    /// Against the construction: 8-bit frames of Gaussian noise σ_s about random fractional
    /// levels, through the accumulator, give the σ the bound expects, √(σ_s² + 1/12): within 2 %
    /// once the noise dithers the rounding, within 0.01 grey level² in σ² below it, and 1/12 for
    /// identical frames.
    #[test]
    fn the_noise_maps_sigma_counts_the_rounding_once() {
        let (w, h, n) = (64, 32, 40u32);
        for (k, s) in [0.0, 0.1, 0.2, 0.3, 0.5, 1.0, 2.5].into_iter().enumerate() {
            let mut rng = photoservo_hw::rng::Rng::new(11 + k as u64);
            let levels: Vec<f64> = (0..w * h).map(|_| 100.0 + rng.uniform()).collect();
            let mut acc = Accumulator::new(w, h);
            for _ in 0..n {
                let data =
                    levels.iter().map(|l| photoservo_core::image::quantize((l + s * rng.gaussian()) as f32)).collect();
                acc.add(&ImageU8 { width: w, height: h, data });
            }
            let got = summarise(&acc.sigma(), n).sigma_for_bound;
            let want2 = s * s + 1.0 / 12.0;
            if s >= 0.3 {
                assert!((got / want2.sqrt() - 1.0).abs() < 0.02, "σ_s {s}: {got} against {}", want2.sqrt());
            } else {
                assert!((got * got - want2).abs() < 0.01, "σ_s {s}: σ² {} against {want2}", got * got);
            }
        }
    }
}
