//! The built-in scenarios and the simulator's ground truth.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use beadtrack_core::{Frame, Pose};
use beadtrack_sim::{Scenario, Simulator, library};

fn scenario(extra: &str) -> Scenario {
    let text = format!(
        r#"
name = "t"
description = "test plate"
[plate]
width_mm = 200.0
height_mm = 100.0
variation = 0.0
{extra}
[lighting]
lamp_side = "none"
[camera]
noise_counts = 0.0
fixed_pattern_counts = 0.0
blur_px = 0.0
[start]
x_mm = 100.0
y_mm = 50.0
"#
    );
    Scenario::from_toml(&text, "test").unwrap()
}

const STRAIGHT: &str = r#"
[[beads]]
path = { kind = "line", from = [20.0, 50.0], to = [180.0, 50.0] }
width_mm = 4.0
ripple_contrast = 0.0
"#;

#[test]
fn every_built_in_scenario_renders_with_the_bead_in_view_and_is_deterministic() {
    let all = library::all().unwrap();
    assert!(all.len() >= 13);
    for sc in all {
        let name = sc.name.clone();
        let (w, h) = (sc.camera.width_px, sc.camera.height_px);
        let mut sim = Simulator::new(sc);
        for seed in 0..3 {
            let pose = sim.start_pose(seed);
            let t = sim.truth(pose);
            assert!(t.bead_in_view, "{name} seed {seed}: bead not in view at {pose:?}");
            assert!(t.offset_mm < 3.0, "{name}: start offset {}", t.offset_mm);
            let a = sim.render(pose, seed, 0);
            assert_eq!((a.width(), a.height()), (w, h), "{name}");
            let b = sim.render(pose, seed, 0);
            assert_eq!(a, b, "{name}: same seed, same frame");
            let c = sim.render(pose, seed + 100, 0);
            assert_ne!(a, c, "{name}: another seed, other noise");
            assert!(a.as_slice().iter().all(|&v| v <= 16383), "{name}: 14-bit counts");
        }
        // Rebuilt from scratch, the simulator gives the same frame too.
        let mut again = Simulator::new(library::get(&name).unwrap());
        let pose = again.start_pose(1);
        assert_eq!(again.render(pose, 1, 5), sim.render(pose, 1, 5), "{name}: rebuild");
    }
}

#[test]
fn straight_bead_truth_matches_hand_geometry() {
    let sim = Simulator::new(scenario(STRAIGHT));
    let t = sim.truth(Pose::new(100.0, 53.5, 0.0));
    assert!((t.offset_mm - 3.5).abs() < 1e-12);
    assert_eq!(t.bead, 0);
    assert!((t.distance_to_end_mm - 80.0).abs() < 1e-12);
    assert!(!t.plate_edge_in_view, "a 32 x 25.6 mm view at (100, 53.5) is on the plate");
    // Below the bead (y down) is to the right of travel along +x.
    assert!(t.beads[0].lateral_mm < 0.0);
    assert!(sim.truth(Pose::new(100.0, 46.5, 0.0)).beads[0].lateral_mm > 0.0);
    // Near the plate's left edge the edge is in view.
    assert!(sim.truth(Pose::new(10.0, 50.0, 0.0)).plate_edge_in_view);
    // Rotating the camera does not change the metric.
    assert!((sim.truth(Pose::new(100.0, 53.5, 37.0)).offset_mm - 3.5).abs() < 1e-12);
}

#[test]
fn arc_truth_matches_its_radius() {
    let sim = Simulator::new(scenario(
        r#"
[[beads]]
path = { kind = "arc", center = [100.0, 50.0], radius_mm = 30.0, start_deg = 180.0, end_deg = 360.0 }
width_mm = 3.0
"#,
    ));
    for (r, ang) in [(22.0, 200.0f64), (35.0, 270.0), (30.0, 300.0)] {
        let a = ang.to_radians();
        let t = sim.truth(Pose::new(100.0 + r * a.cos(), 50.0 + r * a.sin(), 0.0));
        assert!((t.offset_mm - (r - 30.0f64).abs()).abs() < 1e-9, "r {r}: {}", t.offset_mm);
        let s = 30.0 * (ang - 180.0).to_radians();
        assert!((t.distance_to_end_mm - (30.0 * std::f64::consts::PI - s)).abs() < 1e-9);
    }
}

/// Row of the brightest band, averaged over the middle columns.
fn bright_row(f: &Frame<u16>) -> f64 {
    let (w, h) = (f.width(), f.height());
    let rows: Vec<f64> =
        (0..h).map(|y| (w / 2 - 20..w / 2 + 20).map(|x| f64::from(f.get(x, y).unwrap())).sum::<f64>()).collect();
    let base = rows.iter().copied().fold(f64::INFINITY, f64::min);
    let (num, den) =
        rows.iter().enumerate().fold((0.0, 0.0), |(n, d), (y, &v)| (n + y as f64 * (v - base), d + (v - base)));
    num / den
}

#[test]
fn the_rendered_bead_sits_where_the_truth_says() {
    let mut sim = Simulator::new(scenario(STRAIGHT));
    // 0.1 mm/px: a camera 2.5 mm above the bead (smaller y) sees it 25 px below the centre row.
    let f = sim.render(Pose::new(100.0, 47.5, 0.0), 0, 0);
    let expect = (256.0 - 1.0) / 2.0 + 25.0;
    assert!((bright_row(&f) - expect).abs() < 0.1, "{} vs {expect}", bright_row(&f));
    // Turned by 90°, image rows run along -x: the bead becomes vertical.
    let f = sim.render(Pose::new(100.0, 50.0, 90.0), 0, 0);
    let col: Vec<u16> = (0..320).map(|x| f.get(x, 128).unwrap()).collect();
    let peak = col.iter().enumerate().max_by_key(|(_, v)| **v).unwrap().0 as f64;
    assert!((peak - 159.5).abs() <= 1.0, "peak column {peak}");
}

#[test]
fn poses_off_the_plate_render_the_table() {
    let mut sim = Simulator::new(scenario(STRAIGHT));
    let f = sim.render(Pose::new(-500.0, -500.0, 0.0), 0, 0);
    assert!(f.as_slice().iter().all(|&v| v == 3500), "off the plate the camera sees the table level");
    let f = sim.render(Pose::new(f64::NAN, 0.0, 0.0), 0, 0);
    assert_eq!(f.width(), 320);
    let t = sim.truth(Pose::new(-500.0, -500.0, 0.0));
    assert!(t.plate_edge_in_view && !t.bead_in_view);
}
