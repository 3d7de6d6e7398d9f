//! Tracking: from one frame's [`beadtrack_core::BeadDetection`] to the next
//! camera move, until the bead ends.
//!
//! - [`calibration`]: pixels ↔ millimetres and image ↔ workobject axes
//!   (thesis sections 1.2 and 3.2), from lines of known length or from point
//!   correspondences;
//! - [`thesis`]: the thesis's push tracker (sections 4.2.3 and 4.2.4): the
//!   first-image rule, the target at the middle of side 1-2, the red-zone
//!   trap, and the stop rules;
//! - [`centre`]: beadtrack's own tracker, which follows the bead's
//!   centreline with width and history gating (issue #5, first version);
//! - [`run`]: the closed loop over a [`run::FrameSource`], a detector and a
//!   [`beadtrack_core::RobotLink`], recording every step.
//!
//! Nothing here reads files, talks to a network or sees ground truth.

pub mod calibration;
pub mod centre;
pub mod run;
pub mod thesis;

pub use calibration::{Calibration, CalibrationError};
pub use centre::{CentreConfig, CentreTracker};
pub use run::Tracker;
pub use thesis::{Decision, StopReason, ThesisTracker, TrackerConfig};
