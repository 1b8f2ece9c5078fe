//! Image buffers and the mean of n frames (eq. 16).

/// A row-major image: pixel (u, v) is `data[v * width + u]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

pub type ImageF32 = Image<f32>;
pub type ImageU8 = Image<u8>;

impl<T: Copy + Default> Image<T> {
    pub fn new(width: usize, height: usize) -> Self {
        Image { width, height, data: vec![T::default(); width * height] }
    }
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Self {
        assert_eq!(data.len(), width * height, "image data does not match its size");
        Image { width, height, data }
    }
    #[inline]
    pub fn get(&self, u: usize, v: usize) -> T {
        self.data[v * self.width + u]
    }
    #[inline]
    pub fn row(&self, v: usize) -> &[T] {
        &self.data[v * self.width..(v + 1) * self.width]
    }
    pub fn same_size<U>(&self, other: &Image<U>) -> bool {
        self.width == other.width && self.height == other.height
    }
}

impl ImageF32 {
    /// Root mean square of `self - other` over the whole image.
    pub fn rms_difference(&self, other: &ImageF32) -> f64 {
        assert!(self.same_size(other));
        let s: f64 = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| {
                let d = (a - b) as f64;
                d * d
            })
            .sum();
        (s / self.data.len().max(1) as f64).sqrt()
    }

    /// 8-bit copy, rounded and clamped to 0..=255.
    pub fn to_u8_into(&self, out: &mut ImageU8) {
        assert!(self.same_size(out));
        for (o, &v) in out.data.iter_mut().zip(&self.data) {
            *o = quantize(v);
        }
    }
}

/// The mean of n frames, I = (I_1 + ... + I_n) / n (eq. 16), accumulated in place.
#[derive(Clone, Debug)]
pub struct FrameAverager {
    sum: Vec<f32>,
    count: u32,
    width: usize,
    height: usize,
}

impl FrameAverager {
    pub fn new(width: usize, height: usize) -> Self {
        FrameAverager { sum: vec![0.0; width * height], count: 0, width, height }
    }
    pub fn clear(&mut self) {
        self.sum.iter_mut().for_each(|s| *s = 0.0);
        self.count = 0;
    }
    pub fn count(&self) -> u32 {
        self.count
    }
    pub fn add(&mut self, frame: &ImageU8) {
        assert!(frame.width == self.width && frame.height == self.height, "frame size changed");
        for (s, &p) in self.sum.iter_mut().zip(&frame.data) {
            *s += p as f32;
        }
        self.count += 1;
    }
    /// Writes the mean into `out`; panics if no frame was added.
    pub fn mean_into(&self, out: &mut ImageF32) {
        assert!(self.count > 0, "mean of zero frames");
        assert!(out.width == self.width && out.height == self.height);
        let k = 1.0 / self.count as f32;
        for (o, &s) in out.data.iter_mut().zip(&self.sum) {
            *o = s * k;
        }
    }
}

/// Rounds to the nearest 8-bit level (halves up), clamping to 0..=255; NaN gives 0.
#[inline]
/// Bilinear sample of a row-major w x h buffer at (x, y), clamped at the borders.
pub fn bilinear(data: &[f32], w: usize, h: usize, x: f64, y: f64) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f64);
    let y = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let top = data[y0 * w + x0] * (1.0 - fx) + data[y0 * w + x1] * fx;
    let bottom = data[y1 * w + x0] * (1.0 - fx) + data[y1 * w + x1] * fx;
    top * (1.0 - fy) + bottom * fy
}

pub fn quantize(v: f32) -> u8 {
    // `as` saturates, so the clamp is free; adding 0.5 then truncating rounds non-negatives.
    (v + 0.5).max(0.0) as u8
}
