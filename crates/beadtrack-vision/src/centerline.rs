//! The bead's centreline inside one frame (a first step beyond the thesis,
//! issue #5): the thesis fits one rectangle to the hull of all edges
//! (section 4.2.2), which cuts curves and swallows spatter and scratches.
//! Here the bead mask is cut into slices across its main direction; in each
//! slice the run of bead pixels that continues the previous slice is kept
//! and its middle is a centreline sample, with the local width.

use beadtrack_core::{Frame, Point2};

use crate::moments;

/// One centreline sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CenterSample {
    /// Middle of the bead across this slice (pixels of the mask).
    pub point: Point2,
    /// Width of the bead across the slice (pixels).
    pub width_px: f64,
}

/// The centreline: samples ordered along `direction`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Centerline {
    /// Samples, in order of position along `direction`.
    pub samples: Vec<CenterSample>,
    /// Unit main direction of the bead region (image coordinates, y down).
    pub direction: Point2,
}

/// Reusable memory for [`centerline`].
#[derive(Debug, Default, Clone)]
pub struct CenterlineScratch {
    slices: Vec<Vec<f64>>,
}

/// Centreline of the set pixels of `mask`, in slices `step_px` apart.
///
/// Within a slice, set pixels are grouped into runs across the bead (a gap
/// wider than `max_gap_px` starts a new run). The first slice keeps its
/// widest run; each later slice keeps the run nearest the previous sample,
/// so a scratch or spatter beside the bead starts a run of its own and is
/// dropped. Runs narrower than `min_width_px` are ignored.
pub fn centerline(
    mask: &Frame<u8>,
    step_px: f64,
    max_gap_px: f64,
    min_width_px: f64,
    scratch: &mut CenterlineScratch,
) -> Centerline {
    let m = moments::mask_moments(mask);
    if m.area < 2.0 || step_px.is_nan() || step_px <= 0.0 {
        return Centerline::default();
    }
    let a = m.opencv_orientation_rad();
    let u = Point2::new(a.cos(), a.sin());
    let n = Point2::new(-u.y, u.x);
    // Project every set pixel on the main direction (t) and across it (l).
    let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for y in 0..mask.height() {
        for (x, &v) in mask.row(y).iter().enumerate() {
            if v != 0 {
                let t = x as f64 * u.x + y as f64 * u.y;
                t_min = t_min.min(t);
                t_max = t_max.max(t);
            }
        }
    }
    let n_slices = (((t_max - t_min) / step_px).floor() as usize + 1).min(1 << 16);
    scratch.slices.resize_with(n_slices, Vec::new);
    scratch.slices.iter_mut().for_each(Vec::clear);
    for y in 0..mask.height() {
        for (x, &v) in mask.row(y).iter().enumerate() {
            if v != 0 {
                let (px, py) = (x as f64, y as f64);
                let k = (((px * u.x + py * u.y) - t_min) / step_px) as usize;
                scratch.slices[k.min(n_slices - 1)].push(px * n.x + py * n.y);
            }
        }
    }
    let mut samples = Vec::new();
    let mut previous: Option<f64> = None;
    for (k, slice) in scratch.slices.iter_mut().enumerate() {
        if slice.is_empty() {
            continue;
        }
        slice.sort_by(f64::total_cmp);
        // Runs across the bead: [start, end] in l.
        let mut runs: Vec<(f64, f64)> = Vec::new();
        let mut start = slice[0];
        for w in slice.windows(2) {
            if w[1] - w[0] > max_gap_px {
                runs.push((start, w[0]));
                start = w[1];
            }
        }
        runs.push((start, slice[slice.len() - 1]));
        runs.retain(|(s, e)| e - s + 1.0 >= min_width_px);
        let chosen = match previous {
            None => runs.iter().copied().max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0))),
            Some(p) => runs.iter().copied().min_by(|a, b| {
                let da = (0.5 * (a.0 + a.1) - p).abs();
                let db = (0.5 * (b.0 + b.1) - p).abs();
                da.total_cmp(&db)
            }),
        };
        let Some((s, e)) = chosen else { continue };
        let l = 0.5 * (s + e);
        previous = Some(l);
        let t = t_min + (k as f64 + 0.5) * step_px;
        samples.push(CenterSample { point: u.scale(t).add(n.scale(l)), width_px: e - s + 1.0 });
    }
    Centerline { samples, direction: u }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(w: usize, h: usize, f: impl Fn(f64, f64) -> bool) -> Frame<u8> {
        Frame::from_vec(w, h, (0..w * h).map(|i| if f((i % w) as f64, (i / w) as f64) { 255 } else { 0 }).collect())
            .unwrap()
    }

    #[test]
    fn an_arc_band_gives_samples_on_its_axis() {
        // A band of width 24 px around a circle of radius 150 px centred below the image.
        let (cx, cy, r) = (160.0, 300.0, 150.0);
        let m = mask(320, 256, |x, y| ((x - cx).hypot(y - cy) - r).abs() < 12.0 && y < 240.0);
        let c = centerline(&m, 4.0, 2.0, 3.0, &mut CenterlineScratch::default());
        assert!(c.samples.len() > 40, "{}", c.samples.len());
        // Slices across a curved band are slanted near the ends; in the middle
        // third they cross it squarely.
        let mid: Vec<_> = c.samples.iter().filter(|s| (s.point.x - cx).abs() < 60.0).collect();
        assert!(mid.len() > 20);
        for s in &mid {
            let d = (s.point.x - cx).hypot(s.point.y - cy) - r;
            assert!(d.abs() < 1.0, "sample {:?} is {d:.2} px off the axis", s.point);
            // A slice crosses the band at the local slope: 24 px / cos(slope), plus one pixel.
            let cos = (cy - s.point.y).abs() / r;
            assert!((s.width_px - (24.0 / cos + 1.0)).abs() < 2.0, "width {} at {:?}", s.width_px, s.point);
        }
    }

    #[test]
    fn a_scratch_beside_the_bead_is_not_followed() {
        // A horizontal bead at y = 128 ± 10 and a thin scratch crossing at 30°.
        let m = mask(320, 256, |x, y| {
            (y - 128.0).abs() <= 10.0 || ((y - 40.0) - 0.577 * (x - 20.0)).abs() < 1.0 && x < 150.0
        });
        let c = centerline(&m, 4.0, 2.0, 3.0, &mut CenterlineScratch::default());
        for s in &c.samples {
            assert!((s.point.y - 128.0).abs() < 1.5, "sample {:?} left the bead", s.point);
        }
        assert!(c.samples.len() > 70);
    }

    #[test]
    fn an_empty_mask_gives_no_samples() {
        let m = Frame::filled(10, 10, 0u8);
        assert!(centerline(&m, 4.0, 2.0, 3.0, &mut CenterlineScratch::default()).samples.is_empty());
    }
}
