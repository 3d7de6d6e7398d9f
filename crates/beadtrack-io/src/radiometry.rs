//! Counts to temperature (issue #6, optional, off by default: the tracker
//! works on counts). FLIR cameras describe their calibration by the Planck
//! constants R, B, F and O: a black body at T kelvin gives
//! `S = R / (exp(B / T) − F) + O` counts. An object of emissivity ε seen
//! with reflected surroundings at T_refl gives `ε·S(T) + (1 − ε)·S(T_refl)`,
//! so `T = B / ln(R / (S_obj − O) + F)` with `S_obj = (S − (1 − ε)·S(T_refl)) / ε`.

use beadtrack_core::{AnyFrame, Frame};
use serde::{Deserialize, Serialize};

/// A camera's radiometric calibration (from its file or its certificate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Radiometry {
    /// Planck R (counts).
    pub r: f64,
    /// Planck B (kelvin).
    pub b: f64,
    /// Planck F.
    pub f: f64,
    /// Planck O (counts).
    pub o: f64,
    /// Emissivity of the plate, 0 < ε ≤ 1.
    #[serde(default = "one")]
    pub emissivity: f64,
    /// Temperature of the reflected surroundings (°C).
    #[serde(default = "room")]
    pub reflected_c: f64,
}

fn one() -> f64 {
    1.0
}
fn room() -> f64 {
    20.0
}

const KELVIN: f64 = 273.15;

impl Radiometry {
    /// Checks the constants; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        for (k, v) in [("r", self.r), ("b", self.b)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("radiometry.{k} must be a positive number, got {v}"));
            }
        }
        for (k, v) in [("f", self.f), ("o", self.o), ("reflected_c", self.reflected_c)] {
            if !v.is_finite() {
                return Err(format!("radiometry.{k} must be a finite number, got {v}"));
            }
        }
        if !(self.emissivity > 0.0 && self.emissivity <= 1.0) {
            return Err(format!("radiometry.emissivity must be in (0, 1], got {}", self.emissivity));
        }
        if self.reflected_c + KELVIN <= 0.0 {
            return Err(format!("radiometry.reflected_c must be above absolute zero, got {}", self.reflected_c));
        }
        Ok(())
    }

    /// Counts of a black body at `t_c` °C.
    pub fn counts_of_black_body(&self, t_c: f64) -> f64 {
        self.r / ((self.b / (t_c + KELVIN)).exp() - self.f) + self.o
    }

    /// Counts the camera gives for an object at `t_c` °C.
    pub fn counts(&self, t_c: f64) -> f64 {
        let e = self.emissivity;
        e * self.counts_of_black_body(t_c) + (1.0 - e) * self.counts_of_black_body(self.reflected_c)
    }

    /// The object's temperature (°C) for `counts`; NaN where the counts are
    /// outside the calibration (at or below the offset O).
    pub fn celsius(&self, counts: f64) -> f64 {
        let e = self.emissivity;
        let s = (counts - (1.0 - e) * self.counts_of_black_body(self.reflected_c)) / e;
        let x = self.r / (s - self.o) + self.f;
        if s - self.o > 0.0 && x > 1.0 { self.b / x.ln() - KELVIN } else { f64::NAN }
    }

    /// A frame of counts as °C (f32). Float frames are taken as counts too.
    pub fn apply(&self, frame: &AnyFrame) -> Frame<f32> {
        let t = |v: f64| self.celsius(v) as f32;
        let px: Vec<f32> = match frame {
            AnyFrame::U8(f) => f.as_slice().iter().map(|&v| t(f64::from(v))).collect(),
            AnyFrame::U16(f) => f.as_slice().iter().map(|&v| t(f64::from(v))).collect(),
            AnyFrame::F32(f) => f.as_slice().iter().map(|&v| t(f64::from(v))).collect(),
            AnyFrame::F64(f) => f.as_slice().iter().map(|&v| t(v)).collect(),
        };
        Frame::from_vec(frame.width(), frame.height(), px).unwrap_or_else(|_| Frame::filled(1, 1, f32::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAM: Radiometry =
        Radiometry { r: 16_556.0, b: 1428.0, f: 1.0, o: -342.0, emissivity: 1.0, reflected_c: 20.0 };

    #[test]
    fn a_black_body_round_trips_and_matches_the_planck_formula() {
        // By hand: T = 1428 / ln(16556 / (5000 + 342) + 1) - 273.15.
        let want = 1428.0 / (16_556.0f64 / 5342.0 + 1.0).ln() - 273.15;
        assert!((CAM.celsius(5000.0) - want).abs() < 1e-12);
        for t in [-20.0, 0.0, 25.0, 300.0, 1200.0] {
            assert!((CAM.celsius(CAM.counts(t)) - t).abs() < 1e-9, "{t}");
        }
    }

    #[test]
    fn emissivity_and_reflections_are_accounted_for() {
        let steel = Radiometry { emissivity: 0.3, reflected_c: 25.0, ..CAM };
        // A dull surface gives fewer counts than a black body at the same temperature...
        assert!(steel.counts(400.0) < CAM.counts(400.0));
        // ... and reading them with its emissivity gives the temperature back.
        assert!((steel.celsius(steel.counts(400.0)) - 400.0).abs() < 1e-9);
        // Reading them as a black body would say it is much colder.
        assert!(CAM.celsius(steel.counts(400.0)) < 300.0);
    }

    #[test]
    fn counts_outside_the_calibration_and_bad_constants() {
        assert!(CAM.celsius(-342.0).is_nan() && CAM.celsius(-1e6).is_nan());
        assert!(Radiometry { emissivity: 0.0, ..CAM }.validate().unwrap_err().contains("emissivity"));
        assert!(Radiometry { b: f64::NAN, ..CAM }.validate().unwrap_err().contains("radiometry.b"));
        assert!(CAM.validate().is_ok());
        let f = CAM.apply(&AnyFrame::U16(Frame::from_vec(2, 1, vec![5000, 0]).unwrap()));
        assert!((f64::from(f.as_slice()[0]) - CAM.celsius(5000.0)).abs() < 1e-3);
    }
}
