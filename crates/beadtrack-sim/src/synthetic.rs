//! The synthetic IR scene of `shared/bench/gen_images.py`, in Rust.
//!
//! Raw 16-bit counts: a plate at 6000 counts with low-frequency illumination
//! (ramp and a broad warm blob, about ±300), Gaussian temporal noise σ = 60
//! and column fixed-pattern noise σ = 8; a bead about 12 % of the width wide
//! along an S-curve or a diagonal, +800 counts at the crown, dome profile,
//! soft tanh edges and chevron ripples (±12 %); a dark lamp region on the
//! left (−2500 counts, about 14 % of the width); four thin scratches.
//!
//! The random streams differ from numpy's, so frames are statistically, not
//! bit-for-bit, the same as the Python ones. The bead centreline is returned
//! as ground truth.

use beadtrack_core::Frame;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Path of the bead centreline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BeadPath {
    /// An S-curve, `x = 0.57 w + 0.13 w sin(k y + phase)`.
    SCurve,
    /// A straight diagonal from `x = 0.35 w` (top) to `0.80 w` (bottom).
    Diagonal,
}

/// Parameters of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneParams {
    /// Noise seed.
    pub seed: u64,
    /// Bead path.
    pub path: BeadPath,
    /// Phase (drift of the bead between frames).
    pub phase: f64,
}

impl SceneParams {
    /// Frame `i` of a benchmark sequence: alternating S-curve and diagonal, drifting.
    pub fn bench(i: usize) -> Self {
        SceneParams {
            seed: 1000 + i as u64,
            path: if i.is_multiple_of(2) { BeadPath::SCurve } else { BeadPath::Diagonal },
            phase: 0.35 * i as f64,
        }
    }

    /// Bead centreline column at row `y` (pixels) and its slope dx/dy.
    pub fn centreline(&self, w: usize, h: usize, y: f64) -> (f64, f64) {
        let (wf, hf) = (w as f64, h as f64);
        match self.path {
            BeadPath::SCurve => {
                let amp = 0.13 * wf;
                let k = 2.0 * std::f64::consts::PI * 0.85 / hf;
                (0.57 * wf + amp * (k * y + self.phase).sin(), amp * k * (k * y + self.phase).cos())
            }
            BeadPath::Diagonal => {
                let (x0, x1) = (0.35 * wf, 0.80 * wf);
                (x0 + (x1 - x0) * y / hf + 0.02 * wf * self.phase.sin(), (x1 - x0) / hf)
            }
        }
    }
}

/// Frame `i` of the benchmark sequence at `w`×`h`.
pub fn bench_frame(w: usize, h: usize, i: usize) -> Frame<u16> {
    make_frame(w, h, SceneParams::bench(i))
}

/// One synthetic frame.
pub fn make_frame(w: usize, h: usize, p: SceneParams) -> Frame<u16> {
    let (wf, hf) = (w as f64, h as f64);
    let mut rng = StdRng::seed_from_u64(p.seed);
    let noise = Normal::new(0.0, 60.0).expect("valid sigma");
    let fpn_dist = Normal::new(0.0, 8.0).expect("valid sigma");
    let fpn: Vec<f64> = (0..w).map(|_| fpn_dist.sample(&mut rng)).collect();
    let mut srng = StdRng::seed_from_u64(1234 + p.seed % 3);
    struct Scratch {
        px: f64,
        py: f64,
        dx: f64,
        dy: f64,
        half_len: f64,
        amp: f64,
        width: f64,
    }
    let scratches: Vec<Scratch> = (0..4)
        .map(|_| {
            let px = srng.random_range(0.2 * wf..0.95 * wf);
            let py = srng.random_range(0.05 * hf..0.95 * hf);
            let ang: f64 = srng.random_range(0.0..std::f64::consts::PI);
            let length = srng.random_range(0.15..0.4) * wf;
            let sign = if srng.random_bool(0.5) { 1.0 } else { -1.0 };
            let amp = sign * srng.random_range(90.0..150.0);
            let width = srng.random_range(0.5..0.9) * (wf / 640.0).max(1.0);
            Scratch { px, py, dx: ang.cos(), dy: ang.sin(), half_len: 0.5 * length, amp, width }
        })
        .collect();
    let half = 0.5 * 0.12 * wf;
    let soft = 0.12 * half;
    let period = (0.035 * wf).max(4.0);
    let mut data = Vec::with_capacity(w * h);
    for yi in 0..h {
        let y = yi as f64;
        let v = y / hf;
        let (xc, dxc) = p.centreline(w, h, y);
        let norm = (1.0 + dxc * dxc).sqrt();
        let t = y * norm;
        let lamp_x = 0.14 * wf + 0.015 * wf * (2.0 * std::f64::consts::PI * v * 1.3 + 0.7).sin();
        for (xi, &fpn_x) in fpn.iter().enumerate() {
            let x = xi as f64;
            let u = x / wf;
            let mut val = 6000.0;
            val += 260.0 * (u - 0.5) + 140.0 * (v - 0.5);
            val += 220.0 * (-((u - 0.68).powi(2) + (v - 0.42).powi(2)) / (2.0 * 0.32f64.powi(2))).exp();
            let d = (x - xc) / norm;
            let edge = 0.5 * (1.0 - ((d.abs() - half) / soft).tanh());
            let dome = (1.0 - 0.35 * (d / half).powi(2)).clamp(0.0, 1.0);
            let ripple =
                1.0 + 0.12 * (2.0 * std::f64::consts::PI * (t - 0.8 * d * d / half) / period + 3.0 * p.phase).sin();
            val += 800.0 * edge * dome * ripple;
            val += -2500.0 * 0.5 * (1.0 - ((x - lamp_x) / (0.01 * wf + 0.5)).tanh());
            for s in &scratches {
                let along = (x - s.px) * s.dx + (y - s.py) * s.dy;
                let across = -(x - s.px) * s.dy + (y - s.py) * s.dx;
                let inside = (1.0 - along.abs() / s.half_len).clamp(0.0, 1.0).powf(0.3);
                val += s.amp * inside * (-across * across / (2.0 * s.width * s.width)).exp();
            }
            val += fpn_x + noise.sample(&mut rng);
            data.push(val.round().clamp(0.0, 65535.0) as u16);
        }
    }
    Frame::from_vec(w, h, data).expect("size matches")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_have_the_documented_levels() {
        let f = bench_frame(320, 256, 0);
        let px = f.as_slice();
        let mean = px.iter().map(|&v| f64::from(v)).sum::<f64>() / px.len() as f64;
        assert!((5000.0..7000.0).contains(&mean), "{mean}");
        // Lamp side darker than the plate, bead brighter.
        let row = f.row(128);
        assert!(row[5] < 4500, "{}", row[5]);
        let (xc, _) = SceneParams::bench(0).centreline(320, 256, 128.0);
        assert!(row[xc as usize] > 6400, "{}", row[xc as usize]);
        assert_eq!(f, bench_frame(320, 256, 0), "deterministic");
    }
}
