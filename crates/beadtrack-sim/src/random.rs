//! Random plates (issue #23): scenarios drawn from one documented
//! distribution (`docs/scenarios.md`, "Random plates"), on which a tracker
//! is measured rather than tuned, and the score of a run on one.
//!
//! Plate `index` of block `seed` depends on those two numbers only, so the
//! first 200 plates of a block are the same whether 200 or 1000 are drawn.
//! Every plate is one a person could track by eye: the bead's
//! contrast-to-noise is at least [`MIN_CNR`] where it is faintest, it stays
//! on the plate, it keeps clear of itself except where a closed or
//! near-closed bead is meant to meet its start, and a second bead keeps clear
//! of it except where it crosses or branches.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::path::{BeadPath, Mm, PathSpec};
use crate::render::Simulator;
use crate::scenario::{
    Bead, Camera, Clamp, Gap, LampSide, Lighting, Machining, Plate, RobotSim, Scenario, Scratches, Shadow, Specular,
    Start,
};

/// The least contrast-to-noise of a random plate's bead, where it is faintest.
pub const MIN_CNR: f64 = 3.0;

/// What a random plate holds, for grouping results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateTags {
    /// `line`, `polyline`, `spline`, `arc`, `circle` or `near-circle`.
    pub path: &'static str,
    /// Turn at each corner of a polyline (degrees).
    pub corners_deg: Vec<f64>,
    /// The corners (plate mm).
    pub corners_mm: Vec<Mm>,
    /// The second bead: `parallel`, `collinear`, `crossing`, `branch` or `t-end`.
    pub second: Option<&'static str>,
    /// Clearance from the tracked bead's toe to the nearest plate edge (mm).
    pub edge_clearance_mm: f64,
    /// Whether the table past the plate is brighter than the plate.
    pub off_plate_brighter: bool,
    /// The lamp's side.
    pub lamp: LampSide,
    /// Camera size and pixel size.
    pub camera: [usize; 2],
    /// Pixel size on the plate (mm).
    pub mm_per_px: f64,
    /// Bead width (mm) and in pixels.
    pub width_mm: f64,
    /// Bead width in pixels.
    pub width_px: f64,
    /// Crown contrast (relative).
    pub contrast: f64,
    /// Contrast-to-noise where the bead is faintest.
    pub cnr: f64,
    /// Gaps in the tracked bead (their lengths, mm).
    pub gaps_mm: Vec<f64>,
    /// A bead whose end is its start.
    pub closed: bool,
    /// Edge softness (mm).
    pub softness_mm: f64,
    /// The shortest side of the camera's view on the plate (mm).
    pub view_mm: f64,
}

impl PlateTags {
    /// One line: path, second bead, edge, lamp, camera.
    pub fn describe(&self) -> String {
        let mut s = self.path.to_string();
        if !self.corners_deg.is_empty() {
            let c: Vec<String> = self.corners_deg.iter().map(|a| format!("{a:.0}°")).collect();
            s.push_str(&format!(" ({})", c.join(", ")));
        }
        s.push_str(&format!(", {:.1} mm wide, contrast {:.2}, CNR {:.1}", self.width_mm, self.contrast, self.cnr));
        if let Some(b) = self.second {
            s.push_str(&format!(", second bead {b}"));
        }
        if !self.gaps_mm.is_empty() {
            s.push_str(&format!(", {} gap(s)", self.gaps_mm.len()));
        }
        if self.edge_clearance_mm < 15.0 {
            let side = if self.off_plate_brighter { "brighter" } else { "darker" };
            s.push_str(&format!(", plate edge {:.1} mm off ({side} table)", self.edge_clearance_mm));
        }
        if self.lamp != LampSide::None {
            s.push_str(&format!(", lamp {:?}", self.lamp).to_lowercase());
        }
        s.push_str(&format!(", {}×{} at {:.3} mm/px", self.camera[0], self.camera[1], self.mm_per_px));
        s
    }
}

/// One random plate.
#[derive(Debug, Clone)]
pub struct RandomPlate {
    /// The scenario; bead 0 is the one the camera starts on.
    pub scenario: Scenario,
    /// What it holds.
    pub tags: PlateTags,
    /// The seed of the run on it (noise, start jitter, robot error).
    pub run_seed: u64,
}

/// A random plate's range of values that cannot be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("random plates: {0}")]
pub struct RandomError(pub String);

/// The most plates one call may ask for.
pub const MAX_PLATES: u64 = 1_000_000;

/// Checks a request for `n` plates.
pub fn check_count(n: u64) -> Result<(), RandomError> {
    if n == 0 {
        return Err(RandomError("the number of plates must be at least 1, got 0".into()));
    }
    if n > MAX_PLATES {
        return Err(RandomError(format!("at most {MAX_PLATES} plates, got {n}")));
    }
    Ok(())
}

/// SplitMix64: a well-mixed 64-bit hash of the block seed and the index.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Plates `0..n` of block `seed`.
pub fn plates(seed: u64, n: u64) -> impl Iterator<Item = RandomPlate> {
    (0..n).map(move |i| plate(seed, i))
}

fn add(a: Mm, b: Mm) -> Mm {
    [a[0] + b[0], a[1] + b[1]]
}
fn sub(a: Mm, b: Mm) -> Mm {
    [a[0] - b[0], a[1] - b[1]]
}
fn scale(a: Mm, k: f64) -> Mm {
    [a[0] * k, a[1] * k]
}
fn dir(deg: f64) -> Mm {
    let (s, c) = deg.to_radians().sin_cos();
    [c, s]
}
fn norm(a: Mm) -> f64 {
    a[0].hypot(a[1])
}
fn heading_deg(t: Mm) -> f64 {
    t[1].atan2(t[0]).to_degrees()
}

/// Points of a path every `step` mm, with their arclength.
fn sample(path: &BeadPath, step: f64) -> Vec<(f64, Mm)> {
    let len = path.length_mm();
    let n = ((len / step).ceil() as usize).max(1);
    (0..=n).map(|k| len * k as f64 / n as f64).map(|s| (s, path.point_at(s))).collect()
}

/// The smallest radius of curvature of a sampled path (mm), over chords of `span`.
fn min_radius(pts: &[(f64, Mm)], span: usize) -> f64 {
    let mut r = f64::INFINITY;
    for i in span..pts.len().saturating_sub(span) {
        let (a, b, c) = (pts[i - span].1, pts[i].1, pts[i + span].1);
        let (ab, bc, ca) = (norm(sub(b, a)), norm(sub(c, b)), norm(sub(a, c)));
        let cross = ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs();
        if cross > 1e-12 {
            r = r.min(ab * bc * ca / (2.0 * cross));
        }
    }
    r
}

/// Whether a path keeps `clear` mm from itself between points more than
/// `apart` mm apart along it.
fn keeps_clear(pts: &[(f64, Mm)], clear: f64, apart: f64) -> bool {
    for (i, &(si, pi)) in pts.iter().enumerate() {
        for &(sj, pj) in &pts[i + 1..] {
            if sj - si > apart && norm(sub(pi, pj)) < clear {
                return false;
            }
        }
    }
    true
}

/// Least distance between two sampled paths, over points of `a` for which `keep` holds.
fn least_distance(a: &[(f64, Mm)], b: &[(f64, Mm)], keep: impl Fn(f64) -> bool) -> f64 {
    let mut d = f64::INFINITY;
    for &(s, p) in a {
        if keep(s) {
            for &(_, q) in b {
                d = d.min(norm(sub(p, q)));
            }
        }
    }
    d
}

/// The error function (Abramowitz and Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t + 0.254_829_592)
            * t
            * (-x * x).exp();
    if x < 0.0 { -y } else { y }
}

fn log_uniform(rng: &mut SmallRng, lo: f64, hi: f64) -> f64 {
    if hi <= lo { lo } else { (rng.random_range(lo.ln()..hi.ln())).exp() }
}

fn uniform(rng: &mut SmallRng, lo: f64, hi: f64) -> f64 {
    if hi <= lo { lo } else { rng.random_range(lo..hi) }
}

/// The tracked bead's centreline, drawn in a frame of its own (the plate
/// is placed around it later); with its corners.
struct Drawn {
    spec: PathSpec,
    kind: &'static str,
    corners: Vec<(Mm, f64)>,
    closed: bool,
}

fn draw_path(rng: &mut SmallRng, width_mm: f64, view_mm: f64, axis_aligned: bool) -> Drawn {
    let heading = if axis_aligned {
        90.0 * f64::from(rng.random_range(0..4u8)) + uniform(rng, -2.0, 2.0)
    } else {
        uniform(rng, 0.0, 360.0)
    };
    let clear = width_mm + 6.0;
    for _ in 0..200 {
        let pick: f64 = rng.random();
        let (spec, kind, corners, closed) = if pick < 0.20 {
            let len = uniform(rng, 40.0, 150.0);
            (PathSpec::Line { from: [0.0, 0.0], to: scale(dir(heading), len) }, "line", vec![], false)
        } else if pick < 0.45 {
            let n_seg = rng.random_range(2..=4usize);
            let mut pts = vec![[0.0, 0.0]];
            let mut h = heading;
            let mut corners = Vec::new();
            for k in 0..n_seg {
                let len = uniform(rng, 15.0f64.max(4.0 * width_mm), 50.0);
                if k > 0 {
                    let turn = uniform(rng, 0.0, 90.0);
                    h += if rng.random_bool(0.5) { turn } else { -turn };
                    corners.push((*pts.last().unwrap_or(&[0.0, 0.0]), turn));
                }
                let last = *pts.last().unwrap_or(&[0.0, 0.0]);
                pts.push(add(last, scale(dir(h), len)));
            }
            (PathSpec::Polyline { points: pts }, "polyline", corners, false)
        } else if pick < 0.65 {
            let n = rng.random_range(4..=6usize);
            let mut pts = vec![[0.0, 0.0]];
            let mut h = heading;
            for _ in 1..n {
                h += uniform(rng, -40.0, 40.0);
                let last = *pts.last().unwrap_or(&[0.0, 0.0]);
                pts.push(add(last, scale(dir(h), uniform(rng, 15.0, 30.0))));
            }
            (PathSpec::Spline { points: pts }, "spline", vec![], false)
        } else if pick < 0.80 {
            let r = log_uniform(rng, 15.0, 60.0);
            // At least 30 mm long.
            let sweep = uniform(rng, 40.0, 270.0).max((30.0 / r).to_degrees()).min(270.0);
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            // The start at the path's origin: the centre to the left or right of the heading.
            let start = heading - sign * 90.0;
            let center = scale(dir(start + 180.0), r);
            (
                PathSpec::Arc { center, radius_mm: r, start_deg: start, end_deg: start + sign * sweep },
                "arc",
                vec![],
                false,
            )
        } else {
            let full = pick < 0.90;
            let r = uniform(rng, 15.0, 40.0);
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let start = heading - sign * 90.0;
            let center = scale(dir(start + 180.0), r);
            let sweep = if full {
                360.0
            } else {
                // The end crater a little way short of the start, in the first view
                // when the view allows: at least two widths and 2 mm of plate between.
                let gap = uniform(rng, 2.0 * width_mm + 2.0, 2.0 * width_mm + 2.0 + 0.5 * view_mm);
                360.0 - (gap / r).to_degrees()
            };
            if sweep < 200.0 {
                continue;
            }
            let kind = if full { "circle" } else { "near-circle" };
            (
                PathSpec::Arc { center, radius_mm: r, start_deg: start, end_deg: start + sign * sweep },
                kind,
                vec![],
                full,
            )
        };
        if spec.validate().is_err() {
            continue;
        }
        let path = spec.build();
        let pts = sample(&path, 1.0);
        if kind == "spline" && min_radius(&pts, 2) < 15.0 {
            continue;
        }
        if !closed && kind != "near-circle" && !keeps_clear(&pts, clear, std::f64::consts::PI * clear) {
            continue;
        }
        return Drawn { spec, kind, corners, closed };
    }
    Drawn {
        spec: PathSpec::Line { from: [0.0, 0.0], to: scale(dir(heading), 80.0) },
        kind: "line",
        corners: vec![],
        closed: false,
    }
}

/// A bead's cross-section and surface, for a bead `width_mm` wide.
fn draw_bead(
    rng: &mut SmallRng,
    path: PathSpec,
    width_mm: f64,
    width_range: [f64; 2],
    contrast: f64,
    view_mm: f64,
) -> Bead {
    let length = path.build().length_mm();
    let end_width_mm =
        rng.random_bool(0.3).then(|| (width_mm * uniform(rng, 0.6, 1.6)).clamp(width_range[0], width_range[1]));
    let narrow = width_mm.min(end_width_mm.unwrap_or(width_mm));
    let mut gaps = Vec::new();
    if rng.random_bool(0.2) && length > 40.0 {
        let n = rng.random_range(1..=2usize);
        let mut at = uniform(rng, 0.15 * length, 0.5 * length).max(10.0);
        // A gap the camera sees across from its start: at most a third of
        // the view's shorter side (and 15 mm). A longer one looks like the
        // bead's end in every frame; only a blind probe past every end
        // could find what follows.
        let longest = (view_mm / 3.0).min(15.0);
        for _ in 0..n {
            let len = uniform(rng, 1.0, longest.max(1.0));
            if at + len > 0.85 * length || at + len > length - 10.0 {
                break;
            }
            gaps.push(Gap { at_mm: at, length_mm: len });
            at += len + uniform(rng, 10.0, 30.0);
        }
    }
    Bead {
        path,
        width_mm,
        end_width_mm,
        contrast,
        edge_softness_mm: log_uniform(rng, 0.1, 2.0),
        ripple_period_mm: uniform(rng, 0.5, 2.0),
        ripple_contrast: uniform(rng, 0.0, (contrast / 3.0).min(0.05)),
        edge_wobble_mm: if rng.random_bool(0.5) { uniform(rng, 0.0, (0.2 * narrow).min(0.6)) } else { 0.0 },
        edge_wobble_period_mm: uniform(rng, 2.0, 8.0),
        spatter_per_100mm: if rng.random_bool(0.4) { uniform(rng, 0.0, 10.0) } else { 0.0 },
        spatter_gain: uniform(rng, 0.1, 0.4),
        gaps,
        brightness_variation: if rng.random_bool(0.6) { uniform(rng, 0.0, 0.3) } else { 0.0 },
        brightness_period_mm: uniform(rng, 20.0, 60.0),
        crown_offset: if rng.random_bool(0.4) { uniform(rng, -0.4, 0.4) } else { 0.0 },
        toe_asymmetry: if rng.random_bool(0.4) { uniform(rng, -0.3, 0.3) } else { 0.0 },
    }
}

/// A line `from`..`to` as a path.
fn line(from: Mm, to: Mm) -> PathSpec {
    PathSpec::Line { from, to }
}

/// The second bead, placed against the first; `None` when none fits.
fn draw_second(rng: &mut SmallRng, first: &Drawn, w0: f64, w1: f64, view_mm: f64) -> Option<(PathSpec, &'static str)> {
    let path = first.spec.build();
    let len = path.length_mm();
    let pts0 = sample(&path, 0.5);
    let at = |s: f64| {
        let p = path.point_at(s);
        let a = path.point_at((s - 0.5).max(0.0));
        let b = path.point_at((s + 0.5).min(len));
        let t = sub(b, a);
        (p, scale(t, 1.0 / norm(t).max(1e-12)))
    };
    let toe = 0.5 * (w0 + w1);
    for _ in 0..40 {
        let kind = match rng.random_range(0..5u8) {
            0 => "parallel",
            1 => "collinear",
            2 => "crossing",
            3 => "branch",
            _ => "t-end",
        };
        let spec = match kind {
            "parallel" => {
                let d = toe + uniform(rng, 3.0, 15.0);
                let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                match &first.spec {
                    PathSpec::Arc { center, radius_mm, start_deg, end_deg } => {
                        let r = radius_mm + side * d;
                        if r < 12.0 {
                            continue;
                        }
                        PathSpec::Arc { center: *center, radius_mm: r, start_deg: *start_deg, end_deg: *end_deg }
                    }
                    PathSpec::Line { .. } | PathSpec::Polyline { .. } | PathSpec::Spline { .. } => {
                        // The first bead's points every few mm, offset along the normal.
                        let n = ((len / 3.0).ceil() as usize).max(2);
                        let trim0 = uniform(rng, 0.0, 0.2) * len;
                        let trim1 = uniform(rng, 0.0, 0.2) * len;
                        let pts: Vec<Mm> = (0..=n)
                            .map(|k| trim0 + (len - trim0 - trim1) * k as f64 / n as f64)
                            .map(|s| {
                                let (p, t) = at(s);
                                add(p, scale([-t[1], t[0]], side * d))
                            })
                            .collect();
                        if pts.windows(2).any(|w| norm(sub(w[1], w[0])) < 0.5) {
                            continue;
                        }
                        PathSpec::Polyline { points: pts }
                    }
                }
            }
            "collinear" => {
                if first.closed || first.kind == "near-circle" {
                    continue;
                }
                let (e, t) = at(len);
                let g = uniform(rng, 25.0, 45.0);
                let l = uniform(rng, 20.0, 60.0);
                line(add(e, scale(t, g)), add(e, scale(t, g + l)))
            }
            "crossing" => {
                let s = uniform(rng, 0.3, 0.7) * len;
                let (p, t) = at(s);
                let a = uniform(rng, 30.0, 90.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let u = dir(heading_deg(t) + a);
                line(sub(p, scale(u, uniform(rng, 15.0, 40.0))), add(p, scale(u, uniform(rng, 15.0, 40.0))))
            }
            "branch" => {
                let s = uniform(rng, 0.3, 0.7) * len;
                let (p, t) = at(s);
                let a = uniform(rng, 30.0, 90.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                line(p, add(p, scale(dir(heading_deg(t) + a), uniform(rng, 20.0, 60.0))))
            }
            _ => {
                if first.closed || first.kind == "near-circle" {
                    continue;
                }
                let (e, t) = at(len);
                let u = dir(heading_deg(t) + 90.0 + uniform(rng, -30.0, 30.0));
                line(sub(e, scale(u, uniform(rng, 15.0, 40.0))), add(e, scale(u, uniform(rng, 15.0, 40.0))))
            }
        };
        if spec.validate().is_err() {
            continue;
        }
        let pts1 = sample(&spec.build(), 0.5);
        // Where the second bead may come close to the first: nowhere for a
        // parallel or collinear bead, near the crossing, branch or junction
        // for the others; and never in the first view's middle.
        let ok = match kind {
            "parallel" => least_distance(&pts0, &pts1, |_| true) >= toe + 2.5,
            "collinear" => least_distance(&pts0, &pts1, |_| true) >= 20.0,
            _ => {
                let near: Vec<f64> = pts0
                    .iter()
                    .filter(|(_, p)| pts1.iter().any(|(_, q)| norm(sub(*p, *q)) < toe + 1.0))
                    .map(|x| x.0)
                    .collect();
                let (lo, hi) = match (near.first(), near.last()) {
                    (Some(&a), Some(&b)) => (a, b),
                    _ => continue,
                };
                // One contiguous meeting, not too long (a shallow crossing), away from the start.
                let contiguous = near.windows(2).all(|w| w[1] - w[0] <= 1.0);
                let clear_of_start = lo >= (0.3 * view_mm).max(10.0);
                let clear_of_end = kind == "t-end" || hi <= len - (0.3 * view_mm).max(10.0);
                contiguous && hi - lo < 4.0 * toe + 4.0 && clear_of_start && clear_of_end
            }
        };
        if ok {
            return Some((spec, kind));
        }
    }
    None
}

/// Plate `index` of block `seed`.
pub fn plate(seed: u64, index: u64) -> RandomPlate {
    let mut rng = SmallRng::seed_from_u64(mix(mix(seed) ^ index));
    let run_seed = mix(seed ^ mix(index ^ 0x5eed));
    // The camera.
    let big = rng.random_bool(0.3);
    let (wpx, hpx) = if big { (640, 512) } else { (320, 256) };
    let m = log_uniform(&mut rng, 0.05, 0.25);
    let view_mm = hpx as f64 * m;
    // Widths from 4 px (and 1 mm) to 70 % of the view (and 8 mm).
    let width_range = [(4.0 * m).max(1.0), (0.7 * view_mm).min(8.0)];
    let w0 = log_uniform(&mut rng, width_range[0], width_range[1]);
    let edge_plate = rng.random_bool(0.5);
    let axis_aligned = edge_plate && rng.random_bool(0.5);
    let drawn = draw_path(&mut rng, w0, view_mm, axis_aligned);
    // Contrast, noise, light: redrawn together until the bead is plain to see.
    let level = uniform(&mut rng, 3000.0, 9000.0);
    let blur = uniform(&mut rng, 0.0, 2.5);
    let fixed = uniform(&mut rng, 0.0, 30.0);
    let banding = if rng.random_bool(0.3) { uniform(&mut rng, 0.0, 30.0) } else { 0.0 };
    let (mut contrast, mut noise, mut shadow_depth) = (0.2, 40.0, 0.0);
    let has_shadow = rng.random_bool(0.3);
    let mut bead = draw_bead(&mut rng, drawn.spec.clone(), w0, width_range, 0.2, view_mm);
    let narrow_px = w0.min(bead.end_width_mm.unwrap_or(w0)) / m;
    let blur_gain = if blur > 0.05 { erf(narrow_px / (2.0 * std::f64::consts::SQRT_2 * blur)) } else { 1.0 };
    let mut cnr = 0.0;
    for _ in 0..100 {
        contrast = uniform(&mut rng, 0.05, 0.35);
        noise = uniform(&mut rng, 20.0, 120.0);
        shadow_depth = if has_shadow { uniform(&mut rng, 0.2, 0.8) } else { 0.0 };
        let faintest = contrast * (1.0 - bead.brightness_variation) * (1.0 - shadow_depth) * blur_gain * level;
        cnr = faintest / (noise * noise + fixed * fixed + banding * banding).sqrt();
        if cnr >= MIN_CNR {
            break;
        }
    }
    if cnr < MIN_CNR {
        // Rare: a narrow, blurred bead. Take the noise down until it shows.
        let faintest = contrast * (1.0 - bead.brightness_variation) * (1.0 - shadow_depth) * blur_gain * level;
        let floor = (fixed * fixed + banding * banding).sqrt();
        noise = (faintest / MIN_CNR).max(floor + 1.0);
        if faintest / (noise * noise + floor * floor).sqrt() < MIN_CNR {
            contrast = 0.35;
            bead.brightness_variation = 0.0;
            shadow_depth = 0.0;
            noise = 20.0;
        }
        cnr = contrast * (1.0 - bead.brightness_variation) * (1.0 - shadow_depth) * blur_gain * level
            / (noise * noise + fixed * fixed + banding * banding).sqrt();
    }
    bead.contrast = contrast;
    bead.ripple_contrast = bead.ripple_contrast.min(contrast / 3.0);
    let mut beads = vec![bead];
    // A second bead on 30 % of plates.
    let mut second = None;
    if rng.random_bool(0.3) {
        let w1 = log_uniform(&mut rng, width_range[0], width_range[1]);
        if let Some((spec, kind)) = draw_second(&mut rng, &drawn, w0, w1, view_mm) {
            let brighter = kind == "crossing" && rng.random_bool(0.5);
            let c1 = if brighter {
                (contrast * uniform(&mut rng, 1.0, 1.5)).min(0.5)
            } else {
                uniform(&mut rng, 0.05, 0.35).max(contrast * 0.7)
            };
            let w1 = if kind == "crossing" && rng.random_bool(0.5) {
                (w1.max(w0) * uniform(&mut rng, 1.0, 2.0)).min(width_range[1])
            } else {
                w1
            };
            let mut b = draw_bead(&mut rng, spec, w1, width_range, c1, view_mm);
            b.gaps.clear();
            beads.push(b);
            second = Some(kind);
        }
    }
    // The plate around the beads: a near edge on half of the plates.
    let paths: Vec<BeadPath> = beads.iter().map(|b| b.path.build()).collect();
    let toe = |b: &Bead| 0.5 * b.width_mm.max(b.end_width_mm.unwrap_or(0.0)) + b.edge_softness_mm;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (b, p) in beads.iter().zip(&paths) {
        let t = toe(b);
        for (_, q) in sample(p, 0.5) {
            lo = [lo[0].min(q[0] - t), lo[1].min(q[1] - t)];
            hi = [hi[0].max(q[0] + t), hi[1].max(q[1] + t)];
        }
    }
    let off_plate_brighter = rng.random_bool(0.4);
    let off_plate =
        level * if off_plate_brighter { uniform(&mut rng, 1.15, 1.6) } else { uniform(&mut rng, 0.3, 0.85) };
    // A bright table right against the bead would hide its edge: keep 2 mm of plate.
    let near_min = if off_plate_brighter { 2.0 } else { 0.0 };
    let mut margins = [0.0; 4];
    for mg in &mut margins {
        *mg = if rng.random_bool(0.15) { uniform(&mut rng, near_min, 15.0) } else { uniform(&mut rng, 15.0, 40.0) };
    }
    if edge_plate {
        margins[rng.random_range(0..4usize)] = uniform(&mut rng, near_min, 15.0);
    }
    let shift = [margins[0] - lo[0], margins[1] - lo[1]];
    let plate_w = hi[0] - lo[0] + margins[0] + margins[2];
    let plate_h = hi[1] - lo[1] + margins[1] + margins[3];
    let moved = |p: Mm| add(p, shift);
    for b in &mut beads {
        b.path = match &b.path {
            PathSpec::Line { from, to } => PathSpec::Line { from: moved(*from), to: moved(*to) },
            PathSpec::Polyline { points } => PathSpec::Polyline { points: points.iter().map(|p| moved(*p)).collect() },
            PathSpec::Spline { points } => PathSpec::Spline { points: points.iter().map(|p| moved(*p)).collect() },
            PathSpec::Arc { center, radius_mm, start_deg, end_deg } => PathSpec::Arc {
                center: moved(*center),
                radius_mm: *radius_mm,
                start_deg: *start_deg,
                end_deg: *end_deg,
            },
        };
    }
    let path0 = beads[0].path.build();
    let pts0 = sample(&path0, 0.5);
    let t0 = toe(&beads[0]);
    let edge_clearance_mm = pts0
        .iter()
        .map(|(_, p)| p[0].min(p[1]).min(plate_w - p[0]).min(plate_h - p[1]) - t0)
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    // Clamps beside the bead on a fifth of the plates, never over a bead.
    let mut clamps = Vec::new();
    if rng.random_bool(0.2) {
        let len0 = path0.length_mm();
        let s = uniform(&mut rng, 0.2, 0.8) * len0;
        let p = path0.point_at(s);
        let q = path0.point_at((s + 1.0).min(len0));
        let t = sub(q, p);
        let t = scale(t, 1.0 / norm(t).max(1e-12));
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let size = [uniform(&mut rng, 10.0, 30.0), uniform(&mut rng, 8.0, 20.0)];
        let gap = uniform(&mut rng, 2.0, 8.0);
        let c = add(p, scale([-t[1], t[0]], side * (t0 + gap + 0.5 * size[1])));
        let clamp = Clamp {
            center: c,
            size_mm: size,
            angle_deg: heading_deg(t),
            level_counts: level * uniform(&mut rng, 0.4, 1.6),
        };
        let (sn, cs) = clamp.angle_deg.to_radians().sin_cos();
        let covers = beads.iter().zip(&paths).any(|(b, _)| {
            let pb = b.path.build();
            sample(&pb, 0.5).iter().any(|(_, q)| {
                let d = sub(*q, c);
                let (a, bb) = (cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]);
                let outside = (a.abs() - 0.5 * size[0]).max(bb.abs() - 0.5 * size[1]);
                outside < toe(b) + 1.5
            })
        });
        if !covers {
            clamps.push(clamp);
        }
    }
    let area = plate_w * plate_h;
    let scratches = if rng.random_bool(0.5) {
        Scratches {
            count: (uniform(&mut rng, 0.0, 2.0 * 200.0 / 30_000.0) * area).round() as usize,
            length_mm: [4.0, 40.0],
            width_mm: uniform(&mut rng, 0.1, 0.3),
            contrast: uniform(&mut rng, 0.0, 0.16),
        }
    } else {
        Scratches::default()
    };
    let machining = if rng.random_bool(0.3) {
        Machining {
            period_mm: uniform(&mut rng, 0.3, 1.5),
            angle_deg: uniform(&mut rng, 0.0, 180.0),
            contrast: uniform(&mut rng, 0.0, 0.06),
        }
    } else {
        Machining::default()
    };
    let specular = if rng.random_bool(0.3) {
        Specular {
            count: (uniform(&mut rng, 0.0, 2.0 * 30.0 / 30_000.0) * area).round() as usize,
            radius_mm: uniform(&mut rng, 0.5, 2.0),
            gain: uniform(&mut rng, 0.0, 0.3),
        }
    } else {
        Specular::default()
    };
    let lamp_side =
        [LampSide::None, LampSide::Left, LampSide::Right, LampSide::Top, LampSide::Bottom][rng.random_range(0..5usize)];
    let shadow = has_shadow.then(|| {
        let len0 = path0.length_mm();
        Shadow {
            from: path0.point_at(uniform(&mut rng, 0.2, 0.8) * len0),
            direction_deg: uniform(&mut rng, 0.0, 360.0),
            ramp_mm: uniform(&mut rng, 5.0, 40.0),
            depth: shadow_depth,
        }
    });
    let start_pt = path0.point_at(0.0);
    let scenario = Scenario {
        name: format!("random-{seed}-{index:04}"),
        description: String::new(),
        plate: Plate {
            width_mm: plate_w,
            height_mm: plate_h,
            level_counts: level,
            off_plate_counts: off_plate,
            variation: uniform(&mut rng, 0.01, 0.08),
            variation_scale_mm: uniform(&mut rng, 10.0, 40.0),
            surface_seed: mix(run_seed ^ 0x5afe),
            scratches,
            machining,
            specular,
            clamps,
        },
        beads,
        lighting: Lighting {
            lamp_side,
            lamp_fraction: uniform(&mut rng, 0.08, 0.25),
            lamp_darkness: uniform(&mut rng, 0.3, 0.95),
            shadow,
        },
        camera: Camera {
            width_px: wpx,
            height_px: hpx,
            mm_per_px: m,
            blur_px: blur,
            noise_counts: noise,
            fixed_pattern_counts: fixed,
            max_count: 16383,
            dead_pixel_fraction: if rng.random_bool(0.3) { uniform(&mut rng, 1e-4, 1e-3) } else { 0.0 },
            hot_pixel_fraction: if rng.random_bool(0.3) { uniform(&mut rng, 1e-4, 1e-3) } else { 0.0 },
            column_banding_counts: banding,
            vignetting: if rng.random_bool(0.4) { uniform(&mut rng, 0.0, 0.35) } else { 0.0 },
        },
        start: Start {
            x_mm: start_pt[0],
            y_mm: start_pt[1],
            theta_deg: if rng.random_bool(0.5) { uniform(&mut rng, 0.0, 360.0) } else { 0.0 },
            jitter_mm: uniform(&mut rng, 0.0, 1.0),
            jitter_deg: 0.0,
        },
        robot: RobotSim {
            error_mm: if rng.random_bool(0.3) { uniform(&mut rng, 0.0, 0.1) } else { 0.0 },
            error_deg: 0.0,
            lag_frames: if rng.random_bool(0.2) { rng.random_range(1..=2usize) } else { 0 },
            margin_mm: 20.0,
            report_error_mm: 0.0,
        },
    };
    let b0 = &scenario.beads[0];
    let tags = PlateTags {
        path: drawn.kind,
        corners_deg: drawn.corners.iter().map(|c| c.1).collect(),
        corners_mm: drawn.corners.iter().map(|c| moved(c.0)).collect(),
        second,
        edge_clearance_mm,
        off_plate_brighter,
        lamp: lamp_side,
        camera: [wpx, hpx],
        mm_per_px: m,
        width_mm: w0,
        width_px: w0 / m,
        contrast: b0.contrast,
        cnr,
        gaps_mm: b0.gaps.iter().map(|g| g.length_mm).collect(),
        closed: drawn.closed,
        softness_mm: b0.edge_softness_mm,
        view_mm,
    };
    let mut scenario = scenario;
    scenario.description = tags.describe();
    RandomPlate { scenario, tags, run_seed }
}

/// A run on a random plate against its truth, and whether it passes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlateScore {
    /// Mean distance from the image centre to the tracked bead's axis (mm), first image excluded.
    pub mean_offset_mm: f64,
    /// The largest (mm), first image excluded.
    pub max_offset_mm: f64,
    /// Where the last image was from the tracked bead's true end, along and
    /// across it (mm); for a closed bead, from where the camera began, one
    /// lap on.
    pub end_error_mm: f64,
    /// Whether the camera followed another bead.
    pub jumped: bool,
    /// The failure's class, `None` when the run passes.
    pub class: Option<String>,
}

/// The pass limits of a random plate (issue #23).
pub const PASS_MEAN_MM: f64 = 0.5;
/// Worst offset (the 90° corner target).
pub const PASS_MAX_MM: f64 = 2.5;
/// The stop from the true end of the bead the run started on.
pub const PASS_END_MM: f64 = 2.0;

/// Scores a run on plate `tags` of `sim`: `poses` are the true camera poses
/// of every image, the first included; bead 0 is the tracked one.
pub fn score(sim: &Simulator, tags: &PlateTags, poses: &[[f64; 2]], stop_reason: &str) -> PlateScore {
    let paths = sim.paths();
    let p0 = &paths[0];
    let len = p0.length_mm();
    let near: Vec<_> = poses.iter().map(|q| p0.nearest(*q)).collect();
    let rest = if near.len() > 1 { &near[1..] } else { &near[..] };
    let mean = rest.iter().map(|n| n.distance_mm).sum::<f64>() / rest.len().max(1) as f64;
    let (worst, max) = rest
        .iter()
        .enumerate()
        .map(|(i, n)| (i + 1, n.distance_mm))
        .fold((0, f64::NAN), |a, b| if a.1.is_nan() || b.1 > a.1 { b } else { a });
    let jumped = poses
        .iter()
        .zip(&near)
        .skip(1)
        .any(|(q, n)| n.distance_mm > PASS_MAX_MM && paths.iter().skip(1).any(|p| p.nearest(*q).distance_mm < 1.0));
    // Progress along a closed bead from the first pose, its arclength
    // unwrapped: a lap ends where the camera began. A full circle shows no
    // origin (its ends meet), and the start pose is jittered along it, so
    // the path's origin is no place a tracker could stop at.
    let mut s = 0.0;
    for w in near.windows(2) {
        let mut ds = w[1].s_mm - w[0].s_mm;
        if tags.closed {
            ds -= len * (ds / len).round();
        }
        s += ds;
    }
    let last = near.last();
    let across = last.map_or(f64::NAN, |n| n.distance_mm);
    // A closed bead may be followed either way round.
    let along = if tags.closed { len - s.abs() } else { len - last.map_or(0.0, |n| n.s_mm) };
    let end_error_mm = if tags.closed {
        along.hypot(across)
    } else {
        let e = p0.point_at(len);
        poses.last().map_or(f64::NAN, |q| (q[0] - e[0]).hypot(q[1] - e[1]))
    };
    let class = if poses.len() <= 1 && stop_reason != "bead_end" {
        Some(format!("first frame: {stop_reason}"))
    } else if jumped {
        Some("jumped to another bead".into())
    } else if max.is_nan() || max >= PASS_MAX_MM {
        let at = near[worst].point;
        let reach = 0.5 * tags.view_mm + 3.0;
        let e = &near[worst];
        let q = poses[worst];
        let past = (q[0] - e.point[0]) * e.tangent[0] + (q[1] - e.point[1]) * e.tangent[1];
        if !tags.closed && e.s_mm >= len - 0.05 && past > 0.5 {
            Some("went past the end".into())
        } else if tags.corners_mm.iter().zip(&tags.corners_deg).any(|(c, a)| *a >= 20.0 && norm(sub(*c, at)) <= reach) {
            Some("left the bead at a corner".into())
        } else {
            Some("left the bead".into())
        }
    } else if end_error_mm.is_nan() || end_error_mm > PASS_END_MM {
        // Short of the end (or of one lap) by any amount: the error may be
        // across the bead as much as along it.
        if along > 0.0 {
            Some(format!("stopped {}: {stop_reason}", if tags.closed { "before one lap" } else { "before the end" }))
        } else {
            Some(format!("stopped past the end{}", if tags.closed { " (a second lap)" } else { "" }))
        }
    } else if mean.is_nan() || mean > PASS_MEAN_MM {
        Some("mean offset over 0.5 mm".into())
    } else {
        None
    };
    PlateScore { mean_offset_mm: mean, max_offset_mm: max, end_error_mm, jumped, class }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plates_are_valid_repeatable_and_independent_of_the_count() {
        let a: Vec<RandomPlate> = plates(7, 60).collect();
        for p in &a {
            p.scenario.validate().unwrap_or_else(|e| panic!("{}: {e:?}", p.scenario.name));
            assert!(p.tags.cnr >= MIN_CNR - 1e-9, "{}: CNR {}", p.scenario.name, p.tags.cnr);
            // The TOML written for it reads back as the same scenario.
            let text = toml::to_string(&p.scenario).unwrap();
            let back = Scenario::from_toml(&text, "t").unwrap();
            assert_eq!(back, p.scenario, "{}", p.scenario.name);
        }
        let again = plate(7, 41);
        assert_eq!(again.scenario, a[41].scenario);
        assert_ne!(plate(8, 41).scenario, a[41].scenario);
    }

    #[test]
    fn the_distribution_covers_what_the_issue_names() {
        let all: Vec<RandomPlate> = plates(1, 400).collect();
        for kind in ["line", "polyline", "spline", "arc", "circle", "near-circle"] {
            assert!(all.iter().any(|p| p.tags.path == kind), "{kind}");
        }
        for kind in ["parallel", "collinear", "crossing", "branch", "t-end"] {
            assert!(all.iter().any(|p| p.tags.second == Some(kind)), "{kind}");
        }
        let second = all.iter().filter(|p| p.tags.second.is_some()).count() as f64 / all.len() as f64;
        assert!((0.2..0.35).contains(&second), "{second}");
        assert!(all.iter().any(|p| p.tags.corners_deg.iter().any(|&a| a > 80.0)));
        assert!(all.iter().any(|p| p.tags.edge_clearance_mm < 2.0 && !p.tags.off_plate_brighter));
        assert!(all.iter().any(|p| p.tags.edge_clearance_mm < 15.0 && p.tags.off_plate_brighter));
        assert!(all.iter().any(|p| p.tags.width_px < 5.0));
        assert!(all.iter().any(|p| p.tags.width_mm / p.tags.view_mm > 0.5));
        assert!(all.iter().any(|p| !p.scenario.plate.clamps.is_empty()));
        assert!(all.iter().any(|p| p.tags.contrast < 0.07));
    }

    /// A straight bead alone on its plate, and its simulator.
    fn straight_plate() -> (RandomPlate, Simulator) {
        let p = plates(3, 50).find(|p| p.tags.path == "line" && p.tags.second.is_none()).unwrap();
        let sim = Simulator::new(p.scenario.clone());
        (p, sim)
    }

    /// A closed bead (a full circle), and its simulator.
    fn closed_plate() -> (RandomPlate, Simulator) {
        let p = plates(5, 200).find(|p| p.tags.closed).unwrap();
        let sim = Simulator::new(p.scenario.clone());
        (p, sim)
    }

    #[test]
    fn a_run_along_the_bead_passes_and_one_beside_it_fails() {
        let (p, sim) = straight_plate();
        let path = &sim.paths()[0];
        let len = path.length_mm();
        let along: Vec<[f64; 2]> = (0..=20).map(|k| path.point_at(len * k as f64 / 20.0)).collect();
        let s = score(&sim, &p.tags, &along, "bead_end");
        assert_eq!(s.class, None, "{s:?}");
        let short: Vec<[f64; 2]> = along[..10].to_vec();
        let s = score(&sim, &p.tags, &short, "no_bead");
        assert_eq!(s.class.as_deref(), Some("stopped before the end: no_bead"), "{s:?}");
        let t = sub(along[20], along[0]);
        let t = scale(t, 1.0 / norm(t));
        let beside: Vec<[f64; 2]> = along.iter().map(|q| [q[0] - 3.0 * t[1], q[1] + 3.0 * t[0]]).collect();
        let s = score(&sim, &p.tags, &beside, "bead_end");
        assert!(s.class.as_deref().is_some_and(|c| c.starts_with("left the bead")), "{s:?}");
    }

    /// Regression (review of the closed-bead scoring): a stop 1 mm short of
    /// the end and 2 mm beside the bead, 2.2 mm off, was labelled "stopped
    /// past the end", as only a stop over 2 mm short counted as short.
    #[test]
    fn a_stop_short_of_the_end_and_beside_it_is_labelled_short() {
        let (p, sim) = straight_plate();
        let path = &sim.paths()[0];
        let len = path.length_mm();
        let mut run: Vec<[f64; 2]> = (0..=20).map(|k| path.point_at((len - 1.0) * k as f64 / 20.0)).collect();
        let (a, b) = (path.point_at(0.0), path.point_at(len));
        let t = scale(sub(b, a), 1.0 / norm(sub(b, a)));
        let last = run[20];
        run[20] = [last[0] - 2.0 * t[1], last[1] + 2.0 * t[0]];
        let s = score(&sim, &p.tags, &run, "bead_end");
        assert!((s.end_error_mm - 5f64.sqrt()).abs() < 0.01, "{s:?}");
        assert_eq!(s.class.as_deref(), Some("stopped before the end: bead_end"), "{s:?}");
    }

    #[test]
    fn a_closed_bead_passes_after_one_lap_not_at_once() {
        let (p, sim) = closed_plate();
        let path = &sim.paths()[0];
        let len = path.length_mm();
        let lap: Vec<[f64; 2]> = (0..=40).map(|k| path.point_at(len * k as f64 / 40.0)).collect();
        assert_eq!(score(&sim, &p.tags, &lap, "bead_end").class, None);
        let at_once = vec![lap[0], lap[1]];
        let s = score(&sim, &p.tags, &at_once, "bead_end");
        assert!(s.class.as_deref().is_some_and(|c| c.contains("before one lap")), "{s:?}");
    }

    /// Regression (random plate 1-0083, "stopped past the end (a second
    /// lap)" 2.13 mm): the camera started 1 mm before the circle's origin
    /// (the start pose's jitter), went round the other way and stopped
    /// 1.1 mm past where it began, but the lap was measured to the origin.
    /// A lap of a closed bead ends where the camera began.
    #[test]
    fn a_lap_of_a_closed_bead_ends_where_the_camera_began() {
        let (p, sim) = closed_plate();
        let path = &sim.paths()[0];
        let len = path.length_mm();
        // Started 3 mm along the bead, either way round.
        for dir in [1.0, -1.0] {
            let lap: Vec<[f64; 2]> =
                (0..=40).map(|k| path.point_at((3.0 + dir * len * k as f64 / 40.0).rem_euclid(len))).collect();
            let s = score(&sim, &p.tags, &lap, "bead_end");
            assert_eq!(s.class, None, "{s:?}");
            assert!(s.end_error_mm < 1e-6, "{s:?}");
            // Stopped at the origin instead: 3 mm short of one lap, or 3 mm past it.
            let mut to_origin = lap.clone();
            *to_origin.last_mut().unwrap() = path.point_at(0.0);
            let s = score(&sim, &p.tags, &to_origin, "bead_end");
            let want = if dir > 0.0 { "before one lap" } else { "past the end" };
            assert!(s.class.as_deref().is_some_and(|c| c.contains(want)), "{dir}: {s:?}");
        }
    }
}
