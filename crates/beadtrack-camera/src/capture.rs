//! The capture thread (issue #11): a [`Camera`] grabbed on its own thread,
//! the newest frame kept in a one-frame slot. When the tracker is slower
//! than the camera, the frame it has not taken is replaced and counted as
//! stale, so memory never grows with the lag; the camera's own losses show
//! as gaps in its frame ids (GigE Vision's 16-bit ids wrap from 65535 to 1).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::{Camera, CameraError, CameraFrame, Grab};

/// What the capture saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CaptureStats {
    /// Whole frames from the camera.
    pub received: u64,
    /// Frames handed to the tracker.
    pub delivered: u64,
    /// Frames replaced in the slot before the tracker took them (stale).
    pub stale: u64,
    /// Frames the camera lost (gaps in its frame ids).
    pub camera_dropped: u64,
    /// Frames that arrived incomplete.
    pub incomplete: u64,
    /// Grabs that timed out.
    pub timeouts: u64,
    /// Frames the recorder ([`Capture::start_recording`]) could not take:
    /// its queue was full because the disk did not keep up.
    pub record_dropped: u64,
}

/// Frames the camera lost between two frame ids: GigE Vision ids run
/// 1..=65535 and wrap (0 is not an id); a counter of more bits does not.
pub fn id_gap(last: u64, id: u64) -> u64 {
    if id > last {
        id - last - 1
    } else if last <= 65535 && id <= 65535 && last - id > 32768 {
        // Wrapped: last+1 ..= 65535, then 1 .. id.
        (65535 - last) + (id - 1)
    } else {
        0 // the same id again, or an older one: not a loss
    }
}

struct Slot {
    /// The newest frame and when it arrived.
    newest: Option<(CameraFrame, Instant)>,
    stats: CaptureStats,
    /// Set when the camera is gone; the tracker gets it once the slot is empty.
    ended: Option<CameraError>,
}

struct Shared {
    slot: Mutex<Slot>,
    ready: Condvar,
    stop: AtomicBool,
}

/// A camera grabbed on its own thread.
pub struct Capture {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    name: String,
}

impl std::fmt::Debug for Capture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Capture({})", self.name)
    }
}

/// How long one grab waits before the thread checks for a stop.
const GRAB_TIMEOUT: Duration = Duration::from_millis(200);

impl Capture {
    /// Starts grabbing from `camera`.
    pub fn start(camera: Box<dyn Camera>) -> Capture {
        Capture::spawn(camera, None)
    }

    /// Starts grabbing from `camera`, and hands every whole frame to the
    /// receiver too, for recording all the camera sends (`--record all`).
    /// The queue holds `queue` frames: when the recorder falls that far
    /// behind, frames are left out of the record and counted
    /// (`record_dropped`), and the tracker is never held up.
    pub fn start_recording(camera: Box<dyn Camera>, queue: usize) -> (Capture, Receiver<CameraFrame>) {
        let (tx, rx) = std::sync::mpsc::sync_channel(queue.max(1));
        (Capture::spawn(camera, Some(tx)), rx)
    }

    fn spawn(mut camera: Box<dyn Camera>, record: Option<SyncSender<CameraFrame>>) -> Capture {
        let name = camera.describe();
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot { newest: None, stats: CaptureStats::default(), ended: None }),
            ready: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("beadtrack-capture".into())
            .spawn(move || {
                let mut last_id: Option<u64> = None;
                while !s.stop.load(Ordering::Relaxed) {
                    let grab = camera.grab(GRAB_TIMEOUT);
                    let mut slot = s.slot.lock().unwrap_or_else(PoisonError::into_inner);
                    match grab {
                        Ok(Grab::Frame(f)) => {
                            if let Some(last) = last_id {
                                slot.stats.camera_dropped += id_gap(last, f.frame_id);
                            }
                            last_id = Some(f.frame_id);
                            slot.stats.received += 1;
                            if let Some(tx) = &record
                                && let Err(TrySendError::Full(_)) = tx.try_send(f.clone())
                            {
                                slot.stats.record_dropped += 1;
                            }
                            if slot.newest.replace((f, Instant::now())).is_some() {
                                slot.stats.stale += 1;
                            }
                        }
                        Ok(Grab::Incomplete { frame_id, .. }) => {
                            slot.stats.incomplete += 1;
                            if let (Some(last), Some(id)) = (last_id, frame_id) {
                                slot.stats.camera_dropped += id_gap(last, id);
                                last_id = Some(id);
                            }
                        }
                        Err(CameraError::Timeout(_)) => slot.stats.timeouts += 1,
                        Err(e) => {
                            slot.ended = Some(e);
                            drop(slot);
                            s.ready.notify_all();
                            return;
                        }
                    }
                    drop(slot);
                    s.ready.notify_all();
                }
            })
            .ok();
        Capture { shared, thread, name }
    }

    /// The newest frame, waiting at most `timeout` for one: a frame is
    /// handed out once. After the camera is gone, its error.
    pub fn next(&self, timeout: Duration) -> Result<CameraFrame, CameraError> {
        self.next_after(None, timeout)
    }

    /// The newest frame that arrived at or after `since` (older ones are
    /// dropped and counted stale), waiting at most `timeout`. A tracker asks
    /// for a frame that arrived after the robot reported its pose, so that a
    /// frame taken before the last move is never read at the new pose.
    pub fn next_after(&self, since: Option<Instant>, timeout: Duration) -> Result<CameraFrame, CameraError> {
        let deadline = Instant::now() + timeout;
        let mut slot = self.shared.slot.lock().unwrap_or_else(PoisonError::into_inner);
        loop {
            if let Some((f, at)) = slot.newest.take() {
                if since.is_none_or(|s| at >= s) {
                    slot.stats.delivered += 1;
                    return Ok(f);
                }
                slot.stats.stale += 1;
            }
            if let Some(e) = &slot.ended {
                return Err(e.clone());
            }
            if self.thread.is_none() {
                return Err(CameraError::Lost("the capture thread could not be started".into()));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(CameraError::Timeout(timeout));
            }
            slot = self.shared.ready.wait_timeout(slot, left).unwrap_or_else(PoisonError::into_inner).0;
        }
    }

    /// Why the camera stopped, once it has (the frames before it may still wait).
    pub fn ended(&self) -> Option<CameraError> {
        self.shared.slot.lock().unwrap_or_else(PoisonError::into_inner).ended.clone()
    }

    /// The counters so far.
    pub fn stats(&self) -> CaptureStats {
        self.shared.slot.lock().unwrap_or_else(PoisonError::into_inner).stats
    }

    /// The camera's description.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_gaps_count_losses_across_the_gige_wrap() {
        assert_eq!(id_gap(5, 6), 0);
        assert_eq!(id_gap(5, 9), 3);
        assert_eq!(id_gap(65535, 1), 0);
        assert_eq!(id_gap(65534, 2), 2); // 65535 and 1 lost
        assert_eq!(id_gap(65407, 65425), 17);
        assert_eq!(id_gap(9, 9), 0);
        assert_eq!(id_gap(9, 3), 0);
        // A 32-bit counter does not wrap at 16 bits.
        assert_eq!(id_gap(100_000, 100_002), 1);
    }
}
