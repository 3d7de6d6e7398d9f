//! A camera in software: frames from a function of the frame number, at a
//! set rate, with GigE-style 16-bit frame ids and, on request, lost and
//! incomplete frames and an unplug. For tests of the capture thread and for
//! trying `--camera synthetic` without hardware.

use std::time::{Duration, Instant};

use beadtrack_core::AnyFrame;

use crate::{Camera, CameraError, CameraFrame, Grab};

/// A synthetic camera.
pub struct SyntheticCamera {
    render: Box<dyn FnMut(u64) -> AnyFrame + Send>,
    period: Duration,
    next_at: Instant,
    started: Instant,
    /// Frames made so far (lost ones included).
    made: u64,
    /// The first frame id; ids then count up and wrap after 65535 to 1.
    pub first_id: u64,
    /// Every `lose_every`-th frame is lost (its id is skipped); 0: none.
    pub lose_every: u64,
    /// Every `incomplete_every`-th frame arrives incomplete; 0: none.
    pub incomplete_every: u64,
    /// The camera is unplugged after this many frames.
    pub unplug_after: Option<u64>,
}

impl SyntheticCamera {
    /// A camera of `fps` frames a second whose frame `k` is `render(k)`.
    pub fn new(fps: f64, render: impl FnMut(u64) -> AnyFrame + Send + 'static) -> SyntheticCamera {
        let now = Instant::now();
        SyntheticCamera {
            render: Box::new(render),
            period: Duration::from_secs_f64(1.0 / fps.clamp(0.01, 100_000.0)),
            next_at: now,
            started: now,
            made: 0,
            first_id: 1,
            lose_every: 0,
            incomplete_every: 0,
            unplug_after: None,
        }
    }

    fn id(&self, k: u64) -> u64 {
        (self.first_id.max(1) - 1 + k) % 65535 + 1
    }
}

impl Camera for SyntheticCamera {
    fn describe(&self) -> String {
        format!("synthetic camera, {:.1} frames/s", 1.0 / self.period.as_secs_f64())
    }

    fn grab(&mut self, timeout: Duration) -> Result<Grab, CameraError> {
        loop {
            if self.unplug_after.is_some_and(|n| self.made >= n) {
                return Err(CameraError::Lost(format!("unplugged after {} frames", self.made)));
            }
            let wait = self.next_at.saturating_duration_since(Instant::now());
            if wait > timeout {
                std::thread::sleep(timeout);
                return Err(CameraError::Timeout(timeout));
            }
            std::thread::sleep(wait);
            let k = self.made;
            self.made += 1;
            self.next_at += self.period;
            let id = self.id(k);
            let n = k + 1;
            if self.lose_every > 0 && n.is_multiple_of(self.lose_every) {
                continue; // lost on the wire: its id never arrives
            }
            if self.incomplete_every > 0 && n.is_multiple_of(self.incomplete_every) {
                return Ok(Grab::Incomplete { frame_id: Some(id), reason: "missing packets".into() });
            }
            let timestamp_ns =
                u64::try_from((self.next_at - self.period - self.started).as_nanos()).unwrap_or(u64::MAX);
            return Ok(Grab::Frame(CameraFrame { frame: (self.render)(k), frame_id: id, timestamp_ns }));
        }
    }
}
