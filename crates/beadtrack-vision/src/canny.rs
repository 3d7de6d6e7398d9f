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
    vsum: Vec<i16>,
    vdiff: Vec<i16>,
    dx: Vec<i16>,
    dy: Vec<i16>,
    /// Squared L2 magnitudes with a one-pixel zero border (L2 runs only).
    mag: Vec<i32>,
    /// L1 magnitudes (at most 2040), with a one-pixel zero border: 16-bit
    /// lanes make suppression twice as wide per vector (L1 runs only).
    mag16: Vec<i16>,
    map: Vec<u8>,
    stack: Vec<u32>,
    width: usize,
    height: usize,
    norm: GradientNorm,
}

/// tan(22.5°) in Q15, as OpenCV.
const TG22: i64 = 13573;

/// Sizes the buffers for a `w`×`h` source. Interiors are overwritten by
/// every frame, so they are only cleared when the size changes; the
/// one-pixel borders of `mag` and `map` stay zero.
fn prepare(s: &mut CannyScratch, w: usize, h: usize, norm: GradientNorm) {
    s.norm = norm;
    let n_mag = (w + 2) * (h + 2);
    let (l1, l2) = if norm == GradientNorm::L1 { (n_mag, 0) } else { (0, n_mag) };
    if s.width != w || s.height != h || s.dx.len() != w * h || s.mag.len() != l2 || s.mag16.len() != l1 {
        s.width = w;
        s.height = h;
        s.dx.clear();
        s.dx.resize(w * h, 0);
        s.dy.clear();
        s.dy.resize(w * h, 0);
        s.mag.clear();
        s.mag.resize(l2, 0);
        s.mag16.clear();
        s.mag16.resize(l1, 0);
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
        // 16-bit lanes: a Sobel sum is at most 4 × 255.
        for x in 0..w {
            let (a, b, c) = (i16::from(a[x]), i16::from(b[x]), i16::from(c[x]));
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
    let at = (y + 1) * (w + 2) + 1..(y + 1) * (w + 2) + 1 + w;
    let (vs, vd) = (&s.vsum[..w + 2], &s.vdiff[..w + 2]);
    if s.norm == GradientNorm::L2 {
        sobel_row(vs, vd, dxr, dyr, &mut s.mag[at], |gx, gy| {
            let (gx, gy) = (i32::from(gx), i32::from(gy));
            gx * gx + gy * gy
        });
    } else {
        sobel_row(vs, vd, dxr, dyr, &mut s.mag16[at], |gx, gy| gx.abs() + gy.abs());
    }
}

/// Finishes a Sobel row from the vertical sums and differences (each
/// `w + 2` long, borders replicated): `dx`, `dy`, and `magnitude(dx, dy)`.
#[inline(always)]
fn sobel_row<M>(
    vs: &[i16],
    vd: &[i16],
    dxr: &mut [i16],
    dyr: &mut [i16],
    magr: &mut [M],
    magnitude: impl Fn(i16, i16) -> M,
) {
    let w = dxr.len();
    let (vs, vd, dyr, magr) = (&vs[..w + 2], &vd[..w + 2], &mut dyr[..w], &mut magr[..w]);
    for x in 0..w {
        let gx = vs[x + 2] - vs[x];
        let gy = vd[x] + 2 * vd[x + 1] + vd[x + 2];
        dxr[x] = gx;
        dyr[x] = gy;
        magr[x] = magnitude(gx, gy);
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
    let m = s.mag.iter().copied().max().unwrap_or(0).max(i32::from(s.mag16.iter().copied().max().unwrap_or(0)));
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
        let at = (y + 1) * (w + 2) + 1..(y + 1) * (w + 2) + 1 + w;
        let row = s.mag.get(at.clone()).map(|r| r.iter().copied().map(i64::from));
        let row16 = s.mag16.get(at).map(|r| r.iter().copied().map(i64::from));
        for m in row.into_iter().flatten().chain(row16.into_iter().flatten()) {
            let m = m as i32;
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

/// Magnitude samples: `i16` for L1, `i32` for squared L2.
trait Magnitude:
    Copy
    + Ord
    + From<i16>
    + std::ops::BitAnd<Output = Self>
    + std::ops::BitOr<Output = Self>
    + std::ops::BitXor<Output = Self>
    + std::ops::Not<Output = Self>
    + std::ops::Neg<Output = Self>
{
    /// The low byte (0, 1 or 2 for a map value).
    fn low_byte(self) -> u8;
}
impl Magnitude for i16 {
    #[inline(always)]
    fn low_byte(self) -> u8 {
        self as u8
    }
}
impl Magnitude for i32 {
    #[inline(always)]
    fn low_byte(self) -> u8 {
        self as u8
    }
}

/// The gradient's sector as masks (0 or -1): (horizontal, vertical); neither
/// is diagonal. `ax`, `ay` are `|dx|`, `|dy|` of a 3×3 Sobel (at most 1020).
#[inline(always)]
fn sector(ax: u16, ay: u16) -> (i16, i16) {
    const TG22_X2: u32 = 2 * TG22 as u32;
    let mask16 = |c: bool| -i16::from(c);
    let ay = ay as i16;
    let q = ((u32::from(ax) * TG22_X2) >> 16) as i16;
    let r_nonzero = ax.wrapping_mul(TG22_X2 as u16) != 0;
    let horizontal = mask16(ay < q) | (mask16(ay == q) & mask16(r_nonzero));
    let vertical = mask16(ay > q + 2 * ax as i16) & !horizontal;
    (horizontal, vertical)
}

/// Non-maximum suppression of one row into `map_row` (0 none, 1 weak, 2 strong).
///
/// `rows` are the magnitude rows above, at and below, each `w + 2` long with
/// the zero border. Branch-free over fixed-length slices so that it
/// vectorises: on noisy IR frames every comparison is a coin toss, and this
/// form measured about 3× faster than a branchy per-pixel loop on the bench
/// frames (`beadtrack bench`).
///
/// The direction test is OpenCV's `|dy|·2^15 < |dx|·tan22.5°·2^15` (and its
/// 67.5° twin), done exactly in 16-bit lanes: with `q = ⌊|dx|·13573 / 2^15⌋`
/// (a high-half multiply by 2·13573) and `r ≠ 0` its remainder test (the low
/// half), the pixel is horizontal when `|dy| < q`, or `|dy| = q` and
/// `r ≠ 0`, and vertical when `|dy| > q + 2|dx|`.
#[inline(always)]
fn nms_row<M: Magnitude>(
    rows: [&[M]; 3],
    dx: &[i16],
    dy: &[i16],
    (low, high): (M, M),
    symmetric: bool,
    map_row: &mut [u8],
) {
    let w = map_row.len();
    let (dx, dy) = (&dx[..w], &dy[..w]);
    let (p0, p1, p2) = (&rows[0][..w], &rows[0][1..w + 1], &rows[0][2..w + 2]);
    let (c0, c1, c2) = (&rows[1][..w], &rows[1][1..w + 1], &rows[1][2..w + 2]);
    let (n0, n1, n2) = (&rows[2][..w], &rows[2][1..w + 1], &rows[2][2..w + 2]);
    // Masks are 0 or -1 and selects are bit operations, so every lane does
    // the same work.
    let sel = |mask: M, a: M, b: M| b ^ ((a ^ b) & mask);
    let mask = |c: bool| -M::from(i16::from(c));
    for x in 0..w {
        let m = c1[x];
        let (xs, ys) = (dx[x], dy[x]);
        let (horizontal16, vertical16) = sector(xs.unsigned_abs(), ys.unsigned_abs());
        let (horizontal, vertical) = (M::from(horizontal16), M::from(vertical16));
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
        map_row[x] = (weak & M::from(1)).low_byte() + (strong & M::from(1)).low_byte();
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
    let (dx, dy) = (&s.dx[y * w..(y + 1) * w], &s.dy[y * w..(y + 1) * w]);
    if s.norm == GradientNorm::L2 {
        let m = &s.mag;
        let rows = [&m[y * mw..(y + 1) * mw], &m[(y + 1) * mw..(y + 2) * mw], &m[(y + 2) * mw..(y + 3) * mw]];
        nms_row(rows, dx, dy, (nms.low, nms.high), nms.symmetric, map_row);
    } else {
        let m = &s.mag16;
        let rows = [&m[y * mw..(y + 1) * mw], &m[(y + 1) * mw..(y + 2) * mw], &m[(y + 2) * mw..(y + 3) * mw]];
        let clamp = |t: i32| t.min(i32::from(i16::MAX)) as i16;
        nms_row(rows, dx, dy, (clamp(nms.low), clamp(nms.high)), nms.symmetric, map_row);
    }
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

/// The high threshold of a fused run, decided once the gradient is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HighThreshold {
    /// A gradient magnitude.
    Magnitude(f64),
    /// This fraction of the largest gradient magnitude.
    FractionOfMax(f64),
    /// MATLAB's percentile rule ([`percentile_high_threshold`]) with this
    /// not-edge fraction.
    Percentile(f64),
}

/// [`canny`] in one call for any threshold rule: the gradient, the high
/// threshold (`low = low_ratio × high`), suppression, hysteresis, and the
/// hull candidates collected in the final pass (see
/// [`crate::hull::row_extremes`]). Returns (high threshold, edge count).
#[multiversion(targets("x86_64+avx2+fma"))]
pub fn canny_with_extremes(
    src: &Frame<u8>,
    (high, low_ratio): (HighThreshold, f64),
    (norm, ties): (GradientNorm, NmsTies),
    s: &mut CannyScratch,
    dst: &mut Frame<u8>,
    mut extremes: Option<&mut Vec<beadtrack_core::Point2>>,
) -> (f64, usize) {
    let (w, h) = (src.width(), src.height());
    prepare(s, w, h, norm);
    dst.reshape(w, h);
    if let Some(e) = extremes.as_deref_mut() {
        e.clear();
    }
    if w == 0 || h == 0 {
        return (0.0, 0);
    }
    for y in 0..h {
        gradient_row(src, y, s);
    }
    let high = match high {
        HighThreshold::Magnitude(t) => t,
        HighThreshold::FractionOfMax(f) => f * max_magnitude(s),
        HighThreshold::Percentile(p) => percentile_high_threshold(s, p),
    };
    let nms = Nms::new(CannyParams { low: low_ratio * high, high, norm, ties });
    s.stack.clear();
    for y in 0..h {
        nms_at(s, y, nms);
    }
    (high, trace(s, dst, extremes))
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
    gradient(src, params.norm, scratch);
    hysteresis(scratch, params, dst)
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
    fn the_fused_pass_equals_gradient_then_hysteresis_for_every_rule() {
        // A noisy ramp with a bright band: many weak, strong and tied pixels.
        let (w, h) = (61, 47);
        let mut state = 12345u32;
        let img = Frame::from_vec(
            w,
            h,
            (0..w * h)
                .map(|i| {
                    state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    let band = if (i % w).abs_diff(30) < 6 { 90 } else { 0 };
                    (40 + (i / w) + band + (state >> 28) as usize).min(255) as u8
                })
                .collect(),
        )
        .unwrap();
        for norm in [GradientNorm::L1, GradientNorm::L2] {
            for ties in [NmsTies::OpenCv, NmsTies::Symmetric] {
                let mut s = CannyScratch::default();
                gradient(&img, norm, &mut s);
                let max = max_magnitude(&s);
                let pct = percentile_high_threshold(&s, 0.7);
                for (rule, high) in [
                    (HighThreshold::Magnitude(60.0), 60.0),
                    (HighThreshold::FractionOfMax(0.3), 0.3 * max),
                    (HighThreshold::Percentile(0.7), pct),
                ] {
                    let (mut want, mut got) = (Frame::default(), Frame::default());
                    gradient(&img, norm, &mut s);
                    let n_want = hysteresis(&mut s, CannyParams { low: 0.4 * high, high, norm, ties }, &mut want);
                    let mut ext = Vec::new();
                    let (t, n) = canny_with_extremes(&img, (rule, 0.4), (norm, ties), &mut s, &mut got, Some(&mut ext));
                    assert_eq!((t, n), (high, n_want), "{norm:?} {ties:?} {rule:?}");
                    assert_eq!(got, want, "{norm:?} {ties:?} {rule:?}");
                    let mut want_ext = Vec::new();
                    crate::hull::row_extremes(&want, &mut want_ext);
                    assert_eq!(ext, want_ext);
                    assert!(n > 20, "the test image needs edges ({n})");
                }
            }
        }
    }

    #[test]
    fn sixteen_bit_sectors_equal_opencvs_q15_test_for_every_sobel_gradient() {
        for ax in 0..=1020i64 {
            for ay in 0..=1020i64 {
                let tg22x = ax * TG22;
                let tg67x = tg22x + (ax << 16);
                let horizontal = (ay << 15) < tg22x;
                let vertical = !horizontal && (ay << 15) > tg67x;
                let (h, v) = sector(ax as u16, ay as u16);
                assert_eq!((h != 0, v != 0), (horizontal, vertical), "|dx| {ax} |dy| {ay}");
            }
        }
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
