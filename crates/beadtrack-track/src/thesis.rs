//! The thesis's push tracker (sections 4.2.3 and 4.2.4).
//!
//! Each frame's rectangle gives the target, the middle of side 1-2; the camera
//! moves its image centre there, so it advances about half the detected bead
//! length and the frames overlap. On the first frame the short side nearest
//! the image border is side 1-2 (the bead enters the image there). Later, the
//! red-zone trap keeps the camera from turning back: the previous frame's
//! rectangle, mapped into the current frame, marks the zone behind its side
//! 1-2 (towards its side 3-4, out to the image border) as already seen; if
//! the target, taken as a direction from the image centre (the thesis's
//! normalised target vector), points into that zone, sides 1-2 and 3-4 swap.
//!
//! The thesis's wording of the red-zone polygon ("point 1, mid3, the border
//! point in the direction 1-mid3, point 4, mid4 and the border point in the
//! direction 4-mid4") cannot be taken literally (points 1, mid3 and 4 lie on
//! one line). We read it as the polygon point 1, mid3, the border point along
//! 1→mid3, the border point along 2→mid4, mid4, point 2: the part of the
//! previous rectangle behind side 1-2 and its extension to the border.
//! The normalised target is probed at `probe_fraction` of the detected
//! length from the centre; the thesis does not give this length.
//!
//! Stop rules: a move shorter than `min_increment_mm`, a length budget, a
//! maximum number of images, and `max_misses` frames in a row with no bead.

use beadtrack_core::{BeadDetection, Move, OrientedRect, Point2, Pose};
use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::decision::{Action, Decision};

/// Parameters of the thesis tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Stop when the commanded move is shorter than this (section 4.2.4).
    pub min_increment_mm: f64,
    /// Stop when the travelled length would exceed this (the thesis's
    /// "predetermine the length of the specimen"); 0 = no budget.
    pub max_length_mm: f64,
    /// Stop after this many images.
    pub max_images: usize,
    /// Stop after this many frames in a row without a bead; the camera holds
    /// its position in between.
    pub max_misses: usize,
    /// Apply the red-zone trap (section 4.2.3).
    pub red_zone: bool,
    /// Turn the camera to the bead's direction (the thesis's robot could not).
    pub rotate: bool,
    /// The normalised target's distance from the image centre, as a fraction
    /// of the detected bead length. It must exceed the robot's landing error,
    /// or a camera that stopped short of the last target sees its next
    /// target "behind" it and turns back.
    pub probe_fraction: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            min_increment_mm: 0.5,
            max_length_mm: 0.0,
            max_images: 400,
            max_misses: 3,
            red_zone: true,
            rotate: false,
            probe_fraction: 0.25,
        }
    }
}

impl TrackerConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.min_increment_mm) {
            return Err(format!("tracker.min_increment_mm must be ≥ 0, got {}", self.min_increment_mm));
        }
        if !ok(self.max_length_mm) {
            return Err(format!("tracker.max_length_mm must be ≥ 0, got {}", self.max_length_mm));
        }
        if self.max_images == 0 {
            return Err("tracker.max_images must be at least 1".into());
        }
        if !(self.probe_fraction.is_finite() && self.probe_fraction > 0.0 && self.probe_fraction <= 1.0) {
            return Err(format!("tracker.probe_fraction must be in (0, 1], got {}", self.probe_fraction));
        }
        Ok(())
    }
}

/// Why tracking ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
#[non_exhaustive]
pub enum StopReason {
    /// The move was below `min_increment_mm`: the end of the bead.
    SmallIncrement {
        /// The move's length (mm).
        increment_mm: f64,
    },
    /// The length budget is used up.
    LengthBudget {
        /// Travelled so far (mm).
        travelled_mm: f64,
    },
    /// The bead's end was seen and reached.
    BeadEnd {
        /// Where the bead ends (workobject mm).
        end_mm: [f64; 2],
    },
    /// `max_images` frames were taken.
    MaxImages,
    /// `max_misses` frames in a row had no bead.
    NoBead,
    /// The robot refused a move.
    RobotRefused {
        /// The robot's message.
        message: String,
    },
    /// A frame could not be taken or processed.
    FrameError {
        /// What went wrong.
        message: String,
    },
    /// The user stopped the run (Ctrl-C).
    Cancelled,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::SmallIncrement { increment_mm } => write!(f, "small increment ({increment_mm:.2} mm)"),
            StopReason::LengthBudget { travelled_mm } => write!(f, "length budget ({travelled_mm:.1} mm)"),
            StopReason::BeadEnd { end_mm } => write!(f, "end of the bead at ({:.1}, {:.1}) mm", end_mm[0], end_mm[1]),
            StopReason::MaxImages => f.write_str("maximum number of images"),
            StopReason::NoBead => f.write_str("no bead"),
            StopReason::RobotRefused { message } => write!(f, "robot refused a move: {message}"),
            StopReason::FrameError { message } => write!(f, "frame error: {message}"),
            StopReason::Cancelled => f.write_str("cancelled"),
        }
    }
}

impl StopReason {
    /// A short machine-readable name.
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::SmallIncrement { .. } => "small_increment",
            StopReason::LengthBudget { .. } => "length_budget",
            StopReason::BeadEnd { .. } => "bead_end",
            StopReason::MaxImages => "max_images",
            StopReason::NoBead => "no_bead",
            StopReason::RobotRefused { .. } => "robot_refused",
            StopReason::FrameError { .. } => "frame_error",
            StopReason::Cancelled => "cancelled",
        }
    }
}

/// The thesis tracker's state.
#[derive(Debug, Clone)]
pub struct ThesisTracker {
    cfg: TrackerConfig,
    calib: Calibration,
    images: usize,
    misses: usize,
    travelled_mm: f64,
    /// The previous rectangle's vertices in workobject mm.
    previous: Option<[[f64; 2]; 4]>,
    /// Scratch of the red zone's clip.
    clip: Vec<Point2>,
}

fn point_in_polygon(p: Point2, poly: &[Point2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + n - 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
}

/// Sutherland–Hodgman clip of a polygon to the image rectangle, into
/// `out`; `tmp` is scratch.
fn clip_to_image(poly: &[Point2], w: f64, h: f64, tmp: &mut Vec<Point2>, out: &mut Vec<Point2>) {
    out.clear();
    out.extend_from_slice(poly);
    /// Signed distance inside one image edge, and that edge's coordinate.
    type Edge = (fn(Point2, f64) -> f64, f64);
    let edges: [Edge; 4] = [(|p, _| p.x, 0.0), (|p, w| w - p.x, w), (|p, _| p.y, 0.0), (|p, h| h - p.y, h)];
    for (dist, lim) in edges {
        std::mem::swap(tmp, out);
        out.clear();
        let input = &*tmp;
        let n = input.len();
        for i in 0..n {
            let (a, b) = (input[i], input[(i + 1) % n]);
            let (da, db) = (dist(a, lim), dist(b, lim));
            if da >= 0.0 {
                out.push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                let t = da / (da - db);
                out.push(a.add(b.sub(a).scale(t)));
            }
        }
    }
}

/// The short side nearest the image border becomes side 1-2.
fn nearest_border_first(r: OrientedRect, w: f64, h: f64) -> OrientedRect {
    let border = |m: Point2| m.x.min(m.y).min(w - 1.0 - m.x).min(h - 1.0 - m.y);
    if border(r.mid_34()) < border(r.mid_12()) { r.swapped() } else { r }
}

impl ThesisTracker {
    /// A tracker; the configuration and calibration must be valid.
    pub fn new(cfg: TrackerConfig, calib: Calibration) -> ThesisTracker {
        ThesisTracker { cfg, calib, images: 0, misses: 0, travelled_mm: 0.0, previous: None, clip: Vec::new() }
    }

    /// Forgets the run, keeping the configuration, the calibration and the
    /// memory of the red zone's clip.
    pub fn reset(&mut self) {
        let clip = std::mem::take(&mut self.clip);
        *self = ThesisTracker { clip, ..ThesisTracker::new(self.cfg.clone(), self.calib.clone()) };
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Images seen so far.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Decides on one frame of `width × height` pixels taken at `pose`.
    pub fn step(&mut self, det: &BeadDetection, width: usize, height: usize, pose: Pose) -> Decision {
        let mut d = Decision::default();
        self.step_into(det, width, height, pose, &mut d);
        d
    }

    /// [`ThesisTracker::step`] into `d`, reusing its memory.
    pub fn step_into(&mut self, det: &BeadDetection, width: usize, height: usize, pose: Pose, d: &mut Decision) {
        self.images += 1;
        let (w, h) = (width as f64, height as f64);
        let centre = Point2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let rect = match (det.found, det.rect) {
            (true, Some(r)) => r.translated(Point2::new(det.roi.x as f64, det.roi.y as f64)),
            _ => {
                self.misses += 1;
                d.reset(Action::Hold);
                d.travelled_mm = self.travelled_mm;
                if self.misses >= self.cfg.max_misses.max(1) {
                    d.action = Action::Stop;
                    d.stop = Some(StopReason::NoBead);
                } else if self.images >= self.cfg.max_images {
                    d.action = Action::Stop;
                    d.stop = Some(StopReason::MaxImages);
                }
                return;
            }
        };
        self.misses = 0;
        d.reset(Action::Move);
        let mut r = rect;
        match self.previous {
            None => {
                r = nearest_border_first(r, w, h);
                d.first_image = true;
            }
            Some(prev) if self.cfg.red_zone => {
                let to_img = |q: [f64; 2]| {
                    let o = self.calib.workobject_to_image(q[0] - pose.x_mm, q[1] - pose.y_mm, pose.theta_deg);
                    centre.add(Point2::new(o[0], o[1]))
                };
                let [p1, p2, p3, p4] = prev.map(to_img);
                let (mid3, mid4) = (p1.midpoint(p4), p2.midpoint(p3));
                let back = mid3.sub(p1);
                let n = back.norm();
                if n > 0.0 {
                    let far = back.scale(4.0 * (w + h) / n);
                    let zone = [p1, mid3, p1.add(far), p2.add(far), mid4, p2];
                    clip_to_image(&zone, w - 1.0, h - 1.0, &mut self.clip, &mut d.red_zone_px);
                    let dir = r.mid_12().sub(centre);
                    let len = dir.norm();
                    if len > 0.0 {
                        let probe = centre.add(dir.scale(self.cfg.probe_fraction * r.length() / len));
                        if point_in_polygon(probe, &zone) {
                            r = r.swapped();
                            d.swapped = true;
                        }
                    }
                }
            }
            Some(_) => {}
        }
        let target = r.mid_12();
        let off = target.sub(centre);
        let mv = self.calib.image_to_workobject(off.x, off.y, pose.theta_deg);
        let dtheta = if self.cfg.rotate {
            let dir = r.mid_12().sub(r.mid_34());
            dir.y.atan2(dir.x).to_degrees()
        } else {
            0.0
        };
        let increment = mv[0].hypot(mv[1]);
        d.rect_px = Some(r.vertices);
        d.target_px = Some(target);
        d.offset_px = Some(off);
        d.increment_mm = increment;
        // Remember this rectangle on the plate for the next frame's red zone.
        self.previous = Some(r.vertices.map(|v| {
            let o = self.calib.image_to_workobject(v.x - centre.x, v.y - centre.y, pose.theta_deg);
            [pose.x_mm + o[0], pose.y_mm + o[1]]
        }));
        let stop = if !d.first_image && increment < self.cfg.min_increment_mm {
            Some(StopReason::SmallIncrement { increment_mm: increment })
        } else if self.cfg.max_length_mm > 0.0 && self.travelled_mm + increment > self.cfg.max_length_mm {
            Some(StopReason::LengthBudget { travelled_mm: self.travelled_mm })
        } else if self.images >= self.cfg.max_images {
            Some(StopReason::MaxImages)
        } else {
            None
        };
        if let Some(s) = stop {
            d.action = Action::Stop;
            d.stop = Some(s);
            d.travelled_mm = self.travelled_mm;
            return;
        }
        self.travelled_mm += increment;
        d.travelled_mm = self.travelled_mm;
        d.command = Move::new(mv[0], mv[1], dtheta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beadtrack_core::{DetectionMode, NoBeadReason, Roi};

    const W: usize = 320;
    const H: usize = 256;

    /// A detection of a horizontal rectangle from x0 to x1 around row y, in
    /// full-frame pixels, with 1-2 on the left.
    fn det(x0: f64, x1: f64, y: f64) -> BeadDetection {
        let mut d = BeadDetection::not_found(DetectionMode::General, Roi::full(W, H), NoBeadReason::ConstantFrame);
        d.found = true;
        d.no_bead = None;
        d.rect = Some(OrientedRect {
            vertices: [
                Point2::new(x0, y - 15.0),
                Point2::new(x0, y + 15.0),
                Point2::new(x1, y + 15.0),
                Point2::new(x1, y - 15.0),
            ],
        });
        d
    }

    fn tracker() -> ThesisTracker {
        ThesisTracker::new(TrackerConfig::default(), Calibration::with_scale(0.1))
    }

    #[test]
    fn first_image_targets_the_short_side_nearest_the_border() {
        let mut t = tracker();
        // The bead runs from x = 150 (its start) out through the right border:
        // the detector's 1-2 is on the left, the rule moves it to the right.
        let d = t.step(&det(150.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0));
        assert!(d.first_image && !d.swapped);
        assert_eq!(d.target_px.unwrap(), Point2::new(319.0, 127.5));
        assert!((d.command.dx_mm - 15.95).abs() < 1e-9 && d.command.dy_mm.abs() < 1e-9, "{:?}", d.command);
    }

    #[test]
    fn red_zone_swaps_a_target_that_points_back() {
        let mut t = tracker();
        let pose = Pose::new(100.0, 50.0, 0.0);
        let d1 = t.step(&det(150.0, 319.0, 127.5), W, H, pose);
        let pose = pose.moved(d1.command);
        // Next frame: the detector's 1-2 lies on the left, behind the camera.
        let d2 = t.step(&det(0.0, 319.0, 127.5), W, H, pose);
        assert!(d2.swapped, "{d2:?}");
        assert!(!d2.red_zone_px.is_empty());
        assert!(d2.command.dx_mm > 0.0, "keeps going forward: {:?}", d2.command);
        // With the trap off, the same frame sends the camera back.
        let mut t = ThesisTracker::new(
            TrackerConfig { red_zone: false, ..TrackerConfig::default() },
            Calibration::with_scale(0.1),
        );
        let d1 = t.step(&det(150.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0));
        let d2 = t.step(&det(0.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0).moved(d1.command));
        assert!(!d2.swapped && d2.command.dx_mm < 0.0);
    }

    #[test]
    fn a_target_ahead_is_not_swapped() {
        let mut t = tracker();
        let d1 = t.step(&det(150.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0));
        let d2 = t.step(&det(319.0, 0.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0).moved(d1.command));
        assert!(!d2.swapped && d2.command.dx_mm > 0.0, "{d2:?}");
    }

    #[test]
    fn stops_on_a_small_increment() {
        let mut t = tracker();
        let d1 = t.step(&det(150.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0));
        let p = Pose::new(100.0, 50.0, 0.0).moved(d1.command);
        // The bead ends 3 px past the centre: a 0.3 mm move.
        let d2 = t.step(&det(162.5, 50.0, 127.5), W, H, p);
        assert_eq!(d2.stop, Some(StopReason::SmallIncrement { increment_mm: d2.increment_mm }));
        assert!(d2.increment_mm < 0.5 && d2.command == Move::default());
    }

    #[test]
    fn stops_after_the_length_budget_and_the_image_limit() {
        let cfg = TrackerConfig { max_length_mm: 20.0, ..TrackerConfig::default() };
        let mut t = ThesisTracker::new(cfg, Calibration::with_scale(0.1));
        let mut pose = Pose::new(100.0, 50.0, 0.0);
        let d1 = t.step(&det(150.0, 319.0, 127.5), W, H, pose);
        pose = pose.moved(d1.command);
        let d2 = t.step(&det(0.0, 319.0, 127.5), W, H, pose);
        assert_eq!(d2.stop.as_ref().map(StopReason::name), Some("length_budget"), "{d2:?}");

        let cfg = TrackerConfig { max_images: 2, ..TrackerConfig::default() };
        let mut t = ThesisTracker::new(cfg, Calibration::with_scale(0.1));
        let d1 = t.step(&det(150.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0));
        assert!(!d1.is_stop());
        let d2 = t.step(&det(0.0, 319.0, 127.5), W, H, Pose::new(100.0, 50.0, 0.0).moved(d1.command));
        assert_eq!(d2.stop, Some(StopReason::MaxImages));
    }

    #[test]
    fn stops_after_frames_without_a_bead() {
        let mut t = tracker();
        let none = BeadDetection::not_found(DetectionMode::General, Roi::full(W, H), NoBeadReason::ConstantFrame);
        let p = Pose::new(100.0, 50.0, 0.0);
        assert_eq!(t.step(&none, W, H, p).action, Action::Hold);
        assert_eq!(t.step(&none, W, H, p).action, Action::Hold);
        assert_eq!(t.step(&none, W, H, p).stop, Some(StopReason::NoBead));
    }

    #[test]
    fn rotation_follows_the_bead_when_enabled() {
        let cfg = TrackerConfig { rotate: true, ..TrackerConfig::default() };
        let mut t = ThesisTracker::new(cfg, Calibration::with_scale(0.1));
        let mut d = det(0.0, 0.0, 0.0);
        // A rectangle along the image diagonal (45° down-right), entering at the top-left.
        d.rect = Some(OrientedRect {
            vertices: [
                Point2::new(10.0, 0.0),
                Point2::new(0.0, 10.0),
                Point2::new(200.0, 210.0),
                Point2::new(210.0, 200.0),
            ],
        });
        let out = t.step(&d, W, H, Pose::new(100.0, 50.0, 0.0));
        assert!(
            (out.command.dtheta_deg.abs() - 135.0).abs() < 1e-9 || (out.command.dtheta_deg - 45.0).abs() < 1e-9,
            "{:?}",
            out.command
        );
    }

    #[test]
    fn clipping_keeps_the_zone_inside_the_image() {
        let zone =
            [Point2::new(-50.0, 10.0), Point2::new(100.0, 10.0), Point2::new(100.0, 400.0), Point2::new(-50.0, 400.0)];
        let mut c = vec![Point2::new(7.0, 7.0)];
        clip_to_image(&zone, 319.0, 255.0, &mut Vec::new(), &mut c);
        assert_eq!(c.len(), 4, "{c:?}");
        assert!(c.iter().all(|p| (0.0..=319.0).contains(&p.x) && (0.0..=255.0).contains(&p.y)), "{c:?}");
        assert!(point_in_polygon(Point2::new(50.0, 100.0), &c));
        assert!(!point_in_polygon(Point2::new(150.0, 100.0), &c));
    }
}
