//! The bead's shape beyond one arc (issue #23), for the beadtrack tracker:
//!
//! - [`two_segments`]: a corner inside one frame's samples, the change point
//!   of a two-line model that explains the samples much better than one arc
//!   (the arc cuts a polyline's corner);
//! - [`Track`]: where the bead has been seen, so that a bead that closes on
//!   itself (a circumferential seam, a near-circle whose end crater is in
//!   the first view) ends where it meets its own start instead of being
//!   followed round again.
//!
//! Thesis section 6.1 names a better end of the bead as future work; the
//! thesis's tracker (4.2.4) stops on a short move only.

/// A corner: where the bead turns, and its heading after the turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// The corner point (workobject mm).
    pub at_mm: [f64; 2],
    /// The heading after it (rad).
    pub heading_rad: f64,
    /// The turn (rad, positive to the left).
    pub turn_rad: f64,
    /// How far past the corner the new leg was seen (mm).
    pub seen_mm: f64,
}

/// Reusable memory of [`two_segments`].
#[derive(Debug, Clone, Default)]
pub struct SegmentScratch(Vec<Sums>);

/// Running sums of points, for total-least-squares lines of any run.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: f64,
    x: f64,
    y: f64,
    xx: f64,
    yy: f64,
    xy: f64,
}

impl Sums {
    fn add(&mut self, p: [f64; 2]) {
        self.n += 1.0;
        self.x += p[0];
        self.y += p[1];
        self.xx += p[0] * p[0];
        self.yy += p[1] * p[1];
        self.xy += p[0] * p[1];
    }
    fn minus(&self, o: &Sums) -> Sums {
        Sums {
            n: self.n - o.n,
            x: self.x - o.x,
            y: self.y - o.y,
            xx: self.xx - o.xx,
            yy: self.yy - o.yy,
            xy: self.xy - o.xy,
        }
    }
    /// The line's centroid, unit direction and residual sum of squares.
    fn line(&self) -> ([f64; 2], [f64; 2], f64) {
        let (mx, my) = (self.x / self.n, self.y / self.n);
        let sxx = self.xx / self.n - mx * mx;
        let syy = self.yy / self.n - my * my;
        let sxy = self.xy / self.n - mx * my;
        let a = 0.5 * (sxx - syy);
        let root = (a * a + sxy * sxy).sqrt();
        let small = 0.5 * (sxx + syy) - root;
        let ang = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        ([mx, my], [ang.cos(), ang.sin()], (small * self.n).max(0.0))
    }
}

/// The intersection of two lines (point, direction), if they are not parallel.
fn intersect(p: [f64; 2], u: [f64; 2], q: [f64; 2], v: [f64; 2]) -> Option<[f64; 2]> {
    let den = u[0] * v[1] - u[1] * v[0];
    if den.abs() < 1e-9 {
        return None;
    }
    let t = ((q[0] - p[0]) * v[1] - (q[1] - p[1]) * v[0]) / den;
    Some([p[0] + t * u[0], p[1] + t * u[1]])
}

/// A corner in `points` (bead samples in order along the bead, mm): the
/// break that splits them into two straight runs of at least `min_run`
/// points each whose residuals are less than `gain` times those of one arc
/// (`arc_rss_mm2`), turned by at least `min_turn_rad`, meeting near the
/// break, with the arc's own scatter at least `2 × sigma_mm` (an arc that
/// fits needs no corner); with the two runs' residual sum of squares (mm²).
pub fn two_segments(
    points: &[[f64; 2]],
    arc_rss_mm2: f64,
    sigma_mm: f64,
    min_turn_rad: f64,
    min_run: usize,
    gain: f64,
    scratch: &mut SegmentScratch,
) -> Option<(Corner, f64)> {
    let n = points.len();
    if n < 2 * min_run || arc_rss_mm2 < 4.0 * sigma_mm * sigma_mm * n as f64 {
        return None;
    }
    let prefix = &mut scratch.0;
    prefix.clear();
    let mut acc = Sums::default();
    prefix.push(acc);
    for &p in points {
        acc.add(p);
        prefix.push(acc);
    }
    let mut best: Option<(f64, usize)> = None;
    for (b, pre) in prefix.iter().enumerate().take(n - min_run + 1).skip(min_run) {
        let (_, _, ra) = pre.line();
        let (_, _, rb) = acc.minus(pre).line();
        let rss = ra + rb;
        if best.is_none_or(|(r, _)| rss < r) {
            best = Some((rss, b));
        }
    }
    let (rss, b) = best?;
    if rss > gain * arc_rss_mm2 {
        return None;
    }
    let (ca, mut ua, _) = prefix[b].line();
    let (cb, mut ub, _) = acc.minus(&prefix[b]).line();
    // Directions along the bead.
    let along = |u: &mut [f64; 2], from: [f64; 2], to: [f64; 2]| {
        if u[0] * (to[0] - from[0]) + u[1] * (to[1] - from[1]) < 0.0 {
            *u = [-u[0], -u[1]];
        }
    };
    along(&mut ua, points[0], points[b - 1]);
    along(&mut ub, points[b], points[n - 1]);
    let turn = (ua[0] * ub[1] - ua[1] * ub[0]).atan2(ua[0] * ub[0] + ua[1] * ub[1]);
    if turn.abs() < min_turn_rad {
        return None;
    }
    let at = intersect(ca, ua, cb, ub)?;
    // The corner lies where the runs meet: within the gap between them (at
    // most 20 σ of it) and 20 σ (samples stop short of a sharp corner's
    // vertex by about half a bead width). Two runs that meet far away are a
    // crater's or a ripple's few samples, or stray ones past a gap, not a
    // corner.
    let (pa, pb) = (points[b - 1], points[b]);
    let dist = |p: [f64; 2]| (p[0] - at[0]).hypot(p[1] - at[1]);
    let reach = (pb[0] - pa[0]).hypot(pb[1] - pa[1]).min(20.0 * sigma_mm) + 20.0 * sigma_mm;
    if dist(pa) > reach || dist(pb) > reach {
        return None;
    }
    let last = points[n - 1];
    let seen_mm = (last[0] - at[0]) * ub[0] + (last[1] - at[1]) * ub[1];
    Some((Corner { at_mm: at, heading_rad: ub[1].atan2(ub[0]), turn_rad: turn, seen_mm }, rss))
}

/// Where the bead has been seen: points on a grid of `cell_mm` cells, each
/// with the camera's travel when it was first seen.
#[derive(Debug, Clone, Default)]
pub struct Track {
    cell_mm: f64,
    cells: std::collections::HashMap<(i64, i64), f64>,
    /// The first bead point tracked (the start).
    pub start_mm: Option<[f64; 2]>,
}

impl Track {
    /// An empty track with cells of `cell_mm` (about half the bead's width).
    pub fn new(cell_mm: f64) -> Track {
        let mut cells = std::collections::HashMap::default();
        // Room for metres of bead: a frame that follows the bead allocates nothing.
        cells.reserve(8192);
        Track { cell_mm: cell_mm.max(0.05), cells, start_mm: None }
    }

    /// Forgets everything, keeping the memory.
    pub fn clear(&mut self) {
        self.cells.clear();
        self.start_mm = None;
    }

    /// Whether nothing was seen yet.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The cell size (mm).
    pub fn cell_mm(&self) -> f64 {
        self.cell_mm
    }

    fn key(&self, p: [f64; 2]) -> (i64, i64) {
        ((p[0] / self.cell_mm).floor() as i64, (p[1] / self.cell_mm).floor() as i64)
    }

    /// Records `p`, seen after `travel_mm` of travel.
    pub fn add(&mut self, p: [f64; 2], travel_mm: f64) {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return;
        }
        if self.start_mm.is_none() {
            self.start_mm = Some(p);
        }
        let k = self.key(p);
        self.cells.entry(k).or_insert(travel_mm);
    }

    /// Whether `p` lies on bead seen before `before_mm` of travel (within
    /// one cell).
    pub fn seen_before(&self, p: [f64; 2], before_mm: f64) -> bool {
        let (i, j) = self.key(p);
        (-1..=1).any(|di| (-1..=1).any(|dj| self.cells.get(&(i + di, j + dj)).is_some_and(|&t| t < before_mm)))
    }

    /// Whether bead seen before `before_mm` of travel lies within
    /// `radius_mm` of `p` (to the cell), or the start does.
    pub fn near_before(&self, p: [f64; 2], before_mm: f64, radius_mm: f64) -> bool {
        if self.start_mm.is_some_and(|q| (p[0] - q[0]).hypot(p[1] - q[1]) <= radius_mm) {
            return true;
        }
        let (i, j) = self.key(p);
        let k = (radius_mm / self.cell_mm).ceil().clamp(1.0, 64.0) as i64;
        (-k..=k).any(|di| (-k..=k).any(|dj| self.cells.get(&(i + di, j + dj)).is_some_and(|&t| t < before_mm)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn polyline(turn_deg: f64, n: usize) -> Vec<[f64; 2]> {
        let t = turn_deg.to_radians();
        (0..n)
            .map(|k| {
                let s = k as f64 * 0.5 - 5.0;
                if s <= 0.0 { [s, 0.0] } else { [s * t.cos(), s * t.sin()] }
            })
            .collect()
    }

    #[test]
    fn a_corner_is_found_where_the_bead_turns() {
        for turn in [20.0, 40.0, 60.0] {
            let pts = polyline(turn, 21);
            // An arc through them leaves residuals of about a tenth of a mm or more.
            let (c, _) = two_segments(&pts, 0.5, 0.02, 10f64.to_radians(), 4, 0.3, &mut SegmentScratch::default())
                .expect("corner");
            assert!(c.at_mm[0].hypot(c.at_mm[1]) < 0.05, "{turn}: {c:?}");
            assert!((c.turn_rad.to_degrees() - turn).abs() < 0.5, "{turn}: {c:?}");
            assert!((c.heading_rad.to_degrees() - turn).abs() < 0.5);
        }
    }

    #[test]
    fn a_straight_or_well_fitted_run_has_no_corner() {
        let line: Vec<[f64; 2]> = (0..20).map(|k| [k as f64 * 0.5, 0.01 * ((k * 7) % 3) as f64]).collect();
        assert!(two_segments(&line, 0.5, 0.02, 10f64.to_radians(), 4, 0.3, &mut SegmentScratch::default()).is_none());
        // An arc that fits (residuals at the samples' own scatter) asks for no corner.
        assert!(
            two_segments(&polyline(40.0, 21), 21.0 * 0.02 * 0.02, 0.02, 0.1, 4, 0.3, &mut SegmentScratch::default())
                .is_none()
        );
    }

    /// Regression (random plate 1-0131, a line ending under a noisy crater):
    /// the last few samples, scattered across the tip, fitted a line that
    /// met the bead's 85 mm away; the "corner" sent the camera 18 mm past
    /// the end.
    #[test]
    fn runs_that_meet_far_from_the_break_are_no_corner() {
        let mut pts: Vec<[f64; 2]> = (0..30).map(|k| [k as f64 * 0.5, 0.0]).collect();
        // Four samples at the tip, nearly parallel to the bead but drifting sideways.
        pts.extend((0..4).map(|k| [15.0 + k as f64 * 0.5, 0.6 + 0.03 * k as f64]));
        assert!(two_segments(&pts, 2.0, 0.1, 1f64.to_radians(), 4, 0.3, &mut SegmentScratch::default()).is_none());
    }

    /// Regression (random plate 2-0122 cut a 41° corner by 7.6 mm): at the
    /// corner, the old leg's samples and a few stray ones 15 mm on past a gap
    /// made a "corner" 12 mm ahead, which sent the camera straight on.
    #[test]
    fn runs_across_a_wide_gap_are_no_corner() {
        let mut pts: Vec<[f64; 2]> = (0..30).map(|k| [k as f64 * 0.5, 0.0]).collect();
        let u = [40f64.to_radians().cos(), 40f64.to_radians().sin()];
        pts.extend((0..4).map(|k| [30.0 + 0.5 * k as f64 * u[0], 3.0 + 0.5 * k as f64 * u[1]]));
        assert!(two_segments(&pts, 20.0, 0.1, 10f64.to_radians(), 4, 0.3, &mut SegmentScratch::default()).is_none());
    }

    #[test]
    fn the_track_knows_what_was_seen_and_when() {
        let mut t = Track::new(1.0);
        t.add([0.0, 0.0], 0.0);
        t.add([10.0, 0.0], 10.0);
        assert!(t.seen_before([0.4, 0.3], 5.0));
        assert!(!t.seen_before([10.0, 0.0], 5.0));
        assert!(t.seen_before([10.0, 0.0], 11.0));
        assert!(!t.seen_before([5.0, 0.0], 100.0));
        assert_eq!(t.start_mm, Some([0.0, 0.0]));
        t.add([f64::NAN, 0.0], 1.0);
        t.clear();
        assert!(t.is_empty());
    }
}
