//! The MATLAB v5 reader on files scipy wrote (`scripts/golden/make_mat.py`):
//! pixel (row r, column c) of frame k is r + 10 c + 100 k.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;

use beadtrack_core::AnyFrame;
use beadtrack_io::{OpenOptions, open_recording};

fn mat(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/golden/mat").join(name)
}

fn value(f: &AnyFrame, x: usize, y: usize) -> f64 {
    match f {
        AnyFrame::U8(f) => f64::from(f.get(x, y).unwrap()),
        AnyFrame::U16(f) => f64::from(f.get(x, y).unwrap()),
        AnyFrame::F32(f) => f64::from(f.get(x, y).unwrap()),
        AnyFrame::F64(f) => f.get(x, y).unwrap(),
    }
}

fn check(name: &str, var: Option<&str>, (h, w, n): (usize, usize, usize), offset: f64) {
    let opts = OpenOptions { mat_var: var.map(String::from) };
    let mut r = open_recording(&mat(name), &opts).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!((r.format(), r.len()), ("mat", n), "{name}");
    for k in 0..n {
        let f = r.read(k).unwrap().frame;
        assert_eq!((f.width(), f.height()), (w, h), "{name}");
        for y in 0..h {
            for x in 0..w {
                assert_eq!(value(&f, x, y), (y + 10 * x + 100 * k) as f64 + offset, "{name} frame {k} ({x}, {y})");
            }
        }
    }
}

#[test]
fn stacks_and_images_read_in_matlab_order() {
    check("stack_u16.mat", None, (4, 5, 3), 0.0);
    check("stack_u16.mat", Some("frames"), (4, 5, 3), 0.0);
    check("stack_u16_compressed.mat", None, (4, 5, 3), 0.0);
    check("image_u8.mat", None, (3, 4, 1), 0.0);
    check("stack_single.mat", None, (2, 3, 2), 0.25);
    // The largest array by default; another by name.
    check("two_vars.mat", None, (6, 7, 2), 0.0);
    check("two_vars.mat", Some("small"), (2, 2, 1), 0.0);
}

fn err(name: &str, var: Option<&str>) -> String {
    let opts = OpenOptions { mat_var: var.map(String::from) };
    match open_recording(&mat(name), &opts) {
        Ok(r) => panic!("{name} opened with {} frames", r.len()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn what_it_cannot_read_is_a_clear_error() {
    assert!(err("complex.mat", None).contains("complex"), "{}", err("complex.mat", None));
    assert!(err("struct_only.mat", None).contains("structs"), "{}", err("struct_only.mat", None));
    assert!(err("cell_only.mat", None).contains("cells"), "{}", err("cell_only.mat", None));
    assert!(err("four_d.mat", None).contains("2-D or 3-D") || err("four_d.mat", Some("v")).contains("4-D"));
    assert!(err("four_d.mat", Some("v")).contains("4-D"), "{}", err("four_d.mat", Some("v")));
    assert!(err("empty.mat", Some("e")).contains("empty"), "{}", err("empty.mat", Some("e")));
    assert!(err("int16.mat", None).contains("integer class"), "{}", err("int16.mat", None));
    let e = err("stack_u16.mat", Some("info"));
    assert!(e.contains("no numeric array `info`") && e.contains("frames"), "{e}");
    // Cut short anywhere: an error, never a panic.
    let bytes = std::fs::read(mat("stack_u16.mat")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for cut in [0, 10, 127, 128, 140, 200, 300, bytes.len() - 1] {
        let p = dir.path().join(format!("cut{cut}.mat"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = open_recording(&p, &OpenOptions::default()).map(|r| r.len());
        assert!(e.is_err(), "cut at {cut}: {e:?}");
    }
}

#[test]
fn mutated_files_never_panic() {
    // A deterministic mutation sweep (the fuzz target does this at scale).
    let dir = tempfile::tempdir().unwrap();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for name in ["stack_u16.mat", "stack_u16_compressed.mat", "two_vars.mat"] {
        let bytes = std::fs::read(mat(name)).unwrap();
        for i in 0..400 {
            let mut b = bytes.clone();
            for _ in 0..1 + next() % 4 {
                let at = (next() as usize) % b.len();
                b[at] = next() as u8;
            }
            let p = dir.path().join(format!("m{i}.mat"));
            std::fs::write(&p, &b).unwrap();
            if let Ok(mut r) = open_recording(&p, &OpenOptions::default()) {
                for k in 0..r.len().min(4) {
                    let _ = r.read(k);
                }
            }
        }
    }
}
