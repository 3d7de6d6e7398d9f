//! Crop to a fixed region of interest (thesis section 4.1.1).
//!
//! The lamp rides on the robot arm, so it darkens the same side of every
//! frame; a constant crop removes it before any histogram is taken.

use beadtrack_core::{FrameError, Roi};

use crate::config::{CropConfig, CropUnit};

/// The pixel region a crop configuration selects in a `width`×`height` frame.
///
/// Fractions are truncated to whole pixels (`int(0.2 * w)`, as the OpenCV
/// reference does). Pixel bounds past the frame are an error, not clamped.
///
/// ```
/// use beadtrack_vision::{config::CropConfig, crop::crop_roi};
/// let c = CropConfig { x0: 0.2, x1: 0.97, y0: 0.03, y1: 0.97, ..Default::default() };
/// let roi = crop_roi(&c, 320, 256).unwrap();
/// assert_eq!((roi.x, roi.y, roi.width, roi.height), (64, 7, 246, 241));
/// ```
pub fn crop_roi(cfg: &CropConfig, width: usize, height: usize) -> Result<Roi, FrameError> {
    let (x0, x1, y0, y1) = match cfg.unit {
        CropUnit::Fraction => (
            (cfg.x0 * width as f64) as usize,
            (cfg.x1 * width as f64) as usize,
            (cfg.y0 * height as f64) as usize,
            (cfg.y1 * height as f64) as usize,
        ),
        CropUnit::Px => (cfg.x0 as usize, cfg.x1 as usize, cfg.y0 as usize, cfg.y1 as usize),
    };
    let roi = Roi { x: x0, y: y0, width: x1.saturating_sub(x0), height: y1.saturating_sub(y0) };
    if roi.fits_in(width, height) {
        Ok(roi)
    } else {
        Err(FrameError::RoiOutside { roi, frame_width: width, frame_height: height })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_frame_by_default() {
        assert_eq!(crop_roi(&CropConfig::default(), 7, 5).unwrap(), Roi::full(7, 5));
    }

    #[test]
    fn pixel_crop_outside_the_frame_is_an_error() {
        let c = CropConfig { unit: CropUnit::Px, x0: 10.0, x1: 400.0, y0: 0.0, y1: 10.0 };
        let err = crop_roi(&c, 320, 256).unwrap_err();
        assert!(err.to_string().contains("does not fit"), "{err}");
    }

    #[test]
    fn a_crop_too_thin_for_a_tiny_frame_is_an_error() {
        let c = CropConfig { x0: 0.2, x1: 0.3, ..Default::default() };
        assert!(crop_roi(&c, 3, 3).is_err());
    }
}
