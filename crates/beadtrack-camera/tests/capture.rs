//! The capture thread against a synthetic camera: the tracker gets the
//! newest frame, stale frames are dropped and counted instead of queued,
//! the camera's losses and incomplete frames are counted, and an unplugged
//! camera is a clean error.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::time::Duration;

use beadtrack_camera::synthetic::SyntheticCamera;
use beadtrack_camera::{CameraError, Capture};
use beadtrack_core::{AnyFrame, Frame};

fn numbered(k: u64) -> AnyFrame {
    AnyFrame::U16(Frame::from_vec(4, 2, vec![k as u16; 8]).unwrap())
}

fn number(f: &AnyFrame) -> u16 {
    match f {
        AnyFrame::U16(f) => f.as_slice()[0],
        _ => panic!(),
    }
}

#[test]
fn a_slow_tracker_gets_the_newest_frame_and_the_rest_are_counted_stale() {
    let capture = Capture::start(Box::new(SyntheticCamera::new(500.0, numbered)));
    let mut last = None;
    for _ in 0..10 {
        let f = capture.next(Duration::from_secs(2)).unwrap();
        // Newer every time, and ids in step with the frames.
        if let Some(l) = last {
            assert!(number(&f.frame) > l);
        }
        assert_eq!(f.frame_id, u64::from(number(&f.frame)) + 1);
        last = Some(number(&f.frame));
        // The tracker takes 20 ms a frame: about 10 camera frames.
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = capture.stats();
    assert_eq!(s.delivered, 10);
    assert!(s.stale >= 50, "{s:?}");
    // Every frame received was delivered, is stale, or waits in the slot.
    assert!(s.received - s.delivered - s.stale <= 1, "{s:?}");
    assert_eq!((s.camera_dropped, s.incomplete), (0, 0), "{s:?}");
}

#[test]
fn lost_and_incomplete_frames_are_counted_across_the_id_wrap() {
    let mut cam = SyntheticCamera::new(1000.0, numbered);
    cam.first_id = 65530;
    cam.lose_every = 5;
    cam.incomplete_every = 7;
    cam.unplug_after = Some(71);
    let capture = Capture::start(Box::new(cam));
    let mut ids = Vec::new();
    let end = loop {
        match capture.next(Duration::from_secs(2)) {
            Ok(f) => ids.push(f.frame_id),
            Err(e) => break e,
        }
    };
    assert!(matches!(end, CameraError::Lost(ref m) if m.contains("unplugged after 71")), "{end:?}");
    let s = capture.stats();
    // Of 71 frames, 14 lost (every 5th: each a gap in the ids that follow)
    // and 8 incomplete (every 7th, but the 35th and 70th were lost).
    assert_eq!(s.camera_dropped, 14, "{s:?}");
    assert_eq!(s.incomplete, 8, "{s:?}");
    assert_eq!(s.received, 71 - 14 - 8, "{s:?}");
    assert!(ids.windows(2).all(|w| w[0] != w[1]));
    assert!(ids.iter().any(|&i| i < 100) && ids.iter().any(|&i| i > 65000), "the ids wrapped: {ids:?}");
}

#[test]
fn a_camera_that_sends_nothing_is_a_timeout_not_a_hang() {
    let capture = Capture::start(Box::new(SyntheticCamera::new(0.5, numbered)));
    // The first frame comes at once; the next not for 2 s.
    capture.next(Duration::from_secs(2)).unwrap();
    let t = std::time::Instant::now();
    let e = capture.next(Duration::from_millis(300)).unwrap_err();
    assert!(matches!(e, CameraError::Timeout(_)), "{e:?}");
    assert!(t.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_frame_that_arrived_before_the_pose_is_never_handed_out() {
    let capture = Capture::start(Box::new(SyntheticCamera::new(100.0, numbered)));
    let first = capture.next(Duration::from_secs(2)).unwrap();
    // The tracker is busy for 50 ms; a frame waits in the slot meanwhile.
    std::thread::sleep(Duration::from_millis(50));
    let since = std::time::Instant::now();
    let stale_before = capture.stats().stale;
    let f = capture.next_after(Some(since), Duration::from_secs(2)).unwrap();
    // The waiting frame (taken before `since`) was dropped as stale, and the
    // frame handed out is a later one: at 100 frames/s, at least 5 on.
    assert!(capture.stats().stale > stale_before, "{:?}", capture.stats());
    assert!(number(&f.frame) >= number(&first.frame) + 5, "{} after {}", number(&f.frame), number(&first.frame));
}

#[test]
fn the_recorder_gets_every_frame_until_its_queue_is_full_and_the_rest_are_counted() {
    let (capture, frames) = Capture::start_recording(Box::new(SyntheticCamera::new(1000.0, numbered)), 16);
    // A recorder that keeps up for 20 frames...
    let mut recorded = Vec::new();
    while recorded.len() < 20 {
        recorded.push(frames.recv_timeout(Duration::from_secs(2)).unwrap());
    }
    assert!(recorded.windows(2).all(|w| number(&w[1].frame) == number(&w[0].frame) + 1), "no gap while it keeps up");
    // ... then stalls for 100 ms (a slow disk): 16 queued, the rest dropped from the record.
    std::thread::sleep(Duration::from_millis(100));
    let s = capture.stats();
    assert!(s.record_dropped >= 40, "{s:?}");
    let queued: Vec<_> = frames.try_iter().collect();
    assert!(queued.len() >= 16, "{}", queued.len());
    // The tracker's newest frame is unaffected by the stalled recorder.
    let f = capture.next(Duration::from_secs(2)).unwrap();
    assert!(number(&f.frame) > number(&queued[15].frame));
}
