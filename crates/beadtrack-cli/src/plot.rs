//! SVG plots for the eval files and the HTML report: offset per image with
//! the 1, 2 and 5 mm guide lines of thesis Appendix A, the track on the
//! plate in mm, and bar charts of stage timings. Drawn with `plotters`.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plot: {e}")
}

/// Offset (mm) per image, one line per series, with dashed horizontal guides.
pub fn offsets_svg(title: &str, series: &[(&str, &[f64])], guides_mm: &[f64]) -> Result<String> {
    let mut svg = String::new();
    {
        let max_n = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(2);
        let max_data = series.iter().flat_map(|s| s.1.iter().copied()).filter(|v| v.is_finite()).fold(1.0, f64::max);
        // Every guide is shown, as in Appendix A: a run is judged against them.
        let max_y = guides_mm.iter().copied().fold(max_data, f64::max) * 1.08;
        let root = SVGBackend::with_string(&mut svg, (720, 340)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0usize..max_n, 0.0..max_y)
            .map_err(err)?;
        chart.configure_mesh().x_desc("image").y_desc("offset (mm)").draw().map_err(err)?;
        for g in guides_mm.iter().filter(|g| **g < max_y) {
            chart
                .draw_series(DashedLineSeries::new(vec![(0, *g), (max_n, *g)], 6, 4, BLACK.mix(0.45).stroke_width(1)))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{g} mm"),
                    (max_n.saturating_sub(max_n / 14 + 1), *g),
                    ("sans-serif", 12).into_font().color(&BLACK.mix(0.6)),
                )))
                .map_err(err)?;
        }
        for (k, (label, values)) in series.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    values.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(i, &v)| (i, v)),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(label.to_string())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], color));
        }
        if !series.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Writes an SVG plot of offsets per image to a file.
pub fn write_offsets(path: &Path, title: &str, series: &[(&str, &[f64])]) -> Result<()> {
    let svg = offsets_svg(title, series, &[1.0, 2.0, 5.0])?;
    std::fs::write(path, svg).map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
}

/// What a track plot shows, in plate mm (x right, y down, as in the frames).
#[derive(Debug, Default)]
pub struct TrackPlot<'a> {
    /// The true bead axes, as polylines.
    pub axes: &'a [Vec<[f64; 2]>],
    /// Camera centres, one per image, per run.
    pub runs: &'a [(&'a str, Vec<[f64; 2]>)],
    /// The targets the tracker chose (first run only).
    pub targets: &'a [[f64; 2]],
}

/// The track on the plate: the true bead axis, camera centres and targets, in mm, equal axes.
pub fn track_svg(title: &str, t: &TrackPlot) -> Result<String> {
    let pts = t.axes.iter().flatten().chain(t.runs.iter().flat_map(|r| r.1.iter())).chain(t.targets);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts.filter(|p| p[0].is_finite() && p[1].is_finite()) {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = 0.06 * (x1 - x0).max(y1 - y0).max(10.0);
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    let width = 720u32;
    let plot_w = f64::from(width - 80);
    let height = ((plot_w * (y1 - y0) / (x1 - x0)) as u32 + 90).clamp(260, 720);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        // y runs down on the plate, as in the frames: plot -y, label y.
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, -y1..-y0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("x (mm)")
            .y_desc("y (mm)")
            .y_label_formatter(&|v| format!("{:.0}", -v + 0.0))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(err)?;
        let truth = RGBColor(0, 150, 0);
        for (k, axis) in t.axes.iter().enumerate() {
            let s = chart
                .draw_series(LineSeries::new(axis.iter().map(|p| (p[0], -p[1])), truth.mix(0.5).stroke_width(6)))
                .map_err(err)?;
            if k == 0 {
                s.label("true bead axis").legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], truth));
            }
        }
        for (k, (label, centres)) in t.runs.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(centres.iter().map(|p| (p[0], -p[1])), color.stroke_width(1)))
                .map_err(err)?;
            chart
                .draw_series(centres.iter().map(|p| Circle::new((p[0], -p[1]), 3, color.filled())))
                .map_err(err)?
                .label(format!("camera centres: {label}"))
                .legend(move |(x, y)| Circle::new((x + 7, y), 3, color.filled()));
        }
        if !t.targets.is_empty() {
            chart
                .draw_series(t.targets.iter().map(|p| Cross::new((p[0], -p[1]), 4, BLACK.stroke_width(1))))
                .map_err(err)?
                .label("targets")
                .legend(|(x, y)| Cross::new((x + 7, y), 4, BLACK.stroke_width(1)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A horizontal bar chart (e.g. microseconds per stage).
pub fn bars_svg(title: &str, unit: &str, bars: &[(String, f64)]) -> Result<String> {
    let mut svg = String::new();
    {
        let n = bars.len().max(1);
        let max_v = bars.iter().map(|b| b.1).filter(|v| v.is_finite()).fold(0.0, f64::max).max(1e-9) * 1.15;
        let height = (n as u32 * 26 + 80).min(900);
        let root = SVGBackend::with_string(&mut svg, (720, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let labels: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(110)
            .build_cartesian_2d(0.0..max_v, (0..n).into_segmented())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(unit)
            .y_labels(n)
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => labels.get(*i).cloned().unwrap_or_default(),
                SegmentValue::Last => String::new(),
            })
            .disable_y_mesh()
            .draw()
            .map_err(err)?;
        let color = RGBColor(60, 110, 190);
        chart
            .draw_series(bars.iter().enumerate().map(|(i, b)| {
                let v = if b.1.is_finite() { b.1 } else { 0.0 };
                Rectangle::new([(0.0, SegmentValue::Exact(i)), (v, SegmentValue::Exact(i + 1))], color.filled())
            }))
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_plots_carry_series_and_guides() {
        let svg = offsets_svg("t", &[("a", &[0.5, 1.5, 3.5][..])], &[1.0, 2.0, 5.0]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..60]);
        // Every guide, even above small data.
        let svg = offsets_svg("t", &[("a", &[0.1, 0.2][..])], &[1.0, 2.0, 5.0]).unwrap();
        assert!(svg.contains("1 mm") && svg.contains("2 mm") && svg.contains("5 mm"));
        assert!(svg.contains("<polyline"));
    }

    #[test]
    fn track_and_bar_plots_render() {
        let axes = vec![vec![[0.0, 0.0], [50.0, 10.0]]];
        let runs = vec![("seed 0", vec![[1.0, 0.5], [10.0, 2.0]])];
        let svg = track_svg("t", &TrackPlot { axes: &axes, runs: &runs, targets: &[[12.0, 2.5]] }).unwrap();
        assert!(svg.contains("true bead axis") && svg.contains("targets") && svg.contains("<circle"));
        let svg = bars_svg("t", "us", &[("median".into(), 12.0), ("canny".into(), 30.0)]).unwrap();
        assert!(svg.contains("median") && svg.contains("canny") && svg.contains("<rect"));
    }
}
