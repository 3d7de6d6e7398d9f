//! Golden tests against GNU Octave 7.3 with image 2.14, the oracle for the
//! stages that claim MATLAB semantics (`scripts/golden/octave_golden.m`; the
//! rules each case pins down are in `scripts/golden/README.md`).
//!
//! Octave's `edge(..., 'canny')` is its own algorithm (Gaussian of even length,
//! tangent-only hysteresis) and neither MATLAB's nor ours, so `edge_canny` is
//! not compared here; our Canny is tested against OpenCV.

#![allow(clippy::unwrap_used, clippy::panic)] // tests: a failed read is a failed test

mod common;

use beadtrack_core::{Frame, PixelKind};
use beadtrack_vision::config::StretchConfig;
use beadtrack_vision::hough::{self, HoughPeak, HoughPixelOrder};
use beadtrack_vision::median::{self, MedianBorder, MedianScratch};
use beadtrack_vision::morphology::{self, Connectivity, MorphScratch};
use beadtrack_vision::stretch::{self, StretchRounding, StretchScratch};
use beadtrack_vision::{moments, otsu};
use common::*;

const OCT: &str = "octave";

fn tol_config(tol: &serde_json::Value) -> StretchConfig {
    StretchConfig { low_fraction: f64_of(&tol[0]), high_fraction: f64_of(&tol[1]), ..StretchConfig::default() }
}

#[test]
fn stretchlim_equals_octave_for_u8_and_u16() {
    let m = manifest(OCT);
    let mut scratch = StretchScratch::default();
    let list = cases(&m, "stretchlim");
    assert!(list.iter().any(|c| c["class"] == "uint16"));
    for case in list {
        let name = case["input"].as_str().unwrap();
        let cfg = tol_config(&case["tol"]);
        let got = match case["class"].as_str().unwrap() {
            "uint8" => {
                let f = read_u8(OCT, name);
                stretch::normalised(stretch::stretch_limits_int(&f.as_view(), &cfg, &mut scratch), PixelKind::U8)
            }
            _ => {
                let f = read_u16(OCT, name);
                stretch::normalised(stretch::stretch_limits_int(&f.as_view(), &cfg, &mut scratch), PixelKind::U16)
            }
        };
        let want = [f64_of(&case["lowhigh"][0]), f64_of(&case["lowhigh"][1])];
        assert_eq!(got, want, "{name} tol {}", case["tol"]);
    }
}

#[test]
fn imadjust_equals_matlab_rule_for_u8_and_u16() {
    let m = manifest(OCT);
    for case in cases(&m, "imadjust") {
        let name = case["input"].as_str().unwrap();
        let want_name = case["output_matlab"].as_str().unwrap();
        let args = |k: &str| f64_of(&case[k]);
        let (li, hi, lo, ho, g) = (args("low_in"), args("high_in"), args("low_out"), args("high_out"), args("gamma"));
        if case["class"] == "uint8" {
            let out = stretch::imadjust(&read_u8(OCT, name), li, hi, lo, ho, g);
            assert_eq!(diff_pixels(&out, &read_u8(OCT, want_name), 5), vec![], "{case}");
        } else {
            let out = stretch::imadjust(&read_u16(OCT, name), li, hi, lo, ho, g);
            let want = read_u16(OCT, want_name);
            let bad: Vec<_> = out.as_slice().iter().zip(want.as_slice()).filter(|(a, b)| a != b).take(5).collect();
            assert!(bad.is_empty(), "{case}: {bad:?}");
        }
    }
}

#[test]
fn thesis_stretch_chain_equals_im2uint8_imadjust_stretchlim() {
    let m = manifest(OCT);
    let cfg = StretchConfig::default();
    assert_eq!(cfg.rounding, StretchRounding::Matlab);
    let (mut scratch, mut out) = (StretchScratch::default(), Frame::default());
    for case in cases(&m, "stretch_u8") {
        let f = read_u16(OCT, case["input"].as_str().unwrap());
        let lim = stretch::stretch_limits_int(&f.as_view(), &cfg, &mut scratch);
        let want_lim = [f64_of(&case["lowhigh"][0]), f64_of(&case["lowhigh"][1])];
        assert_eq!(stretch::normalised(lim, PixelKind::U16), want_lim, "{}", case["input"]);
        stretch::adjust_int_to_u8(&f.as_view(), lim, &cfg, &mut scratch, &mut out);
        let want = read_u8(OCT, case["output"].as_str().unwrap());
        assert_eq!(diff_pixels(&out, &want, 5), vec![], "{}", case["input"]);
    }
}

#[test]
fn medfilt2_equals_octave_with_zero_padding() {
    let m = manifest(OCT);
    let (mut scratch, mut out) = (MedianScratch::default(), Frame::default());
    for case in cases(&m, "medfilt2") {
        let input = read_u8(OCT, case["input"].as_str().unwrap());
        let want = read_u8(OCT, case["output"].as_str().unwrap());
        median::median_filter(&input, 3, MedianBorder::Zero, &mut scratch, &mut out);
        assert_eq!(diff_pixels(&out, &want, 5), vec![], "{}", case["input"]);
        // The replicate border (our default) agrees in the interior.
        median::median_filter(&input, 3, MedianBorder::Replicate, &mut scratch, &mut out);
        let (w, h) = (out.width(), out.height());
        for y in 1..h.saturating_sub(1) {
            for x in 1..w.saturating_sub(1) {
                assert_eq!(out.get(x, y), want.get(x, y), "{} at ({x}, {y})", case["input"]);
            }
        }
    }
}

#[test]
fn graythresh_level_and_separability_equal_octave() {
    let m = manifest(OCT);
    let mut hist = [0u32; 256];
    for case in cases(&m, "graythresh") {
        let img = read_u8(OCT, case["input"].as_str().unwrap());
        otsu::histogram_u8(&img, &mut hist);
        let o = otsu::otsu_from_histogram(&hist);
        let (level, em) = (f64_of(&case["level"]), f64_of(&case["em"]));
        assert!((o.matlab_level - level).abs() < 1e-12, "{}: level {} vs {level}", case["input"], o.matlab_level);
        assert!((o.separability - em).abs() < 1e-9, "{}: η {} vs {em}", case["input"], o.separability);
    }
}

fn read_csv(name: &str) -> Vec<Vec<u32>> {
    let text = std::fs::read_to_string(golden_dir(OCT).join(name)).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse::<f64>().unwrap() as u32).collect())
        .collect()
}

#[test]
fn hough_peaks_and_lines_equal_octave() {
    let m = manifest(OCT);
    for case in cases(&m, "hough") {
        let name = case["input"].as_str().unwrap();
        let mask = read_u8(OCT, name);
        let acc = hough::hough(&mask, 1.0, 1.0);
        let theta: Vec<f64> = case["theta_deg"].as_array().unwrap().iter().map(f64_of).collect();
        let rho: Vec<f64> = case["rho"].as_array().unwrap().iter().map(f64_of).collect();
        assert_eq!(acc.theta_deg, theta, "{name}: θ axis");
        assert_eq!(acc.rho, rho, "{name}: ρ axis");
        assert_eq!(u64::from(*acc.votes.iter().max().unwrap()), case["H_max"].as_u64().unwrap(), "{name}");
        assert_eq!(acc.votes.iter().map(|&v| u64::from(v)).sum::<u64>(), case["H_sum"].as_u64().unwrap());
        if let Some(csv) = case["H_csv"].as_str() {
            for (r, row) in read_csv(csv).iter().enumerate() {
                for (t, &v) in row.iter().enumerate() {
                    assert_eq!(acc.at(r, t), v, "{name}: H({r}, {t})");
                }
            }
        }
        let nhood = [usize_of(&case["nhood"][0]), usize_of(&case["nhood"][1])];
        if case["nhood_is_default"].as_bool().unwrap() {
            assert_eq!(hough::default_nhood(&acc), nhood, "{name}: default nhood");
        }
        let peaks = hough::hough_peaks(&acc, usize_of(&case["numpeaks"]), f64_of(&case["threshold"]), nhood);
        let want: Vec<HoughPeak> = case["peaks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| HoughPeak { rho_index: usize_of(&p[0]) - 1, theta_index: usize_of(&p[1]) - 1 })
            .collect();
        assert_eq!(peaks, want, "{name}: peaks");
        let lines = hough::hough_lines_ordered(
            &mask,
            &acc,
            &peaks,
            f64_of(&case["fillgap"]),
            f64_of(&case["minlength"]),
            HoughPixelOrder::Octave,
        );
        let got: Vec<[f64; 6]> = lines
            .iter()
            .map(|l| [l.point1.x + 1.0, l.point1.y + 1.0, l.point2.x + 1.0, l.point2.y + 1.0, l.theta_deg, l.rho])
            .collect();
        let want: Vec<[f64; 6]> = case["lines"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| {
                let g = |k: &str, i: usize| f64_of(&l[k][i]);
                [g("point1", 0), g("point1", 1), g("point2", 0), g("point2", 1), f64_of(&l["theta"]), f64_of(&l["rho"])]
            })
            .collect();
        assert_eq!(got, want, "{name}: lines");
    }
}

#[test]
fn regionprops_area_centroid_orientation_and_axes_equal_octave() {
    let m = manifest(OCT);
    for case in cases(&m, "regionprops") {
        let name = case["input"].as_str().unwrap();
        let mo = moments::mask_moments(&read_u8(OCT, name));
        assert_eq!(mo.area, f64_of(&case["area"]), "{name}");
        let near = |a: f64, b: f64, what: &str| assert!((a - b).abs() < 1e-9, "{name}: {what} {a} vs {b}");
        near(mo.centroid.x + 1.0, f64_of(&case["centroid"][0]), "centroid x");
        near(mo.centroid.y + 1.0, f64_of(&case["centroid"][1]), "centroid y");
        near(mo.orientation_deg(), f64_of(&case["orientation_deg"]), "orientation");
        near(mo.major_axis_length(), f64_of(&case["major_axis_length"]), "major axis");
        near(mo.minor_axis_length(), f64_of(&case["minor_axis_length"]), "minor axis");
    }
}

#[test]
fn imfill_holes_equals_octave() {
    let m = manifest(OCT);
    let mut scratch = MorphScratch::default();
    for case in cases(&m, "imfill") {
        assert_eq!(usize_of(&case["connectivity"]), 4);
        let mut mask = read_u8(OCT, case["input"].as_str().unwrap());
        morphology::fill_holes(&mut mask, Connectivity::Four, &mut scratch);
        let want = read_u8(OCT, case["output"].as_str().unwrap());
        assert_eq!(diff_pixels(&mask, &want, 5), vec![], "{}", case["input"]);
    }
}
