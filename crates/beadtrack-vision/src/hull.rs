//! Convex hull of edge pixels (thesis section 4.2.2).
//!
//! Andrew's monotone chain in `f64`: for integer pixel coordinates below
//! 2^26 every orientation test is exact, so collinear and duplicate points
//! are handled without tolerance. Written by hand because imageproc's
//! `convex_hull` is wrong on sub-pixel points. Collinear points on hull edges
//! are dropped, as `cv2.convexHull` does.

use beadtrack_core::{Frame, Point2};

fn cross(o: Point2, a: Point2, b: Point2) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Convex hull of `points`, counter-clockwise as seen on screen (y down),
/// starting at the leftmost (then topmost) point. Duplicates and collinear
/// points are removed; one point gives one vertex, collinear sets give the
/// two extremes. `points` is sorted in place. Non-finite points are ignored.
///
/// ```
/// use beadtrack_core::Point2;
/// use beadtrack_vision::hull::convex_hull;
/// let mut pts: Vec<Point2> = [(0., 0.), (2., 0.), (1., 1.), (2., 2.), (0., 2.), (1., 0.)]
///     .iter().map(|&(x, y)| Point2::new(x, y)).collect();
/// let hull = convex_hull(&mut pts);
/// assert_eq!(hull.len(), 4);
/// ```
pub fn convex_hull(points: &mut Vec<Point2>) -> Vec<Point2> {
    let mut hull = Vec::new();
    convex_hull_into(points, &mut hull);
    hull
}

/// [`convex_hull`] into a caller-owned buffer, so that a frame loop reuses
/// its capacity instead of allocating a hull per frame.
pub fn convex_hull_into(points: &mut Vec<Point2>, hull: &mut Vec<Point2>) {
    points.retain(|p| p.x.is_finite() && p.y.is_finite());
    // Row extremes ([`row_extremes`], or Canny's fused pass) come strictly
    // ordered by row, then column: the monotone chain runs on that order as
    // it is (y as the primary axis), which saves the sort, and the result is
    // turned to the canonical start and direction afterwards.
    let by_rows = points.windows(2).all(|w| w[0].y.total_cmp(&w[1].y).then(w[0].x.total_cmp(&w[1].x)).is_lt());
    if !by_rows {
        // Unstable: in place, no scratch buffer (the stable sort allocates
        // one per call); equal keys are equal points, which dedup merges.
        points.sort_unstable_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        points.dedup();
    }
    monotone_chain(points, hull);
    if by_rows {
        if hull.len() >= 3 && signed_area(hull) > 0.0 {
            hull[1..].reverse();
        }
        let start = (0..hull.len())
            .min_by(|&i, &j| hull[i].x.total_cmp(&hull[j].x).then(hull[i].y.total_cmp(&hull[j].y)))
            .unwrap_or(0);
        hull.rotate_left(start);
    }
}

/// Andrew's monotone chain over points sorted (either way) without duplicates.
fn monotone_chain(points: &[Point2], hull: &mut Vec<Point2>) {
    hull.clear();
    let n = points.len();
    if n < 3 {
        hull.extend_from_slice(points);
        return;
    }
    // In raw (y-down) coordinates a positive cross product is a clockwise turn on screen.
    for &p in points.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower = hull.len() + 1;
    for &p in points.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    // For points sorted by x the chain runs clockwise on screen; reverse it,
    // keeping the first point.
    hull[1..].reverse();
}

/// The points that can be on the hull of a mask's set pixels: the leftmost
/// and rightmost set pixel of each row. Returns the total set-pixel count.
pub fn row_extremes(mask: &Frame<u8>, out: &mut Vec<Point2>) -> usize {
    out.clear();
    let mut count = 0;
    for y in 0..mask.height() {
        let row = mask.row(y);
        let Some(first) = first_set(row) else { continue };
        let last = last_set(row).unwrap_or(first);
        count += row[first..=last].iter().map(|&v| usize::from(v != 0)).sum::<usize>();
        out.push(Point2::new(first as f64, y as f64));
        if last != first {
            out.push(Point2::new(last as f64, y as f64));
        }
    }
    count
}

/// Chunk width of the byte scans: a chunk is skipped with one OR-reduction,
/// which vectorises (a plain `position` is a byte-at-a-time loop).
const SCAN: usize = 32;

/// Index of the first non-zero byte.
pub(crate) fn first_set(row: &[u8]) -> Option<usize> {
    let mut base = 0;
    for chunk in row.chunks(SCAN) {
        if chunk.iter().fold(0u8, |a, &b| a | b) != 0 {
            return chunk.iter().position(|&v| v != 0).map(|i| base + i);
        }
        base += chunk.len();
    }
    None
}

/// Index of the last non-zero byte.
fn last_set(row: &[u8]) -> Option<usize> {
    let mut end = row.len();
    for chunk in row.rchunks(SCAN) {
        end -= chunk.len();
        if chunk.iter().fold(0u8, |a, &b| a | b) != 0 {
            return chunk.iter().rposition(|&v| v != 0).map(|i| end + i);
        }
    }
    None
}

/// Signed area of a polygon by the shoelace formula, in raw (y-down)
/// coordinates: negative for counter-clockwise on screen.
pub fn signed_area(poly: &[Point2]) -> f64 {
    let n = poly.len();
    (0..n).map(|i| poly[i].cross(poly[(i + 1) % n])).sum::<f64>() * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_force_vertices(pts: &[Point2]) -> Vec<Point2> {
        // A point is a hull vertex iff it is not inside or on the hull of the others
        // (strictly extreme): some direction makes it the unique maximum.
        let mut out = Vec::new();
        let mut uniq = pts.to_vec();
        uniq.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        uniq.dedup();
        for &p in &uniq {
            let extreme = (0..720).any(|k| {
                let t = k as f64 * std::f64::consts::PI / 360.0 + 0.0013;
                let d = Point2::new(t.cos(), t.sin());
                uniq.iter().all(|&q| q == p || q.dot(d) < p.dot(d) - 1e-9)
            });
            if extreme {
                out.push(p);
            }
        }
        out
    }

    proptest! {
        #[test]
        fn hull_is_convex_ccw_and_holds_every_point(raw in proptest::collection::vec((0i32..12, 0i32..12), 1..40)) {
            let pts: Vec<Point2> = raw.iter().map(|&(x, y)| Point2::new(x as f64, y as f64)).collect();
            let hull = convex_hull(&mut pts.clone());
            if hull.len() >= 3 {
                prop_assert!(signed_area(&hull) < 0.0);
                let n = hull.len();
                for i in 0..n {
                    let (a, b) = (hull[i], hull[(i + 1) % n]);
                    for &p in &pts {
                        // Inside or on the boundary: not on the outer (screen-clockwise) side.
                        prop_assert!(cross(a, b, p) <= 0.0, "{p:?} outside edge {a:?}-{b:?}");
                    }
                    prop_assert!(cross(a, b, hull[(i + 2) % n]) < 0.0, "collinear vertex kept");
                }
            }
            let mut got = hull.clone();
            got.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
            let want = brute_force_vertices(&pts);
            if want.len() >= 3 {
                prop_assert_eq!(got, want);
            }
        }
    }

    proptest! {
        #[test]
        fn row_ordered_input_gives_the_same_hull(raw in proptest::collection::vec((0i32..12, 0i32..12), 1..40)) {
            let mut pts: Vec<Point2> = raw.iter().map(|&(x, y)| Point2::new(x as f64, y as f64)).collect();
            let want = convex_hull(&mut pts.clone());
            pts.sort_by(|a, b| a.y.total_cmp(&b.y).then(a.x.total_cmp(&b.x)));
            pts.dedup();
            let mut got = Vec::new();
            convex_hull_into(&mut pts, &mut got);
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn degenerate_sets() {
        assert!(convex_hull(&mut vec![]).is_empty());
        let p = Point2::new(3.0, 4.0);
        assert_eq!(convex_hull(&mut vec![p, p, p]), vec![p]);
        let line: Vec<Point2> = (0..5).map(|i| Point2::new(i as f64, 2.0 * i as f64)).collect();
        assert_eq!(convex_hull(&mut line.clone()), vec![line[0], line[4]]);
        let nan = Point2::new(f64::NAN, 0.0);
        assert_eq!(convex_hull(&mut vec![nan, p]), vec![p]);
    }

    #[test]
    fn row_extremes_keep_the_hull() {
        let mut m = Frame::filled(10, 6, 0u8);
        let set = [(2, 1), (5, 1), (7, 2), (3, 3), (4, 3), (8, 4), (1, 5)];
        for (x, y) in set {
            m.as_mut_slice()[y * 10 + x] = 255;
        }
        let mut ext = Vec::new();
        assert_eq!(row_extremes(&m, &mut ext), set.len());
        let mut all: Vec<Point2> = set.iter().map(|&(x, y)| Point2::new(x as f64, y as f64)).collect();
        assert_eq!(convex_hull(&mut ext), convex_hull(&mut all));
    }
}
