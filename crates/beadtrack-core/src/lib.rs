//! Leaf types shared by every beadtrack crate.
//!
//! - [`Frame`]: a grey image of any size, in 8 or 16 bit counts (IR cameras give
//!   14-bit counts in `u16`) or `f32`/`f64` values, row-major, with a borrowed
//!   [`FrameView`] for zero-copy crops (thesis section 4.1.1).
//! - [`Point2`], [`OrientedRect`]: pixel geometry. Pixel coordinates are
//!   `x` = column, `y` = row, origin at the centre of the top-left pixel,
//!   `y` pointing down.
//! - [`BeadDetection`]: what the vision pipeline reports for one frame
//!   (thesis section 4.2).
//! - [`Pose`], [`Move`], [`RobotLink`]: the camera on the robot, in mm and
//!   degrees in the workobject frame.
//!
//! ```
//! use beadtrack_core::{Frame, Roi};
//! let frame = Frame::<u16>::from_vec(4, 3, (0..12).collect()).unwrap();
//! let view = frame.view(Roi { x: 1, y: 1, width: 2, height: 2 }).unwrap();
//! assert_eq!(view.row(0), &[5, 6]);
//! ```

mod detection;
mod frame;
mod geometry;
mod robot;

pub use detection::{BeadDetection, DetectionMode, NoBeadReason};
pub use frame::{AnyFrame, Frame, FrameError, FrameView, Pixel, PixelKind, Roi};
pub use geometry::{OrientedRect, Point2};
pub use robot::{Move, Pose, RobotError, RobotLink};
