//! Live cameras (issue #11). A [`Camera`] hands out frames with the
//! camera's own frame id and timestamp; [`capture::Capture`] runs it on its
//! own thread and gives the tracker the newest frame, dropping and counting
//! stale ones instead of queueing them; [`pixels`] turns camera buffers
//! (GenICam Mono8/10/12/14/16, V4L2 GREY, Y16 and YUYV) into frames.
//! [`synthetic::SyntheticCamera`] is a camera in software, for tests and
//! demonstrations. The GenICam (Aravis) and V4L2 sources come behind cargo
//! features. The thesis had no live acquisition: its frames came from a
//! LabVIEW front end into `.mat` files (section 3.1).

#[cfg(feature = "aravis")]
pub mod aravis;
pub mod capture;
pub mod pixels;
pub mod synthetic;
#[cfg(feature = "v4l")]
pub mod v4l;

use std::time::Duration;

use beadtrack_core::AnyFrame;

pub use capture::{Capture, CaptureStats};

/// One frame from a camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// The image.
    pub frame: AnyFrame,
    /// The camera's frame counter (GigE Vision: 16 bits, 1..=65535, wrapping;
    /// V4L2: the driver's sequence number).
    pub frame_id: u64,
    /// The camera's timestamp, ns (its own clock).
    pub timestamp_ns: u64,
}

/// What a grab gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Grab {
    /// A whole frame.
    Frame(CameraFrame),
    /// A frame that arrived incomplete (missing packets, a short buffer):
    /// counted, never handed to the tracker.
    Incomplete {
        /// Its frame id, when the camera gave one.
        frame_id: Option<u64>,
        /// Why.
        reason: String,
    },
}

/// A camera that can be grabbed from.
pub trait Camera: Send {
    /// What it is, for logs: vendor, model, id.
    fn describe(&self) -> String;
    /// The next frame, waiting at most `timeout`.
    fn grab(&mut self, timeout: Duration) -> Result<Grab, CameraError>;
}

/// Why a camera gave no frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CameraError {
    /// No camera answers to the name.
    #[error("no camera {0}")]
    NotFound(String),
    /// No frame within the timeout (the camera may still be there).
    #[error("no frame within {0:?}")]
    Timeout(Duration),
    /// The camera is gone (unplugged, its stream closed).
    #[error("the camera is gone: {0}")]
    Lost(String),
    /// A buffer that is not what its format says.
    #[error("{0}")]
    Format(String),
}
