//! Overlay pictures in the thesis's marker convention (section 4.2.2,
//! Figure 16): vertex 1 green asterisk, 2 blue plus, 3 yellow square,
//! 4 magenta diamond, image centre cyan pentagram; the hull outline, the
//! rectangle and the edge pixels on the stretched frame.
//!
//! Drawn by hand on an RGB buffer: a handful of lines and markers does not
//! justify a drawing library in the build.

use std::path::Path;

use anyhow::{Context, Result};
use beadtrack_core::{BeadDetection, Frame, Point2};
use image::{Rgb, RgbImage};

const GREEN: Rgb<u8> = Rgb([0, 230, 0]);
const BLUE: Rgb<u8> = Rgb([40, 90, 255]);
const YELLOW: Rgb<u8> = Rgb([255, 230, 0]);
const MAGENTA: Rgb<u8> = Rgb([255, 0, 255]);
const CYAN: Rgb<u8> = Rgb([0, 255, 255]);
const RED: Rgb<u8> = Rgb([230, 30, 30]);
const ORANGE: Rgb<u8> = Rgb([255, 140, 0]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);

struct Canvas {
    img: RgbImage,
    scale: f64,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && (x as u32) < self.img.width() && (y as u32) < self.img.height() {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    /// Canvas position of a pixel centre.
    fn at(&self, p: Point2) -> (f64, f64) {
        ((p.x + 0.5) * self.scale, (p.y + 0.5) * self.scale)
    }

    fn line_px(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.put((a.0 + (b.0 - a.0) * t).floor() as i64, (a.1 + (b.1 - a.1) * t).floor() as i64, c);
        }
    }

    fn line(&mut self, a: Point2, b: Point2, c: Rgb<u8>) {
        let (a, b) = (self.at(a), self.at(b));
        self.line_px(a, b, c);
    }

    fn marker(&mut self, p: Point2, kind: Marker, c: Rgb<u8>) {
        let (x, y) = self.at(p);
        let r = 3.0 * self.scale.max(1.5);
        let seg =
            |s: &mut Self, dx0: f64, dy0: f64, dx1: f64, dy1: f64| s.line_px((x + dx0, y + dy0), (x + dx1, y + dy1), c);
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
                    self.line_px(pts[k], pts[(k + 1) % 5], c);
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
}

/// Renders the overlay of one detection on its stretched image. `frame_center`
/// is the camera's image centre in crop coordinates.
pub fn render(stretched: &Frame<u8>, edges: &Frame<u8>, det: &BeadDetection, frame_center: Point2) -> RgbImage {
    let (w, h) = (stretched.width(), stretched.height());
    let scale: u32 = if w < 480 { 2 } else { 1 };
    let mut img = RgbImage::new(w as u32 * scale, h as u32 * scale);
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
    let mut cv = Canvas { img, scale: f64::from(scale) };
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
    cv.marker(frame_center, Marker::Pentagram, CYAN);
    cv.img
}

/// Saves an overlay PNG.
pub fn save(img: &RgbImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png).with_context(|| format!("cannot write {}", path.display()))
}
