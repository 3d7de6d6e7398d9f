//! Binary morphology with rectangular structuring elements, and hole filling
//! (thesis section 4.1.4; MATLAB `imdilate`, `imerode`, `imopen`, `imclose`,
//! `imfill(BW, 'holes')`).
//!
//! Masks hold 0 and 255. A rectangle is separable, so each operation is a
//! row pass and a column pass (the thesis notes the same saving), each a
//! running max/min over shifted slices that vectorises. Outside the image,
//! dilation sees background and erosion sees foreground (both MATLAB's and
//! OpenCV's defaults), so the border never erodes a bead that touches it.
//!
//! Even-sized elements have no centre. MATLAB anchors at
//! `floor((k + 1) / 2)` (1-based) and reflects the element for dilation;
//! OpenCV anchors at `k / 2` without reflection. Both give the same dilation,
//! but erosions differ by one pixel; [`AnchorConvention`] picks one.

use beadtrack_core::Frame;
use serde::{Deserialize, Serialize};

/// A morphology operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum MorphOp {
    /// Grow the foreground.
    Dilate,
    /// Shrink the foreground.
    Erode,
    /// Erode then dilate: removes specks smaller than the element.
    Open,
    /// Dilate then erode: closes gaps and holes smaller than the element.
    Close,
}

/// Anchor of even-sized elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum AnchorConvention {
    /// MATLAB `strel('rectangle')` semantics.
    #[default]
    Matlab,
    /// OpenCV `getStructuringElement(MORPH_RECT)` with the default anchor.
    OpenCv,
}

/// A rectangular structuring element.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RectElement {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Anchor convention for even sides.
    pub anchor: AnchorConvention,
}

/// Offsets `[lo, hi]` that a 1-D pass of side `k` reads, relative to the output pixel.
fn offsets(k: usize, anchor: AnchorConvention, dilate: bool) -> (isize, isize) {
    let k = k.max(1) as isize;
    match anchor {
        AnchorConvention::Matlab => {
            let c = (k - 1) / 2;
            if dilate { (-(k - 1 - c), c) } else { (-c, k - 1 - c) }
        }
        AnchorConvention::OpenCv => {
            let a = k / 2;
            (-a, k - 1 - a)
        }
    }
}

/// Reusable memory for morphology.
#[derive(Debug, Default, Clone)]
pub struct MorphScratch {
    tmp: Frame<u8>,
    tmp2: Frame<u8>,
    stack: Vec<u32>,
}

#[inline(always)]
fn combine(dilate: bool, a: u8, b: u8) -> u8 {
    if dilate { a.max(b) } else { a.min(b) }
}

/// `d[i] = combine(d[i], s[i])` over two equal-length slices.
#[inline(always)]
fn combine_into<const DILATE: bool>(d: &mut [u8], s: &[u8]) {
    for (dv, &sv) in d.iter_mut().zip(s) {
        *dv = combine(DILATE, *dv, sv);
    }
}

/// The horizontal pass. Each offset is one pass over the whole frame as a
/// flat slice (rows of a few hundred pixels are too short for wide vectors
/// to pay); the few pixels per row whose window crossed into the next or
/// previous row are then recomputed from their own row.
#[inline(always)]
fn pass_rows<const DILATE: bool>(src: &Frame<u8>, k: usize, anchor: AnchorConvention, dst: &mut Frame<u8>) {
    let (w, h) = (src.width(), src.height());
    dst.reshape(w, h);
    dst.as_mut_slice().copy_from_slice(src.as_slice());
    let (lo, hi) = offsets(k, anchor, DILATE);
    let (s, d) = (src.as_slice(), dst.as_mut_slice());
    let n = s.len();
    for o in lo..=hi {
        let a = o.unsigned_abs();
        if o == 0 || a >= n {
            continue;
        }
        if o > 0 {
            combine_into::<DILATE>(&mut d[..n - a], &s[a..]);
        } else {
            combine_into::<DILATE>(&mut d[a..], &s[..n - a]);
        }
    }
    // Border pixels: the window clipped to the row.
    let (left, right) = (lo.unsigned_abs().min(w), hi.max(0) as usize);
    for y in 0..h {
        let row = &s[y * w..(y + 1) * w];
        let out = &mut d[y * w..(y + 1) * w];
        let fix = |x: usize| {
            let from = x.saturating_sub(lo.unsigned_abs());
            let to = (x + hi.max(0) as usize).min(w - 1);
            let start = if DILATE { 0 } else { 255 };
            row[from..=to].iter().fold(start, |m, &v| combine(DILATE, m, v))
        };
        for x in (0..left.min(w)).chain(w.saturating_sub(right)..w) {
            out[x] = fix(x);
        }
    }
}

/// The vertical pass: each offset is one flat pass over the rows it reaches.
#[inline(always)]
fn pass_cols<const DILATE: bool>(src: &Frame<u8>, k: usize, anchor: AnchorConvention, dst: &mut Frame<u8>) {
    let (w, h) = (src.width(), src.height());
    dst.reshape(w, h);
    dst.as_mut_slice().copy_from_slice(src.as_slice());
    let (lo, hi) = offsets(k, anchor, DILATE);
    let (s, d) = (src.as_slice(), dst.as_mut_slice());
    for o in lo..=hi {
        let a = o.unsigned_abs();
        if o == 0 || a >= h {
            continue;
        }
        let rows = (h - a) * w;
        if o > 0 {
            combine_into::<DILATE>(&mut d[..rows], &s[a * w..]);
        } else {
            combine_into::<DILATE>(&mut d[a * w..], &s[..rows]);
        }
    }
}

#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
fn dilate_or_erode(src: &Frame<u8>, se: RectElement, dilate: bool, scratch: &mut MorphScratch, dst: &mut Frame<u8>) {
    // Monomorphised per operation, so that the inner loops are a plain
    // max or min, which vectorises.
    if dilate {
        pass_rows::<true>(src, se.width, se.anchor, &mut scratch.tmp);
        pass_cols::<true>(&scratch.tmp, se.height, se.anchor, dst);
    } else {
        pass_rows::<false>(src, se.width, se.anchor, &mut scratch.tmp);
        pass_cols::<false>(&scratch.tmp, se.height, se.anchor, dst);
    }
}

/// Applies one operation with a rectangular element; `dst` is resized.
///
/// ```
/// use beadtrack_core::Frame;
/// use beadtrack_vision::morphology::{morph, AnchorConvention, MorphOp, MorphScratch, RectElement};
/// let mut m = Frame::filled(7, 7, 0u8);
/// m.as_mut_slice()[3 * 7 + 3] = 255;
/// let se = RectElement { width: 3, height: 3, anchor: AnchorConvention::Matlab };
/// let mut out = Frame::default();
/// morph(&m, MorphOp::Dilate, se, &mut MorphScratch::default(), &mut out);
/// assert_eq!(out.as_slice().iter().filter(|&&v| v == 255).count(), 9);
/// ```
pub fn morph(src: &Frame<u8>, op: MorphOp, se: RectElement, scratch: &mut MorphScratch, dst: &mut Frame<u8>) {
    match op {
        MorphOp::Dilate => dilate_or_erode(src, se, true, scratch, dst),
        MorphOp::Erode => dilate_or_erode(src, se, false, scratch, dst),
        MorphOp::Open | MorphOp::Close => {
            let first_dilates = op == MorphOp::Close;
            let mut mid = std::mem::take(&mut scratch.tmp2);
            dilate_or_erode(src, se, first_dilates, scratch, &mut mid);
            dilate_or_erode(&mid, se, !first_dilates, scratch, dst);
            scratch.tmp2 = mid;
        }
    }
}

/// Background connectivity used to reach the border when filling holes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    /// Edge neighbours only.
    Four,
    /// Edge and corner neighbours.
    Eight,
}

/// MATLAB `imfill(BW, 'holes')`: background regions that cannot reach the
/// image border through `background` neighbours become foreground. In place.
pub fn fill_holes(mask: &mut Frame<u8>, background: Connectivity, scratch: &mut MorphScratch) {
    let (w, h) = (mask.width(), mask.height());
    if w == 0 || h == 0 {
        return;
    }
    // 0 = background not yet reached, 1 = reached from the border, 255 = foreground.
    let m = mask.as_mut_slice();
    for v in m.iter_mut() {
        if *v != 0 {
            *v = 255;
        }
    }
    let stack = &mut scratch.stack;
    stack.clear();
    let seed = |i: usize, m: &mut [u8], stack: &mut Vec<u32>| {
        if m[i] == 0 {
            m[i] = 1;
            stack.push(i as u32);
        }
    };
    for x in 0..w {
        seed(x, m, stack);
        seed((h - 1) * w + x, m, stack);
    }
    for y in 0..h {
        seed(y * w, m, stack);
        seed(y * w + w - 1, m, stack);
    }
    while let Some(i) = stack.pop() {
        let i = i as usize;
        let (x, y) = ((i % w) as isize, (i / w) as isize);
        for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)] {
            if background == Connectivity::Four && dx != 0 && dy != 0 {
                continue;
            }
            let (nx, ny) = (x + dx, y + dy);
            if nx >= 0 && ny >= 0 && nx < w as isize && ny < h as isize {
                let j = ny as usize * w + nx as usize;
                if m[j] == 0 {
                    m[j] = 1;
                    stack.push(j as u32);
                }
            }
        }
    }
    for v in m.iter_mut() {
        *v = if *v == 1 { 0 } else { 255 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn naive(src: &Frame<u8>, k: (usize, usize), anchor: AnchorConvention, dilate: bool) -> Frame<u8> {
        let (w, h) = (src.width() as isize, src.height() as isize);
        let (xl, xh) = offsets(k.0, anchor, dilate);
        let (yl, yh) = offsets(k.1, anchor, dilate);
        let mut out = src.clone();
        for y in 0..h {
            for x in 0..w {
                let mut acc = if dilate { 0u8 } else { 255u8 };
                for dy in yl..=yh {
                    for dx in xl..=xh {
                        let (sx, sy) = (x + dx, y + dy);
                        if sx >= 0 && sy >= 0 && sx < w && sy < h {
                            acc = combine(dilate, acc, src.as_slice()[(sy * w + sx) as usize]);
                        }
                    }
                }
                out.as_mut_slice()[(y * w + x) as usize] = acc;
            }
        }
        out
    }

    proptest! {
        #[test]
        fn separable_passes_equal_the_full_window(
            w in 1usize..24, h in 1usize..24, kw in 1usize..8, kh in 1usize..8,
            seed in any::<u64>(), dilate in any::<bool>(), ocv in any::<bool>()
        ) {
            let mut s = seed | 1;
            let data: Vec<u8> = (0..w * h).map(|_| { s ^= s << 13; s ^= s >> 7; s ^= s << 17; if s % 3 == 0 { 255 } else { 0 } }).collect();
            let src = Frame::from_vec(w, h, data).unwrap();
            let anchor = if ocv { AnchorConvention::OpenCv } else { AnchorConvention::Matlab };
            let se = RectElement { width: kw, height: kh, anchor };
            let mut out = Frame::default();
            morph(&src, if dilate { MorphOp::Dilate } else { MorphOp::Erode }, se, &mut MorphScratch::default(), &mut out);
            prop_assert_eq!(out, naive(&src, (kw, kh), anchor, dilate));
        }
    }

    #[test]
    fn even_anchors_differ_only_for_erosion() {
        assert_eq!(offsets(4, AnchorConvention::Matlab, true), offsets(4, AnchorConvention::OpenCv, true));
        assert_eq!(offsets(4, AnchorConvention::Matlab, false), (-1, 2));
        assert_eq!(offsets(4, AnchorConvention::OpenCv, false), (-2, 1));
        assert_eq!(offsets(5, AnchorConvention::Matlab, false), (-2, 2));
    }

    #[test]
    fn fill_holes_fills_enclosed_background_only() {
        #[rustfmt::skip]
        let px = vec![
            0,   0,   0,   0,   0,   0,
            0, 255, 255, 255, 255,   0,
            0, 255,   0,   0, 255,   0,
            0, 255, 255, 255, 255,   0,
            0,   0,   0,   0,   0,   0,
        ];
        let mut m = Frame::from_vec(6, 5, px).unwrap();
        fill_holes(&mut m, Connectivity::Four, &mut MorphScratch::default());
        assert_eq!(m.as_slice().iter().filter(|&&v| v == 255).count(), 12);
        assert_eq!(m.get(0, 0), Some(0));
    }

    #[test]
    fn corner_gap_counts_as_a_hole_only_with_four_connectivity() {
        #[rustfmt::skip]
        let px = vec![
            255, 255, 255,   0,
            255, 255,   0, 255,
            255, 255, 255, 255,
            255, 255, 255, 255,
        ];
        let src = Frame::from_vec(4, 4, px).unwrap();
        let mut a = src.clone();
        fill_holes(&mut a, Connectivity::Four, &mut MorphScratch::default());
        assert_eq!(a.get(2, 1), Some(255));
        let mut b = src.clone();
        fill_holes(&mut b, Connectivity::Eight, &mut MorphScratch::default());
        assert_eq!(b.get(2, 1), Some(0));
    }
}
