//! One frame per no-bead reason (docs/bad-input.md, "Frame contents"): each ends in found: false with its reason and the figure behind it, never an error.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

// `constant_frame` is not repeated here: `src/pipeline.rs::constant_and_saturated_frames_are_not_found`
// covers it (all-black, mid-grey and saturated frames).

use beadtrack_core::{AnyFrame, BeadDetection, DetectionMode, Frame, NoBeadReason, Point2, Roi};
use beadtrack_vision::{DetectConfig, Detector};

const W: usize = 160;
const H: usize = 128;

/// A `W`×`H` 16-bit frame whose pixel at column `x`, row `y` is `f(x, y)`.
fn frame(mut f: impl FnMut(usize, usize) -> u16) -> Frame<u16> {
    Frame::from_vec(W, H, (0..W * H).map(|i| f(i % W, i / W)).collect()).unwrap()
}

/// Runs one detection; a frame without a bead must be a result, not an error.
fn detect(cfg: &DetectConfig, f: Frame<u16>) -> BeadDetection {
    let mut d = Detector::new(cfg.clone()).unwrap();
    d.detect(&AnyFrame::U16(f)).unwrap_or_else(|e| panic!("a frame without a bead is a result, not an error: {e}"))
}

#[test]
fn noise_alone_is_low_separability() {
    // Uniform noise, 1000..=3000 counts, from a 64-bit LCG (Knuth's MMIX constants).
    let mut state = 0x5eed_u64;
    let noise = frame(|_, _| {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        1000 + ((state >> 33) % 2001) as u16
    });
    // With the default minimum (0.3) noise is not low separability, and a
    // lower contrast does not help: the stretch maps the frame's 1 %..99 %
    // range onto 0..255 whatever the counts, so η depends only on the
    // histogram's shape (noise of 8 counts gives about 0.70).
    // The median of nine uniform samples is bell-shaped, and Otsu splits a
    // bell at its middle with η ≈ 2/π ≈ 0.64 (config.rs: "Gaussian noise
    // alone gives about 0.64 after stretching"); this frame gives about
    // 0.66. So the test raises the minimum above what noise reaches.
    let cfg = DetectConfig::from_toml("[otsu]\nmin_separability = 0.8\n").unwrap();
    let det = detect(&cfg, noise);
    assert!(!det.found, "{det:?}");
    let Some(NoBeadReason::LowSeparability { separability, min_separability }) = det.no_bead else {
        panic!("expected low_separability: {det:?}");
    };
    assert_eq!(min_separability, cfg.otsu.min_separability);
    assert_eq!(separability, det.separability);
    assert!(separability < cfg.otsu.min_separability, "η = {separability}");
    // Why the default minimum would not have fired.
    assert!(separability > DetectConfig::default().otsu.min_separability, "η = {separability}");
}

#[test]
fn a_frame_with_too_few_edges_says_so() {
    // A 3×3 bright spot on a flat background. (A 2×2 spot would not do: the
    // 3×3 median sees at most 4 bright pixels of 9 and removes it, which
    // leaves a constant frame.) The spot is 9 pixels of 20480, under the
    // stretch's 1 % tails, so both stretch limits fall on the background and
    // the full 16-bit range is used: background 39, spot 233 in 8 bits. The
    // median keeps the spot as a 5-pixel plus; two grey levels give η = 1,
    // and Canny finds about 8 edge pixels around the plus, fewer than 20.
    let f = frame(|x, y| if (79..82).contains(&x) && (63..66).contains(&y) { 60000 } else { 10000 });
    let cfg = DetectConfig::default();
    let det = detect(&cfg, f);
    assert!(!det.found, "{det:?}");
    let Some(NoBeadReason::TooFewEdges { edge_pixels, min_edge_pixels }) = det.no_bead else {
        panic!("expected too_few_edges: {det:?}");
    };
    assert_eq!(min_edge_pixels, cfg.canny.min_edge_pixels);
    assert_eq!(edge_pixels, det.edge_pixels);
    assert!(edge_pixels < cfg.canny.min_edge_pixels, "{edge_pixels} edge pixels");
    assert!(edge_pixels > 0, "the spot has edges: it is not a constant frame");
    // It got past the separability rule.
    assert!(det.separability >= cfg.otsu.min_separability, "η = {}", det.separability);
}

#[test]
fn straight_mode_without_a_line_says_no_lines() {
    // A bright disc of radius 25 px. The mask (closing and opening 5×5 leave
    // a disc a disc) has about 160 Canny edge pixels on a circle. A line
    // meets a circle in two short arcs: when they are less than
    // `fill_gap_px` (20) apart they join, but for an edge ring about 2 px
    // thick the joined run is at most 2·sqrt(20²/4 + 4R) ≈ 28 px, under
    // `min_length_px` (40); farther apart, each arc is a run of a few
    // pixels. So no Hough cell holds a segment of 40 px (the longest run in
    // any cell of this frame is about 25 px).
    let disc = |x: usize, y: usize| {
        let (dx, dy) = (x as f64 - 80.0, y as f64 - 64.0);
        if dx * dx + dy * dy <= 25.0 * 25.0 { 30000 } else { 10000 }
    };
    let cfg = DetectConfig { mode: DetectionMode::Straight, ..Default::default() };
    let det = detect(&cfg, frame(disc));
    assert!(!det.found, "{det:?}");
    assert_eq!(det.no_bead, Some(NoBeadReason::NoLines), "{det:?}");
    assert!(det.lines.is_empty(), "{:?}", det.lines);
    // It got past the separability and edge rules: only the Hough stage refused it.
    assert!(det.separability >= cfg.otsu.min_separability, "η = {}", det.separability);
    assert!(det.edge_pixels >= cfg.canny.min_edge_pixels, "{} edge pixels", det.edge_pixels);
    assert!(cfg.hough.min_length_px > 28.0, "the disc's runs are at most about 28 px");
    // The general mode, which has no line stage, takes the same disc for a bead.
    let general = detect(&DetectConfig::default(), frame(disc));
    assert!(general.found, "{general:?}");
}

#[test]
fn a_single_edge_point_is_a_degenerate_shape() {
    // degenerate_shape fires when the fitted rectangle has no length
    // (pipeline.rs: `length_px <= 0`); `min_area_rect` and
    // `axis_aligned_rect` only return None for no points, which the edge
    // rule has already refused. Edge points on one line are not enough: a
    // two-vertex hull gives a rectangle of width 0 and a positive length,
    // which is found (`step` uncropped gives 160 edge pixels on row 63:
    // found, width 0, length 159). The rectangle has no length only
    // when every edge pixel is the same pixel, so the default pipeline,
    // which asks for 20 edge pixels, cannot reach it. The config asks for 1
    // edge pixel and crops one column of a horizontal step: its gradient
    // has no x part, rows 63 and 64 tie at the step, and non-maximum
    // suppression keeps only the first (OpenCV's `>` above, `>=` below).
    let step = frame(|_, y| if y < 64 { 10000 } else { 30000 });
    let cfg = DetectConfig::from_toml(
        "[crop]\nunit = \"px\"\nx0 = 80.0\nx1 = 81.0\ny0 = 0.0\ny1 = 128.0\n\n[canny]\nmin_edge_pixels = 1\n",
    )
    .unwrap();
    let det = detect(&cfg, step);
    assert!(!det.found, "{det:?}");
    assert_eq!(det.no_bead, Some(NoBeadReason::DegenerateShape), "{det:?}");
    assert_eq!(det.roi, Roi { x: 80, y: 0, width: 1, height: 128 });
    assert_eq!(det.edge_pixels, 1, "{det:?}");
    assert_eq!(det.hull, vec![Point2::new(0.0, 63.0)]);
    assert_eq!(det.length_px, 0.0);
}
