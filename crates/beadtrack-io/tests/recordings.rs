//! Recording readers on bytes that cameras wrote (`data/ir/`, see its
//! README for the ground truth), on files written here from the published
//! layouts with other sizes, and on broken files.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::{Path, PathBuf};

use beadtrack_core::AnyFrame;
use beadtrack_io::{OpenOptions, open_recording, read_frame};

mod common;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data").join(name)
}

fn open(p: &Path) -> Box<dyn beadtrack_io::Recording> {
    open_recording(p, &OpenOptions::default()).unwrap()
}

fn mean_u16(f: &AnyFrame) -> f64 {
    let AnyFrame::U16(f) = f else { panic!("not u16") };
    f.as_slice().iter().map(|&v| f64::from(v)).sum::<f64>() / f.as_slice().len() as f64
}

#[test]
fn a_real_ptw_file_reads_as_its_camera_wrote_it() {
    let mut r = open(&data("ir/PyradiSampleLWIR.ptw"));
    assert_eq!((r.format(), r.len()), ("ptw", 100));
    let first = r.read(0).unwrap().frame;
    assert_eq!((first.width(), first.height()), (75, 68));
    let truth = read_frame(&data("ir/PyradiSampleLWIR.ptw.frame0.png")).unwrap();
    assert_eq!(first, truth, "frame 1 equals the ground-truth PNG");
    let AnyFrame::U16(f) = &first else { panic!() };
    assert_eq!((f.get(0, 0).unwrap(), f.get(37, 34).unwrap()), (5793, 5789));
    assert!((mean_u16(&first) - 5792.5022).abs() < 1e-3);
    assert!((mean_u16(&r.read(99).unwrap().frame) - 5791.7767).abs() < 1e-3);
    assert!(r.read(100).is_err());
    // Frame times from the frame headers: this recording kept every third
    // frame of a 100 Hz camera (acquisition period 10 ms at byte 403), 30 ms apart.
    for k in 0..100 {
        let t = r.read(k).unwrap().timestamp_s.unwrap();
        assert!((t - 0.03 * k as f64).abs() < 1e-9, "frame {k}: {t} s");
    }
}

#[test]
fn a_real_sfmov_file_reads_in_degrees_celsius() {
    let mut r = open(&data("ir/rec.sfmov"));
    assert_eq!((r.format(), r.len()), ("sfmov", 35));
    let AnyFrame::F32(f) = r.read(0).unwrap().frame else { panic!("float32 °C") };
    assert_eq!((f.width(), f.height()), (160, 128));
    assert!((f.get(0, 0).unwrap() - 28.851894).abs() < 1e-5 && (f.get(80, 64).unwrap() - 28.858353).abs() < 1e-5);
    let AnyFrame::U16(truth) = read_frame(&data("ir/rec.sfmov.frame0.png")).unwrap() else { panic!() };
    for (a, b) in f.as_slice().iter().zip(truth.as_slice()) {
        assert_eq!((f64::from(*a) * 1000.0).round() as u16, *b);
    }
    let mut sum = 0.0;
    for k in 0..r.len() {
        let AnyFrame::F32(f) = r.read(k).unwrap().frame else { panic!() };
        sum += f.as_slice().iter().map(|&v| f64::from(v)).sum::<f64>() / f.as_slice().len() as f64;
    }
    assert!((sum / r.len() as f64 - 29.3902).abs() < 1e-3);
}

/// A PTW file from the published layout: `w`×`h`, `n` frames, pixel (x, y) of frame k = x + 10 y + 100 k.
fn write_ptw(path: &Path, w: usize, h: usize, n: usize, truncate: usize) {
    common::write_ptw_timed(path, w, h, n, truncate, 0);
}

/// An sfmov file: `w`×`h`, `n` float frames, pixel (x, y) of frame k = x + 0.5 y + k; `declared` in the header.
fn write_sfmov(path: &Path, w: usize, h: usize, n: usize, declared: usize) {
    let mut b = format!(
        "HdSize auto\r\nxPixls {w}\r\nyPixls {h}\r\nBytOrd LH\r\nDaType Flt32\r\nMulti NoHeaders\r\nNumDPs {declared}\r\nDATA\r\n"
    )
    .into_bytes();
    for k in 0..n {
        for y in 0..h {
            for x in 0..w {
                b.extend_from_slice(&(x as f32 + 0.5 * y as f32 + k as f32).to_le_bytes());
            }
        }
    }
    std::fs::write(path, b).unwrap();
}

#[test]
fn ptw_and_sfmov_files_of_other_sizes_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.ptw");
    write_ptw(&p, 13, 7, 4, 0);
    let mut r = open(&p);
    assert_eq!(r.len(), 4);
    let AnyFrame::U16(f) = r.read(3).unwrap().frame else { panic!() };
    assert_eq!((f.width(), f.height(), f.get(12, 6).unwrap()), (13, 7, 12 + 60 + 300));
    assert_eq!(r.read(3).unwrap().timestamp_s, None, "no time in the headers");
    // Stamped from 23:59:59.950, so that the times cross midnight.
    common::write_ptw_timed(&p, 13, 7, 6, 0, 86_399_950);
    let mut r = open(&p);
    for k in 0..6 {
        let t = r.read(k).unwrap().timestamp_s.unwrap();
        assert!((t - 0.02 * k as f64).abs() < 1e-9, "frame {k}: {t} s");
    }
    let p = dir.path().join("a.sfmov");
    write_sfmov(&p, 9, 5, 3, 3);
    let mut r = open(&p);
    assert_eq!(r.len(), 3);
    let AnyFrame::F32(f) = r.read(2).unwrap().frame else { panic!() };
    assert_eq!((f.width(), f.height(), f.get(8, 4).unwrap()), (9, 5, 8.0 + 2.0 + 2.0));
}

fn err(p: &Path) -> String {
    match open_recording(p, &OpenOptions::default()) {
        Ok(mut r) => (0..r.len()).find_map(|k| r.read(k).err()).map(|e| e.to_string()).unwrap_or_default(),
        Err(e) => e.to_string(),
    }
}

#[test]
fn broken_recordings_are_clear_errors_naming_file_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    // A truncated PTW: the error gives the byte where it ends.
    let p = dir.path().join("cut.ptw");
    write_ptw(&p, 13, 7, 4, 10);
    let e = err(&p);
    assert!(e.contains("cut.ptw") && e.contains("truncated") && e.contains("at byte"), "{e}");
    // A PTW header shorter than its fields.
    let p = dir.path().join("short.ptw");
    std::fs::write(&p, b"CED\x00\x005.60").unwrap();
    let e = err(&p);
    assert!(e.contains("short.ptw") && e.contains("ends"), "{e}");
    // A PTW declaring a 60000 x 60000 frame: refused before allocating.
    let p = dir.path().join("huge.ptw");
    write_ptw(&p, 2, 2, 1, 0);
    let mut b = std::fs::read(&p).unwrap();
    b[377..379].copy_from_slice(&60000u16.to_le_bytes());
    b[379..381].copy_from_slice(&60000u16.to_le_bytes());
    std::fs::write(&p, b).unwrap();
    assert!(err(&p).contains("frame size"), "{}", err(&p));
    // An sfmov whose header disagrees with its size.
    let p = dir.path().join("lies.sfmov");
    write_sfmov(&p, 9, 5, 3, 4);
    let e = err(&p);
    assert!(e.contains("lies.sfmov") && e.contains("declares 4 frames"), "{e}");
    // An sfmov whose frame count would overflow the size check (2^63 frames).
    let p = dir.path().join("overflow.sfmov");
    write_sfmov(&p, 1, 1, 0, 1 << 63);
    let e = err(&p);
    assert!(e.contains("more than any file holds"), "{e}");
    // An sfmov without a DATA line.
    let p = dir.path().join("nodata.sfmov");
    std::fs::write(&p, "xPixls 4\r\nyPixls 4\r\n").unwrap();
    assert!(err(&p).contains("DATA"), "{}", err(&p));
    // A MATLAB v7.3 file is named as such.
    let p = dir.path().join("v73.mat");
    let mut b = b"MATLAB 7.3 MAT-file, Platform: GLNXA64".to_vec();
    b.resize(512, b' ');
    std::fs::write(&p, b).unwrap();
    assert!(err(&p).contains("v7.3"), "{}", err(&p));
    // A truncated v5 file.
    let p = dir.path().join("cut.mat");
    let mut b = b"MATLAB 5.0 MAT-file, written by hand".to_vec();
    b.resize(128, b' ');
    b[124..128].copy_from_slice(&[0, 1, b'I', b'M']);
    b.extend_from_slice(&[14, 0, 0, 0, 200, 0, 0, 0, 6, 0]);
    std::fs::write(&p, b).unwrap();
    assert!(err(&p).contains("cut.mat"), "{}", err(&p));
    // Random bytes never panic.
    let p = dir.path().join("noise.sfmov");
    std::fs::write(&p, (0..5000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect::<Vec<_>>()).unwrap();
    assert!(!err(&p).is_empty());
}

#[test]
fn a_multi_page_tiff_is_one_frame_per_page() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stack.tiff");
    {
        let mut enc = tiff::encoder::TiffEncoder::new(std::fs::File::create(&p).unwrap()).unwrap();
        for k in 0..3u16 {
            let px: Vec<u16> = (0..6 * 4).map(|i| i as u16 + 1000 * k).collect();
            enc.write_image::<tiff::encoder::colortype::Gray16>(6, 4, &px).unwrap();
        }
    }
    let mut r = open(&p);
    assert_eq!((r.format(), r.len()), ("tiff", 3));
    let AnyFrame::U16(f) = r.read(2).unwrap().frame else { panic!() };
    assert_eq!((f.width(), f.height(), f.get(5, 3).unwrap()), (6, 4, 23 + 2000));
    let AnyFrame::U16(f) = r.read(0).unwrap().frame else { panic!() };
    assert_eq!(f.get(0, 0).unwrap(), 0);
}

#[test]
fn a_folder_is_its_frames_in_natural_order() {
    let dir = tempfile::tempdir().unwrap();
    for k in [10u16, 2, 1] {
        let f = beadtrack_core::Frame::from_vec(3, 2, vec![k; 6]).unwrap();
        beadtrack_io::write_png_u16(&dir.path().join(format!("f{k}.png")), &f).unwrap();
    }
    let mut r = open(dir.path());
    assert_eq!(r.len(), 3);
    let order: Vec<f64> = (0..3).map(|k| mean_u16(&r.read(k).unwrap().frame)).collect();
    assert_eq!(order, vec![1.0, 2.0, 10.0]);
}
