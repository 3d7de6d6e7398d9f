//! Grey-level profiles across the bead, and what they show: a ridge (a bead),
//! a single step (a plate edge, a shadow border) or nothing (issue #5, beyond
//! thesis section 4.2.2, which takes any Otsu region as the bead).
//!
//! A bead seen across its axis is a ridge: brighter than the plate on *both*
//! sides. A plate edge is a step: one level on one side, another level on the
//! other. The ridge response at a point is `min(c - l, c - r)`, where `c` is
//! the mean over a bead width and `l`, `r` the means of the flanks just
//! beside it; a step scores zero on one side, so it never reads as a bead.

use beadtrack_core::{Frame, Point2};

/// What a profile shows at one place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FeatureKind {
    /// Brighter than both flanks: a bead.
    Ridge,
    /// One level on one side, another on the other: a plate edge or shadow border.
    Step,
}

/// One feature of a profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileFeature {
    /// Ridge or step.
    pub kind: FeatureKind,
    /// Position along the profile (samples from its first sample): a ridge's
    /// middle between its half-height crossings, or a step's steepest point.
    pub position: f64,
    /// A ridge's width between its half-height crossings (samples); 0 for a step.
    pub width: f64,
    /// A ridge's response `min(c - l, c - r)`, or a step's height `|l - r|` (grey levels).
    pub contrast: f64,
    /// A ridge's crest over the mean of its flanks, `c - (l + r) / 2`,
    /// which a background ramp across it leaves unchanged (where
    /// `contrast` loses the ramp's rise over a flank); a step's height.
    pub height: f64,
    /// Level at the top of a ridge, or on the bright side of a step.
    pub top: f64,
    /// Mean level of the flanks of a ridge, or of the dark side of a step.
    pub base: f64,
}

/// Samples `img` along the line `origin + k · step · dir`, `k = -n ..= n`,
/// with bilinear interpolation; samples outside the image are NaN.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub fn sample_line(img: &Frame<u8>, origin: Point2, dir: Point2, n: usize, step: f64, out: &mut Vec<f32>) {
    out.clear();
    let (w, h) = (img.width(), img.height());
    if w == 0 || h == 0 {
        out.resize(2 * n + 1, f32::NAN);
        return;
    }
    let px = img.as_slice();
    let (n, xmax, ymax) = (n as i64, (w - 1) as f64, (h - 1) as f64);
    let at = |k: i64| origin.add(dir.scale(k as f64 * step));
    let within = |p: Point2| p.x >= 0.0 && p.y >= 0.0 && p.x < xmax && p.y < ymax;
    // Each coordinate is monotone in k (so is every rounded step of `at`),
    // so the samples strictly inside form one run, `first..=last`: there
    // the 2×2 neighbourhood needs no check or clamp. The samples before and
    // after it (on the border or outside) take the checked path. Same
    // arithmetic on both paths, so the same bits.
    let first = (-n..=n).find(|&k| within(at(k)));
    let last = first.and_then(|f| (f..=n).rev().find(|&k| within(at(k))));
    let (first, last) = match (first, last) {
        (Some(f), Some(l)) => (f, l),
        _ => (n + 1, n),
    };
    out.reserve(2 * n as usize + 1);
    let checked = |k: i64| -> f32 {
        let p = at(k);
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x <= xmax && p.y <= ymax) {
            return f32::NAN;
        }
        let (x0, y0) = (p.x.floor() as usize, p.y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = ((p.x - x0 as f64) as f32, (p.y - y0 as f64) as f32);
        let at = |x: usize, y: usize| f32::from(px[y * w + x]);
        let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
        let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
        top + fy * (bottom - top)
    };
    for k in -n..first.min(n + 1) {
        out.push(checked(k));
    }
    // Plain loops: a closure over this run was not inlined into the AVX2 version.
    for k in first..last + 1 {
        let p = origin.add(dir.scale(k as f64 * step));
        let (x0, y0) = (p.x as usize, p.y as usize);
        let (fx, fy) = ((p.x - x0 as f64) as f32, (p.y - y0 as f64) as f32);
        let i = y0 * w + x0;
        let (a, b) = (f32::from(px[i]), f32::from(px[i + 1]));
        let (c, d) = (f32::from(px[i + w]), f32::from(px[i + w + 1]));
        let top = a + fx * (b - a);
        let bottom = c + fx * (d - c);
        out.push(top + fy * (bottom - top));
    }
    for k in (last + 1).max(first.min(n + 1))..n + 1 {
        out.push(checked(k));
    }
}

/// Reusable memory for [`features`].
#[derive(Debug, Default, Clone)]
pub struct ProfileScratch {
    prefix: Vec<f64>,
    nans: Vec<u32>,
    response: Vec<f64>,
    /// Per position, the difference of the levels either side (NaN where undefined).
    steps: Vec<f64>,
}

/// The ridges and the strongest step of `profile`, for a bead about
/// `width` samples wide. A ridge must score at least `min_contrast`; a step
/// is reported when its height is at least `min_contrast` and no ridge
/// explains it. NaN samples (outside the image) are never part of a feature.
pub fn features(profile: &[f32], width: f64, min_contrast: f64, scratch: &mut ProfileScratch) -> Vec<ProfileFeature> {
    let mut out = Vec::new();
    features_into(profile, width, min_contrast, scratch, &mut out);
    out
}

/// [`features`] into `out` (cleared first), so that a frame loop reuses it.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub fn features_into(
    profile: &[f32],
    width: f64,
    min_contrast: f64,
    scratch: &mut ProfileScratch,
    out: &mut Vec<ProfileFeature>,
) {
    out.clear();
    let n = profile.len();
    let half = (0.5 * width).round().max(1.0) as usize;
    let flank = half.max(3);
    if n < 2 * (half + flank) + 1 || !min_contrast.is_finite() {
        return;
    }
    // Prefix sums, and of NaNs: a window that holds a NaN has a NaN mean.
    let ProfileScratch { prefix, nans, response, steps } = scratch;
    // Filled in place, not pushed: a push per sample checked capacity twice.
    prefix.clear();
    prefix.resize(n + 1, 0.0);
    nans.clear();
    nans.resize(n + 1, 0);
    let (mut sum, mut bad) = (0.0f64, 0u32);
    for ((&v, p), k) in profile.iter().zip(&mut prefix[1..]).zip(&mut nans[1..]) {
        if v.is_finite() {
            sum += f64::from(v);
        } else {
            bad += 1;
        }
        (*p, *k) = (sum, bad);
    }
    let mean = |a: usize, b: usize| if nans[b] > nans[a] { f64::NAN } else { (prefix[b] - prefix[a]) / (b - a) as f64 };
    response.clear();
    response.resize(n, f64::NAN);
    steps.clear();
    steps.resize(n, f64::NAN);
    let (lo, hi) = (half + flank, n - half - flank);
    if bad == 0 {
        // No NaN: the same means as `mean`, as differences of shifted
        // prefix slices of one length, which the compiler vectorises
        // (a third of the tracker step went here, per sample, with checks).
        let m = hi - lo;
        let (wc, wf, ws) = ((2 * half + 1) as f64, flank as f64, (half + flank) as f64);
        let at = |k: usize| &prefix[k..k + m];
        let (p_lf, p_l, p_i, p_i1, p_r, p_rf) =
            (at(0), at(flank), at(lo), at(lo + 1), at(lo + half + 1), at(2 * lo + 1));
        let (p_lf, p_l, p_i, p_i1, p_r, p_rf) = (&p_lf[..m], &p_l[..m], &p_i[..m], &p_i1[..m], &p_r[..m], &p_rf[..m]);
        let (resp, step) = (&mut response[lo..hi][..m], &mut steps[lo..hi][..m]);
        for j in 0..m {
            let c = (p_r[j] - p_l[j]) / wc;
            let l = (p_l[j] - p_lf[j]) / wf;
            let r = (p_rf[j] - p_r[j]) / wf;
            let ok = c.is_finite() && l.is_finite() && r.is_finite();
            // The two sides of i: i - half - flank .. i and i + 1 ..= i + half + flank.
            let sl = (p_i[j] - p_lf[j]) / ws;
            let sr = (p_rf[j] - p_i1[j]) / ws;
            resp[j] = if ok { (c - l).min(c - r) } else { f64::NAN };
            step[j] = if ok { (sl - sr).abs() } else { f64::NAN };
        }
    } else {
        for i in lo..hi {
            let c = mean(i - half, i + half + 1);
            let l = mean(i - half - flank, i - half);
            let r = mean(i + half + 1, i + half + 1 + flank);
            if !(c.is_finite() && l.is_finite() && r.is_finite()) {
                continue;
            }
            response[i] = (c - l).min(c - r);
            steps[i] = (mean(i - half - flank, i) - mean(i + 1, i + half + flank + 1)).abs();
        }
    }
    // The strongest step: the first largest difference of the two sides.
    // A plain index loop: iterator adapters (`skip`) were not inlined into
    // this AVX2 version and cost a call per position.
    let (mut best_step, mut best_step_at) = (0.0f64, None);
    for (j, &d) in steps[lo..hi].iter().enumerate() {
        if d > best_step {
            best_step = d;
            best_step_at = Some(lo + j);
        }
    }
    let best_step_at = best_step_at.map(|i| (i, mean(i - half - flank, i), mean(i + 1, i + half + flank + 1)));
    // Ridges: local maxima of the response, one per bead width.
    let mut i = 0;
    while i < n {
        let r = response[i];
        if r.is_nan() || r < min_contrast {
            i += 1;
            continue;
        }
        let lo = i.saturating_sub(half + 1);
        let hi = (i + half + 2).min(n);
        if response[lo..hi].iter().any(|&o| o > r) {
            i += 1;
            continue;
        }
        let top = profile[i.saturating_sub(half)..(i + half + 1).min(n)].iter().fold(f32::MIN, |a, &b| a.max(b));
        let base_l = mean(i - half - flank, i - half);
        let base_r = mean(i + half + 1, i + half + 1 + flank);
        // Half-height crossings on each side, with linear interpolation.
        // Known fault: where the window's middle stands under half height (a
        // crest narrower than the window, off its middle) they fall on the
        // wrong sides, and the width is zero, below zero or huge. Dropping
        // such ridges changed about one random plate in twenty either way:
        // -6 over 4800 plates in all (README, "Random plates"), and five
        // plates with regression tests broke; seeking the crossings from
        // the crest did no better. Not fixed yet.
        let cross = |base: f64, dir: i64| -> Option<f64> {
            let level = 0.5 * (f64::from(top) + base);
            let mut k = i as i64;
            loop {
                let next = k + dir;
                if next < 0 || next >= n as i64 || (next - i as i64).unsigned_abs() as usize > half + flank {
                    return None;
                }
                let (a, b) = (f64::from(profile[k as usize]), f64::from(profile[next as usize]));
                if !b.is_finite() {
                    return None;
                }
                if b < level {
                    let f = if a > b { (a - level) / (a - b) } else { 0.0 };
                    return Some(k as f64 + dir as f64 * f);
                }
                k = next;
            }
        };
        if let (Some(a), Some(b)) = (cross(base_l, -1), cross(base_r, 1)) {
            out.push(ProfileFeature {
                kind: FeatureKind::Ridge,
                position: 0.5 * (a + b),
                width: b - a,
                contrast: r,
                height: r + 0.5 * (base_l - base_r).abs(),
                top: f64::from(top),
                base: 0.5 * (base_l + base_r),
            });
        }
        i = hi;
    }
    if let Some((at, sl, sr)) = best_step_at
        && best_step >= min_contrast
    {
        // A ridge has two sides of different level only near its flanks; a
        // step is one that no ridge sits on.
        let explained = out.iter().any(|f| (f.position - at as f64).abs() <= f.width + flank as f64);
        if !explained {
            out.push(ProfileFeature {
                kind: FeatureKind::Step,
                position: at as f64 + 0.5,
                width: 0.0,
                contrast: best_step,
                height: best_step,
                top: sl.max(sr),
                base: sl.min(sr),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(f: impl Fn(f64) -> f64) -> Vec<f32> {
        (0..121).map(|i| f(i as f64) as f32).collect()
    }

    #[test]
    fn a_ridge_is_a_bead_with_its_middle_and_width() {
        // Plate at 80, a bead 20 samples wide at 200, centred at 63.5, soft edges.
        let p = profile(|x| 80.0 + 120.0 / (1.0 + ((x - 63.5).abs() - 10.0).exp()));
        let f = features(&p, 20.0, 20.0, &mut ProfileScratch::default());
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(f[0].kind, FeatureKind::Ridge);
        assert!((f[0].position - 63.5).abs() < 0.2, "{f:?}");
        assert!((f[0].width - 20.0).abs() < 0.6, "{f:?}");
        assert!(f[0].contrast > 100.0);
    }

    #[test]
    fn a_plate_edge_is_a_step_not_a_bead() {
        // Plate at 150 up to sample 70, off-plate at 20 beyond: no ridge, whatever width is assumed.
        let p = profile(|x| if x < 70.0 { 150.0 } else { 20.0 });
        for width in [6.0, 20.0, 40.0] {
            let f = features(&p, width, 20.0, &mut ProfileScratch::default());
            assert_eq!(f.len(), 1, "width {width}: {f:?}");
            assert_eq!(f[0].kind, FeatureKind::Step);
            assert!((f[0].position - 70.0).abs() <= 1.0, "{f:?}");
            assert!((f[0].contrast - 130.0).abs() < 1.0);
        }
        // And a step up (a bright zone beyond the edge) is a step too.
        let p = profile(|x| if x < 50.0 { 60.0 } else { 220.0 });
        let f = features(&p, 20.0, 20.0, &mut ProfileScratch::default());
        assert!(f.iter().all(|f| f.kind == FeatureKind::Step) && f.len() == 1, "{f:?}");
    }

    #[test]
    fn a_bead_beside_a_plate_edge_is_found_and_the_edge_is_not() {
        // A bead at 40 (width 16), the plate ends at 90.
        let p = profile(|x| {
            if x >= 90.0 {
                10.0
            } else if (x - 40.0).abs() <= 8.0 {
                210.0
            } else {
                120.0
            }
        });
        let f = features(&p, 16.0, 20.0, &mut ProfileScratch::default());
        let ridges: Vec<_> = f.iter().filter(|f| f.kind == FeatureKind::Ridge).collect();
        assert_eq!(ridges.len(), 1, "{f:?}");
        assert!((ridges[0].position - 40.0).abs() < 0.6, "{f:?}");
        assert!(f.iter().any(|f| f.kind == FeatureKind::Step && (f.position - 90.0).abs() <= 1.0), "{f:?}");
    }

    #[test]
    fn a_dark_groove_a_flat_plate_and_nan_give_no_bead() {
        let groove = profile(|x| if (x - 60.0).abs() <= 8.0 { 40.0 } else { 120.0 });
        assert!(
            features(&groove, 16.0, 20.0, &mut ProfileScratch::default()).iter().all(|f| f.kind != FeatureKind::Ridge)
        );
        let flat = profile(|_| 120.0);
        assert!(features(&flat, 16.0, 20.0, &mut ProfileScratch::default()).is_empty());
        let nan = profile(|_| f64::NAN);
        assert!(features(&nan, 16.0, 20.0, &mut ProfileScratch::default()).is_empty());
        // A ridge beyond NaNs (outside the image) is still found.
        let part = profile(|x| {
            if x < 20.0 {
                f64::NAN
            } else if (x - 70.0).abs() <= 8.0 {
                200.0
            } else {
                100.0
            }
        });
        let f = features(&part, 16.0, 20.0, &mut ProfileScratch::default());
        assert!(f.len() == 1 && (f[0].position - 70.0).abs() < 0.6, "{f:?}");
        // Too short a profile for the width asked.
        assert!(features(&[1.0, 2.0], 16.0, 20.0, &mut ProfileScratch::default()).is_empty());
    }

    #[test]
    fn two_beads_give_two_ridges() {
        let p = profile(|x| if (x - 30.0).abs() <= 6.0 || (x - 85.0).abs() <= 6.0 { 200.0 } else { 90.0 });
        let f = features(&p, 12.0, 20.0, &mut ProfileScratch::default());
        let pos: Vec<f64> = f.iter().filter(|f| f.kind == FeatureKind::Ridge).map(|f| f.position).collect();
        assert_eq!(pos.len(), 2, "{f:?}");
        assert!((pos[0] - 30.0).abs() < 0.6 && (pos[1] - 85.0).abs() < 0.6, "{pos:?}");
    }

    /// Same bits, NaN equal to NaN.
    fn same<T: Into<f64> + Copy>(a: &[T], b: &[T]) -> bool {
        a.len() == b.len()
            && a.iter().zip(b).all(|(&x, &y)| {
                let (x, y) = (x.into(), y.into());
                x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan())
            })
    }

    /// Bilinear sampling one sample at a time, with every check.
    fn sample_reference(img: &Frame<u8>, origin: Point2, dir: Point2, n: usize, step: f64) -> Vec<f32> {
        let (w, h) = (img.width(), img.height());
        let at = |x: usize, y: usize| f32::from(img.as_slice()[y * w + x]);
        (-(n as i64)..=n as i64)
            .map(|k| {
                let p = origin.add(dir.scale(k as f64 * step));
                if !(p.x >= 0.0 && p.y >= 0.0 && p.x <= (w - 1) as f64 && p.y <= (h - 1) as f64) {
                    return f32::NAN;
                }
                let (x0, y0) = (p.x.floor() as usize, p.y.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = ((p.x - x0 as f64) as f32, (p.y - y0 as f64) as f32);
                let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
                let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
                top + fy * (bottom - top)
            })
            .collect()
    }

    /// The ridge response and the step height at each position, one window
    /// mean at a time (NaN where a window holds a NaN).
    fn response_reference(profile: &[f32], width: f64) -> (Vec<f64>, Vec<f64>) {
        let n = profile.len();
        let half = (0.5 * width).round().max(1.0) as usize;
        let flank = half.max(3);
        let mean = |a: usize, b: usize| {
            let w = &profile[a..b];
            if w.iter().any(|v| !v.is_finite()) {
                return f64::NAN;
            }
            // Summed as the prefix sums are (NaNs skipped), so the bits agree.
            let sum =
                |end: usize| profile[..end].iter().filter(|v| v.is_finite()).fold(0.0f64, |s, &v| s + f64::from(v));
            (sum(b) - sum(a)) / (b - a) as f64
        };
        let (mut resp, mut steps) = (vec![f64::NAN; n], vec![f64::NAN; n]);
        for i in half + flank..n - half - flank {
            let (c, l, r) = (
                mean(i - half, i + half + 1),
                mean(i - half - flank, i - half),
                mean(i + half + 1, i + half + 1 + flank),
            );
            if c.is_finite() && l.is_finite() && r.is_finite() {
                resp[i] = (c - l).min(c - r);
                steps[i] = (mean(i - half - flank, i) - mean(i + 1, i + half + flank + 1)).abs();
            }
        }
        (resp, steps)
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]

        #[test]
        fn sampling_takes_the_same_bits_inside_and_across_the_border(
            (w, h) in (1usize..24, 1usize..24),
            seed in 0u32..1000,
            (ox, oy) in (-6.0f64..30.0, -6.0f64..30.0),
            angle in 0.0f64..std::f64::consts::TAU,
            n in 0usize..30,
            step in 0.1f64..3.0,
        ) {
            let data = (0..w * h).map(|i| (((i as u32).wrapping_mul(2654435761) ^ seed) >> 24) as u8).collect();
            let img = Frame::from_vec(w, h, data).unwrap();
            let (origin, dir) = (Point2::new(ox, oy), Point2::new(angle.cos(), angle.sin()));
            let mut out = Vec::new();
            sample_line(&img, origin, dir, n, step, &mut out);
            proptest::prop_assert!(same(&out, &sample_reference(&img, origin, dir, n, step)));
        }

        #[test]
        fn the_response_is_the_window_means_with_or_without_nans(
            values in proptest::collection::vec(0.0f32..255.0, 8..160),
            nan_at in proptest::collection::vec(0usize..160, 0..3),
            width in 1.0f64..30.0,
        ) {
            let mut profile = values;
            let n = profile.len();
            for k in nan_at {
                profile[k % n] = f32::NAN;
            }
            let mut scratch = ProfileScratch::default();
            let _ = features(&profile, width, 5.0, &mut scratch);
            let half = (0.5 * width).round().max(1.0) as usize;
            if n > 2 * (half + half.max(3)) {
                let (resp, steps) = response_reference(&profile, width);
                proptest::prop_assert!(same(&scratch.response, &resp));
                proptest::prop_assert!(same(&scratch.steps, &steps));
            }
        }
    }

    #[test]
    fn sampling_interpolates_and_marks_outside_as_nan() {
        let img = Frame::from_vec(4, 1, vec![0u8, 10, 20, 30]).unwrap();
        let mut out = Vec::new();
        sample_line(&img, Point2::new(1.5, 0.0), Point2::new(1.0, 0.0), 2, 1.0, &mut out);
        assert_eq!(out.len(), 5);
        assert!(out[0].is_nan());
        assert_eq!(&out[1..4], &[5.0, 15.0, 25.0]);
        assert!(out[4].is_nan());
    }
}
