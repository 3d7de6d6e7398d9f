//! `beadtrack map` on a tracked run: the mosaic in mm with its sidecar, and
//! the bead's profile along its length; a missing frame is left out and
//! said; a capture (no poses) and a map over the memory bound are refused.
#![allow(clippy::unwrap_used, clippy::panic)] // tests

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn beadtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beadtrack"))
        .args(args)
        .current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .output()
        .unwrap()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_tracked_run_maps_to_a_mosaic_and_a_bead_profile() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let r = run.to_str().unwrap();
    assert!(beadtrack(&["track", "--out", r]).status.success());
    let out = beadtrack(&["map", "--json", r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["mm_per_px"], 0.1);
    assert_eq!(info["frames_missing"].as_array().unwrap().len(), 0);
    // seq1a's bead runs 266 mm along x: the map spans it, a camera's height across.
    let ext = info["extent_mm"].as_array().unwrap();
    assert!(ext[0].as_f64().unwrap() > 266.0 && ext[1].as_f64().unwrap() < 120.0, "{info}");
    let img = beadtrack_io::read_frame(&run.join("map/mosaic16.png")).unwrap();
    assert_eq!(
        (img.width() as u64, img.height() as u64),
        (info["width_px"].as_u64().unwrap(), info["height_px"].as_u64().unwrap())
    );
    assert!(run.join("map/mosaic.png").is_file());
    let bead: Value = serde_json::from_str(&std::fs::read_to_string(run.join("map/bead.json")).unwrap()).unwrap();
    let (n, found) = (bead["stations"].as_u64().unwrap(), bead["stations_with_bead"].as_u64().unwrap());
    assert!(n > 250 && found as f64 > 0.95 * n as f64, "{found} of {n} stations");
    // Against the simulated plate's true edges (seq1a: 3 mm wide, wobbling edges).
    let t = &info["truth"];
    assert!(t["centreline_rms_mm"].as_f64().unwrap() < 0.1, "{t}");
    assert!(t["width_rms_mm"].as_f64().unwrap() < 0.3, "{t}");
    let csv = std::fs::read_to_string(run.join("map/bead.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, n + 1);
    assert!(csv.starts_with("s_mm,guide_x_mm,guide_y_mm,centre_x_mm,centre_y_mm,width_mm,deviation_mm,contrast"));

    // A frame gone from the run: mapped without it, and said.
    std::fs::remove_file(run.join("frames/frame_00003.png")).unwrap();
    let out = beadtrack(&["map", "--json", "--out", tmp.path().join("m2").to_str().unwrap(), r]);
    assert!(out.status.success(), "{}", err(&out));
    let info: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["frames_missing"], serde_json::json!([3]));
    assert!(err(&out).contains("frame 3"), "{}", err(&out));

    // Over the memory bound: refused with the size it would need.
    let out = beadtrack(&["map", "--max-pixels", "1000", "--out", tmp.path().join("m3").to_str().unwrap(), r]);
    assert_eq!(out.status.code(), Some(1));
    assert!(err(&out).contains("pixels") && err(&out).contains("MB"), "{}", err(&out));
}

#[test]
fn a_capture_has_no_poses_to_map() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let c = cap.to_str().unwrap();
    assert!(beadtrack(&["capture", "--camera", "synthetic:fps=200", "--frames", "3", "-o", c]).status.success());
    let out = beadtrack(&["map", c]);
    assert_eq!(out.status.code(), Some(1));
    assert!(err(&out).contains("no poses"), "{}", err(&out));
}
