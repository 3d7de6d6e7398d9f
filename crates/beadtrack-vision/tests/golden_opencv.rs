//! Golden tests against OpenCV 5.1 (`scripts/golden/opencv_golden.py`; the
//! rules each case pins down are in `scripts/golden/README.md`).

#![allow(clippy::unwrap_used, clippy::panic)] // tests: a failed read is a failed test

mod common;

use beadtrack_core::{AnyFrame, Frame, Point2};
use beadtrack_vision::canny::{self, CannyParams, CannyScratch, GradientNorm, NmsTies};
use beadtrack_vision::median::{self, MedianBorder, MedianScratch};
use beadtrack_vision::morphology::{self, AnchorConvention, MorphOp, MorphScratch, RectElement};
use beadtrack_vision::{DetectConfig, Detector, hull, moments, otsu, rect};
use common::*;

const CV: &str = "opencv";

#[test]
fn otsu_level_equals_cv_threshold_otsu() {
    let m = manifest(CV);
    let mut hist = [0u32; 256];
    for case in cases(&m, "otsu") {
        let name = case["input"].as_str().unwrap();
        let img = read_u8(CV, name);
        otsu::histogram_u8(&img, &mut hist);
        let o = otsu::otsu_from_histogram(&hist);
        assert_eq!(usize::from(o.level), usize_of(&case["level"]), "{name}");
    }
}

#[test]
fn median3_equals_cv_median_blur_on_the_whole_image() {
    let m = manifest(CV);
    let (mut scratch, mut out) = (MedianScratch::default(), Frame::default());
    for case in cases(&m, "median3") {
        let input = read_u8(CV, case["input"].as_str().unwrap());
        let want = read_u8(CV, case["output"].as_str().unwrap());
        median::median3(&input, MedianBorder::Replicate, &mut scratch, &mut out);
        assert_eq!(diff_pixels(&out, &want, 5), vec![], "{}", case["input"]);
        // The general k×k path agrees with the fast 3×3 one.
        median::median_filter(&input, 3, MedianBorder::Replicate, &mut scratch, &mut out);
        assert_eq!(diff_pixels(&out, &want, 5), vec![], "{} (median_filter)", case["input"]);
    }
}

#[test]
fn morphology_equals_cv_with_the_opencv_anchor() {
    let m = manifest(CV);
    let (mut scratch, mut out) = (MorphScratch::default(), Frame::default());
    for case in cases(&m, "morph") {
        let input = read_u8(CV, case["input"].as_str().unwrap());
        let want = read_u8(CV, case["output"].as_str().unwrap());
        let op = match case["op"].as_str().unwrap() {
            "dilate" => MorphOp::Dilate,
            "erode" => MorphOp::Erode,
            "open" => MorphOp::Open,
            "close" => MorphOp::Close,
            other => panic!("unknown op {other}"),
        };
        let se = RectElement {
            width: usize_of(&case["kernel_w"]),
            height: usize_of(&case["kernel_h"]),
            anchor: AnchorConvention::OpenCv,
        };
        morphology::morph(&input, op, se, &mut scratch, &mut out);
        assert_eq!(diff_pixels(&out, &want, 5), vec![], "{case}");
    }
}

#[test]
fn canny_equals_cv_canny_in_all_directions_l1_and_l2() {
    let m = manifest(CV);
    let (mut scratch, mut out) = (CannyScratch::default(), Frame::default());
    let list = cases(&m, "canny");
    assert!(list.len() >= 16, "the 8 step directions, hard and anti-aliased, must be there");
    for case in list {
        let input = read_u8(CV, case["input"].as_str().unwrap());
        let want = read_u8(CV, case["output"].as_str().unwrap());
        let norm = if case["l2gradient"].as_bool().unwrap() { GradientNorm::L2 } else { GradientNorm::L1 };
        let params =
            CannyParams { low: f64_of(&case["low"]), high: f64_of(&case["high"]), norm, ties: NmsTies::OpenCv };
        let n = canny::canny(&input, params, &mut scratch, &mut out);
        assert_eq!(diff_pixels(&out, &want, 5), vec![], "{case}");
        assert_eq!(n, want.as_slice().iter().filter(|&&v| v != 0).count());
    }
}

#[test]
fn hull_has_the_vertex_set_of_cv_convex_hull() {
    let m = manifest(CV);
    for case in cases(&m, "hull") {
        let mut pts = points_of(&case["points"]);
        let ours = hull::convex_hull(&mut pts);
        let theirs = points_of(&case["hull"]);
        assert_eq!(sorted(ours.clone()), sorted(theirs), "{}", case["points"]);
        // Ours winds the other way: counter-clockwise on screen (negative shoelace in y-down).
        if ours.len() >= 3 {
            assert!(hull::signed_area(&ours) < 0.0);
        }
    }
}

/// Area of a rectangle given by its corners.
fn area(c: &[Point2; 4]) -> f64 {
    c[0].distance(c[1]) * c[1].distance(c[2])
}

#[test]
fn min_area_rect_area_matches_cv_min_area_rect() {
    // cv2.minAreaRect works in float32, so it is only good to ~2e-6 relative
    // (scripts/golden/README.md); the 1e-9 check is against an exact f64
    // reference in tests/rect_props.rs.
    let m = manifest(CV);
    let mut worst: f64 = 0.0;
    for case in cases(&m, "min_area_rect") {
        let mut pts = points_of(&case["points"]);
        let h = hull::convex_hull(&mut pts);
        let theirs = f64_of(&case["area"]);
        let ours = rect::min_area_rect(&h).map(|c| area(&c)).unwrap_or(0.0);
        let scale = f64_of(&case["size"][0]).max(f64_of(&case["size"][1])).powi(2).max(1e-300);
        let err = (ours - theirs).abs() / theirs.max(scale * 1e-6);
        worst = worst.max(err);
        assert!(err < 2e-6, "area {ours} vs cv {theirs} ({err:e}) for {}", case["points"]);
        // Never larger than OpenCV's beyond its float32 rounding: ours is the optimum.
        assert!(ours <= theirs * (1.0 + 2e-6) + 1e-9);
    }
    eprintln!("worst relative area difference to cv2.minAreaRect: {worst:e}");
}

#[test]
fn moments_equal_cv_moments_of_binary_images() {
    let m = manifest(CV);
    for case in cases(&m, "moments") {
        let img = read_u8(CV, case["input"].as_str().unwrap());
        let mo = moments::mask_moments(&img);
        let n = f64_of(&case["m00"]);
        assert_eq!(mo.area, n, "{}", case["input"]);
        if n == 0.0 {
            continue;
        }
        assert!(rel(mo.centroid.x * n, f64_of(&case["m10"])) < 1e-12);
        assert!(rel(mo.centroid.y * n, f64_of(&case["m01"])) < 1e-12);
        // mask_moments adds regionprops' 1/12 per pixel to the diagonal terms.
        let near = |ours: f64, theirs: f64| (ours - theirs).abs() <= 1e-9 * theirs.abs().max(n);
        assert!(near((mo.uxx - 1.0 / 12.0) * n, f64_of(&case["mu20"])), "{}", case["input"]);
        assert!(near((mo.uyy - 1.0 / 12.0) * n, f64_of(&case["mu02"])), "{}", case["input"]);
        assert!(near(mo.uxy * n, f64_of(&case["mu11"])), "{}", case["input"]);
        let theirs = f64_of(&case["orientation_rad"]);
        let ours = mo.opencv_orientation_rad();
        assert!((ours - theirs).abs() < 1e-9 || (ours - theirs).abs() > std::f64::consts::PI - 1e-9, "{case}");
        // The regionprops angle is the same axis, seen with y up, in degrees.
        let d = (mo.orientation_deg() + ours.to_degrees()).rem_euclid(180.0);
        assert!(!(1e-6..=180.0 - 1e-6).contains(&d) || mo.uxx == mo.uyy, "{case}: {}", mo.orientation_deg());
    }
}

fn bench_config() -> DetectConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/opencv-bench.toml");
    DetectConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn whole_pipeline_equals_bench_opencv_on_its_frames() {
    let m = manifest(CV);
    let mut det = Detector::new(bench_config()).unwrap();
    for case in cases(&m, "pipeline") {
        let name = case["input"].as_str().unwrap();
        let frame = AnyFrame::U16(read_u16(CV, name));
        let d = det.detect_with_stages(&frame).unwrap();
        let roi = &case["roi"];
        assert_eq!(
            [d.roi.x, d.roi.y, d.roi.x + d.roi.width, d.roi.y + d.roi.height],
            [usize_of(&roi[0]), usize_of(&roi[1]), usize_of(&roi[2]), usize_of(&roi[3])],
            "{name}: roi"
        );
        assert_eq!((d.stretch_low, d.stretch_high), (f64_of(&case["lo"]), f64_of(&case["hi"])), "{name}");
        let imgs = det.stage_images();
        let median = read_u8(CV, case["median_png"].as_str().unwrap());
        assert_eq!(diff_pixels(&imgs.median, &median, 5), vec![], "{name}: median image");
        assert_eq!(f64::from(d.otsu_level), f64_of(&case["otsu"]), "{name}: otsu");
        let edges = read_u8(CV, case["edges_png"].as_str().unwrap());
        assert_eq!(diff_pixels(&imgs.edges, &edges, 5), vec![], "{name}: edges image");
        assert_eq!(d.edge_pixels, usize_of(&case["n_edges"]), "{name}");
        assert_eq!(sorted(d.hull.clone()), sorted(points_of(&case["hull"])), "{name}: hull");
        let r = d.rect.unwrap_or_else(|| panic!("{name}: no rect ({:?})", d.no_bead));
        let theirs = f64_of(&case["rect"]["area"]);
        assert!(rel(r.area(), theirs) < 2e-6, "{name}: area {} vs {theirs}", r.area());
    }
}
