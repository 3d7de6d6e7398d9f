//! The bead's geometry along its length, measured on the mosaic: at a
//! station every `step_mm` along a guide (the tracker's axis points, or the
//! camera's path), a grey-level profile across the guide is read for the
//! bead's ridge (`beadtrack_vision::profile`, the reading the beadtrack
//! tracker makes per frame, beyond thesis section 4.2.2), giving the
//! centreline point and the width between the ridge's half-height
//! crossings. The centreline's deviation is taken from the least-squares
//! line through it. A station where no ridge stands out is a gap.

use beadtrack_vision::profile::{FeatureKind, ProfileScratch, features_into};
use serde::{Deserialize, Serialize};

use crate::Mosaic;

/// How to measure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeometryConfig {
    /// Distance between stations along the guide, mm.
    pub step_mm: f64,
    /// A profile reaches this far either side of the guide, mm.
    pub half_span_mm: f64,
    /// The bead's expected width, mm (the window of the ridge response).
    pub width_mm: f64,
    /// The smallest ridge contrast that counts as bead, counts.
    pub min_contrast: f64,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        GeometryConfig { step_mm: 1.0, half_span_mm: 10.0, width_mm: 5.0, min_contrast: 50.0 }
    }
}

/// One station along the bead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Station {
    /// Distance along the guide, mm.
    pub s_mm: f64,
    /// The guide point, plate mm.
    pub guide_mm: [f64; 2],
    /// The bead's centre across the guide, plate mm; `None`: no bead found (a gap, or outside the map).
    pub centre_mm: Option<[f64; 2]>,
    /// Width between the ridge's half-height crossings, mm.
    pub width_mm: Option<f64>,
    /// The ridge's contrast against its flanks, counts.
    pub contrast: Option<f64>,
    /// Signed distance of the centre from the reference line, mm (left of travel positive).
    pub deviation_mm: Option<f64>,
    /// Whether the map covers the station (else nothing can be said of it).
    pub covered: bool,
}

/// The bead along its length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeadGeometry {
    /// The stations, in order along the guide.
    pub stations: Vec<Station>,
    /// The reference line of the deviations: a point on it and its unit direction, plate mm.
    pub reference: Option<([f64; 2], [f64; 2])>,
    /// The first and last centre found, plate mm.
    pub start_mm: Option<[f64; 2]>,
    /// See `start_mm`.
    pub end_mm: Option<[f64; 2]>,
}

impl BeadGeometry {
    /// The centreline: the centres found, in order.
    pub fn centreline_mm(&self) -> Vec<[f64; 2]> {
        self.stations.iter().filter_map(|s| s.centre_mm).collect()
    }
}

/// Points every `step` along the polyline `guide`, with the unit tangent there.
fn resample(guide: &[[f64; 2]], step: f64) -> Vec<(f64, [f64; 2], [f64; 2])> {
    let mut out = Vec::new();
    let pts: Vec<[f64; 2]> = guide.iter().copied().filter(|p| p[0].is_finite() && p[1].is_finite()).collect();
    if pts.len() < 2 {
        return out;
    }
    let mut seg_start = 0.0;
    let mut next = 0.0;
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len < 1e-9 {
            continue;
        }
        let t = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        while next <= seg_start + len {
            let f = (next - seg_start) / len;
            out.push((next, [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], t));
            next += step;
        }
        seg_start += len;
    }
    out
}

/// Measures the bead on `mosaic` along `guide` (plate mm): once along the
/// guide, then again along the centreline found, its median over 5
/// stations, so that the profiles cross the bead square to it where it
/// curves between the guide's vertices. The second pass knows the bead's
/// width (the first pass's median): it takes the ridge nearest the
/// centreline and looks for each edge only within 0.25 to 0.8 widths of
/// the centre, so that spatter beside the bead is not taken for its edge.
pub fn measure(mosaic: &Mosaic, guide: &[[f64; 2]], cfg: &GeometryConfig) -> BeadGeometry {
    let first = measure_along(mosaic, guide, cfg, None);
    let centres = first.centreline_mm();
    if centres.len() < 5 {
        return first;
    }
    // Each centre's offset from the chord of its neighbours two stations
    // away: the median over 5 stations drops a centre pulled off by
    // spatter, the mean over 5 then smooths.
    let robust: Vec<[f64; 2]> = window5(&centres, |w, k| {
        let mut v: Vec<(f64, [f64; 2])> = w.iter().map(|p| (p[0] + p[1], *p)).collect();
        // Along a line, the middle point of 5 by their lateral offset from the chord.
        let (a, b) = (w[0], w[4]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy).max(1e-9);
        for (key, p) in &mut v {
            *key = ((p[0] - a[0]) * -dy + (p[1] - a[1]) * dx) / len;
        }
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
        // The median's lateral offset, at the middle station's place along.
        let lateral = v[2].0 - ((w[k][0] - a[0]) * -dy + (w[k][1] - a[1]) * dx) / len;
        [w[k][0] - lateral * dy / len, w[k][1] + lateral * dx / len]
    });
    let smooth: Vec<[f64; 2]> =
        window5(&robust, |w, _| [w.iter().map(|p| p[0]).sum::<f64>() / 5.0, w.iter().map(|p| p[1]).sum::<f64>() / 5.0]);
    let mut widths: Vec<f64> = first.stations.iter().filter_map(|s| s.width_mm).collect();
    widths.sort_by(f64::total_cmp);
    measure_along(mosaic, &smooth, cfg, widths.get(widths.len() / 2).copied())
}

/// `f` over each point's window of 5 (and the point's index in it); the
/// two points at either end stay where they are, so the line keeps its length.
fn window5(pts: &[[f64; 2]], f: impl Fn(&[[f64; 2]], usize) -> [f64; 2]) -> Vec<[f64; 2]> {
    (0..pts.len()).map(|k| if k < 2 || k + 2 >= pts.len() { pts[k] } else { f(&pts[k - 2..k + 3], 2) }).collect()
}

fn measure_along(
    mosaic: &Mosaic,
    guide: &[[f64; 2]],
    cfg: &GeometryConfig,
    known_width_mm: Option<f64>,
) -> BeadGeometry {
    let step = if cfg.step_mm.is_finite() && cfg.step_mm > 0.0 { cfg.step_mm } else { 1.0 };
    let m = mosaic.mm_per_px;
    let n = ((cfg.half_span_mm.max(m) / m).round() as usize).min(100_000);
    let width_samples = (cfg.width_mm / m).max(2.0);
    let mut scratch = ProfileScratch::default();
    let mut found = Vec::new();
    let mut profile = Vec::with_capacity(2 * n + 1);
    let mut stations = Vec::new();
    for (s_mm, g, t) in resample(guide, step) {
        let normal = [-t[1], t[0]];
        profile.clear();
        // Each sample is the median of seven, 0.2 mm apart along the bead:
        // a spatter bead (under 0.5 mm across) beside the edge falls in
        // three of them at most and is dropped; the edge's own wander (mm
        // long) is kept.
        profile.extend((0..=2 * n).map(|k| {
            let d = (k as f64 - n as f64) * m;
            let mut v = [f32::NAN; 7];
            for (j, a) in [-0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6].into_iter().enumerate() {
                let q = [g[0] + d * normal[0] + a * t[0], g[1] + d * normal[1] + a * t[1]];
                v[j] = mosaic.sample(q).map_or(f32::NAN, |x| x as f32);
            }
            if v.iter().any(|x| x.is_nan()) {
                return v[3];
            }
            v.sort_by(f32::total_cmp);
            v[3]
        }));
        features_into(&profile, width_samples, cfg.min_contrast, &mut scratch, &mut found);
        // The strongest ridge, the nearer the guide on a tie; knowing the
        // width, the strongest within half a width of the guide.
        let ridges = found.iter().filter(|f| f.kind == FeatureKind::Ridge);
        let best = match known_width_mm {
            Some(w) => ridges
                .filter(|f| (f.position - n as f64).abs() * m <= 0.5 * w)
                .max_by(|a, b| a.contrast.total_cmp(&b.contrast))
                .copied(),
            None => ridges
                .max_by(|a, b| {
                    a.contrast
                        .total_cmp(&b.contrast)
                        .then((b.position - n as f64).abs().total_cmp(&(a.position - n as f64).abs()))
                })
                .copied(),
        };
        let covered = profile[n].is_finite();
        let mut st =
            Station { s_mm, guide_mm: g, centre_mm: None, width_mm: None, contrast: None, deviation_mm: None, covered };
        if let Some(f) = best
            && let Some((left, right)) = match known_width_mm {
                Some(w) => edges(&profile, f.position, (0.3 * w / m, 0.7 * w / m)),
                None => {
                    let width = f.width.max(width_samples);
                    edges(&profile, f.position, (0.0, 1.5 * width))
                }
            }
        {
            let d = (0.5 * (left + right) - n as f64) * m;
            st.centre_mm = Some([g[0] + d * normal[0], g[1] + d * normal[1]]);
            st.width_mm = Some((right - left) * m);
            st.contrast = Some(f.contrast);
        }
        stations.push(st);
    }
    let centres: Vec<[f64; 2]> = stations.iter().filter_map(|s| s.centre_mm).collect();
    let reference = fit_line(&centres);
    if let Some((p, dir)) = reference {
        for s in &mut stations {
            s.deviation_mm = s.centre_mm.map(|c| dir[0] * (c[1] - p[1]) - dir[1] * (c[0] - p[0]));
        }
    }
    BeadGeometry { reference, start_mm: centres.first().copied(), end_mm: centres.last().copied(), stations }
}

/// The bead's edges either side of a ridge at `centre`: the steepest rise
/// before it and the steepest fall after it (the profile's slope over ±2
/// samples, refined by a parabola through the peak), searched from
/// `within.0` to `within.1` samples off the centre. Edge to edge is the
/// bead's width whatever the shape of its crown; the half-height width of
/// a domed crown falls short of it.
fn edges(profile: &[f32], centre: f64, within: (f64, f64)) -> Option<(f64, f64)> {
    let n = profile.len();
    let slope = |k: usize| -> Option<f64> {
        if k < 2 || k + 2 >= n {
            return None;
        }
        let (a, b) = (
            f64::from(profile[k - 2]) + f64::from(profile[k - 1]),
            f64::from(profile[k + 1]) + f64::from(profile[k + 2]),
        );
        let v = (b - a) / 6.0;
        v.is_finite().then_some(v)
    };
    let c = centre.round().clamp(0.0, (n - 1) as f64) as usize;
    let (near, reach) = (within.0.max(0.0).floor() as usize, within.1.ceil() as usize);
    let peak = |range: std::ops::RangeInclusive<usize>, sign: f64| -> Option<f64> {
        let (mut best, mut at) = (0.0, None);
        for k in range {
            if let Some(v) = slope(k)
                && sign * v > best
            {
                (best, at) = (sign * v, Some(k));
            }
        }
        let k = at?;
        // A parabola through the slope's peak and its neighbours.
        let (l, r) = (slope(k - 1).map(|v| sign * v), slope(k + 1).map(|v| sign * v));
        let off = match (l, r) {
            (Some(l), Some(r)) if l + r < 2.0 * best => (0.5 * (l - r) / (l - 2.0 * best + r)).clamp(-0.5, 0.5),
            _ => 0.0,
        };
        Some(k as f64 + off)
    };
    let left = peak(c.saturating_sub(reach)..=c.saturating_sub(near), 1.0)?;
    let right = peak((c + near).min(n - 1)..=(c + reach).min(n - 1), -1.0)?;
    (right > left).then_some((left, right))
}

/// The total-least-squares line through `pts`: a point and a unit direction
/// pointing from the first point towards the last.
fn fit_line(pts: &[[f64; 2]]) -> Option<([f64; 2], [f64; 2])> {
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let c = [pts.iter().map(|p| p[0]).sum::<f64>() / n, pts.iter().map(|p| p[1]).sum::<f64>() / n];
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (x, y) = (p[0] - c[0], p[1] - c[1]);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let mut dir = [angle.cos(), angle.sin()];
    let (first, last) = (pts[0], pts[pts.len() - 1]);
    if dir[0] * (last[0] - first[0]) + dir[1] * (last[1] - first[1]) < 0.0 {
        dir = [-dir[0], -dir[1]];
    }
    Some((c, dir))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;
    use beadtrack_core::Frame;

    /// A map of a straight bead along y = 20 + 0.1 x, 4 mm wide, with a gap from x = 30 to 36 mm.
    fn bead_map() -> Mosaic {
        let m = 0.1;
        let (w, h) = (600, 400);
        let mut image = Frame::<u16>::filled(w, h, 0);
        for j in 0..h {
            for i in 0..w {
                let (x, y) = (i as f64 * m, j as f64 * m);
                let d = ((y - 20.0 - 0.1 * x) / 1.01f64.sqrt()).abs();
                let bead =
                    if (30.0..36.0).contains(&x) { 0.0 } else { 3000.0 * (1.0 - ((d - 1.8) / 0.4).clamp(0.0, 1.0)) };
                image.as_mut_slice()[j * w + i] = (6000.0 + bead) as u16;
            }
        }
        Mosaic {
            image,
            covered: Frame::filled(w, h, 1),
            mm_per_px: m,
            origin_mm: [0.0, 0.0],
            frames: 1,
            placement: Vec::new(),
            footprints_mm: Vec::new(),
        }
    }

    #[test]
    fn centre_width_deviation_and_gap_of_a_straight_bead() {
        let map = bead_map();
        // The guide wanders up to 1.5 mm off the bead, as a camera path does.
        let guide: Vec<[f64; 2]> =
            (0..=55).map(|x| x as f64).map(|x| [x, 20.0 + 0.1 * x + 1.5 * (x / 9.0).sin()]).collect();
        let g = measure(&map, &guide, &GeometryConfig { width_mm: 4.0, ..Default::default() });
        assert!(g.stations.len() > 50);
        for s in &g.stations {
            let x = s.guide_mm[0];
            if (31.0..35.0).contains(&x) {
                assert!(s.centre_mm.is_none(), "a bead found in the gap at {x}");
            } else if (3.0..28.0).contains(&x) || (38.0..52.0).contains(&x) {
                let c = s.centre_mm.unwrap_or_else(|| panic!("no bead at {x}"));
                let off = (c[1] - 20.0 - 0.1 * c[0]) / 1.01f64.sqrt();
                assert!(off.abs() < 0.1, "centre {off} mm off at {x}");
                assert!((s.width_mm.unwrap() - 4.0).abs() < 0.3, "width {:?} at {x}", s.width_mm);
                assert!(s.deviation_mm.unwrap().abs() < 0.1, "deviation {:?}", s.deviation_mm);
            }
        }
        let (_, dir) = g.reference.unwrap();
        assert!((dir[1] / dir[0] - 0.1).abs() < 0.005, "{dir:?}");
        assert!(g.start_mm.unwrap()[0] < 2.0 && g.end_mm.unwrap()[0] > 53.0, "{:?} {:?}", g.start_mm, g.end_mm);
    }
}
