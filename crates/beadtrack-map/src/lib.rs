//! The NDT bead map (issue #12). The thesis tracks "to collect continuous
//! weld images for NDT inspection" (chapter 1); this crate turns a run's
//! frames and poses into that record: [`mosaic`] places every frame by its
//! recorded pose and the calibration (section 3.2's pixel ↔ mm) into one
//! plate image in workobject mm, feathering the overlaps; [`geometry`]
//! measures the bead on it along its length: centreline, width, deviation
//! from a fitted line, start and end; [`anomaly`] screens it for gaps,
//! width out of band and contrast drops.

pub mod anomaly;
pub mod geometry;
pub mod mosaic;
mod register;

pub use anomaly::{Bands, Flag, FlagKind, ScreenConfig};
pub use geometry::{BeadGeometry, GeometryConfig, Station};
pub use mosaic::{MapError, Mosaic, MosaicConfig, PlacedFrame, Placement};
