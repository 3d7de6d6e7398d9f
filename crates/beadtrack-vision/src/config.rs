//! `DetectConfig`: every parameter of every stage, as TOML.
//!
//! Unknown keys are rejected, so a misspelt parameter is an error rather than
//! a silently ignored default. [`DetectConfig::validate`] checks ranges once;
//! the per-frame path then trusts the configuration.

use beadtrack_core::DetectionMode;
use serde::{Deserialize, Serialize};

use crate::ConfigError;
use crate::canny::{GradientNorm, NmsTies};
use crate::median::MedianBorder;
use crate::morphology::{AnchorConvention, MorphOp};

/// All parameters of bead detection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DetectConfig {
    /// `general` (section 4.2, default) or `straight` (section 4.1).
    pub mode: DetectionMode,
    /// Region of interest (section 4.1.1).
    pub crop: CropConfig,
    /// Contrast stretch (section 4.1.2).
    pub stretch: StretchConfig,
    /// Median filter (section 4.1.3).
    pub median: MedianConfig,
    /// Otsu threshold (section 4.1.3).
    pub otsu: OtsuConfig,
    /// Binary morphology (section 4.1.4).
    pub morphology: MorphologyConfig,
    /// Canny edge detector (sections 4.1.5, 4.2.1).
    pub canny: CannyConfig,
    /// Hough lines (section 4.1.6; straight mode).
    pub hough: HoughConfig,
}

impl Default for DetectConfig {
    fn default() -> Self {
        DetectConfig {
            mode: DetectionMode::General,
            crop: CropConfig::default(),
            stretch: StretchConfig::default(),
            median: MedianConfig::default(),
            otsu: OtsuConfig::default(),
            morphology: MorphologyConfig::default(),
            canny: CannyConfig::default(),
            hough: HoughConfig::default(),
        }
    }
}

/// How the crop bounds are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum CropUnit {
    /// Bounds are fractions of the frame size, 0..1 (truncated to whole pixels).
    Fraction,
    /// Bounds are pixel indices (end exclusive).
    Px,
}

/// The region kept for processing: columns `x0..x1`, rows `y0..y1`.
/// The thesis cut away the side where the lamp sits (section 4.1.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CropConfig {
    /// `fraction` (default) or `px`.
    pub unit: CropUnit,
    /// First column kept.
    pub x0: f64,
    /// One past the last column kept.
    pub x1: f64,
    /// First row kept.
    pub y0: f64,
    /// One past the last row kept.
    pub y1: f64,
}

impl Default for CropConfig {
    fn default() -> Self {
        CropConfig { unit: CropUnit::Fraction, x0: 0.0, x1: 1.0, y0: 0.0, y1: 1.0 }
    }
}

/// MATLAB `stretchlim` + `imadjust` to the 8-bit working image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StretchConfig {
    /// Saturate this fraction of pixels at the dark end (stretchlim tol low).
    pub low_fraction: f64,
    /// Saturate above this cumulative fraction (stretchlim tol high).
    pub high_fraction: f64,
    /// Output range low end, 0..1 of the 8-bit range.
    pub out_low: f64,
    /// Output range high end, 0..1 of the 8-bit range.
    pub out_high: f64,
    /// imadjust gamma: 1 linear, < 1 favours bright, > 1 favours dark values.
    pub gamma: f64,
    /// `matlab` (default), `direct` or `opencv`: how values are rounded to 8 bits.
    pub rounding: crate::stretch::StretchRounding,
}

impl Default for StretchConfig {
    fn default() -> Self {
        StretchConfig {
            low_fraction: 0.01,
            high_fraction: 0.99,
            out_low: 0.0,
            out_high: 1.0,
            gamma: 1.0,
            rounding: crate::stretch::StretchRounding::Matlab,
        }
    }
}

/// Median filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MedianConfig {
    /// Window side in pixels, odd; 1 disables the filter.
    pub size: usize,
    /// Border handling: `replicate` (default, as OpenCV) or `zero` (MATLAB medfilt2).
    pub border: MedianBorder,
}

impl Default for MedianConfig {
    fn default() -> Self {
        MedianConfig { size: 3, border: MedianBorder::Replicate }
    }
}

/// Otsu's threshold and the no-bead rule on its separability.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OtsuConfig {
    /// Below this separability η the frame holds no bead. The thesis's good
    /// frame had η = 0.67; Gaussian noise alone gives about 0.64 after stretching.
    pub min_separability: f64,
    /// Background flattening for the bead mask (not in the thesis): when > 0,
    /// the mask is Otsu's binarisation of the median image minus its local
    /// mean over a (2r+1)² box, so that a darker zone (a shadow) keeps its
    /// bead. 0 (default) is the thesis's global threshold.
    pub flatten_radius_px: usize,
}

impl Default for OtsuConfig {
    fn default() -> Self {
        OtsuConfig { min_separability: 0.3, flatten_radius_px: 0 }
    }
}

/// One morphology step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MorphStep {
    /// `dilate`, `erode`, `open` or `close`.
    pub op: MorphOp,
    /// Structuring element width (columns).
    pub width: usize,
    /// Structuring element height (rows).
    pub height: usize,
}

/// Binary morphology on the Otsu mask (section 4.1.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MorphologyConfig {
    /// Steps applied in order. The default is the thesis's alternative to
    /// dilate + fill + erode: a closing, then an opening, 5×5.
    pub steps: Vec<MorphStep>,
    /// Fill holes (MATLAB `imfill(BW, 'holes')`) after the steps.
    pub fill_holes: bool,
    /// Where an even-sized element is anchored: `matlab` (default) or `opencv`.
    pub anchor: AnchorConvention,
}

impl Default for MorphologyConfig {
    fn default() -> Self {
        MorphologyConfig {
            steps: vec![
                MorphStep { op: MorphOp::Close, width: 5, height: 5 },
                MorphStep { op: MorphOp::Open, width: 5, height: 5 },
            ],
            fill_holes: false,
            anchor: AnchorConvention::Matlab,
        }
    }
}

/// Which image Canny runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum CannySource {
    /// `median` in general mode, `morph` in straight mode.
    Auto,
    /// The median-filtered grey image (section 4.2.1).
    Median,
    /// The cleaned binary mask (section 4.1.5).
    Morph,
}

/// How the high hysteresis threshold is chosen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "rule", rename_all = "lowercase", deny_unknown_fields)]
pub enum CannyHigh {
    /// The thesis's choice (section 4.2.1): the Otsu level times `scale`.
    Otsu {
        /// Multiplier on the Otsu level.
        scale: f64,
        /// What the level is a fraction of: `max_gradient` (default, MATLAB's
        /// `edge(I, 'canny', graythresh(I))`: level/255 of the largest gradient
        /// magnitude) or `gray_levels` (the OpenCV idiom `Canny(I, 0.4 t, t)`:
        /// the level 0..255 compared with the Sobel magnitude directly).
        #[serde(default)]
        of: OtsuScale,
    },
    /// MATLAB's default: the magnitude below which `not_edge_fraction` of the
    /// pixels fall (64-bin histogram of the magnitude normalised by its maximum).
    Percentile {
        /// Fraction of pixels that are not edges (MATLAB: 0.7).
        not_edge_fraction: f64,
    },
    /// A fixed gradient magnitude.
    Fixed {
        /// The threshold.
        value: f64,
    },
}

/// The unit of the Otsu-based high threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OtsuScale {
    /// Fraction level/255 of the largest gradient magnitude in the frame.
    #[default]
    MaxGradient,
    /// The level itself, in Sobel magnitude units.
    GrayLevels,
}

/// Canny edge detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CannyConfig {
    /// `auto`, `median` or `morph`.
    pub source: CannySource,
    /// High threshold rule.
    pub high: CannyHigh,
    /// Low threshold as a fraction of the high one (thesis: 0.4).
    pub low_ratio: f64,
    /// `l1` (|gx| + |gy|, OpenCV's default) or `l2`.
    pub gradient: GradientNorm,
    /// Non-maximum suppression tie rule: `opencv` or `symmetric` (mirror-exact).
    pub nms_ties: NmsTies,
    /// Fewer edge pixels than this means no bead.
    pub min_edge_pixels: usize,
}

impl Default for CannyConfig {
    fn default() -> Self {
        CannyConfig {
            source: CannySource::Auto,
            high: CannyHigh::Otsu { scale: 1.0, of: OtsuScale::MaxGradient },
            low_ratio: 0.4,
            gradient: GradientNorm::L1,
            nms_ties: NmsTies::OpenCv,
            min_edge_pixels: 20,
        }
    }
}

/// MATLAB `hough` / `houghpeaks` / `houghlines` (straight mode).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct HoughConfig {
    /// θ step in degrees; θ runs over [-90, 90).
    pub theta_resolution_deg: f64,
    /// ρ step in pixels.
    pub rho_resolution_px: f64,
    /// Most peaks kept.
    pub num_peaks: usize,
    /// Peaks below this fraction of the accumulator maximum are ignored.
    pub threshold_fraction: f64,
    /// Suppression neighbourhood [rows of ρ, columns of θ], odd; empty = MATLAB's default size(H)/50.
    pub nhood: Vec<usize>,
    /// Gaps up to this length (pixels) are bridged within a segment.
    pub fill_gap_px: f64,
    /// Shorter segments are dropped.
    pub min_length_px: f64,
}

impl Default for HoughConfig {
    fn default() -> Self {
        HoughConfig {
            theta_resolution_deg: 1.0,
            rho_resolution_px: 1.0,
            num_peaks: 10,
            threshold_fraction: 0.5,
            nhood: Vec::new(),
            fill_gap_px: 20.0,
            min_length_px: 40.0,
        }
    }
}

fn invalid(field: &'static str, value: impl ToString, expected: &'static str) -> ConfigError {
    ConfigError::Invalid { field, value: value.to_string(), expected }
}

fn check(ok: bool, field: &'static str, value: impl ToString, expected: &'static str) -> Result<(), ConfigError> {
    if ok { Ok(()) } else { Err(invalid(field, value, expected)) }
}

impl DetectConfig {
    /// Parses TOML text and validates it.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: DetectConfig = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as commented-free TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }

    /// The image Canny runs on, with `auto` resolved for the mode.
    pub fn canny_source(&self) -> CannySource {
        match (self.canny.source, self.mode) {
            (CannySource::Auto, DetectionMode::General) => CannySource::Median,
            (CannySource::Auto, DetectionMode::Straight) => CannySource::Morph,
            (s, _) => s,
        }
    }

    /// Checks every range once.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.crop;
        for (f, v) in [("crop.x0", c.x0), ("crop.x1", c.x1), ("crop.y0", c.y0), ("crop.y1", c.y1)] {
            check(v.is_finite() && v >= 0.0, f, v, "a finite number >= 0")?;
            if c.unit == CropUnit::Fraction {
                check(v <= 1.0, f, v, "a fraction of the frame, 0..1")?;
            }
        }
        check(c.x1 > c.x0, "crop.x1", c.x1, "greater than crop.x0")?;
        check(c.y1 > c.y0, "crop.y1", c.y1, "greater than crop.y0")?;
        let s = &self.stretch;
        check((0.0..1.0).contains(&s.low_fraction), "stretch.low_fraction", s.low_fraction, "0 <= low < 1")?;
        check(
            s.high_fraction > s.low_fraction && s.high_fraction <= 1.0,
            "stretch.high_fraction",
            s.high_fraction,
            "low_fraction < high <= 1",
        )?;
        check((0.0..=1.0).contains(&s.out_low), "stretch.out_low", s.out_low, "0..1")?;
        check((0.0..=1.0).contains(&s.out_high), "stretch.out_high", s.out_high, "0..1")?;
        check(s.gamma.is_finite() && s.gamma > 0.0, "stretch.gamma", s.gamma, "a number > 0")?;
        check(
            s.rounding != crate::stretch::StretchRounding::OpenCv
                || (s.gamma == 1.0 && s.out_low == 0.0 && s.out_high == 1.0),
            "stretch.rounding",
            "opencv",
            "opencv rounding is linear: it needs gamma = 1, out_low = 0, out_high = 1",
        )?;
        check(
            self.median.size % 2 == 1 && self.median.size <= 31,
            "median.size",
            self.median.size,
            "an odd window side from 1 to 31",
        )?;
        check(
            (0.0..=1.0).contains(&self.otsu.min_separability),
            "otsu.min_separability",
            self.otsu.min_separability,
            "0..1",
        )?;
        for st in &self.morphology.steps {
            check(st.width >= 1 && st.width <= 255, "morphology.steps.width", st.width, "1..255")?;
            check(st.height >= 1 && st.height <= 255, "morphology.steps.height", st.height, "1..255")?;
        }
        let k = &self.canny;
        match &k.high {
            CannyHigh::Otsu { scale, .. } => {
                check(scale.is_finite() && *scale > 0.0, "canny.high.scale", scale, "a number > 0")?
            }
            CannyHigh::Percentile { not_edge_fraction: f } => {
                check(*f > 0.0 && *f < 1.0, "canny.high.not_edge_fraction", f, "0 < fraction < 1")?
            }
            CannyHigh::Fixed { value } => {
                check(value.is_finite() && *value >= 0.0, "canny.high.value", value, "a number >= 0")?
            }
        }
        check((0.0..=1.0).contains(&k.low_ratio), "canny.low_ratio", k.low_ratio, "0..1")?;
        let h = &self.hough;
        check(
            h.theta_resolution_deg >= 0.1 && h.theta_resolution_deg <= 90.0,
            "hough.theta_resolution_deg",
            h.theta_resolution_deg,
            "0.1 <= step <= 90 (finer asks for an accumulator beyond memory)",
        )?;
        check(
            h.rho_resolution_px >= 0.25 && h.rho_resolution_px <= 1000.0,
            "hough.rho_resolution_px",
            h.rho_resolution_px,
            "0.25 <= step <= 1000 px",
        )?;
        check(h.num_peaks >= 1, "hough.num_peaks", h.num_peaks, ">= 1")?;
        check((0.0..=1.0).contains(&h.threshold_fraction), "hough.threshold_fraction", h.threshold_fraction, "0..1")?;
        check(
            h.nhood.is_empty() || (h.nhood.len() == 2 && h.nhood.iter().all(|n| n % 2 == 1 && *n <= 1001)),
            "hough.nhood",
            format!("{:?}", h.nhood),
            "[] or two odd numbers [rho, theta], at most 1001",
        )?;
        check(h.fill_gap_px.is_finite() && h.fill_gap_px >= 0.0, "hough.fill_gap_px", h.fill_gap_px, ">= 0")?;
        check(h.min_length_px.is_finite() && h.min_length_px >= 0.0, "hough.min_length_px", h.min_length_px, ">= 0")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_through_toml() {
        let cfg = DetectConfig::default();
        let text = cfg.to_toml();
        assert_eq!(DetectConfig::from_toml(&text).unwrap(), cfg);
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let err = DetectConfig::from_toml("[median]\nsize = 3\nsise = 5\n").unwrap_err();
        assert!(err.to_string().contains("sise"), "{err}");
    }

    #[test]
    fn partial_files_take_defaults() {
        let cfg = DetectConfig::from_toml("mode = \"straight\"\n[canny]\nlow_ratio = 0.5\n").unwrap();
        assert_eq!(cfg.mode, DetectionMode::Straight);
        assert_eq!(cfg.canny.low_ratio, 0.5);
        assert_eq!(cfg.median.size, 3);
        assert_eq!(cfg.canny_source(), CannySource::Morph);
    }

    #[test]
    fn bad_ranges_name_the_field() {
        for (text, field) in [
            ("[median]\nsize = 4\n", "median.size"),
            ("[stretch]\ngamma = 0.0\n", "stretch.gamma"),
            ("[crop]\nx0 = 0.5\nx1 = 0.2\n", "crop.x1"),
            ("[crop]\nx1 = 2.0\n", "crop.x1"),
            ("[canny.high]\nrule = \"percentile\"\nnot_edge_fraction = 1.5\n", "canny.high.not_edge_fraction"),
            ("[hough]\nnhood = [4, 5]\n", "hough.nhood"),
            // Sizes that would ask for memory or time without bound.
            ("[hough]\nnhood = [1000001, 5]\n", "hough.nhood"),
            ("[hough]\ntheta_resolution_deg = 1e-9\n", "hough.theta_resolution_deg"),
            ("[hough]\nrho_resolution_px = 1e-300\n", "hough.rho_resolution_px"),
            ("[hough]\nrho_resolution_px = inf\n", "hough.rho_resolution_px"),
        ] {
            let err = DetectConfig::from_toml(text).unwrap_err();
            assert!(err.to_string().contains(field), "{text:?} -> {err}");
        }
    }

    #[test]
    fn nan_in_toml_is_rejected() {
        assert!(DetectConfig::from_toml("[stretch]\ngamma = nan\n").is_err());
        assert!(DetectConfig::from_toml("[crop]\nx0 = nan\n").is_err());
    }
}
