//! Hostile and broken packets, for each streaming protocol: the link counts
//! and logs them, never answers them, and keeps answering the good ones.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use beadtrack_core::{Move, Pose, RobotLink};
use beadtrack_robot::egm::{Egm, EgmMode};
use beadtrack_robot::emulator::{self, ControllerProtocol, EgmController, EmulatorConfig, Faults, RobotProgram};
use beadtrack_robot::rsi::{Rsi, RsiConfig, RsiController};
use beadtrack_robot::{Cell, LinkConfig, Mode, Safety, StreamLink};

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

struct Case {
    name: &'static str,
    link: StreamLink,
    controller: Box<dyn ControllerProtocol>,
    broken: Vec<(&'static str, Vec<u8>)>,
}

fn cases() -> Vec<Case> {
    let cfg = LinkConfig { safety: Safety { watchdog_cycles: 25, ..Safety::default() }, ..LinkConfig::default() };
    let mut egm = EgmController { path: false };
    let good = egm.robot_packet(1, 0, &Cell::default().to_base(Pose::default()), true);
    let mut rsi = RsiController::new(RsiConfig::default(), 4);
    let good_rsi = rsi.robot_packet(1, 0, &Cell::default().to_base(Pose::default()), true);
    vec![
        Case {
            name: "egm",
            link: StreamLink::bind(loopback(), Mode::Pose, cfg.clone(), Egm::new(EgmMode::PoseGuidance)).unwrap(),
            controller: Box::new(EgmController { path: false }),
            broken: vec![
                ("truncated protobuf", good[..good.len() / 2].to_vec()),
                ("empty", Vec::new()),
                ("oversized", vec![0x0a; 9000]),
                ("not protobuf", b"<Rob/>".to_vec()),
            ],
        },
        Case {
            name: "rsi",
            link: StreamLink::bind(loopback(), Mode::Pose, cfg, Rsi::new(RsiConfig::default(), 0.2)).unwrap(),
            controller: Box::new(RsiController::new(RsiConfig::default(), 4)),
            broken: vec![
                ("truncated XML", good_rsi[..good_rsi.len() / 2].to_vec()),
                ("invalid XML", b"<Rob><RIst X=1></Rob>".to_vec()),
                (
                    "no IPOC",
                    b"<Rob Type=\"KUKA\"><RIst X=\"0\" Y=\"0\" Z=\"0\" A=\"0\" B=\"0\" C=\"0\"/></Rob>".to_vec(),
                ),
                (
                    "NaN pose",
                    b"<Rob><RIst X=\"NaN\" Y=\"0\" Z=\"0\" A=\"0\" B=\"0\" C=\"0\"/><IPOC>9</IPOC></Rob>".to_vec(),
                ),
                ("oversized", format!("<Rob>{}</Rob>", " ".repeat(9000)).into_bytes()),
                ("deep", "<a>".repeat(500).into_bytes()),
            ],
        },
    ]
}

#[test]
fn broken_packets_are_counted_logged_and_not_answered() {
    for mut case in cases() {
        let sock = UdpSocket::bind(loopback()).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        let to = case.link.local_addr();
        let mut buf = [0u8; 4096];
        let mut seq = 0;
        let name = case.name;
        let mut good = |sock: &UdpSocket, c: &mut Box<dyn ControllerProtocol>| {
            let mut buf = [0u8; 4096];
            seq += 1;
            let p = c.robot_packet(seq, 0, &Cell::default().to_base(Pose::default()), true);
            sock.send_to(&p, to).unwrap();
            let n = sock.recv(&mut buf).unwrap_or_else(|e| panic!("{name}: no reply to a good packet: {e}"));
            c.parse_reply(&buf[..n]).unwrap_or_else(|e| panic!("{name}: bad reply: {e}"))
        };
        good(&sock, &mut case.controller);
        // Another host (127.0.0.2 is loopback too) is not the controller: ignored.
        let other = UdpSocket::bind("127.0.0.2:0").unwrap();
        other.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        let p = case.controller.robot_packet(99, 0, &Cell::default().to_base(Pose::new(50.0, 0.0, 0.0)), true);
        other.send_to(&p, to).unwrap();
        assert!(other.recv(&mut buf).is_err(), "{}: answered a foreign host", case.name);
        for (what, bytes) in &case.broken {
            sock.send_to(bytes, to).unwrap();
            assert!(sock.recv(&mut buf).is_err(), "{}: answered a {what} packet", case.name);
        }
        good(&sock, &mut case.controller);
        // The link counts a reply just after sending it.
        std::thread::sleep(Duration::from_millis(20));
        let stats = case.link.stats();
        assert_eq!(stats.malformed, case.broken.len() as u64, "{}: {stats:?}", case.name);
        assert_eq!(stats.replies, 2, "{}", case.name);
        assert_eq!(stats.foreign, 1, "{}", case.name);
        let events = case.link.take_events();
        assert_eq!(
            events.iter().filter(|e| e.kind == "malformed").count(),
            case.broken.len(),
            "{}: {events:?}",
            case.name
        );
    }
}

#[test]
fn a_slow_tracker_makes_the_link_hold_and_say_so() {
    for mut case in cases() {
        let config = EmulatorConfig {
            listen: loopback(),
            sensor: case.link.local_addr(),
            cycle_s: 0.004,
            cycles: Some(150),
            program: RobotProgram::default(),
            cell: Cell::default(),
            faults: Faults::default(),
            quit_when_silent_s: None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let emu = std::thread::spawn(move || emulator::run(&config, case.controller.as_mut(), &stop).unwrap());
        case.link.current_pose().unwrap();
        // One command, then a tracker that goes quiet for longer than the watchdog.
        case.link.send_move(Move::new(5.0, 0.0, 0.0)).unwrap();
        let report = emu.join().unwrap();
        let stats = case.link.stats();
        assert!(stats.held_cycles > 50, "{}: {stats:?}", case.name);
        assert!(case.link.take_events().iter().any(|e| e.kind == "watchdog"), "{}", case.name);
        // It corrected towards the target, then held: never past it.
        assert!(report.final_pose.x_mm > 0.5 && report.final_pose.x_mm <= 5.0 + 1e-6, "{}: {report:?}", case.name);
        // The link answers through the hold. A link that fell silent would miss
        // every cycle after the command (about 140 of 150); a reply late on
        // this shared 2-core machine now and then is not what is tested
        // (8 of 150 were seen on an idle machine; the timing is `beadtrack
        // bench`'s).
        assert!(report.missing * 4 <= report.cycles && report.non_finite == 0, "{}: {report:?}", case.name);
    }
}

#[test]
fn rsi_survives_loss_silence_and_a_restarted_ipoc() {
    let link =
        StreamLink::bind(loopback(), Mode::Pose, LinkConfig::default(), Rsi::new(RsiConfig::default(), 0.2)).unwrap();
    let config = EmulatorConfig {
        listen: loopback(),
        sensor: link.local_addr(),
        cycle_s: 0.004,
        cycles: Some(400),
        program: RobotProgram::default(),
        cell: Cell::default(),
        faults: Faults {
            drop: 0.2,
            duplicate: 0.1,
            reorder: 0.1,
            restart_at: Some(200),
            silent_after: Some(330),
            seed: 3,
            ..Faults::default()
        },
        quit_when_silent_s: None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let mut c = RsiController::new(RsiConfig::default(), 4);
    let report = emulator::run(&config, &mut c, &stop).unwrap();
    std::thread::sleep(Duration::from_millis(1200));
    let stats = link.stats();
    let events = link.take_events();
    assert_eq!(stats.restarts, 1, "{stats:?}");
    assert!(stats.stale > 0 && stats.skipped > 0, "{stats:?}");
    assert!(events.iter().any(|e| e.kind == "lost"), "{events:?}");
    assert_eq!((report.wrong_echo, report.malformed, report.non_finite), (0, 0, 0), "{report:?}");
}

/// With `[robot] controller` set, another host is ignored and counted even
/// when it speaks first (it would otherwise be taken as the controller).
#[test]
fn packets_from_another_address_are_ignored_and_counted() {
    let cfg = LinkConfig { controller: Some("127.0.0.1".parse().unwrap()), ..LinkConfig::default() };
    let link = StreamLink::bind(loopback(), Mode::Pose, cfg, Egm::new(EgmMode::PoseGuidance)).unwrap();
    let to = link.local_addr();
    let mut egm = EgmController { path: false };
    let mut buf = [0u8; 4096];
    let other = UdpSocket::bind("127.0.0.2:0").unwrap();
    other.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    for seq in 1..=3 {
        other.send_to(&egm.robot_packet(seq, 0, &Cell::default().to_base(Pose::default()), true), to).unwrap();
        assert!(other.recv(&mut buf).is_err(), "answered the foreign host");
    }
    let sock = UdpSocket::bind(loopback()).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
    sock.send_to(&egm.robot_packet(4, 0, &Cell::default().to_base(Pose::default()), true), to).unwrap();
    let n = sock.recv(&mut buf).expect("the configured controller is answered");
    egm.parse_reply(&buf[..n]).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let stats = link.stats();
    assert_eq!((stats.foreign, stats.replies), (3, 1), "{stats:?}");
}

/// The RAPID link closes a connection from another address than the
/// configured controller, counts it, and goes on waiting.
#[test]
fn a_rapid_connection_from_another_address_is_closed_and_counted() {
    use std::io::Read;
    let link = beadtrack_robot::rapid::RapidLink::bind(loopback(), Safety::default(), 0.5).unwrap();
    let mut link = link.only_from(Some("127.0.0.2".parse().unwrap()));
    let addr = link.local_addr().unwrap();
    let client = std::thread::spawn(move || {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut b = [0u8; 16];
        // Closed by the link: end of stream (or a reset), not a command.
        !matches!(s.read(&mut b), Ok(n) if n > 0)
    });
    let e = link.current_pose().unwrap_err();
    assert!(e.to_string().contains("no RAPID connection"), "{e}");
    assert!(client.join().unwrap(), "the foreign connection was served");
    assert_eq!(link.foreign, 1);
    assert!(link.take_events().iter().any(|e| e.kind == "foreign"));
}
