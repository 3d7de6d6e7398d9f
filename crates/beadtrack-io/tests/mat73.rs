//! The MATLAB v7.3 (HDF5) reader on files h5py wrote in MATLAB's layout
//! (`scripts/golden/make_mat73.py`): pixel (row r, column c) of frame k is
//! r + 10 c + 100 k. Needs the `mat73` feature (and libhdf5-dev).
#![cfg(feature = "mat73")]
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;

use beadtrack_core::AnyFrame;
use beadtrack_io::{OpenOptions, open_recording};

fn mat(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/golden/mat73").join(name)
}

fn value(f: &AnyFrame, x: usize, y: usize) -> f64 {
    match f {
        AnyFrame::U8(f) => f64::from(f.get(x, y).unwrap()),
        AnyFrame::U16(f) => f64::from(f.get(x, y).unwrap()),
        AnyFrame::F32(f) => f64::from(f.get(x, y).unwrap()),
        AnyFrame::F64(f) => f.get(x, y).unwrap(),
    }
}

fn check(name: &str, var: Option<&str>, (h, w, n): (usize, usize, usize), offset: f64, kind: &str) {
    let opts = OpenOptions { mat_var: var.map(String::from) };
    let mut r = open_recording(&mat(name), &opts).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!((r.format(), r.len()), ("mat73", n), "{name}");
    for k in 0..n {
        let f = r.read(k).unwrap().frame;
        let got = match &f {
            AnyFrame::U8(_) => "u8",
            AnyFrame::U16(_) => "u16",
            AnyFrame::F32(_) => "f32",
            AnyFrame::F64(_) => "f64",
        };
        assert_eq!(got, kind, "{name}");
        assert_eq!((f.width(), f.height()), (w, h), "{name}");
        for y in 0..h {
            for x in 0..w {
                assert_eq!(value(&f, x, y), (y + 10 * x + 100 * k) as f64 + offset, "{name} frame {k} ({x}, {y})");
            }
        }
    }
    assert!(r.read(n).is_err(), "{name}: a frame past the end");
}

#[test]
fn stacks_and_images_read_in_matlab_order() {
    check("stack_u16.mat", None, (4, 5, 3), 0.0, "u16");
    check("stack_u16.mat", Some("frames"), (4, 5, 3), 0.0, "u16");
    check("stack_u16.mat", Some("gain"), (1, 1, 1), 2.5, "f64");
    check("stack_u16_chunked.mat", None, (16, 12, 5), 0.0, "u16");
    check("image_u8.mat", None, (3, 4, 1), 0.0, "u8");
    check("stack_single.mat", None, (2, 3, 2), 0.25, "f32");
    check("two_vars.mat", None, (6, 7, 2), 0.0, "f64");
    check("two_vars.mat", Some("small"), (2, 2, 1), 0.0, "f64");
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
    let cases = [
        ("complex.mat", None, "complex"),
        ("struct_only.mat", None, "struct"),
        ("struct_only.mat", Some("s"), "struct"),
        ("cell_only.mat", None, "cell"),
        ("cell_only.mat", Some("c"), "cell"),
        ("char_only.mat", None, "char"),
        ("four_d.mat", None, "2-D or 3-D"),
        ("four_d.mat", Some("v"), "4-D"),
        ("empty.mat", Some("e"), "empty"),
        ("int16.mat", None, "int16"),
        ("stack_u16.mat", Some("nope"), "no variable `nope`"),
        ("truncated.mat", None, "truncated"),
    ];
    for (name, var, expect) in cases {
        let e = err(name, var);
        assert!(e.contains(expect) && e.contains(name), "{name} {var:?}: {e}");
    }
}

#[test]
fn hostile_hdf5_metadata_is_an_error() {
    // Found by the `mat73` fuzz target: HDF5 asks malloc for 2^49 bytes,
    // which fails, and HDF5 reports the failure.
    let r =
        open_recording(&mat("fuzz_huge_alloc.mat"), &OpenOptions::default()).and_then(|mut r| r.read(0).map(|_| ()));
    assert!(r.is_err(), "{r:?}");
    // Also found by it: a float type with a zero exponent size, which HDF5
    // 1.10's conversion dereferences a null buffer on (a segfault before the
    // reader took only exact native types).
    let e = open_recording(&mat("fuzz_bad_float.mat"), &OpenOptions::default()).map(|r| r.len()).unwrap_err();
    assert!(e.to_string().contains("non-standard HDF5 type"), "{e}");
}

#[test]
fn cut_and_mutated_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(mat("stack_u16_chunked.mat")).unwrap();
    for cut in [0, 10, 127, 128, 511, 512, 600, 1000, 2000, bytes.len() - 1] {
        let p = dir.path().join(format!("cut{cut}.mat"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let e = open_recording(&p, &OpenOptions::default()).and_then(|mut r| r.read(r.len() - 1).map(|_| ()));
        assert!(e.is_err(), "cut at {cut}: {e:?}");
    }
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for name in ["stack_u16.mat", "stack_u16_chunked.mat"] {
        let bytes = std::fs::read(mat(name)).unwrap();
        for i in 0..300 {
            let mut b = bytes.clone();
            for _ in 0..1 + next() % 4 {
                // Past the 128-byte MATLAB text, into the HDF5 structures.
                let at = 128 + (next() as usize) % (b.len() - 128);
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
