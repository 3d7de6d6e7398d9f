//! Simulated plates, beads, lamps, an IR camera and a robot, with exact
//! ground truth (issue 3; the thesis measured accuracy by hand, section 3.2).
//!
//! - [`scenario`]: the TOML scenario schema (`docs/scenarios.md`) and its checks;
//! - [`path`]: bead centrelines (line, polyline, spline, arc) and nearest-point queries;
//! - [`render`]: [`Simulator`] renders 14-bit frames for any pose and answers
//!   [`GroundTruth`] questions (section 5.2's metric);
//! - [`robot`]: [`SimRobot`], a [`beadtrack_core::RobotLink`] with error and lag;
//! - [`library`]: the built-in scenarios;
//! - [`random`]: random plates from one documented distribution, and the score of a run on one (issue #23);
//! - [`synthetic`]: the benchmark frames of `shared/bench/gen_images.py`.
//!
//! ```
//! use beadtrack_sim::{library, Simulator};
//! let mut sim = Simulator::new(library::get("seq1a").unwrap());
//! let pose = sim.start_pose(0);
//! let frame = sim.render(pose, 0, 0);
//! assert_eq!((frame.width(), frame.height()), (320, 256));
//! assert!(sim.truth(pose).offset_mm < 2.0);
//! ```

pub mod library;
pub mod path;
pub mod random;
pub mod render;
pub mod robot;
pub mod scenario;
pub mod synthetic;

pub use render::{BeadTruth, GroundTruth, Simulator};
pub use robot::{ReportError, SimRobot};
pub use scenario::{Scenario, ScenarioError};
