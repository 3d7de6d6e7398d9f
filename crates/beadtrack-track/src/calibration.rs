//! Camera calibration: the pixel ↔ mm scale, the rotation and axis flips
//! between image axes and the robot's workobject, and the camera centre's
//! offset from the tool centre point (thesis sections 1.2 and 3.2).

use serde::{Deserialize, Serialize};

/// How image offsets become workobject moves.
///
/// A pixel offset `(du, dv)` from the image centre becomes the workobject
/// offset `mm_per_px · R(θ) · A · (du, dv)`, where `A` (`axes`) holds the
/// rotation and flips between image axes and the workobject at tool angle 0,
/// and `R(θ)` the tool's current rotation about the optical axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Size of one pixel on the plate (mm).
    pub mm_per_px: f64,
    /// Row-major 2×2 map from image axes to workobject axes, orthonormal
    /// (a rotation, possibly with a flip): `[[1, 0], [0, 1]]` when image
    /// columns run along +x and rows along +y.
    #[serde(default = "identity")]
    pub axes: [[f64; 2]; 2],
    /// Where the image centre is relative to the robot's tool point (TCP),
    /// mm: `[x, y]` in the workobject axes when the camera's angle is 0 (x
    /// along image columns, y along rows), turning with the tool. The robot
    /// links report the camera pose as the tool pose plus this, and send the
    /// tool move that carries the camera where the tracker says; a turn
    /// swings the tool round the image centre. 0, 0 when the tool frame's
    /// TCP is the image centre.
    #[serde(default)]
    pub camera_offset_mm: [f64; 2],
}

fn identity() -> [[f64; 2]; 2] {
    [[1.0, 0.0], [0.0, 1.0]]
}

/// A calibration that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// Zero, negative or non-finite scale.
    #[error("mm_per_px must be a positive number, got {0}")]
    Scale(f64),
    /// The axes matrix is singular or not a rotation/flip.
    #[error("axes {0:?} is not a rotation or flip (determinant {1:.3}, must be ±1 with orthogonal rows)")]
    Axes([[f64; 2]; 2], f64),
    /// Not enough or degenerate measurements.
    #[error("calibration data: {0}")]
    Data(String),
    /// A TOML file that does not parse.
    #[error("calibration file: {0}")]
    Toml(String),
}

impl Calibration {
    /// Identity axes at a scale.
    pub fn with_scale(mm_per_px: f64) -> Calibration {
        Calibration { mm_per_px, axes: identity(), camera_offset_mm: [0.0, 0.0] }
    }

    /// Checks the calibration once, at start-up.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if !(self.mm_per_px.is_finite() && self.mm_per_px > 0.0) {
            return Err(CalibrationError::Scale(self.mm_per_px));
        }
        let [[a, b], [c, d]] = self.axes;
        let det = a * d - b * c;
        let ortho = (a * c + b * d).abs() < 1e-6
            && ((a * a + b * b) - 1.0).abs() < 1e-6
            && ((c * c + d * d) - 1.0).abs() < 1e-6;
        if !det.is_finite() || (det.abs() - 1.0).abs() > 1e-6 || !ortho {
            return Err(CalibrationError::Axes(self.axes, det));
        }
        if !self.camera_offset_mm.iter().all(|v| v.is_finite()) {
            return Err(CalibrationError::Data("camera_offset_mm must be finite".into()));
        }
        Ok(())
    }

    /// Parses and validates a TOML calibration.
    pub fn from_toml(text: &str) -> Result<Calibration, CalibrationError> {
        let c: Calibration = toml::from_str(text).map_err(|e| CalibrationError::Toml(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// The calibration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Workobject offset (mm) of an image offset (px) with the tool at `theta_deg`.
    pub fn image_to_workobject(&self, du_px: f64, dv_px: f64, theta_deg: f64) -> [f64; 2] {
        let [[a, b], [c, d]] = self.axes;
        let (x, y) = (self.mm_per_px * (a * du_px + b * dv_px), self.mm_per_px * (c * du_px + d * dv_px));
        let (s, co) = theta_deg.to_radians().sin_cos();
        [co * x - s * y, s * x + co * y]
    }

    /// Image offset (px) of a workobject offset (mm), the inverse of
    /// [`Calibration::image_to_workobject`].
    pub fn workobject_to_image(&self, dx_mm: f64, dy_mm: f64, theta_deg: f64) -> [f64; 2] {
        let (s, co) = theta_deg.to_radians().sin_cos();
        let (x, y) = ((co * dx_mm + s * dy_mm) / self.mm_per_px, (-s * dx_mm + co * dy_mm) / self.mm_per_px);
        // A is orthonormal: its inverse is its transpose.
        let [[a, b], [c, d]] = self.axes;
        [a * x + c * y, b * x + d * y]
    }

    /// The tool (TCP) move that carries the image centre by `image_move`
    /// when the tool is at `theta_deg`: with the camera `camera_offset_mm`
    /// off the TCP, turning by `dθ` swings the image centre round the TCP,
    /// and the translation makes up for it. The simulator moves the image
    /// centre directly; the robot links convert every pose with the same
    /// offset ([`beadtrack_core::Pose::camera_to_tool`]).
    pub fn tcp_move(&self, image_move: beadtrack_core::Move, theta_deg: f64) -> beadtrack_core::Move {
        image_move.camera_to_tool(beadtrack_core::Pose::new(0.0, 0.0, theta_deg), self.camera_offset_mm)
    }

    /// The scale from lines of known length measured in the image (the
    /// thesis's paper-lines method): least squares over `(length_px, length_mm)`.
    pub fn scale_from_lines(lines: &[(f64, f64)]) -> Result<f64, CalibrationError> {
        if lines.iter().any(|(p, m)| !(p.is_finite() && m.is_finite() && *p > 0.0 && *m > 0.0)) {
            return Err(CalibrationError::Data("every line needs a positive length in px and in mm".into()));
        }
        let (pm, pp) = lines.iter().fold((0.0, 0.0), |(a, b), (p, m)| (a + p * m, b + p * p));
        if lines.is_empty() || pp <= 0.0 {
            return Err(CalibrationError::Data("no lines given".into()));
        }
        Ok(pm / pp)
    }

    /// Scale and axes from image points (px, relative to any origin) and the
    /// workobject points (mm) they show, by least squares: the best
    /// similarity transform (rotation or flip, scale, translation).
    pub fn from_points(image_px: &[[f64; 2]], workobject_mm: &[[f64; 2]]) -> Result<Calibration, CalibrationError> {
        let n = image_px.len();
        if n < 2 || n != workobject_mm.len() {
            return Err(CalibrationError::Data(format!(
                "need at least 2 matching point pairs, got {n} image and {} workobject points",
                workobject_mm.len()
            )));
        }
        let mean = |p: &[[f64; 2]]| {
            let s = p.iter().fold([0.0, 0.0], |a, q| [a[0] + q[0], a[1] + q[1]]);
            [s[0] / n as f64, s[1] / n as f64]
        };
        let (mi, mw) = (mean(image_px), mean(workobject_mm));
        // Procrustes in 2-D: try a pure rotation and a rotation with a flip; keep the better.
        let fit = |flip: bool| {
            let (mut sxx, mut sxy, mut norm_i) = (0.0, 0.0, 0.0);
            for (p, q) in image_px.iter().zip(workobject_mm) {
                let (u, v) = (p[0] - mi[0], if flip { -(p[1] - mi[1]) } else { p[1] - mi[1] });
                let (x, y) = (q[0] - mw[0], q[1] - mw[1]);
                sxx += u * x + v * y;
                sxy += u * y - v * x;
                norm_i += u * u + v * v;
            }
            let ang = sxy.atan2(sxx);
            let scale = (sxx * sxx + sxy * sxy).sqrt() / norm_i.max(1e-300);
            let (s, c) = ang.sin_cos();
            // `+ 0.0` turns -0.0 into 0.0 for a tidy file.
            let axes = if flip { [[c, s], [s, -c]] } else { [[c, -s], [s, c]] }.map(|r| r.map(|v| v + 0.0));
            let cal = Calibration { mm_per_px: scale, axes, camera_offset_mm: [0.0, 0.0] };
            let err: f64 = image_px
                .iter()
                .zip(workobject_mm)
                .map(|(p, q)| {
                    let w = cal.image_to_workobject(p[0] - mi[0], p[1] - mi[1], 0.0);
                    (w[0] + mw[0] - q[0]).powi(2) + (w[1] + mw[1] - q[1]).powi(2)
                })
                .sum();
            (cal, err, norm_i)
        };
        let (a, b) = (fit(false), fit(true));
        if a.2 <= 0.0 {
            return Err(CalibrationError::Data("all image points coincide".into()));
        }
        let best = if a.1 <= b.1 { a.0 } else { b.0 };
        best.validate()?;
        Ok(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_scale_and_singular_axes_are_rejected() {
        assert!(Calibration::with_scale(0.0).validate().is_err());
        assert!(Calibration::with_scale(f64::NAN).validate().is_err());
        let mut c = Calibration::with_scale(0.1);
        c.axes = [[1.0, 0.0], [1.0, 0.0]];
        assert!(matches!(c.validate(), Err(CalibrationError::Axes(..))));
        assert!(Calibration::from_toml("mm_per_px = 0.0").is_err());
        assert!(Calibration::from_toml("mm_per_px = 0.1\nfoo = 1").is_err());
        assert_eq!(Calibration::from_toml("mm_per_px = 0.1").unwrap(), Calibration::with_scale(0.1));
    }

    #[test]
    fn lines_give_the_least_squares_scale() {
        let s = Calibration::scale_from_lines(&[(100.0, 10.0), (200.0, 20.2), (50.0, 4.9)]).unwrap();
        assert!((s - 0.10073).abs() < 1e-4, "{s}");
        assert!(Calibration::scale_from_lines(&[]).is_err());
        assert!(Calibration::scale_from_lines(&[(0.0, 1.0)]).is_err());
    }

    #[test]
    fn points_recover_rotation_flip_and_scale() {
        for (ang, flip) in [(0.0f64, false), (30.0, false), (-120.0, true), (90.0, true)] {
            let (s, c) = ang.to_radians().sin_cos();
            let axes = if flip { [[c, s], [s, -c]] } else { [[c, -s], [s, c]] };
            let truth = Calibration { mm_per_px: 0.13, axes, camera_offset_mm: [0.0, 0.0] };
            let img = [[0.0, 0.0], [100.0, 0.0], [0.0, 80.0], [55.0, 31.0]];
            let wob: Vec<[f64; 2]> = img
                .iter()
                .map(|p| {
                    let w = truth.image_to_workobject(p[0], p[1], 0.0);
                    [w[0] + 40.0, w[1] - 7.0]
                })
                .collect();
            let got = Calibration::from_points(&img, &wob).unwrap();
            assert!((got.mm_per_px - 0.13).abs() < 1e-12, "{got:?}");
            for (g, t) in got.axes.iter().flatten().zip(axes.iter().flatten()) {
                assert!((g - t).abs() < 1e-9, "{ang} {flip}: {got:?}");
            }
        }
    }

    #[test]
    fn tcp_moves_make_up_for_the_camera_offset() {
        let mut c = Calibration::with_scale(0.1);
        c.camera_offset_mm = [0.0, 50.0];
        // No turn: the TCP moves like the image centre.
        let m = beadtrack_core::Move::new(3.0, -2.0, 0.0);
        assert_eq!(c.tcp_move(m, 10.0), m);
        // A 90° turn in place swings a centre 50 mm along +y to -x: the TCP makes up +50, -50.
        let t = c.tcp_move(beadtrack_core::Move::new(0.0, 0.0, 90.0), 0.0);
        assert!((t.dx_mm - 50.0).abs() < 1e-9 && (t.dy_mm - 50.0).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn image_and_workobject_maps_are_inverse() {
        let mut c = Calibration::with_scale(0.2);
        c.axes = [[0.0, 1.0], [1.0, 0.0]];
        let w = c.image_to_workobject(12.0, -5.0, 33.0);
        let i = c.workobject_to_image(w[0], w[1], 33.0);
        assert!((i[0] - 12.0).abs() < 1e-9 && (i[1] + 5.0).abs() < 1e-9);
    }
}
