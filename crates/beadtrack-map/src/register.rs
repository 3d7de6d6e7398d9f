//! Bounded phase correlation (issue #12): the shift between a frame,
//! resampled onto the mosaic's grid at its logged pose, and the mosaic built
//! so far, over their overlap. The cross-power spectrum is whitened, so the
//! correlation peak is sharp on plate texture and nothing else; the peak is
//! searched only within ±`max_px`, so a bad match cannot move a frame far,
//! and it is taken only when it stands out of the correlation surface
//! (peak-to-sidelobe ratio), so noise alone moves nothing.
//!
//! The FFTs are `rustfft`'s; the 2-D transform (rows, then columns through a
//! transpose), the window and the peak search are ours: no crate of the
//! ecosystem does bounded, masked phase correlation.

use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftDirection, FftPlannerScalar, FftPlannerSse};

/// rustfft's SSE planner, or its scalar one on a CPU without SSE4.1 and on
/// every other architecture (`FftPlanner` used NEON on aarch64). Not
/// `FftPlanner`, whose AVX algorithms, instantiated here, took this crate's
/// two builds in the test run from 45 to 78 s of CPU (the whole test build
/// from 375 to 396 s on 2 cores); with them, a map of seq1a's 36 frames
/// took 0.61 s, and with SSE it takes 0.85 s (best of 5).
enum Planner {
    Sse(FftPlannerSse<f32>),
    Scalar(FftPlannerScalar<f32>),
}

impl Planner {
    fn new() -> Self {
        FftPlannerSse::new().map_or_else(|()| Planner::Scalar(FftPlannerScalar::new()), Planner::Sse)
    }

    fn plan(&mut self, len: usize, direction: FftDirection) -> Arc<dyn Fft<f32>> {
        match self {
            Planner::Sse(p) => p.plan_fft(len, direction),
            Planner::Scalar(p) => p.plan_fft(len, direction),
        }
    }
}

/// A shift found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Shift {
    /// `a(p) ≈ b(p − d)`: the content of `a` sits `d` pixels from where `b` has it, `[x, y]`.
    pub d_px: [f64; 2],
    /// Peak-to-sidelobe ratio of the correlation peak.
    pub psr: f64,
}

/// Reusable FFT plans and buffers.
pub(crate) struct Correlator {
    planner: Planner,
    a: Vec<Complex32>,
    b: Vec<Complex32>,
    t: Vec<Complex32>,
}

impl Default for Correlator {
    fn default() -> Self {
        Correlator { planner: Planner::new(), a: Vec::new(), b: Vec::new(), t: Vec::new() }
    }
}

impl Correlator {
    /// The shift of `a` against `b`, both `w`×`h` row-major, over the pixels
    /// where `valid`; `None` when the overlap is too small or no peak stands
    /// out by `min_psr`.
    pub fn shift(
        &mut self,
        a: &[f32],
        b: &[f32],
        valid: &[bool],
        (w, h): (usize, usize),
        max_px: f64,
        min_psr: f64,
    ) -> Option<Shift> {
        let n = w * h;
        if w < 16 || h < 16 || a.len() != n || b.len() != n || valid.len() != n {
            return None;
        }
        let count = valid.iter().filter(|&&v| v).count();
        if count < n / 4 {
            return None;
        }
        let mean = |x: &[f32]| {
            x.iter().zip(valid).filter(|(_, v)| **v).map(|(x, _)| f64::from(*x)).sum::<f64>() / count as f64
        };
        let (ma, mb) = (mean(a) as f32, mean(b) as f32);
        // A Hann window over the box, so the box's borders do not correlate.
        let hann = |k: usize, len: usize| 0.5 - 0.5 * (std::f32::consts::TAU * (k as f32 + 0.5) / len as f32).cos();
        let wx: Vec<f32> = (0..w).map(|i| hann(i, w)).collect();
        let wy: Vec<f32> = (0..h).map(|j| hann(j, h)).collect();
        self.a.clear();
        self.b.clear();
        for k in 0..n {
            let win = if valid[k] { wx[k % w] * wy[k / w] } else { 0.0 };
            self.a.push(Complex32::new((a[k] - ma) * win, 0.0));
            self.b.push(Complex32::new((b[k] - mb) * win, 0.0));
        }
        let mut a = std::mem::take(&mut self.a);
        let mut b = std::mem::take(&mut self.b);
        self.fft2(&mut a, w, h, false);
        self.fft2(&mut b, w, h, false);
        for (x, y) in a.iter_mut().zip(&b) {
            let c = *x * y.conj();
            let mag = c.norm();
            *x = if mag > 1e-12 { c / mag } else { Complex32::new(0.0, 0.0) };
        }
        self.fft2(&mut a, w, h, true);
        let r: Vec<f32> = a.iter().map(|c| c.re).collect();
        (self.a, self.b) = (a, b);
        let m = (max_px.max(0.0).floor() as isize).min(w as isize / 2 - 2).min(h as isize / 2 - 2);
        let at = |dx: isize, dy: isize| {
            let (x, y) = (dx.rem_euclid(w as isize) as usize, dy.rem_euclid(h as isize) as usize);
            f64::from(r[y * w + x])
        };
        let (mut best, mut peak) = (f64::NEG_INFINITY, (0isize, 0isize));
        for dy in -m..=m {
            for dx in -m..=m {
                if at(dx, dy) > best {
                    (best, peak) = (at(dx, dy), (dx, dy));
                }
            }
        }
        // A peak on the window's rim may be the slope of one outside it.
        if m > 0 && (peak.0.abs() == m || peak.1.abs() == m) {
            return None;
        }
        // Sidelobes: the whole surface but the peak's 5×5.
        let (mut s, mut s2, mut k) = (0.0, 0.0, 0usize);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (ddx, ddy) = ((x - peak.0).rem_euclid(w as isize), (y - peak.1).rem_euclid(h as isize));
                let near = |d: isize, len: isize| d <= 2 || d >= len - 2;
                if near(ddx, w as isize) && near(ddy, h as isize) {
                    continue;
                }
                let v = f64::from(r[y as usize * w + x as usize]);
                s += v;
                s2 += v * v;
                k += 1;
            }
        }
        let mu = s / k as f64;
        let sd = (s2 / k as f64 - mu * mu).max(1e-30).sqrt();
        let psr = (best - mu) / sd;
        if psr.is_nan() || psr < min_psr {
            return None;
        }
        let parabola = |l: f64, c: f64, r: f64| {
            let den = l - 2.0 * c + r;
            if den < 0.0 { (0.5 * (l - r) / den).clamp(-0.5, 0.5) } else { 0.0 }
        };
        let fx = parabola(at(peak.0 - 1, peak.1), best, at(peak.0 + 1, peak.1));
        let fy = parabola(at(peak.0, peak.1 - 1), best, at(peak.0, peak.1 + 1));
        Some(Shift { d_px: [peak.0 as f64 + fx, peak.1 as f64 + fy], psr })
    }

    /// In-place 2-D FFT of a `w`×`h` row-major buffer (unnormalised).
    fn fft2(&mut self, x: &mut [Complex32], w: usize, h: usize, inverse: bool) {
        let (row, col) = if inverse {
            (self.planner.plan(w, FftDirection::Inverse), self.planner.plan(h, FftDirection::Inverse))
        } else {
            (self.planner.plan(w, FftDirection::Forward), self.planner.plan(h, FftDirection::Forward))
        };
        row.process(x);
        self.t.clear();
        self.t.resize(w * h, Complex32::new(0.0, 0.0));
        for j in 0..h {
            for i in 0..w {
                self.t[i * h + j] = x[j * w + i];
            }
        }
        col.process(&mut self.t);
        for i in 0..w {
            for j in 0..h {
                x[j * w + i] = self.t[i * h + j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use super::*;

    /// A textured scene as a function of position.
    fn scene(x: f64, y: f64) -> f32 {
        let h = |a: f64, b: f64| ((a * 12.9898 + b * 78.233).sin() * 43_758.545).fract();
        // Value noise on a 3 px lattice, bilinear: texture at every scale the correlation sees.
        let (gx, gy) = (x / 3.0, y / 3.0);
        let (ix, iy) = (gx.floor(), gy.floor());
        let (tx, ty) = (gx - ix, gy - iy);
        let v = h(ix, iy) * (1.0 - tx) * (1.0 - ty)
            + h(ix + 1.0, iy) * tx * (1.0 - ty)
            + h(ix, iy + 1.0) * (1.0 - tx) * ty
            + h(ix + 1.0, iy + 1.0) * tx * ty;
        (1000.0 * v + 5.0 * x) as f32
    }

    fn patch(w: usize, h: usize, d: [f64; 2]) -> Vec<f32> {
        (0..w * h).map(|k| scene((k % w) as f64 - d[0], (k / w) as f64 - d[1])).collect()
    }

    #[test]
    fn finds_a_subpixel_shift_within_the_bound_and_refuses_beyond_it() {
        let (w, h) = (96, 80);
        let b = patch(w, h, [0.0, 0.0]);
        let valid = vec![true; w * h];
        let mut c = Correlator::default();
        for d in [[2.3, -1.6], [-4.0, 3.5], [0.0, 0.0], [0.4, 0.3]] {
            let a = patch(w, h, d);
            let s = c.shift(&a, &b, &valid, (w, h), 6.0, 6.0).unwrap_or_else(|| panic!("no peak for {d:?}"));
            assert!((s.d_px[0] - d[0]).abs() < 0.25 && (s.d_px[1] - d[1]).abs() < 0.25, "{d:?}: {s:?}");
            assert!(s.psr > 10.0, "{s:?}");
        }
        // Beyond the bound: no shift, rather than a wrong one.
        let a = patch(w, h, [9.0, 0.0]);
        assert_eq!(c.shift(&a, &b, &valid, (w, h), 4.0, 6.0), None);
    }

    #[test]
    fn noise_alone_and_a_small_overlap_move_nothing() {
        let (w, h) = (64, 64);
        let mut seed = 1u64;
        let mut noise = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (seed >> 40) as f32
        };
        let a: Vec<f32> = (0..w * h).map(|_| noise()).collect();
        let b: Vec<f32> = (0..w * h).map(|_| noise()).collect();
        let valid = vec![true; w * h];
        assert_eq!(Correlator::default().shift(&a, &b, &valid, (w, h), 5.0, 8.0), None);
        let b = patch(w, h, [0.0, 0.0]);
        let a = patch(w, h, [1.0, 0.0]);
        let small: Vec<bool> = (0..w * h).map(|k| k % w < 10).collect();
        assert_eq!(Correlator::default().shift(&a, &b, &small, (w, h), 5.0, 6.0), None);
        // Bad sizes.
        assert_eq!(Correlator::default().shift(&a, &b[1..], &valid, (w, h), 5.0, 6.0), None);
    }
}
