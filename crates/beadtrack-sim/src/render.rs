//! The simulated IR camera over a scenario's plate: renders 14-bit frames for
//! any camera pose, deterministically per seed, and answers ground-truth
//! questions about that pose (thesis section 5.2's metric).

use beadtrack_core::{Frame, Pose};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::path::{BeadPath, Mm};
use crate::scenario::{LampSide, Scenario};

/// Largest distance between a splatted chord and the true centreline (mm).
const SAGITTA_MM: f64 = 0.004;

/// Chords of a path that stay within [`SAGITTA_MM`] of it.
fn chords(path: &BeadPath) -> Vec<(Mm, Mm, f64)> {
    match path {
        BeadPath::Arc { radius_mm, .. } => path.pieces((8.0 * radius_mm * SAGITTA_MM).sqrt()),
        BeadPath::Polyline { points, s } => {
            let mut out = Vec::new();
            let mut i = 0;
            while i + 1 < points.len() {
                // Grow the chord while every vertex it skips stays close to it.
                let mut j = i + 1;
                while j + 1 < points.len() {
                    let (a, b) = (points[i], points[j + 1]);
                    let ab = [b[0] - a[0], b[1] - a[1]];
                    let len = ab[0].hypot(ab[1]);
                    let ok = (i + 1..=j).all(|k| {
                        let p = points[k];
                        ((p[0] - a[0]) * ab[1] - (p[1] - a[1]) * ab[0]).abs() / len <= SAGITTA_MM
                    });
                    if !ok {
                        break;
                    }
                    j += 1;
                }
                out.push((points[i], points[j], s[i]));
                i = j;
            }
            out
        }
    }
}

/// `sin(2π t)` from a table with linear interpolation (ripples and machining
/// marks only; about 1e-4 absolute error, far below the sensor noise).
struct SinTable([f32; SIN_N + 1]);
const SIN_N: usize = 1024;

impl SinTable {
    fn new() -> Self {
        let mut t = [0f32; SIN_N + 1];
        for (i, v) in t.iter_mut().enumerate() {
            *v = (std::f64::consts::TAU * i as f64 / SIN_N as f64).sin() as f32;
        }
        SinTable(t)
    }
    #[inline]
    fn sin_turns(&self, t: f64) -> f64 {
        // Fraction of a turn without fmod/floor (library calls on baseline x86-64).
        let fr = t - (t as i64) as f64;
        let fr = if fr < 0.0 { fr + 1.0 } else { fr };
        let f = if fr.is_finite() { fr * SIN_N as f64 } else { 0.0 };
        let i = (f as usize).min(SIN_N - 1);
        let a = f64::from(self.0[i]);
        a + (f64::from(self.0[i + 1]) - a) * (f - i as f64)
    }
    #[inline]
    fn cos_turns(&self, t: f64) -> f64 {
        self.sin_turns(t + 0.25)
    }
}

impl std::fmt::Debug for SinTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SinTable")
    }
}

impl Clone for SinTable {
    fn clone(&self) -> Self {
        SinTable(self.0)
    }
}

/// A scratch segment on the plate.
#[derive(Debug, Clone, Copy)]
struct Scratch {
    a: Mm,
    b: Mm,
    /// Signed relative brightness.
    contrast: f64,
}

/// A specular spot.
#[derive(Debug, Clone, Copy)]
struct Spot {
    c: Mm,
}

/// Per-bead constants of the cross-section profile.
#[derive(Debug, Clone, Copy)]
struct BeadConsts {
    width0_mm: f64,
    dwidth_per_mm: f64,
    /// Half-width in pixels per mm of width.
    half_per_mm: f64,
    inv_soft: f64,
    contrast: f64,
    ripple: f64,
    inv_period: f64,
    wobble_mm: f64,
    inv_wobble_period: f64,
    /// Phases (turns) of the two sines of each edge: [left a, left b, right a, right b].
    wobble_phase: [f64; 4],
    /// Index into `Simulator::gaps` of this bead's first gap, and their number.
    gaps: (usize, usize),
    /// Brightness along the bead: ± fraction, 1 / period (1/mm), phases (turns).
    bright_var: f64,
    inv_bright_period: f64,
    bright_phase: [f64; 2],
    /// The crown's offset (fraction of the half width, + right) and the toe asymmetry.
    crown_offset: f64,
    toe: f64,
}

/// A clamp ready to render: centre, axes, half sizes (mm) and level (counts).
#[derive(Debug, Clone, Copy)]
struct ClampK {
    c: Mm,
    cos: f64,
    sin: f64,
    half: [f64; 2],
    level: f64,
}

/// Camera pose as a map between image pixels and plate millimetres.
#[derive(Debug, Clone, Copy)]
struct Projection {
    cx: f64,
    cy: f64,
    m: f64,
    sin: f64,
    cos: f64,
    x: f64,
    y: f64,
}

impl Projection {
    /// Pixel (u, v) → plate mm.
    #[inline]
    fn to_plate(self, u: f64, v: f64) -> Mm {
        let (a, b) = ((u - self.cx) * self.m, (v - self.cy) * self.m);
        [self.x + self.cos * a - self.sin * b, self.y + self.sin * a + self.cos * b]
    }

    /// Plate mm → pixel (u, v).
    #[inline]
    fn to_image(self, p: Mm) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.x, p[1] - self.y);
        [self.cx + (self.cos * dx + self.sin * dy) / self.m, self.cy + (-self.sin * dx + self.cos * dy) / self.m]
    }
}

/// A scenario ready to render: the plate's random surface, the lamp and the
/// fixed-pattern noise are built once; each frame reuses the buffers.
#[derive(Debug, Clone)]
pub struct Simulator {
    sc: Scenario,
    paths: Vec<BeadPath>,
    /// Straight pieces of each bead for splatting, `(a, b, s at a)` in mm,
    /// within [`SAGITTA_MM`] of the true path.
    pieces: Vec<Vec<(Mm, Mm, f64)>>,
    scratches: Vec<Scratch>,
    spots: Vec<Spot>,
    /// Variation grid over the plate, `(gw + 1) × (gh + 1)` values.
    grid: Vec<f32>,
    grid_w: usize,
    /// Lamp factor per pixel (fixed in the camera frame).
    lamp: Vec<f32>,
    fixed_pattern: Vec<f32>,
    sin: SinTable,
    bead_k: Vec<BeadConsts>,
    /// Every bead's gaps, `[from, to]` mm along it (`BeadConsts::gaps` indexes).
    gaps: Vec<[f64; 2]>,
    /// Spatter spots: centre, radius (mm), gain.
    spatter: Vec<(Spot, f64, f64)>,
    clamps: Vec<ClampK>,
    /// Dead and hot pixels: index and the count they read.
    bad_pixels: Vec<(usize, u16)>,
    // Per-frame buffers.
    add: Vec<f32>,
    bead_d: Vec<f32>,
    bead_s: Vec<f32>,
    bead_i: Vec<u8>,
    img: Vec<f32>,
    tmp: Vec<f32>,
}

/// Ground truth of one bead for a pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BeadTruth {
    /// Distance from the image centre to the bead's axis (mm).
    pub offset_mm: f64,
    /// Signed distance: positive when the image centre is to the left of the
    /// direction of travel as seen in the image (mm).
    pub lateral_mm: f64,
    /// Arclength of the nearest axis point from the bead's start (mm).
    pub s_mm: f64,
    /// Bead length (mm).
    pub length_mm: f64,
    /// Remaining length from the nearest point to the bead's end (mm).
    pub distance_to_end_mm: f64,
    /// The nearest axis point (mm).
    pub nearest_mm: Mm,
    /// Direction of travel there, degrees from +x.
    pub heading_deg: f64,
}

/// What is true for a camera pose.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroundTruth {
    /// The pose.
    pub pose: Pose,
    /// Distance from the image centre to the nearest bead's axis (mm): the
    /// thesis's metric.
    pub offset_mm: f64,
    /// Index of that bead in the scenario.
    pub bead: usize,
    /// Its remaining length to its end (mm).
    pub distance_to_end_mm: f64,
    /// Whether any plate edge is inside the camera's footprint.
    pub plate_edge_in_view: bool,
    /// Whether the nearest bead's axis crosses the footprint.
    pub bead_in_view: bool,
    /// Footprint on the plate, width × height (mm).
    pub footprint_mm: [f64; 2],
    /// Every bead, in scenario order.
    pub beads: Vec<BeadTruth>,
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Distance from `p` to segment `a`–`b`, and the parameter of the nearest point.
#[inline]
fn seg_dist(p: [f64; 2], a: [f64; 2], ab: [f64; 2], inv_len2: f64) -> (f64, f64) {
    let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) * inv_len2).clamp(0.0, 1.0);
    let (dx, dy) = (p[0] - a[0] - t * ab[0], p[1] - a[1] - t * ab[1]);
    ((dx * dx + dy * dy).sqrt(), t)
}

impl Simulator {
    /// Builds the plate's surface from its seed. The scenario must be valid.
    pub fn new(sc: Scenario) -> Simulator {
        let p = &sc.plate;
        let mut rng = SmallRng::seed_from_u64(p.surface_seed);
        let cell = p.variation_scale_mm;
        let grid_w = (p.width_mm / cell).ceil() as usize + 2;
        let grid_h = (p.height_mm / cell).ceil() as usize + 2;
        let grid = (0..grid_w * grid_h).map(|_| (p.variation * rng.random_range(-1.0..1.0)) as f32).collect();
        let sr = &p.scratches;
        let scratches = (0..sr.count)
            .map(|_| {
                let c = [rng.random_range(0.0..p.width_mm), rng.random_range(0.0..p.height_mm)];
                let len = rng.random_range(sr.length_mm[0]..=sr.length_mm[1]);
                let ang: f64 = rng.random_range(0.0..std::f64::consts::PI);
                let h = [0.5 * len * ang.cos(), 0.5 * len * ang.sin()];
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let k = rng.random_range(0.5..1.0);
                Scratch {
                    a: [c[0] - h[0], c[1] - h[1]],
                    b: [c[0] + h[0], c[1] + h[1]],
                    contrast: sign * k * sr.contrast,
                }
            })
            .collect();
        let spots = (0..p.specular.count)
            .map(|_| Spot { c: [rng.random_range(0.0..p.width_mm), rng.random_range(0.0..p.height_mm)] })
            .collect();
        let cam = &sc.camera;
        let (w, h) = (cam.width_px, cam.height_px);
        let lamp = lamp_factors(&sc);
        let mut fp_rng = SmallRng::seed_from_u64(p.surface_seed ^ 0x5eed_f1ed_0000_0001);
        let mut fixed_pattern: Vec<f32> =
            (0..w * h).map(|_| (cam.fixed_pattern_counts * fp_rng.sample::<f64, _>(StandardNormal)) as f32).collect();
        // The realism of issue #23 draws from its own generator, so that a
        // scenario without it renders bit for bit as before.
        let mut real_rng = SmallRng::seed_from_u64(p.surface_seed ^ 0x23_4ea1_15e0_0023);
        if cam.column_banding_counts > 0.0 {
            let band: Vec<f32> = (0..w)
                .map(|_| (cam.column_banding_counts * real_rng.sample::<f64, _>(StandardNormal)) as f32)
                .collect();
            for (i, v) in fixed_pattern.iter_mut().enumerate() {
                *v += band[i % w];
            }
        }
        let mut bad_pixels = Vec::new();
        for (fraction, value) in [(cam.dead_pixel_fraction, 0u16), (cam.hot_pixel_fraction, cam.max_count)] {
            let n = (fraction * (w * h) as f64).round() as usize;
            bad_pixels.extend((0..n).map(|_| (real_rng.random_range(0..w * h), value)));
        }
        let clamps = p
            .clamps
            .iter()
            .map(|c| {
                let (sin, cos) = c.angle_deg.to_radians().sin_cos();
                ClampK { c: c.center, cos, sin, half: [0.5 * c.size_mm[0], 0.5 * c.size_mm[1]], level: c.level_counts }
            })
            .collect();
        let paths: Vec<BeadPath> = sc.beads.iter().map(|b| b.path.build()).collect();
        let pieces = paths.iter().map(chords).collect();
        let m = cam.mm_per_px;
        let mut bead_k = sc
            .beads
            .iter()
            .zip(&paths)
            .map(|(b, p)| BeadConsts {
                width0_mm: b.width_mm,
                dwidth_per_mm: (b.end_width_mm.unwrap_or(b.width_mm) - b.width_mm) / p.length_mm().max(1e-9),
                half_per_mm: 0.5 / m,
                inv_soft: 1.0 / (b.edge_softness_mm / m).max(0.7),
                contrast: b.contrast,
                ripple: b.ripple_contrast,
                inv_period: if b.ripple_period_mm > 0.0 { 1.0 / b.ripple_period_mm } else { 0.0 },
                wobble_mm: b.edge_wobble_mm,
                inv_wobble_period: 1.0 / b.edge_wobble_period_mm.max(1e-6),
                wobble_phase: [rng.random(), rng.random(), rng.random(), rng.random()],
                gaps: (0, 0),
                bright_var: b.brightness_variation,
                inv_bright_period: 1.0 / b.brightness_period_mm.max(1e-6),
                bright_phase: [real_rng.random(), real_rng.random()],
                crown_offset: b.crown_offset,
                toe: b.toe_asymmetry,
            })
            .collect::<Vec<BeadConsts>>();
        let mut gaps = Vec::new();
        for (k, b) in bead_k.iter_mut().zip(&sc.beads) {
            k.gaps = (gaps.len(), b.gaps.len());
            gaps.extend(b.gaps.iter().map(|g| [g.at_mm, g.at_mm + g.length_mm]));
        }
        let mut spatter = Vec::new();
        for (b, p) in sc.beads.iter().zip(&paths) {
            let n = (b.spatter_per_100mm * p.length_mm() / 100.0).round() as usize;
            for _ in 0..n {
                let s = rng.random_range(0.0..p.length_mm());
                let n = p.nearest(p.point_at(s));
                let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let lateral = side * b.width_mm * rng.random_range(0.45..1.1);
                let c = [n.point[0] - n.tangent[1] * lateral, n.point[1] + n.tangent[0] * lateral];
                let radius = rng.random_range(0.08..0.25);
                spatter.push((Spot { c }, radius, b.spatter_gain * rng.random_range(0.6..1.0)));
            }
        }
        Simulator {
            spatter,
            clamps,
            bad_pixels,
            bead_k,
            gaps,
            pieces,
            sin: SinTable::new(),
            paths,
            scratches,
            spots,
            grid,
            grid_w,
            lamp,
            fixed_pattern,
            add: vec![0.0; w * h],
            bead_d: vec![f32::INFINITY; w * h],
            bead_s: vec![0.0; w * h],
            bead_i: vec![0; w * h],
            img: vec![0.0; w * h],
            tmp: vec![0.0; w * h],
            sc,
        }
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.sc
    }

    /// The bead centrelines.
    pub fn paths(&self) -> &[BeadPath] {
        &self.paths
    }

    /// The start pose, with the scenario's jitter drawn from `seed`.
    pub fn start_pose(&self, seed: u64) -> Pose {
        let s = &self.sc.start;
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x57a7_7000);
        let n = |rng: &mut SmallRng| rng.sample::<f64, _>(StandardNormal);
        let (jx, jy, jt) = (n(&mut rng), n(&mut rng), n(&mut rng));
        Pose::new(s.x_mm + s.jitter_mm * jx, s.y_mm + s.jitter_mm * jy, s.theta_deg + s.jitter_deg * jt)
    }

    fn projection(&self, pose: Pose) -> Projection {
        let cam = &self.sc.camera;
        let (sin, cos) = pose.theta_deg.to_radians().sin_cos();
        Projection {
            cx: (cam.width_px as f64 - 1.0) / 2.0,
            cy: (cam.height_px as f64 - 1.0) / 2.0,
            m: cam.mm_per_px,
            sin,
            cos,
            x: pose.x_mm,
            y: pose.y_mm,
        }
    }

    /// Where a plate point (mm) appears in the frame taken at `pose` (pixels,
    /// full frame; outside the frame when not in view).
    pub fn plate_to_image(&self, pose: Pose, p_mm: [f64; 2]) -> [f64; 2] {
        self.projection(pose).to_image(p_mm)
    }

    /// Each bead's axis as a polyline on the plate (mm), a vertex every `step_mm`.
    pub fn bead_axes_mm(&self, step_mm: f64) -> Vec<Vec<[f64; 2]>> {
        let step = if step_mm.is_finite() && step_mm > 0.0 { step_mm } else { 1.0 };
        self.paths()
            .iter()
            .map(|p| {
                let len = p.length_mm();
                let n = ((len / step).ceil() as usize).clamp(1, 1_000_000);
                (0..=n).map(|k| p.point_at(len * k as f64 / n as f64)).collect()
            })
            .collect()
    }

    /// Renders the frame the camera sees at `pose`. The same scenario, pose,
    /// seed and frame index give the same frame, bit for bit.
    pub fn render(&mut self, pose: Pose, seed: u64, frame_index: u64) -> Frame<u16> {
        let cam = self.sc.camera.clone();
        let (w, h) = (cam.width_px, cam.height_px);
        let m = cam.mm_per_px;
        self.add.fill(0.0);
        self.bead_d.fill(f32::INFINITY);
        if pose.is_finite() {
            self.splat_beads(pose);
            self.splat_scratches(pose);
        }
        let proj = self.projection(pose);
        let p = &self.sc.plate;
        let shadow = self.sc.lighting.shadow.clone().map(|s| {
            let (sn, cs) = s.direction_deg.to_radians().sin_cos();
            (s, [cs, sn])
        });
        let mach = &p.machining;
        let mach_dir = mach.angle_deg.to_radians();
        let mach_n = [-mach_dir.sin(), mach_dir.cos()];
        let mut img = std::mem::take(&mut self.img);
        // The variation is smooth over tens of mm: sample it every VAR_STEP
        // pixels along the row and interpolate.
        const VAR_STEP: usize = 16;
        let mut var_row = Vec::with_capacity(w / VAR_STEP + 2);
        for v in 0..h {
            var_row.clear();
            var_row.extend(
                (0..=w.div_ceil(VAR_STEP)).map(|k| self.variation(proj.to_plate((k * VAR_STEP) as f64, v as f64))),
            );
            let q0 = proj.to_plate(0.0, v as f64);
            let dq = [proj.cos * m, proj.sin * m];
            for u in 0..w {
                let i = v * w + u;
                let q = [q0[0] + dq[0] * u as f64, q0[1] + dq[1] * u as f64];
                let inside = q[0].min(p.width_mm - q[0]).min(q[1]).min(p.height_mm - q[1]);
                let cover = (0.5 + inside / m).clamp(0.0, 1.0);
                let (k, f) = (u / VAR_STEP, (u % VAR_STEP) as f64 / VAR_STEP as f64);
                let variation = var_row[k] + (var_row[k + 1] - var_row[k]) * f;
                let mut refl = 1.0 + variation + f64::from(self.add[i]);
                if mach.period_mm > 0.0 {
                    let ph = (q[0] * mach_n[0] + q[1] * mach_n[1]) / mach.period_mm;
                    refl += mach.contrast * self.sin.sin_turns(ph);
                }
                let d = self.bead_d[i];
                if d.is_finite() {
                    refl += self.bead_value(usize::from(self.bead_i[i]), f64::from(d), f64::from(self.bead_s[i]));
                }
                let mut light = f64::from(self.lamp[i]);
                if let Some((s, dir)) = &shadow {
                    let t = ((q[0] - s.from[0]) * dir[0] + (q[1] - s.from[1]) * dir[1]) / s.ramp_mm;
                    light *= 1.0 - s.depth * smoothstep(t);
                }
                let mut value = cover * p.level_counts * refl * light + (1.0 - cover) * p.off_plate_counts * light;
                for c in &self.clamps {
                    // Inside depth of the rectangle, anti-aliased over a pixel as the plate edge.
                    let (dx, dy) = (q[0] - c.c[0], q[1] - c.c[1]);
                    let (a, b) = (c.cos * dx + c.sin * dy, -c.sin * dx + c.cos * dy);
                    let inside = (c.half[0] - a.abs()).min(c.half[1] - b.abs());
                    let on = (0.5 + inside / m).clamp(0.0, 1.0);
                    if on > 0.0 {
                        value = on * c.level * light + (1.0 - on) * value;
                    }
                }
                img[i] = value as f32;
            }
        }
        if cam.blur_px > 0.05 {
            gaussian_blur(&mut img, &mut self.tmp, w, h, cam.blur_px);
        }
        self.img = img;
        let mut rng = SmallRng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ frame_index);
        let noise = cam.noise_counts as f32;
        let max = f32::from(cam.max_count);
        // Temporal noise: the sum of four 16-bit uniforms from one 64-bit draw
        // (Irwin-Hall, scaled to unit variance; tails end at ±3.46 σ). It is
        // 4× cheaper than a ziggurat normal, and a sensor's noise is not an
        // exact Gaussian either.
        const IH_SCALE: f32 = 1.732_050_8 / 65536.0;
        let mut data: Vec<u16> = self
            .img
            .iter()
            .zip(&self.fixed_pattern)
            .map(|(&v, &fp)| {
                let r: u64 = rng.random();
                let sum = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
                let n = (sum as f32 - 2.0 * 65535.0) * IH_SCALE;
                // Non-negative after the clamp, so +0.5 and truncation round.
                ((v + fp + noise * n).clamp(0.0, max) + 0.5) as u16
            })
            .collect();
        for &(i, v) in &self.bad_pixels {
            data[i] = v;
        }
        Frame::from_vec(w, h, data).unwrap_or_else(|_| Frame::filled(w, h, 0))
    }

    /// Relative brightness added by bead `b` at distance `d_px` from its
    /// axis, `s_mm` along it.
    fn bead_value(&self, b: usize, signed_d_px: f64, s_mm: f64) -> f64 {
        let k = &self.bead_k[b];
        let width = k.width0_mm + k.dwidth_per_mm * s_mm;
        let mut half = k.half_per_mm * width;
        let d_px = signed_d_px.abs();
        // Beyond the widest the edge can wander, plus the soft edge: nothing.
        if d_px > half + k.half_per_mm * 2.0 * k.wobble_mm + 0.5 / k.inv_soft {
            return 0.0;
        }
        if k.wobble_mm > 0.0 {
            // Each edge wanders on its own: two incommensurate sines per side.
            let t = s_mm * k.inv_wobble_period;
            let side = if signed_d_px < 0.0 { 0 } else { 2 };
            let w = 0.6 * self.sin.sin_turns(t + k.wobble_phase[side])
                + 0.4 * self.sin.sin_turns(2.7 * t + k.wobble_phase[side + 1]);
            half += k.half_per_mm * 2.0 * k.wobble_mm * w;
        }
        let edge = smoothstep((half - d_px) * k.inv_soft + 0.5);
        if edge <= 0.0 {
            return 0.0;
        }
        let mut edge = edge;
        for g in &self.gaps[k.gaps.0..k.gaps.0 + k.gaps.1] {
            // The bead ends and starts again over the soft edge's width.
            let soft = 1.0 / (k.inv_soft * k.half_per_mm * 2.0);
            let inside = smoothstep((s_mm - g[0]) / soft + 0.5).min(smoothstep((g[1] - s_mm) / soft + 0.5));
            edge *= 1.0 - inside;
        }
        if edge <= 0.0 {
            return 0.0;
        }
        let r = (d_px / half).min(1.0);
        let contrast = if k.bright_var > 0.0 {
            let t = s_mm * k.inv_bright_period;
            let w =
                0.6 * self.sin.sin_turns(t + k.bright_phase[0]) + 0.4 * self.sin.sin_turns(2.3 * t + k.bright_phase[1]);
            k.contrast * (1.0 + k.bright_var * w)
        } else {
            k.contrast
        };
        let mut v = if k.crown_offset == 0.0 && k.toe == 0.0 {
            let crown = (1.0 - r * r).max(0.0).sqrt();
            contrast * edge * (0.55 + 0.45 * crown)
        } else {
            // Across the bead, -1 at the left edge to 1 at the right; the
            // crown peaks at `crown_offset`, the base rises with `toe`.
            let x = (signed_d_px / half).clamp(-1.0, 1.0);
            let c = k.crown_offset;
            let rc = if x >= c { (x - c) / (1.0 - c) } else { (c - x) / (1.0 + c) }.min(1.0);
            let crown = (1.0 - rc * rc).max(0.0).sqrt();
            contrast * edge * (0.55 * (1.0 + k.toe * x) + 0.45 * crown)
        };
        if k.inv_period > 0.0 {
            // Chevron ripples: the solidification front lags at the edges.
            let phase = (s_mm + 0.35 * width * r * r) * k.inv_period;
            v += k.ripple * edge * self.sin.cos_turns(phase);
        }
        v
    }

    fn variation(&self, q: Mm) -> f64 {
        let cell = self.sc.plate.variation_scale_mm;
        let gh = self.grid.len() / self.grid_w;
        let fx = (q[0] / cell).clamp(0.0, (self.grid_w - 2) as f64);
        let fy = (q[1] / cell).clamp(0.0, (gh - 2) as f64);
        let (ix, iy) = (fx as usize, fy as usize);
        let (tx, ty) = (smoothstep(fx - ix as f64), smoothstep(fy - iy as f64));
        let g = |x: usize, y: usize| f64::from(self.grid[y * self.grid_w + x]);
        let top = g(ix, iy) * (1.0 - tx) + g(ix + 1, iy) * tx;
        let bot = g(ix, iy + 1) * (1.0 - tx) + g(ix + 1, iy + 1) * tx;
        top * (1.0 - ty) + bot * ty
    }

    /// Pixel box `[u0, u1) × [v0, v1)` around a segment in image pixels, grown by `r`.
    fn segment_box(&self, a: [f64; 2], b: [f64; 2], r: f64) -> Option<(usize, usize, usize, usize)> {
        segment_box(self.sc.camera.width_px, self.sc.camera.height_px, a, b, r)
    }

    /// Nearest-axis distance (px), arclength and bead index per pixel.
    fn splat_beads(&mut self, pose: Pose) {
        let (mut bd, mut bs, mut bidx) =
            (std::mem::take(&mut self.bead_d), std::mem::take(&mut self.bead_s), std::mem::take(&mut self.bead_i));
        self.splat_beads_into(pose, &mut bd, &mut bs, &mut bidx);
        (self.bead_d, self.bead_s, self.bead_i) = (bd, bs, bidx);
    }

    #[inline(never)]
    fn splat_beads_into(&self, pose: Pose, bead_d: &mut [f32], bead_s: &mut [f32], bead_i: &mut [u8]) {
        let proj = self.projection(pose);
        let m = self.sc.camera.mm_per_px;
        let w = self.sc.camera.width_px;
        for (bi, pieces) in self.pieces.iter().enumerate() {
            let bead = &self.sc.beads[bi];
            let wmax = bead.width_mm.max(bead.end_width_mm.unwrap_or(0.0));
            let reach = (0.5 * wmax + 3.0 * bead.edge_softness_mm.max(0.7 * m)) / m + 2.0;
            for &(a, b, s0) in pieces {
                let (ia, ib) = (proj.to_image(a), proj.to_image(b));
                let Some((u0, u1, v0, v1)) = self.segment_box(ia, ib, reach) else { continue };
                let ab = [ib[0] - ia[0], ib[1] - ia[1]];
                let len2 = ab[0] * ab[0] + ab[1] * ab[1];
                let inv = if len2 > 0.0 { 1.0 / len2 } else { 0.0 };
                let len = len2.sqrt();
                let len_mm = len * m;
                for v in v0..v1 {
                    let (lo, hi) = band(ia, ab, len, reach, v, u0, u1);
                    for u in lo..hi {
                        let p = [u as f64, v as f64];
                        let (d, t) = seg_dist(p, ia, ab, inv);
                        let i = v * w + u;
                        if (d as f32) < bead_d[i].abs() {
                            // Signed: negative on the left of travel (as seen in the image).
                            let cross = (p[0] - ia[0]) * ab[1] - (p[1] - ia[1]) * ab[0];
                            bead_d[i] = if cross < 0.0 { d as f32 } else { -(d as f32) };
                            bead_s[i] = (s0 + t * len_mm) as f32;
                            bead_i[i] = bi.min(255) as u8;
                        }
                    }
                }
            }
        }
    }

    fn splat_scratches(&mut self, pose: Pose) {
        let mut add = std::mem::take(&mut self.add);
        self.splat_scratches_into(pose, &mut add);
        self.splat_spots_into(pose, &mut add);
        self.splat_spatter_into(pose, &mut add);
        self.add = add;
    }

    #[inline(never)]
    fn splat_scratches_into(&self, pose: Pose, add: &mut [f32]) {
        let proj = self.projection(pose);
        let m = self.sc.camera.mm_per_px;
        let w = self.sc.camera.width_px;
        let sigma = (0.5 * self.sc.plate.scratches.width_mm / m).max(0.5);
        let k = -0.5 / (sigma * sigma);
        for sc in &self.scratches {
            let (ia, ib) = (proj.to_image(sc.a), proj.to_image(sc.b));
            let Some((u0, u1, v0, v1)) = self.segment_box(ia, ib, 3.0 * sigma) else { continue };
            let ab = [ib[0] - ia[0], ib[1] - ia[1]];
            let len2 = ab[0] * ab[0] + ab[1] * ab[1];
            let inv = if len2 > 0.0 { 1.0 / len2 } else { 0.0 };
            let (len, reach) = (len2.sqrt(), 3.0 * sigma);
            for v in v0..v1 {
                let (lo, hi) = band(ia, ab, len, reach, v, u0, u1);
                for u in lo..hi {
                    let p = [u as f64, v as f64];
                    let (d, _) = seg_dist(p, ia, ab, inv);
                    add[v * w + u] += (sc.contrast * (k * d * d).exp()) as f32;
                }
            }
        }
    }

    fn splat_spatter_into(&self, pose: Pose, add: &mut [f32]) {
        let proj = self.projection(pose);
        let m = self.sc.camera.mm_per_px;
        let w = self.sc.camera.width_px;
        for (s, radius, gain) in &self.spatter {
            let sigma = (radius / m).max(0.5);
            let k = -0.5 / (sigma * sigma);
            let c = proj.to_image(s.c);
            let Some((u0, u1, v0, v1)) = self.segment_box(c, c, 3.0 * sigma) else { continue };
            for v in v0..v1 {
                for u in u0..u1 {
                    let (dx, dy) = (u as f64 - c[0], v as f64 - c[1]);
                    add[v * w + u] += (gain * (k * (dx * dx + dy * dy)).exp()) as f32;
                }
            }
        }
    }

    fn splat_spots_into(&self, pose: Pose, add: &mut [f32]) {
        let proj = self.projection(pose);
        let m = self.sc.camera.mm_per_px;
        let w = self.sc.camera.width_px;
        let sp = &self.sc.plate.specular;
        let sigma = sp.radius_mm / m;
        let k = -0.5 / (sigma * sigma);
        for s in &self.spots {
            let c = proj.to_image(s.c);
            let Some((u0, u1, v0, v1)) = self.segment_box(c, c, 3.0 * sigma) else { continue };
            for v in v0..v1 {
                for u in u0..u1 {
                    let (dx, dy) = (u as f64 - c[0], v as f64 - c[1]);
                    add[v * w + u] += (sp.gain * (k * (dx * dx + dy * dy)).exp()) as f32;
                }
            }
        }
    }

    /// The half widths of bead `b` at `s_mm` along it, mm, on the left and
    /// on the right of travel (as seen in the image, y down): the nominal
    /// half width and each edge's wobble, as rendered. The bead's true local
    /// centre is `(left - right) / 2` to the left of its axis, its width
    /// `left + right`.
    pub fn bead_half_widths_mm(&self, b: usize, s_mm: f64) -> Option<[f64; 2]> {
        let k = self.bead_k.get(b)?;
        let half = 0.5 * (k.width0_mm + k.dwidth_per_mm * s_mm);
        if k.wobble_mm <= 0.0 {
            return Some([half, half]);
        }
        let t = s_mm * k.inv_wobble_period;
        let side = |i: usize| {
            let w = 0.6 * self.sin.sin_turns(t + k.wobble_phase[i])
                + 0.4 * self.sin.sin_turns(2.7 * t + k.wobble_phase[i + 1]);
            // As `bead_value`: half_per_mm · 2 · wobble px is `wobble` mm.
            half + k.wobble_mm * w
        };
        Some([side(0), side(2)])
    }

    /// The gaps of bead `b`, `[from, to]` mm along it.
    pub fn bead_gaps_mm(&self, b: usize) -> &[[f64; 2]] {
        self.bead_k.get(b).map_or(&[], |k| &self.gaps[k.gaps.0..k.gaps.0 + k.gaps.1])
    }

    /// The ground truth for a pose.
    pub fn truth(&self, pose: Pose) -> GroundTruth {
        let cam = &self.sc.camera;
        let q = [pose.x_mm, pose.y_mm];
        let beads: Vec<BeadTruth> = self
            .paths
            .iter()
            .map(|path| {
                let n = path.nearest(q);
                // Left of travel, as seen in the image (y down): cross(t, q - p) < 0.
                let d = [q[0] - n.point[0], q[1] - n.point[1]];
                let cross = n.tangent[0] * d[1] - n.tangent[1] * d[0];
                BeadTruth {
                    offset_mm: n.distance_mm,
                    lateral_mm: if cross < 0.0 { n.distance_mm } else { -n.distance_mm },
                    s_mm: n.s_mm,
                    length_mm: path.length_mm(),
                    distance_to_end_mm: path.length_mm() - n.s_mm,
                    nearest_mm: n.point,
                    heading_deg: n.tangent[1].atan2(n.tangent[0]).to_degrees(),
                }
            })
            .collect();
        let (bead, best) = beads
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.offset_mm.total_cmp(&b.1.offset_mm))
            .map(|(i, b)| (i, *b))
            .unwrap_or((
                0,
                BeadTruth {
                    offset_mm: f64::INFINITY,
                    lateral_mm: 0.0,
                    s_mm: 0.0,
                    length_mm: 0.0,
                    distance_to_end_mm: 0.0,
                    nearest_mm: [0.0, 0.0],
                    heading_deg: 0.0,
                },
            ));
        let proj = self.projection(pose);
        let (wl, hl) = (cam.width_px as f64 - 0.5, cam.height_px as f64 - 0.5);
        let corners =
            [proj.to_plate(-0.5, -0.5), proj.to_plate(wl, -0.5), proj.to_plate(wl, hl), proj.to_plate(-0.5, hl)];
        let p = &self.sc.plate;
        let plate_edge_in_view =
            corners.iter().any(|c| c[0] < 0.0 || c[0] > p.width_mm || c[1] < 0.0 || c[1] > p.height_mm);
        // The bead is in view if some axis point maps inside the image.
        let proj = self.projection(pose);
        let path = &self.paths[bead.min(self.paths.len().saturating_sub(1))];
        let n = (path.length_mm() / 0.25).ceil().max(1.0) as usize;
        let bead_in_view = (0..=n).any(|k| {
            let i = proj.to_image(path.point_at(path.length_mm() * k as f64 / n as f64));
            (-0.5..wl).contains(&i[0]) && (-0.5..hl).contains(&i[1])
        });
        GroundTruth {
            pose,
            offset_mm: best.offset_mm,
            bead,
            distance_to_end_mm: best.distance_to_end_mm,
            plate_edge_in_view,
            bead_in_view,
            footprint_mm: [cam.width_px as f64 * cam.mm_per_px, cam.height_px as f64 * cam.mm_per_px],
            beads,
        }
    }
}

/// Lamp factor per pixel: a dark region with a soft, curved border on one side.
fn lamp_factors(sc: &Scenario) -> Vec<f32> {
    let cam = &sc.camera;
    let (w, h) = (cam.width_px, cam.height_px);
    let l = &sc.lighting;
    let mut out = vec![1.0f32; w * h];
    if l.lamp_side == LampSide::None || l.lamp_fraction <= 0.0 {
        vignette(sc, &mut out);
        return out;
    }
    for v in 0..h {
        for u in 0..w {
            // Depth into the image from the lamp's side, and position along that side (-1..1).
            let (depth, along, extent) = match l.lamp_side {
                LampSide::Left => (u as f64, v as f64 / h as f64 * 2.0 - 1.0, w as f64),
                LampSide::Right => ((w - 1 - u) as f64, v as f64 / h as f64 * 2.0 - 1.0, w as f64),
                LampSide::Top => (v as f64, u as f64 / w as f64 * 2.0 - 1.0, h as f64),
                LampSide::Bottom => ((h - 1 - v) as f64, u as f64 / w as f64 * 2.0 - 1.0, h as f64),
                LampSide::None => (f64::INFINITY, 0.0, 1.0),
            };
            let border = l.lamp_fraction * extent * (1.0 - 0.3 * along * along);
            let soft = 0.03 * extent;
            let t = (border - depth) / soft + 0.5;
            out[v * w + u] = (1.0 - l.lamp_darkness * smoothstep(t)) as f32;
        }
    }
    vignette(sc, &mut out);
    out
}

/// Multiplies the camera's fixed light factors by its vignetting.
fn vignette(sc: &Scenario, out: &mut [f32]) {
    let cam = &sc.camera;
    if cam.vignetting <= 0.0 {
        return;
    }
    let (w, h) = (cam.width_px, cam.height_px);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let r2max = (cx * cx + cy * cy).max(1e-9);
    for v in 0..h {
        for u in 0..w {
            let (dx, dy) = (u as f64 - cx, v as f64 - cy);
            out[v * w + u] *= (1.0 - cam.vignetting * (dx * dx + dy * dy) / r2max) as f32;
        }
    }
}

/// Separable Gaussian blur with a replicated border. Written as whole-row
/// multiply-adds so that both passes vectorise.
#[inline(never)]
fn gaussian_blur(img: &mut [f32], tmp: &mut [f32], w: usize, h: usize, sigma: f64) {
    let r = (3.0 * sigma).ceil() as usize;
    let mut k: Vec<f32> =
        (0..=2 * r).map(|i| (-((i as f64 - r as f64).powi(2)) / (2.0 * sigma * sigma)).exp() as f32).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let mut padded = vec![0f32; w + 2 * r];
    for y in 0..h {
        let row = &img[y * w..(y + 1) * w];
        padded[r..r + w].copy_from_slice(row);
        let (first, last) = (row[0], row[w - 1]);
        padded[..r].fill(first);
        padded[r + w..].fill(last);
        let out = &mut tmp[y * w..(y + 1) * w];
        out.fill(0.0);
        for (j, &kv) in k.iter().enumerate() {
            for (o, &p) in out.iter_mut().zip(&padded[j..j + w]) {
                *o += kv * p;
            }
        }
    }
    for y in 0..h {
        let out = &mut img[y * w..(y + 1) * w];
        out.fill(0.0);
        for (j, &kv) in k.iter().enumerate() {
            let yy = (y + j).saturating_sub(r).min(h - 1);
            for (o, &p) in out.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *o += kv * p;
            }
        }
    }
}

/// Pixel box `[u0, u1) × [v0, v1)` around a segment in a `w × h` image, grown by `r`.
fn segment_box(w: usize, h: usize, a: [f64; 2], b: [f64; 2], r: f64) -> Option<(usize, usize, usize, usize)> {
    let (w, h) = (w as f64, h as f64);
    let u0 = (a[0].min(b[0]) - r).floor().max(0.0);
    let u1 = (a[0].max(b[0]) + r).ceil().min(w - 1.0);
    let v0 = (a[1].min(b[1]) - r).floor().max(0.0);
    let v1 = (a[1].max(b[1]) + r).ceil().min(h - 1.0);
    if u0 > u1 || v0 > v1 || !(u0.is_finite() && v1.is_finite() && u1.is_finite() && v0.is_finite()) {
        return None;
    }
    Some((u0 as usize, u1 as usize + 1, v0 as usize, v1 as usize + 1))
}

/// Columns `[lo, hi)` of row `v`, within `[u0, u1)`, that lie within `reach`
/// of the infinite line through `a` along `ab` (`len = |ab|`).
fn band(a: [f64; 2], ab: [f64; 2], len: f64, reach: f64, v: usize, u0: usize, u1: usize) -> (usize, usize) {
    if ab[1].abs() <= 1e-9 * len.max(1e-300) {
        return (u0, u1);
    }
    let c = a[0] + (v as f64 - a[1]) * ab[0] / ab[1];
    let half = reach * len / ab[1].abs();
    let lo = (c - half).floor().max(u0 as f64).min(u1 as f64) as usize;
    let hi = ((c + half).ceil() + 1.0).max(u0 as f64).min(u1 as f64) as usize;
    (lo, hi.max(lo))
}
