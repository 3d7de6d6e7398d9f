//! Minimum-area enclosing rectangle and the thesis's vertex order
//! (section 4.2.2).
//!
//! The minimum-area rectangle has a side collinear with a hull edge
//! (Freeman and Shapira), so trying every hull edge, the closing edge
//! included, is exact. Written by hand: imageproc's `min_area_rect` skips the
//! closing edge and rounds corners outward. Hulls of edge pixels have tens of
//! vertices, so the O(h²) scan costs a few microseconds and keeps every
//! projection in `f64`.

use beadtrack_core::{OrientedRect, Point2};

/// The minimum-area rectangle of a convex polygon given counter-clockwise
/// on screen (as [`crate::hull::convex_hull`] returns it). Corners come
/// counter-clockwise on screen, unordered in the thesis's sense. One point
/// gives a zero-size rectangle; two give a zero-width one; none gives `None`.
pub fn min_area_rect(hull: &[Point2]) -> Option<[Point2; 4]> {
    match hull.len() {
        0 => return None,
        1 => return Some([hull[0]; 4]),
        _ => {}
    }
    let n = hull.len();
    let mut best: Option<(f64, [Point2; 4])> = None;
    for i in 0..n {
        let a = hull[i];
        let b = hull[(i + 1) % n];
        let e = b.sub(a);
        let len = e.norm();
        if len == 0.0 {
            continue;
        }
        let u = e.scale(1.0 / len);
        let v = Point2::new(-u.y, u.x);
        let (mut umin, mut umax, mut vmin, mut vmax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for p in hull {
            let d = p.sub(a);
            let (pu, pv) = (d.dot(u), d.dot(v));
            umin = umin.min(pu);
            umax = umax.max(pu);
            vmin = vmin.min(pv);
            vmax = vmax.max(pv);
        }
        let area = (umax - umin) * (vmax - vmin);
        if best.as_ref().is_none_or(|(b, _)| area < *b) {
            let at = |s: f64, t: f64| a.add(u.scale(s)).add(v.scale(t));
            // (u, v) is right-handed in raw coordinates, i.e. clockwise on screen,
            // so list the corners the other way round.
            let corners = [at(umin, vmin), at(umin, vmax), at(umax, vmax), at(umax, vmin)];
            best = Some((area, corners));
        }
    }
    best.map(|(_, c)| c)
}

/// Which short side becomes side 1-2 when nothing else decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FirstSide {
    /// The short side whose midpoint is nearest the image border: the
    /// thesis's first-image rule (section 4.2.3), since a sequence starts
    /// where the bead enters the image.
    #[default]
    NearestBorder,
}

/// Orders rectangle corners (counter-clockwise on screen) as in section
/// 4.2.2: points 1-2 form a short side, 3-4 the other, and 1→2→3→4 goes
/// counter-clockwise on screen (Figure 16: 1 top-left, 2 bottom-left,
/// 3 bottom-right, 4 top-right for a horizontal bead entering on the left).
/// `width`, `height` are the image size for the border rule.
pub fn order_vertices(corners: [Point2; 4], rule: FirstSide, width: usize, height: usize) -> OrientedRect {
    let [c0, c1, c2, c3] = corners;
    let (side_a, side_b) = if c0.distance(c1) <= c1.distance(c2) { ([c0, c1], [c2, c3]) } else { ([c1, c2], [c3, c0]) };
    let border_distance = |s: [Point2; 2]| {
        let m = s[0].midpoint(s[1]);
        let (w, h) = ((width.max(1) - 1) as f64, (height.max(1) - 1) as f64);
        m.x.min(m.y).min(w - m.x).min(h - m.y)
    };
    let first_is_a = match rule {
        FirstSide::NearestBorder => border_distance(side_a) <= border_distance(side_b),
    };
    let (s12, s34) = if first_is_a { (side_a, side_b) } else { (side_b, side_a) };
    OrientedRect { vertices: [s12[0], s12[1], s34[0], s34[1]] }
}

/// The axis-aligned rectangle of section 4.1.7: the bounding box of a set of
/// points (the Hough segment endpoints). `None` for an empty set.
pub fn axis_aligned_rect(points: &[Point2]) -> Option<[Point2; 4]> {
    let first = points.first()?;
    let (mut x0, mut x1, mut y0, mut y1) = (first.x, first.x, first.y, first.y);
    for p in points {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    // Counter-clockwise on screen: top-left, bottom-left, bottom-right, top-right.
    Some([Point2::new(x0, y0), Point2::new(x0, y1), Point2::new(x1, y1), Point2::new(x1, y0)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hull::{convex_hull, signed_area};
    use proptest::prelude::*;

    fn area(c: &[Point2; 4]) -> f64 {
        c[0].distance(c[1]) * c[1].distance(c[2])
    }

    proptest! {
        #[test]
        fn rectangle_encloses_and_is_no_larger_than_any_rotation(
            raw in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 3..30)
        ) {
            let mut pts: Vec<Point2> = raw.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let hull = convex_hull(&mut pts);
            prop_assume!(hull.len() >= 3);
            let c = min_area_rect(&hull).unwrap();
            prop_assert!(signed_area(&c) <= 0.0);
            let a = area(&c);
            // Encloses every point (within rounding).
            for i in 0..4 {
                let (p, q) = (c[i], c[(i + 1) % 4]);
                let e = q.sub(p);
                for &h in &hull {
                    prop_assert!(e.cross(h.sub(p)) <= 1e-7 * (1.0 + a), "point outside");
                }
            }
            // No rotation in a fine sweep does better.
            for k in 0..3600 {
                let t = k as f64 * std::f64::consts::PI / 7200.0;
                let (u, v) = (Point2::new(t.cos(), t.sin()), Point2::new(-t.sin(), t.cos()));
                let pu = hull.iter().map(|p| p.dot(u));
                let pv = hull.iter().map(|p| p.dot(v));
                let su = pu.clone().fold(f64::NEG_INFINITY, f64::max) - pu.fold(f64::INFINITY, f64::min);
                let sv = pv.clone().fold(f64::NEG_INFINITY, f64::max) - pv.fold(f64::INFINITY, f64::min);
                prop_assert!(a <= su * sv * (1.0 + 1e-12));
            }
        }

        #[test]
        fn order_makes_12_and_34_the_short_sides(
            cx in 10.0f64..90.0, cy in 10.0f64..90.0, len in 5.0f64..40.0, wid in 1.0f64..4.0, t in 0.0f64..6.3
        ) {
            let (u, v) = (Point2::new(t.cos(), t.sin()), Point2::new(-t.sin(), t.cos()));
            let c = Point2::new(cx, cy);
            let at = |s: f64, r: f64| c.add(u.scale(s)).add(v.scale(r));
            let corners = [at(-len, -wid), at(-len, wid), at(len, wid), at(len, -wid)];
            let r = order_vertices(corners, FirstSide::NearestBorder, 100, 100);
            prop_assert!((r.side_12() - 2.0 * wid).abs() < 1e-9);
            prop_assert!((r.vertices[2].distance(r.vertices[3]) - 2.0 * wid).abs() < 1e-9);
            prop_assert!((r.side_23() - 2.0 * len).abs() < 1e-9);
            prop_assert!(signed_area(&r.vertices) < 0.0, "not counter-clockwise on screen");
        }
    }

    #[test]
    fn closing_edge_is_tried() {
        // A hull whose best rectangle is aligned with its last edge (from the last vertex back to the first).
        let hull = vec![Point2::new(0.0, 0.0), Point2::new(1.0, 10.0), Point2::new(10.0, 11.0), Point2::new(10.5, 0.5)];
        let c = min_area_rect(&hull).unwrap();
        let want = (0..4)
            .map(|i| {
                let mut rot = hull.clone();
                rot.rotate_left(i);
                min_area_rect_first_edges(&rot)
            })
            .fold(f64::INFINITY, f64::min);
        assert!((area(&c) - want).abs() < 1e-9);
    }

    fn min_area_rect_first_edges(hull: &[Point2]) -> f64 {
        // Area with the rectangle aligned to the first edge only.
        let u = hull[1].sub(hull[0]).scale(1.0 / hull[1].distance(hull[0]));
        let v = Point2::new(-u.y, u.x);
        let pu: Vec<f64> = hull.iter().map(|p| p.dot(u)).collect();
        let pv: Vec<f64> = hull.iter().map(|p| p.dot(v)).collect();
        let span = |s: &[f64]| {
            s.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - s.iter().cloned().fold(f64::INFINITY, f64::min)
        };
        span(&pu) * span(&pv)
    }

    #[test]
    fn first_side_is_the_one_nearest_the_border() {
        // Horizontal bead entering on the left: side 1-2 is the left one, as in Figure 16.
        let c = axis_aligned_rect(&[Point2::new(1.0, 40.0), Point2::new(60.0, 50.0)]).unwrap();
        let r = order_vertices(c, FirstSide::NearestBorder, 100, 100);
        assert_eq!(r.vertices[0], Point2::new(1.0, 40.0));
        assert_eq!(r.vertices[1], Point2::new(1.0, 50.0));
        assert_eq!(r.vertices[2], Point2::new(60.0, 50.0));
        assert_eq!(r.vertices[3], Point2::new(60.0, 40.0));
    }
}
