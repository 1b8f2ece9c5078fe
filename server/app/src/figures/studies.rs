//! Figures of studies: a domain map (success over a 2-D grid of initial offsets, iterations as
//! colour) and a sweep's success rate and median iterations against its first swept field.

use super::{FONT, FigureError, err, register_font};
use crate::config::PoseUmDeg;
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;
use std::path::Path;

/// Iterations as a colour: light yellow (few) to dark blue (many), viridis-like.
fn iteration_colour(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let stops =
        [(253.0, 231.0, 37.0), (94.0, 201.0, 98.0), (33.0, 145.0, 140.0), (59.0, 82.0, 139.0), (68.0, 1.0, 84.0)];
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The success map of a `--domain` study: one cell per initial offset on the two axes,
/// coloured by its iterations when the trial succeeded, grey with a cross when it did not.
pub fn domain_map(path: &Path, report: &Value, axes: [usize; 2], grid: usize, title: &str) -> Result<(), FigureError> {
    render!(path, (900, 820), draw_domain(report, axes, grid, title))
}

fn draw_domain<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    report: &Value,
    axes: [usize; 2],
    grid: usize,
    title: &str,
) -> Result<(), FigureError> {
    root.fill(&WHITE).map_err(err)?;
    let trials: Vec<&Value> = match report["per_trial"].as_array() {
        Some(a) => a.iter().collect(),
        None => vec![report],
    };
    let (ax, ay) = (PoseUmDeg::FIELDS[axes[0]], PoseUmDeg::FIELDS[axes[1]]);
    let at = |t: &Value, a: &str| t["initial"][a].as_f64().unwrap_or(0.0);
    let span = |a: &str| {
        let v: Vec<f64> = trials.iter().map(|t| at(t, a)).collect();
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)));
        let cell = if grid > 1 { (hi - lo) / (grid - 1) as f64 } else { 1.0 };
        (lo - cell / 2.0, hi + cell / 2.0, cell.max(1e-12))
    };
    let (x0, x1, cx) = span(ax);
    let (y0, y1, cy) = span(ay);
    let max_its = trials.iter().filter_map(|t| t["iterations"].as_f64()).fold(1.0, f64::max);
    let ok = trials.iter().filter(|t| t["success"] == true).count();
    let (plot, legend) = root.split_horizontally(760);
    let caption = format!("{title}: {ok}/{} succeeded", trials.len());
    let mut chart = ChartBuilder::on(&plot)
        .caption(caption, (FONT, 18))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(format!("initial {ax}"))
        .y_desc(format!("initial {ay}"))
        .label_style((FONT, 13))
        .draw()
        .map_err(err)?;
    for t in &trials {
        let (x, y) = (at(t, ax), at(t, ay));
        let rect = [(x - cx / 2.0, y - cy / 2.0), (x + cx / 2.0, y + cy / 2.0)];
        if t["success"] == true {
            let its = t["iterations"].as_f64().unwrap_or(0.0);
            chart
                .draw_series(std::iter::once(Rectangle::new(rect, iteration_colour(its / max_its).filled())))
                .map_err(err)?;
        } else {
            chart.draw_series(std::iter::once(Rectangle::new(rect, RGBColor(200, 200, 200).filled()))).map_err(err)?;
            let d = [(x - cx / 3.0, y - cy / 3.0), (x + cx / 3.0, y + cy / 3.0)];
            let e = [(x - cx / 3.0, y + cy / 3.0), (x + cx / 3.0, y - cy / 3.0)];
            chart
                .draw_series([PathElement::new(d.to_vec(), BLACK), PathElement::new(e.to_vec(), BLACK)])
                .map_err(err)?;
        }
    }
    // The colour scale: iterations of the trials that succeeded; grey with a cross failed.
    let bar = legend.margin(60, 60, 10, 30);
    let (w, h) = bar.dim_in_pixel();
    for i in 0..h.saturating_sub(120) {
        let t = 1.0 - i as f64 / (h.saturating_sub(120)).max(1) as f64;
        bar.draw(&Rectangle::new([(0, i as i32 + 20), (w as i32 / 3, i as i32 + 21)], iteration_colour(t).filled()))
            .map_err(err)?;
    }
    let style = (FONT, 13).into_font().color(&BLACK);
    bar.draw_text(&format!("{max_its:.0} its"), &style, (0, 2)).map_err(err)?;
    bar.draw_text("0", &style, (0, h as i32 - 96)).map_err(err)?;
    bar.draw(&Rectangle::new([(0, h as i32 - 70), (w as i32 / 3, h as i32 - 50)], RGBColor(200, 200, 200).filled()))
        .map_err(err)?;
    bar.draw_text("failed", &style, (0, h as i32 - 44)).map_err(err)?;
    Ok(())
}

/// Success rate and median iterations against the first swept field (numeric values), one
/// line per combination of the other fields.
pub fn sweep_plot(
    path: &Path,
    sets: &[(String, Vec<toml::Value>)],
    results: &[crate::study::SweepResult],
) -> Result<(), FigureError> {
    render!(path, (1200, 520), draw_sweep(sets, results))
}

const LINE_COLOURS: [RGBColor; 6] = [
    RGBColor(0x00, 0x72, 0xb2),
    RGBColor(0xc7, 0x50, 0x00),
    RGBColor(0x00, 0x9e, 0x73),
    RGBColor(0xcc, 0x79, 0xa7),
    RGBColor(0x6a, 0x3d, 0x9a),
    RGBColor(0x56, 0xb4, 0xe9),
];

fn draw_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    sets: &[(String, Vec<toml::Value>)],
    results: &[crate::study::SweepResult],
) -> Result<(), FigureError> {
    root.fill(&WHITE).map_err(err)?;
    let field = &sets[0].0;
    let x_of = |c: &[(String, toml::Value)]| match &c[0].1 {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        _ => None,
    };
    let numeric = results.iter().all(|(_, c, _)| x_of(c).is_some());
    // Categorical first fields (a method) are placed at 0, 1, 2, ... in their order.
    let x_at = |c: &[(String, toml::Value)]| {
        if numeric { x_of(c).unwrap_or(0.0) } else { sets[0].1.iter().position(|v| *v == c[0].1).unwrap_or(0) as f64 }
    };
    // One line per combination of the other fields: (x, success rate, median iterations).
    type Line = (String, Vec<(f64, f64, f64)>);
    let mut groups: Vec<Line> = Vec::new();
    for (_, c, r) in results {
        let label = c[1..].iter().map(|(n, v)| format!("{n}={}", crate::study::cell(v))).collect::<Vec<_>>().join(" ");
        let row = crate::study::sweep_row(c, r);
        let rate: f64 = row[c.len()].parse().unwrap_or(f64::NAN);
        let its: f64 = row[c.len() + 1].parse().unwrap_or(f64::NAN);
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, pts)) => pts.push((x_at(c), rate, its)),
            None => groups.push((label, vec![(x_at(c), rate, its)])),
        }
    }
    let xs: Vec<f64> = groups.iter().flat_map(|(_, p)| p.iter().map(|q| q.0)).collect();
    let (lo, hi) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)));
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
    let max_its = groups.iter().flat_map(|(_, p)| p.iter().map(|q| q.2)).filter(|v| v.is_finite()).fold(1.0, f64::max);
    let panels = root.split_evenly((1, 2));
    for (k, panel) in panels.iter().enumerate() {
        let (title, top) = if k == 0 { ("success rate", 1.05) } else { ("median iterations", max_its * 1.1) };
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{title} against {field}"), (FONT, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((lo - pad)..(hi + pad), 0.0..top)
            .map_err(err)?;
        let names: Vec<String> = sets[0].1.iter().map(crate::study::cell).collect();
        chart
            .configure_mesh()
            .x_desc(field.as_str())
            .y_desc(title)
            .label_style((FONT, 12))
            .x_label_formatter(&|v| {
                if numeric {
                    crate::study::short(&v.to_string())
                } else {
                    names.get(v.round() as usize).cloned().unwrap_or_default()
                }
            })
            .draw()
            .map_err(err)?;
        for (g, (label, pts)) in groups.iter().enumerate() {
            let colour = LINE_COLOURS[g % LINE_COLOURS.len()];
            let series: Vec<(f64, f64)> =
                pts.iter().map(|p| (p.0, if k == 0 { p.1 } else { p.2 })).filter(|p| p.1.is_finite()).collect();
            let name = if label.is_empty() { "all".to_string() } else { label.clone() };
            chart
                .draw_series(LineSeries::new(series.clone(), colour.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
            chart.draw_series(series.iter().map(|p| Circle::new(*p, 3, colour.filled()))).map_err(err)?;
        }
        if groups.len() > 1 || !groups[0].0.is_empty() {
            chart
                .configure_series_labels()
                .label_font((FONT, 12))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
    }
    Ok(())
}
