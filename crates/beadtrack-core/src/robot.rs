//! Camera poses over the plate, relative moves, and the robot trait that the
//! simulated robot and the real robot links implement (thesis section 3.1:
//! the camera rides on the robot; offsets are sent in the workobject frame).

use serde::{Deserialize, Serialize};

/// Pose of the camera's optical axis over the plate, in the workobject frame.
///
/// `x_mm`, `y_mm` locate the image centre on the plate; `theta_deg` turns the
/// image about the optical axis. At `theta_deg = 0` image columns run along
/// +x and image rows along +y; a positive angle turns the image from +x
/// towards +y (the same sense as image coordinates, y pointing down).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Image centre, workobject x (mm).
    pub x_mm: f64,
    /// Image centre, workobject y (mm).
    pub y_mm: f64,
    /// Image rotation about the optical axis (degrees).
    pub theta_deg: f64,
}

impl Pose {
    /// A pose.
    pub const fn new(x_mm: f64, y_mm: f64, theta_deg: f64) -> Self {
        Pose { x_mm, y_mm, theta_deg }
    }

    /// This pose moved by `m` (translation in the workobject frame).
    pub fn moved(self, m: Move) -> Pose {
        Pose { x_mm: self.x_mm + m.dx_mm, y_mm: self.y_mm + m.dy_mm, theta_deg: self.theta_deg + m.dtheta_deg }
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.x_mm.is_finite() && self.y_mm.is_finite() && self.theta_deg.is_finite()
    }

    /// The camera pose (image centre) of a robot tool point at this pose,
    /// with the image centre `camera_offset_mm` off the tool point: `[x, y]`
    /// in the workobject axes at angle 0 (x along image columns, y along
    /// rows), turning with the tool.
    pub fn tool_to_camera(self, camera_offset_mm: [f64; 2]) -> Pose {
        let [dx, dy] = turned(camera_offset_mm, self.theta_deg);
        Pose { x_mm: self.x_mm + dx, y_mm: self.y_mm + dy, theta_deg: self.theta_deg }
    }

    /// The tool point that puts the image centre at this camera pose: the
    /// inverse of [`Pose::tool_to_camera`].
    pub fn camera_to_tool(self, camera_offset_mm: [f64; 2]) -> Pose {
        let [dx, dy] = turned(camera_offset_mm, self.theta_deg);
        Pose { x_mm: self.x_mm - dx, y_mm: self.y_mm - dy, theta_deg: self.theta_deg }
    }
}

/// `v` turned by `deg` in the plate's plane (+x towards +y).
fn turned(v: [f64; 2], deg: f64) -> [f64; 2] {
    let (s, c) = deg.to_radians().sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// A relative move of the camera, in the workobject frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Move {
    /// Along workobject x (mm).
    pub dx_mm: f64,
    /// Along workobject y (mm).
    pub dy_mm: f64,
    /// About the optical axis (degrees).
    pub dtheta_deg: f64,
}

impl Move {
    /// A move.
    pub const fn new(dx_mm: f64, dy_mm: f64, dtheta_deg: f64) -> Self {
        Move { dx_mm, dy_mm, dtheta_deg }
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.dx_mm.is_finite() && self.dy_mm.is_finite() && self.dtheta_deg.is_finite()
    }

    /// The tool move that carries the image centre by this move, from the
    /// camera pose `at`, with the camera `camera_offset_mm` off the tool
    /// point (see [`Pose::tool_to_camera`]). Turning by `dθ` swings the image
    /// centre round the tool point; the translation makes up for it.
    pub fn camera_to_tool(self, at: Pose, camera_offset_mm: [f64; 2]) -> Move {
        let from = at.camera_to_tool(camera_offset_mm);
        let to = at.moved(self).camera_to_tool(camera_offset_mm);
        Move { dx_mm: to.x_mm - from.x_mm, dy_mm: to.y_mm - from.y_mm, dtheta_deg: self.dtheta_deg }
    }
}

/// Why a robot refused or failed a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    /// The move would take the camera outside the working area.
    #[error(
        "move to x={:.2} y={:.2} mm leaves the working area x {:.1}..{:.1}, y {:.1}..{:.1} mm",
        target.x_mm, target.y_mm, area[0], area[1], area[2], area[3]
    )]
    OutsideWorkArea {
        /// The pose the move asked for.
        target: Pose,
        /// The area, `[x_min, x_max, y_min, y_max]` in mm.
        area: [f64; 4],
    },
    /// A NaN or infinite value in a move.
    #[error("move has a non-finite component: {0:?}")]
    NonFinite(Move),
    /// The link to the robot failed.
    #[error("robot link: {0}")]
    Link(String),
}

/// A robot that carries the camera: reads its pose and takes relative moves.
///
/// The simulated robot (`beadtrack-sim`) and the real robot links implement
/// this, so the tracker is tested through the simulator.
pub trait RobotLink {
    /// The camera pose at the moment of the latest frame.
    fn current_pose(&mut self) -> Result<Pose, RobotError>;
    /// Sends a relative move in the workobject frame.
    fn send_move(&mut self, m: Move) -> Result<(), RobotError>;
    /// The tracker's estimate of the bead axis at the camera after a frame:
    /// the axis point nearest the image centre (workobject mm) and the bead's
    /// heading there (degrees). Links that correct a programmed path use it;
    /// the default ignores it.
    fn bead_axis(&mut self, _axis_mm: [f64; 2], _heading_deg: f64) {}
    /// No frame came (a camera timeout): the robot is to hold where it is,
    /// with no new correction, until the next move. Streaming links send a
    /// hold and log it; the default does nothing (no move is sent anyway).
    fn hold(&mut self, _why: &str) {}
}

/// A borrowed robot is a robot (for wrappers such as the fault injector).
impl<T: RobotLink + ?Sized> RobotLink for &mut T {
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        (**self).current_pose()
    }
    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        (**self).send_move(m)
    }
    fn bead_axis(&mut self, axis_mm: [f64; 2], heading_deg: f64) {
        (**self).bead_axis(axis_mm, heading_deg);
    }
    fn hold(&mut self, why: &str) {
        (**self).hold(why);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn near(a: Pose, b: Pose) -> bool {
        (a.x_mm - b.x_mm).abs() < 1e-9 && (a.y_mm - b.y_mm).abs() < 1e-9 && (a.theta_deg - b.theta_deg).abs() < 1e-9
    }

    #[test]
    fn a_camera_off_the_tool_turns_with_it() {
        let o = [0.0, 45.0];
        // At 0 the image centre is 45 mm along +y of the tool point; at 90 it is along -x.
        assert!(near(Pose::new(10.0, 20.0, 0.0).tool_to_camera(o), Pose::new(10.0, 65.0, 0.0)));
        assert!(near(Pose::new(10.0, 20.0, 90.0).tool_to_camera(o), Pose::new(-35.0, 20.0, 90.0)));
        for t in [-170.0, -30.0, 0.0, 12.5, 179.0] {
            let p = Pose::new(3.0, -4.0, t);
            assert!(near(p.tool_to_camera(o).camera_to_tool(o), p));
        }
    }

    #[test]
    fn a_tool_move_puts_the_image_centre_where_the_camera_move_says() {
        let o = [30.0, -12.0];
        let camera = Pose::new(100.0, 50.0, 20.0);
        for m in [Move::new(5.0, -1.0, 0.0), Move::new(2.0, 3.0, 15.0), Move::new(0.0, 0.0, -90.0)] {
            let t = m.camera_to_tool(camera, o);
            let tool_after = camera.camera_to_tool(o).moved(t);
            assert!(near(tool_after.tool_to_camera(o), camera.moved(m)), "{m:?}");
            // A turn moves the tool: sending the camera move as it is would miss.
            if m.dtheta_deg != 0.0 {
                let naive = camera.camera_to_tool(o).moved(m).tool_to_camera(o);
                assert!((naive.x_mm - camera.moved(m).x_mm).hypot(naive.y_mm - camera.moved(m).y_mm) > 1.0);
            } else {
                assert_eq!((t.dx_mm, t.dy_mm), (m.dx_mm, m.dy_mm));
            }
        }
    }
}
