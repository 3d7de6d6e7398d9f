//! Bead centrelines in plate millimetres: straight lines, polylines, smooth
//! splines and circular arcs, with exact nearest-point queries (the ground
//! truth of thesis section 5.2: "the part of the bead closest to the centre of
//! the image").

use serde::{Deserialize, Serialize};

/// A 2-D point in plate millimetres.
pub type Mm = [f64; 2];

/// A bead's centreline, as written in a scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum PathSpec {
    /// A straight bead from `from` to `to`.
    Line {
        /// Start (mm).
        from: Mm,
        /// End (mm).
        to: Mm,
    },
    /// Straight pieces through `points`, in order.
    Polyline {
        /// Vertices (mm), at least 2.
        points: Vec<Mm>,
    },
    /// A smooth curve through `points` (centripetal Catmull-Rom).
    Spline {
        /// Points the curve passes through (mm), at least 2.
        points: Vec<Mm>,
    },
    /// A circular arc from `start_deg` to `end_deg` (either direction).
    Arc {
        /// Centre (mm).
        center: Mm,
        /// Radius (mm).
        radius_mm: f64,
        /// Start angle, degrees from +x towards +y.
        start_deg: f64,
        /// End angle (degrees).
        end_deg: f64,
    },
}

/// Spline sampling step (mm); the sampled polyline *is* the bead, for both
/// rendering and ground truth, so the two always agree.
const SPLINE_STEP_MM: f64 = 0.05;

/// A bead centreline ready for queries.
#[derive(Debug, Clone, PartialEq)]
pub enum BeadPath {
    /// Vertices and the arclength at each vertex.
    Polyline {
        /// Vertices (mm).
        points: Vec<Mm>,
        /// Arclength at each vertex (mm), starting at 0.
        s: Vec<f64>,
    },
    /// An exact arc.
    Arc {
        /// Centre (mm).
        center: Mm,
        /// Radius (mm).
        radius_mm: f64,
        /// Start angle (radians).
        start: f64,
        /// Signed sweep (radians).
        sweep: f64,
    },
}

/// The nearest point of a path to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// Distance from the query point (mm).
    pub distance_mm: f64,
    /// Arclength of the nearest point from the start (mm).
    pub s_mm: f64,
    /// The nearest point (mm).
    pub point: Mm,
    /// Unit tangent there, in the direction of travel.
    pub tangent: Mm,
}

fn sub(a: Mm, b: Mm) -> Mm {
    [a[0] - b[0], a[1] - b[1]]
}
fn dot(a: Mm, b: Mm) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
fn norm(a: Mm) -> f64 {
    a[0].hypot(a[1])
}

impl PathSpec {
    /// Checks the geometry; the error names the problem.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |p: &Mm| p[0].is_finite() && p[1].is_finite();
        match self {
            PathSpec::Line { from, to } => {
                if !finite(from) || !finite(to) {
                    return Err("line end points must be finite".into());
                }
                if from == to {
                    return Err("line has zero length (from == to)".into());
                }
            }
            PathSpec::Polyline { points } | PathSpec::Spline { points } => {
                if points.len() < 2 {
                    return Err(format!("needs at least 2 points, got {}", points.len()));
                }
                if !points.iter().all(finite) {
                    return Err("points must be finite".into());
                }
                if points.windows(2).any(|w| w[0] == w[1]) {
                    return Err("two consecutive points are equal".into());
                }
            }
            PathSpec::Arc { center, radius_mm, start_deg, end_deg } => {
                if !finite(center) || !start_deg.is_finite() || !end_deg.is_finite() {
                    return Err("arc centre and angles must be finite".into());
                }
                if !(radius_mm.is_finite() && *radius_mm > 0.0) {
                    return Err(format!("radius_mm must be > 0, got {radius_mm}"));
                }
                if start_deg == end_deg {
                    return Err("arc has zero sweep (start_deg == end_deg)".into());
                }
            }
        }
        Ok(())
    }

    /// The queryable path. Call [`PathSpec::validate`] first.
    pub fn build(&self) -> BeadPath {
        match self {
            PathSpec::Line { from, to } => BeadPath::polyline(vec![*from, *to]),
            PathSpec::Polyline { points } => BeadPath::polyline(points.clone()),
            PathSpec::Spline { points } => BeadPath::polyline(catmull_rom(points)),
            PathSpec::Arc { center, radius_mm, start_deg, end_deg } => BeadPath::Arc {
                center: *center,
                radius_mm: *radius_mm,
                start: start_deg.to_radians(),
                sweep: (end_deg - start_deg).to_radians(),
            },
        }
    }
}

/// Centripetal Catmull-Rom through `p`, sampled about every [`SPLINE_STEP_MM`].
fn catmull_rom(p: &[Mm]) -> Vec<Mm> {
    if p.len() < 3 {
        return p.to_vec();
    }
    let n = p.len();
    let get = |i: isize| -> Mm {
        if i < 0 {
            [2.0 * p[0][0] - p[1][0], 2.0 * p[0][1] - p[1][1]]
        } else if i as usize >= n {
            [2.0 * p[n - 1][0] - p[n - 2][0], 2.0 * p[n - 1][1] - p[n - 2][1]]
        } else {
            p[i as usize]
        }
    };
    let mut out = vec![p[0]];
    for i in 0..n - 1 {
        let (p0, p1, p2, p3) = (get(i as isize - 1), p[i], p[i + 1], get(i as isize + 2));
        let knot = |a: Mm, b: Mm| norm(sub(b, a)).sqrt().max(1e-9);
        let (t1, t2, t3) = (knot(p0, p1), knot(p1, p2), knot(p2, p3));
        let (t1, t2, t3) = (t1, t1 + t2, t1 + t2 + t3);
        let steps = ((norm(sub(p2, p1)) / SPLINE_STEP_MM).ceil() as usize).max(1);
        for k in 1..=steps {
            let t = t1 + (t2 - t1) * k as f64 / steps as f64;
            let lerp = |a: Mm, b: Mm, ta: f64, tb: f64| {
                let (wa, wb) = ((tb - t) / (tb - ta), (t - ta) / (tb - ta));
                [wa * a[0] + wb * b[0], wa * a[1] + wb * b[1]]
            };
            let a1 = lerp(p0, p1, 0.0, t1);
            let a2 = lerp(p1, p2, t1, t2);
            let a3 = lerp(p2, p3, t2, t3);
            let b1 = lerp(a1, a2, 0.0, t2);
            let b2 = lerp(a2, a3, t1, t3);
            out.push(lerp(b1, b2, t1, t2));
        }
    }
    out
}

impl BeadPath {
    fn polyline(points: Vec<Mm>) -> BeadPath {
        let mut s = Vec::with_capacity(points.len());
        let mut acc = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                acc += norm(sub(*p, points[i - 1]));
            }
            s.push(acc);
        }
        BeadPath::Polyline { points, s }
    }

    /// Length (mm).
    pub fn length_mm(&self) -> f64 {
        match self {
            BeadPath::Polyline { s, .. } => s.last().copied().unwrap_or(0.0),
            BeadPath::Arc { radius_mm, sweep, .. } => radius_mm * sweep.abs(),
        }
    }

    /// The point at arclength `s_mm` (clamped to the path).
    pub fn point_at(&self, s_mm: f64) -> Mm {
        match self {
            BeadPath::Polyline { points, s } => {
                let s_mm = s_mm.clamp(0.0, self.length_mm());
                let i = s.partition_point(|&v| v <= s_mm).clamp(1, points.len() - 1);
                let (a, b) = (points[i - 1], points[i]);
                let len = s[i] - s[i - 1];
                let t = if len > 0.0 { (s_mm - s[i - 1]) / len } else { 0.0 };
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
            }
            BeadPath::Arc { center, radius_mm, start, sweep } => {
                let a = start + sweep.signum() * (s_mm.clamp(0.0, self.length_mm()) / radius_mm);
                [center[0] + radius_mm * a.cos(), center[1] + radius_mm * a.sin()]
            }
        }
    }

    /// The straight pieces of the path (an arc is split into chords of at
    /// most `max_chord_mm`), each with the arclength of its start.
    pub fn pieces(&self, max_chord_mm: f64) -> Vec<(Mm, Mm, f64)> {
        match self {
            BeadPath::Polyline { points, s } => points.windows(2).zip(s).map(|(w, &s0)| (w[0], w[1], s0)).collect(),
            BeadPath::Arc { .. } => {
                let len = self.length_mm();
                let n = ((len / max_chord_mm.max(1e-3)).ceil() as usize).max(1);
                (0..n)
                    .map(|i| {
                        let (s0, s1) = (len * i as f64 / n as f64, len * (i + 1) as f64 / n as f64);
                        (self.point_at(s0), self.point_at(s1), s0)
                    })
                    .collect()
            }
        }
    }

    /// The nearest point of the path to `q`.
    pub fn nearest(&self, q: Mm) -> Nearest {
        match self {
            BeadPath::Polyline { points, s } => {
                let mut best = Nearest { distance_mm: f64::INFINITY, s_mm: 0.0, point: points[0], tangent: [1.0, 0.0] };
                for (i, w) in points.windows(2).enumerate() {
                    let (a, b) = (w[0], w[1]);
                    let ab = sub(b, a);
                    let len2 = dot(ab, ab);
                    let t = if len2 > 0.0 { (dot(sub(q, a), ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
                    let p = [a[0] + t * ab[0], a[1] + t * ab[1]];
                    let d = norm(sub(q, p));
                    if d < best.distance_mm {
                        let len = len2.sqrt();
                        best = Nearest {
                            distance_mm: d,
                            s_mm: s[i] + t * len,
                            point: p,
                            tangent: if len > 0.0 { [ab[0] / len, ab[1] / len] } else { [1.0, 0.0] },
                        };
                    }
                }
                best
            }
            BeadPath::Arc { center, radius_mm, start, sweep } => {
                let v = sub(q, *center);
                let ang = v[1].atan2(v[0]);
                // Angle from the start, in the sweep's direction, in [0, 2π).
                let rel = ((ang - start) * sweep.signum()).rem_euclid(std::f64::consts::TAU);
                let end_rel = sweep.abs();
                let rel = if rel <= end_rel {
                    rel
                } else if rel - end_rel < std::f64::consts::TAU - rel {
                    end_rel
                } else {
                    0.0
                };
                let s_mm = rel * radius_mm;
                let point = self.point_at(s_mm);
                let a = start + sweep.signum() * rel;
                let sg = sweep.signum();
                Nearest { distance_mm: norm(sub(q, point)), s_mm, point, tangent: [-a.sin() * sg, a.cos() * sg] }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_offset_is_the_perpendicular_distance() {
        let p = PathSpec::Line { from: [10.0, 20.0], to: [110.0, 20.0] }.build();
        let n = p.nearest([40.0, 23.5]);
        assert!((n.distance_mm - 3.5).abs() < 1e-12);
        assert!((n.s_mm - 30.0).abs() < 1e-12);
        assert_eq!(p.length_mm(), 100.0);
        // Past the end the nearest point is the end itself.
        let n = p.nearest([120.0, 20.0]);
        assert!((n.distance_mm - 10.0).abs() < 1e-12 && n.s_mm == 100.0);
    }

    #[test]
    fn arc_offset_is_radius_minus_distance_to_centre() {
        let p = PathSpec::Arc { center: [50.0, 50.0], radius_mm: 30.0, start_deg: 0.0, end_deg: 90.0 }.build();
        let q = [50.0 + 20.0 * 45f64.to_radians().cos(), 50.0 + 20.0 * 45f64.to_radians().sin()];
        let n = p.nearest(q);
        assert!((n.distance_mm - 10.0).abs() < 1e-9);
        assert!((n.s_mm - 30.0 * std::f64::consts::FRAC_PI_4).abs() < 1e-9);
        assert!((p.length_mm() - 30.0 * std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Beyond the arc's end the nearest point is the end point (50, 80).
        let n = p.nearest([20.0, 90.0]);
        assert!((n.point[0] - 50.0).abs() < 1e-9 && (n.point[1] - 80.0).abs() < 1e-9, "{n:?}");
        // A clockwise arc has the same geometry.
        let cw = PathSpec::Arc { center: [50.0, 50.0], radius_mm: 30.0, start_deg: 90.0, end_deg: 0.0 }.build();
        assert!((cw.nearest(q).distance_mm - 10.0).abs() < 1e-9);
    }

    #[test]
    fn spline_passes_through_its_points_and_is_smooth() {
        let pts = vec![[0.0, 0.0], [30.0, 10.0], [60.0, -10.0], [90.0, 0.0]];
        let p = PathSpec::Spline { points: pts.clone() }.build();
        for q in &pts {
            assert!(p.nearest(*q).distance_mm < 1e-9);
        }
        if let BeadPath::Polyline { points, .. } = &p {
            let turn = points.windows(3).map(|w| {
                let (a, b) = (sub(w[1], w[0]), sub(w[2], w[1]));
                (a[0] * b[1] - a[1] * b[0]).atan2(dot(a, b)).abs()
            });
            assert!(turn.fold(0.0, f64::max) < 0.05, "no kinks");
        }
    }

    #[test]
    fn bad_paths_are_rejected() {
        assert!(PathSpec::Line { from: [1.0, 1.0], to: [1.0, 1.0] }.validate().is_err());
        assert!(PathSpec::Polyline { points: vec![[0.0, 0.0]] }.validate().is_err());
        assert!(
            PathSpec::Arc { center: [0.0, 0.0], radius_mm: -1.0, start_deg: 0.0, end_deg: 10.0 }.validate().is_err()
        );
    }
}
