//! Bad files, one test per entry of docs/bad-input.md ("Files") not covered
//! in recordings.rs or mat.rs: each is an error naming the file (and the byte,
//! for binary headers), or a documented conversion; never a panic.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::Path;

use beadtrack_core::AnyFrame;
use beadtrack_io::{OpenOptions, open_recording, read_frame};

mod common;

fn err_frame(p: &Path) -> String {
    read_frame(p).unwrap_err().to_string()
}

fn err_recording(p: &Path) -> String {
    match open_recording(p, &OpenOptions::default()) {
        Ok(mut r) => (0..r.len()).find_map(|k| r.read(k).err()).map(|e| e.to_string()).unwrap_or_default(),
        Err(e) => e.to_string(),
    }
}

fn tiff_with<C: tiff::encoder::colortype::ColorType>(path: &Path, w: u32, h: u32, data: &[C::Inner], pages: usize)
where
    [C::Inner]: tiff::encoder::TiffValue,
{
    let mut enc = tiff::encoder::TiffEncoder::new(std::fs::File::create(path).unwrap()).unwrap();
    for _ in 0..pages {
        enc.write_image::<C>(w, h, data).unwrap();
    }
}

#[test]
fn frames_over_32768_pixels_a_side_are_refused() {
    use tiff::encoder::colortype::Gray8;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("wide.tif");
    tiff_with::<Gray8>(&p, 40_000, 1, &vec![0u8; 40_000], 1);
    let e = err_frame(&p);
    assert!(e.contains("wide.tif") && e.contains("frame size 40000x1 is outside 1..32768"), "{e}");
    let p = dir.path().join("wide.png");
    image::GrayImage::new(40_000, 1).save(&p).unwrap();
    let e = err_frame(&p);
    assert!(e.contains("wide.png") && e.contains("not a readable image"), "{e}");
}

#[test]
fn colour_and_integer_tiffs_are_named_as_unsupported() {
    use tiff::encoder::colortype::{Gray32, GrayI16, RGB8};
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rgb.tif");
    tiff_with::<RGB8>(&p, 4, 4, &[7u8; 48], 1);
    let e = err_frame(&p);
    assert!(e.contains("rgb.tif") && e.contains("TIFF colour type") && e.contains("single-channel grey"), "{e}");
    let p = dir.path().join("i16.tif");
    tiff_with::<GrayI16>(&p, 4, 4, &[-3i16; 16], 1);
    let e = err_frame(&p);
    assert!(e.contains("i16.tif") && e.contains("TIFF sample format"), "{e}");
    let p = dir.path().join("u32.tif");
    tiff_with::<Gray32>(&p, 4, 4, &[3u32; 16], 1);
    let e = err_frame(&p);
    assert!(e.contains("u32.tif") && e.contains("TIFF sample format"), "{e}");
}

#[test]
fn a_colour_png_is_read_as_its_luma() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("red.png");
    image::RgbImage::from_pixel(4, 3, image::Rgb([255, 0, 0])).save(&p).unwrap();
    let AnyFrame::U8(f) = read_frame(&p).unwrap() else { panic!("not 8-bit") };
    assert_eq!((f.width(), f.height()), (4, 3));
    // Rec. 709 luma of pure red: 0.2126 * 255.
    assert!(f.as_slice().iter().all(|&v| v == 54), "{:?}", f.as_slice());
}

#[test]
fn a_multi_page_tiff_with_a_broken_later_page_names_the_page() {
    use tiff::encoder::colortype::Gray16;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stack.tif");
    tiff_with::<Gray16>(&p, 8, 8, &[100u16; 64], 3);
    let mut b = std::fs::read(&p).unwrap();
    b.truncate(b.len() - 40);
    std::fs::write(&p, b).unwrap();
    let e = err_recording(&p);
    assert!(e.contains("stack.tif") && e.contains("page"), "{e}");
}

/// A PTW file of two 2×2 frames, then `edit`ed.
fn ptw(path: &Path, edit: impl FnOnce(&mut Vec<u8>)) {
    common::write_ptw_timed(path, 2, 2, 2, 0, 0);
    let mut b = std::fs::read(path).unwrap();
    edit(&mut b);
    std::fs::write(path, b).unwrap();
}

#[test]
fn ptw_headers_that_lie_are_errors_at_their_byte() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("good.ptw");
    ptw(&p, |_| {});
    assert_eq!(open_recording(&p, &OpenOptions::default()).unwrap().len(), 2);
    type Edit = fn(&mut Vec<u8>);
    let cases: [(&str, Edit, &str); 5] = [
        ("count.ptw", |b| b[27..31].copy_from_slice(&u32::MAX.to_le_bytes()), "the header declares 4294967295 frames"),
        (
            "stride.ptw",
            |b| b[19..23].copy_from_slice(&999u32.to_le_bytes()),
            "at byte 19: a frame of 1998 bytes does not hold",
        ),
        (
            "main.ptw",
            |b| b[11..15].copy_from_slice(&100u32.to_le_bytes()),
            "at byte 11: main header size 100 is below the 381 bytes",
        ),
        ("none.ptw", |b| b[27..31].copy_from_slice(&0u32.to_le_bytes()), "at byte 27: the header declares no frames"),
        ("ced.ptw", |b| b[..3].copy_from_slice(b"XYZ"), "no `CED` signature: not a PTW file"),
    ];
    for (name, edit, want) in cases {
        let p = dir.path().join(name);
        ptw(&p, edit);
        let e = err_recording(&p);
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
    // The count error is the truncation one, found before any allocation.
    assert!(err_recording(&dir.path().join("count.ptw")).contains("truncated"));
}

#[test]
fn a_ptw_frame_with_an_impossible_time_is_read_without_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("time.ptw");
    ptw(&p, |b| {
        // Frame 0 at 10:00:00, frame 1 at 25:01:00.
        let (f0, f1) = (3476, 3476 + 1024);
        b[f0 + 81] = 10;
        b[f1 + 81] = 25;
        b[f1 + 80] = 1;
    });
    let mut r = open_recording(&p, &OpenOptions::default()).unwrap();
    assert_eq!(r.read(0).unwrap().timestamp_s, Some(0.0));
    assert_eq!(r.read(1).unwrap().timestamp_s, None);
}

fn sfmov(path: &Path, header: &str, data_bytes: usize) {
    let mut b = format!("{header}DATA\r\n").into_bytes();
    b.resize(b.len() + data_bytes, 0);
    std::fs::write(path, b).unwrap();
}

#[test]
fn sfmov_headers_with_a_bad_field_name_it() {
    let dir = tempfile::tempdir().unwrap();
    let ok = "xPixls 2\r\nyPixls 2\r\nBytOrd LH\r\nDaType U16\r\nMulti NoHeaders\r\nNumDPs 1\r\n";
    let p = dir.path().join("good.sfmov");
    sfmov(&p, ok, 8);
    assert_eq!(open_recording(&p, &OpenOptions::default()).unwrap().len(), 1);
    for (name, from, to, want) in [
        ("nox.sfmov", "xPixls 2\r\n", "", "the header has no `xPixls`"),
        ("count.sfmov", "xPixls 2", "xPixls two", "`xPixls two` is not a count"),
        ("type.sfmov", "DaType U16", "DaType Int32", "data type `Int32`; beadtrack reads Flt32 and U16"),
        ("order.sfmov", "BytOrd LH", "BytOrd XY", "byte order `XY`; expected LH or HL"),
        (
            "multi.sfmov",
            "Multi NoHeaders",
            "Multi Headers",
            "`Multi Headers`: only files without frame headers are read",
        ),
        ("size.sfmov", "xPixls 2", "xPixls 0", "frame size 0x2 is outside 1..32768"),
    ] {
        let p = dir.path().join(name);
        sfmov(&p, &ok.replace(from, to), 8);
        let e = err_recording(&p);
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
}

#[test]
fn matlab_files_without_the_endian_indicator_or_over_8_gib_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("noim.mat");
    let mut b = b"MATLAB 5.0 MAT-file, written by hand".to_vec();
    b.resize(136, b' ');
    std::fs::write(&p, b).unwrap();
    let e = err_recording(&p);
    assert!(e.contains("noim.mat") && e.contains("at byte 126") && e.contains("endian indicator"), "{e}");
    // A sparse file: 9 GiB declared, nothing written.
    let p = dir.path().join("huge.mat");
    let f = std::fs::File::create(&p).unwrap();
    std::io::Write::write_all(&mut &f, b"MATLAB 5.0 MAT-file").unwrap();
    f.set_len(9 << 30).unwrap();
    let e = err_recording(&p);
    assert!(e.contains("huge.mat") && e.contains("larger than the 8 GiB"), "{e}");
}

/// A TIFF whose page chain loops back on itself would be a stack of endless
/// pages: the decoder finds the cycle, so it is an error, not a hang.
#[test]
fn a_tiff_whose_pages_loop_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("loop.tif");
    // Header, then one IFD at byte 8 whose next-IFD offset is 8 again.
    let entries: [(u16, u16, u32, u32); 8] = [
        (256, 3, 1, 1),   // ImageWidth
        (257, 3, 1, 1),   // ImageLength
        (258, 3, 1, 8),   // BitsPerSample
        (259, 3, 1, 1),   // Compression: none
        (262, 3, 1, 1),   // Photometric: black is zero
        (273, 4, 1, 200), // StripOffsets
        (278, 3, 1, 1),   // RowsPerStrip
        (279, 4, 1, 1),   // StripByteCounts
    ];
    let mut b = b"II*\0".to_vec();
    b.extend(8u32.to_le_bytes());
    b.extend((entries.len() as u16).to_le_bytes());
    for (tag, ty, count, value) in entries {
        b.extend(tag.to_le_bytes());
        b.extend(ty.to_le_bytes());
        b.extend(count.to_le_bytes());
        b.extend(value.to_le_bytes());
    }
    b.extend(8u32.to_le_bytes());
    b.resize(201, 7);
    std::fs::write(&p, b).unwrap();
    let t = std::time::Instant::now();
    let e = err_recording(&p);
    assert!(e.contains("loop.tif") && e.contains("cycle in the list of IFDs"), "{e}");
    assert!(t.elapsed().as_secs() < 60, "took {:?}", t.elapsed());
}
