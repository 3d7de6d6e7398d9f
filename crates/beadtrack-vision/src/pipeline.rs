//! The two detection pipelines of the thesis, chained over reusable buffers.
//!
//! `general` (section 4.2): crop → stretch → median → Otsu → Otsu-Canny →
//! convex hull → minimum-area rectangle, orientation by the hull's moments.
//! `straight` (section 4.1): crop → stretch → median → Otsu binarisation →
//! morphology → Canny → Hough segments → axis-aligned rectangle.

use std::time::Instant;

use beadtrack_core::{AnyFrame, BeadDetection, DetectionMode, Frame, FrameView, NoBeadReason, Pixel, Point2};

use crate::canny::{self, CannyScratch, HighThreshold};
use crate::config::{CannyHigh, CannySource, DetectConfig, OtsuScale};
use crate::morphology::{self, Connectivity, MorphScratch, RectElement};
use crate::stretch::{self, StretchLimits, StretchScratch};
use crate::{ConfigError, DetectError, hough, hull, median, moments, otsu, rect};

/// Every intermediate image of one frame (Figure 8 a–i), for `--stages`.
#[derive(Debug, Clone, Default)]
pub struct StageImages {
    /// The cropped region, in the frame's own sample type.
    pub crop: Option<AnyFrame>,
    /// After the contrast stretch (8-bit).
    pub stretch: Frame<u8>,
    /// After the median filter (8-bit); Otsu's level is computed on this image.
    pub median: Frame<u8>,
    /// Otsu binarisation of the median image (0/255).
    pub binary: Frame<u8>,
    /// After morphology (0/255).
    pub morph: Frame<u8>,
    /// Canny edges (0/255); the hull and rectangle are those of these pixels.
    pub edges: Frame<u8>,
}

/// Wall time of each stage of the last frame, in seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Crop (a view; no copy).
    pub crop_s: f64,
    /// stretchlim + imadjust.
    pub stretch_s: f64,
    /// Median filter.
    pub median_s: f64,
    /// Histogram and Otsu.
    pub otsu_s: f64,
    /// Binarisation and morphology (straight mode, or when asked for).
    pub morph_s: f64,
    /// Canny.
    pub canny_s: f64,
    /// Edge points and convex hull.
    pub hull_s: f64,
    /// Minimum-area rectangle and vertex order.
    pub rect_s: f64,
    /// Second moments.
    pub moments_s: f64,
    /// Hough transform, peaks and segments (straight mode).
    pub hough_s: f64,
    /// Whole frame.
    pub total_s: f64,
}

impl StageTimes {
    /// Stage names and times, in pipeline order.
    pub fn named(&self) -> [(&'static str, f64); 11] {
        [
            ("crop", self.crop_s),
            ("stretch", self.stretch_s),
            ("median", self.median_s),
            ("otsu", self.otsu_s),
            ("morph", self.morph_s),
            ("canny", self.canny_s),
            ("hull", self.hull_s),
            ("rect", self.rect_s),
            ("moments", self.moments_s),
            ("hough", self.hough_s),
            ("total", self.total_s),
        ]
    }
}

#[derive(Debug, Clone)]
struct Workspace {
    stretch: StretchScratch,
    images: StageImages,
    median: median::MedianScratch,
    morph: MorphScratch,
    morph_tmp: Frame<u8>,
    canny: CannyScratch,
    points: Vec<Point2>,
    hough_acc: hough::HoughAccumulator,
    hough: hough::HoughScratch,
    peaks: Vec<hough::HoughPeak>,
    lines: Vec<hough::HoughLine>,
    ends: Vec<Point2>,
    hist: [u32; 256],
    flat: Frame<u8>,
    integral: Vec<u32>,
}

impl Default for Workspace {
    fn default() -> Self {
        Workspace {
            stretch: StretchScratch::default(),
            images: StageImages::default(),
            median: median::MedianScratch::default(),
            morph: MorphScratch::default(),
            morph_tmp: Frame::default(),
            canny: CannyScratch::default(),
            points: Vec::new(),
            hough_acc: hough::HoughAccumulator::default(),
            hough: hough::HoughScratch::default(),
            peaks: Vec::new(),
            lines: Vec::new(),
            ends: Vec::new(),
            hist: [0; 256],
            flat: Frame::default(),
            integral: Vec::new(),
        }
    }
}

/// How far a frame goes through the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Depth {
    /// Crop, stretch and median only.
    Preprocess,
    /// The whole detection.
    Detect,
    /// The whole detection, keeping every stage image.
    Stages,
}

/// The output vectors of a previous detection, refilled instead of allocated.
#[derive(Debug, Default)]
struct Reused {
    hull: Vec<Point2>,
    lines: Vec<[Point2; 2]>,
}

/// Bead detector: a validated configuration and the buffers it reuses.
#[derive(Debug, Clone)]
pub struct Detector {
    cfg: DetectConfig,
    ws: Workspace,
    timing: bool,
    times: StageTimes,
}

/// Samples the pipeline can stretch.
trait Stretchable: Pixel {
    /// stretchlim and imadjust into `dst`; returns the limits.
    fn stretch(
        v: &FrameView<'_, Self>,
        cfg: &DetectConfig,
        s: &mut StretchScratch,
        dst: &mut Frame<u8>,
    ) -> Result<StretchLimits, DetectError>;
    fn wrap(f: Frame<Self>) -> AnyFrame;
}

macro_rules! int_stretchable {
    ($t:ty, $v:ident) => {
        impl Stretchable for $t {
            fn stretch(
                v: &FrameView<'_, Self>,
                cfg: &DetectConfig,
                s: &mut StretchScratch,
                dst: &mut Frame<u8>,
            ) -> Result<StretchLimits, DetectError> {
                Ok(stretch::stretch_int_to_u8::<$t>(v, &cfg.stretch, s, dst))
            }
            fn wrap(f: Frame<Self>) -> AnyFrame {
                AnyFrame::$v(f)
            }
        }
    };
}
int_stretchable!(u8, U8);
int_stretchable!(u16, U16);

macro_rules! float_stretchable {
    ($t:ty, $v:ident) => {
        impl Stretchable for $t {
            fn stretch(
                v: &FrameView<'_, Self>,
                cfg: &DetectConfig,
                s: &mut StretchScratch,
                dst: &mut Frame<u8>,
            ) -> Result<StretchLimits, DetectError> {
                let lim = stretch::stretch_limits_float(v, &cfg.stretch, s)
                    .map_err(|(count, x, y)| DetectError::NonFinite { count, x, y })?;
                stretch::adjust_float_to_u8(v, lim, &cfg.stretch, dst);
                Ok(lim)
            }
            fn wrap(f: Frame<Self>) -> AnyFrame {
                AnyFrame::$v(f)
            }
        }
    };
}
float_stretchable!(f32, F32);
float_stretchable!(f64, F64);

struct Clock {
    on: bool,
    last: Option<Instant>,
}

impl Clock {
    fn new(on: bool) -> Self {
        Clock { on, last: on.then(Instant::now) }
    }
    fn lap(&mut self) -> f64 {
        match (self.on, self.last) {
            (true, Some(t)) => {
                let now = Instant::now();
                self.last = Some(now);
                (now - t).as_secs_f64()
            }
            _ => 0.0,
        }
    }
}

impl Detector {
    /// A detector for a configuration, validated once here.
    pub fn new(cfg: DetectConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Detector { cfg, ws: Workspace::default(), timing: false, times: StageTimes::default() })
    }

    /// The configuration in use.
    pub fn config(&self) -> &DetectConfig {
        &self.cfg
    }

    /// Records per-stage wall times from now on (a few `Instant::now` per frame).
    pub fn set_timing(&mut self, on: bool) {
        self.timing = on;
    }

    /// Per-stage times of the last frame (zero unless timing is on).
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }

    /// The stage images of the last frame. Binary and morph images are only
    /// current when the mode needed them or the frame ran with stages.
    pub fn stage_images(&self) -> &StageImages {
        &self.ws.images
    }

    /// Detects the bead in a frame of any sample type.
    pub fn detect(&mut self, frame: &AnyFrame) -> Result<BeadDetection, DetectError> {
        self.detect_any(frame, Depth::Detect, Reused::default())
    }

    /// [`Detector::detect`] into `out`, reusing the capacity of its hull:
    /// in steady state a general-mode frame allocates nothing
    /// (`tests/alloc.rs` counts). On an error `out` reads as no bead
    /// (`found` false, no hull, no rectangle), so a stale result cannot pass.
    pub fn detect_into(&mut self, frame: &AnyFrame, out: &mut BeadDetection) -> Result<(), DetectError> {
        self.detect_any_into(frame, Depth::Detect, out)
    }

    /// [`Detector::detect_with_stages`] into `out`, as [`Detector::detect_into`].
    pub fn detect_with_stages_into(&mut self, frame: &AnyFrame, out: &mut BeadDetection) -> Result<(), DetectError> {
        self.detect_any_into(frame, Depth::Stages, out)
    }

    /// Only the crop, contrast stretch and median filter (thesis 4.1.1 to
    /// 4.1.2), into [`Detector::stage_images`]' `stretch` and `median`, for
    /// a tracker that reads the bead from the median image itself. `out`
    /// holds the crop and the stretch limits, `found` false with
    /// [`NoBeadReason::NotComputed`]. About a third of a detection's cost.
    pub fn preprocess_into(&mut self, frame: &AnyFrame, out: &mut BeadDetection) -> Result<(), DetectError> {
        self.detect_any_into(frame, Depth::Preprocess, out)
    }

    fn detect_any_into(&mut self, frame: &AnyFrame, depth: Depth, out: &mut BeadDetection) -> Result<(), DetectError> {
        let reused = Reused { hull: std::mem::take(&mut out.hull), lines: std::mem::take(&mut out.lines) };
        match self.detect_any(frame, depth, reused) {
            Ok(d) => {
                *out = d;
                Ok(())
            }
            Err(e) => {
                out.found = false;
                out.rect = None;
                out.center = None;
                Err(e)
            }
        }
    }

    /// Detects and keeps every stage image (see [`Detector::stage_images`]).
    pub fn detect_with_stages(&mut self, frame: &AnyFrame) -> Result<BeadDetection, DetectError> {
        self.detect_any(frame, Depth::Stages, Reused::default())
    }

    /// Detects the bead in a 16-bit frame.
    pub fn detect_u16(&mut self, frame: &Frame<u16>) -> Result<BeadDetection, DetectError> {
        self.run(frame, Depth::Detect, Reused::default())
    }

    /// Detects the bead in an 8-bit frame.
    pub fn detect_u8(&mut self, frame: &Frame<u8>) -> Result<BeadDetection, DetectError> {
        self.run(frame, Depth::Detect, Reused::default())
    }

    fn detect_any(&mut self, frame: &AnyFrame, depth: Depth, reused: Reused) -> Result<BeadDetection, DetectError> {
        match frame {
            AnyFrame::U8(f) => self.run(f, depth, reused),
            AnyFrame::U16(f) => self.run(f, depth, reused),
            AnyFrame::F32(f) => self.run(f, depth, reused),
            AnyFrame::F64(f) => self.run(f, depth, reused),
        }
    }

    /// `reused` holds the buffers the detection's hull and lines are written into.
    fn run<T: Stretchable>(
        &mut self,
        frame: &Frame<T>,
        depth: Depth,
        reused: Reused,
    ) -> Result<BeadDetection, DetectError> {
        let mut clock = Clock::new(self.timing);
        let t0 = clock.last;
        let mut times = StageTimes::default();
        let result = self.run_inner(frame, depth, &mut clock, &mut times, reused);
        if let Some(t0) = t0 {
            times.total_s = t0.elapsed().as_secs_f64();
        }
        self.times = times;
        result
    }

    fn run_inner<T: Stretchable>(
        &mut self,
        frame: &Frame<T>,
        depth: Depth,
        clock: &mut Clock,
        times: &mut StageTimes,
        reused: Reused,
    ) -> Result<BeadDetection, DetectError> {
        let cfg = &self.cfg;
        let ws = &mut self.ws;
        let stages = depth == Depth::Stages;
        let (w, h) = (frame.width(), frame.height());
        if w == 0 || h == 0 {
            return Err(DetectError::EmptyFrame { width: w, height: h });
        }
        let roi = crate::crop::crop_roi(&cfg.crop, w, h)?;
        let view = frame.view(roi)?;
        if stages {
            ws.images.crop = Some(T::wrap(view.to_frame()));
        }
        times.crop_s = clock.lap();

        let lim = T::stretch(&view, cfg, &mut ws.stretch, &mut ws.images.stretch)?;
        times.stretch_s = clock.lap();

        median::median_filter(
            &ws.images.stretch,
            cfg.median.size,
            cfg.median.border,
            &mut ws.median,
            &mut ws.images.median,
        );
        times.median_s = clock.lap();
        if depth == Depth::Preprocess {
            let Reused { hull: mut hull_buf, lines: mut lines_buf } = reused;
            hull_buf.clear();
            lines_buf.clear();
            let mut det = BeadDetection::not_found(cfg.mode, roi, NoBeadReason::NotComputed);
            (det.hull, det.lines, det.stretch_low, det.stretch_high) = (hull_buf, lines_buf, lim.low, lim.high);
            return Ok(det);
        }

        otsu::histogram_u8(&ws.images.median, &mut ws.hist);
        let o = otsu::otsu_from_histogram(&ws.hist);
        let constant = ws.hist.iter().filter(|&&c| c > 0).count() <= 1;
        times.otsu_s = clock.lap();

        let mode = cfg.mode;
        let source = cfg.canny_source();
        let mut det = BeadDetection::not_found(mode, roi, NoBeadReason::ConstantFrame);
        let Reused { hull: mut hull_buf, lines: mut lines_buf } = reused;
        hull_buf.clear();
        lines_buf.clear();
        det.hull = hull_buf;
        det.lines = lines_buf;
        det.stretch_low = lim.low;
        det.stretch_high = lim.high;
        det.otsu_level = o.level;
        det.separability = o.separability;

        let needs_mask = stages || source == CannySource::Morph || mode == DetectionMode::Straight;
        if needs_mask {
            if cfg.otsu.flatten_radius_px > 0 {
                otsu::flatten(&ws.images.median, cfg.otsu.flatten_radius_px, &mut ws.integral, &mut ws.flat);
                let mut hist = [0u32; 256];
                otsu::histogram_u8(&ws.flat, &mut hist);
                let level = otsu::otsu_from_histogram(&hist).level;
                otsu::binarize(&ws.flat, level, &mut ws.images.binary);
            } else {
                otsu::binarize(&ws.images.median, o.level, &mut ws.images.binary);
            }
            let imgs = &mut ws.images;
            imgs.morph.reshape(imgs.binary.width(), imgs.binary.height());
            imgs.morph.as_mut_slice().copy_from_slice(imgs.binary.as_slice());
            for step in &cfg.morphology.steps {
                let se = RectElement { width: step.width, height: step.height, anchor: cfg.morphology.anchor };
                morphology::morph(&imgs.morph, step.op, se, &mut ws.morph, &mut ws.morph_tmp);
                std::mem::swap(&mut imgs.morph, &mut ws.morph_tmp);
            }
            if cfg.morphology.fill_holes {
                morphology::fill_holes(&mut imgs.morph, Connectivity::Four, &mut ws.morph);
            }
        }
        times.morph_s = clock.lap();

        if constant && !stages {
            return Ok(det);
        }
        let src = if source == CannySource::Morph { &ws.images.morph } else { &ws.images.median };
        let rule = match cfg.canny.high {
            CannyHigh::Otsu { scale, of: OtsuScale::GrayLevels } => {
                HighThreshold::Magnitude(scale * f64::from(o.level))
            }
            CannyHigh::Otsu { scale, of: OtsuScale::MaxGradient } => {
                HighThreshold::FractionOfMax(scale * f64::from(o.level) / 255.0)
            }
            CannyHigh::Percentile { not_edge_fraction } => HighThreshold::Percentile(not_edge_fraction),
            CannyHigh::Fixed { value } => HighThreshold::Magnitude(value),
        };
        let (high, n_edges) = canny::canny_with_extremes(
            src,
            (rule, cfg.canny.low_ratio),
            (cfg.canny.gradient, cfg.canny.nms_ties),
            &mut ws.canny,
            &mut ws.images.edges,
            Some(&mut ws.points),
        );
        let low = cfg.canny.low_ratio * high;
        det.canny_low = low;
        det.canny_high = high;
        det.edge_pixels = n_edges;
        times.canny_s = clock.lap();

        if constant {
            return Ok(det);
        }
        if o.separability < cfg.otsu.min_separability {
            det.no_bead = Some(NoBeadReason::LowSeparability {
                separability: o.separability,
                min_separability: cfg.otsu.min_separability,
            });
            return Ok(det);
        }
        if n_edges < cfg.canny.min_edge_pixels.max(1) {
            det.no_bead =
                Some(NoBeadReason::TooFewEdges { edge_pixels: n_edges, min_edge_pixels: cfg.canny.min_edge_pixels });
            return Ok(det);
        }

        hull::convex_hull_into(&mut ws.points, &mut det.hull);
        times.hull_s = clock.lap();

        let (rw, rh) = (roi.width, roi.height);
        let corners = match mode {
            DetectionMode::General => {
                let c = rect::min_area_rect(&det.hull);
                times.rect_s = clock.lap();
                c
            }
            DetectionMode::Straight => {
                let hc = &cfg.hough;
                let acc = &mut ws.hough_acc;
                hough::hough_into(&ws.images.edges, hc.theta_resolution_deg, hc.rho_resolution_px, acc, &mut ws.hough);
                let max = acc.votes.iter().copied().max().unwrap_or(0);
                let nhood = if hc.nhood.len() == 2 { [hc.nhood[0], hc.nhood[1]] } else { hough::default_nhood(acc) };
                let threshold = hc.threshold_fraction * f64::from(max);
                hough::hough_peaks_into(acc, hc.num_peaks, threshold, nhood, &mut ws.hough, &mut ws.peaks);
                let lines = &mut ws.lines;
                let gap_length = (hc.fill_gap_px, hc.min_length_px);
                let order = hough::HoughPixelOrder::Matlab;
                hough::hough_lines_into(&ws.images.edges, acc, &ws.peaks, gap_length, order, &mut ws.hough, lines);
                det.lines.extend(lines.iter().map(|l| [l.point1, l.point2]));
                times.hough_s = clock.lap();
                if lines.is_empty() {
                    det.no_bead = Some(NoBeadReason::NoLines);
                    return Ok(det);
                }
                ws.ends.clear();
                ws.ends.extend(lines.iter().flat_map(|l| [l.point1, l.point2]));
                let c = rect::axis_aligned_rect(&ws.ends);
                times.rect_s = clock.lap();
                c
            }
        };
        let Some(corners) = corners else {
            det.no_bead = Some(NoBeadReason::DegenerateShape);
            return Ok(det);
        };
        let r = rect::order_vertices(corners, rect::FirstSide::NearestBorder, rw, rh);
        let m = moments::polygon_moments(&det.hull);
        det.orientation_deg = m.orientation_deg();
        times.moments_s = clock.lap();
        det.center = Some(r.center());
        det.length_px = r.length();
        det.width_px = r.width();
        det.rect = Some(r);
        if det.length_px <= 0.0 {
            det.no_bead = Some(NoBeadReason::DegenerateShape);
            return Ok(det);
        }
        det.found = true;
        det.no_bead = None;
        Ok(det)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beadtrack_core::Roi;

    fn band(w: usize, h: usize, lo: u16, hi: u16) -> Frame<u16> {
        Frame::from_vec(
            w,
            h,
            (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    if (x - 0.3 * w as f64 - 0.5 * y).abs() < 6.0 { hi } else { lo }
                })
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn constant_and_saturated_frames_are_not_found() {
        let mut d = Detector::new(DetectConfig::default()).unwrap();
        for v in [0u16, 1234, u16::MAX] {
            let det = d.detect_u16(&Frame::filled(40, 30, v)).unwrap();
            assert!(!det.found);
            assert_eq!(det.no_bead, Some(NoBeadReason::ConstantFrame));
        }
    }

    #[test]
    fn tiny_and_empty_frames_do_not_panic() {
        let mut d = Detector::new(DetectConfig::default()).unwrap();
        assert!(matches!(d.detect_u16(&Frame::default()), Err(DetectError::EmptyFrame { .. })));
        assert!(!d.detect_u16(&Frame::filled(1, 1, 7)).unwrap().found);
        let two = Frame::from_vec(2, 1, vec![0u16, 60000]).unwrap();
        assert!(!d.detect_u16(&two).unwrap().found);
    }

    #[test]
    fn nan_frames_are_an_error_naming_the_pixel() {
        let mut px = vec![1.0f32; 12];
        px[5] = f32::NAN;
        let f = AnyFrame::F32(Frame::from_vec(4, 3, px).unwrap());
        let err = Detector::new(DetectConfig::default()).unwrap().detect(&f).unwrap_err();
        assert_eq!(err, DetectError::NonFinite { count: 1, x: 1, y: 1 });
    }

    #[test]
    fn both_modes_find_a_clean_band_along_its_direction() {
        let f = band(80, 60, 1000, 4000);
        for mode in [DetectionMode::General, DetectionMode::Straight] {
            let cfg = DetectConfig { mode, ..Default::default() };
            let mut d = Detector::new(cfg).unwrap();
            let det = d.detect_u16(&f).unwrap();
            assert!(det.found, "{mode}: {det:?}");
            assert!(det.length_px > 50.0, "{mode}: {}", det.length_px);
        }
        let mut d = Detector::new(DetectConfig::default()).unwrap();
        let det = d.detect_u16(&f).unwrap();
        // Band direction (0.5, 1) in raw coordinates: on screen it falls to the right, about -63.4°.
        assert!((det.orientation_deg + 63.4).abs() < 3.0, "{}", det.orientation_deg);
        assert!(det.width_px < 20.0, "{}", det.width_px);
    }

    #[test]
    fn float_and_integer_frames_agree() {
        let f = band(64, 48, 1000, 3000);
        let g = AnyFrame::F64(Frame::from_vec(64, 48, f.as_slice().iter().map(|&v| f64::from(v)).collect()).unwrap());
        let mut d = Detector::new(DetectConfig::default()).unwrap();
        let a = d.detect_u16(&f).unwrap();
        let b = d.detect(&g).unwrap();
        assert_eq!(a.edge_pixels, b.edge_pixels);
        assert_eq!(a.rect, b.rect);
    }

    #[test]
    fn stages_are_all_written_and_sized_like_the_roi() {
        let cfg = DetectConfig::from_toml("[crop]\nx0 = 0.25\nx1 = 1.0\n").unwrap();
        let mut d = Detector::new(cfg).unwrap();
        let det = d.detect_with_stages(&AnyFrame::U16(band(80, 60, 1000, 4000))).unwrap();
        let s = d.stage_images();
        assert_eq!(det.roi, Roi { x: 20, y: 0, width: 60, height: 60 });
        for img in [&s.stretch, &s.median, &s.binary, &s.morph, &s.edges] {
            assert_eq!((img.width(), img.height()), (60, 60));
        }
        assert!(matches!(s.crop, Some(AnyFrame::U16(ref c)) if c.width() == 60));
        assert_eq!(s.edges.as_slice().iter().filter(|&&v| v == 255).count(), det.edge_pixels);
    }

    #[test]
    fn preprocessing_writes_the_stretch_and_median_a_detection_writes() {
        let cfg = DetectConfig::from_toml("[crop]\nx0 = 0.25\nx1 = 1.0\n").unwrap();
        let frame = AnyFrame::U16(band(80, 60, 1000, 4000));
        let mut d = Detector::new(cfg.clone()).unwrap();
        let det = d.detect(&frame).unwrap();
        let (stretch, median) = (d.stage_images().stretch.clone(), d.stage_images().median.clone());
        let mut p = Detector::new(cfg).unwrap();
        let mut out = det.clone();
        p.preprocess_into(&frame, &mut out).unwrap();
        assert!(det.found && !out.found);
        assert_eq!(out.no_bead, Some(NoBeadReason::NotComputed));
        assert!(out.hull.is_empty() && out.rect.is_none() && out.center.is_none() && out.edge_pixels == 0);
        assert_eq!((out.roi, out.stretch_low, out.stretch_high), (det.roi, det.stretch_low, det.stretch_high));
        assert_eq!(p.stage_images().stretch, stretch);
        assert_eq!(p.stage_images().median, median);
        // Bad input is the same error as for a detection.
        let nan = AnyFrame::F32(Frame::from_vec(8, 8, vec![f32::NAN; 64]).unwrap());
        let err = p.preprocess_into(&nan, &mut out).unwrap_err();
        assert_eq!(err.to_string(), d.detect(&nan).unwrap_err().to_string());
        assert!(!out.found);
    }
}
