//! Canny edge detection with hysteresis (thesis sections 4.1.5 and 4.2.1).
//!
//! Gradient: 3×3 Sobel with replicated borders, magnitude `|gx| + |gy|` (L1)
//! or `sqrt(gx² + gy²)` (L2), as OpenCV's `Canny(aperture 3)`. Non-maximum
//! suppression quantises the direction with tan 22.5° in integer arithmetic
//! and compares with the two neighbours across the edge; hysteresis keeps
//! weak pixels (`m > low`) 8-connected to strong ones (`m > high`).
//!
//! Written by hand: imageproc's `canny` follows only 6 of 8 neighbours in
//! hysteresis and panics on `low = 0`. With [`NmsTies::OpenCv`] the edge map
//! is identical to `cv2.Canny`; OpenCV breaks plateaus asymmetrically (`>` on
//! one side, `>=` on the other), so [`NmsTies::Symmetric`] keeps a pixel that
//! is `>=` both neighbours and `>` one of them, which makes the edge map of a
//! mirrored image the mirror of the edge map.
//!
//! The high threshold is the thesis's Otsu level, MATLAB's percentile rule
//! ([`percentile_high_threshold`]) or a fixed value; low = 0.4 × high.

use beadtrack_core::Frame;
use multiversion::multiversion;
use serde::{Deserialize, Serialize};

/// Gradient magnitude norm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum GradientNorm {
    /// `|gx| + |gy|` (OpenCV default).
    #[default]
    L1,
    /// `sqrt(gx² + gy²)`.
    L2,
}

/// Non-maximum suppression on plateaus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum NmsTies {
    /// As OpenCV: `m > previous && m >= next`.
    #[default]
    #[serde(rename = "opencv")]
    OpenCv,
    /// Mirror-symmetric: `m >= both && m > one of them`.
    Symmetric,
}

/// Thresholds and rules for one Canny run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CannyParams {
    /// Low hysteresis threshold (gradient magnitude).
    pub low: f64,
    /// High hysteresis threshold (gradient magnitude).
    pub high: f64,
    /// Magnitude norm.
    pub norm: GradientNorm,
    /// Plateau rule.
    pub ties: NmsTies,
}

/// Reusable memory for [`canny`].
#[derive(Debug, Default, Clone)]
pub struct CannyScratch {
    vsum: Vec<i32>,
    vdiff: Vec<i32>,
    dx: Vec<i16>,
    dy: Vec<i16>,
    /// Magnitudes (L1, or squared L2) with a one-pixel zero border.
    mag: Vec<i32>,
    map: Vec<u8>,
    stack: Vec<u32>,
    width: usize,
    height: usize,
    norm: GradientNorm,
}

/// tan(22.5°) in Q15, as OpenCV.
const TG22: i64 = 13573;
const SHIFT: u32 = 15;

/// Sizes the buffers for a `w`×`h` source. Interiors are overwritten by
/// every frame, so they are only cleared when the size changes; the
/// one-pixel borders of `mag` and `map` stay zero.
fn prepare(s: &mut CannyScratch, w: usize, h: usize, norm: GradientNorm) {
    s.norm = norm;
    if s.width != w || s.height != h || s.dx.len() != w * h || s.mag.len() != (w + 2) * (h + 2) {
        s.width = w;
        s.height = h;
        s.dx.clear();
        s.dx.resize(w * h, 0);
        s.dy.clear();
        s.dy.resize(w * h, 0);
        s.mag.clear();
        s.mag.resize((w + 2) * (h + 2), 0);
        s.map.clear();
        s.map.resize((w + 2) * (h + 2), 0);
        s.vsum.clear();
        s.vsum.resize(w + 2, 0);
        s.vdiff.clear();
        s.vdiff.resize(w + 2, 0);
    }
}

/// Sobel gradient of row `y` into `dx`, `dy` and `mag`.
#[inline(always)]
fn gradient_row(src: &Frame<u8>, y: usize, s: &mut CannyScratch) {
    let (w, h) = (s.width, s.height);
    let a = &src.row(y.saturating_sub(1))[..w];
    let b = &src.row(y)[..w];
    let c = &src.row((y + 1).min(h - 1))[..w];
    {
        let (vs, vd) = (&mut s.vsum[1..=w], &mut s.vdiff[1..=w]);
        for x in 0..w {
            let (a, b, c) = (i32::from(a[x]), i32::from(b[x]), i32::from(c[x]));
            vs[x] = a + 2 * b + c;
            vd[x] = c - a;
        }
    }
    s.vsum[0] = s.vsum[1];
    s.vsum[w + 1] = s.vsum[w];
    s.vdiff[0] = s.vdiff[1];
    s.vdiff[w + 1] = s.vdiff[w];
    let dxr = &mut s.dx[y * w..(y + 1) * w];
    let dyr = &mut s.dy[y * w..(y + 1) * w];
    let magr = &mut s.mag[(y + 1) * (w + 2) + 1..(y + 1) * (w + 2) + 1 + w];
    let (vs, vd) = (&s.vsum[..w + 2], &s.vdiff[..w + 2]);
    let l2 = s.norm == GradientNorm::L2;
    for x in 0..w {
        let gx = vs[x + 2] - vs[x];
        let gy = vd[x] + 2 * vd[x + 1] + vd[x + 2];
        dxr[x] = gx as i16;
        dyr[x] = gy as i16;
        magr[x] = if l2 { gx * gx + gy * gy } else { gx.abs() + gy.abs() };
    }
}

/// Sobel gradients and magnitudes of `src` into the scratch buffers.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn gradient(src: &Frame<u8>, norm: GradientNorm, s: &mut CannyScratch) {
    let (w, h) = (src.width(), src.height());
    prepare(s, w, h, norm);
    if w == 0 {
        return;
    }
    for y in 0..h {
        gradient_row(src, y, s);
    }
}

/// The largest gradient magnitude of the last [`gradient`] call.
pub fn max_magnitude(s: &CannyScratch) -> f64 {
    let m = s.mag.iter().copied().max().unwrap_or(0);
    match s.norm {
        GradientNorm::L1 => f64::from(m),
        GradientNorm::L2 => f64::from(m).sqrt(),
    }
}

/// MATLAB `edge(I, 'canny')`'s default high threshold, applied to our
/// gradient: normalise the magnitude by its maximum, take a 64-bin histogram,
/// and return `k / 64 × max`, with `k` the first (1-based) bin where the
/// cumulative count exceeds `not_edge_fraction` of the pixels.
pub fn percentile_high_threshold(s: &CannyScratch, not_edge_fraction: f64) -> f64 {
    let max = max_magnitude(s);
    if max <= 0.0 {
        return 0.0;
    }
    let (w, h) = (s.width, s.height);
    let mut hist = [0u64; 64];
    for y in 0..h {
        let row = &s.mag[(y + 1) * (w + 2) + 1..(y + 1) * (w + 2) + 1 + w];
        for &m in row {
            let v = match s.norm {
                GradientNorm::L1 => f64::from(m),
                GradientNorm::L2 => f64::from(m).sqrt(),
            } / max;
            hist[((v * 63.0).round() as usize).min(63)] += 1;
        }
    }
    let limit = not_edge_fraction * (w * h) as f64;
    let mut cum = 0u64;
    for (i, &c) in hist.iter().enumerate() {
        cum += c;
        if cum as f64 > limit {
            return (i + 1) as f64 / 64.0 * max;
        }
    }
    max
}

/// Integer thresholds as OpenCV forms them (squared for L2, then floored).
fn int_threshold(t: f64, norm: GradientNorm) -> i64 {
    let t = t.clamp(0.0, 32767.0);
    match norm {
        GradientNorm::L1 => t.floor() as i64,
        GradientNorm::L2 => (t * t).floor() as i64,
    }
}

/// Non-maximum suppression of one row into `map_row` (0 none, 1 weak, 2 strong).
///
/// `rows` are the magnitude rows above, at and below, each `w + 2` long with
/// the zero border. Branch-free over fixed-length slices so that it
/// vectorises: on noisy IR frames every comparison is a coin toss, and this
/// form measured about 3× faster than a branchy per-pixel loop on the bench
/// frames (`beadtrack bench`).
#[inline(always)]
fn nms_row(rows: [&[i32]; 3], dx: &[i16], dy: &[i16], (low, high): (i32, i32), symmetric: bool, map_row: &mut [u8]) {
    let w = map_row.len();
    let (dx, dy) = (&dx[..w], &dy[..w]);
    let (p0, p1, p2) = (&rows[0][..w], &rows[0][1..w + 1], &rows[0][2..w + 2]);
    let (c0, c1, c2) = (&rows[1][..w], &rows[1][1..w + 1], &rows[1][2..w + 2]);
    let (n0, n1, n2) = (&rows[2][..w], &rows[2][1..w + 1], &rows[2][2..w + 2]);
    // Masks are i32 (0 or -1) and selects are bit operations, so every lane
    // does the same work; the Q15 products come from i16 operands (SSE2 has
    // 16×16→32 multiplies but no 32-bit one).
    let sel = |mask: i32, a: i32, b: i32| b ^ ((a ^ b) & mask);
    let mask = |c: bool| -i32::from(c);
    for x in 0..w {
        let m = c1[x];
        let (xs, ys) = (dx[x], dy[x]);
        let ax = i32::from(xs.unsigned_abs() as i16);
        let ay = i32::from(ys.unsigned_abs() as i16) << SHIFT;
        let tg22x = ax * TG22 as i32;
        let tg67x = tg22x + (ax << (SHIFT + 1));
        let horizontal = mask(ay < tg22x);
        let vertical = mask(ay > tg67x) & !horizontal;
        let diagonal = !horizontal & !vertical;
        let same_sign = mask((xs ^ ys) >= 0);
        let diag_p = sel(same_sign, p0[x], p2[x]);
        let diag_n = sel(same_sign, n2[x], n0[x]);
        let mp = sel(horizontal, c0[x], sel(vertical, p1[x], diag_p));
        let mn = sel(horizontal, c2[x], sel(vertical, n1[x], diag_n));
        let gt_p = mask(m > mp);
        let gt_n = mask(m > mn);
        let eq_n = mask(m == mn);
        let keep = if symmetric {
            let ge_p = mask(m >= mp);
            ge_p & (gt_n | eq_n) & (gt_p | gt_n)
        } else {
            gt_p & (gt_n | (eq_n & !diagonal))
        };
        let weak = keep & mask(m > low);
        let strong = weak & mask(m > high);
        map_row[x] = (-(weak + strong)) as u8;
    }
}

/// Integer hysteresis thresholds and the plateau rule of one run.
#[derive(Clone, Copy)]
struct Nms {
    low: i32,
    high: i32,
    symmetric: bool,
}

impl Nms {
    fn new(params: CannyParams) -> Self {
        let (lo_f, hi_f) = if params.low > params.high { (params.high, params.low) } else { (params.low, params.high) };
        let low = int_threshold(lo_f, params.norm).min(i64::from(i32::MAX)) as i32;
        let high = int_threshold(hi_f, params.norm).min(i64::from(i32::MAX)) as i32;
        Nms { low, high, symmetric: params.ties == NmsTies::Symmetric }
    }
}

/// Non-maximum suppression of row `y` into the map; strong pixels go on the stack.
#[inline(always)]
fn nms_at(s: &mut CannyScratch, y: usize, nms: Nms) {
    let (w, mw) = (s.width, s.width + 2);
    let map_row = &mut s.map[(y + 1) * mw + 1..(y + 1) * mw + 1 + w];
    nms_row(
        [&s.mag[y * mw..(y + 1) * mw], &s.mag[(y + 1) * mw..(y + 2) * mw], &s.mag[(y + 2) * mw..(y + 3) * mw]],
        &s.dx[y * w..(y + 1) * w],
        &s.dy[y * w..(y + 1) * w],
        (nms.low, nms.high),
        nms.symmetric,
        map_row,
    );
    // Strong pixels are few: a bit mask per 32 pixels (one vector compare
    // and movemask) and its set bits, instead of a scalar scan.
    let base = (y + 1) * mw + 1;
    let mut chunks = map_row.chunks_exact(32);
    for (c, chunk) in chunks.by_ref().enumerate() {
        let mut bits = eq_mask32(chunk, 2);
        while bits != 0 {
            s.stack.push((base + 32 * c + bits.trailing_zeros() as usize) as u32);
            bits &= bits - 1;
        }
    }
    let tail = w - chunks.remainder().len();
    for (x, &v) in chunks.remainder().iter().enumerate() {
        if v == 2 {
            s.stack.push((base + tail + x) as u32);
        }
    }
}

/// Bit `i` set where `chunk[i] == value`, for a 32-pixel chunk.
#[inline(always)]
fn eq_mask32(chunk: &[u8], value: u8) -> u32 {
    let chunk: &[u8; 32] = chunk.try_into().unwrap_or(&[0; 32]);
    let mut bits = 0u32;
    for (i, &v) in chunk.iter().enumerate() {
        bits |= u32::from(v == value) << i;
    }
    bits
}

/// Follows weak pixels from the strong ones on the stack, then writes the
/// edge map (255 = edge) and, when asked, each row's leftmost and rightmost
/// edge pixel (the only hull candidates, see [`crate::hull::row_extremes`]).
#[inline(always)]
fn trace(s: &mut CannyScratch, dst: &mut Frame<u8>, mut extremes: Option<&mut Vec<beadtrack_core::Point2>>) -> usize {
    let (w, h, mw) = (s.width, s.height, s.width + 2);
    let offs =
        [-(mw as isize) - 1, -(mw as isize), -(mw as isize) + 1, -1, 1, mw as isize - 1, mw as isize, mw as isize + 1];
    while let Some(j) = s.stack.pop() {
        for o in offs {
            let k = (j as isize + o) as usize;
            if s.map[k] == 1 {
                s.map[k] = 2;
                s.stack.push(k as u32);
            }
        }
    }
    if let Some(e) = extremes.as_deref_mut() {
        e.clear();
    }
    let mut count = 0;
    for y in 0..h {
        let src = &s.map[(y + 1) * mw + 1..(y + 1) * mw + 1 + w];
        let row = dst.row_mut(y);
        for (o, &v) in row.iter_mut().zip(src) {
            *o = u8::from(v == 2).wrapping_neg();
        }
        // First and last edge pixel, and the count, from 32-pixel bit masks.
        let (mut first, mut last, mut row_count) = (usize::MAX, 0usize, 0usize);
        let mut chunks = src.chunks_exact(32);
        for (c, chunk) in chunks.by_ref().enumerate() {
            let bits = eq_mask32(chunk, 2);
            if bits != 0 {
                first = first.min(32 * c + bits.trailing_zeros() as usize);
                last = 32 * c + 31 - bits.leading_zeros() as usize;
                row_count += bits.count_ones() as usize;
            }
        }
        let tail = w - chunks.remainder().len();
        for (x, &v) in chunks.remainder().iter().enumerate() {
            if v == 2 {
                first = first.min(tail + x);
                last = tail + x;
                row_count += 1;
            }
        }
        count += row_count;
        if let Some(e) = extremes.as_deref_mut().filter(|_| row_count > 0) {
            e.push(beadtrack_core::Point2::new(first as f64, y as f64));
            if last != first {
                e.push(beadtrack_core::Point2::new(last as f64, y as f64));
            }
        }
    }
    count
}

/// Non-maximum suppression and hysteresis on the gradient of the last
/// [`gradient`] call. Writes 255 for edges into `dst`; returns the edge count.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn hysteresis(s: &mut CannyScratch, params: CannyParams, dst: &mut Frame<u8>) -> usize {
    let (w, h) = (s.width, s.height);
    dst.reshape(w, h);
    if w == 0 || h == 0 {
        return 0;
    }
    let nms = Nms::new(params);
    s.stack.clear();
    for y in 0..h {
        nms_at(s, y, nms);
    }
    trace(s, dst, None)
}

/// [`canny`] with each row's suppression right after the gradient of the row
/// below it, while both are in cache, and the hull candidates collected in
/// the final pass. Returns the edge count.
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn canny_with_extremes(
    src: &Frame<u8>,
    params: CannyParams,
    s: &mut CannyScratch,
    dst: &mut Frame<u8>,
    mut extremes: Option<&mut Vec<beadtrack_core::Point2>>,
) -> usize {
    let (w, h) = (src.width(), src.height());
    prepare(s, w, h, params.norm);
    dst.reshape(w, h);
    if let Some(e) = extremes.as_deref_mut() {
        e.clear();
    }
    if w == 0 || h == 0 {
        return 0;
    }
    let nms = Nms::new(params);
    s.stack.clear();
    gradient_row(src, 0, s);
    for y in 0..h {
        if y + 1 < h {
            gradient_row(src, y + 1, s);
        }
        nms_at(s, y, nms);
    }
    trace(s, dst, extremes)
}

/// Canny edge map of `src` into `dst` (255 = edge); returns the edge count.
///
/// ```
/// use beadtrack_core::Frame;
/// use beadtrack_vision::canny::{canny, CannyParams, CannyScratch, GradientNorm, NmsTies};
/// // A vertical step edge.
/// let src = Frame::from_vec(8, 6, (0..48).map(|i| if i % 8 < 4 { 20 } else { 220 }).collect()).unwrap();
/// let p = CannyParams { low: 40.0, high: 100.0, norm: GradientNorm::L1, ties: NmsTies::OpenCv };
/// let mut edges = Frame::default();
/// let n = canny(&src, p, &mut CannyScratch::default(), &mut edges);
/// assert_eq!(n, 6); // one pixel per row
/// ```
pub fn canny(src: &Frame<u8>, params: CannyParams, scratch: &mut CannyScratch, dst: &mut Frame<u8>) -> usize {
    canny_with_extremes(src, params, scratch, dst, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(low: f64, high: f64, ties: NmsTies) -> CannyParams {
        CannyParams { low, high, norm: GradientNorm::L1, ties }
    }

    fn mirror_x(f: &Frame<u8>) -> Frame<u8> {
        let (w, h) = (f.width(), f.height());
        Frame::from_vec(w, h, (0..w * h).map(|i| f.as_slice()[(i / w) * w + (w - 1 - i % w)]).collect()).unwrap()
    }

    fn transpose(f: &Frame<u8>) -> Frame<u8> {
        let (w, h) = (f.width(), f.height());
        Frame::from_vec(h, w, (0..w * h).map(|i| f.as_slice()[(i % h) * w + i / h]).collect()).unwrap()
    }

    /// A half-plane edge through the centre at `angle_deg`, with an anti-aliased ramp.
    fn step(angle_deg: f64, n: usize) -> Frame<u8> {
        let (c, s) = (angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
        let ctr = (n as f64 - 1.0) / 2.0;
        Frame::from_vec(
            n,
            n,
            (0..n * n)
                .map(|i| {
                    let (x, y) = ((i % n) as f64 - ctr, (i / n) as f64 - ctr);
                    let d = x * c + y * s + 0.3;
                    (40.0 + 160.0 * (d + 0.5).clamp(0.0, 1.0)).round() as u8
                })
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn symmetric_ties_mirror_exactly_in_all_eight_directions() {
        for k in 0..8 {
            let img = step(45.0 * k as f64, 33);
            let mut s = CannyScratch::default();
            let (mut a, mut b) = (Frame::default(), Frame::default());
            let p = params(40.0, 100.0, NmsTies::Symmetric);
            let na = canny(&img, p, &mut s, &mut a);
            canny(&mirror_x(&img), p, &mut s, &mut b);
            assert_eq!(mirror_x(&a), b, "direction {k}");
            canny(&transpose(&img), p, &mut s, &mut b);
            assert_eq!(transpose(&a), b, "direction {k} transposed");
            assert!(na >= 30, "direction {k}: only {na} edge pixels");
        }
    }

    #[test]
    fn every_direction_gives_a_thin_connected_line() {
        for k in 0..8 {
            let img = step(45.0 * k as f64, 33);
            let mut e = Frame::default();
            canny(&img, params(40.0, 100.0, NmsTies::OpenCv), &mut CannyScratch::default(), &mut e);
            // Every row (or column, for near-horizontal edges) that the edge crosses holds 1 or 2 edge pixels.
            let horizontal = k % 4 == 2;
            let lines = if horizontal { transpose(&e) } else { e.clone() };
            for y in 1..32 {
                let n = lines.row(y).iter().filter(|&&v| v == 255).count();
                assert!((1..=2).contains(&n), "direction {k} line {y}: {n}");
            }
        }
    }

    #[test]
    fn zero_low_threshold_does_not_panic_and_flat_images_have_no_edges() {
        let flat = Frame::filled(16, 16, 128u8);
        let mut e = Frame::default();
        assert_eq!(canny(&flat, params(0.0, 0.0, NmsTies::OpenCv), &mut CannyScratch::default(), &mut e), 0);
        let one = Frame::filled(1, 1, 9u8);
        assert_eq!(canny(&one, params(0.0, 1.0, NmsTies::OpenCv), &mut CannyScratch::default(), &mut e), 0);
    }

    #[test]
    fn hysteresis_follows_diagonal_neighbours() {
        // A steep edge whose contrast drops below the high threshold after row 6:
        // its weak part joins the strong part only through corner neighbours
        // in many rows, and must survive to the bottom.
        let mut img = step(30.0, 33);
        for y in 0..33 {
            let k = (1.0 - (y as f64 - 4.0).clamp(0.0, 12.0) / 16.0).clamp(0.25, 1.0);
            for v in img.row_mut(y) {
                *v = (40.0 + f64::from(*v - 40) * k).round() as u8;
            }
        }
        let mut s = CannyScratch::default();
        let (mut both, mut strong) = (Frame::default(), Frame::default());
        let p = params(60.0, 400.0, NmsTies::OpenCv);
        canny(&img, p, &mut s, &mut both);
        canny(&img, params(400.0, 400.0, NmsTies::OpenCv), &mut s, &mut strong);
        assert!(strong.row(20).iter().all(|&v| v == 0), "weak part must be below the high threshold");
        for y in 1..32 {
            let map: String = (0..33)
                .map(|r| both.row(r).iter().map(|&v| if v == 255 { '#' } else { '.' }).collect::<String>() + "\n")
                .collect();
            assert!(both.row(y).contains(&255), "row {y} lost\n{map}");
        }
    }

    #[test]
    fn percentile_rule_scales_with_contrast() {
        let a = step(30.0, 33);
        let b = Frame::from_vec(33, 33, a.as_slice().iter().map(|&v| v / 2).collect()).unwrap();
        let mut s = CannyScratch::default();
        gradient(&a, GradientNorm::L1, &mut s);
        let ta = percentile_high_threshold(&s, 0.7);
        gradient(&b, GradientNorm::L1, &mut s);
        let tb = percentile_high_threshold(&s, 0.7);
        assert!(ta > 0.0 && (ta / tb - 2.0).abs() < 0.1, "{ta} {tb}");
    }
}
