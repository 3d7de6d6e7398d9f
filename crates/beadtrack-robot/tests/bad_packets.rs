//! Hostile and broken robot packets, one test per entry of docs/bad-input.md ("Robot packets").
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use beadtrack_core::{Move, Pose, RobotError, RobotLink};
use beadtrack_robot::Safety;
use beadtrack_robot::egm::proto::{EgmCartesian, EgmFeedBack, EgmHeader, EgmPose, EgmQuaternion, EgmRobot};
use beadtrack_robot::egm::{Egm, EgmMode};
use beadtrack_robot::link::{Packet, Protocol};
use beadtrack_robot::rapid::RapidLink;
use beadtrack_robot::rsi::{Rsi, RsiConfig};
use prost::Message;

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

// ---- EGM ----

const IDENTITY: EgmQuaternion = EgmQuaternion { u0: 1.0, u1: 0.0, u2: 0.0, u3: 0.0 };

fn cartesian(x: f64, y: f64, z: f64) -> EgmCartesian {
    EgmCartesian { x, y, z }
}

/// An `EgmRobot` with a header seqno of 1 and the feedback pose `pos`, `orient`.
fn egm_packet(pos: Option<EgmCartesian>, orient: Option<EgmQuaternion>) -> EgmRobot {
    EgmRobot {
        header: Some(EgmHeader { seqno: Some(1), ..Default::default() }),
        feed_back: Some(EgmFeedBack { cartesian: Some(EgmPose { pos, orient, euler: None }), ..Default::default() }),
        ..Default::default()
    }
}

fn decode_egm(bytes: &[u8]) -> Result<Packet, String> {
    Egm::new(EgmMode::PoseGuidance).decode(bytes)
}

fn egm_error(robot: &EgmRobot) -> String {
    decode_egm(&robot.encode_to_vec()).unwrap_err()
}

#[test]
fn an_egm_packet_without_feedback_pose_or_orientation_is_refused() {
    // The complete packet is accepted: what follows fails on the part left out only.
    let good = egm_packet(Some(cartesian(10.0, 20.0, 300.0)), Some(IDENTITY));
    assert_eq!(decode_egm(&good.encode_to_vec()).unwrap().seq, 1);

    let header = Some(EgmHeader { seqno: Some(1), ..Default::default() });
    let no_feedback = EgmRobot { header, ..Default::default() };
    let no_cartesian = EgmRobot { header, feed_back: Some(EgmFeedBack::default()), ..Default::default() };
    for robot in [no_feedback, no_cartesian] {
        let e = egm_error(&robot);
        assert!(e.contains("EgmRobot without feedBack.cartesian"), "{e}");
    }

    let e = egm_error(&egm_packet(None, Some(IDENTITY)));
    assert!(e.contains("feedBack.cartesian without pos"), "{e}");

    let e = egm_error(&egm_packet(Some(cartesian(10.0, 20.0, 300.0)), None));
    assert!(e.contains("feedBack.cartesian without orient"), "{e}");
}

#[test]
fn an_egm_pose_that_is_not_finite_far_or_not_a_rotation_is_refused() {
    for pos in [cartesian(f64::NAN, 0.0, 300.0), cartesian(0.0, f64::INFINITY, 300.0)] {
        let e = egm_error(&egm_packet(Some(pos), Some(IDENTITY)));
        assert!(e.contains("non-finite pose ["), "{e}");
    }
    let nan_orient = EgmQuaternion { u3: f64::NAN, ..IDENTITY };
    let e = egm_error(&egm_packet(Some(cartesian(0.0, 0.0, 300.0)), Some(nan_orient)));
    assert!(e.contains("non-finite pose ["), "{e}");

    // 2e5 mm is 200 m; 100 m itself is still accepted.
    for pos in [cartesian(2e5, 0.0, 300.0), cartesian(0.0, 0.0, -2e5)] {
        let e = egm_error(&egm_packet(Some(pos), Some(IDENTITY)));
        assert!(e.contains("mm is more than 100 m from the base"), "{e}");
        assert!(e.contains("200000"), "{e}");
    }
    assert!(decode_egm(&egm_packet(Some(cartesian(1e5, -1e5, 300.0)), Some(IDENTITY)).encode_to_vec()).is_ok());

    let zero = EgmQuaternion { u0: 0.0, u1: 0.0, u2: 0.0, u3: 0.0 };
    let e = egm_error(&egm_packet(Some(cartesian(0.0, 0.0, 300.0)), Some(zero)));
    assert!(e.contains("orientation quaternion of norm 0.000 is not a rotation"), "{e}");
    let big = EgmQuaternion { u0: 2.0, u1: 2.0, u2: 2.0, u3: 2.0 };
    let e = egm_error(&egm_packet(Some(cartesian(0.0, 0.0, 300.0)), Some(big)));
    assert!(e.contains("orientation quaternion of norm 4.000 is not a rotation"), "{e}");
}

/// A length-delimited protobuf field (wire type 2) with tag `tag` (< 16) and a body under 128 bytes.
fn delimited(tag: u8, body: &[u8]) -> Vec<u8> {
    assert!(tag < 16 && body.len() < 128);
    let mut out = vec![(tag << 3) | 2, u8::try_from(body.len()).unwrap()];
    out.extend_from_slice(body);
    out
}

/// A known gap (docs/robot.md): `EgmCartesian.x` is proto2 `required`, which
/// prost does not enforce; prost generates a plain `f64`, so a packet without
/// it cannot be built from the types and is written byte by byte here.
#[test]
fn an_egm_packet_missing_a_required_field_reads_it_as_zero() {
    // EgmCartesian with y (tag 2) and z (tag 3) only: doubles are wire type 1, 8 bytes little-endian.
    let mut pos = vec![(2u8 << 3) | 1];
    pos.extend_from_slice(&20.0f64.to_le_bytes());
    pos.push((3 << 3) | 1);
    pos.extend_from_slice(&300.0f64.to_le_bytes());
    // The same with x = 0 is what prost writes: it always encodes a required field, so
    // the bytes above differ from a real x = 0 by the x field only.
    let mut with_x = vec![(1u8 << 3) | 1];
    with_x.extend_from_slice(&0.0f64.to_le_bytes());
    with_x.extend_from_slice(&pos);
    assert_eq!(cartesian(0.0, 20.0, 300.0).encode_to_vec(), with_x);

    // EgmPose { pos = 1, orient = 2 }, in EgmFeedBack.cartesian = 2, in EgmRobot.feedBack = 2.
    let pose = [delimited(1, &pos), delimited(2, &IDENTITY.encode_to_vec())].concat();
    let feedback = delimited(2, &pose);
    let header = EgmHeader { seqno: Some(7), ..Default::default() }.encode_to_vec();
    let bytes = [delimited(1, &header), delimited(2, &feedback)].concat();

    // prost reads the packet and leaves x at its default.
    let robot = EgmRobot::decode(&bytes[..]).unwrap();
    let got = robot.feed_back.unwrap().cartesian.unwrap();
    assert_eq!(got.pos, Some(cartesian(0.0, 20.0, 300.0)));
    assert_eq!(got.orient, Some(IDENTITY));

    // And the link accepts it: x reads as 0.
    let p = decode_egm(&bytes).unwrap();
    assert_eq!(p.seq, 7);
    assert_eq!((p.pose.pos_mm.x, p.pose.pos_mm.y, p.pose.pos_mm.z), (0.0, 20.0, 300.0));
}

// ---- RSI ----

const RIST: &str = r#"<RIst X="1" Y="2" Z="300" A="0" B="0" C="0" />"#;

fn decode_rsi(xml: &str) -> Result<Packet, String> {
    Rsi::new(RsiConfig::default(), 0.2).decode(xml.as_bytes())
}

/// A valid `<Rob>` packet with `levels` elements nested inside it after the pose and the stamp.
fn nested(levels: usize) -> String {
    format!(r#"<Rob Type="KUKA">{RIST}<IPOC>123456</IPOC>{}{}</Rob>"#, "<a>".repeat(levels), "</a>".repeat(levels))
}

#[test]
fn rsi_xml_nested_too_deep_inside_rob_is_refused() {
    // <Rob> is depth 1 and the limit is 16: 15 levels inside it are accepted, 16 are not.
    assert_eq!(decode_rsi(&nested(15)).unwrap().seq, 123_456);
    for levels in [16, 20] {
        let e = decode_rsi(&nested(levels)).unwrap_err();
        assert!(e.contains("elements nested too deep"), "{levels}: {e}");
    }
}

#[test]
fn an_rsi_pose_out_of_range_is_refused() {
    let rob = |rist: &str| format!(r#"<Rob Type="KUKA">{rist}<IPOC>123456</IPOC></Rob>"#);
    for rist in [
        r#"<RIst X="2e5" Y="0" Z="300" A="0" B="0" C="0" />"#,
        r#"<RIst X="0" Y="0" Z="-2e5" A="0" B="0" C="0" />"#,
        r#"<RIst X="0" Y="0" Z="300" A="1000" B="0" C="0" />"#,
        r#"<RIst X="0" Y="0" Z="300" A="0" B="0" C="-721" />"#,
    ] {
        let e = decode_rsi(&rob(rist)).unwrap_err();
        assert!(e.contains("<RIst>: [") && e.contains("is out of range (100 m, 720 degrees)"), "{rist}: {e}");
    }
    // The limits themselves are accepted.
    let edge = rob(r#"<RIst X="1e5" Y="-1e5" Z="300" A="720" B="-720" C="0" />"#);
    assert!(decode_rsi(&edge).is_ok(), "{edge}");
}

// ---- RAPID ----

/// A RAPID link on loopback: 2 s to connect, and 2 s reads (10 × `link_lost_s`).
fn rapid_link() -> RapidLink {
    let safety = Safety { link_lost_s: 0.2, ..Safety::default() };
    RapidLink::bind(loopback(), safety, 2.0).unwrap()
}

/// The robot's side of a connection to `addr`, with 2 s reads.
fn robot_side(addr: SocketAddr) -> (BufReader<TcpStream>, TcpStream) {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    (BufReader::new(s.try_clone().unwrap()), s)
}

/// One line from the link, without its line end; empty at the end of the stream.
fn reply(r: &mut BufReader<TcpStream>) -> String {
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    line.trim_end().to_string()
}

#[test]
fn a_rapid_line_that_is_not_utf8_is_held() {
    let mut link = rapid_link();
    let addr = link.local_addr().unwrap();
    let robot = std::thread::spawn(move || {
        let (mut r, mut w) = robot_side(addr);
        w.write_all(b"\xff\xfe\n").unwrap();
        let held = reply(&mut r);
        w.write_all(b"POSE 1 10 20 300 0\n").unwrap();
        held
    });
    assert_eq!(link.current_pose().unwrap(), Pose::new(10.0, 20.0, 0.0));
    assert_eq!(robot.join().unwrap(), "HOLD 0");
    assert_eq!((link.malformed, link.frames), (1, 1));
    let events = link.take_events();
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0].kind, "malformed");
    assert!(events[0].message.contains("a line that is not ASCII: held"), "{events:?}");
}

#[test]
fn a_hundred_malformed_rapid_lines_stop_the_link() {
    // 99 in a row are held, and a good line after them is served.
    let mut link = rapid_link();
    let addr = link.local_addr().unwrap();
    let robot = std::thread::spawn(move || {
        let (mut r, mut w) = robot_side(addr);
        w.write_all(format!("{}POSE 1 0 0 300 0\n", "garbage\n".repeat(99)).as_bytes()).unwrap();
        (0..99).map(|_| reply(&mut r)).collect::<Vec<_>>()
    });
    assert_eq!(link.current_pose().unwrap(), Pose::new(0.0, 0.0, 0.0));
    let replies = robot.join().unwrap();
    assert!(replies.iter().all(|l| l == "HOLD 0"), "{replies:?}");
    assert_eq!(link.malformed, 99);

    // The 100th stops the robot and the run.
    let mut link = rapid_link();
    let addr = link.local_addr().unwrap();
    let robot = std::thread::spawn(move || {
        let (mut r, mut w) = robot_side(addr);
        w.write_all("garbage\n".repeat(100).as_bytes()).unwrap();
        let mut replies = Vec::new();
        loop {
            let line = reply(&mut r);
            let last = line.is_empty() || line.starts_with("STOP");
            replies.push(line);
            if last {
                break replies;
            }
        }
    });
    let e = link.current_pose().unwrap_err();
    assert!(matches!(e, RobotError::Link(_)), "{e:?}");
    assert!(e.to_string().contains("100 malformed lines in a row from the robot: stopped"), "{e}");
    let replies = robot.join().unwrap();
    assert_eq!(replies.len(), 100, "{replies:?}");
    assert!(replies[..99].iter().all(|l| l == "HOLD 0"), "{replies:?}");
    assert_eq!(replies[99], "STOP 0 malformed");
    assert_eq!(link.malformed, 100);
    let events = link.take_events();
    assert_eq!(events.len(), 100);
    assert!(events.iter().all(|e| e.kind == "malformed"), "{events:?}");
    assert!(events[0].message.contains("`garbage`: expected POSE"), "{events:?}");
}

#[test]
fn a_rapid_robot_that_closes_the_connection_stops_the_run() {
    // A robot that connects and closes at once, before any line.
    let mut link = rapid_link();
    drop(TcpStream::connect(link.local_addr().unwrap()).unwrap());
    let e = link.current_pose().unwrap_err();
    assert!(matches!(e, RobotError::Link(_)), "{e:?}");
    assert!(e.to_string().contains("the robot closed the RAPID connection"), "{e}");

    // A robot that is served one frame, then closes.
    let mut link = rapid_link();
    let addr = link.local_addr().unwrap();
    let robot = std::thread::spawn(move || {
        let (mut r, mut w) = robot_side(addr);
        w.write_all(b"POSE 1 0 0 300 0\n").unwrap();
        reply(&mut r)
        // The program ends here: both halves of the socket are dropped.
    });
    link.current_pose().unwrap();
    link.send_move(Move::new(1.0, 0.0, 0.0)).unwrap();
    assert_eq!(robot.join().unwrap(), "MOVE 1 1.000 0.000 0.000");
    let e = link.current_pose().unwrap_err();
    assert!(e.to_string().contains("the robot closed the RAPID connection"), "{e}");
    assert_eq!(link.malformed, 0);
}

#[test]
fn a_nan_move_is_never_sent_over_rapid() {
    let mut link = rapid_link();
    let addr = link.local_addr().unwrap();
    let robot = std::thread::spawn(move || {
        let (mut r, mut w) = robot_side(addr);
        w.write_all(b"POSE 1 0 0 300 0\n").unwrap();
        let first = reply(&mut r);
        // HOLD: the robot stays and asks again.
        w.write_all(b"POSE 2 0 0 300 0\n").unwrap();
        let second = reply(&mut r);
        [first, second]
    });
    link.current_pose().unwrap();
    let e = link.send_move(Move::new(f64::NAN, 0.0, 0.0)).unwrap_err();
    assert!(matches!(e, RobotError::NonFinite(_)), "{e:?}");
    assert!(e.to_string().contains("non-finite"), "{e}");
    // The link goes on: the next frame is read without a second answer, and a good move is sent.
    link.current_pose().unwrap();
    link.send_move(Move::new(1.0, 0.0, 0.0)).unwrap();
    let [held, moved] = robot.join().unwrap();
    assert_eq!(held, "HOLD 1");
    assert_eq!(moved, "MOVE 2 1.000 0.000 0.000");
    let events = link.take_events();
    let kinds: Vec<&str> = events.iter().map(|e| e.kind).collect();
    assert_eq!(kinds, ["rejected"], "{events:?}");
    assert!(events[0].message.contains("is not finite: refused, holding"), "{events:?}");
}

// ---- Replies to the emulator ----

/// A sensor that answers the emulated RSI controller badly: a reply echoing
/// an IPOC it was never sent, or XML that is not a `<Sen>`, by turns. The
/// emulator counts each and applies none.
#[test]
fn wrong_echoes_and_broken_replies_to_the_emulator_are_counted() {
    use beadtrack_robot::emulator::{self, EmulatorConfig, RobotProgram};
    use beadtrack_robot::rsi::RsiController;
    let sensor = std::net::UdpSocket::bind(loopback()).unwrap();
    sensor.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
    let addr = sensor.local_addr().unwrap();
    let answering = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let mut k = 0u32;
        while let Ok((n, from)) = sensor.recv_from(&mut buf) {
            let text = String::from_utf8_lossy(&buf[..n]);
            let Some(ipoc) = text.split("<IPOC>").nth(1).and_then(|t| t.split('<').next()?.parse::<u64>().ok()) else {
                continue;
            };
            k += 1;
            let reply = if k.is_multiple_of(2) {
                format!(
                    "<Sen Type=\"ImFree\"><EStr>x</EStr><RKorr X=\"0\" Y=\"0\" Z=\"0\" A=\"0\" B=\"0\" C=\"0\" /><IPOC>{}</IPOC></Sen>",
                    ipoc + 4000
                )
            } else {
                "<Sen Type=\"ImFree\"><RKorr X=\"1\"/>".to_string()
            };
            sensor.send_to(reply.as_bytes(), from).unwrap();
        }
    });
    let config = EmulatorConfig {
        listen: loopback(),
        sensor: addr,
        cycle_s: 0.004,
        cycles: Some(60),
        program: RobotProgram::default(),
        cell: beadtrack_robot::Cell::default(),
        faults: Default::default(),
        quit_when_silent_s: None,
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let report = emulator::run(&config, &mut RsiController::new(RsiConfig::default(), 4), &stop).unwrap();
    answering.join().unwrap();
    assert_eq!(report.cycles, 60);
    assert!(report.wrong_echo >= 20 && report.malformed >= 20, "{report:?}");
    // Nothing it refused moved the robot.
    let (end, start) = (report.final_pose, RobotProgram::default().start);
    assert!((end.x_mm - start.x_mm).abs() < 1e-9 && (end.y_mm - start.y_mm).abs() < 1e-9, "{report:?}");
}
