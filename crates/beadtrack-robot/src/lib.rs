//! Robot links for beadtrack (issue #7): the thesis typed its corrections on
//! the teach pendant (section 3.2) and asked, in its future work, for the
//! algorithm to run in parallel with robot communication. These links stream
//! the tracker's corrections to a controller within its cycle, and fail safe.
//!
//! - [`link`]: the single command slot, the link thread, counters and latency;
//! - [`governor`]: safety limits and the control law, per controller cycle;
//! - [`cell`]: workobject and camera frames against the robot's base frame;
//! - [`egm`]: ABB EGM, path correction and pose guidance;
//! - [`rsi`]: KUKA RSI, XML with an IPOC echo;
//! - [`rapid`]: a TCP line protocol for a RAPID program, step by step;
//! - [`emulator`]: controller emulators for tests and demos.

pub mod cell;
pub mod egm;
pub mod emulator;
pub mod governor;
pub mod link;
pub mod rapid;
pub mod rsi;

pub use cell::{BasePose, Cell};
pub use governor::{Control, Governor, Output, Safety};
pub use link::{EventTap, LinkConfig, LinkEvent, LinkStats, Mode, StreamLink};
