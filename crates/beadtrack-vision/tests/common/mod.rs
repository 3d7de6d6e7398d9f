//! Shared helpers of the golden tests: manifests and PNGs under `tests/golden/`.
#![allow(dead_code, clippy::unwrap_used, clippy::panic)]

use std::path::PathBuf;

use beadtrack_core::{Frame, Point2};
use serde_json::Value;

/// Folder of one oracle's golden data (`opencv` or `octave`).
pub fn golden_dir(oracle: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(oracle)
}

/// The oracle's `manifest.json`.
pub fn manifest(oracle: &str) -> Value {
    let path = golden_dir(oracle).join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The cases of one manifest key.
pub fn cases<'a>(m: &'a Value, key: &str) -> &'a [Value] {
    m[key].as_array().unwrap_or_else(|| panic!("manifest has no list {key}"))
}

/// An 8-bit grey PNG.
pub fn read_u8(oracle: &str, name: &str) -> Frame<u8> {
    let img = image::open(golden_dir(oracle).join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let g = match img {
        image::DynamicImage::ImageLuma8(g) => g,
        other => panic!("{name}: expected 8-bit grey, got {:?}", other.color()),
    };
    let (w, h) = g.dimensions();
    Frame::from_vec(w as usize, h as usize, g.into_raw()).unwrap()
}

/// A 16-bit grey PNG.
pub fn read_u16(oracle: &str, name: &str) -> Frame<u16> {
    let img = image::open(golden_dir(oracle).join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let g = match img {
        image::DynamicImage::ImageLuma16(g) => g,
        other => panic!("{name}: expected 16-bit grey, got {:?}", other.color()),
    };
    let (w, h) = g.dimensions();
    Frame::from_vec(w as usize, h as usize, g.into_raw()).unwrap()
}

pub fn f64_of(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

pub fn usize_of(v: &Value) -> usize {
    v.as_u64().unwrap_or_else(|| panic!("not an integer: {v}")) as usize
}

/// `[[x, y], ...]` as points.
pub fn points_of(v: &Value) -> Vec<Point2> {
    v.as_array().unwrap().iter().map(|p| Point2::new(f64_of(&p[0]), f64_of(&p[1]))).collect()
}

/// Pixels where two frames differ, as `(x, y, ours, theirs)`, at most `max`.
pub fn diff_pixels(ours: &Frame<u8>, theirs: &Frame<u8>, max: usize) -> Vec<(usize, usize, u8, u8)> {
    assert_eq!((ours.width(), ours.height()), (theirs.width(), theirs.height()), "sizes differ");
    let w = ours.width();
    ours.as_slice()
        .iter()
        .zip(theirs.as_slice())
        .enumerate()
        .filter(|(_, (a, b))| a != b)
        .take(max)
        .map(|(i, (&a, &b))| (i % w, i / w, a, b))
        .collect()
}

/// Points sorted by (x, y), for set comparisons.
pub fn sorted(mut p: Vec<Point2>) -> Vec<Point2> {
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p
}

/// Relative difference.
pub fn rel(a: f64, b: f64) -> f64 {
    if a == b { 0.0 } else { (a - b).abs() / a.abs().max(b.abs()) }
}
