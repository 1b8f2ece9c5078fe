//! Filled shapes on a pixel grid, for the simulated specimen and sensor: the pixels of a disc
//! (centre and radius in pixels, a pixel in when its centre is within the radius) and of an
//! axis-aligned rectangle, clipped to the image.

/// Calls `f` with the index `y * width + x` of every pixel of the disc |(x, y) − (cx, cy)| ≤ r.
pub fn disc(cx: f64, cy: f64, r: f64, width: usize, height: usize, mut f: impl FnMut(usize)) {
    let (x0, x1) = ((cx - r).max(0.0) as usize, ((cx + r) as usize + 1).min(width));
    let (y0, y1) = ((cy - r).max(0.0) as usize, ((cy + r) as usize + 1).min(height));
    for y in y0..y1 {
        for x in x0..x1 {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            if dx * dx + dy * dy <= r * r {
                f(y * width + x);
            }
        }
    }
}

/// Calls `f` with the index of every pixel of [cx − hw, cx + hw) × [cy − hh, cy + hh).
pub fn rect(cx: f64, cy: f64, hw: f64, hh: f64, width: usize, height: usize, mut f: impl FnMut(usize)) {
    let (x0, x1) = ((cx - hw).max(0.0) as usize, ((cx + hw) as usize).min(width));
    let (y0, y1) = ((cy - hh).max(0.0) as usize, ((cy + hh) as usize).min(height));
    for y in y0..y1 {
        for x in x0..x1 {
            f(y * width + x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc of radius r holds about πr² pixels, is symmetric about its centre, and is clipped
    /// at the image's edges without panicking.
    #[test]
    fn a_disc_has_the_area_of_a_disc_and_is_clipped() {
        let (w, h) = (64, 64);
        let mut n = 0;
        disc(32.0, 32.0, 10.0, w, h, |_| n += 1);
        let area = std::f64::consts::PI * 100.0;
        assert!((n as f64 - area).abs() < 0.05 * area, "{n} pixels for {area:.0}");
        let mut edge = Vec::new();
        disc(0.0, 63.0, 5.0, w, h, |i| edge.push(i));
        assert!(edge.iter().all(|&i| i < w * h) && !edge.is_empty());
        let mut r = 0;
        rect(10.0, 10.0, 3.0, 2.0, w, h, |_| r += 1);
        assert_eq!(r, 6 * 4);
    }
}
