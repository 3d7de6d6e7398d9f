//! Writers round-trip with the readers, at every sample type.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;

use beadtrack_core::{AnyFrame, Frame};
use beadtrack_io::{OpenOptions, open_recording, write_mat, write_png_folder, write_tiff_stack};

fn stacks() -> Vec<Vec<AnyFrame>> {
    let (w, h) = (7, 5);
    let v = |x: usize, y: usize, k: usize| (x + 10 * y + 100 * k) as f64;
    let mut out = Vec::new();
    out.push(
        (0..3)
            .map(|k| {
                AnyFrame::U8(
                    Frame::from_vec(w, h, (0..w * h).map(|i| (v(i % w, i / w, k) as u32 % 256) as u8).collect())
                        .unwrap(),
                )
            })
            .collect(),
    );
    out.push(
        (0..3)
            .map(|k| {
                AnyFrame::U16(
                    Frame::from_vec(w, h, (0..w * h).map(|i| v(i % w, i / w, k) as u16 * 13).collect()).unwrap(),
                )
            })
            .collect(),
    );
    out.push(
        (0..3)
            .map(|k| {
                AnyFrame::F32(
                    Frame::from_vec(w, h, (0..w * h).map(|i| v(i % w, i / w, k) as f32 + 0.125).collect()).unwrap(),
                )
            })
            .collect(),
    );
    out.push(
        (0..3)
            .map(|k| {
                AnyFrame::F64(Frame::from_vec(w, h, (0..w * h).map(|i| v(i % w, i / w, k) / 3.0).collect()).unwrap())
            })
            .collect(),
    );
    // One frame: a 2-D variable.
    out.push(vec![AnyFrame::U16(Frame::from_vec(w, h, (0..w * h).map(|i| i as u16).collect()).unwrap())]);
    out
}

fn read_all(p: &std::path::Path) -> Vec<AnyFrame> {
    let mut r = open_recording(p, &OpenOptions::default()).unwrap();
    (0..r.len()).map(|k| r.read(k).unwrap().frame).collect()
}

#[test]
fn mat_and_tiff_stacks_round_trip_at_every_sample_type() {
    let dir = tempfile::tempdir().unwrap();
    for (i, s) in stacks().iter().enumerate() {
        let p = dir.path().join(format!("s{i}.mat"));
        write_mat(&p, "frames", s).unwrap();
        assert_eq!(&read_all(&p), s, "mat {i}");
        let p = dir.path().join(format!("s{i}.tiff"));
        write_tiff_stack(&p, s).unwrap();
        if s.len() > 1 {
            assert_eq!(&read_all(&p), s, "tiff {i}");
        }
    }
}

#[test]
fn a_real_recording_exports_to_every_format_and_back() {
    let ptw = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/ir/PyradiSampleLWIR.ptw");
    let frames = read_all(&ptw);
    let dir = tempfile::tempdir().unwrap();
    let mat = dir.path().join("lwir.mat");
    write_mat(&mat, "lwir", &frames).unwrap();
    assert_eq!(read_all(&mat), frames);
    let tif = dir.path().join("lwir.tiff");
    write_tiff_stack(&tif, &frames).unwrap();
    assert_eq!(read_all(&tif), frames);
    let png = dir.path().join("png");
    write_png_folder(&png, &frames, None).unwrap();
    assert_eq!(read_all(&png), frames);
}

#[test]
fn float_frames_need_a_scale_for_png_and_stacks_need_one_size() {
    let dir = tempfile::tempdir().unwrap();
    let f = vec![AnyFrame::F32(Frame::from_vec(2, 1, vec![28.5f32, 30.25]).unwrap())];
    let e = write_png_folder(&dir.path().join("a"), &f, None).unwrap_err().to_string();
    assert!(e.contains("scale"), "{e}");
    write_png_folder(&dir.path().join("b"), &f, Some((1000.0, 0.0))).unwrap();
    let AnyFrame::U16(back) = &read_all(&dir.path().join("b"))[0] else { panic!() };
    assert_eq!(back.as_slice(), &[28500, 30250]);
    let mixed = vec![
        AnyFrame::U16(Frame::from_vec(2, 2, vec![0; 4]).unwrap()),
        AnyFrame::U16(Frame::from_vec(3, 2, vec![0; 6]).unwrap()),
    ];
    assert!(write_mat(&dir.path().join("m.mat"), "x", &mixed).unwrap_err().to_string().contains("frame 1"));
    assert!(write_mat(&dir.path().join("m.mat"), "2bad", &f).unwrap_err().to_string().contains("variable name"));
    assert!(write_tiff_stack(&dir.path().join("e.tiff"), &[]).is_err());
}
