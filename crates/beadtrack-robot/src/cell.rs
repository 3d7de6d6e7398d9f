//! Where the workobject sits in the robot's base frame, and the camera pose
//! as the controller sees it. beadtrack plans in the workobject frame
//! (thesis section 3.1: offsets are sent in the workobject frame); a
//! controller speaks base-frame positions in mm and unit quaternions.

use beadtrack_core::Pose;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The cell: workobject placement and camera stand-off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Cell {
    /// Workobject origin in the base frame, mm.
    pub workobject_origin_mm: [f64; 3],
    /// Workobject rotation about the base z axis, degrees.
    pub workobject_rz_deg: f64,
    /// Height of the camera's tool point over the plate, mm.
    pub camera_height_mm: f64,
    /// Where the image centre lies off the tool point, mm, in the workobject
    /// axes at angle 0 (see [`Pose::tool_to_camera`]). Not a `[robot.cell]`
    /// key: it is `[calibration] camera_offset_mm`, which the job copies here.
    #[serde(skip)]
    pub camera_offset_mm: [f64; 2],
}

impl Default for Cell {
    fn default() -> Self {
        Cell {
            workobject_origin_mm: [0.0; 3],
            workobject_rz_deg: 0.0,
            camera_height_mm: 300.0,
            camera_offset_mm: [0.0; 2],
        }
    }
}

/// A pose in the controller's base frame: position in mm and orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePose {
    /// Position, mm.
    pub pos_mm: Vector3<f64>,
    /// Orientation of the camera tool (z along the optical axis, pointing down at the plate).
    pub orient: UnitQuaternion<f64>,
}

impl BasePose {
    /// Heading of the tool's x axis (the image columns) about the base z axis, degrees.
    pub fn yaw_deg(&self) -> f64 {
        let x = self.orient * Vector3::x();
        x.y.atan2(x.x).to_degrees()
    }
}

impl Cell {
    fn workobject(&self) -> Isometry3<f64> {
        let [x, y, z] = self.workobject_origin_mm;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.workobject_rz_deg.to_radians()),
        )
    }

    /// The camera tool's orientation in the workobject for image rotation `theta_deg`:
    /// z down at the plate, image columns (tool x) along the heading.
    fn tool_in_workobject(theta_deg: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta_deg.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    }

    /// The base-frame tool pose that puts the camera at the workobject pose
    /// `pose` (the image centre).
    pub fn to_base(&self, pose: Pose) -> BasePose {
        let wobj = self.workobject();
        let tool = pose.camera_to_tool(self.camera_offset_mm);
        let p = wobj * nalgebra::Point3::new(tool.x_mm, tool.y_mm, self.camera_height_mm);
        BasePose { pos_mm: p.coords, orient: wobj.rotation * Self::tool_in_workobject(pose.theta_deg) }
    }

    /// The camera's workobject pose for a base-frame tool pose: the tool
    /// point projected on the plate and moved by the camera offset, and the
    /// heading of the tool's x axis in the plate's plane.
    pub fn to_workobject(&self, base: &BasePose) -> Pose {
        let wobj = self.workobject();
        let p = wobj.inverse() * nalgebra::Point3::from(base.pos_mm);
        let x_axis = wobj.rotation.inverse() * (base.orient * Vector3::x());
        Pose::new(p.x, p.y, x_axis.y.atan2(x_axis.x).to_degrees()).tool_to_camera(self.camera_offset_mm)
    }

    /// This cell with the workobject placed so that `base` is the workobject pose `at`.
    pub fn anchored(&self, base: &BasePose, at: Pose) -> Cell {
        let rz_deg = base.yaw_deg() - at.theta_deg;
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rz_deg.to_radians());
        let tool = at.camera_to_tool(self.camera_offset_mm);
        let o = base.pos_mm - rot * Vector3::new(tool.x_mm, tool.y_mm, self.camera_height_mm);
        Cell { workobject_origin_mm: [o.x, o.y, o.z], workobject_rz_deg: rz_deg, ..*self }
    }

    /// A workobject-frame displacement as a base-frame vector, mm.
    pub fn vector_to_base(&self, dx_mm: f64, dy_mm: f64) -> Vector3<f64> {
        self.workobject().rotation * Vector3::new(dx_mm, dy_mm, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_round_trip_through_the_base_frame() {
        let cell = Cell {
            workobject_origin_mm: [800.0, -250.0, 120.0],
            workobject_rz_deg: 30.0,
            camera_height_mm: 250.0,
            ..Cell::default()
        };
        for &(x, y, t) in &[(0.0, 0.0, 0.0), (12.5, -3.0, 45.0), (-100.0, 40.0, -170.0), (5.0, 5.0, 179.0)] {
            let back = cell.to_workobject(&cell.to_base(Pose::new(x, y, t)));
            assert!((back.x_mm - x).abs() < 1e-9 && (back.y_mm - y).abs() < 1e-9, "{back:?}");
            let dt = (back.theta_deg - t + 540.0).rem_euclid(360.0) - 180.0;
            assert!(dt.abs() < 1e-9, "{back:?}");
        }
        // Anchored: a controller pose becomes a chosen workobject pose.
        let base = BasePose { pos_mm: Vector3::new(5.0, 6.0, 7.0), orient: UnitQuaternion::identity() };
        let at = Pose::new(24.0, 84.5, 0.0);
        let w = cell.anchored(&base, at).to_workobject(&base);
        assert!((w.x_mm - 24.0).abs() < 1e-9 && (w.y_mm - 84.5).abs() < 1e-9 && w.theta_deg.abs() < 1e-9, "{w:?}");
        // The tool looks down: its z axis is the base's -z.
        let b = Cell::default().to_base(Pose::new(1.0, 2.0, 0.0));
        assert!(((b.orient * Vector3::z()) + Vector3::z()).norm() < 1e-12);
        assert!((b.pos_mm - Vector3::new(1.0, 2.0, 300.0)).norm() < 1e-12);
    }

    #[test]
    fn a_camera_off_the_tool_point_is_placed_by_the_tools_turn() {
        let cell = Cell {
            workobject_origin_mm: [800.0, -250.0, 120.0],
            workobject_rz_deg: 30.0,
            camera_height_mm: 250.0,
            camera_offset_mm: [0.0, 45.0],
        };
        let plain = Cell { camera_offset_mm: [0.0; 2], ..cell };
        for &(x, y, t) in &[(0.0, 0.0, 0.0), (12.5, -3.0, 45.0), (-100.0, 40.0, -170.0)] {
            let camera = Pose::new(x, y, t);
            let base = cell.to_base(camera);
            let back = cell.to_workobject(&base);
            assert!((back.x_mm - x).abs() < 1e-9 && (back.y_mm - y).abs() < 1e-9, "{back:?}");
            // The tool point is 45 mm off the image centre, turned with the tool.
            let tool = plain.to_workobject(&base);
            let (dx, dy) = (x - tool.x_mm, y - tool.y_mm);
            let (s, c) = t.to_radians().sin_cos();
            assert!((dx - -45.0 * s).abs() < 1e-9 && (dy - 45.0 * c).abs() < 1e-9, "{dx} {dy} at {t}");
        }
        // Anchored with an offset: the controller's tool pose is the camera at `at`.
        let base = BasePose { pos_mm: Vector3::new(5.0, 6.0, 7.0), orient: UnitQuaternion::identity() };
        let at = Pose::new(24.0, 84.5, 0.0);
        let w = cell.anchored(&base, at).to_workobject(&base);
        assert!((w.x_mm - 24.0).abs() < 1e-9 && (w.y_mm - 84.5).abs() < 1e-9, "{w:?}");
    }
}
