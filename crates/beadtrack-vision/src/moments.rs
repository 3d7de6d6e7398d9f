//! Orientation by second moments (thesis section 4.2.2, MATLAB
//! `regionprops(..., 'Orientation')`).
//!
//! Angle convention, as regionprops: degrees, counter-clockwise from the
//! +x axis *as seen on screen* (image y points down, so the sign is flipped
//! relative to raw row coordinates), in [-90, 90]. OpenCV's
//! `0.5·atan2(2μ11, μ20 − μ02)` is in raw coordinates: it is the negative,
//! in radians.
//!
//! [`polygon_moments`] integrates exactly over a polygon (Green's theorem),
//! which is what the pipeline uses for the hull; [`mask_moments`] sums over
//! the pixels of a mask and adds 1/12 per pixel to the second moments, as
//! regionprops does.

use beadtrack_core::{Frame, Point2};

/// Area, centroid and central second moments of a region, in raw
/// (y-down) pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Moments {
    /// Area in pixels².
    pub area: f64,
    /// Centroid.
    pub centroid: Point2,
    /// Central moment Σ(x − x̄)² / area.
    pub uxx: f64,
    /// Central moment Σ(y − ȳ)² / area.
    pub uyy: f64,
    /// Central moment Σ(x − x̄)(y − ȳ) / area.
    pub uxy: f64,
}

impl Moments {
    /// Orientation of the major axis, regionprops convention (degrees).
    pub fn orientation_deg(&self) -> f64 {
        // regionprops flips y, so its uxy is the negative of ours.
        let uxy = -self.uxy;
        let (uxx, uyy) = (self.uxx, self.uyy);
        let common = ((uxx - uyy).powi(2) + 4.0 * uxy * uxy).sqrt();
        let (num, den) = if uyy > uxx { (uyy - uxx + common, 2.0 * uxy) } else { (2.0 * uxy, uxx - uyy + common) };
        if num == 0.0 && den == 0.0 {
            return 0.0;
        }
        let deg = (num / den).atan().to_degrees();
        // regionprops' range is (-90, 90]: a vertical region is +90.
        if deg <= -90.0 { 90.0 } else { deg }
    }

    /// Length of the major axis of the ellipse with the same second moments.
    pub fn major_axis_length(&self) -> f64 {
        let common = ((self.uxx - self.uyy).powi(2) + 4.0 * self.uxy * self.uxy).sqrt();
        2.0 * std::f64::consts::SQRT_2 * (self.uxx + self.uyy + common).max(0.0).sqrt()
    }

    /// Length of the minor axis of that ellipse.
    pub fn minor_axis_length(&self) -> f64 {
        let common = ((self.uxx - self.uyy).powi(2) + 4.0 * self.uxy * self.uxy).sqrt();
        2.0 * std::f64::consts::SQRT_2 * (self.uxx + self.uyy - common).max(0.0).sqrt()
    }

    /// OpenCV's `0.5 * atan2(2 mu11, mu20 - mu02)`, radians, raw coordinates.
    pub fn opencv_orientation_rad(&self) -> f64 {
        0.5 * (2.0 * self.uxy).atan2(self.uxx - self.uyy)
    }
}

/// Exact moments of a simple polygon (either winding). A polygon of zero
/// area (fewer than three vertices, or collinear) gives the moments of its
/// vertices as points, so a segment still has an orientation.
pub fn polygon_moments(poly: &[Point2]) -> Moments {
    let n = poly.len();
    if n == 0 {
        return Moments::default();
    }
    // Shift to the first vertex for conditioning.
    let o = poly[0];
    let (mut a, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let p = poly[i].sub(o);
        let q = poly[(i + 1) % n].sub(o);
        let c = p.x * q.y - q.x * p.y;
        a += c;
        sx += (p.x + q.x) * c;
        sy += (p.y + q.y) * c;
        sxx += (p.x * p.x + p.x * q.x + q.x * q.x) * c;
        syy += (p.y * p.y + p.y * q.y + q.y * q.y) * c;
        sxy += (p.x * q.y + 2.0 * p.x * p.y + 2.0 * q.x * q.y + q.x * p.y) * c;
    }
    a *= 0.5;
    if a.abs() < 1e-12 {
        let k = n as f64;
        let m = poly.iter().fold(Point2::default(), |s, p| s.add(*p)).scale(1.0 / k);
        let (mut uxx, mut uyy, mut uxy) = (0.0, 0.0, 0.0);
        for p in poly {
            let d = p.sub(m);
            uxx += d.x * d.x / k;
            uyy += d.y * d.y / k;
            uxy += d.x * d.y / k;
        }
        return Moments { area: 0.0, centroid: m, uxx, uyy, uxy };
    }
    let cx = sx / (6.0 * a);
    let cy = sy / (6.0 * a);
    let ixx = sxx / 12.0 / a;
    let iyy = syy / 12.0 / a;
    let ixy = sxy / 24.0 / a;
    Moments {
        area: a.abs(),
        centroid: Point2::new(cx + o.x, cy + o.y),
        uxx: ixx - cx * cx,
        uyy: iyy - cy * cy,
        uxy: ixy - cx * cy,
    }
}

/// Moments of the set pixels of a mask, regionprops style (each pixel a unit
/// square: 1/12 is added to `uxx` and `uyy`).
pub fn mask_moments(mask: &Frame<u8>) -> Moments {
    let (mut n, mut sx, mut sy) = (0u64, 0u64, 0u64);
    for y in 0..mask.height() {
        for (x, &v) in mask.row(y).iter().enumerate() {
            if v != 0 {
                n += 1;
                sx += x as u64;
                sy += y as u64;
            }
        }
    }
    if n == 0 {
        return Moments::default();
    }
    let (cx, cy) = (sx as f64 / n as f64, sy as f64 / n as f64);
    let (mut uxx, mut uyy, mut uxy) = (0.0, 0.0, 0.0);
    for y in 0..mask.height() {
        for (x, &v) in mask.row(y).iter().enumerate() {
            if v != 0 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                uxx += dx * dx;
                uyy += dy * dy;
                uxy += dx * dy;
            }
        }
    }
    let k = n as f64;
    Moments {
        area: k,
        centroid: Point2::new(cx, cy),
        uxx: uxx / k + 1.0 / 12.0,
        uyy: uyy / k + 1.0 / 12.0,
        uxy: uxy / k,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect_poly(cx: f64, cy: f64, l: f64, w: f64, deg_screen_ccw: f64) -> Vec<Point2> {
        // Screen-ccw angle t means direction (cos t, -sin t) in raw coordinates.
        let t = deg_screen_ccw.to_radians();
        let u = Point2::new(t.cos(), -t.sin());
        let v = Point2::new(t.sin(), t.cos());
        let c = Point2::new(cx, cy);
        [(-l, -w), (l, -w), (l, w), (-l, w)].iter().map(|&(a, b)| c.add(u.scale(a)).add(v.scale(b))).collect()
    }

    #[test]
    fn rectangle_orientation_follows_the_regionprops_convention() {
        for deg in [-80.0, -45.0, -10.0, 0.0, 30.0, 60.0, 89.0] {
            let m = polygon_moments(&rect_poly(50.0, 40.0, 20.0, 3.0, deg));
            assert!((m.orientation_deg() - deg).abs() < 1e-9, "{deg}: {}", m.orientation_deg());
            assert!((m.area - 240.0).abs() < 1e-9);
            assert!((m.centroid.x - 50.0).abs() < 1e-9 && (m.centroid.y - 40.0).abs() < 1e-9);
            assert!((m.opencv_orientation_rad().to_degrees() + deg).abs() < 1e-9);
        }
    }

    #[test]
    fn winding_does_not_matter() {
        let mut p = rect_poly(5.0, 5.0, 4.0, 1.0, 20.0);
        let a = polygon_moments(&p);
        p.reverse();
        let b = polygon_moments(&p);
        assert!((a.orientation_deg() - b.orientation_deg()).abs() < 1e-9);
        assert!((a.area - b.area).abs() < 1e-9);
    }

    #[test]
    fn mask_and_polygon_agree_on_a_large_shape() {
        let poly = rect_poly(60.0, 60.0, 45.0, 12.0, 25.0);
        let mut mask = Frame::filled(120, 120, 0u8);
        for y in 0..120 {
            for x in 0..120 {
                let p = Point2::new(x as f64, y as f64);
                let inside = (0..4).all(|i| poly[(i + 1) % 4].sub(poly[i]).cross(p.sub(poly[i])) >= 0.0);
                if inside {
                    mask.as_mut_slice()[y * 120 + x] = 255;
                }
            }
        }
        let a = polygon_moments(&poly);
        let b = mask_moments(&mask);
        assert!(
            (a.orientation_deg() - b.orientation_deg()).abs() < 0.2,
            "{} {}",
            a.orientation_deg(),
            b.orientation_deg()
        );
        assert!((a.area - b.area).abs() / a.area < 0.02);
    }

    #[test]
    fn a_segment_still_has_an_orientation() {
        let m = polygon_moments(&[Point2::new(0.0, 10.0), Point2::new(10.0, 0.0)]);
        assert!((m.orientation_deg() - 45.0).abs() < 1e-9);
        assert_eq!(polygon_moments(&[]).area, 0.0);
    }
}
