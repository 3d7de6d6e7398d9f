//! ABB Externally Guided Motion (EGM), sensor side (issue #7): UDP with
//! protobuf messages of package `abb.egm` (proto2). The controller sends
//! `EgmRobot` every 4 ms; the sensor answers each one at once, to the
//! packet's source address, with either
//! - `EgmSensorPathCorr` (`MSGTYPE_PATH_CORRECTION`): a position correction
//!   in the path frame (x along the path, y lateral, z up) and the age of the
//!   measurement behind it in ms, for `EGMMoveL`/`EGMMoveC` seam tracking; or
//! - `EgmSensor` (`MSGTYPE_CORRECTION`) with `planned.cartesian`: a target
//!   pose in the base frame, which can turn about z (pose guidance).
//!
//! The schema is `proto/egm.proto`, compiled by protox at build time.

use prost::Message;

use crate::cell::{BasePose, Cell};
use crate::governor::Output;
use crate::link::{Packet, Protocol};

/// The generated `abb.egm` messages.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod proto {
    include!(concat!(env!("OUT_DIR"), "/abb.egm.rs"));
}

use proto::egm_header::MessageType;
use proto::{
    EgmCartesian, EgmHeader, EgmPathCorr, EgmPlanned, EgmPose, EgmQuaternion, EgmRobot, EgmSensor, EgmSensorPathCorr,
};

/// Which EGM reply the link sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EgmMode {
    /// `EgmSensorPathCorr`.
    PathCorrection,
    /// `EgmSensor` with a planned pose.
    PoseGuidance,
}

/// The EGM protocol for [`crate::link::StreamLink`].
#[derive(Debug)]
pub struct Egm {
    mode: EgmMode,
    seqno: u32,
    started: std::time::Instant,
    /// The controller's first pose: targets keep its height and tilt.
    start: Option<BasePose>,
    /// The last target sent, for a reply when a target is not finite.
    last: Option<EgmPose>,
}

impl Egm {
    /// The protocol in `mode`.
    pub fn new(mode: EgmMode) -> Egm {
        Egm { mode, seqno: 0, started: std::time::Instant::now(), start: None, last: None }
    }
}

/// The feedback pose of an `EgmRobot`, checked.
pub fn feedback_pose(robot: &EgmRobot) -> Result<BasePose, String> {
    let pose =
        robot.feed_back.as_ref().and_then(|f| f.cartesian.as_ref()).ok_or("EgmRobot without feedBack.cartesian")?;
    let p = pose.pos.as_ref().ok_or("feedBack.cartesian without pos")?;
    let q = pose.orient.as_ref().ok_or("feedBack.cartesian without orient")?;
    base_pose(p, q)
}

fn base_pose(p: &EgmCartesian, q: &EgmQuaternion) -> Result<BasePose, String> {
    let v = [p.x, p.y, p.z, q.u0, q.u1, q.u2, q.u3];
    if v.iter().any(|x| !x.is_finite()) {
        return Err(format!("non-finite pose {v:?}"));
    }
    if [p.x, p.y, p.z].iter().any(|x| x.abs() > 1e5) {
        return Err(format!("position {:?} mm is more than 100 m from the base", [p.x, p.y, p.z]));
    }
    let quat = nalgebra::Quaternion::new(q.u0, q.u1, q.u2, q.u3);
    let norm = quat.norm();
    if !(0.5..=2.0).contains(&norm) {
        return Err(format!("orientation quaternion of norm {norm:.3} is not a rotation"));
    }
    Ok(BasePose {
        pos_mm: nalgebra::Vector3::new(p.x, p.y, p.z),
        orient: nalgebra::UnitQuaternion::from_quaternion(quat),
    })
}

/// The EGM wire form of a base pose.
pub fn egm_pose(b: &BasePose) -> EgmPose {
    let q = b.orient.quaternion();
    EgmPose {
        pos: Some(EgmCartesian { x: b.pos_mm.x, y: b.pos_mm.y, z: b.pos_mm.z }),
        orient: Some(EgmQuaternion { u0: q.w, u1: q.i, u2: q.j, u3: q.k }),
        euler: None,
    }
}

/// A header of `mtype`.
pub fn header(seqno: u32, tm_ms: u32, mtype: MessageType) -> EgmHeader {
    EgmHeader { seqno: Some(seqno), tm: Some(tm_ms), mtype: Some(mtype as i32) }
}

impl Protocol for Egm {
    fn decode(&mut self, bytes: &[u8]) -> Result<Packet, String> {
        let robot = EgmRobot::decode(bytes).map_err(|e| format!("not an EgmRobot: {e}"))?;
        let seq = robot.header.as_ref().and_then(|h| h.seqno).ok_or("EgmRobot without header.seqno")?;
        let pose = feedback_pose(&robot)?;
        self.start.get_or_insert(pose);
        Ok(Packet { seq: u64::from(seq), pose })
    }

    fn encode(&mut self, _packet: &Packet, out: Output, cell: &Cell, age_ms: u32, buf: &mut Vec<u8>) {
        self.seqno = self.seqno.wrapping_add(1);
        let tm = u32::try_from(self.started.elapsed().as_millis()).unwrap_or(u32::MAX);
        match (self.mode, out) {
            (EgmMode::PoseGuidance, Output::Pose(p)) => {
                // beadtrack corrects x, y and the turn about z; the robot's own height
                // and tilt at the start are kept.
                let mut target = cell.to_base(p);
                if let Some(s) = self.start {
                    let turn = nalgebra::UnitQuaternion::from_axis_angle(
                        &nalgebra::Vector3::z_axis(),
                        (target.yaw_deg() - s.yaw_deg()).to_radians(),
                    );
                    target = BasePose {
                        pos_mm: nalgebra::Vector3::new(target.pos_mm.x, target.pos_mm.y, s.pos_mm.z),
                        orient: turn * s.orient,
                    };
                }
                let finite =
                    target.pos_mm.iter().all(|v| v.is_finite()) && target.orient.coords.iter().all(|v| v.is_finite());
                let pose = if finite {
                    egm_pose(&target)
                } else {
                    self.last.or_else(|| self.start.as_ref().map(egm_pose)).unwrap_or_default()
                };
                self.last = Some(pose);
                let msg = EgmSensor {
                    header: Some(header(self.seqno, tm, MessageType::MsgtypeCorrection)),
                    planned: Some(EgmPlanned { cartesian: Some(pose), ..Default::default() }),
                };
                msg.encode(buf).unwrap_or_default();
            }
            (_, out) => {
                let lateral = match out {
                    Output::Lateral(l) if l.is_finite() => l,
                    _ => 0.0,
                };
                let msg = EgmSensorPathCorr {
                    header: Some(header(self.seqno, tm, MessageType::MsgtypePathCorrection)),
                    path_corr: Some(EgmPathCorr { pos: EgmCartesian { x: 0.0, y: lateral, z: 0.0 }, age: age_ms }),
                };
                msg.encode(buf).unwrap_or_default();
            }
        }
    }

    fn is_restart(&self, last: u64, seq: u64) -> bool {
        // seqno is a u32 that a restarted controller begins again near 0.
        seq < 100 && last.saturating_sub(seq) > 100
    }

    fn on_restart(&mut self) {
        self.start = None;
        self.last = None;
    }
}
