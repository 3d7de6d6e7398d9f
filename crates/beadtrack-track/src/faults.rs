//! Faults injected into the closed loop (issue #10): a camera that drops,
//! repeats or delays frames, and a robot that executes moves with an error or
//! refuses one. [`FaultySource`] and [`FaultyRobot`] wrap any frame source and
//! robot, draw their faults from a seed, and log every fault they inject in a
//! shared [`FaultLog`]. Faults of the robot link itself (lost, reordered,
//! duplicated packets, silence) are the emulator's (`beadtrack_robot::emulator::Faults`).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use beadtrack_core::{AnyFrame, Move, Pose, RobotError, RobotLink};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::run::{CaptureError, FrameSource};

/// What to inject, as probabilities per frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LoopFaults {
    /// Frames the camera does not deliver: the loop holds and asks again.
    pub drop: f64,
    /// Frames delivered twice: the previous image again, at the new pose.
    pub duplicate: f64,
    /// Frames delivered late: the image taken `late_frames` captures
    /// earlier, reported with the current pose.
    pub stale: f64,
    /// How late a stale frame is, in captures (1..=100).
    pub late_frames: usize,
    /// Moves executed with an error: this fraction of the move's length,
    /// standard deviation, on each axis.
    pub move_error: f64,
    /// ... plus this much, standard deviation, on each axis (mm).
    pub move_error_mm: f64,
    /// The robot refuses this move (counted from 0), and the run stops.
    pub refuse_move: Option<u64>,
    /// Seed of the fault draws.
    pub seed: u64,
}

impl Default for LoopFaults {
    fn default() -> Self {
        LoopFaults {
            drop: 0.0,
            duplicate: 0.0,
            stale: 0.0,
            late_frames: 1,
            move_error: 0.0,
            move_error_mm: 0.0,
            refuse_move: None,
            seed: 0,
        }
    }
}

impl LoopFaults {
    /// Parses `drop=0.2,stale=0.1,...` (the keys of this struct).
    pub fn parse(spec: &str) -> Result<LoopFaults, String> {
        let text: String =
            spec.split(',').filter(|s| !s.trim().is_empty()).map(|s| format!("{}\n", s.trim())).collect();
        let f: LoopFaults = toml::from_str(&text).map_err(|e| format!("faults `{spec}`: {}", e.message()))?;
        f.validate().map_err(|e| format!("faults `{spec}`: {e}"))?;
        Ok(f)
    }

    /// Probabilities in 0..=1 that sum to at most 1, errors finite and not negative.
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [("drop", self.drop), ("duplicate", self.duplicate), ("stale", self.stale)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} = {p}: a probability, 0 to 1"));
            }
        }
        if self.drop + self.duplicate + self.stale > 1.0 {
            return Err("drop + duplicate + stale must be at most 1".into());
        }
        if !(1..=100).contains(&self.late_frames) {
            return Err(format!("late_frames = {}: 1 to 100", self.late_frames));
        }
        for (name, v) in [("move_error", self.move_error), ("move_error_mm", self.move_error_mm)] {
            if !(v.is_finite() && (0.0..=100.0).contains(&v)) {
                return Err(format!("{name} = {v}: 0 to 100"));
            }
        }
        Ok(())
    }
}

/// One injected fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// Captures (camera faults) or moves (robot faults) before this one.
    pub at: u64,
    /// What was injected.
    pub kind: FaultKind,
    /// Its size, where it has one.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub detail: String,
}

/// The kinds of injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// No frame delivered.
    Dropped,
    /// The previous frame delivered again.
    Duplicated,
    /// An older frame delivered as the current one.
    Stale,
    /// A move executed off its command.
    MoveError,
    /// A move refused.
    Refused,
    /// Not a fault: a move shortened to the per-frame cap (`[robot.safety]`).
    Clamped,
}

/// The faults injected so far, shared by the wrappers and the recorder.
#[derive(Debug, Clone, Default)]
pub struct FaultLog(Arc<Mutex<Vec<FaultEvent>>>);

impl FaultLog {
    /// Logs `e`.
    pub fn push(&self, e: FaultEvent) {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(e);
    }
    /// Every fault injected so far.
    pub fn events(&self) -> Vec<FaultEvent> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }
    /// The faults after the first `from` (for attaching new ones to a log line).
    pub fn since(&self, from: usize) -> Vec<FaultEvent> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).get(from..).unwrap_or_default().to_vec()
    }
    /// How many of `kind`.
    pub fn count(&self, kind: FaultKind) -> usize {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).iter().filter(|e| e.kind == kind).count()
    }
}

/// A camera with faults: drops, duplicates and stale frames.
#[derive(Debug)]
pub struct FaultySource<S> {
    inner: S,
    faults: LoopFaults,
    rng: SmallRng,
    captures: u64,
    last: Option<AnyFrame>,
    poses: VecDeque<Pose>,
    log: FaultLog,
}

impl<S: FrameSource> FaultySource<S> {
    /// `inner` with `faults`, logged to `log`.
    pub fn new(inner: S, faults: LoopFaults, log: FaultLog) -> Self {
        let rng = SmallRng::seed_from_u64(faults.seed ^ 0xca3e_4a00);
        FaultySource { inner, faults, rng, captures: 0, last: None, poses: VecDeque::new(), log }
    }
}

impl<S: FrameSource> FrameSource for FaultySource<S> {
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, CaptureError> {
        let f = self.faults;
        let at = self.captures;
        self.captures += 1;
        self.poses.push_back(pose);
        if self.poses.len() > f.late_frames + 1 {
            self.poses.pop_front();
        }
        // One draw, at most one fault per capture.
        let u: f64 = self.rng.random();
        let event = |kind, detail: String| FaultEvent { at, kind, detail };
        if u < f.drop {
            self.log.push(event(FaultKind::Dropped, String::new()));
            return Err(CaptureError::Missed(format!("capture {at}: no frame from the camera (injected)")));
        }
        if u < f.drop + f.duplicate
            && let Some(last) = &self.last
        {
            self.log.push(event(FaultKind::Duplicated, String::new()));
            return Ok(last.clone());
        }
        let taken_at = if u < f.drop + f.duplicate + f.stale && self.poses.len() > f.late_frames {
            let old = self.poses[0];
            let moved = (old.x_mm - pose.x_mm).hypot(old.y_mm - pose.y_mm);
            self.log.push(event(FaultKind::Stale, format!("{} captures late, {moved:.2} mm behind", f.late_frames)));
            old
        } else {
            pose
        };
        let frame = self.inner.capture(taken_at, index)?;
        if f.duplicate > 0.0 {
            self.last = Some(frame.clone());
        }
        Ok(frame)
    }
}

/// A robot with faults: moves executed off their command, a refused move.
#[derive(Debug)]
pub struct FaultyRobot<R> {
    inner: R,
    faults: LoopFaults,
    rng: SmallRng,
    moves: u64,
    log: FaultLog,
}

impl<R: RobotLink> FaultyRobot<R> {
    /// `inner` with `faults`, logged to `log`.
    pub fn new(inner: R, faults: LoopFaults, log: FaultLog) -> Self {
        let rng = SmallRng::seed_from_u64(faults.seed ^ 0x0b07_fa17);
        FaultyRobot { inner, faults, rng, moves: 0, log }
    }
    /// The robot inside.
    pub fn inner(&self) -> &R {
        &self.inner
    }
    /// The robot inside.
    pub fn inner_mut(&mut self) -> &mut R {
        &mut self.inner
    }
}

impl<R: RobotLink> RobotLink for FaultyRobot<R> {
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        self.inner.current_pose()
    }
    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        let f = self.faults;
        let at = self.moves;
        self.moves += 1;
        if f.refuse_move == Some(at) {
            self.log.push(FaultEvent { at, kind: FaultKind::Refused, detail: String::new() });
            return Err(RobotError::Link(format!("move {at} refused by the controller (injected)")));
        }
        if f.move_error == 0.0 && f.move_error_mm == 0.0 {
            return self.inner.send_move(m);
        }
        let len = m.dx_mm.hypot(m.dy_mm);
        let mut off = || {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            z * (f.move_error * len + f.move_error_mm)
        };
        let (ex, ey) = (off(), off());
        self.log.push(FaultEvent {
            at,
            kind: FaultKind::MoveError,
            detail: format!("executed {:+.2}, {:+.2} mm off", ex, ey),
        });
        self.inner.send_move(Move { dx_mm: m.dx_mm + ex, dy_mm: m.dy_mm + ey, ..m })
    }
    fn bead_axis(&mut self, axis_mm: [f64; 2], heading_deg: f64) {
        self.inner.bead_axis(axis_mm, heading_deg);
    }
    fn hold(&mut self, why: &str) {
        self.inner.hold(why);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beadtrack_core::Frame;

    struct Counter;
    impl FrameSource for Counter {
        fn capture(&mut self, pose: Pose, _index: u64) -> Result<AnyFrame, CaptureError> {
            Ok(AnyFrame::U8(Frame::from_vec(1, 1, vec![pose.x_mm as u8]).unwrap()))
        }
    }

    fn value(f: &AnyFrame) -> u8 {
        match f {
            AnyFrame::U8(f) => f.as_slice()[0],
            _ => unreachable!(),
        }
    }

    #[test]
    fn specs_parse_and_bad_ones_are_refused() {
        let f = LoopFaults::parse("drop=0.2, stale=0.1,late_frames=2").unwrap();
        assert_eq!((f.drop, f.stale, f.late_frames), (0.2, 0.1, 2));
        for (bad, want) in [
            ("drop=1.5", "a probability"),
            ("drop=0.6,stale=0.6", "at most 1"),
            ("late_frames=0", "1 to 100"),
            ("jitter=1", "unknown field"),
            ("move_error=nan", "0 to 100"),
            ("drop", "expected"),
        ] {
            let e = LoopFaults::parse(bad).unwrap_err();
            assert!(e.contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn each_camera_fault_is_what_it_says_and_logged() {
        let log = FaultLog::default();
        let faults = LoopFaults { drop: 0.2, duplicate: 0.2, stale: 0.2, late_frames: 2, ..LoopFaults::default() };
        let mut s = FaultySource::new(Counter, faults, log.clone());
        let (mut dropped, mut prev) = (0, None);
        for k in 0..2000u64 {
            let x = (k % 200) as f64;
            match s.capture(Pose::new(x, 0.0, 0.0), k) {
                Err(CaptureError::Missed(_)) => dropped += 1,
                Err(CaptureError::Failed(e)) => panic!("{e}"),
                Ok(f) => {
                    let v = value(&f);
                    let kind = log.events().last().filter(|e| e.at == k).map(|e| e.kind);
                    match kind {
                        Some(FaultKind::Duplicated) => assert_eq!(Some(v), prev),
                        Some(FaultKind::Stale) => assert_eq!(f64::from(v), ((k - 2) % 200) as f64),
                        _ => assert_eq!(f64::from(v), x),
                    }
                    prev = Some(v);
                }
            }
        }
        assert_eq!(dropped, log.count(FaultKind::Dropped));
        for kind in [FaultKind::Dropped, FaultKind::Duplicated, FaultKind::Stale] {
            let n = log.count(kind);
            assert!((300..500).contains(&n), "{kind:?}: {n} of 2000");
        }
    }

    struct Recorder(Vec<Move>);
    impl RobotLink for Recorder {
        fn current_pose(&mut self) -> Result<Pose, RobotError> {
            Ok(Pose::default())
        }
        fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
            self.0.push(m);
            Ok(())
        }
    }

    #[test]
    fn robot_faults_err_the_move_and_refuse_the_one_named() {
        let log = FaultLog::default();
        let faults = LoopFaults { move_error: 0.1, refuse_move: Some(3), ..LoopFaults::default() };
        let mut r = FaultyRobot::new(Recorder(Vec::new()), faults, log.clone());
        for k in 0..3 {
            r.send_move(Move::new(10.0, 0.0, 1.0)).unwrap();
            assert_eq!(log.count(FaultKind::MoveError), k + 1);
        }
        let e = r.send_move(Move::new(10.0, 0.0, 0.0)).unwrap_err();
        assert!(e.to_string().contains("refused"), "{e}");
        assert_eq!(log.count(FaultKind::Refused), 1);
        let sent = &r.inner().0;
        assert_eq!(sent.len(), 3);
        assert!(sent.iter().all(|m| m.dx_mm != 10.0 && (m.dx_mm - 10.0).abs() < 5.0 && m.dtheta_deg == 1.0));
    }
}
