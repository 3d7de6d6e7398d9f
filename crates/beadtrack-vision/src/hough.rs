//! Hough transform, peak picking and line segments with MATLAB's semantics
//! (`hough`, `houghpeaks`, `houghlines`; thesis section 4.1.6).
//!
//! - θ runs from −90° up to (not including) 90° in `theta_resolution_deg`
//!   steps; ρ = x cos θ + y sin θ with 0-based x (column) and y (row), over
//!   `[-q, q]·rho_res` where `q = ceil(hypot(w − 1, h − 1) / rho_res)`.
//! - Peaks: the largest remaining cell (first in column-major order on ties,
//!   as MATLAB's `max(H(:))`), kept if `>= threshold`; its neighbourhood is
//!   zeroed, wrapping across θ = ±90° with ρ mirrored, since H(ρ, −90°) is
//!   H(−ρ, 90°).
//! - Segments: the pixels that voted for a peak, sorted along the line's
//!   longer extent, split at gaps longer than `fill_gap`, and kept when at
//!   least `min_length` long.

use beadtrack_core::{Frame, Point2};
use serde::{Deserialize, Serialize};

/// The accumulator and its axes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HoughAccumulator {
    /// Votes, one run of ρ per θ: `votes[theta_index * rho.len() + rho_index]`.
    /// (θ-major: a pixel's votes for neighbouring pixels land in the same
    /// cache lines, and `houghpeaks` scans a θ column as one slice.)
    pub votes: Vec<u32>,
    /// θ of each column, degrees.
    pub theta_deg: Vec<f64>,
    /// ρ of each row, pixels.
    pub rho: Vec<f64>,
}

impl HoughAccumulator {
    /// Votes in cell (ρ index, θ index).
    pub fn at(&self, r: usize, t: usize) -> u32 {
        self.votes[t * self.rho.len() + r]
    }
    /// `houghlines` membership: ρ index of a point, `round((x cosd θ + y sind θ − ρ₀) · slope)`,
    /// halves away from zero.
    #[inline(always)]
    fn rho_bin(&self, x: f64, y: f64, cos_sin: (f64, f64)) -> isize {
        (self.slope() * (x * cos_sin.0 + y * cos_sin.1 - self.rho[0])).round() as isize
    }
    /// Bins per pixel of ρ.
    fn slope(&self) -> f64 {
        let n = self.rho.len();
        if n > 1 { (n - 1) as f64 / (self.rho[n - 1] - self.rho[0]) } else { 0.0 }
    }
}

/// `cosd` as Octave and MATLAB compute it: `cos((θ/180)·π)`, exactly 0 at odd multiples of 90°.
pub fn cosd(theta_deg: f64) -> f64 {
    let i = theta_deg / 180.0;
    if (i + 0.5).fract() == 0.0 { 0.0 } else { (i * std::f64::consts::PI).cos() }
}

/// `sind` as Octave and MATLAB compute it: `sin((θ/180)·π)`, exactly 0 at multiples of 180°.
pub fn sind(theta_deg: f64) -> f64 {
    let i = theta_deg / 180.0;
    if i.fract() == 0.0 { 0.0 } else { (i * std::f64::consts::PI).sin() }
}

/// θ values of MATLAB's `hough`: `linspace(-90, 0, ceil(90/res) + 1)` mirrored, without +90.
pub fn theta_axis(theta_resolution_deg: f64) -> Vec<f64> {
    let n = (90.0 / theta_resolution_deg).ceil() as usize;
    let neg: Vec<f64> = (0..=n).map(|i| -90.0 + 90.0 * i as f64 / n as f64).collect();
    let mut out = neg.clone();
    // Append -theta for the interior negative values, in increasing order.
    out.extend(neg[1..n].iter().rev().map(|t| -t));
    out
}

/// Reusable memory of the Hough stages, so that a frame loop allocates
/// nothing once its buffers have grown to the largest frame.
#[derive(Debug, Clone, Default)]
pub struct HoughScratch {
    /// (sin φ, cos φ) per θ, with the axes they were made for.
    cs: Vec<(f64, f64)>,
    axes_key: (usize, usize, u64, u64),
    /// `cos φ · y` of the current row, per θ.
    row_term: Vec<f64>,
    /// ρ bin per θ of the current pixel.
    bins: Vec<i32>,
    /// The accumulator being suppressed by `houghpeaks`.
    suppressed: Vec<u32>,
    /// (largest votes, first ρ index holding them) per θ column.
    column_max: Vec<(u32, usize)>,
    pixels: Vec<(f64, f64)>,
    on_line: Vec<(f64, f64)>,
}

/// MATLAB `hough(BW)` over the set pixels of `mask`.
pub fn hough(mask: &Frame<u8>, theta_resolution_deg: f64, rho_resolution_px: f64) -> HoughAccumulator {
    let mut acc = HoughAccumulator::default();
    hough_into(mask, theta_resolution_deg, rho_resolution_px, &mut acc, &mut HoughScratch::default());
    acc
}

/// [`hough`] into a reused accumulator. The axes are rebuilt only when the
/// size or the resolutions change.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub fn hough_into(
    mask: &Frame<u8>,
    theta_resolution_deg: f64,
    rho_resolution_px: f64,
    acc: &mut HoughAccumulator,
    scratch: &mut HoughScratch,
) {
    let (w, h) = (mask.width(), mask.height());
    let key = (w, h, theta_resolution_deg.to_bits(), rho_resolution_px.to_bits());
    if scratch.axes_key != key || acc.theta_deg.is_empty() || scratch.cs.len() != acc.theta_deg.len() {
        let d = (((w.max(1) - 1) as f64).powi(2) + ((h.max(1) - 1) as f64).powi(2)).sqrt();
        let q = (d / rho_resolution_px).ceil() as usize;
        let nrho = 2 * q + 1;
        acc.rho.clear();
        acc.rho.extend((0..nrho).map(|i| {
            if nrho > 1 {
                -(q as f64) * rho_resolution_px + 2.0 * q as f64 * rho_resolution_px * i as f64 / (nrho - 1) as f64
            } else {
                0.0
            }
        }));
        acc.theta_deg = theta_axis(theta_resolution_deg);
        // The vote rule of Octave's `hough` (the MATLAB oracle we test against):
        // φ = (90 − θ)·π/180, ρ = cos φ·y + sin φ·x, bin = floor((ρ − ρ₀)·slope + 0.5).
        // These particular roundings decide ties such as y/2 at θ = 30°.
        scratch.cs.clear();
        scratch.cs.extend(acc.theta_deg.iter().map(|t| {
            let phi = (90.0 - t) * std::f64::consts::PI / 180.0;
            (phi.sin(), phi.cos())
        }));
        scratch.axes_key = key;
    }
    let (nrho, nt) = (acc.rho.len(), acc.theta_deg.len());
    acc.votes.clear();
    acc.votes.resize(nrho * nt, 0);
    let (rho0, slope) = (acc.rho[0], acc.slope());
    scratch.row_term.resize(nt, 0.0);
    scratch.bins.resize(nt, 0);
    let (cs, row_term, bins) = (&scratch.cs[..nt], &mut scratch.row_term[..nt], &mut scratch.bins[..nt]);
    for y in 0..h {
        let row = mask.row(y);
        if crate::hull::first_set(row).is_none() {
            continue;
        }
        let yf = y as f64;
        for (r, &(_, cy)) in row_term.iter_mut().zip(cs) {
            *r = cy * yf;
        }
        for (x, &v) in row.iter().enumerate() {
            if v == 0 {
                continue;
            }
            let xf = x as f64;
            // The same operations in the same order as `(cy·y + sx·x − ρ₀)·slope + 0.5`,
            // θ by θ in vector lanes (no fused multiply-add: Rust never contracts).
            // The floored value is a whole number of magnitude below 2^31;
            // adding 1.5·2^52 puts it in the low mantissa bits, a cast that
            // vectorises where `as i32` (saturating, NaN-checked) does not.
            const MAGIC: f64 = 6_755_399_441_055_744.0;
            for ((b, &r), &(sx, _)) in bins.iter_mut().zip(row_term.iter()).zip(cs) {
                *b = (((r + sx * xf - rho0) * slope + 0.5).floor() + MAGIC).to_bits() as i32;
            }
            for (t, &b) in bins.iter().enumerate() {
                if let Some(cell) = usize::try_from(b).ok().filter(|&b| b < nrho) {
                    acc.votes[t * nrho + cell] += 1;
                }
            }
        }
    }
}

/// MATLAB's default `NHoodSize`: the smallest odd size ≥ size(H)/50.
pub fn default_nhood(acc: &HoughAccumulator) -> [usize; 2] {
    let f = |n: usize| {
        let v = n as f64 / 50.0;
        (2.0 * (v / 2.0).ceil() + 1.0).max(1.0) as usize
    };
    [f(acc.rho.len()), f(acc.theta_deg.len())]
}

/// A peak: indices into the accumulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HoughPeak {
    /// ρ index.
    pub rho_index: usize,
    /// θ index.
    pub theta_index: usize,
}

/// MATLAB `houghpeaks(H, num_peaks, 'Threshold', threshold, 'NHoodSize', nhood)`.
pub fn hough_peaks(acc: &HoughAccumulator, num_peaks: usize, threshold: f64, nhood: [usize; 2]) -> Vec<HoughPeak> {
    let mut peaks = Vec::new();
    hough_peaks_into(acc, num_peaks, threshold, nhood, &mut HoughScratch::default(), &mut peaks);
    peaks
}

/// First largest cell of θ column `t`: (votes, ρ index).
fn column_max(h: &[u32], nr: usize, t: usize) -> (u32, usize) {
    let column = &h[t * nr..(t + 1) * nr];
    let max = column.iter().copied().max().unwrap_or(0);
    (max, column.iter().position(|&v| v == max).unwrap_or(0))
}

/// [`hough_peaks`] into `peaks`, with reused memory.
///
/// MATLAB takes the first maximum of the whole accumulator in column-major
/// order for every peak. The same cell is the first column (lowest θ index)
/// whose maximum is largest, at that column's first maximum; so each
/// column's maximum is kept, and only the columns a suppression touched are
/// scanned again (measured: 43 % of a straight-mode frame went into the
/// full rescans).
pub fn hough_peaks_into(
    acc: &HoughAccumulator,
    num_peaks: usize,
    threshold: f64,
    nhood: [usize; 2],
    scratch: &mut HoughScratch,
    peaks: &mut Vec<HoughPeak>,
) {
    peaks.clear();
    let (nr, nt) = (acc.rho.len(), acc.theta_deg.len());
    if nr == 0 || nt == 0 || acc.votes.len() != nr * nt {
        return;
    }
    let h = &mut scratch.suppressed;
    h.clear();
    h.extend_from_slice(&acc.votes);
    let cols = &mut scratch.column_max;
    cols.clear();
    cols.extend((0..nt).map(|t| column_max(h, nr, t)));
    let (hr, ht) = ((nhood[0] / 2) as isize, (nhood[1] / 2) as isize);
    while peaks.len() < num_peaks {
        let mut best = (cols[0].0, cols[0].1, 0usize);
        for (t, &(v, r)) in cols.iter().enumerate().skip(1) {
            if v > best.0 {
                best = (v, r, t);
            }
        }
        if f64::from(best.0) < threshold || best.0 == 0 {
            break;
        }
        let (p, q) = (best.1 as isize, best.2 as isize);
        peaks.push(HoughPeak { rho_index: best.1, theta_index: best.2 });
        for dq in -ht..=ht {
            let mut touched = None;
            for dp in -hr..=hr {
                let (mut rr, mut tt) = (p + dp, q + dq);
                if rr < 0 || rr >= nr as isize {
                    continue;
                }
                if tt < 0 {
                    tt += nt as isize;
                    rr = nr as isize - 1 - rr;
                } else if tt >= nt as isize {
                    tt -= nt as isize;
                    rr = nr as isize - 1 - rr;
                }
                if (0..nt as isize).contains(&tt) && (0..nr as isize).contains(&rr) {
                    h[tt as usize * nr + rr as usize] = 0;
                    touched = Some(tt as usize);
                }
            }
            if let Some(t) = touched {
                cols[t] = column_max(h, nr, t);
            }
        }
    }
}

/// A line segment found by [`hough_lines`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoughLine {
    /// First endpoint (0-based pixel coordinates).
    pub point1: Point2,
    /// Second endpoint.
    pub point2: Point2,
    /// θ of the peak, degrees.
    pub theta_deg: f64,
    /// ρ of the peak, pixels.
    pub rho: f64,
}

/// How `houghlines` orders the pixels of one peak before it cuts them at gaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HoughPixelOrder {
    /// MATLAB: by (x, y) when the column span ≥ the row span, else by (y, x).
    #[default]
    Matlab,
    /// Octave's image package: the opposite choice. Only for testing against Octave.
    Octave,
}

/// MATLAB `houghlines(BW, T, R, peaks, 'FillGap', fill_gap, 'MinLength', min_length)`.
pub fn hough_lines(
    mask: &Frame<u8>,
    acc: &HoughAccumulator,
    peaks: &[HoughPeak],
    fill_gap: f64,
    min_length: f64,
) -> Vec<HoughLine> {
    hough_lines_ordered(mask, acc, peaks, fill_gap, min_length, HoughPixelOrder::Matlab)
}

/// [`hough_lines`] with a chosen pixel order.
pub fn hough_lines_ordered(
    mask: &Frame<u8>,
    acc: &HoughAccumulator,
    peaks: &[HoughPeak],
    fill_gap: f64,
    min_length: f64,
    order: HoughPixelOrder,
) -> Vec<HoughLine> {
    let mut lines = Vec::new();
    let mut scratch = HoughScratch::default();
    hough_lines_into(mask, acc, peaks, (fill_gap, min_length), order, &mut scratch, &mut lines);
    lines
}

/// [`hough_lines_ordered`] into `lines`, with reused memory.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub fn hough_lines_into(
    mask: &Frame<u8>,
    acc: &HoughAccumulator,
    peaks: &[HoughPeak],
    (fill_gap, min_length): (f64, f64),
    order: HoughPixelOrder,
    scratch: &mut HoughScratch,
    lines: &mut Vec<HoughLine>,
) {
    lines.clear();
    let pixels = &mut scratch.pixels;
    pixels.clear();
    for y in 0..mask.height() {
        for (x, &v) in mask.row(y).iter().enumerate() {
            if v != 0 {
                pixels.push((x as f64, y as f64));
            }
        }
    }
    let on_line = &mut scratch.on_line;
    for peak in peaks {
        let theta = acc.theta_deg[peak.theta_index];
        let cs = (cosd(theta), sind(theta));
        on_line.clear();
        on_line.extend(pixels.iter().copied().filter(|&(x, y)| acc.rho_bin(x, y, cs) == peak.rho_index as isize));
        if on_line.is_empty() {
            continue;
        }
        let span = |f: fn(&(f64, f64)) -> f64| {
            let it = on_line.iter().map(f);
            it.clone().fold(f64::NEG_INFINITY, f64::max) - it.fold(f64::INFINITY, f64::min)
        };
        let (row_span, col_span) = (span(|p| p.1), span(|p| p.0));
        let by_row = match order {
            HoughPixelOrder::Matlab => row_span > col_span,
            HoughPixelOrder::Octave => col_span > row_span,
        };
        // Pixels are distinct, so an unstable sort (in place, no buffer)
        // gives the stable order.
        if by_row {
            on_line.sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.0.total_cmp(&b.0)));
        } else {
            on_line.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        }
        let gap_sq = fill_gap * fill_gap;
        let min_sq = min_length * min_length;
        let mut start = 0;
        for i in 0..on_line.len() {
            let last = i + 1 == on_line.len();
            let gap = !last && {
                let (a, b) = (on_line[i], on_line[i + 1]);
                (b.0 - a.0).powi(2) + (b.1 - a.1).powi(2) > gap_sq
            };
            if gap || last {
                let (p1, p2) = (on_line[start], on_line[i]);
                if (p2.0 - p1.0).powi(2) + (p2.1 - p1.1).powi(2) >= min_sq {
                    lines.push(HoughLine {
                        point1: Point2::new(p1.0, p1.1),
                        point2: Point2::new(p2.0, p2.1),
                        theta_deg: theta,
                        rho: acc.rho[peak.rho_index],
                    });
                }
                start = i + 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draw(w: usize, h: usize, pts: impl IntoIterator<Item = (usize, usize)>) -> Frame<u8> {
        let mut m = Frame::filled(w, h, 0u8);
        for (x, y) in pts {
            m.as_mut_slice()[y * w + x] = 255;
        }
        m
    }

    /// `houghpeaks` as MATLAB states it: rescan the whole accumulator, in
    /// column-major order, for every peak.
    fn peaks_by_full_rescan(
        acc: &HoughAccumulator,
        num_peaks: usize,
        threshold: f64,
        nhood: [usize; 2],
    ) -> Vec<HoughPeak> {
        let (nr, nt) = (acc.rho.len(), acc.theta_deg.len());
        let mut h: Vec<Vec<u32>> = (0..nr).map(|r| (0..nt).map(|t| acc.at(r, t)).collect()).collect();
        let (hr, ht) = ((nhood[0] / 2) as isize, (nhood[1] / 2) as isize);
        let mut peaks = Vec::new();
        while peaks.len() < num_peaks {
            let mut best: Option<(u32, usize, usize)> = None;
            for t in 0..nt {
                for (r, row) in h.iter().enumerate() {
                    if best.is_none_or(|b| row[t] > b.0) {
                        best = Some((row[t], r, t));
                    }
                }
            }
            let Some((v, p, q)) = best else { break };
            if f64::from(v) < threshold || v == 0 {
                break;
            }
            peaks.push(HoughPeak { rho_index: p, theta_index: q });
            for dq in -ht..=ht {
                for dp in -hr..=hr {
                    let (mut rr, mut tt) = (p as isize + dp, q as isize + dq);
                    if rr < 0 || rr >= nr as isize {
                        continue;
                    }
                    if tt < 0 || tt >= nt as isize {
                        tt = tt.rem_euclid(nt as isize);
                        rr = nr as isize - 1 - rr;
                    }
                    h[rr as usize][tt as usize] = 0;
                }
            }
        }
        peaks
    }

    proptest::proptest! {
        #[test]
        fn peaks_from_column_maxima_equal_the_full_rescan(
            pts in proptest::collection::vec((0usize..40, 0usize..30), 1..120),
            num_peaks in 1usize..12,
            frac in 0.0f64..1.0,
            nhood in proptest::sample::select(vec![[1usize, 1usize], [3, 3], [5, 7], [9, 3]]),
        ) {
            let m = draw(40, 30, pts);
            let acc = hough(&m, 3.0, 1.0);
            let threshold = frac * f64::from(*acc.votes.iter().max().unwrap());
            proptest::prop_assert_eq!(hough_peaks(&acc, num_peaks, threshold, nhood), peaks_by_full_rescan(&acc, num_peaks, threshold, nhood));
        }
    }

    #[test]
    fn theta_axis_matches_matlab() {
        let t = theta_axis(1.0);
        assert_eq!(t.len(), 180);
        assert_eq!(t[0], -90.0);
        assert_eq!(t[90], 0.0);
        assert_eq!(t[179], 89.0);
        assert_eq!(theta_axis(45.0), vec![-90.0, -45.0, 0.0, 45.0]);
    }

    #[test]
    fn vertical_line_peaks_at_theta_zero() {
        let m = draw(40, 30, (0..30).map(|y| (12, y)));
        let acc = hough(&m, 1.0, 1.0);
        let peaks = hough_peaks(&acc, 1, 0.5 * 30.0, default_nhood(&acc));
        assert_eq!(peaks.len(), 1);
        assert_eq!(acc.theta_deg[peaks[0].theta_index], 0.0);
        assert_eq!(acc.rho[peaks[0].rho_index], 12.0);
        let lines = hough_lines(&m, &acc, &peaks, 20.0, 10.0);
        assert_eq!(lines.len(), 1);
        assert_eq!((lines[0].point1, lines[0].point2), (Point2::new(12.0, 0.0), Point2::new(12.0, 29.0)));
    }

    #[test]
    fn gaps_split_segments_and_short_ones_drop() {
        let m = draw(60, 10, (0..20).chain(40..60).map(|x| (x, 5)).chain([(30, 5)]));
        let acc = hough(&m, 1.0, 1.0);
        let peaks = hough_peaks(&acc, 1, 1.0, [1, 1]);
        let lines = hough_lines(&m, &acc, &peaks, 5.0, 10.0);
        assert_eq!(lines.len(), 2, "{lines:?}");
        let lines = hough_lines(&m, &acc, &peaks, 30.0, 10.0);
        assert_eq!(lines.len(), 1);
    }

    #[test]
    fn suppression_wraps_across_plus_minus_ninety() {
        // A horizontal line votes at θ = -90° (ρ = -20) and almost as much at
        // θ = 89° (ρ ≈ 20), the far end of the θ axis: one line, one peak.
        let m = draw(50, 50, (0..50).map(|x| (x, 20)));
        let acc = hough(&m, 1.0, 1.0);
        let max = f64::from(*acc.votes.iter().max().unwrap());
        let t89 = acc.theta_deg.len() - 1;
        let r20 = acc.rho.iter().position(|&r| r == 20.0).unwrap();
        assert!(f64::from(acc.at(r20, t89)) >= 0.5 * max, "the test needs a strong cell at 89°");
        let peaks = hough_peaks(&acc, 5, 0.5 * max, default_nhood(&acc));
        assert_eq!(
            peaks.len(),
            1,
            "{:?}",
            peaks.iter().map(|p| (acc.rho[p.rho_index], acc.theta_deg[p.theta_index])).collect::<Vec<_>>()
        );
    }
}
