//! The weld bead detection pipeline of the thesis, chapter 4.
//!
//! Every stage is a public function over caller-owned buffers, so the frame
//! loop does not allocate once warm:
//!
//! | stage | module | thesis |
//! |---|---|---|
//! | crop to a region of interest | [`crop`] | 4.1.1 |
//! | contrast stretch (`stretchlim` + `imadjust`) | [`stretch`] | 4.1.2 |
//! | median filter | [`median`] | 4.1.3 |
//! | Otsu threshold and separability η | [`otsu`] | 4.1.3 |
//! | dilate, erode, open, close, hole filling | [`morphology`] | 4.1.4 |
//! | Canny with Otsu or percentile hysteresis | [`canny`] | 4.1.5, 4.2.1 |
//! | Hough lines, peaks, segments, axis-aligned rectangle | [`hough`] | 4.1.6, 4.1.7 |
//! | convex hull | [`hull`] | 4.2.2 |
//! | second-moment orientation | [`moments`] | 4.2.2 |
//! | minimum-area rectangle, vertex order | [`rect`] | 4.2.2 |
//! | bead centreline (beyond the thesis) | [`centerline`] | issue #5 |
//! | ridge or step across the bead (beyond the thesis) | [`profile`] | issue #5 |
//!
//! [`Detector`] chains them in the `straight` (4.1) or `general` (4.2) mode,
//! configured by a [`DetectConfig`].
//!
//! ```
//! use beadtrack_core::Frame;
//! use beadtrack_vision::{DetectConfig, Detector};
//!
//! // A dark 64x48 frame with a bright diagonal band.
//! let mut px = vec![1000u16; 64 * 48];
//! for y in 0..48 {
//!     for x in 0..64 {
//!         let d = (x as f64 - 10.0 - 0.8 * y as f64).abs();
//!         if d < 5.0 { px[y * 64 + x] = 3000; }
//!     }
//! }
//! let frame = Frame::from_vec(64, 48, px).unwrap();
//! let mut detector = Detector::new(DetectConfig::default()).unwrap();
//! let det = detector.detect_u16(&frame).unwrap();
//! assert!(det.found);
//! assert!(det.length_px > 40.0);
//! ```

pub mod canny;
pub mod centerline;
pub mod config;
pub mod crop;
mod error;
pub mod hough;
pub mod hull;
pub mod median;
pub mod moments;
pub mod morphology;
pub mod otsu;
mod pipeline;
pub mod profile;
pub mod rect;
pub mod ridge;
pub mod stretch;

pub use config::DetectConfig;
pub use error::{ConfigError, DetectError};
pub use pipeline::{Detector, StageImages};
