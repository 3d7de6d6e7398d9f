//! The beadtrack tracker in closed loop on simulated plates (issue #5):
//! gaps, lost beads, plate edges and several beads. The simulator knows the
//! truth; the tracker does not.

use std::sync::atomic::AtomicBool;

use beadtrack_core::{AnyFrame, Pose, RobotLink};
use beadtrack_sim::{Scenario, SimRobot, Simulator};
use beadtrack_track::run::{FrameSource, Step, run_loop};
use beadtrack_track::{BeadConfig, BeadPolicy, BeadTracker, Calibration, StopReason};
use beadtrack_vision::{DetectConfig, Detector};

struct Sim<'a>(&'a mut Simulator, u64);

impl FrameSource for Sim<'_> {
    fn capture(&mut self, pose: Pose, index: u64) -> Result<AnyFrame, beadtrack_track::run::CaptureError> {
        Ok(AnyFrame::U16(self.0.render(pose, self.1, index)))
    }
}

/// A run's steps with the ground truth at each pose, and how it stopped.
fn run(toml: &str, cfg: BeadConfig, seed: u64) -> (Vec<(Step, beadtrack_sim::GroundTruth)>, StopReason, Simulator) {
    let sc = Scenario::from_toml(toml, "test").expect("scenario");
    let mut sim = Simulator::new(sc.clone());
    let start = sim.start_pose(seed);
    let mut robot = SimRobot::new(&sc, start, seed);
    // The shipped job config's detection section (crop off the lamp side).
    let job: toml::Table = toml::from_str(include_str!("../../../configs/track.toml")).expect("configs/track.toml");
    let detect: DetectConfig = job["detect"].clone().try_into().expect("[detect]");
    let mut detector = Detector::new(cfg.detect_config(&detect)).expect("detector");
    let mut tracker = BeadTracker::new(cfg, Calibration::with_scale(sc.camera.mm_per_px));
    let truth_sim = Simulator::new(sc);
    let mut steps = Vec::new();
    let outcome =
        run_loop(&mut Sim(&mut sim, seed), &mut detector, &mut tracker, &mut robot, &AtomicBool::new(false), |s, _| {
            steps.push((s.clone(), truth_sim.truth(s.pose)));
            Ok(())
        });
    let _ = robot.current_pose();
    (steps, outcome.stop, truth_sim)
}

const GAP: &str = r#"
name = "gap"
description = "test plate"
[plate]
width_mm = 200.0
height_mm = 100.0
[camera]
width_px = 160
height_px = 128
[[beads]]
path = { kind = "line", from = [20.0, 50.0], to = [80.0, 50.0] }
width_mm = 3.0
[[beads]]
path = { kind = "line", from = [90.0, 50.0], to = [170.0, 52.0] }
width_mm = 3.0
[start]
x_mm = 24.0
y_mm = 50.4
"#;

#[test]
fn the_thesis_detection_of_tracked_frames_is_only_logged_never_used() {
    // With or without the full detection of the frames that follow the bead,
    // the tracker decides the same; without it, those frames log `not_computed`.
    let toml = beadtrack_sim::library::BUILT_IN.iter().find(|(n, _)| *n == "seq2a").expect("seq2a").1;
    let (lean, stop_lean, _) = run(toml, BeadConfig::default(), 1);
    let (full, stop_full, _) = run(toml, BeadConfig { detect_every_frame: true, ..BeadConfig::default() }, 1);
    assert_eq!(stop_lean, stop_full);
    assert_eq!(lean.len(), full.len());
    let mut skipped = 0;
    for ((a, _), (b, _)) in lean.iter().zip(&full) {
        assert_eq!(a.decision, b.decision, "frame {}", a.index);
        if a.detection.no_bead == Some(beadtrack_core::NoBeadReason::NotComputed) {
            skipped += 1;
        } else {
            assert_eq!(a.detection, b.detection, "frame {}", a.index);
        }
        assert_ne!(b.detection.no_bead, Some(beadtrack_core::NoBeadReason::NotComputed));
    }
    assert!(skipped + 1 >= lean.len() / 2, "{skipped} of {} frames skipped the detection", lean.len());
}

#[test]
fn a_10_mm_gap_longer_than_the_view_is_searched_across_and_the_bead_recovered() {
    // The camera sees 16 x 12.8 mm: at the end of the first bead the second
    // is out of view. With a probe past ends, the tracker goes on.
    let cfg = BeadConfig { end_probe_mm: 12.0, ..BeadConfig::default() };
    let (steps, stop, _) = run(GAP, cfg, 0);
    let last = &steps.last().expect("steps").1;
    assert!(matches!(stop, StopReason::BeadEnd { .. }), "{stop:?}");
    assert_eq!(last.bead, 1, "ends on the second bead");
    assert!(last.distance_to_end_mm < 2.0, "stops {:.2} mm from the end", last.distance_to_end_mm);
    let recovered = steps.iter().any(|(s, _)| s.decision.rejected.iter().any(|r| r == "bead recovered"));
    let probed = steps.iter().any(|(s, _)| s.decision.action == beadtrack_track::Action::Search);
    assert!(probed && recovered, "the log records the search and the recovery");
    // Off the axis only where a search move took it (over the gap).
    for w in steps.windows(2) {
        let ((before, _), (s, t)) = (&w[0], &w[1]);
        if t.offset_mm >= 1.5 {
            assert_eq!(
                before.decision.action,
                beadtrack_track::Action::Search,
                "frame {} is {:.2} mm off",
                s.index,
                t.offset_mm
            );
        }
    }
}

#[test]
fn without_a_probe_the_end_of_the_first_bead_is_the_end() {
    let (steps, stop, _) = run(GAP, BeadConfig::default(), 0);
    let last = &steps.last().expect("steps").1;
    let StopReason::BeadEnd { end_mm } = stop else { panic!("{stop:?}") };
    assert_eq!(last.bead, 0);
    assert!(last.distance_to_end_mm.abs() < 2.0, "stops {:.2} mm from the end", last.distance_to_end_mm);
    assert!((end_mm[0] - 80.0).hypot(end_mm[1] - 50.0) < 1.0, "end estimate {end_mm:?}");
}

#[test]
fn a_plate_edge_is_not_followed() {
    // A bead that ends 4 mm before the plate edge, which it crosses at 10°:
    // the edge fills the view near the end.
    let toml = r#"
name = "edge"
description = "test plate"
[plate]
width_mm = 120.0
height_mm = 100.0
off_plate_counts = 2500.0
[[beads]]
path = { kind = "line", from = [20.0, 45.0], to = [116.0, 55.0] }
width_mm = 3.0
[start]
x_mm = 24.0
y_mm = 45.5
"#;
    for seed in 0..3 {
        let (steps, stop, _) = run(toml, BeadConfig::default(), seed);
        let last = &steps.last().expect("steps").1;
        assert!(matches!(stop, StopReason::BeadEnd { .. }), "seed {seed}: {stop:?}");
        assert!(last.distance_to_end_mm.abs() < 2.0, "seed {seed}: {:.2} mm from the end", last.distance_to_end_mm);
        assert!(steps.iter().all(|(_, t)| t.offset_mm < 1.0), "seed {seed}: left the bead");
        let steps_seen = steps.iter().any(|(s, _)| s.decision.rejected.iter().any(|r| r.contains("single steps")));
        assert!(steps_seen, "seed {seed}: the edge is seen and rejected as a step");
    }
}

const TWIN: &str = r#"
name = "twin"
description = "test plate"
[plate]
width_mm = 200.0
height_mm = 100.0
[[beads]]
path = { kind = "line", from = [20.0, 46.0], to = [150.0, 46.0] }
width_mm = 3.0
[[beads]]
path = { kind = "line", from = [20.0, 54.0], to = [150.0, 54.0] }
width_mm = 3.0
[start]
x_mm = 24.0
y_mm = 46.3
"#;

#[test]
fn the_policy_chooses_among_parallel_beads() {
    // Beads at y = 46 and 54 mm; the camera starts on the first. Left of
    // travel along +x, in the workobject's right-handed frame, is +y.
    let mean_y = |policy| {
        let cfg = BeadConfig { policy, ..BeadConfig::default() };
        let (steps, stop, _) = run(TWIN, cfg, 0);
        assert!(matches!(stop, StopReason::BeadEnd { .. }), "{policy:?}: {stop:?}");
        let tail: Vec<f64> = steps[steps.len() / 2..].iter().map(|(s, _)| s.pose.y_mm).collect();
        tail.iter().sum::<f64>() / tail.len() as f64
    };
    assert!((mean_y(BeadPolicy::History) - 46.0).abs() < 0.3);
    assert!((mean_y(BeadPolicy::Midline) - 50.0).abs() < 0.5);
    assert!((mean_y(BeadPolicy::Left) - 54.0).abs() < 0.3);
    assert!((mean_y(BeadPolicy::Right) - 46.0).abs() < 0.3);
}

/// A plate the tracker has never seen: an S-curve through random points,
/// a random width, contrast, edge wobble and spatter, from `seed`.
fn random_plate(seed: u64) -> String {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut uniform = move |lo: f64, hi: f64| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    let ys: Vec<f64> = (0..5).map(|_| 50.0 + uniform(-15.0, 15.0)).collect();
    let points: Vec<String> =
        ys.iter().enumerate().map(|(k, y)| format!("[{:.1}, {y:.1}]", 20.0 + 45.0 * k as f64)).collect();
    let width = uniform(2.0, 6.0);
    let contrast = uniform(0.15, 0.4);
    let wobble = uniform(0.0, 0.1 * width);
    let spatter = uniform(0.0, 12.0).floor();
    format!(
        r#"
name = "random-{seed}"
description = "never seen"
[plate]
width_mm = 240.0
height_mm = 100.0
[[beads]]
path = {{ kind = "spline", points = [{}] }}
width_mm = {width:.2}
contrast = {contrast:.3}
edge_wobble_mm = {wobble:.2}
spatter_per_100mm = {spatter}
[start]
x_mm = {:.2}
y_mm = {:.2}
jitter_mm = 0.5
"#,
        points.join(", "),
        22.0,
        (ys[0] * 10.0).round() / 10.0
    )
}

#[test]
fn plates_it_has_never_seen_are_tracked_to_their_end() {
    // Nothing in the config depends on these plates: width and contrast are
    // learned on the first frames.
    let n: u64 = std::env::var("BEADTRACK_RANDOM_PLATES").ok().and_then(|v| v.parse().ok()).unwrap_or(8);
    for seed in 0..n {
        let plate = random_plate(seed);
        let (steps, stop, _) = run(&plate, BeadConfig::default(), seed);
        let offsets: Vec<f64> = steps[1..].iter().map(|(_, t)| t.offset_mm).collect();
        let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
        let max = offsets.iter().copied().fold(0.0, f64::max);
        let last = &steps.last().expect("steps").1;
        assert!(matches!(stop, StopReason::BeadEnd { .. }), "plate {seed}: {stop:?}\n{plate}");
        assert!(
            last.distance_to_end_mm.abs() < 2.0,
            "plate {seed}: {:.2} mm from the end\n{plate}",
            last.distance_to_end_mm
        );
        assert!(mean < 0.3 && max < 1.5, "plate {seed}: mean {mean:.2} max {max:.2} mm\n{plate}");
    }
}

/// A 2.5 mm bead turning by `turn_deg` at (70, 40), seen 16 × 12.8 mm: the
/// bead is a fifth of the view high.
fn corner_plate(turn_deg: f64, width_mm: f64) -> String {
    let t = turn_deg.to_radians();
    let (x, y) = (70.0 + 50.0 * t.cos(), 40.0 + 50.0 * t.sin());
    format!(
        r#"
name = "wide-corner"
description = "test plate"
[plate]
width_mm = 200.0
height_mm = 150.0
[camera]
width_px = 160
height_px = 128
[[beads]]
path = {{ kind = "polyline", points = [[20.0, 40.0], [70.0, 40.0], [{x:.2}, {y:.2}]] }}
width_mm = {width_mm}
[start]
x_mm = 24.0
y_mm = 40.0
"#
    )
}

/// Regression (random plates 2-0033 and 2-0185, corners taken for the
/// bead's end): the corner probes read 1.5 to 5.25 widths out, so a bead a
/// fifth of the view wide left fewer than three profiles in view past a
/// sharp corner. And at a quarter of the view and more (3.2 and 3.8 mm in
/// this 12.8 mm view), with profiles every half width from one width out,
/// fewer than three fit in view: they are now read every quarter width from
/// three quarters out where that happens.
#[test]
fn a_sharp_corner_of_a_wide_bead_in_a_small_view_is_turned() {
    for width_mm in [2.5, 3.2, 3.8] {
        for turn_deg in [60.0, 75.0, 90.0] {
            let plate = corner_plate(turn_deg, width_mm);
            for seed in 0..2 {
                let (steps, stop, _) = run(&plate, BeadConfig::default(), seed);
                let last = &steps.last().expect("steps").1;
                let max = steps[1..].iter().map(|(_, t)| t.offset_mm).fold(0.0, f64::max);
                let case = format!("{width_mm} mm, {turn_deg}°, seed {seed}");
                assert!(matches!(stop, StopReason::BeadEnd { .. }), "{case}: {stop:?}");
                assert!(last.distance_to_end_mm.abs() < 2.0, "{case}: {:.2} mm from the end", last.distance_to_end_mm);
                assert!(max < 2.5, "{case}: {max:.2} mm off at worst");
            }
        }
    }
}

/// A full circle of radius `r_mm` and `width_mm` starting at `start_deg`, the camera at its start.
fn circle_plate(r_mm: f64, width_mm: f64, start_deg: f64) -> String {
    let t = start_deg.to_radians();
    let (x, y) = (100.0 + r_mm * t.cos(), 75.0 + r_mm * t.sin());
    format!(
        r#"
name = "circle"
description = "test plate"
[plate]
width_mm = 200.0
height_mm = 150.0
[[beads]]
path = {{ kind = "arc", center = [100.0, 75.0], radius_mm = {r_mm}, start_deg = {start_deg}, end_deg = {} }}
width_mm = {width_mm}
[start]
x_mm = {x:.2}
y_mm = {y:.2}
"#,
        start_deg + 360.0
    )
}

/// Regression (random plates 1-0031, 1-0040, 1-0184, 2-0049 and 2-0150
/// stopped 2.3 to 3.4 mm short of their start): back on the old track the
/// camera stopped at its near edge, a cell or two before where it began.
#[test]
fn a_full_circle_stops_after_one_lap_within_2_mm_of_its_start() {
    for (r_mm, width_mm, start_deg) in [(25.0, 4.0, 0.0), (30.0, 5.0, 100.0), (40.0, 6.0, 250.0)] {
        let (steps, stop, _) = run(&circle_plate(r_mm, width_mm, start_deg), BeadConfig::default(), 1);
        let start = &steps[0].1;
        let last = &steps.last().expect("steps").1;
        let (p0, p1) = (steps[0].0.pose, steps.last().expect("steps").0.pose);
        let back = (p1.x_mm - p0.x_mm).hypot(p1.y_mm - p0.y_mm);
        let case = format!("r {r_mm}, {width_mm} mm wide, from {start_deg}°");
        assert!(matches!(stop, StopReason::BeadEnd { .. }), "{case}: {stop:?}");
        assert!(back < 2.0, "{case}: stopped {back:.2} mm from where it began");
        assert!(last.offset_mm < 1.0 && start.offset_mm < 1.0, "{case}: off the bead");
        let travelled = steps.last().expect("steps").0.decision.travelled_mm;
        assert!(travelled > 0.9 * std::f64::consts::TAU * r_mm, "{case}: one lap, not {travelled:.1} mm");
    }
}

/// A 2 mm bead with a 6 mm gap at `gap_at_mm` along a polyline turning
/// `turn_deg` at 60 mm, the camera (320 × 256 at 0.1 mm/px) at its start.
fn gap_corner_plate(turn_deg: f64, gap_at_mm: f64) -> String {
    let t = turn_deg.to_radians();
    let (x, y) = (80.0 + 50.0 * t.cos(), 40.0 + 50.0 * t.sin());
    format!(
        r#"
name = "gap-corner"
description = "test plate"
[plate]
width_mm = 200.0
height_mm = 150.0
[[beads]]
path = {{ kind = "polyline", points = [[20.0, 40.0], [80.0, 40.0], [{x:.2}, {y:.2}]] }}
width_mm = 2.0
gaps = [{{ at_mm = {gap_at_mm}, length_mm = 6.0 }}]
[start]
x_mm = 24.0
y_mm = 40.0
"#
    )
}

/// Regression (random plates 1-0195 and 2-0060 stopped with `bead_end` at a
/// gap): where the bead turns within a gap, or curves, its far side lies off
/// the prediction, and the tip was taken for the end. The tracker now looks
/// past a tip for the bead going on (`bridge`).
#[test]
fn a_gap_where_the_bead_turns_is_crossed() {
    for (turn_deg, gap_at_mm) in [(40.0, 57.0), (-35.0, 56.0)] {
        let (steps, stop, _) = run(&gap_corner_plate(turn_deg, gap_at_mm), BeadConfig::default(), 1);
        let last = &steps.last().expect("steps").1;
        let case = format!("{turn_deg}° in a gap at {gap_at_mm} mm");
        assert!(matches!(stop, StopReason::BeadEnd { .. }), "{case}: {stop:?}");
        assert!(last.distance_to_end_mm.abs() < 2.0, "{case}: {:.2} mm from the end", last.distance_to_end_mm);
    }
}
