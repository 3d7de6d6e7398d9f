//! Property tests of the hull and the minimum-area rectangle against
//! independent references: `geo`'s MinimumRotatedRect and a brute force.

#![allow(clippy::unwrap_used, clippy::panic)] // tests: a failed read is a failed test

use beadtrack_core::Point2;
use beadtrack_vision::{hull, rect};
use geo::{Area, ConvexHull, MinimumRotatedRect, MultiPoint, Point};
use proptest::prelude::*;

fn area(c: &[Point2; 4]) -> f64 {
    c[0].distance(c[1]) * c[1].distance(c[2])
}

/// Brute force in f64: for each pair of points, the rectangle aligned with
/// the direction between them. The optimum has an edge along a hull edge, whose
/// endpoints are input points, so this finds it.
fn brute_force_area(p: &[Point2]) -> f64 {
    let mut best = f64::INFINITY;
    for a in p {
        for b in p {
            let d = b.sub(*a);
            let n = d.norm();
            if n == 0.0 {
                continue;
            }
            let (u, v) = (d.scale(1.0 / n), Point2::new(-d.y / n, d.x / n));
            let (mut lo_u, mut hi_u, mut lo_v, mut hi_v) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for q in p {
                let (su, sv) = (q.dot(u), q.dot(v));
                lo_u = lo_u.min(su);
                hi_u = hi_u.max(su);
                lo_v = lo_v.min(sv);
                hi_v = hi_v.max(sv);
            }
            best = best.min((hi_u - lo_u) * (hi_v - lo_v));
        }
    }
    best
}

fn point_sets() -> impl Strategy<Value = Vec<Point2>> {
    prop::collection::vec((0.0f64..400.0, 0.0f64..300.0), 3..40)
        .prop_map(|v| v.into_iter().map(|(x, y)| Point2::new(x, y)).collect())
}

fn pixel_sets() -> impl Strategy<Value = Vec<Point2>> {
    prop::collection::vec((0i32..12, 0i32..12), 1..30)
        .prop_map(|v| v.into_iter().map(|(x, y)| Point2::new(f64::from(x), f64::from(y))).collect())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, .. ProptestConfig::default() })]

    #[test]
    fn min_area_rect_is_the_exact_optimum(pts in point_sets()) {
        let h = hull::convex_hull(&mut pts.clone());
        prop_assume!(h.len() >= 3);
        let ours = area(&rect::min_area_rect(&h).unwrap());
        let exact = brute_force_area(&pts);
        prop_assert!((ours - exact).abs() <= 1e-9 * exact, "ours {ours} exact {exact}");
        let mp: MultiPoint<f64> = pts.iter().map(|p| Point::new(p.x, p.y)).collect();
        let geo_area = mp.minimum_rotated_rect().unwrap().unsigned_area();
        prop_assert!((ours - geo_area).abs() <= 1e-9 * geo_area, "ours {ours} geo {geo_area}");
        // Every input point lies in the rectangle.
        let c = rect::min_area_rect(&h).unwrap();
        for p in &pts {
            for i in 0..4 {
                let (a, b) = (c[i], c[(i + 1) % 4]);
                let side = b.sub(a).cross(p.sub(a)) * b.sub(a).cross(c[(i + 2) % 4].sub(a)).signum();
                prop_assert!(side >= -1e-7 * b.sub(a).norm(), "{p:?} outside {c:?}");
            }
        }
    }

    #[test]
    fn hull_matches_geo_on_pixel_grids(pts in pixel_sets()) {
        let ours = hull::convex_hull(&mut pts.clone());
        let mp: MultiPoint<f64> = pts.iter().map(|p| Point::new(p.x, p.y)).collect();
        let theirs = mp.convex_hull();
        let mut tv: Vec<(f64, f64)> = theirs.exterior().points().map(|p| (p.x(), p.y())).collect();
        tv.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        tv.dedup();
        // geo keeps collinear points on the hull; ours keeps strict vertices only.
        let mut ov: Vec<(f64, f64)> = ours.iter().map(|p| (p.x, p.y)).collect();
        ov.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        for v in &ov {
            prop_assert!(tv.contains(v), "{v:?} not on geo's hull {tv:?}");
        }
        let ours_area = hull::signed_area(&ours).abs();
        prop_assert!((ours_area - theirs.unsigned_area()).abs() < 1e-9);
    }
}
