//! The closed loop (thesis section 3.1): robot pose → frame → detection →
//! tracker → move → robot, one step per frame, with every step handed to the
//! caller for recording.

use std::sync::atomic::{AtomicBool, Ordering};

use beadtrack_core::{AnyFrame, BeadDetection, Pose, RobotLink};
use beadtrack_vision::{Detector, StageImages};
use serde::{Deserialize, Serialize};

use crate::bead::{BeadTracker, TrackMode};
use crate::decision::Decision;
use crate::thesis::{StopReason, ThesisTracker};

/// A tracker: one decision per frame.
pub trait Tracker {
    /// Whether [`Tracker::decide`] needs every stage image for the next
    /// frame (costs the binary and morphology stages in general mode).
    fn needs_stages(&self) -> bool {
        false
    }
    /// Whether [`Tracker::decide_into`] reads the detection of the next
    /// frame; when false, only the crop, stretch and median run
    /// ([`Detector::preprocess_into`]).
    fn needs_detection(&self) -> bool {
        true
    }
    /// Decides on one frame of `width × height` pixels taken at `pose`,
    /// into `out` (whose memory is reused: a steady-state frame allocates
    /// nothing, `tests/alloc.rs` counts); `stages` are the detector's
    /// images of the crop `det.roi`: `stretch` and `median` are always this
    /// frame's, the others only when [`Tracker::needs_stages`] was true.
    fn decide_into(
        &mut self,
        det: &BeadDetection,
        stages: &StageImages,
        width: usize,
        height: usize,
        pose: Pose,
        out: &mut Decision,
    );

    /// [`Tracker::decide_into`] a new decision.
    fn decide(
        &mut self,
        det: &BeadDetection,
        stages: &StageImages,
        width: usize,
        height: usize,
        pose: Pose,
    ) -> Decision {
        let mut d = Decision::default();
        self.decide_into(det, stages, width, height, pose, &mut d);
        d
    }
}

impl Tracker for ThesisTracker {
    fn decide_into(
        &mut self,
        det: &BeadDetection,
        _: &StageImages,
        width: usize,
        height: usize,
        pose: Pose,
        out: &mut Decision,
    ) {
        self.step_into(det, width, height, pose, out);
    }
}

impl Tracker for BeadTracker {
    fn needs_detection(&self) -> bool {
        self.acquiring() || self.config().detect_every_frame
    }
    fn decide_into(
        &mut self,
        det: &BeadDetection,
        stages: &StageImages,
        width: usize,
        height: usize,
        pose: Pose,
        out: &mut Decision,
    ) {
        self.step_into(det, stages, width, height, pose, out);
    }
}

/// Where frames come from: the simulator, a camera, or a recorded run.
pub trait FrameSource {
    /// The frame taken at `pose`; `index` counts the frames recorded before
    /// it (a missed capture is asked again with the same index).
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, CaptureError>;
}

/// A borrowed source is a source (for wrappers such as the fault injector).
impl<S: FrameSource + ?Sized> FrameSource for &mut S {
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, CaptureError> {
        (**self).capture(pose, index)
    }
}

/// Why a capture gave no frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CaptureError {
    /// No frame this time (a dropped frame, a camera timeout): the loop
    /// holds, sends nothing, and asks again, up to [`MAX_MISSED_IN_A_ROW`].
    Missed(String),
    /// The source cannot go on (a broken file, a camera gone): the run stops.
    Failed(String),
}

impl From<String> for CaptureError {
    fn from(message: String) -> Self {
        CaptureError::Failed(message)
    }
}

/// Captures missed in a row before the run stops (`frame_error`).
pub const MAX_MISSED_IN_A_ROW: u32 = 10;

/// One step of a run, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Frame number, from 0.
    pub index: u64,
    /// The camera pose the robot reported for this frame.
    pub pose: Pose,
    /// Frame size.
    pub width: usize,
    /// Frame size.
    pub height: usize,
    /// What the vision pipeline found.
    pub detection: BeadDetection,
    /// What the tracker decided.
    pub decision: Decision,
    /// Captures that gave no frame just before this one (the loop held).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub missed_before: u32,
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

impl Step {
    /// A step before any frame, to be filled by [`process_frame`].
    pub fn empty() -> Step {
        Step {
            index: 0,
            pose: Pose::default(),
            width: 0,
            height: 0,
            detection: BeadDetection::not_found(
                beadtrack_core::DetectionMode::General,
                beadtrack_core::Roi { x: 0, y: 0, width: 0, height: 0 },
                beadtrack_core::NoBeadReason::ConstantFrame,
            ),
            decision: Decision::default(),
            missed_before: 0,
        }
    }
}

/// Runs as much of `detector` on `frame` as `tracker` needs for its next
/// decision, into `out`: every stage image, the detection, or only the
/// crop, stretch and median.
pub fn detect_for(
    detector: &mut Detector,
    tracker: &dyn Tracker,
    frame: &AnyFrame,
    out: &mut BeadDetection,
) -> Result<(), beadtrack_vision::DetectError> {
    if tracker.needs_stages() {
        detector.detect_with_stages_into(frame, out)
    } else if tracker.needs_detection() {
        detector.detect_into(frame, out)
    } else {
        detector.preprocess_into(frame, out)
    }
}

/// One frame through `detector` and `tracker`, into `step`, reusing its
/// memory: the detection ([`detect_for`]) and the decision. A frame that
/// follows the bead allocates nothing once warm (`tests/alloc.rs` counts).
/// On a detection error `step` keeps the previous decision and the error is
/// returned.
pub fn process_frame(
    detector: &mut Detector,
    tracker: &mut dyn Tracker,
    frame: &AnyFrame,
    pose: Pose,
    index: u64,
    step: &mut Step,
) -> Result<(), beadtrack_vision::DetectError> {
    detect_for(detector, tracker, frame, &mut step.detection)?;
    (step.index, step.pose, step.width, step.height) = (index, pose, frame.width(), frame.height());
    tracker.decide_into(
        &step.detection,
        detector.stage_images(),
        frame.width(),
        frame.height(),
        pose,
        &mut step.decision,
    );
    Ok(())
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// Why it stopped.
    pub stop: StopReason,
    /// Frames taken.
    pub frames: u64,
}

/// Runs the loop until the tracker stops, the robot refuses a move, a frame
/// fails, `cancel` is set, or `record` fails. `record` sees every step with
/// its frame before the move is sent.
pub fn run_loop<S: FrameSource, R: RobotLink + ?Sized>(
    source: &mut S,
    detector: &mut Detector,
    tracker: &mut dyn Tracker,
    robot: &mut R,
    cancel: &AtomicBool,
    mut record: impl FnMut(&Step, &AnyFrame) -> Result<(), String>,
) -> Outcome {
    let mut index = 0u64;
    // One step, refilled every frame: detection and decision reuse their memory.
    let mut step = Step::empty();
    let mut missed = 0u32;
    loop {
        let end = |stop: StopReason, frames: u64| Outcome { stop, frames };
        if cancel.load(Ordering::Relaxed) {
            return end(StopReason::Cancelled, index);
        }
        let pose = match robot.current_pose() {
            Ok(p) => p,
            Err(e) => return end(StopReason::RobotRefused { message: e.to_string() }, index),
        };
        let frame = match source.capture(pose, index) {
            Ok(f) => f,
            Err(CaptureError::Missed(message)) => {
                if missed == 0 {
                    // No new correction until a frame comes; the next move lets go.
                    robot.hold(&message);
                }
                missed += 1;
                if missed >= MAX_MISSED_IN_A_ROW {
                    let message = format!("{missed} captures in a row gave no frame; the last: {message}");
                    return end(StopReason::FrameError { message }, index);
                }
                continue;
            }
            Err(CaptureError::Failed(message)) => return end(StopReason::FrameError { message }, index),
        };
        if let Err(e) = process_frame(detector, tracker, &frame, pose, index, &mut step) {
            return end(StopReason::FrameError { message: e.to_string() }, index);
        }
        step.missed_before = std::mem::take(&mut missed);
        if let Err(message) = record(&step, &frame) {
            // Not recorded: the frame does not count.
            return end(StopReason::FrameError { message: format!("recording: {message}") }, index);
        }
        index += 1;
        if let Some(s) = &step.decision.state
            && s.mode == TrackMode::Track
        {
            robot.bead_axis(s.axis_mm, s.heading_deg);
        }
        if let Some(stop) = step.decision.stop.take() {
            return end(stop, index);
        }
        if step.decision.action.sends()
            && let Err(e) = robot.send_move(step.decision.command)
        {
            return end(StopReason::RobotRefused { message: e.to_string() }, index);
        }
    }
}

/// A robot that replays recorded poses and collects the moves sent to it.
#[derive(Debug, Clone, Default)]
pub struct ReplayRobot {
    poses: Vec<Pose>,
    next: usize,
    /// Moves received, in order.
    pub moves: Vec<beadtrack_core::Move>,
}

impl ReplayRobot {
    /// Replays `poses`, one per frame.
    pub fn new(poses: Vec<Pose>) -> ReplayRobot {
        ReplayRobot { poses, next: 0, moves: Vec::new() }
    }
}

impl RobotLink for ReplayRobot {
    fn current_pose(&mut self) -> Result<Pose, beadtrack_core::RobotError> {
        let p = self
            .poses
            .get(self.next)
            .copied()
            .ok_or_else(|| beadtrack_core::RobotError::Link("the recording has no more poses".into()))?;
        self.next += 1;
        Ok(p)
    }
    fn send_move(&mut self, m: beadtrack_core::Move) -> Result<(), beadtrack_core::RobotError> {
        self.moves.push(m);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Calibration, TrackerConfig};
    use beadtrack_core::{Frame, Move, RobotError};

    struct Flat;
    impl FrameSource for Flat {
        fn capture(&mut self, _: Pose, _: u64) -> Result<AnyFrame, CaptureError> {
            Ok(AnyFrame::U16(Frame::filled(64, 48, 5000)))
        }
    }

    /// A diagonal bright band: a bead in every frame.
    struct Band;
    impl FrameSource for Band {
        fn capture(&mut self, _: Pose, _: u64) -> Result<AnyFrame, CaptureError> {
            let (w, h) = (160, 128);
            let data = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    if (y - 0.5 * x - 20.0).abs() < 8.0 { 9000 } else { 5000 + (i * 7919 % 97) as u16 }
                })
                .collect();
            Ok(AnyFrame::U16(Frame::from_vec(w, h, data).unwrap()))
        }
    }

    struct Robot {
        refuse: bool,
        pose: Pose,
        /// Holds asked for, and the moves sent when each came.
        holds: Vec<usize>,
        moves: usize,
    }
    impl RobotLink for Robot {
        fn hold(&mut self, _why: &str) {
            self.holds.push(self.moves);
        }
        fn current_pose(&mut self) -> Result<Pose, RobotError> {
            Ok(self.pose)
        }
        fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
            if self.refuse {
                return Err(RobotError::Link("refused for the test".into()));
            }
            self.pose = self.pose.moved(m);
            self.moves += 1;
            Ok(())
        }
    }

    fn parts() -> (Detector, ThesisTracker) {
        (
            Detector::new(beadtrack_vision::DetectConfig::default()).unwrap(),
            ThesisTracker::new(TrackerConfig::default(), Calibration::with_scale(0.1)),
        )
    }

    #[test]
    fn frames_without_a_bead_end_the_run_after_max_misses() {
        let (mut d, mut t) = parts();
        let mut r = Robot { refuse: false, pose: Pose::default(), holds: Vec::new(), moves: 0 };
        let mut seen = 0;
        let out = run_loop(&mut Flat, &mut d, &mut t, &mut r, &AtomicBool::new(false), |_, _| {
            seen += 1;
            Ok(())
        });
        assert_eq!((out.stop, out.frames, seen), (StopReason::NoBead, 3, 3));
    }

    #[test]
    fn a_refused_move_ends_the_run_with_the_reason() {
        let (mut d, mut t) = parts();
        let mut r = Robot { refuse: true, pose: Pose::default(), holds: Vec::new(), moves: 0 };
        let out = run_loop(&mut Band, &mut d, &mut t, &mut r, &AtomicBool::new(false), |_, _| Ok(()));
        assert!(matches!(out.stop, StopReason::RobotRefused { ref message } if message.contains("refused")), "{out:?}");
        assert_eq!(out.frames, 1, "the refused step is recorded");
    }

    #[test]
    fn cancelling_stops_before_the_next_frame() {
        let (mut d, mut t) = parts();
        let mut r = Robot { refuse: false, pose: Pose::default(), holds: Vec::new(), moves: 0 };
        let cancel = AtomicBool::new(false);
        let out = run_loop(&mut Band, &mut d, &mut t, &mut r, &cancel, |s, _| {
            if s.index == 1 {
                cancel.store(true, Ordering::Relaxed);
            }
            Ok(())
        });
        assert_eq!((out.stop, out.frames), (StopReason::Cancelled, 2));
    }

    /// Band frames, with the captures `missing` names missed.
    struct Gappy {
        captures: u64,
        missing: fn(u64) -> bool,
    }
    impl FrameSource for Gappy {
        fn capture(&mut self, p: Pose, k: u64) -> Result<AnyFrame, CaptureError> {
            self.captures += 1;
            if (self.missing)(self.captures - 1) {
                return Err(CaptureError::Missed("dropped for the test".into()));
            }
            Band.capture(p, k)
        }
    }

    #[test]
    fn a_missed_capture_holds_and_is_counted_on_the_next_frame() {
        let (mut d, mut t) = parts();
        let mut r = Robot { refuse: false, pose: Pose::default(), holds: Vec::new(), moves: 0 };
        let mut src = Gappy { captures: 0, missing: |c| c == 1 || c == 2 };
        let mut steps = Vec::new();
        let out = run_loop(&mut src, &mut d, &mut t, &mut r, &AtomicBool::new(false), |s, _| {
            steps.push((s.index, s.missed_before, s.pose));
            Ok(())
        });
        assert!(out.frames >= 2, "{out:?}");
        assert_eq!((steps[0].0, steps[0].1), (0, 0));
        // Captures 1 and 2 gave nothing: frame 1 follows them, numbered 1.
        assert_eq!((steps[1].0, steps[1].1), (1, 2));
        assert!(steps[2..].iter().all(|s| s.1 == 0));
        // One hold for the two misses, asked after the first move.
        assert_eq!(r.holds, vec![1]);
    }

    #[test]
    fn a_camera_that_gives_nothing_stops_the_run_after_max_missed() {
        let (mut d, mut t) = parts();
        let mut r = Robot { refuse: false, pose: Pose::default(), holds: Vec::new(), moves: 0 };
        let mut src = Gappy { captures: 0, missing: |c| c >= 1 };
        let out = run_loop(&mut src, &mut d, &mut t, &mut r, &AtomicBool::new(false), |_, _| Ok(()));
        assert!(
            matches!(out.stop, StopReason::FrameError { ref message } if message.contains("10 captures in a row")),
            "{out:?}"
        );
        assert_eq!((out.frames, src.captures), (1, 1 + u64::from(MAX_MISSED_IN_A_ROW)));
    }
}
