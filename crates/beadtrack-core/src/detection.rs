//! The per-frame result of bead detection (thesis chapter 4).

use serde::{Deserialize, Serialize};

use crate::{OrientedRect, Point2, Roi};

/// Which of the thesis's two pipelines produced a detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DetectionMode {
    /// Section 4.1: binarise, morphology, Canny, Hough lines, axis-aligned rectangle.
    Straight,
    /// Section 4.2: Otsu-Canny, convex hull, minimum-area rectangle.
    #[default]
    General,
}

impl std::fmt::Display for DetectionMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DetectionMode::Straight => "straight",
            DetectionMode::General => "general",
        })
    }
}

/// Why a frame holds no bead. A frame with no bead is a normal result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
#[non_exhaustive]
pub enum NoBeadReason {
    /// Every pixel of the region has the same value.
    ConstantFrame,
    /// Otsu's separability η is below the configured minimum.
    LowSeparability {
        /// η measured.
        separability: f64,
        /// The minimum configured.
        min_separability: f64,
    },
    /// Fewer edge pixels than the configured minimum.
    TooFewEdges {
        /// Edge pixels found.
        edge_pixels: usize,
        /// The minimum configured.
        min_edge_pixels: usize,
    },
    /// The straight-line mode found no Hough line segment.
    NoLines,
    /// The fitted rectangle has no length: the edge points are one point.
    /// (Points on one line give a rectangle of zero width, which is found.)
    DegenerateShape,
    /// Only the crop, stretch and median filter ran: the tracker reads the
    /// bead from the median image itself (the beadtrack tracker while it
    /// follows the bead), so Otsu, Canny and the geometry were not computed.
    NotComputed,
}

impl std::fmt::Display for NoBeadReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NoBeadReason::ConstantFrame => write!(f, "constant frame (every pixel the same)"),
            NoBeadReason::LowSeparability { separability, min_separability } => {
                write!(f, "low contrast (Otsu separability {separability:.3} < {min_separability:.3})")
            }
            NoBeadReason::TooFewEdges { edge_pixels, min_edge_pixels } => {
                write!(f, "too few edges ({edge_pixels} edge pixels < {min_edge_pixels})")
            }
            NoBeadReason::NoLines => write!(f, "no Hough line"),
            NoBeadReason::DegenerateShape => write!(f, "degenerate shape (the edge points are one point)"),
            NoBeadReason::NotComputed => write!(f, "not computed (the tracker reads the median image)"),
        }
    }
}

/// Everything the vision pipeline reports for one frame.
///
/// All pixel coordinates are in the cropped region (the `--stages` images);
/// add `roi.x`, `roi.y` for frame coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeadDetection {
    /// Which pipeline ran.
    pub mode: DetectionMode,
    /// Whether a bead was found.
    pub found: bool,
    /// Why not, when `found` is false.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_bead: Option<NoBeadReason>,
    /// The region the pipeline worked on, in frame pixels.
    pub roi: Roi,
    /// Stretch limits applied, in the frame's own sample units.
    pub stretch_low: f64,
    /// Upper stretch limit, in the frame's own sample units.
    pub stretch_high: f64,
    /// Otsu's threshold on the 8-bit median image: pixels `> otsu_level` are bead.
    pub otsu_level: u8,
    /// Otsu's separability η = σ²_between / σ²_total, 0..1 (section 4.1.3).
    pub separability: f64,
    /// Canny thresholds used (low, high), in gradient-magnitude units.
    pub canny_low: f64,
    /// High Canny threshold.
    pub canny_high: f64,
    /// Number of edge pixels.
    pub edge_pixels: usize,
    /// Convex hull of the edge pixels, counter-clockwise on screen.
    pub hull: Vec<Point2>,
    /// The fitted rectangle, vertices in the order of section 4.2.2.
    pub rect: Option<OrientedRect>,
    /// Orientation of the bead's major axis in degrees, regionprops convention:
    /// counter-clockwise from the +x axis as seen on screen, in (-90, 90].
    pub orientation_deg: f64,
    /// Centre of the rectangle.
    pub center: Option<Point2>,
    /// Long side of the rectangle, in pixels.
    pub length_px: f64,
    /// Short side of the rectangle, in pixels.
    pub width_px: f64,
    /// Hough segments found (straight mode only), as endpoint pairs.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lines: Vec<[Point2; 2]>,
}

impl BeadDetection {
    /// A "no bead" result carrying what was measured so far.
    pub fn not_found(mode: DetectionMode, roi: Roi, reason: NoBeadReason) -> Self {
        BeadDetection {
            mode,
            found: false,
            no_bead: Some(reason),
            roi,
            stretch_low: 0.0,
            stretch_high: 0.0,
            otsu_level: 0,
            separability: 0.0,
            canny_low: 0.0,
            canny_high: 0.0,
            edge_pixels: 0,
            hull: Vec::new(),
            rect: None,
            orientation_deg: 0.0,
            center: None,
            length_px: 0.0,
            width_px: 0.0,
            lines: Vec::new(),
        }
    }

    /// A point of the cropped region in frame pixel coordinates.
    pub fn to_frame_coords(&self, p: Point2) -> Point2 {
        Point2::new(p.x + self.roi.x as f64, p.y + self.roi.y as f64)
    }
}
