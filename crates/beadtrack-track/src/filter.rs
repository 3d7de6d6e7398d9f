//! The bead's state carried from frame to frame (issue #5): a Kalman filter
//! on the bead's lateral position, heading and curvature, in workobject mm.
//!
//! The thesis decides on each frame alone (section 4.2.3); the seam-tracking
//! literature it cites (Xiangdong et al.) filters over time. Here the bead
//! near the camera is a circular arc (a line when the curvature is 0) given
//! by a reference point and heading, plus the state `[d, φ, κ]`: lateral
//! shift (mm, to the left of travel), heading change (rad) and curvature
//! (1/mm, positive turning left). After every update `d` and `φ` are folded
//! into the reference, so the state is always small and the model linear.
//! Between frames the reference slides along the arc to the camera's foot
//! point; the curvature follows a random walk in arc length (white noise on
//! its rate), so the prediction's uncertainty grows with the distance moved.
//!
//! A frame's measurement is a robust fit of the same arc to the frame's
//! centreline samples ([`fit_arc`]), with its covariance.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Noise levels of the filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Spectral density of the curvature's rate of change, as a standard
    /// deviation of curvature (1/mm) gained per √mm of travel.
    pub curvature_noise: f64,
    /// Lateral uncertainty added per frame (mm): robot pose error.
    pub pose_noise_mm: f64,
    /// Standard deviation of one centreline sample about the bead's axis (mm), at least.
    pub sample_sigma_mm: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig { curvature_noise: 0.01, pose_noise_mm: 0.05, sample_sigma_mm: 0.1 }
    }
}

/// An arc: start point, heading and curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arc {
    /// Start (workobject mm).
    pub origin_mm: [f64; 2],
    /// Heading at the start (rad, from +x towards +y).
    pub heading_rad: f64,
    /// Curvature (1/mm), positive turning towards +heading.
    pub curvature_per_mm: f64,
}

impl Arc {
    fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.heading_rad.sin_cos();
        ([c, s], [-s, c])
    }

    /// The point `s` mm along the arc (negative: behind the start).
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        let (t, n) = self.axes();
        let k = self.curvature_per_mm;
        let (a, l) =
            if (k * s).abs() < 1e-9 { (s, 0.5 * k * s * s) } else { ((k * s).sin() / k, (1.0 - (k * s).cos()) / k) };
        [self.origin_mm[0] + a * t[0] + l * n[0], self.origin_mm[1] + a * t[1] + l * n[1]]
    }

    /// The heading `s` mm along the arc (rad).
    pub fn heading_at(&self, s: f64) -> f64 {
        self.heading_rad + self.curvature_per_mm * s
    }

    /// The unit left normal `s` mm along the arc.
    pub fn normal_at(&self, s: f64) -> [f64; 2] {
        let (sn, c) = self.heading_at(s).sin_cos();
        [-sn, c]
    }

    /// This arc with its start moved `d` mm to the left, turned by `phi`
    /// rad, and with curvature `kappa`.
    pub fn shifted(&self, d: f64, phi: f64, kappa: f64) -> Arc {
        let n = self.normal_at(0.0);
        Arc {
            origin_mm: [self.origin_mm[0] + d * n[0], self.origin_mm[1] + d * n[1]],
            heading_rad: self.heading_rad + phi,
            curvature_per_mm: kappa,
        }
    }

    /// Arc length to the point of the arc nearest `p`, and the signed
    /// distance of `p` from the arc (positive to the left).
    pub fn locate(&self, p: [f64; 2]) -> (f64, f64) {
        Located::new(*self).locate(p)
    }
}

/// An arc with its axes worked out once, for locating many points.
#[derive(Debug, Clone, Copy)]
struct Located {
    arc: Arc,
    t: [f64; 2],
    n: [f64; 2],
}

impl Located {
    fn new(arc: Arc) -> Located {
        let (t, n) = arc.axes();
        Located { arc, t, n }
    }

    /// [`Arc::locate`].
    fn locate(&self, p: [f64; 2]) -> (f64, f64) {
        let (t, n) = (self.t, self.n);
        let q = [p[0] - self.arc.origin_mm[0], p[1] - self.arc.origin_mm[1]];
        let (u, v) = (q[0] * t[0] + q[1] * t[1], q[0] * n[0] + q[1] * n[1]);
        let k = self.arc.curvature_per_mm;
        if k.abs() < 1e-9 {
            return (u, v);
        }
        // Centre of the circle at (0, 1/k) in (u, v).
        let r = 1.0 / k;
        let (cu, cv) = (u, v - r);
        let angle = cu.atan2(-cv * r.signum());
        let dist = cu.hypot(cv);
        (angle * r.abs(), (r.abs() - dist) * r.signum())
    }

    /// The signed distance of [`Located::locate`] alone, without its
    /// `atan2` (the residual of [`fit_arc`], evaluated 7 times per point
    /// and round). Same arithmetic, so the same bits.
    fn lateral(&self, p: [f64; 2]) -> f64 {
        let (t, n) = (self.t, self.n);
        let q = [p[0] - self.arc.origin_mm[0], p[1] - self.arc.origin_mm[1]];
        let (u, v) = (q[0] * t[0] + q[1] * t[1], q[0] * n[0] + q[1] * n[1]);
        let k = self.arc.curvature_per_mm;
        if k.abs() < 1e-9 {
            return v;
        }
        let r = 1.0 / k;
        (r.abs() - u.hypot(v - r)) * r.signum()
    }
}

/// The arc `reference` shifted by `d` mm to its left, turned by `phi` rad
/// and bent to `kappa` (`x = [d, phi, kappa]`), ready for residuals: the
/// signed lateral distance of a point from it. Made once per state, not per
/// point (the sines and cosines were a tenth of a tracker step).
fn shifted(reference: &Arc, x: &Vector3<f64>) -> Located {
    Located::new(reference.shifted(x[0], x[1], x[2]))
}

/// A robust fit of an arc to `points` about `reference`: the shift, turn
/// and curvature that make `reference` pass through the points, their
/// covariance, and which points were kept.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ArcFit {
    /// `[d, φ, κ]` relative to the reference.
    pub state: Vector3<f64>,
    /// Covariance of `state`.
    pub covariance: Matrix3<f64>,
    /// Per point: kept (true) or rejected as an outlier.
    pub inliers: Vec<bool>,
    /// Standard deviation of the kept points about the arc (mm).
    pub sigma_mm: f64,
}

/// Reusable memory of [`fit_arc_into`].
#[derive(Debug, Clone, Default)]
pub struct FitScratch {
    values: Vec<f64>,
    sorted: Vec<f64>,
}

/// The median (upper middle) of `v`, sorted in place; `v` is not empty.
pub(crate) fn median_in(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Fits the arc by Gauss-Newton on the exact distance to the arc. The first
/// round uses the points within `3 × 1.4826 × MAD` of the reference's median
/// residual; from the second round on, points farther than
/// `max(3 × 1.4826 × MAD, 3 × min_sigma)` from the current fit are left out.
/// When the points span less than `min_span_mm` along the arc, the
/// curvature is not fitted (it stays `prior_kappa`) and neither is the turn
/// below a third of that span. `None` with fewer than 3 points.
pub fn fit_arc(
    reference: &Arc,
    points: &[[f64; 2]],
    prior_kappa: f64,
    min_sigma: f64,
    min_span_mm: f64,
) -> Option<ArcFit> {
    let mut fit = ArcFit::default();
    fit_arc_into(reference, points, prior_kappa, min_sigma, min_span_mm, &mut FitScratch::default(), &mut fit)
        .then_some(fit)
}

/// [`fit_arc`] into `out`, reusing its memory and `scratch`: a tracker's
/// frame loop allocates nothing here. False (and `out` unspecified) where
/// [`fit_arc`] gives `None`.
pub fn fit_arc_into(
    reference: &Arc,
    points: &[[f64; 2]],
    prior_kappa: f64,
    min_sigma: f64,
    min_span_mm: f64,
    scratch: &mut FitScratch,
    out: &mut ArcFit,
) -> bool {
    if points.len() < 3 {
        return false;
    }
    let FitScratch { values, sorted } = scratch;
    let located = Located::new(*reference);
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &p| {
        let s = located.locate(p).0;
        (lo.min(s), hi.max(s))
    });
    let span = hi - lo;
    let free: usize = if span >= min_span_mm {
        3
    } else if span >= min_span_mm / 3.0 {
        2
    } else {
        1
    };
    let mut x = Vector3::new(0.0, 0.0, prior_kappa);
    // Start from the points that agree with the reference: an outlier at the
    // end of the span would otherwise bend the first step.
    let at_x = shifted(reference, &x);
    values.clear();
    values.extend(points.iter().map(|&p| at_x.lateral(p)));
    sorted.clear();
    sorted.extend_from_slice(values);
    let mid = median_in(sorted);
    sorted.clear();
    sorted.extend(values.iter().map(|r| (r - mid).abs()));
    let limit0 = 3.0 * (1.4826 * median_in(sorted)).max(min_sigma);
    let inliers = &mut out.inliers;
    inliers.clear();
    inliers.extend(values.iter().map(|r| (r - mid).abs() <= limit0));
    if inliers.iter().filter(|k| **k).count() < 3 {
        inliers.iter_mut().for_each(|k| *k = true);
    }
    let mut sigma = min_sigma;
    let mut jtj = Matrix3::identity();
    for round in 0..6 {
        // Gauss-Newton with a numerical Jacobian.
        let mut a = Matrix3::<f64>::zeros();
        let mut b = Vector3::<f64>::zeros();
        let mut kept = 0usize;
        let at_x = shifted(reference, &x);
        let steps = [(0usize, 1e-4), (1, 1e-5), (2, 1e-6)].map(|(c, h)| {
            let mut xp = x;
            xp[c] += h;
            let mut xm = x;
            xm[c] -= h;
            (c, h, shifted(reference, &xp), shifted(reference, &xm))
        });
        for (p, _) in points.iter().zip(inliers.iter()).filter(|(_, k)| **k) {
            let r = at_x.lateral(*p);
            let mut j = Vector3::zeros();
            for (c, h, plus, minus) in steps.iter().take(free) {
                j[*c] = (plus.lateral(*p) - minus.lateral(*p)) / (2.0 * h);
            }
            a += j * j.transpose();
            b += j * r;
            kept += 1;
        }
        if kept < free + 1 {
            return false;
        }
        for c in free..3 {
            a[(c, c)] = 1.0;
        }
        let Some(inv) = a.try_inverse() else { return false };
        // Gauss-Newton step: δ = -(JᵀJ)⁻¹ Jᵀ r.
        x -= inv * b;
        jtj = a;
        // Outliers: from the third round, by the median absolute residual.
        let at_x = shifted(reference, &x);
        values.clear();
        values.extend(points.iter().map(|&p| at_x.lateral(p).abs()));
        sorted.clear();
        sorted.extend(values.iter().zip(inliers.iter()).filter(|(_, k)| **k).map(|(r, _)| *r));
        let mad = median_in(sorted);
        sigma = (1.4826 * mad).max(min_sigma);
        if round >= 1 {
            let limit = 3.0 * sigma;
            for (k, r) in inliers.iter_mut().zip(values.iter()) {
                *k = *r <= limit;
            }
        }
        if !x.iter().all(|v| v.is_finite()) {
            return false;
        }
    }
    let Some(inv) = jtj.try_inverse() else { return false };
    let mut covariance = inv * (sigma * sigma);
    for c in free..3 {
        covariance[(c, c)] = 1e6;
    }
    out.state = x;
    out.covariance = covariance;
    out.sigma_mm = sigma;
    true
}

/// The filter.
#[derive(Debug, Clone, PartialEq)]
pub struct BeadFilter {
    cfg: FilterConfig,
    /// The current estimate of the bead (state folded in).
    pub arc: Arc,
    p: Matrix3<f64>,
}

/// Result of [`BeadFilter::update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// Measured minus predicted lateral position at the reference (mm).
    pub lateral_mm: f64,
    /// Its standard deviation (mm).
    pub sigma_mm: f64,
    /// Mahalanobis distance of the whole measurement (χ², 3 degrees of freedom).
    pub chi2: f64,
}

impl BeadFilter {
    /// A filter starting at `arc`, with lateral, heading and curvature
    /// standard deviations `sigma` (mm, rad, 1/mm).
    pub fn new(cfg: FilterConfig, arc: Arc, sigma: [f64; 3]) -> BeadFilter {
        BeadFilter {
            cfg,
            arc,
            p: Matrix3::from_diagonal(&Vector3::new(sigma[0].powi(2), sigma[1].powi(2), sigma[2].powi(2))),
        }
    }

    /// Moves the reference `ds` mm along the arc without new uncertainty:
    /// the same estimate, described from another point.
    pub fn reorigin(&mut self, ds: f64) {
        let origin = self.arc.point_at(ds);
        self.arc = Arc { origin_mm: origin, heading_rad: self.arc.heading_at(ds), ..self.arc };
        let f = Matrix3::new(1.0, ds, 0.5 * ds * ds, 0.0, 1.0, ds, 0.0, 0.0, 1.0);
        self.p = f * self.p * f.transpose();
    }

    /// Moves the reference `ds` mm along the arc (backwards when negative),
    /// growing the uncertainty with the distance and adding the pose noise.
    pub fn advance(&mut self, ds: f64) {
        if !ds.is_finite() {
            return;
        }
        self.reorigin(ds);
        let s = ds.abs();
        // Going backwards flips the signs of the lateral-heading and heading-curvature terms.
        let sign = ds.signum();
        let q = self.cfg.curvature_noise.powi(2)
            * Matrix3::new(
                s.powi(5) / 20.0,
                sign * s.powi(4) / 8.0,
                s.powi(3) / 6.0,
                sign * s.powi(4) / 8.0,
                s.powi(3) / 3.0,
                sign * s.powi(2) / 2.0,
                s.powi(3) / 6.0,
                sign * s.powi(2) / 2.0,
                s,
            );
        self.p += q;
        self.p[(0, 0)] += self.cfg.pose_noise_mm.powi(2);
    }

    /// Standard deviation of the predicted lateral position `s` mm along the arc (mm).
    pub fn lateral_sigma_at(&self, s: f64) -> f64 {
        let h = Vector3::new(1.0, s, 0.5 * s * s);
        (h.transpose() * self.p * h)[0].max(0.0).sqrt()
    }

    /// Curvature and its standard deviation.
    pub fn curvature(&self) -> (f64, f64) {
        (self.arc.curvature_per_mm, self.p[(2, 2)].sqrt())
    }

    /// How far a measurement is from the prediction.
    pub fn innovation(&self, fit: &ArcFit) -> Innovation {
        let mut z = fit.state;
        z[2] -= self.arc.curvature_per_mm;
        let s = self.p + fit.covariance;
        let chi2 = s.try_inverse().map(|inv| (z.transpose() * inv * z)[0]).unwrap_or(f64::INFINITY);
        Innovation { lateral_mm: z[0], sigma_mm: s[(0, 0)].max(0.0).sqrt(), chi2 }
    }

    /// Fuses a fit made about [`BeadFilter::arc`], then folds the shift and turn into the arc.
    pub fn update(&mut self, fit: &ArcFit) {
        let mut z = fit.state;
        z[2] -= self.arc.curvature_per_mm;
        let s = self.p + fit.covariance;
        let Some(s_inv) = s.try_inverse() else { return };
        let k = self.p * s_inv;
        let x = k * z;
        self.p = (Matrix3::identity() - k) * self.p;
        self.p = 0.5 * (self.p + self.p.transpose());
        if !x.iter().all(|v| v.is_finite()) {
            return;
        }
        self.arc = self.arc.shifted(x[0], x[1], self.arc.curvature_per_mm + x[2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(c: [f64; 2], r: f64, angle: f64) -> [f64; 2] {
        [c[0] + r * angle.cos(), c[1] + r * angle.sin()]
    }

    #[test]
    fn arcs_locate_their_own_points() {
        for k in [0.0, 0.05, -0.02] {
            let arc = Arc { origin_mm: [10.0, 5.0], heading_rad: 0.3, curvature_per_mm: k };
            for s in [-15.0, -1.0, 0.0, 4.0, 20.0] {
                let p = arc.point_at(s);
                let (s2, d) = arc.locate(p);
                assert!((s2 - s).abs() < 1e-9 && d.abs() < 1e-9, "k {k} s {s}: {s2} {d}");
                let n = arc.normal_at(s);
                let (_, d) = arc.locate([p[0] + 0.7 * n[0], p[1] + 0.7 * n[1]]);
                assert!((d - 0.7).abs() < 1e-9, "left is positive: {d}");
            }
        }
    }

    #[test]
    fn the_fit_finds_an_arc_through_scratched_samples() {
        // Radius 40 mm, counter-clockwise; the reference is 0.8 mm off and 5° wrong.
        let (c, r) = ([0.0, 40.0], 40.0);
        let mut pts: Vec<[f64; 2]> =
            (0..40).map(|i| circle(c, r, -std::f64::consts::FRAC_PI_2 + i as f64 * 0.015)).collect();
        // Five outliers 3 mm off (a scratch).
        for p in pts.iter_mut().step_by(8) {
            p[1] += 3.0;
        }
        let reference = Arc { origin_mm: [0.0, 0.8], heading_rad: 5f64.to_radians(), curvature_per_mm: 0.0 };
        let fit = fit_arc(&reference, &pts, 0.0, 0.05, 5.0).unwrap();
        assert_eq!(fit.inliers.iter().filter(|k| !**k).count(), 5, "{:?}", fit.inliers);
        assert!((fit.state[0] + 0.8).abs() < 0.02, "{:?}", fit.state);
        assert!((fit.state[1] + 5f64.to_radians()).abs() < 0.005, "{:?}", fit.state);
        assert!((fit.state[2] - 1.0 / r).abs() < 1e-3, "{:?}", fit.state);
    }

    #[test]
    fn the_filter_predicts_ahead_on_a_known_arc() {
        // A bead on a circle of radius 50 mm; the camera moves 6 mm per frame
        // and sees samples from 10 mm behind to 14 mm ahead, with 0.1 mm noise.
        let (c, r) = ([0.0, 50.0], 50.0);
        let at = |s: f64| circle(c, r, -std::f64::consts::FRAC_PI_2 + s / r);
        let mut noise = 0x2545_f491_4f6c_dd1du64;
        let mut gauss = move || {
            // Irwin-Hall(12) − 6: unit variance.
            (0..12)
                .map(|_| {
                    noise ^= noise << 13;
                    noise ^= noise >> 7;
                    noise ^= noise << 17;
                    (noise >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        let start = Arc { origin_mm: [0.0, 0.5], heading_rad: 0.0, curvature_per_mm: 0.0 };
        let mut f = BeadFilter::new(FilterConfig::default(), start, [1.0, 0.1, 0.05]);
        let mut s_cam = 0.0;
        for frame in 0..12 {
            let pts: Vec<[f64; 2]> = (0..49)
                .map(|i| {
                    let s = s_cam - 10.0 + i as f64 * 0.5;
                    let p = at(s);
                    let n = [-(s / r).sin(), (s / r).cos()];
                    let e = 0.1 * gauss();
                    [p[0] - n[0] * e, p[1] - n[1] * e]
                })
                .collect();
            let fit = fit_arc(&f.arc, &pts, f.arc.curvature_per_mm, 0.05, 8.0).unwrap();
            if frame > 2 {
                assert!(f.innovation(&fit).chi2 < 30.0, "frame {frame}: {:?}", f.innovation(&fit));
            }
            f.update(&fit);
            // Predict where the bead is 10 mm ahead, before seeing it.
            let ahead = f.arc.point_at(10.0);
            let err = (ahead[0] - c[0]).hypot(ahead[1] - c[1]) - r;
            if frame > 2 {
                assert!(err.abs() < 0.1, "frame {frame}: the point 10 mm ahead is {err:.3} mm off the arc");
                assert!((f.curvature().0 - 1.0 / r).abs() < 2e-3, "frame {frame}: {:?}", f.curvature());
            }
            // Move the camera 6 mm on and slide the filter to its foot.
            s_cam += 6.0;
            let (ds, _) = f.arc.locate(at(s_cam));
            f.advance(ds);
            assert!(f.lateral_sigma_at(0.0) > 0.0);
        }
        // Without measurements the prediction's uncertainty grows with distance.
        let before = f.lateral_sigma_at(0.0);
        f.advance(20.0);
        assert!(f.lateral_sigma_at(0.0) > before);
    }
}
