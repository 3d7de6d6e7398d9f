//! Heap allocations per frame of the detector in steady state, counted by
//! dhat's global allocator (issue #9: zero per frame). The frames are the
//! bundled samples (six 16-bit frames, straight and S-shaped beads), cycled
//! so that each buffer has met its largest frame before counting starts.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use beadtrack_core::{AnyFrame, BeadDetection, Frame};
use beadtrack_vision::{DetectConfig, Detector};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

fn samples() -> Vec<AnyFrame> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/samples");
    (0..6)
        .map(|k| {
            let img = image::open(dir.join(format!("weld_320x256_{k}_u16.png"))).unwrap().into_luma16();
            let (w, h) = (img.width() as usize, img.height() as usize);
            AnyFrame::U16(Frame::from_vec(w, h, img.into_raw()).unwrap())
        })
        .collect()
}

#[test]
fn general_mode_detection_allocates_nothing_per_frame_in_steady_state() {
    let frames = samples();
    let mut detector = Detector::new(DetectConfig::default()).unwrap();
    // The reference results, from the allocating API.
    let want: Vec<BeadDetection> = frames.iter().map(|f| detector.detect(f).unwrap()).collect();
    assert!(want.iter().all(|d| d.found), "every sample holds a bead");
    let mut det = detector.detect(&frames[0]).unwrap();
    for f in &frames {
        detector.detect_into(f, &mut det).unwrap();
    }
    let _profiler = dhat::Profiler::builder().testing().build();
    let before = dhat::HeapStats::get();
    let rounds = 20;
    for _ in 0..rounds {
        for (f, w) in frames.iter().zip(&want) {
            detector.detect_into(f, &mut det).unwrap();
            assert!(det == *w, "detect_into gives what detect gives");
        }
    }
    let after = dhat::HeapStats::get();
    let frames_run = (rounds * frames.len()) as u64;
    let blocks = after.total_blocks - before.total_blocks;
    assert_eq!(
        blocks,
        0,
        "{blocks} allocations ({} bytes) in {frames_run} frames",
        after.total_bytes - before.total_bytes
    );
    // A frame that cannot be read leaves no stale bead behind.
    let nan = AnyFrame::F32(Frame::from_vec(8, 8, vec![f32::NAN; 64]).unwrap());
    assert!(detector.detect_into(&nan, &mut det).is_err());
    assert!(!det.found && det.hull.is_empty() && det.rect.is_none());
    // The counter counts: the allocating API is seen.
    let before = dhat::HeapStats::get();
    let _ = detector.detect(&frames[0]).unwrap();
    assert!(dhat::HeapStats::get().total_blocks > before.total_blocks);
}
