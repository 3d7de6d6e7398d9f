//! Errors of the vision crate.

use beadtrack_core::FrameError;

/// A configuration that cannot run. Reported once, when a [`crate::Detector`] is built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A parameter outside its valid range.
    #[error("config: {field} = {value} is invalid: {expected}")]
    Invalid {
        /// Dotted path of the field, as in the TOML file.
        field: &'static str,
        /// The value given, as text.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// The TOML text could not be parsed.
    #[error("config: {0}")]
    Parse(String),
}

/// A frame the pipeline cannot process. A frame without a bead is not an
/// error: it gives `found: false`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DetectError {
    /// The frame has no pixels.
    #[error("frame is empty ({width}x{height})")]
    EmptyFrame {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
    /// The configured region of interest does not fit the frame.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// A float frame holds NaN or infinite samples.
    #[error("frame holds {count} non-finite samples (NaN or infinity), first at x={x} y={y}")]
    NonFinite {
        /// How many.
        count: usize,
        /// Column of the first one.
        x: usize,
        /// Row of the first one.
        y: usize,
    },
}
