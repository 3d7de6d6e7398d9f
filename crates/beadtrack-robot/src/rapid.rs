//! RAPID socket messaging (issue #7), for ABB robots without EGM: a TCP
//! line protocol at camera rate. The RAPID program (`robot/rapid/BeadTrack.mod`)
//! connects to beadtrack, and per frame:
//!
//! ```text
//! robot  -> beadtrack   POSE <seq> <x_mm> <y_mm> <z_mm> <rz_deg>
//! beadtrack -> robot    MOVE <seq> <dx_mm> <dy_mm> <drz_deg>   (then the robot moves, fine point)
//!                       HOLD <seq>                              (stay; ask again)
//!                       STOP <seq> <reason>                     (end of the run)
//! ```
//!
//! Poses are the camera tool's, in the workobject, as `CRobT(\Tool \WObj)`
//! gives them; moves are relative, in the workobject. Lines are ASCII, end in
//! `\n`, and are at most 80 characters: RAPID's string limit.

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use beadtrack_core::{Move, Pose, RobotError, RobotLink};

use crate::governor::Safety;
use crate::link::LinkEvent;

/// Longest line either side may send (RAPID's `string` holds 80 characters).
pub const MAX_LINE: usize = 80;

/// A line from the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseLine {
    /// The robot's counter.
    pub seq: u64,
    /// The camera pose in the workobject.
    pub pose: Pose,
    /// Height, mm (reported, not corrected).
    pub z_mm: f64,
}

/// Parses `POSE <seq> <x> <y> <z> <rz>`.
pub fn parse_pose(line: &str) -> Result<PoseLine, String> {
    if line.len() > MAX_LINE {
        return Err(format!("a line of {} characters (at most {MAX_LINE})", line.len()));
    }
    let mut f = line.split_ascii_whitespace();
    if f.next() != Some("POSE") {
        return Err(format!("`{}`: expected POSE <seq> <x> <y> <z> <rz>", line.trim()));
    }
    let seq =
        f.next().and_then(|s| s.parse::<u64>().ok()).ok_or_else(|| format!("`{}`: no sequence number", line.trim()))?;
    let mut v = [0.0; 4];
    for (i, name) in ["x", "y", "z", "rz"].iter().enumerate() {
        v[i] = f
            .next()
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{}`: {name} missing or not a finite number", line.trim()))?;
    }
    if f.next().is_some() {
        return Err(format!("`{}`: more than six fields", line.trim()));
    }
    // The same range as EGM and RSI poses: 100 m, 720 degrees.
    if v[..3].iter().any(|x| x.abs() > 1e5) || v[3].abs() > 720.0 {
        return Err(format!("`{}`: out of range (100 m, 720 degrees)", line.trim()));
    }
    Ok(PoseLine { seq, pose: Pose::new(v[0], v[1], v[3]), z_mm: v[2] })
}

/// The RAPID socket link: beadtrack listens, the robot connects.
#[derive(Debug)]
pub struct RapidLink {
    listener: TcpListener,
    conn: Option<(BufReader<TcpStream>, TcpStream)>,
    safety: Safety,
    connect_timeout: Duration,
    last: Option<PoseLine>,
    /// A POSE line read and not yet answered.
    pending: bool,
    /// Malformed lines in a row.
    malformed_run: u32,
    events: Vec<LinkEvent>,
    /// Lines from the robot that could not be read.
    pub malformed: u64,
    /// Frames served.
    pub frames: u64,
    /// The only address a connection is taken from, when set.
    controller: Option<std::net::IpAddr>,
    /// Connections refused for coming from another address.
    pub foreign: u64,
    /// The image centre off the tool point ([`RapidLink::with_camera_offset`]).
    camera_offset_mm: [f64; 2],
}

impl RapidLink {
    /// Listens on `addr` (port 0 picks one).
    pub fn bind(addr: SocketAddr, safety: Safety, connect_timeout_s: f64) -> std::io::Result<RapidLink> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        Ok(RapidLink {
            listener,
            conn: None,
            safety,
            connect_timeout: Duration::from_secs_f64(connect_timeout_s),
            last: None,
            pending: false,
            malformed_run: 0,
            events: Vec::new(),
            malformed: 0,
            frames: 0,
            controller: None,
            foreign: 0,
            camera_offset_mm: [0.0; 2],
        })
    }

    /// Takes connections from `controller` only (`[robot] controller`);
    /// others are closed at once and counted in [`RapidLink::foreign`].
    pub fn only_from(mut self, controller: Option<std::net::IpAddr>) -> RapidLink {
        self.controller = controller;
        self
    }

    /// The POSE lines are of a tool point that the image centre lies
    /// `camera_offset_mm` off ([`Pose::tool_to_camera`]): poses are turned
    /// into camera poses, and each camera move into the tool move that makes
    /// it. The safety caps hold for the camera move.
    pub fn with_camera_offset(mut self, camera_offset_mm: [f64; 2]) -> RapidLink {
        self.camera_offset_mm = camera_offset_mm;
        self
    }

    /// The listening address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Events so far (each returned once).
    pub fn take_events(&mut self) -> Vec<LinkEvent> {
        std::mem::take(&mut self.events)
    }

    fn connection(&mut self) -> Result<&mut (BufReader<TcpStream>, TcpStream), RobotError> {
        if self.conn.is_none() {
            let deadline = Instant::now() + self.connect_timeout;
            let stream = loop {
                match self.listener.accept() {
                    Ok((s, from)) => match self.controller {
                        Some(ip) if ip.to_canonical() != from.ip().to_canonical() => {
                            self.foreign += 1;
                            if self.foreign <= 10 {
                                self.events.push(LinkEvent::other(
                                    "foreign",
                                    format!("a connection from {from}, not the controller {ip}: closed"),
                                ));
                            }
                            drop(s);
                        }
                        _ => break s,
                    },
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        if Instant::now() >= deadline {
                            return Err(RobotError::Link(format!(
                                "no RAPID connection within {:?}; check the module's BEADTRACK_HOST and BEADTRACK_PORT",
                                self.connect_timeout
                            )));
                        }
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    Err(e) => return Err(RobotError::Link(format!("accept: {e}"))),
                }
            };
            let io = |e: std::io::Error| RobotError::Link(format!("RAPID socket: {e}"));
            stream.set_nonblocking(false).map_err(io)?;
            stream.set_nodelay(true).map_err(io)?;
            let timeout = Some(Duration::from_secs_f64(self.safety.link_lost_s.clamp(0.1, 360.0) * 10.0));
            stream.set_read_timeout(timeout).map_err(io)?;
            stream.set_write_timeout(timeout).map_err(io)?;
            let reader = BufReader::new(stream.try_clone().map_err(io)?);
            self.conn = Some((reader, stream));
        }
        self.conn.as_mut().ok_or_else(|| RobotError::Link("no RAPID connection".into()))
    }

    fn send(&mut self, line: &str) -> Result<(), RobotError> {
        self.pending = false;
        let (_, w) = self.connection()?;
        // One write, so that the line and its LF go out in one segment.
        w.write_all(format!("{line}\n").as_bytes()).map_err(|e| RobotError::Link(format!("RAPID socket: {e}")))
    }

    fn event(&mut self, e: LinkEvent) {
        if self.events.len() < 10_000 {
            self.events.push(e);
        }
    }

    /// Tells the robot the run is over.
    pub fn stop(&mut self, reason: &str) {
        let seq = self.last.map_or(0, |l| l.seq);
        let reason: String = reason.chars().filter(char::is_ascii_alphanumeric).take(40).collect();
        let _ = self.send(&format!("STOP {seq} {reason}"));
    }
}

impl RobotLink for RapidLink {
    fn current_pose(&mut self) -> Result<Pose, RobotError> {
        if self.pending {
            // The tracker decided not to move (a hold): the robot waits for an answer.
            let seq = self.last.map_or(0, |l| l.seq);
            self.send(&format!("HOLD {seq}"))?;
        }
        loop {
            let mut bytes = Vec::new();
            let (r, _) = self.connection()?;
            // At most one line of MAX_LINE (+ CR LF), so that a hostile peer cannot grow it.
            let n = std::io::Read::take(&mut *r, (MAX_LINE + 2) as u64)
                .read_until(b'\n', &mut bytes)
                .map_err(|e| RobotError::Link(format!("RAPID socket: {e}")))?;
            if n == 0 {
                return Err(RobotError::Link("the robot closed the RAPID connection".into()));
            }
            let parsed = if bytes.ends_with(b"\n") {
                std::str::from_utf8(&bytes)
                    .map_err(|_| "a line that is not ASCII".to_string())
                    .and_then(|l| parse_pose(l.trim_end()))
            } else {
                // Oversized or cut: drop the rest of the line.
                let mut rest = Vec::new();
                let _ = std::io::Read::take(&mut *r, 64 * 1024).read_until(b'\n', &mut rest);
                Err(format!("a line over {MAX_LINE} characters"))
            };
            match parsed {
                Ok(p) => {
                    self.last = Some(p);
                    self.frames += 1;
                    self.pending = true;
                    self.malformed_run = 0;
                    return Ok(p.pose.tool_to_camera(self.camera_offset_mm));
                }
                Err(e) => {
                    self.malformed += 1;
                    self.malformed_run += 1;
                    self.event(LinkEvent::malformed(format!("{e}: held")));
                    if self.malformed_run >= 100 {
                        self.stop("malformed");
                        return Err(RobotError::Link("100 malformed lines in a row from the robot: stopped".into()));
                    }
                    self.send("HOLD 0")?;
                }
            }
        }
    }

    fn send_move(&mut self, m: Move) -> Result<(), RobotError> {
        let seq = self.last.map_or(0, |l| l.seq);
        if !m.is_finite() {
            self.event(LinkEvent::rejected(format!("move {m:?} is not finite: refused, holding")));
            self.send(&format!("HOLD {seq}"))?;
            return Err(RobotError::NonFinite(m));
        }
        let mut cuts = Vec::new();
        let m = self.safety.limit_move(m, &mut cuts);
        for e in cuts {
            self.event(e);
        }
        let camera = self.last.map_or_else(Pose::default, |l| l.pose.tool_to_camera(self.camera_offset_mm));
        let m = m.camera_to_tool(camera, self.camera_offset_mm);
        self.send(&format!("MOVE {seq} {:.3} {:.3} {:.3}", m.dx_mm, m.dy_mm, m.dtheta_deg))
    }
}

/// A robot that speaks the RAPID protocol, as the module does: for tests and
/// `beadtrack robot-emulator rapid`. Returns the frames served and the final pose.
pub fn emulate_robot(sensor: SocketAddr, start: Pose, max_frames: u64) -> std::io::Result<(u64, Pose)> {
    let stream = TcpStream::connect(sensor)?;
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(Duration::from_secs(30)))?;
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut w = stream;
    let mut pose = start;
    let mut seq = 0;
    while seq < max_frames {
        seq += 1;
        let line = format!("POSE {seq} {:.3} {:.3} {:.3} {:.3}\n", pose.x_mm, pose.y_mm, 300.0, pose.theta_deg);
        debug_assert!(line.len() <= MAX_LINE + 1);
        w.write_all(line.as_bytes())?;
        let mut reply = String::new();
        if reader.read_line(&mut reply)? == 0 {
            break;
        }
        let f: Vec<&str> = reply.split_ascii_whitespace().collect();
        match f.first().copied() {
            Some("MOVE") if f.len() == 5 => {
                let v: Vec<f64> = f[2..].iter().map(|s| s.parse().unwrap_or(0.0)).collect();
                pose = pose.moved(Move::new(v[0], v[1], v[2]));
            }
            Some("HOLD") => {}
            _ => break, // STOP, or anything else: the program ends
        }
    }
    Ok((seq, pose))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_lines_parse_and_bad_ones_are_named() {
        let p = parse_pose("POSE 7 12.5 -3.25 300 -15.5").unwrap();
        assert_eq!((p.seq, p.pose, p.z_mm), (7, Pose::new(12.5, -3.25, -15.5), 300.0));
        for (bad, why) in [
            ("MOVE 1 2 3 4", "expected POSE"),
            ("POSE x 1 2 3 4", "no sequence"),
            ("POSE 1 1 2 3", "rz missing"),
            ("POSE 1 nan 2 3 4", "x missing or not a finite"),
            ("POSE 1 1 2 3 4 5", "more than six"),
        ] {
            let e = parse_pose(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
        assert!(parse_pose(&"POSE 1 ".repeat(20)).unwrap_err().contains("at most 80"));
        assert!(parse_pose("POSE 1 1e9 0 0 0").unwrap_err().contains("out of range"));
        assert!(parse_pose("POSE 1 0 0 0 1000").unwrap_err().contains("out of range"));
    }

    #[test]
    fn a_frame_without_a_move_is_answered_with_hold() {
        let mut link = RapidLink::bind("127.0.0.1:0".parse().unwrap(), Safety::default(), 5.0).unwrap();
        let addr = link.local_addr().unwrap();
        let robot = std::thread::spawn(move || {
            let mut s = TcpStream::connect(addr).unwrap();
            let mut r = BufReader::new(s.try_clone().unwrap());
            s.write_all(b"POSE 1 0 0 300 0\n").unwrap();
            let mut reply = String::new();
            r.read_line(&mut reply).unwrap();
            s.write_all(b"POSE 2 0 0 300 0\n").unwrap();
            reply
        });
        link.current_pose().unwrap();
        // The tracker held: no move; the next frame's read answers the robot first.
        link.current_pose().unwrap();
        assert_eq!(robot.join().unwrap().trim(), "HOLD 1");
    }

    #[test]
    fn the_link_serves_a_robot_and_holds_on_garbage() {
        let mut link = RapidLink::bind("127.0.0.1:0".parse().unwrap(), Safety::default(), 5.0).unwrap();
        let addr = link.local_addr().unwrap();
        let robot = std::thread::spawn(move || {
            let mut s = TcpStream::connect(addr).unwrap();
            let mut r = BufReader::new(s.try_clone().unwrap());
            let mut reply = String::new();
            for garbage in ["HELLO\n".to_string(), format!("{}\n", "x".repeat(200))] {
                s.write_all(garbage.as_bytes()).unwrap();
                reply.clear();
                r.read_line(&mut reply).unwrap();
                assert!(reply.starts_with("HOLD"), "{reply}");
            }
            s.write_all(b"POSE 1 10 20 300 0\n").unwrap();
            reply.clear();
            r.read_line(&mut reply).unwrap();
            reply
        });
        assert_eq!(link.current_pose().unwrap(), Pose::new(10.0, 20.0, 0.0));
        link.send_move(Move::new(30.0, 40.0, 0.0)).unwrap();
        let reply = robot.join().unwrap();
        // 50 mm asked, 10 mm allowed: shortened along its direction.
        assert_eq!(reply.trim(), "MOVE 1 6.000 8.000 0.000");
        assert_eq!(link.malformed, 2);
        let kinds: Vec<&str> = link.take_events().iter().map(|e| e.kind).collect();
        assert_eq!(kinds, ["malformed", "malformed", "clamped"]);
    }

    #[test]
    fn a_camera_off_the_tool_point_is_reported_and_moved_as_the_camera() {
        let mut link = RapidLink::bind("127.0.0.1:0".parse().unwrap(), Safety::default(), 5.0)
            .unwrap()
            .with_camera_offset([0.0, 45.0]);
        let addr = link.local_addr().unwrap();
        let robot = std::thread::spawn(move || {
            let mut s = TcpStream::connect(addr).unwrap();
            let mut r = BufReader::new(s.try_clone().unwrap());
            s.write_all(b"POSE 1 10 20 300 90\n").unwrap();
            let mut reply = String::new();
            r.read_line(&mut reply).unwrap();
            reply
        });
        // At 90 degrees the image centre is 45 mm along -x of the tool point.
        let p = link.current_pose().unwrap();
        assert!((p.x_mm - -35.0).abs() < 1e-9 && (p.y_mm - 20.0).abs() < 1e-9 && p.theta_deg == 90.0, "{p:?}");
        // Turning the camera 2 degrees about its own centre swings the tool
        // point round it: the tool moves by 45 mm x (sin 92 - sin 90, cos 90 - cos 92).
        link.send_move(Move::new(0.0, 0.0, 2.0)).unwrap();
        let f: Vec<f64> = robot.join().unwrap().split_whitespace().skip(2).map(|v| v.parse().unwrap()).collect();
        let a = 92f64.to_radians();
        let want = [45.0 * (a.sin() - 1.0), -45.0 * a.cos(), 2.0];
        assert!(f.iter().zip(want).all(|(g, w)| (g - w).abs() < 2e-3), "{f:?} against {want:?}");
    }
}
