//! V4L2 buffers to frames against OpenCV (no device here): GREY, Y16 and
//! YUYV buffers laid out as drivers hand them over, padded rows included,
//! and the luminance OpenCV takes from each (`scripts/golden/v4l_buffers.py`).
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;

use beadtrack_camera::pixels::{PixelFormat, to_frame};
use beadtrack_core::AnyFrame;

fn golden() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

#[test]
fn driver_buffers_give_opencvs_luminance() {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(golden().join("manifest.json")).unwrap()).unwrap();
    let (w, h) = (manifest["width"].as_u64().unwrap() as usize, manifest["height"].as_u64().unwrap() as usize);
    let cases = manifest["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    for case in cases {
        let fourcc: [u8; 4] = case["fourcc"].as_str().unwrap().as_bytes().try_into().unwrap();
        let format = PixelFormat::from_fourcc(fourcc).unwrap();
        let raw = std::fs::read(golden().join(case["raw"].as_str().unwrap())).unwrap();
        let stride = case["bytesperline"].as_u64().unwrap() as usize;
        let got = to_frame(&raw, w, h, stride, format).unwrap();
        let want = beadtrack_io::read_frame(&golden().join(case["luma"].as_str().unwrap())).unwrap();
        match (&got, &want) {
            (AnyFrame::U8(g), AnyFrame::U8(o)) => assert_eq!(g, o, "{fourcc:?}"),
            (AnyFrame::U16(g), AnyFrame::U16(o)) => assert_eq!(g, o, "{fourcc:?}"),
            _ => panic!("{fourcc:?}: {:?} against {:?}", got.kind(), want.kind()),
        }
        // A buffer one byte short of its last row is an error, not a read past it.
        let need = stride * (h - 1) + w * format.bytes_per_pixel();
        assert!(to_frame(&raw[..need - 1], w, h, stride, format).is_err(), "{fourcc:?}");
        assert!(to_frame(&raw[..need], w, h, stride, format).is_ok(), "{fourcc:?}");
    }
}
