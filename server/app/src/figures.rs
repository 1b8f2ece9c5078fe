//! The seed's figures, drawn from a scenario's telemetry (`photoservo scenario --plot`,
//! `--frames DIR --at`).
//!
//! - [`plot`]: the panels of the seed's Fig. 4/5/8 in one SVG or PNG (by the file's
//!   extension): (a) the stage's joint velocities, translations in µm/s and rotations in °/s;
//!   (b) |pose error| per axis, µm and °, log scale, with each axis' precision bound dashed in
//!   its colour; (c) the image error RMS per pixel, grey levels, log scale; (d) the object's
//!   trajectory in the camera frame, mm (the simulator's true geometry, which the servo does
//!   not see). Every trial is overlaid (thin lines when there are several).
//! - [`domain_map`], [`sweep_plot`] (in `studies`): a domain study's success map, a sweep's
//!   success rate and iterations against a swept field.
//! - [`error_image_png`]: an error image I − I* colour-mapped for the seed's Fig. 7: blue
//!   negative, white zero, red positive, saturating at ±[`ERROR_IMAGE_RANGE`] grey levels.
//!
//! Drawn with `plotters`; text is rendered by `ab_glyph` from the embedded DejaVu Sans Mono
//! (`server/app/assets`, its licence beside it), so that no system font library is needed and
//! the same data draw the same bytes on every machine.

use crate::scenario::TrialResult;
use photoservo_core::ImageF32;
use photoservo_core::servo::Geometry;
use plotters::coord::Shift;
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("cannot draw the figure: {0}")]
    Draw(String),
    #[error("{0}: a figure is .svg or .png")]
    Format(String),
    #[error("cannot write {path}: {source}")]
    Write { path: String, source: std::io::Error },
    #[error("cannot encode {path}: {source}")]
    Encode { path: String, source: image::ImageError },
}

/// Grey levels at which the error image's colours saturate.
pub const ERROR_IMAGE_RANGE: f32 = 64.0;

/// Figure size, pixels (also the SVG's user units).
const SIZE: (u32, u32) = (1500, 900);
const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");

/// One colour per axis, the same in every panel (x, y, z, rx, ry, rz).
const AXIS_COLOURS: [RGBColor; 6] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
];
const AXIS_NAMES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid TrueType; a failure would leave text undrawn, not crash.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// What a figure shows besides the trials.
pub struct FigureInfo<'a> {
    pub title: &'a str,
    /// Nominal control period Δt, seconds: velocities are steps / Δt.
    pub period_s: f64,
    /// The true geometry, for the object's trajectory in the camera frame.
    pub truth: &'a Geometry,
}

/// Draws `$draw(&root, $args...)` (generic over the backend) to `$path`, SVG or PNG by its
/// extension, `$size` pixels.
macro_rules! render {
    ($path:expr, $size:expr, $draw:ident ( $($arg:expr),* )) => {{
        let path: &Path = $path;
        let size: (u32, u32) = $size;
        register_font();
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let shown = path.display().to_string();
        match ext.as_str() {
            "svg" => {
                let mut text = String::new();
                {
                    let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                    $draw(&root, $($arg),*)?;
                    root.present().map_err(|e| FigureError::Draw(e.to_string()))?;
                }
                std::fs::write(path, text).map_err(|source| FigureError::Write { path: shown, source })
            }
            "png" => {
                let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
                {
                    let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
                    $draw(&root, $($arg),*)?;
                    root.present().map_err(|e| FigureError::Draw(e.to_string()))?;
                }
                let img = image::RgbImage::from_raw(size.0, size.1, rgb).expect("buffer of the figure's size");
                img.save_with_format(path, image::ImageFormat::Png)
                    .map_err(|source| FigureError::Encode { path: shown, source })
            }
            _ => Err(FigureError::Format(shown)),
        }
    }};
}

mod studies;
pub use studies::{domain_map, sweep_plot};

/// Draws the panels to `path`, SVG or PNG by its extension.
pub fn plot(path: &Path, trials: &[TrialResult], info: &FigureInfo) -> Result<(), FigureError> {
    render!(path, SIZE, draw(trials, info))
}

fn err<E: std::fmt::Display>(e: E) -> FigureError {
    FigureError::Draw(e.to_string())
}

/// Smallest and largest of `v` (finite values only), widened when equal.
fn span(v: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite() && (!log || *x > 0.0)) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return if log { (1e-6, 1.0) } else { (-1.0, 1.0) };
    }
    if log {
        (lo / 2.0, hi * 2.0)
    } else if hi - lo < 1e-12 {
        (lo - 1.0, hi + 1.0)
    } else {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

/// The per-iteration values of one panel: for each trial, for each of the axes, (iteration, value).
type Lines = Vec<Vec<Vec<(f64, f64)>>>;

fn lines(
    trials: &[TrialResult],
    axes: std::ops::Range<usize>,
    f: impl Fn(&crate::servo_loop::Iteration, usize) -> f64,
) -> Lines {
    trials
        .iter()
        .map(|t| axes.clone().map(|a| t.telemetry.iter().map(|it| (it.iteration as f64, f(it, a))).collect()).collect())
        .collect()
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    trials: &[TrialResult],
    info: &FigureInfo,
) -> Result<(), FigureError> {
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(info.title, (FONT, 22)).map_err(err)?;
    let panels = root.split_evenly((2, 3));
    let n = trials.iter().map(|t| t.telemetry.len()).max().unwrap_or(0).max(1) as f64;
    let thin = trials.len() > 1;
    let dt = info.period_s;
    // (a) joint velocities: the commanded step over Δt.
    let v_t = lines(trials, 0..3, |it, a| it.report.step[a] / dt * 1e6);
    let v_r = lines(trials, 3..6, |it, a| (it.report.step[a] / dt).to_degrees());
    linear_panel(&panels[0], "(a) joint velocities, translation", "µm/s", n, &v_t, 0, thin)?;
    linear_panel(&panels[3], "(a) joint velocities, rotation", "°/s", n, &v_r, 3, thin)?;
    // (b) |pose error| with the precision bound dashed.
    let e_t = lines(trials, 0..3, |it, a| it.pose_error.to_array()[a].abs() * 1e6);
    let e_r = lines(trials, 3..6, |it, a| it.pose_error.to_array()[a].abs().to_degrees());
    let b_t = lines(trials, 0..3, |it, a| it.bound[a] * 1e6);
    let b_r = lines(trials, 3..6, |it, a| it.bound[a].to_degrees());
    log_panel(&panels[1], "(b) |pose error|, translation (bound dashed)", "µm", n, &e_t, Some(&b_t), 0, thin)?;
    log_panel(&panels[4], "(b) |pose error|, rotation (bound dashed)", "°", n, &e_r, Some(&b_r), 3, thin)?;
    // (c) image error per pixel.
    let rms: Lines = trials
        .iter()
        .map(|t| vec![t.telemetry.iter().map(|it| (it.iteration as f64, it.report.rms)).collect()])
        .collect();
    log_panel(&panels[2], "(c) image error RMS per pixel", "grey levels", n, &rms, None, usize::MAX, thin)?;
    // (d) the object's trajectory in the camera frame.
    trajectory_panel(&panels[5], trials, info.truth, thin)?;
    Ok(())
}

fn colour(first_axis: usize, k: usize) -> RGBColor {
    if first_axis == usize::MAX { BLACK } else { AXIS_COLOURS[first_axis + k] }
}

fn label(first_axis: usize, k: usize) -> &'static str {
    if first_axis == usize::MAX { "RMS" } else { AXIS_NAMES[first_axis + k] }
}

fn linear_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    unit: &str,
    n: f64,
    data: &Lines,
    first_axis: usize,
    thin: bool,
) -> Result<(), FigureError> {
    let (lo, hi) = span(data.iter().flatten().flatten().map(|p| p.1), false);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 15))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..n, lo..hi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc(unit)
        .label_style((FONT, 12))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(err)?;
    axis_lines(&mut chart, data, first_axis, thin, |v| v)?;
    legend(&mut chart)
}

/// Every trial's line per axis, in the axis' colour, the first trial's labelled; `y` maps each
/// value before drawing.
fn axis_lines<'a, DB: DrawingBackend + 'a, Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    data: &Lines,
    first_axis: usize,
    thin: bool,
    y: impl Fn(f64) -> f64,
) -> Result<(), FigureError> {
    let width = if thin { 1 } else { 2 };
    for (trial, axes) in data.iter().enumerate() {
        for (k, pts) in axes.iter().enumerate() {
            let c = colour(first_axis, k);
            let line = LineSeries::new(pts.iter().map(|&(i, v)| (i, y(v))), c.stroke_width(width));
            let s = chart.draw_series(line).map_err(err)?;
            if trial == 0 {
                s.label(label(first_axis, k))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
            }
        }
    }
    Ok(())
}

fn legend<'a, DB: DrawingBackend + 'a, Y: Ranged<ValueType = f64>>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
) -> Result<(), FigureError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 12))
        .draw()
        .map_err(err)
}

#[allow(clippy::too_many_arguments)]
fn log_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    unit: &str,
    n: f64,
    data: &Lines,
    bound: Option<&Lines>,
    first_axis: usize,
    thin: bool,
) -> Result<(), FigureError> {
    let all = data.iter().chain(bound.into_iter().flatten()).flatten().flatten().map(|p| p.1);
    let (lo, hi) = span(all, true);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 15))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..n, (lo..hi).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc(unit)
        .label_style((FONT, 12))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(err)?;
    // Zero (an axis exactly at the goal) has no logarithm: drawn at the panel's floor.
    let floor = |pts: &Vec<(f64, f64)>| pts.iter().map(|&(i, v)| (i, v.max(lo))).collect::<Vec<_>>();
    axis_lines(&mut chart, data, first_axis, thin, |v| v.max(lo))?;
    if let Some(b) = bound {
        // One trial's bound per axis is enough: it depends on the frames, not the trial.
        if let Some(axes) = b.first() {
            for (k, pts) in axes.iter().enumerate() {
                let c = colour(first_axis, k);
                chart.draw_series(DashedLineSeries::new(floor(pts), 8, 6, c.stroke_width(1))).map_err(err)?;
            }
        }
    }
    legend(&mut chart)
}

fn trajectory_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    trials: &[TrialResult],
    truth: &Geometry,
    thin: bool,
) -> Result<(), FigureError> {
    // The specimen origin in the camera frame, mm, at each iteration's stage pose.
    let paths: Vec<Vec<(f64, f64, f64)>> = trials
        .iter()
        .map(|t| {
            t.telemetry
                .iter()
                .map(|it| {
                    let p = truth.camera_from_specimen(&it.pose).translation.vector * 1e3;
                    (p.x, p.y, p.z)
                })
                .collect()
        })
        .collect();
    let (x0, x1) = span(paths.iter().flatten().map(|p| p.0), false);
    let (y0, y1) = span(paths.iter().flatten().map(|p| p.1), false);
    let (z0, z1) = span(paths.iter().flatten().map(|p| p.2), false);
    let mut chart = ChartBuilder::on(area)
        .caption("(d) object trajectory in the camera frame, mm", (FONT, 15))
        .margin(10)
        .build_cartesian_3d(x0..x1, z0..z1, y0..y1)
        .map_err(err)?;
    chart.with_projection(|mut p| {
        p.pitch = 0.45;
        p.yaw = 0.6;
        p.scale = 0.8;
        p.into_matrix()
    });
    chart
        .configure_axes()
        .label_style((FONT, 11))
        .max_light_lines(3)
        .x_labels(4)
        .y_labels(5)
        .z_labels(4)
        .x_formatter(&|v| format!("x {v:.2}"))
        .y_formatter(&|v| format!("z {v:.2}"))
        .z_formatter(&|v| format!("y {v:.2}"))
        .draw()
        .map_err(err)?;
    let width = if thin { 1 } else { 2 };
    for path in &paths {
        chart
            .draw_series(LineSeries::new(path.iter().map(|&(x, y, z)| (x, z, y)), BLUE.stroke_width(width)))
            .map_err(err)?;
        if let (Some(&a), Some(&b)) = (path.first(), path.last()) {
            chart.draw_series(std::iter::once(Circle::new((a.0, a.2, a.1), 4, GREEN.filled()))).map_err(err)?;
            chart.draw_series(std::iter::once(Cross::new((b.0, b.2, b.1), 5, RED.stroke_width(2)))).map_err(err)?;
        }
    }
    Ok(())
}

/// The error image `error` = I − I*, colour-mapped (blue −, white 0, red +, saturating at
/// ±[`ERROR_IMAGE_RANGE`]), as PNG bytes.
pub fn error_image_png(error: &ImageF32) -> Result<Vec<u8>, image::ImageError> {
    let mut out = image::RgbImage::new(error.width as u32, error.height as u32);
    for (i, p) in out.pixels_mut().enumerate() {
        let e = (error.data[i] / ERROR_IMAGE_RANGE).clamp(-1.0, 1.0);
        let fade = (255.0 * (1.0 - e.abs())).round() as u8;
        *p = if e >= 0.0 { image::Rgb([255, fade, fade]) } else { image::Rgb([fade, fade, 255]) };
    }
    let mut bytes = Vec::new();
    out.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The colour map's fixed points: zero is white, ±range and beyond saturate to pure red and
    /// blue, half the range is half-faded, and the sign is not mirrored.
    #[test]
    fn error_colours() {
        let error = ImageF32::from_vec(5, 1, vec![0.0, 64.0, -64.0, 32.0, 300.0]);
        let png = error_image_png(&error).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        let px: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert_eq!(px, vec![[255, 255, 255], [255, 0, 0], [0, 0, 255], [255, 128, 128], [255, 0, 0]]);
    }
}
