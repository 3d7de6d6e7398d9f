//! Median filter (thesis section 4.1.3, MATLAB `medfilt2`).
//!
//! The 3×3 case is written by hand: imageproc's median takes a generic path
//! and OpenCV's reference is ~0.1 ms at 320×256. Here each output is
//! `med3(max of column minima, med3 of column medians, min of column maxima)`,
//! which is exactly the median of the nine values, computed with slice-wide
//! `min`/`max` that the compiler turns into SIMD. Other odd sizes use a
//! selection per pixel.

use beadtrack_core::Frame;
use serde::{Deserialize, Serialize};

/// What lies beyond the frame edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum MedianBorder {
    /// Edge pixels repeat (OpenCV `medianBlur`). Keeps the border free of
    /// false dark corners, which would become Canny edges.
    #[default]
    Replicate,
    /// Zeros (MATLAB `medfilt2` default).
    Zero,
}

#[inline(always)]
fn sort3(a: u8, b: u8, c: u8) -> (u8, u8, u8) {
    let lo = a.min(b);
    let hi = a.max(b);
    (lo.min(c), hi.min(c).max(lo), hi.max(c))
}

#[inline(always)]
fn med3(a: u8, b: u8, c: u8) -> u8 {
    a.min(b).max(a.max(b).min(c))
}

/// Scratch rows for [`median3`].
#[derive(Debug, Default, Clone)]
pub struct MedianScratch {
    lo: Vec<u8>,
    mid: Vec<u8>,
    hi: Vec<u8>,
    zero: Vec<u8>,
    window: Vec<u8>,
}

/// 3×3 median of `src` into `dst` (resized to match).
pub fn median3(src: &Frame<u8>, border: MedianBorder, scratch: &mut MedianScratch, dst: &mut Frame<u8>) {
    let (w, h) = (src.width(), src.height());
    dst.reshape(w, h);
    if w == 0 || h == 0 {
        return;
    }
    let s = scratch;
    // Column sorts for padded columns -1..=w.
    for v in [&mut s.lo, &mut s.mid, &mut s.hi] {
        v.clear();
        v.resize(w + 2, 0);
    }
    s.zero.clear();
    s.zero.resize(w, 0);
    for y in 0..h {
        let (above, below) = match border {
            MedianBorder::Replicate => (src.row(y.saturating_sub(1)), src.row((y + 1).min(h - 1))),
            MedianBorder::Zero => (
                if y == 0 { &s.zero[..] } else { src.row(y - 1) },
                if y + 1 == h { &s.zero[..] } else { src.row(y + 1) },
            ),
        };
        let (above, here, below) = (&above[..w], &src.row(y)[..w], &below[..w]);
        // Vectorisable: element-wise over three rows.
        {
            let (lo, mid, hi) = (&mut s.lo[1..=w], &mut s.mid[1..=w], &mut s.hi[1..=w]);
            for x in 0..w {
                let (a, b, c) = sort3(above[x], here[x], below[x]);
                lo[x] = a;
                mid[x] = b;
                hi[x] = c;
            }
        }
        match border {
            MedianBorder::Replicate => {
                for v in [&mut s.lo, &mut s.mid, &mut s.hi] {
                    v[0] = v[1];
                    v[w + 1] = v[w];
                }
            }
            MedianBorder::Zero => {
                for v in [&mut s.lo, &mut s.mid, &mut s.hi] {
                    v[0] = 0;
                    v[w + 1] = 0;
                }
            }
        }
        let out = &mut dst.row_mut(y)[..w];
        let (lo, mid, hi) = (&s.lo[..w + 2], &s.mid[..w + 2], &s.hi[..w + 2]);
        for x in 0..w {
            let a = lo[x].max(lo[x + 1]).max(lo[x + 2]);
            let b = med3(mid[x], mid[x + 1], mid[x + 2]);
            let c = hi[x].min(hi[x + 1]).min(hi[x + 2]);
            out[x] = med3(a, b, c);
        }
    }
}

/// k×k median (k odd) of `src` into `dst`. `k = 1` copies; `k = 3` takes the fast path.
pub fn median_filter(
    src: &Frame<u8>,
    k: usize,
    border: MedianBorder,
    scratch: &mut MedianScratch,
    dst: &mut Frame<u8>,
) {
    let (w, h) = (src.width(), src.height());
    if k <= 1 {
        dst.reshape(w, h);
        dst.as_mut_slice().copy_from_slice(src.as_slice());
        return;
    }
    if k == 3 {
        return median3(src, border, scratch, dst);
    }
    dst.reshape(w, h);
    let r = (k / 2) as isize;
    let win = &mut scratch.window;
    for y in 0..h as isize {
        for x in 0..w as isize {
            win.clear();
            for dy in -r..=r {
                for dx in -r..=r {
                    let (sx, sy) = (x + dx, y + dy);
                    let inside = sx >= 0 && sy >= 0 && sx < w as isize && sy < h as isize;
                    let v = match (inside, border) {
                        (true, _) => src.as_slice()[sy as usize * w + sx as usize],
                        (false, MedianBorder::Zero) => 0,
                        (false, MedianBorder::Replicate) => {
                            let cx = sx.clamp(0, w as isize - 1) as usize;
                            let cy = sy.clamp(0, h as isize - 1) as usize;
                            src.as_slice()[cy * w + cx]
                        }
                    };
                    win.push(v);
                }
            }
            let mid = win.len() / 2;
            let (_, m, _) = win.select_nth_unstable(mid);
            dst.as_mut_slice()[y as usize * w + x as usize] = *m;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn naive(src: &Frame<u8>, border: MedianBorder) -> Frame<u8> {
        let mut out = Frame::default();
        let (w, h) = (src.width(), src.height());
        out.reshape(w, h);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut v = Vec::new();
                for dy in -1..=1isize {
                    for dx in -1..=1isize {
                        let (sx, sy) = (x + dx, y + dy);
                        let inside = sx >= 0 && sy >= 0 && sx < w as isize && sy < h as isize;
                        v.push(match (inside, border) {
                            (true, _) => src.as_slice()[sy as usize * w + sx as usize],
                            (false, MedianBorder::Zero) => 0,
                            (false, MedianBorder::Replicate) => src.as_slice()
                                [sy.clamp(0, h as isize - 1) as usize * w + sx.clamp(0, w as isize - 1) as usize],
                        });
                    }
                }
                v.sort_unstable();
                out.as_mut_slice()[y as usize * w + x as usize] = v[4];
            }
        }
        out
    }

    proptest! {
        #[test]
        fn fast_3x3_equals_sorting(w in 1usize..20, h in 1usize..20, seed in any::<u64>(), zero in any::<bool>()) {
            let mut state = seed | 1;
            let data: Vec<u8> = (0..w * h).map(|_| { state ^= state << 13; state ^= state >> 7; state ^= state << 17; (state % 7 * 40) as u8 }).collect();
            let src = Frame::from_vec(w, h, data).unwrap();
            let border = if zero { MedianBorder::Zero } else { MedianBorder::Replicate };
            let mut out = Frame::default();
            median3(&src, border, &mut MedianScratch::default(), &mut out);
            prop_assert_eq!(out, naive(&src, border));
        }
    }

    #[test]
    fn larger_windows_remove_wider_specks() {
        let mut src = Frame::filled(9, 9, 10u8);
        for y in 3..6 {
            for x in 3..6 {
                src.as_mut_slice()[y * 9 + x] = 200;
            }
        }
        let mut out = Frame::default();
        let mut s = MedianScratch::default();
        median_filter(&src, 3, MedianBorder::Replicate, &mut s, &mut out);
        assert!(out.as_slice().contains(&200));
        median_filter(&src, 5, MedianBorder::Replicate, &mut s, &mut out);
        assert!(out.as_slice().iter().all(|&v| v == 10));
    }
}
