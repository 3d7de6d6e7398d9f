//! Controller emulators (issue #7), for tests and demos: they stream the
//! controller's packets at its real cycle to a sensor, apply the replies to
//! a simulated robot, and count late or missing replies. Faults can be
//! injected: lost, duplicated and reordered packets, garbage, a controller
//! that falls silent or restarts its sequence.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use beadtrack_core::Pose;
use serde::Serialize;

use crate::cell::{BasePose, Cell};

/// What a reply asks of the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Correction {
    /// Go to this base-frame pose.
    Target(BasePose),
    /// Lateral path correction, mm.
    Lateral(f64),
    /// Move by this much this cycle, base frame: mm and degrees about z.
    Increment([f64; 4]),
}

/// A decoded sensor reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reply {
    /// The sequence number the reply echoes, when the protocol has one (RSI `IPOC`).
    pub echo: Option<u64>,
    /// The correction.
    pub correction: Correction,
}

/// The controller's side of a protocol.
pub trait ControllerProtocol: Send {
    /// The packet for cycle `seq`, carrying the robot's pose.
    fn robot_packet(&mut self, seq: u64, tm_ms: u32, pose: &BasePose, running: bool) -> Vec<u8>;
    /// Decodes a reply.
    fn parse_reply(&mut self, bytes: &[u8]) -> Result<Reply, String>;
}

/// Faults to inject, as probabilities per cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Faults {
    /// Packets not sent.
    pub drop: f64,
    /// Packets sent twice.
    pub duplicate: f64,
    /// Packets held back and sent after the next one.
    pub reorder: f64,
    /// Garbage datagrams sent besides the packet.
    pub garbage: f64,
    /// Fall silent after this many cycles.
    pub silent_after: Option<u64>,
    /// Restart the sequence at this cycle.
    pub restart_at: Option<u64>,
    /// Seed of the fault draws.
    pub seed: u64,
}

/// The emulated robot program.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotProgram {
    /// Start pose, workobject frame.
    pub start: Pose,
    /// Fastest the robot follows a pose target, mm/s.
    pub max_speed_mm_s: f64,
    /// Path correction: programmed speed along the start heading, mm/s.
    pub path_speed_mm_s: f64,
    /// Path correction: programmed path length, mm.
    pub path_length_mm: f64,
    /// Path correction: direction of the programmed path, degrees from +x (workobject).
    pub path_heading_deg: f64,
    /// Whether the program runs a path (path correction) or follows targets.
    pub path: bool,
}

impl Default for RobotProgram {
    fn default() -> Self {
        RobotProgram {
            start: Pose::default(),
            max_speed_mm_s: 250.0,
            path_speed_mm_s: 20.0,
            path_length_mm: 200.0,
            path_heading_deg: 0.0,
            path: false,
        }
    }
}

/// What the emulator saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EmulatorReport {
    /// Cycles run.
    pub cycles: u64,
    /// Packets sent.
    pub sent: u64,
    /// Replies received and decoded.
    pub replies: u64,
    /// Cycles that got no reply within the cycle.
    pub missing: u64,
    /// Replies that came after their cycle (IPOC older than the current one, or a second reply).
    pub late: u64,
    /// Replies that could not be decoded.
    pub malformed: u64,
    /// Replies echoing the wrong sequence number.
    pub wrong_echo: u64,
    /// Non-finite corrections received.
    pub non_finite: u64,
    /// The camera's final pose (the image centre), workobject frame.
    pub final_pose: Pose,
    /// Largest lateral path correction received, mm.
    pub max_lateral_mm: f64,
    /// Largest correction step in one cycle, mm.
    pub max_step_mm: f64,
}

/// The simulated robot under the emulator.
#[derive(Debug, Clone)]
pub struct RobotModel {
    program: RobotProgram,
    cell: Cell,
    /// Current pose, workobject frame.
    pub pose: Pose,
    target: Pose,
    along_mm: f64,
    lateral_mm: f64,
    lateral_target_mm: f64,
}

impl RobotModel {
    /// The robot at the program's start.
    pub fn new(program: RobotProgram, cell: Cell) -> RobotModel {
        RobotModel {
            program,
            cell,
            pose: program.start,
            target: program.start,
            along_mm: 0.0,
            lateral_mm: 0.0,
            lateral_target_mm: 0.0,
        }
    }

    /// Whether the program still runs.
    pub fn running(&self) -> bool {
        !self.program.path || self.along_mm < self.program.path_length_mm
    }

    /// Applies a reply; returns the step it asks for, mm, for the report.
    pub fn apply(&mut self, c: Correction) -> Option<f64> {
        match c {
            Correction::Target(b) => {
                let p = self.cell.to_workobject(&b);
                if !p.is_finite() {
                    return None;
                }
                let step = (p.x_mm - self.target.x_mm).hypot(p.y_mm - self.target.y_mm);
                self.target = p;
                Some(step)
            }
            Correction::Lateral(l) => {
                if !l.is_finite() {
                    return None;
                }
                let step = (l - self.lateral_target_mm).abs();
                self.lateral_target_mm = l;
                Some(step)
            }
            Correction::Increment(d) => {
                if d.iter().any(|v| !v.is_finite()) {
                    return None;
                }
                // An increment in the base frame, expressed in the workobject.
                let b0 = self.cell.to_base(self.target);
                let moved = BasePose {
                    pos_mm: b0.pos_mm + nalgebra::Vector3::new(d[0], d[1], d[2]),
                    orient: nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), d[3].to_radians())
                        * b0.orient,
                };
                self.target = self.cell.to_workobject(&moved);
                Some(d[0].hypot(d[1]))
            }
        }
    }

    /// Advances the robot by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let reach = self.program.max_speed_mm_s * dt_s;
        if self.program.path {
            if self.running() {
                self.along_mm = (self.along_mm + self.program.path_speed_mm_s * dt_s).min(self.program.path_length_mm);
            }
            let e = self.lateral_target_mm - self.lateral_mm;
            self.lateral_mm += e.clamp(-reach, reach);
            let s = self.program.start;
            let h = self.program.path_heading_deg.to_radians();
            self.pose = Pose::new(
                s.x_mm + self.along_mm * h.cos() - self.lateral_mm * h.sin(),
                s.y_mm + self.along_mm * h.sin() + self.lateral_mm * h.cos(),
                s.theta_deg,
            );
        } else {
            let (dx, dy) = (self.target.x_mm - self.pose.x_mm, self.target.y_mm - self.pose.y_mm);
            let d = dx.hypot(dy);
            let k = if d > reach { reach / d } else { 1.0 };
            let dt = (self.target.theta_deg - self.pose.theta_deg + 180.0).rem_euclid(360.0) - 180.0;
            let turn = 90.0 * dt_s;
            self.pose = Pose::new(
                self.pose.x_mm + dx * k,
                self.pose.y_mm + dy * k,
                self.pose.theta_deg + dt.clamp(-turn, turn),
            );
        }
    }
}

/// Settings of one emulator run.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    /// Where the emulator sends from (port 0 picks one).
    pub listen: SocketAddr,
    /// The sensor's address.
    pub sensor: SocketAddr,
    /// Controller cycle, s.
    pub cycle_s: f64,
    /// Stop after this many cycles (None: until `stop` is set).
    pub cycles: Option<u64>,
    /// The robot program.
    pub program: RobotProgram,
    /// The cell frames.
    pub cell: Cell,
    /// Faults to inject.
    pub faults: Faults,
    /// End when the sensor has answered and then stayed silent this long, s.
    pub quit_when_silent_s: Option<f64>,
}

struct Draw(u64);

impl Draw {
    fn chance(&mut self, p: f64) -> bool {
        if p <= 0.0 {
            return false;
        }
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
}

/// Runs the emulator until `cycles` or `stop`.
pub fn run(
    config: &EmulatorConfig,
    protocol: &mut dyn ControllerProtocol,
    stop: &Arc<AtomicBool>,
) -> std::io::Result<EmulatorReport> {
    let socket = UdpSocket::bind(config.listen)?;
    socket.set_nonblocking(true)?;
    let mut robot = RobotModel::new(config.program, config.cell);
    let mut report = EmulatorReport::default();
    let mut draw = Draw(config.faults.seed.max(1).wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let cycle = Duration::from_secs_f64(config.cycle_s);
    let started = Instant::now();
    let mut next = started;
    let mut held_back: Option<Vec<u8>> = None;
    let mut seq_base = 0u64;
    let mut buf = vec![0u8; 65_536];
    let mut k = 0u64;
    let mut previous: Option<Correction> = None;
    let mut last_answer: Option<Instant> = None;
    let mut pending_missing = 0u64;
    while !stop.load(Ordering::Relaxed) && config.cycles.is_none_or(|n| k < n) {
        k += 1;
        if config.faults.restart_at == Some(k) {
            seq_base = k - 1;
        }
        let seq = k - seq_base;
        let silent = config.faults.silent_after.is_some_and(|n| k > n);
        let tm = u32::try_from(started.elapsed().as_millis()).unwrap_or(u32::MAX);
        let packet = protocol.robot_packet(seq, tm, &config.cell.to_base(robot.pose), robot.running());
        if !silent {
            if draw.chance(config.faults.garbage) {
                socket.send_to(&[0xff, 0x13, 0x00, 0x42, 0x7f], config.sensor)?;
            }
            if draw.chance(config.faults.drop) {
                // lost on the way
            } else if draw.chance(config.faults.reorder) && held_back.is_none() {
                held_back = Some(packet.clone());
            } else {
                socket.send_to(&packet, config.sensor)?;
                report.sent += 1;
                if let Some(old) = held_back.take() {
                    socket.send_to(&old, config.sensor)?;
                    report.sent += 1;
                }
                if draw.chance(config.faults.duplicate) {
                    socket.send_to(&packet, config.sensor)?;
                    report.sent += 1;
                }
            }
        }
        next += cycle;
        let mut answered = false;
        loop {
            let left = next.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            // Socket timeouts round to the kernel's tick (several ms), so poll
            // a non-blocking socket with short high-resolution sleeps instead.
            let n = match socket.recv_from(&mut buf) {
                Ok((n, _)) => n,
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    std::thread::sleep(left.min(Duration::from_micros(50)));
                    continue;
                }
                Err(e) => return Err(e),
            };
            let reply = match protocol.parse_reply(&buf[..n]) {
                Ok(r) => r,
                Err(_) => {
                    report.malformed += 1;
                    continue;
                }
            };
            report.replies += 1;
            if let Some(step) = step_between(previous.as_ref(), &reply.correction, &config.cell) {
                report.max_step_mm = report.max_step_mm.max(step);
            }
            previous = Some(reply.correction);
            match reply.echo {
                Some(e) if e == seq => {}
                Some(e) if e < seq => {
                    report.late += 1;
                    continue;
                }
                Some(_) => {
                    report.wrong_echo += 1;
                    continue;
                }
                None if answered => {
                    report.late += 1;
                    continue;
                }
                None => {}
            }
            answered = true;
            if robot.apply(reply.correction).is_none() {
                report.non_finite += 1;
            }
            if let Correction::Lateral(l) = reply.correction {
                report.max_lateral_mm = report.max_lateral_mm.max(l.abs());
            }
        }
        if answered {
            last_answer = Some(Instant::now());
            report.missing += pending_missing;
            pending_missing = 0;
        } else if !silent {
            pending_missing += 1;
        }
        if let (Some(q), Some(t)) = (config.quit_when_silent_s, last_answer)
            && t.elapsed().as_secs_f64() > q
        {
            // The sensor has gone: the cycles since its last answer are not misses of a live sensor.
            report.cycles = k;
            report.final_pose = robot.pose;
            return Ok(report);
        }
        robot.step(config.cycle_s);
        report.cycles = k;
    }
    report.missing += pending_missing;
    report.final_pose = robot.pose;
    Ok(report)
}

/// The size of the correction step from `prev` to `c`, mm (increments are steps themselves).
fn step_between(prev: Option<&Correction>, c: &Correction, cell: &Cell) -> Option<f64> {
    match (prev, c) {
        (_, Correction::Increment(d)) => Some(d[0].hypot(d[1])),
        (Some(Correction::Target(a)), Correction::Target(b)) => {
            let (a, b) = (cell.to_workobject(a), cell.to_workobject(b));
            Some((a.x_mm - b.x_mm).hypot(a.y_mm - b.y_mm))
        }
        (Some(Correction::Lateral(a)), Correction::Lateral(b)) => Some((a - b).abs()),
        _ => None,
    }
}

/// The EGM controller side.
#[derive(Debug)]
pub struct EgmController {
    /// Whether replies are path corrections (else pose targets).
    pub path: bool,
}

impl ControllerProtocol for EgmController {
    fn robot_packet(&mut self, seq: u64, tm_ms: u32, pose: &BasePose, running: bool) -> Vec<u8> {
        use crate::egm::proto::{
            EgmFeedBack, EgmMciState, EgmMotorState, EgmPlanned, EgmRapidCtrlExecState, EgmRobot,
            egm_header::MessageType, egm_mci_state::MciStateType, egm_motor_state::MotorStateType,
            egm_rapid_ctrl_exec_state::RapidCtrlExecStateType,
        };
        use prost::Message;
        let p = crate::egm::egm_pose(pose);
        let msg = EgmRobot {
            header: Some(crate::egm::header(u32::try_from(seq).unwrap_or(u32::MAX), tm_ms, MessageType::MsgtypeData)),
            feed_back: Some(EgmFeedBack { cartesian: Some(p), ..Default::default() }),
            planned: Some(EgmPlanned { cartesian: Some(p), ..Default::default() }),
            motor_state: Some(EgmMotorState { state: MotorStateType::MotorsOn as i32 }),
            mci_state: Some(EgmMciState {
                state: if running { MciStateType::MciRunning } else { MciStateType::MciStopped } as i32,
            }),
            mci_convergence_met: Some(true),
            rapid_exec_state: Some(EgmRapidCtrlExecState {
                state: if running { RapidCtrlExecStateType::RapidRunning } else { RapidCtrlExecStateType::RapidStopped }
                    as i32,
            }),
        };
        msg.encode_to_vec()
    }

    fn parse_reply(&mut self, bytes: &[u8]) -> Result<Reply, String> {
        use crate::egm::proto::{EgmSensor, EgmSensorPathCorr};
        use prost::Message;
        if self.path {
            let m = EgmSensorPathCorr::decode(bytes).map_err(|e| e.to_string())?;
            let pos = m.path_corr.map(|c| c.pos).ok_or("EgmSensorPathCorr without pathCorr")?;
            Ok(Reply { echo: None, correction: Correction::Lateral(pos.y) })
        } else {
            let m = EgmSensor::decode(bytes).map_err(|e| e.to_string())?;
            let c = m.planned.and_then(|p| p.cartesian).ok_or("EgmSensor without planned.cartesian")?;
            let (Some(pos), Some(q)) = (c.pos, c.orient) else {
                return Err("planned.cartesian without pos or orient".into());
            };
            let quat = nalgebra::Quaternion::new(q.u0, q.u1, q.u2, q.u3);
            if !quat.norm().is_finite() || quat.norm() < 0.5 {
                return Err("planned orientation is not a rotation".into());
            }
            Ok(Reply {
                echo: None,
                correction: Correction::Target(BasePose {
                    pos_mm: nalgebra::Vector3::new(pos.x, pos.y, pos.z),
                    orient: nalgebra::UnitQuaternion::from_quaternion(quat),
                }),
            })
        }
    }
}
