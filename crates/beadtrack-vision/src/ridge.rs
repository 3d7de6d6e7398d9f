//! Bead candidates anywhere in a frame without a global threshold (issue
//! #23; beyond thesis section 4.1.3, whose Otsu level separates whatever two
//! classes dominate the view: plate and table, lamp and plate).
//!
//! A bead is a bright curvilinear ridge of some width. The frame is read at
//! every octave of scale, from beads 4 px wide to beads that fill most of
//! the view, by an image pyramid (each level a 2 × 2 mean of the one
//! below). At each level:
//!
//! 1. **Ridge measure.** The level is smoothed by a 5-tap binomial (σ = 1
//!    level pixel) and its Hessian taken; the ridge strength is minus its
//!    most negative eigenvalue, across the eigenvector (the ridge's normal).
//!    Its unit is the level's own ridge noise: the median of |λ₁| over the
//!    level, so thresholds follow the noise, the texture and the stretch.
//! 2. **Steps out.** A plate edge, the table, a lamp or shadow border also
//!    bends the grey level, on its bright side. A point is kept only if
//!    both flanks, 2.5 level pixels either side along the normal, are darker
//!    than it: a step has one flank as bright.
//! 3. **Blobs out.** Spatter and specular spots bend the grey level in
//!    every direction: a point whose second eigenvalue is also strongly
//!    negative (more than half the first) is a blob, not a ridge.
//! 4. **Thin and link.** Non-maximum suppression across the normal, then
//!    linking along the tangent (hysteresis: a chain starts at a strong
//!    point and goes on through weak ones whose normal turns by less than
//!    35°), the way Canny links edges (thesis 4.1.5).
//!
//! Chains of all levels are returned in frame pixels, with their scale,
//! strength, contrast and length; a chain that repeats a stronger one of an
//! adjacent level is dropped. Choosing among them (the bead policy, the
//! first-image rule) is the tracker's.

use beadtrack_core::{Frame, Point2};

/// Thresholds of [`ridge_chains`], in units of each level's ridge noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RidgeConfig {
    /// A chain starts at a point this strong.
    pub strong: f32,
    /// A chain goes on through points this strong.
    pub weak: f32,
    /// Chains shorter than this many of their level's nominal bead widths are dropped.
    pub min_length_widths: f32,
    /// Levels smaller than this (px, the shorter side) are not read.
    pub min_level_px: usize,
}

impl Default for RidgeConfig {
    fn default() -> Self {
        RidgeConfig { strong: 5.0, weak: 2.5, min_length_widths: 4.0, min_level_px: 12 }
    }
}

/// One point of a ridge chain, in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RidgePoint {
    /// Sub-pixel position on the ridge's crest.
    pub point: Point2,
    /// Unit normal (across the ridge).
    pub normal: Point2,
    /// Ridge strength in units of its level's ridge noise.
    pub strength: f32,
    /// The crest over the brighter flank (grey levels of the smoothed level).
    pub contrast: f32,
}

/// A curvilinear bead candidate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RidgeChain {
    /// Points in order along the chain.
    pub points: Vec<RidgePoint>,
    /// Pyramid level it was found at (0: the frame).
    pub level: usize,
    /// The width of bead this level answers best (frame px): a guess, to
    /// be measured across the bead.
    pub scale_px: f64,
    /// Length along the points (frame px).
    pub length_px: f64,
    /// Median strength (level noise units).
    pub strength: f64,
    /// Median contrast (grey levels).
    pub contrast: f64,
    /// Median scale-normalised ridge response (grey levels): across
    /// levels, the largest marks the level that fits the bead's width.
    pub response: f64,
}

impl RidgeChain {
    /// The chain's point nearest `p`, and its distance.
    pub fn nearest(&self, p: Point2) -> Option<(usize, f64)> {
        // Squared distances: `hypot` per point was a third of an acquisition.
        let mut best: Option<(usize, f64)> = None;
        for (i, q) in self.points.iter().enumerate() {
            let (dx, dy) = (q.point.x - p.x, q.point.y - p.y);
            let d2 = dx * dx + dy * dy;
            if best.is_none_or(|(_, b)| d2 < b) {
                best = Some((i, d2));
            }
        }
        best.map(|(i, d2)| (i, d2.sqrt()))
    }
}

/// The nominal bead width a level answers best (frame px): a bar about
/// two smoothing σ wide gives the strongest scale-normalised response.
pub fn level_scale_px(level: usize) -> f64 {
    2.0 * f64::from(1u32 << level.min(20))
}

/// Reusable memory of [`ridge_chains`].
#[derive(Debug, Default, Clone)]
pub struct RidgeScratch {
    levels: Vec<(Vec<f32>, usize, usize)>,
    smooth: Vec<f32>,
    tmp: Vec<f32>,
    strength: Vec<f32>,
    normal: Vec<[f32; 2]>,
    noise: Vec<f32>,
    index: Vec<u32>,
    points: Vec<LevelPoint>,
    order: Vec<u32>,
    used: Vec<bool>,
    chains: Vec<RidgeChain>,
}

#[derive(Debug, Clone, Copy)]
struct LevelPoint {
    x: usize,
    y: usize,
    /// Sub-pixel position (level px).
    p: [f32; 2],
    n: [f32; 2],
    r: f32,
    contrast: f32,
}

/// Binomial [1 4 6 4 1] / 16 along rows then columns, replicated border.
fn smooth5(src: &[f32], w: usize, h: usize, tmp: &mut Vec<f32>, out: &mut Vec<f32>) {
    tmp.clear();
    tmp.resize(w * h, 0.0);
    out.clear();
    out.resize(w * h, 0.0);
    let k = [1.0f32 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        let o = &mut tmp[y * w..(y + 1) * w];
        let at = |x: usize, d: isize| row[(x as isize + d).clamp(0, w as isize - 1) as usize];
        for x in (0..w.min(2)).chain(w.saturating_sub(2).max(2)..w) {
            o[x] = k[0] * at(x, -2) + k[1] * at(x, -1) + k[2] * at(x, 0) + k[3] * at(x, 1) + k[4] * at(x, 2);
        }
        // The interior without clamps, so that it vectorises.
        if w > 4 {
            for (x, v) in o[2..w - 2].iter_mut().enumerate() {
                let r = &row[x..x + 5];
                *v = k[0] * r[0] + k[1] * r[1] + k[2] * r[2] + k[3] * r[3] + k[4] * r[4];
            }
        }
    }
    for y in 0..h {
        let r = |d: isize| (y as isize + d).clamp(0, h as isize - 1) as usize * w;
        let (r0, r1, r2, r3, r4) = (r(-2), r(-1), r(0), r(1), r(2));
        let o = &mut out[y * w..(y + 1) * w];
        for (x, v) in o.iter_mut().enumerate() {
            *v = k[0] * tmp[r0 + x] + k[1] * tmp[r1 + x] + k[2] * tmp[r2 + x] + k[3] * tmp[r3 + x] + k[4] * tmp[r4 + x];
        }
    }
}

/// Bilinear sample of a `w × h` level, clamped to its border.
fn bilinear(img: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let a = img[y0 * w + x0] + fx * (img[y0 * w + x1] - img[y0 * w + x0]);
    let b = img[y1 * w + x0] + fx * (img[y1 * w + x1] - img[y1 * w + x0]);
    a + fy * (b - a)
}

/// The ridge chains of `img` (a frame's grey levels), strongest first.
pub fn ridge_chains(img: &Frame<u8>, cfg: &RidgeConfig, scratch: &mut RidgeScratch) -> Vec<RidgeChain> {
    let (w, h) = (img.width(), img.height());
    let mut out = Vec::new();
    if w < 8 || h < 8 {
        return out;
    }
    let t0 = std::time::Instant::now();
    // The pyramid.
    let mut levels = std::mem::take(&mut scratch.levels);
    levels.truncate(0);
    let mut base: Vec<f32> = img.as_slice().iter().map(|&v| f32::from(v)).collect();
    let (mut lw, mut lh) = (w, h);
    loop {
        let (nw, nh) = (lw / 2, lh / 2);
        let next = if nw.min(nh) >= cfg.min_level_px.max(4) {
            let mut n = vec![0f32; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    let i = 2 * y * lw + 2 * x;
                    n[y * nw + x] = 0.25 * (base[i] + base[i + 1] + base[i + lw] + base[i + lw + 1]);
                }
            }
            Some(n)
        } else {
            None
        };
        levels.push((base, lw, lh));
        match next {
            Some(n) => {
                base = n;
                (lw, lh) = (nw, nh);
            }
            None => break,
        }
    }
    let mut chains = std::mem::take(&mut scratch.chains);
    chains.clear();
    // A bead that starts at the image centre spans at least half the view;
    // the coarse levels lose two of their pixels at each border.
    let min_length = 0.3 * w.min(h) as f64;
    let top = levels.len() - 1;
    let (mut nu_fine, mut nu_level): (Option<f32>, Option<f32>) = (None, None);
    for (k, (level, lw, lh)) in levels.iter().enumerate() {
        if (*lw).min(*lh) < cfg.min_level_px.max(6) {
            continue;
        }
        // The coarsest level is also read with more smoothing (σ 2 and 2.8
        // level px), for beads that fill most of the view.
        let passes: &[u32] = if k == top { &[1, 4, 8] } else { &[1] };
        for &p in passes {
            // Where a wide bead fills a small level, the level's median bend
            // is the bead's, not the noise's: the noise is then bounded by
            // the finer level's, halved by the 2 × 2 mean (× 1.5 for
            // correlated noise), and for more smoothing by the white-noise
            // ratio of the kernels.
            let bound = match (p, nu_fine) {
                (1, Some(f)) => Some(0.75 * f),
                (_, Some(_)) => nu_level.map(|n1| n1 * second_difference_gain(p) / second_difference_gain(1)),
                _ => None,
            };
            let nu = level_chains(level, *lw, *lh, k, p, min_length, bound, cfg, scratch, &mut chains);
            if p == 1 {
                nu_level = Some(nu);
            }
        }
        nu_fine = nu_level;
    }
    scratch.levels = levels;
    let t1 = t0.elapsed().as_secs_f64() * 1e3;
    let n_raw = chains.len();
    // Strongest first; drop a chain that repeats a stronger one (an adjacent
    // level seeing the same bead).
    let score = |c: &RidgeChain| c.strength * c.length_px.sqrt();
    chains.sort_by(|a, b| score(b).total_cmp(&score(a)));
    // Bounding boxes first: most pairs of chains are far apart, and a
    // scratched plate holds hundreds of chains. (Every point against every
    // point took half a second on `seq3`.)
    let bbox = |c: &RidgeChain| {
        c.points.iter().fold([f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY], |b, p| {
            [b[0].min(p.point.x), b[1].min(p.point.y), b[2].max(p.point.x), b[3].max(p.point.y)]
        })
    };
    let mut boxes: Vec<[f64; 4]> = Vec::new();
    // Each kept chain's points in blocks of 16 with their boxes: a point's
    // neighbours within reach are looked for in the blocks that can hold one.
    let mut blocks: Vec<Vec<[f64; 4]>> = Vec::new();
    let block_boxes = |c: &RidgeChain| -> Vec<[f64; 4]> {
        c.points
            .chunks(16)
            .map(|ch| {
                ch.iter().fold([f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY], |b, p| {
                    [b[0].min(p.point.x), b[1].min(p.point.y), b[2].max(p.point.x), b[3].max(p.point.y)]
                })
            })
            .collect()
    };
    // Whether some point of `o` within `reach` of `p` has a normal within 37° of `n`.
    let near_parallel = |o: &RidgeChain, ob: &[[f64; 4]], p: Point2, n: Point2, reach: f64| {
        let r2 = reach * reach;
        ob.iter().enumerate().any(|(k, b)| {
            p.x >= b[0] - reach
                && p.x <= b[2] + reach
                && p.y >= b[1] - reach
                && p.y <= b[3] + reach
                && o.points[16 * k..(16 * k + 16).min(o.points.len())].iter().any(|q| {
                    let (dx, dy) = (q.point.x - p.x, q.point.y - p.y);
                    dx * dx + dy * dy <= r2 && q.normal.dot(n).abs() > 0.8
                })
        })
    };
    for c in chains.drain(..) {
        let cb = bbox(&c);
        // Every point of short chains, about 24 of long ones: a fraction.
        let stride = (c.points.len() / 24).max(1);
        let tested = c.points.len().div_ceil(stride);
        let repeats = out.iter().zip(&boxes).zip(&blocks).position(
            |((o, ob), obl): ((&RidgeChain, &[f64; 4]), &Vec<[f64; 4]>)| {
                let reach = 0.5 * o.scale_px.max(c.scale_px).max(4.0);
                let overlap = cb[0] <= ob[2] + reach
                    && ob[0] <= cb[2] + reach
                    && cb[1] <= ob[3] + reach
                    && ob[1] <= cb[3] + reach;
                overlap && (o.scale_px / c.scale_px).ln().abs() <= 1.1 * std::f64::consts::LN_2 && {
                    let near = c
                        .points
                        .iter()
                        .step_by(stride)
                        .filter(|p| near_parallel(o, obl, p.point, p.normal, reach))
                        .count();
                    near * 2 >= tested
                }
            },
        );
        match repeats {
            None => {
                blocks.push(block_boxes(&c));
                out.push(c);
                boxes.push(cb);
            }
            // The same bead at the level that fits its width better.
            Some(j) if c.response > 1.1 * out[j].response && c.length_px >= 0.6 * out[j].length_px => {
                blocks[j] = block_boxes(&c);
                out[j] = c;
                boxes[j] = cb;
            }
            Some(_) => {}
        }
    }
    scratch.chains = chains;
    if tracing::enabled!(tracing::Level::TRACE) {
        tracing::trace!(
            "RIDGETIME levels {t1:.2} ms ({n_raw} raw chains), dedupe {:.2} ms",
            t0.elapsed().as_secs_f64() * 1e3 - t1
        );
    }
    out
}

/// The white-noise gain of a second difference after `passes` 5-tap
/// binomials along both axes: `‖D² ∗ Bᵖ‖ · ‖Bᵖ‖`.
fn second_difference_gain(passes: u32) -> f32 {
    let conv = |a: &[f64], b: &[f64]| {
        let mut o = vec![0.0; a.len() + b.len() - 1];
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                o[i + j] += x * y;
            }
        }
        o
    };
    let b5 = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
    let mut bp = vec![1.0];
    for _ in 0..passes {
        bp = conv(&bp, &b5);
    }
    let d2 = conv(&bp, &[1.0, -2.0, 1.0]);
    let n2 = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    (n2(&d2) * n2(&bp)) as f32
}

/// The chains of one pyramid level smoothed by `passes` binomials (σ² =
/// `passes` level px²), in frame pixels, appended to `out`; a chain must
/// span `min_length_px` or its level's `min_length_widths`, the shorter.
/// The level's ridge noise is measured, at most `noise_bound`; it is returned.
#[allow(clippy::too_many_arguments)]
fn level_chains(
    level: &[f32],
    w: usize,
    h: usize,
    k: usize,
    passes: u32,
    min_length_px: f64,
    noise_bound: Option<f32>,
    cfg: &RidgeConfig,
    s: &mut RidgeScratch,
    out: &mut Vec<RidgeChain>,
) -> f32 {
    let tl = std::time::Instant::now();
    let mut smooth = std::mem::take(&mut s.smooth);
    smooth5(level, w, h, &mut s.tmp, &mut smooth);
    let mut again = std::mem::take(&mut s.noise);
    for _ in 1..passes {
        again.clear();
        again.extend_from_slice(&smooth);
        smooth5(&again, w, h, &mut s.tmp, &mut smooth);
    }
    s.noise = again;
    let sigma = (passes as f32).sqrt();
    let sm = &smooth;
    s.strength.clear();
    s.strength.resize(w * h, 0.0);
    s.normal.clear();
    s.normal.resize(w * h, [0.0, 0.0]);
    s.noise.clear();
    // Row by row, branch free so that it vectorises: λ₁ and the ridge
    // strength (−λ₁ where the point bends down across and hardly along; a
    // blob bends down both ways). Normals come later, where it is a ridge.
    for y in 1..h - 1 {
        let (up, row, down) = (&sm[(y - 1) * w..y * w], &sm[y * w..(y + 1) * w], &sm[(y + 1) * w..(y + 2) * w]);
        let out = &mut s.strength[y * w + 1..(y + 1) * w - 1];
        for (x, o) in out.iter_mut().enumerate() {
            let c = row[x + 1];
            let hxx = row[x + 2] - 2.0 * c + row[x];
            let hyy = down[x + 1] - 2.0 * c + up[x + 1];
            let hxy = 0.25 * (down[x + 2] - down[x] - up[x + 2] + up[x]);
            let half_tr = 0.5 * (hxx + hyy);
            let d = 0.5 * (hxx - hyy);
            let root = (d * d + hxy * hxy).sqrt();
            let (l1, l2) = (half_tr - root, half_tr + root);
            let ridge = l1 < 0.0 && l2 >= 0.5 * l1;
            *o = if ridge { -l1 } else { 0.0 };
        }
        // The noise sample: |λ₁| of every seventh pixel.
        let mut x = (7 - (2 * y) % 7) % 7;
        while x + 2 < w {
            let c = row[x + 1];
            let hxx = row[x + 2] - 2.0 * c + row[x];
            let hyy = down[x + 1] - 2.0 * c + up[x + 1];
            let hxy = 0.25 * (down[x + 2] - down[x] - up[x + 2] + up[x]);
            let d = 0.5 * (hxx - hyy);
            s.noise.push((0.5 * (hxx + hyy) - (d * d + hxy * hxy).sqrt()).abs());
            x += 7;
        }
    }
    // The eigenvector of λ₁ at a ridge point, from the better conditioned row.
    let normal_at = |i: usize| -> Option<[f32; 2]> {
        let c = sm[i];
        let hxx = sm[i + 1] - 2.0 * c + sm[i - 1];
        let hyy = sm[i + w] - 2.0 * c + sm[i - w];
        let hxy = 0.25 * (sm[i + w + 1] - sm[i + w - 1] - sm[i - w + 1] + sm[i - w - 1]);
        let d = 0.5 * (hxx - hyy);
        let l1 = 0.5 * (hxx + hyy) - (d * d + hxy * hxy).sqrt();
        let (a, b) = if (l1 - hxx).abs() > (l1 - hyy).abs() { (hxy, l1 - hxx) } else { (l1 - hyy, hxy) };
        let n = (a * a + b * b).sqrt();
        (n > 0.0).then(|| [a / n, b / n])
    };
    // The level's ridge noise: the median |λ₁| (floored so that a flat,
    // quantised image does not make every bend significant).
    let mid = s.noise.len() / 2;
    let nu = if s.noise.is_empty() { 1.0 } else { *s.noise.select_nth_unstable_by(mid, f32::total_cmp).1 }
        .min(noise_bound.unwrap_or(f32::INFINITY))
        .max(0.05);
    let (strong, weak) = (cfg.strong * nu, cfg.weak * nu);

    // Thin across the normal, keep what stands above both flanks.
    s.points.clear();
    s.index.clear();
    s.index.resize(w * h, u32::MAX);
    let flank = 2.5 * sigma;
    for y in 2..h.saturating_sub(2) {
        for x in 2..w - 2 {
            let i = y * w + x;
            let r = s.strength[i];
            if r < weak {
                continue;
            }
            let Some(n) = normal_at(i) else { continue };
            s.normal[i] = n;
            // The 8-neighbour nearest the normal (cos 67.5° = 0.383).
            let step = |c: f32| {
                if c > 0.383 {
                    1isize
                } else if c < -0.383 {
                    -1
                } else {
                    0
                }
            };
            let (dx, dy) = (step(n[0]), step(n[1]));
            let j1 = (i as isize + dy * w as isize + dx) as usize;
            let j0 = (i as isize - dy * w as isize - dx) as usize;
            let (r1, r0) = (s.strength[j1], s.strength[j0]);
            if r < r1 || r < r0 {
                continue;
            }
            // Sub-pixel crest along the rounded normal step.
            let den = r0 - 2.0 * r + r1;
            let t = if den < 0.0 { (0.5 * (r0 - r1) / den).clamp(-0.5, 0.5) } else { 0.0 };
            let p = [x as f32 + t * dx as f32, y as f32 + t * dy as f32];
            let c = bilinear(sm, w, h, p[0], p[1]);
            let l = bilinear(sm, w, h, p[0] + flank * n[0], p[1] + flank * n[1]);
            let rr = bilinear(sm, w, h, p[0] - flank * n[0], p[1] - flank * n[1]);
            let contrast = c - l.max(rr);
            if contrast <= 0.0 {
                continue;
            }
            s.index[i] = s.points.len() as u32;
            s.points.push(LevelPoint { x, y, p, n, r, contrast });
        }
    }
    s.smooth = smooth;
    let t_nms = tl.elapsed().as_secs_f64() * 1e3;
    // Link, strongest points first (only strong points start a chain).
    s.order.clear();
    let pts = &s.points;
    s.order.extend((0..pts.len() as u32).filter(|&i| pts[i as usize].r >= strong));
    s.order.sort_unstable_by(|&a, &b| pts[b as usize].r.total_cmp(&pts[a as usize].r));
    s.used.clear();
    s.used.resize(pts.len(), false);
    let scale = level_scale_px(k) * f64::from(sigma);
    let to_frame = |p: [f32; 2]| {
        let f = (1u32 << k) as f64;
        Point2::new((f64::from(p[0]) + 0.5) * f - 0.5, (f64::from(p[1]) + 0.5) * f - 0.5)
    };
    let cos_max = 35f32.to_radians().cos();
    let mut forward = Vec::new();
    let mut backward = Vec::new();
    for oi in 0..s.order.len() {
        let start = s.order[oi] as usize;
        if s.used[start] || pts[start].r < strong {
            continue;
        }
        s.used[start] = true;
        forward.clear();
        backward.clear();
        for (dir_sign, list) in [(1.0f32, &mut forward), (-1.0f32, &mut backward)] {
            let mut cur = start;
            let mut t = [-pts[start].n[1] * dir_sign, pts[start].n[0] * dir_sign];
            loop {
                let p = &pts[cur];
                let mut best: Option<(usize, f32)> = None;
                for step in [1.0f32, 2.0] {
                    for turn in [0.0f32, 0.785, -0.785] {
                        let (sn, cs) = turn.sin_cos();
                        let d = [t[0] * cs - t[1] * sn, t[0] * sn + t[1] * cs];
                        let qx = p.x as isize + (step * d[0]).round() as isize;
                        let qy = p.y as isize + (step * d[1]).round() as isize;
                        if qx < 0 || qy < 0 || qx >= w as isize || qy >= h as isize {
                            continue;
                        }
                        let j = s.index[qy as usize * w + qx as usize];
                        if j == u32::MAX || s.used[j as usize] {
                            continue;
                        }
                        let q = &pts[j as usize];
                        let align = q.n[0] * p.n[0] + q.n[1] * p.n[1];
                        if align.abs() < cos_max {
                            continue;
                        }
                        if best.is_none_or(|b| q.r > b.1) {
                            best = Some((j as usize, q.r));
                        }
                    }
                    if best.is_some() {
                        break;
                    }
                }
                let Some((j, _)) = best else { break };
                s.used[j] = true;
                let q = &pts[j];
                let nt = [-q.n[1], q.n[0]];
                t = if nt[0] * t[0] + nt[1] * t[1] >= 0.0 { nt } else { [-nt[0], -nt[1]] };
                list.push(j);
                cur = j;
            }
        }
        let ids: Vec<usize> =
            backward.iter().rev().copied().chain(std::iter::once(start)).chain(forward.iter().copied()).collect();
        let points: Vec<RidgePoint> = ids
            .iter()
            .map(|&j| {
                let q = &pts[j];
                RidgePoint {
                    point: to_frame(q.p),
                    normal: Point2::new(f64::from(q.n[0]), f64::from(q.n[1])),
                    strength: q.r / nu,
                    contrast: q.contrast,
                }
            })
            .collect();
        let length_px: f64 = points.windows(2).map(|w| w[1].point.sub(w[0].point).norm()).sum();
        if length_px < (f64::from(cfg.min_length_widths) * scale).min(min_length_px) || points.len() < 3 {
            continue;
        }
        let median = |f: &dyn Fn(&RidgePoint) -> f32| {
            let mut v: Vec<f32> = points.iter().map(f).collect();
            let m = v.len() / 2;
            f64::from(*v.select_nth_unstable_by(m, f32::total_cmp).1)
        };
        let strength = median(&|p| p.strength);
        let contrast = median(&|p| p.contrast);
        let response = strength * f64::from(nu);
        out.push(RidgeChain { points, level: k, scale_px: scale, length_px, strength, contrast, response });
    }
    if tracing::enabled!(tracing::Level::TRACE) {
        tracing::trace!(
            "RIDGETIME level {k} passes {passes}: hessian+nms {t_nms:.2} ms, link {:.2} ms, {} points",
            tl.elapsed().as_secs_f64() * 1e3 - t_nms,
            s.points.len()
        );
    }
    nu
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `w × h` frame: plate at 100, plus `f(x, y)`, plus seeded noise of σ `noise`.
    fn frame(w: usize, h: usize, noise: f64, f: impl Fn(f64, f64) -> f64) -> Frame<u8> {
        let mut state = 0x1234_5678u64;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let n: f64 = (0..4).map(|_| rnd() - 0.5).sum::<f64>() * 1.732 * noise;
                (100.0 + f(x, y) + n).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        Frame::from_vec(w, h, data).unwrap()
    }

    fn bar(d: f64, half: f64, soft: f64) -> f64 {
        1.0 / (1.0 + ((d.abs() - half) / soft).exp())
    }

    #[test]
    fn a_bead_is_found_along_its_axis_at_its_width() {
        // Beads 4 px wide up to 70 % of the view, across its middle.
        for (half, noise) in [(2.0, 2.0), (6.0, 4.0), (20.0, 4.0), (60.0, 3.0), (90.0, 3.0)] {
            let axis = |x: f64, y: f64| (y - 128.0 - 0.05 * (x - 160.0)) / 1.00125;
            let f = frame(320, 256, noise, |x, y| 30.0 * bar(axis(x, y), half, 1.5 + 0.05 * half));
            let chains = ridge_chains(&f, &RidgeConfig::default(), &mut RidgeScratch::default());
            let c = chains.first().unwrap_or_else(|| panic!("half width {half}: nothing"));
            let off = c.points.iter().map(|p| axis(p.point.x, p.point.y).abs()).fold(0.0, f64::max);
            // Coarse levels place a wide bead to a fraction of its width; the
            // tracker measures it across.
            assert!(off < 1.5 + 0.3 * half, "half width {half}: {off} px off the axis");
            assert!(c.length_px > 150.0, "half width {half}: {} px long", c.length_px);
            assert!(c.scale_px > 0.5 * half && c.scale_px < 8.0 * half, "half width {half}: scale {}", c.scale_px);
        }
    }

    #[test]
    fn a_plate_edge_a_lamp_border_and_spatter_are_not_beads() {
        // The table below y = 150 (dark), a lamp darkening x < 60, spatter dots.
        let f = frame(320, 256, 2.0, |x, y| {
            let mut v = if y > 150.0 { -60.0 } else { 0.0 };
            if x < 60.0 {
                v -= 40.0;
            }
            for (cx, cy) in [(200.0, 60.0), (250.0, 100.0), (120.0, 40.0)] {
                let d2: f64 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
                v += 40.0 * (-d2 / 8.0).exp();
            }
            v
        });
        let chains = ridge_chains(&f, &RidgeConfig::default(), &mut RidgeScratch::default());
        let long: Vec<_> = chains.iter().filter(|c| c.length_px > 30.0).collect();
        assert!(
            long.is_empty(),
            "{:?}",
            long.iter().map(|c| (c.level, c.length_px, c.points[0].point)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_faint_bead_beside_a_plate_edge_is_found() {
        // 8 grey levels of crown in noise of 3, 15 px from a dark table.
        let f = frame(320, 256, 3.0, |_, y| if y > 140.0 { -50.0 } else { 8.0 * bar(y - 120.0, 4.0, 1.0) });
        let chains = ridge_chains(&f, &RidgeConfig::default(), &mut RidgeScratch::default());
        let c = chains.first().expect("found");
        assert!(c.points.iter().all(|p| (p.point.y - 120.0).abs() < 2.0), "{:?}", c.points[0]);
        assert!(c.length_px > 200.0);
    }

    #[test]
    fn tiny_flat_and_black_frames_give_nothing() {
        let mut s = RidgeScratch::default();
        assert!(ridge_chains(&Frame::filled(4, 4, 0u8), &RidgeConfig::default(), &mut s).is_empty());
        assert!(ridge_chains(&Frame::filled(320, 256, 0u8), &RidgeConfig::default(), &mut s).is_empty());
        assert!(ridge_chains(&Frame::filled(320, 256, 255u8), &RidgeConfig::default(), &mut s).is_empty());
    }
}
#[cfg(test)]
mod debug_tests {
    use super::*;
    #[test]
    fn debug_print() {
        for half in [2.0f64, 6.0, 20.0, 60.0, 90.0] {
            let data: Vec<u8> = (0..320 * 256)
                .map(|i| {
                    let (x, y) = ((i % 320) as f64, (i / 320) as f64);
                    let d = (y - 128.0 - 0.05 * (x - 160.0)) / 1.00125;
                    (100.0 + 30.0 / (1.0 + ((d.abs() - half) / (1.5 + 0.05 * half)).exp())) as u8
                })
                .collect();
            let f = Frame::from_vec(320, 256, data).unwrap();
            let chains = ridge_chains(&f, &RidgeConfig::default(), &mut RidgeScratch::default());
            for c in chains.iter().take(6) {
                tracing::trace!(
                    "half {half}: level {} scale {} len {:.0} strength {:.1} response {:.2} contrast {:.1} at {:?}",
                    c.level,
                    c.scale_px,
                    c.length_px,
                    c.strength,
                    c.response,
                    c.contrast,
                    c.points[c.points.len() / 2].point
                );
            }
        }
    }
}
