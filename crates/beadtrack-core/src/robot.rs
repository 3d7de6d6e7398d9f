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
