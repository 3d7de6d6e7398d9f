//! beadtrack's own tracker (`--tracker beadtrack`, issue #5, first version):
//! it follows the bead's centreline instead of one rectangle.
//!
//! Each frame the bead mask (Otsu plus morphology, section 4.1.4) is cut into
//! slices across the bead ([`beadtrack_vision::centerline`]). Samples whose
//! width is far from the bead width learned on the first frames are rejected
//! (a plate edge or a shadow boundary is not a ridge of bead width), and so
//! are samples far from the previous frame's centreline (scratches, a second
//! bead). The target is the centreline point a look-ahead distance ahead,
//! averaged over its neighbours to smooth irregular edges. When the
//! centreline ends inside the frame, its end is the bead's end: the camera
//! moves there and stops. When the bead is lost, the camera coasts along the
//! last heading for a bounded distance before it gives up. The mask is
//! thresholded against its local mean (`flatten_radius_px`), so a shadow
//! keeps its bead. Every rejection is recorded with its reason.

use beadtrack_core::{BeadDetection, Frame, Move, Point2, Pose};
use beadtrack_vision::centerline::{CenterlineScratch, centerline};
use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::thesis::{Decision, StopReason};

/// Parameters of the centreline tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CentreConfig {
    /// Slice spacing along the bead (px).
    pub slice_px: f64,
    /// Look-ahead as a fraction of the shorter image side.
    pub lookahead_fraction: f64,
    /// Samples averaged around the target.
    pub smoothing_samples: usize,
    /// Samples wider than this × the learned width, or narrower than its inverse, are rejected.
    pub width_tolerance: f64,
    /// Samples farther than this (mm, at least one bead width) from the previous centreline are rejected.
    pub gate_mm: f64,
    /// The bead ends where the centreline stops this far (px) before the image border.
    pub end_margin_px: f64,
    /// Distance the camera may coast on the last heading without a bead (mm).
    pub max_coast_mm: f64,
    /// Stop when a move is shorter than this (mm).
    pub min_increment_mm: f64,
    /// Stop after this many images.
    pub max_images: usize,
    /// Background flattening of the bead mask (px); it replaces
    /// `detect.otsu.flatten_radius_px` for this tracker. 0 = off.
    pub flatten_radius_px: usize,
}

impl Default for CentreConfig {
    fn default() -> Self {
        CentreConfig {
            slice_px: 4.0,
            lookahead_fraction: 0.3,
            smoothing_samples: 7,
            width_tolerance: 1.8,
            gate_mm: 2.0,
            end_margin_px: 12.0,
            max_coast_mm: 10.0,
            min_increment_mm: 0.5,
            max_images: 400,
            flatten_radius_px: 40,
        }
    }
}

/// State of the centreline tracker.
#[derive(Debug, Clone)]
pub struct CentreTracker {
    cfg: CentreConfig,
    calib: Calibration,
    scratch: CenterlineScratch,
    images: usize,
    travelled_mm: f64,
    coasted_mm: f64,
    heading: Option<[f64; 2]>,
    width_mm: Option<f64>,
    previous: Vec<[f64; 2]>,
}

fn dist_to_polyline(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    if line.len() == 1 {
        return (p[0] - line[0][0]).hypot(p[1] - line[0][1]);
    }
    line.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let l2 = ab[0] * ab[0] + ab[1] * ab[1];
            let t = if l2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
            (p[0] - a[0] - t * ab[0]).hypot(p[1] - a[1] - t * ab[1])
        })
        .fold(f64::INFINITY, f64::min)
}

impl CentreTracker {
    /// A tracker; the calibration must be valid.
    pub fn new(cfg: CentreConfig, calib: Calibration) -> CentreTracker {
        CentreTracker {
            cfg,
            calib,
            scratch: CenterlineScratch::default(),
            images: 0,
            travelled_mm: 0.0,
            coasted_mm: 0.0,
            heading: None,
            width_mm: None,
            previous: Vec::new(),
        }
    }

    fn stop(&self, mut d: Decision, reason: StopReason) -> Decision {
        d.action = "stop".into();
        d.stop = Some(reason);
        d.command = Move::default();
        d.travelled_mm = self.travelled_mm;
        d
    }

    fn coast(&mut self, mut d: Decision, why: &str) -> Decision {
        d.rejected.push(why.into());
        let step = 2.0;
        match self.heading {
            Some(h) if self.coasted_mm + step <= self.cfg.max_coast_mm => {
                self.coasted_mm += step;
                self.travelled_mm += step;
                d.action = "search".into();
                d.command = Move::new(h[0] * step, h[1] * step, 0.0);
                d.increment_mm = step;
                d.travelled_mm = self.travelled_mm;
                d.confidence = Some(0.0);
                d
            }
            _ => self.stop(d, StopReason::NoBead),
        }
    }

    /// Decides on one frame; `mask` is the bead mask in the crop of `det.roi`.
    pub fn step(&mut self, det: &BeadDetection, mask: &Frame<u8>, width: usize, height: usize, pose: Pose) -> Decision {
        self.images += 1;
        let mut d = Decision::with_action("move");
        d.travelled_mm = self.travelled_mm;
        if self.images > self.cfg.max_images {
            return self.stop(d, StopReason::MaxImages);
        }
        let (w, h) = (width as f64, height as f64);
        let centre = Point2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let m = self.calib.mm_per_px;
        let line = centerline(mask, self.cfg.slice_px, 2.0, 2.0, &mut self.scratch);
        let to_mm = |p: Point2| {
            let o = self.calib.image_to_workobject(p.x - centre.x, p.y - centre.y, pose.theta_deg);
            [pose.x_mm + o[0], pose.y_mm + o[1]]
        };
        let roi = Point2::new(det.roi.x as f64, det.roi.y as f64);
        let mut samples: Vec<(Point2, [f64; 2], f64)> =
            line.samples.iter().map(|s| (s.point.add(roi), to_mm(s.point.add(roi)), s.width_px * m)).collect();
        if samples.len() < 3 {
            return self.coast(d, "fewer than 3 centreline samples");
        }
        // Width prior: learned from the first frame, then kept.
        let mut widths: Vec<f64> = samples.iter().map(|s| s.2).collect();
        widths.sort_by(f64::total_cmp);
        let median_w = widths[widths.len() / 2];
        let prior = *self.width_mm.get_or_insert(median_w);
        let tol = self.cfg.width_tolerance.max(1.0);
        let before = samples.len();
        samples.retain(|s| s.2 <= prior * tol && s.2 >= prior / tol);
        if samples.len() < before {
            d.rejected.push(format!(
                "{} samples of width outside {:.2}..{:.2} mm",
                before - samples.len(),
                prior / tol,
                prior * tol
            ));
        }
        if !self.previous.is_empty() {
            let gate = self.cfg.gate_mm.max(prior);
            let before = samples.len();
            let prev = std::mem::take(&mut self.previous);
            // Gate only where the previous centreline reaches: ahead of it the bead is new.
            let reach = prev
                .iter()
                .map(|p| self.heading.map(|h| p[0] * h[0] + p[1] * h[1]).unwrap_or(0.0))
                .fold(f64::NEG_INFINITY, f64::max);
            samples.retain(|s| {
                let along = self.heading.map(|h| s.1[0] * h[0] + s.1[1] * h[1]).unwrap_or(f64::NEG_INFINITY);
                along > reach || dist_to_polyline(s.1, &prev) <= gate
            });
            if samples.len() < before {
                d.rejected.push(format!(
                    "{} samples farther than {gate:.1} mm from the last centreline",
                    before - samples.len()
                ));
            }
            self.previous = prev;
        }
        if samples.len() < 3 {
            return self.coast(d, "no centreline consistent with the history");
        }
        // Direction of travel: the last heading, or on the first frame the end nearest the border.
        let heading = match self.heading {
            Some(hd) => hd,
            None => {
                let border = |p: Point2| p.x.min(p.y).min(w - 1.0 - p.x).min(h - 1.0 - p.y);
                let (a, b) = (samples[0], samples[samples.len() - 1]);
                let (from, to) = if border(b.0) <= border(a.0) { (a.1, b.1) } else { (b.1, a.1) };
                let v = [to[0] - from[0], to[1] - from[1]];
                let n = v[0].hypot(v[1]).max(1e-9);
                [v[0] / n, v[1] / n]
            }
        };
        let here = [pose.x_mm, pose.y_mm];
        let along = |p: [f64; 2]| (p[0] - here[0]) * heading[0] + (p[1] - here[1]) * heading[1];
        samples.sort_by(|a, b| along(a.1).total_cmp(&along(b.1)));
        let lookahead = self.cfg.lookahead_fraction * w.min(h) * m;
        let last = samples[samples.len() - 1];
        let last_border = last.0.x.min(last.0.y).min(w - 1.0 - last.0.x).min(h - 1.0 - last.0.y);
        let end_in_view = last_border > self.cfg.end_margin_px;
        let goal = if end_in_view { along(last.1).min(lookahead) } else { lookahead };
        // The sample nearest the goal, averaged with its neighbours.
        let k = samples
            .iter()
            .enumerate()
            .min_by(|a, b| (along(a.1.1) - goal).abs().total_cmp(&(along(b.1.1) - goal).abs()))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let half = self.cfg.smoothing_samples / 2;
        let (lo, hi) = (k.saturating_sub(half), (k + half + 1).min(samples.len()));
        let n = (hi - lo) as f64;
        let target = samples[lo..hi].iter().fold([0.0, 0.0], |a, s| [a[0] + s.1[0] / n, a[1] + s.1[1] / n]);
        let target = if end_in_view && along(last.1) < lookahead { last.1 } else { target };
        if end_in_view {
            d.end_estimate_mm = Some(last.1);
        }
        let mv = [target[0] - here[0], target[1] - here[1]];
        let increment = mv[0].hypot(mv[1]);
        d.centerline_px = samples.iter().map(|s| s.0).collect();
        d.target_px = {
            let o = self.calib.workobject_to_image(mv[0], mv[1], pose.theta_deg);
            Some(centre.add(Point2::new(o[0], o[1])))
        };
        d.offset_px = d.target_px.map(|t| t.sub(centre));
        d.increment_mm = increment;
        d.first_image = self.heading.is_none();
        d.confidence = Some((samples.len() as f64 / line.samples.len().max(1) as f64).min(1.0));
        self.previous = samples.iter().map(|s| s.1).collect();
        if increment > 1e-9 {
            let hn = [mv[0] / increment, mv[1] / increment];
            // Keep going forward: a target behind is a sign of a bad frame.
            if hn[0] * heading[0] + hn[1] * heading[1] > 0.0 {
                self.heading = Some(hn);
            } else {
                self.heading = Some(heading);
            }
        }
        self.coasted_mm = 0.0;
        if !d.first_image && increment < self.cfg.min_increment_mm {
            return self.stop(d, StopReason::SmallIncrement { increment_mm: increment });
        }
        self.travelled_mm += increment;
        d.travelled_mm = self.travelled_mm;
        d.command = Move::new(mv[0], mv[1], 0.0);
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beadtrack_core::{DetectionMode, NoBeadReason, Roi};

    const W: usize = 320;
    const H: usize = 256;

    fn mask(f: impl Fn(f64, f64) -> bool) -> Frame<u8> {
        Frame::from_vec(W, H, (0..W * H).map(|i| if f((i % W) as f64, (i / W) as f64) { 255 } else { 0 }).collect())
            .unwrap()
    }

    fn det() -> BeadDetection {
        BeadDetection::not_found(DetectionMode::General, Roi::full(W, H), NoBeadReason::ConstantFrame)
    }

    #[test]
    fn follows_the_centreline_ahead_and_stops_at_the_end() {
        let mut t = CentreTracker::new(CentreConfig::default(), Calibration::with_scale(0.1));
        // A bead from x = 150 through the right border, 2 px below the centre row.
        let band = mask(|x, y| x >= 150.0 && (y - 129.5).abs() <= 15.0);
        let d = t.step(&det(), &band, W, H, Pose::new(100.0, 50.0, 0.0));
        assert_eq!(d.action, "move", "{d:?}");
        assert!(d.command.dx_mm > 5.0, "goes along the bead: {:?}", d.command);
        assert!((d.command.dy_mm - 0.2).abs() < 0.05, "and onto its axis: {:?}", d.command);
        assert!(d.end_estimate_mm.is_none());
        // Later the bead ends 3 px past the centre: the end is estimated, the camera stops.
        let p = Pose::new(100.0, 50.0, 0.0).moved(d.command);
        let end = mask(|x, y| x <= 162.5 && (y - 127.5).abs() <= 15.0);
        let d = t.step(&det(), &end, W, H, p);
        assert!(d.end_estimate_mm.is_some(), "{d:?}");
        assert_eq!(d.stop.as_ref().map(StopReason::name), Some("small_increment"), "{d:?}");
    }

    #[test]
    fn a_region_far_wider_than_the_bead_is_rejected_and_the_camera_searches() {
        let mut t = CentreTracker::new(CentreConfig::default(), Calibration::with_scale(0.1));
        let band = mask(|x, y| x >= 100.0 && (y - 127.5).abs() <= 15.0);
        let d = t.step(&det(), &band, W, H, Pose::new(100.0, 50.0, 0.0));
        let p = Pose::new(100.0, 50.0, 0.0).moved(d.command);
        // A plate edge: half the image is "on".
        let half = mask(|_, y| y >= 100.0);
        let d = t.step(&det(), &half, W, H, p);
        assert_eq!(d.action, "search", "{d:?}");
        assert!(d.rejected.iter().any(|r| r.contains("width")), "{:?}", d.rejected);
        assert!(d.command.dx_mm > 0.0, "coasts forward: {:?}", d.command);
        // Coasting is bounded: then it gives up.
        let mut last = d;
        for _ in 0..10 {
            last = t.step(&det(), &half, W, H, p);
        }
        assert_eq!(last.stop, Some(StopReason::NoBead));
    }
}
