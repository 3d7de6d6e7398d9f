//! Overlay pictures in the thesis's marker convention (section 4.2.2,
//! Figure 16): vertex 1 green asterisk, 2 blue plus, 3 yellow square,
//! 4 magenta diamond, image centre cyan pentagram; the hull outline, the
//! rectangle and the edge pixels on the stretched frame. Beyond the thesis
//! figures: the red zone (section 4.2.3), the target, the tracker's
//! centreline samples, the true bead axis when known, a scale bar in mm, and
//! a side panel with a caption and a legend of what is drawn.
//!
//! Drawn by hand on an RGB buffer: a handful of lines and markers does not
//! justify a drawing library in the build. Text uses the public-domain 8×8
//! bitmap font of `font8x8`, so no font file is needed.

use std::path::Path;

use anyhow::{Context, Result};
use beadtrack_core::{BeadDetection, Frame, Point2};
use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};

const GREEN: Rgb<u8> = Rgb([0, 230, 0]);
const BLUE: Rgb<u8> = Rgb([40, 90, 255]);
const YELLOW: Rgb<u8> = Rgb([255, 230, 0]);
const MAGENTA: Rgb<u8> = Rgb([255, 0, 255]);
const CYAN: Rgb<u8> = Rgb([0, 255, 255]);
const RED: Rgb<u8> = Rgb([230, 30, 30]);
const ZONE: Rgb<u8> = Rgb([255, 60, 60]);
const ORANGE: Rgb<u8> = Rgb([255, 140, 0]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const LIME: Rgb<u8> = Rgb([120, 255, 120]);
const PALE: Rgb<u8> = Rgb([255, 255, 170]);
const PANEL: Rgb<u8> = Rgb([28, 28, 32]);

/// Width of the side panel (px): 20 characters of the 8×8 font.
const PANEL_W: u32 = 176;
/// Height of one text row (px).
const ROW_H: u32 = 12;

/// What an overlay shows beyond the detection itself. Points are pixels of
/// the cropped region, like the detection's.
#[derive(Debug, Default, Clone)]
pub struct Annotations<'a> {
    /// The pixel size on the plate (mm), for the scale bar; none without a calibration.
    pub mm_per_px: Option<f64>,
    /// The red zone of this frame.
    pub red_zone: &'a [Point2],
    /// The target the camera moves to.
    pub target: Option<Point2>,
    /// The tracker's centreline samples.
    pub centerline: &'a [Point2],
    /// The true bead axis, as polylines (simulator or `--truth`).
    pub truth_axis: &'a [Vec<Point2>],
    /// Caption lines for the panel (frame, offset, action, ...).
    pub caption: &'a [String],
}

struct Canvas {
    img: RgbImage,
    scale: f64,
    /// Width of the image area (the panel lies to its right).
    image_w: u32,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && (x as u32) < self.image_w && (y as u32) < self.img.height() {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    /// Sets a pixel anywhere on the canvas, the panel included.
    fn put_any(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && (x as u32) < self.img.width() && (y as u32) < self.img.height() {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    /// Canvas position of a pixel centre.
    fn at(&self, p: Point2) -> (f64, f64) {
        ((p.x + 0.5) * self.scale, (p.y + 0.5) * self.scale)
    }

    /// A line in canvas pixels; `dash` draws `dash` pixels on, `dash` off.
    fn line_canvas(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb<u8>, dash: Option<usize>, any: bool) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        if n > 100_000 {
            return; // a wild coordinate: not worth a long loop
        }
        for i in 0..=n {
            if dash.is_some_and(|d| (i / d) % 2 == 1) {
                continue;
            }
            let t = i as f64 / n as f64;
            let (x, y) = ((a.0 + (b.0 - a.0) * t).floor() as i64, (a.1 + (b.1 - a.1) * t).floor() as i64);
            if any { self.put_any(x, y, c) } else { self.put(x, y, c) }
        }
    }

    fn line_px(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
        self.line_canvas(a, b, c, None, false);
    }

    fn line(&mut self, a: Point2, b: Point2, c: Rgb<u8>) {
        let (a, b) = (self.at(a), self.at(b));
        self.line_px(a, b, c);
    }

    fn marker_at(&mut self, (x, y): (f64, f64), r: f64, kind: Marker, c: Rgb<u8>, any: bool) {
        let seg = |s: &mut Self, dx0: f64, dy0: f64, dx1: f64, dy1: f64| {
            s.line_canvas((x + dx0, y + dy0), (x + dx1, y + dy1), c, None, any)
        };
        match kind {
            Marker::Plus => {
                seg(self, -r, 0.0, r, 0.0);
                seg(self, 0.0, -r, 0.0, r);
            }
            Marker::Asterisk => {
                seg(self, -r, 0.0, r, 0.0);
                seg(self, 0.0, -r, 0.0, r);
                let d = r * 0.7;
                seg(self, -d, -d, d, d);
                seg(self, -d, d, d, -d);
            }
            Marker::Square => {
                seg(self, -r, -r, r, -r);
                seg(self, r, -r, r, r);
                seg(self, r, r, -r, r);
                seg(self, -r, r, -r, -r);
            }
            Marker::Diamond => {
                seg(self, 0.0, -r, r, 0.0);
                seg(self, r, 0.0, 0.0, r);
                seg(self, 0.0, r, -r, 0.0);
                seg(self, -r, 0.0, 0.0, -r);
            }
            Marker::Pentagram => {
                let pts: Vec<(f64, f64)> = (0..5)
                    .map(|k| {
                        let t = -std::f64::consts::FRAC_PI_2 + k as f64 * 4.0 * std::f64::consts::PI / 5.0;
                        (x + 1.3 * r * t.cos(), y + 1.3 * r * t.sin())
                    })
                    .collect();
                for k in 0..5 {
                    self.line_canvas(pts[k], pts[(k + 1) % 5], c, None, any);
                }
            }
            Marker::Crosshair => {
                let n = 32;
                for k in 0..n {
                    let (t0, t1) = (
                        k as f64 * std::f64::consts::TAU / n as f64,
                        (k + 1) as f64 * std::f64::consts::TAU / n as f64,
                    );
                    self.line_canvas(
                        (x + 1.6 * r * t0.cos(), y + 1.6 * r * t0.sin()),
                        (x + 1.6 * r * t1.cos(), y + 1.6 * r * t1.sin()),
                        c,
                        None,
                        any,
                    );
                }
                seg(self, -2.2 * r, 0.0, -0.6 * r, 0.0);
                seg(self, 0.6 * r, 0.0, 2.2 * r, 0.0);
                seg(self, 0.0, -2.2 * r, 0.0, -0.6 * r);
                seg(self, 0.0, 0.6 * r, 0.0, 2.2 * r);
            }
            Marker::Dot => {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (px, py) = ((x + f64::from(dx)).floor() as i64, (y + f64::from(dy)).floor() as i64);
                        if any { self.put_any(px, py, c) } else { self.put(px, py, c) }
                    }
                }
            }
        }
    }

    fn marker(&mut self, p: Point2, kind: Marker, c: Rgb<u8>) {
        let r = 3.0 * self.scale.max(1.5);
        self.marker_at(self.at(p), r, kind, c, false);
    }

    /// Draws text with the 8×8 font, top-left at (x, y); returns the width drawn.
    fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb<u8>) -> i64 {
        let mut cx = x;
        for ch in s.chars() {
            let glyph = font8x8::BASIC_FONTS.get(ch).or_else(|| font8x8::BASIC_FONTS.get('?')).unwrap_or([0; 8]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        self.put_any(cx + col, y + row as i64, c);
                    }
                }
            }
            cx += 8;
        }
        cx - x
    }

    fn fill(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb<u8>) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.put_any(x, y, c);
            }
        }
    }

    /// Tints the image inside a polygon (canvas coordinates) towards `c`.
    fn tint_polygon(&mut self, poly: &[(f64, f64)], c: Rgb<u8>) {
        if poly.len() < 3 {
            return;
        }
        let (ymin, ymax) = poly.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
        let (y0, y1) = (ymin.max(0.0) as u32, ymax.min(f64::from(self.img.height())) as u32);
        for y in y0..y1 {
            let yc = f64::from(y) + 0.5;
            // Even-odd scanline crossings.
            let mut xs: Vec<f64> = Vec::new();
            for i in 0..poly.len() {
                let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
                if (a.1 <= yc) != (b.1 <= yc) {
                    xs.push(a.0 + (yc - a.1) * (b.0 - a.0) / (b.1 - a.1));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let (x0, x1) = (pair[0].max(0.0) as u32, pair[1].min(f64::from(self.image_w)) as u32);
                for x in x0..x1 {
                    let p = self.img.get_pixel_mut(x, y);
                    for k in 0..3 {
                        p.0[k] = ((u16::from(p.0[k]) * 3 + u16::from(c.0[k])) / 4) as u8;
                    }
                }
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Marker {
    Asterisk,
    Plus,
    Square,
    Diamond,
    Pentagram,
    Crosshair,
    Dot,
}

/// What a legend row shows.
#[derive(Clone, Copy)]
enum Swatch {
    Marker(Marker),
    Line,
    Dashed,
    Fill,
}

/// A scale bar length (mm) near a quarter of the image width, from 1-2-5 steps.
pub fn scale_bar_mm(image_width_mm: f64) -> f64 {
    let want = image_width_mm / 4.0;
    let mut best = 0.1;
    for exp in -1..4 {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(exp);
            if v <= want {
                best = v;
            }
        }
    }
    best
}

/// Renders the overlay of one detection on its stretched image, with the
/// extras in `ann`. `frame_center` is the camera's image centre in crop
/// coordinates.
pub fn render(
    stretched: &Frame<u8>,
    edges: &Frame<u8>,
    det: &BeadDetection,
    frame_center: Point2,
    ann: &Annotations,
) -> RgbImage {
    let (w, h) = (stretched.width(), stretched.height());
    let scale: u32 = if w < 480 { 2 } else { 1 };
    let (image_w, image_h) = (w as u32 * scale, h as u32 * scale);
    let mut legend: Vec<(&str, Swatch, Rgb<u8>)> = vec![
        ("vertex 1", Swatch::Marker(Marker::Asterisk), GREEN),
        ("vertex 2", Swatch::Marker(Marker::Plus), BLUE),
        ("vertex 3", Swatch::Marker(Marker::Square), YELLOW),
        ("vertex 4", Swatch::Marker(Marker::Diamond), MAGENTA),
        ("image centre", Swatch::Marker(Marker::Pentagram), CYAN),
        ("convex hull", Swatch::Line, ORANGE),
        ("min-area rectangle", Swatch::Line, WHITE),
        ("edge pixels", Swatch::Fill, RED),
    ];
    if !det.lines.is_empty() {
        legend.push(("Hough lines", Swatch::Line, YELLOW));
    }
    if ann.red_zone.len() >= 3 {
        legend.push(("red zone", Swatch::Fill, ZONE));
    }
    if ann.target.is_some() {
        legend.push(("target", Swatch::Marker(Marker::Crosshair), WHITE));
    }
    if !ann.centerline.is_empty() {
        legend.push(("centreline samples", Swatch::Marker(Marker::Dot), PALE));
    }
    if ann.truth_axis.iter().any(|l| l.len() >= 2) {
        legend.push(("true bead axis", Swatch::Dashed, LIME));
    }
    let panel_rows = ann.caption.len() as u32 + 1 + legend.len() as u32 + 1;
    let canvas_h = image_h.max(panel_rows * ROW_H + 8);
    let mut img = RgbImage::from_pixel(image_w + PANEL_W, canvas_h, PANEL);
    for y in 0..h {
        for x in 0..w {
            let g = stretched.as_slice()[y * w + x];
            let edge = edges.get(x, y).is_some_and(|v| v != 0);
            let c = if edge { RED } else { Rgb([g, g, g]) };
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel(x as u32 * scale + dx, y as u32 * scale + dy, c);
                }
            }
        }
    }
    let mut cv = Canvas { img, scale: f64::from(scale), image_w };
    if ann.red_zone.len() >= 3 {
        let poly: Vec<(f64, f64)> = ann.red_zone.iter().map(|p| cv.at(*p)).collect();
        cv.tint_polygon(&poly, ZONE);
        for i in 0..poly.len() {
            cv.line_px(poly[i], poly[(i + 1) % poly.len()], ZONE);
        }
    }
    for axis in ann.truth_axis {
        for pair in axis.windows(2) {
            let (a, b) = (cv.at(pair[0]), cv.at(pair[1]));
            cv.line_canvas(a, b, LIME, Some(5), false);
        }
    }
    let n = det.hull.len();
    for i in 0..n {
        cv.line(det.hull[i], det.hull[(i + 1) % n], ORANGE);
    }
    for l in &det.lines {
        cv.line(l[0], l[1], YELLOW);
    }
    if let Some(r) = det.rect {
        for i in 0..4 {
            cv.line(r.vertices[i], r.vertices[(i + 1) % 4], WHITE);
        }
        let marks =
            [(Marker::Asterisk, GREEN), (Marker::Plus, BLUE), (Marker::Square, YELLOW), (Marker::Diamond, MAGENTA)];
        for (p, (m, c)) in r.vertices.iter().zip(marks) {
            cv.marker(*p, m, c);
        }
    }
    for p in ann.centerline {
        cv.marker(*p, Marker::Dot, PALE);
    }
    cv.marker(frame_center, Marker::Pentagram, CYAN);
    if let Some(t) = ann.target {
        cv.marker(t, Marker::Crosshair, WHITE);
    }
    if let Some(mm) = ann.mm_per_px.filter(|m| m.is_finite() && *m > 0.0) {
        let bar_mm = scale_bar_mm(w as f64 * mm);
        let bar_px = (bar_mm / mm * f64::from(scale)).round() as i64;
        let label = if bar_mm >= 1.0 { format!("{bar_mm:.0} mm") } else { format!("{bar_mm:.1} mm") };
        let (x0, y0) = (8i64, i64::from(image_h) - 22);
        let box_w = bar_px.max(8 * label.len() as i64) + 8;
        cv.fill(x0 - 4, y0 - 4, x0 - 4 + box_w, y0 + 18, BLACK);
        cv.fill(x0, y0 + 10, x0 + bar_px, y0 + 14, WHITE);
        cv.text(x0, y0, &label, WHITE);
    }
    // The panel: caption, then the legend.
    let px = i64::from(image_w) + 8;
    let mut y = 6i64;
    for line in ann.caption {
        let clipped: String = line.chars().take(((PANEL_W - 12) / 8) as usize).collect();
        cv.text(px, y, &clipped, WHITE);
        y += i64::from(ROW_H);
    }
    y += i64::from(ROW_H) / 2;
    for (label, swatch, c) in legend {
        let (sx, sy) = (px as f64 + 8.0, y as f64 + 3.5);
        match swatch {
            Swatch::Marker(m) => cv.marker_at((sx, sy), 3.0, m, c, true),
            Swatch::Line => cv.line_canvas((sx - 7.0, sy), (sx + 7.0, sy), c, None, true),
            Swatch::Dashed => cv.line_canvas((sx - 7.0, sy), (sx + 7.0, sy), c, Some(3), true),
            Swatch::Fill => cv.fill(px + 3, y, px + 14, y + 8, c),
        }
        cv.text(px + 22, y, label, WHITE);
        y += i64::from(ROW_H);
    }
    cv.img
}

/// The image centre of a `width`×`height` frame in the crop coordinates of `det`.
pub fn crop_centre(width: usize, height: usize, det: &BeadDetection) -> Point2 {
    Point2::new((width as f64 - 1.0) / 2.0 - det.roi.x as f64, (height as f64 - 1.0) / 2.0 - det.roi.y as f64)
}

/// The overlay of the frame the detector last ran on, with its stage images
/// (`Detector::detect_with_stages`).
pub fn of_detector(
    detector: &beadtrack_vision::Detector,
    frame: &beadtrack_core::AnyFrame,
    det: &BeadDetection,
    ann: &Annotations,
) -> RgbImage {
    let images = detector.stage_images();
    render(&images.stretch, &images.edges, det, crop_centre(frame.width(), frame.height(), det), ann)
}

/// Drawing on a picture in its own pixels, for other pictures than a
/// frame's overlay (the bead map): lines, dots and text.
pub struct Sketch(Canvas);

impl Sketch {
    /// A sketch on `img`.
    pub fn new(img: RgbImage) -> Sketch {
        let image_w = img.width();
        Sketch(Canvas { img, scale: 1.0, image_w })
    }

    /// A line between two pixel positions; `dash` pixels on and off when given.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb<u8>, dash: Option<usize>) {
        self.0.line_canvas(a, b, c, dash, false);
    }

    /// A 3 × 3 dot.
    pub fn dot(&mut self, at: (f64, f64), c: Rgb<u8>) {
        self.0.marker_at(at, 1.0, Marker::Dot, c, false);
    }

    /// A box outline between two corners.
    pub fn rect(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
        for (p, q) in
            [((a.0, a.1), (b.0, a.1)), ((b.0, a.1), (b.0, b.1)), ((b.0, b.1), (a.0, b.1)), ((a.0, b.1), (a.0, a.1))]
        {
            self.line(p, q, c, None);
        }
    }

    /// Text in the 8×8 font on a dark box, top-left at `(x, y)`.
    pub fn label(&mut self, x: i64, y: i64, s: &str, c: Rgb<u8>) {
        self.0.fill(x - 1, y - 1, x + 8 * s.chars().count() as i64 + 1, y + 9, PANEL);
        self.0.text(x, y, s, c);
    }

    /// The picture drawn.
    pub fn into_image(self) -> RgbImage {
        self.0.img
    }
}

/// Saves an overlay PNG.
pub fn save(img: &RgbImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_bars_are_a_quarter_of_the_view_or_less_in_1_2_5_steps() {
        assert_eq!(scale_bar_mm(25.0), 5.0);
        assert_eq!(scale_bar_mm(32.0), 5.0);
        assert_eq!(scale_bar_mm(7.9), 1.0);
        assert_eq!(scale_bar_mm(100.0), 20.0);
        assert_eq!(scale_bar_mm(0.5), 0.1);
    }

    #[test]
    fn the_panel_holds_caption_legend_and_the_scale_bar_is_drawn() {
        let stretched = Frame::from_vec(40, 30, vec![100u8; 1200]).unwrap();
        let edges = Frame::from_vec(40, 30, vec![0u8; 1200]).unwrap();
        let roi = beadtrack_core::Roi { x: 0, y: 0, width: 40, height: 30 };
        let det = BeadDetection::not_found(
            beadtrack_core::DetectionMode::General,
            roi,
            beadtrack_core::NoBeadReason::ConstantFrame,
        );
        let caption = vec!["frame 3".to_string()];
        let zone = [Point2::new(1.0, 1.0), Point2::new(20.0, 1.0), Point2::new(20.0, 20.0)];
        let ann = Annotations { mm_per_px: Some(0.5), caption: &caption, red_zone: &zone, ..Default::default() };
        let img = render(&stretched, &edges, &det, Point2::new(20.0, 15.0), &ann);
        assert_eq!(img.width(), 80 + PANEL_W);
        // Tall enough for caption and legend, though the image is 60 px high.
        assert!(img.height() >= 11 * ROW_H, "{}", img.height());
        // White text pixels in the panel.
        let panel_white = (80..img.width())
            .flat_map(|x| (0..img.height()).map(move |y| (x, y)))
            .filter(|&(x, y)| *img.get_pixel(x, y) == WHITE)
            .count();
        assert!(panel_white > 100, "{panel_white}");
        // The red zone tints the image inside it, not outside.
        assert_ne!(*img.get_pixel(20, 10), Rgb([100, 100, 100]));
        assert_eq!(*img.get_pixel(70, 10), Rgb([100, 100, 100]));
        // The scale bar: 5 mm at 0.5 mm/px, scale 2: 20 canvas px of white at the bottom left.
        let white_bottom = (0..80).filter(|&x| *img.get_pixel(x, 60 - 22 + 12) == WHITE).count();
        assert_eq!(white_bottom, 20);
    }
}
