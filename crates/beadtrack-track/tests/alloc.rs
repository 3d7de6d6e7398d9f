//! Heap allocations per frame of the closed loop's step (detection and the
//! tracker's decision, `run::process_frame`) in steady state, counted by
//! dhat's global allocator (issue #9: zero per frame, for detection and
//! tracking). Each tracker is run twice over the frames and poses of one of
//! its own closed-loop runs on a built-in plate: the first pass warms its
//! buffers, then it is reset and the second pass is counted and must decide
//! exactly as the first did.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::sync::atomic::AtomicBool;

use beadtrack_core::{AnyFrame, Pose, RobotLink};
use beadtrack_sim::{SimRobot, Simulator};
use beadtrack_track::run::{FrameSource, Step, Tracker, process_frame, run_loop};
use beadtrack_track::{BeadConfig, BeadTracker, Calibration, ThesisTracker, TrackerConfig};
use beadtrack_vision::{DetectConfig, Detector};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

struct Sim<'a>(&'a mut Simulator);

impl FrameSource for Sim<'_> {
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, beadtrack_track::run::CaptureError> {
        Ok(AnyFrame::U16(self.0.render(pose, 0, index)))
    }
}

/// The shipped job config's sections.
fn job() -> toml::Table {
    toml::from_str(include_str!("../../../configs/track.toml")).unwrap()
}

/// The frames and poses of a closed-loop run of `tracker` on a built-in plate (seed 0).
fn recorded(name: &str, detector: &mut Detector, tracker: &mut dyn Tracker) -> Vec<(AnyFrame, Pose)> {
    let sc = beadtrack_sim::library::get(name).unwrap();
    let mut sim = Simulator::new(sc.clone());
    let start = sim.start_pose(0);
    let mut robot = SimRobot::new(&sc, start, 0);
    let mut frames = Vec::new();
    run_loop(&mut Sim(&mut sim), detector, tracker, &mut robot, &AtomicBool::new(false), |s, f| {
        frames.push((f.clone(), s.pose));
        Ok(())
    });
    let _ = robot.current_pose();
    frames
}

/// Allocations of the counted pass: (blocks in frames that follow the bead,
/// frames that follow it, blocks in frames that acquire it, those frames).
fn counted_pass<T: Tracker>(
    detector: &mut Detector,
    tracker: &mut T,
    reset: impl Fn(&mut T),
    acquiring_now: impl Fn(&T) -> bool,
    frames: &[(AnyFrame, Pose)],
) -> (u64, usize, u64, usize) {
    let mut step = Step::empty();
    let mut first = Vec::new();
    for (k, (f, pose)) in frames.iter().enumerate() {
        process_frame(detector, tracker, f, *pose, k as u64, &mut step).unwrap();
        first.push(step.clone());
    }
    reset(tracker);
    let (mut steady, mut n_steady, mut acquiring, mut n_acquiring) = (0, 0, 0, 0);
    for (k, (f, pose)) in frames.iter().enumerate() {
        let acquires = acquiring_now(tracker);
        let before = dhat::HeapStats::get().total_blocks;
        process_frame(detector, tracker, f, *pose, k as u64, &mut step).unwrap();
        let blocks = dhat::HeapStats::get().total_blocks - before;
        assert!(step == first[k], "frame {k}: the reset tracker decides as the first pass did");
        if acquires {
            (acquiring, n_acquiring) = (acquiring + blocks, n_acquiring + 1);
        } else {
            (steady, n_steady) = (steady + blocks, n_steady + 1);
        }
    }
    (steady, n_steady, acquiring, n_acquiring)
}

// One test, because dhat allows one profiler at a time.
#[test]
fn tracking_allocates_nothing_per_frame_in_steady_state_with_either_tracker() {
    let job = job();
    let detect: DetectConfig = job["detect"].clone().try_into().unwrap();
    let bead_cfg: BeadConfig = job["beadtrack"].clone().try_into().unwrap();
    let thesis_cfg: TrackerConfig = job["tracker"].clone().try_into().unwrap();
    let _profiler = dhat::Profiler::builder().testing().build();
    // A straight bead, a curve, and a shadow that makes the beadtrack tracker search.
    for name in ["seq1a", "seq2a", "seq3"] {
        let mm_per_px = beadtrack_sim::library::get(name).unwrap().camera.mm_per_px;
        let calib = Calibration::with_scale(mm_per_px);
        let mut detector = Detector::new(bead_cfg.detect_config(&detect)).unwrap();
        let mut tracker = BeadTracker::new(bead_cfg.clone(), calib.clone());
        let frames = recorded(name, &mut detector, &mut tracker);
        tracker.reset();
        let (blocks, n, acq_blocks, n_acq) =
            counted_pass(&mut detector, &mut tracker, BeadTracker::reset, BeadTracker::acquiring, &frames);
        assert!(n >= 10, "{name}: {n} frames followed the bead");
        assert_eq!(
            blocks, 0,
            "{name}, beadtrack: {blocks} allocations in {n} frames that follow the bead \
             ({acq_blocks} in {n_acq} that acquire it)"
        );

        let mut detector = Detector::new(detect.clone()).unwrap();
        let mut tracker = ThesisTracker::new(thesis_cfg.clone(), calib);
        let frames = recorded(name, &mut detector, &mut tracker);
        tracker.reset();
        let (blocks, n, _, n_acq) = counted_pass(
            &mut detector,
            &mut tracker,
            ThesisTracker::reset,
            |t: &ThesisTracker| t.needs_stages(),
            &frames,
        );
        assert_eq!(n_acq, 0, "the thesis tracker never asks for stage images");
        assert!(n >= 3, "{name}: {n} thesis frames");
        assert_eq!(blocks, 0, "{name}, thesis: {blocks} allocations in {n} frames");
    }
}
