//! beadtrack's own tracker (`--tracker beadtrack`, issue #5): it follows the
//! bead's axis through curves, ignores plate edges and scratches, crosses
//! shadows and gaps, and stops at the bead's end.
//!
//! Where the thesis (sections 4.2.2 to 4.2.4) fits one rectangle to all
//! edges of one frame, here every frame is read *across* the bead, along the
//! axis the [`filter`](crate::filter) predicts:
//!
//! 1. **Predict.** The filter's arc slides to the camera's foot point.
//! 2. **Measure.** Every `slice_px` along the predicted axis a grey-level
//!    profile is taken across it, over the predicted search region (its
//!    half-width is `window_mm` plus three standard deviations of the
//!    prediction). Each profile is read by [`beadtrack_vision::profile`]: a
//!    ridge is a bead, a single step is a plate edge or a shadow border and
//!    is never followed. Ridges of the wrong width or too little contrast
//!    (against priors learned on the first frames) are rejected. When a
//!    profile holds several ridges, `policy` picks one.
//! 3. **Fit.** An arc is fitted to the samples with outlier rejection
//!    ([`fit_arc`]); a fit whose lateral position disagrees with the
//!    prediction by more than `jump_sigma` standard deviations is a jump
//!    and is rejected (for at most `max_rejected_frames` frames in a row).
//! 4. **Update** the filter, and aim at the point `lookahead_fraction` of the
//!    image ahead on the filtered axis, never beyond what was seen.
//! 5. **End.** When the view reaches `end_confirm_mm` past the last bead
//!    sample without a ridge, the bead ends in view: its end is the tip
//!    (half-height crossing along the axis) less `end_inset_widths` bead
//!    widths, the centre of the end crater. The camera goes there and stops.
//! 6. **Lost.** Without a bead the camera searches: it coasts along the
//!    predicted axis up to `max_coast_mm`, then visits a square spiral of
//!    `search_step_mm` rings around the last good point up to
//!    `search_radius_mm`, then returns there and stops.
//!
//! The first frame, and every search frame the prediction does not explain,
//! is read from the bead mask (Otsu plus morphology, thesis 4.1.3 to 4.1.4,
//! flattened with `flatten_radius_px` against shadows) by
//! [`beadtrack_vision::centerline`], and confirmed by profiles.

use beadtrack_core::{BeadDetection, Frame, Move, Point2, Pose};
use beadtrack_vision::StageImages;
use beadtrack_vision::profile::{FeatureKind, ProfileFeature, ProfileScratch, features_into, sample_line};
use beadtrack_vision::ridge::{RidgeChain, RidgeConfig, RidgeScratch, ridge_chains};
use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::decision::{Action, Decision};
use crate::filter::{Arc, ArcFit, BeadFilter, FilterConfig, FitScratch, fit_arc, fit_arc_into, median_in};
use crate::shape::{Corner, SegmentScratch, Track, two_segments};
use crate::thesis::StopReason;

/// The longest gap in a bead bridged (mm): a bead's gaps are short (a
/// missed stretch of weld); past this, a bead in line is another bead.
const GAP_MAX_MM: f64 = 15.0;

/// The longest gap bridged in `view` (mm): [`GAP_MAX_MM`], or a third of
/// the view's shorter side.
fn gap_reach_mm(view: &View, mm_per_px: f64) -> f64 {
    GAP_MAX_MM.min(view.w.min(view.h) * mm_per_px / 3.0)
}

/// What lies past a bead's last sample along its axis.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Past {
    /// The bead gives way to plate at this arc length (its tip): it ends.
    Tip(f64),
    /// The view ends, or what follows is darker than plate (a lamp, the
    /// table, a shadow's edge): the bead may go on, unseen. With the tip
    /// where the bead gave way to the dark, when there is one.
    Occluded(Option<f64>),
    /// The bead gives way at its tip to something brighter than plate: the
    /// table, a clamp, a spot, another bead.
    Bright(f64),
    /// The level stays up past the last sample: the bead may go on.
    Continues,
}

/// Which bead to follow when a profile crosses several.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum BeadPolicy {
    /// The one nearest the prediction (the history).
    #[default]
    History,
    /// The middle between the outermost two (the thesis's sequence 4 behaviour).
    Midline,
    /// The leftmost, seen along the direction of travel.
    Left,
    /// The rightmost, seen along the direction of travel.
    Right,
}

/// The part of the frame the beadtrack tracker reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum BeadCrop {
    /// The whole frame: a lamp, the table or a clamp in view is read as what
    /// it is (not plate), on any side.
    #[default]
    Full,
    /// The `[detect.crop]` region, as the thesis's pipeline reads it.
    Detect,
}

/// Parameters of the beadtrack tracker. Nothing here depends on the plate:
/// the bead's width and contrast are learned on the first frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BeadConfig {
    /// The part of the frame read: `full` (default) or `detect` (the
    /// `[detect.crop]` region).
    pub crop: BeadCrop,
    /// Spacing of the profiles along the bead (px).
    pub slice_px: f64,
    /// Look-ahead as a fraction of the shorter image side.
    pub lookahead_fraction: f64,
    /// Half-width of the search region about the predicted axis (mm), beyond
    /// three standard deviations of the prediction.
    pub window_mm: f64,
    /// Half-width of the search region for the midline, left and right
    /// policies, which must see both beads (mm).
    pub multi_window_mm: f64,
    /// Which bead to follow when there are several.
    pub policy: BeadPolicy,
    /// Ridges wider than this × the learned width, or narrower than its inverse, are rejected.
    pub width_tolerance: f64,
    /// The widest bead acquired (mm): a wider ridge is a plate strip between
    /// the table and a lamp's shadow, or the lit zone of a lamp, not a weld.
    pub max_width_mm: f64,
    /// Ridges weaker than this (grey levels of the median image) are ignored.
    pub min_contrast: f64,
    /// Ridges weaker than this fraction of the learned contrast are rejected.
    pub contrast_fraction: f64,
    /// Rate at which the learned width and contrast follow each frame (0..1).
    pub learn_rate: f64,
    /// A frame needs this many bead samples.
    pub min_samples: usize,
    /// The curvature is fitted only over samples spanning this length (mm).
    pub curvature_span_mm: f64,
    /// A fit this many standard deviations off the prediction is a jump (if
    /// also `jump_floor_mm` off).
    pub jump_sigma: f64,
    /// A fit is a jump only if it is also this far off the prediction (mm).
    pub jump_floor_mm: f64,
    /// Jumps rejected in a row before the measurement is taken anyway.
    pub max_rejected_frames: usize,
    /// The view must reach this far past the last bead sample for an end (mm).
    pub end_confirm_mm: f64,
    /// Profiles closer than this to the image border do not count (px).
    pub end_margin_px: f64,
    /// The bead's end lies this many bead widths inside its visible tip.
    pub end_inset_widths: f64,
    /// Step of the lost-bead search (mm); 0 = a third of the shorter image side.
    pub search_step_mm: f64,
    /// Distance the camera may coast along the predicted axis without a bead (mm).
    pub max_coast_mm: f64,
    /// Radius of the spiral search around the last good point (mm); 0 = no spiral.
    pub search_radius_mm: f64,
    /// At an end seen in view, look this far past it for more bead before
    /// stopping (a gap longer than the view); 0 = stop at once (mm).
    pub end_probe_mm: f64,
    /// Stop when a move is shorter than this (mm): `bead_end` when the end
    /// is in view, else `small_increment`.
    pub min_increment_mm: f64,
    /// A sent move the robot's pose has not shown after this many frames is
    /// taken as lost (lag compensation).
    pub max_lag_frames: usize,
    /// Stop after this many images.
    pub max_images: usize,
    /// Background flattening of the bead mask used to acquire the bead (px);
    /// it replaces `detect.otsu.flatten_radius_px` for this tracker. 0 = off.
    pub flatten_radius_px: usize,
    /// Also run the thesis's detection (Otsu, morphology, Canny, hull and
    /// rectangle) on the frames that follow the bead, for the run log. The
    /// tracker reads those frames from the median image and never uses it;
    /// off, they cost about half as much (only crop, stretch and median
    /// run), and their logged detection reads `not_computed`.
    pub detect_every_frame: bool,
    /// Noise levels of the filter.
    pub filter: FilterConfig,
}

impl Default for BeadConfig {
    fn default() -> Self {
        BeadConfig {
            crop: BeadCrop::Full,
            slice_px: 4.0,
            lookahead_fraction: 0.3,
            window_mm: 2.0,
            multi_window_mm: 12.0,
            policy: BeadPolicy::History,
            width_tolerance: 1.8,
            max_width_mm: 20.0,
            min_contrast: 6.0,
            contrast_fraction: 0.4,
            learn_rate: 0.2,
            min_samples: 5,
            curvature_span_mm: 8.0,
            jump_sigma: 5.0,
            jump_floor_mm: 1.0,
            max_rejected_frames: 3,
            end_confirm_mm: 3.0,
            end_margin_px: 4.0,
            end_inset_widths: 0.5,
            search_step_mm: 0.0,
            max_coast_mm: 16.0,
            search_radius_mm: 16.0,
            end_probe_mm: 0.0,
            min_increment_mm: 0.5,
            max_lag_frames: 5,
            max_images: 400,
            flatten_radius_px: 40,
            detect_every_frame: false,
            filter: FilterConfig::default(),
        }
    }
}

impl BeadConfig {
    /// The detection config this tracker runs with: `base` read over the
    /// whole frame (unless `crop = "detect"`), with this tracker's mask
    /// flattening for the logged detection.
    pub fn detect_config(&self, base: &beadtrack_vision::DetectConfig) -> beadtrack_vision::DetectConfig {
        let mut detect = base.clone();
        if self.crop == BeadCrop::Full {
            detect.crop = beadtrack_vision::config::CropConfig::default();
        }
        // The thesis's stretch saturates 1 % at each end (MATLAB's
        // stretchlim): a thin bead on a bright plate is less than 1 % of a
        // large view and would be clipped flat with the plate's brightest
        // part. A tenth of a percent still clips dead and hot pixels.
        detect.stretch.low_fraction = detect.stretch.low_fraction.min(0.001);
        detect.stretch.high_fraction = detect.stretch.high_fraction.max(0.999);
        detect.otsu.flatten_radius_px = self.flatten_radius_px;
        detect
    }

    /// Checks every value; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("slice_px", self.slice_px),
            ("lookahead_fraction", self.lookahead_fraction),
            ("window_mm", self.window_mm),
            ("multi_window_mm", self.multi_window_mm),
            ("jump_sigma", self.jump_sigma),
            ("end_confirm_mm", self.end_confirm_mm),
            ("max_width_mm", self.max_width_mm),
            ("filter.sample_sigma_mm", self.filter.sample_sigma_mm),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("beadtrack.{k} must be a positive number, got {v}"));
            }
        }
        let nonneg = [
            ("min_contrast", self.min_contrast),
            ("contrast_fraction", self.contrast_fraction),
            ("curvature_span_mm", self.curvature_span_mm),
            ("jump_floor_mm", self.jump_floor_mm),
            ("end_margin_px", self.end_margin_px),
            ("end_inset_widths", self.end_inset_widths),
            ("search_step_mm", self.search_step_mm),
            ("max_coast_mm", self.max_coast_mm),
            ("search_radius_mm", self.search_radius_mm),
            ("end_probe_mm", self.end_probe_mm),
            ("min_increment_mm", self.min_increment_mm),
            ("filter.curvature_noise", self.filter.curvature_noise),
            ("filter.pose_noise_mm", self.filter.pose_noise_mm),
        ];
        for (k, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("beadtrack.{k} must be a number ≥ 0, got {v}"));
            }
        }
        if !(self.width_tolerance.is_finite() && self.width_tolerance >= 1.0) {
            return Err(format!("beadtrack.width_tolerance must be ≥ 1, got {}", self.width_tolerance));
        }
        if !(self.learn_rate.is_finite() && (0.0..=1.0).contains(&self.learn_rate)) {
            return Err(format!("beadtrack.learn_rate must be in 0..1, got {}", self.learn_rate));
        }
        if self.slice_px.is_nan() || self.slice_px < 0.5 {
            return Err(format!("beadtrack.slice_px must be at least 0.5, got {}", self.slice_px));
        }
        if self.search_step_mm != 0.0 && self.search_step_mm < 0.1 {
            return Err(format!(
                "beadtrack.search_step_mm must be 0 (automatic) or at least 0.1, got {}",
                self.search_step_mm
            ));
        }
        if self.min_samples < 3 {
            return Err(format!("beadtrack.min_samples must be at least 3, got {}", self.min_samples));
        }
        if self.max_images == 0 {
            return Err("beadtrack.max_images must be at least 1".into());
        }
        Ok(())
    }
}

/// What the tracker is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackMode {
    /// Following the bead.
    Track,
    /// Searching for a lost bead.
    Search,
}

/// The tracker's state after a frame, for the run log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackState {
    /// Following the bead, or searching for it.
    pub mode: TrackMode,
    /// Heading of the bead at the camera (degrees, workobject).
    pub heading_deg: f64,
    /// Curvature (1/mm, positive turning left).
    pub curvature_per_mm: f64,
    /// Standard deviation of the bead's lateral position at the camera (mm).
    pub lateral_sigma_mm: f64,
    /// The learned bead width (mm).
    pub width_mm: f64,
    /// The learned ridge contrast (grey levels).
    pub contrast: f64,
    /// The bead axis point nearest the camera (workobject mm).
    #[serde(default)]
    pub axis_mm: [f64; 2],
}

/// How much a candidate that starts under the camera outweighs one that
/// does not, in the first frame's choice (see [`BeadTracker::acquire`]).
const START_WEIGHT: f64 = 10.0;

/// How far from the camera, along or across a run of samples, a crater
/// counts as abreast of it (mm): 2 mm and a bead width.
fn abreast_mm(width_mm: f64) -> f64 {
    2.0 + width_mm
}

/// The run of samples through the camera on the first frame: its ends'
/// arc lengths and what each is (a crater, where the bead gives way to
/// plate, or cut by the view's border, the lamp or the table).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RunEnds {
    s_lo: f64,
    s_hi: f64,
    /// Where the bead gives way to plate past `s_hi`, when it does (a crater).
    ahead_tip: Option<f64>,
    /// The same past `s_lo`.
    behind_tip: Option<f64>,
    lo_nearer_border: bool,
}

impl RunEnds {
    /// The first-image rule (thesis 4.2.3), read from the image: ahead is
    /// the end that goes on (is cut); with both cut, the end nearer the
    /// border (the thesis's rule); with both craters, the one farther from
    /// the camera (it started at the other). True when that is behind.
    ///
    /// Before the tips, the camera's place: it was put at the start, so a
    /// run that ends abreast of it (within 2 mm and a bead width) on one
    /// side and goes on for two widths more on the other starts there,
    /// tip or no tip (a crater near a brighter table reads as no tip; a
    /// crater at a plate edge reads as cut: random 5-0139, whose 16.6 mm
    /// run up to a gap fell short of the three widths once asked).
    fn ahead_is_behind(&self, width_mm: f64) -> bool {
        let (near, far) = (abreast_mm(width_mm), 2.0 + 3.0 * width_mm);
        if self.s_hi.abs() <= near && -self.s_lo >= far {
            return true;
        }
        if self.s_lo.abs() <= near && self.s_hi >= far {
            return false;
        }
        match (self.ahead_tip.is_some(), self.behind_tip.is_some()) {
            (false, true) => false,
            (true, false) => true,
            (false, false) => self.lo_nearer_border,
            (true, true) => self.s_lo.abs() > self.s_hi.abs(),
        }
    }

    /// Whether, oriented by [`RunEnds::ahead_is_behind`], the run starts at
    /// a crater abreast of the camera (within 2 mm and a bead width along
    /// the run; the acquisition checks across it) and goes on at least
    /// `min_run_mm` and three widths.
    ///
    /// The crater's place is its tip's, where the bead gives way to plate,
    /// when that is within 2 mm and a width of the run's last sample: a
    /// crater's rounded end still reads as ridge past its tip (1-0069: the
    /// tip 4.3 mm from the camera, the last sample 5.7, past the 5.0 allowed,
    /// and a coarse, faint chain over the crater alone took the start
    /// instead). A tip farther from the run, past a space, is not its
    /// crater, and the run's last sample stands in for it, as before
    /// (10-0148: a run from 10.8 mm on, a tip at 4.6).
    fn starts_at_camera(&self, width_mm: f64, min_run_mm: f64) -> bool {
        let (start_tip, run_end) =
            if self.ahead_is_behind(width_mm) { (self.ahead_tip, self.s_hi) } else { (self.behind_tip, self.s_lo) };
        let crater = start_tip.map(|tip| if (tip - run_end).abs() <= abreast_mm(width_mm) { tip } else { run_end });
        crater.is_some_and(|s| s.abs() <= abreast_mm(width_mm))
            && self.s_hi - self.s_lo >= min_run_mm.max(3.0 * width_mm)
    }
}

/// Keeps, of the sorted arc lengths `along`, those in runs of at least
/// `min_run` whose neighbours are at most `gap` apart.
fn keep_runs(along: &mut Vec<f64>, gap: f64, min_run: usize) {
    let n = along.len();
    let mut keep = 0;
    let mut start = 0;
    for i in 0..=n {
        if i == n || (i > start && along[i] - along[i - 1] > gap) {
            if i - start >= min_run {
                for k in start..i {
                    along[keep] = along[k];
                    keep += 1;
                }
            }
            start = i;
        }
    }
    along.truncate(keep);
}

/// A chain measured across: its width (px), crest and flank levels.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Measured {
    width_px: f64,
    top: f64,
    base: f64,
}

/// One bead sample of a frame.
#[derive(Debug, Clone, Copy)]
struct Sample {
    mm: [f64; 2],
    px: Point2,
    width_mm: f64,
    contrast: f64,
    top: f64,
    base: f64,
}

/// One frame read across the predicted axis.
#[derive(Debug, Default, Clone)]
struct Reading {
    samples: Vec<Sample>,
    /// Profiles taken inside the image.
    profiles: usize,
    /// The farthest profile inside the image, ahead (workobject mm).
    view_end_mm: Option<[f64; 2]>,
    width_rejected: usize,
    contrast_rejected: usize,
    steps: usize,
}

impl Reading {
    /// Empty, keeping the memory of `samples`.
    fn reset(&mut self) {
        let mut samples = std::mem::take(&mut self.samples);
        samples.clear();
        *self = Reading { samples, ..Reading::default() };
    }
}

/// Per-frame memory of [`BeadTracker::step_into`] beyond `read`'s, kept
/// between frames so that a frame allocates nothing once warm (issue #9).
#[derive(Debug, Clone, Default)]
struct StepBuffers {
    /// The reading along the prediction, and the one of an acquisition.
    predicted: Reading,
    acquired: Reading,
    work: Work,
}

#[derive(Debug, Clone, Default)]
struct Work {
    points: Vec<[f64; 2]>,
    samples: Vec<Sample>,
    along: Vec<f64>,
    values: Vec<f64>,
    fit: ArcFit,
    fit_scratch: FitScratch,
}

impl Work {
    /// The median of `f` over `samples`.
    fn median_of(values: &mut Vec<f64>, samples: &[Sample], f: impl Fn(&Sample) -> f64) -> f64 {
        values.clear();
        values.extend(samples.iter().map(f));
        if values.is_empty() { f64::NAN } else { median_in(values) }
    }
}

#[derive(Debug, Clone)]
struct Search {
    waypoints: Vec<[f64; 2]>,
    next: usize,
    last_good: [f64; 2],
    /// The farthest bead seen: only bead beyond it is a way on.
    frontier: [f64; 2],
    /// A probe past an end seen in view: the search gives up at the end.
    at_end: bool,
}

/// The geometry of one frame: workobject mm ↔ pixels of the median image.
struct View<'a> {
    calib: &'a Calibration,
    pose: Pose,
    centre: Point2,
    roi: Point2,
    /// The crop's far corner (exclusive), full-frame pixels.
    roi_end: Point2,
    w: f64,
    h: f64,
}

impl View<'_> {
    fn to_px(&self, p: [f64; 2]) -> Point2 {
        let o = self.calib.workobject_to_image(p[0] - self.pose.x_mm, p[1] - self.pose.y_mm, self.pose.theta_deg);
        self.centre.add(Point2::new(o[0], o[1]))
    }
    fn to_mm(&self, p: Point2) -> [f64; 2] {
        let o = self.calib.image_to_workobject(p.x - self.centre.x, p.y - self.centre.y, self.pose.theta_deg);
        [self.pose.x_mm + o[0], self.pose.y_mm + o[1]]
    }
    fn dir_px(&self, d: [f64; 2]) -> Point2 {
        let o = self.calib.workobject_to_image(d[0], d[1], self.pose.theta_deg);
        let n = o[0].hypot(o[1]).max(1e-12);
        Point2::new(o[0] / n, o[1] / n)
    }
    /// Distance of `p` from the edge of the crop, where pixels are read.
    fn border(&self, p: Point2) -> f64 {
        (p.x - self.roi.x).min(p.y - self.roi.y).min(self.roi_end.x - 1.0 - p.x).min(self.roi_end.y - 1.0 - p.y)
    }
}

/// Most slices either side of the camera, and most search waypoints.
const MAX_SLICES: i64 = 2000;
const MAX_WAYPOINTS: usize = 400;

/// `1, 2, ... ` times `step` up to `limit`, at most `MAX_WAYPOINTS`.
fn multiples(step: f64, limit: f64) -> impl Iterator<Item = f64> {
    let n =
        if step > 0.0 && limit.is_finite() { ((limit / step + 1e-9).floor() as usize).min(MAX_WAYPOINTS) } else { 0 };
    (1..=n).map(move |i| i as f64 * step)
}

/// The frame's ridge chains in order of preference as the bead: strength ×
/// √length (measured: contrast × √(width × length), what a matched filter
/// sees of it), discounted by distance from the camera over a reach of 1 mm
/// plus half the chain's width (its measured width, else its scale; during
/// a search, a third of the view). With `measured`, a chain no profile
/// confirmed ranks last.
fn rank_chains(
    chains: &[RidgeChain],
    view: &View,
    mm_per_px: f64,
    searching: bool,
    measured: Option<&[Option<Measured>]>,
    texture: &[bool],
) -> Vec<usize> {
    let centre = view.centre.sub(view.roi);
    let width = |i: usize| measured.and_then(|w| w[i]).map(|m| m.width_px);
    let mut scored: Vec<(usize, f64)> = chains
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let d_mm = c.nearest(centre).map_or(f64::INFINITY, |(_, d)| d) * mm_per_px;
            let w_px = width(i).unwrap_or(c.scale_px);
            let reach = if searching { view.w.min(view.h) * mm_per_px / 3.0 } else { 1.0 + 0.5 * w_px * mm_per_px };
            // Measured, a chain's weight is what a matched filter sees of
            // it: its contrast over √(width × length).
            let weight = match measured.and_then(|ms| ms[i]) {
                Some(mc) => (mc.top - mc.base).max(0.0) * (mc.width_px * c.length_px).sqrt(),
                None => c.strength * c.length_px.sqrt(),
            };
            let mut score = weight * (-d_mm / reach).exp();
            if measured.is_some() && width(i).is_none() {
                score *= 1e-3;
            }
            if texture.get(i).copied().unwrap_or(false) {
                score *= 1e-2;
            }
            (i, score)
        })
        .collect();
    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
    scored.into_iter().map(|(i, _)| i).collect()
}

/// Whether chain `i` is one of a periodic texture's ridges (machining
/// stripes, a bead's ripples across it): about its middle point, a chain
/// of like scale and strength runs parallel on each side, at the same
/// spacing. A bead has no such twins: a second bead beside it lies on one
/// side, and scratches cross at random angles and spacings. (The middle:
/// where the bead cuts the stripes, their pieces end abreast of each
/// other, and near the camera none is abreast of another's end.)
fn periodic_texture(chains: &[RidgeChain], i: usize) -> bool {
    let a = &chains[i];
    let Some(mid) = a.points.get(a.points.len() / 2) else { return false };
    let (pa, na) = (mid.point, mid.normal);
    let reach = 6.0 * a.scale_px.max(2.0);
    let (mut left, mut right) = (f64::INFINITY, f64::INFINITY);
    for (j, b) in chains.iter().enumerate() {
        let like = |x: f64, y: f64| x <= 2.0 * y && y <= 2.0 * x;
        if j == i || !like(b.scale_px, a.scale_px) || !like(b.strength, a.strength) {
            continue;
        }
        let Some((j0, _)) = b.nearest(pa) else { continue };
        let (pb, nb) = (b.points[j0].point, b.points[j0].normal);
        let (dx, dy) = (pb.x - pa.x, pb.y - pa.y);
        let perp = dx * na.x + dy * na.y;
        let along = -dx * na.y + dy * na.x;
        // Parallel within 10°, abreast, and within a few widths.
        if (nb.x * na.x + nb.y * na.y).abs() < 0.985
            || along.abs() > 0.25 * perp.abs()
            || perp.abs() > reach
            || perp.abs() < a.scale_px
        {
            continue;
        }
        if perp > 0.0 {
            right = right.min(perp);
        } else {
            left = left.min(-perp);
        }
    }
    left.is_finite() && right.is_finite() && left <= 1.33 * right && right <= 1.33 * left
}

/// The narrowest bead acquired (half-height width, px): beads are at least
/// 4 px wide; a thinner ridge is a scratch or machining.
const MIN_BEAD_PX: f64 = 3.0;
/// The log's note for a sharp turn found before a dark zone.
const BEFORE_DARK: &str = "corner before a dark zone";
/// A ridge across one slice: (offset mm, width mm, contrast, top, base).
type Candidate = (f64, f64, f64, f64, f64);

/// Memory of [`BeadTracker::read`], kept between frames.
#[derive(Debug, Clone, Default)]
struct ReadBuffers {
    features: Vec<beadtrack_vision::profile::ProfileFeature>,
    /// The ridges of every slice, slice after slice.
    ridges: Vec<Candidate>,
    /// Per slice: the point on the arc, its normal, and its ridges' range.
    slices: Vec<([f64; 2], [f64; 2], std::ops::Range<usize>)>,
    contrasts: Vec<f64>,
}

/// Memory of the end, corner and branch tests, kept between frames.
#[derive(Debug, Clone, Default)]
struct ShapeBuffers {
    prof: Vec<(f64, f64)>,
    smooth: Vec<f64>,
    crown: Vec<f64>,
    segments: SegmentScratch,
    found: Vec<beadtrack_vision::profile::ProfileFeature>,
    hits: Vec<[f64; 2]>,
    best: Vec<[f64; 2]>,
}

/// A bead's crest and flank levels, as read near its last samples.
#[derive(Debug, Clone, Copy)]
struct BeadLevels {
    top: f64,
    base: f64,
    /// The least contrast of more of this bead.
    min_contrast: f64,
    /// How far a ridge's crest and flanks may lie from the bead's.
    tol: f64,
}

impl BeadLevels {
    /// A ridge on the same plate with the bead's levels: its crest near the
    /// bead's, its flanks on the same plate. Its contrast is its crest over
    /// its flanks' mean (`height`): a leg along a shadow's border or a
    /// lamp's falloff keeps it, where `min(c - l, c - r)` loses the ramp.
    fn on_plate(&self, f: &ProfileFeature) -> bool {
        f.height >= self.min_contrast && (f.top - self.top).abs() <= self.tol && (f.base - self.base).abs() <= self.tol
    }
}

/// The beadtrack tracker.
#[derive(Debug, Clone)]
pub struct BeadTracker {
    cfg: BeadConfig,
    calib: Calibration,
    ridge: RidgeScratch,
    profile: ProfileScratch,
    line: Vec<f32>,
    /// Per-frame buffers of `read`, reused.
    read_buf: ReadBuffers,
    /// Per-frame buffers of the step, reused.
    bufs: StepBuffers,
    /// The waypoints of the last search, kept for the next one's.
    spare_waypoints: Vec<[f64; 2]>,
    images: usize,
    travelled_mm: f64,
    filter: Option<BeadFilter>,
    width_mm: f64,
    contrast: f64,
    /// This frame's stretch: the counts at level 0 and the counts a level.
    stretch_counts: (f64, f64),
    rejected_in_row: usize,
    search: Option<Search>,
    last_good: Option<[f64; 2]>,
    /// The farthest bead sample of the last good frame.
    frontier: Option<[f64; 2]>,
    /// Where the bead was last lost: losing it there again ends the search.
    lost_at: Option<[f64; 2]>,
    /// The direction to go on the first frame, when the caller knows it.
    initial_heading_rad: Option<f64>,
    /// Moves sent that the reported pose does not show yet (a lagging robot).
    pending: std::collections::VecDeque<([f64; 2], usize)>,
    last_pose: Option<[f64; 2]>,
    /// Where the camera will be once the pending moves land.
    expected: [f64; 2],
    /// Where the camera's foot has been on the bead, and its last foot point.
    track: Track,
    track_foot: Option<[f64; 2]>,
    /// The camera's foot's advance along the bead since the start (mm).
    progress_mm: f64,
    shape: ShapeBuffers,
    /// The bead's end once seen (workobject mm), and how many frames agreed.
    end_seen: Option<([f64; 2], u32)>,
    /// The last tip seen where the bead gave way to something dark, and the
    /// travel then: a fixed occluder (a plate edge) or one that moves with
    /// the camera (the lamp).
    occluded_tip: Option<([f64; 2], f64)>,
    /// The corner the last move went to: arrived there, the new leg is read
    /// too.
    corner_next: Option<Corner>,
    /// The last corner turned at (vertex, the new leg's heading): the old
    /// leg behind it is no sample of the new one.
    vertex_behind: Option<([f64; 2], f64)>,
    /// The last junction seen where the bead ends on another (a T).
    junction_at: Option<[f64; 2]>,
    /// The last gap probe saw bead past the tip, in line, where the view's
    /// edge cut it short of a far side: worth a look past the end.
    gap_at_border: bool,
}

/// How many of `samples` lie within `reach_mm` of arc length `s` along
/// `arc`, and their median lateral offset from it (mm; NaN if none), with
/// `values` as scratch.
fn lateral_near(arc: &Arc, samples: &[Sample], s: f64, reach_mm: f64, values: &mut Vec<f64>) -> (usize, f64) {
    values.clear();
    values.extend(samples.iter().filter_map(|sm| {
        let (a, lat) = arc.locate(sm.mm);
        ((a - s).abs() <= reach_mm).then_some(lat)
    }));
    let lat = if values.is_empty() { f64::NAN } else { median_in(values) };
    (values.len(), lat)
}

/// The way on from `tip` (the bead heading `heading_rad` there) straight to
/// `far`, the last point seen of what lies past it, as a corner at the tip.
fn corner_toward(tip: [f64; 2], heading_rad: f64, far: [f64; 2]) -> Corner {
    let (dx, dy) = (far[0] - tip[0], far[1] - tip[1]);
    let l = dx.hypot(dy).max(1e-9);
    let u = [dx / l, dy / l];
    let t = [heading_rad.cos(), heading_rad.sin()];
    let turn = (t[0] * u[1] - t[1] * u[0]).atan2(t[0] * u[0] + t[1] * u[1]);
    Corner { at_mm: tip, heading_rad: u[1].atan2(u[0]), turn_rad: turn, seen_mm: dx * u[0] + dy * u[1] }
}

/// The total-least-squares line through `pts`: their centroid, and its
/// direction (either way).
fn line_fit(pts: &[[f64; 2]]) -> ([f64; 2], [f64; 2]) {
    let n = pts.len().max(1) as f64;
    let c = [pts.iter().map(|p| p[0]).sum::<f64>() / n, pts.iter().map(|p| p[1]).sum::<f64>() / n];
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let ang = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    (c, [ang.cos(), ang.sin()])
}

/// The largest distance of `pts` from their total-least-squares line (mm);
/// 0 for fewer than two.
fn line_residual(pts: &[[f64; 2]]) -> f64 {
    if pts.len() < 2 {
        return 0.0;
    }
    let (c, d) = line_fit(pts);
    pts.iter().map(|p| ((p[0] - c[0]) * d[1] - (p[1] - c[1]) * d[0]).abs()).fold(0.0, f64::max)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    median_in(&mut v)
}

impl BeadTracker {
    /// A tracker; the calibration must be valid.
    pub fn new(cfg: BeadConfig, calib: Calibration) -> BeadTracker {
        BeadTracker {
            cfg,
            calib,
            ridge: RidgeScratch::default(),
            profile: ProfileScratch::default(),
            line: Vec::new(),
            read_buf: ReadBuffers::default(),
            bufs: StepBuffers::default(),
            spare_waypoints: Vec::new(),
            images: 0,
            travelled_mm: 0.0,
            filter: None,
            width_mm: f64::NAN,
            contrast: f64::NAN,
            stretch_counts: (0.0, 1.0),
            rejected_in_row: 0,
            search: None,
            last_good: None,
            lost_at: None,
            frontier: None,
            initial_heading_rad: None,
            pending: std::collections::VecDeque::new(),
            last_pose: None,
            expected: [0.0, 0.0],
            track: Track::default(),
            track_foot: None,
            progress_mm: 0.0,
            shape: ShapeBuffers::default(),
            end_seen: None,
            occluded_tip: None,
            corner_next: None,
            vertex_behind: None,
            junction_at: None,
            gap_at_border: false,
        }
    }

    /// Forgets the bead and the run, keeping the configuration, the
    /// calibration, the initial heading and the memory of the per-frame
    /// buffers: a cell that tracks bead after bead reuses one tracker.
    pub fn reset(&mut self) {
        let fresh = BeadTracker::new(self.cfg.clone(), self.calib.clone());
        let (ridge, profile, line) =
            (std::mem::take(&mut self.ridge), std::mem::take(&mut self.profile), std::mem::take(&mut self.line));
        let (read_buf, bufs, mut pending) =
            (std::mem::take(&mut self.read_buf), std::mem::take(&mut self.bufs), std::mem::take(&mut self.pending));
        let mut spare_waypoints = std::mem::take(&mut self.spare_waypoints);
        let mut track = std::mem::take(&mut self.track);
        track.clear();
        let shape = std::mem::take(&mut self.shape);
        if let Some(s) = self.search.take() {
            spare_waypoints = s.waypoints;
        }
        pending.clear();
        *self = BeadTracker {
            ridge,
            profile,
            line,
            read_buf,
            bufs,
            pending,
            spare_waypoints,
            track,
            shape,
            initial_heading_rad: self.initial_heading_rad,
            ..fresh
        };
    }

    /// Outside a search, true; during one, whether `r` holds bead beyond the
    /// farthest seen: the bead behind is the one that was lost.
    fn beyond_frontier(&self, arc: &Arc, r: &Reading) -> bool {
        let Some(frontier) = self.search.as_ref().map(|s| s.frontier) else { return true };
        let (s_front, _) = arc.locate(frontier);
        // Bead the camera has passed before is not a way on either (a bead
        // that closes on itself, found again past its end).
        let before = self.progress_mm - 2.0 * self.cfg.end_confirm_mm;
        r.samples
            .iter()
            .any(|s| arc.locate(s.mm).0 > s_front + self.cfg.end_confirm_mm && !self.track.seen_before(s.mm, before))
    }

    /// Sets the direction of travel on the first frame (degrees in the
    /// workobject, from +x towards +y); by default the bead's end nearest the
    /// image border is ahead (the camera starts at the bead's start).
    pub fn with_initial_heading(mut self, heading_deg: f64) -> BeadTracker {
        self.initial_heading_rad = heading_deg.is_finite().then(|| heading_deg.to_radians());
        self
    }

    /// The configuration.
    pub fn config(&self) -> &BeadConfig {
        &self.cfg
    }

    /// Whether the next frame may need the bead mask: the first frame, and
    /// during a search. Otherwise only the median image is read.
    pub fn acquiring(&self) -> bool {
        self.filter.is_none() || self.search.is_some()
    }

    fn window_mm(&self) -> f64 {
        match self.cfg.policy {
            BeadPolicy::History => self.cfg.window_mm,
            _ => self.cfg.multi_window_mm.max(self.cfg.window_mm),
        }
    }

    /// Reads the frame across `arc`, with a search region `window_mm` wide
    /// beyond three standard deviations of `filter` (when given).
    fn read(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        filter: Option<&BeadFilter>,
        window_mm: f64,
        r: &mut Reading,
    ) {
        let m = self.calib.mm_per_px;
        let slice_mm = self.cfg.slice_px * m;
        let width_px = self.width_mm / m;
        let tol = self.cfg.width_tolerance;
        let reach = (view.w.hypot(view.h) * m) * 0.75;
        let ReadBuffers { features: found, ridges, slices, contrasts } = &mut self.read_buf;
        slices.clear();
        ridges.clear();
        r.reset();
        // Slices along a circle stop half-way round it, either way.
        let k_abs = arc.curvature_per_mm.abs();
        let reach = if k_abs > 0.0 { reach.min(std::f64::consts::PI / k_abs) } else { reach };
        let n_slices = ((reach / slice_mm).ceil() as i64).clamp(0, MAX_SLICES);
        for k in -n_slices..=n_slices {
            let s = k as f64 * slice_mm;
            let p = arc.point_at(s);
            let px = view.to_px(p);
            if view.border(px) < self.cfg.end_margin_px {
                continue;
            }
            r.profiles += 1;
            r.view_end_mm = Some(p);
            let normal = arc.normal_at(s);
            let npx = view.dir_px(normal);
            let sigma = filter.map(|f| f.lateral_sigma_at(s)).unwrap_or(0.0);
            let half_mm = (window_mm + 3.0 * sigma).min(0.5 * view.w.min(view.h) * m);
            // A wide bead is sampled coarser: about 12 samples across it.
            let step = (width_px / 12.0).clamp(1.0, 8.0);
            let n = (((half_mm / m) + 1.5 * width_px) / step + 4.0).ceil() as usize;
            sample_line(img, px.sub(view.roi), npx, n, step, &mut self.line);
            features_into(&self.line, width_px / step, self.cfg.min_contrast, &mut self.profile, found);
            let first = ridges.len();
            for f in found.iter() {
                let off_mm = (f.position - n as f64) * step * m;
                if off_mm.abs() > half_mm {
                    continue;
                }
                match f.kind {
                    FeatureKind::Step => r.steps += 1,
                    FeatureKind::Ridge => {
                        let wmm = f.width * step * m;
                        if !(wmm <= self.width_mm * tol && wmm >= self.width_mm / tol) {
                            r.width_rejected += 1;
                        } else {
                            ridges.push((off_mm, wmm, f.contrast, f.top, f.base));
                        }
                    }
                }
            }
            slices.push((p, normal, first..ridges.len()));
        }
        // The contrast a ridge needs: a fraction of the learned contrast, or
        // of this frame's typical ridge when the whole frame is fainter (the
        // global stretch changes when a dark zone enters the view).
        contrasts.clear();
        contrasts.extend(ridges.iter().map(|c| c.2));
        let frame_typical = if contrasts.is_empty() {
            f64::INFINITY
        } else {
            contrasts.sort_unstable_by(f64::total_cmp);
            contrasts[contrasts.len() / 2]
        };
        let reference = if self.contrast.is_finite() { self.contrast.min(frame_typical) } else { frame_typical };
        let min_contrast = self.cfg.min_contrast.max(self.cfg.contrast_fraction * reference);
        for (p, normal, range) in slices.iter() {
            let (p, normal) = (*p, *normal);
            let all = &ridges[range.clone()];
            let kept = || all.iter().copied().filter(|c| c.2 >= min_contrast);
            r.contrast_rejected += all.len() - kept().count();
            // Offsets are along the image normal, which is the arc's left normal.
            let chosen = match self.cfg.policy {
                BeadPolicy::History => kept().min_by(|a, b| a.0.abs().total_cmp(&b.0.abs())),
                BeadPolicy::Left => kept().max_by(|a, b| a.0.total_cmp(&b.0)),
                BeadPolicy::Right => kept().min_by(|a, b| a.0.total_cmp(&b.0)),
                BeadPolicy::Midline => {
                    let lo = kept().min_by(|a, b| a.0.total_cmp(&b.0));
                    let hi = kept().max_by(|a, b| a.0.total_cmp(&b.0));
                    lo.zip(hi).map(|(a, b)| (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1), a.2.min(b.2), a.3, a.4))
                }
            };
            if let Some((off, wmm, contrast, top, base)) = chosen {
                let mm = [p[0] + off * normal[0], p[1] + off * normal[1]];
                r.samples.push(Sample { mm, px: view.to_px(mm), width_mm: wmm, contrast, top, base });
            }
        }
    }

    /// Finds the bead without a prediction (issue #23): the frame's ridge
    /// chains ([`beadtrack_vision::ridge`]), ranked by strength and nearness
    /// to the camera, the best confirmed by profiles. `prefer` is a heading
    /// to keep (a search); without it the first-image rule decides which
    /// way is ahead.
    fn acquire(&mut self, stages: &StageImages, view: &View, prefer: Option<f64>, r: &mut Reading) -> Option<Arc> {
        let img = &stages.median;
        let t0 = std::time::Instant::now();
        let mut chains = ridge_chains(img, &RidgeConfig::default(), &mut self.ridge);
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!("TIME ridge_chains {:.2} ms, {} chains", t0.elapsed().as_secs_f64() * 1e3, chains.len());
        }
        let m = self.calib.mm_per_px;
        let centre = view.centre.sub(view.roi);
        // The strongest few near the camera, measured across.
        let first = rank_chains(&chains, view, m, prefer.is_some(), None, &[]);
        // Of those, the ridges of a periodic texture rank last.
        let mut texture = vec![false; chains.len()];
        for &i in first.iter().take(8) {
            texture[i] = periodic_texture(&chains, i);
        }
        let mut widths = vec![None; chains.len()];
        // A ridge wider than any weld is the plate between dark zones.
        let widest_px = self.cfg.max_width_mm / m;
        for &i in first.iter().take(8) {
            let (i0, _) = chains[i].nearest(centre)?;
            widths[i] = self.measure_width(img, &chains[i], i0).filter(|w| w.width_px <= widest_px);
        }
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!("TIME measured {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
        let order = rank_chains(&chains, view, m, prefer.is_some(), Some(&widths), &texture);
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!("TIME ranked {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
        if tracing::enabled!(tracing::Level::TRACE) {
            for &i in order.iter().take(20) {
                let c = &chains[i];
                let pts: Vec<[f64; 2]> =
                    c.points.iter().map(|p| [p.point.x + view.roi.x, p.point.y + view.roi.y]).collect();
                let (mw, mt, mb) = widths[i].map_or((-1.0, -1.0, -1.0), |w| (w.width_px, w.top, w.base));
                tracing::trace!(
                    "CHAIN {{\"rank\": {i}, \"level\": {}, \"scale\": {:.1}, \"width\": {mw:.1}, \"top\": {mt:.1}, \"base\": {mb:.1}, \"strength\": {:.1}, \"response\": {:.2}, \"len\": {:.0}, \"texture\": {}, \"pts\": {:?}}}",
                    c.level,
                    c.scale_px,
                    c.strength,
                    c.response,
                    c.length_px,
                    texture[i],
                    pts
                );
            }
        }
        if prefer.is_some() {
            // A search: the first candidate the profiles confirm.
            for &i in order.iter().take(3) {
                let Some(w) = widths[i] else { continue };
                if let Some((arc, _)) = self.try_chain(&chains[i], w.width_px, stages, view, prefer, r) {
                    return Some(arc);
                }
            }
            return None;
        }
        // The first frame: the camera was put at the bead's start. Of the
        // strongest few candidates the profiles confirm, one whose run of
        // samples starts at a crater under the camera is the bead; among
        // those (or, without one, among all) the best read: samples (but
        // the shorter side's) × contrast × nearness to the camera. (A plate strip between dark
        // table, a lamp's edge region or a clamp's are ridges too, but
        // nothing starts under the camera.)
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!("TIME before tries {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
        let learned = (self.width_mm, self.contrast);
        let mut best: Option<(usize, bool, f64)> = None;
        // (A periodic texture's ridges only when nothing else is there.)
        let mut tries: Vec<usize> = order.iter().copied().filter(|&i| !texture[i]).take(4).collect();
        if tries.is_empty() {
            tries.extend(order.iter().copied().take(4));
        }
        let (mut k, mut ray_tried) = (0, false);
        let mut read_arcs: Vec<(Arc, f64)> = Vec::with_capacity(5);
        while k < tries.len() || !ray_tried {
            if k == tries.len() {
                // None starts under the camera, where it was put: the bead
                // runs out from under it, so a ray that profiles follow
                // from the camera is a candidate too (a wide bead short in
                // view, its ripples ridges across it, may be no chain at its
                // own scale).
                ray_tried = true;
                if best.is_some_and(|(_, start, _)| start) {
                    break;
                }
                if let Some((c, w)) = self.ray_from_camera(img, view) {
                    let w = Some(w).filter(|w| w.width_px <= widest_px);
                    tries.push(chains.len());
                    chains.push(c);
                    widths.push(w);
                }
                continue;
            }
            let i = tries[k];
            k += 1;
            // A bead is at least 4 px wide (half-height widths read about a
            // tenth less); a thinner ridge is a scratch or a machining mark.
            let Some(w) = widths[i].filter(|w| w.width_px >= MIN_BEAD_PX) else { continue };
            let tried = self.try_chain(&chains[i], w.width_px, stages, view, None, r);
            (self.width_mm, self.contrast) = learned;
            let Some((arc, start)) = tried else { continue };
            // The ray on a bead a chain holds, read at its width, and no
            // start either: the chain's points place it better than the
            // ray's grid of headings. (A chain along a bead's crown or a
            // ripple reads a narrower ridge than the bead: random 2-0119, a
            // 4.5 mm bead read 1.9 mm by its chain.)
            let half_mm = 0.5 * w.width_px * m;
            let tol = self.cfg.width_tolerance;
            let same = |(a, h): &(Arc, f64)| {
                (a.heading_rad - arc.heading_rad).sin().abs() <= 20f64.to_radians().sin()
                    && a.locate(arc.origin_mm).1.abs() <= h.max(half_mm)
                    && half_mm <= tol * h
                    && *h <= tol * half_mm
            };
            if ray_tried && !start && read_arcs.iter().any(same) {
                continue;
            }
            read_arcs.push((arc, half_mm));
            // The camera was put on the bead: a farther candidate reads
            // worse, and one with the camera off its toe far worse (a plate
            // strip's axis far off is not near for being wide).
            let d_mm = chains[i].nearest(centre).map_or(f64::INFINITY, |(_, d)| d) * m;
            let reach = 1.0 + 0.5 * w.width_px * m;
            let off_toe_mm = (d_mm - 0.5 * w.width_px * m).max(0.0);
            // A start under the camera: its crater within 2 mm and a width
            // of the camera across the run too, not only along it (a run
            // 30 mm off that starts abreast of the camera is another bead,
            // or a scratch).
            let start = start && arc.locate([view.pose.x_mm, view.pose.y_mm]).1.abs() <= abreast_mm(w.width_px * m);
            // And at its start: the bead goes on to one side of the camera
            // (or both, where it closes on itself), and the shorter side past
            // the start crater's reach does not count: a ridge through the
            // view (a plate strip, a machining groove, a lamp's edge) gains
            // nothing from running both ways.
            let band = 1.0 + 0.5 * w.width_px * m;
            let (mut fore, mut aft) = (0usize, 0usize);
            for sm in &r.samples {
                let (a, _) = arc.locate(sm.mm);
                fore += usize::from(a > band);
                aft += usize::from(a < -band);
            }
            let quality = (r.samples.len() - fore.min(aft)) as f64
                * median(r.samples.iter().map(|s| s.contrast).collect())
                * (-d_mm / reach - off_toe_mm / 1.5).exp();
            if tracing::enabled!(tracing::Level::TRACE) {
                tracing::trace!(
                    "TRY chain {i} width {:.1} start {start} samples {} quality {quality:.0} contrast {:.1} d_mm {d_mm:.2} fore {fore} aft {aft}",
                    w.width_px,
                    r.samples.len(),
                    median(r.samples.iter().map(|s| s.contrast).collect())
                );
            }
            // A start under the camera weighs ten times, no more: a bead
            // whose start crater reads as no tip (its run ends abreast of
            // the camera) reads a hundred times better than a lamp's edge
            // with a "start" (random 11-0106: 1169 against 7, and the
            // edge was taken). Any weight from 3 to 100 gained 3 to 6 of
            // 3400 plates over a start that always wins.
            let weighed = |start: bool, q: f64| if start { START_WEIGHT * q } else { q };
            if best.is_none_or(|(_, b_start, b_q)| weighed(start, quality) > weighed(b_start, b_q)) {
                best = Some((i, start, quality));
            }
        }
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!("TIME tries {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
        }
        let (i, _, _) = best?;
        let w = widths[i]?;
        self.try_chain(&chains[i], w.width_px, stages, view, None, r).map(|(arc, _)| arc)
    }

    /// The bead that runs out from under the camera, as a chain: for widths
    /// from 4 px to 70 % of the view and 24 headings, profiles across a ray
    /// from the camera, a half width apart, each showing a ridge of about
    /// that width (half to twice) where the last one was. The longest such
    /// run by contrast × √(width × length), if at least three profiles long.
    fn ray_from_camera(&mut self, img: &Frame<u8>, view: &View) -> Option<(RidgeChain, Measured)> {
        let centre = view.centre.sub(view.roi);
        let (w, h) = (img.width() as f64, img.height() as f64);
        let dim = w.min(h);
        let mut found = std::mem::take(&mut self.read_buf.features);
        let mut best: Option<(f64, RidgeChain, Measured)> = None;
        // One ray's profiles: the ridge points, and (width, top, base) of each.
        let (mut points, mut read) = (Vec::new(), Vec::<[f64; 3]>::new());
        let mut width_px = 4.0f64;
        while width_px <= 0.7 * dim {
            let step = (width_px / 12.0).clamp(0.5, 8.0);
            let n = ((2.5 * width_px) / step + 4.0).ceil() as usize;
            let spacing = (0.5 * width_px).max(3.0);
            let reach = (0.45 * dim).min(8.0 * width_px);
            let n_d = (reach / spacing).floor() as usize;
            for k in 0..24 {
                let theta = k as f64 * std::f64::consts::TAU / 24.0;
                let (u, nrm) = (Point2::new(theta.cos(), theta.sin()), Point2::new(-theta.sin(), theta.cos()));
                let mut off = 0.0;
                points.clear();
                read.clear();
                for j in 0..n_d {
                    let p = centre.add(u.scale((j as f64 + 0.5) * spacing)).add(nrm.scale(off));
                    if p.x < 2.0 || p.y < 2.0 || p.x > w - 3.0 || p.y > h - 3.0 {
                        break;
                    }
                    sample_line(img, p, nrm, n, step, &mut self.line);
                    features_into(&self.line, width_px / step, self.cfg.min_contrast, &mut self.profile, &mut found);
                    let lateral = if j == 0 { 1.5 } else { 0.5 } * width_px;
                    let hit = found
                        .iter()
                        .filter(|f| f.kind == FeatureKind::Ridge)
                        .filter(|f| {
                            let (o, fw) = ((f.position - n as f64) * step, f.width * step);
                            o.abs() <= lateral && fw >= 0.5 * width_px && fw <= 2.0 * width_px
                        })
                        .min_by(|a, b| (a.position - n as f64).abs().total_cmp(&(b.position - n as f64).abs()));
                    let Some(f) = hit else { break };
                    let (o, contrast) = ((f.position - n as f64) * step, f.contrast);
                    read.push([f.width * step, f.top, f.base]);
                    off += o;
                    points.push(beadtrack_vision::ridge::RidgePoint {
                        point: p.add(nrm.scale(o)),
                        normal: nrm,
                        strength: 0.0,
                        contrast: contrast as f32,
                    });
                }
                if points.len() < 3 {
                    continue;
                }
                let contrast = median(points.iter().map(|p| f64::from(p.contrast)).collect());
                let length_px = (points.len() - 1) as f64 * spacing;
                let score = contrast * (width_px * length_px).sqrt();
                if best.as_ref().is_none_or(|(b, _, _)| score > *b) {
                    // As dense as a chain's points (about 2 px apart), for
                    // the arc fitted to them.
                    let mut dense = Vec::with_capacity((length_px / 2.0) as usize + 2);
                    for pair in points.windows(2) {
                        let (a, b) = (pair[0], pair[1]);
                        let k = ((b.point.x - a.point.x).hypot(b.point.y - a.point.y) / 2.0).ceil().max(1.0) as usize;
                        for j in 0..k {
                            let t = j as f64 / k as f64;
                            let point = Point2::new(
                                a.point.x + t * (b.point.x - a.point.x),
                                a.point.y + t * (b.point.y - a.point.y),
                            );
                            dense.push(beadtrack_vision::ridge::RidgePoint { point, ..a });
                        }
                    }
                    dense.push(points[points.len() - 1]);
                    let mid = |k: usize| median(read.iter().map(|r| r[k]).collect());
                    let measured = Measured { width_px: mid(0), top: mid(1), base: mid(2) };
                    let chain = RidgeChain {
                        points: dense,
                        level: 0,
                        scale_px: width_px,
                        length_px,
                        strength: 0.0,
                        contrast,
                        response: 0.0,
                    };
                    best = Some((score, chain, measured));
                }
            }
            width_px *= 2.0;
        }
        self.read_buf.features = found;
        if tracing::enabled!(tracing::Level::TRACE)
            && let Some((score, c, w)) = &best
        {
            let (a, b) = (c.points[0].point, c.points[c.points.len() - 1].point);
            tracing::trace!(
                "RAY scale {:.1} width {:.1} points {} score {score:.0} contrast {:.1} heading {:.0}",
                c.scale_px,
                w.width_px,
                c.points.len(),
                c.contrast,
                (b.y - a.y).atan2(b.x - a.x).to_degrees()
            );
        }
        best.map(|(_, c, w)| (c, w))
    }

    /// A chain as the bead: its heading, an arc fitted near the camera, its
    /// width measured across it, and profiles along the arc that confirm it.
    fn try_chain(
        &mut self,
        chain: &RidgeChain,
        width_px: f64,
        stages: &StageImages,
        view: &View,
        prefer: Option<f64>,
        r: &mut Reading,
    ) -> Option<(Arc, bool)> {
        let m = self.calib.mm_per_px;
        let img = &stages.median;
        let px: Vec<Point2> = chain.points.iter().map(|p| p.point.add(view.roi)).collect();
        let mm: Vec<[f64; 2]> = px.iter().map(|&p| view.to_mm(p)).collect();
        let (i0, _) = chain.nearest(view.centre.sub(view.roi))?;
        let width_mm = width_px * m;
        let (a, b) = (mm[0], mm[mm.len() - 1]);
        let mut heading = (b[1] - a[1]).atan2(b[0] - a[0]);
        if let Some(h) = prefer {
            // The chain's direction near the camera, turned to agree with h.
            let (lo, hi) = (i0.saturating_sub(3), (i0 + 3).min(mm.len() - 1));
            if hi > lo {
                heading = (mm[hi][1] - mm[lo][1]).atan2(mm[hi][0] - mm[lo][0]);
            }
            if (heading - h).cos() < 0.0 {
                heading += std::f64::consts::PI;
            }
        }
        // The arc near the camera: the chain within a fraction of the view
        // of its point nearest the camera (a corner farther on is not fitted).
        let reach_mm = (0.3 * view.w.min(view.h) * m).max(4.0 * width_mm);
        let near: Vec<[f64; 2]> =
            mm.iter().copied().filter(|p| (p[0] - mm[i0][0]).hypot(p[1] - mm[i0][1]) <= reach_mm).collect();
        if near.len() < 2 {
            return None;
        }
        let here = [view.pose.x_mm, view.pose.y_mm];
        let reference = Arc { origin_mm: mm[i0], heading_rad: heading, curvature_per_mm: 0.0 };
        let fit = fit_arc(
            &reference,
            &near,
            0.0,
            self.cfg.filter.sample_sigma_mm.max(0.1 * width_mm),
            self.cfg.curvature_span_mm,
        )?;
        let arc = reference.shifted(fit.state[0], fit.state[1], fit.state[2]);
        let (s0, _) = arc.locate(here);
        let arc = Arc { origin_mm: arc.point_at(s0), heading_rad: arc.heading_at(s0), ..arc };
        // The measured width is the prior until profiles learn it.
        let learned = (self.width_mm, self.contrast);
        if !self.width_mm.is_finite() {
            self.width_mm = width_mm;
            self.contrast = 0.0;
        }
        let window = 1.5 * self.width_mm.max(width_mm);
        self.read(img, view, &arc, None, window, r);
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!(
                "CONFIRM width {width_mm:.2} samples {} profiles {} wrong width {} faint {} steps {}",
                r.samples.len(),
                r.profiles,
                r.width_rejected,
                r.contrast_rejected,
                r.steps
            );
        }
        if r.samples.len() < self.cfg.min_samples {
            (self.width_mm, self.contrast) = learned;
            return None;
        }
        let ends = if prefer.is_none() { Some(self.run_ends(img, view, &arc, r)) } else { None };
        if tracing::enabled!(tracing::Level::TRACE)
            && let Some(e) = ends
        {
            tracing::trace!("ENDS {e:?} behind {}", e.ahead_is_behind(self.width_mm));
        }
        let arc = if ends.is_some_and(|e| e.ahead_is_behind(self.width_mm)) {
            // The first-image rule says the bead goes the other way.
            let back = Arc {
                heading_rad: arc.heading_rad + std::f64::consts::PI,
                curvature_per_mm: -arc.curvature_per_mm,
                ..arc
            };
            self.read(img, view, &back, None, window, r);
            if r.samples.len() < self.cfg.min_samples {
                (self.width_mm, self.contrast) = learned;
                return None;
            }
            back
        } else {
            arc
        };
        if !learned.0.is_finite() {
            self.width_mm = median(r.samples.iter().map(|s| s.width_mm).collect());
            self.contrast = median(r.samples.iter().map(|s| s.contrast).collect());
        }
        let starts_here = ends.is_some_and(|e| e.starts_at_camera(self.width_mm, 0.15 * view.w.min(view.h) * m));
        Some((arc, starts_here))
    }

    /// The chain's width across it (px of the median image), measured by
    /// profiles at up to nine points about point `i0`, each read as a ridge
    /// of a guessed width: the chain's scale tells where the bead is, not
    /// how wide (a rounded crown is a ridge at every scale below its
    /// width). A guess too small puts the flanks on the bead and reads a
    /// narrow crown; a guess large enough puts them on the plate and reads
    /// the bead between its half-height edges, the same for any larger
    /// guess. So the guess doubles until the width read stops growing.
    /// `None` if no profile shows a ridge.
    ///
    /// A width over four times the chain's scale is not its bead's (the
    /// ridge levels answer a bead within that, `beadtrack_vision::ridge`):
    /// the profiles have read a wider ridge that holds the chain, a plate
    /// strip or a lamp's band about a scratch or the bead's edge.
    fn measure_width(&mut self, img: &Frame<u8>, chain: &RidgeChain, i0: usize) -> Option<Measured> {
        let widest = 4.0 * chain.scale_px;
        let limit = (0.8 * img.width().min(img.height()) as f64).min(widest);
        let mut guess = (0.5 * chain.scale_px).max(2.0);
        let mut last: Option<Measured> = None;
        while guess <= limit {
            let w = self.width_at_guess(img, chain, i0, guess).filter(|w| w.width_px <= widest);
            match (last, w) {
                (Some(l), Some(w)) if w.width_px <= 1.25 * l.width_px => {
                    return Some(if w.width_px > l.width_px { w } else { l });
                }
                (Some(l), None) => return Some(l),
                (_, w) => last = w.or(last),
            }
            guess *= 2.0;
        }
        last
    }

    /// [`BeadTracker::measure_width`] for one guess: the median width of the
    /// ridges nearest the chain's points (px), `None` if fewer than three.
    fn width_at_guess(&mut self, img: &Frame<u8>, chain: &RidgeChain, i0: usize, guess: f64) -> Option<Measured> {
        let n_pts = chain.points.len();
        let stride = (n_pts / 9).max(1);
        let step = (guess / 12.0).clamp(0.5, 8.0);
        let n = ((2.5 * guess) / step + 4.0).ceil() as usize;
        let mut widths = Vec::with_capacity(9);
        let (mut tops, mut bases) = (Vec::with_capacity(9), Vec::with_capacity(9));
        let mut found = Vec::new();
        let first = i0.saturating_sub(4 * stride);
        for k in (first..n_pts).step_by(stride).take(9) {
            let p = &chain.points[k];
            sample_line(img, p.point, p.normal, n, step, &mut self.line);
            features_into(&self.line, guess / step, self.cfg.min_contrast.min(2.0), &mut self.profile, &mut found);
            if let Some(f) = found
                .iter()
                .filter(|f| f.kind == FeatureKind::Ridge)
                .min_by(|a, b| (a.position - n as f64).abs().total_cmp(&(b.position - n as f64).abs()))
                && (f.position - n as f64).abs() * step <= 0.5 * f.width * step + 2.0
            {
                widths.push(f.width * step);
                tops.push(f.top);
                bases.push(f.base);
            }
        }
        (widths.len() >= 3).then(|| Measured { width_px: median(widths), top: median(tops), base: median(bases) })
    }

    /// The run of samples through the camera along `arc`, and what each of
    /// its ends is: a crater, where the bead gives way to plate, or cut.
    fn run_ends(&mut self, img: &Frame<u8>, view: &View, arc: &Arc, r: &Reading) -> RunEnds {
        let m = self.calib.mm_per_px;
        // The bead's own contrast over its plate, under the camera: samples
        // much fainter are texture the profiles cross in line with it
        // (machining stripes past a start crater: random 2-0120), no run of
        // it. (Over the plate: a bead fading into the lamp's zone is fainter
        // on a darker plate, and still the bead: 7-0011.)
        let reach = (2.0 * self.width_mm).max(1.0);
        let under = median(
            r.samples
                .iter()
                .filter(|s| arc.locate(s.mm).0.abs() <= reach)
                .map(|s| self.relative(s.contrast, s.base))
                .collect(),
        );
        let faintest = if under.is_finite() { self.cfg.contrast_fraction * under } else { f64::NEG_INFINITY };
        let mut along: Vec<f64> = r
            .samples
            .iter()
            .filter(|s| {
                let rel = self.relative(s.contrast, s.base);
                rel >= faintest || rel.is_nan()
            })
            .map(|s| arc.locate(s.mm).0)
            .collect();
        along.sort_unstable_by(f64::total_cmp);
        let near = along.iter().enumerate().min_by(|a, b| a.1.abs().total_cmp(&b.1.abs())).map_or(0, |(i, _)| i);
        let gap = (3.0 * self.cfg.slice_px * m).max(1.5 * self.width_mm);
        let mut lo = near;
        while lo > 0 && along[lo] - along[lo - 1] <= gap {
            lo -= 1;
        }
        let mut hi = near;
        while hi + 1 < along.len() && along[hi + 1] - along[hi] <= gap {
            hi += 1;
        }
        let (s_lo, s_hi) = (along.get(lo).copied().unwrap_or(0.0), along.get(hi).copied().unwrap_or(0.0));
        let top = median(r.samples.iter().map(|s| s.top).collect());
        let base = median(r.samples.iter().map(|s| s.base).collect());
        let room = self.cfg.end_confirm_mm;
        let tip = |past| if let Past::Tip(s) = past { Some(s) } else { None };
        let ahead_tip = tip(self.end_past(img, view, arc, s_hi, 1.0, top, base, room));
        let behind_tip = tip(self.end_past(img, view, arc, s_lo, -1.0, top, base, room));
        let border = |s: f64| view.border(view.to_px(arc.point_at(s)));
        RunEnds { s_lo, s_hi, ahead_tip, behind_tip, lo_nearer_border: border(s_lo) < border(s_hi) }
    }

    fn stop(&self, d: &mut Decision, reason: StopReason) {
        d.action = Action::Stop;
        d.stop = Some(reason);
        d.command = Move::default();
        d.travelled_mm = self.travelled_mm;
    }

    fn state(&self, mode: TrackMode, view: &View) -> Option<TrackState> {
        let f = self.filter.as_ref()?;
        let (s, _) = f.arc.locate([view.pose.x_mm, view.pose.y_mm]);
        Some(TrackState {
            mode,
            heading_deg: f.arc.heading_at(s).to_degrees(),
            curvature_per_mm: f.arc.curvature_per_mm,
            lateral_sigma_mm: f.lateral_sigma_at(s),
            width_mm: self.width_mm,
            contrast: self.contrast,
            axis_mm: f.arc.point_at(s),
        })
    }

    /// Accounts for the moves the reported pose shows since the last frame:
    /// a robot that lags carries out a move some frames after it is sent,
    /// and the next move must start where the pending ones end.
    fn settle(&mut self, here: [f64; 2]) {
        if let Some(last) = self.last_pose {
            let delta = [here[0] - last[0], here[1] - last[1]];
            // The oldest j moves have landed if the pose moved by about their
            // sum (a robot's execution error is far below the tolerance).
            // The best j is the one whose sum the pose is nearest. It counts
            // if the miss is within 30 % of that sum along it (a robot seen
            // mid-move, 70 % there, has not landed) and 50 % across it
            // (execution errors of 10 % and more are common, `eval
            // --faults`), and never under 1 mm: a short correction lands
            // with the robot's absolute error (0.2 mm an axis and more), and
            // a landed move taken for pending makes the next command repeat
            // it. j = 0 is nearer for a robot that has not moved.
            let mut sum = [0.0, 0.0];
            let mut best = (0usize, delta[0].hypot(delta[1]), [0.0, 0.0]);
            for (j, (m, _)) in self.pending.iter().enumerate() {
                sum = [sum[0] + m[0], sum[1] + m[1]];
                let miss = (delta[0] - sum[0]).hypot(delta[1] - sum[1]);
                if miss < best.1 {
                    best = (j + 1, miss, sum);
                }
            }
            let s = best.2[0].hypot(best.2[1]);
            let landed = s > 0.0 && {
                let (ux, uy) = (best.2[0] / s, best.2[1] / s);
                let (mx, my) = (delta[0] - best.2[0], delta[1] - best.2[1]);
                let (along, across) = (mx * ux + my * uy, (mx * uy - my * ux).abs());
                along.abs() <= (0.3 * s).max(1.0) && across <= (0.5 * s).max(1.0)
            };
            if best.0 > 0 && landed {
                self.pending.drain(..best.0);
            }
        }
        // A move the pose never shows is dropped after `max_lag_frames`.
        self.pending.retain_mut(|(_, age)| {
            *age += 1;
            *age <= self.cfg.max_lag_frames + 1
        });
        self.last_pose = Some(here);
        let sum = self.pending.iter().fold([0.0, 0.0], |a, (m, _)| [a[0] + m[0], a[1] + m[1]]);
        self.expected = [here[0] + sum[0], here[1] + sum[1]];
    }

    fn go(&mut self, d: &mut Decision, view: &View, to: [f64; 2]) {
        let mv = [to[0] - self.expected[0], to[1] - self.expected[1]];
        if !(mv[0].is_finite() && mv[1].is_finite()) {
            d.rejected.push("the move is not finite");
            return self.stop(d, StopReason::NoBead);
        }
        if mv[0].hypot(mv[1]) > 1e-6 {
            self.pending.push_back((mv, 0));
        }
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!(
                "GO frame {} to {:.2?} expected {:.2?} mv {:.2?} pending {}",
                self.images,
                to,
                self.expected,
                mv,
                self.pending.len()
            );
        }
        d.increment_mm = mv[0].hypot(mv[1]);
        self.travelled_mm += d.increment_mm;
        d.travelled_mm = self.travelled_mm;
        d.command = Move::new(mv[0], mv[1], 0.0);
        let t = view.to_px(to);
        d.target_px = Some(t);
        d.offset_px = Some(t.sub(view.centre));
    }

    fn search_step(&self, view: &View) -> f64 {
        let step = if self.cfg.search_step_mm > 0.0 {
            self.cfg.search_step_mm
        } else {
            view.w.min(view.h) * self.calib.mm_per_px / 3.0
        };
        // Not below a tenth of a millimetre (a zero-sized view, a broken calibration).
        if step.is_finite() { step.max(0.1) } else { 0.1 }
    }

    /// No bead this frame: coast, spiral, return, stop.
    fn lost(&mut self, d: &mut Decision, view: &View, why: std::fmt::Arguments<'_>) {
        d.rejected.push_fmt(why);
        d.confidence = Some(0.0);
        let here = [view.pose.x_mm, view.pose.y_mm];
        let Some(filter) = self.filter.as_ref() else { return self.stop(d, StopReason::NoBead) };
        if self.search.is_none() {
            let step = self.search_step(view);
            let last_good = self.last_good.unwrap_or(here);
            // Lost again where it was lost before: what was found was not a way on.
            if let Some(prev) = self.lost_at.replace(here)
                && (prev[0] - here[0]).hypot(prev[1] - here[1]) < step
            {
                d.end_estimate_mm = Some(last_good);
                d.rejected.push("lost again where the search began: the bead is lost");
                return self.stop(d, StopReason::NoBead);
            }
            let mut waypoints = std::mem::take(&mut self.spare_waypoints);
            waypoints.clear();
            let (s0, _) = filter.arc.locate(here);
            for s in multiples(step, self.cfg.max_coast_mm) {
                waypoints.push(filter.arc.point_at(s0 + s));
            }
            let (t, n) = {
                let h = filter.arc.heading_at(filter.arc.locate(last_good).0);
                ([h.cos(), h.sin()], [-h.sin(), h.cos()])
            };
            for r in multiples(step, self.cfg.search_radius_mm) {
                for (a, b) in [
                    (1.0, 0.0),
                    (1.0, 1.0),
                    (0.0, 1.0),
                    (-1.0, 1.0),
                    (-1.0, 0.0),
                    (-1.0, -1.0),
                    (0.0, -1.0),
                    (1.0, -1.0),
                ] {
                    waypoints
                        .push([last_good[0] + r * (a * t[0] + b * n[0]), last_good[1] + r * (a * t[1] + b * n[1])]);
                }
            }
            waypoints.truncate(MAX_WAYPOINTS);
            waypoints.push(last_good);
            let frontier = self.frontier.unwrap_or(last_good);
            self.search = Some(Search { waypoints, next: 0, last_good, frontier, at_end: false });
        }
        d.state = self.state(TrackMode::Search, view);
        let search = self.search.as_mut().expect("set above");
        if search.next >= search.waypoints.len() {
            if search.at_end {
                let end = search.last_good;
                d.end_estimate_mm = Some(end);
                d.rejected.push("nothing past the end: it is the end");
                return self.stop(d, StopReason::BeadEnd { end_mm: end });
            }
            d.end_estimate_mm = Some(search.last_good);
            d.rejected.push("search exhausted: the bead is lost");
            return self.stop(d, StopReason::NoBead);
        }
        if !self.pending.is_empty() {
            // The robot has not reached the last waypoint yet.
            d.action = Action::Hold;
            return;
        }
        let to = search.waypoints[search.next];
        search.next += 1;
        d.action = Action::Search;
        self.go(d, view, to)
    }

    /// Decides on one frame of `width × height` pixels taken at `pose`,
    /// into `d`, reusing its memory and the tracker's: a frame that follows
    /// the bead allocates nothing once warm. ([`crate::run::Tracker::decide`]
    /// gives a new decision instead.)
    pub fn step_into(
        &mut self,
        det: &BeadDetection,
        stages: &StageImages,
        width: usize,
        height: usize,
        pose: Pose,
        d: &mut Decision,
    ) {
        let mut bufs = std::mem::take(&mut self.bufs);
        d.reset(Action::Move);
        self.decide_with(det, stages, width, height, pose, d, &mut bufs);
        self.bufs = bufs;
    }

    /// [`BeadTracker::step_into`] with the step's buffers taken out of `self`.
    #[allow(clippy::too_many_arguments)]
    fn decide_with(
        &mut self,
        det: &BeadDetection,
        stages: &StageImages,
        width: usize,
        height: usize,
        pose: Pose,
        d: &mut Decision,
        bufs: &mut StepBuffers,
    ) {
        self.images += 1;
        d.travelled_mm = self.travelled_mm;
        if self.images >= self.cfg.max_images {
            return self.stop(d, StopReason::MaxImages);
        }
        let (w, h) = (width as f64, height as f64);
        if !(pose.x_mm.is_finite() && pose.y_mm.is_finite() && pose.theta_deg.is_finite()) {
            d.rejected.push("the robot's pose is not finite");
            return self.stop(d, StopReason::FrameError { message: "the robot's pose is not finite".into() });
        }
        if width == 0 || height == 0 {
            d.rejected.push("an empty frame");
            return self.stop(d, StopReason::FrameError { message: "an empty frame".into() });
        }
        self.settle([pose.x_mm, pose.y_mm]);
        self.stretch_counts = if det.stretch_low.is_finite() && det.stretch_high > det.stretch_low {
            (det.stretch_low, (det.stretch_high - det.stretch_low) / 255.0)
        } else {
            (0.0, 1.0)
        };
        let calib = self.calib.clone();
        let view = View {
            calib: &calib,
            pose,
            centre: Point2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0),
            roi: Point2::new(det.roi.x as f64, det.roi.y as f64),
            roi_end: Point2::new((det.roi.x + det.roi.width) as f64, (det.roi.y + det.roi.height) as f64),
            w,
            h,
        };
        if stages.median.width() != det.roi.width
            || stages.median.height() != det.roi.height
            || det.roi.width == 0
            || det.roi.height == 0
        {
            return self.lost(d, &view, format_args!("no image to read"));
        }
        let here = [pose.x_mm, pose.y_mm];
        let m = self.calib.mm_per_px;
        let StepBuffers { predicted: along_prediction, acquired: acquisition, work } = bufs;
        // Predict, then read along the prediction; acquire when there is none
        // or it finds nothing during a search.
        let mut predicted = self.filter.clone();
        if let Some(f) = predicted.as_mut() {
            let (ds, _) = f.arc.locate(here);
            f.advance(ds);
        }
        // Arrived at a corner: the way on is the leg with more bead ahead
        // (along the old one, the new leg's samples read as a jump, and a
        // search went on straight). The new leg needs twice the old's
        // samples and three times a frame's least: at a bead's end, where
        // the old leg has none, a false corner finds a few on texture.
        if let (Some(f), Some(c)) = (predicted.as_mut(), self.corner_next.take())
            && (here[0] - c.at_mm[0]).hypot(here[1] - c.at_mm[1]) <= (0.5 * self.width_mm).max(1.0)
        {
            let leg = Arc { origin_mm: c.at_mm, heading_rad: c.heading_rad, curvature_per_mm: 0.0 };
            let mut nf = BeadFilter::new(self.cfg.filter, leg, [0.3 * self.width_mm.max(0.5), 0.1, 0.02]);
            nf.reorigin(leg.locate(here).0);
            let half_w = 0.5 * self.width_mm;
            // Samples ahead on each leg's axis: at a moderate turn the old
            // leg's window holds the new leg's first millimetres too, off
            // its axis.
            let ahead = |r: &Reading, a: &Arc| {
                r.samples
                    .iter()
                    .filter(|s| {
                        let (along, lat) = a.locate(s.mm);
                        along > half_w && lat.abs() <= half_w
                    })
                    .count()
            };
            let window = self.window_mm();
            let old_arc = f.arc;
            self.read(&stages.median, &view, &old_arc, Some(f), window, acquisition);
            let n_old = ahead(acquisition, &old_arc);
            let new_arc = nf.arc;
            self.read(&stages.median, &view, &new_arc, Some(&nf), window, acquisition);
            let n_new = ahead(acquisition, &new_arc);
            if tracing::enabled!(tracing::Level::TRACE) {
                tracing::trace!("ARRIVED frame {} old {n_old} new {n_new}", self.images);
            }
            if n_new >= (3 * self.cfg.min_samples).max(2 * n_old) {
                *f = nf;
                self.vertex_behind = Some((c.at_mm, c.heading_rad));
                d.rejected.push("at the corner: the new leg");
            }
        }
        let mut reading: Option<(Arc, &Reading)> = None;
        let mut acquired = false;
        if let Some(f) = predicted.as_ref() {
            let arc = f.arc;
            let r = along_prediction;
            self.read(&stages.median, &view, &arc, Some(f), self.window_mm(), r);
            // Past a corner, the old leg near its vertex lies within the
            // window of the new one's prediction, and one arc through both
            // bends off the new leg (and cuts the next corner): samples
            // behind the vertex are not read as the new leg.
            if let Some((v, h)) = self.vertex_behind {
                let (u, back) = ([h.cos(), h.sin()], 0.5 * self.width_mm);
                let t = |p: [f64; 2]| (p[0] - v[0]) * u[0] + (p[1] - v[1]) * u[1];
                if t(here) > 0.5 * view.w.hypot(view.h) * m {
                    self.vertex_behind = None;
                } else {
                    r.samples.retain(|sm| t(sm.mm) >= -back);
                }
            }
            if r.samples.len() >= self.cfg.min_samples {
                if self.beyond_frontier(&arc, r) {
                    reading = Some((arc, r));
                } else {
                    d.rejected.push("no bead beyond the farthest seen along the prediction");
                }
            } else {
                d.rejected.push_fmt(format_args!(
                    "{} bead samples along the prediction ({} of the wrong width, {} too faint, {} single steps: plate edge or shadow border)",
                    r.samples.len(),
                    r.width_rejected,
                    r.contrast_rejected,
                    r.steps
                ));
            }
        }
        if reading.is_none() && (self.filter.is_none() || self.search.is_some()) {
            let prefer = self.filter.as_ref().map(|f| f.arc.heading_rad).or(self.initial_heading_rad);
            if let Some(arc) = self.acquire(stages, &view, prefer, acquisition) {
                if self.beyond_frontier(&arc, acquisition) {
                    reading = Some((arc, acquisition));
                    acquired = true;
                    self.vertex_behind = None;
                } else {
                    d.rejected.push("the bead found is the one behind, not a way on");
                }
            }
        }
        let Some((arc, r)) = reading else {
            if self.filter.is_none() {
                d.rejected.push("no bead to acquire in the first frame");
                return self.stop(d, StopReason::NoBead);
            }
            self.filter = predicted;
            return self.lost(d, &view, format_args!("no bead"));
        };
        if r.width_rejected > 0 {
            d.rejected.push_fmt(format_args!(
                "{} ridges of width outside {:.2}..{:.2} mm",
                r.width_rejected,
                self.width_mm / self.cfg.width_tolerance,
                self.width_mm * self.cfg.width_tolerance
            ));
        }
        if r.contrast_rejected > 0 {
            d.rejected.push_fmt(format_args!(
                "{} ridges fainter than {:.0} % of the bead's contrast",
                r.contrast_rejected,
                100.0 * self.cfg.contrast_fraction
            ));
        }
        if r.steps > 0 {
            d.rejected.push_fmt(format_args!("{} single steps (plate edge or shadow border), not followed", r.steps));
        }
        // Fit, with outliers out.
        let Work { points, samples, along, values, fit, fit_scratch } = work;
        points.clear();
        points.extend(r.samples.iter().map(|s| s.mm));
        let prior_k = arc.curvature_per_mm;
        let (sigma_mm, span_mm) = (self.cfg.filter.sample_sigma_mm, self.cfg.curvature_span_mm);
        if !fit_arc_into(&arc, points, prior_k, sigma_mm, span_mm, fit_scratch, fit) {
            self.filter = predicted;
            return self.lost(d, &view, format_args!("no arc fits the samples"));
        }
        // A fit that scatters the samples by a fifth of the bead's width is
        // caught in a bend that the prediction brought (random 6-0098: a first
        // arc of 18 mm radius, from a start crater's rounded end, held on a
        // straight bead with a scatter of 2.8 mm; random 1-0095): fit again
        // from straight, and keep the tighter. Each scatter is over its own
        // fit's inliers, so a line may win by dropping a leg; one capped cost
        // over all the samples instead lost 4 plates of 3400 (blocks 1 to 17).
        // (Rare, so its memory is its own.)
        if fit.sigma_mm > (0.2 * self.width_mm).max(3.0 * sigma_mm) && prior_k != 0.0 {
            let mut straight = ArcFit::default();
            if fit_arc_into(&arc, points, 0.0, sigma_mm, span_mm, fit_scratch, &mut straight)
                && straight.sigma_mm < fit.sigma_mm
            {
                *fit = straight;
                d.rejected.push("the fit was caught in the prediction's bend: fitted again from straight");
            }
        }
        // The leg the camera is on: behind a corner behind the camera the
        // samples are the old leg, and one arc through both cuts the corner
        // and misses the leg ahead (random 1-0070: by 3.7 mm at the camera on
        // a 1.2 mm bead, whose tip was then sought off it). Fit the leg alone.
        let first = self.leg_start(&arc, fit, points, here);
        if first > 0 {
            let leg = &r.samples[first..];
            points.clear();
            points.extend(leg.iter().map(|s| s.mm));
            if !fit_arc_into(&arc, points, prior_k, sigma_mm, span_mm, fit_scratch, fit) {
                self.filter = predicted;
                return self.lost(d, &view, format_args!("no arc fits the samples"));
            }
            d.rejected.push_fmt(format_args!("{first} samples on the leg before a corner behind, not fitted"));
        }
        let outliers = fit.inliers.iter().filter(|k| !**k).count();
        if outliers > 0 {
            d.rejected.push_fmt(format_args!("{outliers} samples off the fitted axis (outliers)"));
        }
        samples.clear();
        samples.extend(r.samples[first..].iter().zip(&fit.inliers).filter(|(_, k)| **k).map(|(s, _)| *s));
        if samples.len() < self.cfg.min_samples {
            self.filter = predicted;
            return self.lost(d, &view, format_args!("{} bead samples after outliers", samples.len()));
        }
        // Gate against the prediction.
        let mut filter = match (predicted, acquired) {
            (Some(f), false) => {
                let inn = f.innovation(fit);
                let limit = (self.cfg.jump_sigma * inn.sigma_mm).max(self.cfg.jump_floor_mm);
                // Unless the samples about the camera lie on the prediction:
                // one arc through a corner a few millimetres ahead bends off
                // the leg the camera is on, and that is no jump to another
                // bead (whose samples lie off it about the camera too).
                let on_prediction = |values: &mut Vec<f64>| {
                    let (s_cam, _) = f.arc.locate(here);
                    let (n, lat) = lateral_near(&f.arc, samples, s_cam, (2.0 * self.width_mm).max(3.0), values);
                    n >= self.cfg.min_samples && lat.abs() <= limit
                };
                if inn.lateral_mm.abs() > limit
                    && self.rejected_in_row < self.cfg.max_rejected_frames
                    && !on_prediction(values)
                {
                    self.rejected_in_row += 1;
                    self.filter = Some(f);
                    return self.lost(
                        d,
                        &view,
                        format_args!(
                            "jump: the bead moved {:.2} mm from the prediction (limit {limit:.2} mm)",
                            inn.lateral_mm
                        ),
                    );
                }
                let mut f = f;
                f.update(fit);
                f
            }
            _ => {
                // A new track: the fit is the state.
                let mut f = BeadFilter::new(self.cfg.filter, arc, [1.0, 0.2, 0.05]);
                f.update(fit);
                f
            }
        };
        self.rejected_in_row = 0;
        if let Some(s) = self.search.take() {
            self.spare_waypoints = s.waypoints;
            d.rejected.push("bead recovered");
        }
        // Learn width and contrast.
        let a = self.cfg.learn_rate;
        self.width_mm += a * (Work::median_of(values, samples, |s| s.width_mm) - self.width_mm);
        self.contrast += a * (Work::median_of(values, samples, |s| s.contrast) - self.contrast);
        // The filtered arc about the camera.
        let (s_here, _) = filter.arc.locate(here);
        if s_here.abs() > 1e-9 {
            filter.reorigin(s_here);
        }
        let arc = filter.arc;
        let lookahead = self.cfg.lookahead_fraction * w.min(h) * m;
        let img = &stages.median;
        if tracing::enabled!(tracing::Level::TRACE) {
            for sm in r.samples.iter() {
                let (a, l) = arc.locate(sm.mm);
                tracing::trace!(
                    "SAMPLE frame {} s {a:.2} lat {l:.2} w {:.2} c {:.1} top {:.1} base {:.1}",
                    self.images,
                    sm.width_mm,
                    sm.contrast,
                    sm.top,
                    sm.base
                );
            }
            tracing::trace!("LEARNED frame {} w {:.2} c {:.1}", self.images, self.width_mm, self.contrast);
        }
        // Where the camera's foot has been: a bead that closes on itself
        // meets it again ahead.
        self.record_track(&arc, here);
        along.clear();
        along.extend(samples.iter().map(|s| arc.locate(s.mm).0));
        along.sort_unstable_by(f64::total_cmp);
        // Bead passed more than this travel ago is the old track (the
        // camera may have gone back and forth by a look-ahead or two since).
        let recent_mm = (2.0 * lookahead + 2.0 * self.width_mm).clamp(10.0, 60.0);
        let close_s = self.closing(&arc, samples, recent_mm);
        let ahead_end = close_s.unwrap_or(f64::INFINITY);
        along.retain(|&a| a < ahead_end - 0.5 * self.width_mm);
        // The bead is runs of samples a slice or two apart; a sample alone
        // (or two) is noise that happens to lie on the axis, as past the
        // bead's end on a noisy table.
        let raw_max = along.last().copied();
        keep_runs(along, (2.5 * self.cfg.slice_px * m).max(0.3 * self.width_mm), 4);
        // Bead on the axis past a space longer than any gap bridged, after
        // a tip with plate past it, is another bead laid in line (a gap is
        // at most [`GAP_MAX_MM`] or a third of the view, or `end_probe_mm`
        // where set for longer gaps): this one ends there. (A space with no
        // tip is a faint stretch of this bead.)
        let top = Work::median_of(values, samples, |s| s.top);
        let base = Work::median_of(values, samples, |s| s.base);
        let space_max = gap_reach_mm(&view, m).max(self.cfg.end_probe_mm) + self.width_mm;
        if let Some(k) = (1..along.len()).find(|&k| along[k] > 0.0 && along[k] - along[k - 1] > space_max) {
            let (near_max, far_min) = (along[k - 1], along[k]);
            let room =
                self.cfg.end_confirm_mm.min(far_min - near_max - self.width_mm).max(0.5 * self.cfg.end_confirm_mm);
            if matches!(self.end_past(img, &view, &arc, near_max, 1.0, top, base, room), Past::Tip(_)) {
                along.truncate(k);
            }
        }
        // Past a shorter space after a tip with plate past it, a run whose
        // contrast over its plate is not the bead's is something else in
        // line: the bevel of a plate's edge (random 3-0052: flanks falling to
        // the table, twice the bead's relative contrast), a scratch. (The
        // ratio, not the levels: more of the bead past a gap, nearer the
        // lamp, has other levels and the same ratio: 2-0084.)
        let space = self.width_mm.max(3.0 * self.cfg.slice_px * m);
        if let Some(k) = (1..along.len()).find(|&k| along[k] > 0.0 && along[k] - along[k - 1] > space) {
            let (near_max, far_min) = (along[k - 1], along[k]);
            let mut rel_median = |far: bool| {
                values.clear();
                values.extend(
                    samples
                        .iter()
                        .filter(|sm| (arc.locate(sm.mm).0 >= far_min - 1e-9) == far)
                        .map(|sm| self.relative(sm.contrast, sm.base)),
                );
                if values.is_empty() { f64::NAN } else { median_in(values) }
            };
            let (near_rel, far_rel) = (rel_median(false), rel_median(true));
            let room =
                self.cfg.end_confirm_mm.min(far_min - near_max - self.width_mm).max(0.5 * self.cfg.end_confirm_mm);
            if (far_rel > 1.6 * near_rel || 1.6 * far_rel < near_rel)
                && matches!(self.end_past(img, &view, &arc, near_max, 1.0, top, base, room), Past::Tip(_))
            {
                along.truncate(k);
            }
        }
        let s_max = along.last().copied().unwrap_or(0.0);
        // Bead on the axis past a gap, too short a run to keep because the
        // view's edge cuts it: a far side half in view.
        let far_run_at_border = raw_max.is_some_and(|a| {
            a > s_max + 0.5 * self.width_mm
                && a <= s_max + gap_reach_mm(&view, m) + 2.0 * self.width_mm
                && r.view_end_mm.is_some_and(|e| a >= arc.locate(e).0 - 3.0 * self.cfg.slice_px * m)
        });
        if close_s == Some(0.0) {
            d.rejected.push("back on bead already tracked: the bead closed on itself here");
            self.filter = Some(filter);
            let end = arc.point_at(0.0);
            d.end_estimate_mm = Some(end);
            return self.stop(d, StopReason::BeadEnd { end_mm: end });
        }
        if close_s.is_some() {
            d.rejected.push("the bead ahead was tracked before: it closes on itself");
        }
        // A corner among the samples (a moderate turn the profiles still
        // cross), else what lies past the last sample: the end, a sharp
        // corner, or a junction.
        let found =
            if close_s.is_none() { self.corner_in(img, &view, &arc, &r.samples[first..], points) } else { None };
        let mut turn = None;
        let mut end_s = None;
        // An end at a junction or where the bead closes on itself is final:
        // no probe past it for more of this bead.
        let mut end_is_final = false;
        if let Some(c) = found {
            (turn, end_s, end_is_final) = self.corner_or_junction(d, img, &view, &arc, c, None);
        }
        // An end whose gap probe ran into the view's edge on bead: look past
        // it before stopping there.
        let mut peek_past_end = false;
        if turn.is_none() && !end_is_final {
            let room =
                self.cfg.end_confirm_mm.min(ahead_end - s_max - self.width_mm).max(0.5 * self.cfg.end_confirm_mm);
            let past_seen = self.end_past(img, &view, &arc, s_max, 1.0, top, base, room);
            if tracing::enabled!(tracing::Level::TRACE) {
                tracing::trace!("PAST frame {} {past_seen:?} top {top:.1} base {base:.1}", self.images);
            }
            // Past the tip out of view (a small view, a bead near its
            // edge): a corner may still be in view.
            match past_seen {
                Past::Occluded(tip) if tip.is_some() || close_s.is_some() => {
                    if close_s.is_some() {
                        end_s = close_s;
                        end_is_final = true;
                    } else if let Some(t) = tip {
                        // Dark past the tip: a lamp moves with the camera, a
                        // plate edge or clamp stays on the plate. One that
                        // stayed put while the camera came nearer ends the bead.
                        let p = arc.point_at(t);
                        // (Or the camera comes no nearer: its aim, the last
                        // sample, is within a least move.)
                        let fixed = s_max < self.cfg.min_increment_mm
                            || self.occluded_tip.is_some_and(|(q, travel)| {
                                (p[0] - q[0]).hypot(p[1] - q[1]) <= (0.25 * self.width_mm).max(0.5)
                                    && self.travelled_mm - travel >= 1.0
                            });
                        let faint = if fixed { self.goes_on_faintly(img, &view, &arc, t) } else { None };
                        if let Some(c) = faint {
                            // A shadow: the bead goes on, fainter. Learn its contrast there.
                            d.rejected.push("the bead goes on into a darker zone, fainter");
                            self.contrast = self.contrast.min(c);
                        } else if fixed {
                            // Unless it turns away from the dark there, into the plate or a darker zone.
                            match self.branches(img, &view, &arc, s_max, top, base, lookahead) {
                                [Some(c), None] | [None, Some(c)] => {
                                    (turn, end_s, end_is_final) =
                                        self.corner_or_junction(d, img, &view, &arc, c, Some(BEFORE_DARK));
                                }
                                _ => {
                                    // (A gap in which the bead turns, sought here
                                    // too, changed none of 3400 random plates.)
                                    if let Some(c) =
                                        self.bridge(img, &view, &arc, t, top, base, self.progress_mm - recent_mm)
                                    {
                                        d.rejected.push_fmt(format_args!(
                                            "a gap: the bead goes on {:.1} mm past its tip",
                                            c.seen_mm
                                        ));
                                        turn = Some(c);
                                    } else {
                                        d.rejected
                                            .push("the bead runs into the plate's edge (or a clamp): it ends there");
                                        end_s = Some(t - self.cfg.end_inset_widths * self.width_mm);
                                        end_is_final = true;
                                    }
                                }
                            }
                        } else {
                            // A corner may lie before the dark.
                            if let [Some(c), None] | [None, Some(c)] =
                                self.branches(img, &view, &arc, s_max, top, base, lookahead)
                            {
                                (turn, end_s, end_is_final) =
                                    self.corner_or_junction(d, img, &view, &arc, c, Some(BEFORE_DARK));
                            }
                            if self
                                .occluded_tip
                                .is_none_or(|(q, _)| (p[0] - q[0]).hypot(p[1] - q[1]) > (0.25 * self.width_mm).max(0.5))
                            {
                                self.occluded_tip = Some((p, self.travelled_mm));
                            }
                        }
                    }
                }
                past => match self.branches(img, &view, &arc, s_max, top, base, lookahead) {
                    [None, None] => {
                        if let Past::Tip(t) | Past::Bright(t) = past {
                            // The bead gives way to plate, or to something
                            // bright that is no branch of it: it ends, unless
                            // it goes on past a gap.
                            let bridged = if matches!(past, Past::Tip(_)) {
                                self.bridge_any(d, img, &view, &arc, t, top, base, self.progress_mm - recent_mm)
                            } else {
                                None
                            };
                            match bridged {
                                Some(c) => turn = Some(c),
                                _ => {
                                    peek_past_end =
                                        matches!(past, Past::Tip(_)) && (self.gap_at_border || far_run_at_border);
                                    end_s = Some(t - self.cfg.end_inset_widths * self.width_mm);
                                }
                            }
                        } else if close_s.is_some() {
                            end_s = close_s;
                            end_is_final = true;
                        } else if matches!(past, Past::Continues)
                            && s_max >= -self.width_mm
                            && let Some(e) = self.bar_across(img, &view, &arc, s_max, top, base)
                        {
                            d.rejected.push("the bead ends on another bead across it (a T): at that one's axis");
                            end_s = Some(e);
                            end_is_final = true;
                        }
                    }
                    [Some(c), None] | [None, Some(c)] => {
                        (turn, end_s, end_is_final) = self.corner_or_junction(d, img, &view, &arc, c, Some("corner"));
                    }
                    [Some(l), Some(rt)] => (turn, end_s, end_is_final) = self.junction(d, &arc, l, rt),
                },
            }
        }
        // Aim `lookahead` past the camera, never beyond what was seen, and
        // never over a gap: across one, aim at its far side. At the end, go
        // to it, even back; at a corner, go to it, then turn. (A robot that
        // lags L frames thus advances lookahead / (L + 1) per frame, and its
        // aim stays on what was seen.)
        let mut turned: Option<BeadFilter> = None;
        // On a curve, at most a third of its radius a step: the heading
        // changes by under 20° between frames, and the arc predicts the next.
        let lookahead = if arc.curvature_per_mm.abs() > 1e-9 {
            lookahead.min((0.35 / arc.curvature_per_mm.abs()).max(4.0 * self.cfg.min_increment_mm))
        } else {
            lookahead
        };
        // The end, once seen, is held in the workobject and refined by the
        // mean of the estimates that agree with it: a rounded crater's tip
        // read from frame to frame wanders by a millimetre, and the camera
        // would chase it.
        let end_s = end_s.map(|e| {
            let p = arc.point_at(e);
            let agree = (0.5 * self.width_mm).max(1.5);
            let held = match self.end_seen {
                Some((q, n)) if (p[0] - q[0]).hypot(p[1] - q[1]) <= agree => {
                    let k = f64::from(n + 1);
                    ([q[0] + (p[0] - q[0]) / k, q[1] + (p[1] - q[1]) / k], n + 1)
                }
                _ => (p, 1),
            };
            self.end_seen = Some(held);
            arc.locate(held.0).0
        });
        let goal = match (end_s, turn) {
            (Some(e), _) => lookahead.min(e),
            (None, Some(c)) => {
                let sc = arc.locate(c.at_mm).0;
                if sc > self.cfg.min_increment_mm.max(0.25 * self.width_mm) {
                    lookahead.min(sc)
                } else {
                    // At the corner: the bead goes on along the new leg.
                    let leg = Arc { origin_mm: c.at_mm, heading_rad: c.heading_rad, curvature_per_mm: 0.0 };
                    let mut f = BeadFilter::new(self.cfg.filter, leg, [0.3 * self.width_mm.max(0.5), 0.1, 0.02]);
                    let (s_cam, _) = leg.locate(here);
                    f.reorigin(s_cam);
                    turned = Some(f);
                    self.vertex_behind = Some((c.at_mm, c.heading_rad));
                    lookahead.min(c.seen_mm.max(self.cfg.min_increment_mm) - s_cam).max(0.0)
                }
            }
            (None, None) => {
                // Not onto the narrowing run of samples at the last ones:
                // a wide bead's rounded end, half a width past its end.
                let s_full = samples
                    .iter()
                    .filter(|sm| sm.width_mm >= 0.8 * self.width_mm)
                    .map(|sm| arc.locate(sm.mm).0)
                    .filter(|&a| a <= s_max)
                    .fold(f64::NEG_INFINITY, f64::max);
                let aim_max = if s_max - s_full <= 0.5 * self.width_mm { s_full } else { s_max };
                let g = lookahead.min(aim_max).max(0.0);
                let near = along.iter().any(|&a| (a - g).abs() <= 1.5 * self.cfg.slice_px * m);
                match along.iter().find(|&&a| a > g) {
                    Some(&beyond) if !near => beyond,
                    _ => g,
                }
            }
        };
        if tracing::enabled!(tracing::Level::TRACE) {
            tracing::trace!(
                "ENDSTATE frame {} s_max {s_max:.2} end_s {end_s:?} final {end_is_final} turn {:?} goal {goal:.2} lookahead {lookahead:.2} close {close_s:?} along {}",
                self.images,
                turn.map(|c| (c.at_mm, c.heading_rad.to_degrees())),
                along.len()
            );
        }
        let did_turn = turned.is_some();
        let (filter, arc) = match turned {
            Some(f) => {
                let a = f.arc;
                (f, a)
            }
            None => (filter, arc),
        };
        let target = match (turn, did_turn) {
            (Some(c), false) if goal >= arc.locate(c.at_mm).0 - 1e-9 => {
                self.corner_next = Some(c);
                c.at_mm
            }
            // The bead as seen about the goal: one arc fitted to a large
            // view's samples misses an S-curve's bends by millimetres, and
            // its point there lies off the bead.
            (_, false) => {
                let p = arc.point_at(goal);
                let reach = self.width_mm.max(3.0 * self.cfg.slice_px * m);
                let (n, lat) = lateral_near(&arc, samples, goal, reach, values);
                // Only where the arc misses the bead by a quarter width:
                // elsewhere the fit, over many more samples, is the better
                // estimate.
                if n >= 3 && lat.abs() > 0.25 * self.width_mm {
                    let n = arc.normal_at(goal);
                    [p[0] + lat * n[0], p[1] + lat * n[1]]
                } else {
                    p
                }
            }
            _ => arc.point_at(goal),
        };
        d.end_estimate_mm = end_s.map(|e| arc.point_at(e));
        d.centerline_px.extend(samples.iter().map(|s| s.px));
        d.first_image = self.filter.is_none();
        let sigma = filter.lateral_sigma_at(goal);
        let coverage = samples.len() as f64 / r.profiles.max(1) as f64;
        d.confidence = Some((coverage.min(1.0) * self.width_mm / (self.width_mm + 4.0 * sigma)).clamp(0.0, 1.0));
        self.frontier = Some(arc.point_at(s_max));
        self.filter = Some(filter);
        self.last_good = Some(here);
        d.state = self.state(TrackMode::Track, &view);
        let mv = (target[0] - self.expected[0]).hypot(target[1] - self.expected[1]);
        if mv < self.cfg.min_increment_mm && !d.first_image {
            d.increment_mm = mv;
            if !self.pending.is_empty() {
                // A lagging robot has not arrived yet: wait for it.
                d.action = Action::Hold;
                return;
            }
            return match d.end_estimate_mm {
                Some(e) if (self.cfg.end_probe_mm > 0.0 || peek_past_end) && !end_is_final => {
                    // Probe past the end, then come back to it: as far as
                    // set, or over the longest gap bridged and two widths.
                    let probe_mm = if self.cfg.end_probe_mm > 0.0 {
                        self.cfg.end_probe_mm
                    } else {
                        d.rejected.push("bead at the view's edge past the tip: a gap? looking past it");
                        gap_reach_mm(&view, self.calib.mm_per_px) + 2.0 * self.width_mm
                    };
                    let step = self.search_step(&view).min(probe_mm);
                    let (s_end, _) = arc.locate(e);
                    let mut waypoints = std::mem::take(&mut self.spare_waypoints);
                    waypoints.clear();
                    for k in multiples(step, probe_mm) {
                        waypoints.push(arc.point_at(s_end + k));
                    }
                    waypoints.push(e);
                    self.search = Some(Search { waypoints, next: 0, last_good: e, frontier: e, at_end: true });
                    self.lost(d, &view, format_args!("end in view: probing past it"))
                }
                Some(e) => self.stop(d, StopReason::BeadEnd { end_mm: e }),
                None => self.stop(d, StopReason::SmallIncrement { increment_mm: mv }),
            };
        }
        self.go(d, &view, target)
    }

    /// Records the camera's foot on the bead since the last frame.
    fn record_track(&mut self, arc: &Arc, here: [f64; 2]) {
        let (s_cam, _) = arc.locate(here);
        if self.track.is_empty() {
            self.track = Track::new(0.5 * self.width_mm.max(0.2));
            self.progress_mm = 0.0;
            self.track.add(arc.point_at(s_cam), 0.0);
        } else if let Some(prev) = self.track_foot {
            // Progress along the bead, not travel: a camera that goes back
            // and forth (a lagging robot, a search) makes none.
            let (s_prev, _) = arc.locate(prev);
            let step = 0.5 * self.track.cell_mm();
            let n = (((s_cam - s_prev).abs() / step).ceil() as usize).min(400);
            for k in 0..=n {
                let ds = (s_cam - s_prev) * k as f64 / n.max(1) as f64;
                self.track.add(arc.point_at(s_prev + ds), self.progress_mm + ds);
            }
            self.progress_mm += s_cam - s_prev;
        }
        self.track_foot = Some(arc.point_at(s_cam));
    }

    /// The arc length of the first sample ahead that lies on bead the camera
    /// passed more than `recent_mm` of progress ago: the bead closes on
    /// itself there.
    fn closing(&self, arc: &Arc, samples: &[Sample], recent_mm: f64) -> Option<f64> {
        if self.progress_mm <= recent_mm {
            return None;
        }
        let before = self.progress_mm - recent_mm;
        if tracing::enabled!(tracing::Level::TRACE) {
            let n_old = samples.iter().filter(|s| self.track.seen_before(s.mm, before)).count();
            tracing::trace!(
                "CLOSING frame {} progress {:.1} recent {recent_mm:.1} before {before:.1} old samples {n_old} of {}",
                self.images,
                self.progress_mm,
                samples.len()
            );
        }
        // The camera is back on bead it passed: it has closed the loop.
        let close = if let Some(foot) = self.track_foot
            && self.track.seen_before(foot, before)
        {
            0.0
        } else {
            samples
                .iter()
                .map(|s| (arc.locate(s.mm).0, s.mm))
                .filter(|(a, p)| *a > 0.5 * self.width_mm && self.track.seen_before(*p, before))
                .map(|(a, _)| a)
                .min_by(f64::total_cmp)?
        };
        // Back on the old track, a closed bead (a full circle) closes where
        // the track began: the old track's near edge is a cell or two before
        // it. (Old track only seen ahead may be a bead's end near its start.)
        let w = self.width_mm;
        let start = self
            .track
            .start_mm
            .map(|p| arc.locate(p))
            .filter(|&(s0, lat)| close == 0.0 && lat.abs() <= w.max(1.0) && s0.abs() <= 2.0 * w + 2.0);
        Some(match start {
            Some((s0, _)) if s0 > 0.25 * w => s0,
            Some(_) => 0.0,
            None => close,
        })
    }

    /// Whether the bead goes on, fainter, past arc length `t` along `arc`
    /// (into a shadow, not under the table): a ridge of the learned width
    /// on the axis in at least three of four profiles past `t`, at least
    /// `min_contrast`, laterally consistent. Its median contrast, if so.
    fn goes_on_faintly(&mut self, img: &Frame<u8>, view: &View, arc: &Arc, t: f64) -> Option<f64> {
        match self.bead_along(img, view, arc, t, 0.75 * self.width_mm) {
            (in_view, found) if in_view >= 3 => found,
            _ => None,
        }
    }

    /// The probe of [`BeadTracker::goes_on_faintly`], at `t + k · spacing_mm`
    /// for k = 1 to 4: how many of its four profiles lie in view, and the
    /// ridges' median contrast if at least three of them (three quarters of
    /// those in view) find it.
    fn bead_along(&mut self, img: &Frame<u8>, view: &View, arc: &Arc, t: f64, spacing_mm: f64) -> (usize, Option<f64>) {
        let (in_view, found) = self.ridge_along(img, view, arc, t, spacing_mm, self.width_mm);
        (in_view, found.map(|(contrast, _)| contrast))
    }

    /// [`BeadTracker::bead_along`] for a ridge about `w` mm wide (within the
    /// width tolerance): with the ridges' median contrast, their median width.
    fn ridge_along(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        t: f64,
        spacing_mm: f64,
        w: f64,
    ) -> (usize, Option<(f64, f64)>) {
        let m = self.calib.mm_per_px;
        let width_px = w / m;
        let step = (width_px / 12.0).clamp(0.5, 8.0);
        let n_side = ((1.25 * width_px) / step + 4.0).ceil() as usize;
        let tol = self.cfg.width_tolerance;
        // Four profiles: fixed arrays, and the branch probes' feature buffer.
        let mut found = std::mem::take(&mut self.shape.found);
        let (mut in_view, mut hits) = (0, 0usize);
        let (mut lats, mut contrasts, mut widths) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
        for k in 1..=4 {
            let sk = t + f64::from(k) * spacing_mm;
            let p = arc.point_at(sk);
            let px = view.to_px(p);
            if view.border(px) < self.cfg.end_margin_px + 0.5 * width_px {
                continue;
            }
            in_view += 1;
            sample_line(img, px.sub(view.roi), view.dir_px(arc.normal_at(sk)), n_side, step, &mut self.line);
            features_into(&self.line, width_px / step, self.cfg.min_contrast, &mut self.profile, &mut found);
            if let Some(f) = found
                .iter()
                .filter(|f| f.kind == FeatureKind::Ridge)
                .filter(|f| {
                    let wmm = f.width * step * m;
                    wmm <= w * tol && wmm >= w / tol
                })
                .min_by(|a, b| (a.position - n_side as f64).abs().total_cmp(&(b.position - n_side as f64).abs()))
            {
                let lat = (f.position - n_side as f64) * step * m;
                if lat.abs() <= 0.5 * w {
                    (lats[hits], contrasts[hits], widths[hits]) = (lat, f.contrast, f.width * step * m);
                    hits += 1;
                }
            }
        }
        self.shape.found = found;
        let lats = &lats[..hits];
        let spread =
            lats.iter().copied().fold(f64::NEG_INFINITY, f64::max) - lats.iter().copied().fold(f64::INFINITY, f64::min);
        (
            in_view,
            (4 * hits >= 3 * in_view && hits >= 3 && spread <= 0.3 * w)
                .then(|| (median_in(&mut contrasts[..hits]), median_in(&mut widths[..hits]))),
        )
    }

    /// The index of the first sample of the leg the camera at `here` is on:
    /// past the last corner behind it among `points` (the samples, fitted by
    /// `fit` about `reference`; its outliers left out) where two straight
    /// runs fit them far better than any arc, with enough samples past it
    /// for a fit; 0 if none.
    fn leg_start(&mut self, reference: &Arc, fit: &ArcFit, points: &[[f64; 2]], here: [f64; 2]) -> usize {
        let fitted = reference.shifted(fit.state[0], fit.state[1], fit.state[2]);
        let w = self.width_mm;
        let sigma = self.cfg.filter.sample_sigma_mm.max(0.05 * w);
        let behind = -(0.25 * w).max(0.5);
        let min_turn = 12f64.to_radians();
        let (s_cam, _) = fitted.locate(here);
        let keep = self.cfg.min_samples.max(8);
        // The inliers only: stray samples past the end fit a line of their own.
        let mut pts = std::mem::take(&mut self.shape.hits);
        pts.clear();
        pts.extend(points.iter().zip(&fit.inliers).filter(|(_, k)| **k).map(|(p, _)| *p));
        let (mut first, mut s_first) = (0, f64::NEG_INFINITY);
        // A large view can hold more than one corner behind.
        for _ in 0..3 {
            let Some(from) = pts.iter().position(|p| fitted.locate(*p).0 - s_cam > s_first) else { break };
            let leg = &pts[from..];
            let rss: f64 = leg.iter().map(|p| fitted.locate(*p).1.powi(2)).sum();
            let Some((c, runs_rss)) = two_segments(leg, rss, sigma, min_turn, 4, 0.3, &mut self.shape.segments) else {
                break;
            };
            let s_c = fitted.locate(c.at_mm).0 - s_cam;
            // The camera on the later run (past a turn of over 90° the bead
            // folds back, and its later leg lies behind in arc length).
            let off_line = |heading: f64| {
                let (dx, dy) = (here[0] - c.at_mm[0], here[1] - c.at_mm[1]);
                (dx * heading.sin() - dy * heading.cos()).abs()
            };
            if off_line(c.heading_rad) >= off_line(c.heading_rad - c.turn_rad) {
                break;
            }
            // The two runs fit the samples, and far better than an arc of any
            // curvature (the fit holds its curvature over a short span). (The
            // free fit allocates; it is rare: a corner behind, no frame's.)
            if s_c > behind || runs_rss > 9.0 * sigma * sigma * leg.len() as f64 {
                break;
            }
            let Some(free) = fit_arc(&fitted, leg, 0.0, sigma, 0.0) else { break };
            let free_arc = fitted.shifted(free.state[0], free.state[1], free.state[2]);
            let free_rss: f64 = leg.iter().map(|p| free_arc.locate(*p).1.powi(2)).sum();
            if two_segments(leg, free_rss, sigma, min_turn, 4, 0.3, &mut self.shape.segments).is_none() {
                break;
            }
            let cut = s_c + 0.5 * w;
            if leg.iter().filter(|p| fitted.locate(**p).0 - s_cam > cut).count() < keep {
                break;
            }
            // Only where the arc misses the leg past it by half a width: off
            // the bead's body, where a probe from the arc finds no bead.
            let miss = leg.iter().map(|p| fitted.locate(*p)).filter(|(a, _)| *a - s_cam > cut).map(|(_, l)| l.abs());
            if miss.fold(0.0, f64::max) <= 0.5 * w {
                break;
            }
            s_first = cut;
            // The first inlier past it: an outlier far off the old leg can
            // project past the cut.
            first =
                points.iter().zip(&fit.inliers).position(|(p, k)| *k && fitted.locate(*p).0 - s_cam > cut).unwrap_or(0);
        }
        self.shape.hits = pts;
        first
    }

    /// A corner among the samples of the leg the camera is on (all of them,
    /// outliers of one arc included) that one arc fits much worse than two
    /// lines, not behind the camera.
    fn corner_in(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        leg: &[Sample],
        points: &mut Vec<[f64; 2]>,
    ) -> Option<Corner> {
        points.clear();
        points.extend(leg.iter().map(|s| s.mm));
        let sigma = self.cfg.filter.sample_sigma_mm.max(0.05 * self.width_mm);
        let behind = -(0.25 * self.width_mm).max(0.5);
        let min_turn = 12f64.to_radians();
        // A large view can hold more than one corner: two segments fit to
        // all the samples then find the one behind the camera, or none.
        // The corner that matters is the first ahead, so fit again to the
        // samples past the one found, or (where the arc fits them all
        // poorly) to those ahead of the camera.
        let (mut refit, mut past_behind) = (false, false);
        for _ in 0..3 {
            let n = points.len() as f64;
            let rss: f64 = points.iter().map(|p| arc.locate(*p).1.powi(2)).sum();
            let found = two_segments(points, rss, sigma, min_turn, 4, 0.3, &mut self.shape.segments)
                .map(|(c, runs_rss)| (c, runs_rss, arc.locate(c.at_mm)));
            match found {
                // Fit again, the two runs must fit: stray samples past the
                // end fit no two lines.
                Some((_, runs_rss, _)) if refit && runs_rss > 9.0 * sigma * sigma * n => return None,
                Some((c, _, (s_c, lat))) if s_c > behind => {
                    // Past a corner the axis has not taken, the next lies off the axis.
                    if past_behind && lat.abs() > (0.5 * self.width_mm).max(min_turn.tan() * s_c.abs()) {
                        return None;
                    }
                    if tracing::enabled!(tracing::Level::TRACE) {
                        tracing::trace!(
                            "CORNER frame {} refit {refit} samples {n} at {s_c:.2} turn {:.0} seen {:.2}",
                            self.images,
                            c.turn_rad.to_degrees(),
                            c.seen_mm
                        );
                    }
                    // The bead runs on from the corner along the new leg: a
                    // ridge of its width across the leg, in profiles from the
                    // vertex on. The old leg's last samples and a stray ridge
                    // past the bead's end (or one far sample off it) fit two
                    // lines too, with plate between. Unless the leg leaves the
                    // view: then the samples decide.
                    let leg = Arc { origin_mm: c.at_mm, heading_rad: c.heading_rad, curvature_per_mm: 0.0 };
                    if let (3.., None) = self.bead_along(img, view, &leg, 0.0, 0.75 * self.width_mm) {
                        return None;
                    }
                    // The new leg seen for three quarters of a width at least: a
                    // crater's rounded end (half a width) bends the last samples too.
                    return (c.seen_mm >= 0.75 * self.width_mm).then_some(c);
                }
                Some((_, _, (s_c, _))) => {
                    points.retain(|p| arc.locate(*p).0 > s_c + 0.5 * self.width_mm);
                    past_behind = true;
                }
                None if !refit && rss >= 4.0 * sigma * sigma * n => points.retain(|p| arc.locate(*p).0 > behind),
                None => return None,
            }
            refit = true;
            // Stray samples past the end are sparse: the bead's are one a slice.
            let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let s = arc.locate(*p).0;
                (lo.min(s), hi.max(s))
            });
            if (points.len() as f64) * self.cfg.slice_px * self.calib.mm_per_px < 0.6 * (hi - lo) {
                return None;
            }
        }
        None
    }

    /// Where the bead turns by `c`, the other way of the bead it ends on, if
    /// it ends on one (a T) rather than turns: a ridge of its width across
    /// the vertex the other way too (three of four profiles from it). The
    /// samples see the side the prediction's window reaches, and the probes
    /// for a sharp turn look 20 to 110° off the heading: an oblique T's other
    /// way lies beyond. Under 30° the old leg itself lies near the other
    /// way. Once seen, a T stays one: arrived at it, the other way is read
    /// along a heading estimated from fewer samples.
    fn tee_other(&mut self, img: &Frame<u8>, view: &View, c: &Corner) -> Option<Corner> {
        if c.turn_rad.abs() < 30f64.to_radians() {
            return None;
        }
        let seen =
            self.junction_at.is_some_and(|q| (q[0] - c.at_mm[0]).hypot(q[1] - c.at_mm[1]) <= self.width_mm.max(1.5));
        let back = Arc { origin_mm: c.at_mm, heading_rad: c.heading_rad + std::f64::consts::PI, curvature_per_mm: 0.0 };
        if !seen {
            // The other way is the new leg's bead, of its width, not this
            // one's: a bar narrower (random 16-0179: 1.1 mm across a 1.6 mm
            // bead's end) or wider (5-0190: 4.0 across 2.1) than the bead
            // that ends on it was a corner, and the camera turned onto it.
            let w = self.width_mm;
            let leg = Arc { origin_mm: c.at_mm, heading_rad: c.heading_rad, curvature_per_mm: 0.0 };
            let leg_w = match self.ridge_along(img, view, &leg, 0.0, 0.75 * w, w) {
                (_, Some((_, lw))) => lw,
                _ => w,
            };
            if !matches!(self.ridge_along(img, view, &back, 0.0, 0.75 * leg_w, leg_w), (3.., Some(_))) {
                return None;
            }
        }
        self.junction_at = Some(c.at_mm);
        Some(Corner {
            heading_rad: back.heading_rad,
            turn_rad: c.turn_rad - std::f64::consts::PI.copysign(c.turn_rad),
            ..*c
        })
    }

    /// A turn by `c` found one way (among the samples, or by the probes for a
    /// sharp turn): the corner, logged as `note` ("…: the bead turns by N°")
    /// where given, or, where the bead it ends on runs the other way too, the
    /// junction's turn or end (see [`BeadTracker::junction`]).
    fn corner_or_junction(
        &mut self,
        d: &mut Decision,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        c: Corner,
        note: Option<&str>,
    ) -> (Option<Corner>, Option<f64>, bool) {
        // The bead goes on along its arc across the vertex: no corner and no
        // junction (a crossing bead, or a stray ridge, must not turn it).
        if c.turn_rad.abs() >= 30f64.to_radians() {
            let on = Arc { origin_mm: c.at_mm, heading_rad: c.heading_rad - c.turn_rad, ..*arc };
            if let (3.., Some(_)) = self.bead_along(img, view, &on, 0.75 * self.width_mm, 0.75 * self.width_mm) {
                d.rejected.push("a turn whose vertex the bead goes on across: no corner");
                return (None, None, false);
            }
        }
        match self.tee_other(img, view, &c) {
            Some(o) if c.turn_rad > o.turn_rad => self.junction(d, arc, c, o),
            Some(o) => self.junction(d, arc, o, c),
            None => {
                if let Some(note) = note {
                    d.rejected.push_fmt(format_args!("{note}: the bead turns by {:.0}°", c.turn_rad.to_degrees()));
                }
                (Some(c), None, false)
            }
        }
    }

    /// At a junction (the bead ends on another that runs both ways, `l` to
    /// the left and `rt` to the right): the branch the policy takes, or the
    /// end there, final.
    fn junction(&self, d: &mut Decision, arc: &Arc, l: Corner, rt: Corner) -> (Option<Corner>, Option<f64>, bool) {
        match self.cfg.policy {
            BeadPolicy::Left => {
                d.rejected.push("junction: policy left takes the left branch");
                (Some(l), None, false)
            }
            BeadPolicy::Right => {
                d.rejected.push("junction: policy right takes the right branch");
                (Some(rt), None, false)
            }
            BeadPolicy::History | BeadPolicy::Midline => {
                d.rejected.push("junction: the bead ends on another bead; policy history stops here");
                let at = [0.5 * (l.at_mm[0] + rt.at_mm[0]), 0.5 * (l.at_mm[1] + rt.at_mm[1])];
                (None, Some(arc.locate(at).0), true)
            }
        }
    }

    /// Contrast `c` over plate level `base` (levels of the median image),
    /// in the camera's counts: a shadow or the lamp's falloff scales plate
    /// and bead alike, and this ratio with them.
    fn relative(&self, c: f64, base: f64) -> f64 {
        let (low, k) = self.stretch_counts;
        c * k / (low + base * k)
    }

    /// The bead's levels, for telling more of it (a branch, a gap's far
    /// side) from other ridges.
    fn levels(&self, top: f64, base: f64) -> BeadLevels {
        BeadLevels {
            top,
            base,
            min_contrast: self.cfg.min_contrast.max(self.cfg.contrast_fraction * self.contrast),
            tol: 0.6 * (top - base).abs().max(2.0),
        }
    }

    /// The grey level at `p` (workobject mm), the mean of five samples
    /// across `normal` within half a bead width; NaN outside the crop.
    fn level_at(&mut self, img: &Frame<u8>, view: &View, p: [f64; 2], normal: [f64; 2]) -> f64 {
        let q = view.to_px(p).sub(view.roi);
        let n = view.dir_px(normal);
        let step = (0.25 * self.width_mm / self.calib.mm_per_px).max(0.5);
        sample_line(img, q, n, 2, step, &mut self.line);
        self.line.iter().map(|&v| f64::from(v)).sum::<f64>() / self.line.len().max(1) as f64
    }

    /// What lies past arc length `s_last` along `arc`, looking in direction
    /// `dir` (±1): the bead's tip, where the level on the axis falls below
    /// half-way between `top` and `base`, with plate past it for `room_mm`;
    /// or a view that ends or turns dark (occluded), or a level that stays
    /// up (bright).
    #[allow(clippy::too_many_arguments)]
    fn end_past(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        s_last: f64,
        dir: f64,
        top: f64,
        base: f64,
        room_mm: f64,
    ) -> Past {
        let mut prof = std::mem::take(&mut self.shape.prof);
        let mut smooth = std::mem::take(&mut self.shape.smooth);
        let mut crown = std::mem::take(&mut self.shape.crown);
        prof.clear();
        let past =
            self.end_past_in(img, view, arc, s_last, dir, top, base, room_mm, &mut prof, &mut smooth, &mut crown);
        (self.shape.prof, self.shape.smooth, self.shape.crown) = (prof, smooth, crown);
        past
    }

    /// [`BeadTracker::end_past`] with its buffers out of `self`.
    #[allow(clippy::too_many_arguments)]
    fn end_past_in(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        s_last: f64,
        dir: f64,
        top: f64,
        base: f64,
        room_mm: f64,
        prof: &mut Vec<(f64, f64)>,
        smooth: &mut Vec<f64>,
        crown: &mut Vec<f64>,
    ) -> Past {
        let m = self.calib.mm_per_px;
        let w = self.width_mm;
        let contrast = (top - base).abs().max(1.0);
        let step = (0.25 * m).max(0.05 * w);
        let axis = |me: &mut Self, s: f64| -> Option<f64> {
            let p = arc.point_at(s);
            if view.border(view.to_px(p)) < me.cfg.end_margin_px {
                return None;
            }
            let q = view.to_px(p).sub(view.roi);
            let n = view.dir_px(arc.normal_at(s));
            sample_line(img, q, n, 3, (0.35 * w / m / 3.0).max(0.5), &mut me.line);
            Some(me.line.iter().map(|&v| f64::from(v)).fold(f64::NEG_INFINITY, f64::max))
        };
        let mut s = s_last - dir * 1.5 * w;
        let mut cut = false;
        while (s - s_last) * dir <= 3.0 * w {
            match axis(self, s) {
                Some(v) => prof.push((s, v)),
                None if (s - s_last) * dir > 0.0 => {
                    cut = true;
                    break;
                }
                None => {}
            }
            s += dir * step;
        }
        let half_win = ((0.125 * w) / step).round().max(1.0) as usize;
        smooth.clear();
        smooth.extend((0..prof.len()).map(|i| {
            let (a, b) = (i.saturating_sub(half_win), (i + half_win + 1).min(prof.len()));
            prof[a..b].iter().map(|p| p.1).sum::<f64>() / (b - a) as f64
        }));
        // The crown: the bead's last width before its last sample.
        crown.clear();
        crown.extend(
            prof.iter()
                .zip(smooth.iter())
                .filter(|(p, _)| (p.0 - s_last) * dir <= 0.0 && (s_last - p.0) * dir <= w)
                .map(|(_, v)| *v),
        );
        let top_axis = if crown.is_empty() { top } else { median_in(crown) };
        let half = 0.5 * (top_axis.max(base + 0.5 * contrast) + base);
        // The tip: the first fall below half-way, past half a width behind
        // the last sample, that stays below for a fifth of a width.
        let stay = (0.2 * w).max(2.0 * step);
        let mut tip = None;
        let mut below_since: Option<(f64, f64)> = None;
        for i in 0..prof.len() {
            let (si, vi) = (prof[i].0, smooth[i]);
            if (si - s_last) * dir < -0.5 * w {
                continue;
            }
            if vi < half {
                if below_since.is_none() {
                    let at = match i.checked_sub(1).map(|k| (prof[k].0, smooth[k])) {
                        Some((s0, v0)) if v0 >= half && (si - s0).abs() <= 1.5 * step => {
                            s0 + (si - s0) * (v0 - half) / (v0 - vi)
                        }
                        _ => si,
                    };
                    below_since = Some((si, at));
                }
                if let Some((from, at)) = below_since
                    && (si - from) * dir >= stay
                {
                    if tracing::enabled!(tracing::Level::TRACE) {
                        tracing::trace!(
                            "TIP frame {} s_last {s_last:.2} w {w:.2} from {from:.2} at {at:.2} si {si:.2} half {half:.1} top_axis {top_axis:.1}",
                            self.images
                        );
                    }
                    tip = Some(at);
                    break;
                }
            } else {
                below_since = None;
            }
        }
        let Some(tip) = tip else { return if cut { Past::Occluded(None) } else { Past::Continues } };
        // Past the tip, plate at least half the way in view (a spatter or
        // specular spot may lie there); darker for half of it is an occluder.
        let (mut plate, mut dark, mut seen) = (0, 0, 0);
        for k in 1..=4 {
            let sk = tip + dir * (0.5 * w + room_mm * f64::from(k) / 4.0);
            let p = arc.point_at(sk);
            if view.border(view.to_px(p)) < self.cfg.end_margin_px {
                continue;
            }
            seen += 1;
            let level = self.level_at(img, view, p, arc.normal_at(sk));
            if !level.is_finite() || level < base - 0.5 * contrast {
                dark += 1;
            } else if level <= base + 0.5 * contrast {
                plate += 1;
            }
        }
        if seen < 2 {
            Past::Occluded(None)
        } else if 2 * dark >= seen {
            Past::Occluded(Some(tip))
        } else if 2 * plate >= seen {
            Past::Tip(tip)
        } else {
            Past::Bright(tip)
        }
    }

    /// Where the bead ends on another laid across it (a T whose bar is of
    /// another width, so no corner probe takes it): the arc length on `arc`
    /// where the bar's axis crosses it, or `None`. Its samples stop at the
    /// bar, whose level stays up along the axis past them. Beside the bead,
    /// 1.25 widths out on each side, lines along the heading cross the bar
    /// as a bright run with plate before and after it; the middle of the
    /// two runs' middles is the crossing (an oblique bar shifts them
    /// oppositely). Random 2-0094: a 2 mm bead ends on a 3.4 mm bar, and
    /// the camera stopped at the bar's near toe, 2.5 mm short.
    fn bar_across(&mut self, img: &Frame<u8>, view: &View, arc: &Arc, s_last: f64, top: f64, base: f64) -> Option<f64> {
        let m = self.calib.mm_per_px;
        let w = self.width_mm;
        // Clear of noise: the level is read between plate and crest.
        let contrast = top - base;
        if contrast.is_nan() || contrast < 1.5 * self.cfg.min_contrast {
            return None;
        }
        let level = base + 0.4 * contrast;
        let at = arc.point_at(s_last);
        let heading = arc.heading_at(s_last);
        let u = [heading.cos(), heading.sin()];
        let normal = arc.normal_at(s_last);
        let step_mm = (w / 12.0).max(0.5 * m);
        // From behind the tip by the soft flank (up to 2 mm) of a bar that
        // crosses at 60°, whose toe a width aside lies nearer.
        let (from, to) = (-(1.5 * w + 3.0), 2.0 * w + 10.0);
        let n = ((to - from) / step_mm).ceil() as usize;
        // The bar meets the bead's tip, and is a bead across it, not a
        // speck or the plate's shading: 1 mm to four widths or 8 mm wide,
        // crossing at 60° or more (random 10-0111: a bright band of the
        // plate 14 mm long beside a 1 mm bead).
        let (least, most) = ((0.5 * w).max(1.0), (4.0 * w).max(8.0) / 60f64.to_radians().sin());
        let mut mids = [f64::NAN; 2];
        for (k, side) in [1.0f64, -1.0].into_iter().enumerate() {
            // Clear of the bead's toe: the level is read across a width.
            let o = [at[0] + side * 1.25 * w * normal[0], at[1] + side * 1.25 * w * normal[1]];
            // The first bright run past plate, and plate past it.
            let (mut plate_before, mut run_start, mut run_end, mut closed) = (0.0f64, None, None, false);
            for j in 0..=n {
                let t = from + j as f64 * step_mm;
                let p = [o[0] + t * u[0], o[1] + t * u[1]];
                if view.border(view.to_px(p)) < self.cfg.end_margin_px {
                    return None;
                }
                let v = self.level_at(img, view, p, normal);
                if !v.is_finite() {
                    return None;
                }
                match run_start {
                    None if v < level => plate_before += step_mm,
                    None if plate_before >= 0.3 * w => run_start = Some(t),
                    None => plate_before = 0.0,
                    Some(_) if v >= level => run_end = None,
                    Some(_) => {
                        let e = *run_end.get_or_insert(t);
                        if t - e >= 0.3 * w {
                            closed = true;
                            break;
                        }
                    }
                }
            }
            let (Some(a), Some(b), true) = (run_start, run_end, closed) else { return None };
            if a > 1.5 * w || !(least..=most).contains(&(b - a)) {
                return None;
            }
            mids[k] = 0.5 * (a + b);
        }
        // A bar at 45° to the bead shifts them by 1.25 widths each.
        if (mids[0] - mids[1]).abs() > 2.5 * w {
            return None;
        }
        Some(s_last + 0.5 * (mids[0] + mids[1]))
    }

    /// The bead leaving the last sample (arc length `s_last` on `arc`) to
    /// the left and to the right: straight probes 20 to 110° off the
    /// heading, each read by profiles across it every half width from 1 to 5
    /// bead widths out (a wide bead in a small view leaves room for few) for
    /// a ridge of the learned width and contrast. The best direction
    /// each side (three in four of the profiles in view a ridge, at least
    /// three) is a corner where its line meets the heading's. A corner more
    /// than `step_mm` behind the camera is none: where a whole circle is in
    /// view, the samples' last is where the arc's length wraps round, half a
    /// lap behind, and a corner found past it counted as reached (random
    /// 1-0179: the camera turned onto the circle's far side).
    #[allow(clippy::too_many_arguments)]
    fn branches(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        s_last: f64,
        top: f64,
        base: f64,
        step_mm: f64,
    ) -> [Option<Corner>; 2] {
        let m = self.calib.mm_per_px;
        let w = self.width_mm;
        let at = arc.point_at(s_last);
        let heading = arc.heading_at(s_last);
        // A branch of this bead has its levels (a plate's corner between a
        // dark table and a lamp is a ridge too, at other levels).
        let levels = self.levels(top, base);
        let level_tol = levels.tol;
        let on_plate = |f: &ProfileFeature| levels.on_plate(f);
        // Or it runs into a darker zone (a lamp's, a shadow): flanks darker
        // than the bead's, a crest dimmer than its, and still a ridge.
        let least = self.cfg.min_contrast;
        let in_darker_zone = |f: &ProfileFeature| f.base < base - level_tol && f.top < top && f.contrast >= least;
        let width_px = w / m;
        // Bead tracked before is no branch: a bead that nears its own start
        // (a near-circle) shows it beside its end.
        let before_mm = self.progress_mm - (2.0 * step_mm + 2.0 * w).clamp(10.0, 60.0);
        let mut out = [None, None];
        let mut found = std::mem::take(&mut self.shape.found);
        let mut hits = std::mem::take(&mut self.shape.hits);
        let mut best_pts = std::mem::take(&mut self.shape.best);
        for (side, sign) in [(0usize, 1.0f64), (1, -1.0)] {
            let mut best: Option<(usize, f64)> = None;
            // Short of that, the probe that stands out: four hits at least,
            // three times the median probe's (random 2-0137: 4 of 9 at a
            // 49° corner under noise of a third of its contrast, 1 a probe).
            let mut standout: Option<(usize, f64)> = None;
            let mut standout_pts: Vec<[f64; 2]> = Vec::new();
            let mut hit_counts = [0usize; 19];
            for k in 0..=18 {
                let phi = heading + sign * (20.0 + 5.0 * f64::from(k)).to_radians();
                let u = [phi.cos(), phi.sin()];
                let normal = [-u[1], u[0]];
                let (mut in_view, mut contrast_sum) = (0usize, 0.0);
                // Widths of the hits, and how many lie in a darker zone.
                let (mut widths, mut faint) = ([0.0f64; 9], 0usize);
                hits.clear();
                // Every half width from one width out; where the view holds
                // fewer than three of those (a wide bead in a small view),
                // every quarter width from three quarters (still clear of
                // the bead's own toe).
                let fits = |d: f64| {
                    let q = [at[0] + d * w * u[0], at[1] + d * w * u[1]];
                    view.border(view.to_px(q)) >= self.cfg.end_margin_px + 0.5 * width_px
                };
                let (first, pitch) = if (0..9).filter(|&j| fits(1.0 + 0.5 * f64::from(j))).count() < 3 {
                    (0.75, 0.25)
                } else {
                    (1.0, 0.5)
                };
                for j in 0..9 {
                    let dist = (first + pitch * f64::from(j)) * w;
                    let q = [at[0] + dist * u[0], at[1] + dist * u[1]];
                    let Some(hit) =
                        self.probe_ridge(img, view, q, normal, &mut found, |f| on_plate(f) || in_darker_zone(f))
                    else {
                        continue;
                    };
                    // A profile dark where no ridge shows (a lamp's dark
                    // zone, a table) is occluded, as out of view: the leg
                    // may run on into it. (Darker also by half the flanks'
                    // level, to pass over a lamp's falloff, traded two
                    // random plates for two.)
                    if hit.is_none() && self.level_at(img, view, q, normal) < base - 0.5 * (top - base).abs().max(1.0) {
                        continue;
                    }
                    in_view += 1;
                    if let Some((off, f)) = hit {
                        let p = [q[0] + off * normal[0], q[1] + off * normal[1]];
                        if self.track.seen_before(p, before_mm) {
                            continue;
                        }
                        widths[hits.len()] = f.width;
                        faint += usize::from(in_darker_zone(&f) && (f.base - base).abs() > level_tol);
                        hits.push([q[0] + off * normal[0], q[1] + off * normal[1]]);
                        contrast_sum += f.contrast;
                    }
                }
                // A leg in a darker zone is a bead by its steady width (a
                // plate's corner between dark table and lamp is a wedge).
                let ws = &widths[..hits.len()];
                let steady =
                    ws.iter().copied().fold(0.0, f64::max) <= 1.4 * ws.iter().copied().fold(f64::INFINITY, f64::min);
                // Three quarters of the profiles in view find it, or half of them
                // and four at least: scratches and noise break a faint leg's
                // ridge (random 3-0095: 4 of 9 at a 52° corner, none off it).
                let most = 4 * hits.len() >= 3 * in_view || (hits.len() >= 4 && 2 * hits.len() >= in_view);
                let ok = in_view >= 3 && most && (faint == 0 || steady);
                hit_counts[k as usize] = hits.len();
                if !ok
                    && hits.len() >= 4
                    && (faint == 0 || steady)
                    && standout.is_none_or(|(h, c)| hits.len() > h || (hits.len() == h && contrast_sum > c))
                {
                    standout = Some((hits.len(), contrast_sum));
                    standout_pts.clear();
                    standout_pts.extend_from_slice(&hits);
                }
                if tracing::enabled!(tracing::Level::TRACE) {
                    tracing::trace!(
                        "PROBE frame {} side {side} phi {:.0} in_view {in_view} hits {}",
                        self.images,
                        (20.0 + 5.0 * f64::from(k)),
                        hits.len()
                    );
                }
                if ok && best.is_none_or(|(h, c)| hits.len() > h || (hits.len() == h && contrast_sum > c)) {
                    best = Some((hits.len(), contrast_sum));
                    best_pts.clear();
                    best_pts.extend_from_slice(&hits);
                }
            }
            if best.is_none()
                && let Some((h, c)) = standout
            {
                hit_counts.sort_unstable();
                if h >= 3 * hit_counts[9].max(1) {
                    best = Some((h, c));
                    best_pts.clear();
                    best_pts.extend_from_slice(&standout_pts);
                }
            }
            if best.is_some() {
                let pts = &best_pts;
                // The branch's line through its hits, away from the bead.
                let (c, mut u) = line_fit(pts);
                if u[0] * (c[0] - at[0]) + u[1] * (c[1] - at[1]) < 0.0 {
                    u = [-u[0], -u[1]];
                }
                let t = [heading.cos(), heading.sin()];
                let den = t[0] * u[1] - t[1] * u[0];
                if den.abs() > 0.2 {
                    let a = ((c[0] - at[0]) * u[1] - (c[1] - at[1]) * u[0]) / den;
                    let corner = [at[0] + a * t[0], at[1] + a * t[1]];
                    let seen =
                        pts.iter().map(|p| (p[0] - corner[0]) * u[0] + (p[1] - corner[1]) * u[1]).fold(0.0, f64::max);
                    let turn = (t[0] * u[1] - t[1] * u[0]).atan2(t[0] * u[0] + t[1] * u[1]);
                    out[side] =
                        Some(Corner { at_mm: corner, heading_rad: u[1].atan2(u[0]), turn_rad: turn, seen_mm: seen });
                }
            }
        }
        (self.shape.found, self.shape.hits, self.shape.best) = (found, hits, best_pts);
        out.map(|c| c.filter(|c| arc.locate(c.at_mm).0 >= -step_mm))
    }

    /// One probe profile across `normal` at `q` (workobject mm), read for a
    /// ridge of the learned width that `accept` takes: `None` when `q` lies
    /// within the border margin; else the one nearest the profile's middle,
    /// within 0.6 widths of it, as its offset along `normal` (mm) and its
    /// feature. (Shared by the corner and gap probes.)
    fn probe_ridge(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        q: [f64; 2],
        normal: [f64; 2],
        found: &mut Vec<ProfileFeature>,
        accept: impl Fn(&ProfileFeature) -> bool,
    ) -> Option<Option<(f64, ProfileFeature)>> {
        let m = self.calib.mm_per_px;
        let w = self.width_mm;
        let width_px = w / m;
        let qpx = view.to_px(q);
        if view.border(qpx) < self.cfg.end_margin_px + 0.5 * width_px {
            return None;
        }
        let step = (width_px / 12.0).clamp(0.5, 8.0);
        let n = ((1.25 * width_px) / step + 4.0).ceil() as usize;
        let tol = self.cfg.width_tolerance;
        sample_line(img, qpx.sub(view.roi), view.dir_px(normal), n, step, &mut self.line);
        features_into(&self.line, width_px / step, self.cfg.min_contrast, &mut self.profile, found);
        let ridge = found
            .iter()
            .filter(|f| f.kind == FeatureKind::Ridge)
            .filter(|f| {
                let wmm = f.width * step * m;
                wmm <= w * tol && wmm >= w / tol && accept(f)
            })
            .min_by(|a, b| (a.position - n as f64).abs().total_cmp(&(b.position - n as f64).abs()));
        Some(ridge.map(|f| ((f.position - n as f64) * step * m, *f)).filter(|(off, _)| off.abs() <= 0.6 * w))
    }

    /// The bead going on past a gap from its tip at arc length `t` along
    /// `arc`: straight probes up to 40° off the heading, each read by
    /// profiles every half width from one width to [`GAP_MAX_MM`] (a third
    /// of the view at most) past the tip, for a ridge of the bead's width and levels (as
    /// [`BeadTracker::branches`]). A probe's far side is its first run of
    /// four hits in a row (three where the view cuts it); the probe with the longest run (then the nearest
    /// far side) wins, and its line through the run is the way on, from the
    /// tip. A far side on bead tracked before `before_mm` of travel is the
    /// bead closing on itself, no way on. `None` if no probe sees a far side
    /// in view.
    #[allow(clippy::too_many_arguments)]
    fn bridge(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        t: f64,
        top: f64,
        base: f64,
        before_mm: f64,
    ) -> Option<Corner> {
        let m = self.calib.mm_per_px;
        let w = self.width_mm;
        if !(w.is_finite() && w > 0.0) {
            return None;
        }
        let at = arc.point_at(t);
        let heading = arc.heading_at(t);
        let levels = self.levels(top, base);
        let on_plate = |f: &ProfileFeature| levels.on_plate(f);
        // A gap bridged is at most a third of the view's shorter side (a
        // longer one looks like the end, docs/scenarios.md "Random plates").
        let reach_mm = gap_reach_mm(view, m);
        self.gap_at_border = false;
        let n_dist = ((reach_mm + 4.0 * w) / (0.5 * w)).ceil() as usize;
        let mut found = std::mem::take(&mut self.shape.found);
        let mut hits = std::mem::take(&mut self.shape.hits);
        let mut best_pts = std::mem::take(&mut self.shape.best);
        // (run length, far side distance)
        let mut best: Option<(usize, f64)> = None;
        for k in 0..=16 {
            let phi = heading + (-40.0 + 5.0 * f64::from(k)).to_radians();
            let u = [phi.cos(), phi.sin()];
            let normal = [-u[1], u[0]];
            hits.clear();
            let mut far: Option<f64> = None;
            let mut cut = false;
            let (mut off_lo, mut off_hi) = (0.0f64, 0.0f64);
            for j in 0..n_dist {
                let dist = (1.0 + 0.5 * j as f64) * w;
                let q = [at[0] + dist * u[0], at[1] + dist * u[1]];
                let Some(hit) = self.probe_ridge(img, view, q, normal, &mut found, on_plate) else {
                    cut = true;
                    break;
                };
                match hit {
                    Some((off, _)) => {
                        if hits.is_empty() {
                            far = Some(dist);
                            (off_lo, off_hi) = (off, off);
                        }
                        if hits.len() < 4 {
                            (off_lo, off_hi) = (off_lo.min(off), off_hi.max(off));
                        }
                        hits.push([q[0] + off * normal[0], q[1] + off * normal[1]]);
                        if hits.len() >= 8 {
                            break;
                        }
                    }
                    // A run of four ends the probe; a shorter one was noise.
                    None if hits.len() >= 4 => break,
                    None => {
                        hits.clear();
                        far = None;
                    }
                }
                if far.is_none() && dist > reach_mm + w {
                    break;
                }
            }
            // Four hits in a row (two widths of bead), or three the view cuts.
            // The first four lie along the probe: a bead's far side runs on in line, a
            // wide bright band (a table, a fixture) crossed at a slant drifts.
            let in_line = off_hi - off_lo <= 0.3 * w;
            let Some(d_far) = far.filter(|_| (hits.len() >= 4 || (cut && hits.len() >= 3)) && in_line) else {
                // A run the view's edge cuts short of a far side.
                if cut
                    && in_line
                    && far.is_some_and(|d| d <= reach_mm + w)
                    && !hits.is_empty()
                    && !(self.progress_mm > before_mm && hits.iter().any(|&p| self.track.seen_before(p, before_mm)))
                {
                    self.gap_at_border = true;
                }
                continue;
            };
            if self.progress_mm > before_mm && hits.iter().any(|&p| self.track.seen_before(p, before_mm)) {
                continue;
            }
            if tracing::enabled!(tracing::Level::TRACE) {
                tracing::trace!(
                    "BRIDGE frame {} phi {:.0} far {d_far:.2} run {}",
                    self.images,
                    -40.0 + 5.0 * f64::from(k),
                    hits.len()
                );
            }
            if best.is_none_or(|(r, d)| hits.len() > r || (hits.len() == r && d_far < d)) {
                best = Some((hits.len(), d_far));
                best_pts.clear();
                best_pts.extend_from_slice(&hits);
            }
        }
        // The way on: from the tip through the far side's run.
        let out = best.map(|_| corner_toward(at, heading, best_pts[best_pts.len() - 1]));
        (self.shape.found, self.shape.hits, self.shape.best) = (found, hits, best_pts);
        out
    }

    /// The bead going on past a gap from its tip at arc length `t` along
    /// `arc`: in line ([`BeadTracker::bridge`]), else turning in the gap
    /// ([`BeadTracker::bridge_turned`]). Says which in `d`.
    #[allow(clippy::too_many_arguments)]
    fn bridge_any(
        &mut self,
        d: &mut Decision,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        t: f64,
        top: f64,
        base: f64,
        before_mm: f64,
    ) -> Option<Corner> {
        if let Some(c) = self.bridge(img, view, arc, t, top, base, before_mm) {
            d.rejected.push_fmt(format_args!("a gap: the bead goes on {:.1} mm past its tip", c.seen_mm));
            return Some(c);
        }
        let c = self.bridge_turned(img, view, arc, t, top, base, before_mm)?;
        d.rejected.push_fmt(format_args!(
            "a gap in which the bead turns by {:.0}°: it goes on {:.1} mm past the turn",
            c.turn_rad.to_degrees().abs(),
            c.seen_mm
        ));
        Some(c)
    }

    /// The bead going on past a gap in which it turns (random 6-0192: an
    /// 81° corner inside an 8.5 mm gap), where no straight probe from the
    /// tip at arc length `t` along `arc` runs along the far side. Rays from
    /// the tip, up to 90° off the heading either side, find where each first
    /// meets bead level (the upper part of the way from `base` to `top`)
    /// within [`gap_reach_mm`]: a far side's start, perhaps. From each, legs
    /// up to 110° off the heading are read by profiles every half width from
    /// half a width on, for a ridge of the bead's width and levels; the leg
    /// with the longest run from its start (four at least, three where the
    /// view cuts it, within 0.15 widths of one line, its contrast over its
    /// plate within 1.6 times the bead's) is the far side, if it runs away
    /// from the tip and is a start: not a ridge both 1.5 and 2.5 widths back
    /// along its line (a bar that passes the tip, a plate's edge, runs on
    /// both ways). The flanks of each ridge differ by at most its crest
    /// over their mean (a strip of bright table beside a dark zone is a
    /// ridge of one plate flank and one dark). The way on turns
    /// where the heading's line meets the far side's (the corner in the
    /// gap), or, the two near parallel, at the tip toward the far side. A
    /// far side within a width of bead tracked before `before_mm` of travel,
    /// or of the start, is the bead closing on itself: no way on.
    /// (Probes, not ridge chains as on a first frame: those allocate, and
    /// a frame that follows the bead allocates nothing.)
    #[allow(clippy::too_many_arguments)]
    fn bridge_turned(
        &mut self,
        img: &Frame<u8>,
        view: &View,
        arc: &Arc,
        t: f64,
        top: f64,
        base: f64,
        before_mm: f64,
    ) -> Option<Corner> {
        let m = self.calib.mm_per_px;
        let w = self.width_mm;
        if !(w.is_finite() && w > 0.0 && m > 0.0 && (top - base).abs() >= 1.0) {
            return None;
        }
        let tip = arc.point_at(t);
        let heading = arc.heading_at(t);
        let tv = [heading.cos(), heading.sin()];
        let reach_mm = gap_reach_mm(view, m);
        let width_px = w / m;
        let margin = self.cfg.end_margin_px + 0.5 * width_px;
        let in_view = |p: [f64; 2]| view.border(view.to_px(p)) >= margin;
        let bead_level = base + 0.6 * (top - base);
        let bead_rel = self.relative(self.contrast, base);
        let levels = self.levels(top, base);
        // A ridge of the bead's levels with plate both sides: its flanks
        // differ by at most its crest over their mean (a bright strip of
        // table between the plate's edge and a lamp's dark zone is a ridge
        // too, one flank plate, the other dark).
        let on_plate = |f: &ProfileFeature| levels.on_plate(f) && f.contrast >= 0.5 * f.height;
        // Where each ray first meets bead level (at most one per ray, none
        // within 0.75 widths of another's).
        let mut starts = [[0.0f64; 2]; 37];
        let mut n_starts = 0;
        for k in 0..37 {
            let phi = heading + (-90.0 + 5.0 * f64::from(k)).to_radians();
            let u = [phi.cos(), phi.sin()];
            let normal = [-u[1], u[0]];
            let mut j = 0;
            loop {
                let dist = (1.0 + 0.5 * f64::from(j)) * w;
                j += 1;
                let q = [tip[0] + dist * u[0], tip[1] + dist * u[1]];
                if dist > reach_mm + w || !in_view(q) {
                    break;
                }
                let level = self.level_at(img, view, q, normal);
                if level >= bead_level {
                    // (Brighter than the bead by far: a table, a clamp, a
                    // spot, no bead.)
                    if level > top + levels.tol {
                        break;
                    }
                    let apart = starts[..n_starts].iter().all(|p| (p[0] - q[0]).hypot(p[1] - q[1]) > 0.75 * w);
                    if apart && !self.track.near_before(q, before_mm, w) {
                        starts[n_starts] = q;
                        n_starts += 1;
                    }
                    break;
                }
            }
        }
        let mut found = std::mem::take(&mut self.shape.found);
        let mut hits = std::mem::take(&mut self.shape.hits);
        let mut best_pts = std::mem::take(&mut self.shape.best);
        // (hits, far side distance)
        let mut best: Option<(usize, f64)> = None;
        for &q in &starts[..n_starts] {
            let d_mm = (q[0] - tip[0]).hypot(q[1] - tip[1]);
            let dq = [(q[0] - tip[0]) / d_mm, (q[1] - tip[1]) / d_mm];
            for k in 0..45 {
                let psi = heading + (-110.0 + 5.0 * f64::from(k)).to_radians();
                let v = [psi.cos(), psi.sin()];
                // Running on away from the tip.
                if v[0] * dq[0] + v[1] * dq[1] < 0.0 {
                    continue;
                }
                let normal = [-v[1], v[0]];
                hits.clear();
                let (mut n_in, mut cut) = (0usize, false);
                let mut rel = [0.0f64; 8];
                for i in 0..8 {
                    let dist = (0.5 + 0.5 * f64::from(i)) * w;
                    let p = [q[0] + dist * v[0], q[1] + dist * v[1]];
                    let Some(hit) = self.probe_ridge(img, view, p, normal, &mut found, on_plate) else {
                        cut = true;
                        break;
                    };
                    n_in += 1;
                    match hit {
                        Some((off, f)) => {
                            rel[hits.len()] = self.relative(f.contrast, f.base);
                            hits.push([p[0] + off * normal[0], p[1] + off * normal[1]]);
                        }
                        // A run from the start: a miss before four hits ends it.
                        None if hits.len() < 4 => break,
                        None => {}
                    }
                }
                let enough = if cut { hits.len() >= 3 } else { hits.len() >= 4 };
                // Its contrast over its plate the bead's, within 1.6 times
                // (a plate edge's bevel has twice the bead's, as in line).
                let far_rel = if hits.is_empty() { f64::NAN } else { median_in(&mut rel[..hits.len()]) };
                if !(far_rel <= 1.6 * bead_rel && 1.6 * far_rel >= bead_rel) {
                    continue;
                }
                if !enough
                    || 4 * hits.len() < 3 * n_in
                    || line_residual(&hits) > 0.15 * w
                    || best.is_some_and(|(h, d)| hits.len() < h || (hits.len() == h && d_mm >= d))
                {
                    continue;
                }
                // A start: no ridge of the bead on the line before it (a bar
                // that passes the tip runs on both ways; the ray may meet a
                // far side a width past its start).
                // (On the hits' own line, back from the first: the probes'
                // heading is a 5° step off it.)
                let (h0, (_, hu)) = (hits[0], line_fit(&hits));
                let hu = if hu[0] * v[0] + hu[1] * v[1] < 0.0 { [-hu[0], -hu[1]] } else { hu };
                let hn = [-hu[1], hu[0]];
                let mut before = 0;
                for b in [1.5, 2.5] {
                    let p = [h0[0] - b * w * hu[0], h0[1] - b * w * hu[1]];
                    before +=
                        usize::from(matches!(self.probe_ridge(img, view, p, hn, &mut found, on_plate), Some(Some(_))));
                }
                if before == 2 {
                    continue;
                }
                if self.progress_mm > before_mm && hits.iter().any(|&p| self.track.near_before(p, before_mm, w)) {
                    continue;
                }
                best = Some((hits.len(), d_mm));
                best_pts.clear();
                best_pts.extend_from_slice(&hits);
            }
        }
        if tracing::enabled!(tracing::Level::TRACE)
            && let Some((h, d)) = best
        {
            tracing::trace!("BRIDGE_TURNED frame {} starts {n_starts} far {d:.2} hits {h}", self.images);
        }
        let out = best.and_then(|_| {
            // The far side's line through its hits, away from the tip.
            let pts = &best_pts;
            let (c, mut u) = line_fit(pts);
            if u[0] * (c[0] - tip[0]) + u[1] * (c[1] - tip[1]) < 0.0 {
                u = [-u[0], -u[1]];
            }
            let den = tv[0] * u[1] - tv[1] * u[0];
            let a = if den.abs() > 0.2 { ((c[0] - tip[0]) * u[1] - (c[1] - tip[1]) * u[0]) / den } else { f64::NAN };
            if !(a.is_finite() && (-w..=reach_mm + 2.0 * w).contains(&a)) {
                // Near parallel: from the tip through the far side's run.
                return Some(corner_toward(tip, heading, pts[pts.len() - 1]));
            }
            let at = [tip[0] + a * tv[0], tip[1] + a * tv[1]];
            let seen = pts.iter().map(|p| (p[0] - at[0]) * u[0] + (p[1] - at[1]) * u[1]).fold(0.0, f64::max);
            let turn = (tv[0] * u[1] - tv[1] * u[0]).atan2(tv[0] * u[0] + tv[1] * u[1]);
            (seen > 0.0).then_some(Corner { at_mm: at, heading_rad: u[1].atan2(u[0]), turn_rad: turn, seen_mm: seen })
        });
        (self.shape.found, self.shape.hits, self.shape.best) = (found, hits, best_pts);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::Tracker;
    use beadtrack_core::{DetectionMode, NoBeadReason, Roi};

    const W: usize = 320;
    const H: usize = 256;
    const MM: f64 = 0.1;

    /// Stage images of a 3 mm bead along y = 50 mm from x = 0 to `end_x`
    /// (none when `visible` is false), seen from `pose`.
    fn frame(pose: Pose, end_x: f64, visible: bool) -> StageImages {
        let mut median = Frame::filled(W, H, 90u8);
        let mut morph = Frame::filled(W, H, 0u8);
        for v in 0..H {
            for u in 0..W {
                let x = pose.x_mm + (u as f64 - (W as f64 - 1.0) / 2.0) * MM;
                let y = pose.y_mm + (v as f64 - (H as f64 - 1.0) / 2.0) * MM;
                let d = if x <= end_x { (y - 50.0).abs() } else { (x - end_x).hypot(y - 50.0) };
                if visible && x >= 0.0 {
                    let g = 90.0 + 120.0 / (1.0 + ((d - 1.5) / 0.15).exp());
                    median.as_mut_slice()[v * W + u] = g as u8;
                    if d <= 1.5 {
                        morph.as_mut_slice()[v * W + u] = 255;
                    }
                }
            }
        }
        StageImages { median, morph, ..StageImages::default() }
    }

    /// A straight chain through `p` with unit direction `dir`, 100 px long.
    fn line_chain(p: [f64; 2], dir: [f64; 2], scale_px: f64, strength: f64) -> RidgeChain {
        let normal = Point2::new(-dir[1], dir[0]);
        let points = (-50..=50)
            .map(|k| beadtrack_vision::ridge::RidgePoint {
                point: Point2::new(p[0] + f64::from(k) * dir[0], p[1] + f64::from(k) * dir[1]),
                normal,
                strength: strength as f32,
                contrast: 10.0,
            })
            .collect();
        RidgeChain {
            points,
            scale_px,
            length_px: 100.0,
            strength,
            contrast: 10.0,
            response: 1.0,
            ..RidgeChain::default()
        }
    }

    /// Machining stripes are ridges at one spacing, each with a like twin on
    /// either side; a bead across them, a bead beside one other, and the
    /// stripes at the field's edge are not.
    #[test]
    fn evenly_spaced_parallel_ridges_are_texture_and_a_bead_is_not() {
        let along = [1.0, 0.0];
        let mut chains: Vec<RidgeChain> =
            (0..5).map(|k| line_chain([160.0, 60.0 + 26.0 * f64::from(k)], along, 8.0, 14.0)).collect();
        // A bead across the stripes at 36°, wider and stronger.
        let (c, s) = (36f64.to_radians().cos(), 36f64.to_radians().sin());
        chains.push(line_chain([160.0, 128.0], [c, s], 32.0, 43.0));
        // Two beads side by side, 40 px apart, elsewhere.
        chains.push(line_chain([400.0, 300.0], [0.0, 1.0], 8.0, 14.0));
        chains.push(line_chain([440.0, 300.0], [0.0, 1.0], 8.0, 14.0));
        let texture: Vec<bool> = (0..chains.len()).map(|i| periodic_texture(&chains, i)).collect();
        assert_eq!(texture, [false, true, true, true, false, false, false, false]);
    }

    fn det() -> BeadDetection {
        BeadDetection::not_found(DetectionMode::General, Roi::full(W, H), NoBeadReason::ConstantFrame)
    }

    fn drive(
        t: &mut BeadTracker,
        pose: &mut Pose,
        end_x: f64,
        visible: impl Fn(Pose) -> bool,
        frames: usize,
    ) -> Vec<Decision> {
        let mut out = Vec::new();
        for _ in 0..frames {
            let d = t.decide(&det(), &frame(*pose, end_x, visible(*pose)), W, H, *pose);
            *pose = pose.moved(d.command);
            let stop = d.stop.is_some();
            out.push(d);
            if stop {
                break;
            }
        }
        out
    }

    #[test]
    fn follows_the_axis_and_stops_at_the_crater_centre() {
        let mut t = BeadTracker::new(BeadConfig::default(), Calibration::with_scale(MM));
        let mut pose = Pose::new(10.0, 50.6, 0.0);
        let ds = drive(&mut t, &mut pose, 60.0, |_| true, 40);
        let last = ds.last().unwrap();
        assert!(matches!(last.stop, Some(StopReason::BeadEnd { .. })), "{last:?}");
        assert!((pose.y_mm - 50.0).abs() < 0.05, "on the axis: {pose:?}");
        // The tip is at 61.5 (a round cap); the end of the axis at 60.
        assert!((pose.x_mm - 60.0).abs() < 0.5, "at the end: {pose:?}");
        assert!(ds.iter().all(|d| d.confidence.is_some() && d.state.is_some()));
        assert!(
            ds[1..].iter().all(|d| d.confidence.unwrap() > 0.5),
            "{:?}",
            ds.iter().map(|d| d.confidence).collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_lost_bead_is_searched_for_within_bounds_then_given_up() {
        let cfg = BeadConfig::default();
        let mut t = BeadTracker::new(cfg.clone(), Calibration::with_scale(MM));
        let mut pose = Pose::new(10.0, 50.6, 0.0);
        // The bead vanishes from every frame once the camera passes x = 30 mm.
        let ds = drive(&mut t, &mut pose, 200.0, |p| p.x_mm < 30.0, 80);
        let last = ds.last().unwrap();
        assert_eq!(last.stop, Some(StopReason::NoBead), "{last:?}");
        let first_search = ds.iter().position(|d| d.action == Action::Search).expect("searched");
        let searches = ds.iter().filter(|d| d.action == Action::Search).count();
        // Steps of a third of 25.6 mm: coasting 16 mm is 1 move, a spiral of
        // radius 16 mm is 1 ring of 8, then the return.
        assert_eq!(searches, 1 + 8 + 1, "{searches}");
        assert!(ds[first_search..].iter().all(|d| d.confidence == Some(0.0)));
        // It comes back to where the bead was last seen.
        assert!(pose.x_mm < 30.0 + 8.6 && (pose.y_mm - 50.0).abs() < 0.2, "{pose:?}");
    }

    #[test]
    fn a_bead_found_again_during_the_search_is_followed() {
        let mut t = BeadTracker::new(BeadConfig::default(), Calibration::with_scale(MM));
        let mut pose = Pose::new(10.0, 50.6, 0.0);
        // A stretch from x = 30 to 40 mm where the camera sees nothing.
        let visible = |p: Pose| !(30.0..40.0).contains(&p.x_mm);
        let ds = drive(&mut t, &mut pose, 120.0, visible, 80);
        assert!(ds.iter().any(|d| d.action == Action::Search));
        assert!(ds.iter().any(|d| d.rejected.iter().any(|r| r == "bead recovered")), "recovered");
        assert!(matches!(ds.last().unwrap().stop, Some(StopReason::BeadEnd { .. })));
        assert!((pose.x_mm - 120.0).abs() < 0.5 && (pose.y_mm - 50.0).abs() < 0.05, "{pose:?}");
    }

    #[test]
    fn bad_frames_give_no_bead_not_a_panic() {
        let mut t = BeadTracker::new(BeadConfig::default(), Calibration::with_scale(MM));
        let d = t.decide(&det(), &StageImages::default(), W, H, Pose::new(0.0, 0.0, 0.0));
        assert_eq!(d.stop, Some(StopReason::NoBead));
        let mut t = BeadTracker::new(BeadConfig::default(), Calibration::with_scale(MM));
        let black =
            StageImages { median: Frame::filled(W, H, 0), morph: Frame::filled(W, H, 0), ..StageImages::default() };
        assert_eq!(t.decide(&det(), &black, W, H, Pose::new(0.0, 0.0, 0.0)).stop, Some(StopReason::NoBead));
        let white =
            StageImages { median: Frame::filled(W, H, 255), morph: Frame::filled(W, H, 255), ..StageImages::default() };
        let mut t = BeadTracker::new(BeadConfig::default(), Calibration::with_scale(MM));
        assert_eq!(t.decide(&det(), &white, W, H, Pose::new(0.0, 0.0, 0.0)).stop, Some(StopReason::NoBead));
    }

    #[test]
    fn config_errors_name_the_key() {
        let bad = BeadConfig { window_mm: f64::NAN, ..BeadConfig::default() };
        assert!(bad.validate().unwrap_err().contains("beadtrack.window_mm"));
        let bad = BeadConfig { width_tolerance: 0.5, ..BeadConfig::default() };
        assert!(bad.validate().unwrap_err().contains("width_tolerance"));
        assert!(BeadConfig::default().validate().is_ok());
    }

    /// The lag compensation's rule for a landed move (`settle`).
    fn pending_after(moves: &[[f64; 2]], moved: [f64; 2]) -> usize {
        let mut t = BeadTracker::new(BeadConfig::default(), Calibration::with_scale(MM));
        t.last_pose = Some([0.0, 0.0]);
        t.pending.extend(moves.iter().map(|&m| (m, 0)));
        t.settle(moved);
        t.pending.len()
    }

    #[test]
    fn a_move_counts_as_landed_with_an_execution_error_but_not_mid_way() {
        let m = [8.0, 0.0];
        // Not moved yet (a lagging robot): still pending.
        assert_eq!(pending_after(&[m], [0.0, 0.0]), 1);
        // Landed, 10 % off along and across: landed.
        assert_eq!(pending_after(&[m], [8.8, 0.0]), 0);
        assert_eq!(pending_after(&[m], [7.2, 0.8]), 0);
        // 40 % off across (a robot executing badly): still landed.
        assert_eq!(pending_after(&[m], [8.0, 3.2]), 0);
        // Seen mid-move, 60 % or 65 % there: not yet.
        assert_eq!(pending_after(&[m], [4.8, 0.0]), 1);
        assert_eq!(pending_after(&[m], [5.2, 0.0]), 1);
        // Two pending moves, the first landed: one left.
        assert_eq!(pending_after(&[m, [0.0, 8.0]], [8.3, 0.2]), 1);
        // Both landed.
        assert_eq!(pending_after(&[m, [0.0, 8.0]], [8.3, 7.7]), 0);
    }

    /// Regression (seq1a under `move_error=0.1,move_error_mm=0.2`): short
    /// corrections at the bead's end landed 0.5 mm off, stayed pending, and
    /// each next command repeated them; the camera swung ±9 mm across the end.
    #[test]
    fn a_short_correction_lands_with_the_robots_absolute_error() {
        assert_eq!(pending_after(&[[0.1, 1.2]], [0.5, 1.7]), 0);
        assert_eq!(pending_after(&[[0.1, 1.2]], [-0.3, 0.9]), 0);
        // Not moved: still pending.
        assert_eq!(pending_after(&[[0.1, 1.2]], [0.0, 0.0]), 1);
    }
}
