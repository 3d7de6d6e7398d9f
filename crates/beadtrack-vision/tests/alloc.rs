//! Heap allocations per frame of the detector in steady state, counted by
//! dhat's global allocator (issue #9: zero per frame). The frames are the
//! bundled samples (six 16-bit frames, straight and S-shaped beads), cycled
//! so that each buffer has met its largest frame before counting starts.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use beadtrack_core::{AnyFrame, BeadDetection, DetectionMode, Frame};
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

/// Runs `rounds` passes over `frames` with `detect_into` after a warm-up
/// pass, checks each result against `detect`'s, and returns the heap blocks
/// allocated while counting.
fn blocks_in_steady_state(detector: &mut Detector, frames: &[AnyFrame], rounds: usize) -> (u64, u64) {
    let want: Vec<BeadDetection> = frames.iter().map(|f| detector.detect(f).unwrap()).collect();
    assert!(want.iter().all(|d| d.found), "every sample holds a bead");
    let mut det = detector.detect(&frames[0]).unwrap();
    for f in frames {
        detector.detect_into(f, &mut det).unwrap();
    }
    let before = dhat::HeapStats::get();
    for _ in 0..rounds {
        for (f, w) in frames.iter().zip(&want) {
            detector.detect_into(f, &mut det).unwrap();
            assert!(det == *w, "detect_into gives what detect gives");
        }
    }
    let after = dhat::HeapStats::get();
    (after.total_blocks - before.total_blocks, after.total_bytes - before.total_bytes)
}

// One test, because dhat allows one profiler at a time.
#[test]
fn detection_allocates_nothing_per_frame_in_steady_state_in_both_modes() {
    let frames = samples();
    let _profiler = dhat::Profiler::builder().testing().build();
    let rounds = 20;
    for mode in [DetectionMode::General, DetectionMode::Straight] {
        let mut detector = Detector::new(DetectConfig { mode, ..Default::default() }).unwrap();
        let (blocks, bytes) = blocks_in_steady_state(&mut detector, &frames, rounds);
        let frames_run = rounds * frames.len();
        assert_eq!(blocks, 0, "{mode} mode: {blocks} allocations ({bytes} bytes) in {frames_run} frames");
    }
    let mut detector = Detector::new(DetectConfig::default()).unwrap();
    let mut det = detector.detect(&frames[0]).unwrap();
    // A frame that cannot be read leaves no stale bead behind.
    let nan = AnyFrame::F32(Frame::from_vec(8, 8, vec![f32::NAN; 64]).unwrap());
    assert!(detector.detect_into(&nan, &mut det).is_err());
    assert!(!det.found && det.hull.is_empty() && det.rect.is_none());
    // The counter counts: the allocating API is seen.
    let before = dhat::HeapStats::get();
    let _ = detector.detect(&frames[0]).unwrap();
    assert!(dhat::HeapStats::get().total_blocks > before.total_blocks);
}
