//! Tracking: from one frame's [`beadtrack_core::BeadDetection`] to the next
//! camera move, until the bead ends.
//!
//! - [`calibration`]: pixels ↔ millimetres and image ↔ workobject axes
//!   (thesis sections 1.2 and 3.2), from lines of known length or from point
//!   correspondences;
//! - [`decision`]: what a tracker decides for one frame, refilled in place;
//! - [`thesis`]: the thesis's push tracker (sections 4.2.3 and 4.2.4): the
//!   first-image rule, the target at the middle of side 1-2, the red-zone
//!   trap, and the stop rules;
//! - [`bead`]: beadtrack's own tracker, which reads the frame across the
//!   bead's predicted axis, tells beads from plate edges, fits an arc with
//!   outliers out, gates jumps, searches when the bead is lost and stops at
//!   its end (issue #5);
//! - [`shape`]: corners inside a frame's samples, and the track seen so far
//!   (a bead that closes on itself), issue #23;
//! - [`filter`]: the bead's position, heading and curvature carried from
//!   frame to frame (a Kalman filter), and the robust arc fit it fuses;
//! - [`measure`]: the thesis's offset measurement from two marked points
//!   per frame (section 3.2);
//! - [`run`]: the closed loop over a [`run::FrameSource`], a detector and a
//!   [`beadtrack_core::RobotLink`], recording every step.
//!
//! Nothing here reads files, talks to a network or sees ground truth.

pub mod bead;
pub mod calibration;
pub mod decision;
pub mod faults;
pub mod filter;
pub mod measure;
pub mod run;
pub mod shape;
pub mod thesis;

pub use bead::{BeadConfig, BeadCrop, BeadPolicy, BeadTracker};
pub use calibration::{Calibration, CalibrationError};
pub use decision::{Action, Decision, Notes};
pub use run::Tracker;
pub use thesis::{StopReason, ThesisTracker, TrackerConfig};
