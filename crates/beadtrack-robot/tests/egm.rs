//! The EGM link against the EGM controller emulator on loopback, with and
//! without injected faults.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::thread::JoinHandle;

use beadtrack_core::{Move, Pose, RobotLink};
use beadtrack_robot::egm::{Egm, EgmMode};
use beadtrack_robot::emulator::{self, EgmController, EmulatorConfig, EmulatorReport, Faults, RobotProgram};
use beadtrack_robot::{LinkConfig, Mode, StreamLink};

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn start(
    mode: Mode,
    faults: Faults,
    cycles: u64,
    program: RobotProgram,
) -> (StreamLink, JoinHandle<EmulatorReport>, Arc<AtomicBool>) {
    let egm = if mode == Mode::Path { EgmMode::PathCorrection } else { EgmMode::PoseGuidance };
    let link = StreamLink::bind(loopback(), mode, LinkConfig::default(), Egm::new(egm)).unwrap();
    let config = EmulatorConfig {
        listen: loopback(),
        sensor: link.local_addr(),
        cycle_s: 0.004,
        cycles: Some(cycles),
        program,
        cell: Default::default(),
        faults,
        quit_when_silent_s: None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let emu = std::thread::spawn(move || {
        let mut c = EgmController { path: mode == Mode::Path };
        emulator::run(&config, &mut c, &s).unwrap()
    });
    (link, emu, stop)
}

fn square(link: &mut StreamLink) -> Pose {
    let mut pose = link.current_pose().unwrap();
    for m in
        [Move::new(3.0, 0.0, 0.0), Move::new(0.0, 2.0, 10.0), Move::new(-1.5, -0.5, -10.0), Move::new(0.25, 0.25, 0.0)]
    {
        link.send_move(m).unwrap();
        let next = link.current_pose().unwrap();
        let want = pose.moved(m);
        assert!((next.x_mm - want.x_mm).abs() < 0.03 && (next.y_mm - want.y_mm).abs() < 0.03, "{next:?} vs {want:?}");
        pose = next;
    }
    pose
}

#[test]
fn pose_guidance_reaches_each_target_and_answers_every_cycle() {
    let program = RobotProgram { start: Pose::new(10.0, 20.0, 0.0), ..Default::default() };
    let (mut link, emu, stop) = start(Mode::Pose, Faults::default(), 400, program);
    let end = square(&mut link);
    // Each move starts from the settled pose, within 0.02 mm of its target.
    assert!((end.x_mm - 11.75).abs() < 0.08 && (end.y_mm - 21.75).abs() < 0.08, "{end:?}");
    let report = emu.join().unwrap();
    drop(stop);
    let stats = link.stats();
    eprintln!("{stats:?}");
    assert_eq!(report.cycles, 400);
    // Every cycle answered, not every one in time: a link that stopped
    // answering would miss nearly all of them. The timing itself is
    // `beadtrack bench`'s (the link's packet-to-reply p99): on the shared
    // 2-core machine the emulator's own sleeps overshoot, and 4 to 7 % of
    // cycles were counted missed on an idle machine (1 % failed CI).
    assert!(report.missing * 4 <= report.cycles && report.late * 4 <= report.cycles, "{report:?}");
    assert_eq!(report.malformed, 0, "{report:?}");
    assert_eq!(stats.replies, stats.packets);
    assert!(stats.packets >= 399, "{stats:?}");
    assert!(stats.latency.p99_us < 1000, "{stats:?}");
    // The per-cycle clamp: 50 mm/s at 4 ms is 0.2 mm a cycle.
    assert!(report.max_step_mm <= 0.2 + 1e-9, "{report:?}");
}

#[test]
fn path_correction_moves_sideways_within_the_cap() {
    let program =
        RobotProgram { start: Pose::new(0.0, 0.0, 0.0), path: true, path_speed_mm_s: 20.0, ..Default::default() };
    let (mut link, emu, _stop) = start(Mode::Path, Faults::default(), 300, program);
    let p = link.current_pose().unwrap();
    // Ask for 2 mm to the left, then 9 mm (beyond the 5 mm cap).
    link.send_move(Move::new(1.0, 2.0, 0.0)).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(400));
    let q = link.current_pose().unwrap();
    assert!((q.y_mm - p.y_mm - 2.0).abs() < 0.05, "{q:?}");
    assert!(q.x_mm > p.x_mm + 5.0, "the program advances on its own: {q:?}");
    link.send_move(Move::new(0.0, 7.0, 0.0)).unwrap();
    let report = emu.join().unwrap();
    assert!(report.max_lateral_mm <= 5.0 + 1e-9 && report.max_lateral_mm > 4.9, "{report:?}");
    // As above: answered, with the timing left to `beadtrack bench`.
    assert!(report.missing * 4 <= report.cycles && report.late * 4 <= report.cycles, "{report:?}");
    assert!(link.take_events().iter().any(|e| e.kind == "capped"));
}

#[test]
fn faults_leave_the_link_answering_and_logged() {
    let faults = Faults {
        drop: 0.2,
        duplicate: 0.1,
        reorder: 0.1,
        garbage: 0.1,
        restart_at: Some(150),
        seed: 7,
        ..Default::default()
    };
    let program = RobotProgram { start: Pose::new(0.0, 0.0, 0.0), ..Default::default() };
    let (mut link, emu, _stop) = start(Mode::Pose, faults, 500, program);
    square(&mut link);
    let report = emu.join().unwrap();
    let stats = link.stats();
    let events = link.take_events();
    assert!(stats.malformed > 10 && stats.stale > 5 && stats.skipped > 20 && stats.restarts == 1, "{stats:?}");
    assert!(events.iter().any(|e| e.kind == "malformed") && events.iter().any(|e| e.kind == "restart"));
    // Every packet that arrived was answered; only lost ones went without.
    assert_eq!(stats.replies, stats.packets);
    assert_eq!(report.non_finite, 0);
    assert!(report.max_step_mm <= 0.2 + 1e-9, "{report:?}");
}

#[test]
fn a_silent_controller_is_a_lost_link_and_a_clean_error() {
    let faults = Faults { silent_after: Some(100), ..Default::default() };
    let program = RobotProgram { start: Pose::new(0.0, 0.0, 0.0), ..Default::default() };
    let (mut link, emu, _stop) = start(Mode::Pose, faults, 700, program);
    link.current_pose().unwrap();
    emu.join().unwrap();
    let e = link.current_pose().unwrap_err().to_string();
    assert!(e.contains("lost") || e.contains("stopped"), "{e}");
    assert!(link.take_events().iter().any(|e| e.kind == "lost"));
}

#[test]
fn non_finite_moves_are_refused_and_the_robot_holds() {
    let program = RobotProgram { start: Pose::new(0.0, 0.0, 0.0), ..Default::default() };
    let (mut link, emu, _stop) = start(Mode::Pose, Faults::default(), 150, program);
    link.current_pose().unwrap();
    assert!(link.send_move(Move::new(f64::NAN, 0.0, 0.0)).is_err());
    let report = emu.join().unwrap();
    assert!(report.final_pose.x_mm.abs() < 1e-9 && report.non_finite == 0, "{report:?}");
    let ev = link.take_events();
    assert!(ev.iter().any(|e| e.kind == "rejected"), "{ev:?}");
}
